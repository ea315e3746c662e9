//! A trained run as a full HF-layout checkpoint directory that `stvla model` and `stvla serve`
//! load: `config.json` (the base's), `model.safetensors` (the base's tensors with the trained
//! ones in place, LoRA merged as `W + (alpha / r) B A`, in the base's stored dtypes),
//! `processor_config.json` (the base's grids and intrinsics, `statistics` replaced by the
//! training data's under the run's `stats_key`), and the base's `tokenizer.json`,
//! `generation_config.json` and `preprocessor_config.json` when it has them.

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use st_model::checkpoint::{read_tensors, write_tensors};
use st_model::lora::{merged_weights, Adapters, ADAPTER_CONFIG};
use st_model::{Checkpoint, LoadOptions};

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

fn read_json_value(path: &Path) -> Result<serde_json::Value> {
    let bytes = std::fs::read(path).map_err(|e| TrainError::io(path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| TrainError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Exports the run at `run` into `out` (created). Uses `final/`, else the latest checkpoint.
pub fn export(run: &Path, out: &Path) -> Result<()> {
    let cfg: TrainConfig = {
        let p = run.join("config.json");
        let v = read_json_value(&p)?;
        serde_json::from_value(v).map_err(|e| TrainError::Json {
            path: p,
            message: e.to_string(),
        })?
    };
    let info: DataInfo = {
        let p = run.join("data.json");
        serde_json::from_value(read_json_value(&p)?).map_err(|e| TrainError::Json {
            path: p,
            message: e.to_string(),
        })?
    };
    let base = base_dir(&cfg, run)?;
    let ckpt = Checkpoint::open(&base)?;
    let trained = trained_dir(run)?;
    let dev = Device::Cpu;
    let mut tensors: BTreeMap<String, Tensor> = BTreeMap::new();
    for (name, e) in &ckpt.store.entries {
        tensors.insert(
            name.clone(),
            ckpt.store.load(name, stored_dtype(&e.dtype), &dev)?,
        );
    }
    let replace =
        |tensors: &mut BTreeMap<String, Tensor>, new: BTreeMap<String, Tensor>| -> Result<()> {
            for (k, v) in new {
                let stored = st_model::checkpoint::resolve_name(&ckpt.store.entries, &k)
                    .map(|(s, e)| (s.clone(), stored_dtype(&e.dtype)));
                let Some((name, dt)) = stored else {
                    return Err(TrainError::Run {
                        dir: trained.clone(),
                        message: format!("trained tensor `{k}` is not in the base checkpoint"),
                    });
                };
                tensors.insert(name, v.to_dtype(dt)?);
            }
            Ok(())
        };
    if trained.join(ADAPTER_CONFIG).exists() {
        let mut model = ckpt.load_model(&LoadOptions::default())?;
        Adapters::load(&mut model, &trained)?;
        replace(&mut tensors, merged_weights(&mut model)?)?;
    } else {
        let t = read_tensors(&trained.join("model.safetensors"), &dev)?;
        replace(&mut tensors, t.into_iter().collect())?;
    }
    std::fs::create_dir_all(out).map_err(|e| TrainError::io(out, e))?;
    write_tensors(&out.join("model.safetensors"), &tensors)?;
    for f in [
        "config.json",
        "tokenizer.json",
        "generation_config.json",
        "preprocessor_config.json",
        "tokenizer_config.json",
        "special_tokens_map.json",
    ] {
        let src = base.join(f);
        if src.exists() {
            let bytes = std::fs::read(&src).map_err(|e| TrainError::io(&src, e))?;
            st_core::io::write_atomic(&out.join(f), &bytes)?;
        }
    }
    let mut proc = read_json_value(&base.join("processor_config.json"))?;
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
    let text = serde_json::to_vec_pretty(&proc).map_err(|e| TrainError::Json {
        path: out.join("processor_config.json"),
        message: e.to_string(),
    })?;
    st_core::io::write_atomic(&out.join("processor_config.json"), &text)?;
    Ok(())
}
