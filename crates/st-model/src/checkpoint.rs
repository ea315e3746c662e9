//! HF checkpoint directories: `config.json`, single or sharded safetensors (with
//! `model.safetensors.index.json`), memory-mapped, in f32/bf16/f16; optional `tokenizer.json` and
//! `processor_config.json`. Tensors are validated (present, shape, dtype) as the model asks for
//! them, and every error names the tensor or file. Each tensor is copied once into candle's
//! storage and its file pages are then released, so a load holds one copy of the weights.
//!
//! Name mapping lives in [`resolve_name`]: checkpoints written by transformers 5 drop the
//! `vision_model.` level (`vision_tower.encoder...`); both layouts load.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Shape, Tensor};
use candle_nn::VarBuilder;
use memmap2::Mmap;

use crate::config::SpatialVlaConfig;
use crate::error::{ModelError, Result};
use crate::models::spatialvla::SpatialVla;
use crate::models::zoedepth::ZoeDepth;
use crate::ops::OpsMode;
use crate::processor::ProcessorConfig;
use st_core::json::read_json;

/// Where one tensor lies.
#[derive(Debug, Clone)]
pub struct TensorEntry {
    /// Index of the shard in [`TensorStore::files`].
    pub file: usize,
    /// Stored dtype (as safetensors names it, e.g. `F32`, `BF16`).
    pub dtype: String,
    /// Shape.
    pub shape: Vec<usize>,
    start: usize,
    end: usize,
}

/// All tensors of a checkpoint's safetensors files, memory-mapped.
pub struct TensorStore {
    dir: PathBuf,
    /// The shard files.
    pub files: Vec<PathBuf>,
    mmaps: Vec<Mmap>,
    /// Every tensor by stored name (sorted).
    pub entries: BTreeMap<String, TensorEntry>,
}

impl std::fmt::Debug for TensorStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TensorStore")
            .field("files", &self.files)
            .field("tensors", &self.entries.len())
            .finish_non_exhaustive()
    }
}

#[allow(unsafe_code)]
fn mmap_file(path: &Path) -> Result<Mmap> {
    let file = std::fs::File::open(path).map_err(|source| ModelError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    // SAFETY: the checkpoint files are opened read-only and treated as immutable; like every
    // safetensors loader we assume no other process truncates or rewrites them while mapped.
    unsafe { Mmap::map(&file) }.map_err(|source| ModelError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Drops this process's resident pages of `mm[offset..offset + len]` once a tensor has been
/// copied out, so loading holds one copy of the weights, not the copy plus the touched file
/// pages (they stay in the page cache, evictable, and fault back in if read again).
#[allow(unsafe_code)]
fn release_pages(mm: &Mmap, offset: usize, len: usize) {
    #[cfg(unix)]
    {
        // SAFETY: the mapping is read-only and file-backed: MADV_DONTNEED cannot discard
        // writes, and a later read of the range faults the same bytes back in from the file.
        // No borrow of the range outlives the copy that precedes this call.
        // A failure only means the pages stay resident, so it is ignored.
        let _ =
            unsafe { mm.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, offset, len) };
    }
    #[cfg(not(unix))]
    let _ = (mm, offset, len);
}

fn candle_dtype(st: &str) -> Option<DType> {
    match st {
        "F32" => Some(DType::F32),
        "BF16" => Some(DType::BF16),
        "F16" => Some(DType::F16),
        _ => None,
    }
}

/// The stored name for a name the model asks for, trying the other layout's spelling.
#[must_use]
pub fn resolve_name<'a>(
    entries: &'a BTreeMap<String, TensorEntry>,
    name: &str,
) -> Option<(&'a String, &'a TensorEntry)> {
    if let Some(kv) = entries.get_key_value(name) {
        return Some(kv);
    }
    let alt = if let Some(rest) = name.strip_prefix("vision_tower.vision_model.") {
        format!("vision_tower.{rest}")
    } else if let Some(rest) = name.strip_prefix("vision_tower.") {
        format!("vision_tower.vision_model.{rest}")
    } else {
        return None;
    };
    entries.get_key_value(&alt)
}

/// The safetensors files of a checkpoint directory: the shards named by
/// `model.safetensors.index.json`, else `model.safetensors`, else every `*.safetensors`.
pub fn safetensors_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let index = dir.join("model.safetensors.index.json");
    if index.exists() {
        #[derive(serde::Deserialize)]
        struct Index {
            weight_map: BTreeMap<String, String>,
        }
        let idx: Index = read_json(&index)?;
        let mut files: Vec<String> = idx.weight_map.into_values().collect();
        files.sort();
        files.dedup();
        return Ok(files.into_iter().map(|f| dir.join(f)).collect());
    }
    let single = dir.join("model.safetensors");
    if single.exists() {
        return Ok(vec![single]);
    }
    let rd = std::fs::read_dir(dir).map_err(|source| ModelError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut files: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(ModelError::Checkpoint {
            dir: dir.to_path_buf(),
            message: "no model.safetensors, model.safetensors.index.json or *.safetensors".into(),
        });
    }
    Ok(files)
}

impl TensorStore {
    /// Memory-maps and indexes `files`; a truncated or malformed file is an error naming it.
    pub fn open(dir: &Path, files: Vec<PathBuf>) -> Result<Self> {
        let mut mmaps = Vec::with_capacity(files.len());
        let mut entries = BTreeMap::new();
        for (fi, path) in files.iter().enumerate() {
            let mm = mmap_file(path)?;
            let st = safetensors::SafeTensors::deserialize(&mm).map_err(|e| {
                ModelError::Safetensors {
                    path: path.clone(),
                    message: e.to_string(),
                }
            })?;
            let base = mm.as_ptr() as usize;
            for (name, view) in st.tensors() {
                let data = view.data();
                let start = data.as_ptr() as usize - base;
                entries.insert(
                    name,
                    TensorEntry {
                        file: fi,
                        dtype: format!("{:?}", view.dtype()),
                        shape: view.shape().to_vec(),
                        start,
                        end: start + data.len(),
                    },
                );
            }
            mmaps.push(mm);
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            files,
            mmaps,
            entries,
        })
    }

    /// Opens a checkpoint directory's safetensors.
    pub fn open_dir(dir: &Path) -> Result<Self> {
        let files = safetensors_files(dir)?;
        for f in &files {
            if !f.exists() {
                return Err(ModelError::Checkpoint {
                    dir: dir.to_path_buf(),
                    message: format!("shard {} named by the index is missing", f.display()),
                });
            }
        }
        Self::open(dir, files)
    }

    /// Loads tensor `name` (either layout's spelling) as `dtype`, checking it is stored as a float.
    pub fn load(&self, name: &str, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        let Some((stored, e)) = resolve_name(&self.entries, name) else {
            candle_core::bail!("missing tensor `{name}`");
        };
        let Some(src) = candle_dtype(&e.dtype) else {
            candle_core::bail!(
                "tensor `{stored}` has dtype {}; expected F32, BF16 or F16",
                e.dtype
            );
        };
        let mmap = self.mmaps.get(e.file);
        let bytes = mmap
            .and_then(|m| m.get(e.start..e.end))
            .ok_or_else(|| candle_core::Error::Msg(format!("tensor `{stored}`: bad offsets")))?;
        if let Some(i) = first_non_finite(bytes, src) {
            candle_core::bail!(
                "tensor `{stored}` holds a non-finite value (NaN or infinity) at element {i}: \
                 the weights are corrupt"
            );
        }
        let t = Tensor::from_raw_buffer(bytes, src, &e.shape, dev)?;
        if let Some(m) = mmap {
            release_pages(m, e.start, e.end - e.start);
        }
        t.to_dtype(dtype)
    }

    /// Whether `name` (either layout's spelling) is stored.
    #[must_use]
    pub fn contains(&self, name: &str) -> bool {
        resolve_name(&self.entries, name).is_some()
    }

    /// The checkpoint directory.
    #[must_use]
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// A `VarBuilder` over these tensors (validating presence, shape and dtype on each get).
    #[must_use]
    pub fn var_builder(&self, dtype: DType, dev: &Device) -> VarBuilder<'_> {
        let backend: Box<dyn candle_nn::var_builder::SimpleBackend + '_> = Box::new(Backend(self));
        VarBuilder::from_backend(backend, dtype, dev.clone())
    }
}

/// The index of the first NaN or infinity in little-endian `bytes` of `dtype` (F32, BF16 or
/// F16: all exponent bits set), read from the raw bits without converting.
fn first_non_finite(bytes: &[u8], dtype: DType) -> Option<usize> {
    match dtype {
        DType::F32 => bytes.chunks_exact(4).position(|b| {
            u32::from_le_bytes([b[0], b[1], b[2], b[3]]) & 0x7f80_0000 == 0x7f80_0000
        }),
        DType::BF16 => bytes
            .chunks_exact(2)
            .position(|b| u16::from_le_bytes([b[0], b[1]]) & 0x7f80 == 0x7f80),
        DType::F16 => bytes
            .chunks_exact(2)
            .position(|b| u16::from_le_bytes([b[0], b[1]]) & 0x7c00 == 0x7c00),
        _ => None,
    }
}

struct Backend<'a>(&'a TensorStore);

impl candle_nn::var_builder::SimpleBackend for Backend<'_> {
    fn get(
        &self,
        s: Shape,
        name: &str,
        _: candle_nn::Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        if let Some((stored, e)) = resolve_name(&self.0.entries, name) {
            if e.shape != s.dims() {
                candle_core::bail!(
                    "tensor `{stored}` has shape {:?}; the config expects {:?}",
                    e.shape,
                    s.dims()
                );
            }
        }
        self.0.load(name, dtype, dev)
    }

    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        self.0.load(name, dtype, dev)
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.0.contains(name)
    }
}

/// How to load a model.
#[derive(Debug, Clone)]
pub struct LoadOptions {
    /// Compute dtype of the weights (default f32).
    pub dtype: DType,
    /// Device (default CPU).
    pub device: Device,
    /// Ops path (fused for inference).
    pub mode: OpsMode,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            dtype: DType::F32,
            device: Device::Cpu,
            mode: OpsMode::Fused,
        }
    }
}

/// A checkpoint directory, opened: config, tensors, and the optional processor and tokenizer.
#[derive(Debug)]
pub struct Checkpoint {
    /// The directory.
    pub dir: PathBuf,
    /// Parsed `config.json`.
    pub config: SpatialVlaConfig,
    /// The memory-mapped tensors.
    pub store: TensorStore,
    /// Parsed `processor_config.json`, when present.
    pub processor: Option<ProcessorConfig>,
    /// Path of `tokenizer.json`, when present.
    pub tokenizer_path: Option<PathBuf>,
}

impl Checkpoint {
    /// Opens `dir`: parses `config.json` (and `processor_config.json`), maps the safetensors.
    /// A `dir` that does not exist but reads `org/name[@revision]` is looked up in the Hugging
    /// Face hub cache ([`crate::hub`]).
    pub fn open(dir: &Path) -> Result<Self> {
        let resolved = crate::hub::resolve_checkpoint(dir)?;
        let dir = resolved.as_path();
        if !dir.is_dir() {
            return Err(ModelError::Checkpoint {
                dir: dir.to_path_buf(),
                message: "not a directory".into(),
            });
        }
        let config = SpatialVlaConfig::from_file(&dir.join("config.json"))?;
        let store = TensorStore::open_dir(dir)?;
        let pp = dir.join("processor_config.json");
        let processor = if pp.exists() {
            Some(ProcessorConfig::from_file(&pp)?)
        } else {
            None
        };
        let tp = dir.join("tokenizer.json");
        Ok(Self {
            dir: dir.to_path_buf(),
            config,
            store,
            processor,
            tokenizer_path: tp.exists().then_some(tp),
        })
    }

    /// A `VarBuilder` over the checkpoint's tensors.
    #[must_use]
    pub fn var_builder(&self, opts: &LoadOptions) -> VarBuilder<'_> {
        self.store.var_builder(opts.dtype, &opts.device)
    }

    /// Builds the model; a missing tensor or a wrong shape/dtype is an error naming the tensor.
    pub fn load_model(&self, opts: &LoadOptions) -> Result<SpatialVla> {
        let bytes = self.weight_bytes(opts.dtype, |n| !n.starts_with("vision_zoe_model."));
        crate::device::check_fits(&opts.device, bytes, &self.dir.display().to_string())?;
        SpatialVla::new(&self.config, opts.mode, self.var_builder(opts)).map_err(|e| {
            ModelError::Checkpoint {
                dir: self.dir.clone(),
                message: e.to_string(),
            }
        })
    }

    /// Builds the checkpoint's ZoeDepth (`vision_zoe_model.*`, configured by
    /// `vision_zoe_config`); an error when `use_vision_zoe` is false or a tensor is missing.
    pub fn load_zoedepth(&self, opts: &LoadOptions) -> Result<ZoeDepth> {
        let Some(cfg) = self.config.zoe_config() else {
            return Err(ModelError::Checkpoint {
                dir: self.dir.clone(),
                message: "use_vision_zoe is false: the checkpoint carries no ZoeDepth".into(),
            });
        };
        let bytes = self.weight_bytes(opts.dtype, |n| n.starts_with("vision_zoe_model."));
        crate::device::check_fits(&opts.device, bytes, &self.dir.display().to_string())?;
        ZoeDepth::new(&cfg, self.var_builder(opts).pp("vision_zoe_model")).map_err(|e| {
            ModelError::Checkpoint {
                dir: self.dir.clone(),
                message: e.to_string(),
            }
        })
    }

    /// Bytes of the tensors whose names pass `keep`, once loaded as `dtype`.
    fn weight_bytes(&self, dtype: DType, keep: impl Fn(&str) -> bool) -> usize {
        self.store
            .entries
            .iter()
            .filter(|(n, _)| keep(n))
            .map(|(_, e)| e.shape.iter().product::<usize>() * dtype.size_in_bytes())
            .sum()
    }

    /// Loads `tokenizer.json` with the `tokenizers` crate.
    pub fn tokenizer(&self) -> Result<tokenizers::Tokenizer> {
        let Some(path) = &self.tokenizer_path else {
            return Err(ModelError::Checkpoint {
                dir: self.dir.clone(),
                message: "no tokenizer.json".into(),
            });
        };
        tokenizers::Tokenizer::from_file(path).map_err(|e| ModelError::Tokenizer {
            path: path.clone(),
            message: e.to_string(),
        })
    }

    /// Parameter counts by top-level prefix, and tensor counts by dtype.
    #[must_use]
    pub fn summary(&self) -> CheckpointSummary {
        let mut by_prefix: BTreeMap<String, u64> = BTreeMap::new();
        let mut by_dtype: BTreeMap<String, usize> = BTreeMap::new();
        for (name, e) in &self.store.entries {
            let prefix = name.split('.').next().unwrap_or(name).to_string();
            *by_prefix.entry(prefix).or_default() += e.shape.iter().product::<usize>() as u64;
            *by_dtype.entry(e.dtype.clone()).or_default() += 1;
        }
        CheckpointSummary {
            by_prefix,
            by_dtype,
            tensors: self.store.entries.len(),
        }
    }
}

/// Counts for `stvla model info`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CheckpointSummary {
    /// Parameters per top-level prefix (`vision_tower`, `language_model`, ...).
    pub by_prefix: BTreeMap<String, u64>,
    /// Tensors per stored dtype.
    pub by_dtype: BTreeMap<String, usize>,
    /// Number of tensors.
    pub tensors: usize,
}

/// Reads a safetensors file of inputs or outputs into named tensors (errors name the file).
pub fn read_tensors(path: &Path, dev: &Device) -> Result<HashMap<String, Tensor>> {
    let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    candle_core::safetensors::load_buffer(&bytes, dev).map_err(|e| ModelError::Safetensors {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Writes named tensors as a safetensors file, atomically (names sorted), with the
/// `{"format": "pt"}` metadata that transformers' `from_pretrained` requires.
pub fn write_tensors(path: &Path, tensors: &BTreeMap<String, Tensor>) -> Result<()> {
    let data: Vec<(&String, &Tensor)> = tensors.iter().collect();
    let meta = Some(std::collections::HashMap::from([(
        "format".to_string(),
        "pt".to_string(),
    )]));
    let bytes = safetensors::serialize(data, meta).map_err(|e| ModelError::Safetensors {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    st_core::io::write_atomic(path, &bytes)?;
    Ok(())
}

/// The largest shard transformers writes by default (`max_shard_size="5GB"`, 10^9 bytes a GB).
pub const MAX_SHARD_BYTES: u64 = 5_000_000_000;

/// The name of the `k`-th (1-based) of `n` shards, as transformers names them.
fn shard_name(k: usize, n: usize) -> String {
    format!("model-{k:05}-of-{n:05}.safetensors")
}

/// Writes tensors into `dir` as transformers' `save_pretrained` does: one `model.safetensors`
/// when `sizes` (each tensor's bytes, by name) fit in `max_shard_bytes`, else shards
/// `model-0000K-of-0000N.safetensors` in name order, each at most `max_shard_bytes` (or one
/// tensor larger than that alone), and `model.safetensors.index.json`. `load` gives a tensor
/// when its shard is written, so only one shard is in memory at a time; earlier weight files
/// of these names in `dir` are removed. Returns the files written.
pub fn write_sharded(
    dir: &Path,
    sizes: &BTreeMap<String, u64>,
    max_shard_bytes: u64,
    mut load: impl FnMut(&str) -> Result<Tensor>,
) -> Result<Vec<PathBuf>> {
    let mut shards: Vec<Vec<&String>> = vec![Vec::new()];
    let mut filled = 0u64;
    for (name, &bytes) in sizes {
        let last = shards.len() - 1;
        if !shards[last].is_empty() && filled + bytes > max_shard_bytes {
            shards.push(Vec::new());
            filled = 0;
        }
        let last = shards.len() - 1;
        shards[last].push(name);
        filled += bytes;
    }
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ModelError::Io { path, source }
    };
    // Weight files of an earlier export would be read in place of (or beside) the new ones.
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        let path = entry.map_err(io(dir))?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        let ours = name == "model.safetensors"
            || name == "model.safetensors.index.json"
            || (name.starts_with("model-") && name.ends_with(".safetensors"));
        if ours {
            std::fs::remove_file(&path).map_err(io(&path))?;
        }
    }
    let n = shards.len();
    let mut written = Vec::with_capacity(n);
    let mut weight_map = BTreeMap::new();
    for (k, names) in shards.iter().enumerate() {
        let file = if n == 1 {
            "model.safetensors".to_owned()
        } else {
            shard_name(k + 1, n)
        };
        let mut tensors = BTreeMap::new();
        for &name in names {
            tensors.insert(name.clone(), load(name)?);
            weight_map.insert(name.clone(), file.clone());
        }
        let path = dir.join(&file);
        write_tensors(&path, &tensors)?;
        written.push(path);
    }
    if n > 1 {
        let index = serde_json::json!({
            "metadata": {"total_size": sizes.values().sum::<u64>()},
            "weight_map": weight_map,
        });
        let path = dir.join("model.safetensors.index.json");
        st_core::json::write_json(&path, &index)?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests panic on failure")]

    use super::*;
    use crate::config::SpatialVlaConfig;

    /// Resident kB of this process's mappings of `path`, from `/proc/self/smaps`.
    fn mapped_rss_kb(path: &Path) -> u64 {
        let smaps = std::fs::read_to_string("/proc/self/smaps").unwrap();
        let name = path.to_str().unwrap();
        let mut inside = false;
        let mut kb = 0;
        for line in smaps.lines() {
            let first = line.split_whitespace().next().unwrap_or("");
            if first.contains('-') && first.chars().all(|c| c.is_ascii_hexdigit() || c == '-') {
                inside = line.ends_with(name);
            } else if inside {
                if let Some(v) = line.strip_prefix("Rss:") {
                    kb += v.split_whitespace().next().unwrap().parse::<u64>().unwrap();
                }
            }
        }
        kb
    }

    #[test]
    fn loading_leaves_no_second_copy_in_the_mapped_file() {
        let dir = tempfile::tempdir().unwrap();
        let mut cfg = SpatialVlaConfig::tiny();
        cfg.text_config.vocab_size = 32_768; // a few MB of lm_head and embeddings
        crate::init::write_random_checkpoint(dir.path(), &cfg, 0, None).unwrap();
        let ck = Checkpoint::open(dir.path()).unwrap();
        let file = ck.store.files[0].clone();
        let size_kb = file.metadata().unwrap().len() / 1024;
        let head = "language_model.lm_head.weight";
        let before = ck.store.load(head, DType::F32, &Device::Cpu).unwrap();
        let model = ck.load_model(&LoadOptions::default()).unwrap();
        let resident = mapped_rss_kb(&file);
        assert!(
            size_kb > 4096,
            "the checkpoint is too small to tell: {size_kb} kB"
        );
        // Only the header's pages (and a page at each tensor's ends at most) may stay mapped in.
        assert!(
            resident * 50 < size_kb,
            "{resident} kB of the {size_kb} kB checkpoint stay resident after the load"
        );
        // Dropped pages fault back in with the same bytes.
        let again = ck.store.load(head, DType::F32, &Device::Cpu).unwrap();
        assert_eq!(crate::ops::max_abs_diff(&before, &again).unwrap(), 0.0);
        drop(model);
    }

    #[test]
    fn shards_follow_the_limit_and_load_back() {
        let d = tempfile::tempdir().unwrap();
        let dev = Device::Cpu;
        let t = |v: f32| Tensor::full(v, (10, 10), &dev).unwrap();
        let names = ["a.weight", "b.weight", "c.weight"];
        let sizes: BTreeMap<String, u64> = names.iter().map(|n| ((*n).to_owned(), 400)).collect();
        let value = |n: &str| names.iter().position(|m| *m == n).unwrap() as f32;
        let files = write_sharded(d.path(), &sizes, 900, |n| Ok(t(value(n)))).unwrap();
        let file_names: Vec<String> = files
            .iter()
            .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            file_names,
            [
                "model-00001-of-00002.safetensors",
                "model-00002-of-00002.safetensors",
                "model.safetensors.index.json"
            ]
        );
        let index: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.path().join(&file_names[2])).unwrap()).unwrap();
        assert_eq!(index["metadata"]["total_size"], 1200);
        assert_eq!(index["weight_map"]["c.weight"], file_names[1]);
        let store = TensorStore::open_dir(d.path()).unwrap();
        for n in names {
            let back = store.load(n, DType::F32, &dev).unwrap();
            let want = value(n);
            assert_eq!(
                back.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                vec![want; 100]
            );
        }
        // Under the limit: one file, and the shards of the earlier write are gone.
        let files = write_sharded(d.path(), &sizes, MAX_SHARD_BYTES, |n| Ok(t(value(n)))).unwrap();
        assert_eq!(files, [d.path().join("model.safetensors")]);
        let left: Vec<_> = std::fs::read_dir(d.path()).unwrap().collect();
        assert_eq!(left.len(), 1);
    }
}
