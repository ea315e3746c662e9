//! The project's episode store: episodes on disk as PNG frames plus JSON, with an index.
//!
//! # On-disk format (version 1)
//!
//! ```text
//! ROOT/
//!   index.json                  the list of committed episodes (the commit point)
//!   episode_000000/
//!     episode.json              instruction, actions, states, metrics, camera, metadata
//!     rgb/0000.png              8-bit RGB frame of step 0, 0001.png, ...
//!     depth/0000.png            16-bit gray PNG, depth in millimetres (0 = invalid); only when
//!                               the episode has depth
//!   episode_000001/
//!   ...
//! ```
//!
//! `index.json`: `{"format": "stvla-episode-store", "version": 1, "episodes": [{"index", "dir",
//! "length", "instruction", "task", "episode_id", "seed", "source", "has_depth", "image_size":
//! [h, w]}]}`.
//!
//! `episode.json`: `{"version": 1, "instruction", "length", "image_size": [h, w], "has_depth",
//! "intrinsics": {fx, fy, cx, cy} | null, "camera_pose": {p, q} | null, "meta": {task,
//! episode_id, seed, source, file_path, extra}, "metrics": {name: number | bool}, "steps":
//! [{"action": [7], "state": [7], "metrics": {name: number | bool}}]}`. Floats are written in
//! shortest round-trip form, so actions and states read back bit-identical; depth is quantised
//! to whole millimetres (clamped to 65.535 m).
//!
//! Writing is atomic per episode: the episode folder is written under a temporary name
//! (`.tmp-episode_NNNNNN-PID`), renamed into place, then `index.json` is rewritten atomically.
//! An episode folder that is not in the index (a crash between the two) does not count and is
//! replaced by the next write. One writer at a time per store.
//!
//! ```
//! use st_core::{Action, Episode, EpisodeMeta, Rgb8Image, Step};
//! use st_data::store::EpisodeStore;
//! let dir = tempfile::tempdir().unwrap();
//! let mut store = EpisodeStore::create(dir.path()).unwrap();
//! let mut ep = Episode::new("open the drawer", EpisodeMeta::default());
//! ep.push(Step::new(Rgb8Image::new(8, 8), Action::from_array([0.1; 7]), [0.0; 7]));
//! store.write_episode(&ep).unwrap();
//! let back = EpisodeStore::open(dir.path()).unwrap().read_episode(0).unwrap();
//! assert_eq!(back, ep);
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use st_core::episode::{Episode, EpisodeMeta, Metric, Step};
use st_core::json::{read_json, write_json};
use st_core::{io as cio, Action, Intrinsics, Pose};

use crate::error::{DataError, Result};

/// The `format` value of `index.json`.
pub const FORMAT_NAME: &str = "stvla-episode-store";
/// The format version this code writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// An episode's per-step actions and states ([`EpisodeStore::read_meta_and_actions`]).
pub type ActionsStates = (Vec<[f32; 7]>, Vec<[f32; 7]>);

/// One line of `index.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IndexEntry {
    /// Position in the store (0-based, dense).
    pub index: usize,
    /// Folder name below the store root.
    pub dir: String,
    /// Number of steps.
    pub length: usize,
    /// Instruction.
    pub instruction: String,
    /// Task name.
    #[serde(default)]
    pub task: String,
    /// Episode id in its source.
    #[serde(default)]
    pub episode_id: String,
    /// Seed, for simulated episodes.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Source.
    #[serde(default)]
    pub source: String,
    /// Whether depth frames are stored.
    pub has_depth: bool,
    /// `[height, width]` of the frames (`[0, 0]` for an empty episode).
    pub image_size: [usize; 2],
}

#[derive(Serialize, Deserialize)]
struct IndexFile {
    format: String,
    version: u32,
    episodes: Vec<IndexEntry>,
}

#[derive(Serialize, Deserialize)]
struct StepJson {
    action: [f32; 7],
    state: [f32; 7],
    #[serde(default)]
    metrics: BTreeMap<String, Metric>,
}

#[derive(Serialize, Deserialize)]
struct EpisodeJson {
    version: u32,
    instruction: String,
    length: usize,
    image_size: [usize; 2],
    has_depth: bool,
    intrinsics: Option<Intrinsics>,
    camera_pose: Option<Pose>,
    meta: EpisodeMeta,
    #[serde(default)]
    metrics: BTreeMap<String, Metric>,
    steps: Vec<StepJson>,
}

/// An episode store rooted at a folder.
#[derive(Debug)]
pub struct EpisodeStore {
    root: PathBuf,
    entries: Vec<IndexEntry>,
}

fn frame_name(t: usize) -> String {
    format!("{t:04}.png")
}

impl EpisodeStore {
    /// Creates a new, empty store at `root` (the folder is created if needed). Fails when `root`
    /// already holds a store.
    pub fn create(root: impl AsRef<Path>) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        let index = root.join("index.json");
        if index.exists() {
            return Err(DataError::Dataset {
                path: index,
                message: "already an episode store; open it instead of creating it".into(),
            });
        }
        std::fs::create_dir_all(&root).map_err(|e| DataError::io(&root, e))?;
        let store = Self {
            root,
            entries: Vec::new(),
        };
        store.write_index()?;
        Ok(store)
    }

    /// Opens an existing store, reading and checking `index.json`.
    pub fn open(root: impl AsRef<Path>) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        let path = root.join("index.json");
        let file: IndexFile = read_json(&path)?;
        if file.format != FORMAT_NAME {
            return Err(DataError::json(
                &path,
                format!(
                    "field `format` is {:?}, expected {FORMAT_NAME:?}",
                    file.format
                ),
            ));
        }
        if file.version != FORMAT_VERSION {
            return Err(DataError::json(
                &path,
                format!(
                    "field `version` is {}, this build reads version {FORMAT_VERSION}",
                    file.version
                ),
            ));
        }
        for (i, e) in file.episodes.iter().enumerate() {
            if e.index != i {
                return Err(DataError::json(
                    &path,
                    format!("episodes[{i}].index is {}, expected {i}", e.index),
                ));
            }
            if e.dir.contains(['/', '\\']) || e.dir.starts_with('.') {
                return Err(DataError::json(
                    &path,
                    format!("episodes[{i}].dir {:?} is not a plain folder name", e.dir),
                ));
            }
        }
        Ok(Self {
            root,
            entries: file.episodes,
        })
    }

    /// Opens the store at `root`, or creates it when `root` has no `index.json`.
    pub fn open_or_create(root: impl AsRef<Path>) -> Result<Self> {
        if root.as_ref().join("index.json").exists() {
            Self::open(root)
        } else {
            Self::create(root)
        }
    }

    /// The store root.
    #[must_use]
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Number of committed episodes.
    #[must_use]
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether the store holds no episodes.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The index entries, in order.
    #[must_use]
    pub fn entries(&self) -> &[IndexEntry] {
        &self.entries
    }

    fn write_index(&self) -> Result<()> {
        let path = self.root.join("index.json");
        let file = IndexFile {
            format: FORMAT_NAME.into(),
            version: FORMAT_VERSION,
            episodes: self.entries.clone(),
        };
        write_json(&path, &file)?;
        Ok(())
    }

    /// Writes `episode` as the next episode, atomically, and returns its index. The episode is
    /// checked first ([`Episode::check`]); depth must be present on all steps or on none.
    pub fn write_episode(&mut self, episode: &Episode) -> Result<usize> {
        episode.check()?;
        let with_depth = episode.steps.iter().filter(|s| s.depth.is_some()).count();
        if with_depth != 0 && with_depth != episode.len() {
            return Err(DataError::Invalid(format!(
                "episode has depth on {with_depth} of {} steps; the store needs all or none",
                episode.len()
            )));
        }
        let has_depth = with_depth > 0;
        let index = self.entries.len();
        let dir = format!("episode_{index:06}");
        let tmp = self.root.join(format!(".tmp-{dir}-{}", std::process::id()));
        let result = Self::write_episode_files(&tmp, episode, has_depth);
        if let Err(e) = result {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
        let target = self.root.join(&dir);
        if target.exists() {
            // Not in the index, so not committed: left by an interrupted write.
            std::fs::remove_dir_all(&target).map_err(|e| DataError::io(&target, e))?;
        }
        std::fs::rename(&tmp, &target).map_err(|e| {
            let _ = std::fs::remove_dir_all(&tmp);
            DataError::io(&target, e)
        })?;
        let image_size = episode
            .steps
            .first()
            .map_or([0, 0], |s| [s.rgb.height, s.rgb.width]);
        self.entries.push(IndexEntry {
            index,
            dir,
            length: episode.len(),
            instruction: episode.instruction.clone(),
            task: episode.meta.task.clone(),
            episode_id: episode.meta.episode_id.clone(),
            seed: episode.meta.seed,
            source: episode.meta.source.clone(),
            has_depth,
            image_size,
        });
        if let Err(e) = self.write_index() {
            self.entries.pop();
            return Err(e);
        }
        Ok(index)
    }

    fn write_episode_files(dir: &Path, episode: &Episode, has_depth: bool) -> Result<()> {
        if dir.exists() {
            std::fs::remove_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
        }
        let rgb_dir = dir.join("rgb");
        std::fs::create_dir_all(&rgb_dir).map_err(|e| DataError::io(&rgb_dir, e))?;
        let depth_dir = dir.join("depth");
        if has_depth {
            std::fs::create_dir_all(&depth_dir).map_err(|e| DataError::io(&depth_dir, e))?;
        }
        for (t, s) in episode.steps.iter().enumerate() {
            cio::save_rgb_png(&rgb_dir.join(frame_name(t)), &s.rgb)?;
            if let Some(d) = &s.depth {
                cio::save_depth_mm(&depth_dir.join(frame_name(t)), d)?;
            }
        }
        let image_size = episode
            .steps
            .first()
            .map_or([0, 0], |s| [s.rgb.height, s.rgb.width]);
        let json = EpisodeJson {
            version: FORMAT_VERSION,
            instruction: episode.instruction.clone(),
            length: episode.len(),
            image_size,
            has_depth,
            intrinsics: episode.intrinsics,
            camera_pose: episode.camera_pose,
            meta: episode.meta.clone(),
            metrics: episode.metrics.clone(),
            steps: episode
                .steps
                .iter()
                .map(|s| StepJson {
                    action: s.action.to_array(),
                    state: s.state,
                    metrics: s.metrics.clone(),
                })
                .collect(),
        };
        let path = dir.join("episode.json");
        write_json(&path, &json)?;
        Ok(())
    }

    /// The folder of episode `index`.
    pub fn episode_dir(&self, index: usize) -> Result<PathBuf> {
        let e = self.entries.get(index).ok_or_else(|| {
            DataError::Invalid(format!(
                "{}: no episode {index} (the store holds {})",
                self.root.display(),
                self.entries.len()
            ))
        })?;
        Ok(self.root.join(&e.dir))
    }

    /// Reads episode `index` with its frames (and depth, when stored).
    pub fn read_episode(&self, index: usize) -> Result<Episode> {
        let dir = self.episode_dir(index)?;
        let path = dir.join("episode.json");
        let json: EpisodeJson = read_json(&path)?;
        if json.steps.len() != json.length {
            return Err(DataError::json(
                &path,
                format!(
                    "field `length` is {} but `steps` has {} entries",
                    json.length,
                    json.steps.len()
                ),
            ));
        }
        let mut ep = Episode::new(json.instruction, json.meta);
        ep.intrinsics = json.intrinsics;
        ep.camera_pose = json.camera_pose;
        ep.metrics = json.metrics;
        for (t, s) in json.steps.into_iter().enumerate() {
            let rgb = cio::load_rgb(&dir.join("rgb").join(frame_name(t)))?;
            let depth = if json.has_depth {
                Some(cio::load_depth_mm(&dir.join("depth").join(frame_name(t)))?)
            } else {
                None
            };
            let mut step = Step::new(rgb, Action::from_array(s.action), s.state);
            step.depth = depth;
            step.metrics = s.metrics;
            ep.push(step);
        }
        ep.check()
            .map_err(|e| DataError::json(&path, format!("frames on disk: {e}")))?;
        Ok(ep)
    }

    /// The metadata of episode `index` from its `episode.json` alone (no frames read).
    pub fn read_meta(&self, index: usize) -> Result<EpisodeMeta> {
        let path = self.episode_dir(index)?.join("episode.json");
        let json: EpisodeJson = read_json(&path)?;
        Ok(json.meta)
    }

    /// The metadata, actions and states of episode `index` from one read of its `episode.json`
    /// (no frames read), for what needs only the targets and how they were recorded
    /// (statistics, grid fitting).
    pub fn read_meta_and_actions(&self, index: usize) -> Result<(EpisodeMeta, ActionsStates)> {
        let path = self.episode_dir(index)?.join("episode.json");
        let json: EpisodeJson = read_json(&path)?;
        let actions_states = json.steps.iter().map(|s| (s.action, s.state)).unzip();
        Ok((json.meta, actions_states))
    }

    /// `n` distinct episode indices chosen by `seed` (sorted ascending); the same seed gives the
    /// same choice. Fails when `n` exceeds the number of episodes.
    pub fn sample(&self, n: usize, seed: u64) -> Result<Vec<usize>> {
        sample_indices(self.entries.len(), n, seed)
    }
}

/// `n` distinct indices out of `0..len` chosen by `seed` (a partial Fisher-Yates shuffle driven
/// by ChaCha8), sorted ascending.
pub fn sample_indices(len: usize, n: usize, seed: u64) -> Result<Vec<usize>> {
    if n > len {
        return Err(DataError::Invalid(format!(
            "asked for {n} episodes but only {len} are available"
        )));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut all: Vec<usize> = (0..len).collect();
    for i in 0..n {
        let j = rng.random_range(i..len);
        all.swap(i, j);
    }
    let mut picked = all[..n].to_vec();
    picked.sort_unstable();
    Ok(picked)
}

#[cfg(test)]
mod tests {
    use super::*;
    use st_core::{DepthMap, Rgb8Image};

    fn episode(n: usize, depth: bool) -> Episode {
        let mut ep = Episode::new(
            "put carrot on plate",
            EpisodeMeta {
                task: "carrot".into(),
                episode_id: "7".into(),
                seed: Some(3),
                source: "test".into(),
                ..EpisodeMeta::default()
            },
        );
        ep.intrinsics = Some(Intrinsics::new(300.0, 300.0, 3.5, 2.5));
        ep.metrics.insert("success".into(), true.into());
        for t in 0..n {
            let mut rgb = Rgb8Image::new(7, 5);
            rgb.set_pixel(t % 7, 1, [t as u8, 200, 3]);
            let mut step = Step::new(
                rgb,
                Action::from_array([0.1 * t as f32, -1e-7, 3.0, 0.0, 0.5, -0.25, 1.0]),
                [t as f32 / 3.0; 7],
            );
            if depth {
                step.depth = Some(DepthMap::filled(7, 5, 0.5 + t as f32 * 0.001));
            }
            step.metrics
                .insert("reward".into(), (t as f64 * 0.5).into());
            ep.push(step);
        }
        ep
    }

    #[test]
    fn round_trip_with_depth_and_index() {
        let dir = tempfile::tempdir().unwrap();
        let mut store = EpisodeStore::create(dir.path()).unwrap();
        let a = episode(4, true);
        let b = episode(2, false);
        assert_eq!(store.write_episode(&a).unwrap(), 0);
        assert_eq!(store.write_episode(&b).unwrap(), 1);
        let store = EpisodeStore::open(dir.path()).unwrap();
        assert_eq!(store.len(), 2);
        assert_eq!(store.entries()[0].image_size, [5, 7]);
        assert!(store.entries()[0].has_depth);
        assert_eq!(store.read_episode(0).unwrap(), a);
        assert_eq!(store.read_episode(1).unwrap(), b);
        let (meta, (acts, states)) = store.read_meta_and_actions(0).unwrap();
        assert_eq!(meta, a.meta);
        assert_eq!(acts, a.actions());
        assert_eq!(states, a.states());
        assert_eq!(store.read_meta(1).unwrap(), b.meta);
        let e = store.read_episode(2).unwrap_err().to_string();
        assert!(e.contains("no episode 2"), "{e}");
        assert!(EpisodeStore::create(dir.path()).is_err());
        // No temporary folders left behind.
        let names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(names.iter().all(|n| !n.starts_with(".tmp")), "{names:?}");
    }

    #[test]
    fn uncommitted_folder_is_replaced_and_partial_depth_rejected() {
        let dir = tempfile::tempdir().unwrap();
        let mut store = EpisodeStore::create(dir.path()).unwrap();
        std::fs::create_dir_all(dir.path().join("episode_000000/rgb")).unwrap();
        std::fs::write(dir.path().join("episode_000000/junk"), b"x").unwrap();
        let mut bad = episode(3, true);
        bad.steps[1].depth = None;
        assert!(store.write_episode(&bad).is_err());
        assert!(store.is_empty());
        store.write_episode(&episode(1, false)).unwrap();
        assert!(!dir.path().join("episode_000000/junk").exists());
    }

    #[test]
    fn bad_index_named() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("index.json"),
            br#"{"format":"other","version":1,"episodes":[]}"#,
        )
        .unwrap();
        let e = EpisodeStore::open(dir.path()).unwrap_err().to_string();
        assert!(e.contains("index.json") && e.contains("format"), "{e}");
        let e = EpisodeStore::open(dir.path().join("nope"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("nope"), "{e}");
    }

    #[test]
    fn sampling_is_seeded_and_distinct() {
        let a = sample_indices(100, 52, 0).unwrap();
        assert_eq!(a, sample_indices(100, 52, 0).unwrap());
        assert_ne!(a, sample_indices(100, 52, 1).unwrap());
        let mut d = a.clone();
        d.dedup();
        assert_eq!(d.len(), 52);
        assert!(a.iter().all(|&i| i < 100));
        assert_eq!(sample_indices(5, 5, 9).unwrap(), vec![0, 1, 2, 3, 4]);
        assert!(sample_indices(5, 6, 0).is_err());
    }

    #[test]
    fn metric_json_is_plain() {
        let m: BTreeMap<String, Metric> = [
            ("a".to_string(), true.into()),
            ("b".to_string(), 0.5.into()),
        ]
        .into();
        assert_eq!(serde_json::to_string(&m).unwrap(), r#"{"a":true,"b":0.5}"#);
    }
}
