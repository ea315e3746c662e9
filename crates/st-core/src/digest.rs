//! Content digests (BLAKE3, hex) of files and checkpoint folders: a training checkpoint records
//! its files' digests and is checked on resume; an evaluation run is keyed by its checkpoint's.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

use crate::error::{CoreError, Result};

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CoreError + '_ {
    move |source| CoreError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The BLAKE3 digest of the file at `path`, as 64 hex digits (read in 1 MiB blocks).
pub fn file_digest(path: &Path) -> Result<String> {
    let mut f = std::fs::File::open(path).map_err(io_err(path))?;
    let mut h = blake3::Hasher::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf).map_err(io_err(path))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().to_hex().to_string())
}

/// The digests of the regular files directly in `dir` whose names `keep` accepts, by name.
pub fn dir_digests(dir: &Path, keep: impl Fn(&str) -> bool) -> Result<BTreeMap<String, String>> {
    let mut out = BTreeMap::new();
    for entry in std::fs::read_dir(dir).map_err(io_err(dir))? {
        let entry = entry.map_err(io_err(dir))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if entry.file_type().map_err(io_err(dir))?.is_file() && keep(&name) {
            out.insert(name, file_digest(&entry.path())?);
        }
    }
    Ok(out)
}

/// One digest of a whole folder: the BLAKE3 of its files' names and digests
/// ([`dir_digests`]), in name order.
pub fn folder_digest(dir: &Path, keep: impl Fn(&str) -> bool) -> Result<String> {
    let mut h = blake3::Hasher::new();
    for (name, d) in dir_digests(dir, keep)? {
        h.update(name.as_bytes());
        h.update(&[0]);
        h.update(d.as_bytes());
        h.update(&[0]);
    }
    Ok(h.finalize().to_hex().to_string())
}

/// The files of `expected` (name -> digest) that are missing from `dir` or differ, with why.
pub fn mismatches(dir: &Path, expected: &BTreeMap<String, String>) -> Vec<String> {
    expected
        .iter()
        .filter_map(|(name, want)| match file_digest(&dir.join(name)) {
            Ok(got) if &got == want => None,
            Ok(_) => Some(format!(
                "{name} differs from the digest recorded when it was written"
            )),
            Err(e) => Some(e.to_string()),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn digests_change_with_one_flipped_byte_and_name_the_file() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("a.bin"), vec![7u8; 3 << 20]).unwrap();
        std::fs::write(d.path().join("state.json"), b"{}").unwrap();
        let rec = dir_digests(d.path(), |n| n != "state.json").unwrap();
        assert_eq!(rec.keys().collect::<Vec<_>>(), ["a.bin"]);
        assert!(mismatches(d.path(), &rec).is_empty());
        let whole = folder_digest(d.path(), |_| true).unwrap();
        let mut bytes = std::fs::read(d.path().join("a.bin")).unwrap();
        bytes[(2 << 20) + 5] ^= 1;
        std::fs::write(d.path().join("a.bin"), bytes).unwrap();
        let bad = mismatches(d.path(), &rec);
        assert_eq!(bad.len(), 1);
        assert!(bad[0].contains("a.bin"), "{bad:?}");
        assert_ne!(whole, folder_digest(d.path(), |_| true).unwrap());
        std::fs::remove_file(d.path().join("a.bin")).unwrap();
        assert!(mismatches(d.path(), &rec)[0].contains("a.bin"));
    }
}
