//! CoTracker3 offline: the fixture's weight formula, the checkpoint layout, numeric parity with
//! the upstream model on `shared/data/cotracker3_parity` (formula weights), and bad checkpoints.
#![allow(clippy::unwrap_used, reason = "tests")]

mod common;

use common::max_abs;

use std::path::PathBuf;

use st_model::candle_core::{Device, Tensor};
use st_model::models::cotracker3::weights::{check_weights, fnv1a64, formula_values};
use st_model::models::cotracker3::{formula_weights, tensor_shapes, CoTracker3, CoTrackerConfig};

fn fixture(name: &str) -> Option<PathBuf> {
    st_testutil::shared_data(&format!("cotracker3_parity/{name}"))
}

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn formula_matches_formula_check() {
    let Some(p) = fixture("formula_check.json") else {
        return;
    };
    let v = json(&p);
    let tensors = v["tensors"].as_array().unwrap();
    assert_eq!(tensors.len(), 5);
    for t in tensors {
        let name = t["name"].as_str().unwrap();
        let shape: Vec<usize> = t["shape"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| d.as_u64().unwrap() as usize)
            .collect();
        let h = format!("{:#018x}", fnv1a64(name.as_bytes()));
        assert_eq!(h, t["fnv1a64_hex"].as_str().unwrap(), "{name}: fnv1a64");
        let vals = formula_values(name, &shape);
        for (k, bits) in t["first8_f32_bits"].as_array().unwrap().iter().enumerate() {
            let want =
                u32::from_str_radix(bits.as_str().unwrap().trim_start_matches("0x"), 16).unwrap();
            assert_eq!(vals[k].to_bits(), want, "{name}[{k}]");
        }
        let sum: f64 = vals.iter().map(|&x| f64::from(x)).sum();
        let want = t["sum_f64"].as_f64().unwrap();
        assert!(
            (sum - want).abs() < 1e-6 * want.abs().max(1.0),
            "{name}: sum {sum} vs {want}"
        );
    }
}

#[test]
fn layout_matches_param_names() {
    let Some(p) = fixture("param_names.json") else {
        return;
    };
    let v = json(&p);
    let want = v["tensors"].as_array().unwrap();
    let ours = tensor_shapes(&CoTrackerConfig::fixture());
    assert_eq!(ours.len(), want.len());
    assert_eq!(want.len(), 188);
    let mut elements = 0usize;
    for t in want {
        let name = t["name"].as_str().unwrap();
        let shape: Vec<usize> = t["shape"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| d.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(ours.get(name), Some(&shape), "{name}");
        elements += shape.iter().product::<usize>();
        // The whole-tensor checksum of the formula.
        let sum: f64 = formula_values(name, &shape)
            .iter()
            .map(|&x| f64::from(x))
            .sum();
        let want_sum = t["sum_f64"].as_f64().unwrap();
        assert!(
            (sum - want_sum).abs() < 1e-6 * want_sum.abs().max(1.0),
            "{name}: sum"
        );
    }
    assert_eq!(elements as u64, v["num_state_elements"].as_u64().unwrap());
}

#[test]
fn parity_with_upstream_on_fixture() {
    let (Some(inp), Some(out)) = (
        fixture("inputs.safetensors"),
        fixture("outputs.safetensors"),
    ) else {
        return;
    };
    let dev = Device::Cpu;
    let cfg = CoTrackerConfig::fixture();
    let model = CoTracker3::from_tensors(&cfg, formula_weights(&cfg, &dev).unwrap(), &dev).unwrap();
    let inputs = st_model::checkpoint::read_tensors(&inp, &dev).unwrap();
    let want = st_model::checkpoint::read_tensors(&out, &dev).unwrap();
    let video = inputs["video_f32"].squeeze(0).unwrap();
    let queries: Vec<[f32; 3]> = inputs["queries"]
        .squeeze(0)
        .unwrap()
        .to_vec2::<f32>()
        .unwrap()
        .into_iter()
        .map(|q| [q[0], q[1], q[2]])
        .collect();
    let (got, dbg) = model.forward_debug(&video, &queries, 4).unwrap();
    let sq = |name: &str| want[name].squeeze(0).unwrap();

    let fnet = max_abs(dbg.fnet_frame0.as_ref().unwrap(), &sq("fnet_frame0"));
    eprintln!("fnet_frame0 max abs diff {fnet:e}");
    assert!(fnet < 1e-4, "fnet_frame0: {fnet}");
    let corr = max_abs(
        dbg.corr_embs_iter0.as_ref().unwrap(),
        &sq("corr_embs_iter0"),
    );
    eprintln!("corr_embs_iter0 max abs diff {corr:e}");
    assert!(corr < 1e-4, "corr_embs_iter0: {corr}");
    let uin = max_abs(
        dbg.updateformer_in_iter0.as_ref().unwrap(),
        &sq("updateformer_in_iter0"),
    );
    eprintln!("updateformer_in_iter0 max abs diff {uin:e}");
    assert!(uin < 1e-4, "updateformer_in_iter0: {uin}");
    let uout_all = want["updateformer_out_all"].clone();
    let coords_iters = want["coords_iters"].clone();
    for it in 0..4 {
        let u = max_abs(
            &dbg.updateformer_out[it],
            &uout_all.get(it).unwrap().squeeze(0).unwrap(),
        );
        let c = max_abs(
            &dbg.coords_iters[it],
            &coords_iters.get(it).unwrap().squeeze(0).unwrap(),
        );
        eprintln!("iter {it}: updateformer_out {u:e}, coords {c:e}");
    }
    let c = max_abs(&got.coords, &sq("coords"));
    let v = max_abs(&got.vis, &sq("vis"));
    let f = max_abs(&got.conf, &sq("conf"));
    eprintln!("final: coords {c:e} px, vis {v:e}, conf {f:e}");
    assert!(c < 1e-3, "coords: {c} px");
    assert!(v < 1e-4, "vis: {v}");
    assert!(f < 1e-4, "conf: {f}");
}

#[test]
fn bad_weights_name_the_tensor() {
    let dev = Device::Cpu;
    let cfg = CoTrackerConfig::fixture();
    let good = formula_weights(&cfg, &dev).unwrap();
    let path = std::path::Path::new("scaled_offline.safetensors");

    let mut missing = good.clone();
    missing.remove("updateformer.time_blocks.1.attn.to_kv.bias");
    let e = check_weights(path, &cfg, missing).unwrap_err().to_string();
    assert!(
        e.contains("`updateformer.time_blocks.1.attn.to_kv.bias` is missing"),
        "{e}"
    );

    let mut misshaped = good.clone();
    misshaped.insert(
        "fnet.conv2.weight".into(),
        Tensor::zeros((256, 415, 3, 3), st_model::candle_core::DType::F32, &dev).unwrap(),
    );
    let e = check_weights(path, &cfg, misshaped)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`fnet.conv2.weight` has shape [256, 415, 3, 3], expected [256, 416, 3, 3]"),
        "{e}"
    );

    // A window length other than the checkpoint's shows up as a misshaped `time_emb`.
    let e = check_weights(
        path,
        &CoTrackerConfig {
            window_len: 16,
            ..cfg.clone()
        },
        good.clone(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("`time_emb`"), "{e}");

    // Through a file: a truncated file names the file, a good one loads.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("w.safetensors");
    std::fs::write(&file, b"not safetensors").unwrap();
    let e = CoTracker3::load(&file, &cfg, &dev).unwrap_err().to_string();
    assert!(e.contains("w.safetensors"), "{e}");
    let sorted: std::collections::BTreeMap<String, Tensor> = good.into_iter().collect();
    st_model::checkpoint::write_tensors(&file, &sorted).unwrap();
    assert!(CoTracker3::load(&file, &cfg, &dev).is_ok());
}
