//! Model configurations. Serde field names are exactly the keys of HF `config.json`; missing keys
//! take the defaults of the HF configuration classes (transformers 4.47), so a real checkpoint's
//! `config.json` parses as it is.

use std::path::Path;

use serde::{Deserialize, Serialize};

use st_core::json::read_json;

use crate::error::{ModelError, Result};
use crate::models::zoedepth::ZoeDepthConfig;

fn d_siglip_hidden() -> usize {
    768
}
fn d_siglip_inter() -> usize {
    3072
}
fn d_siglip_layers() -> usize {
    12
}
fn d_siglip_heads() -> usize {
    12
}
fn d_channels() -> usize {
    3
}
fn d_image() -> usize {
    224
}
fn d_patch() -> usize {
    16
}
fn d_act() -> String {
    "gelu_pytorch_tanh".to_string()
}
fn d_ln_eps() -> f64 {
    1e-6
}
fn d_true() -> bool {
    true
}

/// SigLIP vision tower configuration (`SiglipVisionConfig`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SiglipVisionConfig {
    /// Width of the transformer.
    #[serde(default = "d_siglip_hidden")]
    pub hidden_size: usize,
    /// MLP width.
    #[serde(default = "d_siglip_inter")]
    pub intermediate_size: usize,
    /// Number of encoder layers.
    #[serde(default = "d_siglip_layers")]
    pub num_hidden_layers: usize,
    /// Number of attention heads.
    #[serde(default = "d_siglip_heads")]
    pub num_attention_heads: usize,
    /// Input channels.
    #[serde(default = "d_channels")]
    pub num_channels: usize,
    /// Input image side in pixels.
    #[serde(default = "d_image")]
    pub image_size: usize,
    /// Patch side in pixels.
    #[serde(default = "d_patch")]
    pub patch_size: usize,
    /// Activation (only `gelu_pytorch_tanh` / `gelu` supported).
    #[serde(default = "d_act")]
    pub hidden_act: String,
    /// LayerNorm epsilon.
    #[serde(default = "d_ln_eps")]
    pub layer_norm_eps: f64,
    /// Whether the attention-pooling head exists (SpatialVLA: false).
    #[serde(default = "d_true")]
    pub vision_use_head: bool,
}

impl SiglipVisionConfig {
    /// Patches per side.
    #[must_use]
    pub fn patches_per_side(&self) -> usize {
        self.image_size / self.patch_size
    }
    /// Number of image tokens.
    #[must_use]
    pub fn num_patches(&self) -> usize {
        self.patches_per_side() * self.patches_per_side()
    }
    /// SigLIP so400m/14 at 224 as in SpatialVLA.
    #[must_use]
    pub fn so400m_224() -> Self {
        Self {
            hidden_size: 1152,
            intermediate_size: 4304,
            num_hidden_layers: 27,
            num_attention_heads: 16,
            num_channels: 3,
            image_size: 224,
            patch_size: 14,
            hidden_act: d_act(),
            layer_norm_eps: 1e-6,
            vision_use_head: false,
        }
    }
    fn validate(&self) -> Result<()> {
        if self.patch_size == 0 || !self.image_size.is_multiple_of(self.patch_size) {
            return Err(ModelError::Config(format!(
                "vision_config.image_size {} is not a multiple of patch_size {}",
                self.image_size, self.patch_size
            )));
        }
        if self.num_attention_heads == 0
            || !self.hidden_size.is_multiple_of(self.num_attention_heads)
        {
            return Err(ModelError::Config(format!(
                "vision_config.hidden_size {} is not a multiple of num_attention_heads {}",
                self.hidden_size, self.num_attention_heads
            )));
        }
        check_act("vision_config.hidden_act", &self.hidden_act)
    }
}

fn check_act(key: &str, act: &str) -> Result<()> {
    match act {
        "gelu_pytorch_tanh" | "gelu_new" | "gelu_fast" => Ok(()),
        other => Err(ModelError::Config(format!(
            "{key} `{other}` is not supported (expected gelu_pytorch_tanh)"
        ))),
    }
}

fn d_g_vocab() -> usize {
    256_000
}
fn d_g_hidden() -> usize {
    2304
}
fn d_g_inter() -> usize {
    9216
}
fn d_g_layers() -> usize {
    26
}
fn d_g_heads() -> usize {
    8
}
fn d_g_kv() -> usize {
    4
}
fn d_g_head_dim() -> usize {
    256
}
fn d_g_maxpos() -> usize {
    8192
}
fn d_g_theta() -> f64 {
    10_000.0
}
/// Writes an integral value as a JSON integer (HF's `int`-typed fields), others as floats.
fn integral_as_int<S: serde::Serializer>(v: &f64, s: S) -> std::result::Result<S::Ok, S::Error> {
    // Integers up to 2^53 are exact in an f64.
    if v.fract() == 0.0 && v.abs() <= 9_007_199_254_740_992.0 {
        #[allow(clippy::cast_possible_truncation)]
        s.serialize_i64(*v as i64)
    } else {
        s.serialize_f64(*v)
    }
}
fn d_g_qpas() -> f64 {
    256.0
}
fn d_g_window() -> usize {
    4096
}
fn d_final_cap() -> Option<f64> {
    Some(30.0)
}
fn d_attn_cap() -> Option<f64> {
    Some(50.0)
}

/// Gemma2 text model configuration (`Gemma2Config`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gemma2Config {
    /// Vocabulary size (rows of `embed_tokens` and `lm_head`).
    #[serde(default = "d_g_vocab")]
    pub vocab_size: usize,
    /// Model width.
    #[serde(default = "d_g_hidden")]
    pub hidden_size: usize,
    /// MLP width.
    #[serde(default = "d_g_inter")]
    pub intermediate_size: usize,
    /// Number of decoder layers.
    #[serde(default = "d_g_layers")]
    pub num_hidden_layers: usize,
    /// Query heads.
    #[serde(default = "d_g_heads")]
    pub num_attention_heads: usize,
    /// Key/value heads (GQA).
    #[serde(default = "d_g_kv")]
    pub num_key_value_heads: usize,
    /// Head dimension.
    #[serde(default = "d_g_head_dim")]
    pub head_dim: usize,
    /// Activation of the gated MLP.
    #[serde(default = "d_act", alias = "hidden_act")]
    pub hidden_activation: String,
    /// Maximum positions.
    #[serde(default = "d_g_maxpos")]
    pub max_position_embeddings: usize,
    /// RMSNorm epsilon.
    #[serde(default = "d_ln_eps")]
    pub rms_norm_eps: f64,
    /// RoPE base.
    #[serde(default = "d_g_theta")]
    pub rope_theta: f64,
    /// Attention scores are scaled by `query_pre_attn_scalar^-0.5` (an integer in HF's
    /// `Gemma2Config`, and written as one when integral: newer transformers refuse `256.0`).
    #[serde(default = "d_g_qpas", serialize_with = "integral_as_int")]
    pub query_pre_attn_scalar: f64,
    /// Sliding window of alternate layers.
    #[serde(default = "d_g_window")]
    pub sliding_window: usize,
    /// Soft-cap of the final logits.
    #[serde(default = "d_final_cap")]
    pub final_logit_softcapping: Option<f64>,
    /// Soft-cap of the attention scores.
    #[serde(default = "d_attn_cap")]
    pub attn_logit_softcapping: Option<f64>,
    /// Whether `lm_head` shares `embed_tokens` (SpatialVLA: false).
    #[serde(default = "d_true")]
    pub tie_word_embeddings: bool,
    /// Whether q/k/v/o projections carry a bias.
    #[serde(default)]
    pub attention_bias: bool,
}

impl Gemma2Config {
    /// The Gemma2-2B text model of SpatialVLA-4B (untied head, vocab 265347).
    #[must_use]
    pub fn spatialvla_4b() -> Self {
        Self {
            vocab_size: 265_347,
            hidden_size: 2304,
            intermediate_size: 9216,
            num_hidden_layers: 26,
            num_attention_heads: 8,
            num_key_value_heads: 4,
            head_dim: 256,
            hidden_activation: d_act(),
            max_position_embeddings: 8192,
            rms_norm_eps: 1e-6,
            rope_theta: 10_000.0,
            query_pre_attn_scalar: 256.0,
            sliding_window: 4096,
            final_logit_softcapping: Some(30.0),
            attn_logit_softcapping: Some(50.0),
            tie_word_embeddings: false,
            attention_bias: false,
        }
    }
    fn validate(&self) -> Result<()> {
        if self.num_key_value_heads == 0
            || !self
                .num_attention_heads
                .is_multiple_of(self.num_key_value_heads)
        {
            return Err(ModelError::Config(format!(
                "text_config.num_attention_heads {} is not a multiple of num_key_value_heads {}",
                self.num_attention_heads, self.num_key_value_heads
            )));
        }
        if !self.head_dim.is_multiple_of(2) {
            return Err(ModelError::Config(format!(
                "text_config.head_dim {} must be even (RoPE)",
                self.head_dim
            )));
        }
        check_act("text_config.hidden_activation", &self.hidden_activation)
    }
}

fn d_model_type() -> String {
    "spatialvla".to_string()
}
fn d_image_token() -> u32 {
    257_152
}
fn d_proj() -> usize {
    2048
}
fn d_reso() -> usize {
    2
}
fn d_freqs() -> usize {
    8
}
fn d_spatial_num() -> usize {
    8194
}
fn d_action_begin() -> u32 {
    257_153
}
fn d_bos() -> u32 {
    2
}
fn d_eos() -> u32 {
    1
}

/// The top-level configuration of a SpatialVLA (`model_type: spatialvla`) or PaliGemma
/// (`model_type: paligemma`) checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpatialVlaConfig {
    /// `spatialvla` or `paligemma`.
    #[serde(default = "d_model_type")]
    pub model_type: String,
    /// The vision tower.
    pub vision_config: SiglipVisionConfig,
    /// The text model.
    pub text_config: Gemma2Config,
    /// Id of the `<image>` placeholder token.
    #[serde(default = "d_image_token")]
    pub image_token_index: u32,
    /// Width of the projector output (= text hidden size).
    #[serde(default = "d_proj")]
    pub projection_dim: usize,
    /// Ego3D sub-patches per patch side.
    #[serde(default = "d_reso")]
    pub ego3d_patch_reso: usize,
    /// Frequencies of the Ego3D sin/cos encoding.
    #[serde(default = "d_freqs")]
    pub n_freqs: usize,
    /// Whether depth is predicted by ZoeDepth (its weights are in the checkpoint).
    #[serde(default)]
    pub use_vision_zoe: bool,
    /// Whether action ids take their embedding from `spatial_embed_tokens`.
    #[serde(default)]
    pub use_spatial_token: bool,
    /// Number of action ids.
    #[serde(default = "d_spatial_num")]
    pub spatial_token_num: usize,
    /// First action id.
    #[serde(default = "d_action_begin")]
    pub action_token_begin_idx: u32,
    /// Begin-of-sequence id.
    #[serde(default = "d_bos")]
    pub bos_token_id: u32,
    /// End-of-sequence id.
    #[serde(default = "d_eos")]
    pub eos_token_id: u32,
    /// Padding id.
    #[serde(default)]
    pub pad_token_id: u32,
    /// The ZoeDepth configuration (`vision_zoe_config`; absent: `Intel/zoedepth-nyu-kitti`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vision_zoe_config: Option<ZoeDepthConfig>,
}

/// Which composition a checkpoint holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelKind {
    /// SpatialVLA / ST-VLA: SigLIP + Ego3D + projector + Gemma2 with spatial action tokens.
    SpatialVla,
    /// PaliGemma(2): SigLIP + projector + Gemma2, no Ego3D term.
    PaliGemma,
}

impl SpatialVlaConfig {
    /// The kind of model this configuration describes.
    #[must_use]
    pub fn kind(&self) -> ModelKind {
        if self.model_type == "paligemma" {
            ModelKind::PaliGemma
        } else {
            ModelKind::SpatialVla
        }
    }

    /// The published SpatialVLA-4B (224 px) configuration.
    #[must_use]
    pub fn spatialvla_4b() -> Self {
        Self {
            model_type: d_model_type(),
            vision_config: SiglipVisionConfig::so400m_224(),
            text_config: Gemma2Config::spatialvla_4b(),
            image_token_index: 257_152,
            projection_dim: 2304,
            ego3d_patch_reso: 2,
            n_freqs: 8,
            use_vision_zoe: true,
            use_spatial_token: true,
            spatial_token_num: 8194,
            action_token_begin_idx: 257_153,
            bos_token_id: 2,
            eos_token_id: 1,
            pad_token_id: 0,
            vision_zoe_config: None,
        }
    }

    /// A tiny SpatialVLA for tests and CPU training: 56 px images (16 tokens), SigLIP width 32,
    /// Gemma2 width 64 with 2 layers, 299 text ids then the 8194 action ids; no ZoeDepth.
    #[must_use]
    pub fn tiny() -> Self {
        Self {
            model_type: d_model_type(),
            vision_config: SiglipVisionConfig {
                hidden_size: 32,
                intermediate_size: 64,
                num_hidden_layers: 2,
                num_attention_heads: 2,
                num_channels: 3,
                image_size: 56,
                patch_size: 14,
                hidden_act: d_act(),
                layer_norm_eps: 1e-6,
                vision_use_head: false,
            },
            text_config: Gemma2Config {
                vocab_size: 8494,
                hidden_size: 64,
                intermediate_size: 128,
                num_hidden_layers: 2,
                num_attention_heads: 4,
                num_key_value_heads: 2,
                head_dim: 16,
                query_pre_attn_scalar: 16.0,
                ..Gemma2Config::spatialvla_4b()
            },
            image_token_index: 299,
            projection_dim: 64,
            ego3d_patch_reso: 2,
            n_freqs: 8,
            use_vision_zoe: false,
            use_spatial_token: true,
            spatial_token_num: 8194,
            action_token_begin_idx: 300,
            bos_token_id: 2,
            eos_token_id: 1,
            pad_token_id: 0,
            vision_zoe_config: None,
        }
    }

    /// A small SpatialVLA for CPU training of a default policy: [`Self::tiny`] with 112 px
    /// images (64 tokens of 14x14 pixels) and a SigLIP of width 64, so that objects a few
    /// centimetres wide cover whole patches.
    #[must_use]
    pub fn small() -> Self {
        let tiny = Self::tiny();
        Self {
            vision_config: SiglipVisionConfig {
                hidden_size: 64,
                intermediate_size: 128,
                image_size: 112,
                ..tiny.vision_config
            },
            ..tiny
        }
    }

    /// [`Self::tiny`] with a tiny ZoeDepth (`ZoeDepthConfig::tiny`) under `vision_zoe_model.`.
    #[must_use]
    pub fn tiny_zoe() -> Self {
        Self {
            use_vision_zoe: true,
            vision_zoe_config: Some(ZoeDepthConfig::tiny()),
            ..Self::tiny()
        }
    }

    /// A preset by name: `spatialvla_4b` (or `spatialvla-4b`), `small`, `tiny` or `tiny-zoe`.
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "spatialvla_4b" | "spatialvla-4b" => Ok(Self::spatialvla_4b()),
            "small" => Ok(Self::small()),
            "tiny" => Ok(Self::tiny()),
            "tiny-zoe" | "tiny_zoe" => Ok(Self::tiny_zoe()),
            other => Err(ModelError::Config(format!(
                "unknown preset `{other}` (expected spatialvla_4b, small, tiny or tiny-zoe)"
            ))),
        }
    }

    /// A preset by name ([`Self::preset`]), or the architecture of a `config.json` file when
    /// `name` ends in `.json` (any architecture of this crate's shape, e.g. for a preset study).
    pub fn preset_or_file(name: &str) -> Result<Self> {
        if name.ends_with(".json") {
            Self::from_file(Path::new(name))
        } else {
            Self::preset(name)
        }
    }

    /// The ZoeDepth configuration when the model carries ZoeDepth (`use_vision_zoe`).
    #[must_use]
    pub fn zoe_config(&self) -> Option<ZoeDepthConfig> {
        self.use_vision_zoe.then(|| {
            self.vision_zoe_config
                .clone()
                .unwrap_or_else(ZoeDepthConfig::nyu_kitti)
        })
    }

    /// Checks the relations between the dimensions.
    pub fn validate(&self) -> Result<()> {
        self.vision_config.validate()?;
        if let Some(z) = &self.vision_zoe_config {
            z.validate()?;
        }
        self.text_config.validate()?;
        if self.projection_dim != self.text_config.hidden_size {
            return Err(ModelError::Config(format!(
                "projection_dim {} differs from text_config.hidden_size {}",
                self.projection_dim, self.text_config.hidden_size
            )));
        }
        if self.kind() == ModelKind::SpatialVla {
            let end = self.action_token_begin_idx as usize + self.spatial_token_num;
            if self.use_spatial_token && end > self.text_config.vocab_size {
                return Err(ModelError::Config(format!(
                    "action ids end at {end}, beyond text_config.vocab_size {}",
                    self.text_config.vocab_size
                )));
            }
            if self.ego3d_patch_reso == 0
                || !self
                    .vision_config
                    .patch_size
                    .is_multiple_of(self.ego3d_patch_reso)
            {
                return Err(ModelError::Config(format!(
                    "ego3d_patch_reso {} must divide vision_config.patch_size {}",
                    self.ego3d_patch_reso, self.vision_config.patch_size
                )));
            }
        }
        Ok(())
    }

    /// Reads and validates a `config.json`; a key of the wrong type is an error naming the key.
    pub fn from_file(path: &Path) -> Result<Self> {
        let cfg: Self = read_json(path)?;
        cfg.validate()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use st_core::json::parse_json;

    #[test]
    fn presets_validate_and_defaults_match_hf() {
        SpatialVlaConfig::spatialvla_4b().validate().unwrap();
        SpatialVlaConfig::tiny().validate().unwrap();
        SpatialVlaConfig::small().validate().unwrap();
        let cfg: SpatialVlaConfig = parse_json(
            Path::new("c.json"),
            r#"{"vision_config": {}, "text_config": {"hidden_size": 2048}, "projection_dim": 2048}"#,
        )
        .unwrap();
        assert_eq!(cfg.text_config.num_hidden_layers, 26);
        assert_eq!(cfg.text_config.final_logit_softcapping, Some(30.0));
        assert_eq!(cfg.vision_config.patch_size, 16);
    }

    #[test]
    fn wrong_type_names_the_key() {
        let err = parse_json::<SpatialVlaConfig>(
            Path::new("config.json"),
            r#"{"vision_config": {}, "text_config": {"num_hidden_layers": "two"}}"#,
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("text_config.num_hidden_layers"), "{err}");
        assert!(err.contains("config.json"), "{err}");
    }

    #[test]
    fn integral_floats_are_written_as_hf_integers() {
        let mut g = Gemma2Config::spatialvla_4b();
        let v = serde_json::to_value(&g).unwrap();
        assert!(v["query_pre_attn_scalar"].is_i64(), "{v}");
        assert_eq!(v["query_pre_attn_scalar"], 256);
        let back: Gemma2Config = serde_json::from_value(v).unwrap();
        assert_eq!(back, g);
        g.query_pre_attn_scalar = 16.5;
        assert_eq!(
            serde_json::to_value(&g).unwrap()["query_pre_attn_scalar"],
            16.5
        );
    }
}
