//! Training samples with Spatial Traces, from episodes of an [`EpisodeStore`].
//!
//! For each episode, the same [`SpatialTraces`] pipeline as at inference runs over the
//! episode's own frames in order (step `t` sees frames `0..=t` only) with the episode's depth,
//! and each training target ([`st_data::targets`]) becomes one [`TrainingSample`]: the frame, its
//! traced depth, the instruction and the action chunk of [`SampleConfig::chunk`] targets starting
//! at it. At the end of an episode the chunk is padded as SpatialVLA (after OpenVLA's
//! `chunk_act_obs`) does: indices past the last target repeat the last target, and
//! `action_pad[k]` is `true` for those repeats.
//!
//! The depth comes from the episode, or from a [`SampleDepth`] estimator (ZoeDepth from RGB, as
//! SpatialVLA trains on Bridge, whose RLDS carries no depth); the tracker is Lucas–Kanade, or a
//! [`SampleTracker`] (CoTracker3). Both are part of the cache key.
//!
//! With [`SampleConfig::overlay`] (the TraceVLA-style baseline) the depth stays untouched and
//! the traces are drawn into a copy of the frame instead ([`TrainingSample::traced_rgb`]), as
//! the policy does at inference.
//!
//! Traced depth maps are cached on disk when [`SampleConfig::cache_dir`] is set, below
//! `CACHE/traces-KEY/EPISODE_DIR/NNNN.depth`, where `KEY` is a hash of every trace and tracker
//! setting (`settings.txt` in that folder spells them out); a cached map is read back
//! bit-identical (raw little-endian `f32` after a 16-byte header); with `overlay`, beside them
//! `NNNN.rgb` holds the traced frame (raw RGB after a 16-byte header).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use st_core::{DepthEstimator, DepthMap, Rgb8Image, Step};
use st_traces::{
    draw_traces_rgb, LkConfig, PointTracker, RgbRenderConfig, SpatialTraces, SpatialTracesConfig,
};

use st_data::targets::{build_targets, TargetConfig};
use st_data::{DataError, EpisodeStore};

/// Samples are data: their errors are `st-data`'s.
type Result<T> = std::result::Result<T, DataError>;

/// Settings of the sample iterator.
#[derive(Clone, Debug)]
pub struct SampleConfig {
    /// Spatial Traces settings (as at inference).
    pub traces: SpatialTracesConfig,
    /// Tracker settings.
    pub lk: LkConfig,
    /// Training-target transform.
    pub targets: TargetConfig,
    /// Actions per chunk (SpatialVLA: 4).
    pub chunk: usize,
    /// Folder of the traced-depth cache; `None` computes every time.
    pub cache_dir: Option<PathBuf>,
    /// Depth estimated from each frame instead of the episode's own depth.
    pub depth: Option<SampleDepth>,
    /// A tracker other than Lucas–Kanade (`lk` is then unused).
    pub tracker: Option<SampleTracker>,
    /// TraceVLA-style: draw the traces into a copy of the frame and keep the depth untouched.
    pub overlay: bool,
}

/// A depth estimator for the samples, with the identity that goes into the cache key.
#[derive(Clone)]
pub struct SampleDepth {
    /// The estimator.
    pub estimator: Arc<dyn DepthEstimator>,
    /// What distinguishes it (name and weights), for the cache key.
    pub id: String,
}

impl std::fmt::Debug for SampleDepth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SampleDepth({})", self.id)
    }
}

/// Makes a fresh point tracker for each episode.
pub type TrackerFactory = dyn Fn() -> Box<dyn PointTracker> + Send + Sync;

/// A tracker for the samples, with the identity that goes into the cache key.
#[derive(Clone)]
pub struct SampleTracker {
    /// Makes one tracker per episode.
    pub make: Arc<TrackerFactory>,
    /// What distinguishes it (name, weights, resolution), for the cache key.
    pub id: String,
}

impl std::fmt::Debug for SampleTracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SampleTracker({})", self.id)
    }
}

impl Default for SampleConfig {
    fn default() -> Self {
        Self {
            traces: SpatialTracesConfig::default(),
            lk: LkConfig::default(),
            targets: TargetConfig::spatialvla(),
            chunk: 4,
            cache_dir: None,
            depth: None,
            tracker: None,
            overlay: false,
        }
    }
}

impl SampleConfig {
    /// The cache key: a hash of every trace and tracker setting.
    #[must_use]
    pub fn cache_key(&self) -> String {
        let text = self.settings_text();
        let a = crc32c::crc32c(text.as_bytes());
        let b = crc32c::crc32c_append(0x5354_5641, text.as_bytes());
        format!("{a:08x}{b:08x}")
    }

    fn settings_text(&self) -> String {
        let traces = serde_json::to_string(&self.traces).unwrap_or_default();
        let mut text = match &self.tracker {
            None => format!("v1\ntraces {traces}\nlk {:?}\n", self.lk),
            Some(t) => format!("v1\ntraces {traces}\ntracker {}\n", t.id),
        };
        if let Some(d) = &self.depth {
            text.push_str(&format!("depth {}\n", d.id));
        }
        if self.overlay {
            let rgb = RgbRenderConfig::default();
            text.push_str(&format!("overlay {rgb:?}\n"));
        }
        text
    }

    /// The depth of step `t` of an episode (in `dir`, for errors): the estimator's, else the
    /// episode's own.
    pub fn frame_depth(&self, step: &Step, t: usize, dir: &Path) -> Result<DepthMap> {
        match &self.depth {
            Some(d) => d
                .estimator
                .estimate(&step.rgb, step.depth.as_ref())
                .map_err(|e| DataError::Invalid(format!("{}: step {t}: {e}", dir.display()))),
            None => step.depth.clone().ok_or_else(|| {
                DataError::Invalid(format!(
                    "{}: step {t} has no depth; SpatialVLA needs a depth map per frame (record \
                     it, or estimate it from RGB with --depth zoe)",
                    dir.display()
                ))
            }),
        }
    }

    fn pipeline(&self) -> Result<SpatialTraces> {
        let p = match &self.tracker {
            Some(t) => SpatialTraces::with_tracker(self.traces.clone(), (t.make)()),
            None => SpatialTraces::new(self.traces.clone(), self.lk),
        };
        p.map_err(|e| DataError::Invalid(format!("samples: {e}")))
    }
}

/// One training sample.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingSample {
    /// Episode index in the store.
    pub episode: usize,
    /// Step index of the frame within the episode.
    pub step: usize,
    /// Instruction.
    pub instruction: String,
    /// The frame.
    pub rgb: Rgb8Image,
    /// The frame's depth with the traces drawn in (untouched when the step has no trace).
    pub traced_depth: DepthMap,
    /// Number of traces drawn.
    pub num_traces: usize,
    /// The frame with the traces drawn in ([`SampleConfig::overlay`]); `traced_depth` is then
    /// the untouched depth.
    pub traced_rgb: Option<Rgb8Image>,
    /// The action chunk (`chunk` targets from this step on, padded at the end).
    pub actions: Vec<[f32; 7]>,
    /// `true` where `actions[k]` is padding.
    pub action_pad: Vec<bool>,
    /// The privileged auxiliary target of the frame ([`st_data::privileged::object_offsets`]),
    /// when the episode records object positions.
    pub aux: Option<[f32; st_data::privileged::AUX_DIM]>,
}

/// Yields the samples of a store's episodes, episode by episode.
pub struct SampleIter<'a> {
    store: &'a EpisodeStore,
    episodes: std::vec::IntoIter<usize>,
    cfg: SampleConfig,
    pending: std::vec::IntoIter<TrainingSample>,
}

impl<'a> SampleIter<'a> {
    /// Samples of `episodes` (store indices, in this order).
    pub fn new(store: &'a EpisodeStore, episodes: Vec<usize>, cfg: SampleConfig) -> Result<Self> {
        if cfg.chunk == 0 {
            return Err(DataError::Invalid(
                "samples: chunk must be at least 1".into(),
            ));
        }
        cfg.traces
            .validate()
            .map_err(|e| DataError::Invalid(format!("samples: trace settings: {e}")))?;
        Ok(Self {
            store,
            episodes: episodes.into_iter(),
            cfg,
            pending: Vec::new().into_iter(),
        })
    }

    fn cache_folder(&self, episode: usize) -> Result<Option<PathBuf>> {
        let Some(root) = &self.cfg.cache_dir else {
            return Ok(None);
        };
        let key_dir = root.join(format!("traces-{}", self.cfg.cache_key()));
        std::fs::create_dir_all(&key_dir).map_err(|e| DataError::io(&key_dir, e))?;
        let settings = key_dir.join("settings.txt");
        if !settings.exists() {
            st_core::io::write_atomic(&settings, self.cfg.settings_text().as_bytes())?;
        }
        let dir = self.store.episode_dir(episode)?;
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let folder = key_dir.join(name);
        std::fs::create_dir_all(&folder).map_err(|e| DataError::io(&folder, e))?;
        Ok(Some(folder))
    }

    fn episode_samples(&self, index: usize) -> Result<Vec<TrainingSample>> {
        let ep = self.store.read_episode(index)?;
        let dir = self.store.episode_dir(index)?;
        let targets = build_targets(&ep.actions(), &ep.states(), &self.cfg.targets)?;
        let cache = self.cache_folder(index)?;
        let needed = targets.frames.last().map_or(0, |&l| l + 1);
        let overlay = self.cfg.overlay;
        let paths: Option<Vec<(PathBuf, PathBuf)>> = cache.as_ref().map(|c| {
            (0..needed)
                .map(|t| {
                    (
                        c.join(format!("{t:04}.depth")),
                        c.join(format!("{t:04}.rgb")),
                    )
                })
                .collect()
        });
        let cached = |(d, r): &(PathBuf, PathBuf)| d.exists() && (!overlay || r.exists());
        let mut traced: Vec<Option<Traced>> = vec![None; ep.len()];
        if let Some(ps) = paths.as_ref().filter(|ps| ps.iter().all(cached)) {
            for (t, (d, r)) in ps.iter().enumerate() {
                let (depth, num_traces) = read_depth_raw(d)?;
                let rgb = if overlay {
                    Some(read_rgb_raw(r)?)
                } else {
                    None
                };
                traced[t] = Some((depth, num_traces, rgb));
            }
        } else {
            let mut pipeline = self.cfg.pipeline()?;
            for (t, step) in ep.steps.iter().enumerate().take(needed) {
                let depth = self.cfg.frame_depth(step, t, &dir)?;
                let raw = overlay.then(|| depth.clone());
                let at =
                    |e: String| DataError::Invalid(format!("{}: step {t}: {e}", dir.display()));
                let out = pipeline
                    .step(step.rgb.clone(), depth)
                    .map_err(|e| at(e.to_string()))?;
                let (depth, rgb) = match raw {
                    Some(raw) => {
                        let rgb =
                            draw_traces_rgb(&step.rgb, &out.traces, &RgbRenderConfig::default())
                                .map_err(|e| at(e.to_string()))?;
                        (raw, Some(rgb))
                    }
                    None => (out.traced_depth, None),
                };
                if let Some(ps) = &paths {
                    write_depth_raw(&ps[t].0, &depth, out.traces.len())?;
                    if let Some(rgb) = &rgb {
                        write_rgb_raw(&ps[t].1, rgb)?;
                    }
                }
                traced[t] = Some((depth, out.traces.len(), rgb));
            }
        }
        let n = targets.actions.len();
        let mut samples = Vec::with_capacity(n);
        for (i, &frame) in targets.frames.iter().enumerate() {
            let Some((depth, num_traces, traced_rgb)) = traced[frame].take() else {
                return Err(DataError::Invalid(format!(
                    "{}: no traced depth for step {frame}",
                    dir.display()
                )));
            };
            let mut actions = Vec::with_capacity(self.cfg.chunk);
            let mut action_pad = Vec::with_capacity(self.cfg.chunk);
            for k in 0..self.cfg.chunk {
                let j = i + k;
                actions.push(targets.actions[j.min(n - 1)]);
                action_pad.push(j >= n);
            }
            samples.push(TrainingSample {
                episode: index,
                step: frame,
                instruction: ep.instruction.clone(),
                rgb: ep.steps[frame].rgb.clone(),
                traced_depth: depth,
                num_traces,
                traced_rgb,
                actions,
                action_pad,
                aux: st_data::privileged::object_offsets(&ep.steps[frame]),
            });
        }
        Ok(samples)
    }
}

impl Iterator for SampleIter<'_> {
    type Item = Result<TrainingSample>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(s) = self.pending.next() {
                return Some(Ok(s));
            }
            let e = self.episodes.next()?;
            match self.episode_samples(e) {
                Ok(v) => self.pending = v.into_iter(),
                Err(err) => return Some(Err(err)),
            }
        }
    }
}

/// A frame's traced depth, number of traces and (with `overlay`) traced RGB.
type Traced = (DepthMap, usize, Option<Rgb8Image>);

fn header(magic: &[u8; 4], w: usize, h: usize, n: usize) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(16 + w * h * 4);
    bytes.extend_from_slice(magic);
    for v in [w, h, n] {
        bytes.extend_from_slice(&u32::try_from(v).unwrap_or(u32::MAX).to_le_bytes());
    }
    bytes
}

/// Reads the header of a raw cache file: (width, height, count) and the payload.
fn read_header<'a>(
    path: &Path,
    bytes: &'a [u8],
    magic: &[u8; 4],
) -> Result<([usize; 3], &'a [u8])> {
    if bytes.len() < 16 || &bytes[..4] != magic {
        return Err(DataError::Dataset {
            path: path.to_path_buf(),
            message: format!(
                "not a cached sample file: missing {} header",
                String::from_utf8_lossy(magic)
            ),
        });
    }
    let at = |i: usize| {
        u32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]) as usize
    };
    Ok(([at(4), at(8), at(12)], &bytes[16..]))
}

/// Writes a traced RGB frame as raw data (`STR1`, `u32` width, height, 0, then the bytes),
/// atomically.
pub fn write_rgb_raw(path: &Path, img: &Rgb8Image) -> Result<()> {
    let mut bytes = header(b"STR1", img.width, img.height, 0);
    bytes.extend_from_slice(&img.data);
    st_core::io::write_atomic(path, &bytes)?;
    Ok(())
}

/// Reads a traced RGB frame written by [`write_rgb_raw`].
pub fn read_rgb_raw(path: &Path) -> Result<Rgb8Image> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    let ([w, h, _], data) = read_header(path, &bytes, b"STR1")?;
    if data.len() != w * h * 3 {
        return Err(DataError::Dataset {
            path: path.to_path_buf(),
            message: format!("{w}x{h} RGB expected, file has {} bytes", bytes.len()),
        });
    }
    Ok(Rgb8Image::from_raw(w, h, data.to_vec())?)
}

/// Writes a traced depth map as raw little-endian data (`STD1`, `u32` width, height, number of
/// traces, then `f32` depths), atomically.
pub fn write_depth_raw(path: &Path, d: &DepthMap, num_traces: usize) -> Result<()> {
    let mut bytes = header(b"STD1", d.width, d.height, num_traces);
    for v in &d.data {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    st_core::io::write_atomic(path, &bytes)?;
    Ok(())
}

/// Reads a traced depth map and its number of traces written by [`write_depth_raw`].
pub fn read_depth_raw(path: &Path) -> Result<(DepthMap, usize)> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    let ([w, h, n], payload) = read_header(path, &bytes, b"STD1")?;
    if payload.len() != w * h * 4 {
        return Err(DataError::Dataset {
            path: path.to_path_buf(),
            message: format!(
                "not a cached depth map: {w}x{h} f32 values expected, file has {} bytes",
                bytes.len()
            ),
        });
    }
    let data = payload
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok((DepthMap::from_raw(w, h, data)?, n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_depth_source_and_tracker_are_part_of_the_cache_key() {
        let lk = SampleConfig::default();
        // Caches written before estimators and trackers existed keep their key.
        assert!(lk.settings_text().starts_with("v1\ntraces "));
        assert!(!lk.settings_text().contains("depth ") && !lk.settings_text().contains("tracker"));
        let zoe = SampleConfig {
            depth: Some(SampleDepth {
                estimator: Arc::new(st_core::ObservationDepth),
                id: "zoedepth ckpt at 224".into(),
            }),
            ..SampleConfig::default()
        };
        let tracked = SampleConfig {
            tracker: Some(SampleTracker {
                make: Arc::new(|| -> Box<dyn PointTracker> {
                    Box::new(st_traces::LucasKanade::new(LkConfig::default()))
                }),
                id: "cotracker3 w.safetensors at 384x512".into(),
            }),
            ..SampleConfig::default()
        };
        let keys = [lk.cache_key(), zoe.cache_key(), tracked.cache_key()];
        assert!(keys[0] != keys[1] && keys[0] != keys[2] && keys[1] != keys[2]);
        assert!(tracked.settings_text().contains("tracker cotracker3"));
    }
}
