//! Checkpoints named as on the Hugging Face hub (`org/name[@revision]`), found offline in the
//! hub's local cache as `huggingface_hub` lays it out: `$HF_HUB_CACHE`, else `$HF_HOME/hub`,
//! else `$XDG_CACHE_HOME/huggingface/hub`, else `~/.cache/huggingface/hub`; below it
//! `models--org--name/refs/REVISION` holds the commit of a branch or tag and
//! `models--org--name/snapshots/COMMIT/` the files. With the `hub-download` feature a model
//! missing from the cache is downloaded into it first (through the `hf-hub` crate, unless
//! `HF_HUB_OFFLINE` is set); without it nothing is downloaded.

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
/// cache ([`cache_dir`]; with the `hub-download` feature, downloaded into it when missing);
/// anything else is returned unchanged (the caller's checks name it).
pub fn resolve_checkpoint(arg: &Path) -> Result<PathBuf> {
    if arg.exists() {
        return Ok(arg.to_path_buf());
    }
    let Some(r) = arg.to_str().and_then(HubRef::parse) else {
        return Ok(arg.to_path_buf());
    };
    let cache = cache_dir();
    match resolve_in(&cache, &r) {
        #[cfg(feature = "hub-download")]
        Err(_) if !offline() => {
            let endpoint = std::env::var("HF_ENDPOINT").ok().filter(|e| !e.is_empty());
            download_into(&cache, &r, endpoint.as_deref())
        }
        found => found,
    }
}

/// `HF_HUB_OFFLINE` set to anything but `0`/`false`, as `huggingface_hub` reads it.
#[cfg(feature = "hub-download")]
fn offline() -> bool {
    std::env::var("HF_HUB_OFFLINE")
        .is_ok_and(|v| !matches!(v.trim().to_ascii_lowercase().as_str(), "" | "0" | "false"))
}

/// Downloads every file of `r` into the hub cache at `cache`, in the layout [`resolve_in`]
/// reads (`refs/REVISION`, `snapshots/COMMIT/`), from `endpoint` (default the hub) with
/// `$HF_TOKEN` when set; returns the snapshot folder.
#[cfg(feature = "hub-download")]
pub fn download_into(cache: &Path, r: &HubRef, endpoint: Option<&str>) -> Result<PathBuf> {
    use hf_hub::api::sync::{ApiBuilder, ApiError};
    use hf_hub::{Repo, RepoType};

    let failed = |e: ApiError| ModelError::Checkpoint {
        dir: cache.join(r.folder_name()),
        message: format!(
            "{}@{} is not in the Hugging Face hub cache and downloading it failed: {e} (set \
             HF_HUB_OFFLINE=1 to only read the cache)",
            r.repo, r.revision
        ),
    };
    let mut builder =
        ApiBuilder::from_cache(hf_hub::Cache::new(cache.to_path_buf())).with_progress(true);
    if let Some(endpoint) = endpoint {
        builder = builder.with_endpoint(endpoint.trim_end_matches('/').to_owned());
    }
    if let Some(token) = std::env::var("HF_TOKEN").ok().filter(|t| !t.is_empty()) {
        builder = builder.with_token(Some(token));
    }
    let api = builder.build().map_err(failed)?;
    let repo = api.repo(Repo::with_revision(
        r.repo.clone(),
        RepoType::Model,
        r.revision.clone(),
    ));
    let info = repo.info().map_err(failed)?;
    for file in &info.siblings {
        repo.get(&file.rfilename).map_err(failed)?;
    }
    resolve_in(cache, r)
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

    /// A stand-in for the hub's two endpoints that `hf-hub` calls (the repository's file list,
    /// and each file with its commit, etag and size), one request per connection.
    #[cfg(feature = "hub-download")]
    fn fake_hub(files: &'static [(&'static str, &'static [u8])]) -> String {
        use std::io::{BufRead, BufReader, Write};
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        std::thread::spawn(move || {
            for stream in listener.incoming() {
                let mut stream = stream.unwrap();
                let mut reader = BufReader::new(stream.try_clone().unwrap());
                let mut request = String::new();
                reader.read_line(&mut request).unwrap();
                let path = request.split(' ').nth(1).unwrap_or("").to_owned();
                let mut range = None;
                loop {
                    let mut line = String::new();
                    reader.read_line(&mut line).unwrap();
                    if line.trim().is_empty() {
                        break;
                    }
                    if let Some(v) = line.to_ascii_lowercase().strip_prefix("range: bytes=") {
                        range = Some(v.trim().to_owned());
                    }
                }
                let (status, headers, body): (&str, String, Vec<u8>) =
                    if path == "/api/models/org/tiny/revision/main" {
                        let siblings: Vec<String> = files
                            .iter()
                            .map(|(n, _)| format!("{{\"rfilename\": \"{n}\"}}"))
                            .collect();
                        let json = format!(
                            "{{\"sha\": \"c0ffee\", \"siblings\": [{}]}}",
                            siblings.join(",")
                        );
                        ("200 OK", String::new(), json.into_bytes())
                    } else if let Some((_, data)) = files
                        .iter()
                        .find(|(n, _)| path == format!("/org/tiny/resolve/main/{n}"))
                    {
                        let start: usize = range
                            .as_deref()
                            .and_then(|r| r.split('-').next())
                            .and_then(|v| v.parse().ok())
                            .unwrap_or(0);
                        let end = if range.as_deref() == Some("0-0") {
                            1
                        } else {
                            data.len()
                        };
                        let h = format!(
                            "etag: \"e{}\"\r\nx-repo-commit: c0ffee\r\ncontent-range: bytes \
                             {start}-{}/{}\r\n",
                            data.len(),
                            end.max(1) - 1,
                            data.len()
                        );
                        ("206 Partial Content", h, data[start..end].to_vec())
                    } else {
                        ("404 Not Found", String::new(), b"no such file".to_vec())
                    };
                let head = format!(
                    "HTTP/1.1 {status}\r\n{headers}content-length: {}\r\nconnection: \
                     close\r\n\r\n",
                    body.len()
                );
                let _ = stream.write_all(head.as_bytes());
                let _ = stream.write_all(&body);
            }
        });
        format!("http://{addr}")
    }

    #[cfg(feature = "hub-download")]
    #[test]
    fn downloads_into_the_layout_the_cache_lookup_reads() {
        // hf-hub's client takes proxies from the environment, which would not reach a loopback
        // server: with any set, the test runs itself again without them.
        let proxies = ["HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY"]
            .into_iter()
            .flat_map(|v| [v.to_owned(), v.to_ascii_lowercase()]);
        let proxies: Vec<String> = proxies.filter(|v| std::env::var_os(v).is_some()).collect();
        if !proxies.is_empty() {
            let mut child = std::process::Command::new(std::env::current_exe().unwrap());
            child.args([
                "--exact",
                "hub::tests::downloads_into_the_layout_the_cache_lookup_reads",
            ]);
            for v in &proxies {
                child.env_remove(v);
            }
            assert!(child.status().unwrap().success(), "without {proxies:?}");
            return;
        }
        static FILES: &[(&str, &[u8])] = &[
            ("config.json", b"{\"model_type\": \"spatialvla\"}"),
            ("model.safetensors", b"0123456789abcdef"),
        ];
        let endpoint = fake_hub(FILES);
        let d = tempfile::tempdir().unwrap();
        let r = HubRef::parse("org/tiny").unwrap();
        let snap = download_into(d.path(), &r, Some(&endpoint)).unwrap();
        assert_eq!(snap, d.path().join("models--org--tiny/snapshots/c0ffee"));
        for (name, data) in FILES {
            assert_eq!(std::fs::read(snap.join(name)).unwrap(), *data, "{name}");
        }
        // What was downloaded is what the offline lookup finds.
        assert_eq!(resolve_in(d.path(), &r).unwrap(), snap);
        // A repository the hub does not have: the error names it and the offline switch.
        let e = download_into(
            d.path(),
            &HubRef::parse("org/absent").unwrap(),
            Some(&endpoint),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("org/absent") && e.contains("HF_HUB_OFFLINE"),
            "{e}"
        );
    }
}
