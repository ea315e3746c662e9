//! Traces into depth, variants A, B and C, on hand-made depth maps with exact pixel values.
#![allow(clippy::unwrap_used, reason = "tests")]

use st_core::DepthMap;
use st_traces::depth_render::robust_nearest_depth;
use st_traces::{draw_traces_into_depth, DepthRenderConfig, DepthVariant, Trace};

fn trace(first_frame: usize, points: &[[f32; 2]]) -> Trace {
    Trace {
        track: 0,
        first_frame,
        points: points.to_vec(),
        mean_displacement: 2.0,
    }
}

fn cfg(variant: DepthVariant) -> DepthRenderConfig {
    DepthRenderConfig {
        variant,
        ..DepthRenderConfig::default()
    }
}

/// The map as rows of values, for readable comparisons.
fn rows(d: &DepthMap) -> Vec<Vec<f32>> {
    d.data.chunks(d.width).map(<[f32]>::to_vec).collect()
}

#[test]
fn variant_c_writes_the_robust_minimum_on_exact_pixels() {
    // 6x4 map at 2.0 m with one near pixel (0.5 m) and one invalid pixel.
    let mut current = DepthMap::filled(6, 4, 2.0);
    current.set(5, 3, 0.5);
    current.set(0, 0, 0.0);
    let t = trace(0, &[[1.0, 1.0], [4.0, 1.0]]);
    let c = DepthRenderConfig {
        nearest_percentile: 0.0,
        ..cfg(DepthVariant::C)
    };
    let out = draw_traces_into_depth(&[&current], &[t], &c).unwrap();
    assert_eq!(out.nearest, Some(0.5));
    assert_eq!(
        rows(&out.depth),
        vec![
            vec![0.0, 2.0, 2.0, 2.0, 2.0, 2.0],
            vec![2.0, 0.5, 0.5, 0.5, 0.5, 2.0],
            vec![2.0, 2.0, 2.0, 2.0, 2.0, 2.0],
            vec![2.0, 2.0, 2.0, 2.0, 2.0, 0.5],
        ]
    );
    assert_eq!(out.pixels_written, 4);
}

#[test]
fn variant_c_percentile_ignores_a_single_noisy_pixel() {
    let mut d = DepthMap::filled(40, 25, 1.0); // 1000 pixels
    d.set(3, 3, 0.1);
    d.set(4, 3, f32::NAN);
    d.set(5, 3, 0.0);
    // 998 valid values: rank floor(0.01 * 997) = 9 is 1.0; rank 0 is the noisy 0.1.
    assert_eq!(robust_nearest_depth(&d, 1.0), Some(1.0));
    assert_eq!(robust_nearest_depth(&d, 0.0), Some(0.1));
    // Values 1..=100: the 50th percentile is rank floor(0.5 * 99) = 49, the value 50.
    let ramp = DepthMap::from_raw(10, 10, (1..=100).map(|v| v as f32).collect()).unwrap();
    assert_eq!(robust_nearest_depth(&ramp, 50.0), Some(50.0));
    assert_eq!(robust_nearest_depth(&ramp, 100.0), Some(100.0));
    assert_eq!(
        robust_nearest_depth(&DepthMap::filled(3, 3, 0.0), 1.0),
        None
    );
}

/// The percentile rule by sorting every valid value.
fn sorted_percentile(d: &DepthMap, p: f32) -> Option<f32> {
    let mut v: Vec<f32> = d
        .data
        .iter()
        .copied()
        .filter(|&x| DepthMap::is_valid(x))
        .collect();
    v.sort_by(f32::total_cmp);
    let rank = ((f64::from(p) / 100.0) * (v.len().checked_sub(1)?) as f64).floor() as usize;
    v.get(rank).copied()
}

#[test]
fn robust_minimum_equals_the_sorted_rank_on_large_maps() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let (w, h) = (256, 256);
    // Smooth scenes with invalid holes, a few near outliers, coarse (tied) millimetre values,
    // and a map whose sampled pixels (every 64th) are all nearer than the rest, so the sample's
    // bound falls short of every percentile above 1.5 %.
    let smooth: Vec<f32> = (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            let hole = rng.random::<f32>() < 0.05;
            if hole {
                0.0
            } else {
                0.6 + 0.004 * x + 0.002 * y + 0.01 * rng.random::<f32>()
            }
        })
        .collect();
    let mut outliers = smooth.clone();
    for _ in 0..300 {
        outliers[rng.random_range(0..w * h)] = 0.05 + 0.1 * rng.random::<f32>();
    }
    let tied: Vec<f32> = smooth.iter().map(|v| (v * 100.0).round() / 100.0).collect();
    let hidden: Vec<f32> = (0..w * h)
        .map(|i| {
            if i % 64 == 0 {
                0.1
            } else if i % 7 == 0 {
                0.3
            } else {
                1.0
            }
        })
        .collect();
    for data in [smooth, outliers, tied, hidden] {
        let d = DepthMap::from_raw(w, h, data).unwrap();
        for p in [0.0, 0.5, 1.0, 5.0, 20.0, 50.0, 99.0, 100.0] {
            assert_eq!(
                robust_nearest_depth(&d, p),
                sorted_percentile(&d, p),
                "p = {p}"
            );
        }
    }
}

#[test]
fn variant_c_without_valid_depth_draws_nothing_and_fills_invalid_pixels_otherwise() {
    let none = DepthMap::filled(5, 3, f32::NAN);
    let t = trace(0, &[[0.0, 1.0], [4.0, 1.0]]);
    let out =
        draw_traces_into_depth(&[&none], std::slice::from_ref(&t), &cfg(DepthVariant::C)).unwrap();
    assert_eq!(out.nearest, None);
    assert_eq!(out.pixels_written, 0);
    assert!(out.depth.data.iter().all(|v| v.is_nan()));
    // An invalid pixel under a trace gets the trace's value.
    let mut d = DepthMap::filled(5, 3, 1.5);
    d.set(2, 1, 0.0);
    let out = draw_traces_into_depth(&[&d], &[t], &cfg(DepthVariant::C)).unwrap();
    assert_eq!(out.depth.get(2, 1), 1.5);
}

#[test]
fn variant_a_reads_each_segments_own_frame() {
    // Frames 0, 1, 2 at 1, 2, 3 m; the trace's positions lie in frames 0, 1, 2.
    let d0 = DepthMap::filled(7, 3, 1.0);
    let mut d1 = DepthMap::filled(7, 3, 2.0);
    let d2 = DepthMap::filled(7, 3, 3.0);
    d1.set(4, 1, 0.0); // invalid source pixel: the current value stays
    let t = trace(0, &[[0.0, 1.0], [2.0, 1.0], [5.0, 1.0]]);
    let out = draw_traces_into_depth(&[&d0, &d1, &d2], &[t], &cfg(DepthVariant::A)).unwrap();
    assert_eq!(out.nearest, None);
    assert_eq!(
        rows(&out.depth),
        vec![
            vec![3.0; 7],
            // segment 0 (frame 0) covers x 0..=2, segment 1 (frame 1) x 2..=5 and wins at x 2.
            vec![1.0, 1.0, 2.0, 2.0, 3.0, 2.0, 3.0],
            vec![3.0; 7],
        ]
    );
    // The same trace starting at frame 1 reads frames 1 and 2.
    let t = trace(1, &[[0.0, 1.0], [2.0, 1.0], [5.0, 1.0]]);
    let mut history = [d0, d1, d2, DepthMap::filled(7, 3, 4.0)];
    history[1].set(4, 1, 2.0);
    let refs: Vec<&DepthMap> = history.iter().collect();
    let out = draw_traces_into_depth(&refs, &[t], &cfg(DepthVariant::A)).unwrap();
    assert_eq!(rows(&out.depth)[1], vec![2.0, 2.0, 3.0, 3.0, 3.0, 3.0, 4.0]);
}

#[test]
fn variant_b_reads_the_previous_map_per_pixel() {
    let mut prev =
        DepthMap::from_raw(6, 3, (0..18).map(|i| 1.0 + i as f32 * 0.1).collect()).unwrap();
    prev.set(3, 1, f32::INFINITY); // invalid: current value stays
    let current = DepthMap::filled(6, 3, 9.0);
    let t = trace(0, &[[1.0, 1.0], [4.0, 1.0]]);
    let out =
        draw_traces_into_depth(&[&current, &prev, &current], &[t], &cfg(DepthVariant::B)).unwrap();
    let r = rows(&out.depth);
    assert_eq!(r[0], vec![9.0; 6]);
    assert_eq!(
        r[1],
        vec![
            9.0,
            prev.get(1, 1),
            prev.get(2, 1),
            9.0,
            prev.get(4, 1),
            9.0
        ]
    );
    assert_eq!(r[2], vec![9.0; 6]);
    // Variant B with a single map and a trace is an error, not a panic.
    let t = trace(0, &[[1.0, 1.0], [1.0, 1.0]]);
    assert!(draw_traces_into_depth(&[&current], &[t], &cfg(DepthVariant::B)).is_err());
}

#[test]
fn line_width_and_diagonals_are_exact() {
    let d = DepthMap::filled(7, 7, 2.0);
    // Width 3 along row 3 from x 1 to x 5: rows 2..=4 (distance 1 < 1.5), and the round caps
    // reach x 0 and x 6 on those rows too (distance 1 or 1.41 < 1.5); rows 1 and 5 are at 2.
    let t = trace(0, &[[1.0, 3.0], [5.0, 3.0]]);
    let c = DepthRenderConfig {
        line_width: 3.0,
        nearest_percentile: 0.0,
        ..cfg(DepthVariant::C)
    };
    let mut d2 = d.clone();
    d2.set(6, 6, 1.0);
    let out = draw_traces_into_depth(&[&d2], &[t], &c).unwrap();
    let marked: Vec<String> = rows(&out.depth)
        .iter()
        .map(|r| {
            r.iter()
                .map(|&v| if v == 1.0 { '#' } else { '.' })
                .collect()
        })
        .collect();
    assert_eq!(
        marked,
        vec![".......", ".......", "#######", "#######", "#######", ".......", "......#"]
    );
    // Width 2 on the diagonal (0,0)-(4,4): the pixels strictly within 1 px: the diagonal and
    // its 4-neighbours off it are at 0.71 px.
    let t = trace(0, &[[0.0, 0.0], [4.0, 4.0]]);
    let c = DepthRenderConfig {
        nearest_percentile: 0.0,
        ..cfg(DepthVariant::C)
    };
    let out = draw_traces_into_depth(&[&d2], &[t], &c).unwrap();
    let marked: Vec<String> = rows(&out.depth)
        .iter()
        .map(|r| {
            r.iter()
                .map(|&v| if v == 1.0 { '#' } else { '.' })
                .collect()
        })
        .collect();
    assert_eq!(
        marked,
        vec!["##.....", "###....", ".###...", "..###..", "...##..", ".......", "......#"]
    );
}

#[test]
fn no_trace_leaves_the_map_untouched_and_bad_input_is_an_error() {
    let d = DepthMap::filled(4, 4, 1.0);
    let out = draw_traces_into_depth(&[&d], &[], &cfg(DepthVariant::A)).unwrap();
    assert_eq!(out.depth, d);
    assert!(draw_traces_into_depth(&[], &[], &cfg(DepthVariant::C)).is_err());
    let small = DepthMap::filled(3, 4, 1.0);
    let e = draw_traces_into_depth(&[&small, &d], &[], &cfg(DepthVariant::C)).unwrap_err();
    assert!(e.to_string().contains("depth map 0"), "{e}");
    // A trace whose frames reach past the history.
    let t = trace(1, &[[0.0, 0.0], [1.0, 1.0]]);
    let e = draw_traces_into_depth(&[&d], &[t], &cfg(DepthVariant::A)).unwrap_err();
    assert!(e.to_string().contains("trace 0"), "{e}");
    let bad = DepthRenderConfig {
        line_width: 0.0,
        ..DepthRenderConfig::default()
    };
    assert!(draw_traces_into_depth(&[&d], &[], &bad).is_err());
    let bad = DepthRenderConfig {
        nearest_percentile: 101.0,
        ..DepthRenderConfig::default()
    };
    assert!(draw_traces_into_depth(&[&d], &[], &bad).is_err());
}

#[test]
fn config_serde_has_the_spec_defaults() {
    let c: DepthRenderConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(c.variant, DepthVariant::C);
    assert_eq!(c.line_width, 2.0);
    assert_eq!(c.nearest_percentile, 1.0);
    let c: DepthRenderConfig = serde_json::from_str(r#"{"variant": "a"}"#).unwrap();
    assert_eq!(c.variant, DepthVariant::A);
    assert!(serde_json::from_str::<DepthRenderConfig>(r#"{"width": 2}"#).is_err());
}
