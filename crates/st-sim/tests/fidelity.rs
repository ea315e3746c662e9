//! Fidelity against the real SimplerEnv (`shared/data/simpler_reference`): first-frame masks and
//! depth, and open-loop replay of the reference rollouts.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    missing_docs,
    clippy::needless_range_loop
)]

mod common;

use st_sim::rollout::{load_actions, replay};
use st_sim::Task;

/// IoU of label `l` and the median |depth error| on the reference's mask.
pub fn compare(obs: &st_sim::Observation, dir: &std::path::Path, l: u8) -> (f64, f64) {
    let (_, _, seg) = common::load_gray(&dir.join("seg.png"));
    let depth = st_core::io::load_depth_mm(&dir.join("depth_mm.png")).unwrap();
    let (mut inter, mut uni) = (0usize, 0usize);
    let mut errs = Vec::new();
    for i in 0..seg.len() {
        let a = seg[i] == l;
        let b = obs.seg[i] == l;
        inter += usize::from(a && b);
        uni += usize::from(a || b);
        if a && obs.depth.data[i] > 0.0 && depth.data[i] > 0.0 {
            errs.push(f64::from((obs.depth.data[i] - depth.data[i]).abs()));
        }
    }
    (inter as f64 / uni.max(1) as f64, common::median(errs))
}

#[test]
fn first_frames_match_the_reference_masks_and_depth() {
    let Some(root) = st_testutil::shared_data("simpler_reference/initial") else {
        return;
    };
    let mut env = common::env(true);
    let mut failures = Vec::new();
    let mut all_ious = Vec::new();
    for task in Task::ALL {
        for ep in 0..12usize {
            let dir = root.join(task.simpler_name()).join(format!("ep{ep:02}"));
            let obs = env.reset(task, ep, 0).unwrap();
            for l in [2u8, 3] {
                let (iou, derr) = compare(&obs, &dir, l);
                all_ious.push(iou);
                eprintln!(
                    "{} ep{ep} label {l}: IoU {iou:.3} median depth err {:.4} m",
                    task.alias(),
                    derr
                );
                if iou < 0.86 || derr.is_nan() || derr > 0.003 {
                    failures.push(format!(
                        "{} ep{ep} label {l}: IoU {iou:.3} depth {derr:.4}",
                        task.alias()
                    ));
                }
            }
        }
    }
    // Every source and target mask of the 12 reference episodes of each task must match
    // (eggplant ep2 and ep3 roll over in the settle as the reference's do). The bars sit just
    // below what is measured (IoU 0.884-1.0, mean 0.979 over the 96 masks; median
    // depth error at most 1.7 mm), so a regression of a few masks fails.
    assert!(failures.is_empty(), "{failures:?}");
    let mean = all_ious.iter().sum::<f64>() / all_ious.len() as f64;
    assert!(
        mean >= 0.97,
        "mean IoU {mean:.3} over {} masks",
        all_ious.len()
    );
}

#[test]
fn replayed_reference_rollouts_track_the_tcp_and_the_success() {
    let Some(root) = st_testutil::shared_data("simpler_reference/rollouts") else {
        return;
    };
    let mut env = common::env(false);
    let (mut agree_all, mut n_all) = (0usize, 0usize);
    for task in Task::ALL {
        let (mut agree, mut n) = (0usize, 0usize);
        let mut medians = Vec::new();
        for ep in 0..12 {
            let path = root
                .join(task.simpler_name())
                .join(format!("ep{ep:02}.json"));
            let reference: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            let actions = load_actions(&path).unwrap();
            let (_, rec) = replay(&mut env, task, ep, 0, &actions).unwrap();
            let mut errs = Vec::new();
            let mut joint_errs = Vec::new();
            for (s, r) in rec.steps.iter().zip(reference["steps"].as_array().unwrap()) {
                // The arm joints too: the TCP position alone misses a lagging wrist rotation.
                let rq = r["qpos"].as_array().unwrap();
                let worst = (0..6)
                    .map(|k| (s.qpos[k] - rq[k].as_f64().unwrap()).abs())
                    .fold(
                        0.0,
                        |m: f64, e| if e.is_nan() { f64::INFINITY } else { m.max(e) },
                    );
                joint_errs.push(worst);
                let rt: Vec<f64> = r["tcp_base"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap())
                    .collect();
                let d = ((s.tcp_base[0] - rt[0]).powi(2)
                    + (s.tcp_base[1] - rt[1]).powi(2)
                    + (s.tcp_base[2] - rt[2]).powi(2))
                .sqrt();
                errs.push(d);
            }
            let med = common::median(errs);
            medians.push(med);
            let joint_med = common::median(joint_errs);
            assert!(
                joint_med <= 0.05,
                "{} ep{ep}: median of the worst arm-joint error {joint_med:.3} rad",
                task.alias()
            );
            let ref_success = reference["final"]["success"].as_bool().unwrap();
            agree += usize::from(rec.score.success == ref_success);
            n += 1;
            eprintln!(
                "{} ep{ep}: TCP median err {:.4} m, success ours {} ref {ref_success}",
                task.alias(),
                med,
                rec.score.success
            );
        }
        assert!(
            medians.iter().all(|&m| m <= 0.005),
            "{}: TCP medians {medians:?}",
            task.alias()
        );
        eprintln!("{}: success agreement {agree}/{n}", task.alias());
        agree_all += agree;
        n_all += n;
    }
    // The reference's final success is reproduced in every one of the 48 rollouts (measured
    // 2026-12-21 and since): one that flips is a regression.
    assert_eq!(
        agree_all, n_all,
        "final success reproduced in {agree_all} of {n_all} rollouts"
    );
}
