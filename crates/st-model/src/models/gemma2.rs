//! Gemma2 decoder ("Gemma 2: Improving Open Language Models at a Practical Size", 2024,
//! <https://arxiv.org/abs/2408.00118>), as `transformers`' `Gemma2ForCausalLM` (4.47) with what
//! SpatialVLA needs on top of candle-transformers' version: embeddings as input, an untied
//! `lm_head`, a prefix-LM mask (full attention over the prompt, causal after it), a caller-chosen
//! first position id (SpatialVLA's are 1-based), both soft-caps, GQA, RoPE and a KV cache.
//!
//! Weight names mirror the checkpoint below the `language_model` prefix (`model.embed_tokens`,
//! `model.layers.N.self_attn.q_proj`, `model.norm`, `lm_head`).

use candle_core::{DType, Device, Module, Result, Tensor};
use candle_nn::{Embedding, VarBuilder};

use crate::config::Gemma2Config;
use crate::lora::{self, Linear};
use crate::models::siglip::LinearVisitor;
use crate::ops::{self, OpsMode};

/// Gemma RMSNorm; the stored weight `w` is used as `1 + w` (formed in `forward`, so a trained
/// variable's updates are seen).
#[derive(Debug, Clone)]
pub struct RmsNorm {
    weight: Tensor,
    eps: f64,
    mode: OpsMode,
}

impl RmsNorm {
    /// Loads `weight` of width `dim`.
    pub fn new(dim: usize, eps: f64, mode: OpsMode, vb: VarBuilder) -> Result<Self> {
        let w = vb.get_with_hints(dim, "weight", candle_nn::Init::Const(0.0))?;
        Ok(Self {
            weight: w,
            eps,
            mode,
        })
    }
}

impl Module for RmsNorm {
    fn forward(&self, xs: &Tensor) -> Result<Tensor> {
        ops::rms_norm(xs, &(&self.weight + 1.0)?, self.eps, self.mode)
    }
}

/// Rotary tables: `inv_freq` of `theta^(-2i/d)`.
#[derive(Debug, Clone)]
pub struct RotaryEmbedding {
    inv_freq: Vec<f32>,
}

impl RotaryEmbedding {
    /// Tables for `head_dim` and base `theta` (computed in f32, as HF does).
    #[must_use]
    pub fn new(head_dim: usize, theta: f64) -> Self {
        let inv_freq = (0..head_dim / 2)
            .map(|i| 1.0f32 / (theta as f32).powf((2 * i) as f32 / head_dim as f32))
            .collect();
        Self { inv_freq }
    }

    /// `(cos, sin)`, each [T, head_dim/2], for positions `first..first+t`.
    pub fn cos_sin(&self, first: usize, t: usize, dev: &Device) -> Result<(Tensor, Tensor)> {
        let half = self.inv_freq.len();
        let mut freqs = Vec::with_capacity(t * half);
        for p in first..first + t {
            for &f in &self.inv_freq {
                freqs.push(p as f32 * f);
            }
        }
        let freqs = Tensor::from_vec(freqs, (t, half), dev)?;
        Ok((freqs.cos()?, freqs.sin()?))
    }
}

/// The per-layer key/value cache of one decoding run.
#[derive(Debug, Clone, Default)]
pub struct KvCache {
    layers: Vec<Option<(Tensor, Tensor)>>,
}

impl KvCache {
    /// An empty cache for `n_layers` layers.
    #[must_use]
    pub fn new(n_layers: usize) -> Self {
        Self {
            layers: vec![None; n_layers],
        }
    }

    /// Number of cached positions.
    pub fn len(&self) -> usize {
        self.layers
            .first()
            .and_then(|l| l.as_ref())
            .and_then(|(k, _)| k.dim(2).ok())
            .unwrap_or(0)
    }

    /// Whether nothing is cached yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Attention geometry of one call: where the new tokens sit and what they may see.
#[derive(Debug, Clone)]
pub struct AttentionSpec {
    /// Additive mask [B, 1, T, S] (0 or a large negative), or `None` for no masking.
    pub mask: Option<Tensor>,
    /// Additive mask of the sliding-window layers when it differs (only past the window).
    pub sliding_mask: Option<Tensor>,
    /// RoPE cos [T, D/2].
    pub cos: Tensor,
    /// RoPE sin [T, D/2].
    pub sin: Tensor,
}

/// Gemma2 self-attention with GQA, RoPE and the score soft-cap.
#[derive(Debug, Clone)]
pub struct Attention {
    q_proj: Linear,
    k_proj: Linear,
    v_proj: Linear,
    o_proj: Linear,
    heads: usize,
    kv_heads: usize,
    head_dim: usize,
    scaling: f64,
    softcap: Option<f64>,
    mode: OpsMode,
}

impl Attention {
    /// Loads `q_proj`, `k_proj`, `v_proj`, `o_proj`.
    pub fn new(cfg: &Gemma2Config, mode: OpsMode, vb: VarBuilder) -> Result<Self> {
        let (h, hd) = (cfg.hidden_size, cfg.head_dim);
        let (nh, nkv) = (cfg.num_attention_heads, cfg.num_key_value_heads);
        let b = cfg.attention_bias;
        Ok(Self {
            q_proj: lora::linear_b(h, nh * hd, b, vb.pp("q_proj"))?,
            k_proj: lora::linear_b(h, nkv * hd, b, vb.pp("k_proj"))?,
            v_proj: lora::linear_b(h, nkv * hd, b, vb.pp("v_proj"))?,
            o_proj: lora::linear_b(nh * hd, h, b, vb.pp("o_proj"))?,
            heads: nh,
            kv_heads: nkv,
            head_dim: hd,
            scaling: cfg.query_pre_attn_scalar.powf(-0.5),
            softcap: cfg.attn_logit_softcapping,
            mode,
        })
    }

    /// Visits `q_proj`, `k_proj`, `v_proj`, `o_proj` with their full names.
    pub fn for_each_linear(&mut self, prefix: &str, f: &mut LinearVisitor<'_>) -> Result<()> {
        f(&format!("{prefix}.q_proj"), &mut self.q_proj)?;
        f(&format!("{prefix}.k_proj"), &mut self.k_proj)?;
        f(&format!("{prefix}.v_proj"), &mut self.v_proj)?;
        f(&format!("{prefix}.o_proj"), &mut self.o_proj)
    }

    /// [B, T, hidden] -> [B, T, hidden], appending this call's keys/values to `cache`.
    pub fn forward(
        &self,
        xs: &Tensor,
        spec: &AttentionSpec,
        mask: Option<&Tensor>,
        cache: &mut Option<(Tensor, Tensor)>,
    ) -> Result<Tensor> {
        let (b, t, _) = xs.dims3()?;
        let hd = self.head_dim;
        let q = self
            .q_proj
            .forward(xs)?
            .reshape((b, t, self.heads, hd))?
            .transpose(1, 2)?;
        let k = self
            .k_proj
            .forward(xs)?
            .reshape((b, t, self.kv_heads, hd))?
            .transpose(1, 2)?;
        let v = self
            .v_proj
            .forward(xs)?
            .reshape((b, t, self.kv_heads, hd))?
            .transpose(1, 2)?
            .contiguous()?;
        let q = ops::rope(&q.contiguous()?, &spec.cos, &spec.sin)?;
        let k = ops::rope(&k.contiguous()?, &spec.cos, &spec.sin)?;
        let (k, v) = match cache.take() {
            Some((pk, pv)) => (Tensor::cat(&[&pk, &k], 2)?, Tensor::cat(&[&pv, &v], 2)?),
            None => (k, v),
        };
        *cache = Some((k.clone(), v.clone()));
        let s = k.dim(2)?;
        let rep = self.heads / self.kv_heads;
        // Grouped queries: [B, kv, rep*T, D] against [B, kv, S, D], no copy of K/V.
        // The scaling (and the soft-cap's 1 / cap) applied to the queries, not to the larger
        // logits: `tanh((q k^T) * scaling / cap) * cap`, one pass over the logits fewer (two
        // with a soft-cap), equal to float rounding.
        let q_scale = self.scaling / self.softcap.unwrap_or(1.0);
        let qg = (q * q_scale)?.reshape((b, self.kv_heads, rep * t, hd))?;
        let att = qg.matmul(&k.t()?)?;
        let att = match self.softcap {
            Some(cap) => (crate::vmath::tanh(&att)? * cap)?,
            None => att,
        };
        let att = att.reshape((b, self.heads, t, s))?;
        let att = match mask {
            Some(m) => att.broadcast_add(&m.to_dtype(att.dtype())?)?,
            None => att,
        };
        let att = ops::softmax_last_dim(&att, self.mode)?;
        let att = att.reshape((b, self.kv_heads, rep * t, s))?;
        let out = att
            .matmul(&v)?
            .reshape((b, self.heads, t, hd))?
            .transpose(1, 2)?
            .reshape((b, t, self.heads * hd))?;
        self.o_proj.forward(&out)
    }
}

/// Gated MLP: `down(gelu_tanh(gate(x)) * up(x))`.
#[derive(Debug, Clone)]
pub struct Mlp {
    gate_proj: Linear,
    up_proj: Linear,
    down_proj: Linear,
}

impl Mlp {
    /// Loads `gate_proj`, `up_proj`, `down_proj`.
    pub fn new(cfg: &Gemma2Config, vb: VarBuilder) -> Result<Self> {
        let (h, i) = (cfg.hidden_size, cfg.intermediate_size);
        Ok(Self {
            gate_proj: lora::linear_no_bias(h, i, vb.pp("gate_proj"))?,
            up_proj: lora::linear_no_bias(h, i, vb.pp("up_proj"))?,
            down_proj: lora::linear_no_bias(i, h, vb.pp("down_proj"))?,
        })
    }

    /// Visits `gate_proj`, `up_proj`, `down_proj` with their full names.
    pub fn for_each_linear(&mut self, prefix: &str, f: &mut LinearVisitor<'_>) -> Result<()> {
        f(&format!("{prefix}.gate_proj"), &mut self.gate_proj)?;
        f(&format!("{prefix}.up_proj"), &mut self.up_proj)?;
        f(&format!("{prefix}.down_proj"), &mut self.down_proj)
    }
}

impl Module for Mlp {
    fn forward(&self, xs: &Tensor) -> Result<Tensor> {
        let g = crate::vmath::gelu_tanh(&self.gate_proj.forward(xs)?)?;
        self.down_proj.forward(&(g * self.up_proj.forward(xs)?)?)
    }
}

/// One decoder layer with Gemma2's four norms.
#[derive(Debug, Clone)]
pub struct DecoderLayer {
    input_layernorm: RmsNorm,
    self_attn: Attention,
    post_attention_layernorm: RmsNorm,
    pre_feedforward_layernorm: RmsNorm,
    mlp: Mlp,
    post_feedforward_layernorm: RmsNorm,
    sliding: bool,
}

impl DecoderLayer {
    /// Loads `model.layers.{idx}`.
    pub fn new(cfg: &Gemma2Config, idx: usize, mode: OpsMode, vb: VarBuilder) -> Result<Self> {
        let (h, eps) = (cfg.hidden_size, cfg.rms_norm_eps);
        Ok(Self {
            input_layernorm: RmsNorm::new(h, eps, mode, vb.pp("input_layernorm"))?,
            self_attn: Attention::new(cfg, mode, vb.pp("self_attn"))?,
            post_attention_layernorm: RmsNorm::new(
                h,
                eps,
                mode,
                vb.pp("post_attention_layernorm"),
            )?,
            pre_feedforward_layernorm: RmsNorm::new(
                h,
                eps,
                mode,
                vb.pp("pre_feedforward_layernorm"),
            )?,
            mlp: Mlp::new(cfg, vb.pp("mlp"))?,
            post_feedforward_layernorm: RmsNorm::new(
                h,
                eps,
                mode,
                vb.pp("post_feedforward_layernorm"),
            )?,
            sliding: idx.is_multiple_of(2),
        })
    }

    /// Visits the layer's linear layers (`self_attn.*`, `mlp.*`).
    pub fn for_each_linear(&mut self, prefix: &str, f: &mut LinearVisitor<'_>) -> Result<()> {
        self.self_attn
            .for_each_linear(&format!("{prefix}.self_attn"), f)?;
        self.mlp.for_each_linear(&format!("{prefix}.mlp"), f)
    }

    /// [B, T, hidden] -> [B, T, hidden].
    pub fn forward(
        &self,
        xs: &Tensor,
        spec: &AttentionSpec,
        cache: &mut Option<(Tensor, Tensor)>,
    ) -> Result<Tensor> {
        let mask = if self.sliding && spec.sliding_mask.is_some() {
            spec.sliding_mask.as_ref()
        } else {
            spec.mask.as_ref()
        };
        let a = self
            .self_attn
            .forward(&self.input_layernorm.forward(xs)?, spec, mask, cache)?;
        let h = (xs + self.post_attention_layernorm.forward(&a)?)?;
        let m = self
            .mlp
            .forward(&self.pre_feedforward_layernorm.forward(&h)?)?;
        &h + self.post_feedforward_layernorm.forward(&m)?
    }
}

/// What the new tokens of one call may attend to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MaskKind {
    /// Plain causal attention (Gemma2ForCausalLM).
    Causal,
    /// Prefix-LM: every position `< prefix_len` sees the whole prefix; later ones are causal.
    PrefixLm {
        /// Length of the bidirectional prefix.
        prefix_len: usize,
    },
}

/// Gemma2 for causal LM: `model` (embeddings, layers, final norm) and `lm_head`.
#[derive(Debug, Clone)]
pub struct Gemma2 {
    embed_tokens: Embedding,
    layers: Vec<DecoderLayer>,
    norm: RmsNorm,
    lm_head: Linear,
    rotary: RotaryEmbedding,
    cfg: Gemma2Config,
}

impl Gemma2 {
    /// Loads a `Gemma2ForCausalLM` subtree; with `tie_word_embeddings` and no `lm_head.weight`,
    /// the head reuses `embed_tokens`.
    pub fn new(cfg: &Gemma2Config, mode: OpsMode, vb: VarBuilder) -> Result<Self> {
        let vm = vb.pp("model");
        let embed_tokens =
            candle_nn::embedding(cfg.vocab_size, cfg.hidden_size, vm.pp("embed_tokens"))?;
        let vl = vm.pp("layers");
        let layers = (0..cfg.num_hidden_layers)
            .map(|i| DecoderLayer::new(cfg, i, mode, vl.pp(i)))
            .collect::<Result<Vec<_>>>()?;
        let norm = RmsNorm::new(cfg.hidden_size, cfg.rms_norm_eps, mode, vm.pp("norm"))?;
        let head_vb = vb.pp("lm_head");
        let lm_head = if cfg.tie_word_embeddings && !head_vb.contains_tensor("weight") {
            Linear::Plain(candle_nn::Linear::new(
                embed_tokens.embeddings().clone(),
                None,
            ))
        } else {
            lora::linear_no_bias(cfg.hidden_size, cfg.vocab_size, head_vb)?
        };
        Ok(Self {
            embed_tokens,
            layers,
            norm,
            lm_head,
            rotary: RotaryEmbedding::new(cfg.head_dim, cfg.rope_theta),
            cfg: cfg.clone(),
        })
    }

    /// Visits every linear layer (`model.layers.N.*`, then `lm_head`) with its full name below
    /// `prefix`.
    pub fn for_each_linear(&mut self, prefix: &str, f: &mut LinearVisitor<'_>) -> Result<()> {
        for (i, l) in self.layers.iter_mut().enumerate() {
            l.for_each_linear(&format!("{prefix}.model.layers.{i}"), f)?;
        }
        f(&format!("{prefix}.lm_head"), &mut self.lm_head)
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &Gemma2Config {
        &self.cfg
    }

    /// Token embeddings (unscaled) of `ids` [B, T].
    pub fn embed(&self, ids: &Tensor) -> Result<Tensor> {
        self.embed_tokens.forward(ids)
    }

    /// A fresh KV cache.
    #[must_use]
    pub fn new_cache(&self) -> KvCache {
        KvCache::new(self.layers.len())
    }

    /// Runs the decoder on input embeddings [B, T, hidden] (scaled by sqrt(hidden) inside, as
    /// Gemma2Model does) and returns the final-normed hidden states [B, T, hidden].
    ///
    /// `first_position` is the position id of the first new token (cache length, plus 1 for
    /// SpatialVLA); `key_padding` [B, S] (1 keep, 0 pad) covers cached plus new positions.
    pub fn forward_embeds(
        &self,
        embeds: &Tensor,
        first_position: usize,
        mask_kind: MaskKind,
        key_padding: Option<&Tensor>,
        cache: &mut KvCache,
    ) -> Result<Tensor> {
        let (b, t, _) = embeds.dims3()?;
        let past = cache.len();
        let dev = embeds.device();
        let normalizer = (self.cfg.hidden_size as f64).sqrt() as f32;
        let mut xs = (embeds * f64::from(normalizer))?;
        let (cos, sin) = self.rotary.cos_sin(first_position, t, dev)?;
        let window = self.cfg.sliding_window;
        let mask = build_mask(b, t, past, mask_kind, key_padding, None, dev)?;
        let sliding_mask = if past + t > window {
            build_mask(b, t, past, mask_kind, key_padding, Some(window), dev)?
        } else {
            None
        };
        let spec = AttentionSpec {
            mask,
            sliding_mask,
            cos,
            sin,
        };
        if cache.layers.len() != self.layers.len() {
            *cache = self.new_cache();
        }
        for (layer, c) in self.layers.iter().zip(cache.layers.iter_mut()) {
            xs = layer.forward(&xs, &spec, c)?;
        }
        self.norm.forward(&xs)
    }

    /// Final logits (soft-capped) of hidden states [B, T, hidden] -> [B, T, vocab].
    pub fn logits(&self, hidden: &Tensor) -> Result<Tensor> {
        let l = self.lm_head.forward(hidden)?;
        match self.cfg.final_logit_softcapping {
            Some(cap) => ops::soft_cap(&l, cap),
            None => Ok(l),
        }
    }

    /// Runs one decoder layer with no mask (for benchmarks of real-size layers).
    pub fn forward_layer(&self, i: usize, xs: &Tensor) -> Result<Tensor> {
        let (_, t, _) = xs.dims3()?;
        let (cos, sin) = self.rotary.cos_sin(0, t, xs.device())?;
        let spec = AttentionSpec {
            mask: None,
            sliding_mask: None,
            cos,
            sin,
        };
        match self.layers.get(i) {
            Some(l) => l.forward(xs, &spec, &mut None),
            None => candle_core::bail!("no text layer {i}"),
        }
    }
}

/// Large negative used for masked scores (HF adds the dtype minimum; any value this low gives
/// exactly zero weight after the soft-capped scores).
const MASKED: f32 = -1.0e30;

fn build_mask(
    b: usize,
    t: usize,
    past: usize,
    kind: MaskKind,
    key_padding: Option<&Tensor>,
    window: Option<usize>,
    dev: &Device,
) -> Result<Option<Tensor>> {
    let s = past + t;
    let mut m = vec![0f32; t * s];
    let mut any = false;
    for i in 0..t {
        let qi = past + i;
        for j in 0..s {
            let visible = match kind {
                MaskKind::Causal => j <= qi,
                MaskKind::PrefixLm { prefix_len } => j <= qi || (j < prefix_len && qi < prefix_len),
            };
            let in_window = window.is_none_or(|w| qi < j + w);
            if !(visible && in_window) {
                m[i * s + j] = MASKED;
                any = true;
            }
        }
    }
    let base = Tensor::from_vec(m, (1, 1, t, s), dev)?;
    match key_padding {
        None if !any => Ok(None),
        None => Ok(Some(base)),
        Some(pad) => {
            let (pb, ps) = pad.dims2()?;
            if pb != b || ps != s {
                candle_core::bail!(
                    "attention_mask: expected [{b}, {s}] (cached + new positions), got [{pb}, {ps}]"
                );
            }
            let keep = pad.to_dtype(DType::F32)?.reshape((b, 1, 1, s))?;
            // keep 1 -> 0, keep 0 -> MASKED.
            let pad_term = ((keep - 1.0)? * (-f64::from(MASKED)))?;
            Ok(Some(base.broadcast_add(&pad_term)?.clamp(MASKED, 0f32)?))
        }
    }
}
