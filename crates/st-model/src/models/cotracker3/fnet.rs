//! The feature CNN of CoTracker3 (upstream `blocks.py`: `BasicEncoder`, `ResidualBlock`):
//! a stride-4 residual encoder with instance norms without affine parameters, whose four stages
//! are resized (bilinear, `align_corners=True`) to H/4 x W/4, concatenated and projected to
//! `latent_dim` channels.

use candle_core::{Module, Result, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, VarBuilder};

/// `nn.InstanceNorm2d` (no affine, no running stats, eps 1e-5) on [B, C, H, W].
pub(crate) fn instance_norm(x: &Tensor) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    let flat = x.reshape((b, c, h * w))?;
    let mean = flat.mean_keepdim(2)?;
    let centred = flat.broadcast_sub(&mean)?;
    let var = centred.sqr()?.mean_keepdim(2)?;
    let out = centred.broadcast_div(&(var + 1e-5)?.sqrt()?)?;
    out.reshape((b, c, h, w))
}

/// The 1-D interpolation matrix [out, inp] of bilinear resizing with `align_corners=True`.
pub(crate) fn interp_matrix_align_corners(inp: usize, out: usize) -> Vec<f32> {
    let mut m = vec![0f32; out * inp];
    let scale = if out > 1 {
        (inp as f32 - 1.0) / (out as f32 - 1.0)
    } else {
        0.0
    };
    for o in 0..out {
        let src = scale * o as f32;
        let i0 = (src.floor() as usize).min(inp - 1);
        let i1 = (i0 + 1).min(inp - 1);
        let l1 = src - i0 as f32;
        m[o * inp + i0] += 1.0 - l1;
        m[o * inp + i1] += l1;
    }
    m
}

/// Bilinear resize with `align_corners=True` of [B, C, H, W] to [B, C, oh, ow], as
/// `F.interpolate(x, (oh, ow), mode="bilinear", align_corners=True)`.
pub fn resize_bilinear_align_corners(x: &Tensor, oh: usize, ow: usize) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    if (h, w) == (oh, ow) {
        return Ok(x.clone());
    }
    let dev = x.device();
    let rx = Tensor::from_vec(interp_matrix_align_corners(w, ow), (ow, w), dev)?;
    let ry = Tensor::from_vec(interp_matrix_align_corners(h, oh), (oh, h), dev)?;
    let xs = x.contiguous()?.reshape((b * c * h, w))?.matmul(&rx.t()?)?;
    let xs = xs.reshape((b * c, h, ow))?;
    let ys = ry.broadcast_left(b * c)?.matmul(&xs)?;
    ys.reshape((b, c, oh, ow))
}

fn conv(
    vb: &VarBuilder,
    name: &str,
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    padding: usize,
) -> Result<Conv2d> {
    let cfg = Conv2dConfig {
        padding,
        stride,
        dilation: 1,
        groups: 1,
        cudnn_fwd_algo: None,
    };
    candle_nn::conv2d(cin, cout, k, cfg, vb.pp(name))
}

/// `ResidualBlock` with instance norms (`fnet.layerK.{0,1}`).
#[derive(Clone, Debug)]
struct ResidualBlock {
    conv1: Conv2d,
    conv2: Conv2d,
    downsample: Option<Conv2d>,
}

impl ResidualBlock {
    fn new(cin: usize, cout: usize, stride: usize, vb: &VarBuilder) -> Result<Self> {
        let conv1 = conv(vb, "conv1", cin, cout, 3, stride, 1)?;
        let conv2 = conv(vb, "conv2", cout, cout, 3, 1, 1)?;
        let downsample = if stride == 1 {
            None
        } else {
            Some(conv(vb, "downsample.0", cin, cout, 1, stride, 0)?)
        };
        Ok(Self {
            conv1,
            conv2,
            downsample,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = instance_norm(&self.conv1.forward(x)?)?.relu()?;
        let y = instance_norm(&self.conv2.forward(&y)?)?.relu()?;
        let x = match &self.downsample {
            Some(d) => instance_norm(&d.forward(x)?)?,
            None => x.clone(),
        };
        (x + y)?.relu()
    }
}

/// `BasicEncoder(input_dim=3, output_dim=latent_dim, stride=4)` (`fnet`).
#[derive(Clone, Debug)]
pub struct BasicEncoder {
    conv1: Conv2d,
    layers: Vec<[ResidualBlock; 2]>,
    conv2: Conv2d,
    conv3: Conv2d,
    stride: usize,
}

impl BasicEncoder {
    /// Builds the encoder for `latent_dim` output channels at `stride` (upstream: 128, 4).
    pub fn new(latent_dim: usize, stride: usize, vb: VarBuilder) -> Result<Self> {
        let half = latent_dim / 2;
        let conv1 = conv(&vb, "conv1", 3, half, 7, 2, 3)?;
        let dims = [
            (half, 1),
            (latent_dim / 4 * 3, 2),
            (latent_dim, 2),
            (latent_dim, 2),
        ];
        let mut layers = Vec::with_capacity(4);
        let mut cin = half;
        for (k, (dim, s)) in dims.iter().enumerate() {
            let lvb = vb.pp(format!("layer{}", k + 1));
            let b0 = ResidualBlock::new(cin, *dim, *s, &lvb.pp("0"))?;
            let b1 = ResidualBlock::new(*dim, *dim, 1, &lvb.pp("1"))?;
            layers.push([b0, b1]);
            cin = *dim;
        }
        let cat = half + latent_dim / 4 * 3 + 2 * latent_dim;
        let conv2 = conv(&vb, "conv2", cat, latent_dim * 2, 3, 1, 1)?;
        let conv3 = conv(&vb, "conv3", latent_dim * 2, latent_dim, 1, 1, 0)?;
        Ok(Self {
            conv1,
            layers,
            conv2,
            conv3,
            stride,
        })
    }

    /// Features [B, latent_dim, H/stride, W/stride] of images [B, 3, H, W] scaled to [-1, 1].
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (_, _, h, w) = x.dims4()?;
        let (oh, ow) = (h / self.stride, w / self.stride);
        let mut x = instance_norm(&self.conv1.forward(x)?)?.relu()?;
        let mut stages = Vec::with_capacity(self.layers.len());
        for [b0, b1] in &self.layers {
            x = b1.forward(&b0.forward(&x)?)?;
            stages.push(resize_bilinear_align_corners(&x, oh, ow)?);
        }
        let x = Tensor::cat(&stages, 1)?;
        let x = instance_norm(&self.conv2.forward(&x)?)?.relu()?;
        self.conv3.forward(&x)
    }
}
