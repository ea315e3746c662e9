//! The optimizer against PyTorch itself: `torch.nn.utils.clip_grad_norm_` then
//! `torch.optim.AdamW`, six steps of given gradients (1e-9 to 50 in norm) and learning rates
//! (`tests/fixtures/adamw_torch.safetensors`, written by `tools/parity/make_optim_fixture.py`).

#![allow(clippy::unwrap_used, reason = "tests")]

mod common;

use std::collections::BTreeMap;

use candle_core::{Device, Tensor, Var};
use common::max_abs;
use st_train::optim::{clip_grad_norm, AdamW, AdamWParams};

fn values(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

#[test]
fn clip_and_adamw_match_pytorch_step_by_step() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/adamw_torch.safetensors"
    );
    let dev = Device::Cpu;
    let t = candle_core::safetensors::load(path, &dev).unwrap();
    let mut vars = BTreeMap::new();
    vars.insert("b".to_string(), Var::from_tensor(&t["b0"]).unwrap());
    vars.insert("w".to_string(), Var::from_tensor(&t["w0"]).unwrap());
    // The fixture's hyper-parameters are PyTorch's defaults.
    let mut opt = AdamW::new(&vars, AdamWParams::default()).unwrap();
    let lrs = values(&t["lr"]);
    let norms = values(&t["norm"]);
    for k in 0..lrs.len() {
        let mut grads = BTreeMap::new();
        grads.insert("b".to_string(), t[&format!("grad_b.{k}")].clone());
        grads.insert("w".to_string(), t[&format!("grad_w.{k}")].clone());
        let norm = clip_grad_norm(&mut grads, 1.0).unwrap();
        let rel = (norm - f64::from(norms[k])).abs() / f64::from(norms[k]);
        assert!(rel < 1e-5, "step {k}: norm {norm}, PyTorch's {}", norms[k]);
        opt.step(&vars, &grads, f64::from(lrs[k])).unwrap();
        for name in ["w", "b"] {
            let d = max_abs(vars[name].as_tensor(), &t[&format!("{name}.{k}")]);
            // Values are O(1) and move by ~lr per step: 1e-6 is a few f32 ulps, far below one
            // step's change, so a wrong moment, bias correction, decay or clip fails.
            assert!(d < 1e-6, "step {k} `{name}`: max |ours - PyTorch| = {d}");
        }
    }
}
