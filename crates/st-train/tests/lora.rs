//! LoRA fine-tuning of a tiny base: adapters start as the identity, a step leaves the base
//! bit-identical, every adapter tensor learns, and the merged export gives the same logits.

#![allow(clippy::unwrap_used, reason = "tests")]

mod common;

use std::collections::BTreeMap;

use candle_core::Tensor;
use common::{max_abs, same_bits, synthetic_store, tiny_config};
use st_model::lora::{Adapters, Linear};
use st_model::{Checkpoint, LoadOptions};
use st_train::config::{LoraSettings, TrainMode};
use st_train::loss::suffix_logits;
use st_train::{RunOptions, Trainer};

fn lora_config(data: &std::path::Path) -> st_train::TrainConfig {
    st_train::TrainConfig {
        mode: TrainMode::Lora,
        lora: LoraSettings {
            r: 4,
            alpha: 8.0,
            dropout: 0.0,
            gaussian_init: false,
        },
        lr: 5e-3,
        ..tiny_config(data)
    }
}

fn base_weights(t: &mut Trainer) -> BTreeMap<String, Tensor> {
    let mut out = BTreeMap::new();
    t.model
        .model
        .for_each_linear(&mut |name: &str, l: &mut Linear| {
            out.insert(name.to_string(), l.weight().copy()?);
            if let Some(b) = l.bias() {
                out.insert(format!("{name}.bias"), b.copy()?);
            }
            Ok(())
        })
        .unwrap();
    out
}

#[test]
fn fresh_adapters_are_the_identity_and_a_step_keeps_the_base() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("store");
    synthetic_store(&data, 1, 6);
    let mut t = Trainer::create(lora_config(&data), &dir.path().join("run")).unwrap();
    let n_adapted = t.model.vars.len() / 2;
    // SigLIP 2 layers x 6 + Ego3D 2 + projector 1 + Gemma2 2 layers x 7 = 29 targets.
    assert_eq!(
        n_adapted,
        29,
        "{:?}",
        t.model.vars.keys().collect::<Vec<_>>()
    );
    assert!(t
        .model
        .vars
        .keys()
        .all(|k| k.starts_with("base_model.model.")));
    for (k, v) in &t.model.vars {
        if k.ends_with("lora_B.weight") {
            let s = v.as_tensor().abs().unwrap().sum_all().unwrap();
            assert_eq!(
                s.to_scalar::<f32>().unwrap(),
                0.0,
                "`{k}` does not start at zero"
            );
        }
    }
    // B = 0: the adapted model gives exactly the base model's logits.
    let ex = t.data.train[0].clone();
    let adapted = suffix_logits(&t.model.model, &ex, &t.data.intrinsics).unwrap();
    let ckpt = Checkpoint::open(&t.base_dir).unwrap();
    let plain = ckpt
        .load_model(&LoadOptions {
            mode: st_model::ops::OpsMode::Differentiable,
            ..LoadOptions::default()
        })
        .unwrap();
    let base = suffix_logits(&plain, &ex, &t.data.intrinsics).unwrap();
    assert!(same_bits(&adapted, &base), "{}", max_abs(&adapted, &base));

    let before = base_weights(&mut t);
    let s = t
        .train(RunOptions {
            progress: false,
            stop_after: Some(2),
        })
        .unwrap();
    assert_eq!(s.steps, 2);
    let after = base_weights(&mut t);
    assert_eq!(before.len(), after.len());
    for (k, v) in &before {
        assert!(same_bits(v, &after[k]), "base tensor `{k}` changed");
    }
    // After a step B is non-zero, so every adapter tensor (A too) now gets a gradient.
    let (_, grads) = t.loss_and_grads(&[0]).unwrap();
    for (k, g) in &grads {
        let n = g
            .abs()
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(n > 0.0, "no gradient reaches `{k}`");
    }
    let adapted = suffix_logits(&t.model.model, &ex, &t.data.intrinsics).unwrap();
    assert!(max_abs(&adapted, &base) > 1e-4, "training changed nothing");
}

#[test]
fn merged_export_matches_base_plus_adapters_and_loads() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("store");
    synthetic_store(&data, 1, 6);
    let run = dir.path().join("run");
    let mut t = Trainer::create(lora_config(&data), &run).unwrap();
    let s = t.train(RunOptions::default()).unwrap();
    assert!(s.finished);
    assert!(run.join("final/adapter_model.safetensors").exists());
    let cfg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("final/adapter_config.json")).unwrap())
            .unwrap();
    assert_eq!(cfg["r"], 4);
    assert_eq!(cfg["lora_alpha"], 8.0);
    assert_eq!(cfg["peft_type"], "LORA");
    assert!(cfg["target_modules"].as_array().unwrap().len() > 5);

    let ex = t.data.train[1].clone();
    let adapted = suffix_logits(&t.model.model, &ex, &t.data.intrinsics).unwrap();
    // In memory.
    let mut merged = t.model.model.clone();
    st_model::lora::merge_into(&mut merged).unwrap();
    let m = suffix_logits(&merged, &ex, &t.data.intrinsics).unwrap();
    assert!(max_abs(&adapted, &m) < 1e-5, "{}", max_abs(&adapted, &m));
    // Through the exported HF-layout checkpoint, loaded for inference (fused ops).
    let out = dir.path().join("export");
    st_train::export::export(&run, &out).unwrap();
    let ck = Checkpoint::open(&out).unwrap();
    let model = ck.load_model(&LoadOptions::default()).unwrap();
    let e = suffix_logits(&model, &ex, &t.data.intrinsics).unwrap();
    assert!(max_abs(&adapted, &e) < 1e-5, "{}", max_abs(&adapted, &e));
    let proc = ck.processor.unwrap();
    assert_eq!(proc.statistics.keys().collect::<Vec<_>>(), vec!["train"]);
    // Saved adapters re-attached to the base give the same logits.
    let mut again = Checkpoint::open(&t.base_dir)
        .unwrap()
        .load_model(&LoadOptions::default())
        .unwrap();
    Adapters::load(&mut again, &run.join("final")).unwrap();
    let r = suffix_logits(&again, &ex, &t.data.intrinsics).unwrap();
    // The trainer's model runs the differentiable ops, this one the fused ones: equal to float
    // rounding, as above.
    assert!(max_abs(&adapted, &r) < 1e-5, "{}", max_abs(&adapted, &r));
    // Loading adapters onto a model with different widths is an error naming the tensor.
    let mut other_cfg = st_model::SpatialVlaConfig::tiny();
    other_cfg.text_config.intermediate_size = 96;
    let od = dir.path().join("other");
    st_model::init::write_random_checkpoint(&od, &other_cfg, 0, None).unwrap();
    let mut other = Checkpoint::open(&od)
        .unwrap()
        .load_model(&LoadOptions::default())
        .unwrap();
    let err = Adapters::load(&mut other, &run.join("final"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("lora_") && err.contains("shape"), "{err}");
}

#[test]
fn lora_on_the_upstream_checkpoint_exports_every_base_tensor() {
    let Some(ck) = st_testutil::shared_data("spatialvla_tiny/ckpt") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // The base as a hub snapshot ships it: remote code and a tokenizer model beside the weights
    // (and a model card, which is not the export's to copy).
    let base_dir = dir.path().join("base");
    std::fs::create_dir_all(&base_dir).unwrap();
    for e in std::fs::read_dir(&ck).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, base_dir.join(p.file_name().unwrap())).unwrap();
    }
    std::fs::write(base_dir.join("modeling_spatialvla.py"), "# remote code\n").unwrap();
    std::fs::write(base_dir.join("tokenizer.model"), b"spm").unwrap();
    std::fs::write(base_dir.join("README.md"), "the base's card").unwrap();
    let data = dir.path().join("store");
    synthetic_store(&data, 1, 6);
    let cfg = st_train::TrainConfig {
        base: Some(base_dir.clone()),
        preset: None,
        ..lora_config(&data)
    };
    let run = dir.path().join("run");
    let mut t = Trainer::create(cfg, &run).unwrap();
    t.train(RunOptions::default()).unwrap();
    let adapter: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("final/adapter_config.json")).unwrap())
            .unwrap();
    assert_eq!(
        adapter["base_model_name_or_path"],
        base_dir.to_str().unwrap()
    );
    assert_eq!(adapter["task_type"], "CAUSAL_LM");
    let ex = t.data.train[0].clone();
    let adapted = suffix_logits(&t.model.model, &ex, &t.data.intrinsics).unwrap();
    let out = dir.path().join("export");
    // 9 MB of weights in shards of at most 3 MB, as transformers writes them past its limit.
    st_train::export::export_with(&run, &out, 3_000_000).unwrap();
    assert!(!out.join("model.safetensors").exists());
    let index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("model.safetensors.index.json")).unwrap())
            .unwrap();
    let shards: std::collections::BTreeSet<&str> = index["weight_map"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(shards.len() >= 3, "{shards:?}");
    for f in &shards {
        let len = std::fs::metadata(out.join(f)).unwrap().len();
        assert!(
            f.starts_with("model-0000") && len < 4_000_000,
            "{f}: {len} bytes"
        );
    }
    assert_eq!(std::fs::read(out.join("tokenizer.model")).unwrap(), b"spm");
    assert!(
        out.join("modeling_spatialvla.py").is_file()
            && out.join("generation_config.json").is_file()
    );
    assert!(!out.join("README.md").exists());
    let base = Checkpoint::open(&base_dir).unwrap();
    let exp = Checkpoint::open(&out).unwrap();
    // Every base tensor (ZoeDepth included) is exported; only adapted weights changed.
    assert_eq!(
        base.store.entries.keys().collect::<Vec<_>>(),
        exp.store.entries.keys().collect::<Vec<_>>()
    );
    let dev = candle_core::Device::Cpu;
    let f32 = candle_core::DType::F32;
    for name in [
        "language_model.lm_head.weight",
        "vision_zoe_model.backbone.embeddings.patch_embeddings.projection.weight",
        "language_model.model.layers.0.input_layernorm.weight",
    ] {
        let a = base.store.load(name, f32, &dev).unwrap();
        let b = exp.store.load(name, f32, &dev).unwrap();
        assert!(same_bits(&a, &b), "`{name}` changed");
    }
    let q = "language_model.model.layers.1.self_attn.q_proj.weight";
    let a = base.store.load(q, f32, &dev).unwrap();
    let b = exp.store.load(q, f32, &dev).unwrap();
    assert!(max_abs(&a, &b) > 0.0, "`{q}` was not merged");
    let model = exp.load_model(&LoadOptions::default()).unwrap();
    let e = suffix_logits(&model, &ex, &t.data.intrinsics).unwrap();
    assert!(max_abs(&adapted, &e) < 1e-5, "{}", max_abs(&adapted, &e));
    let stats = exp.processor.unwrap().statistics;
    assert!(stats.contains_key("train") && stats.len() == 1);
}
