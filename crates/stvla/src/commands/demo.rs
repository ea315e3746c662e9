//! `stvla demo`: the shipped default ST-VLA checkpoint on one episode of each task, with Spatial
//! Traces (variant C, buffer 30): per-episode videos (GIF, or MP4 with ffmpeg) with the traces
//! drawn, the paper's table and its chart.

use std::path::PathBuf;

use st_eval::video::VideoFormat;

use super::eval::{evaluate, print_summary, Setting};
use super::policy::{default_checkpoint, StVlaArgs};
use super::sim::env_config;

/// The camera size the default checkpoint was trained at.
const IMAGE: (usize, usize) = (320, 240);

/// Arguments of `stvla demo`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Checkpoint directory (default: the shipped `checkpoints/default`).
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Which episode of each task (0..24).
    #[arg(long, default_value_t = 0)]
    episode: usize,
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    /// Episodes run in parallel.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// Assets folder (default: `$STVLA_ASSETS`, else the repository's bundled
    /// `assets/simpler_bridge`); `primitive` for primitive scenes.
    #[arg(long)]
    assets: Option<PathBuf>,
    /// The point tracker of the Spatial Traces.
    #[command(flatten)]
    tracker: super::tracker::TrackerArgs,
    /// Episode videos: `auto` (MP4 when ffmpeg is found, else GIF), `gif` or `mp4`.
    #[arg(long, default_value = "auto")]
    video_format: String,
}

/// Runs `stvla demo`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let policy = match a.policy {
        Some(p) => p,
        None => default_checkpoint()?,
    };
    let video_format = VideoFormat::parse(&a.video_format)?;
    let name = video_format.file_name();
    let mut env = env_config("demo", a.assets.as_deref(), "canonical")?;
    (env.width, env.height) = IMAGE;
    let info = evaluate(&Setting {
        label: Some("ST-VLA (default checkpoint, traces C/30)".into()),
        policy: policy.display().to_string(),
        stvla: StVlaArgs {
            tracker: a.tracker.clone(),
            ..StVlaArgs::default()
        },
        tasks: "all".into(),
        episodes: a.episode.to_string(),
        seed: 0,
        jobs: a.jobs,
        video_width: IMAGE.0,
        video_format,
        out: a.out.clone(),
        shard: None,
        env,
    })?;
    print_summary(&a.out, &info, false)?;
    println!(
        "videos with the traces drawn: {}/episodes/*/{name}",
        a.out.display()
    );
    Ok(())
}
