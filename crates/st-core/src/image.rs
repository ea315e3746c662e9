//! Row-major image buffers: 8-bit RGB, `f32` gray and metric depth.

use crate::error::{CoreError, Result};

/// An 8-bit RGB image, row-major, 3 bytes a pixel.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rgb8Image {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height * 3` bytes, RGB interleaved.
    pub data: Vec<u8>,
}

impl Rgb8Image {
    /// A black image.
    #[must_use]
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![0; width * height * 3],
        }
    }

    /// Wraps a buffer, checking its size.
    pub fn from_raw(width: usize, height: usize, data: Vec<u8>) -> Result<Self> {
        check_len("rgb image", width, height, 3, data.len())?;
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// The pixel at column `x`, row `y` (panics when out of bounds, like slice indexing).
    #[must_use]
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = (y * self.width + x) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    /// Sets the pixel at column `x`, row `y`.
    pub fn set_pixel(&mut self, x: usize, y: usize, rgb: [u8; 3]) {
        let i = (y * self.width + x) * 3;
        self.data[i..i + 3].copy_from_slice(&rgb);
    }

    /// Luminance (ITU-R BT.601, as OpenCV's `COLOR_RGB2GRAY`) as `f32` in 0..255.
    #[must_use]
    pub fn to_gray(&self) -> GrayImage {
        let data = self
            .data
            .chunks_exact(3)
            .map(|p| 0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2]))
            .collect();
        GrayImage {
            width: self.width,
            height: self.height,
            data,
        }
    }
}

/// A single-channel `f32` image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct GrayImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height` values.
    pub data: Vec<f32>,
}

impl GrayImage {
    /// An image of zeros.
    #[must_use]
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    /// Wraps a buffer, checking its size.
    pub fn from_raw(width: usize, height: usize, data: Vec<f32>) -> Result<Self> {
        check_len("gray image", width, height, 1, data.len())?;
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// The value at column `x`, row `y`.
    #[must_use]
    pub fn get(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }
}

/// A metric depth map in metres, row-major; `0.0` or a non-finite value marks an invalid pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthMap {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height` depths in metres.
    pub data: Vec<f32>,
}

impl DepthMap {
    /// A depth map with every pixel at `metres`.
    #[must_use]
    pub fn filled(width: usize, height: usize, metres: f32) -> Self {
        Self {
            width,
            height,
            data: vec![metres; width * height],
        }
    }

    /// Wraps a buffer, checking its size.
    pub fn from_raw(width: usize, height: usize, data: Vec<f32>) -> Result<Self> {
        check_len("depth map", width, height, 1, data.len())?;
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// The depth at column `x`, row `y`, in metres.
    #[must_use]
    pub fn get(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Sets the depth at column `x`, row `y`.
    pub fn set(&mut self, x: usize, y: usize, metres: f32) {
        self.data[y * self.width + x] = metres;
    }

    /// Whether a depth value counts as a measurement (finite and positive).
    #[must_use]
    pub fn is_valid(metres: f32) -> bool {
        metres.is_finite() && metres > 0.0
    }
}

fn check_len(what: &'static str, width: usize, height: usize, ch: usize, got: usize) -> Result<()> {
    let expected = width * height * ch;
    if expected == got {
        Ok(())
    } else {
        Err(CoreError::Size {
            what,
            width,
            height,
            expected,
            got,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_raw_checks_size() {
        assert!(Rgb8Image::from_raw(2, 2, vec![0; 11]).is_err());
        assert!(DepthMap::from_raw(2, 2, vec![1.0; 4]).is_ok());
    }

    #[test]
    fn gray_matches_bt601() {
        let mut im = Rgb8Image::new(1, 1);
        im.set_pixel(0, 0, [255, 0, 0]);
        assert!((im.to_gray().get(0, 0) - 76.245).abs() < 1e-3);
    }
}
