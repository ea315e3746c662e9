//! The whole Spatial Traces pipeline on the generated demo sequence, whose block motion and
//! depth are known exactly.
#![allow(clippy::unwrap_used, reason = "tests")]

use st_traces::depth_render::robust_nearest_depth;
use st_traces::{
    demo_sequence, DemoConfig, DemoFrame, DepthRenderConfig, DepthVariant, LkConfig, LucasKanade,
    SpatialTraces, SpatialTracesConfig, StepOutput, TrackerMode,
};

fn demo(frames: usize) -> Vec<DemoFrame> {
    demo_sequence(&DemoConfig {
        width: 128,
        height: 128,
        frames,
        ..DemoConfig::default()
    })
    .unwrap()
}

fn run(p: &mut SpatialTraces, frames: &[DemoFrame]) -> Vec<StepOutput> {
    frames
        .iter()
        .map(|f| p.step(f.rgb.clone(), f.depth.clone()).unwrap())
        .collect()
}

fn config(mode: TrackerMode, buffer: usize, variant: DepthVariant) -> SpatialTracesConfig {
    SpatialTracesConfig {
        buffer,
        mode,
        depth: DepthRenderConfig {
            variant,
            ..DepthRenderConfig::default()
        },
        ..SpatialTracesConfig::default()
    }
}

/// Checks the shape of every step's traces and counts their positions that lie on the block
/// (within `tol` px) in their own frame. Returns the steps with traces.
fn check_on_block(frames: &[DemoFrame], outs: &[StepOutput], tol: f32, kept: usize) -> usize {
    let (mut steps_with, mut on, mut total) = (0usize, 0usize, 0usize);
    let (mut last_on, mut last_total) = (0usize, 0usize);
    for o in outs {
        if o.traces.is_empty() {
            continue;
        }
        steps_with += 1;
        assert_eq!(o.traces.len(), 5, "step {}", o.step);
        for tr in &o.traces {
            let len = tr.points.len();
            let most = kept.min(o.step + 1);
            assert!(len <= most && len >= most.min(10), "step {}: {len}", o.step);
            for (k, p) in tr.points.iter().enumerate() {
                let f = o.buffer_start + tr.first_frame + k;
                let [x0, y0, x1, y1] = frames[f].block;
                let inside =
                    p[0] >= x0 - tol && p[0] <= x1 + tol && p[1] >= y0 - tol && p[1] <= y1 + tol;
                total += 1;
                on += usize::from(inside);
                if k + 1 == tr.points.len() {
                    last_total += 1;
                    last_on += usize::from(inside);
                }
            }
            // The last position is in the current frame.
            assert_eq!(
                o.buffer_start + tr.first_frame + tr.points.len() - 1,
                o.step
            );
        }
    }
    eprintln!(
        "{steps_with} steps with traces, {on}/{total} positions and {last_on}/{last_total} \
         current positions on the block"
    );
    // The tolerance is half the Lucas-Kanade window (21 px): a table point whose window
    // straddles the block's edge is dragged along with the block, just outside it.
    assert!(
        last_on * 10 >= last_total * 9,
        "only {last_on} of {last_total} current positions on the block"
    );
    assert!(
        on * 10 >= total * 9,
        "only {on} of {total} trace positions on the block"
    );
    steps_with
}

#[test]
fn streaming_traces_follow_the_block_and_variant_c_is_exact() {
    let frames = demo(30);
    let mut p = SpatialTraces::new(
        config(TrackerMode::Streaming, 30, DepthVariant::C),
        LkConfig::default(),
    )
    .unwrap();
    let outs = run(&mut p, &frames);
    for o in &outs[..5] {
        assert!(o.traces.is_empty(), "warm-up step {}", o.step);
        assert_eq!(
            o.traced_depth, frames[o.step].depth,
            "warm-up depth untouched"
        );
    }
    let with = check_on_block(&frames, &outs, 10.5, 30);
    assert!(
        with >= 20,
        "only {with} of 25 steps after the warm-up have traces"
    );
    for o in outs.iter().filter(|o| !o.traces.is_empty()) {
        let input = &frames[o.step].depth;
        let nearest = robust_nearest_depth(input, 1.0).unwrap();
        assert_eq!(o.nearest_depth, Some(nearest));
        let mut changed = 0;
        for (a, b) in o.traced_depth.data.iter().zip(&input.data) {
            if a != b {
                assert_eq!(*a, nearest);
                changed += 1;
            }
        }
        assert!(
            changed > 20,
            "step {}: only {changed} pixels traced",
            o.step
        );
    }
}

#[test]
fn window_mode_and_variant_a_follow_the_block() {
    let frames = demo(16);
    let mut p = SpatialTraces::new(
        config(TrackerMode::Window, 7, DepthVariant::A),
        LkConfig::default(),
    )
    .unwrap();
    let outs = run(&mut p, &frames);
    let with = check_on_block(&frames, &outs, 10.5, 7);
    assert!(with >= 9, "only {with} of 11 steps have traces");
    // Variant A: every changed pixel takes a value of one of the buffered depth maps.
    for o in outs.iter().filter(|o| !o.traces.is_empty()) {
        let input = &frames[o.step].depth;
        for (i, (a, b)) in o.traced_depth.data.iter().zip(&input.data).enumerate() {
            if a != b {
                let from_buffer = (o.buffer_start..o.step).any(|f| frames[f].depth.data[i] == *a);
                assert!(from_buffer, "step {} pixel {i}", o.step);
            }
        }
    }
    // Any PointTracker plugs into window mode.
    let mut q = SpatialTraces::with_tracker(
        config(TrackerMode::Streaming, 7, DepthVariant::A),
        Box::new(LucasKanade::new(LkConfig::default())),
    )
    .unwrap();
    assert_eq!(q.config().mode, TrackerMode::Window);
    assert_eq!(run(&mut q, &frames), outs);
}

#[test]
fn the_buffer_sets_the_trace_length() {
    // A trace runs through the buffer: 15 and 30 frames give different traces (with TraceVLA's
    // 10-position window they were the same for any buffer of 10 or more).
    let frames = demo(24);
    let traces = |buffer: usize, window: Option<usize>| {
        let mut cfg = config(TrackerMode::Streaming, buffer, DepthVariant::C);
        cfg.select.window = window;
        let mut p = SpatialTraces::new(cfg, LkConfig::default()).unwrap();
        let outs = run(&mut p, &frames);
        outs.into_iter().map(|o| o.traces).collect::<Vec<_>>()
    };
    let (b15, b30) = (traces(15, None), traces(30, None));
    let lengths = |t: &[Vec<st_traces::Trace>]| -> Vec<usize> {
        t.iter()
            .map(|s| s.first().map_or(0, |tr| tr.points.len()))
            .collect()
    };
    let (l15, l30) = (lengths(&b15), lengths(&b30));
    assert!(l15.iter().all(|&n| n == 0 || n <= 15), "{l15:?}");
    assert!(l30.iter().any(|&n| n > 15), "{l30:?}");
    assert_ne!(b15, b30);
    // The positions drawn (track ids and buffer offsets differ with the buffer).
    let drawn = |t: Vec<Vec<st_traces::Trace>>| -> Vec<Vec<Vec<[f32; 2]>>> {
        t.into_iter()
            .map(|s| s.into_iter().map(|tr| tr.points).collect())
            .collect()
    };
    assert_eq!(
        drawn(traces(15, Some(10))),
        drawn(traces(30, Some(10))),
        "a 10-position window hides the buffer length"
    );
}

#[test]
fn same_seed_same_output_and_reset_starts_over() {
    let frames = demo(14);
    let cfg = config(TrackerMode::Streaming, 15, DepthVariant::C);
    let mut a = SpatialTraces::new(cfg.clone(), LkConfig::default()).unwrap();
    let mut b = SpatialTraces::new(cfg, LkConfig::default()).unwrap();
    let first = run(&mut a, &frames);
    assert_eq!(first, run(&mut b, &frames));
    a.reset();
    assert_eq!(a.steps(), 0);
    assert!(a.buffer().is_empty());
    assert_eq!(
        run(&mut a, &frames),
        first,
        "a reset pipeline equals a fresh one"
    );
}

#[test]
fn bad_frames_are_errors() {
    let frames = demo(2);
    for mode in [TrackerMode::Streaming, TrackerMode::Window] {
        let mut p =
            SpatialTraces::new(config(mode, 30, DepthVariant::C), LkConfig::default()).unwrap();
        p.step(frames[0].rgb.clone(), frames[0].depth.clone())
            .unwrap();
        let small = st_core::Rgb8Image::new(64, 64);
        let e = p
            .step(small, st_core::DepthMap::filled(64, 64, 1.0))
            .unwrap_err();
        assert!(e.to_string().contains("expected 128x128"), "{e}");
        let e = p
            .step(
                frames[1].rgb.clone(),
                st_core::DepthMap::filled(64, 64, 1.0),
            )
            .unwrap_err();
        assert!(e.to_string().contains("depth map"), "{e}");
    }
    let bad = SpatialTracesConfig {
        buffer: 1,
        ..SpatialTracesConfig::default()
    };
    assert!(SpatialTraces::new(bad, LkConfig::default()).is_err());
}
