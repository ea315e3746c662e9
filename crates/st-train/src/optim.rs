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

/// AdamW over named variables. On the CPU the update runs as one fused loop per variable over
/// its f32 values (candle's per-op path allocated ten temporaries per variable and took most of
/// a tiny model's step); on other devices it is the same arithmetic in tensor ops, with the
/// moments kept on the variable's device.
#[derive(Debug)]
pub struct AdamW {
    params: AdamWParams,
    /// Steps taken.
    pub t: u64,
    moments: BTreeMap<String, Moments>,
}

/// One variable's first and second moments.
#[derive(Debug)]
enum Moments {
    /// Host values, for the fused loop.
    Host { m: Vec<f32>, v: Vec<f32> },
    /// f32 tensors on the variable's device.
    Device { m: Tensor, v: Tensor },
}

fn values(t: &Tensor) -> Result<Vec<f32>> {
    Ok(t.to_dtype(candle_core::DType::F32)?
        .flatten_all()?
        .to_vec1::<f32>()?)
}

/// The per-step constants of the update.
#[derive(Clone, Copy)]
struct Coefs {
    b1: f32,
    b2: f32,
    step: f32,
    eps: f32,
    decay: f32,
    inv_bc2_sqrt: f32,
}

impl AdamW {
    /// Zero state for `vars`.
    pub fn new(vars: &BTreeMap<String, Var>, params: AdamWParams) -> Result<Self> {
        Self::with_moments(vars, params, |var| var.device().is_cpu())
    }

    /// Zero state, host moments where `on_host` says so (else tensors on the variable's
    /// device).
    fn with_moments(
        vars: &BTreeMap<String, Var>,
        params: AdamWParams,
        on_host: impl Fn(&Var) -> bool,
    ) -> Result<Self> {
        let mut moments = BTreeMap::new();
        for (k, var) in vars {
            let n = var.elem_count();
            let state = if on_host(var) {
                Moments::Host {
                    m: vec![0f32; n],
                    v: vec![0f32; n],
                }
            } else {
                let z = Tensor::zeros(var.shape(), candle_core::DType::F32, var.device())?;
                Moments::Device { m: z.clone(), v: z }
            };
            moments.insert(k.clone(), state);
        }
        Ok(Self {
            params,
            t: 0,
            moments,
        })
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
        let c = Coefs {
            b1: p.beta1 as f32,
            b2: p.beta2 as f32,
            step: (lr / bc1) as f32,
            eps: p.eps as f32,
            decay: (1.0 - lr * p.weight_decay) as f32,
            inv_bc2_sqrt: (1.0 / bc2_sqrt) as f32,
        };
        for (k, var) in vars {
            let g = grads
                .get(k)
                .ok_or_else(|| TrainError::Config(format!("no gradient for `{k}`")))?;
            let state = self
                .moments
                .get_mut(k)
                .ok_or_else(|| TrainError::Config(format!("optimizer has no state for `{k}`")))?;
            if g.elem_count() != var.elem_count() {
                return Err(TrainError::Config(format!(
                    "`{k}`: gradient has {} values, the variable {}",
                    g.elem_count(),
                    var.elem_count()
                )));
            }
            let next = match state {
                Moments::Host { m, v } => host_update(var, &values(g)?, m, v, c)?,
                Moments::Device { m, v } => device_update(var, g, m, v, c)?,
            };
            var.set(&next.to_dtype(var.dtype())?)?;
        }
        Ok(())
    }

    /// The moments as host tensors (`m.NAME`, `v.NAME`) for a checkpoint.
    pub fn state_tensors(&self) -> Result<BTreeMap<String, Tensor>> {
        let dev = candle_core::Device::Cpu;
        let mut out = BTreeMap::new();
        for (k, state) in &self.moments {
            let (m, v) = match state {
                Moments::Host { m, v } => (
                    Tensor::from_slice(m, m.len(), &dev)?,
                    Tensor::from_slice(v, v.len(), &dev)?,
                ),
                Moments::Device { m, v } => (
                    m.flatten_all()?.to_device(&dev)?,
                    v.flatten_all()?.to_device(&dev)?,
                ),
            };
            out.insert(format!("m.{k}"), m);
            out.insert(format!("v.{k}"), v);
        }
        Ok(out)
    }

    /// Restores the moments from [`AdamW::state_tensors`]' output and the step count.
    pub fn load_state(&mut self, state: &BTreeMap<String, Tensor>, t: u64) -> Result<()> {
        let get = |name: String, n: usize| -> Result<&Tensor> {
            let s = state
                .get(&name)
                .ok_or_else(|| TrainError::Config(format!("optimizer state lacks `{name}`")))?;
            if s.elem_count() != n {
                return Err(TrainError::Config(format!(
                    "optimizer state `{name}` has {} values, expected {n}",
                    s.elem_count()
                )));
            }
            Ok(s)
        };
        for (k, moments) in &mut self.moments {
            match moments {
                Moments::Host { m, v } => {
                    *m = values(get(format!("m.{k}"), m.len())?)?;
                    *v = values(get(format!("v.{k}"), v.len())?)?;
                }
                Moments::Device { m, v } => {
                    let load = |x: &Tensor, name: String| -> Result<Tensor> {
                        Ok(get(name, x.elem_count())?
                            .to_dtype(candle_core::DType::F32)?
                            .reshape(x.shape())?
                            .to_device(x.device())?)
                    };
                    *m = load(m, format!("m.{k}"))?;
                    *v = load(v, format!("v.{k}"))?;
                }
            }
        }
        self.t = t;
        Ok(())
    }
}

/// The fused host loop: updates the moments in place, returns the new weights.
fn host_update(var: &Var, g: &[f32], m: &mut [f32], v: &mut [f32], c: Coefs) -> Result<Tensor> {
    let mut w = values(var.as_tensor())?;
    for (((wi, &gi), mi), vi) in w.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        *mi = c.b1 * *mi + (1.0 - c.b1) * gi;
        *vi = c.b2 * *vi + (1.0 - c.b2) * gi * gi;
        let denom = vi.sqrt() * c.inv_bc2_sqrt + c.eps;
        *wi = *wi * c.decay - c.step * *mi / denom;
    }
    Ok(Tensor::from_vec(w, var.shape(), var.device())?)
}

/// The same update in tensor ops on the variable's device.
fn device_update(
    var: &Var,
    g: &Tensor,
    m: &mut Tensor,
    v: &mut Tensor,
    c: Coefs,
) -> Result<Tensor> {
    let f = |x: f32| f64::from(x);
    let g = g.to_dtype(candle_core::DType::F32)?.reshape(var.shape())?;
    *m = ((&*m * f(c.b1))? + (&g * f(1.0 - c.b1))?)?;
    *v = ((&*v * f(c.b2))? + (g.sqr()? * f(1.0 - c.b2))?)?;
    let denom = v.sqrt()?.affine(f(c.inv_bc2_sqrt), f(c.eps))?;
    let w = var.as_tensor().to_dtype(candle_core::DType::F32)?;
    Ok(((w * f(c.decay))? - (m.div(&denom)? * f(c.step))?)?)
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
    fn the_device_path_matches_the_fused_loop() {
        let dev = Device::Cpu;
        let make = || {
            let mut vars = BTreeMap::new();
            for (k, n) in [("a", 6usize), ("b", 3)] {
                let init: Vec<f32> = (0..n).map(|i| i as f32 * 0.7 - 1.3).collect();
                vars.insert(k.to_string(), Var::from_vec(init, n, &dev).unwrap());
            }
            vars
        };
        let (va, vb) = (make(), make());
        let p = AdamWParams::default();
        let mut host = AdamW::with_moments(&va, p, |_| true).unwrap();
        let mut tens = AdamW::with_moments(&vb, p, |_| false).unwrap();
        for step in 0..4 {
            let mut g = BTreeMap::new();
            for (k, n) in [("a", 6usize), ("b", 3)] {
                let v: Vec<f32> = (0..n).map(|i| ((i + step) as f32).sin() * 2.0).collect();
                g.insert(k.to_string(), Tensor::new(v.as_slice(), &dev).unwrap());
            }
            host.step(&va, &g, 1e-2).unwrap();
            tens.step(&vb, &g, 1e-2).unwrap();
        }
        for k in ["a", "b"] {
            let d = st_model::ops::max_abs_diff(va[k].as_tensor(), vb[k].as_tensor()).unwrap();
            assert!(d < 1e-6, "{k}: {d}");
        }
        // The checkpointed state agrees too, and loads back into either kind.
        let (sh, st) = (host.state_tensors().unwrap(), tens.state_tensors().unwrap());
        for (k, x) in &sh {
            assert!(
                st_model::ops::max_abs_diff(x, &st[k]).unwrap() < 1e-6,
                "{k}"
            );
        }
        tens.load_state(&sh, host.t).unwrap();
        let again = tens.state_tensors().unwrap();
        assert!(st_model::ops::max_abs_diff(&again["v.a"], &sh["v.a"]).unwrap() == 0.0);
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
