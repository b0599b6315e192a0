//! `mavid report`.

use super::Global;

/// Flags of `mavid report`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `mavid report`.
pub fn run(_args: Args, _global: Global) -> anyhow::Result<()> {
    anyhow::bail!("`mavid report` is not implemented yet")
}
