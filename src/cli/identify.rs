//! `mavid identify`.

use super::Global;

/// Flags of `mavid identify`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `mavid identify`.
pub fn run(_args: Args, _global: Global) -> anyhow::Result<()> {
    anyhow::bail!("`mavid identify` is not implemented yet")
}
