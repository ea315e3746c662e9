//! Checkpoints named as on the Hugging Face hub (`org/name[@revision]`), found offline in the
//! hub's local cache as `huggingface_hub` lays it out: `$HF_HUB_CACHE`, else `$HF_HOME/hub`,
//! else `$XDG_CACHE_HOME/huggingface/hub`, else `~/.cache/huggingface/hub`; below it
//! `models--org--name/refs/REVISION` holds the commit of a branch or tag and
//! `models--org--name/snapshots/COMMIT/` the files. Nothing is downloaded here.

use std::path::{Path, PathBuf};

use crate::error::{ModelError, Result};

/// A hub model id with an optional revision (branch, tag or commit; default `main`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HubRef {
    /// `org/name`.
    pub repo: String,
    /// The revision after `@`, `main` when none is given.
    pub revision: String,
}

impl HubRef {
    /// Parses `org/name` or `org/name@revision`; `None` for anything else (a path such as
    /// `./ck`, `/abs/ck` or `a/b/c`).
    #[must_use]
    pub fn parse(s: &str) -> Option<Self> {
        let (repo, revision) = match s.split_once('@') {
            Some((r, rev)) if !rev.is_empty() => (r, rev),
            Some(_) => return None,
            None => (s, "main"),
        };
        let (org, name) = repo.split_once('/')?;
        let ok = |p: &str| {
            !p.is_empty()
                && p != "."
                && p != ".."
                && p.chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
        };
        (ok(org) && ok(name) && !revision.contains("..")).then(|| Self {
            repo: repo.to_owned(),
            revision: revision.to_owned(),
        })
    }

    /// The cache folder of this repository: `models--org--name`.
    #[must_use]
    pub fn folder_name(&self) -> String {
        format!("models--{}", self.repo.replace('/', "--"))
    }
}

/// The hub cache folder from the environment, as `huggingface_hub` finds it.
#[must_use]
pub fn cache_dir() -> PathBuf {
    let var = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    if let Some(p) = var("HF_HUB_CACHE") {
        return p;
    }
    if let Some(p) = var("HF_HOME") {
        return p.join("hub");
    }
    let cache = var("XDG_CACHE_HOME")
        .or_else(|| var("HOME").map(|h| h.join(".cache")))
        .unwrap_or_else(|| PathBuf::from(".cache"));
    cache.join("huggingface").join("hub")
}

/// The snapshot folder of `r` in the cache at `cache`: the commit named by `refs/REVISION`, or
/// `REVISION` itself when it is a snapshot's commit. Errors name the paths tried.
pub fn resolve_in(cache: &Path, r: &HubRef) -> Result<PathBuf> {
    let repo_dir = cache.join(r.folder_name());
    let not_found = |message: String| ModelError::Checkpoint {
        dir: repo_dir.clone(),
        message,
    };
    if !repo_dir.is_dir() {
        return Err(not_found(format!(
            "{} is neither a directory nor a model in the Hugging Face hub cache ({} has no \
             {}); download it first, e.g. `huggingface-cli download {}`, or set HF_HUB_CACHE / \
             HF_HOME",
            r.repo,
            cache.display(),
            r.folder_name(),
            r.repo
        )));
    }
    let ref_file = repo_dir.join("refs").join(&r.revision);
    let commit = if ref_file.is_file() {
        std::fs::read_to_string(&ref_file)
            .map_err(|source| ModelError::Io {
                path: ref_file.clone(),
                source,
            })?
            .trim()
            .to_owned()
    } else {
        r.revision.clone()
    };
    let snapshot = repo_dir.join("snapshots").join(&commit);
    if !snapshot.is_dir() {
        return Err(not_found(format!(
            "{}@{}: neither {} nor a snapshot {} exists",
            r.repo,
            r.revision,
            ref_file.display(),
            snapshot.display()
        )));
    }
    if !snapshot.join("config.json").is_file() {
        return Err(not_found(format!(
            "{}@{}: the snapshot {} has no config.json (an incomplete download?)",
            r.repo,
            r.revision,
            snapshot.display()
        )));
    }
    Ok(snapshot)
}

/// A checkpoint argument as a folder: an existing path as given, else a hub id resolved in the
/// cache ([`cache_dir`]); anything else is returned unchanged (the caller's checks name it).
pub fn resolve_checkpoint(arg: &Path) -> Result<PathBuf> {
    if arg.exists() {
        return Ok(arg.to_path_buf());
    }
    match arg.to_str().and_then(HubRef::parse) {
        Some(r) => resolve_in(&cache_dir(), &r),
        None => Ok(arg.to_path_buf()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cache as `huggingface_hub` writes it: refs/main -> commit, the snapshot's files.
    fn lay_out(cache: &Path, folder: &str, commit: &str, with_config: bool) -> PathBuf {
        let repo = cache.join(folder);
        std::fs::create_dir_all(repo.join("refs")).unwrap();
        std::fs::write(repo.join("refs/main"), format!("{commit}\n")).unwrap();
        let snap = repo.join("snapshots").join(commit);
        std::fs::create_dir_all(&snap).unwrap();
        if with_config {
            std::fs::write(snap.join("config.json"), "{}").unwrap();
        }
        snap
    }

    #[test]
    fn ids_parse_and_paths_do_not() {
        let r = HubRef::parse("IPEC-COMMUNITY/spatialvla-4b-224-pt").unwrap();
        assert_eq!(r.revision, "main");
        assert_eq!(
            r.folder_name(),
            "models--IPEC-COMMUNITY--spatialvla-4b-224-pt"
        );
        assert_eq!(HubRef::parse("org/name@v1.0").unwrap().revision, "v1.0");
        for p in [
            "ck",
            "./ck",
            "/abs/ck",
            "a/b/c",
            "../x",
            "org/",
            "org/name@",
            "o/n@../x",
        ] {
            assert_eq!(HubRef::parse(p), None, "{p}");
        }
    }

    #[test]
    fn resolves_refs_and_commits_and_names_what_is_missing() {
        let d = tempfile::tempdir().unwrap();
        let cache = d.path();
        let snap = lay_out(cache, "models--org--tiny", "abc123", true);
        let r = HubRef::parse("org/tiny").unwrap();
        assert_eq!(resolve_in(cache, &r).unwrap(), snap);
        let by_commit = HubRef::parse("org/tiny@abc123").unwrap();
        assert_eq!(resolve_in(cache, &by_commit).unwrap(), snap);
        let e = resolve_in(cache, &HubRef::parse("org/other").unwrap())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("models--org--other") && e.contains("huggingface-cli"),
            "{e}"
        );
        let e = resolve_in(cache, &HubRef::parse("org/tiny@v2").unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("refs/v2") && e.contains("snapshots/v2"), "{e}");
        lay_out(cache, "models--org--partial", "def", false);
        let e = resolve_in(cache, &HubRef::parse("org/partial").unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("config.json"), "{e}");
    }
}
