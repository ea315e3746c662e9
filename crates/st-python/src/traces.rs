//! `SpatialTraces`, `StepResult`, `Trace`, `track` and the two drawing functions.

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyArray3, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyList, PySequence};
use st_core::{DepthMap, Rgb8Image};
use st_model::cotracker::CoTrackerTracker;
use st_traces::{
    draw_traces_into_depth as draw_depth, draw_traces_rgb as draw_rgb, ActivitySpan,
    DepthRenderConfig, DepthVariant, LkConfig, LucasKanade, NoTrace, PointTracker, RgbRenderConfig,
    SelectConfig, SpatialTracesConfig, TrackerMode,
};

use crate::arrays;
use crate::errors;

fn parse<T: std::str::FromStr>(value: &str, name: &str, expected: &str) -> PyResult<T> {
    value
        .parse()
        .map_err(|_| PyValueError::new_err(format!("{name}: expected {expected}, got {value:?}")))
}

/// The CoTracker3 tracker when `tracker == "cotracker3"` (weights required), `None` for `"lk"`.
pub fn cotracker(
    tracker: &str,
    weights: Option<PathBuf>,
    resolution: (usize, usize),
) -> PyResult<Option<CoTrackerTracker>> {
    match (tracker, weights) {
        ("lk", None) => Ok(None),
        ("lk", Some(w)) => Err(PyValueError::new_err(format!(
            "weights {} are only used with tracker=\"cotracker3\"",
            w.display()
        ))),
        ("cotracker3", None) => Err(PyValueError::new_err(
            "tracker=\"cotracker3\" needs weights= (safetensors; convert the upstream \
             scaled_offline.pth with `stvla model convert-cotracker IN.pth OUT.safetensors`)",
        )),
        ("cotracker3", Some(w)) => {
            let (h, wd) = resolution;
            if h == 0 || wd == 0 || h % 32 != 0 || wd % 32 != 0 {
                return Err(PyValueError::new_err(format!(
                    "resolution: expected (H, W) multiples of 32 (the released model: (384, 512)), \
                     got ({h}, {wd})"
                )));
            }
            if !w.is_file() {
                return Err(pyo3::exceptions::PyFileNotFoundError::new_err(format!(
                    "CoTracker3 weights {}: no such file",
                    w.display()
                )));
            }
            CoTrackerTracker::load_offline(&w, resolution)
                .map(Some)
                .map_err(errors::model)
        }
        (other, _) => Err(PyValueError::new_err(format!(
            "tracker: expected \"lk\" or \"cotracker3\", got {other:?}"
        ))),
    }
}

/// One trace: pixel positions of one tracked point over consecutive frames, oldest first.
#[pyclass(frozen, module = "spatial_traces")]
pub struct Trace {
    inner: st_traces::Trace,
    /// Episode frame index of the first position.
    start: usize,
}

#[pymethods]
impl Trace {
    /// A trace from `points` (float [n, 2], pixel x, y) whose first position lies in frame
    /// `first_frame` of the history it is drawn with (0 = oldest).
    #[new]
    #[pyo3(signature = (points, first_frame=0))]
    fn py_new(points: &Bound<'_, PyAny>, first_frame: usize) -> PyResult<Self> {
        let p = arrays::points(points, "points", false)?;
        Ok(Self {
            inner: st_traces::Trace {
                track: 0,
                first_frame,
                points: p,
                mean_displacement: 0.0,
            },
            start: first_frame,
        })
    }

    /// Pixel positions `[x, y]`, float32 [n, 2], oldest first.
    #[getter]
    fn points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        arrays::points_out(py, &self.inner.points)
    }

    /// Episode frame index of each position.
    #[getter]
    fn frames(&self) -> Vec<usize> {
        (0..self.inner.points.len())
            .map(|k| self.start + k)
            .collect()
    }

    /// Index of the first position's frame in the buffer (0 = oldest buffered frame).
    #[getter]
    fn first_frame(&self) -> usize {
        self.inner.first_frame
    }

    /// Index of the track among the tracker's points.
    #[getter]
    fn track(&self) -> usize {
        self.inner.track
    }

    /// Mean per-step L1 displacement over the measured span, pixels.
    #[getter]
    fn mean_displacement(&self) -> f32 {
        self.inner.mean_displacement
    }

    fn __len__(&self) -> usize {
        self.inner.points.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Trace(track={}, frames={}..{}, mean_displacement={:.2})",
            self.inner.track,
            self.start,
            self.start + self.inner.points.len(),
            self.inner.mean_displacement
        )
    }
}

/// What one `SpatialTraces.step` produced.
#[pyclass(frozen, get_all, module = "spatial_traces")]
pub struct StepResult {
    /// Episode step index (0-based).
    step: usize,
    /// The current depth map with the traces drawn in, float32 [H, W] metres.
    traced_depth: Py<PyArray2<f32>>,
    /// The chosen traces.
    traces: Py<PyList>,
    /// Eligible tracks that are active (moved more than the threshold).
    active: usize,
    /// Tracks inside the image and visible over the tested span.
    eligible: usize,
    /// Tracks the tracker returned.
    num_tracks: usize,
    /// Episode step index of the oldest buffered frame.
    buffer_start: usize,
    /// Why there is no trace (`"warm_up"`, `"too_few_frames"`, `"too_few_active"`), or None.
    no_trace: Option<String>,
    /// Variant C: the constant depth drawn (metres), or None.
    nearest_depth: Option<f32>,
    /// Milliseconds the Rust pipeline took (the call's time without its Python conversions).
    compute_ms: f64,
}

#[pymethods]
impl StepResult {
    fn __repr__(&self, py: Python<'_>) -> String {
        format!(
            "StepResult(step={}, traces={}, active={}, no_trace={})",
            self.step,
            self.traces.bind(py).len(),
            self.active,
            self.no_trace
                .as_deref()
                .map_or_else(|| "None".to_owned(), |n| format!("'{n}'"))
        )
    }
}

fn no_trace_name(n: NoTrace) -> &'static str {
    match n {
        NoTrace::WarmUp => "warm_up",
        NoTrace::TooFewFrames => "too_few_frames",
        NoTrace::TooFewActive { .. } => "too_few_active",
    }
}

/// The Spatial Traces pipeline of one episode: `step(rgb, depth)` per control step.
#[pyclass(frozen, module = "spatial_traces")]
pub struct SpatialTraces {
    inner: Mutex<st_traces::SpatialTraces>,
}

#[pymethods]
impl SpatialTraces {
    /// A pipeline with `stvla trace`'s defaults (buffer 30, variant C, Lucas-Kanade, K = 5).
    #[new]
    #[pyo3(signature = (
        buffer=30, variant="c", tracker="lk", k=5, window=None, warmup=5, seed=0,
        grid_size=30, min_positions=10, active_threshold=1.0, activity_span="window",
        line_width=2.0, percentile=1.0, tracker_mode="streaming", weights=None,
        resolution=(384, 512), lk_window=21, lk_levels=3
    ))]
    #[allow(clippy::too_many_arguments)]
    fn py_new(
        buffer: usize,
        variant: &str,
        tracker: &str,
        k: usize,
        window: Option<usize>,
        warmup: usize,
        seed: u64,
        grid_size: usize,
        min_positions: usize,
        active_threshold: f32,
        activity_span: &str,
        line_width: f32,
        percentile: f32,
        tracker_mode: &str,
        weights: Option<PathBuf>,
        resolution: (usize, usize),
        lk_window: usize,
        lk_levels: usize,
    ) -> PyResult<Self> {
        let activity_span = match activity_span {
            "window" => ActivitySpan::Window,
            "buffer" => ActivitySpan::Buffer,
            other => {
                return Err(PyValueError::new_err(format!(
                    "activity_span: expected \"window\" or \"buffer\", got {other:?}"
                )))
            }
        };
        let cfg = SpatialTracesConfig {
            buffer,
            grid_size,
            grid_margin: None,
            mode: parse::<TrackerMode>(tracker_mode, "tracker_mode", "streaming or window")?,
            select: SelectConfig {
                num_traces: k,
                window,
                min_positions,
                active_threshold,
                warmup_steps: warmup,
                activity_span,
                seed,
            },
            depth: DepthRenderConfig {
                variant: parse::<DepthVariant>(variant, "variant", "\"a\", \"b\" or \"c\"")?,
                line_width,
                nearest_percentile: percentile,
            },
        };
        let lk = LkConfig {
            window: lk_window,
            levels: lk_levels,
            ..LkConfig::default()
        };
        lk.validate().map_err(errors::trace)?;
        let pipeline = match cotracker(tracker, weights, resolution)? {
            Some(t) => st_traces::SpatialTraces::with_tracker(cfg, Box::new(t)),
            None => st_traces::SpatialTraces::new(cfg, lk),
        }
        .map_err(errors::trace)?;
        Ok(Self {
            inner: Mutex::new(pipeline),
        })
    }

    /// One control step: `rgb` uint8 [H, W, 3] and its metric `depth` float32 [H, W] (same
    /// size, every frame of an episode the same size).
    fn step(
        &self,
        py: Python<'_>,
        rgb: &Bound<'_, PyAny>,
        depth: &Bound<'_, PyAny>,
    ) -> PyResult<StepResult> {
        let img = arrays::rgb(rgb, "rgb")?;
        let d = arrays::depth(depth, "depth", Some((img.width, img.height)))?;
        let (out, compute_ms) = py.detach(|| {
            let mut p = self
                .inner
                .lock()
                .map_err(|_| errors::poisoned("SpatialTraces"))?;
            let start = Instant::now();
            let out = p.step(img, d).map_err(errors::trace)?;
            Ok::<_, PyErr>((out, start.elapsed().as_secs_f64() * 1e3))
        })?;
        let traces = out
            .traces
            .into_iter()
            .map(|t| {
                let start = out.buffer_start + t.first_frame;
                Trace { inner: t, start }
            })
            .collect::<Vec<_>>();
        Ok(StepResult {
            step: out.step,
            traced_depth: arrays::depth_out(py, out.traced_depth)?.unbind(),
            traces: PyList::new(py, traces)?.unbind(),
            active: out.active,
            eligible: out.eligible,
            num_tracks: out.num_tracks,
            buffer_start: out.buffer_start,
            no_trace: out.no_trace.map(|n| no_trace_name(n).to_owned()),
            nearest_depth: out.nearest_depth,
            compute_ms,
        })
    }

    /// Starts a new episode: empties the buffer, the tracks and the step counter.
    fn reset(&self) -> PyResult<()> {
        self.inner
            .lock()
            .map_err(|_| errors::poisoned("SpatialTraces"))?
            .reset();
        Ok(())
    }

    /// Steps taken since the last reset.
    #[getter]
    fn steps(&self) -> PyResult<usize> {
        Ok(self
            .inner
            .lock()
            .map_err(|_| errors::poisoned("SpatialTraces"))?
            .steps())
    }
}

/// Traces from a sequence of `Trace` objects or float [n, 2] arrays; an array's positions end
/// at the last of `frames` history frames.
fn traces_arg(obj: &Bound<'_, PyAny>, frames: usize) -> PyResult<Vec<st_traces::Trace>> {
    let seq = obj.cast::<PySequence>().map_err(|_| {
        PyValueError::new_err("traces: expected a list of Trace or float [n, 2] arrays")
    })?;
    let mut out = Vec::new();
    for (i, item) in seq.try_iter()?.enumerate() {
        let item = item?;
        if let Ok(t) = item.cast::<Trace>() {
            out.push(t.get().inner.clone());
            continue;
        }
        let points = arrays::points(&item, &format!("traces[{i}]"), false)?;
        let first_frame = frames.saturating_sub(points.len());
        out.push(st_traces::Trace {
            track: i,
            first_frame,
            points,
            mean_displacement: 0.0,
        });
    }
    Ok(out)
}

/// Draws traces on a copy of `rgb` (uint8 [H, W, 3]): polylines and arrow heads.
#[pyfunction]
#[pyo3(signature = (rgb, traces, line_width=2.0))]
pub fn draw_traces_rgb<'py>(
    py: Python<'py>,
    rgb: &Bound<'py, PyAny>,
    traces: &Bound<'py, PyAny>,
    line_width: f32,
) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let img = arrays::rgb(rgb, "rgb")?;
    let t = traces_arg(traces, 1)?;
    let cfg = RgbRenderConfig {
        line_width,
        ..RgbRenderConfig::default()
    };
    let out = py
        .detach(|| draw_rgb(&img, &t, &cfg))
        .map_err(errors::trace)?;
    arrays::rgb_out(py, out)
}

/// Draws traces into `depth` (float32 [H, W] metres) with variant `"a"`, `"b"` or `"c"`;
/// `depth_history` (oldest first, ending with `depth`'s own frame excluded) gives variants A
/// and B the earlier frames' depths.
#[pyfunction]
#[pyo3(signature = (depth, traces, variant="c", depth_history=None, line_width=2.0, percentile=1.0))]
pub fn draw_traces_into_depth<'py>(
    py: Python<'py>,
    depth: &Bound<'py, PyAny>,
    traces: &Bound<'py, PyAny>,
    variant: &str,
    depth_history: Option<&Bound<'py, PyAny>>,
    line_width: f32,
    percentile: f32,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let current = arrays::depth(depth, "depth", None)?;
    let mut history: Vec<DepthMap> = Vec::new();
    if let Some(h) = depth_history {
        let seq = h.cast::<PySequence>().map_err(|_| {
            PyValueError::new_err("depth_history: expected a list of float32 [H, W] arrays")
        })?;
        for (i, d) in seq.try_iter()?.enumerate() {
            history.push(arrays::depth(
                &d?,
                &format!("depth_history[{i}]"),
                Some((current.width, current.height)),
            )?);
        }
    }
    history.push(current);
    let t = traces_arg(traces, history.len())?;
    let cfg = DepthRenderConfig {
        variant: parse::<DepthVariant>(variant, "variant", "\"a\", \"b\" or \"c\"")?,
        line_width,
        nearest_percentile: percentile,
    };
    let out = py
        .detach(|| {
            let refs: Vec<&DepthMap> = history.iter().collect();
            draw_depth(&refs, &t, &cfg)
        })
        .map_err(errors::trace)?;
    arrays::depth_out(py, out.depth)
}

/// Tracks `queries` (float [N, 2], pixel x, y on the first frame) through `frames` (uint8
/// [T, H, W, 3]); returns `(tracks float32 [N, T, 2], visible bool [N, T])`.
#[pyfunction]
#[pyo3(signature = (frames, queries, tracker="lk", weights=None, resolution=(384, 512)))]
pub fn track<'py>(
    py: Python<'py>,
    frames: &Bound<'py, PyAny>,
    queries: &Bound<'py, PyAny>,
    tracker: &str,
    weights: Option<PathBuf>,
    resolution: (usize, usize),
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyArray2<bool>>)> {
    let video = video_frames(frames)?;
    let q = arrays::points(queries, "queries", false)?;
    let mut t: Box<dyn PointTracker> = match cotracker(tracker, weights, resolution)? {
        Some(c) => Box::new(c),
        None => Box::new(LucasKanade::new(LkConfig::default())),
    };
    let tracks = py
        .detach(|| {
            let refs: Vec<&Rgb8Image> = video.iter().collect();
            t.track(&refs, &q)
        })
        .map_err(|e| errors::trace(e.into()))?;
    let (n, f) = (tracks.len(), video.len());
    let flat: Vec<f32> = tracks.points.iter().flatten().flatten().copied().collect();
    let vis: Vec<bool> = tracks.visible.iter().flatten().copied().collect();
    let pts = numpy::ndarray::Array3::from_shape_vec((n, f, 2), flat)
        .map_err(|e| PyValueError::new_err(format!("tracks: {e}")))?
        .into_pyarray(py)
        .into_any();
    let vis = Array2::from_shape_vec((n, f), vis)
        .map_err(|e| PyValueError::new_err(format!("visible: {e}")))?
        .into_pyarray(py);
    Ok((pts, vis))
}

/// The frames of a uint8 [T, H, W, 3] array (T >= 2).
fn video_frames(obj: &Bound<'_, PyAny>) -> PyResult<Vec<Rgb8Image>> {
    let arr = obj
        .cast::<numpy::PyUntypedArray>()
        .map_err(|_| PyValueError::new_err("frames: expected a numpy array uint8 [T, H, W, 3]"))?;
    let shape = arr.shape().to_vec();
    let [t, h, w, 3] = shape.as_slice() else {
        return Err(PyValueError::new_err(format!(
            "frames: expected shape [T, H, W, 3], got {shape:?}"
        )));
    };
    if *t < 2 || *h == 0 || *w == 0 {
        return Err(PyValueError::new_err(format!(
            "frames: expected at least 2 frames of H, W > 0, got shape {shape:?}"
        )));
    }
    let typed = arr.cast::<numpy::PyArray4<u8>>().map_err(|_| {
        PyValueError::new_err(format!(
            "frames: expected dtype uint8, got {}",
            arrays::dtype_name(arr)
        ))
    })?;
    let ro = typed.readonly();
    let a = ro.as_array();
    (0..*t)
        .map(|i| {
            let data: Vec<u8> = a
                .index_axis(numpy::ndarray::Axis(0), i)
                .iter()
                .copied()
                .collect();
            Rgb8Image::from_raw(*w, *h, data)
                .map_err(|e| PyValueError::new_err(format!("frames[{i}]: {e}")))
        })
        .collect()
}
