//! `mavid import LOG -o dataset.csv`: turn a log into a uniform dataset CSV (see
//! [`mavid::data::open`]).

use super::data_args::DataArgs;
use super::Global;
use anyhow::Context;
use mavid::data::open::{open, Opened};
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Flags of `mavid import`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log: .tlog, .ulg, .bin (DataFlash) or .csv.
    pub log: PathBuf,
    #[command(flatten)]
    pub select: Box<DataArgs>,
    /// Output dataset CSV (refuses to overwrite an existing file unless --force).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Overwrite the output file if it exists.
    #[arg(long)]
    pub force: bool,
    /// Print the summary as JSON (stable keys, see docs/data.md).
    #[arg(long)]
    pub json: bool,
}

/// Run `mavid import`. Warnings go to stderr as `warning: ...` lines (also with --json, where
/// they are in `warnings` too), unless --quiet.
pub fn run(args: Args, global: Global) -> anyhow::Result<()> {
    let opened = open(&args.log, &args.select.options())
        .with_context(|| format!("importing {}", args.log.display()))?;
    write_dataset_csv(&args.output, &opened, args.force)?;
    if !global.quiet {
        let mut err = std::io::stderr().lock();
        for w in &opened.warnings {
            // a closed stderr is no reason to fail the import
            let _ = writeln!(err, "warning: {w}");
        }
    }
    let summary = summary_json(&args.output, &opened);
    if args.json {
        return crate::cli::out::print_out(&format!(
            "{}\n",
            serde_json::to_string_pretty(&summary)?
        ));
    }
    let d = &opened.dataset;
    let mut o = format!(
        "{} -> {}: {} samples at {} Hz ({:.3} s to {:.3} s after the log start)\n  inputs:  {}\n  outputs: {}\n",
        args.log.display(),
        args.output.display(),
        d.len(),
        1.0 / d.sample_time,
        opened.window.0,
        opened.window.1,
        opened.inputs.join(", "),
        opened.outputs.join(", ")
    );
    for n in &opened.notes {
        o.push_str(&format!("  note: {n}\n"));
    }
    crate::cli::out::print_out(&o)
}

/// The `--json` summary of an import.
pub fn summary_json(output: &Path, opened: &Opened) -> serde_json::Value {
    let d = &opened.dataset;
    json!({
        "output": output.display().to_string(),
        "format": opened.format.name(),
        "samples": d.len(),
        "sample_time_s": d.sample_time,
        "rate_hz": 1.0 / d.sample_time,
        "start_time_s": d.start_time,
        "window_s": [opened.window.0, opened.window.1],
        "inputs": opened.inputs,
        "outputs": opened.outputs,
        "channels": d.channels.iter().map(|c| json!({"name": c.name, "unit": c.unit})).collect::<Vec<_>>(),
        "stats": opened.stats,
        "notes": opened.notes,
        "warnings": opened.warnings,
    })
}

/// Write the dataset as CSV: header `time,<channel>...` (`name [unit]` for a channel with a
/// unit, [`mavid::data::csv::header_cell`]), time in seconds on the log's clock, values in the
/// channels' SI units, full precision.
pub fn write_dataset_csv(path: &Path, opened: &Opened, force: bool) -> anyhow::Result<()> {
    let file = if force {
        std::fs::File::create(path)
    } else {
        std::fs::File::options()
            .write(true)
            .create_new(true)
            .open(path)
    }
    .with_context(|| format!("creating {} (use --force to overwrite)", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    let d = &opened.dataset;
    let mut header = String::from("time");
    for c in &d.channels {
        header.push(',');
        header.push_str(&mavid::data::csv::header_cell(c));
    }
    writeln!(w, "{header}")?;
    for k in 0..d.len() {
        let mut line = format!("{}", d.start_time + k as f64 * d.sample_time);
        for j in 0..d.channels.len() {
            line.push(',');
            line.push_str(&format!("{}", d.values[(k, j)]));
        }
        writeln!(w, "{line}")?;
    }
    w.flush()?;
    Ok(())
}
