//! `mavid inspect LOG`: the messages/topics of a log with their counts, rates and time span,
//! the flight modes, and what the reader skipped. `--dump` writes every decoded value as JSON
//! lines (used by the interoperability checks against pymavlink and pyulog).

use super::Global;
use anyhow::Context;
use mavid::data::log::{Format, Log};
use mavid::data::open::read_log;
use mavid::data::tlog::{message_fields_json, BadFrameKind, TlogItem, TlogReader};
use mavlink::Message;
use serde_json::json;
use std::io::Write;
use std::path::PathBuf;

/// Flags of `mavid inspect`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log: .tlog, .ulg, .bin (DataFlash) or .csv.
    pub log: PathBuf,
    /// Force the format instead of sniffing it: tlog, ulog, dataflash, csv.
    #[arg(long, value_parser = parse_format)]
    pub format: Option<Format>,
    /// Also list the numeric fields of every topic.
    #[arg(long)]
    pub fields: bool,
    /// Print every decoded value as JSON lines instead of the summary (tlog: one line per
    /// record; other formats: one line per topic with its time and field columns).
    #[arg(long)]
    pub dump: bool,
    /// Print the summary as JSON (stable keys, see docs/data.md).
    #[arg(long)]
    pub json: bool,
}

/// Parse a `--format` value.
pub fn parse_format(s: &str) -> Result<Format, String> {
    match s.to_ascii_lowercase().as_str() {
        "tlog" => Ok(Format::Tlog),
        "ulog" | "ulg" => Ok(Format::Ulog),
        "dataflash" | "bin" => Ok(Format::Dataflash),
        "csv" => Ok(Format::Csv),
        other => Err(format!(
            "unknown format `{other}` (tlog, ulog, dataflash, csv)"
        )),
    }
}

/// Run `mavid inspect`.
pub fn run(args: Args, _global: Global) -> anyhow::Result<()> {
    let load_all = args.fields || args.dump;
    let want = |_: &str| load_all;
    let log = read_log(&args.log, args.format, &want, None, None)
        .with_context(|| format!("reading {}", args.log.display()))?;
    if args.dump {
        return match dump(&args, &log) {
            Err(e) if is_broken_pipe(&e) => Ok(()),
            other => other,
        };
    }
    let start = log.start_time();
    let end = log.end_time();
    let duration = if start.is_finite() && end.is_finite() {
        end - start
    } else {
        0.0
    };
    let topics: Vec<serde_json::Value> = log
        .topics
        .iter()
        .map(|t| {
            let span = t.last_time - t.first_time;
            let rate = if t.count > 1 && span > 0.0 { (t.count - 1) as f64 / span } else { 0.0 };
            json!({
                "name": t.name,
                "count": t.count,
                "rate_hz": rate,
                "first_time_s": finite_or_null(t.first_time - start),
                "last_time_s": finite_or_null(t.last_time - start),
                "fields": t.columns.iter().map(|c| json!({"name": c.name, "unit": c.unit})).collect::<Vec<_>>(),
            })
        })
        .collect();
    if args.json {
        let out = json!({
            "file": args.log.display().to_string(),
            "format": log.format.name(),
            "clock": log.clock,
            "start_time_s": finite_or_null(start),
            "duration_s": duration,
            "stats": log.stats,
            "topics": topics,
            "modes": log.modes.iter().map(|(t, m)| json!({"time_s": t - start, "mode": m})).collect::<Vec<_>>(),
        });
        return print_out(&format!("{}\n", serde_json::to_string_pretty(&out)?));
    }
    use std::fmt::Write as _;
    let mut o = String::new();
    writeln!(
        o,
        "{} ({}), {:.1} s, clock: {}",
        args.log.display(),
        log.format.name(),
        duration,
        log.clock
    )?;
    let s = &log.stats;
    writeln!(
        o,
        "{} bytes, {} messages; skipped {} bytes, {} bad checksums, {} undecodable{}",
        s.bytes,
        s.messages,
        s.skipped_bytes,
        s.crc_failures,
        s.undecodable,
        if s.truncated {
            ", file ends inside a record"
        } else {
            ""
        }
    )?;
    writeln!(
        o,
        "{:<34} {:>9} {:>10} {:>10} {:>10}",
        "topic", "count", "rate Hz", "first s", "last s"
    )?;
    for t in &log.topics {
        let span = t.last_time - t.first_time;
        let rate = if t.count > 1 && span > 0.0 {
            (t.count - 1) as f64 / span
        } else {
            0.0
        };
        let name = if t.name.is_empty() {
            "(csv columns)"
        } else {
            &t.name
        };
        writeln!(
            o,
            "{:<34} {:>9} {:>10.2} {:>10.3} {:>10.3}",
            name,
            t.count,
            rate,
            t.first_time - start,
            t.last_time - start
        )?;
        if args.fields {
            for c in &t.columns {
                if c.unit.is_empty() {
                    writeln!(o, "    {}", c.name)?;
                } else {
                    writeln!(o, "    {} [{}]", c.name, c.unit)?;
                }
            }
        }
    }
    if !log.modes.is_empty() {
        writeln!(o, "flight modes:")?;
        for (t, m) in &log.modes {
            writeln!(o, "  {:>10.3} s  {m}", t - start)?;
        }
    }
    print_out(&o)
}

fn finite_or_null(x: f64) -> serde_json::Value {
    if x.is_finite() {
        json!(x)
    } else {
        serde_json::Value::Null
    }
}

fn dump(args: &Args, log: &Log) -> anyhow::Result<()> {
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    if log.format == Format::Tlog {
        let data =
            std::fs::read(&args.log).with_context(|| format!("reading {}", args.log.display()))?;
        let mut reader = TlogReader::new(&data);
        for item in reader.by_ref() {
            let line = match item {
                TlogItem::Message(m) => json!({
                    "t_us": m.unix_time_us,
                    "type": m.message.message_name(),
                    "sys": m.header.system_id,
                    "comp": m.header.component_id,
                    "seq": m.header.sequence,
                    "v": if m.version == mavlink::MavlinkVersion::V1 { 1 } else { 2 },
                    "signed": m.signed,
                    "fields": message_fields_json(&m.message),
                }),
                TlogItem::Bad(b) => json!({
                    "t_us": b.unix_time_us,
                    "bad": match b.kind { BadFrameKind::Crc => "crc".to_string(), BadFrameKind::UnknownMessage => "unknown".to_string(), BadFrameKind::Payload(e) => e },
                    "msgid": b.message_id,
                }),
            };
            writeln!(out, "{line}")?;
        }
        writeln!(out, "{}", json!({ "stats": reader.stats() }))?;
    } else {
        for t in &log.topics {
            let cols: serde_json::Map<String, serde_json::Value> = t
                .columns
                .iter()
                .map(|c| (c.name.clone(), json!(c.values)))
                .collect();
            let to_si: serde_json::Map<String, serde_json::Value> = t
                .columns
                .iter()
                .map(|c| (c.name.clone(), finite_or_null(c.to_si)))
                .collect();
            writeln!(
                out,
                "{}",
                json!({"topic": t.name, "count": t.count, "times": t.times, "columns": cols, "to_si": to_si})
            )?;
        }
        writeln!(out, "{}", json!({ "stats": log.stats }))?;
    }
    out.flush()?;
    Ok(())
}

use crate::cli::out::print_out;

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.downcast_ref::<std::io::Error>()
        .map(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
        .unwrap_or(false)
}
