//! Random checkpoints in the real HF layout (`config.json`, `model.safetensors`,
//! `processor_config.json`, `generation_config.json`), seeded and bit-reproducible, loadable by
//! everything else. The tensor list is the one the model itself asks for.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Mutex;

use candle_core::{DType, Device, Shape, Tensor};
use candle_nn::VarBuilder;
use rand::SeedableRng;
use rand_distr_lite::normal_pair;
use st_core::json::write_json;

use crate::config::SpatialVlaConfig;
use crate::error::{ModelError, Result};
use crate::models::spatialvla::SpatialVla;
use crate::models::zoedepth::{ZoeDepth, ZoeDepthConfig};
use crate::ops::OpsMode;
use crate::processor::{BinPolicy, ProcessorConfig, RotationBins, TranslationBins};

/// Records every (name, shape) the model asks for and hands back zeros.
struct Recorder(Mutex<BTreeMap<String, Vec<usize>>>);

impl candle_nn::var_builder::SimpleBackend for Recorder {
    fn get(
        &self,
        s: Shape,
        name: &str,
        _: candle_nn::Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        if let Ok(mut m) = self.0.lock() {
            m.insert(name.to_string(), s.dims().to_vec());
        }
        Tensor::zeros(s, dtype, dev)
    }
    fn get_unchecked(&self, name: &str, _: DType, _: &Device) -> candle_core::Result<Tensor> {
        candle_core::bail!("unexpected unchecked get of `{name}`")
    }
    fn contains_tensor(&self, _: &str) -> bool {
        false
    }
}

/// Every tensor name and shape of a model with `cfg`, sorted.
pub fn tensor_shapes(cfg: &SpatialVlaConfig) -> Result<BTreeMap<String, Vec<usize>>> {
    let rec = Recorder(Mutex::new(BTreeMap::new()));
    {
        let backend: Box<dyn candle_nn::var_builder::SimpleBackend + '_> = Box::new(&rec);
        let vb = VarBuilder::from_backend(backend, DType::F32, Device::Cpu);
        SpatialVla::new(cfg, OpsMode::Fused, vb.clone())?;
        if let Some(z) = cfg.zoe_config() {
            ZoeDepth::new(&z, vb.pp("vision_zoe_model"))?;
        }
    }
    rec.0
        .into_inner()
        .map_err(|_| ModelError::Config("tensor recorder poisoned".into()))
}

impl candle_nn::var_builder::SimpleBackend for &Recorder {
    fn get(
        &self,
        s: Shape,
        name: &str,
        h: candle_nn::Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        (*self).get(s, name, h, dtype, dev)
    }
    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        (*self).get_unchecked(name, dtype, dev)
    }
    fn contains_tensor(&self, name: &str) -> bool {
        (*self).contains_tensor(name)
    }
}

/// Small seeded Box-Muller normal sampler (rand 0.9 has no normal distribution without
/// `rand_distr`).
mod rand_distr_lite {
    use rand::Rng;

    /// Two independent N(0, 1) samples.
    pub fn normal_pair<R: Rng>(rng: &mut R) -> (f32, f32) {
        let u1: f64 = rng.random::<f64>().max(1e-300);
        let u2: f64 = rng.random::<f64>();
        let (a, b) = st_core::random::box_muller(u1, u2);
        (a as f32, b as f32)
    }
}

/// Random weights for `cfg` from `seed`: N(0, 0.02) everywhere, LayerNorm weights 1 + N(0, 0.02)
/// (`.layer_norm*`, `post_layernorm`, Ego3D `.1.`), biases N(0, 0.02). Same seed, same bytes.
pub fn random_weights(cfg: &SpatialVlaConfig, seed: u64) -> Result<BTreeMap<String, Tensor>> {
    sample_weights(tensor_shapes(cfg)?, seed)
}

/// Every tensor name and shape of a standalone ZoeDepth with `cfg`, sorted.
pub fn zoedepth_tensor_shapes(cfg: &ZoeDepthConfig) -> Result<BTreeMap<String, Vec<usize>>> {
    let rec = Recorder(Mutex::new(BTreeMap::new()));
    {
        let backend: Box<dyn candle_nn::var_builder::SimpleBackend + '_> = Box::new(&rec);
        let vb = VarBuilder::from_backend(backend, DType::F32, Device::Cpu);
        ZoeDepth::new(cfg, vb)?;
    }
    rec.0
        .into_inner()
        .map_err(|_| ModelError::Config("tensor recorder poisoned".into()))
}

/// Writes a random standalone ZoeDepth checkpoint (`config.json` with `model_type: zoedepth`,
/// `model.safetensors`) into `dir`, seeded as [`random_weights`].
pub fn write_random_zoedepth(dir: &Path, cfg: &ZoeDepthConfig, seed: u64) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| ModelError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let weights = sample_weights(zoedepth_tensor_shapes(cfg)?, seed)?;
    crate::checkpoint::write_tensors(&dir.join("model.safetensors"), &weights)?;
    let mut c = serde_json::to_value(cfg).map_err(|e| ModelError::Config(e.to_string()))?;
    if let Some(obj) = c.as_object_mut() {
        obj.insert(
            "architectures".into(),
            serde_json::json!(["ZoeDepthForDepthEstimation"]),
        );
        obj.insert("torch_dtype".into(), serde_json::json!("float32"));
    }
    Ok(write_json(&dir.join("config.json"), &c)?)
}

fn sample_weights(
    shapes: BTreeMap<String, Vec<usize>>,
    seed: u64,
) -> Result<BTreeMap<String, Tensor>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = BTreeMap::new();
    for (name, shape) in shapes {
        let n: usize = shape.iter().product();
        let mut v = Vec::with_capacity(n + 1);
        while v.len() < n {
            let (a, b) = normal_pair(&mut rng);
            v.push(0.02 * a);
            v.push(0.02 * b);
        }
        v.truncate(n);
        let is_ln_weight = name.ends_with(".weight")
            && (name.contains("layer_norm")
                || name.contains("layernorm")
                || name.contains(".norm1.")
                || name.contains(".norm2.")
                || name.contains("position_embedding_head.1."));
        if is_ln_weight {
            for x in &mut v {
                *x += 1.0;
            }
        }
        out.insert(name, Tensor::from_vec(v, shape, &Device::Cpu)?);
    }
    Ok(out)
}

/// Equal-width placeholder grids over the tokenizer's ranges (for random checkpoints only; real
/// checkpoints ship fitted grids, which are loaded, never recomputed).
#[must_use]
pub fn uniform_bin_policy() -> BinPolicy {
    let ranges = crate::bins::coordinate_ranges();
    let lin = |k: usize, n: usize| -> Vec<f64> {
        let (lo, hi) = ranges[k];
        (0..=n)
            .map(|i| lo + (hi - lo) * i as f64 / n as f64)
            .collect()
    };
    BinPolicy {
        translation: TranslationBins {
            theta_bins: lin(0, 16),
            phi_bins: lin(1, 32),
            r_bins: lin(2, 8),
        },
        rotation: RotationBins {
            roll_bins: lin(3, 16),
            pitch_bins: lin(4, 16),
            yaw_bins: lin(5, 16),
        },
    }
}

/// Writes a random checkpoint of `cfg` into `dir` (created if needed), with a byte-level
/// `tokenizer.json` when the config leaves room for one ([`crate::byte_tokenizer`]). `processor` supplies the
/// grids/statistics (e.g. a shipped `processor_config.json`); `None` writes uniform grids and a
/// `default` statistic of q01 = -1, q99 = 1.
pub fn write_random_checkpoint(
    dir: &Path,
    cfg: &SpatialVlaConfig,
    seed: u64,
    processor: Option<&ProcessorConfig>,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| ModelError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let weights = random_weights(cfg, seed)?;
    crate::checkpoint::write_tensors(&dir.join("model.safetensors"), &weights)?;
    let mut c = serde_json::to_value(cfg).map_err(|e| ModelError::Config(e.to_string()))?;
    if let Some(obj) = c.as_object_mut() {
        let arch = if cfg.model_type == "paligemma" {
            "PaliGemmaForConditionalGeneration"
        } else {
            "SpatialVLAForConditionalGeneration"
        };
        obj.insert("architectures".into(), serde_json::json!([arch]));
        obj.insert("torch_dtype".into(), serde_json::json!("float32"));
        // Top level too: transformers reads the composite model's tying there (default true)
        // and warns when `lm_head` differs from the embeddings.
        obj.insert(
            "tie_word_embeddings".into(),
            cfg.text_config.tie_word_embeddings.into(),
        );
        if let Some(t) = obj.get_mut("text_config").and_then(|t| t.as_object_mut()) {
            t.insert("model_type".into(), serde_json::json!("gemma2"));
        }
        if let Some(v) = obj.get_mut("vision_config").and_then(|t| t.as_object_mut()) {
            v.insert(
                "model_type".into(),
                serde_json::json!("siglip_vision_model"),
            );
        }
    }
    write_json(&dir.join("config.json"), &c)?;
    let proc_json = match processor {
        Some(p) => serde_json::to_value(p).map_err(|e| ModelError::Config(e.to_string()))?,
        None => serde_json::json!({
            "processor_class": "SpatialVLAProcessor",
            "action_chunk_size": 4,
            "bin_policy": uniform_bin_policy(),
            "intrinsic_config": {"default": {"height": 480, "width": 640,
                "intrinsic": [[623.588, 0, 319.501], [0, 623.588, 239.545], [0, 0, 1]]}},
            "statistics": {"default": {"action": {"q01": [-1.0, -1.0, -1.0, -1.0, -1.0, -1.0, 0.0],
                "q99": [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0],
                "mask": [true, true, true, true, true, true, false]}}},
            "_note": "random checkpoint written by `stvla model init`: uniform placeholder grids"
        }),
    };
    write_json(&dir.join("processor_config.json"), &proc_json)?;
    if crate::byte_tokenizer::byte_tokenizer_json(cfg).is_ok() {
        crate::byte_tokenizer::write_byte_tokenizer(dir, cfg)?;
    }
    write_json(
        &dir.join("generation_config.json"),
        &serde_json::json!({"bos_token_id": cfg.bos_token_id, "eos_token_id": cfg.eos_token_id,
            "pad_token_id": cfg.pad_token_id, "cache_implementation": "hybrid"}),
    )?;
    Ok(())
}
