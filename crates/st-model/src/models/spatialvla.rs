//! The SpatialVLA / ST-VLA composition (upstream `SpatialVLAForConditionalGeneration`) and plain
//! PaliGemma(2): SigLIP on `(x - 0.5) / 0.5`, plus the Ego3D embedding of the (traced) depth for
//! SpatialVLA, the projector divided by sqrt(text hidden), the image features scattered into the
//! `<image>` positions of the token embeddings, action ids embedded by `spatial_embed_tokens`, and
//! Gemma2 with the prefix-LM mask and 1-based positions.
//!
//! Weight names: `vision_tower.vision_model.*`, `multi_modal_projector.linear`,
//! `position_embedding_3d.position_embedding_head.{0,1,3}`, `spatial_embed_tokens`,
//! `language_model.{model.*, lm_head}`. ZoeDepth (`vision_zoe_model.*`) is a separate model
//! ([`crate::models::zoedepth`], loaded by `Checkpoint::load_zoedepth`): the depth map is an input
//! here, so ST-VLA's traced depth can be passed in place of the estimate.

use std::sync::atomic::{AtomicBool, Ordering};

use candle_core::{DType, Module, Result, Tensor, D};
use candle_nn::{Embedding, VarBuilder};

use crate::config::{ModelKind, SpatialVlaConfig};
use crate::lora::{self, Linear};
use crate::models::ego3d::{self, Ego3dPositionEmbedding};
use crate::models::gemma2::{Gemma2, KvCache, MaskKind};
use crate::models::siglip::{self, LinearVisitor, VisionModel};
use crate::ops::OpsMode;

/// Every intermediate of the image path, for parity checks.
#[derive(Debug, Clone)]
pub struct ImageFeatures {
    /// SigLIP last hidden state [B, N, Dv].
    pub siglip: Tensor,
    /// Ego3D point groups [B, N, 3 reso^2] (SpatialVLA only).
    pub ego3d_xyz: Option<Tensor>,
    /// Ego3D embedding [B, N, Dv] (SpatialVLA only).
    pub ego3d: Option<Tensor>,
    /// Projector output before the division [B, N, D].
    pub projector_out: Tensor,
    /// Projected image tokens [B, N, D] (`projector_out / sqrt(D)`).
    pub image_features: Tensor,
}

/// Output of a full forward pass.
#[derive(Debug, Clone)]
pub struct ForwardOutput {
    /// Logits [B, T, V] (soft-capped).
    pub logits: Tensor,
    /// The image path's intermediates.
    pub image: ImageFeatures,
}

/// The inputs of one forward pass.
#[derive(Debug, Clone)]
pub struct ModelInputs {
    /// Token ids [B, T] (u32); `<image>` placeholders are filled in order from the images.
    pub input_ids: Tensor,
    /// Pixels [B_img, 3, S, S] in [0, 1]; B_img = B x images per prompt (2 for TraceVLA mode).
    pub pixel_values: Tensor,
    /// Depth [B_img, S, S] in metres (traced for ST-VLA); required by SpatialVLA.
    pub depth: Option<Tensor>,
    /// Intrinsics [B_img, 3, 3] scaled to the model input size; required with `depth`.
    pub intrinsics: Option<Tensor>,
    /// Key padding mask [B, T] (1 keep, 0 pad); `None` keeps all.
    pub attention_mask: Option<Tensor>,
    /// Length of the bidirectional prefix; `None` makes the whole sequence the prefix (what the
    /// reference does at inference). Training passes the prompt length so the suffix is causal.
    pub prefix_len: Option<usize>,
}

/// SpatialVLA (with Ego3D and spatial tokens) or PaliGemma (without).
#[derive(Debug, Clone)]
pub struct SpatialVla {
    cfg: SpatialVlaConfig,
    vision_tower: VisionModel,
    projector: Linear,
    position_embedding_3d: Option<Ego3dPositionEmbedding>,
    spatial_embed_tokens: Option<Embedding>,
    language_model: Gemma2,
}

impl SpatialVla {
    /// Builds the model from a checkpoint tree (the root prefix).
    pub fn new(cfg: &SpatialVlaConfig, mode: OpsMode, vb: VarBuilder) -> Result<Self> {
        let vcfg = &cfg.vision_config;
        let vision_tower = VisionModel::new(vcfg, mode, vb.pp("vision_tower").pp("vision_model"))?;
        let projector = lora::linear(
            vcfg.hidden_size,
            cfg.projection_dim,
            vb.pp("multi_modal_projector").pp("linear"),
        )?;
        let spatial = cfg.kind() == ModelKind::SpatialVla;
        let position_embedding_3d = if spatial {
            Some(Ego3dPositionEmbedding::new(
                3 * cfg.ego3d_patch_reso * cfg.ego3d_patch_reso,
                cfg.n_freqs,
                vcfg.hidden_size,
                mode,
                vb.pp("position_embedding_3d"),
            )?)
        } else {
            None
        };
        let spatial_embed_tokens = if spatial && cfg.use_spatial_token {
            Some(candle_nn::embedding(
                cfg.spatial_token_num,
                cfg.text_config.hidden_size,
                vb.pp("spatial_embed_tokens"),
            )?)
        } else {
            None
        };
        let language_model = Gemma2::new(&cfg.text_config, mode, vb.pp("language_model"))?;
        Ok(Self {
            cfg: cfg.clone(),
            vision_tower,
            projector,
            position_embedding_3d,
            spatial_embed_tokens,
            language_model,
        })
    }

    /// Visits every linear layer with its checkpoint module name (`vision_tower.vision_model.*`,
    /// `position_embedding_3d.*`, `multi_modal_projector.linear`, `language_model.*`), in that
    /// fixed order; the callback may replace the layer (LoRA, merging).
    pub fn for_each_linear(&mut self, f: &mut LinearVisitor<'_>) -> Result<()> {
        self.vision_tower
            .for_each_linear("vision_tower.vision_model", f)?;
        if let Some(pe) = &mut self.position_embedding_3d {
            pe.for_each_linear("position_embedding_3d", f)?;
        }
        f("multi_modal_projector.linear", &mut self.projector)?;
        self.language_model.for_each_linear("language_model", f)
    }

    /// The device of the weights.
    #[must_use]
    pub fn device(&self) -> candle_core::Device {
        self.projector.weight().device().clone()
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &SpatialVlaConfig {
        &self.cfg
    }

    /// The text model.
    #[must_use]
    pub fn language_model(&self) -> &Gemma2 {
        &self.language_model
    }

    /// The vision tower.
    #[must_use]
    pub fn vision_tower(&self) -> &VisionModel {
        &self.vision_tower
    }

    /// The image path: SigLIP (+ Ego3D of `depth` with `intrinsics`) -> projector -> / sqrt(D).
    pub fn image_features(
        &self,
        pixel_values: &Tensor,
        depth: Option<&Tensor>,
        intrinsics: Option<&Tensor>,
    ) -> Result<ImageFeatures> {
        let dtype = self.projector.weight().dtype();
        let px = pixel_values.to_dtype(dtype)?;
        let siglip = self.vision_tower.forward(&siglip::normalize_pixels(&px)?)?;
        let (ego3d_xyz, ego3d) = match &self.position_embedding_3d {
            None => (None, None),
            Some(pe) => {
                let (Some(depth), Some(k)) = (depth, intrinsics) else {
                    candle_core::bail!(
                        "depth and intrinsics are required by a SpatialVLA model (ZoeDepth runs \
                         outside it: pass the depth map, e.g. from ZoeDepthEstimator)"
                    );
                };
                let xyz = ego3d::backproject_patch(
                    depth,
                    k,
                    self.cfg.vision_config.patch_size,
                    self.cfg.ego3d_patch_reso,
                )?
                .to_dtype(dtype)?;
                let e = pe.forward(&xyz)?;
                (Some(xyz), Some(e))
            }
        };
        let selected = match &ego3d {
            Some(e) => (&siglip + e)?,
            None => siglip.clone(),
        };
        let projector_out = self.projector.forward(&selected)?;
        let image_features = (&projector_out / (self.cfg.text_config.hidden_size as f64).sqrt())?;
        Ok(ImageFeatures {
            siglip,
            ego3d_xyz,
            ego3d,
            projector_out,
            image_features,
        })
    }

    /// Token embeddings of `ids` [B, T] with action ids taken from `spatial_embed_tokens`.
    pub fn embed_tokens(&self, ids: &Tensor) -> Result<Tensor> {
        let lm = &self.language_model;
        let Some(spatial) = &self.spatial_embed_tokens else {
            return lm.embed(ids);
        };
        let begin = self.cfg.action_token_begin_idx;
        let n = self.cfg.spatial_token_num as u32;
        let ids_v = ids.to_dtype(DType::U32)?;
        let is_action = ids_v.ge(begin)?.mul(&ids_v.lt(begin + n)?)?;
        let any = is_action
            .to_dtype(DType::U32)?
            .sum_all()?
            .to_scalar::<u32>()?
            > 0;
        let text = lm.embed(&ids_v)?;
        if !any {
            return Ok(text);
        }
        let shifted = (ids_v.to_dtype(DType::I64)? - f64::from(begin))?
            .clamp(0i64, i64::from(n) - 1)?
            .to_dtype(DType::U32)?;
        let act = spatial.forward(&shifted)?;
        let mask = is_action.unsqueeze(D::Minus1)?.broadcast_as(text.shape())?;
        mask.where_cond(&act, &text)
    }

    /// Input embeddings: token embeddings with the `<image>` positions replaced, in order, by the
    /// rows of `image_features` [B_img, N, D] (HF `masked_scatter`).
    pub fn input_embeds(&self, ids: &Tensor, image_features: &Tensor) -> Result<Tensor> {
        let (b, t) = ids.dims2()?;
        let tok = self.embed_tokens(ids)?;
        let d = tok.dim(D::Minus1)?;
        let feats = image_features.to_dtype(tok.dtype())?.reshape(((), d))?;
        let n_feats = feats.dim(0)?;
        let ids_v = ids.to_dtype(DType::U32)?.flatten_all()?.to_vec1::<u32>()?;
        let mut idx = Vec::with_capacity(b * t);
        let mut next = 0u32;
        for (i, &id) in ids_v.iter().enumerate() {
            if id == self.cfg.image_token_index {
                idx.push((b * t) as u32 + next);
                next += 1;
            } else {
                idx.push(i as u32);
            }
        }
        if next as usize != n_feats {
            candle_core::bail!(
                "input_ids: {next} <image> tokens (id {}) but the images give {n_feats} feature rows",
                self.cfg.image_token_index
            );
        }
        let table = Tensor::cat(&[&tok.reshape((b * t, d))?, &feats], 0)?;
        let idx = Tensor::from_vec(idx, b * t, ids.device())?;
        table.index_select(&idx, 0)?.reshape((b, t, d))
    }

    /// Refuses a sequence of `prompt` positions plus `new` generated ones that would run past
    /// the language model's `max_position_embeddings`.
    fn check_positions(&self, prompt: usize, new: usize) -> Result<()> {
        let max = self.cfg.text_config.max_position_embeddings;
        if prompt + new > max {
            candle_core::bail!(
                "input_ids: {prompt} prompt positions + {new} to generate exceed the model's \
                 max_position_embeddings ({max}); shorten the prompt"
            );
        }
        Ok(())
    }

    /// Full forward pass (no cache): logits [B, T, V] and the image intermediates.
    pub fn forward(&self, inputs: &ModelInputs) -> Result<ForwardOutput> {
        let (_, t) = inputs.input_ids.dims2()?;
        self.check_positions(t, 0)?;
        let image = self.image_features(
            &inputs.pixel_values,
            inputs.depth.as_ref(),
            inputs.intrinsics.as_ref(),
        )?;
        let embeds = self.input_embeds(&inputs.input_ids, &image.image_features)?;
        let mut cache = self.language_model.new_cache();
        let hidden = self.language_model.forward_embeds(
            &embeds,
            1,
            MaskKind::PrefixLm {
                prefix_len: inputs.prefix_len.unwrap_or(t),
            },
            inputs.attention_mask.as_ref(),
            &mut cache,
        )?;
        let logits = self.language_model.logits(&hidden)?;
        Ok(ForwardOutput { logits, image })
    }

    /// Greedy decoding of `max_new` tokens after the prompt (the whole prompt bidirectional,
    /// then one cached step per token), stopping early at eos when `stop_at_eos`. Returns the
    /// new ids per row and the raw logits of every step [B, steps, V].
    pub fn generate_greedy(
        &self,
        inputs: &ModelInputs,
        max_new: usize,
        stop_at_eos: bool,
    ) -> Result<(Vec<Vec<u32>>, Tensor)> {
        self.generate_greedy_cancellable(inputs, max_new, stop_at_eos, None)
    }

    /// [`SpatialVla::generate_greedy`] that gives up with an error once `cancel` is set (checked
    /// after the prompt's forward pass and before each generated token): a server stops the
    /// inference of a client that left.
    pub fn generate_greedy_cancellable(
        &self,
        inputs: &ModelInputs,
        max_new: usize,
        stop_at_eos: bool,
        cancel: Option<&AtomicBool>,
    ) -> Result<(Vec<Vec<u32>>, Tensor)> {
        let cancelled = || cancel.is_some_and(|c| c.load(Ordering::Relaxed));
        let (b, t) = inputs.input_ids.dims2()?;
        self.check_positions(t, max_new)?;
        let image = self.image_features(
            &inputs.pixel_values,
            inputs.depth.as_ref(),
            inputs.intrinsics.as_ref(),
        )?;
        let embeds = self.input_embeds(&inputs.input_ids, &image.image_features)?;
        let lm = &self.language_model;
        let mut cache: KvCache = lm.new_cache();
        let mut pad = inputs.attention_mask.clone();
        let hidden = lm.forward_embeds(
            &embeds,
            1,
            MaskKind::PrefixLm {
                prefix_len: inputs.prefix_len.unwrap_or(t),
            },
            pad.as_ref(),
            &mut cache,
        )?;
        let mut last = hidden.narrow(1, t - 1, 1)?;
        let mut out = vec![Vec::with_capacity(max_new); b];
        let mut step_logits = Vec::with_capacity(max_new);
        let mut done = vec![false; b];
        for _ in 0..max_new {
            if cancelled() {
                candle_core::bail!("generation cancelled");
            }
            let logits = lm.logits(&last)?; // [B, 1, V]
            let next = logits.argmax(D::Minus1)?.to_dtype(DType::U32)?; // [B, 1]
            step_logits.push(logits.to_dtype(DType::F32)?);
            let ids = next.flatten_all()?.to_vec1::<u32>()?;
            for (row, &id) in ids.iter().enumerate() {
                if !done[row] {
                    out[row].push(id);
                    done[row] = stop_at_eos && id == self.cfg.eos_token_id;
                }
            }
            if done.iter().all(|&d| d) || out.iter().all(|o| o.len() >= max_new) {
                break;
            }
            let emb = self.embed_tokens(&next)?;
            if let Some(p) = &pad {
                let ones = Tensor::ones((b, 1), p.dtype(), p.device())?;
                pad = Some(Tensor::cat(&[p, &ones], 1)?);
            }
            let pos = cache.len() + 1;
            last = lm.forward_embeds(&emb, pos, MaskKind::Causal, pad.as_ref(), &mut cache)?;
        }
        let steps = Tensor::cat(&step_logits, 1)?;
        Ok((out, steps))
    }
}
