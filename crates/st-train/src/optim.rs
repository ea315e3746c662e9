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

impl Default for AdamWParams {
    /// `torch.optim.AdamW`'s defaults: betas (0.9, 0.999), eps 1e-8, weight decay 0.01.
    fn default() -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.01,
        }
    }
}

/// AdamW over named variables. The update runs as one fused loop per variable over its f32
/// values (candle's per-op path allocated ten temporaries per variable and took most of a tiny
/// model's step).
#[derive(Debug)]
pub struct AdamW {
    params: AdamWParams,
    /// Steps taken.
    pub t: u64,
    m: BTreeMap<String, Vec<f32>>,
    v: BTreeMap<String, Vec<f32>>,
}

fn values(t: &Tensor) -> Result<Vec<f32>> {
    Ok(t.to_dtype(candle_core::DType::F32)?
        .flatten_all()?
        .to_vec1::<f32>()?)
}

impl AdamW {
    /// Zero state for `vars`.
    pub fn new(vars: &BTreeMap<String, Var>, params: AdamWParams) -> Result<Self> {
        let mut m = BTreeMap::new();
        let mut v = BTreeMap::new();
        for (k, var) in vars {
            m.insert(k.clone(), vec![0f32; var.elem_count()]);
            v.insert(k.clone(), vec![0f32; var.elem_count()]);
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
        let bc2_sqrt = (1.0 - p.beta2.powi(t)).sqrt();
        let (b1, b2) = (p.beta1 as f32, p.beta2 as f32);
        let step = (lr / bc1) as f32;
        let eps = p.eps as f32;
        let decay = (1.0 - lr * p.weight_decay) as f32;
        let inv_bc2_sqrt = (1.0 / bc2_sqrt) as f32;
        for (k, var) in vars {
            let g = grads
                .get(k)
                .ok_or_else(|| TrainError::Config(format!("no gradient for `{k}`")))?;
            let (Some(m), Some(v)) = (self.m.get_mut(k), self.v.get_mut(k)) else {
                return Err(TrainError::Config(format!(
                    "optimizer has no state for `{k}`"
                )));
            };
            let g = values(g)?;
            let mut w = values(var.as_tensor())?;
            if g.len() != w.len() || m.len() != w.len() {
                return Err(TrainError::Config(format!(
                    "`{k}`: gradient has {} values, the variable {}",
                    g.len(),
                    w.len()
                )));
            }
            for (((wi, &gi), mi), vi) in w.iter_mut().zip(&g).zip(m.iter_mut()).zip(v.iter_mut()) {
                *mi = b1 * *mi + (1.0 - b1) * gi;
                *vi = b2 * *vi + (1.0 - b2) * gi * gi;
                let denom = vi.sqrt() * inv_bc2_sqrt + eps;
                *wi = *wi * decay - step * *mi / denom;
            }
            let next = Tensor::from_vec(w, var.shape(), var.device())?.to_dtype(var.dtype())?;
            var.set(&next)?;
        }
        Ok(())
    }

    /// The moments as tensors (`m.NAME`, `v.NAME`) for a checkpoint.
    pub fn state_tensors(&self) -> Result<BTreeMap<String, Tensor>> {
        let dev = candle_core::Device::Cpu;
        let mut out = BTreeMap::new();
        for (prefix, map) in [("m", &self.m), ("v", &self.v)] {
            for (k, x) in map {
                out.insert(
                    format!("{prefix}.{k}"),
                    Tensor::from_slice(x, x.len(), &dev)?,
                );
            }
        }
        Ok(out)
    }

    /// Restores the moments from [`AdamW::state_tensors`]' output and the step count.
    pub fn load_state(&mut self, state: &BTreeMap<String, Tensor>, t: u64) -> Result<()> {
        for (prefix, map) in [("m", &mut self.m), ("v", &mut self.v)] {
            for (k, x) in map.iter_mut() {
                let name = format!("{prefix}.{k}");
                let s = state
                    .get(&name)
                    .ok_or_else(|| TrainError::Config(format!("optimizer state lacks `{name}`")))?;
                let vals = values(s)?;
                if vals.len() != x.len() {
                    return Err(TrainError::Config(format!(
                        "optimizer state `{name}` has {} values, expected {}",
                        vals.len(),
                        x.len()
                    )));
                }
                *x = vals;
            }
        }
        self.t = t;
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
    fn matches_the_update_rule_written_out() {
        // AdamW(lr=0.1, weight_decay=0.01), w = [1, -2], grads [0.5, 0.25] then [-1, 2], against
        // the update rule written out in f64 below (tests/optim_torch.rs: against PyTorch itself).
        let dev = Device::Cpu;
        let mut vars = BTreeMap::new();
        vars.insert(
            "w".to_string(),
            Var::from_vec(vec![1f32, -2.0], 2, &dev).unwrap(),
        );
        let mut opt = AdamW::new(&vars, AdamWParams::default()).unwrap();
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
