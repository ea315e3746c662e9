//! How Spatial Traces reach the model: the one choice of `--traces` that the policy, training,
//! evaluation, sweeps and the Python package share.

use serde::{Deserialize, Serialize};

use crate::depth_render::DepthVariant;
use crate::error::TraceError;

/// Where the traces go: nowhere, into the depth map (variants A, B, C), or onto a second RGB
/// image (the TraceVLA-style baseline). Written as `none`, `a`, `b`, `c`, `tracevla`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TraceMode {
    /// No traces: the untouched depth map (the SpatialVLA baseline).
    None,
    /// Traces drawn into the depth map with variant A (each position's own frame's depth).
    A,
    /// Traces drawn into the depth map with variant B (the previous frame's depth).
    B,
    /// Traces drawn into the depth map with variant C (the nearest depth; the paper's best).
    #[default]
    C,
    /// TraceVLA-style: the untouched depth, and the traces drawn on a copy of the RGB image, both
    /// images given to the model.
    #[serde(rename = "tracevla")]
    TraceVla,
}

impl TraceMode {
    /// The depth variant, for the three depth modes.
    #[must_use]
    pub fn depth_variant(self) -> Option<DepthVariant> {
        match self {
            Self::A => Some(DepthVariant::A),
            Self::B => Some(DepthVariant::B),
            Self::C => Some(DepthVariant::C),
            Self::None | Self::TraceVla => None,
        }
    }

    /// The lower-case name of the command line and of config files.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::A => "a",
            Self::B => "b",
            Self::C => "c",
            Self::TraceVla => "tracevla",
        }
    }
}

impl std::fmt::Display for TraceMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for TraceMode {
    type Err = TraceError;

    /// Parses a name, in any case.
    fn from_str(s: &str) -> Result<Self, TraceError> {
        match s.to_ascii_lowercase().as_str() {
            "none" => Ok(Self::None),
            "a" => Ok(Self::A),
            "b" => Ok(Self::B),
            "c" => Ok(Self::C),
            "tracevla" => Ok(Self::TraceVla),
            _ => Err(TraceError::Invalid(format!(
                "traces: expected none, a, b, c or tracevla, got {s:?}"
            ))),
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests")]
    use super::*;

    #[test]
    fn names_parse_back_and_serialise_as_written() {
        for m in [
            TraceMode::None,
            TraceMode::A,
            TraceMode::B,
            TraceMode::C,
            TraceMode::TraceVla,
        ] {
            assert_eq!(m.name().parse::<TraceMode>().unwrap(), m);
            assert_eq!(m.name().to_uppercase().parse::<TraceMode>().unwrap(), m);
            assert_eq!(serde_json::to_string(&m).unwrap(), format!("\"{m}\""));
            let back: TraceMode = serde_json::from_str(&format!("\"{}\"", m.name())).unwrap();
            assert_eq!(back, m);
        }
        let e = "d".parse::<TraceMode>().unwrap_err().to_string();
        assert_eq!(e, "traces: expected none, a, b, c or tracevla, got \"d\"");
        assert_eq!(TraceMode::default(), TraceMode::C);
        assert_eq!(TraceMode::B.depth_variant(), Some(DepthVariant::B));
        assert_eq!(TraceMode::TraceVla.depth_variant(), None);
    }
}
