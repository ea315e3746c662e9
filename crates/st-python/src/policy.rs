//! `Policy`: the ST-VLA policy (or the scripted expert) with openpi's `infer(obs) -> dict`.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use pyo3::exceptions::{PyKeyError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use st_core::DepthSource;
use st_policy::{PolicyObservation, StVlaConfig, StVlaModel, StVlaPolicy};
use st_traces::TraceMode;

use crate::arrays;
use crate::errors;
use crate::traces::cotracker;
use crate::zoe::load_options;

/// A control policy with explicit episodes, called as openpi's policies are.
#[pyclass(frozen, module = "spatial_traces")]
pub struct Policy {
    inner: Mutex<Box<dyn st_policy::Policy>>,
}

/// The observation of an openpi-shaped dict (the keys `stvla serve` reads).
fn observation(obs: &Bound<'_, PyDict>) -> PyResult<(PolicyObservation, bool)> {
    let image = obs.get_item("observation/image")?.ok_or_else(|| {
        PyKeyError::new_err("obs: missing \"observation/image\" (uint8 [H, W, 3])")
    })?;
    let image = arrays::rgb(&image, "observation/image")?;
    let prompt = obs
        .get_item("prompt")?
        .ok_or_else(|| PyKeyError::new_err("obs: missing \"prompt\" (the instruction string)"))?;
    if !prompt.is_instance_of::<PyString>() {
        return Err(PyTypeError::new_err("obs[\"prompt\"]: expected a str"));
    }
    let prompt: String = prompt.extract()?;
    let mut po = PolicyObservation::new(image, &prompt);
    let size = (po.image.width, po.image.height);
    if let Some(d) = obs.get_item("observation/depth")? {
        po.depth = Some(arrays::depth(&d, "observation/depth", Some(size))?);
    }
    if let Some(k) = obs.get_item("observation/intrinsics")? {
        po.intrinsics = Some(arrays::intrinsics(&k, "observation/intrinsics")?);
    }
    if let Some(s) = obs.get_item("observation/state")? {
        #[allow(clippy::cast_possible_truncation)]
        let v = arrays::vector_f64(&s, "observation/state")?
            .into_iter()
            .map(|x| x as f32)
            .collect();
        po.state = Some(v);
    }
    if let Some(p) = obs.get_item("observation/privileged")? {
        po.privileged = Some(arrays::vector_f64(&p, "observation/privileged")?);
    }
    let reset = match obs.get_item("reset")? {
        Some(r) => r
            .extract::<bool>()
            .map_err(|_| PyTypeError::new_err("obs[\"reset\"]: expected a bool"))?,
        None => false,
    };
    Ok((po, reset))
}

#[pymethods]
impl Policy {
    /// Loads an ST-VLA checkpoint directory (or a hub id in the local cache) with `stvla
    /// serve`'s settings: `traces` none, a, b, c or tracevla; `depth` "observation" (sent with
    /// each observation) or "zoe" (estimated from RGB with the checkpoint's ZoeDepth).
    #[staticmethod]
    #[pyo3(signature = (
        dir, traces="c", buffer=30, device="cpu", depth="observation", tracker="lk",
        weights=None, resolution=(384, 512), trace_window=None, ensemble=true, seed=0,
        unnorm_key=None, max_prompt_tokens=512, dtype="f32"
    ))]
    #[allow(clippy::too_many_arguments)]
    fn load(
        py: Python<'_>,
        dir: PathBuf,
        traces: &str,
        buffer: usize,
        device: &str,
        depth: &str,
        tracker: &str,
        weights: Option<PathBuf>,
        resolution: (usize, usize),
        trace_window: Option<usize>,
        ensemble: bool,
        seed: u64,
        unnorm_key: Option<String>,
        max_prompt_tokens: usize,
        dtype: &str,
    ) -> PyResult<Self> {
        let opts = load_options(device, dtype)?;
        let traces: TraceMode = traces.parse().map_err(errors::trace)?;
        let depth: DepthSource = depth
            .parse()
            .map_err(|e: st_core::CoreError| PyValueError::new_err(format!("depth: {e}")))?;
        let mut cfg = StVlaConfig {
            traces,
            ensemble,
            unnorm_key,
            max_prompt_tokens,
            tracker: cotracker(tracker, weights, resolution)?,
            ..StVlaConfig::default()
        };
        cfg.pipeline.buffer = buffer;
        cfg.pipeline.select.window = trace_window;
        cfg.pipeline.select.seed = seed;
        if cfg.traces != TraceMode::None {
            cfg.pipeline
                .validate()
                .map_err(|e| PyValueError::new_err(format!("spatial traces: {e}")))?;
        }
        let dir = errors::checkpoint_dir(&dir, "Policy.load")?;
        let policy = py.detach(|| -> PyResult<StVlaPolicy> {
            let model = StVlaModel::load_with_depth(&dir, depth, &opts).map_err(errors::policy)?;
            StVlaPolicy::new(Arc::new(model), cfg).map_err(errors::policy)
        })?;
        Ok(Self {
            inner: Mutex::new(Box::new(policy)),
        })
    }

    /// The simulator's scripted expert (needs `observation/privileged`, which `Env` sends).
    #[staticmethod]
    fn scripted() -> Self {
        Self {
            inner: Mutex::new(Box::new(st_eval::ScriptedPolicy::new())),
        }
    }

    /// Maps one observation (openpi's keys: `observation/image` uint8 [H, W, 3], `prompt`, and
    /// optionally `observation/depth`, `observation/intrinsics`, `observation/state`,
    /// `observation/privileged`, `reset`) to `{"actions": float32 [n, 7], "policy_timing":
    /// {"infer_ms": ...}}`: raw actions in Bridge's space (`env_action` turns one into the
    /// simulator's).
    fn infer<'py>(&self, py: Python<'py>, obs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
        let obs = obs
            .cast::<PyDict>()
            .map_err(|_| PyTypeError::new_err("obs: expected a dict of observation keys"))?;
        let (po, reset) = observation(obs)?;
        let start = Instant::now();
        let chunk = py.detach(|| {
            let mut p = self.inner.lock().map_err(|_| errors::poisoned("Policy"))?;
            if reset {
                p.reset();
            }
            p.infer(&po).map_err(errors::policy)
        })?;
        let ms = start.elapsed().as_secs_f64() * 1e3;
        let out = PyDict::new(py);
        out.set_item("actions", arrays::actions_out(py, &chunk.actions)?)?;
        let timing = PyDict::new(py);
        timing.set_item("infer_ms", ms)?;
        out.set_item("policy_timing", timing)?;
        Ok(out)
    }

    /// Starts a new episode.
    fn reset(&self) -> PyResult<()> {
        self.inner
            .lock()
            .map_err(|_| errors::poisoned("Policy"))?
            .reset();
        Ok(())
    }

    /// What the policy says about itself (the server's metadata frame).
    #[getter]
    fn metadata<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let m = self
            .inner
            .lock()
            .map_err(|_| errors::poisoned("Policy"))?
            .metadata();
        let d = PyDict::new(py);
        d.set_item("policy", m.policy)?;
        d.set_item("action_horizon", m.action_horizon)?;
        d.set_item("action_dim", m.action_dim)?;
        d.set_item("image_size", m.image_size.map(|[h, w]| (h, w)))?;
        d.set_item("uses_depth", m.uses_depth)?;
        Ok(d)
    }
}
