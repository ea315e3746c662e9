//! Drawing traces onto RGB frames for people and for the TraceVLA-style baseline.
//!
//! As TraceVLA's `_visualize_trace`: trace `i` of `K` gets colour `i` of matplotlib's `hsv` colour
//! map resampled to `K + 1` entries ([`hsv_colors`]); its positions are joined by polylines
//! [`RgbRenderConfig::line_width`] wide (2 px), and a filled arrow head
//! [`RgbRenderConfig::arrow_length`] long (10 px) with a half-angle of
//! [`RgbRenderConfig::arrow_half_angle_deg`] (40 degrees) points along the last displacement.
//! Lines use [`crate::raster::for_each_segment_pixel`], heads
//! [`crate::raster::for_each_triangle_pixel`] (our own rasteriser, no anti-aliasing). Where the
//! last step has zero length the head follows the latest non-zero step; a trace that never moves
//! gets no head. Also here: [`colorize_depth`], a turbo colour map of a depth map for viewing.

use serde::{Deserialize, Serialize};
use st_core::{DepthMap, Rgb8Image};

use crate::error::{Result, TraceError};
use crate::raster::{for_each_segment_pixel, for_each_triangle_pixel};
use crate::select::Trace;

/// Parameters of the RGB overlay (TraceVLA's values by default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RgbRenderConfig {
    /// Polyline width in pixels (2).
    pub line_width: f32,
    /// Arrow head length in pixels (10).
    pub arrow_length: f32,
    /// Arrow head half-angle in degrees (40).
    pub arrow_half_angle_deg: f32,
}

impl Default for RgbRenderConfig {
    fn default() -> Self {
        Self {
            line_width: 2.0,
            arrow_length: 10.0,
            arrow_half_angle_deg: 40.0,
        }
    }
}

impl RgbRenderConfig {
    /// Checks the parameters, naming the bad one.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("line_width", self.line_width),
            ("arrow_length", self.arrow_length),
            ("arrow_half_angle_deg", self.arrow_half_angle_deg),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(TraceError::Invalid(format!(
                    "rgb rendering: {name} must be a finite number >= 0, got {v}"
                )));
            }
        }
        Ok(())
    }
}

/// matplotlib's `hsv` segment data: `(x, y0, y1)` per channel (`matplotlib._cm._hsv_data`).
const HSV_RED: &[(f64, f64, f64)] = &[
    (0.0, 1.0, 1.0),
    (0.15873, 1.0, 1.0),
    (0.174603, 0.96875, 0.96875),
    (0.333333, 0.03125, 0.03125),
    (0.349206, 0.0, 0.0),
    (0.666667, 0.0, 0.0),
    (0.68254, 0.03125, 0.03125),
    (0.84127, 0.96875, 0.96875),
    (0.857143, 1.0, 1.0),
    (1.0, 1.0, 1.0),
];
const HSV_GREEN: &[(f64, f64, f64)] = &[
    (0.0, 0.0, 0.0),
    (0.15873, 0.9375, 0.9375),
    (0.174603, 1.0, 1.0),
    (0.507937, 1.0, 1.0),
    (0.666667, 0.0625, 0.0625),
    (0.68254, 0.0, 0.0),
    (1.0, 0.0, 0.0),
];
const HSV_BLUE: &[(f64, f64, f64)] = &[
    (0.0, 0.0, 0.0),
    (0.333333, 0.0, 0.0),
    (0.349206, 0.0625, 0.0625),
    (0.507937, 1.0, 1.0),
    (0.84127, 1.0, 1.0),
    (0.857143, 0.9375, 0.9375),
    (1.0, 0.09375, 0.09375),
];

/// matplotlib's `_create_lookup_table` for one channel at entry `i` of `n` (gamma 1).
fn lut_entry(data: &[(f64, f64, f64)], i: usize, n: usize) -> f64 {
    if n <= 1 {
        return data.last().map_or(0.0, |d| d.2);
    }
    if i == 0 {
        return data.first().map_or(0.0, |d| d.2);
    }
    if i + 1 >= n {
        return data.last().map_or(0.0, |d| d.1);
    }
    let scale = (n - 1) as f64;
    let xi = scale * (i as f64 / scale);
    // First segment point with x >= xi (numpy's searchsorted, side left).
    let ind = data
        .iter()
        .position(|d| d.0 * scale >= xi)
        .unwrap_or(data.len() - 1)
        .max(1);
    let (x0, _, y1_prev) = data[ind - 1];
    let (x1, y0_next, _) = data[ind];
    let dist = (xi - x0 * scale) / (x1 * scale - x0 * scale);
    (dist * (y0_next - y1_prev) + y1_prev).clamp(0.0, 1.0)
}

/// The first `k` colours of matplotlib's `hsv` map resampled to `k + 1` entries, as TraceVLA
/// converts them (`(rgb * 255).astype(int)`).
#[must_use]
pub fn hsv_colors(k: usize) -> Vec<[u8; 3]> {
    let n = k + 1;
    (0..k)
        .map(|i| {
            let c = |d| (lut_entry(d, i, n) * 255.0) as u8;
            [c(HSV_RED), c(HSV_GREEN), c(HSV_BLUE)]
        })
        .collect()
}

/// The arrow head of a trace: `[tip, left wing, right wing]`, or `None` when it never moves.
#[must_use]
pub fn arrow_head(trace: &Trace, cfg: &RgbRenderConfig) -> Option<[[f32; 2]; 3]> {
    let tip = *trace.points.last()?;
    let dir = trace.points.windows(2).rev().find_map(|w| {
        let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
        let n = (dx * dx + dy * dy).sqrt();
        (n > 0.0 && n.is_finite()).then(|| [dx / n, dy / n])
    })?;
    let (s, c) = cfg.arrow_half_angle_deg.to_radians().sin_cos();
    let l = cfg.arrow_length;
    let left = [
        tip[0] - l * c * dir[0] + l * s * dir[1],
        tip[1] - l * c * dir[1] - l * s * dir[0],
    ];
    let right = [
        tip[0] - l * c * dir[0] - l * s * dir[1],
        tip[1] - l * c * dir[1] + l * s * dir[0],
    ];
    Some([tip, left, right])
}

/// Draws `traces` on a copy of `rgb`: polylines first, then every arrow head, trace `i` in
/// `hsv_colors(traces.len())[i]`.
pub fn draw_traces_rgb(
    rgb: &Rgb8Image,
    traces: &[Trace],
    cfg: &RgbRenderConfig,
) -> Result<Rgb8Image> {
    cfg.validate()?;
    let mut out = rgb.clone();
    let colors = hsv_colors(traces.len());
    let (w, h) = (rgb.width, rgb.height);
    for (trace, &color) in traces.iter().zip(&colors) {
        for seg in trace.points.windows(2) {
            for_each_segment_pixel(seg[0], seg[1], cfg.line_width, w, h, |x, y| {
                out.set_pixel(x, y, color);
            });
        }
    }
    for (trace, &color) in traces.iter().zip(&colors) {
        if let Some([a, b, c]) = arrow_head(trace, cfg) {
            for_each_triangle_pixel(a, b, c, w, h, |x, y| out.set_pixel(x, y, color));
        }
    }
    Ok(out)
}

/// The turbo colour map (Google's polynomial approximation) at `t` in `0..=1`.
#[must_use]
pub fn turbo(t: f32) -> [u8; 3] {
    let t = f64::from(t.clamp(0.0, 1.0));
    let r = 0.135_721_38
        + t * (4.615_392_6
            + t * (-42.660_322_58
                + t * (132.131_082_34 + t * (-152.942_393_96 + t * 59.286_379_43))));
    let g = 0.091_402_61
        + t * (2.194_188_39
            + t * (4.842_966_58 + t * (-14.185_033_33 + t * (4.277_298_57 + t * 2.829_566_04))));
    let b = 0.106_673_3
        + t * (12.641_946_08
            + t * (-60.582_048_36
                + t * (110.362_767_71 + t * (-89.903_109_12 + t * 27.348_249_73))));
    let q = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    [q(r), q(g), q(b)]
}

/// A depth map as turbo colours for viewing: `near` metres and closer are red, `far` and beyond
/// dark blue, invalid pixels black.
#[must_use]
pub fn colorize_depth(depth: &DepthMap, near: f32, far: f32) -> Rgb8Image {
    let mut out = Rgb8Image::new(depth.width, depth.height);
    let span = (far - near).max(1e-6);
    for (px, &v) in out.data.chunks_exact_mut(3).zip(&depth.data) {
        if DepthMap::is_valid(v) {
            px.copy_from_slice(&turbo(1.0 - (v - near) / span));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hsv_matches_matplotlib() {
        // Values printed by matplotlib 3.11 (`colormaps['hsv'].resampled(K + 1)`, `* 255`, int).
        assert_eq!(hsv_colors(1), vec![[255, 0, 0]]);
        assert_eq!(hsv_colors(2), vec![[255, 0, 0], [0, 255, 243]]);
        assert_eq!(
            hsv_colors(5),
            vec![
                [255, 0, 0],
                [208, 255, 0],
                [0, 255, 92],
                [0, 116, 255],
                [184, 0, 255]
            ]
        );
        assert_eq!(
            hsv_colors(10),
            vec![
                [255, 0, 0],
                [255, 150, 0],
                [208, 255, 0],
                [58, 255, 0],
                [0, 255, 92],
                [0, 255, 243],
                [0, 116, 255],
                [34, 0, 255],
                [184, 0, 255],
                [255, 0, 174]
            ]
        );
    }

    #[test]
    fn arrow_follows_last_move() {
        let t = Trace {
            track: 0,
            first_frame: 0,
            points: vec![[0.0, 0.0], [10.0, 0.0], [10.0, 0.0]],
            mean_displacement: 5.0,
        };
        let [tip, l, r] = arrow_head(&t, &RgbRenderConfig::default()).unwrap();
        assert_eq!(tip, [10.0, 0.0]);
        let c = 10.0 * 40f32.to_radians().cos();
        let s = 10.0 * 40f32.to_radians().sin();
        assert!((l[0] - (10.0 - c)).abs() < 1e-5 && (l[1] + s).abs() < 1e-5);
        assert!((r[0] - (10.0 - c)).abs() < 1e-5 && (r[1] - s).abs() < 1e-5);
        let still = Trace {
            points: vec![[1.0, 1.0], [1.0, 1.0]],
            ..t
        };
        assert!(arrow_head(&still, &RgbRenderConfig::default()).is_none());
    }
}
