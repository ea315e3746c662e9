//! `stvla trace` end to end: the demo, a folder of frames with depth, and bad input.
#![allow(clippy::unwrap_used, reason = "tests")]

use std::path::Path;
use std::process::{Command, Output};

use st_core::{io, DepthMap, Rgb8Image};

fn stvla(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_stvla"))
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn count(dir: &Path) -> usize {
    std::fs::read_dir(dir).unwrap().count()
}

#[test]
fn demo_writes_every_output_and_is_deterministic() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |name: &str| {
        let out = tmp.path().join(name);
        let o = stvla(&[
            "trace",
            "--demo",
            "--demo-size",
            "96",
            "--demo-frames",
            "16",
            "--buffer",
            "15",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(stdout.contains("contact_sheet.png"), "{stdout}");
        out
    };
    let a = run("a");
    for sub in [
        "rgb",
        "depth_vis",
        "depth_mm",
        "traces",
        "input/frames",
        "input/depth",
    ] {
        assert_eq!(count(&a.join(sub)), 16, "{sub}");
    }
    let sheet = io::load_rgb(&a.join("contact_sheet.png")).unwrap();
    assert!(sheet.width > 96 && sheet.height > 0);
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 16);
    assert!(
        summary["steps_with_traces"].as_u64().unwrap() >= 5,
        "{summary}"
    );
    // Warm-up: step 0 has no trace and its depth is the input depth, untouched.
    let s0: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("traces/0000.json")).unwrap()).unwrap();
    assert_eq!(s0["no_trace"]["kind"], "warm_up");
    assert_eq!(
        io::load_depth_mm(&a.join("depth_mm/0000.png")).unwrap(),
        io::load_depth_mm(&a.join("input/depth/0000.png")).unwrap()
    );
    // A later step with traces: K = 5 traces, each through the buffer from where its point was
    // picked up (10 to 16 positions) to the current frame, and the traced depth differs.
    let s15: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("traces/0015.json")).unwrap()).unwrap();
    let traces = s15["traces"].as_array().unwrap();
    assert_eq!(traces.len(), 5, "{s15}");
    for t in traces {
        let n = t["points"].as_array().unwrap().len();
        assert!((10..=16).contains(&n), "{t}");
        assert_eq!(t["frames"][n - 1], 15, "{t}");
    }
    assert_ne!(
        io::load_depth_mm(&a.join("depth_mm/0015.png")).unwrap(),
        io::load_depth_mm(&a.join("input/depth/0015.png")).unwrap()
    );
    // Same inputs, same seed: bit-identical outputs.
    let b = run("b");
    for f in [
        "traces/0015.json",
        "depth_mm/0015.png",
        "rgb/0015.png",
        "contact_sheet.png",
    ] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f}"
        );
    }
    // Re-running on the demo's own inputs as files gives the same traces.
    let c = tmp.path().join("c");
    let o = stvla(&[
        "trace",
        "--frames",
        a.join("input/frames").to_str().unwrap(),
        "--depth",
        a.join("input/depth").to_str().unwrap(),
        "--buffer",
        "15",
        "--out",
        c.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = |d: &Path| -> serde_json::Value {
        let v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.join("traces/0015.json")).unwrap()).unwrap();
        v["traces"].clone()
    };
    assert_eq!(t(&a), t(&c));
}

fn write_frames(dir: &Path, sizes: &[(usize, usize)]) {
    std::fs::create_dir_all(dir).unwrap();
    for (i, &(w, h)) in sizes.iter().enumerate() {
        let mut im = Rgb8Image::new(w, h);
        for y in 0..h {
            for x in 0..w {
                im.set_pixel(x, y, [(x * 7 + y * 3) as u8, (x * y) as u8, 90]);
            }
        }
        io::save_rgb_png(&dir.join(format!("{i:04}.png")), &im).unwrap();
    }
}

#[test]
fn bad_input_is_named_and_fails() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let out = out.to_str().unwrap();

    let missing = tmp.path().join("missing");
    let o = stvla(&["trace", "--frames", missing.to_str().unwrap(), "--out", out]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("missing") && stderr(&o).contains("cannot read"),
        "{}",
        stderr(&o)
    );

    // Sizes that used to abort allocating are refused before any work.
    for (flag, v, needle) in [
        ("--grid-size", "100000", "grid_size"),
        ("--demo-size", "100000", "100000"),
        ("--buffer", "100000", "buffer"),
    ] {
        let o = stvla(&["trace", "--demo", flag, v, "--out", out]);
        let e = stderr(&o);
        assert!(
            !o.status.success() && e.contains(needle) && !e.contains("panicked"),
            "{flag} {v}: {e}"
        );
        assert!(!e.contains("spatial traces: spatial traces"), "{e}");
    }

    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    std::fs::write(empty.join("notes.txt"), b"x").unwrap();
    let o = stvla(&["trace", "--frames", empty.to_str().unwrap(), "--out", out]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("empty") && stderr(&o).contains("no frames"),
        "{}",
        stderr(&o)
    );

    let mixed = tmp.path().join("mixed");
    write_frames(&mixed, &[(64, 48), (64, 48), (60, 48)]);
    let o = stvla(&["trace", "--frames", mixed.to_str().unwrap(), "--out", out]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("0002.png") && e.contains("expected 64x48"),
        "{e}"
    );

    let frames = tmp.path().join("frames");
    write_frames(&frames, &[(64, 48), (64, 48), (64, 48)]);
    let depth = tmp.path().join("depth");
    std::fs::create_dir_all(&depth).unwrap();
    for i in 0..2 {
        io::save_depth_mm(
            &depth.join(format!("{i:04}.png")),
            &DepthMap::filled(64, 48, 1.0),
        )
        .unwrap();
    }
    let args = [
        "trace",
        "--frames",
        frames.to_str().unwrap(),
        "--depth",
        depth.to_str().unwrap(),
        "--out",
        out,
    ];
    let o = stvla(&args);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("2 depth maps, expected 3"), "{e}");

    // Right count, wrong size.
    io::save_depth_mm(&depth.join("0002.png"), &DepthMap::filled(32, 48, 1.0)).unwrap();
    let o = stvla(&args);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("0002.png") && e.contains("depth map is 32x48"),
        "{e}"
    );

    // A corrupt frame names its file.
    std::fs::write(frames.join("0001.png"), b"not a png").unwrap();
    let o = stvla(&["trace", "--frames", frames.to_str().unwrap(), "--out", out]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("0001.png"), "{}", stderr(&o));

    // Bad parameters are refused with the parameter's name.
    let o = stvla(&["trace", "--demo", "--buffer", "1", "--out", out]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("buffer"), "{}", stderr(&o));
}
