//! Sharded evaluation for many machines: shard `K/N` runs the episodes whose position in the
//! plan's (task, episode) order is `K` modulo `N`, and [`merge`] combines the `N` finished shard
//! folders into the folder one unsharded run would have written (the same `eval_info.json`,
//! `results.md`, `chart.png` and episode folders; only the wall-clock times differ).
//!
//! A shard's `run.json` holds the run's settings plus a `shard` block (`index`, `count`, and the
//! whole plan's `tasks` and `episodes`), so that a merge can check that its inputs are the shards
//! of one run: the same settings, every index once, every episode of the plan present.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use st_core::json::{read_json, write_json};

use crate::error::{EvalError, Result};
use crate::report::{EpisodeResult, EvalInfo};
use crate::run::{run_label, write_summary};

/// The most shards a run is split into.
pub const MAX_SHARDS: usize = 10_000;

/// Shard `index` (0-based) of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// Which share, `0..count`.
    pub index: usize,
    /// How many shares.
    pub count: usize,
}

impl Shard {
    /// Parses `K/N` (`0 <= K < N <= MAX_SHARDS`), as a Slurm array task id or a Kubernetes
    /// completion index gives `K`.
    ///
    /// # Errors
    /// [`EvalError::Invalid`] naming the value and what is expected.
    pub fn parse(text: &str) -> Result<Self> {
        let bad = |why: &str| {
            EvalError::Invalid(format!(
                "--shard {text:?}: {why}: expected K/N with 0 <= K < N <= {MAX_SHARDS} (K is \
                 0-based, as $SLURM_ARRAY_TASK_ID with --array=0-(N-1) or Kubernetes' \
                 $JOB_COMPLETION_INDEX)"
            ))
        };
        let (k, n) = text.split_once('/').ok_or_else(|| bad("no '/'"))?;
        let index: usize = k.trim().parse().map_err(|_| bad("K is not a number"))?;
        let count: usize = n.trim().parse().map_err(|_| bad("N is not a number"))?;
        if count == 0 || count > MAX_SHARDS {
            return Err(bad("N is out of range"));
        }
        if index >= count {
            return Err(bad("K must be below N"));
        }
        Ok(Self { index, count })
    }

    /// Whether the plan's `position`-th (task, episode) pair belongs to this shard.
    #[must_use]
    pub fn takes(&self, position: usize) -> bool {
        position % self.count == self.index
    }

    /// The `shard` block of a shard's `run.json`: the share and the whole plan.
    #[must_use]
    pub fn describe(&self, tasks: &[&str], episodes: &[usize]) -> serde_json::Value {
        serde_json::json!({"index": self.index, "count": self.count,
            "tasks": tasks, "episodes": episodes})
    }
}

/// One shard folder's settings without the `shard` block, and the block.
fn split_run(dir: &Path) -> Result<(serde_json::Value, serde_json::Value)> {
    let path = dir.join("run.json");
    let mut run: serde_json::Value = read_json(&path)?;
    let shard = run
        .as_object_mut()
        .and_then(|o| o.remove("shard"))
        .ok_or_else(|| {
            EvalError::Invalid(format!(
                "{}: not a shard's run (no \"shard\" block): merge takes the folders of \
                 `stvla eval --shard K/N` runs",
                path.display()
            ))
        })?;
    Ok((run, shard))
}

/// Combines the finished shard folders `dirs` of one run into `out` (which must not exist yet):
/// episode folders copied, `run.json` without the shard block, `eval_info.json`, `results.md`
/// and `chart.png` as the unsharded run writes them. Nothing is written when a check fails, and
/// `out` appears only complete (built beside it, then renamed).
///
/// # Errors
/// [`EvalError::Mismatch`] when the folders are not all the shards of one run (other settings,
/// another checkpoint, another shard count, an index missing or twice, an unfinished shard, an
/// episode missing); [`EvalError::Invalid`] when `out` exists; file errors naming the file.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<EvalInfo> {
    let first = dirs
        .first()
        .ok_or_else(|| EvalError::Invalid("merge: expected at least one shard folder".into()))?;
    if out.exists() {
        return Err(EvalError::Invalid(format!(
            "merge: {} exists; choose a new --out",
            out.display()
        )));
    }
    let (run, plan) = split_run(first)?;
    let count = plan["count"].as_u64().unwrap_or(0) as usize;
    let mut seen = vec![None::<&PathBuf>; count];
    let mut episodes: Vec<EpisodeResult> = Vec::new();
    for dir in dirs {
        let (r, s) = split_run(dir)?;
        let mismatch = |what: &str| {
            EvalError::Mismatch(format!(
                "merge: {} is not a shard of the same run as {}: {what}",
                dir.display(),
                first.display()
            ))
        };
        if r != run {
            return Err(mismatch(&format!("other settings ({r}, not {run})")));
        }
        if s["count"] != plan["count"]
            || s["tasks"] != plan["tasks"]
            || s["episodes"] != plan["episodes"]
        {
            return Err(mismatch("another shard count or plan of episodes"));
        }
        let index = s["index"].as_u64().unwrap_or(u64::MAX) as usize;
        match seen.get_mut(index) {
            Some(slot @ None) => *slot = Some(dir),
            Some(Some(other)) => {
                return Err(EvalError::Mismatch(format!(
                    "merge: {} and {} are both shard {index}/{count}",
                    other.display(),
                    dir.display()
                )))
            }
            None => return Err(mismatch(&format!("shard index {index} of {count}"))),
        }
        let info_path = dir.join("eval_info.json");
        if !info_path.is_file() {
            return Err(EvalError::Mismatch(format!(
                "merge: {} has not finished (no eval_info.json); run its `stvla eval --shard` \
                 again to complete it",
                dir.display()
            )));
        }
        let info: EvalInfo = read_json(&info_path)?;
        episodes.extend(info.episodes);
    }
    if let Some(k) = seen.iter().position(Option::is_none) {
        return Err(EvalError::Mismatch(format!(
            "merge: shard {k}/{count} is missing (got {} of {count} folders)",
            dirs.len()
        )));
    }
    let tasks: Vec<String> = serde_json::from_value(plan["tasks"].clone()).unwrap_or_default();
    let ids: Vec<usize> = serde_json::from_value(plan["episodes"].clone()).unwrap_or_default();
    let want: BTreeSet<(String, usize)> = tasks
        .iter()
        .flat_map(|t| ids.iter().map(move |&e| (t.clone(), e)))
        .collect();
    let got: BTreeSet<(String, usize)> = episodes
        .iter()
        .map(|e| (e.task.clone(), e.episode_id))
        .collect();
    if got != want || episodes.len() != want.len() {
        let missing: Vec<String> = want
            .difference(&got)
            .take(5)
            .map(|(t, e)| format!("{t} {e}"))
            .collect();
        return Err(EvalError::Mismatch(format!(
            "merge: the shards hold {} episodes, the plan {} (missing: {})",
            episodes.len(),
            want.len(),
            if missing.is_empty() {
                "none; some twice".into()
            } else {
                missing.join(", ")
            }
        )));
    }

    let tmp = out.with_file_name(format!(
        ".tmp-merge-{}",
        out.file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
    ));
    if tmp.exists() {
        remove_dir(&tmp)?;
    }
    let info = EvalInfo::new(run.clone(), episodes);
    let built = write_merged(dirs, &tmp, &run, &info).and_then(|()| {
        std::fs::rename(&tmp, out).map_err(|e| EvalError::File {
            path: out.to_path_buf(),
            message: format!("cannot move the merged folder into place: {e}"),
        })
    });
    if let Err(e) = built {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    Ok(info)
}

/// Writes the merged folder's content into `dir`.
fn write_merged(
    dirs: &[PathBuf],
    dir: &Path,
    run: &serde_json::Value,
    info: &EvalInfo,
) -> Result<()> {
    for d in dirs {
        copy_dir(&d.join("episodes"), &dir.join("episodes"))?;
    }
    write_json(&dir.join("run.json"), run)?;
    write_summary(dir, &[(run_label(run), info.clone())])?;
    Ok(write_json(&dir.join("eval_info.json"), info)?)
}

fn remove_dir(path: &Path) -> Result<()> {
    std::fs::remove_dir_all(path).map_err(|e| EvalError::File {
        path: path.to_path_buf(),
        message: format!("cannot remove a stale folder: {e}"),
    })
}

/// Copies the files of `from` (recursively) into `to`, which may already hold other files.
fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    let io = |path: &Path, e: std::io::Error| EvalError::File {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    if !from.is_dir() {
        return Ok(());
    }
    std::fs::create_dir_all(to).map_err(|e| io(to, e))?;
    for entry in std::fs::read_dir(from).map_err(|e| io(from, e))? {
        let entry = entry.map_err(|e| io(from, e))?;
        let src = entry.path();
        let dst = to.join(entry.file_name());
        if src.is_dir() {
            copy_dir(&src, &dst)?;
        } else {
            std::fs::copy(&src, &dst).map_err(|e| io(&src, e))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_takes_k_of_n_and_refuses_the_rest() {
        assert_eq!(Shard::parse("1/3").unwrap(), Shard { index: 1, count: 3 });
        let s = Shard::parse("0/2").unwrap();
        assert_eq!(
            (0..6).filter(|&i| s.takes(i)).collect::<Vec<_>>(),
            [0, 2, 4]
        );
        for bad in ["3/2", "2/2", "0/0", "1", "a/2", "1/x", "-1/2", "0/10001"] {
            let e = Shard::parse(bad).unwrap_err().to_string();
            assert!(e.contains(bad) && e.contains("K/N"), "{e}");
        }
    }
}
