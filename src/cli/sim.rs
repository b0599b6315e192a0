//! `mavid sim`.

use super::Global;

/// Flags of `mavid sim`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `mavid sim`.
pub fn run(_args: Args, _global: Global) -> anyhow::Result<()> {
    anyhow::bail!("`mavid sim` is not implemented yet")
}
