//! Benchmark of the Lucas–Kanade tracker on a folder of frames, reporting thread CPU time.
//!
//! ```text
//! cargo run --release -p st-traces --example bench_lk -- --frames DIR \
//!     [--mode window|streaming] [--checks] [--grid 30] [--buffer 30] [--reps 5] [--tracks-out T.json]
//!     [--fb PX] [--ncc R] [--window W] [--levels L]
//! ```
//! `window`: one `LucasKanade::track` over the whole folder from its first frame. `streaming`:
//! one `StreamingLk::push` per frame. `--checks` keeps the forward–backward and appearance
//! checks of `LkConfig::default()`; without it both are off, as in OpenCV. `--fb`, `--ncc`,
//! `--window` and `--levels` then override single parameters (for parameter sweeps). Prints one JSON line:
//! the minimum over `--reps` of the CPU time of the run and per frame step, and every run's time.
//! `tools/bench/lk_opencv.py` runs this alternately with OpenCV and compares.

use st_testutil::cpu::thread_seconds;
use std::path::PathBuf;

use st_core::{io, Rgb8Image};
use st_traces::{GridConfig, LkConfig, LucasKanade, PointTracker, StreamingLk};

struct Opts {
    frames: PathBuf,
    mode: String,
    checks: bool,
    grid: usize,
    buffer: usize,
    reps: usize,
    tracks_out: Option<PathBuf>,
    fb: Option<f32>,
    ncc: Option<f32>,
    window: Option<usize>,
    levels: Option<usize>,
}

fn parse() -> Result<Opts, String> {
    let mut o = Opts {
        frames: PathBuf::new(),
        mode: "window".into(),
        checks: false,
        grid: 30,
        buffer: 30,
        reps: 5,
        tracks_out: None,
        fb: None,
        ncc: None,
        window: None,
        levels: None,
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut val = || args.next().ok_or(format!("{a}: expected a value"));
        match a.as_str() {
            "--frames" => o.frames = PathBuf::from(val()?),
            "--mode" => o.mode = val()?,
            "--checks" => o.checks = true,
            "--grid" => o.grid = val()?.parse().map_err(|e| format!("--grid: {e}"))?,
            "--buffer" => o.buffer = val()?.parse().map_err(|e| format!("--buffer: {e}"))?,
            "--reps" => o.reps = val()?.parse().map_err(|e| format!("--reps: {e}"))?,
            "--tracks-out" => o.tracks_out = Some(PathBuf::from(val()?)),
            "--fb" => o.fb = Some(val()?.parse().map_err(|e| format!("--fb: {e}"))?),
            "--ncc" => o.ncc = Some(val()?.parse().map_err(|e| format!("--ncc: {e}"))?),
            "--window" => o.window = Some(val()?.parse().map_err(|e| format!("--window: {e}"))?),
            "--levels" => o.levels = Some(val()?.parse().map_err(|e| format!("--levels: {e}"))?),
            _ => return Err(format!("unknown argument {a}")),
        }
    }
    if o.frames.as_os_str().is_empty() {
        return Err("--frames DIR is required".into());
    }
    Ok(o)
}

fn load(dir: &PathBuf) -> Result<Vec<Rgb8Image>, String> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "png" || x == "jpg"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(format!("{}: no PNG/JPEG frames", dir.display()));
    }
    files
        .iter()
        .map(|f| io::load_rgb(f).map_err(|e| e.to_string()))
        .collect()
}

fn run() -> Result<(), String> {
    let o = parse()?;
    let frames = load(&o.frames)?;
    let refs: Vec<&Rgb8Image> = frames.iter().collect();
    let mut cfg = if o.checks {
        LkConfig::default()
    } else {
        LkConfig {
            fb_threshold: 0.0,
            min_ncc: -1.0,
            ..LkConfig::default()
        }
    };
    cfg.fb_threshold = o.fb.unwrap_or(cfg.fb_threshold);
    cfg.min_ncc = o.ncc.unwrap_or(cfg.min_ncc);
    cfg.window = o.window.unwrap_or(cfg.window);
    cfg.levels = o.levels.unwrap_or(cfg.levels);
    let grid = GridConfig {
        size: o.grid,
        margin: None,
    };
    let (w, h) = (frames[0].width, frames[0].height);
    let queries = st_traces::grid_queries(w, h, &grid);
    let mut times = Vec::new();
    let mut step_max = 0.0f64;
    let mut tracks = None;
    for _ in 0..o.reps.max(1) {
        match o.mode.as_str() {
            "window" => {
                let mut lk = LucasKanade::new(cfg);
                let t0 = thread_seconds();
                let tr = lk.track(&refs, &queries).map_err(|e| e.to_string())?;
                times.push(thread_seconds() - t0);
                tracks = Some(tr);
            }
            "streaming" => {
                let mut s = StreamingLk::new(cfg, grid, o.buffer);
                s.push(&frames[0]).map_err(|e| e.to_string())?;
                let mut total = 0.0;
                for f in &frames[1..] {
                    let t0 = thread_seconds();
                    s.push(f).map_err(|e| e.to_string())?;
                    let dt = thread_seconds() - t0;
                    step_max = step_max.max(dt);
                    total += dt;
                }
                times.push(total);
                tracks = Some(s.tracks());
            }
            m => return Err(format!("--mode: expected window or streaming, got {m}")),
        }
    }
    let steps = frames.len() - 1;
    let min = times.iter().copied().fold(f64::INFINITY, f64::min);
    if let (Some(path), Some(tr)) = (&o.tracks_out, &tracks) {
        let json = serde_json::json!({"tracks": tr.points, "visible": tr.visible});
        io::write_atomic(path, json.to_string().as_bytes()).map_err(|e| e.to_string())?;
    }
    println!(
        "{}",
        serde_json::json!({
            "mode": o.mode, "checks": o.checks, "fb": cfg.fb_threshold, "ncc": cfg.min_ncc,
            "window": cfg.window, "levels": cfg.levels, "width": w, "height": h,
            "points": queries.len(), "steps": steps, "cpu_s_min": min,
            "cpu_s_per_step_min": min / steps.max(1) as f64,
            "streaming_step_max_s": step_max, "cpu_s_all": times,
        })
    );
    Ok(())
}

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bench_lk: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
