//! The training loss on one example (teacher forcing: prompt + target action ids + eos, the
//! prompt bidirectional, the suffix causal), and the validation measures.
//!
//! - [`LossKind::Ce`]: mean cross-entropy over the 13 suffix positions (12 action ids, eos) on
//!   the full vocabulary, as SpatialVLA trains.
//! - [`LossKind::Mse`]: for each of the 12 action slots, softmax over that slot's ids only
//!   (translation, rotation or gripper), the expected normalised value under it (each id's bin
//!   midpoint, as decoding gives), and the mean squared error to the 4 x 7 target.

use candle_core::{DType, Device, Tensor, D};
use st_model::action_tokenizer::ActionTokenizer;
use st_model::models::gemma2::MaskKind;
use st_model::processor::BinPolicy;
use st_model::SpatialVla;

use crate::aux::AuxHead;
use crate::config::LossKind;
use crate::data::Example;
use crate::error::{Result, TrainError};

/// The decoded value of every action id, per slot, for the expected-action loss.
#[derive(Debug, Clone)]
pub struct SlotTables {
    begin: usize,
    n_trans: usize,
    n_rot: usize,
    /// [n_trans, 3]: x, y, z of each translation id.
    trans: Tensor,
    /// [n_rot, 3]: roll, pitch, yaw of each rotation id.
    rot: Tensor,
    tok: ActionTokenizer,
}

impl SlotTables {
    /// Tables for the grids `bins` with the first action id `begin`.
    pub fn new(bins: &BinPolicy, begin: u32) -> Result<Self> {
        let t = &bins.translation;
        let r = &bins.rotation;
        let n = |v: &Vec<f64>| v.len().saturating_sub(1);
        let n_trans = n(&t.theta_bins) * n(&t.phi_bins) * n(&t.r_bins);
        let n_rot = n(&r.roll_bins) * n(&r.pitch_bins) * n(&r.yaw_bins);
        let tok = ActionTokenizer::new(bins, begin);
        let b = begin as usize;
        let grip0 = (b + n_trans + n_rot) as u32;
        let mut tv = Vec::with_capacity(3 * n_trans);
        for i in 0..n_trans {
            let (a, _) = tok.decode([(b + i) as u32, (b + n_trans) as u32, grip0]);
            tv.extend(a[..3].iter().map(|&x| x as f32));
        }
        let mut rv = Vec::with_capacity(3 * n_rot);
        for i in 0..n_rot {
            let (a, _) = tok.decode([begin, (b + n_trans + i) as u32, grip0]);
            rv.extend(a[3..6].iter().map(|&x| x as f32));
        }
        Ok(Self {
            begin: b,
            n_trans,
            n_rot,
            trans: Tensor::from_vec(tv, (n_trans, 3), &Device::Cpu)?,
            rot: Tensor::from_vec(rv, (n_rot, 3), &Device::Cpu)?,
            tok,
        })
    }

    /// The tables on `dev` (the model's device).
    pub fn to_device(mut self, dev: &Device) -> Result<Self> {
        self.trans = self.trans.to_device(dev)?;
        self.rot = self.rot.to_device(dev)?;
        Ok(self)
    }

    /// The action tokenizer of these grids.
    #[must_use]
    pub fn tokenizer(&self) -> &ActionTokenizer {
        &self.tok
    }
}

/// Suffix logits [n_suffix, V]: the positions `prompt_len - 1 ..` that predict the suffix ids.
pub fn suffix_logits(model: &SpatialVla, ex: &Example, intrinsics: &Tensor) -> Result<Tensor> {
    Ok(batch_suffix_logits(model, &[ex], intrinsics)?.squeeze(0)?)
}

/// Suffix logits [B, n_suffix, V] of examples that share their length and prompt length, run
/// as one batch.
pub fn batch_suffix_logits(
    model: &SpatialVla,
    exs: &[&Example],
    intrinsics: &Tensor,
) -> Result<Tensor> {
    Ok(batch_forward(model, exs, intrinsics)?.0)
}

/// [`batch_suffix_logits`] and the hidden state [B, D] of the last prompt position (the one
/// the first action id is predicted from).
pub fn batch_forward(
    model: &SpatialVla,
    exs: &[&Example],
    intrinsics: &Tensor,
) -> Result<(Tensor, Tensor)> {
    let Some(first) = exs.first() else {
        return Err(TrainError::Data("empty batch".into()));
    };
    let (t, plen) = (first.input_ids.len(), first.prompt_len);
    if plen == 0 || plen >= t {
        return Err(TrainError::Data(format!(
            "example (episode {}, step {}): prompt length {plen} of {t} ids leaves no suffix",
            first.episode, first.step
        )));
    }
    if let Some(o) = exs
        .iter()
        .find(|e| e.input_ids.len() != t || e.prompt_len != plen)
    {
        return Err(TrainError::Data(format!(
            "batch: example (episode {}, step {}) has {} ids / prompt {}, the batch {t} / {plen}",
            o.episode,
            o.step,
            o.input_ids.len(),
            o.prompt_len
        )));
    }
    let b = exs.len();
    let dev = model.device();
    let ids: Vec<u32> = exs
        .iter()
        .flat_map(|e| e.input_ids.iter().copied())
        .collect();
    let ids = Tensor::from_vec(ids, (b, t), &dev)?;
    // Examples live on the host; the batch goes to the model's device.
    let cat = |f: &dyn Fn(&Example) -> &Tensor| -> Result<Tensor> {
        let batch = if b == 1 {
            f(first).clone()
        } else {
            let v: Vec<&Tensor> = exs.iter().map(|e| f(e)).collect();
            Tensor::cat(&v, 0)?
        };
        Ok(batch.to_device(&dev)?)
    };
    let pixels = cat(&|e| &e.pixel_values)?;
    let pixels = if pixels.dtype() == DType::U8 {
        pixels.to_dtype(DType::F32)?.affine(1.0 / 255.0, 0.0)?
    } else {
        pixels
    };
    let depth = cat(&|e| &e.depth)?;
    // One intrinsics matrix per image (TraceVLA-style examples carry two).
    let n_images = pixels.dim(0)?;
    let k = if n_images == 1 {
        intrinsics.clone()
    } else {
        Tensor::cat(&vec![intrinsics; n_images], 0)?
    };
    let image = model.image_features(&pixels, Some(&depth), Some(&k))?;
    let embeds = model.input_embeds(&ids, &image.image_features)?;
    let lm = model.language_model();
    let mut cache = lm.new_cache();
    let hidden = lm.forward_embeds(
        &embeds,
        1,
        MaskKind::PrefixLm { prefix_len: plen },
        None,
        &mut cache,
    )?;
    let n = t - plen;
    let h = hidden.narrow(1, plen - 1, n)?;
    let last = h.narrow(1, 0, 1)?.squeeze(1)?;
    Ok((lm.logits(&h)?.to_dtype(DType::F32)?, last))
}

/// Mean cross-entropy of `logits` [N, V] against `targets` (N ids), log-softmax from basic ops.
pub fn cross_entropy(logits: &Tensor, targets: &[u32]) -> Result<Tensor> {
    let n = targets.len();
    let m = logits.max_keepdim(D::Minus1)?.detach();
    let z = logits.broadcast_sub(&m)?;
    let lse = z.exp()?.sum_keepdim(D::Minus1)?.log()?;
    let logp = z.broadcast_sub(&lse)?;
    let idx = Tensor::from_vec(targets.to_vec(), (n, 1), logits.device())?;
    Ok(logp.gather(&idx, 1)?.neg()?.mean_all()?)
}

fn softmax(x: &Tensor) -> Result<Tensor> {
    Ok(st_model::ops::softmax_last_dim(
        x,
        st_model::ops::OpsMode::Differentiable,
    )?)
}

/// The expected normalised actions [4, 7] under the predicted distributions of the 12 action
/// rows of `logits` (rows 0..12 of the suffix).
pub fn expected_actions(logits: &Tensor, tables: &SlotTables, chunk: usize) -> Result<Tensor> {
    let dev = logits.device();
    let rows = |slot: usize| -> Result<Tensor> {
        let idx: Vec<u32> = (0..chunk).map(|c| (3 * c + slot) as u32).collect();
        Ok(logits.index_select(&Tensor::new(idx.as_slice(), dev)?, 0)?)
    };
    let b = tables.begin;
    let pt = softmax(&rows(0)?.narrow(1, b, tables.n_trans)?)?;
    let pr = softmax(&rows(1)?.narrow(1, b + tables.n_trans, tables.n_rot)?)?;
    let pg = softmax(&rows(2)?.narrow(1, b + tables.n_trans + tables.n_rot, 2)?)?;
    let xyz = pt.matmul(&tables.trans)?;
    let rpy = pr.matmul(&tables.rot)?;
    let g = pg.narrow(1, 1, 1)?;
    Ok(Tensor::cat(&[&xyz, &rpy, &g], 1)?)
}

/// The loss of a batch.
#[derive(Debug)]
pub struct BatchLoss {
    /// What is minimised: the action loss plus the weighted auxiliary loss (with its graph).
    pub total: Tensor,
    /// The auxiliary head's squared error, unweighted, when it ran.
    pub aux: Option<f64>,
}

/// Forward pass of a batch of examples sharing their length and prompt length: the mean loss
/// over the batch (with `aux`, the auxiliary head and its weight, its loss added) and each
/// example's predicted action ids.
pub fn batch_loss(
    model: &SpatialVla,
    exs: &[&Example],
    intrinsics: &Tensor,
    kind: LossKind,
    tables: &SlotTables,
    aux: Option<(&AuxHead, f64)>,
) -> Result<(BatchLoss, Vec<Vec<u32>>)> {
    let (logits, last) = batch_forward(model, exs, intrinsics)?;
    let (b, n, v) = logits.dims3()?;
    let mut predicted = Vec::with_capacity(b);
    for (i, ex) in exs.iter().enumerate() {
        predicted.push(
            logits
                .get(i)?
                .narrow(0, 0, ex.action_ids.len().min(n))?
                .argmax(D::Minus1)?
                .to_dtype(DType::U32)?
                .to_vec1::<u32>()?,
        );
    }
    let loss = match kind {
        LossKind::Ce => {
            let targets: Vec<u32> = exs
                .iter()
                .flat_map(|e| e.input_ids[e.prompt_len..].iter().copied())
                .collect();
            cross_entropy(&logits.reshape((b * n, v))?, &targets)?
        }
        LossKind::Mse => {
            let mut per = Vec::with_capacity(b);
            for (i, ex) in exs.iter().enumerate() {
                let chunk = ex.actions.len();
                let exp = expected_actions(&logits.get(i)?, tables, chunk)?;
                let tgt: Vec<f32> = ex.actions.iter().flatten().map(|&x| x as f32).collect();
                let tgt = Tensor::from_vec(tgt, (chunk, 7), logits.device())?;
                per.push((exp - tgt)?.sqr()?.mean_all()?);
            }
            if b == 1 {
                per.swap_remove(0)
            } else {
                Tensor::stack(&per, 0)?.mean_all()?
            }
        }
    };
    let Some((head, weight)) = aux else {
        return Ok((
            BatchLoss {
                total: loss,
                aux: None,
            },
            predicted,
        ));
    };
    let targets = exs
        .iter()
        .map(|e| {
            e.aux.ok_or_else(|| {
                TrainError::Data(format!(
                    "example (episode {}, step {}) has no auxiliary target",
                    e.episode, e.step
                ))
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let aux_loss = head.loss(&last, &targets)?;
    let value = f64::from(aux_loss.to_scalar::<f32>()?);
    Ok((
        BatchLoss {
            total: (loss + (aux_loss * weight)?)?,
            aux: Some(value),
        },
        predicted,
    ))
}

/// How good one prediction is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictionQuality {
    /// Action ids predicted right (of the chunk's `3 * chunk`).
    pub correct: usize,
    /// Ids of the first action (its translation, rotation and gripper) predicted right, of 3.
    pub first_correct: usize,
    /// Mean absolute error of the decoded actions, normalised units.
    pub l1: f64,
}

/// Ids of `predicted` equal to `target` at the same position: in all, and among the first 3 (the
/// first action).
fn ids_right(predicted: &[u32], target: &[u32]) -> (usize, usize) {
    let right = |n: usize| {
        predicted
            .iter()
            .zip(target)
            .take(n)
            .filter(|(a, b)| a == b)
            .count()
    };
    (right(usize::MAX), right(3))
}

/// Token accuracy and mean absolute action error (normalised units) of a prediction.
pub fn prediction_quality(
    ex: &Example,
    predicted: &[u32],
    tables: &SlotTables,
) -> Result<PredictionQuality> {
    let (correct, first_correct) = ids_right(predicted, &ex.action_ids);
    let chunk = ex.actions.len();
    let dec = tables.tokenizer().decode_chunk(predicted, chunk)?;
    let mut err = 0.0;
    for (p, t) in dec.actions.iter().zip(&ex.actions) {
        err += p.iter().zip(t).map(|(a, b)| (a - b).abs()).sum::<f64>();
    }
    Ok(PredictionQuality {
        correct,
        first_correct,
        l1: err / (7 * chunk) as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::ids_right;

    #[test]
    fn the_first_action_is_counted_apart() {
        // A wrong gripper id in the first action, the later actions copied right.
        let target = [10, 20, 31, 10, 20, 31];
        let predicted = [10, 20, 30, 10, 20, 31];
        assert_eq!(ids_right(&predicted, &target), (5, 2));
        assert_eq!(ids_right(&target, &target), (6, 3));
        assert_eq!(ids_right(&[], &target), (0, 0));
    }
}
