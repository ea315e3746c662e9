//! A trained run as a full HF-layout checkpoint directory that `stvla model` and `stvla serve`
//! load, and transformers with `trust_remote_code`: the weights (the base's tensors with the
//! trained ones in place, LoRA merged as `W + (alpha / r) B A`, in the base's stored dtypes) as
//! `model.safetensors` or, past 5 GB, shards with `model.safetensors.index.json`, written one
//! shard at a time; `processor_config.json` (the base's grids and intrinsics, `statistics`
//! replaced by the training data's under the run's `stats_key`); and the base's other top-level
//! files that loading needs: its JSON configs (`config.json`, tokenizer, generation,
//! preprocessor), remote code (`*.py`, which `auto_map` names), `*.model` and `*.jinja`.

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use st_core::json::{read_json, write_json};
use st_model::checkpoint::{read_tensors, write_sharded, MAX_SHARD_BYTES};
use st_model::lora::{SavedAdapters, ADAPTER_CONFIG};
use st_model::Checkpoint;

use crate::config::TrainConfig;
use crate::error::{Result, TrainError};
use crate::trainer::{base_dir, trained_dir, DataInfo};

fn stored_dtype(s: &str) -> DType {
    match s {
        "BF16" => DType::BF16,
        "F16" => DType::F16,
        _ => DType::F32,
    }
}

/// Whether the base's top-level file `name` goes into an export unchanged: configs, remote code,
/// tokenizer models and templates; not its weights, their index, or `processor_config.json`
/// (rewritten).
fn copied_from_base(name: &str) -> bool {
    let kept = [".json", ".py", ".model", ".jinja"]
        .iter()
        .any(|ext| name.ends_with(ext));
    kept && name != "processor_config.json" && name != "model.safetensors.index.json"
}

/// Exports the run at `run` into `out` (created). Uses `final/`, else the latest checkpoint.
pub fn export(run: &Path, out: &Path) -> Result<()> {
    export_with(run, out, MAX_SHARD_BYTES)
}

/// [`export`] with shards of at most `max_shard_bytes`.
pub fn export_with(run: &Path, out: &Path, max_shard_bytes: u64) -> Result<()> {
    let cfg: TrainConfig = read_json(&run.join("config.json"))?;
    let info: DataInfo = read_json(&run.join("data.json"))?;
    let base = base_dir(&cfg, run)?;
    let ckpt = Checkpoint::open(&base)?;
    let trained = trained_dir(run)?;
    let dev = Device::Cpu;
    // Full training: the trained tensors by the base's stored names, in its stored dtypes.
    // LoRA: the adapters, merged into each adapted weight as its shard is written. Either way
    // only that and one shard are in memory.
    let resolve = |k: &str| -> Result<String> {
        st_model::checkpoint::resolve_name(&ckpt.store.entries, k)
            .map(|(s, _)| s.clone())
            .ok_or_else(|| TrainError::Run {
                dir: trained.clone(),
                message: format!("trained tensor `{k}` is not in the base checkpoint"),
            })
    };
    let mut replaced: BTreeMap<String, Tensor> = BTreeMap::new();
    let mut adapters: BTreeMap<String, String> = BTreeMap::new();
    let lora = if trained.join(ADAPTER_CONFIG).exists() {
        let saved = SavedAdapters::read(&trained)?;
        for k in saved.pairs.keys() {
            adapters.insert(resolve(k)?, k.clone());
        }
        Some(saved)
    } else {
        for (k, v) in read_tensors(&trained.join("model.safetensors"), &dev)? {
            replaced.insert(resolve(&k)?, v);
        }
        None
    };
    std::fs::create_dir_all(out).map_err(|e| TrainError::io(out, e))?;
    let dtype_of = |name: &str| {
        ckpt.store
            .entries
            .get(name)
            .map_or(DType::F32, |e| stored_dtype(&e.dtype))
    };
    let sizes: BTreeMap<String, u64> = ckpt
        .store
        .entries
        .iter()
        .map(|(name, e)| {
            let numel: usize = e.shape.iter().product();
            (
                name.clone(),
                (numel * dtype_of(name).size_in_bytes()) as u64,
            )
        })
        .collect();
    write_sharded(out, &sizes, max_shard_bytes, |name| {
        let dt = dtype_of(name);
        if let Some(t) = replaced.remove(name) {
            return Ok(t.to_dtype(dt)?);
        }
        let w = ckpt.store.load(name, dt, &dev)?;
        match (&lora, adapters.get(name)) {
            (Some(saved), Some(module)) => saved.merge(module, &w),
            _ => Ok(w),
        }
    })?;
    let listing = std::fs::read_dir(&base).map_err(|e| TrainError::io(&base, e))?;
    for entry in listing {
        let src = entry.map_err(|e| TrainError::io(&base, e))?.path();
        let name = src.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if src.is_file() && copied_from_base(name) {
            let bytes = std::fs::read(&src).map_err(|e| TrainError::io(&src, e))?;
            st_core::io::write_atomic(&out.join(name), &bytes)?;
        }
    }
    let mut proc = read_json::<serde_json::Value>(&base.join("processor_config.json"))?;
    let stats = serde_json::to_value(&info.stats).map_err(|e| TrainError::Json {
        path: run.join("data.json"),
        message: e.to_string(),
    })?;
    if let Some(o) = proc.as_object_mut() {
        o.insert(
            "statistics".into(),
            serde_json::json!({ cfg.stats_key.clone(): stats }),
        );
    }
    write_json(&out.join("processor_config.json"), &proc)?;
    Ok(())
}
