//! The observation ring buffer: the last b frames with their depth maps.
//!
//! A fixed-capacity ring: [`ObservationBuffer::push`] is O(1) (it moves the frame into the slot of
//! the oldest one), indexing is chronological (`0` = oldest kept frame), and
//! [`ObservationBuffer::reset`] empties it for a new episode without giving back its memory.

use st_core::{DepthMap, Rgb8Image};

use crate::error::{Result, TraceError};

/// One buffered observation: the camera frame and its metric depth.
#[derive(Clone, Debug, PartialEq)]
pub struct BufferedFrame {
    /// Camera image.
    pub rgb: Rgb8Image,
    /// Metric depth aligned with `rgb`.
    pub depth: DepthMap,
}

/// The last `capacity` observations of an episode, oldest first.
#[derive(Clone, Debug)]
pub struct ObservationBuffer {
    slots: Vec<BufferedFrame>,
    capacity: usize,
    /// Index in `slots` of the oldest frame once the ring is full.
    head: usize,
    /// Frames pushed since the last reset (may exceed `capacity`).
    pushed: usize,
}

impl ObservationBuffer {
    /// An empty buffer keeping the last `capacity` frames (the paper's `b`: 30, or 7 and 15 for
    /// the ablations). `capacity` must be at least 2 (a trace needs two positions).
    pub fn new(capacity: usize) -> Result<Self> {
        if capacity < 2 {
            return Err(TraceError::Invalid(format!(
                "observation buffer: capacity must be at least 2 frames, got {capacity}"
            )));
        }
        Ok(Self {
            slots: Vec::with_capacity(capacity),
            capacity,
            head: 0,
            pushed: 0,
        })
    }

    /// Maximum number of frames kept.
    #[must_use]
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Number of frames held now (`min(pushed, capacity)`).
    #[must_use]
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Whether no frame is held.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Frames pushed since the last reset, including those already dropped.
    #[must_use]
    pub fn total_pushed(&self) -> usize {
        self.pushed
    }

    /// Appends a frame and its depth map, dropping the oldest one when full. O(1): the frame moves
    /// into the ring. Every frame and depth map must have the size of the first frame pushed.
    pub fn push(&mut self, rgb: Rgb8Image, depth: DepthMap) -> Result<()> {
        if depth.width != rgb.width || depth.height != rgb.height {
            return Err(TraceError::SizeMismatch {
                what: format!("depth map of frame {}", self.pushed),
                expected_w: rgb.width,
                expected_h: rgb.height,
                got_w: depth.width,
                got_h: depth.height,
            });
        }
        if let Some(first) = self.slots.first() {
            if first.rgb.width != rgb.width || first.rgb.height != rgb.height {
                return Err(TraceError::SizeMismatch {
                    what: format!("frame {} (the buffered frames' size)", self.pushed),
                    expected_w: first.rgb.width,
                    expected_h: first.rgb.height,
                    got_w: rgb.width,
                    got_h: rgb.height,
                });
            }
        }
        let frame = BufferedFrame { rgb, depth };
        if self.slots.len() < self.capacity {
            self.slots.push(frame);
        } else {
            self.slots[self.head] = frame;
            self.head = (self.head + 1) % self.capacity;
        }
        self.pushed += 1;
        Ok(())
    }

    /// The `i`-th held frame in time order (`0` = oldest), or `None` past the end.
    #[must_use]
    pub fn get(&self, i: usize) -> Option<&BufferedFrame> {
        if i >= self.slots.len() {
            return None;
        }
        let start = if self.slots.len() < self.capacity {
            0
        } else {
            self.head
        };
        self.slots.get((start + i) % self.slots.len())
    }

    /// The most recent frame.
    #[must_use]
    pub fn latest(&self) -> Option<&BufferedFrame> {
        self.len().checked_sub(1).and_then(|i| self.get(i))
    }

    /// The held frames in time order, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &BufferedFrame> + '_ {
        (0..self.len()).filter_map(move |i| self.get(i))
    }

    /// The held RGB frames in time order.
    #[must_use]
    pub fn rgb_frames(&self) -> Vec<&Rgb8Image> {
        self.iter().map(|f| &f.rgb).collect()
    }

    /// The held depth maps in time order.
    #[must_use]
    pub fn depth_maps(&self) -> Vec<&DepthMap> {
        self.iter().map(|f| &f.depth).collect()
    }

    /// Empties the buffer for a new episode (keeps the allocation of the slot vector).
    pub fn reset(&mut self) {
        self.slots.clear();
        self.head = 0;
        self.pushed = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(v: u8) -> (Rgb8Image, DepthMap) {
        let mut im = Rgb8Image::new(2, 1);
        im.set_pixel(0, 0, [v, 0, 0]);
        (im, DepthMap::filled(2, 1, f32::from(v)))
    }

    fn values(b: &ObservationBuffer) -> Vec<u8> {
        b.iter().map(|f| f.rgb.pixel(0, 0)[0]).collect()
    }

    #[test]
    fn keeps_last_b_in_order() {
        let mut b = ObservationBuffer::new(3).unwrap();
        for v in 1..=5 {
            let (im, d) = frame(v);
            b.push(im, d).unwrap();
        }
        assert_eq!(values(&b), vec![3, 4, 5]);
        assert_eq!(b.len(), 3);
        assert_eq!(b.total_pushed(), 5);
        assert_eq!(b.latest().unwrap().depth.get(0, 0), 5.0);
        assert_eq!(b.get(0).unwrap().depth.get(0, 0), 3.0);
        assert!(b.get(3).is_none());
        b.reset();
        assert!(b.is_empty());
        assert!(b.latest().is_none());
        let (im, d) = frame(9);
        b.push(im, d).unwrap();
        assert_eq!(values(&b), vec![9]);
    }

    #[test]
    fn rejects_bad_sizes_and_capacity() {
        assert!(ObservationBuffer::new(1).is_err());
        let mut b = ObservationBuffer::new(4).unwrap();
        let err = b
            .push(Rgb8Image::new(2, 1), DepthMap::filled(3, 1, 1.0))
            .unwrap_err();
        assert!(err.to_string().contains("depth map of frame 0"), "{err}");
        b.push(Rgb8Image::new(2, 1), DepthMap::filled(2, 1, 1.0))
            .unwrap();
        let err = b
            .push(Rgb8Image::new(3, 1), DepthMap::filled(3, 1, 1.0))
            .unwrap_err();
        assert!(err.to_string().contains("frame 1"), "{err}");
    }
}
