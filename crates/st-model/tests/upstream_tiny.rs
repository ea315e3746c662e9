//! Parity with a checkpoint saved by the upstream SpatialVLA code itself
//! (`shared/data/spatialvla_tiny`, see its README): SigLIP, Ego3D, projector, logits to 1e-4 and
//! the 12 greedy tokens.

#![allow(
    clippy::unwrap_used,
    reason = "integration-test helpers panic on failure"
)]

mod common;

use std::path::Path;

use st_model::candle_core::{DType, Device, Tensor};
use st_model::checkpoint::read_tensors;
use st_model::{Checkpoint, LoadOptions, ModelInputs};

fn inputs(dir: &Path) -> (ModelInputs, std::collections::HashMap<String, Tensor>) {
    let dev = Device::Cpu;
    let inp = read_tensors(&dir.join("inputs.safetensors"), &dev).unwrap();
    let out = read_tensors(&dir.join("outputs.safetensors"), &dev).unwrap();
    let mi = ModelInputs {
        input_ids: inp["input_ids"].to_dtype(DType::U32).unwrap(),
        pixel_values: inp["pixel_values"].clone(),
        depth: Some(inp["given_depth"].clone()),
        intrinsics: Some(inp["intrinsic"].clone()),
        attention_mask: Some(inp["attention_mask"].clone()),
        prefix_len: None,
    };
    (mi, out)
}

#[test]
fn upstream_tiny_forward_matches() {
    let Some(dir) = st_core::shared::shared_data("spatialvla_tiny") else {
        return;
    };
    let ckpt = Checkpoint::open(&dir.join("ckpt")).unwrap();
    let model = ckpt.load_model(&LoadOptions::default()).unwrap();
    let (mi, out) = inputs(&dir);
    let f = model.forward(&mi).unwrap();
    let checks = [
        ("siglip_last_hidden_state", f.image.siglip.clone()),
        ("ego3d_xyz_given", f.image.ego3d_xyz.clone().unwrap()),
        ("ego3d_pos_embed_given", f.image.ego3d.clone().unwrap()),
        ("projector_out_given", f.image.projector_out.clone()),
        ("image_features_given", f.image.image_features.clone()),
        ("logits_given_depth", f.logits.clone()),
    ];
    for (name, ours) in checks {
        let d = common::max_abs(&ours, &out[name]);
        eprintln!("{name}: max abs diff {d:e}");
        assert!(d <= 1e-4, "{name}: max abs diff {d}");
    }
}

#[test]
fn upstream_tiny_greedy_tokens_match() {
    let Some(dir) = st_core::shared::shared_data("spatialvla_tiny") else {
        return;
    };
    let ckpt = Checkpoint::open(&dir.join("ckpt")).unwrap();
    let model = ckpt.load_model(&LoadOptions::default()).unwrap();
    let (mi, out) = inputs(&dir);
    let (ids, steps) = model.generate_greedy(&mi, 12, false).unwrap();
    let want: Vec<u32> = out["generated_given_depth"]
        .to_dtype(DType::U32)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    assert_eq!(ids[0], want);
    let d = common::max_abs(&steps, &out["generate_step_logits_given_depth"]);
    eprintln!("generate_step_logits: max abs diff {d:e}");
    assert!(d <= 1e-4, "step logits max abs diff {d}");
}
