//! Helpers shared by the integration tests.
#![allow(dead_code, reason = "each test binary uses a subset")]
#![allow(clippy::unwrap_used, reason = "test helpers panic on failure")]

use std::collections::HashMap;
use std::path::PathBuf;

use st_model::candle_core::{DType, Device, Tensor};

pub fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

pub fn load(name: &str) -> HashMap<String, Tensor> {
    st_model::checkpoint::read_tensors(&fixtures().join(name), &Device::Cpu).unwrap()
}

/// The largest absolute difference between two tensors of one shape, in f32.
pub fn max_abs(a: &Tensor, b: &Tensor) -> f32 {
    st_model::ops::max_abs_diff(a, b).unwrap()
}

pub fn ids(t: &Tensor) -> Vec<u32> {
    t.to_dtype(DType::U32)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap()
}
