//! `mavid bench read`: how fast mavid reads the shared flight logs compared with the
//! independent Python readers (pymavlink for tlog and DataFlash, pyulog for ULog), both
//! measured in the same command on the same files. Each side reads and decodes every message;
//! the Python side is timed inside the interpreter (start-up and imports excluded).

use crate::cli::Global;
use anyhow::{bail, Context};
use mavid::data::dataflash::read_dataflash;
use mavid::data::tlog::{TlogItem, TlogReader};
use mavid::data::ulog::read_ulog;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Flags of `mavid bench read`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder with the logs (default: `$MAVID_SHARED_DATA/flight-logs`, else
    /// `../shared/data/flight-logs` next to the source tree).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Repetitions of mavid's read (the fastest is reported).
    #[arg(long, default_value_t = 5)]
    pub repeat: u32,
    /// Repetitions of the Python read (the fastest is reported).
    #[arg(long, default_value_t = 1)]
    pub repeat_python: u32,
    /// Print the results as JSON (stable keys, see docs/data.md).
    #[arg(long)]
    pub json: bool,
}

struct Case {
    file: &'static str,
    format: &'static str,
    peer: &'static str,
    module: &'static str,
    python: &'static str,
}

const CASES: &[Case] = &[
    Case {
        file: "arducopter-dronekit-flight.tlog",
        format: "tlog",
        peer: "pymavlink 2.4.50 mavutil (recv_msg over all records)",
        module: "pymavlink",
        python: "from pymavlink import mavutil\nm = mavutil.mavlink_connection(PATH, dialect='ardupilotmega')\nn = 0\nwhile m.recv_msg() is not None:\n    n += 1",
    },
    Case {
        file: "arducopter-3.3-30-3-2015_73.BIN",
        format: "dataflash",
        peer: "pymavlink 2.4.50 DFReader_binary (recv_msg over all messages)",
        module: "pymavlink",
        python: "from pymavlink import DFReader\nm = DFReader.DFReader_binary(PATH)\nn = 0\nwhile m.recv_msg() is not None:\n    n += 1",
    },
    Case {
        file: "sample.ulg",
        format: "ulog",
        peer: "pyulog 1.3.0 ULog (all topics)",
        module: "pyulog",
        python: "from pyulog import ULog\nu = ULog(PATH)\nn = sum(len(d.data['timestamp']) for d in u.data_list)",
    },
    Case {
        file: "sample_log_small.ulg",
        format: "ulog",
        peer: "pyulog 1.3.0 ULog (all topics)",
        module: "pyulog",
        python: "from pyulog import ULog\nu = ULog(PATH)\nn = sum(len(d.data['timestamp']) for d in u.data_list)",
    },
];

fn default_dir() -> PathBuf {
    if let Ok(d) = std::env::var("MAVID_SHARED_DATA") {
        return PathBuf::from(d).join("flight-logs");
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/flight-logs")
}

/// Read `path` as `format` with mavid, decoding everything; returns the number of messages
/// (tlog: decoded frames + bad frames, as pymavlink counts; others: data samples).
fn read_ours(format: &str, data: &[u8]) -> anyhow::Result<u64> {
    Ok(match format {
        "tlog" => {
            let mut n = 0u64;
            for item in TlogReader::new(data) {
                match item {
                    TlogItem::Message(_) => n += 1,
                    TlogItem::Bad(_) => n += 1,
                }
            }
            n
        }
        "dataflash" => {
            let log = read_dataflash(data, &|_| true)?;
            log.stats.messages
        }
        _ => {
            let log = read_ulog(data, &|_| true)?;
            log.topics.iter().map(|t| t.times.len() as u64).sum()
        }
    })
}

fn python_exe() -> String {
    std::env::var("MAVID_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

/// Time the Python read in-process; returns (seconds, count).
fn read_python(case: &Case, path: &Path, repeat: u32) -> anyhow::Result<(f64, u64)> {
    let py = python_exe();
    let script = format!(
        "import sys, time\ntry:\n    import {m}\nexcept ImportError:\n    print('MISSING'); sys.exit(3)\nPATH = sys.argv[1]\nbest = None\nfor _ in range({r}):\n    t0 = time.perf_counter()\n{body}\n    dt = time.perf_counter() - t0\n    best = dt if best is None else min(best, dt)\nprint(best, n)\n",
        m = case.module,
        r = repeat.max(1),
        body = case
            .python
            .lines()
            .map(|l| format!("    {l}"))
            .collect::<Vec<_>>()
            .join("\n"),
    );
    let out = std::process::Command::new(&py)
        .arg("-c")
        .arg(&script)
        .arg(path)
        .output()
        .with_context(|| format!("running {py} (set MAVID_PYTHON to a Python with pymavlink and pyulog, e.g. .venv/bin/python from scripts/setup-python)"))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    if out.status.code() == Some(3) || stdout.trim() == "MISSING" {
        bail!(
            "{py} has no `{}` module: run scripts/setup-python and set MAVID_PYTHON=.venv/bin/python",
            case.module
        );
    }
    if !out.status.success() {
        bail!(
            "{py} failed on {}: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let mut it = stdout.split_whitespace();
    let secs: f64 = it
        .next()
        .and_then(|s| s.parse().ok())
        .context("unexpected output from Python")?;
    let n: u64 = it
        .next()
        .and_then(|s| s.parse().ok())
        .context("unexpected output from Python")?;
    Ok((secs, n))
}

/// Run `mavid bench read`.
pub fn run(args: Args, _global: Global) -> anyhow::Result<()> {
    let dir = args.data.clone().unwrap_or_else(default_dir);
    if !dir.is_dir() {
        bail!(
            "no log folder at {}: pass --data DIR or set MAVID_SHARED_DATA to the shared data folder",
            dir.display()
        );
    }
    let mut results = Vec::new();
    for case in CASES {
        let path = dir.join(case.file);
        if !path.exists() {
            eprintln!("skipping {}: not found", path.display());
            continue;
        }
        let data = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        let mut best = f64::INFINITY;
        let mut count = 0;
        for _ in 0..args.repeat.max(1) {
            let t0 = Instant::now();
            count = read_ours(case.format, &data)?;
            best = best.min(t0.elapsed().as_secs_f64());
        }
        let (peer_s, peer_n) = read_python(case, &path, args.repeat_python)?;
        results.push(json!({
            "file": case.file,
            "format": case.format,
            "bytes": data.len(),
            "peer": case.peer,
            "messages": count,
            "peer_messages": peer_n,
            "ours_s": best,
            "peer_s": peer_s,
            "speedup": peer_s / best,
        }));
    }
    if args.json {
        let out = json!({ "python": python_exe(), "repeat": args.repeat, "results": results });
        return crate::cli::out::print_out(&format!("{}\n", serde_json::to_string_pretty(&out)?));
    }
    let mut o = format!(
        "{:<34} {:>10} {:>10} {:>11} {:>11} {:>9}\n",
        "file", "mavid n", "peer n", "mavid ms", "peer ms", "speedup"
    );
    for r in &results {
        o.push_str(&format!(
            "{:<34} {:>10} {:>10} {:>11.2} {:>11.1} {:>8.0}x\n",
            r["file"].as_str().unwrap_or(""),
            r["messages"],
            r["peer_messages"],
            r["ours_s"].as_f64().unwrap_or(0.0) * 1e3,
            r["peer_s"].as_f64().unwrap_or(0.0) * 1e3,
            r["speedup"].as_f64().unwrap_or(0.0)
        ));
    }
    o.push_str(
        "peers: pymavlink (tlog, DataFlash), pyulog (ULog); Python timed in-process, fastest run\n",
    );
    crate::cli::out::print_out(&o)
}
