//! Benchmark: CPU time of one control step (100 physics substeps + a 640x480 RGB-D-seg render),
//! and of its parts, and of a reset (drop and settle, no render), minimum over N runs, on the
//! real assets when they exist.
//!
//! `cargo run --release -p st-sim --example bench_sim_step -- [N]`
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use st_testutil::cpu::thread_seconds;

use st_sim::rollout::run_expert;
use st_sim::{Env, EnvConfig, Task};

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let cfg = EnvConfig::default();
    println!("{}", cfg.assets.describe());
    let mut env = Env::new(cfg).unwrap();
    for task in Task::ALL {
        let mut best_step = f64::INFINITY;
        let mut best_physics = f64::INFINITY;
        let mut best_render = f64::INFINITY;
        let mut best_reset = f64::INFINITY;
        for rep in 0..n {
            env.set_render(false);
            let _ = run_expert(&mut env, task, rep % 24, 0, None).unwrap();
            // physics only: 20 expert-like steps without rendering
            let t0 = thread_seconds();
            env.reset(task, rep % 24, 0).unwrap();
            best_reset = best_reset.min(thread_seconds() - t0);
            let a = st_core::Action::from_array([0.005, 0.0, -0.005, 0.0, 0.0, 0.02, 1.0]);
            let t0 = thread_seconds();
            for _ in 0..10 {
                env.step(&a).unwrap();
            }
            best_physics = best_physics.min((thread_seconds() - t0) / 10.0);
            let t0 = thread_seconds();
            for _ in 0..10 {
                let _ = env.render_frame().unwrap();
            }
            best_render = best_render.min((thread_seconds() - t0) / 10.0);
            env.set_render(true);
            let t0 = thread_seconds();
            for _ in 0..10 {
                env.step(&a).unwrap();
            }
            best_step = best_step.min((thread_seconds() - t0) / 10.0);
        }
        println!(
            "{:9} step {:6.2} ms  (physics+control {:6.2} ms, render {:6.2} ms)  SimplerEnv 180 ms -> {:5.1}x  reset {:6.1} ms",
            task.alias(),
            best_step * 1e3,
            best_physics * 1e3,
            best_render * 1e3,
            0.18 / best_step,
            best_reset * 1e3
        );
    }
}
