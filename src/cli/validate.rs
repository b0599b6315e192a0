//! `mavid validate`.

use super::Global;

/// Flags of `mavid validate`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `mavid validate`.
pub fn run(_args: Args, _global: Global) -> anyhow::Result<()> {
    anyhow::bail!("`mavid validate` is not implemented yet")
}
