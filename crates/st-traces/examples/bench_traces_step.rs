//! Benchmark of one full Spatial Traces step (buffer push, tracking, selection, traces into
//! depth) on the real Bridge frames, at 640x480 and resized to 256x256, 900 grid points, b = 30,
//! streaming and window modes.
//!
//! ```sh
//! cargo run --release -p st-traces --example bench_traces_step -- [ROUNDS] [STEPS] [WINDOW_STEPS] [ONLY]
//! ```
//!
//! The video is played forwards and backwards (continuous motion) so the buffer is full for
//! every measured step; the first 30 steps fill it and are not measured. Each step's cost is
//! the calling thread's CPU time (one core). The configurations run interleaved, round after
//! round; for each step index the minimum over rounds is kept, and the table reports the mean
//! and the maximum of those minima over the measured steps. `ONLY` keeps the cases whose name
//! contains it (for example `256x256 Streaming`, to profile one case).
#![allow(clippy::unwrap_used, clippy::expect_used, reason = "benchmark binary")]

/// The allocator of the `stvla` binary (jemalloc keeping freed pages), so that a step costs
/// what it costs there.
#[global_allocator]
static GLOBAL: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

use std::path::Path;

use st_core::{io, DepthMap, Rgb8Image};
use st_testutil::cpu::thread_seconds;
use st_traces::{LkConfig, SpatialTraces, SpatialTracesConfig, TrackerMode};

fn load(dir: &Path) -> Vec<Rgb8Image> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    files.sort();
    files.iter().map(|p| io::load_rgb(p).unwrap()).collect()
}

fn resize(img: &Rgb8Image, w: usize, h: usize) -> Rgb8Image {
    let src = image::RgbImage::from_raw(img.width as u32, img.height as u32, img.data.clone())
        .expect("frame buffer");
    let dst = image::imageops::resize(
        &src,
        w as u32,
        h as u32,
        image::imageops::FilterType::Triangle,
    );
    Rgb8Image::from_raw(w, h, dst.into_raw()).expect("resized buffer")
}

/// Frames 0, 1, .., n-1, n-2, .., 1, 0, 1, .. for `len` steps.
fn ping_pong(n: usize, len: usize) -> Vec<usize> {
    let period = 2 * (n - 1);
    (0..len)
        .map(|i| {
            let k = i % period;
            if k < n {
                k
            } else {
                period - k
            }
        })
        .collect()
}

struct Case {
    name: String,
    frames: Vec<Rgb8Image>,
    mode: TrackerMode,
    steps: usize,
    /// `[measured step][round]` seconds.
    times: Vec<Vec<f64>>,
    traced: usize,
}

fn run_case(case: &mut Case) {
    let cfg = SpatialTracesConfig {
        buffer: 30,
        grid_size: 30,
        mode: case.mode,
        ..SpatialTracesConfig::default()
    };
    let mut p = SpatialTraces::new(cfg, LkConfig::default()).unwrap();
    let (w, h) = (case.frames[0].width, case.frames[0].height);
    let depth = DepthMap::filled(w, h, 1.0);
    let order = ping_pong(case.frames.len(), 30 + case.steps);
    case.traced = 0;
    for (i, &f) in order.iter().enumerate() {
        // Inputs are copied before the clock starts: the step owns its frame.
        let (rgb, d) = (case.frames[f].clone(), depth.clone());
        let t0 = thread_seconds();
        let out = p.step(rgb, d).unwrap();
        let dt = thread_seconds() - t0;
        if i >= 30 {
            case.times[i - 30].push(dt);
            if !out.traces.is_empty() {
                case.traced += 1;
            }
        }
    }
}

fn main() {
    let raw: Vec<String> = std::env::args().skip(1).collect();
    let args: Vec<usize> = raw.iter().take(3).map(|a| a.parse().unwrap()).collect();
    let only = raw.get(3).cloned().unwrap_or_default();
    let rounds = args.first().copied().unwrap_or(3);
    let steps = args.get(1).copied().unwrap_or(30);
    let window_steps = args.get(2).copied().unwrap_or(4);
    let dir = st_testutil::shared_data("bridge_videos/bridge_real_1")
        .expect("the Bridge frames in shared/data/bridge_videos/bridge_real_1");
    let full = load(&dir);
    let small: Vec<Rgb8Image> = full.iter().map(|f| resize(f, 256, 256)).collect();
    let mut cases = Vec::new();
    for (label, frames) in [("640x480", &full), ("256x256", &small)] {
        for (mode, n) in [
            (TrackerMode::Streaming, steps),
            (TrackerMode::Window, window_steps),
        ] {
            let name = format!("{label} {mode:?}");
            if !name.contains(&only) {
                continue;
            }
            cases.push(Case {
                name,
                frames: frames.clone(),
                mode,
                steps: n,
                times: vec![Vec::new(); n],
                traced: 0,
            });
        }
    }
    for r in 0..rounds {
        for c in &mut cases {
            run_case(c);
            eprintln!("round {r}: {} done", c.name);
        }
    }
    println!("| case (b = 30, 900 points) | measured steps | mean ms/step | max ms/step | steps with traces |");
    println!("|---|---|---|---|---|");
    for c in &cases {
        let mins: Vec<f64> = c
            .times
            .iter()
            .map(|t| t.iter().copied().fold(f64::INFINITY, f64::min))
            .collect();
        let mean = mins.iter().sum::<f64>() / mins.len() as f64;
        let max = mins.iter().copied().fold(0.0, f64::max);
        println!(
            "| {} | {} | {:.2} | {:.2} | {}/{} |",
            c.name,
            mins.len(),
            mean * 1e3,
            max * 1e3,
            c.traced,
            c.steps
        );
    }
}
