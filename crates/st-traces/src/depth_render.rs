//! Drawing traces into a depth map (variants A, B, C of the paper).
//!
//! Every trace is drawn as the thick segments joining its consecutive positions, rasterised by
//! [`crate::raster::for_each_segment_pixel`] (pixels whose centre is strictly within
//! `line_width / 2` of a segment; no anti-aliasing, because the values are metres). Traces drawn
//! into depth carry no arrow heads. Segments are drawn in time order and traces in the order
//! given, so where they overlap the later one wins. The value a covered pixel gets:
//!
//! - [`DepthVariant::A`]: on the segment from position `k` to `k + 1`, the pixel's value in the
//!   depth map of frame `k` (the trace's own observation at that time).
//! - [`DepthVariant::B`]: the pixel's value in the previous depth map `D_{t-1}`.
//! - [`DepthVariant::C`] (paper's best, default): one constant for every trace pixel, the depth of
//!   the nearest object in the current map `D_t`, computed robustly as the `p`-th percentile
//!   ([`DepthRenderConfig::nearest_percentile`], default 1) of the valid pixels of `D_t`: with the
//!   `n` valid values sorted ascending, the value at 0-based rank `floor(p / 100 * (n - 1))`
//!   (`p = 0` is the minimum).
//!
//! **Invalid depth** (zero or non-finite, [`DepthMap::is_valid`]): a valid pixel is never
//! replaced by an invalid value: in A and B, where the source pixel is invalid the current
//! pixel is left as it is; in C, when `D_t` has no valid pixel nothing is drawn and
//! [`TracedDepth::nearest`] is `None`. Invalid pixels of `D_t` under a trace do receive the
//! trace's (valid) value.

use serde::{Deserialize, Serialize};
use st_core::DepthMap;

use crate::error::{Result, TraceError};
use crate::raster::for_each_segment_pixel;
use crate::select::Trace;

/// How trace pixels get their depth value.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthVariant {
    /// The depth of the trace's own observation (segment `k` reads frame `k`).
    A,
    /// The depth of the previous observation at that pixel.
    B,
    /// One constant: the nearest object's depth in the current map (robust minimum).
    #[default]
    C,
}

impl std::str::FromStr for DepthVariant {
    type Err = TraceError;

    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "a" => Ok(Self::A),
            "b" => Ok(Self::B),
            "c" => Ok(Self::C),
            _ => Err(TraceError::Invalid(format!(
                "depth variant: expected a, b or c, got {s:?}"
            ))),
        }
    }
}

/// Parameters of drawing traces into depth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthRenderConfig {
    /// Which variant.
    pub variant: DepthVariant,
    /// Line width in pixels (default 2).
    pub line_width: f32,
    /// Variant C: the percentile (0..=100) of the valid current depths taken as the nearest
    /// object's depth (default 1).
    pub nearest_percentile: f32,
}

impl Default for DepthRenderConfig {
    fn default() -> Self {
        Self {
            variant: DepthVariant::C,
            line_width: 2.0,
            nearest_percentile: 1.0,
        }
    }
}

impl DepthRenderConfig {
    /// Checks the parameters, naming the bad one.
    pub fn validate(&self) -> Result<()> {
        if !(self.line_width.is_finite() && self.line_width > 0.0) {
            return Err(TraceError::Invalid(format!(
                "depth rendering: line_width must be a positive number of pixels, got {}",
                self.line_width
            )));
        }
        if !(0.0..=100.0).contains(&self.nearest_percentile) {
            return Err(TraceError::Invalid(format!(
                "depth rendering: nearest_percentile must be within 0..=100, got {}",
                self.nearest_percentile
            )));
        }
        Ok(())
    }
}

/// A depth map with traces drawn in.
#[derive(Clone, Debug, PartialEq)]
pub struct TracedDepth {
    /// The traced depth map (metres).
    pub depth: DepthMap,
    /// Variant C: the constant drawn (the robust nearest depth of `D_t`); `None` for A and B or
    /// when `D_t` has no valid pixel.
    pub nearest: Option<f32>,
    /// How many pixel writes were made (a pixel covered by two segments counts twice).
    pub pixels_written: usize,
}

/// The `p`-th percentile of the valid values of `depth` by the rule of this module, or `None`
/// when no pixel is valid.
///
/// Exact, and about two passes: a strided sample of the map gives a bound a little above the
/// percentile; one pass counts the valid pixels below and at the bound, a second collects those
/// below it, and the rank is selected among them (among all valid pixels only when the bound
/// fell short, which its margin makes rare).
#[must_use]
pub fn robust_nearest_depth(depth: &DepthMap, percentile: f32) -> Option<f32> {
    let p = f64::from(percentile.clamp(0.0, 100.0)) / 100.0;
    let rank_of = |n: usize| (((p * (n - 1) as f64).floor()) as usize).min(n - 1);
    let bound = sample_bound(&depth.data, p);
    // Counting first, without branches (so it vectorises); the values below the bound are
    // collected only when the rank lies among them.
    let (mut valid, mut below, mut ties) = (0usize, 0usize, 0usize);
    for &v in &depth.data {
        let ok = DepthMap::is_valid(v);
        valid += usize::from(ok);
        below += usize::from(ok & (v < bound));
        ties += usize::from(ok & (v == bound));
    }
    if valid == 0 {
        return None;
    }
    let rank = rank_of(valid);
    // `below` valid values lie below the bound and `ties` more equal it; when the bound fell
    // short of the rank, every valid value is a candidate.
    let (limit, candidates) = if rank < below {
        (bound, below)
    } else if rank < below + ties {
        return Some(bound);
    } else {
        (f32::INFINITY, valid)
    };
    let mut low = Vec::with_capacity(candidates);
    low.extend(
        depth
            .data
            .iter()
            .copied()
            .filter(|&v| DepthMap::is_valid(v) && v < limit),
    );
    let (_, v, _) = low.select_nth_unstable_by(rank, f32::total_cmp);
    Some(*v)
}

/// A value at or a little above the `p` quantile (0..=1) of the valid values of `data`, from
/// about 1024 of them taken at a fixed stride (`-inf` when none is valid).
fn sample_bound(data: &[f32], p: f64) -> f32 {
    let stride = (data.len() / 1024).max(1);
    let mut sample: Vec<f32> = data
        .iter()
        .step_by(stride)
        .copied()
        .filter(|&v| DepthMap::is_valid(v))
        .collect();
    let Some(last) = sample.len().checked_sub(1) else {
        return f32::NEG_INFINITY;
    };
    // A margin of 1/16 of the sample (at least 8 values) above the quantile's own rank.
    let r = ((p * last as f64).floor() as usize + (sample.len() / 16).max(8)).min(last);
    let (_, v, _) = sample.select_nth_unstable_by(r, f32::total_cmp);
    *v
}

/// Draws `traces` into the current depth map, which is the last of `history`: the depth maps of
/// the frames the traces' `first_frame` indices refer to, oldest first. Variant A reads
/// `history[first_frame + k]` for segment `k`, variant B reads the second-to-last map.
pub fn draw_traces_into_depth(
    history: &[&DepthMap],
    traces: &[Trace],
    cfg: &DepthRenderConfig,
) -> Result<TracedDepth> {
    cfg.validate()?;
    let Some(current) = history.last() else {
        return Err(TraceError::Invalid(
            "depth rendering: no depth map given (history is empty)".into(),
        ));
    };
    for (i, d) in history.iter().enumerate() {
        if d.width != current.width || d.height != current.height {
            return Err(TraceError::SizeMismatch {
                what: format!("depth map {i} of the history"),
                expected_w: current.width,
                expected_h: current.height,
                got_w: d.width,
                got_h: d.height,
            });
        }
    }
    let (w, h) = (current.width, current.height);
    let mut out: DepthMap = (*current).clone();
    let mut written = 0;
    let nearest = match cfg.variant {
        DepthVariant::C if !traces.is_empty() => {
            robust_nearest_depth(current, cfg.nearest_percentile)
        }
        _ => None,
    };
    let previous = match cfg.variant {
        DepthVariant::B if !traces.is_empty() => Some(
            *history
                .len()
                .checked_sub(2)
                .and_then(|i| history.get(i))
                .ok_or_else(|| {
                    TraceError::Invalid(
                        "depth variant B needs the previous depth map, but the history holds one"
                            .into(),
                    )
                })?,
        ),
        _ => None,
    };
    for (ti, trace) in traces.iter().enumerate() {
        let segments = trace.points.len().saturating_sub(1);
        // Only variant A reads the depth map of each segment's own frame.
        if cfg.variant == DepthVariant::A
            && trace.points.len() >= 2
            && trace.first_frame + segments >= history.len()
        {
            return Err(TraceError::Invalid(format!(
                "trace {ti}: positions span frames {}..={}, but the depth history has {} maps",
                trace.first_frame,
                trace.first_frame + segments,
                history.len()
            )));
        }
        for k in 0..segments {
            let source: Option<&DepthMap> = match cfg.variant {
                DepthVariant::A => history.get(trace.first_frame + k).copied(),
                DepthVariant::B => previous,
                DepthVariant::C => None,
            };
            for_each_segment_pixel(
                trace.points[k],
                trace.points[k + 1],
                cfg.line_width,
                w,
                h,
                |x, y| {
                    let value = match (cfg.variant, source) {
                        (DepthVariant::C, _) => nearest,
                        (_, Some(src)) => Some(src.get(x, y)).filter(|&v| DepthMap::is_valid(v)),
                        (_, None) => None,
                    };
                    if let Some(v) = value {
                        out.set(x, y, v);
                        written += 1;
                    }
                },
            );
        }
    }
    Ok(TracedDepth {
        depth: out,
        nearest,
        pixels_written: written,
    })
}
