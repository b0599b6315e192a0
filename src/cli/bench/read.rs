//! `mavid bench read`.

use crate::cli::Global;

/// Flags of `mavid bench read`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `mavid bench read`.
pub fn run(_args: Args, _global: Global) -> anyhow::Result<()> {
    anyhow::bail!("`mavid bench read` is not implemented yet")
}
