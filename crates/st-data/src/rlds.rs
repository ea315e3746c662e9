//! RLDS episodes stored as one `tf.train.Example` per episode (TFDS), for the Bridge layouts.
//!
//! - `bridge_dataset` 1.0.0 (Octo/OpenVLA/SpatialVLA's `bridge_orig`): `steps/observation/
//!   image_0..3`, `steps/observation/state`, `steps/action` (7 floats a step),
//!   `steps/language_instruction`, `steps/is_first|is_last|is_terminal`, `steps/reward`,
//!   `steps/discount`, `episode_metadata/file_path|episode_id|has_image_k|has_language`.
//! - OXE `bridge` 0.1.0: `steps/observation/image`, `steps/observation/state`,
//!   `steps/observation/natural_language_instruction`, `steps/action/world_vector` (3),
//!   `steps/action/rotation_delta` (3), `steps/action/open_gripper` (bool); the 7-D action is
//!   assembled as `[world_vector, rotation_delta, open_gripper]`.
//!
//! The number of steps `T` is the length of `steps/is_first`; per-step tensors are flattened
//! (`steps/action` holds `T * 7` floats). Episodes may have any length.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use st_core::episode::{Episode, EpisodeMeta, Step};
use st_core::{Action, Rgb8Image};

use crate::dataset::TfdsDataset;
use crate::error::{DataError, RecordFault, Result};
use crate::example::Example;
use crate::tfrecord::{Record, TfRecordReader};

/// Which images to decode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodeImages {
    /// Every step's image of the selected camera.
    All,
    /// Only step 0's (enough for the image size).
    First,
    /// None.
    None,
}

/// Options of the RLDS reader.
#[derive(Clone, Debug)]
pub struct RldsOptions {
    /// Camera key below `steps/observation/` (`image_0` default; `image` for OXE `bridge`).
    pub camera: String,
    /// Which images to decode.
    pub decode: DecodeImages,
}

impl Default for RldsOptions {
    fn default() -> Self {
        Self {
            camera: "image_0".into(),
            decode: DecodeImages::All,
        }
    }
}

/// The episode layout of a record.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// `bridge_dataset` 1.0.0.
    BridgeDataset,
    /// OXE `bridge` 0.1.0.
    OxeBridge,
}

/// One RLDS episode as stored, with the selected camera's images decoded.
#[derive(Clone, Debug, PartialEq)]
pub struct RldsEpisode {
    /// Shard it came from.
    pub shard: PathBuf,
    /// Record index within the shard.
    pub record: u64,
    /// Layout it was read as.
    pub layout: Layout,
    /// `episode_metadata/file_path` (empty when absent).
    pub file_path: String,
    /// `episode_metadata/episode_id`, when present.
    pub episode_id: Option<i64>,
    /// Instruction of step 0 (empty when absent).
    pub instruction: String,
    /// Raw 7-D actions, one per step.
    pub actions: Vec<[f32; 7]>,
    /// Raw 7-D states, one per step.
    pub states: Vec<[f32; 7]>,
    /// `steps/is_first`.
    pub is_first: Vec<bool>,
    /// `steps/is_last`.
    pub is_last: Vec<bool>,
    /// `steps/is_terminal`.
    pub is_terminal: Vec<bool>,
    /// `steps/reward` (empty when absent).
    pub reward: Vec<f32>,
    /// `steps/discount` (empty when absent).
    pub discount: Vec<f32>,
    /// Decoded images of the camera (all steps, only step 0, or none, per [`DecodeImages`]).
    pub images: Vec<Rgb8Image>,
    /// The encoded camera images of every step, as stored.
    pub encoded: Vec<Vec<u8>>,
    /// `[height, width]` of the camera images (from the first decoded image; `[0, 0]` if none).
    pub image_size: [usize; 2],
    /// `episode_metadata/has_*` flags, sorted by name (not trustworthy for Bridge cameras).
    pub flags: BTreeMap<String, bool>,
}

impl RldsEpisode {
    /// Number of steps.
    #[must_use]
    pub fn len(&self) -> usize {
        self.is_first.len()
    }

    /// Whether the episode has no steps.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.is_first.is_empty()
    }

    /// Decodes the camera images of every step (when not all decoded yet); errors name the
    /// shard, record and step.
    pub fn decode_all(&mut self) -> Result<()> {
        if self.images.len() == self.encoded.len() {
            return Ok(());
        }
        let mut images = Vec::with_capacity(self.encoded.len());
        for (i, b) in self.encoded.iter().enumerate() {
            images.push(decode_image(b).map_err(|m| DataError::Record {
                path: self.shard.clone(),
                record: self.record,
                offset: 0,
                fault: RecordFault::Jpeg(format!("camera step {i}: {m}")),
            })?);
        }
        self.image_size = images.first().map_or([0, 0], |im| [im.height, im.width]);
        self.images = images;
        Ok(())
    }

    /// Converts to the project's [`Episode`]; needs every image decoded ([`DecodeImages::All`]
    /// or [`RldsEpisode::decode_all`]).
    /// Step metrics carry `is_first`, `is_last`, `is_terminal`, `reward`, `discount`.
    pub fn to_episode(&self, source: &str) -> Result<Episode> {
        if self.images.len() != self.len() {
            return Err(DataError::Invalid(format!(
                "{}: record {}: {} of {} images decoded; read with DecodeImages::All",
                self.shard.display(),
                self.record,
                self.images.len(),
                self.len()
            )));
        }
        let mut extra = BTreeMap::new();
        extra.insert("shard".to_string(), self.shard.display().to_string());
        extra.insert("record".to_string(), self.record.to_string());
        for (k, v) in &self.flags {
            extra.insert(k.clone(), v.to_string());
        }
        let meta = EpisodeMeta {
            task: String::new(),
            episode_id: self.episode_id.map(|i| i.to_string()).unwrap_or_default(),
            seed: None,
            source: source.to_string(),
            file_path: self.file_path.clone(),
            extra,
        };
        let mut ep = Episode::new(self.instruction.clone(), meta);
        for t in 0..self.len() {
            let mut s = Step::new(
                self.images[t].clone(),
                Action::from_array(self.actions[t]),
                self.states[t],
            );
            s.metrics.insert("is_first".into(), self.is_first[t].into());
            s.metrics.insert("is_last".into(), self.is_last[t].into());
            s.metrics
                .insert("is_terminal".into(), self.is_terminal[t].into());
            if let Some(r) = self.reward.get(t) {
                s.metrics.insert("reward".into(), f64::from(*r).into());
            }
            if let Some(d) = self.discount.get(t) {
                s.metrics.insert("discount".into(), f64::from(*d).into());
            }
            ep.push(s);
        }
        Ok(ep)
    }
}

fn feat(m: impl Into<String>) -> RecordFault {
    RecordFault::Feature(m.into())
}

fn chunk7(name: &str, v: &[f32], t: usize) -> std::result::Result<Vec<[f32; 7]>, RecordFault> {
    if v.len() != t * 7 {
        return Err(feat(format!(
            "`{name}` has {} values, expected {t} steps x 7 = {}",
            v.len(),
            t * 7
        )));
    }
    Ok(v.chunks_exact(7)
        .map(|c| [c[0], c[1], c[2], c[3], c[4], c[5], c[6]])
        .collect())
}

fn flags_of(ex: &Example, name: &str, t: usize) -> std::result::Result<Vec<bool>, RecordFault> {
    if !ex.has(name) {
        return Ok(vec![false; t]);
    }
    let v = ex.ints(name)?;
    if v.len() != t {
        return Err(feat(format!(
            "`{name}` has {} values, expected {t}",
            v.len()
        )));
    }
    Ok(v.iter().map(|&x| x != 0).collect())
}

fn optional_floats(
    ex: &Example,
    name: &str,
    t: usize,
) -> std::result::Result<Vec<f32>, RecordFault> {
    if !ex.has(name) {
        return Ok(Vec::new());
    }
    let v = ex.floats(name)?;
    if v.len() != t {
        return Err(feat(format!(
            "`{name}` has {} values, expected {t}",
            v.len()
        )));
    }
    Ok(v.to_vec())
}

/// Decodes one JPEG (or PNG) image to RGB.
pub fn decode_image(bytes: &[u8]) -> std::result::Result<Rgb8Image, String> {
    let img = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| e.to_string())?
        .decode()
        .map_err(|e| e.to_string())?
        .into_rgb8();
    let (w, h) = img.dimensions();
    Rgb8Image::from_raw(w as usize, h as usize, img.into_raw()).map_err(|e| e.to_string())
}

/// Parses one decoded example as an RLDS episode (the layout is detected from its keys);
/// `shard` and `record` tag the result.
pub fn parse_episode(
    ex: &Example,
    opts: &RldsOptions,
    shard: &Path,
    record: u64,
) -> std::result::Result<RldsEpisode, RecordFault> {
    let layout = if ex.has("steps/action/world_vector") {
        Layout::OxeBridge
    } else {
        Layout::BridgeDataset
    };
    let t = ex.ints("steps/is_first")?.len();
    let actions = match layout {
        Layout::BridgeDataset => chunk7("steps/action", ex.floats("steps/action")?, t)?,
        Layout::OxeBridge => {
            let wv = ex.floats("steps/action/world_vector")?;
            let rd = ex.floats("steps/action/rotation_delta")?;
            let og = ex.ints("steps/action/open_gripper")?;
            if wv.len() != 3 * t || rd.len() != 3 * t || og.len() != t {
                return Err(feat(format!(
                    "OXE action parts have {}/{}/{} values, expected {}/{}/{t}",
                    wv.len(),
                    rd.len(),
                    og.len(),
                    3 * t,
                    3 * t
                )));
            }
            (0..t)
                .map(|i| {
                    let g = if og[i] != 0 { 1.0 } else { 0.0 };
                    [
                        wv[3 * i],
                        wv[3 * i + 1],
                        wv[3 * i + 2],
                        rd[3 * i],
                        rd[3 * i + 1],
                        rd[3 * i + 2],
                        g,
                    ]
                })
                .collect()
        }
    };
    let states = chunk7(
        "steps/observation/state",
        ex.floats("steps/observation/state")?,
        t,
    )?;
    let instr_key = match layout {
        Layout::BridgeDataset => "steps/language_instruction",
        Layout::OxeBridge => "steps/observation/natural_language_instruction",
    };
    let instruction = if ex.has(instr_key) {
        ex.texts(instr_key)?.into_iter().next().unwrap_or_default()
    } else {
        String::new()
    };
    let camera = format!("steps/observation/{}", opts.camera);
    let jpegs = ex.bytes(&camera).map_err(|e| match e {
        RecordFault::Feature(m) => feat(format!(
            "{m} (camera `{}`; pick another with the camera option)",
            opts.camera
        )),
        other => other,
    })?;
    if jpegs.len() != t {
        return Err(feat(format!(
            "`{camera}` has {} images, expected {t}",
            jpegs.len()
        )));
    }
    let n_decode = match opts.decode {
        DecodeImages::All => t,
        DecodeImages::First => t.min(1),
        DecodeImages::None => 0,
    };
    let mut images = Vec::with_capacity(n_decode);
    for (i, b) in jpegs.iter().take(n_decode).enumerate() {
        images.push(
            decode_image(b).map_err(|m| RecordFault::Jpeg(format!("`{camera}` step {i}: {m}")))?,
        );
    }
    if let Some(first) = images.first() {
        if let Some((i, im)) = images
            .iter()
            .enumerate()
            .find(|(_, im)| (im.width, im.height) != (first.width, first.height))
        {
            return Err(RecordFault::Jpeg(format!(
                "`{camera}` step {i} is {}x{}, step 0 is {}x{}",
                im.width, im.height, first.width, first.height
            )));
        }
    }
    let image_size = images.first().map_or([0, 0], |im| [im.height, im.width]);
    let mut flags = BTreeMap::new();
    if let Some(all) = ex.features() {
        for (k, f) in all {
            if let Some(name) = k.strip_prefix("episode_metadata/") {
                if name.starts_with("has_") {
                    if let Some(crate::example::feature::Kind::Int64List(l)) = &f.kind {
                        flags.insert(name.to_string(), l.value.first().is_some_and(|&v| v != 0));
                    }
                }
            }
        }
    }
    let file_path = if ex.has("episode_metadata/file_path") {
        ex.texts("episode_metadata/file_path")?
            .into_iter()
            .next()
            .unwrap_or_default()
    } else {
        String::new()
    };
    let episode_id = if ex.has("episode_metadata/episode_id") {
        ex.ints("episode_metadata/episode_id")?.first().copied()
    } else {
        None
    };
    let encoded = jpegs.to_vec();
    Ok(RldsEpisode {
        encoded,
        shard: shard.to_path_buf(),
        record,
        layout,
        file_path,
        episode_id,
        instruction,
        actions,
        states,
        is_first: flags_of(ex, "steps/is_first", t)?,
        is_last: flags_of(ex, "steps/is_last", t)?,
        is_terminal: flags_of(ex, "steps/is_terminal", t)?,
        reward: optional_floats(ex, "steps/reward", t)?,
        discount: optional_floats(ex, "steps/discount", t)?,
        images,
        image_size,
        flags,
    })
}

/// Decodes one record into an episode; errors name the shard, record and what failed.
pub fn decode_record(path: &Path, rec: &Record, opts: &RldsOptions) -> Result<RldsEpisode> {
    let fault = |fault| DataError::Record {
        path: path.to_path_buf(),
        record: rec.index,
        offset: rec.offset,
        fault,
    };
    let ex = Example::decode_bytes(&rec.data).map_err(fault)?;
    parse_episode(&ex, opts, path, rec.index).map_err(fault)
}

/// Streams the episodes of every shard of a dataset, in shard order, one record at a time.
/// A bad record yields an error (naming shard, record, and what failed) and reading goes on
/// with the next one where the framing allows; the caller decides whether to stop.
pub struct RldsReader {
    shards: std::vec::IntoIter<PathBuf>,
    current: Option<TfRecordReader<std::io::BufReader<std::fs::File>>>,
    opts: RldsOptions,
}

impl RldsReader {
    /// Reads the shards of `dataset`.
    #[must_use]
    pub fn new(dataset: &TfdsDataset, opts: RldsOptions) -> Self {
        Self {
            shards: dataset.shards.clone().into_iter(),
            current: None,
            opts,
        }
    }
}

impl Iterator for RldsReader {
    type Item = Result<RldsEpisode>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if self.current.is_none() {
                let shard = self.shards.next()?;
                match TfRecordReader::open(&shard) {
                    Ok(r) => self.current = Some(r),
                    Err(e) => return Some(Err(e)),
                }
            }
            let reader = self.current.as_mut()?;
            match reader.next() {
                Some(Ok(rec)) => {
                    let path = reader.path().to_path_buf();
                    return Some(decode_record(&path, &rec, &self.opts));
                }
                Some(Err(e)) => return Some(Err(e)),
                None => self.current = None,
            }
        }
    }
}

/// Reads every episode of `dataset`, calling `f(position, episode)` for each good one in order
/// (`position` counts good episodes from 0) until `f` returns `false`. A bad record stops the run
/// with its error, or, with `skip_corrupt`, is counted and passed over; other errors (I/O, and
/// errors from `f`) always stop it. Returns the number of episodes skipped or lost: the records
/// skipped, or, when a whole read ends with fewer episodes than `dataset_info.json` declares
/// (a bad record header hides the rest of its shard), the declared count minus those read.
/// Without `skip_corrupt` such a shortfall is an error.
pub fn for_each_episode(
    dataset: &TfdsDataset,
    opts: &RldsOptions,
    skip_corrupt: bool,
    mut f: impl FnMut(usize, RldsEpisode) -> Result<bool>,
) -> Result<u64> {
    let mut skipped = 0;
    let mut pos = 0u64;
    for item in RldsReader::new(dataset, opts.clone()) {
        match item {
            Ok(ep) => {
                pos += 1;
                if !f(pos as usize - 1, ep)? {
                    return Ok(skipped);
                }
            }
            Err(e) if skip_corrupt && e.is_record_fault() => skipped += 1,
            Err(e) => return Err(e),
        }
    }
    match dataset.expected_episodes() {
        Some(want) if pos < want && !skip_corrupt => Err(DataError::Dataset {
            path: dataset.dir.clone(),
            message: format!(
                "dataset_info.json declares {want} episodes of split `{}`, the shards hold {pos}",
                dataset.split
            ),
        }),
        Some(want) if pos < want => Ok(skipped.max(want - pos)),
        _ => Ok(skipped),
    }
}

/// Writes the episodes of `dataset` whose position passes `keep` into `store`, at most `limit`
/// of them, decoding frames only of the kept ones. With `skip_corrupt`, a bad record or an
/// episode whose frames fail to decode is passed to `on_skip` and passed over. Returns the
/// episodes written and the records skipped by the reader.
pub fn write_episodes(
    dataset: &TfdsDataset,
    opts: &RldsOptions,
    skip_corrupt: bool,
    store: &mut crate::EpisodeStore,
    keep: impl Fn(usize) -> bool,
    limit: usize,
    mut on_skip: impl FnMut(&DataError),
) -> Result<(usize, u64)> {
    let source = dataset.source_name();
    let opts = RldsOptions {
        decode: DecodeImages::None,
        ..opts.clone()
    };
    let mut written = 0usize;
    let skipped = for_each_episode(dataset, &opts, skip_corrupt, |i, mut e| {
        if written >= limit {
            return Ok(false);
        }
        if keep(i) {
            match e.decode_all() {
                Ok(()) => {
                    store.write_episode(&e.to_episode(&source)?)?;
                    written += 1;
                }
                Err(err) if skip_corrupt => on_skip(&err),
                Err(err) => return Err(err),
            }
        }
        Ok(true)
    })?;
    Ok((written, skipped))
}

/// Writes every episode of `dataset` into a new episode store at `out`, atomically: into
/// `OUT.partial` first (removed and redone if a previous run left it), renamed when complete.
/// Returns the number of episodes.
pub fn rlds_to_store(dataset: &TfdsDataset, opts: &RldsOptions, out: &Path) -> Result<usize> {
    let tmp = out.with_extension("partial");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| DataError::io(&tmp, e))?;
    }
    let mut store = crate::EpisodeStore::create(&tmp)?;
    let (n, _) = write_episodes(
        dataset,
        opts,
        false,
        &mut store,
        |_| true,
        usize::MAX,
        |_| {},
    )?;
    std::fs::rename(&tmp, out).map_err(|e| DataError::io(out, e))?;
    Ok(n)
}
