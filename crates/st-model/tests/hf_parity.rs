//! Parity with `transformers` 4.47.1 on small random checkpoints made by
//! `tools/parity/make_fixtures.py` (committed under `tests/fixtures`): SigLIP last hidden
//! state, Gemma2 logits (causal and prefix-LM) and greedy ids, PaliGemma2 logits and greedy ids;
//! plus the Ego3D NumPy reference.

#![allow(
    clippy::unwrap_used,
    reason = "integration-test helpers panic on failure"
)]

mod common;

use common::{fixtures, ids, load, max_abs};
use st_core::json::read_json;
use st_model::candle_core::{DType, Device, Tensor};
use st_model::checkpoint::TensorStore;
use st_model::config::{Gemma2Config, SiglipVisionConfig};
use st_model::models::gemma2::{Gemma2, MaskKind};
use st_model::models::siglip::VisionModel;
use st_model::ops::OpsMode;
use st_model::{Checkpoint, LoadOptions, ModelInputs};

#[test]
fn siglip_matches_transformers() {
    let dir = fixtures().join("siglip");
    let cfg: SiglipVisionConfig = read_json(&dir.join("config.json")).unwrap();
    let store = TensorStore::open_dir(&dir).unwrap();
    let io = load("siglip_io.safetensors");
    for mode in [OpsMode::Fused, OpsMode::Differentiable] {
        let vb = store.var_builder(DType::F32, &Device::Cpu);
        let m = VisionModel::new(&cfg, mode, vb.pp("vision_model")).unwrap();
        let h = m.forward(&io["pixel_values"]).unwrap();
        let d = max_abs(&h, &io["last_hidden_state"]);
        assert!(d <= 1e-4, "{mode:?}: {d}");
    }
}

fn gemma2() -> (Gemma2, std::collections::HashMap<String, Tensor>) {
    let dir = fixtures().join("gemma2");
    let cfg: Gemma2Config = read_json(&dir.join("config.json")).unwrap();
    assert!(cfg.tie_word_embeddings);
    let store = TensorStore::open_dir(&dir).unwrap();
    let m = Gemma2::new(
        &cfg,
        OpsMode::Fused,
        store.var_builder(DType::F32, &Device::Cpu),
    )
    .unwrap();
    (m, load("gemma2_io.safetensors"))
}

#[test]
fn gemma2_logits_match_transformers_causal_and_prefix_lm() {
    let (m, io) = gemma2();
    let ids_t = io["input_ids"].to_dtype(DType::U32).unwrap();
    let prefix = ids(&io["prefix_len"])[0] as usize;
    for (kind, key) in [
        (MaskKind::Causal, "logits_causal"),
        (MaskKind::PrefixLm { prefix_len: prefix }, "logits_prefix6"),
    ] {
        let emb = m.embed(&ids_t).unwrap();
        let mut cache = m.new_cache();
        let h = m.forward_embeds(&emb, 0, kind, None, &mut cache).unwrap();
        let d = max_abs(&m.logits(&h).unwrap(), &io[key]);
        assert!(d <= 1e-4, "{key}: {d}");
    }
}

#[test]
fn gemma2_greedy_with_kv_cache_matches_transformers() {
    let (m, io) = gemma2();
    let ids_t = io["input_ids"].to_dtype(DType::U32).unwrap();
    let mut cache = m.new_cache();
    let mut h = m
        .forward_embeds(
            &m.embed(&ids_t).unwrap(),
            0,
            MaskKind::Causal,
            None,
            &mut cache,
        )
        .unwrap();
    let mut out = Vec::new();
    for _ in 0..6 {
        let t = h.dim(1).unwrap();
        let l = m.logits(&h.narrow(1, t - 1, 1).unwrap()).unwrap();
        let next = l.argmax(2).unwrap().to_dtype(DType::U32).unwrap();
        out.push(ids(&next)[0]);
        let pos = cache.len();
        h = m
            .forward_embeds(
                &m.embed(&next).unwrap(),
                pos,
                MaskKind::Causal,
                None,
                &mut cache,
            )
            .unwrap();
    }
    assert_eq!(out, ids(&io["generated"]));
}

#[test]
fn paligemma2_matches_transformers() {
    let ckpt = Checkpoint::open(&fixtures().join("paligemma2")).unwrap();
    assert_eq!(ckpt.config.kind(), st_model::config::ModelKind::PaliGemma);
    let m = ckpt.load_model(&LoadOptions::default()).unwrap();
    let io = load("paligemma2_io.safetensors");
    let mi = ModelInputs {
        input_ids: io["input_ids"].to_dtype(DType::U32).unwrap(),
        pixel_values: io["pixel_values"].clone(),
        depth: None,
        intrinsics: None,
        attention_mask: None,
        prefix_len: None,
    };
    let f = m.forward(&mi).unwrap();
    let d = max_abs(&f.image.image_features, &io["image_features"]);
    assert!(d <= 1e-4, "image_features {d}");
    let d = max_abs(&f.logits, &io["logits"]);
    assert!(d <= 1e-4, "logits {d}");
    let (g, _) = m.generate_greedy(&mi, 6, false).unwrap();
    assert_eq!(g[0], ids(&io["generated"]));
}

#[test]
fn ego3d_matches_numpy_reference() {
    use st_model::models::ego3d::{backproject_patch, Ego3dPositionEmbedding};
    let io = load("ego3d.safetensors");
    let xyz = backproject_patch(&io["depth"], &io["intrinsics"], 14, 2).unwrap();
    let d = max_abs(&xyz, &io["xyz"]);
    assert!(d <= 1e-5, "xyz {d}");
    let vb = st_model::candle_nn::VarBuilder::from_tensors(io.clone(), DType::F32, &Device::Cpu);
    let pe = Ego3dPositionEmbedding::new(12, 8, 16, OpsMode::Differentiable, vb).unwrap();
    let enc = pe.frequency_encoding(&io["xyz"]).unwrap();
    let d = max_abs(&enc, &io["encoding"]);
    assert!(d <= 1e-5, "encoding {d}");
    let emb = pe.forward(&io["xyz"]).unwrap();
    let d = max_abs(&emb, &io["embedding"]);
    assert!(d <= 1e-5, "embedding {d}");
}
