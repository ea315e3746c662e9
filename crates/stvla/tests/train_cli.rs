//! `stvla train`, `stvla train resume` and `stvla train export` end to end: a tiny model trained
//! on recorded simulator episodes beats the untrained one on a held-out episode, the export
//! loads in `stvla model act`, and bad arguments give clear errors.

#![allow(
    clippy::unwrap_used,
    reason = "integration-test helpers panic on failure"
)]

mod common;

use common::{p, stvla};

use std::path::Path;

fn jsonl(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn train_tiny_on_sim_episodes_export_and_act() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("store");
    let (ok, _, err) = stvla(&[
        "sim",
        "record",
        "--tasks",
        "carrot",
        "--episodes",
        "0..4",
        "--width",
        "64",
        "--height",
        "48",
        "--out",
        p(&store),
    ]);
    assert!(ok, "{err}");
    let run = tmp.path().join("run");
    let (ok, out, err) = stvla(&[
        "train",
        "--preset",
        "tiny",
        "--data",
        p(&store),
        "--episodes",
        "3",
        "--val-episodes",
        "1",
        "--traces",
        "c",
        "--buffer",
        "7",
        "--epochs",
        "2",
        "--lr",
        "2e-3",
        "--batch-size",
        "4",
        "--log-every",
        "5",
        "--out",
        p(&run),
        "--no-progress",
    ]);
    assert!(ok, "{err}");
    assert!(
        out.contains("finished") && out.contains("validation"),
        "{out}"
    );
    for f in [
        "config.json",
        "data.json",
        "metrics.jsonl",
        "val_metrics.jsonl",
        "loss.png",
    ] {
        assert!(run.join(f).exists(), "{f}");
    }
    // A preset's grids are fitted to the training targets by default.
    let grids =
        st_model::processor::ProcessorConfig::from_file(&run.join("base/processor_config.json"))
            .unwrap()
            .bin_policy;
    assert_ne!(grids, st_model::init::uniform_bin_policy());
    let m = jsonl(&run.join("metrics.jsonl"));
    assert!(m.iter().all(|r| r["step"].is_u64() && r["lr"].is_f64()));
    let v = jsonl(&run.join("val_metrics.jsonl"));
    assert_eq!(v.len(), 3, "{v:?}");
    let (untrained, trained) = (&v[0], &v[2]);
    assert_eq!(untrained["step"], 0);
    let (u, t) = (
        untrained["action_l1"].as_f64().unwrap(),
        trained["action_l1"].as_f64().unwrap(),
    );
    assert!(
        t < 0.8 * u,
        "held-out action error: untrained {u}, trained {t}"
    );
    assert!(trained["loss"].as_f64().unwrap() < untrained["loss"].as_f64().unwrap());

    // A run stopped after 5 steps and resumed logs the same losses as one run straight through.
    let small = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "train",
            "--preset",
            "tiny",
            "--data",
            p(&store),
            "--episodes",
            "1",
            "--traces",
            "none",
            "--epochs",
            "2",
            "--lr",
            "2e-3",
            "--batch-size",
            "8",
            "--out",
            p(out),
            "--no-progress",
        ];
        args.extend_from_slice(extra);
        stvla(&args)
    };
    let (straight, split) = (tmp.path().join("straight"), tmp.path().join("split"));
    let (ok, _, err) = small(&straight, &[]);
    assert!(ok, "{err}");
    let (ok, out, err) = small(&split, &["--stop-after", "5"]);
    assert!(ok && out.contains("stopped at 5/"), "{out}{err}");
    let (ok, out, err) = stvla(&["train", "resume", p(&split), "--no-progress"]);
    assert!(ok && out.contains("finished"), "{out}{err}");
    let losses = |r: &Path| -> Vec<serde_json::Value> {
        jsonl(&r.join("metrics.jsonl"))
            .iter()
            .map(|m| m["loss"].clone())
            .collect()
    };
    assert_eq!(losses(&straight), losses(&split));
    // Resuming a finished run is a no-op that reports it.
    let (ok, out, err) = stvla(&["train", "resume", p(&run), "--no-progress"]);
    assert!(ok && out.contains("finished"), "{out}{err}");

    let exp = tmp.path().join("export");
    let (ok, _, err) = stvla(&["train", "export", p(&run), "--out", p(&exp)]);
    assert!(ok, "{err}");
    let (ok, out, err) = stvla(&["model", "info", p(&exp)]);
    assert!(ok, "{err}");
    assert!(out.contains("spatial_embed_tokens"), "{out}");
    assert!(
        exp.join("tokenizer.json").exists(),
        "the base's tokenizer is exported"
    );
    let ep = store.join("episode_000000");
    let (ok, out, err) = stvla(&[
        "model",
        "act",
        p(&exp),
        "--image",
        p(&ep.join("rgb/0000.png")),
        "--depth",
        p(&ep.join("depth/0000.png")),
        "--instruction",
        "put carrot on plate",
        "--json",
    ]);
    assert!(ok, "{err}");
    let a: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(a["actions"].as_array().unwrap().len(), 4);
    assert_eq!(a["clipped_ids"], 0, "{a}");
    // The exported checkpoint drives a closed-loop episode as the ST-VLA policy.
    let sim = tmp.path().join("sim");
    let (ok, out, err) = stvla(&[
        "sim",
        "run",
        "--task",
        "carrot",
        "--policy",
        p(&exp),
        "--traces",
        "c",
        "--buffer",
        "7",
        "--gif-width",
        "0",
        "--out",
        p(&sim),
    ]);
    assert!(ok, "{out}{err}");
    assert!(sim.join("metrics.json").exists(), "{out}");
}

#[test]
fn bad_train_arguments_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let (ok, _, err) = stvla(&["train", "--data", "x", "--out", p(&run)]);
    assert!(!ok && err.contains("--preset tiny"), "{err}");
    let (ok, _, err) = stvla(&[
        "train",
        "--preset",
        "tiny",
        "--data",
        "/nonexistent/store",
        "--out",
        p(&run),
    ]);
    assert!(!ok && err.contains("/nonexistent/store"), "{err}");
    let (ok, _, err) = stvla(&[
        "train",
        "--preset",
        "tiny",
        "--data",
        "x",
        "--traces",
        "d",
        "--out",
        p(&run),
    ]);
    assert!(
        !ok && err.contains(r#"traces: expected none, a, b, c or tracevla, got "d""#),
        "{err}"
    );
    let base = ["train", "--preset", "tiny", "--data", "x", "--out", p(&run)];
    let (ok, _, err) = stvla(&[&base[..], &["--tracker", "cotracker3"]].concat());
    assert!(!ok && err.contains("--tracker-weights"), "{err}");
    let (ok, _, err) = stvla(&[&base[..], &["--tracker-weights", "w.safetensors"]].concat());
    assert!(
        !ok && err.contains("only used with --tracker cotracker3"),
        "{err}"
    );
    let (ok, _, err) = stvla(&[&base[..], &["--depth", "lidar"]].concat());
    assert!(!ok && err.contains("expected zoe or observation"), "{err}");
    let (ok, _, err) = stvla(&[&base[..], &["--trace-window", "1"]].concat());
    assert!(
        !ok && err.contains("trace_window must be at least 2"),
        "{err}"
    );
    let (ok, _, err) = stvla(&[&base[..], &["--targets", "deltas"]].concat());
    assert!(
        !ok && err.contains("expected state-deltas or actions"),
        "{err}"
    );
    let (ok, _, err) = stvla(&[&base[..], &["--grids", "wide"]].concat());
    assert!(!ok && err.contains("expected fit or uniform"), "{err}");
    let (ok, _, err) = stvla(&[
        "train",
        "--base",
        "b",
        "--data",
        "x",
        "--grids",
        "uniform",
        "--out",
        p(&run),
    ]);
    assert!(!ok && err.contains("a --base keeps its own grids"), "{err}");
    let (ok, _, err) = stvla(&[&base[..], &["--stats", "base"]].concat());
    assert!(!ok && err.contains("--stats base needs --base"), "{err}");
    let (ok, _, err) = stvla(&[
        "train",
        "export",
        p(&run),
        "--out",
        p(&tmp.path().join("e")),
    ]);
    assert!(!ok && err.contains("config.json"), "{err}");
    let (ok, out, _) = stvla(&["train", "--help"]);
    assert!(
        ok && out.contains("--lora-rank") && out.contains("export"),
        "{out}"
    );
}

/// Bridge RLDS has no depth: its episodes (the dataset folder itself, converted into the run's
/// episode store, or a store made by `stvla data export`) train only with `--depth zoe`, which
/// estimates each frame's depth with the base checkpoint's ZoeDepth before the traces are drawn.
#[test]
fn rlds_episodes_train_with_zoedepth_depth() {
    let Some(src) = st_testutil::shared_data("bridge_rlds_debug/bridge_dataset/1.0.0") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("store");
    let (ok, _, err) = stvla(&[
        "data",
        "export",
        p(&src),
        "--out",
        p(&store),
        "--limit",
        "3",
    ]);
    assert!(ok, "{err}");
    let train = |run: &Path, extra: &[&str]| {
        let mut args = vec![
            "train",
            "--preset",
            "tiny-zoe",
            "--traces",
            "c",
            "--buffer",
            "7",
            "--epochs",
            "1",
            "--batch-size",
            "4",
            "--lr",
            "1e-3",
            "--no-progress",
            "--out",
            p(run),
        ];
        args.extend_from_slice(extra);
        stvla(&args)
    };
    let (ok, _, err) = train(&tmp.path().join("no_depth"), &["--data", p(&store)]);
    assert!(
        !ok && err.contains("has no depth") && err.contains("--depth zoe"),
        "{err}"
    );
    let run = tmp.path().join("zoe");
    let (ok, _, err) = train(&run, &["--data", p(&store), "--depth", "zoe"]);
    assert!(ok, "{err}");
    // The RLDS folder itself: converted once into the run's store.
    let direct = tmp.path().join("direct");
    let (ok, _, err) = train(&direct, &["--data", p(&src), "--depth", "zoe"]);
    assert!(ok && err.contains("converting the RLDS dataset"), "{err}");
    let converted = st_data::EpisodeStore::open(direct.join("rlds_store")).unwrap();
    assert!(converted.len() >= 3);
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["depth"], "zoe");
    let m = jsonl(&run.join("metrics.jsonl"));
    assert!(!m.is_empty() && m.iter().all(|l| l["loss"].as_f64().unwrap().is_finite()));
    // The tiny preset has no ZoeDepth weights to estimate with.
    let (ok, _, err) = stvla(&[
        "train",
        "--preset",
        "tiny",
        "--data",
        p(&store),
        "--depth",
        "zoe",
        "--no-progress",
        "--out",
        p(&tmp.path().join("tiny")),
    ]);
    assert!(!ok && err.to_lowercase().contains("zoe"), "{err}");
}
