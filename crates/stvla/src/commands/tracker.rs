//! The point-tracker options shared by `trace`, `track` and the ST-VLA policy (`serve`,
//! `sim run`, `eval`, `demo`): Lucas–Kanade, or CoTracker3 offline from converted weights.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use st_model::cotracker::CoTrackerTracker;

/// Which point tracker.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum TrackerKind {
    /// Pyramidal Lucas–Kanade (no weights).
    #[default]
    Lk,
    /// CoTracker3 offline (window mode, needs `--tracker-weights`).
    Cotracker3,
}

/// Tracker selection.
#[derive(clap::Args, Debug, Clone)]
pub struct TrackerArgs {
    /// Point tracker: lk (pyramidal Lucas–Kanade) or cotracker3 (the paper's learned tracker,
    /// window mode; needs --tracker-weights).
    #[arg(long, value_enum, default_value_t = TrackerKind::Lk)]
    pub tracker: TrackerKind,
    /// CoTracker3 weights as safetensors (convert `scaled_offline.pth` with
    /// `stvla model convert-cotracker IN.pth OUT.safetensors`).
    #[arg(long, value_name = "FILE")]
    pub tracker_weights: Option<PathBuf>,
    /// CoTracker3 model resolution HxW that videos are resized to (the released checkpoint's
    /// is 384x512).
    #[arg(long, default_value = "384x512", value_name = "HxW", value_parser = parse_resolution)]
    pub tracker_resolution: (usize, usize),
}

impl Default for TrackerArgs {
    /// Lucas–Kanade (the command-line defaults).
    fn default() -> Self {
        Self {
            tracker: TrackerKind::Lk,
            tracker_weights: None,
            tracker_resolution: (384, 512),
        }
    }
}

fn parse_resolution(s: &str) -> Result<(usize, usize), String> {
    let err = || format!("expected HxW with multiples of 32 (for example 384x512), got {s:?}");
    let (h, w) = s.split_once('x').ok_or_else(err)?;
    let h: usize = h.trim().parse().map_err(|_| err())?;
    let w: usize = w.trim().parse().map_err(|_| err())?;
    if h == 0 || w == 0 || !h.is_multiple_of(32) || !w.is_multiple_of(32) {
        return Err(err());
    }
    Ok((h, w))
}

impl TrackerArgs {
    /// The settings as a sweep file or `run.json` spells them: `tracker`, and for CoTracker3
    /// `tracker_weights` and `tracker_resolution` (`HxW`).
    pub fn from_settings(
        tracker: Option<&str>,
        weights: Option<PathBuf>,
        resolution: Option<&str>,
    ) -> Result<Self> {
        let mut a = Self::default();
        if let Some(t) = tracker {
            a.tracker = <TrackerKind as clap::ValueEnum>::from_str(t, false)
                .map_err(|_| anyhow::anyhow!("tracker: expected lk or cotracker3, got {t:?}"))?;
        }
        a.tracker_weights = weights;
        if let Some(r) = resolution {
            a.tracker_resolution =
                parse_resolution(r).map_err(|e| anyhow::anyhow!("tracker_resolution: {e}"))?;
        }
        Ok(a)
    }

    /// What `run.json` records, so that a folder is never resumed with another tracker.
    pub fn describe(&self) -> serde_json::Value {
        match self.tracker {
            TrackerKind::Lk => "lk".into(),
            TrackerKind::Cotracker3 => serde_json::json!({
                "tracker": "cotracker3",
                "weights": self.tracker_weights,
                "resolution": [self.tracker_resolution.0, self.tracker_resolution.1],
            }),
        }
    }

    /// The CoTracker3 weights and model resolution `(H, W)` when `--tracker cotracker3`; `None`
    /// for Lucas–Kanade. Weights are required with CoTracker3 and refused without it.
    pub fn cotracker_weights(&self) -> Result<Option<(&Path, (usize, usize))>> {
        match (self.tracker, &self.tracker_weights) {
            (TrackerKind::Lk, None) => Ok(None),
            (TrackerKind::Lk, Some(w)) => bail!(
                "--tracker-weights {} is only used with --tracker cotracker3",
                w.display()
            ),
            (TrackerKind::Cotracker3, None) => bail!(
                "--tracker cotracker3 needs --tracker-weights FILE (safetensors; convert the \
                 upstream .pth with `stvla model convert-cotracker IN.pth OUT.safetensors`)"
            ),
            (TrackerKind::Cotracker3, Some(w)) => Ok(Some((w.as_path(), self.tracker_resolution))),
        }
    }

    /// The CoTracker3 tracker when `--tracker cotracker3`, loaded from `--tracker-weights`;
    /// `None` for Lucas–Kanade.
    pub fn cotracker(&self) -> Result<Option<CoTrackerTracker>> {
        let Some((w, resolution)) = self.cotracker_weights()? else {
            return Ok(None);
        };
        let t = CoTrackerTracker::load_offline(w, resolution)
            .with_context(|| format!("loading CoTracker3 weights {}", w.display()))?;
        Ok(Some(t))
    }
}
