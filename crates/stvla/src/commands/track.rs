//! `stvla track`.

/// Arguments of `stvla track`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `stvla track`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`stvla track` is not built yet")
}
