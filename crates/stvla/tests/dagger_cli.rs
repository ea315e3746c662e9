//! `stvla train --dagger-rounds N` end to end: each round adds the learner's rollouts, labelled
//! by the reactive expert, to the store; rounds.jsonl and rounds.png follow the rounds; a run
//! stopped inside a round's training resumes to the same weights; bad input is refused before
//! any work.

#![allow(
    clippy::unwrap_used,
    reason = "integration-test helpers panic on failure"
)]

mod common;

use common::{p, stvla};

use std::path::Path;

/// Records reactive-expert carrot episodes on random layouts; returns stdout.
fn record(store: &Path, episodes: &str) -> String {
    let (ok, out, err) = stvla(&[
        "sim",
        "--layouts",
        "random:100",
        "record",
        "--tasks",
        "carrot",
        "--episodes",
        episodes,
        "--width",
        "64",
        "--height",
        "48",
        "--expert",
        "reactive",
        "--out",
        p(store),
    ]);
    assert!(ok, "{err}");
    out
}

fn dagger(base: &Path, store: &Path, out: &Path, extra: &[&str]) -> (bool, String, String) {
    let mut args = vec![
        "train",
        "--base",
        p(base),
        "--mode",
        "full",
        "--data",
        p(store),
        "--traces",
        "none",
        "--epochs",
        "1",
        "--batch-size",
        "4",
        "--lr",
        "1e-3",
        "--checkpoint-every",
        "2",
        "--no-progress",
        "--dagger-rounds",
        "2",
        "--dagger-episodes",
        "1",
        "--dagger-eval-episodes",
        "0..1",
        "--dagger-image",
        "64x48",
        "--out",
        p(out),
    ];
    args.extend_from_slice(extra);
    stvla(&args)
}

fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let e = e.unwrap();
        let to = dst.join(e.file_name());
        if e.path().is_dir() {
            copy_dir(&e.path(), &to);
        } else {
            std::fs::copy(e.path(), to).unwrap();
        }
    }
}

fn store_metas(store: &Path) -> Vec<st_core::episode::EpisodeMeta> {
    let s = st_data::EpisodeStore::open(store).unwrap();
    (0..s.len()).map(|i| s.read_meta(i).unwrap()).collect()
}

#[test]
fn dagger_rounds_aggregate_expert_labelled_rollouts_and_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let store_a = tmp.path().join("store_a");
    record(&store_a, "0..3");
    let copy = |dst: &Path| copy_dir(&store_a, dst);
    let store_b = tmp.path().join("store_b");
    copy(&store_b);
    // The base: a tiny model trained on the expert episodes.
    let r0 = tmp.path().join("r0");
    let (ok, _, err) = stvla(&[
        "train",
        "--preset",
        "tiny",
        "--data",
        p(&store_a),
        "--traces",
        "none",
        "--epochs",
        "1",
        "--no-progress",
        "--out",
        p(&r0),
    ]);
    assert!(ok, "{err}");
    let base = tmp.path().join("ck0");
    let (ok, _, err) = stvla(&["train", "export", p(&r0), "--out", p(&base)]);
    assert!(ok, "{err}");

    let run_a = tmp.path().join("dag_a");
    let (ok, out, err) = dagger(&base, &store_a, &run_a, &[]);
    assert!(ok, "{err}");
    assert!(out.contains("2 rounds"), "{out}");
    // Each round added one rollout per task (4 tasks), labelled by the reactive expert.
    let metas = store_metas(&store_a);
    assert_eq!(metas.len(), 3 + 2 * 4);
    for (m, round) in metas[3..].iter().zip([1, 1, 1, 1, 2, 2, 2, 2]) {
        assert_eq!(m.extra["expert"], "reactive", "{m:?}");
        assert_eq!(m.extra["label"], "reactive expert", "{m:?}");
        let policy = if round == 1 {
            base.display().to_string()
        } else {
            run_a.join("round-01/ck").display().to_string()
        };
        assert_eq!(m.extra["policy"], policy, "{m:?}");
        assert_eq!(m.seed, Some(round), "{m:?}");
    }
    let rounds: Vec<serde_json::Value> = std::fs::read_to_string(run_a.join("rounds.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rounds.len(), 2);
    assert_eq!(rounds[1]["beta"], 0.25);
    assert_eq!(rounds[1]["store_episodes"], 11);
    assert!(rounds[1]["train_samples"].as_u64() > rounds[0]["train_samples"].as_u64());
    assert!(run_a.join("rounds.png").is_file());
    assert!(run_a.join("round-02/eval/eval_info.json").is_file());

    // The same run, stopped inside round 2's training (its final weights, export and
    // evaluation gone, its latest checkpoint an earlier one), then resumed.
    let run_b = tmp.path().join("dag_b");
    let (ok, _, err) = dagger(&base, &store_b, &run_b, &[]);
    assert!(ok, "{err}");
    let r2 = run_b.join("round-02");
    for d in ["ck", "eval", "train/final"] {
        std::fs::remove_dir_all(r2.join(d)).unwrap();
    }
    let cks = r2.join("train/checkpoints");
    let mut steps: Vec<String> = std::fs::read_dir(&cks)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("step-"))
        .collect();
    steps.sort();
    assert!(steps.len() >= 2, "{steps:?}");
    std::fs::remove_dir_all(cks.join(steps.last().unwrap())).unwrap();
    std::fs::write(cks.join("latest"), &steps[steps.len() - 2]).unwrap();
    let (ok, _, err) = stvla(&["train", "resume", p(&run_b), "--no-progress"]);
    assert!(ok, "{err}");
    let weights = |run: &Path| std::fs::read(run.join("round-02/ck/model.safetensors")).unwrap();
    assert!(weights(&run_a) == weights(&run_b), "resumed weights differ");
    let info = |run: &Path| {
        let v: serde_json::Value = serde_json::from_slice(
            &std::fs::read(run.join("round-02/eval/eval_info.json")).unwrap(),
        )
        .unwrap();
        let mut eps = v["episodes"].as_array().unwrap().clone();
        for e in &mut eps {
            e.as_object_mut().unwrap().remove("wall_s");
        }
        eps
    };
    assert_eq!(info(&run_a), info(&run_b));
    // Resuming a finished run records nothing more.
    let (ok, _, err) = stvla(&["train", "resume", p(&run_b), "--no-progress"]);
    assert!(ok, "{err}");
    assert_eq!(store_metas(&store_b).len(), 11);

    // Bad input, refused before any work: a store without expert labels, a run folder in use,
    // held-out layouts equal to the rollouts'.
    let rlds_like = tmp.path().join("no_expert");
    copy(&rlds_like);
    let ep = rlds_like.join("episode_000000/episode.json");
    let mut j: serde_json::Value = serde_json::from_slice(&std::fs::read(&ep).unwrap()).unwrap();
    j["meta"]["extra"].as_object_mut().unwrap().remove("expert");
    std::fs::write(&ep, serde_json::to_vec(&j).unwrap()).unwrap();
    let run_c = tmp.path().join("dag_c");
    let (ok, _, err) = dagger(&base, &rlds_like, &run_c, &[]);
    assert!(!ok);
    assert!(
        err.contains("episode 0") && err.contains("expert labels"),
        "{err}"
    );
    assert!(!run_c.exists());
    let (ok, _, err) = dagger(&base, &store_a, &run_a, &[]);
    assert!(!ok);
    assert!(err.contains("already holds a run"), "{err}");
    let (ok, _, err) = dagger(
        &base,
        &store_a,
        &tmp.path().join("dag_d"),
        &["--dagger-eval-layouts", "random:100"],
    );
    assert!(!ok);
    assert!(err.contains("never saw"), "{err}");
    // Plain training on the rollouts with state-delta targets says what it trains on.
    let (ok, _, err) = stvla(&[
        "train",
        "--base",
        p(&base),
        "--mode",
        "full",
        "--data",
        p(&store_a),
        "--traces",
        "none",
        "--stop-after",
        "1",
        "--no-progress",
        "--out",
        p(&tmp.path().join("plain_on_rollouts")),
    ]);
    assert!(ok, "{err}");
    assert!(
        err.contains("8 of the") && err.contains("recorded with a learner acting"),
        "{err}"
    );
}

#[test]
fn recording_again_skips_the_stored_episodes_and_keeps_object_positions() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("store");
    record(&store, "0..2");
    let out = record(&store, "0..3");
    assert!(out.contains("2 skipped"), "{out}");
    let s = st_data::EpisodeStore::open(&store).unwrap();
    assert_eq!(s.len(), 3);
    // Every step carries the objects' base-frame positions; the carrot's is where the TCP is
    // when it is grasped (within the gripper's reach), and far from it at the start.
    let ep = s.read_episode(0).unwrap();
    let offsets: Vec<[f32; 6]> = ep
        .steps
        .iter()
        .map(|st| st_data::privileged::object_offsets(st).unwrap())
        .collect();
    let dist = |o: &[f32; 6]| (o[0] * o[0] + o[1] * o[1]).sqrt();
    let grasped = ep
        .steps
        .iter()
        .position(|st| {
            st.metrics.get("is_src_obj_grasped") == Some(&st_core::episode::Metric::Bool(true))
        })
        .unwrap();
    assert!(dist(&offsets[0]) > 0.5, "{:?}", offsets[0]);
    assert!(dist(&offsets[grasped]) < 0.3, "{:?}", offsets[grasped]);
}
