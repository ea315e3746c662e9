//! Our settle of an episode's source object after the unlock, step by step, in the format of
//! `tools/physx/settle.py`'s trace, with the unlock pose as the `"unlock"` argument that makes
//! PhysX start from the same place:
//!
//! ```text
//! cargo run --release -p st-sim --example settle_trace -- eggplant 2 10 > ours.txt
//! /tmp/sapenv/bin/python tools/physx/settle.py "$(head -1 ours.txt)" 2 > physx.txt
//! ```
//!
//! Arguments: task (short or SimplerEnv name), episode id, every how many steps to print
//! (default 10). Assets as everywhere: `STVLA_ASSETS`, else the bundled `assets/simpler_bridge`.

use std::error::Error;

use st_sim::diagnostics::SettleSample;
use st_sim::math::V3;
use st_sim::{AssetSource, Env, EnvConfig, Task};

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(task), Some(episode)) = (args.first(), args.get(1)) else {
        return Err("usage: settle_trace TASK EPISODE [EVERY]".into());
    };
    let task = Task::parse(task)?;
    let episode: usize = episode.parse()?;
    let every: usize = args.get(2).map_or(Ok(10), |s| s.parse())?;
    let mut env = Env::new(EnvConfig {
        assets: AssetSource::default_source(),
        render: false,
        ..EnvConfig::default()
    })?;
    let trace = env.settle_trace(task, episode)?;
    let (p, q) = (trace.unlock.translation.vector, trace.unlock.rotation);
    println!(
        "{{\"task\": \"{}\", \"trace\": {every}, \"unlock\": [{:.7}, {:.7}, {:.7}, {:.7}, {:.7}, {:.7}, {:.7}]}}",
        task.alias(),
        p.x,
        p.y,
        p.z,
        q.w,
        q.i,
        q.j,
        q.k
    );
    // settle.py prints the pose before step k: the unlock, then ours after each step.
    let start = SettleSample {
        pose: trace.unlock,
        angvel: V3::zeros(),
    };
    let states = std::iter::once(&start).chain(&trace.steps);
    for (k, SettleSample { pose, angvel: w }) in states.enumerate().step_by(every.max(1)) {
        let (r, pi, y) = pose.rotation.euler_angles();
        let t = pose.translation.vector * 1e3;
        println!(
            "t {k:3} p [{:.1} {:.1} {:.1}] rpy [{:.2} {:.2} {:.2}] w [{:.3} {:.3} {:.3}]",
            t.x,
            t.y,
            t.z,
            r.to_degrees(),
            pi.to_degrees(),
            y.to_degrees(),
            w.x,
            w.y,
            w.z
        );
    }
    Ok(())
}
