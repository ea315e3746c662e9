//! Bad checkpoints give errors that name the tensor or key: a missing tensor, a wrong shape, a
//! wrong dtype, a truncated safetensors file, a config key of the wrong type. Also: a random
//! `init` checkpoint round-trips, is seeded, and loads without ZoeDepth weights; sharded
//! checkpoints and bf16/f16 weights load.

#![allow(
    clippy::unwrap_used,
    reason = "integration-test helpers panic on failure"
)]

use std::collections::BTreeMap;
use std::path::Path;

use st_model::candle_core::{DType, Tensor};
use st_model::checkpoint::{read_tensors, write_tensors};
use st_model::init::write_random_checkpoint;
use st_model::{Checkpoint, LoadOptions, SpatialVlaConfig};

fn tiny(dir: &Path) {
    write_random_checkpoint(dir, &SpatialVlaConfig::tiny(), 7, None).unwrap();
}

fn weights(dir: &Path) -> BTreeMap<String, Tensor> {
    read_tensors(
        &dir.join("model.safetensors"),
        &st_model::candle_core::Device::Cpu,
    )
    .unwrap()
    .into_iter()
    .collect()
}

fn load_err(dir: &Path) -> String {
    match Checkpoint::open(dir).and_then(|c| c.load_model(&LoadOptions::default())) {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn init_is_seeded_and_loads_without_zoedepth() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    tiny(a.path());
    tiny(b.path());
    let fa = std::fs::read(a.path().join("model.safetensors")).unwrap();
    let fb = std::fs::read(b.path().join("model.safetensors")).unwrap();
    assert_eq!(fa, fb, "same seed, same bytes");
    let ck = Checkpoint::open(a.path()).unwrap();
    assert!(!ck
        .store
        .entries
        .keys()
        .any(|k| k.starts_with("vision_zoe_model")));
    ck.load_model(&LoadOptions::default()).unwrap();
    let c = tempfile::tempdir().unwrap();
    write_random_checkpoint(c.path(), &SpatialVlaConfig::tiny(), 8, None).unwrap();
    assert_ne!(
        fa,
        std::fs::read(c.path().join("model.safetensors")).unwrap()
    );
}

#[test]
fn missing_tensor_is_named() {
    let d = tempfile::tempdir().unwrap();
    tiny(d.path());
    let mut w = weights(d.path());
    w.remove("language_model.model.layers.1.mlp.up_proj.weight");
    write_tensors(&d.path().join("model.safetensors"), &w).unwrap();
    let e = load_err(d.path());
    assert!(
        e.contains("language_model.model.layers.1.mlp.up_proj.weight"),
        "{e}"
    );
    assert!(e.contains("missing"), "{e}");
}

#[test]
fn wrong_shape_is_named() {
    let d = tempfile::tempdir().unwrap();
    tiny(d.path());
    let mut w = weights(d.path());
    let dev = st_model::candle_core::Device::Cpu;
    w.insert(
        "multi_modal_projector.linear.weight".into(),
        Tensor::zeros((64, 31), DType::F32, &dev).unwrap(),
    );
    write_tensors(&d.path().join("model.safetensors"), &w).unwrap();
    let e = load_err(d.path());
    assert!(e.contains("multi_modal_projector.linear.weight"), "{e}");
    assert!(e.contains("[64, 31]") && e.contains("[64, 32]"), "{e}");
}

#[test]
fn wrong_dtype_is_named() {
    let d = tempfile::tempdir().unwrap();
    tiny(d.path());
    let mut w = weights(d.path());
    let dev = st_model::candle_core::Device::Cpu;
    w.insert(
        "spatial_embed_tokens.weight".into(),
        Tensor::zeros((8194, 64), DType::I64, &dev).unwrap(),
    );
    write_tensors(&d.path().join("model.safetensors"), &w).unwrap();
    let e = load_err(d.path());
    assert!(
        e.contains("spatial_embed_tokens.weight") && e.contains("I64"),
        "{e}"
    );
}

#[test]
fn non_finite_weights_are_refused_naming_the_tensor() {
    use st_model::candle_core::DType as T;
    for (dtype, bad) in [
        (T::F32, f32::NAN),
        (T::BF16, f32::INFINITY),
        (T::F16, f32::NAN),
    ] {
        let d = tempfile::tempdir().unwrap();
        tiny(d.path());
        let mut w: BTreeMap<String, Tensor> = weights(d.path())
            .into_iter()
            .map(|(k, v)| (k, v.to_dtype(dtype).unwrap()))
            .collect();
        let name = "language_model.model.layers.0.self_attn.q_proj.weight";
        let t = &w[name];
        let mut v = t
            .to_dtype(T::F32)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        v[5] = bad;
        let back = Tensor::from_vec(v, t.shape(), t.device())
            .unwrap()
            .to_dtype(dtype)
            .unwrap();
        w.insert(name.into(), back);
        write_tensors(&d.path().join("model.safetensors"), &w).unwrap();
        let e = load_err(d.path());
        assert!(
            e.contains(name) && e.contains("non-finite") && e.contains("element 5"),
            "{dtype:?}: {e}"
        );
    }
}

#[test]
fn truncated_file_is_named() {
    let d = tempfile::tempdir().unwrap();
    tiny(d.path());
    let p = d.path().join("model.safetensors");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 1000]).unwrap();
    let e = load_err(d.path());
    assert!(e.contains("model.safetensors"), "{e}");
}

#[test]
fn config_key_of_wrong_type_is_named() {
    let d = tempfile::tempdir().unwrap();
    tiny(d.path());
    let p = d.path().join("config.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    v["text_config"]["num_key_value_heads"] = serde_json::json!("two");
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
    let e = load_err(d.path());
    assert!(e.contains("text_config.num_key_value_heads"), "{e}");
    assert!(e.contains("config.json"), "{e}");
}

#[test]
fn sharded_and_half_precision_checkpoints_load_and_agree() {
    let d = tempfile::tempdir().unwrap();
    tiny(d.path());
    let w = weights(d.path());
    let s = tempfile::tempdir().unwrap();
    for f in ["config.json", "processor_config.json"] {
        std::fs::copy(d.path().join(f), s.path().join(f)).unwrap();
    }
    // Two bf16 shards with an index, and the vision tower in the transformers-5 spelling.
    let (mut a, mut b) = (BTreeMap::new(), BTreeMap::new());
    let mut map = serde_json::Map::new();
    for (i, (k, t)) in w.iter().enumerate() {
        let k2 = k.replace("vision_tower.vision_model.", "vision_tower.");
        let file = if i % 2 == 0 {
            "model-00001-of-00002.safetensors"
        } else {
            "model-00002-of-00002.safetensors"
        };
        map.insert(k2.clone(), serde_json::json!(file));
        let t = t.to_dtype(DType::BF16).unwrap();
        if i % 2 == 0 {
            a.insert(k2, t)
        } else {
            b.insert(k2, t)
        };
    }
    write_tensors(&s.path().join("model-00001-of-00002.safetensors"), &a).unwrap();
    write_tensors(&s.path().join("model-00002-of-00002.safetensors"), &b).unwrap();
    std::fs::write(
        s.path().join("model.safetensors.index.json"),
        serde_json::to_string(&serde_json::json!({"metadata": {}, "weight_map": map})).unwrap(),
    )
    .unwrap();
    let ck = Checkpoint::open(s.path()).unwrap();
    assert_eq!(ck.store.files.len(), 2);
    let m16 = ck.load_model(&LoadOptions::default()).unwrap();
    let m32 = Checkpoint::open(d.path())
        .unwrap()
        .load_model(&LoadOptions::default())
        .unwrap();
    let e16 = m16
        .vision_tower()
        .forward(
            &Tensor::zeros(
                (1, 3, 56, 56),
                DType::F32,
                &st_model::candle_core::Device::Cpu,
            )
            .unwrap(),
        )
        .unwrap();
    let e32 = m32
        .vision_tower()
        .forward(
            &Tensor::zeros(
                (1, 3, 56, 56),
                DType::F32,
                &st_model::candle_core::Device::Cpu,
            )
            .unwrap(),
        )
        .unwrap();
    let diff = (e16 - e32)
        .unwrap()
        .abs()
        .unwrap()
        .max_keepdim(2)
        .unwrap()
        .max_keepdim(1)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap()[0];
    assert!(diff < 0.25, "bf16 vs f32 weights: {diff}");
    // f16 compute dtype also runs.
    let mh = ck
        .load_model(&LoadOptions {
            dtype: DType::F16,
            ..LoadOptions::default()
        })
        .unwrap();
    mh.vision_tower()
        .forward(
            &Tensor::zeros(
                (1, 3, 56, 56),
                DType::F16,
                &st_model::candle_core::Device::Cpu,
            )
            .unwrap(),
        )
        .unwrap();
}
