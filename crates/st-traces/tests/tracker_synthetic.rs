//! Lucas–Kanade on synthetic textured sequences with exactly known motion.
#![allow(clippy::unwrap_used, reason = "tests")]

mod tracker_common;

use st_traces::{grid_queries, GridConfig, LkConfig, LucasKanade, PointTracker};
use tracker_common::{median, Texture};

const W: usize = 160;
const H: usize = 128;

fn grid() -> Vec<[f32; 2]> {
    grid_queries(
        W,
        H,
        &GridConfig {
            size: 12,
            margin: Some(16.0),
        },
    )
}

/// Median endpoint error over visible points of the last frame, and the visible
/// fraction of the points whose true position stays well inside the image.
fn errors(
    frames: &[st_core::Rgb8Image],
    queries: &[[f32; 2]],
    truth: impl Fn(usize, [f32; 2]) -> [f32; 2],
) -> (f32, f32) {
    let refs: Vec<&st_core::Rgb8Image> = frames.iter().collect();
    let tr = LucasKanade::new(LkConfig::default())
        .track(&refs, queries)
        .unwrap();
    let last = frames.len() - 1;
    let mut errs = Vec::new();
    let mut inside = 0;
    let mut lost_inside = 0;
    for (i, q) in queries.iter().enumerate() {
        let t = truth(last, *q);
        // Points whose true path keeps the window inside the image must stay visible.
        if t[0] >= 10.0 && t[1] >= 10.0 && t[0] <= (W - 11) as f32 && t[1] <= (H - 11) as f32 {
            inside += 1;
            if !tr.visible[i][last] {
                lost_inside += 1;
            }
        }
        if tr.visible[i][last] {
            let p = tr.points[i][last];
            errs.push(((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2)).sqrt());
        }
    }
    (
        median(&errs),
        1.0 - lost_inside as f32 / inside.max(1) as f32,
    )
}

#[test]
fn subpixel_translations_median_error_below_a_tenth_of_a_pixel() {
    let tex = Texture::new(7);
    for &(dx, dy) in &[(0.3f32, -0.2f32), (1.7, 0.45), (-3.25, 2.6), (6.4, -5.1)] {
        let frames: Vec<_> = (0..5)
            .map(|t| {
                let (ox, oy) = (dx * t as f32, dy * t as f32);
                tex.render(W, H, move |x, y| [x - ox, y - oy])
            })
            .collect();
        let (med, vis) = errors(&frames, &grid(), |t, q| {
            [q[0] + dx * t as f32, q[1] + dy * t as f32]
        });
        eprintln!("translation ({dx}, {dy}) px/frame: median error {med:.4} px, visible {vis:.2}");
        assert!(med < 0.1, "translation ({dx}, {dy}): median error {med}");
        assert!(vis > 0.95, "translation ({dx}, {dy}): visible {vis}");
    }
}

#[test]
fn small_rotations_are_tracked() {
    let tex = Texture::new(11);
    let (cx, cy) = (W as f32 / 2.0, H as f32 / 2.0);
    let theta = 1.5f32.to_radians();
    let rot = |a: f32, p: [f32; 2]| {
        let (s, c) = a.sin_cos();
        let (dx, dy) = (p[0] - cx, p[1] - cy);
        [cx + c * dx - s * dy, cy + s * dx + c * dy]
    };
    let frames: Vec<_> = (0..5)
        .map(|t| tex.render(W, H, move |x, y| rot(-theta * t as f32, [x, y])))
        .collect();
    let (med, vis) = errors(&frames, &grid(), |t, q| rot(theta * t as f32, q));
    eprintln!("rotation 1.5 deg/frame: median error {med:.4} px, visible {vis:.2}");
    // The translational window model drifts under rotation; OpenCV's error here is similar.
    assert!(med < 0.3, "rotation: median error {med}");
    assert!(vis > 0.9, "rotation: visible {vis}");
}

#[test]
fn affine_warps_are_tracked() {
    let tex = Texture::new(23);
    let (cx, cy) = (W as f32 / 2.0, H as f32 / 2.0);
    // Per frame: x' = A (x - c) + c + b, composed t times (A^t, sum of A^k b).
    let a = [[1.015f32, 0.01], [-0.008, 0.99]];
    let b = [0.8f32, -0.6];
    let fwd = move |t: usize, p: [f32; 2]| {
        let mut q = [p[0] - cx, p[1] - cy];
        for _ in 0..t {
            q = [
                a[0][0] * q[0] + a[0][1] * q[1] + b[0],
                a[1][0] * q[0] + a[1][1] * q[1] + b[1],
            ];
        }
        [q[0] + cx, q[1] + cy]
    };
    let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    let inv = [
        [a[1][1] / det, -a[0][1] / det],
        [-a[1][0] / det, a[0][0] / det],
    ];
    let back = move |t: usize, p: [f32; 2]| {
        let mut q = [p[0] - cx, p[1] - cy];
        for _ in 0..t {
            let r = [q[0] - b[0], q[1] - b[1]];
            q = [
                inv[0][0] * r[0] + inv[0][1] * r[1],
                inv[1][0] * r[0] + inv[1][1] * r[1],
            ];
        }
        [q[0] + cx, q[1] + cy]
    };
    let frames: Vec<_> = (0..5)
        .map(|t| tex.render(W, H, move |x, y| back(t, [x, y])))
        .collect();
    let (med, vis) = errors(&frames, &grid(), fwd);
    eprintln!("affine warp: median error {med:.4} px, visible {vis:.2}");
    assert!(med < 0.15, "affine: median error {med}");
    assert!(vis > 0.9, "affine: visible {vis}");
}

#[test]
fn occluded_points_are_reported_not_visible() {
    let tex = Texture::new(5);
    // The occluder: another texture, finer grained.
    let other = Texture::with_wavelengths(99, 3.0, 12.0);
    // The scene translates by (1.2, 0.7) px a frame; from frame 2 on a static 48x40 patch of
    // another texture covers x in 56..104, y in 40..80.
    let (dx, dy) = (1.2f32, 0.7f32);
    let in_patch = |x: f32, y: f32| (56.0..104.0).contains(&x) && (40.0..80.0).contains(&y);
    let frames: Vec<_> = (0..5)
        .map(|t| {
            let (ox, oy) = (dx * t as f32, dy * t as f32);
            let mut img = tex.render(W, H, move |x, y| [x - ox, y - oy]);
            if t >= 2 {
                let patch = other.render(W, H, |x, y| [x, y]);
                for y in 0..H {
                    for x in 0..W {
                        if in_patch(x as f32, y as f32) {
                            img.set_pixel(x, y, patch.pixel(x, y));
                        }
                    }
                }
            }
            img
        })
        .collect();
    let refs: Vec<&st_core::Rgb8Image> = frames.iter().collect();
    let queries = grid_queries(
        W,
        H,
        &GridConfig {
            size: 20,
            margin: Some(12.0),
        },
    );
    let tr = LucasKanade::new(LkConfig::default())
        .track(&refs, &queries)
        .unwrap();
    let (mut covered, mut covered_lost, mut clear, mut clear_vis) = (0, 0, 0, 0);
    for (i, q) in queries.iter().enumerate() {
        // True position at frame 2, when the patch appears.
        let (x2, y2) = (q[0] + 2.0 * dx, q[1] + 2.0 * dy);
        let (x4, y4) = (q[0] + 4.0 * dx, q[1] + 4.0 * dy);
        // Most of the 21-px window covered.
        let deep = in_patch(x2 - 7.0, y2 - 7.0) && in_patch(x2 + 7.0, y2 + 7.0);
        let far = (0..=4).all(|t| {
            let (x, y) = (q[0] + t as f32 * dx, q[1] + t as f32 * dy);
            !(40.0..120.0).contains(&x) || !(24.0..96.0).contains(&y)
        }) && x4 < (W - 12) as f32
            && y4 < (H - 12) as f32;
        if deep {
            covered += 1;
            if !tr.visible[i][2] && !tr.visible[i][4] {
                covered_lost += 1;
            } else {
                eprintln!(
                    "covered but visible: query {q:?} truth2 ({x2}, {y2}) got {:?} {:?}",
                    tr.points[i], tr.visible[i]
                );
            }
        }
        if far {
            clear += 1;
            if tr.visible[i][4] {
                clear_vis += 1;
            }
        }
    }
    eprintln!("occlusion: {covered_lost}/{covered} covered points lost, {clear_vis}/{clear} clear points visible");
    assert!(covered >= 8 && clear >= 50, "{covered} {clear}");
    assert!(
        covered_lost as f32 >= 0.9 * covered as f32,
        "{covered_lost}/{covered}"
    );
    assert!(
        clear_vis as f32 >= 0.95 * clear as f32,
        "{clear_vis}/{clear}"
    );
}

#[test]
fn points_leaving_the_image_become_not_visible() {
    let tex = Texture::new(3);
    let frames: Vec<_> = (0..6)
        .map(|t| {
            let ox = 8.0 * t as f32;
            tex.render(W, H, move |x, y| [x - ox, y])
        })
        .collect();
    let refs: Vec<&st_core::Rgb8Image> = frames.iter().collect();
    let queries = vec![[150.0f32, 60.0], [40.0, 60.0]];
    let tr = LucasKanade::new(LkConfig::default())
        .track(&refs, &queries)
        .unwrap();
    // 150 + 8t leaves the 160-px-wide image by t = 2.
    assert!(tr.visible[0][0] && !tr.visible[0][2] && !tr.visible[0][5]);
    assert!(tr.visible[1].iter().all(|&v| v), "{:?}", tr.points[1]);
    assert!((tr.points[1][5][0] - 80.0).abs() < 0.1);
    // A lost point stays where it was last seen.
    assert_eq!(tr.points[0][5], tr.points[0][2]);
    // A query outside the image is never visible.
    let out = LucasKanade::new(LkConfig::default())
        .track(&refs, &[[-3.0, 10.0]])
        .unwrap();
    assert!(out.visible[0].iter().all(|&v| !v));
}

#[test]
fn textureless_points_are_rejected_by_the_min_eigenvalue_test() {
    let flat = st_core::Rgb8Image::from_raw(64, 64, vec![90; 64 * 64 * 3]).unwrap();
    let refs = vec![&flat, &flat];
    let tr = LucasKanade::new(LkConfig::default())
        .track(&refs, &[[32.0, 32.0]])
        .unwrap();
    assert!(!tr.visible[0][1]);
    let no_min_eig = LkConfig {
        min_eig_threshold: 0.0,
        ..LkConfig::default()
    };
    // With the threshold off, the zero-determinant guard still rejects it.
    let tr = LucasKanade::new(no_min_eig)
        .track(&refs, &[[32.0, 32.0]])
        .unwrap();
    assert!(!tr.visible[0][1]);
}

#[test]
fn bad_inputs_give_errors_naming_what_is_wrong() {
    let tex = Texture::new(1);
    let a = tex.render(64, 48, |x, y| [x, y]);
    let b = tex.render(60, 48, |x, y| [x, y]);
    let mut lk = LucasKanade::new(LkConfig::default());
    let e = lk.track(&[], &[[1.0, 1.0]]).unwrap_err().to_string();
    assert!(e.contains("frames"), "{e}");
    let e = lk
        .track(&[&a, &a, &b], &[[1.0, 1.0]])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("frame 2") && e.contains("64x48") && e.contains("60x48"),
        "{e}"
    );
    let e = lk
        .track(&[&a, &a], &[[1.0, f32::NAN]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("query 0"), "{e}");
    let bad = LkConfig {
        window: 1,
        ..LkConfig::default()
    };
    let e = LucasKanade::new(bad)
        .track(&[&a], &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("LkConfig.window"), "{e}");
    let bad = LkConfig {
        iterations: 0,
        ..LkConfig::default()
    };
    assert!(LucasKanade::new(bad).track(&[&a], &[]).is_err());
    // One frame: queries come back as they are.
    let tr = lk.track(&[&a], &[[3.0, 4.0]]).unwrap();
    assert_eq!(tr.points, vec![vec![[3.0, 4.0]]]);
    assert_eq!(tr.visible, vec![vec![true]]);
}

#[test]
fn tracking_is_deterministic() {
    let tex = Texture::new(8);
    let frames: Vec<_> = (0..4)
        .map(|t| tex.render(W, H, move |x, y| [x - 0.9 * t as f32, y + 0.4 * t as f32]))
        .collect();
    let refs: Vec<&st_core::Rgb8Image> = frames.iter().collect();
    let q = grid();
    let a = LucasKanade::new(LkConfig::default())
        .track(&refs, &q)
        .unwrap();
    let b = LucasKanade::new(LkConfig::default())
        .track(&refs, &q)
        .unwrap();
    assert_eq!(a, b);
}
