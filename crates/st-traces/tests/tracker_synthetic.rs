//! Lucas–Kanade on synthetic textured sequences with exactly known motion.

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
