//! Traces onto RGB: TraceVLA's colours, 2 px polylines and filled arrow heads, pixel by pixel.
#![allow(clippy::unwrap_used, reason = "tests")]

use st_core::Rgb8Image;
use st_traces::rgb_render::{arrow_head, hsv_colors};
use st_traces::{draw_traces_rgb, RgbRenderConfig, Trace};

fn trace(points: &[[f32; 2]]) -> Trace {
    Trace {
        track: 0,
        first_frame: 0,
        points: points.to_vec(),
        mean_displacement: 3.0,
    }
}

#[test]
fn one_trace_line_and_arrow_head() {
    let img = Rgb8Image::new(20, 20);
    let t = trace(&[[2.0, 10.0], [7.0, 10.0], [12.0, 10.0]]);
    let out = draw_traces_rgb(&img, &[t], &RgbRenderConfig::default()).unwrap();
    let red = [255, 0, 0];
    let black = [0, 0, 0];
    // Line: row 10 from x 2 to 12 (width 2: the row only, rows 9 and 11 are 1 px away).
    for x in 2..=12 {
        assert_eq!(out.pixel(x, 10), red, "x {x}");
    }
    assert_eq!(out.pixel(1, 10), black);
    assert_eq!(out.pixel(13, 10), black, "no pixel past the tip");
    assert_eq!(
        out.pixel(2, 9),
        black,
        "behind the head the line is 1 row thick"
    );
    // Head: tip (12, 10), wings at (12 - 10 cos 40, 10 -/+ 10 sin 40) = (4.34, 3.57 / 16.43).
    assert_eq!(out.pixel(5, 5), red);
    assert_eq!(
        out.pixel(5, 4),
        black,
        "the upper edge passes y 4.12 at x 5"
    );
    assert_eq!(out.pixel(5, 15), red);
    assert_eq!(out.pixel(5, 16), black);
    assert_eq!(out.pixel(11, 10), red);
    assert_eq!(out.pixel(11, 9), black, "the edge passes y 9.16 at x 11");
    assert_eq!(out.pixel(10, 9), red);
    assert_eq!(out.pixel(10, 8), black, "the edge passes y 8.32 at x 10");
    assert_eq!(out.pixel(4, 9), black, "the head's back edge is at x 4.34");
    assert_eq!(out.pixel(3, 10), red, "the line goes on behind the head");
    // Everything drawn is red, the rest untouched.
    let drawn = out.data.chunks_exact(3).filter(|p| p != &[0, 0, 0]).count();
    assert!(out.data.chunks_exact(3).all(|p| p == red || p == black));
    assert!((40..=80).contains(&drawn), "{drawn} pixels");
}

#[test]
fn k_traces_get_hsv_colours_and_heads_go_over_lines() {
    let img = Rgb8Image::new(30, 30);
    let a = trace(&[[2.0, 5.0], [20.0, 5.0]]);
    let b = trace(&[[25.0, 2.0], [25.0, 8.0]]); // pointing down
    let c = trace(&[[2.0, 25.0], [2.0, 25.0]]); // never moves: line point, no head
    let out = draw_traces_rgb(&img, &[a, b, c.clone()], &RgbRenderConfig::default()).unwrap();
    let colors = hsv_colors(3);
    assert_eq!(out.pixel(10, 5), colors[0]);
    assert_eq!(out.pixel(25, 4), colors[1]);
    assert_eq!(out.pixel(25, 8), colors[1], "tip of b");
    assert_eq!(out.pixel(2, 25), colors[2], "a still trace is a dot");
    assert!(arrow_head(&c, &RgbRenderConfig::default()).is_none());
    assert_eq!(out.pixel(2, 22), [0, 0, 0]);
    // Input untouched, no traces = same image.
    assert_eq!(img, Rgb8Image::new(30, 30));
    assert_eq!(
        draw_traces_rgb(&img, &[], &RgbRenderConfig::default()).unwrap(),
        img
    );
    let bad = RgbRenderConfig {
        arrow_length: f32::NAN,
        ..RgbRenderConfig::default()
    };
    let e = draw_traces_rgb(&img, &[], &bad).unwrap_err();
    assert!(e.to_string().contains("arrow_length"), "{e}");
}
