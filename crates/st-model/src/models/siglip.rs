//! SigLIP vision tower ("Sigmoid Loss for Language Image Pre-Training", Zhai et al. 2023,
//! <https://arxiv.org/abs/2303.15343>), as `transformers`' `SiglipVisionModel` without the pooling
//! head: patch embedding, learned positions, pre-norm encoder, post-layernorm.
//!
//! Weight names mirror the checkpoint below the `vision_model` prefix
//! (`embeddings.patch_embedding`, `encoder.layers.N.self_attn.q_proj`, `post_layernorm`, ...).

use candle_core::{Module, Result, Tensor, D};
use candle_nn::VarBuilder;

use crate::config::SiglipVisionConfig;
use crate::lora::{self, Linear};
use crate::ops::{self, OpsMode};

/// LayerNorm with weight and bias, on the chosen ops path.
#[derive(Debug, Clone)]
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
    eps: f64,
    mode: OpsMode,
}

impl LayerNorm {
    /// Loads `weight` and `bias` of width `dim`.
    pub fn new(dim: usize, eps: f64, mode: OpsMode, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            weight: vb.get_with_hints(dim, "weight", candle_nn::Init::Const(1.0))?,
            bias: vb.get_with_hints(dim, "bias", candle_nn::Init::Const(0.0))?,
            eps,
            mode,
        })
    }
}

impl Module for LayerNorm {
    fn forward(&self, xs: &Tensor) -> Result<Tensor> {
        ops::layer_norm(xs, &self.weight, &self.bias, self.eps, self.mode)
    }
}

/// Patch embedding (a stride-`patch` convolution, computed as one matmul) plus learned positions.
#[derive(Debug, Clone)]
pub struct VisionEmbeddings {
    /// Conv weight [hidden, 3, p, p] (flattened in `forward`, so a trained variable's updates
    /// are seen).
    patch_w: Tensor,
    patch_b: Tensor,
    position_embedding: Tensor,
    patch: usize,
    channels: usize,
    per_side: usize,
}

impl VisionEmbeddings {
    /// Loads `patch_embedding.{weight,bias}` and `position_embedding.weight`.
    pub fn new(cfg: &SiglipVisionConfig, vb: VarBuilder) -> Result<Self> {
        let (h, c, p) = (cfg.hidden_size, cfg.num_channels, cfg.patch_size);
        let pe = vb.pp("patch_embedding");
        let w = pe.get((h, c, p, p), "weight")?;
        let patch_b = pe.get(h, "bias")?;
        let position_embedding = vb
            .pp("position_embedding")
            .get((cfg.num_patches(), h), "weight")?;
        Ok(Self {
            patch_w: w,
            patch_b,
            position_embedding,
            patch: p,
            channels: c,
            per_side: cfg.patches_per_side(),
        })
    }

    /// `pixel_values` [B, C, H, W] already normalised to [-1, 1] -> [B, N, hidden].
    pub fn forward(&self, pixel_values: &Tensor) -> Result<Tensor> {
        let (b, c, hh, ww) = pixel_values.dims4()?;
        let (p, s) = (self.patch, self.per_side);
        if c != self.channels || hh != p * s || ww != p * s {
            candle_core::bail!(
                "pixel_values: expected [B, {}, {}, {}], got [{b}, {c}, {hh}, {ww}]",
                self.channels,
                p * s,
                p * s
            );
        }
        let x = pixel_values
            .reshape((b, c, s, p, s, p))?
            .permute((0, 2, 4, 1, 3, 5))?
            .contiguous()?
            .reshape((b * s * s, c * p * p))?;
        let w = self
            .patch_w
            .reshape((self.patch_w.dim(0)?, c * p * p))?
            .t()?
            .contiguous()?;
        let x = x.matmul(&w.to_dtype(x.dtype())?)?;
        let x = x.broadcast_add(&self.patch_b)?.reshape((b, s * s, ()))?;
        x.broadcast_add(&self.position_embedding)
    }
}

/// Multi-head self-attention with biases (`self_attn`).
#[derive(Debug, Clone)]
pub struct Attention {
    q_proj: Linear,
    k_proj: Linear,
    v_proj: Linear,
    out_proj: Linear,
    heads: usize,
    head_dim: usize,
    mode: OpsMode,
}

impl Attention {
    /// Loads `q_proj`, `k_proj`, `v_proj`, `out_proj`.
    pub fn new(cfg: &SiglipVisionConfig, mode: OpsMode, vb: VarBuilder) -> Result<Self> {
        let h = cfg.hidden_size;
        Ok(Self {
            q_proj: lora::linear(h, h, vb.pp("q_proj"))?,
            k_proj: lora::linear(h, h, vb.pp("k_proj"))?,
            v_proj: lora::linear(h, h, vb.pp("v_proj"))?,
            out_proj: lora::linear(h, h, vb.pp("out_proj"))?,
            heads: cfg.num_attention_heads,
            head_dim: h / cfg.num_attention_heads,
            mode,
        })
    }

    /// Visits `q_proj`, `k_proj`, `v_proj`, `out_proj` with their full names.
    pub fn for_each_linear(&mut self, prefix: &str, f: &mut LinearVisitor<'_>) -> Result<()> {
        f(&format!("{prefix}.q_proj"), &mut self.q_proj)?;
        f(&format!("{prefix}.k_proj"), &mut self.k_proj)?;
        f(&format!("{prefix}.v_proj"), &mut self.v_proj)?;
        f(&format!("{prefix}.out_proj"), &mut self.out_proj)
    }

    /// [B, N, hidden] -> [B, N, hidden], full attention.
    pub fn forward(&self, xs: &Tensor) -> Result<Tensor> {
        let (b, n, _) = xs.dims3()?;
        let split = |t: Tensor| -> Result<Tensor> {
            t.reshape((b, n, self.heads, self.head_dim))?
                .transpose(1, 2)?
                .contiguous()
        };
        let q = split(self.q_proj.forward(xs)?)?;
        let k = split(self.k_proj.forward(xs)?)?;
        let v = split(self.v_proj.forward(xs)?)?;
        // Scaled queries rather than scaled logits (a smaller tensor; equal to float rounding).
        let q = (q * (self.head_dim as f64).powf(-0.5))?;
        let att = q.matmul(&k.t()?)?;
        let att = ops::softmax_last_dim(&att, self.mode)?;
        let out = att.matmul(&v)?.transpose(1, 2)?.reshape((b, n, ()))?;
        self.out_proj.forward(&out)
    }
}

/// The MLP `fc2(gelu_tanh(fc1(x)))`.
#[derive(Debug, Clone)]
pub struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    /// Loads `fc1` and `fc2`.
    pub fn new(cfg: &SiglipVisionConfig, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            fc1: lora::linear(cfg.hidden_size, cfg.intermediate_size, vb.pp("fc1"))?,
            fc2: lora::linear(cfg.intermediate_size, cfg.hidden_size, vb.pp("fc2"))?,
        })
    }

    /// Visits `fc1` and `fc2` with their full names.
    pub fn for_each_linear(&mut self, prefix: &str, f: &mut LinearVisitor<'_>) -> Result<()> {
        f(&format!("{prefix}.fc1"), &mut self.fc1)?;
        f(&format!("{prefix}.fc2"), &mut self.fc2)
    }
}

impl Module for Mlp {
    fn forward(&self, xs: &Tensor) -> Result<Tensor> {
        self.fc2
            .forward(&crate::vmath::gelu_tanh(&self.fc1.forward(xs)?)?)
    }
}

/// One pre-norm encoder layer.
#[derive(Debug, Clone)]
pub struct EncoderLayer {
    layer_norm1: LayerNorm,
    self_attn: Attention,
    layer_norm2: LayerNorm,
    mlp: Mlp,
}

impl EncoderLayer {
    /// Loads one `encoder.layers.N`.
    pub fn new(cfg: &SiglipVisionConfig, mode: OpsMode, vb: VarBuilder) -> Result<Self> {
        let (h, eps) = (cfg.hidden_size, cfg.layer_norm_eps);
        Ok(Self {
            layer_norm1: LayerNorm::new(h, eps, mode, vb.pp("layer_norm1"))?,
            self_attn: Attention::new(cfg, mode, vb.pp("self_attn"))?,
            layer_norm2: LayerNorm::new(h, eps, mode, vb.pp("layer_norm2"))?,
            mlp: Mlp::new(cfg, vb.pp("mlp"))?,
        })
    }

    /// Visits the layer's linear layers (`self_attn.*`, `mlp.*`).
    pub fn for_each_linear(&mut self, prefix: &str, f: &mut LinearVisitor<'_>) -> Result<()> {
        self.self_attn
            .for_each_linear(&format!("{prefix}.self_attn"), f)?;
        self.mlp.for_each_linear(&format!("{prefix}.mlp"), f)
    }

    /// [B, N, hidden] -> [B, N, hidden].
    pub fn forward(&self, xs: &Tensor) -> Result<Tensor> {
        let h = (xs + self.self_attn.forward(&self.layer_norm1.forward(xs)?)?)?;
        &h + self.mlp.forward(&self.layer_norm2.forward(&h)?)?
    }
}

/// The SigLIP vision transformer (`vision_model`): embeddings, encoder, post-layernorm.
#[derive(Debug, Clone)]
pub struct VisionModel {
    embeddings: VisionEmbeddings,
    layers: Vec<EncoderLayer>,
    post_layernorm: LayerNorm,
}

impl VisionModel {
    /// Loads a `vision_model` subtree.
    pub fn new(cfg: &SiglipVisionConfig, mode: OpsMode, vb: VarBuilder) -> Result<Self> {
        let embeddings = VisionEmbeddings::new(cfg, vb.pp("embeddings"))?;
        let vl = vb.pp("encoder").pp("layers");
        let layers = (0..cfg.num_hidden_layers)
            .map(|i| EncoderLayer::new(cfg, mode, vl.pp(i)))
            .collect::<Result<Vec<_>>>()?;
        let post_layernorm = LayerNorm::new(
            cfg.hidden_size,
            cfg.layer_norm_eps,
            mode,
            vb.pp("post_layernorm"),
        )?;
        Ok(Self {
            embeddings,
            layers,
            post_layernorm,
        })
    }

    /// Visits every linear layer (`encoder.layers.N.*`) with its full name below `prefix`.
    pub fn for_each_linear(&mut self, prefix: &str, f: &mut LinearVisitor<'_>) -> Result<()> {
        for (i, l) in self.layers.iter_mut().enumerate() {
            l.for_each_linear(&format!("{prefix}.encoder.layers.{i}"), f)?;
        }
        Ok(())
    }

    /// Normalised pixels [B, C, H, W] in [-1, 1] -> last hidden state [B, N, hidden].
    pub fn forward(&self, pixel_values: &Tensor) -> Result<Tensor> {
        let mut xs = self.embeddings.forward(pixel_values)?;
        for layer in &self.layers {
            xs = layer.forward(&xs)?;
        }
        self.post_layernorm.forward(&xs)
    }

    /// Runs one encoder layer (for benchmarks of real-size layers).
    pub fn forward_layer(&self, i: usize, xs: &Tensor) -> Result<Tensor> {
        match self.layers.get(i) {
            Some(l) => l.forward(xs),
            None => candle_core::bail!("no vision layer {i}"),
        }
    }
}

/// A callback over linear layers: `(full module name, layer)`.
pub type LinearVisitor<'a> = dyn FnMut(&str, &mut Linear) -> Result<()> + 'a;

/// `(x - 0.5) / 0.5`: the normalisation SpatialVLA applies to [0, 1] pixels before SigLIP.
pub fn normalize_pixels(pixels01: &Tensor) -> Result<Tensor> {
    (pixels01 - 0.5)? / 0.5
}

/// Checks that a tensor's last dimension is `dim`.
pub fn check_last_dim(xs: &Tensor, dim: usize) -> Result<()> {
    let got = xs.dim(D::Minus1)?;
    if got != dim {
        candle_core::bail!("expected last dimension {dim}, got {got}");
    }
    Ok(())
}
