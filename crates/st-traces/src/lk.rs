//! Pyramidal Lucas–Kanade point tracker (Bouguet's method), in window and streaming modes.
//!
//! The algorithm is OpenCV's `calcOpticalFlowPyrLK`: a Gaussian pyramid per frame (5-tap
//! `pyrDown`), Scharr gradients, per-point Newton refinement from the coarsest level down with
//! bilinear sub-pixel sampling, the same stopping rules and the same minimum-eigenvalue
//! rejection. On top of it a forward–backward check marks a point as lost when tracking it back
//! from the new frame does not return within `fb_threshold` pixels of where it started, and a
//! point that ends outside the image (`x` in `[0, w-1]`, `y` in `[0, h-1]`, pixel centres at
//! integer coordinates) is lost, and so is a point whose window no longer correlates with where
//! it came from (`min_ncc`, which catches occluders the forward–backward check misses). A lost point stays lost; its position then stays at its last
//! visible position.
//!
//! - [`LucasKanade`] is the *window* mode ([`PointTracker`]): track queries on a clip's first
//!   frame through the whole clip, frame to frame.
//! - [`StreamingLk`] is the *streaming* mode: every pushed frame advances each live track by one
//!   frame (cost independent of the buffer length) and re-seeds dead grid points.
//!
//! Speed: each frame's pyramid (image and Scharr gradients per level) is built once, in place in
//! reused buffers, and serves both as the "next" frame of one step and the "previous" frame of
//! the next one (and both directions of the forward–backward check). The per-point loops run on
//! explicit SIMD lanes (`lanes`): AVX2+FMA when the CPU has it, checked at run time, else SSE.

mod lanes;
mod pyramid;
mod refine;
mod streaming;

pub use streaming::StreamingLk;

use st_core::Rgb8Image;

use crate::error::{Result, TraceError};
use lanes::{Isa, Lanes, WithLanes};
use pyramid::Pyramid;
use refine::{Params, Scratch};
use st_core::tracker::{PointTracker, TrackError, Tracks};

/// Parameters of the pyramidal Lucas–Kanade tracker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LkConfig {
    /// Side of the square integration window in pixels (OpenCV's `winSize`), at least 3.
    pub window: usize,
    /// Pyramid levels above the full image (OpenCV's `maxLevel`; 0 = no pyramid). Fewer are used
    /// when a level would be no larger than the window.
    pub levels: usize,
    /// Maximum Newton iterations per level.
    pub iterations: usize,
    /// Stop iterating when a step is at most this many pixels.
    pub epsilon: f32,
    /// OpenCV's `minEigThreshold`: the smallest eigenvalue of the gradient matrix divided by the
    /// window's pixel count, in OpenCV's units (gradients in Scharr units scaled by 2^-20, i.e.
    /// `lambda_min(sum grad grad^T) / (1024 * window^2)` for gradients in intensity per pixel).
    pub min_eig_threshold: f32,
    /// Forward–backward threshold in pixels; `<= 0` disables the check.
    pub fb_threshold: f32,
    /// Appearance check: a point is lost when the zero-mean normalised cross-correlation
    /// between its window in the previous frame and in the new frame falls below this value
    /// (an occluder rarely looks like what it covers); `<= -1` disables the check.
    pub min_ncc: f32,
}

impl Default for LkConfig {
    /// OpenCV's defaults (window 21, `maxLevel` 3, 30 iterations, epsilon 0.01, min-eig 1e-4)
    /// with a forward–backward threshold of 1 px and a minimum correlation of 0.8.
    fn default() -> Self {
        Self {
            window: 21,
            levels: 3,
            iterations: 30,
            epsilon: 0.01,
            min_eig_threshold: 1e-4,
            fb_threshold: 1.0,
            min_ncc: 0.8,
        }
    }
}

impl LkConfig {
    /// Checks that every parameter is usable, naming the first that is not.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, expected: &str, got: String| {
            Err(TraceError::Invalid(format!(
                "LkConfig.{field}: expected {expected}, got {got}"
            )))
        };
        if !(3..=255).contains(&self.window) {
            return bad("window", "3..=255 px", self.window.to_string());
        }
        if self.levels > 16 {
            return bad("levels", "0..=16", self.levels.to_string());
        }
        if self.iterations == 0 {
            return bad("iterations", "at least 1", "0".into());
        }
        if !self.epsilon.is_finite() || self.epsilon < 0.0 {
            return bad("epsilon", "a finite value >= 0", self.epsilon.to_string());
        }
        if !self.min_eig_threshold.is_finite() || self.min_eig_threshold < 0.0 {
            return bad(
                "min_eig_threshold",
                "a finite value >= 0",
                self.min_eig_threshold.to_string(),
            );
        }
        if self.fb_threshold.is_nan() {
            return bad("fb_threshold", "a number", "NaN".into());
        }
        if self.min_ncc.is_nan() {
            return bad("min_ncc", "a number", "NaN".into());
        }
        Ok(())
    }

    fn params(&self) -> Params {
        Params {
            window: self.window,
            iterations: self.iterations,
            epsilon: self.epsilon,
            min_eig: self.min_eig_threshold,
            isa: Isa::detect(refine::window_stride(self.window)),
        }
    }
}

/// Rebuilds `pyr` in place as the pyramid of one frame for this configuration, vectorised
/// with the tracker's lanes.
fn build_pyramid(cfg: &LkConfig, prm: &Params, frame: &Rgb8Image, pyr: &mut Pyramid) {
    struct Build<'a>(&'a LkConfig, &'a Rgb8Image, &'a mut Pyramid);
    impl WithLanes for Build<'_> {
        type Output = ();
        #[inline(always)]
        fn with<L: Lanes>(self, _: L) {
            let Self(cfg, frame, pyr) = self;
            let pad = refine::padding_for(cfg.window);
            pyr.rebuild_rgb(frame, cfg.window, cfg.levels, pad);
        }
    }
    prm.isa.run(Build(cfg, frame, pyr));
}

/// Whether a position lies inside a `w x h` image (pixel centres at integer coordinates).
fn in_image(p: [f32; 2], w: usize, h: usize) -> bool {
    p[0] >= 0.0 && p[1] >= 0.0 && p[0] <= (w - 1) as f32 && p[1] <= (h - 1) as f32
}

/// One frame-to-frame step for one point: the new position when the point is still tracked.
fn step_point(
    cfg: &LkConfig,
    prm: &Params,
    prev: &Pyramid,
    next: &Pyramid,
    p: [f32; 2],
    scratch: &mut Scratch,
) -> Option<[f32; 2]> {
    prm.isa.run(StepPoint {
        cfg,
        prm,
        prev,
        next,
        p,
        scratch,
    })
}

/// [`step_point`] for the lanes the CPU offers.
struct StepPoint<'a> {
    cfg: &'a LkConfig,
    prm: &'a Params,
    prev: &'a Pyramid,
    next: &'a Pyramid,
    p: [f32; 2],
    scratch: &'a mut Scratch,
}

impl WithLanes for StepPoint<'_> {
    type Output = Option<[f32; 2]>;

    #[inline(always)]
    fn with<L: Lanes>(self, l: L) -> Option<[f32; 2]> {
        let Self {
            cfg,
            prm,
            prev,
            next,
            p,
            scratch,
        } = self;
        let (q, ok) = refine::track_point(l, prev, next, p, prm, scratch);
        let (w, h) = next.size();
        if !ok || !q[0].is_finite() || !q[1].is_finite() || !in_image(q, w, h) {
            return None;
        }
        if cfg.min_ncc > -1.0 {
            let ncc = refine::ncc_at(l, next, q, prm, scratch);
            if ncc.is_nan() || ncc < cfg.min_ncc {
                return None;
            }
        }
        if cfg.fb_threshold > 0.0 {
            let (back, ok_back) = refine::track_point(l, next, prev, q, prm, scratch);
            let d2 = (back[0] - p[0]).powi(2) + (back[1] - p[1]).powi(2);
            if !ok_back || d2.is_nan() || d2 > cfg.fb_threshold * cfg.fb_threshold {
                return None;
            }
        }
        Some(q)
    }
}

/// Whether a candidate seed point has enough texture to be tracked (the level-0 minimum
/// eigenvalue test of the tracker itself) and lies inside the image.
fn seedable(prm: &Params, pyr: &Pyramid, p: [f32; 2], scratch: &mut Scratch) -> bool {
    struct Seedable<'a>(&'a Params, &'a Pyramid, [f32; 2], &'a mut Scratch);
    impl WithLanes for Seedable<'_> {
        type Output = bool;
        #[inline(always)]
        fn with<L: Lanes>(self, l: L) -> bool {
            refine::texture_ok(l, self.1, self.2, self.0, self.3)
        }
    }
    let (w, h) = pyr.size();
    in_image(p, w, h) && prm.isa.run(Seedable(prm, pyr, p, scratch))
}

fn check_frame_size(frame: &Rgb8Image, what: &str, w: usize, h: usize) -> Result<()> {
    if frame.width != w || frame.height != h {
        return Err(TraceError::SizeMismatch {
            what: what.to_string(),
            expected_w: w,
            expected_h: h,
            got_w: frame.width,
            got_h: frame.height,
        });
    }
    Ok(())
}

fn check_frame_usable(frame: &Rgb8Image, what: &str) -> Result<()> {
    if frame.width < 2 || frame.height < 2 || frame.data.len() != frame.width * frame.height * 3 {
        return Err(TraceError::Invalid(format!(
            "{what}: expected an RGB image of at least 2x2 pixels, got {}x{} with {} bytes",
            frame.width,
            frame.height,
            frame.data.len()
        )));
    }
    Ok(())
}

/// The pyramidal Lucas–Kanade tracker in window mode.
#[derive(Clone, Debug)]
pub struct LucasKanade {
    cfg: LkConfig,
    scratch: Scratch,
}

impl LucasKanade {
    /// A tracker with these parameters (checked when tracking).
    #[must_use]
    pub fn new(cfg: LkConfig) -> Self {
        Self {
            cfg,
            scratch: Scratch::default(),
        }
    }

    /// The parameters.
    #[must_use]
    pub fn config(&self) -> &LkConfig {
        &self.cfg
    }
}

impl PointTracker for LucasKanade {
    fn name(&self) -> &str {
        "lk"
    }

    fn track(
        &mut self,
        frames: &[&Rgb8Image],
        queries: &[[f32; 2]],
    ) -> std::result::Result<Tracks, TrackError> {
        Ok(self.track_clip(frames, queries)?)
    }
}

impl LucasKanade {
    /// [`PointTracker::track`] with this crate's error.
    fn track_clip(&mut self, frames: &[&Rgb8Image], queries: &[[f32; 2]]) -> Result<Tracks> {
        self.cfg.validate()?;
        let Some(first) = frames.first() else {
            return Err(TraceError::Invalid(
                "frames: expected at least one frame, got none".into(),
            ));
        };
        check_frame_usable(first, "frame 0")?;
        let (w, h) = (first.width, first.height);
        for (t, f) in frames.iter().enumerate().skip(1) {
            check_frame_size(f, &format!("frame {t}"), w, h)?;
        }
        for (i, q) in queries.iter().enumerate() {
            if !q[0].is_finite() || !q[1].is_finite() {
                return Err(TraceError::Invalid(format!(
                    "query {i}: expected finite pixel coordinates, got [{}, {}]",
                    q[0], q[1]
                )));
            }
        }
        let n = queries.len();
        let mut tracks = Tracks {
            points: queries.iter().map(|&q| vec![q; frames.len()]).collect(),
            visible: queries.iter().map(|_| vec![false; frames.len()]).collect(),
        };
        let mut pos: Vec<[f32; 2]> = queries.to_vec();
        let mut alive: Vec<bool> = queries.iter().map(|&q| in_image(q, w, h)).collect();
        for (vis, &a) in tracks.visible.iter_mut().zip(&alive) {
            vis[0] = a;
        }
        let prm = self.cfg.params();
        let mut prev = Pyramid::empty();
        let mut next = Pyramid::empty();
        build_pyramid(&self.cfg, &prm, first, &mut prev);
        for (t, frame) in frames.iter().enumerate().skip(1) {
            build_pyramid(&self.cfg, &prm, frame, &mut next);
            for i in 0..n {
                if alive[i] {
                    match step_point(&self.cfg, &prm, &prev, &next, pos[i], &mut self.scratch) {
                        Some(q) => pos[i] = q,
                        None => alive[i] = false,
                    }
                }
                tracks.points[i][t] = pos[i];
                tracks.visible[i][t] = alive[i];
            }
            std::mem::swap(&mut prev, &mut next);
        }
        Ok(tracks)
    }
}
