//! AdamW (Loshchilov & Hutter, <https://arxiv.org/abs/1711.05101>) as PyTorch's `torch.optim.AdamW`
//! computes it, with its state exposed so a checkpoint can save and restore it exactly, and the
//! global gradient-norm clip of HF's Trainer.

use std::collections::BTreeMap;

use candle_core::{Tensor, Var};

use crate::error::{Result, TrainError};

/// AdamW hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamWParams {
    /// beta1.
    pub beta1: f64,
    /// beta2.
    pub beta2: f64,
    /// epsilon.
    pub eps: f64,
    /// Decoupled weight decay.
    pub weight_decay: f64,
}

/// AdamW over named variables.
#[derive(Debug)]
pub struct AdamW {
    params: AdamWParams,
    /// Steps taken.
    pub t: u64,
    /// First moments by variable name.
    pub m: BTreeMap<String, Tensor>,
    /// Second moments by variable name.
    pub v: BTreeMap<String, Tensor>,
}

impl AdamW {
    /// Zero state for `vars`.
    pub fn new(vars: &BTreeMap<String, Var>, params: AdamWParams) -> Result<Self> {
        let mut m = BTreeMap::new();
        let mut v = BTreeMap::new();
        for (k, var) in vars {
            m.insert(k.clone(), var.zeros_like()?);
            v.insert(k.clone(), var.zeros_like()?);
        }
        Ok(Self { params, t: 0, m, v })
    }

    /// One update with learning rate `lr` and gradients `grads` (by variable name).
    pub fn step(
        &mut self,
        vars: &BTreeMap<String, Var>,
        grads: &BTreeMap<String, Tensor>,
        lr: f64,
    ) -> Result<()> {
        self.t += 1;
        let p = self.params;
        let t = self.t as i32;
        let bc1 = 1.0 - p.beta1.powi(t);
        let bc2 = 1.0 - p.beta2.powi(t);
        for (k, var) in vars {
            let g = grads
                .get(k)
                .ok_or_else(|| TrainError::Config(format!("no gradient for `{k}`")))?;
            let (Some(m), Some(v)) = (self.m.get_mut(k), self.v.get_mut(k)) else {
                return Err(TrainError::Config(format!(
                    "optimizer has no state for `{k}`"
                )));
            };
            let nm = ((&*m * p.beta1)? + (g * (1.0 - p.beta1))?)?;
            let nv = ((&*v * p.beta2)? + (g.sqr()? * (1.0 - p.beta2))?)?;
            let denom = ((nv.clone() / bc2)?.sqrt()? + p.eps)?;
            let upd = ((nm.clone() / bc1)? / denom)?;
            let w = var.as_tensor();
            let decayed = if p.weight_decay > 0.0 {
                (w * (1.0 - lr * p.weight_decay))?
            } else {
                w.clone()
            };
            let next = (decayed - (upd * lr)?)?;
            var.set(&next)?;
            *m = nm;
            *v = nv;
        }
        Ok(())
    }
}

/// The global L2 norm of `grads`.
pub fn global_norm(grads: &BTreeMap<String, Tensor>) -> Result<f64> {
    let mut s = 0f64;
    for g in grads.values() {
        s += f64::from(g.sqr()?.sum_all()?.to_scalar::<f32>()?);
    }
    Ok(s.sqrt())
}

/// Scales `grads` so their global norm is at most `max_norm` (0: unchanged); returns the norm
/// before clipping.
pub fn clip_grad_norm(grads: &mut BTreeMap<String, Tensor>, max_norm: f64) -> Result<f64> {
    let norm = global_norm(grads)?;
    if max_norm > 0.0 && norm > max_norm {
        let c = max_norm / (norm + 1e-6);
        for g in grads.values_mut() {
            *g = (&*g * c)?;
        }
    }
    Ok(norm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn matches_torch_adamw_first_steps() {
        // torch.optim.AdamW([w], lr=0.1, weight_decay=0.01), w = [1, -2], grads [0.5, 0.25]
        // then [-1, 2], against PyTorch's update rule written out in f64 below.
        let dev = Device::Cpu;
        let mut vars = BTreeMap::new();
        vars.insert(
            "w".to_string(),
            Var::from_vec(vec![1f32, -2.0], 2, &dev).unwrap(),
        );
        let params = AdamWParams {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.01,
        };
        let mut opt = AdamW::new(&vars, params).unwrap();
        for g in [[0.5f32, 0.25], [-1.0, 2.0]] {
            let mut grads = BTreeMap::new();
            grads.insert("w".to_string(), Tensor::new(&g, &dev).unwrap());
            opt.step(&vars, &grads, 0.1).unwrap();
        }
        let w = vars["w"].as_tensor().to_vec1::<f32>().unwrap();
        // Reference values from the update rule in f64.
        let mut wr = [1f64, -2.0];
        let (mut m, mut v) = ([0f64; 2], [0f64; 2]);
        for (t, g) in [[0.5f64, 0.25], [-1.0, 2.0]].iter().enumerate() {
            for i in 0..2 {
                wr[i] *= 1.0 - 0.1 * 0.01;
                m[i] = 0.9 * m[i] + 0.1 * g[i];
                v[i] = 0.999 * v[i] + 0.001 * g[i] * g[i];
                let mh = m[i] / (1.0 - 0.9f64.powi(t as i32 + 1));
                let vh = v[i] / (1.0 - 0.999f64.powi(t as i32 + 1));
                wr[i] -= 0.1 * mh / (vh.sqrt() + 1e-8);
            }
        }
        for i in 0..2 {
            assert!((f64::from(w[i]) - wr[i]).abs() < 1e-5, "{w:?} {wr:?}");
        }
    }

    #[test]
    fn clipping_bounds_the_norm() {
        let dev = Device::Cpu;
        let mut g = BTreeMap::new();
        g.insert("a".to_string(), Tensor::new(&[3f32, 4.0], &dev).unwrap());
        let n = clip_grad_norm(&mut g, 1.0).unwrap();
        assert!((n - 5.0).abs() < 1e-6);
        assert!((global_norm(&g).unwrap() - 1.0).abs() < 1e-5);
    }
}
