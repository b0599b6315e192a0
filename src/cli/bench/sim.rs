//! `mavid bench sim`.

use crate::cli::Global;

/// Flags of `mavid bench sim`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `mavid bench sim`.
pub fn run(_args: Args, _global: Global) -> anyhow::Result<()> {
    anyhow::bail!("`mavid bench sim` is not implemented yet")
}
