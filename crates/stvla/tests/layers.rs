//! The layer rule of ARCHITECTURE.md: a crate's dependencies (normal, dev and build) name only
//! crates of lower rows, and ARCHITECTURE.md's table says which ones each crate names.

#![allow(
    clippy::unwrap_used,
    reason = "test code: a failed unwrap is a failed test"
)]

use std::collections::BTreeSet;
use std::path::PathBuf;

/// Dev-only crates (tests and benchmarks): no crate has one as a normal dependency, and they
/// depend on no crate of ours.
const DEV_ONLY: [&str; 1] = ["st-testutil"];

/// ARCHITECTURE.md's rows, lowest first.
const ROWS: [&[&str]; 5] = [
    &["st-core"],
    &["st-traces", "st-data", "st-model", "st-sim"],
    &["st-policy"],
    &["st-train", "st-eval", "st-serve"],
    &["stvla", "st-python"],
];

fn row(name: &str) -> Option<usize> {
    ROWS.iter().position(|r| r.contains(&name))
}

fn ours(name: &str) -> bool {
    row(name).is_some() || DEV_ONLY.contains(&name)
}

/// Each crate of `crates/` with the crates of ours it depends on: (name, normal and build
/// dependencies, dev-dependencies).
fn our_dependencies() -> Vec<(String, BTreeSet<String>, BTreeSet<String>)> {
    let crates = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut out = Vec::new();
    for entry in std::fs::read_dir(&crates).unwrap() {
        let dir = entry.unwrap().path();
        let Ok(text) = std::fs::read_to_string(dir.join("Cargo.toml")) else {
            continue;
        };
        let manifest: toml::Table = text.parse().unwrap();
        let name = manifest["package"]["name"].as_str().unwrap().to_owned();
        let names = |kinds: &[&str]| -> BTreeSet<String> {
            kinds
                .iter()
                .filter_map(|k| manifest.get(*k).and_then(toml::Value::as_table))
                .flat_map(|t| t.keys())
                .filter(|d| ours(d))
                .cloned()
                .collect()
        };
        let deps = names(&["dependencies", "build-dependencies"]);
        let dev = names(&["dev-dependencies"]);
        out.push((name, deps, dev));
    }
    out.sort();
    out
}

#[test]
fn no_crate_depends_on_one_of_its_row_or_above() {
    let all = our_dependencies();
    for (name, deps, dev) in &all {
        if DEV_ONLY.contains(&name.as_str()) {
            assert!(
                deps.is_empty() && dev.is_empty(),
                "{name} is dev-only and must depend on no crate of ours"
            );
            continue;
        }
        let Some(mine) = row(name) else {
            panic!("crate {name} is not in ARCHITECTURE.md's rows (add it there and here)");
        };
        for dep in deps {
            assert!(
                !DEV_ONLY.contains(&dep.as_str()),
                "{name} depends on the dev-only {dep} outside [dev-dependencies]"
            );
        }
        for dep in deps.iter().chain(dev).filter(|d| row(d).is_some()) {
            let r = row(dep).unwrap();
            assert!(
                r < mine,
                "{name} (row {mine}) depends on {dep} (row {r}): not below it"
            );
        }
    }
    let expected = ROWS.iter().map(|r| r.len()).sum::<usize>() + DEV_ONLY.len();
    assert_eq!(all.len(), expected);
}

#[test]
fn architecture_md_names_each_crates_dependencies() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../ARCHITECTURE.md");
    let text = std::fs::read_to_string(&path).unwrap();
    for (name, deps, dev) in our_dependencies() {
        if name == "stvla" {
            continue; // "every crate"
        }
        // The table row `| `name` | its job | may depend on |`: the crates of the rows it
        // depends on, dev-dependencies included (the dev-only crates are not listed).
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("| `{name}` |")))
            .unwrap_or_else(|| panic!("ARCHITECTURE.md has no table row for {name}"));
        let last = line.trim_end_matches('|').rsplit('|').next().unwrap();
        let listed: BTreeSet<String> = last
            .split('`')
            .skip(1)
            .step_by(2)
            .filter(|d| row(d).is_some())
            .map(str::to_owned)
            .collect();
        let actual: BTreeSet<String> = deps
            .union(&dev)
            .filter(|d| row(d).is_some())
            .cloned()
            .collect();
        assert_eq!(
            listed, actual,
            "ARCHITECTURE.md's row of {name} lists {listed:?}, its Cargo.toml {actual:?}"
        );
    }
}
