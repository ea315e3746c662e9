//! `ZoeDepthConfig` and its BEiT `backbone_config`, with serde names equal to the keys of HF
//! `config.json` and the defaults of transformers 4.47's configuration classes.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};
use st_core::json::read_json;

fn d_beit_hidden() -> usize {
    768
}
fn d_beit_layers() -> usize {
    12
}
fn d_beit_heads() -> usize {
    12
}
fn d_beit_inter() -> usize {
    3072
}
fn d_gelu() -> String {
    "gelu".to_string()
}
fn d_beit_eps() -> f64 {
    1e-12
}
fn d_224() -> usize {
    224
}
fn d_16() -> usize {
    16
}
fn d_3() -> usize {
    3
}
fn d_layer_scale() -> f64 {
    0.1
}
fn d_true() -> bool {
    true
}
fn d_beit_type() -> String {
    "beit".to_string()
}

/// The BEiT backbone (`BeitConfig` as a backbone: `out_indices`, `reshape_hidden_states`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BeitConfig {
    /// Must be `beit`.
    #[serde(default = "d_beit_type")]
    pub model_type: String,
    /// Width.
    #[serde(default = "d_beit_hidden")]
    pub hidden_size: usize,
    /// Number of layers.
    #[serde(default = "d_beit_layers")]
    pub num_hidden_layers: usize,
    /// Number of attention heads.
    #[serde(default = "d_beit_heads")]
    pub num_attention_heads: usize,
    /// MLP width.
    #[serde(default = "d_beit_inter")]
    pub intermediate_size: usize,
    /// MLP activation (`gelu`, exact).
    #[serde(default = "d_gelu")]
    pub hidden_act: String,
    /// LayerNorm epsilon.
    #[serde(default = "d_beit_eps")]
    pub layer_norm_eps: f64,
    /// Pre-training image side (sets the relative position bias window).
    #[serde(default = "d_224")]
    pub image_size: usize,
    /// Patch side.
    #[serde(default = "d_16")]
    pub patch_size: usize,
    /// Input channels.
    #[serde(default = "d_3")]
    pub num_channels: usize,
    /// Learned absolute position embeddings.
    #[serde(default)]
    pub use_absolute_position_embeddings: bool,
    /// A relative position bias table per layer.
    #[serde(default)]
    pub use_relative_position_bias: bool,
    /// One relative position bias table shared by all layers.
    #[serde(default)]
    pub use_shared_relative_position_bias: bool,
    /// Layer scale init (> 0: `lambda_1`, `lambda_2` exist).
    #[serde(default = "d_layer_scale")]
    pub layer_scale_init_value: f64,
    /// Which hidden states are the features (0 = embeddings, i = after layer i).
    #[serde(default)]
    pub out_indices: Option<Vec<usize>>,
    /// The same as stage names (`stageN`), used when `out_indices` is absent.
    #[serde(default)]
    pub out_features: Option<Vec<String>>,
    /// Must be false for ZoeDepth (features stay token sequences).
    #[serde(default = "d_true")]
    pub reshape_hidden_states: bool,
    /// FPN on top of the backbone (unsupported; ZoeDepth does not use it).
    #[serde(default)]
    pub add_fpn: bool,
}

impl BeitConfig {
    /// Patches per side at the pre-training size.
    #[must_use]
    pub fn window(&self) -> usize {
        self.image_size / self.patch_size
    }

    /// The feature indices (from `out_indices`, else `out_features`, else the last layer).
    pub fn feature_indices(&self) -> Result<Vec<usize>> {
        if let Some(ix) = &self.out_indices {
            return Ok(ix.clone());
        }
        if let Some(names) = &self.out_features {
            return names
                .iter()
                .map(|n| {
                    if n == "stem" {
                        return Ok(0);
                    }
                    n.strip_prefix("stage")
                        .and_then(|s| s.parse::<usize>().ok())
                        .ok_or_else(|| {
                            ModelError::Config(format!(
                                "backbone_config.out_features: bad stage name `{n}`"
                            ))
                        })
                })
                .collect();
        }
        Ok(vec![self.num_hidden_layers])
    }

    /// BEiT-L/16 at 384 as in `Intel/zoedepth-nyu-kitti`.
    #[must_use]
    pub fn large_384() -> Self {
        Self {
            model_type: d_beit_type(),
            hidden_size: 1024,
            num_hidden_layers: 24,
            num_attention_heads: 16,
            intermediate_size: 4096,
            hidden_act: d_gelu(),
            layer_norm_eps: 1e-12,
            image_size: 384,
            patch_size: 16,
            num_channels: 3,
            use_absolute_position_embeddings: false,
            use_relative_position_bias: true,
            use_shared_relative_position_bias: false,
            layer_scale_init_value: 0.1,
            out_indices: Some(vec![6, 12, 18, 24]),
            out_features: None,
            reshape_hidden_states: false,
            add_fpn: false,
        }
    }
}

/// One metric head's bins (`bin_configurations[i]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BinConfiguration {
    /// Head name (`nyu`, `kitti`); needed with several heads.
    #[serde(default)]
    pub name: Option<String>,
    /// Number of bins.
    pub n_bins: usize,
    /// Smallest depth in metres.
    pub min_depth: f64,
    /// Largest depth in metres.
    pub max_depth: f64,
}

fn d_beit_large() -> BeitConfig {
    BeitConfig::large_384()
}
fn d_zoe_type() -> String {
    "zoedepth".to_string()
}
fn d_bn_eps() -> f64 {
    1e-5
}
fn d_readout() -> String {
    "project".to_string()
}
fn d_factors() -> Vec<f64> {
    vec![4.0, 2.0, 1.0, 0.5]
}
fn d_neck() -> Vec<usize> {
    vec![96, 192, 384, 768]
}
fn d_256() -> usize {
    256
}
fn d_head_in() -> i64 {
    -1
}
fn d_32() -> usize {
    32
}
fn d_attractors() -> Vec<usize> {
    vec![16, 8, 4, 1]
}
fn d_128() -> usize {
    128
}
fn d_mean() -> String {
    "mean".to_string()
}
fn d_min_temp() -> f64 {
    0.0212
}
fn d_max_temp() -> f64 {
    50.0
}
fn d_softplus() -> String {
    "softplus".to_string()
}
fn d_bins() -> Vec<BinConfiguration> {
    vec![BinConfiguration {
        name: None,
        n_bins: 64,
        min_depth: 1e-3,
        max_depth: 10.0,
    }]
}

#[allow(clippy::cast_possible_truncation, clippy::trivially_copy_pass_by_ref)]
fn ser_factors<S: serde::Serializer>(v: &[f64], s: S) -> std::result::Result<S::Ok, S::Error> {
    use serde::ser::SerializeSeq;
    let mut seq = s.serialize_seq(Some(v.len()))?;
    for &f in v {
        if f.fract() == 0.0 && f.abs() < 1e9 {
            seq.serialize_element(&(f as i64))?;
        } else {
            seq.serialize_element(&f)?;
        }
    }
    seq.end()
}

/// `ZoeDepthConfig` (`model_type: zoedepth`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ZoeDepthConfig {
    /// `zoedepth`.
    #[serde(default = "d_zoe_type")]
    pub model_type: String,
    /// The BEiT backbone.
    #[serde(default = "d_beit_large")]
    pub backbone_config: BeitConfig,
    /// Activation of the readout projection (`gelu`).
    #[serde(default = "d_gelu")]
    pub hidden_act: String,
    /// BatchNorm epsilon of the fusion residual units.
    #[serde(default = "d_bn_eps")]
    pub batch_norm_eps: f64,
    /// How the CLS token enters the features: `project` or `ignore`.
    #[serde(default = "d_readout")]
    pub readout_type: String,
    /// Up/down-sampling of each reassembled feature map (whole factors are written as
    /// integers: HF uses them as kernel sizes).
    #[serde(default = "d_factors", serialize_with = "ser_factors")]
    pub reassemble_factors: Vec<f64>,
    /// Channels of each reassembled feature map.
    #[serde(default = "d_neck")]
    pub neck_hidden_sizes: Vec<usize>,
    /// Channels of the fusion stage.
    #[serde(default = "d_256")]
    pub fusion_hidden_size: usize,
    /// Which fused map the relative head reads (negative counts from the end).
    #[serde(default = "d_head_in")]
    pub head_in_index: i64,
    /// BatchNorm in the fusion residual units.
    #[serde(default)]
    pub use_batch_norm_in_fusion_residual: bool,
    /// Bias in the fusion residual convolutions (default: without batch norm).
    #[serde(default)]
    pub use_bias_in_fusion_residual: Option<bool>,
    /// Channels of the relative head's features.
    #[serde(default = "d_32")]
    pub num_relative_features: usize,
    /// A 256-channel 3x3 projection before the relative head.
    #[serde(default)]
    pub add_projection: bool,
    /// Channels of the bottleneck (= `fusion_hidden_size`).
    #[serde(default = "d_256")]
    pub bottleneck_features: usize,
    /// Attractors per stage (single-head models).
    #[serde(default = "d_attractors")]
    pub num_attractors: Vec<usize>,
    /// Width of the bin embeddings.
    #[serde(default = "d_128")]
    pub bin_embedding_dim: usize,
    /// `mean` or `sum` over the attractors.
    #[serde(default = "d_mean")]
    pub attractor_kind: String,
    /// Lowest temperature of the log-binomial.
    #[serde(default = "d_min_temp")]
    pub min_temp: f64,
    /// Highest temperature of the log-binomial.
    #[serde(default = "d_max_temp")]
    pub max_temp: f64,
    /// `softplus` (the only kind with released checkpoints).
    #[serde(default = "d_softplus")]
    pub bin_centers_type: String,
    /// One metric head per entry; with several, a router picks one.
    #[serde(default = "d_bins")]
    pub bin_configurations: Vec<BinConfiguration>,
    /// Router transformer layers (the HF code runs exactly 4).
    #[serde(default)]
    pub num_patch_transformer_layers: Option<usize>,
    /// Router transformer width (the HF classifier expects 128).
    #[serde(default)]
    pub patch_transformer_hidden_size: Option<usize>,
    /// Router transformer MLP width.
    #[serde(default)]
    pub patch_transformer_intermediate_size: Option<usize>,
    /// Router transformer heads.
    #[serde(default)]
    pub patch_transformer_num_attention_heads: Option<usize>,
}

/// The router's transformer dimensions, resolved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RouterDims {
    /// Layers (4).
    pub layers: usize,
    /// Width (128).
    pub hidden: usize,
    /// MLP width.
    pub intermediate: usize,
    /// Heads.
    pub heads: usize,
}

impl ZoeDepthConfig {
    /// `Intel/zoedepth-nyu-kitti`: BEiT-L/16 at 384, NYU (<= 10 m) and KITTI (<= 80 m) heads.
    #[must_use]
    pub fn nyu_kitti() -> Self {
        Self {
            model_type: d_zoe_type(),
            backbone_config: BeitConfig::large_384(),
            hidden_act: d_gelu(),
            batch_norm_eps: 1e-5,
            readout_type: d_readout(),
            reassemble_factors: d_factors(),
            neck_hidden_sizes: vec![256, 512, 1024, 1024],
            fusion_hidden_size: 256,
            head_in_index: -1,
            use_batch_norm_in_fusion_residual: false,
            use_bias_in_fusion_residual: None,
            num_relative_features: 32,
            add_projection: false,
            bottleneck_features: 256,
            num_attractors: d_attractors(),
            bin_embedding_dim: 128,
            attractor_kind: d_mean(),
            min_temp: 0.0212,
            max_temp: 50.0,
            bin_centers_type: d_softplus(),
            bin_configurations: vec![
                BinConfiguration {
                    name: Some("nyu".into()),
                    n_bins: 64,
                    min_depth: 1e-3,
                    max_depth: 10.0,
                },
                BinConfiguration {
                    name: Some("kitti".into()),
                    n_bins: 64,
                    min_depth: 1e-3,
                    max_depth: 80.0,
                },
            ],
            num_patch_transformer_layers: Some(4),
            patch_transformer_hidden_size: Some(128),
            patch_transformer_intermediate_size: Some(1024),
            patch_transformer_num_attention_heads: Some(4),
        }
    }

    /// A tiny two-head model for tests: BEiT width 32 with 4 layers at 64 px (patch 16), neck
    /// 8..32 channels, fusion 16, nyu (8 bins) and kitti (12 bins) heads.
    #[must_use]
    pub fn tiny() -> Self {
        let mut c = Self::nyu_kitti();
        c.backbone_config = BeitConfig {
            hidden_size: 32,
            num_hidden_layers: 4,
            num_attention_heads: 4,
            intermediate_size: 64,
            image_size: 64,
            out_indices: Some(vec![1, 2, 3, 4]),
            ..BeitConfig::large_384()
        };
        c.neck_hidden_sizes = vec![8, 16, 24, 32];
        c.fusion_hidden_size = 16;
        c.bottleneck_features = 16;
        c.num_relative_features = 8;
        c.bin_embedding_dim = 16;
        c.num_attractors = vec![4, 3, 2, 1];
        c.bin_configurations[0].n_bins = 8;
        c.bin_configurations[1].n_bins = 12;
        c.patch_transformer_intermediate_size = Some(32);
        c
    }

    /// A preset by name: `nyu_kitti` (or `zoedepth-nyu-kitti`) or `tiny`.
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "nyu_kitti" | "zoedepth-nyu-kitti" | "zoedepth_nyu_kitti" => Ok(Self::nyu_kitti()),
            "tiny" | "zoedepth-tiny" | "zoedepth_tiny" => Ok(Self::tiny()),
            other => Err(ModelError::Config(format!(
                "unknown ZoeDepth preset `{other}` (expected nyu_kitti or tiny)"
            ))),
        }
    }

    /// Whether a router picks one of several heads.
    #[must_use]
    pub fn multi_head(&self) -> bool {
        self.bin_configurations.len() > 1
    }

    /// The router's dimensions (several heads only).
    pub fn router(&self) -> Result<RouterDims> {
        let get = |v: Option<usize>, key: &str| {
            v.ok_or_else(|| ModelError::Config(format!("{key} is required with several heads")))
        };
        Ok(RouterDims {
            layers: get(
                self.num_patch_transformer_layers,
                "num_patch_transformer_layers",
            )?,
            hidden: get(
                self.patch_transformer_hidden_size,
                "patch_transformer_hidden_size",
            )?,
            intermediate: get(
                self.patch_transformer_intermediate_size,
                "patch_transformer_intermediate_size",
            )?,
            heads: get(
                self.patch_transformer_num_attention_heads,
                "patch_transformer_num_attention_heads",
            )?,
        })
    }

    /// Checks what this implementation (and the HF code it mirrors) supports.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(ModelError::Config(m));
        let b = &self.backbone_config;
        if b.model_type != "beit" {
            return bad(format!(
                "backbone_config.model_type `{}`: only beit is supported",
                b.model_type
            ));
        }
        if b.patch_size == 0 || b.num_attention_heads == 0 {
            return bad("backbone_config: patch_size and num_attention_heads must be > 0".into());
        }
        if !b.hidden_size.is_multiple_of(b.num_attention_heads) {
            return bad(format!(
                "backbone_config.hidden_size {} is not a multiple of num_attention_heads {}",
                b.hidden_size, b.num_attention_heads
            ));
        }
        if b.reshape_hidden_states || b.add_fpn {
            return bad(
                "backbone_config: reshape_hidden_states and add_fpn must be false for ZoeDepth"
                    .into(),
            );
        }
        if b.hidden_act != "gelu" || self.hidden_act != "gelu" {
            return bad("hidden_act: only gelu is supported".into());
        }
        let ix = b.feature_indices()?;
        if ix.len() != 4 || self.neck_hidden_sizes.len() != 4 || self.reassemble_factors.len() != 4
        {
            return bad(
                "ZoeDepth needs 4 backbone features, 4 neck_hidden_sizes, 4 reassemble_factors"
                    .into(),
            );
        }
        if let Some(&i) = ix.iter().find(|&&i| i > b.num_hidden_layers) {
            return bad(format!(
                "backbone_config.out_indices: {i} > num_hidden_layers {}",
                b.num_hidden_layers
            ));
        }
        for &f in &self.reassemble_factors {
            let ok = f == 1.0 || (f > 1.0 && f.fract() == 0.0) || (f < 1.0 && f > 0.0);
            if !ok {
                return bad(format!("reassemble factor {f} unsupported"));
            }
        }
        if !matches!(self.readout_type.as_str(), "project" | "ignore") {
            return bad(format!(
                "readout_type `{}`: only project and ignore are supported",
                self.readout_type
            ));
        }
        if self.bin_centers_type != "softplus" {
            return bad(format!(
                "bin_centers_type `{}`: only softplus is supported",
                self.bin_centers_type
            ));
        }
        if !matches!(self.attractor_kind.as_str(), "mean" | "sum") {
            return bad(format!("attractor_kind `{}`", self.attractor_kind));
        }
        if self.bottleneck_features != self.fusion_hidden_size {
            return bad(format!(
                "bottleneck_features {} must equal fusion_hidden_size {}",
                self.bottleneck_features, self.fusion_hidden_size
            ));
        }
        if self.bin_configurations.is_empty() {
            return bad("bin_configurations is empty".into());
        }
        if self.multi_head() {
            let r = self.router()?;
            if r.layers < 4 || r.hidden != 128 || r.heads == 0 || r.hidden % r.heads != 0 {
                return bad(format!(
                    "router: the HF code runs 4 layers of width 128 (got {} layers, width {}, \
                     {} heads)",
                    r.layers, r.hidden, r.heads
                ));
            }
            if self.bin_configurations.iter().any(|c| c.name.is_none()) {
                return bad("bin_configurations: every head needs a name".into());
            }
        } else if self.num_attractors.len() != 4 {
            return bad("num_attractors must have 4 entries".into());
        }
        Ok(())
    }

    /// Reads and validates a `config.json` (`model_type: zoedepth`).
    pub fn from_file(path: &Path) -> Result<Self> {
        let cfg: Self = read_json(path)?;
        if cfg.model_type != "zoedepth" {
            return Err(ModelError::Config(format!(
                "{}: model_type `{}`, expected zoedepth",
                path.display(),
                cfg.model_type
            )));
        }
        cfg.validate()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_out_features_parse() {
        ZoeDepthConfig::nyu_kitti().validate().unwrap();
        ZoeDepthConfig::tiny().validate().unwrap();
        let b = BeitConfig {
            out_indices: None,
            out_features: Some(vec!["stage1".into(), "stage3".into()]),
            ..BeitConfig::large_384()
        };
        assert_eq!(b.feature_indices().unwrap(), vec![1, 3]);
        let mut c = ZoeDepthConfig::tiny();
        c.bin_centers_type = "normed".into();
        assert!(c.validate().unwrap_err().to_string().contains("normed"));
    }
}
