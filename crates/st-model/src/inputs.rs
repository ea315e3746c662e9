//! Building [`ModelInputs`] from a named-tensor file (`stvla model forward --inputs`), with
//! errors that name the tensor and say what was expected.

use std::collections::HashMap;

use candle_core::{DType, Tensor};

use crate::config::{ModelKind, SpatialVlaConfig};
use crate::error::{ModelError, Result};
use crate::models::spatialvla::ModelInputs;

fn bad(name: &str, message: String) -> ModelError {
    ModelError::Input {
        name: name.to_string(),
        message,
    }
}

fn is_float(t: &Tensor) -> bool {
    matches!(
        t.dtype(),
        DType::F32 | DType::F16 | DType::BF16 | DType::F64
    )
}

fn is_int(t: &Tensor) -> bool {
    matches!(
        t.dtype(),
        DType::I64 | DType::U32 | DType::U8 | DType::I32 | DType::I16
    )
}

/// Validates and converts `pixel_values` [B_img, 3, S, S] (floats in [0, 1]), `input_ids` [B, T]
/// (integers below the vocabulary size), and the optional `depth` [B_img, S, S] (metres),
/// `intrinsics` (or `intrinsic`) [B_img, 3, 3] and `attention_mask` [B, T]. `prefix_len`, when
/// given, is a scalar or 1-element integer tensor.
pub fn inputs_from_tensors(
    t: &HashMap<String, Tensor>,
    cfg: &SpatialVlaConfig,
) -> Result<ModelInputs> {
    let vc = &cfg.vision_config;
    let s = vc.image_size;
    let px = t.get("pixel_values").ok_or_else(|| {
        bad(
            "pixel_values",
            format!("missing (expected [B, 3, {s}, {s}] in [0, 1])"),
        )
    })?;
    let dims = px.dims().to_vec();
    if !is_float(px)
        || dims.len() != 4
        || dims[1] != vc.num_channels
        || dims[2] != s
        || dims[3] != s
    {
        return Err(bad(
            "pixel_values",
            format!(
                "expected float [B, {}, {s}, {s}], got {:?} {:?}",
                vc.num_channels,
                px.dtype(),
                dims
            ),
        ));
    }
    let b_img = dims[0];
    let ids = t
        .get("input_ids")
        .ok_or_else(|| bad("input_ids", "missing (expected int64 [B, T])".into()))?;
    if !is_int(ids) || ids.rank() != 2 {
        return Err(bad(
            "input_ids",
            format!(
                "expected integer [B, T], got {:?} {:?}",
                ids.dtype(),
                ids.dims()
            ),
        ));
    }
    let ids64 = ids.to_dtype(DType::I64)?;
    let v: Vec<i64> = ids64.flatten_all()?.to_vec1()?;
    let vocab = cfg.text_config.vocab_size as i64;
    if let Some(x) = v.iter().find(|&&x| x < 0 || x >= vocab) {
        return Err(bad("input_ids", format!("id {x} outside [0, {vocab})")));
    }
    let (b, tl) = ids.dims2()?;
    if b == 0 || b_img % b != 0 {
        return Err(bad(
            "pixel_values",
            format!("{b_img} images for a batch of {b} prompts (expected a multiple)"),
        ));
    }
    let input_ids = ids64.to_dtype(DType::U32)?;
    let depth = match t.get("depth") {
        None => None,
        Some(d) => {
            if !is_float(d) || d.dims() != [b_img, s, s] {
                return Err(bad(
                    "depth",
                    format!(
                        "expected float [{b_img}, {s}, {s}] metres, got {:?} {:?}",
                        d.dtype(),
                        d.dims()
                    ),
                ));
            }
            Some(d.to_dtype(DType::F32)?)
        }
    };
    let k = t.get("intrinsics").or_else(|| t.get("intrinsic"));
    let intrinsics = match k {
        None => None,
        Some(k) => {
            if !is_float(k) || k.dims() != [b_img, 3, 3] {
                return Err(bad(
                    "intrinsics",
                    format!(
                        "expected float [{b_img}, 3, 3], got {:?} {:?}",
                        k.dtype(),
                        k.dims()
                    ),
                ));
            }
            let k = k.to_dtype(DType::F32)?;
            crate::models::ego3d::check_intrinsics(&k)
                .map_err(|e| bad("intrinsics", e.to_string()))?;
            Some(k)
        }
    };
    if cfg.kind() == ModelKind::SpatialVla && (depth.is_none() || intrinsics.is_none()) {
        return Err(bad(
            if depth.is_none() {
                "depth"
            } else {
                "intrinsics"
            },
            "required by a SpatialVLA checkpoint (ZoeDepth is not run by `forward`: give `depth` [B, S, S] \
             metres and `intrinsics` [B, 3, 3] scaled to the input size)"
                .into(),
        ));
    }
    let attention_mask = match t.get("attention_mask") {
        None => None,
        Some(m) => {
            if !is_int(m) || m.dims() != [b, tl] {
                return Err(bad(
                    "attention_mask",
                    format!(
                        "expected integer [{b}, {tl}], got {:?} {:?}",
                        m.dtype(),
                        m.dims()
                    ),
                ));
            }
            Some(m.to_dtype(DType::F32)?)
        }
    };
    let prefix_len = match t.get("prefix_len") {
        None => None,
        Some(p) => {
            let v: Vec<i64> = p.to_dtype(DType::I64)?.flatten_all()?.to_vec1()?;
            match v.as_slice() {
                [n] if *n >= 0 => Some(*n as usize),
                _ => {
                    return Err(bad(
                        "prefix_len",
                        "expected one non-negative integer".into(),
                    ))
                }
            }
        }
    };
    Ok(ModelInputs {
        input_ids,
        pixel_values: px.to_dtype(DType::F32)?,
        depth,
        intrinsics,
        attention_mask,
        prefix_len,
    })
}
