//! Streaming Lucas–Kanade: each pushed frame advances every live track by one frame, so the
//! cost of a step does not depend on the buffer length; dead grid points are re-seeded.

use std::collections::VecDeque;

use st_core::Rgb8Image;

use super::pyramid::Pyramid;
use super::refine::{Params, Scratch};
use super::{build_pyramid, check_frame_size, check_frame_usable, seedable, step_point, LkConfig};
use crate::error::{Result, TraceError};
use crate::grid::{grid_queries, GridConfig};
use st_core::tracker::Tracks;

/// One track: its grid slot, the frame it was born on and its visible positions.
#[derive(Clone, Debug)]
struct Track {
    /// Frame index (since reset) of `positions[0]`.
    start: usize,
    /// Positions on frames `start ..= start + positions.len() - 1`, all visible.
    positions: VecDeque<[f32; 2]>,
    /// Whether the track is still alive (visible on the last pushed frame).
    alive: bool,
}

impl Track {
    fn last_frame(&self) -> usize {
        self.start + self.positions.len() - 1
    }
}

/// The streaming pyramidal Lucas–Kanade tracker over a grid of query points.
///
/// Every grid slot holds at most one live track. On the first frame of an episode every grid
/// point with enough texture (the tracker's minimum-eigenvalue test) is seeded; on each later
/// frame the live tracks advance by one frame and every slot without a live track is re-seeded
/// at its grid point on the new frame. [`StreamingLk::tracks`] reports the tracks over the last
/// `min(buffer, pushed)` frames.
#[derive(Clone, Debug)]
pub struct StreamingLk {
    cfg: LkConfig,
    grid: GridConfig,
    buffer: usize,
    prm: Params,
    scratch: Scratch,
    prev: Option<Pyramid>,
    /// The pyramid before `prev`, kept so that its buffers are reused for the next frame.
    spare: Pyramid,
    size: (usize, usize),
    pushed: usize,
    seeds: Vec<[f32; 2]>,
    /// Index in `tracks` of each slot's live track.
    slot_track: Vec<Option<usize>>,
    tracks: Vec<Track>,
}

impl StreamingLk {
    /// A streaming tracker with these parameters, over `grid`, reporting the last `buffer` frames
    /// (parameters are checked on the first push).
    #[must_use]
    pub fn new(cfg: LkConfig, grid: GridConfig, buffer: usize) -> Self {
        Self {
            cfg,
            grid,
            buffer,
            prm: cfg.params(),
            scratch: Scratch::default(),
            prev: None,
            spare: Pyramid::empty(),
            size: (0, 0),
            pushed: 0,
            seeds: Vec::new(),
            slot_track: Vec::new(),
            tracks: Vec::new(),
        }
    }

    /// Forgets everything (a new episode); the next push starts fresh tracks.
    pub fn reset(&mut self) {
        self.prev = None;
        self.size = (0, 0);
        self.pushed = 0;
        self.seeds.clear();
        self.slot_track.clear();
        self.tracks.clear();
    }

    /// Frames pushed since the last reset.
    #[must_use]
    pub fn pushed(&self) -> usize {
        self.pushed
    }

    /// Tracks alive on the last pushed frame.
    #[must_use]
    pub fn live_count(&self) -> usize {
        self.slot_track.iter().filter(|s| s.is_some()).count()
    }

    /// Advances every live track to `frame`, ends the ones that are lost, and re-seeds grid
    /// slots without a live track at their grid point on `frame`.
    pub fn push(&mut self, frame: &Rgb8Image) -> Result<()> {
        let t = self.pushed;
        let what = format!("frame {t}");
        if t == 0 {
            self.cfg.validate()?;
            if self.buffer == 0 {
                return Err(TraceError::Invalid(
                    "buffer: expected at least 1 frame, got 0".into(),
                ));
            }
            check_frame_usable(frame, &what)?;
            self.grid.validate(frame.width, frame.height)?;
            self.size = (frame.width, frame.height);
            self.seeds = grid_queries(frame.width, frame.height, &self.grid);
            self.slot_track = vec![None; self.seeds.len()];
        } else {
            check_frame_size(frame, &what, self.size.0, self.size.1)?;
        }
        let mut next = std::mem::replace(&mut self.spare, Pyramid::empty());
        build_pyramid(&self.cfg, &self.prm, frame, &mut next);
        if let Some(prev) = &self.prev {
            for slot in &mut self.slot_track {
                let Some(ti) = *slot else { continue };
                let tr = &mut self.tracks[ti];
                let p = tr.positions.back().copied().unwrap_or([0.0, 0.0]);
                match step_point(&self.cfg, &self.prm, prev, &next, p, &mut self.scratch) {
                    Some(q) => tr.positions.push_back(q),
                    None => {
                        tr.alive = false;
                        *slot = None;
                    }
                }
            }
        }
        // Drop what left the window, trim the rest, then re-seed empty slots.
        let window_start = (t + 1).saturating_sub(self.buffer);
        let mut remap = vec![usize::MAX; self.tracks.len()];
        let mut kept = Vec::with_capacity(self.tracks.len() + self.seeds.len());
        for (i, mut tr) in std::mem::take(&mut self.tracks).into_iter().enumerate() {
            if tr.last_frame() < window_start {
                continue;
            }
            while tr.start < window_start {
                tr.positions.pop_front();
                tr.start += 1;
            }
            remap[i] = kept.len();
            kept.push(tr);
        }
        self.tracks = kept;
        for (slot, seed) in self.slot_track.iter_mut().zip(&self.seeds) {
            if let Some(ti) = slot {
                *ti = remap[*ti];
            } else if seedable(&self.prm, &next, *seed, &mut self.scratch) {
                *slot = Some(self.tracks.len());
                self.tracks.push(Track {
                    start: t,
                    positions: VecDeque::from([*seed]),
                    alive: true,
                });
            }
        }
        if let Some(old) = self.prev.replace(next) {
            self.spare = old;
        }
        self.pushed += 1;
        Ok(())
    }

    /// The tracks over the last `min(buffer, pushed)` frames, oldest track first: before its
    /// birth a track sits at its seed with `visible = false`; after its death at its last visible
    /// position with `visible = false`.
    #[must_use]
    pub fn tracks(&self) -> Tracks {
        let mut out = Tracks::default();
        self.tracks_into(&mut out);
        out
    }

    /// [`StreamingLk::tracks`] written into `out`, reusing its vectors (no allocation once
    /// `out` has held tracks as long as these).
    pub fn tracks_into(&self, out: &mut Tracks) {
        let span = self.buffer.min(self.pushed);
        let first = self.pushed - span;
        let mut n = 0;
        let live = if span == 0 { &[][..] } else { &self.tracks[..] };
        for tr in live {
            let (Some(&head), Some(&tail)) = (tr.positions.front(), tr.positions.back()) else {
                continue;
            };
            if n == out.points.len() {
                out.points.push(Vec::with_capacity(span));
                out.visible.push(Vec::with_capacity(span));
            }
            let (pts, vis) = (&mut out.points[n], &mut out.visible[n]);
            n += 1;
            // `push` trims every track to the window, so it starts at or after `first`.
            debug_assert!(tr.start >= first);
            let lead = tr.start.saturating_sub(first).min(span);
            let (a, b) = tr.positions.as_slices();
            let seen = tr.positions.len().min(span - lead);
            let (a, b) = (&a[..seen.min(a.len())], &b[..seen - seen.min(a.len())]);
            pts.clear();
            pts.resize(lead, head);
            pts.extend_from_slice(a);
            pts.extend_from_slice(b);
            pts.resize(span, tail);
            vis.clear();
            vis.resize(lead, false);
            vis.resize(lead + seen, true);
            vis.resize(span, false);
            debug_assert!(tr.alive || vis.last() == Some(&false));
        }
        out.points.truncate(n);
        out.visible.truncate(n);
    }
}
