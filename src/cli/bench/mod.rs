//! `mavid bench ...`: benchmarks and reproductions of published results. Each prints a table
//! (or `--json`) of our figures beside the reference they are compared with, measured in the
//! same command.

use anyhow::Context;

use super::Global;

pub mod identify;
pub mod narendra;
pub mod quality;
pub mod read;
mod results_page;
pub mod sim;
pub mod stream;

/// Flags of `mavid bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Also write what the benchmark prints into this results page (e.g. docs/results.md),
    /// replacing the block between `<!-- results:bench-NAME -->` and
    /// `<!-- /results:bench-NAME -->` (appended when the page has none), with the command line
    /// and the UTC date of the run.
    #[arg(long, global = true, value_name = "FILE")]
    pub results: Option<std::path::PathBuf>,
    #[command(subcommand)]
    pub which: Which,
}

/// The benchmarks.
#[derive(Debug, clap::Subcommand)]
pub enum Which {
    /// The paper's §3.1 Narendra benchmark (Table 2).
    Narendra(narendra::Args),
    /// Identification speed and memory against the numpy baseline.
    Identify(identify::Args),
    /// Simulator speed (times real time).
    Sim(sim::Args),
    /// Setpoint stream timing over loopback UDP.
    Stream(stream::Args),
    /// Log reader speed against pymavlink / pyulog.
    Read(read::Args),
    /// Model quality against published results.
    Quality(quality::Args),
}

/// Run `mavid bench`.
pub fn run(args: Args, global: Global) -> anyhow::Result<()> {
    let Some(page) = args.results.clone() else {
        return run_one(args.which, global);
    };
    let name = format!("bench-{}", args.which.name());
    crate::cli::out::start_capture();
    let ran = run_one(args.which, global);
    let printed = crate::cli::out::take_capture();
    ran?;
    results_page::write_block(&page, &name, &printed)
        .with_context(|| format!("writing the results page {}", page.display()))
}

impl Which {
    /// The benchmark's name (`quality`, `narendra`, ...).
    fn name(&self) -> &'static str {
        match self {
            Which::Narendra(_) => "narendra",
            Which::Identify(_) => "identify",
            Which::Sim(_) => "sim",
            Which::Stream(_) => "stream",
            Which::Read(_) => "read",
            // The generalisation table alone keeps its own block on the results page.
            Which::Quality(q) if q.generalise_only => "quality-generalise",
            Which::Quality(_) => "quality",
        }
    }
}

fn run_one(which: Which, global: Global) -> anyhow::Result<()> {
    match which {
        Which::Narendra(a) => narendra::run(a, global),
        Which::Identify(a) => identify::run(a, global),
        Which::Sim(a) => sim::run(a, global),
        Which::Stream(a) => stream::run(a, global),
        Which::Read(a) => read::run(a, global),
        Which::Quality(a) => quality::run(a, global),
    }
}
