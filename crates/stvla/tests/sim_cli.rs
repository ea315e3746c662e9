//! `stvla sim` end to end: render writes the reference formats, replay writes the reference keys,
//! run writes a GIF and metrics, record writes an episode store, bad input fails cleanly.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::Path;
use std::process::Command;

fn stvla() -> Command {
    Command::new(env!("CARGO_BIN_EXE_stvla"))
}

fn assets() -> std::path::PathBuf {
    st_sim::assets::bundled_assets()
}

#[test]
fn render_writes_the_reference_formats() {
    let a = assets();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r");
    let st = stvla()
        .args(["sim", "--assets"])
        .arg(&a)
        .args([
            "render",
            "--task",
            "widowx_carrot_on_plate",
            "--episode",
            "3",
            "--out",
        ])
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    let depth = image::open(out.join("depth_mm.png")).unwrap();
    assert_eq!(depth.color(), image::ColorType::L16);
    assert_eq!((depth.width(), depth.height()), (640, 480));
    let seg = image::open(out.join("seg.png")).unwrap().into_luma8();
    assert!(seg.pixels().any(|p| p.0[0] == 2) && seg.pixels().any(|p| p.0[0] == 3));
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("state.json")).unwrap()).unwrap();
    assert_eq!(state["episode_id"], 3);
    assert_eq!(state["robot"]["qpos"].as_array().unwrap().len(), 8);
    assert!(state["source"]["pose_world"]["q_wxyz"].is_array());
}

#[test]
fn replay_writes_reference_keys() {
    let a = assets();
    let dir = tempfile::tempdir().unwrap();
    let acts = dir.path().join("a.json");
    std::fs::write(
        &acts,
        r#"{"actions": [[0.01,0,0,0,0,0,1],[0,0,-0.01,0,0,0.1,-1]]}"#,
    )
    .unwrap();
    let out = dir.path().join("r.json");
    let st = stvla()
        .args(["sim", "--assets"])
        .arg(&a)
        .args(["replay", "--task", "stack", "--episode", "2", "--actions"])
        .arg(&acts)
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let steps = r["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 2);
    for k in [
        "tcp_base",
        "tcp_target_base",
        "src_pose_world",
        "tgt_pose_world",
        "qpos",
        "is_src_obj_grasped",
        "success",
    ] {
        assert!(!steps[0][k].is_null(), "missing {k}");
    }
}

#[test]
fn run_and_record_in_primitive_mode() {
    let dir = tempfile::tempdir().unwrap();
    let none = dir.path().join("no-assets-here");
    std::fs::create_dir_all(&none).unwrap();
    // A folder without the layout is a clear error naming the file.
    let o = stvla()
        .args(["sim", "--assets"])
        .arg(&none)
        .args(["render", "--task", "spoon", "--out"])
        .arg(dir.path().join("x"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("no-assets-here")
            && err.contains("has no custom/ folder")
            && err.contains("--assets primitive"),
        "{err}"
    );
    assert!(!dir.path().join("x").exists());
    let run_out = dir.path().join("run");
    let o = stvla()
        .args([
            "sim",
            "--assets",
            "primitive",
            "run",
            "--task",
            "stack",
            "--episode",
            "1",
            "--out",
        ])
        .arg(&run_out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("primitive"));
    assert!(run_out.join("episode.gif").is_file());
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_out.join("metrics.json")).unwrap())
            .unwrap();
    assert_eq!(m["steps"].as_array().unwrap().len(), 60);
    assert!(m["sr"].is_boolean() && m["gcs"].is_boolean());
    let store = dir.path().join("store");
    let o = stvla()
        .args([
            "sim",
            "--assets",
            "primitive",
            "record",
            "--tasks",
            "stack",
            "--episodes",
            "0..2",
            "--width",
            "64",
            "--height",
            "48",
            "--out",
        ])
        .arg(&store)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = st_data::EpisodeStore::open(&store).unwrap();
    assert_eq!(s.len(), 2);
    let ep = s.read_episode(1).unwrap();
    assert_eq!(ep.steps.len(), 60);
    assert!(ep.steps[0].depth.is_some());
    assert_eq!(ep.instruction, "stack the green block on the yellow block");
    // Appending noisy demonstrations, successful ones only.
    let o = stvla()
        .args([
            "sim",
            "--assets",
            "primitive",
            "record",
            "--tasks",
            "carrot",
            "--episodes",
            "0,1",
        ])
        .args(["--width", "64", "--height", "48", "--seed", "3"])
        .args(["--action-noise", "0.004", "--only-successful", "--out"])
        .arg(&store)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    let stored: usize = out
        .split("stored ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no stored count in {out:?}"));
    let sr: usize = out
        .split("(SR ")
        .nth(1)
        .and_then(|r| r.split('/').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no SR in {out:?}"));
    // Some must succeed, or `stored == sr` would hold with nothing stored.
    assert!(sr >= 1 && stored == sr, "{out}");
    let s = st_data::EpisodeStore::open(&store).unwrap();
    assert_eq!(s.len(), 2 + stored);
    for i in 2..s.len() {
        let ep = s.read_episode(i).unwrap();
        assert_eq!(ep.meta.extra["action_noise_m"], "0.004");
        assert_eq!(ep.metrics["success"], st_core::episode::Metric::Bool(true));
    }
}

#[test]
fn bad_input_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    for (args, needle) in [
        (
            vec!["sim", "render", "--task", "banana", "--out"],
            "unknown task",
        ),
        (
            vec![
                "sim",
                "render",
                "--task",
                "spoon",
                "--episode",
                "24",
                "--out",
            ],
            "out of range",
        ),
    ] {
        let out = dir.path().join("o");
        let o = stvla()
            .env("STVLA_ASSETS", "")
            .env("STVLA_SHARED", dir.path())
            .args(&args)
            .arg(&out)
            .output()
            .unwrap();
        assert!(!o.status.success());
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(needle),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(!Path::new(&out).exists());
    }
    let acts = dir.path().join("a.json");
    std::fs::write(
        &acts,
        r#"{"actions": [[0.01,0,0,0,0,0,1],[0,0,NaN,0,0,0,1]]}"#,
    )
    .unwrap();
    let out = dir.path().join("r.json");
    let o = stvla()
        .args([
            "sim",
            "--assets",
            "primitive",
            "replay",
            "--task",
            "spoon",
            "--actions",
        ])
        .arg(&acts)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("a.json"));
    assert!(!out.exists());
}
