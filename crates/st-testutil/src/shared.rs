//! Locating the team's read-only real data (`../shared/data` beside the repository) for tests
//! and benchmarks.
//!
//! A test calls [`shared_data`] with a path below `shared/data`; when the folder is absent it
//! prints `SKIPPED <test>: ...` where `cargo test` shows it ([`skip`]) and returns `None` so the
//! test can skip, unless `STVLA_REQUIRE_SHARED=1` is set (CI), in which case it panics.
//! `STVLA_SHARED` overrides where `shared/` is.

use std::path::PathBuf;

/// The `shared/` folder: `$STVLA_SHARED`; else `../shared` beside the repository the binary was
/// built from, when it exists; else `../shared` beside the working directory (a binary built in
/// another checkout, or copied, run from a repository root), when it exists; else the first.
#[must_use]
pub fn shared_root() -> PathBuf {
    if let Some(p) = std::env::var_os("STVLA_SHARED") {
        return PathBuf::from(p);
    }
    // This crate sits at <repo>/crates/st-testutil.
    let built = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared");
    if built.is_dir() {
        return built;
    }
    match std::env::current_dir() {
        Ok(cwd) if cwd.join("../shared").is_dir() => cwd.join("../shared"),
        _ => built,
    }
}

/// `shared/data/<rel>` when it exists. When it does not: panics if `STVLA_REQUIRE_SHARED=1`,
/// otherwise prints a skip message to stderr and returns `None`.
#[must_use]
pub fn shared_data(rel: &str) -> Option<PathBuf> {
    existing_or_skip(shared_root().join("data").join(rel))
}

fn existing_or_skip(p: PathBuf) -> Option<PathBuf> {
    if p.exists() {
        return Some(p);
    }
    unavailable(
        "STVLA_REQUIRE_SHARED",
        &format!("the shared path {} is absent", p.display()),
    );
    None
}

/// What a test needs is not here, for `reason`: a failure when the variable `require` is `1`
/// (CI sets `STVLA_REQUIRE_SHARED` and `STVLA_REQUIRE_PYTHON`), else a [`skip`] line.
pub fn unavailable(require: &str, reason: &str) {
    let required = std::env::var(require).is_ok_and(|v| v == "1");
    assert!(!required, "{require}=1 but {reason}");
    skip(reason);
}

/// `$STVLA_PYTHON` (default `python3`) when it can `import {modules}` (a comma-separated list);
/// else [`unavailable`] under `STVLA_REQUIRE_PYTHON`, naming `install`, and `None`.
#[must_use]
pub fn python_with(modules: &str, install: &str) -> Option<PathBuf> {
    let py = PathBuf::from(std::env::var("STVLA_PYTHON").unwrap_or_else(|_| "python3".into()));
    let ok = std::process::Command::new(&py)
        .args(["-c", &format!("import {modules}")])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        return Some(py);
    }
    unavailable(
        "STVLA_REQUIRE_PYTHON",
        &format!("{} cannot import {modules} ({install})", py.display()),
    );
    None
}

/// `shared/spec/<rel>` when it exists, with the same skip/require rule as [`shared_data`].
#[must_use]
pub fn shared_spec(rel: &str) -> Option<PathBuf> {
    existing_or_skip(shared_root().join("spec").join(rel))
}

/// Says, where the person running `cargo test` sees it, that the current test checks nothing
/// and why: `SKIPPED <test>: <reason>`. Cargo has no skipped state and captures a passing test's
/// output (`eprintln!` and `std::io::stderr` alike), so this writes to `/dev/stderr` directly,
/// falling back to `eprintln!` where that cannot be opened.
pub fn skip(reason: &str) {
    use std::io::Write;
    let name = std::thread::current().name().unwrap_or("a test").to_owned();
    let line = format!("SKIPPED {name}: {reason}");
    match std::fs::OpenOptions::new().append(true).open("/dev/stderr") {
        Ok(mut f) => {
            let _ = writeln!(f, "{line}");
        }
        Err(_) => eprintln!("{line}"),
    }
}
