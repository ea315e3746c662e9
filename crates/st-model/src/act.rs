//! One policy step: RGB + depth + instruction -> 12 greedy action tokens -> the decoded,
//! un-normalised 4 x 7 action chunk.

use std::sync::atomic::AtomicBool;

use candle_core::Tensor;
use st_core::{DepthMap, Rgb8Image};

use crate::action_tokenizer::{unnormalize, ActionTokenizer};
use crate::error::{ModelError, Result};
use crate::models::spatialvla::{ModelInputs, SpatialVla};
use crate::preprocess;
use crate::processor::ProcessorConfig;
use crate::prompt::{prompt_ids, InputMode};

/// What one step needs besides the model.
#[derive(Debug, Clone)]
pub struct ActRequest<'a> {
    /// Camera image (any size; area-resized to the model input).
    pub rgb: &'a Rgb8Image,
    /// Depth in metres (raw or traced), same camera.
    pub depth: &'a DepthMap,
    /// The TraceVLA traced image, for [`InputMode::TraceVla`].
    pub traced_rgb: Option<&'a Rgb8Image>,
    /// Tokenised lower-cased instruction followed by `"\n"` (no bos).
    pub text_ids: Vec<u32>,
    /// Key of `intrinsic_config` (falls back to `default`).
    pub intrinsics_key: String,
    /// Key of `statistics` for un-normalisation.
    pub unnorm_key: String,
    /// Single image or TraceVLA-style.
    pub mode: InputMode,
    /// Once set, generation stops with an error (a server's client left).
    pub cancel: Option<&'a AtomicBool>,
}

/// The result of one step.
#[derive(Debug, Clone)]
pub struct ActOutput {
    /// The generated ids.
    pub token_ids: Vec<u32>,
    /// Normalised actions (bin midpoints).
    pub normalized: Vec<[f64; 7]>,
    /// Un-normalised actions with the dataset statistics.
    pub actions: Vec<[f64; 7]>,
    /// Generated ids that fell outside their slot and were clipped.
    pub clipped: usize,
}

/// Runs one step.
pub fn act(
    model: &SpatialVla,
    processor: &ProcessorConfig,
    req: &ActRequest<'_>,
) -> Result<ActOutput> {
    let cfg = model.config();
    let dev = model.device();
    let s = cfg.vision_config.image_size;
    let k_entry = processor
        .intrinsic_config
        .get(&req.intrinsics_key)
        .or_else(|| processor.intrinsic_config.get("default"))
        .ok_or_else(|| {
            ModelError::Action(format!(
                "intrinsics key `{}` (and `default`) not in processor_config intrinsic_config",
                req.intrinsics_key
            ))
        })?;
    if (req.depth.width, req.depth.height) != (req.rgb.width, req.rgb.height) {
        return Err(ModelError::Input {
            name: "depth".into(),
            message: format!(
                "{}x{} does not match the {}x{} image (depth must be aligned with it)",
                req.depth.width, req.depth.height, req.rgb.width, req.rgb.height
            ),
        });
    }
    let stats = processor.stats(&req.unnorm_key)?;
    let k = k_entry.scaled(s, s);
    let kf: Vec<f32> = k.iter().flatten().map(|&v| v as f32).collect();
    let mut images = vec![preprocess::rgb_to_pixels(req.rgb, s, &dev)?];
    if let InputMode::TraceVla { .. } = req.mode {
        let traced = req
            .traced_rgb
            .ok_or_else(|| ModelError::Action("TraceVLA mode needs the traced image".into()))?;
        images.push(preprocess::rgb_to_pixels(traced, s, &dev)?);
    }
    let n_img = images.len();
    let pixel_values = Tensor::cat(&images, 0)?;
    let d = preprocess::depth_to_tensor(req.depth, s, &dev)?;
    let depth = Tensor::cat(&vec![d; n_img], 0)?;
    let k1 = Tensor::from_vec(kf, (1, 3, 3), &dev)?;
    let intrinsics = Tensor::cat(&vec![k1; n_img], 0)?;
    let ids = prompt_ids(
        req.mode,
        cfg.image_token_index,
        cfg.vision_config.num_patches(),
        cfg.bos_token_id,
        &req.text_ids,
    );
    let t = ids.len();
    let inputs = ModelInputs {
        input_ids: Tensor::from_vec(ids, (1, t), &dev)?,
        pixel_values,
        depth: Some(depth),
        intrinsics: Some(intrinsics),
        attention_mask: None,
        prefix_len: None,
    };
    let chunk = processor.action_chunk_size;
    let (gen, _) = model.generate_greedy_cancellable(&inputs, 3 * chunk, false, req.cancel)?;
    let token_ids = gen.into_iter().next().unwrap_or_default();
    let tok = ActionTokenizer::new(&processor.bin_policy, cfg.action_token_begin_idx);
    let dec = tok.decode_chunk(&token_ids, chunk)?;
    let actions = dec.actions.iter().map(|a| unnormalize(a, stats)).collect();
    Ok(ActOutput {
        token_ids,
        normalized: dec.actions,
        actions,
        clipped: dec.clipped,
    })
}
