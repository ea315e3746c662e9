//! `Env`: the four SimplerEnv WidowX tasks in our simulator, with gymnasium's `reset`/`step`
//! shapes and SimplerEnv's info keys; `env_action` turns a policy's raw action into its action.

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use st_policy::PolicyObservation;
use st_sim::{AssetSource, EnvConfig, LayoutSet, Observation, StepFlags, Task};

use crate::arrays;
use crate::errors;

struct Inner {
    env: st_sim::Env,
    task: Task,
    episode: usize,
    seed: u64,
    /// Steps taken in the current episode; `None` before the first reset.
    t: Option<usize>,
    truncated: bool,
}

/// What `Env.step` returns: `(obs, reward, terminated, truncated, info)`.
type Transition<'py> = (Bound<'py, PyDict>, f64, bool, bool, Bound<'py, PyDict>);

/// One task of the simulator; `reset()` starts episode `episode` (a layout of `layouts`).
#[pyclass(frozen, module = "spatial_traces")]
pub struct Env {
    inner: Mutex<Inner>,
    task: Task,
}

fn obs_dict<'py>(py: Python<'py>, po: PolicyObservation) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("observation/image", arrays::rgb_out(py, po.image)?)?;
    if let Some(depth) = po.depth {
        d.set_item("observation/depth", arrays::depth_out(py, depth)?)?;
    }
    if let Some(k) = po.intrinsics {
        d.set_item(
            "observation/intrinsics",
            arrays::vector_out(py, vec![k.fx, k.fy, k.cx, k.cy]),
        )?;
    }
    if let Some(s) = po.state {
        d.set_item("observation/state", arrays::vector_out(py, s))?;
    }
    if let Some(p) = po.privileged {
        d.set_item("observation/privileged", arrays::vector_out(py, p))?;
    }
    d.set_item("prompt", po.prompt)?;
    Ok(d)
}

fn info_dict<'py>(
    py: Python<'py>,
    flags: &StepFlags,
    t: usize,
    ik_failed: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("elapsed_steps", t)?;
    d.set_item("is_src_obj_grasped", flags.is_src_obj_grasped)?;
    d.set_item("consecutive_grasp", flags.consecutive_grasp)?;
    d.set_item("moved_correct_obj", flags.moved_correct_obj)?;
    d.set_item("moved_wrong_obj", flags.moved_wrong_obj)?;
    d.set_item("src_on_target", flags.src_on_target)?;
    d.set_item("success", flags.success)?;
    d.set_item("ik_failed", ik_failed)?;
    Ok(d)
}

/// What the policy sees after `obs`: image, depth, intrinsics, end-effector state, expert state.
fn policy_view(inner: &Inner, obs: &Observation) -> PyResult<PolicyObservation> {
    let state = inner.env.state().map_err(errors::sim)?;
    Ok(st_eval::closed_loop::policy_observation(obs, &state))
}

#[pymethods]
impl Env {
    /// A simulator for `task` (spoon, carrot, stack, eggplant or SimplerEnv's env names);
    /// `assets` is SimplerEnv's asset folder (default: `$STVLA_ASSETS`, else the repository's
    /// bundled `assets/simpler_bridge`; "primitive" for primitive shapes); `layouts` "canonical"
    /// (SimplerEnv's 24) or "random:SEED".
    #[new]
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (task, episode=0, assets=None, width=640, height=480, layouts="canonical", seed=0))]
    fn py_new(
        py: Python<'_>,
        task: &str,
        episode: usize,
        assets: Option<PathBuf>,
        width: usize,
        height: usize,
        layouts: &str,
        seed: u64,
    ) -> PyResult<Self> {
        let task = Task::parse(task).map_err(errors::sim)?;
        let layouts = LayoutSet::parse(layouts).map_err(errors::sim)?;
        layouts.check_episode(episode).map_err(errors::sim)?;
        let assets = AssetSource::resolve(assets.as_deref())
            .map_err(|e| pyo3::exceptions::PyFileNotFoundError::new_err(format!("assets: {e}")))?;
        let cfg = EnvConfig {
            assets,
            width,
            height,
            render: true,
            layouts,
        };
        let env = py.detach(|| st_sim::Env::new(cfg)).map_err(errors::sim)?;
        Ok(Self {
            inner: Mutex::new(Inner {
                env,
                task,
                episode,
                seed,
                t: None,
                truncated: false,
            }),
            task,
        })
    }

    /// Starts the episode (`options={"episode": N}` picks another one): `(obs, info)`.
    #[pyo3(signature = (seed=None, options=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: Option<u64>,
        options: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        let episode = match options
            .map(|o| o.get_item("episode"))
            .transpose()?
            .flatten()
        {
            Some(e) => Some(e.extract::<usize>().map_err(|_| {
                PyValueError::new_err("options[\"episode\"]: expected a non-negative int")
            })?),
            None => None,
        };
        let po = py.detach(|| -> PyResult<PolicyObservation> {
            let mut g = self.inner.lock().map_err(|_| errors::poisoned("Env"))?;
            let inner = &mut *g;
            if let Some(e) = episode {
                inner
                    .env
                    .config()
                    .layouts
                    .check_episode(e)
                    .map_err(errors::sim)?;
                inner.episode = e;
            }
            if let Some(s) = seed {
                inner.seed = s;
            }
            let obs = inner
                .env
                .reset(inner.task, inner.episode, inner.seed)
                .map_err(errors::sim)?;
            inner.t = Some(0);
            inner.truncated = false;
            policy_view(inner, &obs)
        })?;
        let info = info_dict(py, &StepFlags::default(), 0, false)?;
        let g = self.inner.lock().map_err(|_| errors::poisoned("Env"))?;
        info.set_item("episode_id", g.episode)?;
        drop(g);
        Ok((obs_dict(py, po)?, info))
    }

    /// Applies one action `[dx, dy, dz, rx, ry, rz, gripper]` (SimplerEnv's: metres, axis-angle,
    /// gripper -1 close .. 1 open): `(obs, reward, terminated, truncated, info)`, reward 1.0 on
    /// success, `terminated` on success, `truncated` at the task's horizon.
    fn step<'py>(&self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<Transition<'py>> {
        let a = arrays::action(action, "action")?;
        let (po, info, compute_ms) = py.detach(|| -> PyResult<_> {
            let mut g = self.inner.lock().map_err(|_| errors::poisoned("Env"))?;
            let inner = &mut *g;
            let Some(t) = inner.t else {
                return Err(PyRuntimeError::new_err("Env.step: call reset() first"));
            };
            if inner.truncated {
                return Err(PyRuntimeError::new_err(format!(
                    "Env.step: the episode ended at its horizon ({t} steps); call reset()"
                )));
            }
            let start = Instant::now();
            let (obs, info) = inner
                .env
                .step(&st_core::Action::from_array(a))
                .map_err(errors::sim)?;
            inner.t = Some(t + 1);
            inner.truncated = info.truncated;
            let view = policy_view(inner, &obs)?;
            Ok((view, info, start.elapsed().as_secs_f64() * 1e3))
        })?;
        let d = info_dict(py, &info.flags, info.t, info.ik_failed)?;
        d.set_item("compute_ms", compute_ms)?;
        let reward = if info.flags.success { 1.0 } else { 0.0 };
        Ok((
            obs_dict(py, po)?,
            reward,
            info.flags.success,
            info.truncated,
            d,
        ))
    }

    /// The task's instruction (SimplerEnv's `get_language_instruction()`).
    fn get_language_instruction(&self) -> &'static str {
        self.task.instruction()
    }

    /// Steps per episode (60, or 120 for the eggplant).
    #[getter]
    fn max_episode_steps(&self) -> usize {
        self.task.max_steps()
    }

    /// SimplerEnv's environment id of the task.
    #[getter]
    fn env_id(&self) -> &'static str {
        self.task.env_id()
    }
}

/// SimplerEnv's action for a policy's raw action `[dx, dy, dz, roll, pitch, yaw, open]`
/// (Bridge's: Euler angles, gripper openness 0..1): axis-angle rotation, gripper -1 / 1.
#[pyfunction]
pub fn env_action<'py>(
    py: Python<'py>,
    raw: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, numpy::PyArray1<f32>>> {
    let r = arrays::action(raw, "raw")?;
    Ok(arrays::vector_out(
        py,
        st_sim::adapter::env_action(&r).to_array().to_vec(),
    ))
}
