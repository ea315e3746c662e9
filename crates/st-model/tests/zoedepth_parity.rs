//! ZoeDepth parity with `transformers` 4.47.1 on a small random two-head model made by
//! `tools/parity/make_zoedepth_fixtures.py` (committed under `tests/fixtures`): predicted depth
//! and router logits for inputs routed to each head and for a batch at another size; PyTorch's
//! bicubic / bilinear resizes and reflect padding; SpatialVLA's whole depth path; and errors
//! naming a missing or misshaped tensor.

#![allow(
    clippy::unwrap_used,
    reason = "integration-test helpers panic on failure"
)]

mod common;

use std::collections::BTreeMap;

use common::{fixtures, load, max_abs};
use st_model::candle_core::{DType, Device, Tensor};
use st_model::interp::{self, Mode};
use st_model::models::zoedepth::ZoeDepth;
use st_model::LoadOptions;

fn max_rel(a: &Tensor, b: &Tensor) -> f32 {
    let scale = b
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    max_abs(a, b) / scale
}

fn model() -> ZoeDepth {
    ZoeDepth::load(&fixtures().join("zoedepth"), &LoadOptions::default()).unwrap()
}

#[test]
fn predicted_depth_matches_transformers_for_both_heads_and_other_sizes() {
    let m = model();
    let io = load("zoedepth_io.safetensors");
    for key in ["a", "b", "rect"] {
        let out = m.forward(&io[&format!("pixel_values_{key}")]).unwrap();
        let want = &io[&format!("predicted_depth_{key}")];
        let rel = max_rel(&out.predicted_depth, want);
        eprintln!("{key}: depth {:?} max relative error {rel:e}", want.dims());
        assert!(rel <= 1e-4, "{key}: max relative error {rel}");
        let logits = out.domain_logits.unwrap();
        let d = max_abs(&logits, &io[&format!("domain_logits_{key}")]);
        assert!(d <= 1e-4, "{key}: logits differ by {d}");
    }
    // The two single inputs really take different heads (the bins differ: 8 vs 12).
    let la: Vec<f32> = io["domain_logits_a"]
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let lb: Vec<f32> = io["domain_logits_b"]
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    assert!(la[0] > la[1] && lb[1] > lb[0]);
}

#[test]
fn resizes_and_padding_match_pytorch() {
    let io = load("resize_io.safetensors");
    let x = &io["x"];
    let cases = [
        ("up", 29, 23, Mode::Bicubic, true),
        ("down", 7, 5, Mode::Bicubic, true),
        ("one", 1, 9, Mode::Bicubic, true),
        ("bilinear_ac", 29, 8, Mode::Bilinear, true),
        ("bilinear", 29, 8, Mode::Bilinear, false),
    ];
    for (key, h, w, mode, ac) in cases {
        let y = interp::resize(x, h, w, mode, ac).unwrap();
        let d = max_abs(&y, &io[key]);
        eprintln!("{key}: max abs error {d:e}");
        assert!(d <= 1e-5, "{key}: {d}");
    }
    let y = interp::reflect_pad(x, 5).unwrap();
    assert_eq!(max_abs(&y, &io["reflect"]), 0.0);
}

#[test]
fn spatialvla_depth_path_matches_transformers() {
    let m = model();
    let io = load("zoe_path_io.safetensors");
    let img = (io["image"].to_dtype(DType::F32).unwrap() / 255.0).unwrap();
    let d = m.spatialvla_depth(&img).unwrap();
    assert_eq!(d.dims(), &[1, 224, 224]);
    let rel = max_rel(&d, &io["depth"]);
    eprintln!("depth path: max relative error {rel:e}");
    assert!(rel <= 1e-4, "max relative error {rel}");
}

fn copy_fixture(edit: impl Fn(&mut BTreeMap<String, Tensor>)) -> tempfile::TempDir {
    let src = fixtures().join("zoedepth");
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(src.join("config.json"), dir.path().join("config.json")).unwrap();
    let mut t: BTreeMap<String, Tensor> =
        st_model::checkpoint::read_tensors(&src.join("model.safetensors"), &Device::Cpu)
            .unwrap()
            .into_iter()
            .collect();
    edit(&mut t);
    st_model::checkpoint::write_tensors(&dir.path().join("model.safetensors"), &t).unwrap();
    dir
}

#[test]
fn bad_checkpoints_name_the_tensor() {
    let missing = "metric_head.attractors.kitti.2.conv1.weight";
    let dir = copy_fixture(|t| {
        t.remove(missing);
    });
    let err = ZoeDepth::load(dir.path(), &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains(missing), "{err}");

    let bad = "backbone.encoder.layer.1.attention.attention.relative_position_bias.relative_position_bias_table";
    let dir = copy_fixture(|t| {
        t.insert(
            bad.into(),
            Tensor::zeros((51, 4), DType::F32, &Device::Cpu).unwrap(),
        );
    });
    let err = ZoeDepth::load(dir.path(), &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains(bad) && err.contains("[51, 4]"), "{err}");
}
