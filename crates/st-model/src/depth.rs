//! ZoeDepth as a [`DepthEstimator`]: the observation's RGB image is area-resized to the model's
//! square input (as SpatialVLA's eval does), run through SpatialVLA's depth path
//! ([`ZoeDepth::spatialvla_depth`]), and the square depth map resized back to the image's size
//! (bilinear) so that traces can be drawn at the observation's resolution.

use std::path::Path;

use candle_core::{DType, Device};
use st_core::{CoreError, DepthEstimator, DepthMap, Rgb8Image};

use crate::checkpoint::LoadOptions;
use crate::error::{ModelError, Result};
use crate::interp::{self, Mode};
use crate::models::zoedepth::ZoeDepth;
use crate::preprocess;

/// ZoeDepth on the RGB image at `size` x `size` (SpatialVLA: 224).
#[derive(Debug, Clone)]
pub struct ZoeDepthEstimator {
    model: ZoeDepth,
    size: usize,
}

impl ZoeDepthEstimator {
    /// Wraps a loaded model that sees `size` x `size` images.
    #[must_use]
    pub fn new(model: ZoeDepth, size: usize) -> Self {
        Self { model, size }
    }

    /// Loads the ZoeDepth of a checkpoint directory (standalone or inside SpatialVLA).
    pub fn load(dir: &Path, size: usize, opts: &LoadOptions) -> Result<Self> {
        Ok(Self::new(ZoeDepth::load(dir, opts)?, size))
    }

    /// The input size a checkpoint's ZoeDepth sees: its `config.json`'s
    /// `vision_config.image_size` (SpatialVLA's images), 224 when absent (a standalone ZoeDepth).
    pub fn checkpoint_size(dir: &Path) -> Result<usize> {
        let path = dir.join("config.json");
        let v: serde_json::Value = st_core::json::read_json(&path)?;
        let size = v
            .get("vision_config")
            .and_then(|c| c.get("image_size"))
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(224);
        usize::try_from(size).map_err(|_| ModelError::Json {
            path,
            key: "vision_config.image_size".into(),
            message: format!("{size} is not a usable size"),
        })
    }

    /// The model.
    #[must_use]
    pub fn model(&self) -> &ZoeDepth {
        &self.model
    }

    /// Depth (metres) at the model's input size, `size` x `size`.
    pub fn estimate_square(&self, rgb: &Rgb8Image) -> Result<DepthMap> {
        let px = preprocess::rgb_to_pixels(rgb, self.size, self.model.device())?;
        let d = self.model.spatialvla_depth(&px)?;
        let data: Vec<f32> = d.to_dtype(DType::F32)?.flatten_all()?.to_vec1()?;
        Ok(DepthMap::from_raw(self.size, self.size, data)?)
    }

    /// Depth (metres) at the image's size.
    pub fn estimate_rgb(&self, rgb: &Rgb8Image) -> Result<DepthMap> {
        let sq = self.estimate_square(rgb)?;
        if (rgb.width, rgb.height) == (self.size, self.size) {
            return Ok(sq);
        }
        let t = candle_core::Tensor::from_vec(sq.data, (1, 1, self.size, self.size), &Device::Cpu)?;
        let t = interp::resize(&t, rgb.height, rgb.width, Mode::Bilinear, false)?;
        let data: Vec<f32> = t.flatten_all()?.to_vec1()?;
        Ok(DepthMap::from_raw(rgb.width, rgb.height, data)?)
    }
}

impl DepthEstimator for ZoeDepthEstimator {
    fn name(&self) -> &str {
        "zoedepth"
    }

    fn estimate(
        &self,
        rgb: &Rgb8Image,
        _observed: Option<&DepthMap>,
    ) -> std::result::Result<DepthMap, CoreError> {
        self.estimate_rgb(rgb)
            .map_err(|e| CoreError::Invalid(format!("zoedepth: {e}")))
    }
}
