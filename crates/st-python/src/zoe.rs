//! `ZoeDepth`: metric depth from RGB, as SpatialVLA computes it.

use std::path::PathBuf;

use numpy::PyArray2;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use st_model::{LoadOptions, ZoeDepthEstimator};

use crate::arrays;
use crate::errors;

/// The load options of `device` ("cpu", "cuda", "cuda:N", "auto") and `dtype` ("f32", "bf16",
/// "f16"); a GPU request on a build without CUDA, a missing GPU and bf16 on the CPU are
/// `ValueError`s naming the argument.
pub fn load_options(device: &str, dtype: &str) -> PyResult<LoadOptions> {
    let bad = |arg: &str, e: st_model::ModelError| PyValueError::new_err(format!("{arg}: {e}"));
    let choice: st_model::DeviceChoice = device.parse().map_err(|e| bad("device", e))?;
    let precision: st_model::Precision = dtype.parse().map_err(|e| bad("dtype", e))?;
    let device = choice.resolve().map_err(|e| bad("device", e))?;
    st_model::device::check_precision(&device, precision).map_err(|e| bad("dtype", e))?;
    Ok(LoadOptions {
        dtype: precision.dtype(),
        device,
        ..LoadOptions::default()
    })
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
    #[pyo3(signature = (dir, device="cpu", size=None, dtype="f32"))]
    fn load(
        py: Python<'_>,
        dir: PathBuf,
        device: &str,
        size: Option<usize>,
        dtype: &str,
    ) -> PyResult<Self> {
        let opts = load_options(device, dtype)?;
        let dir = errors::checkpoint_dir(&dir, "ZoeDepth.load")?;
        let inner = py.detach(|| -> PyResult<ZoeDepthEstimator> {
            let size = match size {
                Some(s) => s,
                None => ZoeDepthEstimator::checkpoint_size(&dir).map_err(errors::model)?,
            };
            ZoeDepthEstimator::load(&dir, size, &opts).map_err(errors::model)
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
