//! The point-tracker interface shared by Lucas–Kanade (`st-traces`) and CoTracker3 (`st-model`),
//! beside [`crate::DepthEstimator`] so that neither implementation depends on the other's crate.

use crate::error::CoreError;
use crate::Rgb8Image;

/// Tracks of `N` points through `T` frames: `points[i][t]` is the pixel position `[x, y]` of point
/// `i` in frame `t` (pixel centres at integer coordinates, as OpenCV and CoTracker use), and
/// `visible[i][t]` whether the tracker saw it there. A position where `visible` is false is the
/// tracker's last estimate and must not be drawn.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tracks {
    /// `[point][frame]` positions in pixels.
    pub points: Vec<Vec<[f32; 2]>>,
    /// `[point][frame]` visibility.
    pub visible: Vec<Vec<bool>>,
}

impl Tracks {
    /// Number of tracked points.
    #[must_use]
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether there are no tracks.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Number of frames the tracks span (0 when empty).
    #[must_use]
    pub fn num_frames(&self) -> usize {
        self.points.first().map_or(0, Vec::len)
    }
}

/// Why a point tracker could not track.
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// The frames, the queries or the tracker's settings are not usable (the message names which).
    #[error("{0}")]
    Invalid(String),
    /// The tracker itself failed (for example a learned model's forward pass).
    #[error("tracker {tracker}: {message}")]
    Failed {
        /// The tracker's name (`"cotracker3"`).
        tracker: String,
        /// What went wrong.
        message: String,
    },
    /// File or image I/O.
    #[error(transparent)]
    Core(#[from] CoreError),
}

/// A point tracker in *window* mode: given a clip and query points on its first frame, it returns
/// every point's position and visibility in every frame of the clip.
pub trait PointTracker: Send {
    /// A short name for logs and reports (`"lk"`, `"cotracker3"`).
    fn name(&self) -> &str;

    /// Tracks `queries` (pixel positions on `frames[0]`) through all of `frames`. All frames must
    /// have one size; the result has `queries.len()` tracks of `frames.len()` positions.
    fn track(&mut self, frames: &[&Rgb8Image], queries: &[[f32; 2]]) -> Result<Tracks, TrackError>;
}
