//! `mavid import`.

use super::Global;

/// Flags of `mavid import`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `mavid import`.
pub fn run(_args: Args, _global: Global) -> anyhow::Result<()> {
    anyhow::bail!("`mavid import` is not implemented yet")
}
