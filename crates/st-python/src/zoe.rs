//! `ZoeDepth`: metric depth from RGB, as SpatialVLA computes it.

use std::path::PathBuf;

use numpy::PyArray2;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use st_model::{LoadOptions, ZoeDepthEstimator};

use crate::arrays;
use crate::errors;

/// The one device this build runs models on.
pub fn check_device(device: &str) -> PyResult<()> {
    match device {
        "cpu" => Ok(()),
        other => Err(PyValueError::new_err(format!(
            "device: this build runs on \"cpu\" only, got {other:?}"
        ))),
    }
}

/// ZoeDepth (standalone, or the `vision_zoe_model` inside a SpatialVLA checkpoint).
#[pyclass(frozen, module = "spatial_traces")]
pub struct ZoeDepth {
    inner: ZoeDepthEstimator,
}

#[pymethods]
impl ZoeDepth {
    /// Loads the ZoeDepth of checkpoint `dir` (or a hub id in the local cache); `size` is the
    /// square input (default: the checkpoint's image size, 224 for a standalone ZoeDepth).
    #[staticmethod]
    #[pyo3(signature = (dir, device="cpu", size=None))]
    fn load(py: Python<'_>, dir: PathBuf, device: &str, size: Option<usize>) -> PyResult<Self> {
        check_device(device)?;
        let dir = errors::checkpoint_dir(&dir, "ZoeDepth.load")?;
        let inner = py.detach(|| -> PyResult<ZoeDepthEstimator> {
            let size = match size {
                Some(s) => s,
                None => ZoeDepthEstimator::checkpoint_size(&dir).map_err(errors::model)?,
            };
            ZoeDepthEstimator::load(&dir, size, &LoadOptions::default()).map_err(errors::model)
        })?;
        Ok(Self { inner })
    }

    /// Depth in metres (float32 [H, W]) of `rgb` (uint8 [H, W, 3]).
    fn predict<'py>(
        &self,
        py: Python<'py>,
        rgb: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let img = arrays::rgb(rgb, "rgb")?;
        let d = py
            .detach(|| self.inner.estimate_rgb(&img))
            .map_err(errors::model)?;
        arrays::depth_out(py, d)
    }
}
