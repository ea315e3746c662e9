//! Streaming Lucas–Kanade: agreement with window mode, the buffer span, re-seeding, reset.
#![allow(clippy::unwrap_used, reason = "tests")]

mod tracker_common;

use st_core::Rgb8Image;
use st_traces::{grid_queries, GridConfig, LkConfig, LucasKanade, PointTracker, StreamingLk};
use tracker_common::Texture;

const W: usize = 128;
const H: usize = 96;

fn translating(n: usize, dx: f32, dy: f32, seed: u64) -> Vec<Rgb8Image> {
    let tex = Texture::new(seed);
    (0..n)
        .map(|t| {
            let (ox, oy) = (dx * t as f32, dy * t as f32);
            tex.render(W, H, move |x, y| [x - ox, y - oy])
        })
        .collect()
}

fn grid() -> GridConfig {
    GridConfig {
        size: 10,
        margin: None,
    }
}

#[test]
fn streaming_matches_window_mode_bit_for_bit() {
    let frames = translating(8, 1.3, -0.6, 4);
    let mut s = StreamingLk::new(LkConfig::default(), grid(), 30);
    for f in &frames {
        s.push(f).unwrap();
    }
    let st = s.tracks();
    let queries = grid_queries(W, H, &grid());
    let refs: Vec<&Rgb8Image> = frames.iter().collect();
    let wt = LucasKanade::new(LkConfig::default())
        .track(&refs, &queries)
        .unwrap();
    assert_eq!(st.num_frames(), 8);
    // Every grid point has texture, so the first 100 streaming tracks are the frame-0 seeds.
    assert!(st.len() >= 100);
    assert_eq!(st.points[..100], wt.points[..]);
    assert_eq!(st.visible[..100], wt.visible[..]);
    // Some points leave the image (x grows by 9 px); their slots are re-seeded later.
    let lost = wt.visible.iter().filter(|v| !v[7]).count();
    assert!(lost > 0);
    assert!(st.len() > 100, "lost slots were not re-seeded");
    for i in 100..st.len() {
        let born = st.visible[i].iter().position(|&v| v).unwrap();
        assert!(born > 0);
        assert!(st.visible[i][..born].iter().all(|&v| !v));
        assert!(st.points[i][..born]
            .iter()
            .all(|p| *p == st.points[i][born]));
    }
}

#[test]
fn tracks_span_the_last_buffer_frames() {
    let frames = translating(9, 0.8, 0.5, 6);
    let mut s = StreamingLk::new(LkConfig::default(), grid(), 4);
    let queries = grid_queries(W, H, &grid());
    let refs: Vec<&Rgb8Image> = frames.iter().collect();
    let wt = LucasKanade::new(LkConfig::default())
        .track(&refs, &queries)
        .unwrap();
    for (t, f) in frames.iter().enumerate() {
        s.push(f).unwrap();
        assert_eq!(s.pushed(), t + 1);
        let st = s.tracks();
        assert_eq!(st.num_frames(), (t + 1).min(4));
    }
    let st = s.tracks();
    // The tracks alive since frame 0 are the last 4 frames of the window-mode tracks.
    let mut matched = 0;
    for (i, w) in wt.points.iter().enumerate() {
        if wt.visible[i][8] {
            let j = st
                .points
                .iter()
                .position(|p| p[..] == w[5..])
                .expect("a window-mode track missing from the streaming span");
            assert_eq!(st.visible[j], wt.visible[i][5..]);
            matched += 1;
        }
    }
    assert!(matched > 50, "{matched}");
}

#[test]
fn reseeding_keeps_the_grid_populated() {
    // Fast motion: 5 px a frame to the right; points leave through the right edge.
    let frames = translating(14, 5.0, 0.0, 9);
    let mut s = StreamingLk::new(LkConfig::default(), grid(), 6);
    for f in &frames {
        s.push(f).unwrap();
        assert!(
            s.live_count() >= 95,
            "live {} after frame {}",
            s.live_count(),
            s.pushed()
        );
    }
    let st = s.tracks();
    // Dead tracks whose death lies inside the span are reported, visible=false after death.
    let died: Vec<usize> = (0..st.len())
        .filter(|&i| st.visible[i].iter().any(|&v| v) && !st.visible[i][5])
        .collect();
    assert!(!died.is_empty());
    for &i in &died {
        let last = st.visible[i].iter().rposition(|&v| v).unwrap();
        assert!(st.visible[i][last + 1..].iter().all(|&v| !v));
        assert!(st.points[i][last + 1..]
            .iter()
            .all(|p| *p == st.points[i][last]));
    }
    // Nothing entirely outside the span is kept.
    assert!(st.visible.iter().all(|v| v.iter().any(|&b| b)));
}

#[test]
fn reset_starts_a_new_episode_and_sizes_are_checked() {
    let frames = translating(3, 1.0, 1.0, 2);
    let mut s = StreamingLk::new(LkConfig::default(), grid(), 30);
    for f in &frames {
        s.push(f).unwrap();
    }
    let small = Rgb8Image::new(64, 48);
    let e = s.push(&small).unwrap_err().to_string();
    assert!(
        e.contains("frame 3") && e.contains("128x96") && e.contains("64x48"),
        "{e}"
    );
    s.reset();
    assert_eq!(s.pushed(), 0);
    assert!(s.tracks().is_empty());
    let tex = Texture::new(2);
    let f = tex.render(64, 48, |x, y| [x, y]);
    s.push(&f).unwrap();
    assert_eq!(s.tracks().num_frames(), 1);
    assert!(s.tracks().points.iter().all(|p| p[0][0] < 64.0));
    // Streaming is deterministic.
    let run = || {
        let mut s = StreamingLk::new(LkConfig::default(), grid(), 5);
        for f in &frames {
            s.push(f).unwrap();
        }
        s.tracks()
    };
    assert_eq!(run(), run());
    // A zero buffer and a bad config are errors on the first push.
    let mut z = StreamingLk::new(LkConfig::default(), grid(), 0);
    assert!(z
        .push(&frames[0])
        .unwrap_err()
        .to_string()
        .contains("buffer"));
    let bad = LkConfig {
        epsilon: f32::NAN,
        ..LkConfig::default()
    };
    let mut b = StreamingLk::new(bad, grid(), 5);
    assert!(b
        .push(&frames[0])
        .unwrap_err()
        .to_string()
        .contains("epsilon"));
}
