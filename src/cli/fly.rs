//! `mavid fly`.

use super::Global;

/// Flags of `mavid fly`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `mavid fly`.
pub fn run(_args: Args, _global: Global) -> anyhow::Result<()> {
    anyhow::bail!("`mavid fly` is not implemented yet")
}
