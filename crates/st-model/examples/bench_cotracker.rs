//! CoTracker3 offline speed (see BENCHMARKS.md, `## CoTracker3`): one window of T frames of
//! 256x256, resized to the model resolution (384x512) as the upstream predictor does, a 30x30
//! grid of queries on frame 0 (900 points, no support grid, as the upstream reference run),
//! 6 refinements, with the fixture's formula weights (speed does not depend on the values).
//!
//! `cargo run --release -p st-model --example bench_cotracker -- 16 30` prints, per window
//! length, the CPU seconds and wall seconds of one run (minimum over `REPS`, default 1).

use st_testutil::cpu::process_seconds;
use std::time::Instant;

use st_core::{PointTracker, Rgb8Image};
use st_model::candle_core::Device;
use st_model::cotracker::{points_on_a_grid, CoTrackerTracker};
use st_model::models::cotracker3::{formula_weights, CoTracker3, CoTrackerConfig};

/// The `stvla` binary's allocator, so the benchmark measures what users run.
#[global_allocator]
static GLOBAL: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

/// A deterministic textured frame that drifts by one pixel per frame.
fn frame(t: usize, size: usize) -> Rgb8Image {
    let mut img = Rgb8Image::new(size, size);
    for y in 0..size {
        for x in 0..size {
            let (xs, ys) = (x + t, y + t / 2);
            let i = (y * size + x) * 3;
            img.data[i] = ((xs * 7 + ys * 3) % 256) as u8;
            img.data[i + 1] = (((xs / 8) ^ (ys / 8)) * 37 % 256) as u8;
            img.data[i + 2] = ((xs * ys / 5) % 256) as u8;
        }
    }
    img
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // The model's stage times are `debug` events: RUST_LOG=st_model::models::cotracker3=debug.
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let reps: usize = std::env::var("REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let lens: Vec<usize> = if args.is_empty() {
        vec![16, 30]
    } else {
        args.iter().map(|a| a.parse()).collect::<Result<_, _>>()?
    };
    let cfg = CoTrackerConfig::offline();
    let dev = Device::Cpu;
    let model = CoTracker3::from_tensors(&cfg, formula_weights(&cfg, &dev)?, &dev)?;
    let mut tracker = CoTrackerTracker::new(model).with_support_grid(0);
    let size = 256;
    // The traces' default grid: 30 x 30 points, CoTracker's margin.
    let queries = points_on_a_grid(30, size as f32, size as f32);
    for t in lens {
        let frames: Vec<Rgb8Image> = (0..t).map(|i| frame(i, size)).collect();
        let refs: Vec<&Rgb8Image> = frames.iter().collect();
        let mut best = (f64::INFINITY, f64::INFINITY);
        for _ in 0..reps {
            let (c0, w0) = (process_seconds(), Instant::now());
            let tracks = tracker.track(&refs, &queries)?;
            let (c, w) = (process_seconds() - c0, w0.elapsed().as_secs_f64());
            assert_eq!(tracks.len(), queries.len());
            best = (best.0.min(c), best.1.min(w));
        }
        println!(
            "cotracker3 window T={t} N={} iters=6 res=384x512: cpu {:.1} s, wall {:.1} s",
            queries.len(),
            best.0,
            best.1
        );
    }
    Ok(())
}
