//! The `EfficientUpdateFormer` of CoTracker3 (upstream `cotracker.py`: `EfficientUpdateFormer`,
//! `CrossAttnBlock`; `blocks.py`: `Attention`, `AttnBlock`, `Mlp`): time attention along each
//! track, and space attention through virtual tracks (virtual <- points, virtual <-> virtual,
//! points <- virtual), then linear heads for (dx, dy) and (visibility, confidence) logits.

use candle_core::{DType, Module, Result, Tensor, D};
use candle_nn::{Linear, VarBuilder};

/// `nn.Linear` applied to the last dimension of any-rank input (flattened to 2-D first).
pub(crate) fn linear_nd(l: &Linear, x: &Tensor) -> Result<Tensor> {
    let dims = x.dims().to_vec();
    let k = dims[dims.len() - 1];
    let m: usize = dims[..dims.len() - 1].iter().product();
    let y = l.forward(&x.contiguous()?.reshape((m, k))?)?;
    let mut out = dims;
    let last = out.len() - 1;
    out[last] = y.dim(1)?;
    y.reshape(out)
}

/// LayerNorm over the last dimension without affine parameters.
fn norm_plain(x: &Tensor, eps: f32) -> Result<Tensor> {
    let d = x.dim(D::Minus1)?;
    let ones = Tensor::ones(d, DType::F32, x.device())?;
    let zeros = Tensor::zeros(d, DType::F32, x.device())?;
    candle_nn::ops::layer_norm(&x.contiguous()?, &ones, &zeros, eps)
}

/// timm-style `Mlp` with tanh-approximated GELU (`mlp.fc1`, `mlp.fc2`).
#[derive(Clone, Debug)]
struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    fn new(dim: usize, hidden: usize, vb: &VarBuilder) -> Result<Self> {
        Ok(Self {
            fc1: crate::lora::plain_linear(dim, hidden, true, vb.pp("fc1"))?,
            fc2: crate::lora::plain_linear(hidden, dim, true, vb.pp("fc2"))?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        linear_nd(
            &self.fc2,
            &crate::vmath::gelu_tanh(&linear_nd(&self.fc1, x)?)?,
        )
    }
}

/// Multi-head attention with `to_q`, `to_kv` (keys then values) and `to_out`.
#[derive(Clone, Debug)]
struct Attention {
    to_q: Linear,
    to_kv: Linear,
    to_out: Linear,
    heads: usize,
}

impl Attention {
    fn new(dim: usize, heads: usize, vb: &VarBuilder) -> Result<Self> {
        Ok(Self {
            to_q: crate::lora::plain_linear(dim, dim, true, vb.pp("to_q"))?,
            to_kv: crate::lora::plain_linear(dim, 2 * dim, true, vb.pp("to_kv"))?,
            to_out: crate::lora::plain_linear(dim, dim, true, vb.pp("to_out"))?,
            heads,
        })
    }

    /// `x` [B, L1, C] attends to `context` [B, L2, C].
    fn forward(&self, x: &Tensor, context: &Tensor) -> Result<Tensor> {
        let (b, l1, c) = x.dims3()?;
        let l2 = context.dim(1)?;
        let q = linear_nd(&self.to_q, x)?.flatten_all()?.to_vec1::<f32>()?;
        let kv = linear_nd(&self.to_kv, context)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let out = attention(&q, &kv, (b, l1, l2), self.heads, c / self.heads);
        let out = Tensor::from_vec(out, (b, l1, c), x.device())?;
        linear_nd(&self.to_out, &out)
    }
}

/// `softmax(q k^T / sqrt(dh)) v` per batch and head on token-major buffers: `q` [B, L1, H*dh],
/// `kv` [B, L2, 2*H*dh] (keys then values, as `to_kv(...).chunk(2)`); returns [B, L1, H*dh].
/// Plain loops over (batch, head, query): the time attention has ~1000 sequences of T <= 60
/// tokens, where one GEMM call per (sequence, head) would cost more than the arithmetic.
fn attention(
    q: &[f32],
    kv: &[f32],
    (b, l1, l2): (usize, usize, usize),
    heads: usize,
    dh: usize,
) -> Vec<f32> {
    let c = heads * dh;
    let scale = (dh as f32).powf(-0.5);
    let mut out = vec![0f32; b * l1 * c];
    super::fnet::par_rows(&mut out, l1 * c, |bi, ob| {
        let qb = &q[bi * l1 * c..(bi + 1) * l1 * c];
        let kvb = &kv[bi * l2 * 2 * c..(bi + 1) * l2 * 2 * c];
        let mut s = vec![0f32; l2];
        for i in 0..l1 {
            for h in 0..heads {
                let qi = &qb[i * c + h * dh..i * c + (h + 1) * dh];
                let mut m = f32::NEG_INFINITY;
                for (j, sj) in s.iter_mut().enumerate() {
                    let kj = &kvb[j * 2 * c + h * dh..j * 2 * c + (h + 1) * dh];
                    let d: f32 = qi.iter().zip(kj).map(|(a, b)| a * b).sum::<f32>() * scale;
                    *sj = d;
                    m = m.max(d);
                }
                let mut z = 0f32;
                for sj in s.iter_mut() {
                    *sj = (*sj - m).exp();
                    z += *sj;
                }
                let o = &mut ob[i * c + h * dh..i * c + (h + 1) * dh];
                for (j, sj) in s.iter().enumerate() {
                    let w = sj / z;
                    let vj = &kvb[j * 2 * c + c + h * dh..j * 2 * c + c + (h + 1) * dh];
                    for (od, vd) in o.iter_mut().zip(vj) {
                        *od += w * vd;
                    }
                }
            }
        }
    });
    out
}

/// `AttnBlock`: pre-norm self-attention and MLP, both residual.
#[derive(Clone, Debug)]
struct AttnBlock {
    attn: Attention,
    mlp: Mlp,
}

impl AttnBlock {
    fn new(dim: usize, heads: usize, hidden: usize, vb: &VarBuilder) -> Result<Self> {
        Ok(Self {
            attn: Attention::new(dim, heads, &vb.pp("attn"))?,
            mlp: Mlp::new(dim, hidden, &vb.pp("mlp"))?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let n = norm_plain(x, 1e-6)?;
        let x = (x + self.attn.forward(&n, &n)?)?;
        let n = norm_plain(&x, 1e-6)?;
        x + self.mlp.forward(&n)?
    }
}

/// `CrossAttnBlock`: `x` attends to the affine-LayerNorm'ed `context`, then MLP.
#[derive(Clone, Debug)]
struct CrossAttnBlock {
    norm_context: candle_nn::LayerNorm,
    cross_attn: Attention,
    mlp: Mlp,
}

impl CrossAttnBlock {
    fn new(dim: usize, heads: usize, hidden: usize, vb: &VarBuilder) -> Result<Self> {
        Ok(Self {
            norm_context: candle_nn::layer_norm(dim, 1e-5, vb.pp("norm_context"))?,
            cross_attn: Attention::new(dim, heads, &vb.pp("cross_attn"))?,
            mlp: Mlp::new(dim, hidden, &vb.pp("mlp"))?,
        })
    }

    fn forward(&self, x: &Tensor, context: &Tensor) -> Result<Tensor> {
        let ctx = self.norm_context.forward(&context.contiguous()?)?;
        let n = norm_plain(x, 1e-6)?;
        let x = (x + self.cross_attn.forward(&n, &ctx)?)?;
        let n = norm_plain(&x, 1e-6)?;
        x + self.mlp.forward(&n)?
    }
}

/// `EfficientUpdateFormer(space_depth, time_depth, input_dim, hidden_size, output_dim=4,
/// num_virtual_tracks, linear_layer_for_vis_conf=True)` (`updateformer`).
#[derive(Clone, Debug)]
pub struct EfficientUpdateFormer {
    input_transform: Linear,
    flow_head: Linear,
    vis_conf_head: Linear,
    virual_tracks: Tensor,
    time_blocks: Vec<AttnBlock>,
    space_virtual_blocks: Vec<AttnBlock>,
    space_point2virtual_blocks: Vec<CrossAttnBlock>,
    space_virtual2point_blocks: Vec<CrossAttnBlock>,
}

impl EfficientUpdateFormer {
    /// Builds the update transformer from `cfg` (names as upstream, including its `virual_tracks`).
    pub fn new(cfg: &super::CoTrackerConfig, vb: VarBuilder) -> Result<Self> {
        let d = cfg.hidden_size;
        let hidden = d * cfg.mlp_ratio;
        let heads = cfg.num_heads;
        let blocks = |name: &str, n: usize| -> Result<Vec<AttnBlock>> {
            (0..n)
                .map(|i| AttnBlock::new(d, heads, hidden, &vb.pp(name).pp(i.to_string())))
                .collect()
        };
        let cross = |name: &str, n: usize| -> Result<Vec<CrossAttnBlock>> {
            (0..n)
                .map(|i| CrossAttnBlock::new(d, heads, hidden, &vb.pp(name).pp(i.to_string())))
                .collect()
        };
        Ok(Self {
            input_transform: crate::lora::plain_linear(
                cfg.input_dim(),
                d,
                true,
                vb.pp("input_transform"),
            )?,
            flow_head: crate::lora::plain_linear(d, 2, true, vb.pp("flow_head"))?,
            vis_conf_head: crate::lora::plain_linear(d, 2, true, vb.pp("vis_conf_head"))?,
            virual_tracks: vb.get((1, cfg.num_virtual_tracks, 1, d), "virual_tracks")?,
            time_blocks: blocks("time_blocks", cfg.time_depth)?,
            space_virtual_blocks: blocks("space_virtual_blocks", cfg.space_depth)?,
            space_point2virtual_blocks: cross("space_point2virtual_blocks", cfg.space_depth)?,
            space_virtual2point_blocks: cross("space_virtual2point_blocks", cfg.space_depth)?,
        })
    }

    /// Updates [N, T, 4] = (dx, dy, dvis, dconf) of tokens `x` [N, T, input_dim] (one video).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (n, t, _) = x.dims3()?;
        let tokens = linear_nd(&self.input_transform, x)?;
        let d = tokens.dim(2)?;
        let nv = self.virual_tracks.dim(1)?;
        let virt = self
            .virual_tracks
            .reshape((nv, 1, d))?
            .broadcast_as((nv, t, d))?
            .contiguous()?;
        let mut tokens = Tensor::cat(&[tokens, virt], 0)?; // [N+V, T, D]
        let every = self.time_blocks.len() / self.space_virtual_blocks.len().max(1);
        let mut j = 0;
        let (mut t_time, mut t_space) = (0f64, 0f64);
        for (i, tb) in self.time_blocks.iter().enumerate() {
            let c0 = std::time::Instant::now();
            tokens = tb.forward(&tokens)?;
            t_time += c0.elapsed().as_secs_f64();
            let c0 = std::time::Instant::now();
            if j < self.space_virtual_blocks.len() && i % every.max(1) == 0 {
                let space = tokens.transpose(0, 1)?.contiguous()?; // [T, N+V, D]
                let points = space.narrow(1, 0, n)?.contiguous()?;
                let virt = space.narrow(1, n, nv)?.contiguous()?;
                let virt = self.space_virtual2point_blocks[j].forward(&virt, &points)?;
                let virt = self.space_virtual_blocks[j].forward(&virt)?;
                let points = self.space_point2virtual_blocks[j].forward(&points, &virt)?;
                tokens = Tensor::cat(&[points, virt], 1)?
                    .transpose(0, 1)?
                    .contiguous()?;
                j += 1;
            }
            t_space += c0.elapsed().as_secs_f64();
        }
        tracing::debug!(
            time_blocks_s = t_time,
            space_blocks_s = t_space,
            "cotracker3 updateformer"
        );
        let points = tokens.narrow(0, 0, n)?;
        let flow = linear_nd(&self.flow_head, &points)?;
        let vis_conf = linear_nd(&self.vis_conf_head, &points)?;
        Tensor::cat(&[flow, vis_conf], 2)
    }
}
