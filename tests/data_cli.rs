//! `mavid import` and `mavid inspect` as a user runs them: files written, `--json` keys, and a
//! one-line error with a non-zero exit on bad input.

use std::path::PathBuf;
use std::process::Command;

#[path = "common/skip.rs"]
mod skip;

fn mavid() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mavid"))
}

fn temp_dir() -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let d = std::env::temp_dir().join(format!("mavid-cli-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn import_writes_a_uniform_csv_and_reports_json() {
    let dir = temp_dir();
    let log = dir.join("log.csv");
    std::fs::write(&log, "time,u,y\n0,0,0\n0.5,1,5\n1,1,10\n1.5,0,15\n2,0,20\n").unwrap();
    let out = dir.join("ds.csv");
    let o = mavid()
        .args([
            "import",
            log.to_str().unwrap(),
            "--inputs",
            "u",
            "--outputs",
            "y",
        ])
        .args(["--rate", "8", "-o", out.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["format"], "csv");
    assert_eq!(j["samples"], 17);
    assert_eq!(j["rate_hz"], 8.0);
    assert_eq!(j["inputs"][0], "u");
    assert_eq!(j["outputs"][0], "y");
    for key in [
        "output",
        "sample_time_s",
        "start_time_s",
        "window_s",
        "channels",
        "stats",
        "notes",
    ] {
        assert!(j.get(key).is_some(), "missing key {key}");
    }
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "time,u,y");
    assert_eq!(lines.len(), 18);
    assert_eq!(lines[7], "0.75,1,7.5"); // held input, interpolated output
                                        // the dataset reads back as a CSV log
    let again = mavid()
        .args(["inspect", out.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(again.status.success());
    let j: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
    assert_eq!(j["topics"][0]["count"], 17);
    // existing output is not overwritten
    let o = mavid()
        .args(["import", log.to_str().unwrap(), "--outputs", "y"])
        .args(["-o", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_input_gives_one_clear_error_line() {
    let dir = temp_dir();
    let log = dir.join("log.csv");
    std::fs::write(&log, "time,u\n0,1\n1,2\n").unwrap();
    let o = mavid()
        .args([
            "import",
            log.to_str().unwrap(),
            "--outputs",
            "ATTITUDE.roll",
        ])
        .args(["-o", dir.join("x.csv").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("channel `ATTITUDE.roll` is not in the log"),
        "{err}"
    );
    assert!(!err.contains("panicked"));
    let junk = dir.join("junk.bin");
    std::fs::write(&junk, [0u8; 100]).unwrap();
    let o = mavid()
        .args(["inspect", junk.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no readable messages"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn identify_reads_a_dataflash_log_directly() {
    let base = std::env::var("MAVID_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    let log = base.join("flight-logs/arducopter-3.3-30-3-2015_73.BIN");
    if !log.exists() {
        skip::skip(
            "data_cli::identify_reads_a_dataflash_log_directly",
            &format!(
                "{} not found (no shared data; set MAVID_SHARED_DATA)",
                log.display()
            ),
        );
        return;
    }
    let o = mavid()
        .args(["identify", log.to_str().unwrap(), "--preset", "attitude"])
        .args(["--rate", "50", "--longest-clean-stretch", "--split", "0.7"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("ATT.Roll") && text.contains("held-out"),
        "{text}"
    );
}
