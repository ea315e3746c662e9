//! The renderer's scenery layer (table, sink, robot base drawn once per episode) gives the same
//! frames as drawing everything from scratch.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

mod common;

use st_sim::expert::{Expert, ExpertState, Params};
use st_sim::Task;

#[test]
fn cached_scenery_renders_the_same_frames() {
    let mut env = common::env(false);
    for task in Task::ALL {
        env.reset(task, 3, 0).unwrap();
        let s = env.state().unwrap();
        let mut expert = Expert::new(&ExpertState::from_privileged(&s), Params::for_task(task));
        for t in 0..24 {
            if t % 8 == 0 {
                let cached = env.render_frame().unwrap();
                let full = env.render_frame_uncached().unwrap();
                assert!(cached == full, "{} step {t}: frames differ", task.alias());
                assert!(cached.seg.contains(&1), "the robot is drawn");
            }
            let st = ExpertState::from_privileged(&env.state().unwrap());
            env.step(&expert.act(&st.tcp_target_base)).unwrap();
        }
    }
}
