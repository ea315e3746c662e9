//! `stvla sim`.

/// Arguments of `stvla sim`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `stvla sim`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`stvla sim` is not built yet")
}
