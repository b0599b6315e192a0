//! `mavid bench quality`.

use crate::cli::Global;

/// Flags of `mavid bench quality`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `mavid bench quality`.
pub fn run(_args: Args, _global: Global) -> anyhow::Result<()> {
    anyhow::bail!("`mavid bench quality` is not implemented yet")
}
