//! Trace selection rules: image bounds, visibility, activity, K, seeding, warm-up, window.
#![allow(clippy::unwrap_used, reason = "tests")]

use st_traces::{select_traces, ActivitySpan, NoTrace, SelectConfig, Tracks};

const W: usize = 100;
const H: usize = 80;

/// `frames` positions of a track starting at `start` and moving by `step` per frame.
fn line(start: [f32; 2], step: [f32; 2], frames: usize) -> Vec<[f32; 2]> {
    (0..frames)
        .map(|t| [start[0] + step[0] * t as f32, start[1] + step[1] * t as f32])
        .collect()
}

fn push(tracks: &mut Tracks, pts: Vec<[f32; 2]>) {
    tracks.visible.push(vec![true; pts.len()]);
    tracks.points.push(pts);
}

/// 12 frames: tracks 0..10 move by (2, 0) px a frame (active), 10..13 are still, 13 leaves the
/// image in its last frame, 14 is invisible in its last frame, 15 moves by exactly 1 px a frame.
fn scene(moving: usize) -> Tracks {
    let n = 12;
    let mut t = Tracks::default();
    for i in 0..moving {
        push(&mut t, line([5.0, 5.0 + 5.0 * i as f32], [2.0, 0.0], n));
    }
    for i in 0..3 {
        push(&mut t, line([60.0, 10.0 + 10.0 * i as f32], [0.0, 0.0], n));
    }
    push(&mut t, line([70.0, 40.0], [3.0, 0.0], n)); // x = 70 + 33 = 103 at the end: out
    push(&mut t, line([10.0, 70.0], [2.0, 0.0], n));
    let last = t.visible.len() - 1;
    t.visible[last][n - 1] = false;
    push(&mut t, line([10.0, 60.0], [0.5, 0.5], n)); // |dx| + |dy| = 1.0: not > 1
    t
}

#[test]
fn drops_leaving_invisible_and_inactive_then_samples_k() {
    let t = scene(10);
    let cfg = SelectConfig::default();
    let s = select_traces(&t, W, H, 7, &cfg).unwrap();
    assert_eq!(s.no_trace, None);
    assert_eq!(s.eligible, 14, "10 moving + 3 still + the 1-px track");
    assert_eq!(s.active, 10);
    assert_eq!(s.traces.len(), 5);
    let ids: Vec<usize> = s.traces.iter().map(|tr| tr.track).collect();
    let sorted = {
        let mut v = ids.clone();
        v.sort_unstable();
        v.dedup();
        v
    };
    assert_eq!(ids, sorted, "distinct, in increasing track order");
    assert!(ids.iter().all(|&i| i < 10), "{ids:?}");
    for tr in &s.traces {
        assert_eq!(tr.first_frame, 0, "all 12 buffered positions");
        assert_eq!(tr.points, t.points[tr.track]);
        assert!((tr.mean_displacement - 2.0).abs() < 1e-6);
    }
}

#[test]
fn k_or_fewer_active_gives_no_trace() {
    let cfg = SelectConfig::default();
    let s = select_traces(&scene(5), W, H, 7, &cfg).unwrap();
    assert!(s.traces.is_empty());
    assert_eq!(
        s.no_trace,
        Some(NoTrace::TooFewActive {
            active: 5,
            needed_more_than: 5
        })
    );
    let s = select_traces(&scene(6), W, H, 7, &cfg).unwrap();
    assert_eq!(s.traces.len(), 5);
    let s = select_traces(&scene(0), W, H, 7, &cfg).unwrap();
    assert_eq!(s.active, 0);
    assert!(s.traces.is_empty());
}

#[test]
fn warm_up_has_no_trace() {
    let cfg = SelectConfig::default();
    let t = scene(10);
    for step in 0..5 {
        let s = select_traces(&t, W, H, step, &cfg).unwrap();
        assert_eq!(s.no_trace, Some(NoTrace::WarmUp), "step {step}");
        assert!(s.traces.is_empty());
    }
    assert_eq!(select_traces(&t, W, H, 5, &cfg).unwrap().traces.len(), 5);
    let none = SelectConfig {
        warmup_steps: 0,
        ..cfg
    };
    assert_eq!(select_traces(&t, W, H, 0, &none).unwrap().traces.len(), 5);
}

#[test]
fn seeded_sampling_is_reproducible_and_varies() {
    let t = scene(10);
    let pick = |seed: u64, step: usize| -> Vec<usize> {
        let cfg = SelectConfig {
            seed,
            ..SelectConfig::default()
        };
        let s = select_traces(&t, W, H, step, &cfg).unwrap();
        s.traces.iter().map(|tr| tr.track).collect()
    };
    for step in 5..15 {
        assert_eq!(pick(3, step), pick(3, step));
    }
    let by_step: Vec<Vec<usize>> = (5..25).map(|s| pick(3, s)).collect();
    assert!(
        by_step.iter().any(|v| v != &by_step[0]),
        "steps draw differently"
    );
    let by_seed: Vec<Vec<usize>> = (0..20).map(|s| pick(s, 9)).collect();
    assert!(
        by_seed.iter().any(|v| v != &by_seed[0]),
        "seeds draw differently"
    );
    // Every active track gets chosen sometimes; no inactive one ever.
    let mut seen = [false; 16];
    for v in &by_seed {
        for &i in v {
            seen[i] = true;
        }
    }
    assert!(seen[..10].iter().all(|&s| s) && !seen[10..].iter().any(|&s| s));
}

#[test]
fn window_and_activity_span() {
    // 20 frames: a track that moves 3 px a frame in its first 10 frames, then stands still, and
    // one that is invisible in frame 0 only.
    let n = 20;
    let mut t = Tracks::default();
    let mut early = line([5.0, 5.0], [3.0, 0.0], 10);
    early.extend(std::iter::repeat_n([32.0, 5.0], 10));
    push(&mut t, early);
    push(&mut t, line([5.0, 20.0], [2.0, 0.0], n));
    t.visible[1][0] = false;
    let window = SelectConfig {
        num_traces: 1,
        window: Some(10),
        ..SelectConfig::default()
    };
    let s = select_traces(&t, W, H, 9, &window).unwrap();
    assert_eq!(
        (s.eligible, s.active),
        (2, 1),
        "only track 1 moves in the window"
    );
    let buffer = SelectConfig {
        activity_span: ActivitySpan::Buffer,
        ..window.clone()
    };
    let s = select_traces(&t, W, H, 9, &buffer).unwrap();
    // Over the buffer: track 0 averages 27/19 px > 1 (active), track 1 is invisible at frame 0.
    assert_eq!((s.eligible, s.active), (1, 1));
    // Window longer than the tracks: all positions are kept.
    let long = SelectConfig {
        num_traces: 1,
        window: Some(50),
        warmup_steps: 0,
        ..SelectConfig::default()
    };
    let mut two = Tracks::default();
    push(&mut two, line([1.0, 1.0], [2.0, 0.0], 4));
    push(&mut two, line([1.0, 9.0], [2.0, 0.0], 4));
    let s = select_traces(&two, W, H, 0, &long).unwrap();
    assert_eq!(s.traces.len(), 1);
    assert_eq!(s.traces[0].first_frame, 0);
    assert_eq!(s.traces[0].points.len(), 4);
    // Without a window (the default) a trace runs through the whole buffer; with one it keeps
    // the latest positions.
    let mut moving = Tracks::default();
    push(&mut moving, line([1.0, 1.0], [2.0, 0.0], n));
    push(&mut moving, line([1.0, 9.0], [2.0, 0.0], n));
    let whole = SelectConfig {
        num_traces: 1,
        warmup_steps: 0,
        ..SelectConfig::default()
    };
    let s = select_traces(&moving, W, H, 0, &whole).unwrap();
    assert_eq!((s.traces[0].first_frame, s.traces[0].points.len()), (0, n));
    let last10 = SelectConfig {
        window: Some(10),
        ..whole
    };
    let s = select_traces(&moving, W, H, 0, &last10).unwrap();
    assert_eq!(
        (s.traces[0].first_frame, s.traces[0].points.len()),
        (10, 10)
    );
}

#[test]
fn a_trace_starts_where_its_point_was_last_picked_up() {
    // 20 frames, three moving tracks: 0 is followed throughout, 1 is lost at frame 5 (so its
    // trace is frames 6..20), 2 leaves the image at frame 15 (a run of 4 < 10 positions: dropped).
    let n = 20;
    let mut t = Tracks::default();
    for y in [5.0, 20.0, 40.0] {
        push(&mut t, line([5.0, y], [2.0, 0.0], n));
    }
    t.visible[1][5] = false;
    t.points[2][15] = [-3.0, 40.0];
    let cfg = SelectConfig {
        num_traces: 1,
        warmup_steps: 0,
        ..SelectConfig::default()
    };
    let s = select_traces(&t, W, H, 0, &cfg).unwrap();
    assert_eq!((s.eligible, s.active), (2, 2));
    let mut firsts = Vec::new();
    for seed in 0..16 {
        let s = select_traces(
            &t,
            W,
            H,
            0,
            &SelectConfig {
                seed,
                ..cfg.clone()
            },
        )
        .unwrap();
        let tr = &s.traces[0];
        assert_eq!(tr.points, t.points[tr.track][tr.first_frame..]);
        firsts.push((tr.track, tr.first_frame));
    }
    firsts.sort_unstable();
    firsts.dedup();
    assert_eq!(firsts, [(0, 0), (1, 6)]);
    // A higher minimum drops the shorter run; TraceVLA's rule (window 10) keeps both.
    let strict = SelectConfig {
        min_positions: 15,
        ..cfg.clone()
    };
    assert_eq!(select_traces(&t, W, H, 0, &strict).unwrap().eligible, 1);
    let tracevla = SelectConfig {
        window: Some(10),
        ..cfg
    };
    assert_eq!(select_traces(&t, W, H, 0, &tracevla).unwrap().eligible, 2);
}

#[test]
fn bounds_are_tracevlas() {
    // x in [0, W), y in [0, H); a NaN position is outside.
    let mut t = Tracks::default();
    for p in [
        [0.0, 0.0],
        [W as f32 - 0.01, 5.0],
        [W as f32, 5.0],
        [-0.01, 5.0],
        [f32::NAN, 5.0],
    ] {
        let mut pts = line([10.0, 10.0], [2.0, 0.0], 5);
        pts[4] = p;
        push(&mut t, pts);
    }
    let cfg = SelectConfig {
        num_traces: 1,
        warmup_steps: 0,
        activity_span: ActivitySpan::Window,
        active_threshold: 0.0,
        ..SelectConfig::default()
    };
    let s = select_traces(&t, W, H, 0, &cfg).unwrap();
    assert_eq!(s.eligible, 2);
}

#[test]
fn bad_input_and_config() {
    let mut t = scene(10);
    t.points[3].pop();
    let e = select_traces(&t, W, H, 7, &SelectConfig::default()).unwrap_err();
    assert!(e.to_string().contains("track 3"), "{e}");
    let bad = SelectConfig {
        window: Some(1),
        ..SelectConfig::default()
    };
    let e = select_traces(&scene(10), W, H, 7, &bad).unwrap_err();
    assert!(e.to_string().contains("window"), "{e}");
    let bad = SelectConfig {
        min_positions: 1,
        ..SelectConfig::default()
    };
    let e = select_traces(&scene(10), W, H, 7, &bad).unwrap_err();
    assert!(e.to_string().contains("min_positions"), "{e}");
    let s = select_traces(&Tracks::default(), W, H, 7, &SelectConfig::default()).unwrap();
    assert_eq!(s.no_trace, Some(NoTrace::TooFewFrames));
}

#[test]
fn config_serde_has_the_spec_defaults() {
    let c: SelectConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(c, SelectConfig::default());
    assert_eq!(
        (
            c.num_traces,
            c.window,
            c.min_positions,
            c.active_threshold,
            c.warmup_steps
        ),
        (5, None, 10, 1.0, 5)
    );
    assert_eq!(c.activity_span, ActivitySpan::Window);
    let c: SelectConfig =
        serde_json::from_str(r#"{"activity_span": "buffer", "seed": 7}"#).unwrap();
    assert_eq!((c.activity_span, c.seed), (ActivitySpan::Buffer, 7));
    assert!(serde_json::from_str::<SelectConfig>(r#"{"k": 5}"#).is_err());
}
