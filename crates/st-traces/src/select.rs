//! Trace selection: which tracks become the step's traces.
//!
//! The rules of `spec/traces.md` (TraceVLA's `trace_processor.py` precedent), applied in this order
//! to tracks that span the buffered frames:
//!
//! 1. **Warm-up**: during the first [`SelectConfig::warmup_steps`] steps of an episode (steps
//!    `0..warmup_steps`) no trace is selected.
//! 2. **Kept positions**: a trace runs through the buffer (the paper's `(x_0..x_b)`) as far back
//!    as its point is followed: the track's latest run of positions that are inside the image
//!    (`0 <= x < width`, `0 <= y < height`, TraceVLA's test), finite and marked visible by the
//!    tracker, capped at the last [`SelectConfig::window`] positions when a window is set.
//! 3. **Too short**: a track is dropped when that run holds fewer than
//!    [`SelectConfig::min_positions`] positions (10, TraceVLA's window; all of them when the
//!    buffer or window is shorter). So a point lost and picked up again by a streaming tracker
//!    draws only its trace since then, and `window = Some(10)` with the default minimum is
//!    exactly TraceVLA's rule (the last 10 positions, all inside and visible). With
//!    [`ActivitySpan::Buffer`] every buffered position must pass the test instead.
//! 4. **Active**: the mean over steps of the per-step L1 displacement `|dx| + |dy|` must exceed
//!    [`SelectConfig::active_threshold`] (1.0 px), measured over the kept positions
//!    ([`ActivitySpan::Window`], default) or over the whole buffer ([`ActivitySpan::Buffer`], as
//!    TraceVLA measures it).
//! 5. **Sampling**: with more than `K` = [`SelectConfig::num_traces`] active tracks, `K` of them are
//!    drawn without replacement by a ChaCha8 generator seeded with [`SelectConfig::seed`] on
//!    stream `step` (so a step's choice depends only on the seed and the step index); with `K` or
//!    fewer the step gets no trace. The chosen traces are returned in increasing track index.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Result, TraceError};
use st_core::tracker::Tracks;

/// Over which positions a track's activity (mean per-step displacement) is measured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActivitySpan {
    /// The kept positions, the ones that are drawn (default; the whole buffer without a
    /// `window`).
    #[default]
    Window,
    /// Every buffered position, as TraceVLA's `trace_processor.py` does; the track must then be
    /// inside the image and visible over the whole buffer.
    Buffer,
}

/// Every parameter of trace selection, with the spec's defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectConfig {
    /// `K`: how many traces a step draws (TraceVLA: 5). Steps with `K` or fewer active tracks get
    /// none.
    pub num_traces: usize,
    /// At most how many of the latest positions of a track form its trace; `None` (the default)
    /// allows every buffered position, so the buffer length sets the trace length. TraceVLA's
    /// overlay keeps 10 for Bridge. At least 2.
    pub window: Option<usize>,
    /// The fewest kept positions a trace may have (10); a buffer or window shorter than this
    /// asks for all of its positions. At least 2.
    pub min_positions: usize,
    /// A track is active when its mean per-step L1 displacement exceeds this many pixels (1.0).
    pub active_threshold: f32,
    /// Steps at the start of an episode without traces (the paper: 5).
    pub warmup_steps: usize,
    /// Over which positions activity is measured.
    pub activity_span: ActivitySpan,
    /// Seed of the sampling of the `K` traces.
    pub seed: u64,
}

impl Default for SelectConfig {
    fn default() -> Self {
        Self {
            num_traces: 5,
            window: None,
            min_positions: 10,
            active_threshold: 1.0,
            warmup_steps: 5,
            activity_span: ActivitySpan::Window,
            seed: 0,
        }
    }
}

impl SelectConfig {
    /// Checks the parameters, naming the bad one.
    pub fn validate(&self) -> Result<()> {
        if self.num_traces == 0 {
            return Err(TraceError::Invalid(
                "selection: num_traces (K) must be at least 1".into(),
            ));
        }
        if let Some(w) = self.window.filter(|&w| w < 2) {
            return Err(TraceError::Invalid(format!(
                "selection: window must be at least 2 positions, got {w}"
            )));
        }
        if self.min_positions < 2 {
            return Err(TraceError::Invalid(format!(
                "selection: min_positions must be at least 2, got {}",
                self.min_positions
            )));
        }
        if !self.active_threshold.is_finite() || self.active_threshold < 0.0 {
            return Err(TraceError::Invalid(format!(
                "selection: active_threshold must be a finite number >= 0, got {}",
                self.active_threshold
            )));
        }
        Ok(())
    }
}

/// One selected trace: consecutive positions of one tracked point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// Index of the track in the tracker's output.
    pub track: usize,
    /// Index (within the tracks' frames) of the frame of `points[0]`; `points[k]` lies in frame
    /// `first_frame + k`.
    pub first_frame: usize,
    /// Pixel positions `[x, y]`, oldest first (pixel centres at integer coordinates).
    pub points: Vec<[f32; 2]>,
    /// Mean per-step L1 displacement over the measured span, in pixels.
    pub mean_displacement: f32,
}

/// Why a step has no trace.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum NoTrace {
    /// The step is inside the warm-up.
    WarmUp,
    /// The tracks span fewer than two frames.
    TooFewFrames,
    /// `K` or fewer tracks are active.
    TooFewActive {
        /// Active tracks found.
        active: usize,
        /// `K`: more than this many are needed.
        needed_more_than: usize,
    },
}

/// The outcome of selection for one step.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Selection {
    /// The chosen traces (empty when `no_trace` is set), in increasing track index.
    pub traces: Vec<Trace>,
    /// Tracks inside the image and visible over the tested span.
    pub eligible: usize,
    /// Eligible tracks that are active.
    pub active: usize,
    /// Why there is no trace, when there is none.
    pub no_trace: Option<NoTrace>,
}

/// Mean per-step L1 displacement of `points` (0 for fewer than two positions).
#[must_use]
pub fn mean_l1_displacement(points: &[[f32; 2]]) -> f32 {
    if points.len() < 2 {
        return 0.0;
    }
    let sum: f32 = points
        .windows(2)
        .map(|w| (w[1][0] - w[0][0]).abs() + (w[1][1] - w[0][1]).abs())
        .sum();
    sum / (points.len() - 1) as f32
}

fn inside(p: [f32; 2], width: usize, height: usize) -> bool {
    p[0].is_finite()
        && p[1].is_finite()
        && p[0] >= 0.0
        && p[1] >= 0.0
        && p[0] < width as f32
        && p[1] < height as f32
}

/// Selects the step's traces from `tracks` (on frames of `width` x `height`) at episode step
/// `step` (0-based), following the rules of this module.
pub fn select_traces(
    tracks: &Tracks,
    width: usize,
    height: usize,
    step: usize,
    cfg: &SelectConfig,
) -> Result<Selection> {
    cfg.validate()?;
    if tracks.visible.len() != tracks.points.len() {
        return Err(TraceError::Invalid(format!(
            "tracks: {} point tracks but {} visibility tracks",
            tracks.points.len(),
            tracks.visible.len()
        )));
    }
    if step < cfg.warmup_steps {
        return Ok(Selection {
            no_trace: Some(NoTrace::WarmUp),
            ..Selection::default()
        });
    }
    let frames = tracks.num_frames();
    if frames < 2 {
        return Ok(Selection {
            no_trace: Some(NoTrace::TooFewFrames),
            ..Selection::default()
        });
    }
    let cap = cfg.window.map_or(frames, |w| w.min(frames));
    let need = cfg.min_positions.min(cap);
    let mut eligible = 0;
    // (track, first kept frame, mean displacement)
    let mut active: Vec<(usize, usize, f32)> = Vec::new();
    for (i, (pts, vis)) in tracks.points.iter().zip(&tracks.visible).enumerate() {
        if pts.len() != frames || vis.len() != frames {
            return Err(TraceError::Invalid(format!(
                "tracks: track {i} has {} positions and {} visibility flags, expected {frames} \
                 (the length of track 0)",
                pts.len(),
                vis.len()
            )));
        }
        let seen = |t: usize| vis[t] && inside(pts[t], width, height);
        let mut start = frames;
        while start > frames - cap && seen(start - 1) {
            start -= 1;
        }
        if frames - start < need {
            continue;
        }
        let tested = match cfg.activity_span {
            ActivitySpan::Window => start,
            ActivitySpan::Buffer => {
                if !(0..frames).all(seen) {
                    continue;
                }
                0
            }
        };
        eligible += 1;
        let disp = mean_l1_displacement(&pts[tested..]);
        if disp > cfg.active_threshold {
            active.push((i, start, disp));
        }
    }
    let k = cfg.num_traces;
    if active.len() <= k {
        return Ok(Selection {
            traces: Vec::new(),
            eligible,
            active: active.len(),
            no_trace: Some(NoTrace::TooFewActive {
                active: active.len(),
                needed_more_than: k,
            }),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    rng.set_stream(step as u64);
    let mut chosen: Vec<usize> = rand::seq::index::sample(&mut rng, active.len(), k).into_vec();
    chosen.sort_unstable();
    let traces = chosen
        .into_iter()
        .map(|j| {
            let (track, first_frame, disp) = active[j];
            Trace {
                track,
                first_frame,
                points: tracks.points[track][first_frame..].to_vec(),
                mean_displacement: disp,
            }
        })
        .collect();
    Ok(Selection {
        traces,
        eligible,
        active: active.len(),
        no_trace: None,
    })
}
