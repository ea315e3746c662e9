//! `stvla eval` end to end: the scripted policy over a few episodes writes eval_info.json,
//! results.md, chart.png and per-episode results; a rerun resumes without redoing finished
//! episodes; `--jobs 2` gives the same numbers as `--jobs 1`; other settings in the same folder
//! are refused; a checkpoint policy writes videos; a sweep writes one combined table.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

mod common;

use common::stvla;

use std::path::Path;

fn info(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("eval_info.json")).unwrap()).unwrap()
}

/// The `per_task` entry of `task` in an `eval_info.json` (LeRobot's list).
fn task<'a>(v: &'a serde_json::Value, task: &str) -> &'a serde_json::Value {
    v["per_task"]
        .as_array()
        .and_then(|a| a.iter().find(|r| r["task"] == task))
        .unwrap_or_else(|| panic!("no per_task entry for {task}: {}", v["per_task"]))
}

/// The per-episode outcomes without their timings.
fn outcomes(v: &serde_json::Value) -> Vec<(String, u64, bool, bool, u64)> {
    v["episodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["task"].as_str().unwrap().to_string(),
                e["episode_id"].as_u64().unwrap(),
                e["gcs"].as_bool().unwrap(),
                e["sr"].as_bool().unwrap(),
                e["steps"].as_u64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn scripted_eval_reports_resumes_and_parallelises() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a");
    let a_s = a.to_str().unwrap();
    let base = [
        "eval",
        "--policy",
        "scripted",
        "--tasks",
        "carrot,spoon",
        "--video-width",
        "0",
    ];
    let (ok, stdout, err) = stvla(&[&base[..], &["--episodes", "0..2", "--out", a_s]].concat());
    assert!(ok, "{err}");
    assert!(stdout.contains("mean: GCS"), "{stdout}");
    let v = info(&a);
    assert_eq!(v["overall"]["n_episodes"], 4);
    // The known outcome: the scripted expert solves these episodes.
    for t in ["carrot", "spoon"] {
        let r = task(&v, t);
        assert_eq!(r["n_episodes"], 2);
        assert_eq!(
            (r["gcs"].as_f64(), r["sr"].as_f64()),
            (Some(1.0), Some(1.0)),
            "{t}: {r}"
        );
        // LeRobot's shape: per-episode lists, one reward per success step.
        assert_eq!(r["task_group"], "simpler_bridge");
        assert_eq!(r["metrics"]["successes"], serde_json::json!([true, true]));
        assert_eq!(r["metrics"]["max_rewards"], serde_json::json!([1.0, 1.0]));
        assert!(
            r["metrics"]["sum_rewards"][0].as_f64().unwrap() >= 1.0,
            "{r}"
        );
    }
    assert_eq!(v["overall"]["pc_success"], 100.0);
    assert_eq!(v["per_group"]["simpler_bridge"]["n_episodes"], 4);
    let md = std::fs::read_to_string(a.join("results.md")).unwrap();
    assert!(
        md.contains("| scripted |") && md.contains("Carrot GCS"),
        "{md}"
    );
    let chart = image::open(a.join("chart.png")).unwrap();
    assert!(chart.width() >= 300);

    // Extending the episode range resumes: the finished episodes are not run again.
    let done = a.join("episodes/carrot_00/result.json");
    let before = std::fs::metadata(&done).unwrap().modified().unwrap();
    let (ok, _, err) = stvla(&[&base[..], &["--episodes", "0..3", "--out", a_s]].concat());
    assert!(ok, "{err}");
    assert_eq!(err.matches("already done").count(), 4, "{err}");
    assert_eq!(
        std::fs::metadata(&done).unwrap().modified().unwrap(),
        before
    );
    let resumed = info(&a);
    assert_eq!(resumed["overall"]["n_episodes"], 6);
    // `-q --json`: no log lines; on stdout exactly what eval_info.json holds.
    let (ok, out, err) = stvla(
        &[
            &["-q"][..],
            &base[..],
            &["--episodes", "0..3", "--json", "--out", a_s],
        ]
        .concat(),
    );
    assert!(ok && !err.contains("already done"), "{err}");
    let printed: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(printed, info(&a));

    // The same run from scratch with two jobs gives the same numbers.
    let b = tmp.path().join("b");
    let (ok, _, err) = stvla(
        &[
            &base[..],
            &[
                "--episodes",
                "0..3",
                "--jobs",
                "2",
                "--out",
                b.to_str().unwrap(),
            ],
        ]
        .concat(),
    );
    assert!(ok, "{err}");
    assert_eq!(outcomes(&info(&b)), outcomes(&resumed));

    // Other settings in the same folder are refused, naming the file.
    let (ok, _, err) = stvla(&[&base[..], &["--seed", "3", "--out", a_s]].concat());
    assert!(!ok && err.contains("run.json"), "{err}");

    // A grid that is not a checkpoint is named.
    let (ok, _, err) = stvla(&[&base[..], &["--quantize", "/nonexistent", "--out", a_s]].concat());
    assert!(
        !ok && err.contains("--quantize /nonexistent") && err.contains("processor_config.json"),
        "{err}"
    );
}

#[test]
fn checkpoint_eval_writes_videos_and_sweeps_combine() {
    let tmp = tempfile::tempdir().unwrap();
    let ck = tmp.path().join("tiny");
    let (ok, _, err) = stvla(&[
        "model",
        "init",
        "--preset",
        "tiny",
        "--out",
        ck.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let sweep = tmp.path().join("sweep.toml");
    let out = tmp.path().join("sweep");
    std::fs::write(
        &sweep,
        format!(
            "out = {out:?}\ntasks = \"carrot\"\nepisodes = \"0\"\nvideo_width = 160\nvideo_format = \"gif\"\n\
             [[run]]\nlabel = \"tiny C/15\"\npolicy = {ck:?}\ntraces = \"c\"\nbuffer = 15\n\
             trace_window = 10\n\
             [[run]]\nlabel = \"scripted\"\npolicy = \"scripted\"\n\
             [[run]]\nlabel = \"scripted on the tiny grid\"\npolicy = \"scripted\"\n\
             quantize = {ck:?}\n",
            out = out.to_str().unwrap(),
            ck = ck.to_str().unwrap()
        ),
    )
    .unwrap();
    let (ok, stdout, err) = stvla(&["eval", "sweep", sweep.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert!(
        stdout.contains("| tiny C/15 |") && stdout.contains("| scripted |"),
        "{stdout}"
    );
    let gif = out.join("01_tiny_c_15/episodes/carrot_00/episode.gif");
    let frames = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(
        std::fs::File::open(&gif).unwrap(),
    ))
    .unwrap();
    use image::AnimationDecoder;
    assert_eq!(frames.into_frames().count(), 60);
    // LeRobot's keys beside ours.
    let tiny = info(&out.join("01_tiny_c_15"));
    assert_eq!(
        tiny["overall"]["video_paths"][0],
        "episodes/carrot_00/episode.gif"
    );
    assert_eq!(
        tiny["overall"]["pc_success"].as_f64().unwrap(),
        100.0 * tiny["overall"]["sr"].as_f64().unwrap()
    );
    assert!(tiny["overall"]["eval_ep_s"].as_f64().unwrap() > 0.0);
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("01_tiny_c_15/run.json")).unwrap())
            .unwrap();
    assert_eq!(run["traces"], "c");
    assert_eq!(run["buffer"], 15);
    assert_eq!(run["trace_window"], 10);
    assert_eq!(run["tracker"], "lk");
    let quantized: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("03_scripted_on_the_tiny_grid/run.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(quantized["quantize"], ck.to_str().unwrap());
    assert!(out.join("chart.png").is_file() && out.join("sweep_info.json").is_file());

    // A run naming an unknown tracker is refused, with the run named.
    std::fs::write(
        &sweep,
        format!(
            "out = {out:?}\n[[run]]\nlabel = \"odd\"\npolicy = {ck:?}\ntracker = \"sift\"\n",
            out = tmp.path().join("odd").to_str().unwrap(),
            ck = ck.to_str().unwrap()
        ),
    )
    .unwrap();
    let (ok, _, err) = stvla(&["eval", "sweep", sweep.to_str().unwrap()]);
    assert!(
        !ok && err.contains("run 1 (odd)") && err.contains("expected lk or cotracker3"),
        "{err}"
    );

    // A run's precision is checked with the run named, and bf16 is refused on the CPU.
    for (dtype, want) in [("f64", "run 1 (odd)"), ("bf16", "--dtype bf16 needs a GPU")] {
        std::fs::write(
            &sweep,
            format!(
                "out = {out:?}\n[[run]]\nlabel = \"odd\"\npolicy = {ck:?}\ndtype = \"{dtype}\"\n",
                out = tmp.path().join("odd").to_str().unwrap(),
                ck = ck.to_str().unwrap()
            ),
        )
        .unwrap();
        let (ok, _, err) = stvla(&["eval", "sweep", sweep.to_str().unwrap()]);
        assert!(!ok && err.contains(want), "{dtype}: {err}");
    }

    // Runs are keyed by the checkpoint's content: new weights at the same path are refused in
    // the old run's folder instead of being mixed into its table.
    let single = tmp.path().join("single");
    let one = [
        "eval",
        "--policy",
        ck.to_str().unwrap(),
        "--tasks",
        "carrot",
        "--episodes",
        "0",
        "--video-width",
        "0",
        "--out",
        single.to_str().unwrap(),
    ];
    let (ok, _, err) = stvla(&one);
    assert!(ok, "{err}");
    let other = tmp.path().join("other");
    let (ok, _, err) = stvla(&[
        "model",
        "init",
        "--preset",
        "tiny",
        "--seed",
        "9",
        "--out",
        other.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    std::fs::copy(
        other.join("model.safetensors"),
        ck.join("model.safetensors"),
    )
    .unwrap();
    let (ok, _, err) = stvla(&one);
    assert!(
        !ok && err.contains("run.json") && err.contains("checkpoint_digest"),
        "{err}"
    );
    // Nonsense sizes are refused before any work.
    for (flag, v) in [
        ("--jobs", "0"),
        ("--episodes", "0..18446744073709551615"),
        ("--episodes", "0..10000000000"),
        ("--episodes", "1,1,1"),
    ] {
        let (ok, _, err) = stvla(&[
            "eval",
            "--policy",
            "scripted",
            flag,
            v,
            "--out",
            tmp.path().join("never").to_str().unwrap(),
        ]);
        assert!(
            !ok && !err.contains("panicked") && err.contains(v.split(',').next().unwrap()),
            "{flag} {v}: {err}"
        );
    }
    assert!(!tmp.path().join("never").exists());

    // A bad sweep file names itself.
    std::fs::write(&sweep, "out = 3\n").unwrap();
    let (ok, _, err) = stvla(&["eval", "sweep", sweep.to_str().unwrap()]);
    assert!(!ok && err.contains("sweep.toml"), "{err}");
}

#[test]
fn demo_runs_the_default_checkpoint_on_every_task() {
    let tmp = tempfile::tempdir().unwrap();
    let ck = tmp.path().join("tiny");
    let (ok, _, err) = stvla(&["model", "init", "--preset", "tiny", "--out", common::p(&ck)]);
    assert!(ok, "{err}");
    let run = |default: &Path, out: &Path| {
        std::process::Command::new(env!("CARGO_BIN_EXE_stvla"))
            .env("STVLA_DEFAULT_CHECKPOINT", default)
            .args(["demo", "--video-format", "gif", "--out"])
            .arg(out)
            .output()
            .unwrap()
    };
    // No checkpoint where the default should be: a clear error, nothing written.
    let missing = tmp.path().join("nowhere");
    let o = run(&missing, &tmp.path().join("x"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("no default checkpoint"),
        "{err}"
    );
    assert!(!tmp.path().join("x").exists());

    let out = tmp.path().join("demo");
    let o = run(&ck, &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("episode.gif"));
    let v = info(&out);
    assert_eq!(v["overall"]["n_episodes"], 4);
    for t in ["spoon", "carrot", "stack", "eggplant"] {
        assert_eq!(task(&v, t)["n_episodes"], 1, "{t}");
        assert!(
            out.join(format!("episodes/{t}_00/episode.gif")).is_file(),
            "{t}"
        );
    }
    let run_cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(run_cfg["traces"], "c");
    assert_eq!(run_cfg["buffer"], 30);
    assert!(out.join("results.md").is_file() && out.join("chart.png").is_file());
}

/// `--depth zoe` end to end in the closed loop: a SpatialVLA checkpoint with ZoeDepth weights
/// (`tiny-zoe`) estimates every step's depth from the rendered RGB and draws the traces into it.
#[test]
fn zoe_depth_eval_runs_end_to_end() {
    let tmp = tempfile::tempdir().unwrap();
    let ck = tmp.path().join("tiny-zoe");
    let (ok, _, err) = stvla(&[
        "model",
        "init",
        "--preset",
        "tiny-zoe",
        "--out",
        common::p(&ck),
    ]);
    assert!(ok, "{err}");
    let out = tmp.path().join("ev");
    let (ok, _, err) = stvla(&[
        "eval",
        "--policy",
        common::p(&ck),
        "--depth",
        "zoe",
        "--tasks",
        "carrot",
        "--episodes",
        "0",
        "--width",
        "160",
        "--height",
        "120",
        "--video-width",
        "0",
        "--out",
        common::p(&out),
    ]);
    assert!(ok, "{err}");
    assert_eq!(info(&out)["overall"]["n_episodes"], 1);
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(run["depth"], "zoe");
}

/// With no policy named and no `STVLA_DEFAULT_CHECKPOINT`, `stvla eval` runs the checkpoint
/// shipped in the repository, from any working directory.
#[test]
fn the_shipped_default_checkpoint_runs_when_no_policy_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ev");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_stvla"))
        .env_remove("STVLA_DEFAULT_CHECKPOINT")
        .current_dir(tmp.path())
        .args([
            "eval",
            "--tasks",
            "carrot",
            "--episodes",
            "0",
            "--width",
            "320",
            "--height",
            "240",
            "--video-width",
            "0",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(info(&out)["overall"]["n_episodes"], 1);
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    let policy = run["policy"].as_str().unwrap();
    assert!(policy.ends_with("checkpoints/default"), "{policy}");
    assert_eq!(run["traces"], "c");
}

/// `eval_info.json` with its wall-clock fields zeroed (the only part a merge cannot reproduce).
fn without_times(mut v: serde_json::Value) -> serde_json::Value {
    fn zero(r: &mut serde_json::Value) {
        for k in ["eval_s", "eval_ep_s"] {
            r[k] = 0.into();
        }
    }
    zero(&mut v["overall"]);
    for r in v["per_group"].as_object_mut().unwrap().values_mut() {
        zero(r);
    }
    for r in v["per_task"].as_array_mut().unwrap() {
        zero(r);
    }
    for e in v["episodes"].as_array_mut().unwrap() {
        e["wall_s"] = 0.into();
    }
    v
}

#[test]
fn shards_merge_into_the_unsharded_run() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = |n: &str| tmp.path().join(n).to_str().unwrap().to_string();
    let base = [
        "eval",
        "--policy",
        "scripted",
        "--tasks",
        "carrot,stack",
        "--episodes",
        "0..3",
        "--width",
        "160",
        "--height",
        "120",
        "--video-width",
        "0",
        "--out",
    ];
    let (ok, _, err) = stvla(&[&base[..], &[&dir("whole")]].concat());
    assert!(ok, "{err}");
    for k in 0..2 {
        let (ok, _, err) = stvla(
            &[
                &base[..],
                &[&dir(&format!("s{k}")), "--shard", &format!("{k}/2")],
            ]
            .concat(),
        );
        assert!(ok, "{err}");
    }
    // Shard 0 takes the pairs at even positions of (carrot 0, 1, 2, stack 0, 1, 2).
    let s0: Vec<String> = std::fs::read_dir(tmp.path().join("s0/episodes"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    assert_eq!(s0, ["carrot_00", "carrot_02", "stack_01"]);

    // Bad merges: one clear error each, nothing written.
    let merged = dir("merged");
    for (dirs, want) in [
        (vec![dir("s0")], "shard 1/2 is missing"),
        (vec![dir("s0"), dir("s0")], "are both shard 0/2"),
        (vec![dir("s0"), dir("whole")], "not a shard's run"),
    ] {
        let args: Vec<&str> = ["eval", "merge"]
            .into_iter()
            .chain(dirs.iter().map(String::as_str))
            .chain(["--out", &merged])
            .collect();
        let (ok, _, err) = stvla(&args);
        assert!(!ok && err.contains(want), "{want}: {err}");
        assert!(!Path::new(&merged).exists());
    }
    let other_seed = dir("s1_seed3");
    let (ok, _, err) =
        stvla(&[&base[..], &[&other_seed, "--shard", "1/2", "--seed", "3"]].concat());
    assert!(ok, "{err}");
    let (ok, _, err) = stvla(&["eval", "merge", &dir("s0"), &other_seed, "--out", &merged]);
    assert!(!ok && err.contains("other settings"), "{err}");
    let (ok, _, err) = stvla(&[&base[..], &[&dir("s3"), "--shard", "3/2"]].concat());
    assert!(
        !ok && err.contains("\"3/2\"") && err.contains("K must be below N"),
        "{err}"
    );

    let (ok, stdout, err) = stvla(&["eval", "merge", &dir("s1"), &dir("s0"), "--out", &merged]);
    assert!(ok, "{err}");
    assert!(stdout.contains("mean: GCS"), "{stdout}");
    let (whole, merged) = (tmp.path().join("whole"), tmp.path().join("merged"));
    assert_eq!(without_times(info(&merged)), without_times(info(&whole)));
    for f in ["results.md", "chart.png", "run.json"] {
        assert_eq!(
            std::fs::read(merged.join(f)).unwrap(),
            std::fs::read(whole.join(f)).unwrap(),
            "{f}"
        );
    }
    for t in ["carrot", "stack"] {
        for e in 0..3 {
            let f = format!("episodes/{t}_{e:02}/steps.json");
            assert_eq!(
                std::fs::read(merged.join(&f)).unwrap(),
                std::fs::read(whole.join(&f)).unwrap(),
                "{f}"
            );
        }
    }
    // The merged folder is a finished run: evaluating into it again finds everything done.
    let (ok, _, err) = stvla(&[&base[..], &[merged.to_str().unwrap()]].concat());
    assert!(ok && err.matches("already done").count() == 6, "{err}");
    let (ok, _, err) = stvla(&[
        "eval",
        "merge",
        &dir("s0"),
        &dir("s1"),
        "--out",
        merged.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("exists"), "{err}");
}

/// An ffmpeg: `$STVLA_FFMPEG`, else on PATH, else the one imageio-ffmpeg ships in
/// `$STVLA_PYTHON`'s environment (CI installs it there).
fn ffmpeg() -> Option<String> {
    if let Some(p) = std::env::var_os("STVLA_FFMPEG").filter(|p| !p.is_empty() && p != "none") {
        return Some(p.to_string_lossy().into_owned());
    }
    if let Some(p) = st_eval::video::find_ffmpeg() {
        return Some(p.to_string_lossy().into_owned());
    }
    let py = std::env::var("STVLA_PYTHON").unwrap_or_else(|_| "python3".into());
    let o = std::process::Command::new(py)
        .args([
            "-c",
            "import imageio_ffmpeg; print(imageio_ffmpeg.get_ffmpeg_exe())",
        ])
        .output()
        .ok()?;
    o.status
        .success()
        .then(|| String::from_utf8_lossy(&o.stdout).trim().to_string())
}

#[test]
fn episode_videos_are_mp4_with_ffmpeg_and_gif_without() {
    let tmp = tempfile::tempdir().unwrap();
    let args = |out: &Path, format: &str| -> Vec<String> {
        [
            "eval",
            "--policy",
            "scripted",
            "--tasks",
            "carrot",
            "--episodes",
            "0",
            "--width",
            "160",
            "--height",
            "120",
            "--video-width",
            "160",
            "--video-format",
            format,
            "--out",
        ]
        .iter()
        .map(|s| (*s).to_string())
        .chain([out.display().to_string()])
        .collect()
    };
    let run = |out: &Path, format: &str, ffmpeg: &str| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_stvla"))
            .args(args(out, format))
            .env("STVLA_FFMPEG", ffmpeg)
            .output()
            .unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    // No encoder: auto writes GIF, mp4 is refused naming what to install.
    let (ok, err) = run(&tmp.path().join("gif"), "auto", "none");
    assert!(ok, "{err}");
    let v = info(&tmp.path().join("gif"));
    assert_eq!(
        v["overall"]["video_paths"][0],
        "episodes/carrot_00/episode.gif"
    );
    let (ok, err) = run(&tmp.path().join("x"), "mp4", "none");
    assert!(
        !ok && err.contains("needs ffmpeg") && err.contains("STVLA_FFMPEG"),
        "{err}"
    );

    let Some(ff) = ffmpeg() else {
        st_testutil::unavailable(
            "STVLA_REQUIRE_PYTHON",
            "no ffmpeg on PATH, in STVLA_FFMPEG or from imageio-ffmpeg (in STVLA_PYTHON's \
             environment)",
        );
        return;
    };
    let out = tmp.path().join("mp4");
    let (ok, err) = run(&out, "auto", &ff);
    assert!(ok, "{err}");
    let v = info(&out);
    assert_eq!(
        v["overall"]["video_paths"][0],
        "episodes/carrot_00/episode.mp4"
    );
    let mp4 = std::fs::read(out.join("episodes/carrot_00/episode.mp4")).unwrap();
    assert!(
        mp4.len() > 1000 && &mp4[4..8] == b"ftyp",
        "not an MP4: {} bytes",
        mp4.len()
    );
    assert!(!out.join("episodes/carrot_00/episode.gif").exists());
}
