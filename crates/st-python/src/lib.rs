//! Python bindings of spatial-traces (`import spatial_traces`): the Spatial Traces pipeline,
//! the point trackers, ZoeDepth, the ST-VLA policy and the simulator, in-process, numpy in and
//! out. The module is `spatial_traces._native`; `python/spatial_traces` re-exports it with
//! type stubs.

mod arrays;
mod env;
mod errors;
mod policy;
mod traces;
mod zoe;

use pyo3::prelude::*;

/// The native module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<traces::SpatialTraces>()?;
    m.add_class::<traces::StepResult>()?;
    m.add_class::<traces::Trace>()?;
    m.add_class::<zoe::ZoeDepth>()?;
    m.add_class::<policy::Policy>()?;
    m.add_class::<env::Env>()?;
    m.add_function(wrap_pyfunction!(traces::track, m)?)?;
    m.add_function(wrap_pyfunction!(traces::draw_traces_rgb, m)?)?;
    m.add_function(wrap_pyfunction!(traces::draw_traces_into_depth, m)?)?;
    m.add_function(wrap_pyfunction!(env::env_action, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
