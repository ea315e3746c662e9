//! The training-only auxiliary head ([`crate::config::TrainConfig::aux_weight`]): a linear map
//! from the hidden state of the last prompt position (the one the first action id is predicted
//! from) to the privileged object offsets of `st_data::privileged`, trained with a squared error
//! beside the action loss so that the image tokens learn where the objects are. It is saved with
//! the run's checkpoints (`aux_head.safetensors`) and left out of the exported model.

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor, Var};
use rand::{Rng, SeedableRng};
use st_data::privileged::AUX_DIM;

use crate::error::{Result, TrainError};

/// File of the head's tensors in a checkpoint folder.
pub const AUX_WEIGHTS: &str = "aux_head.safetensors";
const WEIGHT: &str = "aux_head.weight";
const BIAS: &str = "aux_head.bias";

/// The head: `weight` [AUX_DIM, hidden], `bias` [AUX_DIM].
#[derive(Debug, Clone)]
pub struct AuxHead {
    /// Its variables by name (`aux_head.weight`, `aux_head.bias`).
    pub vars: BTreeMap<String, Var>,
}

impl AuxHead {
    /// A fresh head on `dev` for a model of width `hidden`: weights uniform in +-1/sqrt(hidden)
    /// drawn from `seed`, zero bias.
    pub fn new(hidden: usize, seed: u64, dev: &Device) -> Result<Self> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x4155_5848_4541_4400);
        let bound = 1.0 / (hidden.max(1) as f32).sqrt();
        let w: Vec<f32> = (0..AUX_DIM * hidden)
            .map(|_| rng.random_range(-bound..bound))
            .collect();
        let mut vars = BTreeMap::new();
        vars.insert(
            WEIGHT.to_string(),
            Var::from_tensor(&Tensor::from_vec(w, (AUX_DIM, hidden), dev)?)?,
        );
        vars.insert(
            BIAS.to_string(),
            Var::from_tensor(&Tensor::zeros(AUX_DIM, DType::F32, dev)?)?,
        );
        Ok(Self { vars })
    }

    fn var(&self, name: &str) -> Result<&Var> {
        self.vars
            .get(name)
            .ok_or_else(|| TrainError::Config(format!("auxiliary head lacks `{name}`")))
    }

    /// Mean squared error of the head on `hidden` [B, D] against `targets` (B rows).
    pub fn loss(&self, hidden: &Tensor, targets: &[[f32; AUX_DIM]]) -> Result<Tensor> {
        let b = hidden.dim(0)?;
        if targets.len() != b {
            return Err(TrainError::Data(format!(
                "auxiliary head: {} targets for a batch of {b}",
                targets.len()
            )));
        }
        let w = self.var(WEIGHT)?.as_tensor();
        let pred = hidden
            .to_dtype(DType::F32)?
            .matmul(&w.t()?)?
            .broadcast_add(self.var(BIAS)?.as_tensor())?;
        let flat: Vec<f32> = targets.iter().flatten().copied().collect();
        let tgt = Tensor::from_vec(flat, (b, AUX_DIM), hidden.device())?;
        Ok((pred - tgt)?.sqr()?.mean_all()?)
    }

    /// Writes the head's tensors to `dir/aux_head.safetensors`.
    pub fn save(&self, dir: &Path) -> Result<()> {
        let t: BTreeMap<String, Tensor> = self
            .vars
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
            .collect();
        st_model::checkpoint::write_tensors(&dir.join(AUX_WEIGHTS), &t)?;
        Ok(())
    }

    /// Sets the head from `dir/aux_head.safetensors` (names and shapes must match).
    pub fn load(&self, dir: &Path) -> Result<()> {
        let path = dir.join(AUX_WEIGHTS);
        let vals: BTreeMap<String, Tensor> =
            st_model::checkpoint::read_tensors(&path, &Device::Cpu)?
                .into_iter()
                .collect();
        for (k, v) in &self.vars {
            let t = vals.get(k).ok_or_else(|| TrainError::Run {
                dir: dir.to_path_buf(),
                message: format!("{} lacks `{k}`", path.display()),
            })?;
            if t.dims() != v.dims() {
                return Err(TrainError::Run {
                    dir: dir.to_path_buf(),
                    message: format!(
                        "{}: `{k}` has shape {:?}, expected {:?}",
                        path.display(),
                        t.dims(),
                        v.dims()
                    ),
                });
            }
            v.set(&t.to_dtype(DType::F32)?.to_device(v.device())?)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_loss_is_zero_only_at_the_target_and_round_trips() {
        let a = AuxHead::new(4, 7, &Device::Cpu).unwrap();
        let b = AuxHead::new(4, 7, &Device::Cpu).unwrap();
        let wa = a.vars[WEIGHT].as_tensor().flatten_all().unwrap();
        let wb = b.vars[WEIGHT].as_tensor().flatten_all().unwrap();
        assert_eq!(wa.to_vec1::<f32>().unwrap(), wb.to_vec1::<f32>().unwrap());
        let h = Tensor::zeros((2, 4), DType::F32, &Device::Cpu).unwrap();
        // Zero hidden state and zero bias predict 0: the loss is the targets' mean square.
        let t = [[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0; AUX_DIM]];
        let l = a.loss(&h, &t).unwrap().to_scalar::<f32>().unwrap();
        assert!((l - 1.0 / 12.0).abs() < 1e-6, "{l}");
        assert_eq!(
            a.loss(&h, &[[0.0; AUX_DIM]; 2])
                .unwrap()
                .to_scalar::<f32>()
                .unwrap(),
            0.0
        );
        assert!(a.loss(&h, &t[..1]).is_err());
        let dir = tempfile::tempdir().unwrap();
        a.save(dir.path()).unwrap();
        let c = AuxHead::new(4, 8, &Device::Cpu).unwrap();
        c.load(dir.path()).unwrap();
        let wc = c.vars[WEIGHT].as_tensor().flatten_all().unwrap();
        assert_eq!(wa.to_vec1::<f32>().unwrap(), wc.to_vec1::<f32>().unwrap());
        assert!(AuxHead::new(5, 0, &Device::Cpu)
            .unwrap()
            .load(dir.path())
            .is_err());
    }
}
