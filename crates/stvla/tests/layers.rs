//! The layer rule of ARCHITECTURE.md: a crate's `[dependencies]` name only crates of lower rows.

#![allow(
    clippy::unwrap_used,
    reason = "test code: a failed unwrap is a failed test"
)]

use std::path::PathBuf;

/// ARCHITECTURE.md's rows, lowest first.
const ROWS: [&[&str]; 6] = [
    &["st-core"],
    &["st-traces"],
    &["st-data", "st-model", "st-sim"],
    &["st-policy"],
    &["st-train", "st-eval", "st-serve"],
    &["stvla", "st-python"],
];

fn row(name: &str) -> Option<usize> {
    ROWS.iter().position(|r| r.contains(&name))
}

#[test]
fn no_crate_depends_on_one_of_its_row_or_above() {
    let crates = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut seen = 0;
    for entry in std::fs::read_dir(&crates).unwrap() {
        let dir = entry.unwrap().path();
        let Ok(toml) = std::fs::read_to_string(dir.join("Cargo.toml")) else {
            continue;
        };
        let name = dir.file_name().unwrap().to_string_lossy().into_owned();
        let Some(mine) = row(&name) else {
            panic!("crate {name} is not in ARCHITECTURE.md's rows (add it there and here)");
        };
        seen += 1;
        let deps = toml
            .split("\n[")
            .find(|s| s.starts_with("dependencies]"))
            .unwrap_or("");
        for line in deps.lines().skip(1) {
            let dep = line.split(['=', '.', ' ']).next().unwrap_or("").trim();
            if let Some(r) = row(dep) {
                assert!(
                    r < mine,
                    "{name} (row {mine}) depends on {dep} (row {r}): not below it"
                );
            }
        }
    }
    assert_eq!(seen, ROWS.iter().map(|r| r.len()).sum::<usize>());
}
