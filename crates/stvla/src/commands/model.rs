//! `stvla model`.

/// Arguments of `stvla model`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `stvla model`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`stvla model` is not built yet")
}
