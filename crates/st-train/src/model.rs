//! The model being trained: built from a base checkpoint directory, with every parameter a
//! variable ([`TrainMode::Full`]) or LoRA adapters over a frozen base ([`TrainMode::Lora`]).
//! Training always uses the differentiable ops path.

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use st_model::lora::Adapters;
use st_model::ops::OpsMode;
use st_model::{Checkpoint, LoadOptions, SpatialVla};

use crate::config::TrainMode;
use crate::error::{Result, TrainError};

/// A model with its trainable variables.
#[derive(Debug)]
pub struct TrainModel {
    /// The model (differentiable ops).
    pub model: SpatialVla,
    /// Trainable variables by name (checkpoint names in full mode, peft names for LoRA), sorted.
    pub vars: BTreeMap<String, Var>,
    /// The adapters (LoRA mode).
    pub adapters: Option<Adapters>,
    /// Full or LoRA.
    pub mode: TrainMode,
}

impl TrainModel {
    /// Builds from the checkpoint `ckpt` on `device`: full mode turns every stored tensor the
    /// model reads into a variable; LoRA mode loads the base as constants and attaches fresh
    /// adapters (on the base's device).
    pub fn from_checkpoint(
        ckpt: &Checkpoint,
        mode: TrainMode,
        lora: Option<st_model::lora::LoraConfig>,
        device: &Device,
    ) -> Result<Self> {
        let opts = LoadOptions {
            mode: OpsMode::Differentiable,
            device: device.clone(),
            ..LoadOptions::default()
        };
        match mode {
            TrainMode::Lora => {
                let mut model = ckpt.load_model(&opts)?;
                let cfg =
                    lora.ok_or_else(|| TrainError::Config("LoRA mode needs LoRA settings".into()))?;
                let adapters = Adapters::attach(&mut model, cfg)?;
                Ok(Self {
                    model,
                    vars: adapters.vars.clone(),
                    adapters: Some(adapters),
                    mode,
                })
            }
            TrainMode::Full => {
                let shapes = st_model::init::tensor_shapes(&ckpt.config)?;
                let varmap = VarMap::new();
                let mut vars = BTreeMap::new();
                {
                    let mut data = varmap
                        .data()
                        .lock()
                        .map_err(|_| TrainError::Config("variable map poisoned".into()))?;
                    let tied = ckpt.config.text_config.tie_word_embeddings;
                    for name in shapes.keys() {
                        if tied
                            && name == "language_model.lm_head.weight"
                            && !ckpt.store.contains(name)
                        {
                            // Tied head: the model reuses embed_tokens.
                            continue;
                        }
                        let t = ckpt.store.load(name, DType::F32, device).map_err(|e| {
                            TrainError::Run {
                                dir: ckpt.dir.clone(),
                                message: e.to_string(),
                            }
                        })?;
                        let v = Var::from_tensor(&t)?;
                        data.insert(name.clone(), v.clone());
                        vars.insert(name.clone(), v);
                    }
                }
                let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
                let model = SpatialVla::new(&ckpt.config, OpsMode::Differentiable, vb)?;
                Ok(Self {
                    model,
                    vars,
                    adapters: None,
                    mode,
                })
            }
        }
    }

    /// Number of trainable scalars.
    #[must_use]
    pub fn trainable_params(&self) -> usize {
        self.vars.values().map(|v| v.elem_count()).sum()
    }

    /// Turns training behaviour (adapter dropout) on or off.
    pub fn set_training(&self, on: bool) {
        if let Some(a) = &self.adapters {
            a.set_training(on);
        }
    }

    /// A copy of the current values of the trainable variables.
    pub fn snapshot(&self) -> Result<BTreeMap<String, Tensor>> {
        self.vars
            .iter()
            .map(|(k, v)| Ok((k.clone(), v.as_tensor().copy()?)))
            .collect()
    }

    /// Sets the trainable variables from `values` (every one must be present with its shape).
    pub fn restore(&self, values: &BTreeMap<String, Tensor>, from: &Path) -> Result<()> {
        for (k, v) in &self.vars {
            let t = values.get(k).ok_or_else(|| TrainError::Run {
                dir: from.to_path_buf(),
                message: format!("checkpoint lacks trainable tensor `{k}`"),
            })?;
            if t.dims() != v.dims() {
                return Err(TrainError::Run {
                    dir: from.to_path_buf(),
                    message: format!(
                        "tensor `{k}` has shape {:?}, the model has {:?}",
                        t.dims(),
                        v.dims()
                    ),
                });
            }
            v.set(&t.to_dtype(v.dtype())?.to_device(v.device())?)?;
        }
        Ok(())
    }
}
