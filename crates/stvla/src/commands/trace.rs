//! `stvla trace`: the Spatial Traces pipeline over a folder of frames (or the built-in demo),
//! writing per-step pictures, traced depth maps, traces as JSON and a contact sheet.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::Serialize;
use st_core::json::write_json;
use st_core::{io, DepthMap, Rgb8Image};
use st_traces::depth_render::robust_nearest_depth;
use st_traces::rgb_render::colorize_depth;
use st_traces::{
    demo_sequence, draw_traces_rgb, ActivitySpan, DemoConfig, DepthRenderConfig, DepthVariant,
    LkConfig, NoTrace, RgbRenderConfig, SelectConfig, SpatialTraces, SpatialTracesConfig,
    StepOutput, TrackerMode,
};

/// Arguments of `stvla trace`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Without --depth, a stand-in depth is used for every frame: a flat \
table plane tilted away from the camera, 0.8 m at the bottom row to 1.2 m at the top row \
(so traces drawn with variant C, at the nearest depth, show against it).\n\n\
Outputs under --out: rgb/NNNN.png (frame with traces and arrow heads), depth_vis/NNNN.png \
(colour-mapped traced depth, red = near), depth_mm/NNNN.png (traced depth, 16-bit PNG in mm), \
traces/NNNN.json, contact_sheet.png, summary.json; with --demo also input/frames and \
input/depth (the generated sequence, usable with --frames/--depth)."
)]
pub struct Args {
    /// Folder of PNG/JPEG frames, taken in file-name order.
    #[arg(
        long,
        value_name = "DIR",
        required_unless_present = "demo",
        conflicts_with = "demo"
    )]
    pub frames: Option<PathBuf>,
    /// Folder of depth maps (16-bit PNG, millimetres, 0 = invalid), one per frame in name order.
    /// Absent: a stand-in tilted table plane (see below).
    #[arg(long, value_name = "DIR", conflicts_with = "demo")]
    pub depth: Option<PathBuf>,
    /// Run on a generated sequence (a textured block sliding over a textured table, with its
    /// exact depth) instead of --frames.
    #[arg(long)]
    pub demo: bool,
    /// Demo frame size (square), pixels (16 to 4096).
    #[arg(long, default_value_t = 256, value_name = "PX",
          value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(16..=4096))]
    pub demo_size: usize,
    /// Demo length, frames (2 to 1000).
    #[arg(long, default_value_t = 40, value_name = "N",
          value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(2..=1000))]
    pub demo_frames: usize,
    /// Output folder.
    #[arg(long, default_value = "out/trace", value_name = "DIR")]
    pub out: PathBuf,
    /// Observation buffer length b (paper: 30; ablations 7, 15).
    #[arg(long, default_value_t = 30)]
    pub buffer: usize,
    /// Trace-to-depth variant: a (own frame's depth), b (previous depth), c (nearest depth).
    #[arg(long, default_value = "c")]
    pub variant: DepthVariant,
    /// Tracker mode: streaming (one frame per step) or window (re-track the buffer each step);
    /// CoTracker3 always runs in window mode.
    #[arg(long, default_value = "streaming")]
    pub tracker_mode: TrackerMode,
    /// Which tracker (Lucas–Kanade or CoTracker3).
    #[command(flatten)]
    pub tracker: super::tracker::TrackerArgs,
    /// Query grid points per side (30 = 900 points).
    #[arg(long, default_value_t = 30)]
    pub grid_size: usize,
    /// Traces per step, K.
    #[arg(long, default_value_t = 5)]
    pub num_traces: usize,
    /// Positions per drawn trace: the latest N (TraceVLA's overlay: 10); by default every
    /// buffered position.
    #[arg(long)]
    pub window: Option<usize>,
    /// The fewest positions a trace may have (a point followed for fewer frames is dropped).
    #[arg(long, default_value_t = 10)]
    pub min_positions: usize,
    /// Steps without traces at the start.
    #[arg(long, default_value_t = 5)]
    pub warmup: usize,
    /// Active-track threshold: mean per-step L1 displacement, pixels.
    #[arg(long, default_value_t = 1.0)]
    pub active_threshold: f32,
    /// Measure activity over the drawn positions (window) or the whole buffer (TraceVLA).
    #[arg(long, default_value = "window", value_parser = parse_span)]
    pub activity_span: ActivitySpan,
    /// Seed of the trace sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Line width of traces in depth and RGB, pixels.
    #[arg(long, default_value_t = 2.0)]
    pub line_width: f32,
    /// Variant C: percentile of the valid current depths taken as the nearest depth.
    #[arg(long, default_value_t = 1.0)]
    pub percentile: f32,
    /// Lucas-Kanade window side, pixels.
    #[arg(long, default_value_t = 21)]
    pub lk_window: usize,
    /// Lucas-Kanade pyramid levels above the full image.
    #[arg(long, default_value_t = 3)]
    pub lk_levels: usize,
    /// Contact sheet thumbnails per row.
    #[arg(long, default_value_t = 6)]
    pub sheet_columns: usize,
}

fn parse_span(s: &str) -> Result<ActivitySpan, String> {
    match s {
        "window" => Ok(ActivitySpan::Window),
        "buffer" => Ok(ActivitySpan::Buffer),
        _ => Err(format!("expected window or buffer, got {s:?}")),
    }
}

/// Where the frames come from.
enum Source {
    Files {
        frames: Vec<PathBuf>,
        depth: Option<Vec<PathBuf>>,
    },
    Demo(Vec<st_traces::DemoFrame>),
}

impl Source {
    fn len(&self) -> usize {
        match self {
            Self::Files { frames, .. } => frames.len(),
            Self::Demo(f) => f.len(),
        }
    }

    fn name(&self, i: usize) -> String {
        match self {
            Self::Files { frames, .. } => frames[i]
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
            Self::Demo(_) => format!("demo {i:04}"),
        }
    }

    /// Frame `i` and its depth; `size` is the first frame's size, checked for later ones.
    fn load(&self, i: usize, size: Option<(usize, usize)>) -> Result<(Rgb8Image, DepthMap)> {
        match self {
            Self::Demo(f) => Ok((f[i].rgb.clone(), f[i].depth.clone())),
            Self::Files { frames, depth } => {
                let path = &frames[i];
                let rgb = io::load_rgb(path)?;
                if let Some((w, h)) = size {
                    if (rgb.width, rgb.height) != (w, h) {
                        bail!(
                            "{}: frame is {}x{}, expected {w}x{h} (the size of {})",
                            path.display(),
                            rgb.width,
                            rgb.height,
                            frames[0].display()
                        );
                    }
                }
                let d = match depth {
                    Some(ds) => {
                        let dp = &ds[i];
                        let d = io::load_depth_mm(dp)?;
                        if (d.width, d.height) != (rgb.width, rgb.height) {
                            bail!(
                                "{}: depth map is {}x{}, expected {}x{} (the size of frame {})",
                                dp.display(),
                                d.width,
                                d.height,
                                rgb.width,
                                rgb.height,
                                path.display()
                            );
                        }
                        d
                    }
                    None => standin_depth(rgb.width, rgb.height),
                };
                Ok((rgb, d))
            }
        }
    }
}

/// The stand-in depth without `--depth`: a table plane, 0.8 m at the bottom row to 1.2 m at
/// the top row.
fn standin_depth(w: usize, h: usize) -> DepthMap {
    let mut d = DepthMap::filled(w, h, 1.0);
    let denom = (h.max(2) - 1) as f32;
    for y in 0..h {
        let v = 1.2 - 0.4 * (y as f32 / denom);
        for x in 0..w {
            d.set(x, y, v);
        }
    }
    d
}

/// PNG/JPEG files of `dir`, sorted by name; an error naming `dir` when unreadable or empty.
fn list_images(dir: &Path, what: &str, exts: &[&str]) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot read the {what} folder", dir.display()))?;
    let mut files = Vec::new();
    for e in entries {
        let e = e.with_context(|| format!("{}: cannot list the {what} folder", dir.display()))?;
        let p = e.path();
        let ok = p.is_file()
            && p.extension()
                .and_then(|x| x.to_str())
                .is_some_and(|x| exts.contains(&x.to_ascii_lowercase().as_str()));
        if ok {
            files.push(p);
        }
    }
    files.sort();
    if files.is_empty() {
        bail!(
            "{}: no {what} found (expected files ending in {})",
            dir.display(),
            exts.iter()
                .map(|x| format!(".{x}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(files)
}

#[derive(Serialize)]
struct TraceJson<'a> {
    track: usize,
    /// Episode frame index of each position.
    frames: Vec<usize>,
    points: &'a [[f32; 2]],
    mean_displacement: f32,
}

#[derive(Serialize)]
struct StepJson<'a> {
    step: usize,
    frame: String,
    variant: DepthVariant,
    buffer_start: usize,
    num_tracks: usize,
    eligible: usize,
    active: usize,
    no_trace: Option<NoTrace>,
    nearest_depth_m: Option<f32>,
    traces: Vec<TraceJson<'a>>,
}

#[derive(Serialize)]
struct SummaryJson<'a> {
    source: String,
    steps: usize,
    steps_with_traces: usize,
    width: usize,
    height: usize,
    config: &'a SpatialTracesConfig,
    depth: &'a str,
    contact_sheet: String,
}

/// Runs `stvla trace`.
pub fn run(args: Args) -> Result<()> {
    let source = if args.demo {
        let cfg = DemoConfig {
            width: args.demo_size,
            height: args.demo_size,
            frames: args.demo_frames,
            ..DemoConfig::default()
        };
        Source::Demo(demo_sequence(&cfg)?)
    } else {
        let Some(dir) = &args.frames else {
            bail!("give --frames DIR or --demo");
        };
        let frames = list_images(dir, "frames", &["png", "jpg", "jpeg"])?;
        let depth = match &args.depth {
            Some(ddir) => {
                let d = list_images(ddir, "depth maps", &["png"])?;
                if d.len() != frames.len() {
                    bail!(
                        "{}: {} depth maps, expected {} (one per frame in {})",
                        ddir.display(),
                        d.len(),
                        frames.len(),
                        dir.display()
                    );
                }
                Some(d)
            }
            None => None,
        };
        Source::Files { frames, depth }
    };
    let cfg = SpatialTracesConfig {
        buffer: args.buffer,
        grid_size: args.grid_size,
        grid_margin: None,
        mode: args.tracker_mode,
        select: SelectConfig {
            num_traces: args.num_traces,
            window: args.window,
            min_positions: args.min_positions,
            active_threshold: args.active_threshold,
            warmup_steps: args.warmup,
            activity_span: args.activity_span,
            seed: args.seed,
        },
        depth: DepthRenderConfig {
            variant: args.variant,
            line_width: args.line_width,
            nearest_percentile: args.percentile,
        },
    };
    let lk = LkConfig {
        window: args.lk_window,
        levels: args.lk_levels,
        ..LkConfig::default()
    };
    lk.validate()?;
    let rgb_cfg = RgbRenderConfig {
        line_width: args.line_width,
        ..RgbRenderConfig::default()
    };
    let mut pipeline = match args.tracker.cotracker()? {
        Some(t) => SpatialTraces::with_tracker(cfg.clone(), Box::new(t))?,
        None => SpatialTraces::new(cfg.clone(), lk)?,
    };
    let out = &args.out;
    for sub in ["rgb", "depth_vis", "depth_mm", "traces"] {
        std::fs::create_dir_all(out.join(sub)).with_context(|| {
            format!(
                "{}: cannot create the output folder",
                out.join(sub).display()
            )
        })?;
    }
    if let Source::Demo(frames) = &source {
        write_demo_inputs(out, frames)?;
    }
    let n = source.len();
    let bar = st_core::progress::bar(Some(n as u64), "steps", true);
    let mut sheet = st_traces::ContactSheet::new(args.sheet_columns.max(1));
    let mut size = None;
    let mut range = (0.0f32, 1.0f32);
    let mut with_traces = 0;
    for i in 0..n {
        let (rgb, depth) = source.load(i, size)?;
        if size.is_none() {
            size = Some((rgb.width, rgb.height));
            range = depth_range(&depth);
        }
        let shown = rgb.clone();
        let step = pipeline
            .step(rgb, depth)
            .with_context(|| format!("step {i} ({})", source.name(i)))?;
        if !step.traces.is_empty() {
            with_traces += 1;
        }
        let traced_rgb = draw_traces_rgb(&shown, &step.traces, &rgb_cfg)?;
        let vis = colorize_depth(&step.traced_depth, range.0, range.1);
        let stem = format!("{i:04}");
        io::save_rgb_png(&out.join("rgb").join(format!("{stem}.png")), &traced_rgb)?;
        io::save_rgb_png(&out.join("depth_vis").join(format!("{stem}.png")), &vis)?;
        io::save_depth_mm(
            &out.join("depth_mm").join(format!("{stem}.png")),
            &step.traced_depth,
        )?;
        write_json(
            &out.join("traces").join(format!("{stem}.json")),
            &step_json(&step, source.name(i), cfg.depth.variant),
        )?;
        sheet.add(&traced_rgb, &vis);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let sheet_path = out.join("contact_sheet.png");
    io::save_rgb_png(&sheet_path, &sheet.finish())?;
    let (width, height) = size.unwrap_or((0, 0));
    let source_name = match (&source, &args.frames) {
        (Source::Demo(_), _) => "demo".to_string(),
        (_, Some(d)) => d.display().to_string(),
        (_, None) => String::new(),
    };
    let depth_desc = if args.demo {
        "demo (exact)"
    } else if args.depth.is_some() {
        "files (16-bit PNG, mm)"
    } else {
        "stand-in table plane 0.8..1.2 m"
    };
    write_json(
        &out.join("summary.json"),
        &SummaryJson {
            source: source_name,
            steps: n,
            steps_with_traces: with_traces,
            width,
            height,
            config: &cfg,
            depth: depth_desc,
            contact_sheet: sheet_path.display().to_string(),
        },
    )?;
    println!(
        "stvla trace: {n} steps ({with_traces} with traces), {width}x{height}, variant {:?}, \
         buffer {}, {:?} tracker",
        cfg.depth.variant, cfg.buffer, cfg.mode
    );
    println!(
        "  per-step outputs: {}/{{rgb,depth_vis,depth_mm,traces}}/",
        out.display()
    );
    println!("  contact sheet:    {}", sheet_path.display());
    println!("  summary:          {}", out.join("summary.json").display());
    Ok(())
}

fn step_json(step: &StepOutput, frame: String, variant: DepthVariant) -> StepJson<'_> {
    StepJson {
        step: step.step,
        frame,
        variant,
        buffer_start: step.buffer_start,
        num_tracks: step.num_tracks,
        eligible: step.eligible,
        active: step.active,
        no_trace: step.no_trace,
        nearest_depth_m: step.nearest_depth,
        traces: step
            .traces
            .iter()
            .map(|t| TraceJson {
                track: t.track,
                frames: (0..t.points.len())
                    .map(|k| step.buffer_start + t.first_frame + k)
                    .collect(),
                points: &t.points,
                mean_displacement: t.mean_displacement,
            })
            .collect(),
    }
}

fn write_demo_inputs(out: &Path, frames: &[st_traces::DemoFrame]) -> Result<()> {
    let (fdir, ddir) = (out.join("input/frames"), out.join("input/depth"));
    for d in [&fdir, &ddir] {
        std::fs::create_dir_all(d)
            .with_context(|| format!("{}: cannot create the output folder", d.display()))?;
    }
    for (i, f) in frames.iter().enumerate() {
        io::save_rgb_png(&fdir.join(format!("{i:04}.png")), &f.rgb)?;
        io::save_depth_mm(&ddir.join(format!("{i:04}.png")), &f.depth)?;
    }
    Ok(())
}

/// The colour range of the depth view: the 1st and 99th percentiles of the first depth map.
fn depth_range(d: &DepthMap) -> (f32, f32) {
    match (robust_nearest_depth(d, 1.0), robust_nearest_depth(d, 99.0)) {
        (Some(a), Some(b)) if b - a > 1e-3 => (a - 0.05 * (b - a), b),
        (Some(a), _) => (a - 0.5, a + 0.5),
        _ => (0.0, 1.0),
    }
}
