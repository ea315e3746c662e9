//! The reactive expert's SR and GCS per task on canonical layouts, random layouts and from
//! perturbed starts (BENCHMARKS.md, "Reactive expert").
//!
//! `cargo run --release -p st-sim --example reactive_expert -- [EPISODES] [PERTURB_STEPS]`
//! (defaults 24 and 4); the assets come from `STVLA_ASSETS` or the bundled folder.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use st_sim::rollout::run_reactive_expert;
use st_sim::{AssetSource, Env, EnvConfig, LayoutSet, Task};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(Ok(24), |s| s.parse())?;
    let perturb: usize = args.get(2).map_or(Ok(4), |s| s.parse())?;
    let only: Option<Task> = args.get(3).map(|s| Task::parse(s)).transpose()?;
    for (label, layouts, k) in [
        ("canonical", LayoutSet::Canonical, 0),
        ("random:0", LayoutSet::Random { seed: 0 }, 0),
        ("canonical, perturbed", LayoutSet::Canonical, perturb),
        (
            "random:1, perturbed",
            LayoutSet::Random { seed: 1 },
            perturb,
        ),
    ] {
        let mut env = Env::new(EnvConfig {
            assets: AssetSource::default_source(),
            render: false,
            layouts,
            ..EnvConfig::default()
        })?;
        for task in Task::ALL {
            if only.is_some_and(|t| t != task) {
                continue;
            }
            let (mut sr, mut gcs, mut failed, mut first) = (0, 0, Vec::new(), 0);
            for ep in 0..n.min(layouts.episode_count()) {
                let rec = run_reactive_expert(&mut env, task, ep, 0, k, None)?;
                sr += usize::from(rec.score.success);
                first += rec
                    .steps
                    .iter()
                    .position(|s| s.flags.success)
                    .unwrap_or(rec.steps.len());
                gcs += usize::from(rec.score.grasped);
                if !rec.score.success {
                    let phases: Vec<&str> = rec.steps.iter().map(|s| s.phase.as_str()).collect();
                    failed.push((ep, phases.last().copied().unwrap_or("").to_string()));
                }
            }
            let m = n.min(layouts.episode_count());
            println!(
                "{label:22} {:9} SR {sr:3}/{m} GCS {gcs:3}/{m} mean first success step {:5.1} failed {failed:?}",
                task.alias(),
                first as f64 / m as f64
            );
        }
    }
    Ok(())
}
