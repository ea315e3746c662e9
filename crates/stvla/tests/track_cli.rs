//! `stvla track` end to end: a generated folder with known motion, and bad input.
#![allow(clippy::unwrap_used, reason = "tests")]

use std::path::Path;
use std::process::{Command, Output};

use st_core::{io, Rgb8Image};

fn stvla(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_stvla"))
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A smooth texture shifted by `(ox, oy)`.
fn frame(w: usize, h: usize, ox: f32, oy: f32) -> Rgb8Image {
    let waves = [
        [0.31f32, 0.12, 0.5, 30.0],
        [-0.17, 0.41, 1.9, 25.0],
        [0.52, -0.33, 4.0, 18.0],
        [0.07, 0.23, 2.7, 28.0],
        [-0.44, -0.09, 0.3, 15.0],
    ];
    let mut img = Rgb8Image::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let (sx, sy) = (x as f32 - ox, y as f32 - oy);
            let v: f32 = waves
                .iter()
                .map(|k| k[3] * (k[0] * sx + k[1] * sy + k[2]).sin())
                .sum();
            let g = (128.0 + v).clamp(0.0, 255.0).round() as u8;
            img.set_pixel(x, y, [g, g / 2 + 40, 255 - g]);
        }
    }
    img
}

/// Writes `n` frames moving by (1.5, -0.75) px a frame as PNG (and the third as JPEG when asked).
fn write_frames(dir: &Path, n: usize, w: usize, h: usize) {
    std::fs::create_dir_all(dir).unwrap();
    for t in 0..n {
        let img = frame(w, h, 1.5 * t as f32, -0.75 * t as f32);
        io::save_rgb_png(&dir.join(format!("{t:04}.png")), &img).unwrap();
    }
}

#[test]
fn tracks_a_generated_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let frames = tmp.path().join("frames");
    write_frames(&frames, 6, 96, 80);
    // A non-image file in the folder is ignored.
    std::fs::write(frames.join("notes.txt"), "not a frame").unwrap();
    let q = tmp.path().join("q.json");
    std::fs::write(&q, r#"{"points": [[40, 40], [60.5, 30.25], [-5, 10]]}"#).unwrap();
    let out = tmp.path().join("t.json");
    let o = stvla(&[
        "track",
        "--frames",
        frames.to_str().unwrap(),
        "--queries",
        q.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let tracks = v["tracks"].as_array().unwrap();
    let visible = v["visible"].as_array().unwrap();
    assert_eq!(tracks.len(), 3);
    assert_eq!(visible.len(), 3);
    for (i, start) in [[40.0f64, 40.0], [60.5, 30.25]].iter().enumerate() {
        let tr = tracks[i].as_array().unwrap();
        assert_eq!(tr.len(), 6);
        for (t, p) in tr.iter().enumerate() {
            let (x, y) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
            let (ex, ey) = (start[0] + 1.5 * t as f64, start[1] - 0.75 * t as f64);
            assert!(
                (x - ex).abs() < 0.15 && (y - ey).abs() < 0.15,
                "point {i} frame {t}: {x},{y}"
            );
            assert_eq!(visible[i][t], true);
        }
    }
    // The query outside the image is never visible.
    assert!(visible[2].as_array().unwrap().iter().all(|b| b == false));
}

fn expect_failure(args: &[&str], needles: &[&str]) {
    let o = stvla(args);
    assert!(!o.status.success(), "expected failure for {args:?}");
    let e = stderr(&o);
    assert!(e.starts_with("stvla: "), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    for n in needles {
        assert!(e.contains(n), "expected {n:?} in: {e}");
    }
}

#[test]
fn bad_input_is_reported_with_the_file_and_what_was_expected() {
    let tmp = tempfile::tempdir().unwrap();
    let good = tmp.path().join("good");
    write_frames(&good, 3, 64, 48);
    let q = tmp.path().join("q.json");
    std::fs::write(&q, r#"{"points": [[20, 20]]}"#).unwrap();
    let out = tmp.path().join("t.json");
    let (q_s, out_s) = (q.to_str().unwrap(), out.to_str().unwrap());

    // Empty folder.
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    expect_failure(
        &[
            "track",
            "--frames",
            empty.to_str().unwrap(),
            "--queries",
            q_s,
            "--out",
            out_s,
        ],
        &["empty", "expected PNG or JPEG frames"],
    );
    // Missing folder.
    let missing = tmp.path().join("missing");
    expect_failure(
        &[
            "track",
            "--frames",
            missing.to_str().unwrap(),
            "--queries",
            q_s,
            "--out",
            out_s,
        ],
        &["missing", "cannot read the frames folder"],
    );
    // Frames of different sizes.
    let mixed = tmp.path().join("mixed");
    write_frames(&mixed, 2, 64, 48);
    io::save_rgb_png(&mixed.join("0002.png"), &frame(60, 48, 0.0, 0.0)).unwrap();
    expect_failure(
        &[
            "track",
            "--frames",
            mixed.to_str().unwrap(),
            "--queries",
            q_s,
            "--out",
            out_s,
        ],
        &["0002.png", "expected 64x48", "got 60x48"],
    );
    // A file that is not an image.
    let broken = tmp.path().join("broken");
    write_frames(&broken, 2, 64, 48);
    std::fs::write(broken.join("0001.png"), b"not a png").unwrap();
    expect_failure(
        &[
            "track",
            "--frames",
            broken.to_str().unwrap(),
            "--queries",
            q_s,
            "--out",
            out_s,
        ],
        &["0001.png"],
    );
    // Malformed query JSON, a wrong key, a point with three numbers.
    let g = good.to_str().unwrap();
    for (name, text) in [
        ("bad1.json", "{\"points\": [[1, 2]"),
        ("bad2.json", r#"{"pts": [[1, 2]]}"#),
        ("bad3.json", r#"{"points": [[1, 2, 3]]}"#),
    ] {
        let p = tmp.path().join(name);
        std::fs::write(&p, text).unwrap();
        expect_failure(
            &[
                "track",
                "--frames",
                g,
                "--queries",
                p.to_str().unwrap(),
                "--out",
                out_s,
            ],
            &[name, "expected JSON {\"points\": [[x, y], ...]}"],
        );
    }
    // A missing query file.
    expect_failure(
        &[
            "track",
            "--frames",
            g,
            "--queries",
            "/nonexistent/q.json",
            "--out",
            out_s,
        ],
        &["/nonexistent/q.json"],
    );
    // A bad tracker parameter.
    expect_failure(
        &[
            "track",
            "--frames",
            g,
            "--queries",
            q_s,
            "--out",
            out_s,
            "--window",
            "1",
        ],
        &["LkConfig.window"],
    );
    assert!(!out.exists(), "no output may be written on failure");
}
