//! `mavid inspect`.

use super::Global;

/// Flags of `mavid inspect`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `mavid inspect`.
pub fn run(_args: Args, _global: Global) -> anyhow::Result<()> {
    anyhow::bail!("`mavid inspect` is not implemented yet")
}
