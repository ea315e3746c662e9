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

/// A path as a command-line argument.
pub fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}
