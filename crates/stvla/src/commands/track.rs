//! `stvla track`: track given query points through a folder of frames with pyramidal
//! Lucas–Kanade or CoTracker3 (`--tracker`, window mode) and write the tracks as JSON.
//!
//! Input `--queries`: `{"points": [[x, y], ...]}`, pixel positions on the first frame (pixel
//! centres at integer coordinates). Output `--out`:
//! `{"tracks": [[[x, y], ...] per point], "visible": [[bool, ...] per point]}`, one entry per
//! frame; a point lost once (forward–backward or appearance check failed, or it left the image)
//! stays not visible and keeps its last visible position (Lucas–Kanade); CoTracker3 gives its
//! estimate in every frame and marks it visible where `vis * conf > 0.6`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use st_core::{io, Rgb8Image};
use st_traces::{LkConfig, LucasKanade, PointTracker};

/// Arguments of `stvla track`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Folder of PNG/JPEG frames, taken in file-name order.
    #[arg(long, value_name = "DIR")]
    pub frames: PathBuf,
    /// JSON file `{"points": [[x, y], ...]}` of query points on the first frame.
    #[arg(long, value_name = "Q.json")]
    pub queries: PathBuf,
    /// Output JSON file of tracks and visibility.
    #[arg(long, value_name = "T.json")]
    pub out: PathBuf,
    /// Integration window side, pixels.
    #[arg(long, default_value_t = 21)]
    pub window: usize,
    /// Pyramid levels above the full image (OpenCV's maxLevel).
    #[arg(long, default_value_t = 3)]
    pub levels: usize,
    /// Newton iterations per level at most.
    #[arg(long, default_value_t = 30)]
    pub iterations: usize,
    /// Forward–backward threshold in pixels; 0 disables the check.
    #[arg(long, default_value_t = 1.0)]
    pub fb_threshold: f32,
    /// Minimum normalised cross-correlation of a point's window between frames; -1 disables.
    #[arg(long, default_value_t = 0.8, allow_hyphen_values = true)]
    pub min_ncc: f32,
    /// Which tracker.
    #[command(flatten)]
    pub tracker: super::tracker::TrackerArgs,
}

/// The query file.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Queries {
    points: Vec<[f32; 2]>,
}

/// The output file.
#[derive(Serialize)]
struct TrackFile {
    tracks: Vec<Vec<[f32; 2]>>,
    visible: Vec<Vec<bool>>,
}

/// The PNG/JPEG files of a folder, sorted by file name.
fn list_frames(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot read the frames folder", dir.display()))?;
    let mut files = Vec::new();
    for e in entries {
        let e = e.with_context(|| format!("{}: cannot list the frames folder", dir.display()))?;
        let p = e.path();
        let ext = p
            .extension()
            .and_then(|x| x.to_str())
            .map(str::to_ascii_lowercase);
        if p.is_file() && matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg")) {
            files.push(p);
        }
    }
    files.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
    if files.is_empty() {
        bail!(
            "{}: expected PNG or JPEG frames in this folder, found none",
            dir.display()
        );
    }
    Ok(files)
}

fn load_frames(files: &[PathBuf]) -> Result<Vec<Rgb8Image>> {
    let mut frames: Vec<Rgb8Image> = Vec::with_capacity(files.len());
    for f in files {
        let img = io::load_rgb(f)?;
        if let Some(first) = frames.first() {
            if (img.width, img.height) != (first.width, first.height) {
                bail!(
                    "{}: expected {}x{} like the first frame {}, got {}x{}",
                    f.display(),
                    first.width,
                    first.height,
                    files[0].display(),
                    img.width,
                    img.height
                );
            }
        }
        frames.push(img);
    }
    Ok(frames)
}

fn load_queries(path: &Path) -> Result<Vec<[f32; 2]>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read the query file", path.display()))?;
    let q: Queries = serde_json::from_str(&text).with_context(|| {
        format!(
            "{}: expected JSON {{\"points\": [[x, y], ...]}} (pixel positions on the first frame)",
            path.display()
        )
    })?;
    for (i, p) in q.points.iter().enumerate() {
        if !p[0].is_finite() || !p[1].is_finite() {
            bail!(
                "{}: points[{i}]: expected finite pixel coordinates, got [{}, {}]",
                path.display(),
                p[0],
                p[1]
            );
        }
    }
    Ok(q.points)
}

/// Runs `stvla track`.
pub fn run(args: Args) -> Result<()> {
    let cfg = LkConfig {
        window: args.window,
        levels: args.levels,
        iterations: args.iterations,
        fb_threshold: args.fb_threshold,
        min_ncc: args.min_ncc,
        ..LkConfig::default()
    };
    cfg.validate()?;
    let queries = load_queries(&args.queries)?;
    let files = list_frames(&args.frames)?;
    let frames = load_frames(&files)?;
    let refs: Vec<&Rgb8Image> = frames.iter().collect();
    let mut tracker: Box<dyn PointTracker> = match args.tracker.cotracker()? {
        Some(t) => Box::new(t),
        None => Box::new(LucasKanade::new(cfg)),
    };
    let tracks = tracker
        .track(&refs, &queries)
        .with_context(|| format!("tracking {} with {}", args.frames.display(), tracker.name()))?;
    let out = TrackFile {
        tracks: tracks.points,
        visible: tracks.visible,
    };
    let json = serde_json::to_vec(&out).context("encoding the tracks as JSON")?;
    io::write_atomic(&args.out, &json)?;
    let n_vis = out
        .visible
        .iter()
        .filter(|v| v.last().copied().unwrap_or(false))
        .count();
    tracing::info!(
        "tracked {} points through {} frames ({} visible on the last); wrote {}",
        out.tracks.len(),
        frames.len(),
        n_vis,
        args.out.display()
    );
    Ok(())
}
