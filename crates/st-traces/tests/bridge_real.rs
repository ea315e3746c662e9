//! The real Bridge videos through the whole pipeline: after the warm-up the traces lie on the
//! moving arm (and what it carries), not on the still background.
//!
//! Criterion: the camera is fixed, so the per-pixel median of a video's gray frames is its still
//! background. A pixel of frame `f` is *moving* when some pixel within 6 px of it differs from
//! the background by more than 25 gray levels. Every drawn trace position `k` belongs to frame
//! `f = buffer_start + first_frame + k`; at least 90 % of them must be moving pixels of that
//! frame, and at least 40 % of the steps after the warm-up must have traces (the rest have 5 or
//! fewer active tracks: the arm pauses). Set `ST_TRACES_DUMP=DIR` to write
//! the frames with their traces drawn for a look.
#![allow(clippy::unwrap_used, reason = "tests")]

use std::path::Path;

use st_core::{io, DepthMap, GrayImage, Rgb8Image};
use st_traces::{
    draw_traces_rgb, LkConfig, RgbRenderConfig, SpatialTraces, SpatialTracesConfig, TrackerMode,
};

fn frames(dir: &Path) -> Vec<Rgb8Image> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    files.sort();
    files.iter().map(|p| io::load_rgb(p).unwrap()).collect()
}

fn median_background(grays: &[GrayImage]) -> Vec<f32> {
    let n = grays[0].data.len();
    let mut col = vec![0.0f32; grays.len()];
    (0..n)
        .map(|i| {
            for (c, g) in col.iter_mut().zip(grays) {
                *c = g.data[i];
            }
            col.sort_unstable_by(f32::total_cmp);
            col[col.len() / 2]
        })
        .collect()
}

/// Moving-pixel mask of one frame, dilated by `r` px (separable max filter).
fn moving_mask(gray: &GrayImage, bg: &[f32], thresh: f32, r: usize) -> Vec<bool> {
    let (w, h) = (gray.width, gray.height);
    let raw: Vec<bool> = gray
        .data
        .iter()
        .zip(bg)
        .map(|(a, b)| (a - b).abs() > thresh)
        .collect();
    let mut rows = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let (a, b) = (x.saturating_sub(r), (x + r).min(w - 1));
            rows[y * w + x] = (a..=b).any(|xx| raw[y * w + xx]);
        }
    }
    let mut out = vec![false; w * h];
    for y in 0..h {
        let (a, b) = (y.saturating_sub(r), (y + r).min(h - 1));
        for x in 0..w {
            out[y * w + x] = (a..=b).any(|yy| rows[yy * w + x]);
        }
    }
    out
}

fn check_video(name: &str) {
    let Some(dir) = st_testutil::shared_data(&format!("bridge_videos/{name}")) else {
        return;
    };
    let rgbs = frames(&dir);
    assert!(rgbs.len() > 30, "{name}: {} frames", rgbs.len());
    let grays: Vec<GrayImage> = rgbs.iter().map(Rgb8Image::to_gray).collect();
    let bg = median_background(&grays);
    let masks: Vec<Vec<bool>> = grays.iter().map(|g| moving_mask(g, &bg, 25.0, 6)).collect();
    let (w, h) = (rgbs[0].width, rgbs[0].height);
    let cfg = SpatialTracesConfig {
        mode: TrackerMode::Streaming,
        ..SpatialTracesConfig::default()
    };
    // On these compressed real videos OpenCV's default minimum eigenvalue (1e-4) keeps points of
    // the low-texture wall and panel whose jitter alone exceeds 1 px a step; a stricter texture
    // test and forward-backward check keep the tracks that really move.
    let lk = LkConfig {
        min_eig_threshold: 3e-3,
        fb_threshold: 0.5,
        ..LkConfig::default()
    };
    let mut p = SpatialTraces::new(cfg, lk).unwrap();
    let dump = std::env::var_os("ST_TRACES_DUMP").map(|d| Path::new(&d).join(name));
    if let Some(d) = &dump {
        std::fs::create_dir_all(d).unwrap();
    }
    let (mut on, mut total, mut with, mut after_warmup) = (0usize, 0usize, 0usize, 0usize);
    for (i, rgb) in rgbs.iter().enumerate() {
        let out = p.step(rgb.clone(), DepthMap::filled(w, h, 1.0)).unwrap();
        if i >= 5 {
            after_warmup += 1;
        } else {
            assert!(
                out.traces.is_empty(),
                "{name}: trace during the warm-up at step {i}"
            );
        }
        if !out.traces.is_empty() {
            with += 1;
        }
        for tr in &out.traces {
            for (k, q) in tr.points.iter().enumerate() {
                let f = out.buffer_start + tr.first_frame + k;
                let (x, y) = (q[0].round() as usize, q[1].round() as usize);
                total += 1;
                if masks[f][y.min(h - 1) * w + x.min(w - 1)] {
                    on += 1;
                }
            }
        }
        if let Some(d) = &dump {
            let im = draw_traces_rgb(rgb, &out.traces, &RgbRenderConfig::default()).unwrap();
            io::save_rgb_png(&d.join(format!("{i:04}.png")), &im).unwrap();
        }
    }
    let frac = on as f64 / total.max(1) as f64;
    eprintln!(
        "{name}: {with}/{after_warmup} steps after warm-up with traces, {on}/{total} trace \
         positions on moving pixels ({:.1} %)",
        100.0 * frac
    );
    assert!(
        with * 10 >= after_warmup * 4,
        "{name}: only {with} of {after_warmup} steps have traces"
    );
    assert!(
        total >= 5 * 10 * with / 2,
        "{name}: too few trace positions ({total})"
    );
    assert!(
        frac >= 0.9,
        "{name}: only {:.1} % of trace positions on the arm",
        100.0 * frac
    );
}

#[test]
fn bridge_real_1_traces_lie_on_the_arm() {
    check_video("bridge_real_1");
}

#[test]
fn bridge_real_2_traces_lie_on_the_arm() {
    check_video("bridge_real_2");
}
