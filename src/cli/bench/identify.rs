//! `mavid bench identify`.

use crate::cli::Global;

/// Flags of `mavid bench identify`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `mavid bench identify`.
pub fn run(_args: Args, _global: Global) -> anyhow::Result<()> {
    anyhow::bail!("`mavid bench identify` is not implemented yet")
}
