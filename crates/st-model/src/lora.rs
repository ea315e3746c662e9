//! LoRA ("LoRA: Low-Rank Adaptation of Large Language Models", Hu et al. 2021,
//! <https://arxiv.org/abs/2106.09685>), our own, in the shape of `peft`'s `LoraLayer`.
//!
//! The model files hold every linear layer as a [`Linear`]: a plain candle `Linear` (inference
//! with no adapters runs exactly candle's code, so results are bit-identical) or a
//! [`LoraLinear`] with the frozen base `W` (+ bias) and trainable `A` [r, in] and `B` [out, r]:
//! `y = x W^T + b + (alpha / r) dropout(x) A^T B^T`. `A` starts Kaiming-uniform (peft's default)
//! or gaussian with std `1 / r` (SpatialVLA's script), `B` starts at zero, so a fresh adapter
//! leaves the model unchanged.
//!
//! [`Adapters::attach`] wraps every linear layer whose module name matches a target (peft's rule:
//! the name equals the target or ends with `.target`); [`Adapters::save`] writes
//! `adapter_model.safetensors` (peft's names: `base_model.model.NAME.lora_A.weight`) and
//! `adapter_config.json`; [`SavedAdapters`] merges a saved folder as `W + (alpha / r) B A` into
//! stored weights one at a time, without a model.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use candle_core::{DType, Module, Tensor, Var};
use candle_nn::VarBuilder;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};
use crate::models::spatialvla::SpatialVla;

/// The modules SpatialVLA's fine-tuning script adapts: Gemma2 attention and MLP, SigLIP attention
/// and MLP, the projector and the Ego3D MLP (not `lm_head`, not the embeddings).
pub const SPATIALVLA_TARGETS: &[&str] = &[
    "q_proj",
    "k_proj",
    "v_proj",
    "o_proj",
    "gate_proj",
    "up_proj",
    "down_proj",
    "out_proj",
    "fc1",
    "fc2",
    "multi_modal_projector.linear",
    "position_embedding_head.0",
    "position_embedding_head.3",
];

/// A linear layer of the model: plain, or with a LoRA adapter.
#[derive(Debug, Clone)]
pub enum Linear {
    /// candle's `Linear`, untouched.
    Plain(candle_nn::Linear),
    /// Frozen base plus a low-rank adapter.
    Lora(LoraLinear),
}

impl Linear {
    /// The (base) weight [out, in].
    #[must_use]
    pub fn weight(&self) -> &Tensor {
        match self {
            Self::Plain(l) => l.weight(),
            Self::Lora(l) => l.base.weight(),
        }
    }

    /// The bias [out], if any.
    #[must_use]
    pub fn bias(&self) -> Option<&Tensor> {
        match self {
            Self::Plain(l) => l.bias(),
            Self::Lora(l) => l.base.bias(),
        }
    }

    /// The adapter, when this layer has one.
    #[must_use]
    pub fn lora(&self) -> Option<&LoraLinear> {
        match self {
            Self::Plain(_) => None,
            Self::Lora(l) => Some(l),
        }
    }

    /// `(out, in)` of the weight.
    pub fn dims(&self) -> candle_core::Result<(usize, usize)> {
        self.weight().dims2()
    }
}

impl Module for Linear {
    fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        match self {
            Self::Plain(l) => l.forward(xs),
            Self::Lora(l) => l.forward(xs),
        }
    }
}

impl From<candle_nn::Linear> for Linear {
    fn from(l: candle_nn::Linear) -> Self {
        Self::Plain(l)
    }
}

/// `Linear` with bias, loaded from `vb` (`weight` [out, in], `bias` [out]).
pub fn linear(in_dim: usize, out_dim: usize, vb: VarBuilder) -> candle_core::Result<Linear> {
    Ok(plain_linear(in_dim, out_dim, true, vb)?.into())
}

/// `Linear` with or without bias.
pub fn linear_b(
    in_dim: usize,
    out_dim: usize,
    bias: bool,
    vb: VarBuilder,
) -> candle_core::Result<Linear> {
    Ok(plain_linear(in_dim, out_dim, bias, vb)?.into())
}

/// `Linear` without bias.
pub fn linear_no_bias(
    in_dim: usize,
    out_dim: usize,
    vb: VarBuilder,
) -> candle_core::Result<Linear> {
    Ok(plain_linear(in_dim, out_dim, false, vb)?.into())
}

/// candle's `Linear` (with or without bias), its weight stored as [`row_major_rhs`] says.
pub(crate) fn plain_linear(
    in_dim: usize,
    out_dim: usize,
    bias: bool,
    vb: VarBuilder,
) -> candle_core::Result<candle_nn::Linear> {
    row_major_rhs(candle_nn::linear_b(in_dim, out_dim, bias, vb)?)
}

/// A loaded (not trainable) f32 or f16 CPU layer with its weight stored transposed: `weight()`
/// is still `[out, in]`, as a view of `[in, out]` row-major storage, so `x W^T` hands `gemm` a
/// row-major right-hand side, which it packs by plain copies (the mid-size forward 15 % faster,
/// BENCHMARKS.md). Costs one transposed copy per weight at load (~3 ns per value). Trainable
/// weights ([`Var`]s) stay as they are, so that updates reach the layer; so do other dtypes
/// (no CPU matmul) and other devices (their BLAS takes either layout).
fn row_major_rhs(l: candle_nn::Linear) -> candle_core::Result<candle_nn::Linear> {
    let w = l.weight();
    if w.is_variable() || !w.device().is_cpu() {
        return Ok(l);
    }
    let wt = match w.dtype() {
        DType::F32 => transposed::<f32>(w)?,
        DType::F16 => transposed::<half::f16>(w)?,
        _ => return Ok(l),
    };
    Ok(candle_nn::Linear::new(wt.t()?, l.bias().cloned()))
}

/// The contiguous transpose of a 2-D CPU tensor, in 32 x 32 tiles (2-3x candle's strided
/// copy), read straight from its storage: the only extra memory is the result (the lm_head of
/// the real model is 2.4 GB in f32).
fn transposed<T: candle_core::WithDType>(w: &Tensor) -> candle_core::Result<Tensor> {
    const TILE: usize = 32;
    let w = w.contiguous()?;
    let (r, c) = w.dims2()?;
    let mut o = vec![T::zero(); r * c];
    {
        let (storage, layout) = w.storage_and_layout();
        let candle_core::Storage::Cpu(cpu) = &*storage else {
            candle_core::bail!("transposed: expected a CPU tensor");
        };
        let v = &cpu.as_slice::<T>()?[layout.start_offset()..layout.start_offset() + r * c];
        for j0 in (0..c).step_by(TILE) {
            for i0 in (0..r).step_by(TILE) {
                let i1 = (i0 + TILE).min(r);
                for j in j0..(j0 + TILE).min(c) {
                    let src = &v[i0 * c + j..];
                    for (k, d) in o[j * r + i0..j * r + i1].iter_mut().enumerate() {
                        *d = src[k * c];
                    }
                }
            }
        }
    }
    Tensor::from_vec(o, (c, r), w.device())
}

/// Dropout state shared by every adapter of a model: whether training is on, the seed, and a
/// call counter, so that every mask is a function of (seed, call index) and a resumed run draws
/// the same masks.
#[derive(Debug, Default)]
pub struct DropoutState {
    training: AtomicBool,
    seed: u64,
    calls: AtomicU64,
}

impl DropoutState {
    /// A state with `seed`, training off.
    #[must_use]
    pub fn new(seed: u64) -> Self {
        Self {
            training: AtomicBool::new(false),
            seed,
            calls: AtomicU64::new(0),
        }
    }

    /// Turns dropout on (training) or off (evaluation).
    pub fn set_training(&self, on: bool) {
        self.training.store(on, Ordering::SeqCst);
    }

    /// Whether dropout is applied.
    #[must_use]
    pub fn training(&self) -> bool {
        self.training.load(Ordering::SeqCst)
    }

    /// Number of masks drawn so far (saved with a training checkpoint).
    #[must_use]
    pub fn calls(&self) -> u64 {
        self.calls.load(Ordering::SeqCst)
    }

    /// Restores the mask counter (on resume).
    pub fn set_calls(&self, n: u64) {
        self.calls.store(n, Ordering::SeqCst);
    }
}

/// A frozen linear layer with a trainable low-rank update.
#[derive(Debug, Clone)]
pub struct LoraLinear {
    base: candle_nn::Linear,
    a: Tensor,
    b: Tensor,
    scale: f64,
    dropout: f32,
    state: Arc<DropoutState>,
}

impl LoraLinear {
    /// Wraps `base` with `a` [r, in] and `b` [out, r] (normally the tensors of [`Var`]s),
    /// scaled by `alpha / r`.
    pub fn new(
        base: candle_nn::Linear,
        a: Tensor,
        b: Tensor,
        alpha: f64,
        dropout: f32,
        state: Arc<DropoutState>,
    ) -> Result<Self> {
        let (out_dim, in_dim) = base.weight().dims2()?;
        let (r, a_in) = a.dims2()?;
        let (b_out, b_r) = b.dims2()?;
        if a_in != in_dim || b_out != out_dim || b_r != r || r == 0 {
            return Err(ModelError::Config(format!(
                "LoRA: base weight [{out_dim}, {in_dim}] needs A [r, {in_dim}] and B \
                 [{out_dim}, r] with r > 0, got A {:?} and B {:?}",
                a.dims(),
                b.dims()
            )));
        }
        Ok(Self {
            base,
            a,
            b,
            scale: alpha / r as f64,
            dropout,
            state,
        })
    }

    /// The frozen base layer.
    #[must_use]
    pub fn base(&self) -> &candle_nn::Linear {
        &self.base
    }

    /// `A` [r, in].
    #[must_use]
    pub fn a(&self) -> &Tensor {
        &self.a
    }

    /// `B` [out, r].
    #[must_use]
    pub fn b(&self) -> &Tensor {
        &self.b
    }

    /// `alpha / r`.
    #[must_use]
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// `W + (alpha / r) B A` (in the base weight's dtype).
    pub fn merged_weight(&self) -> candle_core::Result<Tensor> {
        merged(self.base.weight(), &self.b, &self.a, self.scale)
    }

    fn dropout_input(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        if self.dropout <= 0.0 || !self.state.training() {
            return Ok(xs.clone());
        }
        let call = self.state.calls.fetch_add(1, Ordering::SeqCst);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
            self.state.seed ^ call.wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
        let p = self.dropout;
        let keep = 1.0 / (1.0 - p);
        let n = xs.elem_count();
        let mask: Vec<f32> = (0..n)
            .map(|_| if rng.random::<f32>() < p { 0.0 } else { keep })
            .collect();
        let mask = Tensor::from_vec(mask, xs.shape(), xs.device())?.to_dtype(xs.dtype())?;
        xs * mask
    }
}

impl Module for LoraLinear {
    fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let y = self.base.forward(xs)?;
        let x = self.dropout_input(xs)?;
        let la = candle_nn::Linear::new(self.a.to_dtype(xs.dtype())?, None);
        let lb = candle_nn::Linear::new(self.b.to_dtype(xs.dtype())?, None);
        let delta = lb.forward(&la.forward(&x)?)?;
        y + (delta * self.scale)?
    }
}

/// How `A` starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LoraInit {
    /// peft's default: Kaiming-uniform with `a = sqrt(5)`, i.e. U(-1/sqrt(in), 1/sqrt(in)).
    #[default]
    KaimingUniform,
    /// peft's `init_lora_weights="gaussian"` (SpatialVLA's script): N(0, 1/r).
    Gaussian,
}

fn d_alpha() -> f64 {
    32.0
}
fn d_r() -> usize {
    32
}

/// LoRA settings (saved as `adapter_config.json` with peft's key names).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoraConfig {
    /// Rank.
    #[serde(default = "d_r")]
    pub r: usize,
    /// Scale numerator: the update is multiplied by `alpha / r`.
    #[serde(rename = "lora_alpha", default = "d_alpha")]
    pub alpha: f64,
    /// Dropout probability on the adapter's input (training only).
    #[serde(rename = "lora_dropout", default)]
    pub dropout: f32,
    /// Module-name suffixes that get an adapter.
    pub target_modules: Vec<String>,
    /// Initialisation of `A` (peft writes `true` for its default, Kaiming-uniform).
    #[serde(
        rename = "init_lora_weights",
        default,
        deserialize_with = "deserialize_init",
        serialize_with = "serialize_init"
    )]
    pub init: LoraInit,
    /// Seed of `A`'s initialisation and of the dropout masks (training only: not written to
    /// `adapter_config.json`).
    #[serde(default)]
    pub seed: u64,
}

/// peft's spelling: `true` for Kaiming-uniform, `"gaussian"`.
fn serialize_init<S: serde::Serializer>(
    init: &LoraInit,
    s: S,
) -> std::result::Result<S::Ok, S::Error> {
    match init {
        LoraInit::KaimingUniform => s.serialize_bool(true),
        LoraInit::Gaussian => s.serialize_str("gaussian"),
    }
}

fn deserialize_init<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> std::result::Result<LoraInit, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Repr {
        Bool(bool),
        Name(String),
    }
    match Repr::deserialize(d)? {
        Repr::Bool(true) => Ok(LoraInit::KaimingUniform),
        Repr::Name(n) if n == "kaiming_uniform" => Ok(LoraInit::KaimingUniform),
        Repr::Name(n) if n == "gaussian" => Ok(LoraInit::Gaussian),
        Repr::Bool(false) => Err(serde::de::Error::custom(
            "init_lora_weights false (random B) is not supported; B must start at zero",
        )),
        Repr::Name(n) => Err(serde::de::Error::custom(format!(
            "init_lora_weights `{n}`: expected true, \"kaiming_uniform\" or \"gaussian\""
        ))),
    }
}

impl LoraConfig {
    /// SpatialVLA's targets with rank `r` and `alpha`, no dropout, Kaiming-uniform `A`.
    #[must_use]
    pub fn spatialvla(r: usize, alpha: f64) -> Self {
        Self {
            r,
            alpha,
            dropout: 0.0,
            target_modules: SPATIALVLA_TARGETS
                .iter()
                .map(|s| (*s).to_string())
                .collect(),
            init: LoraInit::KaimingUniform,
            seed: 0,
        }
    }

    /// Whether the module `name` (e.g. `language_model.model.layers.0.self_attn.q_proj`) is a
    /// target: equal to one, or ending with `.` + one.
    #[must_use]
    pub fn matches(&self, name: &str) -> bool {
        self.target_modules.iter().any(|t| {
            name == t
                || name
                    .strip_suffix(t.as_str())
                    .is_some_and(|rest| rest.ends_with('.'))
        })
    }

    /// Checks rank, alpha and dropout.
    pub fn validate(&self) -> Result<()> {
        if self.r == 0 {
            return Err(ModelError::Config(
                "LoRA rank `r` must be at least 1".into(),
            ));
        }
        if !self.alpha.is_finite() || self.alpha <= 0.0 {
            return Err(ModelError::Config(format!(
                "LoRA `lora_alpha` must be a positive number, got {}",
                self.alpha
            )));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(ModelError::Config(format!(
                "LoRA `lora_dropout` must be in [0, 1), got {}",
                self.dropout
            )));
        }
        if self.target_modules.is_empty() {
            return Err(ModelError::Config("LoRA `target_modules` is empty".into()));
        }
        Ok(())
    }
}

/// peft's saved name of an adapter matrix (`which` is `lora_A` or `lora_B`).
#[must_use]
pub fn peft_name(module: &str, which: &str) -> String {
    format!("base_model.model.{module}.{which}.weight")
}

/// The adapters of one model: settings, the trainable `A`/`B` variables by peft name, and the
/// shared dropout state.
#[derive(Debug)]
pub struct Adapters {
    /// The settings.
    pub config: LoraConfig,
    /// `A` and `B` of every adapted module, by peft name (sorted).
    pub vars: BTreeMap<String, Var>,
    /// Dropout switch and counter.
    pub state: Arc<DropoutState>,
}

/// The file names of a saved adapter.
pub const ADAPTER_WEIGHTS: &str = "adapter_model.safetensors";
/// The settings file of a saved adapter.
pub const ADAPTER_CONFIG: &str = "adapter_config.json";

impl Adapters {
    /// Wraps every targeted linear layer of `model` with a fresh adapter (`A` from the seed, in
    /// module order; `B` zero). Errors if no layer matches.
    pub fn attach(model: &mut SpatialVla, config: LoraConfig) -> Result<Self> {
        Self::attach_with(model, config, None)
    }

    fn attach_with(
        model: &mut SpatialVla,
        config: LoraConfig,
        saved: Option<&BTreeMap<String, Tensor>>,
    ) -> Result<Self> {
        config.validate()?;
        let state = Arc::new(DropoutState::new(config.seed));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
        let mut vars = BTreeMap::new();
        let r = config.r;
        let mut err: Option<ModelError> = None;
        model.for_each_linear(&mut |name: &str, lin: &mut Linear| {
            if !config.matches(name) || err.is_some() {
                return Ok(());
            }
            let Linear::Plain(base) = lin else {
                err = Some(ModelError::Config(format!(
                    "LoRA: `{name}` already has an adapter"
                )));
                return Ok(());
            };
            let (out_dim, in_dim) = base.weight().dims2()?;
            let dev = base.weight().device().clone();
            let (an, bn) = (peft_name(name, "lora_A"), peft_name(name, "lora_B"));
            let (a, b) = match saved {
                Some(t) => {
                    let get = |n: &str, shape: [usize; 2]| -> Result<Tensor> {
                        let x = t.get(n).ok_or_else(|| {
                            ModelError::Config(format!("adapter: missing tensor `{n}`"))
                        })?;
                        if x.dims() != shape {
                            return Err(ModelError::Config(format!(
                                "adapter: tensor `{n}` has shape {:?}, expected {shape:?}",
                                x.dims()
                            )));
                        }
                        Ok(x.to_dtype(DType::F32)?.to_device(&dev)?)
                    };
                    match (get(&an, [r, in_dim]), get(&bn, [out_dim, r])) {
                        (Ok(a), Ok(b)) => (a, b),
                        (Err(e), _) | (_, Err(e)) => {
                            err = Some(e);
                            return Ok(());
                        }
                    }
                }
                None => {
                    let a: Vec<f32> = match config.init {
                        LoraInit::KaimingUniform => {
                            let bound = 1.0 / (in_dim as f32).sqrt();
                            (0..r * in_dim)
                                .map(|_| rng.random_range(-bound..bound))
                                .collect()
                        }
                        LoraInit::Gaussian => {
                            let std = 1.0 / r as f64;
                            (0..r * in_dim)
                                .map(|_| (gaussian(&mut rng) * std) as f32)
                                .collect()
                        }
                    };
                    (
                        Tensor::from_vec(a, (r, in_dim), &dev)?,
                        Tensor::zeros((out_dim, r), DType::F32, &dev)?,
                    )
                }
            };
            let (va, vb) = (Var::from_tensor(&a)?, Var::from_tensor(&b)?);
            match LoraLinear::new(
                base.clone(),
                va.as_tensor().clone(),
                vb.as_tensor().clone(),
                config.alpha,
                config.dropout,
                state.clone(),
            ) {
                Ok(l) => *lin = Linear::Lora(l),
                Err(e) => {
                    err = Some(e);
                    return Ok(());
                }
            }
            vars.insert(an, va);
            vars.insert(bn, vb);
            Ok(())
        })?;
        if let Some(e) = err {
            return Err(e);
        }
        if vars.is_empty() {
            return Err(ModelError::Config(format!(
                "LoRA: no linear layer matches the target modules {:?}",
                config.target_modules
            )));
        }
        if let Some(t) = saved {
            if let Some(extra) = t.keys().find(|k| !vars.contains_key(*k)) {
                return Err(ModelError::Config(format!(
                    "adapter: tensor `{extra}` matches no adapted layer of this model"
                )));
            }
        }
        Ok(Self {
            config,
            vars,
            state,
        })
    }

    /// Loads a saved adapter folder (`adapter_config.json`, `adapter_model.safetensors`) onto
    /// `model`.
    pub fn load(model: &mut SpatialVla, dir: &Path) -> Result<Self> {
        let config: LoraConfig = st_core::json::read_json(&dir.join(ADAPTER_CONFIG))?;
        let dev = model.device();
        let tensors = crate::checkpoint::read_tensors(&dir.join(ADAPTER_WEIGHTS), &dev)?;
        let tensors: BTreeMap<String, Tensor> = tensors.into_iter().collect();
        Self::attach_with(model, config, Some(&tensors)).map_err(|e| ModelError::Checkpoint {
            dir: dir.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// Writes `adapter_model.safetensors` and `adapter_config.json` into `dir` (created),
    /// atomically; the config carries peft's `base_model_name_or_path` (`base`, the checkpoint
    /// the adapters were trained on) and `task_type` (`CAUSAL_LM`, as SpatialVLA's fine-tuning
    /// sets it), so that `PeftModel.from_pretrained` finds its base.
    pub fn save(&self, dir: &Path, base: Option<&str>) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|source| ModelError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let tensors: BTreeMap<String, Tensor> = self
            .vars
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
            .collect();
        crate::checkpoint::write_tensors(&dir.join(ADAPTER_WEIGHTS), &tensors)?;
        let mut v =
            serde_json::to_value(&self.config).map_err(|e| ModelError::Config(e.to_string()))?;
        if let Some(o) = v.as_object_mut() {
            o.insert("peft_type".into(), "LORA".into());
            o.insert("bias".into(), "none".into());
            o.insert("task_type".into(), "CAUSAL_LM".into());
            o.insert("base_model_name_or_path".into(), base.into());
            // The seed drives training only (A's draw, dropout masks; a run's own config keeps
            // it); peft warns about a key its LoraConfig lacks.
            o.remove("seed");
        }
        st_core::json::write_json(&dir.join(ADAPTER_CONFIG), &v)?;
        Ok(())
    }

    /// The trainable variables, sorted by name.
    #[must_use]
    pub fn trainable(&self) -> Vec<(String, Var)> {
        self.vars
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect()
    }

    /// Turns adapter dropout on or off.
    pub fn set_training(&self, on: bool) {
        self.state.set_training(on);
    }
}

/// `w + scale * B A`, computed in f32 and returned in `w`'s dtype.
fn merged(w: &Tensor, b: &Tensor, a: &Tensor, scale: f64) -> candle_core::Result<Tensor> {
    let delta = (b.to_dtype(DType::F32)?.matmul(&a.to_dtype(DType::F32)?)? * scale)?;
    (w.to_dtype(DType::F32)? + delta)?.to_dtype(w.dtype())
}

/// A saved adapter folder read without a model, to merge into stored weights one at a time
/// (an export of a 4B model then holds one shard and the adapters, not the model).
#[derive(Debug)]
pub struct SavedAdapters {
    /// `alpha / r`.
    pub scale: f64,
    /// `(B, A)` of each adapted module, keyed by the module's weight name (`NAME.weight`).
    pub pairs: BTreeMap<String, (Tensor, Tensor)>,
}

impl SavedAdapters {
    /// Reads `adapter_config.json` and `adapter_model.safetensors` of `dir`; every `lora_A`
    /// needs its `lora_B` (an error names the module otherwise).
    pub fn read(dir: &Path) -> Result<Self> {
        let config: LoraConfig = st_core::json::read_json(&dir.join(ADAPTER_CONFIG))?;
        let path = dir.join(ADAPTER_WEIGHTS);
        let mut tensors = crate::checkpoint::read_tensors(&path, &candle_core::Device::Cpu)?;
        let modules: Vec<String> = tensors
            .keys()
            .filter_map(|k| {
                k.strip_prefix("base_model.model.")?
                    .strip_suffix(".lora_A.weight")
                    .map(str::to_owned)
            })
            .collect();
        let mut pairs = BTreeMap::new();
        for m in modules {
            let a = tensors.remove(&peft_name(&m, "lora_A"));
            let b = tensors.remove(&peft_name(&m, "lora_B"));
            let (Some(a), Some(b)) = (a, b) else {
                return Err(ModelError::Checkpoint {
                    dir: dir.to_path_buf(),
                    message: format!("{}: `{m}` has lora_A but no lora_B", path.display()),
                });
            };
            pairs.insert(format!("{m}.weight"), (b, a));
        }
        Ok(Self {
            scale: config.alpha / config.r.max(1) as f64,
            pairs,
        })
    }

    /// `w + scale * B A` (in f32, returned in `w`'s dtype) for the adapted weight `name`.
    pub fn merge(&self, name: &str, w: &Tensor) -> Result<Tensor> {
        let Some((b, a)) = self.pairs.get(name) else {
            return Ok(w.clone());
        };
        merged(w, b, a, self.scale)
            .map_err(|e| ModelError::Config(format!("merging the adapter of `{name}`: {e}")))
    }
}

/// Replaces every adapter of `model` by its merged plain layer.
pub fn merge_into(model: &mut SpatialVla) -> Result<()> {
    model.for_each_linear(&mut |_: &str, lin: &mut Linear| {
        if let Linear::Lora(l) = lin {
            let w = l.merged_weight()?;
            *lin = Linear::Plain(candle_nn::Linear::new(w, l.base.bias().cloned()));
        }
        Ok(())
    })?;
    Ok(())
}

fn gaussian<R: Rng>(rng: &mut R) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    st_core::random::box_muller(u1, u2).0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn target_matching_follows_peft() {
        let c = LoraConfig::spatialvla(4, 4.0);
        assert!(c.matches("language_model.model.layers.0.self_attn.q_proj"));
        assert!(c.matches("multi_modal_projector.linear"));
        assert!(c.matches("position_embedding_3d.position_embedding_head.3"));
        assert!(!c.matches("position_embedding_3d.position_embedding_head.1"));
        assert!(!c.matches("language_model.lm_head"));
        assert!(!c.matches("language_model.model.layers.0.self_attn.xq_proj"));
    }

    #[test]
    fn reads_peft_adapter_configs() {
        let c: LoraConfig = serde_json::from_str(
            r#"{"peft_type": "LORA", "r": 32, "lora_alpha": 32, "lora_dropout": 0.05,
                "target_modules": ["q_proj", "v_proj"], "init_lora_weights": true,
                "base_model_name_or_path": "x", "task_type": null}"#,
        )
        .unwrap();
        assert_eq!((c.r, c.alpha, c.init), (32, 32.0, LoraInit::KaimingUniform));
        let g: LoraConfig =
            serde_json::from_str(r#"{"target_modules": ["fc1"], "init_lora_weights": "gaussian"}"#)
                .unwrap();
        assert_eq!(g.init, LoraInit::Gaussian);
        let e = serde_json::from_str::<LoraConfig>(
            r#"{"target_modules": ["fc1"], "init_lora_weights": "pissa"}"#,
        )
        .unwrap_err();
        assert!(e.to_string().contains("pissa"), "{e}");
        let back: LoraConfig =
            serde_json::from_value(serde_json::to_value(LoraConfig::spatialvla(4, 8.0)).unwrap())
                .unwrap();
        assert_eq!(back, LoraConfig::spatialvla(4, 8.0));
        let v = serde_json::to_value(LoraConfig::spatialvla(4, 8.0)).unwrap();
        assert_eq!(v["init_lora_weights"], true);
    }

    #[test]
    fn lora_forward_is_base_plus_low_rank_update() {
        let dev = candle_core::Device::Cpu;
        let w = Tensor::randn(0f32, 1.0, (5, 3), &dev).unwrap();
        let bias = Tensor::randn(0f32, 1.0, 5, &dev).unwrap();
        let a = Tensor::randn(0f32, 1.0, (2, 3), &dev).unwrap();
        let b = Tensor::randn(0f32, 1.0, (5, 2), &dev).unwrap();
        let base = candle_nn::Linear::new(w.clone(), Some(bias.clone()));
        let st = Arc::new(DropoutState::new(0));
        let l = LoraLinear::new(base, a.clone(), b.clone(), 4.0, 0.0, st).unwrap();
        let x = Tensor::randn(0f32, 1.0, (2, 4, 3), &dev).unwrap();
        let y = l.forward(&x).unwrap();
        let merged = candle_nn::Linear::new(l.merged_weight().unwrap(), Some(bias));
        let y2 = merged.forward(&x).unwrap();
        let d = (y - y2)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(d < 1e-5, "{d}");
        assert!(LoraLinear::new(
            candle_nn::Linear::new(w, None),
            b.t().unwrap(),
            a,
            1.0,
            0.0,
            Arc::new(DropoutState::new(0))
        )
        .is_err());
    }
}
