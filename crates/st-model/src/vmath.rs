//! Element-wise GELU (both forms) and `tanh` as vectorisable passes with their own backward.
//!
//! candle's CPU `gelu`, `gelu_erf` and `tanh` call libm's scalar `tanhf` / `erff` for every
//! element; in a mid-size SigLIP + Gemma2 forward GELU was 14 % of the CPU time and Gemma2's
//! soft-caps (`tanh` over every attention logit and every vocabulary logit) a few more. Here
//! `tanh` and `erf` are built from one branch-free `exp` (Cody–Waite range reduction and a
//! degree-6 polynomial), so the loops vectorise: `tanh(u) = 1 - 2 / (e^{2u} + 1)`, and `erf`
//! is Abramowitz & Stegun 7.1.26 (absolute error below 1.5e-7). Results differ from candle's by
//! float rounding (absolute errors of a few 1e-7). The backward passes are candle's own
//! formulas, so training is unchanged. Other dtypes and devices take candle's kernels.

use candle_core::{CpuStorage, CustomOp1, DType, Layout, Result, Shape, Tensor};

/// `tanh(x)`.
pub fn tanh(x: &Tensor) -> Result<Tensor> {
    Elementwise::Tanh.apply(x)
}

/// `x * Phi(x)` with the tanh approximation (`gelu_pytorch_tanh`, `nn.GELU(approximate="tanh")`).
pub fn gelu_tanh(x: &Tensor) -> Result<Tensor> {
    Elementwise::GeluTanh.apply(x)
}

/// `x * Phi(x)` with the exact normal CDF (`nn.GELU()`).
pub fn gelu_erf(x: &Tensor) -> Result<Tensor> {
    Elementwise::GeluErf.apply(x)
}

/// The custom ops.
#[derive(Clone, Copy)]
enum Elementwise {
    Tanh,
    GeluTanh,
    GeluErf,
}

impl Elementwise {
    /// This op on contiguous f32 CPU tensors, candle's own kernel on anything else.
    fn apply(self, x: &Tensor) -> Result<Tensor> {
        if x.dtype() == DType::F32 && x.device().is_cpu() {
            return x.contiguous()?.apply_op1(self);
        }
        match self {
            Self::Tanh => x.tanh(),
            Self::GeluTanh => x.gelu(),
            Self::GeluErf => x.gelu_erf(),
        }
    }
}

impl CustomOp1 for Elementwise {
    fn name(&self) -> &'static str {
        match self {
            Self::Tanh => "tanh-vectorised",
            Self::GeluTanh => "gelu-tanh-vectorised",
            Self::GeluErf => "gelu-erf-vectorised",
        }
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let (CpuStorage::F32(data), Some((start, end))) = (storage, layout.contiguous_offsets())
        else {
            return Err(candle_core::Error::Msg(format!(
                "{}: expected a contiguous f32 tensor",
                self.name()
            )));
        };
        let x = &data[start..end];
        let mut out = vec![0.0f32; x.len()];
        let pairs = out.iter_mut().zip(x);
        match self {
            Self::Tanh => pairs.for_each(|(o, &v)| *o = tanh_f32(v)),
            Self::GeluTanh => pairs.for_each(|(o, &v)| {
                let u = 0.797_884_6 * (v + 0.044_715 * v * v * v);
                *o = 0.5 * v * (1.0 + tanh_f32(u));
            }),
            Self::GeluErf => pairs.for_each(|(o, &v)| {
                *o = 0.5 * v * (1.0 + erf(v * std::f32::consts::FRAC_1_SQRT_2));
            }),
        }
        Ok((CpuStorage::F32(out), layout.shape().clone()))
    }

    fn bwd(&self, arg: &Tensor, res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        // candle's backward of `tanh`, `gelu` and `gelu_erf` (backprop.rs), verbatim.
        let d = match self {
            Self::Tanh => (1. - res.sqr()?)?,
            Self::GeluErf => {
                let neg_half_square = (arg.sqr()?.neg()? / 2.)?;
                let scaled_exp_arg = (0.398942 * neg_half_square.exp()? * arg)?;
                let arg_scaled_sqrt = (arg / 2f64.sqrt())?;
                let erf_scaled_sqrt = (0.5 * arg_scaled_sqrt.erf()?)?;
                ((scaled_exp_arg + erf_scaled_sqrt)? + 0.5)?
            }
            Self::GeluTanh => {
                let cube = arg.powf(3.)?;
                let tanh = (0.0356774 * &cube + (0.797885 * arg)?)?.tanh()?;
                (((0.5 * &tanh)?
                    + (0.0535161 * cube + (0.398942 * arg)?)? * (1. - tanh.powf(2.)?))?
                    + 0.5)?
            }
        };
        Ok(Some((grad * d)?))
    }
}

/// `e^x` for `x` in f32 range, branch-free (so loops over it vectorise): relative error ~2e-7.
#[inline(always)]
fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split so that `k * LN2_HI` is exact for |k| < 2^8.
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // 1.5 * 2^23: adding it rounds to an integer held in the low mantissa bits.
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let t = x * LOG2E + ROUND;
    let k = t - ROUND;
    let ki = t.to_bits().wrapping_sub(ROUND.to_bits());
    let r = x - k * LN2_HI - k * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    p * f32::from_bits(ki.wrapping_add(127) << 23)
}

/// `tanh(u)` as `1 - 2 / (e^{2u} + 1)` (absolute error ~2e-7).
#[inline(always)]
fn tanh_f32(u: f32) -> f32 {
    1.0 - 2.0 / (exp(2.0 * u) + 1.0)
}

/// `erf(z)`, Abramowitz & Stegun 7.1.26 (absolute error below 1.5e-7).
#[inline(always)]
fn erf(z: f32) -> f32 {
    let a = z.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let poly = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_8 + t * (-1.453_152 + t * 1.061_405_4))));
    (1.0 - poly * exp(-a * a)).copysign(z)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use candle_core::{Device, Var};

    fn grid() -> Vec<f32> {
        (-4000..=4000)
            .map(|i| i as f32 * 0.0025)
            .chain([-30.0, -12.0, 12.0, 30.0])
            .collect()
    }

    #[test]
    fn exp_tanh_erf_match_libm() {
        for x in grid() {
            let e = f64::from(x).exp();
            assert!(((f64::from(exp(x)) - e) / e).abs() < 4e-7, "exp({x})");
            assert!((tanh_f32(x) - x.tanh()).abs() < 4e-7, "tanh({x})");
        }
        // erf against a high-precision reference at a few points (erf(0.5), erf(1), erf(2)).
        for (z, want) in [
            (0.5f32, 0.520_499_877_8),
            (1.0, 0.842_700_792_9),
            (2.0, 0.995_322_265),
        ] {
            assert!((f64::from(erf(z)) - want).abs() < 2e-7, "erf({z})");
            assert!((f64::from(erf(-z)) + want).abs() < 2e-7, "erf(-{z})");
        }
    }

    #[test]
    fn forward_and_backward_match_candles_ops() {
        let x = Tensor::new(grid(), &Device::Cpu).unwrap();
        type Op = fn(&Tensor) -> Result<Tensor>;
        let pairs: [(&str, Op, Op); 3] = [
            ("tanh", tanh, Tensor::tanh),
            ("gelu", gelu_tanh, Tensor::gelu),
            ("gelu_erf", gelu_erf, Tensor::gelu_erf),
        ];
        for (name, ours, theirs) in pairs {
            let d = crate::ops::max_abs_diff(&ours(&x).unwrap(), &theirs(&x).unwrap()).unwrap();
            assert!(d < 2e-5, "{name}");
            // Gradients: the same formula as candle's.
            let v = Var::from_tensor(&x).unwrap();
            let grads = |f: Op| {
                f(v.as_tensor())
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .backward()
                    .unwrap()
            };
            let (g_ours, g_theirs) = (grads(ours), grads(theirs));
            let a = g_ours.get(&v).unwrap();
            let b = g_theirs.get(&v).unwrap();
            let d = crate::ops::max_abs_diff(a, b).unwrap();
            assert!(d < 1e-6, "grad of {name}");
        }
    }
}
