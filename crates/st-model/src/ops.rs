//! Numeric building blocks with two paths: candle's fused kernels (fast, inference only: they have
//! no backward) and the same maths from basic differentiable ops (for training). [`OpsMode`]
//! picks the path; both give the same values to float rounding.

use candle_core::{DType, Result, Tensor, D};

/// Which implementation of softmax / norms the model uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OpsMode {
    /// candle's fused CPU/GPU kernels; no gradients flow through them.
    #[default]
    Fused,
    /// Basic ops only, so `backward()` reaches every weight.
    Differentiable,
}

/// Softmax over the last dimension, computed in f32.
pub fn softmax_last_dim(xs: &Tensor, mode: OpsMode) -> Result<Tensor> {
    let dtype = xs.dtype();
    let xs = xs.to_dtype(DType::F32)?;
    let out = match mode {
        OpsMode::Fused => candle_nn::ops::softmax_last_dim(&xs)?,
        OpsMode::Differentiable => {
            let max = xs.max_keepdim(D::Minus1)?.detach();
            let e = xs.broadcast_sub(&max)?.exp()?;
            let s = e.sum_keepdim(D::Minus1)?;
            e.broadcast_div(&s)?
        }
    };
    out.to_dtype(dtype)
}

/// LayerNorm over the last dimension with weight and bias, computed in f32.
pub fn layer_norm(xs: &Tensor, w: &Tensor, b: &Tensor, eps: f64, mode: OpsMode) -> Result<Tensor> {
    let dtype = xs.dtype();
    let x = xs.to_dtype(DType::F32)?;
    let (w32, b32) = (w.to_dtype(DType::F32)?, b.to_dtype(DType::F32)?);
    let out = match mode {
        OpsMode::Fused => candle_nn::ops::layer_norm(&x.contiguous()?, &w32, &b32, eps as f32)?,
        OpsMode::Differentiable => {
            let mean = x.mean_keepdim(D::Minus1)?;
            let xc = x.broadcast_sub(&mean)?;
            let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
            xc.broadcast_div(&(var + eps)?.sqrt()?)?
                .broadcast_mul(&w32)?
                .broadcast_add(&b32)?
        }
    };
    out.to_dtype(dtype)
}

/// Gemma RMSNorm: `x / rms(x) * (1 + w)`, computed in f32 (the `1 + w` is applied by the caller
/// passing `one_plus_w`).
pub fn rms_norm(xs: &Tensor, one_plus_w: &Tensor, eps: f64, mode: OpsMode) -> Result<Tensor> {
    let dtype = xs.dtype();
    let x = xs.to_dtype(DType::F32)?;
    let w = one_plus_w.to_dtype(DType::F32)?;
    let out = match mode {
        OpsMode::Fused => candle_nn::ops::rms_norm(&x.contiguous()?, &w, eps as f32)?,
        OpsMode::Differentiable => {
            let ms = x.sqr()?.mean_keepdim(D::Minus1)?;
            x.broadcast_div(&(ms + eps)?.sqrt()?)?.broadcast_mul(&w)?
        }
    };
    out.to_dtype(dtype)
}

/// `tanh(x / cap) * cap`.
pub fn soft_cap(xs: &Tensor, cap: f64) -> Result<Tensor> {
    crate::vmath::tanh(&(xs / cap)?)? * cap
}

/// Non-interleaved rotary embedding of `x` [B, H, T, D] with `cos`/`sin` [T, D/2]
/// (rotate-half convention of HF Llama/Gemma), from basic ops.
pub fn rope(x: &Tensor, cos: &Tensor, sin: &Tensor) -> Result<Tensor> {
    let d = x.dim(D::Minus1)?;
    let half = d / 2;
    let x1 = x.narrow(D::Minus1, 0, half)?;
    let x2 = x.narrow(D::Minus1, half, half)?;
    let cos = cos.to_dtype(x.dtype())?;
    let sin = sin.to_dtype(x.dtype())?;
    let r1 = (x1.broadcast_mul(&cos)? - x2.broadcast_mul(&sin)?)?;
    let r2 = (x2.broadcast_mul(&cos)? + x1.broadcast_mul(&sin)?)?;
    Tensor::cat(&[r1, r2], D::Minus1)
}

/// The largest absolute difference between two tensors of one shape, in f32 (for parity checks).
pub fn max_abs_diff(a: &Tensor, b: &Tensor) -> Result<f32> {
    if a.dims() != b.dims() {
        candle_core::bail!(
            "max_abs_diff: shapes {:?} and {:?} differ",
            a.dims(),
            b.dims()
        );
    }
    let d: Vec<f32> = (a.to_dtype(DType::F32)? - b.to_dtype(DType::F32)?)?
        .flatten_all()?
        .to_vec1()?;
    // A NaN anywhere (in either input) is an infinite difference: a comparison built on this
    // must fail on it, where candle's `max` would skip NaNs after the first element.
    Ok(d.iter().fold(0.0f32, |m, v| {
        if v.is_nan() {
            f32::INFINITY
        } else {
            m.max(v.abs())
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        max_abs_diff(a, b).unwrap()
    }

    #[test]
    fn a_nan_anywhere_is_an_infinite_difference() {
        let d = Device::Cpu;
        let a = Tensor::new(&[1.0f32, 2.0, 3.0, 4.0], &d).unwrap();
        for i in 0..4 {
            let mut v = vec![1.0f32, 2.0, 3.0, 4.0];
            v[i] = f32::NAN;
            let b = Tensor::new(v.as_slice(), &d).unwrap();
            assert_eq!(max_diff(&a, &b), f32::INFINITY, "NaN at {i}");
            assert_eq!(max_diff(&b, &a), f32::INFINITY, "NaN at {i}");
        }
        let b = Tensor::new(&[1.0f32, 2.5, 3.0, 3.0], &d).unwrap();
        assert_eq!(max_diff(&a, &b), 1.0);
    }

    #[test]
    fn fused_and_differentiable_paths_agree() {
        let dev = Device::Cpu;
        let x = Tensor::randn(0f32, 2.0, (3, 5, 16), &dev).unwrap();
        let w = Tensor::randn(0f32, 1.0, 16, &dev).unwrap();
        let b = Tensor::randn(0f32, 1.0, 16, &dev).unwrap();
        let f = softmax_last_dim(&x, OpsMode::Fused).unwrap();
        let g = softmax_last_dim(&x, OpsMode::Differentiable).unwrap();
        assert!(max_diff(&f, &g) < 1e-6);
        let f = layer_norm(&x, &w, &b, 1e-6, OpsMode::Fused).unwrap();
        let g = layer_norm(&x, &w, &b, 1e-6, OpsMode::Differentiable).unwrap();
        assert!(max_diff(&f, &g) < 1e-5);
        let f = rms_norm(&x, &w, 1e-6, OpsMode::Fused).unwrap();
        let g = rms_norm(&x, &w, 1e-6, OpsMode::Differentiable).unwrap();
        assert!(max_diff(&f, &g) < 1e-5);
    }

    #[test]
    fn differentiable_path_has_gradients() {
        let dev = Device::Cpu;
        let x = candle_core::Var::randn(0f32, 1.0, (2, 8), &dev).unwrap();
        let w = candle_core::Var::ones(8, DType::F32, &dev).unwrap();
        let b = candle_core::Var::zeros(8, DType::F32, &dev).unwrap();
        let y = layer_norm(
            x.as_tensor(),
            w.as_tensor(),
            b.as_tensor(),
            1e-6,
            OpsMode::Differentiable,
        )
        .unwrap();
        let y = softmax_last_dim(&y, OpsMode::Differentiable).unwrap();
        let loss =
            (y.sqr().unwrap().sum_all().unwrap() + x.as_tensor().sum_all().unwrap()).unwrap();
        let grads = loss.backward().unwrap();
        for v in [&x, &w, &b] {
            let g = grads.get(v.as_tensor()).unwrap();
            let n = g
                .abs()
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(n > 0.0);
        }
    }
}
