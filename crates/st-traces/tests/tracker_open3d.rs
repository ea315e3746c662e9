//! Lucas–Kanade on the Open3D RGB-D sequence against ground truth from depth and camera poses.
//!
//! True correspondences: back-project a frame-0 pixel with its depth and the intrinsics
//! (fx = fy = 525, cx = 319.5, cy = 239.5), move it with the camera-to-world poses of
//! `trajectory.log` into frame t's camera and project it. Points whose depth is invalid, whose
//! projection leaves the image or is occluded in frame t (the depth there differs by more than
//! 3 %) are not scored. The same scoring of OpenCV's `calcOpticalFlowPyrLK` (same frames, points,
//! window and levels) is kept in `fixtures/open3d_opencv_lk.json`, written by
//! `tools/bench/lk_opencv.py --open3d-fixture`.
#![allow(clippy::unwrap_used, reason = "tests")]

mod tracker_common;

use std::path::Path;

use st_core::{io, DepthMap, Rgb8Image};
use st_traces::{grid_queries, GridConfig, LkConfig, LucasKanade, PointTracker};
use tracker_common::median;

const FX: f64 = 525.0;
const CX: f64 = 319.5;
const CY: f64 = 239.5;

fn read_poses(path: &Path) -> Vec<[[f64; 4]; 4]> {
    let text = std::fs::read_to_string(path).unwrap();
    let nums: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect())
        .collect();
    nums.chunks(5)
        .map(|c| {
            let mut m = [[0.0; 4]; 4];
            for r in 0..4 {
                for k in 0..4 {
                    m[r][k] = c[1 + r][k];
                }
            }
            m
        })
        .collect()
}

/// Inverse of a rigid 4x4 transform.
fn rigid_inv(m: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut r = [[0.0; 4]; 4];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = m[j][i];
        }
        r[i][3] = -(0..3).map(|j| m[j][i] * m[j][3]).sum::<f64>();
    }
    r[3][3] = 1.0;
    r
}

fn apply(m: &[[f64; 4]; 4], p: [f64; 3]) -> [f64; 3] {
    let mut o = [0.0; 3];
    for (i, oi) in o.iter_mut().enumerate() {
        *oi = m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2] + m[i][3];
    }
    o
}

/// The true position in frame `t` of integer pixel `q` of frame 0, if it is scoreable.
fn truth(
    q: [f32; 2],
    d0: &DepthMap,
    dt: &DepthMap,
    p0: &[[f64; 4]; 4],
    pt_inv: &[[f64; 4]; 4],
) -> Option<[f32; 2]> {
    let (u, v) = (q[0] as usize, q[1] as usize);
    let z = f64::from(d0.get(u, v));
    if !DepthMap::is_valid(z as f32) {
        return None;
    }
    let xc = [
        (f64::from(q[0]) - CX) / FX * z,
        (f64::from(q[1]) - CY) / FX * z,
        z,
    ];
    let c = apply(pt_inv, apply(p0, xc));
    if c[2] <= 0.0 {
        return None;
    }
    let (x, y) = (FX * c[0] / c[2] + CX, FX * c[1] / c[2] + CY);
    let (w, h) = (dt.width as f64, dt.height as f64);
    if x < 0.0 || y < 0.0 || x > w - 1.0 || y > h - 1.0 {
        return None;
    }
    let zt = f64::from(dt.get(x.round() as usize, y.round() as usize));
    if !DepthMap::is_valid(zt as f32) || (zt - c[2]).abs() > 0.03 * c[2] {
        return None;
    }
    Some([x as f32, y as f32])
}

/// Median endpoint errors per frame 1..=4 of the LK tracks over scoreable visible points, and
/// the visible fraction of scoreable points at the last frame.
fn score(dir: &Path, cfg: LkConfig) -> (Vec<f32>, f32) {
    let frames: Vec<Rgb8Image> = (0..5)
        .map(|i| io::load_rgb(&dir.join(format!("color/{i:05}.jpg"))).unwrap())
        .collect();
    let depth: Vec<DepthMap> = (0..5)
        .map(|i| io::load_depth_mm(&dir.join(format!("depth/{i:05}.png"))).unwrap())
        .collect();
    let poses = read_poses(&dir.join("trajectory.log"));
    assert_eq!(poses.len(), 5);
    // The default 30x30 grid, rounded to whole pixels so the frame-0 depth is exact.
    let queries: Vec<[f32; 2]> = grid_queries(640, 480, &GridConfig::default())
        .into_iter()
        .map(|p| [p[0].round(), p[1].round()])
        .collect();
    let refs: Vec<&Rgb8Image> = frames.iter().collect();
    let tr = LucasKanade::new(cfg).track(&refs, &queries).unwrap();
    let mut medians = Vec::new();
    let mut vis_frac = 0.0;
    for t in 1..5 {
        let pinv = rigid_inv(&poses[t]);
        let (mut errs, mut scoreable) = (Vec::new(), 0);
        for (i, q) in queries.iter().enumerate() {
            let Some(g) = truth(*q, &depth[0], &depth[t], &poses[0], &pinv) else {
                continue;
            };
            scoreable += 1;
            if tr.visible[i][t] {
                let p = tr.points[i][t];
                errs.push(((p[0] - g[0]).powi(2) + (p[1] - g[1]).powi(2)).sqrt());
            }
        }
        medians.push(median(&errs));
        vis_frac = errs.len() as f32 / scoreable as f32;
    }
    (medians, vis_frac)
}

#[test]
fn open3d_endpoint_error_is_bounded_and_no_worse_than_opencv() {
    let Some(dir) = st_testutil::shared_data("open3d_rgbd") else {
        return;
    };
    let fixture: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/open3d_opencv_lk.json"),
        )
        .unwrap(),
    )
    .unwrap();
    let cv: Vec<f32> = fixture["median_error_px"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect();
    // Like OpenCV: no forward-backward or appearance check.
    let plain = LkConfig {
        fb_threshold: 0.0,
        min_ncc: -1.0,
        ..LkConfig::default()
    };
    let (ours, vis) = score(&dir, plain);
    eprintln!(
        "open3d median endpoint error, frames 1-4: ours {ours:?} (visible {vis:.3}), OpenCV {cv:?}"
    );
    for t in 0..4 {
        assert!(ours[t] < 1.0, "frame {}: {}", t + 1, ours[t]);
        assert!(
            ours[t] <= cv[t] * 1.05 + 0.01,
            "frame {}: ours {} vs OpenCV {}",
            t + 1,
            ours[t],
            cv[t]
        );
    }
    assert!(vis > 0.9, "{vis}");
    // With the default checks the error of what stays visible is no larger.
    let (checked, vis_checked) = score(&dir, LkConfig::default());
    eprintln!("with checks: {checked:?} (visible {vis_checked:.3})");
    assert!(checked[3] <= ours[3] + 0.01, "{checked:?}");
    assert!(vis_checked > 0.7, "{vis_checked}");
}
