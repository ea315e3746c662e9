//! The per-episode Spatial Traces step pipeline.
//!
//! [`SpatialTraces`] holds one episode's state: the observation ring buffer, the point tracker and
//! the step counter. Each [`SpatialTraces::step`] pushes the new frame and depth map, tracks the
//! grid points over the buffered frames, selects the traces ([`crate::select`]) and draws them
//! into the current depth map ([`crate::depth_render`]). Two tracker modes:
//!
//! - [`TrackerMode::Streaming`]: a [`StreamingLk`] advances every live track by one frame per step
//!   (the cost does not grow with the buffer); its tracks span the buffered frames.
//! - [`TrackerMode::Window`]: any [`PointTracker`] re-tracks the whole buffer from its first frame,
//!   with the grid queries laid on that frame (the way CoTracker is used). During the warm-up no
//!   tracking is done in this mode, since its result would be discarded.

use serde::{Deserialize, Serialize};
use st_core::{DepthMap, Rgb8Image};

use crate::buffer::ObservationBuffer;
use crate::depth_render::{draw_traces_into_depth, DepthRenderConfig};
use crate::error::{Result, TraceError};
use crate::grid::{grid_queries, GridConfig};
use crate::lk::{LkConfig, LucasKanade, StreamingLk};
use crate::select::{select_traces, NoTrace, SelectConfig, Trace};
use st_core::tracker::{PointTracker, Tracks};

/// How the tracks of a step are obtained.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrackerMode {
    /// Advance live tracks by one frame per step (cost independent of the buffer length).
    #[default]
    Streaming,
    /// Re-track the whole buffer from its first frame every step.
    Window,
}

impl std::str::FromStr for TrackerMode {
    type Err = TraceError;

    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "streaming" => Ok(Self::Streaming),
            "window" => Ok(Self::Window),
            _ => Err(TraceError::Invalid(format!(
                "tracker mode: expected streaming or window, got {s:?}"
            ))),
        }
    }
}

/// Every parameter of the Spatial Traces pipeline except the tracker's own, with the paper's and
/// TraceVLA's defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SpatialTracesConfig {
    /// `b`: frames in the observation buffer (paper: 30; 7 and 15 for ablations).
    pub buffer: usize,
    /// Query grid points per side (30, so 900 points).
    pub grid_size: usize,
    /// Query grid margin in pixels; `None` is CoTracker's `width / 64`.
    pub grid_margin: Option<f32>,
    /// Tracker mode.
    pub mode: TrackerMode,
    /// Trace selection.
    pub select: SelectConfig,
    /// Drawing traces into depth.
    pub depth: DepthRenderConfig,
}

impl Default for SpatialTracesConfig {
    fn default() -> Self {
        Self {
            buffer: 30,
            grid_size: 30,
            grid_margin: None,
            mode: TrackerMode::Streaming,
            select: SelectConfig::default(),
            depth: DepthRenderConfig::default(),
        }
    }
}

impl SpatialTracesConfig {
    /// The query grid.
    #[must_use]
    pub fn grid(&self) -> GridConfig {
        GridConfig {
            size: self.grid_size,
            margin: self.grid_margin,
        }
    }

    /// Checks the parameters, naming the bad one.
    pub fn validate(&self) -> Result<()> {
        if !(2..=MAX_BUFFER).contains(&self.buffer) {
            return Err(TraceError::Invalid(format!(
                "buffer must hold 2 to {MAX_BUFFER} frames, got {}",
                self.buffer
            )));
        }
        if !(1..=MAX_GRID_SIZE).contains(&self.grid_size) {
            return Err(TraceError::Invalid(format!(
                "grid_size must be 1 to {MAX_GRID_SIZE} (points per side), got {}",
                self.grid_size
            )));
        }
        self.select.validate()?;
        self.depth.validate()
    }
}

/// The largest accepted buffer, in frames (the paper uses at most 30; each buffered 640x480
/// frame holds ~2.5 MB).
pub const MAX_BUFFER: usize = 256;

/// The largest accepted grid side (a 256 x 256 grid already tracks 65,536 points per frame).
pub const MAX_GRID_SIZE: usize = 256;

/// What one step produced.
#[derive(Clone, Debug, PartialEq)]
pub struct StepOutput {
    /// Episode step index (0-based).
    pub step: usize,
    /// The current depth map with the traces drawn in (untouched when there is no trace).
    pub traced_depth: DepthMap,
    /// The chosen traces; `first_frame` indexes the buffered frames (0 = oldest held).
    pub traces: Vec<Trace>,
    /// Episode step index of the oldest buffered frame, so trace position `k` belongs to episode
    /// frame `buffer_start + first_frame + k`.
    pub buffer_start: usize,
    /// Number of tracks the tracker returned.
    pub num_tracks: usize,
    /// Tracks inside the image and visible over the tested span.
    pub eligible: usize,
    /// Eligible tracks that are active.
    pub active: usize,
    /// Why there is no trace, when there is none.
    pub no_trace: Option<NoTrace>,
    /// Variant C: the constant depth drawn (metres).
    pub nearest_depth: Option<f32>,
}

enum Engine {
    Streaming(Box<StreamingLk>),
    Window(Box<dyn PointTracker>),
}

/// One episode of the Spatial Traces pipeline: `step(rgb, depth)` per control step, `reset()`
/// between episodes.
pub struct SpatialTraces {
    cfg: SpatialTracesConfig,
    buffer: ObservationBuffer,
    engine: Engine,
    /// The streaming tracker's tracks, rewritten in place every step.
    tracks: Tracks,
}

impl SpatialTraces {
    /// A pipeline with the pyramidal Lucas-Kanade tracker of `lk` in the mode `cfg.mode`.
    pub fn new(cfg: SpatialTracesConfig, lk: LkConfig) -> Result<Self> {
        cfg.validate()?;
        let engine = match cfg.mode {
            TrackerMode::Streaming => {
                Engine::Streaming(Box::new(StreamingLk::new(lk, cfg.grid(), cfg.buffer)))
            }
            TrackerMode::Window => Engine::Window(Box::new(LucasKanade::new(lk))),
        };
        Ok(Self {
            buffer: ObservationBuffer::new(cfg.buffer)?,
            cfg,
            engine,
            tracks: Tracks::default(),
        })
    }

    /// A window-mode pipeline over any point tracker (`cfg.mode` is set to window).
    pub fn with_tracker(
        mut cfg: SpatialTracesConfig,
        tracker: Box<dyn PointTracker>,
    ) -> Result<Self> {
        cfg.mode = TrackerMode::Window;
        cfg.validate()?;
        Ok(Self {
            buffer: ObservationBuffer::new(cfg.buffer)?,
            cfg,
            engine: Engine::Window(tracker),
            tracks: Tracks::default(),
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &SpatialTracesConfig {
        &self.cfg
    }

    /// The observation buffer (the current frame is its latest).
    #[must_use]
    pub fn buffer(&self) -> &ObservationBuffer {
        &self.buffer
    }

    /// Steps taken since the last reset.
    #[must_use]
    pub fn steps(&self) -> usize {
        self.buffer.total_pushed()
    }

    /// Starts a new episode: empties the buffer, the tracks and the step counter.
    pub fn reset(&mut self) {
        self.buffer.reset();
        if let Engine::Streaming(lk) = &mut self.engine {
            lk.reset();
        }
    }

    /// One control step: buffers `rgb` and its metric `depth` (same size), tracks, selects and
    /// draws the traces into `depth`.
    pub fn step(&mut self, rgb: Rgb8Image, depth: DepthMap) -> Result<StepOutput> {
        let step = self.buffer.total_pushed();
        if let Engine::Streaming(lk) = &mut self.engine {
            if depth.width != rgb.width || depth.height != rgb.height {
                return Err(TraceError::SizeMismatch {
                    what: format!("depth map of step {step}"),
                    expected_w: rgb.width,
                    expected_h: rgb.height,
                    got_w: depth.width,
                    got_h: depth.height,
                });
            }
            if let Some(first) = self.buffer.latest() {
                if first.rgb.width != rgb.width || first.rgb.height != rgb.height {
                    return Err(TraceError::SizeMismatch {
                        what: format!("frame of step {step} (the episode's frame size)"),
                        expected_w: first.rgb.width,
                        expected_h: first.rgb.height,
                        got_w: rgb.width,
                        got_h: rgb.height,
                    });
                }
            }
            lk.push(&rgb)?;
        }
        let (w, h) = (rgb.width, rgb.height);
        self.buffer.push(rgb, depth)?;
        let buffer_start = step + 1 - self.buffer.len();
        let warm_up = step < self.cfg.select.warmup_steps;
        match &mut self.engine {
            Engine::Streaming(lk) => lk.tracks_into(&mut self.tracks),
            Engine::Window(_) if warm_up => self.tracks = Tracks::default(),
            Engine::Window(tracker) => {
                let queries = grid_queries(w, h, &self.cfg.grid());
                self.tracks = tracker.track(&self.buffer.rgb_frames(), &queries)?;
            }
        }
        let tracks = &self.tracks;
        let frames = tracks.num_frames();
        if frames > self.buffer.len() {
            return Err(TraceError::Invalid(format!(
                "tracker returned tracks over {frames} frames, but the buffer holds {}",
                self.buffer.len()
            )));
        }
        let selection = select_traces(tracks, w, h, step, &self.cfg.select)?;
        // Tracks cover the latest `frames` buffered frames: re-index traces to the buffer.
        let offset = self.buffer.len() - frames;
        let traces: Vec<Trace> = selection
            .traces
            .into_iter()
            .map(|mut t| {
                t.first_frame += offset;
                t
            })
            .collect();
        let history = self.buffer.depth_maps();
        let traced = draw_traces_into_depth(&history, &traces, &self.cfg.depth)?;
        Ok(StepOutput {
            step,
            traced_depth: traced.depth,
            traces,
            buffer_start,
            num_tracks: tracks.len(),
            eligible: selection.eligible,
            active: selection.active,
            no_trace: selection.no_trace,
            nearest_depth: traced.nearest,
        })
    }
}
