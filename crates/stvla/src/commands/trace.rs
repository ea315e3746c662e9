//! `stvla trace`.

/// Arguments of `stvla trace`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `stvla trace`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`stvla trace` is not built yet")
}
