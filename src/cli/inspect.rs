//! `mavid inspect LOG`: the messages/topics of a log with their counts, rates and time span,
//! the flight modes, and what the reader skipped. `--dump` writes every decoded value as JSON
//! lines (used by the interoperability checks against pymavlink and pyulog).

use super::Global;
use anyhow::Context;
use mavid::data::log::{Format, Log, Topic};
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
    let log = load(&args)?;
    if args.dump {
        return match dump(&args, &log) {
            Err(e) if is_broken_pipe(&e) => Ok(()),
            other => other,
        };
    }
    let span = Span::of(&log);
    if args.json {
        let out = summary_json(&args, &log, &span);
        return print_out(&format!("{}\n", serde_json::to_string_pretty(&out)?));
    }
    print_out(&summary_text(&args, &log, &span)?)
}

/// Read the log; every topic's columns only with `--fields` or `--dump`.
fn load(args: &Args) -> anyhow::Result<Log> {
    let load_all = args.fields || args.dump;
    let want = |_: &str| load_all;
    read_log(&args.log, args.format, &want, None, None)
        .with_context(|| format!("reading {}", args.log.display()))
}

/// The log's first time and its duration (0 when either end is unknown).
struct Span {
    start: f64,
    duration: f64,
}

impl Span {
    /// The span of `log`.
    fn of(log: &Log) -> Span {
        let start = log.start_time();
        let end = log.end_time();
        let duration = if start.is_finite() && end.is_finite() {
            end - start
        } else {
            0.0
        };
        Span { start, duration }
    }
}

/// Mean message rate of a topic, Hz (0 with fewer than two messages or no time span).
fn topic_rate(t: &Topic) -> f64 {
    let span = t.last_time - t.first_time;
    if t.count > 1 && span > 0.0 {
        (t.count - 1) as f64 / span
    } else {
        0.0
    }
}

/// The `--json` summary (stable keys, see docs/data.md).
fn summary_json(args: &Args, log: &Log, span: &Span) -> serde_json::Value {
    let start = span.start;
    let topics: Vec<serde_json::Value> = log
        .topics
        .iter()
        .map(|t| {
            json!({
                "name": t.name,
                "count": t.count,
                "rate_hz": topic_rate(t),
                "first_time_s": finite_or_null(t.first_time - start),
                "last_time_s": finite_or_null(t.last_time - start),
                "fields": t.columns.iter().map(|c| json!({"name": c.name, "unit": c.unit})).collect::<Vec<_>>(),
            })
        })
        .collect();
    json!({
        "file": args.log.display().to_string(),
        "format": log.format.name(),
        "clock": log.clock,
        "start_time_s": finite_or_null(start),
        "duration_s": span.duration,
        "stats": log.stats,
        "topics": topics,
        "modes": log.modes.iter().map(|(t, m)| json!({"time_s": t - start, "mode": m})).collect::<Vec<_>>(),
    })
}

/// The text summary: header, reader statistics, the topic table and the flight modes.
fn summary_text(args: &Args, log: &Log, span: &Span) -> anyhow::Result<String> {
    use std::fmt::Write as _;
    let start = span.start;
    let mut o = String::new();
    writeln!(
        o,
        "{} ({}), {:.1} s, clock: {}",
        args.log.display(),
        log.format.name(),
        span.duration,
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
            topic_rate(t),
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
    Ok(o)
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
