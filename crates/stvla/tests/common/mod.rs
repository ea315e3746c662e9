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
    st_model::ops::max_abs_diff(a, b).unwrap()
}

/// A path as a command-line argument.
pub fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}
