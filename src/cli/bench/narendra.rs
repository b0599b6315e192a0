//! `mavid bench narendra`.

use crate::cli::Global;

/// Flags of `mavid bench narendra`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `mavid bench narendra`.
pub fn run(_args: Args, _global: Global) -> anyhow::Result<()> {
    anyhow::bail!("`mavid bench narendra` is not implemented yet")
}
