//! The libraries' errors as Python exceptions, with the Rust message: bad input is a
//! `ValueError`, a missing file a `FileNotFoundError`, anything else a `RuntimeError`.

use std::path::{Path, PathBuf};

use pyo3::exceptions::{PyFileNotFoundError, PyRuntimeError, PyValueError};
use pyo3::PyErr;
use st_policy::PolicyError;
use st_sim::SimError;
use st_traces::TraceError;

/// A Spatial Traces error: the caller's input (sizes, parameters) or a failed tracker.
pub fn trace(e: TraceError) -> PyErr {
    match e {
        TraceError::SizeMismatch { .. } | TraceError::Invalid(_) => {
            PyValueError::new_err(e.to_string())
        }
        TraceError::Core(st_core::CoreError::Io { .. }) => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        TraceError::Tracker { .. } | TraceError::Core(_) => PyRuntimeError::new_err(e.to_string()),
    }
}

/// A policy error: a bad observation or setting, or a failed inference.
pub fn policy(e: PolicyError) -> PyErr {
    match e {
        PolicyError::BadObservation(_) | PolicyError::Setup(_) => {
            PyValueError::new_err(e.to_string())
        }
        PolicyError::Inference(_) => PyRuntimeError::new_err(e.to_string()),
    }
}

/// A simulator error.
pub fn sim(e: SimError) -> PyErr {
    match e {
        SimError::Io { .. } | SimError::MissingAsset { .. } => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        SimError::UnknownTask(_)
        | SimError::EpisodeOutOfRange(_)
        | SimError::NonFiniteAction { .. }
        | SimError::Invalid(_) => PyValueError::new_err(e.to_string()),
        _ => PyRuntimeError::new_err(e.to_string()),
    }
}

/// A model error (loading or running a checkpoint).
pub fn model(e: st_model::ModelError) -> PyErr {
    match e {
        st_model::ModelError::Io { .. }
        | st_model::ModelError::Core(st_core::CoreError::Io { .. }) => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        st_model::ModelError::Input { .. } => PyValueError::new_err(e.to_string()),
        _ => PyRuntimeError::new_err(e.to_string()),
    }
}

/// A checkpoint directory (or a hub id `org/name[@revision]` found in the local cache), or a
/// `FileNotFoundError` naming what was looked for.
pub fn checkpoint_dir(arg: &Path, what: &str) -> Result<PathBuf, PyErr> {
    let dir = st_model::hub::resolve_checkpoint(arg)
        .map_err(|e| PyFileNotFoundError::new_err(format!("{what}: {e}")))?;
    if dir.is_dir() {
        Ok(dir)
    } else {
        Err(PyFileNotFoundError::new_err(format!(
            "{what}: {} is not a checkpoint directory (nor a hub id org/name found in the local \
             Hugging Face cache)",
            dir.display()
        )))
    }
}

/// A poisoned lock (an earlier call panicked while holding it).
pub fn poisoned(what: &str) -> PyErr {
    PyRuntimeError::new_err(format!(
        "{what}: an earlier call failed while holding this object; create a new one"
    ))
}
