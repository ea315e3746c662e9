//! `stvla data`.

/// Arguments of `stvla data`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `stvla data`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`stvla data` is not built yet")
}
