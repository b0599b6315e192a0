//! `mavid bench ...`: benchmarks and reproductions of published results. Each prints a table
//! (or `--json`) of our figures beside the reference they are compared with, measured in the
//! same command.

use super::Global;

pub mod identify;
pub mod narendra;
pub mod quality;
pub mod read;
pub mod sim;
pub mod stream;

/// Flags of `mavid bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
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
    match args.which {
        Which::Narendra(a) => narendra::run(a, global),
        Which::Identify(a) => identify::run(a, global),
        Which::Sim(a) => sim::run(a, global),
        Which::Stream(a) => stream::run(a, global),
        Which::Read(a) => read::run(a, global),
        Which::Quality(a) => quality::run(a, global),
    }
}
