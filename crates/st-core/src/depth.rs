//! Where a policy's depth map comes from: the [`DepthEstimator`] trait, the depth that comes with
//! the observation (simulator or dataset), and the `--depth zoe|observation` choice.
//! The ZoeDepth estimator lives in `st-model` (it needs the network).

use crate::error::{CoreError, Result};
use crate::{DepthMap, Rgb8Image};

/// Turns one observation into a metric depth map aligned with its image.
pub trait DepthEstimator: Send + Sync {
    /// A short name for logs (`observation`, `zoedepth`).
    fn name(&self) -> &str;
    /// Depth in metres, the size of `rgb`; `observed` is the depth the source delivered, if any.
    fn estimate(&self, rgb: &Rgb8Image, observed: Option<&DepthMap>) -> Result<DepthMap>;
    /// Whether the estimator needs the observation's depth.
    fn needs_observed_depth(&self) -> bool {
        false
    }
}

/// The depth delivered with the observation, passed through unchanged.
#[derive(Debug, Clone, Copy, Default)]
pub struct ObservationDepth;

impl DepthEstimator for ObservationDepth {
    fn name(&self) -> &str {
        "observation"
    }

    fn estimate(&self, rgb: &Rgb8Image, observed: Option<&DepthMap>) -> Result<DepthMap> {
        let d = observed.ok_or_else(|| {
            CoreError::Invalid(
                "depth: the observation has no depth map (send `observation/depth`, or use \
                 --depth zoe to estimate it from RGB with ZoeDepth)"
                    .into(),
            )
        })?;
        if (d.width, d.height) != (rgb.width, rgb.height) {
            return Err(CoreError::Invalid(format!(
                "depth: the observation's depth is {}x{}, its image {}x{}",
                d.width, d.height, rgb.width, rgb.height
            )));
        }
        Ok(d.clone())
    }

    fn needs_observed_depth(&self) -> bool {
        true
    }
}

/// Which depth a policy uses (`--depth`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthSource {
    /// The observation's own depth (simulator truth or the dataset's).
    #[default]
    Observation,
    /// ZoeDepth run on the RGB image, as SpatialVLA does.
    Zoe,
}

impl DepthSource {
    /// The name `FromStr` accepts.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Observation => "observation",
            Self::Zoe => "zoe",
        }
    }
}

impl std::str::FromStr for DepthSource {
    type Err = CoreError;

    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "observation" | "obs" => Ok(Self::Observation),
            "zoe" | "zoedepth" => Ok(Self::Zoe),
            _ => Err(CoreError::Invalid(format!(
                "depth: expected zoe or observation, got {s:?}"
            ))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn observation_depth_passes_through_and_names_what_is_missing() {
        let rgb = Rgb8Image::new(4, 3);
        let d = DepthMap::filled(4, 3, 1.25);
        let e = ObservationDepth;
        assert_eq!(e.estimate(&rgb, Some(&d)).unwrap().get(3, 2), 1.25);
        let err = e.estimate(&rgb, None).unwrap_err().to_string();
        assert!(err.contains("--depth zoe"), "{err}");
        let small = DepthMap::filled(2, 2, 1.0);
        assert!(e.estimate(&rgb, Some(&small)).is_err());
        assert_eq!("zoe".parse::<DepthSource>().unwrap(), DepthSource::Zoe);
        assert_eq!(
            "observation".parse::<DepthSource>().unwrap(),
            DepthSource::Observation
        );
        assert!("lidar".parse::<DepthSource>().is_err());
    }
}
