//! The scripted experts solve every task from the 24 layouts (SR >= 0.9), and reruns are
//! bit-identical.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

mod common;

use st_sim::rollout::{run_expert, run_noisy_expert, run_reactive_expert};
use st_sim::{AssetSource, Env, EnvConfig, LayoutSet, Task};

#[test]
#[ignore = "slow (96 episodes): run with --ignored; measured SR per task is in BENCHMARKS.md"]
fn experts_reach_sr_090_on_every_task() {
    let mut env = common::env(false);
    let mut report = Vec::new();
    for task in Task::ALL {
        let (mut sr, mut gcs) = (0usize, 0usize);
        for ep in 0..24 {
            let rec = run_expert(&mut env, task, ep, 0, None).unwrap();
            sr += usize::from(rec.score.success);
            gcs += usize::from(rec.score.grasped);
        }
        eprintln!("{}: GCS {gcs}/24 SR {sr}/24", task.alias());
        report.push((task, sr, gcs));
    }
    for (task, sr, _) in &report {
        assert!(
            *sr as f64 / 24.0 >= 0.9,
            "{}: SR {sr}/24; all: {report:?}",
            task.alias()
        );
    }
}

#[test]
fn experts_solve_one_episode_of_every_task() {
    let mut env = common::env(false);
    for (task, ep) in [
        (Task::Spoon, 0),
        (Task::Carrot, 0),
        (Task::Stack, 0),
        (Task::Eggplant, 2),
    ] {
        let rec = run_expert(&mut env, task, ep, 0, None).unwrap();
        assert!(rec.score.grasped, "{} ep{ep}: never grasped", task.alias());
        assert!(rec.score.success, "{} ep{ep}: not solved", task.alias());
        // Grasped while lifting, released on the target: the reference's timing.
        let g = rec.score.first_grasp_step.unwrap();
        assert!(
            (7..=16).contains(&g),
            "{} ep{ep}: first grasp at step {g}",
            task.alias()
        );
    }
}

#[test]
fn same_episode_and_seed_are_bit_identical() {
    let mut env = common::env(true);
    let a = run_expert(&mut env, Task::Carrot, 5, 7, None).unwrap();
    let o1 = env.render_frame().unwrap();
    let b = run_expert(&mut env, Task::Carrot, 5, 7, None).unwrap();
    let o2 = env.render_frame().unwrap();
    assert_eq!(a.steps, b.steps);
    assert_eq!(o1, o2);
}

#[test]
fn noisy_expert_perturbs_the_sent_actions_and_labels_the_clean_ones() {
    let mut env = common::env(false);
    let clean = run_expert(&mut env, Task::Carrot, 1, 0, None).unwrap();
    let zero = run_noisy_expert(&mut env, Task::Carrot, 1, 0, 0.0, None).unwrap();
    for (c, z) in clean.steps.iter().zip(&zero.steps) {
        assert_eq!(c.action, z.action);
        assert_eq!(z.label, Some(c.action));
    }
    let mut seen = Vec::new();
    let mut cb = |_: &st_sim::Observation, r: &st_sim::rollout::StepRecord| {
        seen.push(r.label);
        Ok(())
    };
    let a = run_noisy_expert(&mut env, Task::Carrot, 1, 3, 0.004, Some(&mut cb)).unwrap();
    assert_eq!(
        seen.len(),
        a.steps.len() + 1,
        "the initial record and every step"
    );
    assert_eq!(seen[0], None);
    let mut moved = 0;
    for (s, l) in a.steps.iter().zip(&seen[1..]) {
        let label = s.label.unwrap();
        assert_eq!(Some(label), *l, "the callback saw the stored label");
        assert_eq!(
            s.action[3..],
            label[3..],
            "rotation and gripper are not perturbed"
        );
        let d: f32 = (0..3).map(|k| (s.action[k] - label[k]).abs()).sum();
        assert!(d < 0.1, "step {}: noise {d} m", s.t);
        moved += usize::from(d > 1e-4);
    }
    assert!(moved > a.steps.len() / 2, "only {moved} steps perturbed");
    // The expert corrects the drift: still solved, and the same seed gives the same episode.
    assert!(a.score.success, "noisy carrot episode 1 not solved");
    let b = run_noisy_expert(&mut env, Task::Carrot, 1, 3, 0.004, None).unwrap();
    assert_eq!(a.steps, b.steps);
    let c = run_noisy_expert(&mut env, Task::Carrot, 1, 4, 0.004, None).unwrap();
    assert_ne!(a.steps, c.steps, "another seed, other noise");
    assert!(run_noisy_expert(&mut env, Task::Carrot, 1, 0, -1.0, None).is_err());
}

/// An env on the primitive scenes (no assets folder).
fn primitives(width: usize, height: usize, render: bool) -> Env {
    Env::new(EnvConfig {
        assets: AssetSource::Primitives,
        width,
        height,
        render,
        layouts: LayoutSet::Canonical,
    })
    .unwrap()
}

#[test]
fn primitive_scene_runs_without_assets() {
    let mut env = primitives(160, 120, true);
    let obs = env.reset(Task::Stack, 0, 0).unwrap();
    assert_eq!(obs.rgb.width, 160);
    assert!(obs.seg.contains(&2) && obs.seg.contains(&1));
    let rec = run_expert(&mut env, Task::Stack, 0, 0, None).unwrap();
    assert_eq!(rec.steps.len(), 60);
}

#[test]
fn settle_trace_follows_the_reset() {
    let mut env = primitives(64, 48, false);
    let trace = env.settle_trace(Task::Eggplant, 3).unwrap();
    assert!(
        [250, 1000].contains(&trace.steps.len()),
        "{} steps",
        trace.steps.len()
    );
    env.reset(Task::Eggplant, 3, 0).unwrap();
    let state = env.state().unwrap();
    let last = &trace.steps[trace.steps.len() - 1];
    assert_eq!(
        last.pose, state.source_settled,
        "the trace ends where reset leaves the source"
    );
    assert_ne!(
        trace.unlock, last.pose,
        "the source still moves after the unlock"
    );
    assert!(env.settle_trace(Task::Eggplant, 24).is_err());
}

#[test]
fn bad_input_is_a_clear_error() {
    let mut env = primitives(64, 48, false);
    assert!(env
        .reset(Task::Spoon, 24, 0)
        .unwrap_err()
        .to_string()
        .contains("24"));
    env.reset(Task::Spoon, 0, 0).unwrap();
    let bad = st_core::Action::from_array([f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    assert!(env
        .step(&bad)
        .unwrap_err()
        .to_string()
        .contains("non-finite"));
    let dir = tempfile::tempdir().unwrap();
    let err = Env::new(EnvConfig {
        assets: AssetSource::Folder(dir.path().to_path_buf()),
        width: 64,
        height: 48,
        render: false,
        layouts: LayoutSet::Canonical,
    })
    .err()
    .unwrap()
    .to_string();
    assert!(err.contains("wx250s.urdf"), "{err}");
}

/// An env on the real assets with the given layouts.
fn real_env(layouts: LayoutSet) -> Env {
    Env::new(EnvConfig {
        assets: AssetSource::Folder(common::assets()),
        width: 64,
        height: 48,
        render: false,
        layouts,
    })
    .unwrap()
}

#[test]
fn reactive_expert_solves_canonical_random_and_perturbed_episodes() {
    // Six episodes per condition and task here, 24 per task in all, of which at least 23 must
    // succeed (SR >= 0.95; the example `reactive_expert` measures 24 per condition,
    // BENCHMARKS.md "Reactive expert").
    let conditions = [
        ("canonical", LayoutSet::Canonical, 0),
        ("random:0", LayoutSet::Random { seed: 0 }, 0),
        ("canonical perturbed", LayoutSet::Canonical, 4),
        ("random:1 perturbed", LayoutSet::Random { seed: 1 }, 4),
    ];
    let mut failed: Vec<(Task, String)> = Vec::new();
    for (name, layouts, perturb) in conditions {
        let mut env = real_env(layouts);
        for task in Task::ALL {
            for ep in 0..6 {
                let rec = run_reactive_expert(&mut env, task, ep, 0, perturb, None).unwrap();
                if !rec.score.success {
                    failed.push((task, format!("{name} {ep}")));
                }
                if perturb > 0 {
                    assert!(rec.steps[..perturb].iter().all(|s| s.phase == "perturb"));
                    assert_ne!(rec.steps[0].label, Some(rec.steps[0].action));
                }
            }
        }
    }
    for task in Task::ALL {
        let n = failed.iter().filter(|(t, _)| *t == task).count();
        assert!(n <= 1, "{}: {n} of 24 not solved: {failed:?}", task.alias());
    }
}

#[test]
fn reactive_expert_is_bit_identical_and_labels_every_step() {
    let mut env = primitives(64, 48, false);
    let a = run_reactive_expert(&mut env, Task::Carrot, 2, 5, 3, None).unwrap();
    let b = run_reactive_expert(&mut env, Task::Carrot, 2, 5, 3, None).unwrap();
    let c = run_reactive_expert(&mut env, Task::Carrot, 2, 6, 3, None).unwrap();
    assert_eq!(a.steps, b.steps);
    assert_ne!(a.steps, c.steps, "another seed, other perturbations");
    assert!(a.steps.iter().all(|s| s.label.is_some()));
    // After the perturbation the sent action is the label.
    assert!(a.steps[3..].iter().all(|s| s.label == Some(s.action)));
}

#[test]
fn random_layouts_settle_on_the_table_and_differ_from_canonical() {
    let mut rnd = real_env(LayoutSet::Random { seed: 11 });
    let mut canon = real_env(LayoutSet::Canonical);
    for task in Task::ALL {
        canon.reset(task, 0, 0).unwrap();
        let c0 = canon.state().unwrap();
        for ep in [0, 1, 1000] {
            // reset checks that both objects settle near their drop points, above the table.
            rnd.reset(task, ep, 0).unwrap();
            let s = rnd.state().unwrap();
            for (name, p, c) in [
                ("source", s.source_settled, c0.source_settled),
                ("target", s.target_settled, c0.target_settled),
            ] {
                let z = p.translation.vector.z;
                let zc = c.translation.vector.z;
                assert!(
                    (z - zc).abs() < 0.03,
                    "{} {ep} {name}: rests at z {z}, canonical {zc}",
                    task.alias()
                );
            }
            assert!(
                (s.source_settled.translation.vector - c0.source_settled.translation.vector).norm()
                    > 1e-4
            );
        }
    }
    // Episode ids past the set's size are an error, not a panic.
    let err = rnd
        .reset(Task::Spoon, st_sim::layouts::MAX_RANDOM_EPISODES, 0)
        .unwrap_err()
        .to_string();
    assert!(err.contains("out of range"), "{err}");
}
