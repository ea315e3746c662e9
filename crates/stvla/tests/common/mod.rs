//! What the `stvla` CLI tests share: running the binary and passing paths as arguments.
#![allow(
    clippy::unwrap_used,
    dead_code,
    reason = "test helpers; each test file uses a subset"
)]

use std::path::Path;
use std::process::Command;

/// Runs `stvla ARGS`; returns (success, stdout, stderr).
pub fn stvla(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_stvla"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The largest absolute difference between two tensors of one shape, in f32.
pub fn max_abs(a: &st_model::candle_core::Tensor, b: &st_model::candle_core::Tensor) -> f32 {
    use st_model::candle_core::DType;
    assert_eq!(a.dims(), b.dims(), "shape");
    (a.to_dtype(DType::F32).unwrap() - b.to_dtype(DType::F32).unwrap())
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}

/// A path as a command-line argument.
pub fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}
