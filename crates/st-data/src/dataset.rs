//! A TFDS dataset folder: `dataset_info.json`, `features.json` and shard discovery.
//!
//! [`TfdsDataset::open`] takes the version folder (`.../bridge_dataset/1.0.0`), a folder above it
//! holding exactly one `NAME/VERSION` below, or one shard file. Shards are the files named
//! `NAME-SPLIT.tfrecord-NNNNN-of-MMMMM`, sorted by shard number.

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::error::{DataError, Result};

/// One split listed in `dataset_info.json`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SplitInfo {
    /// Split name (`train`, `val`, ...).
    pub name: String,
    /// Examples (episodes) per shard.
    pub shard_lengths: Vec<u64>,
    /// Bytes of the split, as recorded.
    pub num_bytes: u64,
}

/// One leaf feature of `features.json`, flattened to its example key.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FeatureSpec {
    /// Example key, e.g. `steps/observation/image_0`.
    pub name: String,
    /// TFDS class (`Image`, `Tensor`, `Scalar`, `Text`).
    pub class: String,
    /// Element type (`uint8`, `float32`, `bool`, `int32`, `string`).
    pub dtype: String,
    /// Shape of one element (per step for `steps/...`).
    pub shape: Vec<i64>,
    /// Whether it is a per-step feature (below a `Dataset` sequence).
    pub per_step: bool,
    /// Image encoding (`jpeg`, `png`), empty otherwise.
    pub encoding: String,
}

/// A TFDS dataset on disk.
#[derive(Clone, Debug)]
pub struct TfdsDataset {
    /// The version folder (or the shard's folder).
    pub dir: PathBuf,
    /// Dataset name (`bridge_dataset`), from `dataset_info.json` or the shard names.
    pub name: String,
    /// Version (`1.0.0`), empty when unknown.
    pub version: String,
    /// Splits listed in `dataset_info.json` (empty without one).
    pub splits: Vec<SplitInfo>,
    /// Leaf features of `features.json` (empty without one), sorted by name.
    pub features: Vec<FeatureSpec>,
    /// Shards of the selected split, in order.
    pub shards: Vec<PathBuf>,
    /// The split whose shards were listed.
    pub split: String,
    /// The shard count the file names announce (`-of-MMMMM`), when consistent.
    pub expected_shards: Option<usize>,
}

fn find_version_dir(path: &Path) -> Result<PathBuf> {
    if path.join("dataset_info.json").is_file() {
        return Ok(path.to_path_buf());
    }
    // Descend while there is exactly one sub-folder (ROOT/NAME/VERSION).
    let mut dir = path.to_path_buf();
    for _ in 0..3 {
        let subs: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map_err(|e| DataError::io(&dir, e))?
            .filter_map(std::result::Result::ok)
            .map(|e| e.path())
            .filter(|p| p.is_dir())
            .collect();
        if subs.len() != 1 {
            break;
        }
        dir.clone_from(&subs[0]);
        if dir.join("dataset_info.json").is_file() {
            return Ok(dir);
        }
    }
    // A folder of shards without metadata.
    Ok(path.to_path_buf())
}

/// Parses `NAME-SPLIT.tfrecord-NNNNN-of-MMMMM` into (name, split, shard, of).
#[must_use]
pub fn parse_shard_name(file: &str) -> Option<(String, String, usize, usize)> {
    let (stem, rest) = file.split_once(".tfrecord-")?;
    let (n, m) = rest.split_once("-of-")?;
    let (name, split) = stem.rsplit_once('-')?;
    Some((
        name.to_string(),
        split.to_string(),
        n.parse().ok()?,
        m.parse().ok()?,
    ))
}

impl TfdsDataset {
    /// `name/version` (`bridge_dataset/1.0.0`), or the name alone when the version is unknown:
    /// the source recorded with exported episodes and the default statistics key.
    #[must_use]
    pub fn source_name(&self) -> String {
        if self.version.is_empty() {
            self.name.clone()
        } else {
            format!("{}/{}", self.name, self.version)
        }
    }

    /// Opens a dataset (see the module doc for what `path` may be) and lists the shards of
    /// `split`.
    pub fn open(path: impl AsRef<Path>, split: &str) -> Result<Self> {
        let path = path.as_ref();
        if !path.exists() {
            return Err(DataError::Dataset {
                path: path.to_path_buf(),
                message: "no such file or folder".into(),
            });
        }
        if path.is_file() {
            return Self::single_shard(path);
        }
        let dir = find_version_dir(path)?;
        let info_path = dir.join("dataset_info.json");
        let (mut name, version, splits) = if info_path.is_file() {
            read_dataset_info(&info_path)?
        } else {
            (String::new(), String::new(), Vec::new())
        };
        let features_path = dir.join("features.json");
        let features = if features_path.is_file() {
            read_features(&features_path)?
        } else {
            Vec::new()
        };
        let mut shards: Vec<(usize, usize, PathBuf)> = Vec::new();
        for entry in std::fs::read_dir(&dir).map_err(|e| DataError::io(&dir, e))? {
            let entry = entry.map_err(|e| DataError::io(&dir, e))?;
            let file = entry.file_name().to_string_lossy().into_owned();
            if let Some((n, s, i, of)) = parse_shard_name(&file) {
                if s == split && (name.is_empty() || n == name) {
                    if name.is_empty() {
                        name = n;
                    }
                    shards.push((i, of, entry.path()));
                }
            }
        }
        if shards.is_empty() {
            return Err(DataError::Dataset {
                path: dir,
                message: format!(
                    "no shards of split `{split}` (files named {}-{split}.tfrecord-NNNNN-of-MMMMM)",
                    if name.is_empty() { "NAME" } else { &name }
                ),
            });
        }
        shards.sort();
        let of = shards[0].1;
        let expected_shards = shards.iter().all(|s| s.1 == of).then_some(of);
        let ds = Self {
            dir,
            name,
            version,
            splits,
            features,
            shards: shards.iter().map(|s| s.2.clone()).collect(),
            split: split.to_string(),
            expected_shards,
        };
        let numbers: Vec<usize> = shards.iter().map(|s| s.0).collect();
        ds.check_complete(&numbers)?;
        Ok(ds)
    }

    /// Refuses a split whose shards do not match what their names and `dataset_info.json`
    /// declare: shard numbers missing from `0..M`, a shard count other than `dataset_info.json`'s,
    /// or an empty shard file (so a partial copy is not read as a smaller dataset).
    fn check_complete(&self, numbers: &[usize]) -> Result<()> {
        let err = |message: String| DataError::Dataset {
            path: self.dir.clone(),
            message,
        };
        let shard_name = |i: usize, of: usize| {
            format!("{}-{}.tfrecord-{i:05}-of-{of:05}", self.name, self.split)
        };
        let Some(of) = self.expected_shards else {
            return Err(err(format!(
                "the shard files of split `{}` disagree on their count (-of-MMMMM)",
                self.split
            )));
        };
        let missing: Vec<String> = (0..of)
            .filter(|i| !numbers.contains(i))
            .map(|i| shard_name(i, of))
            .collect();
        if !missing.is_empty() {
            return Err(err(format!(
                "{} of the {of} shards of split `{}` are missing: {}",
                missing.len(),
                self.split,
                missing.join(", ")
            )));
        }
        let declared = self.splits.iter().find(|s| s.name == self.split);
        if let Some(info) = declared {
            if !info.shard_lengths.is_empty() && info.shard_lengths.len() != of {
                return Err(err(format!(
                    "dataset_info.json lists {} shards of split `{}`, the files {of}",
                    info.shard_lengths.len(),
                    self.split
                )));
            }
        }
        for (k, path) in self.shards.iter().enumerate() {
            let len = std::fs::metadata(path)
                .map_err(|e| DataError::io(path, e))?
                .len();
            let want = declared.and_then(|s| s.shard_lengths.get(k)).copied();
            if len == 0 && want != Some(0) {
                return Err(DataError::Dataset {
                    path: path.clone(),
                    message: format!(
                        "the shard is empty (0 bytes){}",
                        want.map_or(String::new(), |n| format!(
                            "; dataset_info.json says it holds {n} episodes"
                        ))
                    ),
                });
            }
        }
        Ok(())
    }

    fn single_shard(path: &Path) -> Result<Self> {
        let file = path
            .file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_default();
        let parsed = parse_shard_name(&file);
        let (name, split) = parsed
            .clone()
            .map(|(n, s, _, _)| (n, s))
            .unwrap_or_default();
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let mut ds = Self {
            dir: dir.clone(),
            name,
            version: String::new(),
            splits: Vec::new(),
            features: Vec::new(),
            shards: vec![path.to_path_buf()],
            split,
            expected_shards: None,
        };
        let info = dir.join("dataset_info.json");
        if info.is_file() {
            let (_, v, mut s) = read_dataset_info(&info)?;
            // One shard of the split: it declares only its own length.
            if let Some((_, sp, i, _)) = &parsed {
                for info in s.iter_mut().filter(|x| &x.name == sp) {
                    info.shard_lengths = info.shard_lengths.get(*i).copied().into_iter().collect();
                }
            }
            ds.version = v;
            ds.splits = s;
        }
        let feats = dir.join("features.json");
        if feats.is_file() {
            ds.features = read_features(&feats)?;
        }
        Ok(ds)
    }

    /// The feature spec named `name`, if `features.json` lists it.
    #[must_use]
    pub fn feature(&self, name: &str) -> Option<&FeatureSpec> {
        self.features.iter().find(|f| f.name == name)
    }

    /// Episodes the selected split should hold according to `dataset_info.json`.
    #[must_use]
    pub fn expected_episodes(&self) -> Option<u64> {
        self.splits
            .iter()
            .find(|s| s.name == self.split)
            .map(|s| s.shard_lengths.iter().sum())
    }
}

fn str_field<'a>(v: &'a Value, key: &str) -> Option<&'a str> {
    v.get(key).and_then(Value::as_str)
}

fn num(v: &Value) -> Option<u64> {
    v.as_u64()
        .or_else(|| v.as_str().and_then(|s| s.parse().ok()))
}

/// Reads `dataset_info.json`: (name, version, splits).
pub fn read_dataset_info(path: &Path) -> Result<(String, String, Vec<SplitInfo>)> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    let v: Value = serde_json::from_slice(&bytes).map_err(|e| DataError::json(path, e))?;
    let name = str_field(&v, "name")
        .ok_or_else(|| DataError::json(path, "field `name` (string) is missing"))?
        .to_string();
    let version = str_field(&v, "version").unwrap_or_default().to_string();
    let mut splits = Vec::new();
    if let Some(list) = v.get("splits").and_then(Value::as_array) {
        for (i, s) in list.iter().enumerate() {
            let sname = str_field(s, "name")
                .ok_or_else(|| DataError::json(path, format!("splits[{i}].name is missing")))?;
            let shard_lengths = s
                .get("shardLengths")
                .and_then(Value::as_array)
                .map(|a| a.iter().filter_map(num).collect())
                .unwrap_or_default();
            splits.push(SplitInfo {
                name: sname.to_string(),
                shard_lengths,
                num_bytes: s.get("numBytes").and_then(num).unwrap_or(0),
            });
        }
    }
    Ok((name, version, splits))
}

/// Reads `features.json` into flattened leaf features, sorted by name.
pub fn read_features(path: &Path) -> Result<Vec<FeatureSpec>> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    let v: Value = serde_json::from_slice(&bytes).map_err(|e| DataError::json(path, e))?;
    let mut out = Vec::new();
    walk_features(&v, "", false, &mut out)
        .map_err(|m| DataError::json(path, format!("not a TFDS features file: {m}")))?;
    out.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(out)
}

fn walk_features(
    n: &Value,
    prefix: &str,
    per_step: bool,
    out: &mut Vec<FeatureSpec>,
) -> std::result::Result<(), String> {
    let join = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}/{k}")
        }
    };
    if let Some(fd) = n.get("featuresDict") {
        let feats = fd
            .get("features")
            .and_then(Value::as_object)
            .ok_or_else(|| format!("`{prefix}` featuresDict has no `features` object"))?;
        for (k, v) in feats {
            walk_features(v, &join(k), per_step, out)?;
        }
        return Ok(());
    }
    if let Some(seq) = n.get("sequence") {
        let f = seq
            .get("feature")
            .ok_or_else(|| format!("`{prefix}` sequence has no `feature`"))?;
        return walk_features(f, prefix, true, out);
    }
    let class = n
        .get("pythonClassName")
        .and_then(Value::as_str)
        .and_then(|c| c.rsplit('.').next())
        .unwrap_or("")
        .to_string();
    let (body, dtype_default) = if let Some(t) = n.get("tensor") {
        (t, "")
    } else if let Some(t) = n.get("image") {
        (t, "uint8")
    } else if n.get("text").is_some() {
        (&Value::Null, "string")
    } else {
        return Err(format!(
            "`{prefix}` has no tensor, image, text, featuresDict or sequence"
        ));
    };
    let shape = body
        .get("shape")
        .and_then(|s| s.get("dimensions"))
        .and_then(Value::as_array)
        .map(|d| {
            d.iter()
                .map(|x| {
                    x.as_i64()
                        .or_else(|| x.as_str().and_then(|s| s.parse().ok()))
                        .unwrap_or(-1)
                })
                .collect()
        })
        .unwrap_or_default();
    out.push(FeatureSpec {
        name: prefix.to_string(),
        class,
        dtype: str_field(body, "dtype")
            .unwrap_or(dtype_default)
            .to_string(),
        shape,
        per_step,
        encoding: str_field(body, "encodingFormat")
            .unwrap_or_default()
            .to_string(),
    });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_names() {
        assert_eq!(
            parse_shard_name("bridge_dataset-train.tfrecord-00003-of-01024"),
            Some(("bridge_dataset".into(), "train".into(), 3, 1024))
        );
        assert_eq!(parse_shard_name("dataset_info.json"), None);
    }

    #[test]
    fn missing_split_named() {
        let dir = tempfile::tempdir().unwrap();
        let shard = dir.path().join("x-train.tfrecord-00000-of-00001");
        std::fs::write(&shard, b"x").unwrap();
        let e = TfdsDataset::open(dir.path(), "val")
            .unwrap_err()
            .to_string();
        assert!(e.contains("split `val`"), "{e}");
        let ds = TfdsDataset::open(dir.path(), "train").unwrap();
        assert_eq!((ds.name.as_str(), ds.shards.len()), ("x", 1));
        // Incomplete splits are refused: an empty shard, a shard number missing from 0..M.
        std::fs::write(&shard, b"").unwrap();
        let e = TfdsDataset::open(dir.path(), "train")
            .unwrap_err()
            .to_string();
        assert!(e.contains("empty"), "{e}");
        std::fs::remove_file(&shard).unwrap();
        std::fs::write(dir.path().join("x-train.tfrecord-00001-of-00003"), b"x").unwrap();
        let e = TfdsDataset::open(dir.path(), "train")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("2 of the 3 shards") && e.contains("x-train.tfrecord-00002-of-00003"),
            "{e}"
        );
    }
}
