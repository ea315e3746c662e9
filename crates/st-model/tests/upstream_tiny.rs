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
    let Some(dir) = st_testutil::shared_data("spatialvla_tiny") else {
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
    let Some(dir) = st_testutil::shared_data("spatialvla_tiny") else {
        return;
    };
    let ckpt = Checkpoint::open(&dir.join("ckpt")).unwrap();
    let model = ckpt.load_model(&LoadOptions::default()).unwrap();
    let (mi, out) = inputs(&dir);
    let (ids, steps) = model.generate_greedy(&mi, 12, false).unwrap();
    assert_eq!(ids[0], common::ids(&out["generated_given_depth"]));
    let d = common::max_abs(&steps, &out["generate_step_logits_given_depth"]);
    eprintln!("generate_step_logits: max abs diff {d:e}");
    assert!(d <= 1e-4, "step logits max abs diff {d}");
}

/// Mean and maximum absolute difference, and the share of elements off by more than `tol`.
fn spread(ours: &Tensor, want: &Tensor, tol: f32) -> (f32, f32, f32) {
    let max = common::max_abs(ours, want);
    let d: Vec<f32> = (ours - want)
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let n = d.len() as f32;
    let mean = d.iter().sum::<f32>() / n;
    let over = d.iter().filter(|&&v| v > tol).count() as f32 / n;
    (mean, max, over)
}

#[test]
fn upstream_tiny_zoedepth_path_matches() {
    let Some(dir) = st_testutil::shared_data("spatialvla_tiny") else {
        return;
    };
    let ckpt = Checkpoint::open(&dir.join("ckpt")).unwrap();
    let opts = LoadOptions::default();
    let zoe = ckpt.load_zoedepth(&opts).unwrap();
    let model = ckpt.load_model(&opts).unwrap();
    let (mut mi, out) = inputs(&dir);
    // ZoeDepth's depth at 384x384 (range 0.003-19.4 m) and the 56x56 depth SpatialVLA's
    // back-projection received. Upstream agrees with ours to ~3e-5 m on average, but this
    // fixture's random metric head (weights +0.2 randn) amplifies float rounding at a few
    // pixels (0.3 % at 384 px and 0.6 % at 56 px off by more than 1 mm, at most 9 cm): the bars say so.
    use st_model::interp::{self, Mode};
    let px = &mi.pixel_values;
    let x = interp::resize(
        &interp::reflect_pad(px, 31).unwrap(),
        384,
        384,
        Mode::Bicubic,
        true,
    )
    .unwrap();
    let x = ((x - 0.5).unwrap() / 0.5).unwrap();
    let predicted = zoe.forward(&x).unwrap().predicted_depth;
    let depth = zoe.spatialvla_depth(px).unwrap();
    for (name, ours, max_bar) in [
        ("zoe_predicted_depth", &predicted, 0.15),
        ("zoe_depth", &depth, 0.02),
    ] {
        let (mean, max, over) = spread(ours, &out[name], 1e-3);
        eprintln!("{name}: mean abs diff {mean:e}, max {max:e}, share over 1 mm {over:e}");
        assert!(
            mean <= 1e-4 && max <= max_bar && over <= 1e-2,
            "{name}: {mean} {max} {over}"
        );
    }
    // The model run on that depth: Ego3D, image features, the last logits and the 12 tokens
    // (the bars are the depth's differences carried through; the given-depth test holds 1e-4).
    mi.depth = Some(depth);
    let f = model.forward(&mi).unwrap();
    let t = f.logits.dim(1).unwrap();
    let checks = [
        ("ego3d_xyz_zoe", f.image.ego3d_xyz.clone().unwrap(), 1e-3),
        ("ego3d_pos_embed_zoe", f.image.ego3d.clone().unwrap(), 1e-3),
        ("image_features_zoe", f.image.image_features.clone(), 1e-4),
        (
            "logits_zoe_last",
            f.logits.narrow(1, t - 1, 1).unwrap(),
            1e-3,
        ),
    ];
    for (name, ours, tol) in checks {
        let d = common::max_abs(&ours, &out[name]);
        eprintln!("{name}: max abs diff {d:e}");
        assert!(d <= tol, "{name}: max abs diff {d}");
    }
    let (ids, _) = model.generate_greedy(&mi, 12, false).unwrap();
    assert_eq!(ids[0], common::ids(&out["generated_zoe"]));
}
