//! `mavid bench stream`.

use crate::cli::Global;

/// Flags of `mavid bench stream`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `mavid bench stream`.
pub fn run(_args: Args, _global: Global) -> anyhow::Result<()> {
    anyhow::bail!("`mavid bench stream` is not implemented yet")
}
