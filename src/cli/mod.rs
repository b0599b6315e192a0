//! Command-line front end of the `mavid` binary: one module per subcommand. Each module owns
//! its clap `Args` struct and a `run(args, &Global)` function that parses the flags into the
//! library's typed settings, calls the library, and renders its typed results as text or
//! `--json`; this file only dispatches. Nothing outside the binary imports this module.

use clap::{Parser, Subcommand};

pub mod analyze;
pub mod bench;
pub mod data_args;
pub mod fly;
pub mod identify;
pub mod import;
pub mod inspect;
pub mod out;
pub mod report;
pub mod sim;
pub mod validate;

/// mavid: identify the dynamics of drones (fuzzy Takagi-Sugeno models by OKID/ERA).
#[derive(Debug, Parser)]
#[command(name = "mavid", version, about, long_about = None)]
pub struct Cli {
    /// More log output (repeat for more: -v info, -vv debug, -vvv trace). RUST_LOG overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    /// No progress bars and no log output but errors.
    #[arg(short, long, global = true)]
    pub quiet: bool,
    #[command(subcommand)]
    pub command: Command,
}

/// Flags every subcommand sees.
#[derive(Debug, Clone, Copy)]
pub struct Global {
    pub quiet: bool,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Fly an excitation plan against a vehicle (default: the bundled simulator), record, identify.
    Fly(fly::Args),
    /// Identify a fuzzy TS model from a dataset or log.
    Identify(Box<identify::Args>),
    /// Validate a model on a dataset: VAF, fit %, RMSE, one-step and free-run.
    Validate(validate::Args),
    /// Convert a log (tlog, ULog, DataFlash, CSV) into a uniform dataset CSV.
    Import(import::Args),
    /// List the messages/topics of a log with their rates and duration.
    Inspect(inspect::Args),
    /// Run the bundled quadrotor simulator as a MAVLink vehicle.
    Sim(sim::Args),
    /// Benchmarks and reproductions of published results.
    Bench(bench::Args),
    /// Write the HTML report of a model.
    Report(report::Args),
    /// Frequency response, coherence and tuning figures of a dataset or log (and a model's).
    Analyze(Box<analyze::Args>),
}

/// Set up tracing on stderr. `RUST_LOG` wins over the flags.
pub fn init_tracing(verbose: u8, quiet: bool) {
    let level = match (quiet, verbose) {
        (true, _) => "error",
        (false, 0) => "warn",
        (false, 1) => "info",
        (false, 2) => "debug",
        _ => "trace",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// Run the parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    let global = Global { quiet: cli.quiet };
    match cli.command {
        Command::Fly(a) => fly::run(a, global),
        Command::Identify(a) => identify::run(*a, global),
        Command::Validate(a) => validate::run(a, global),
        Command::Import(a) => import::run(a, global),
        Command::Inspect(a) => inspect::run(a, global),
        Command::Sim(a) => sim::run(a, global),
        Command::Bench(a) => bench::run(a, global),
        Command::Report(a) => report::run(a, global),
        Command::Analyze(a) => analyze::run(*a, global),
    }
}
