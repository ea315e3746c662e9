//! Episode videos: the frames a policy saw, its traces drawn on them, as an animated GIF.

use st_core::Rgb8Image;
use st_traces::{draw_traces_rgb, RgbRenderConfig, Trace};

use crate::error::{EvalError, Result};

/// Collects downscaled frames and encodes them as a looping GIF.
#[derive(Debug)]
pub struct Video {
    width: usize,
    frames: Vec<image::RgbaImage>,
}

impl Video {
    /// A video `width` pixels wide (height keeps the frames' aspect ratio).
    #[must_use]
    pub fn new(width: usize) -> Self {
        Self {
            width: width.max(2),
            frames: Vec::new(),
        }
    }

    /// Adds `rgb` with `traces` (in its pixels) drawn on it.
    pub fn push(&mut self, rgb: &Rgb8Image, traces: &[Trace]) -> Result<()> {
        if rgb.width == 0 || rgb.height == 0 {
            return Ok(());
        }
        let drawn;
        let src = if traces.is_empty() {
            rgb
        } else {
            let cfg = RgbRenderConfig {
                line_width: (rgb.width as f32 / 160.0).max(2.0),
                ..RgbRenderConfig::default()
            };
            drawn = draw_traces_rgb(rgb, traces, &cfg)
                .map_err(|e| EvalError::Output(format!("drawing traces: {e}")))?;
            &drawn
        };
        let w = self.width;
        let h = (w * src.height / src.width).max(1);
        let mut f = image::RgbaImage::new(w as u32, h as u32);
        for (x, y, p) in f.enumerate_pixels_mut() {
            let c = src.pixel(x as usize * src.width / w, y as usize * src.height / h);
            *p = image::Rgba([c[0], c[1], c[2], 255]);
        }
        self.frames.push(f);
        Ok(())
    }

    /// Frames so far.
    #[must_use]
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether no frame was added.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The GIF bytes, `delay_ms` per frame.
    pub fn encode_gif(self, delay_ms: u32) -> Result<Vec<u8>> {
        let mut bytes = Vec::new();
        {
            let gif = |e: image::ImageError| EvalError::Output(format!("encoding GIF: {e}"));
            let mut enc = image::codecs::gif::GifEncoder::new_with_speed(&mut bytes, 20);
            enc.set_repeat(image::codecs::gif::Repeat::Infinite)
                .map_err(gif)?;
            for f in self.frames {
                let d = image::Delay::from_numer_denom_ms(delay_ms, 1);
                enc.encode_frame(image::Frame::from_parts(f, 0, 0, d))
                    .map_err(gif)?;
            }
        }
        Ok(bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn traces_are_drawn_into_the_frames() {
        let rgb = Rgb8Image::new(64, 48);
        let trace = Trace {
            track: 0,
            first_frame: 0,
            points: vec![[5.0, 5.0], [30.0, 20.0], [50.0, 40.0]],
            mean_displacement: 20.0,
        };
        let mut v = Video::new(32);
        v.push(&rgb, &[]).unwrap();
        v.push(&rgb, &[trace]).unwrap();
        assert_eq!(v.len(), 2);
        let lit = |f: &image::RgbaImage| f.pixels().filter(|p| p.0[..3] != [0, 0, 0]).count();
        assert_eq!(lit(&v.frames[0]), 0);
        assert!(lit(&v.frames[1]) > 10);
        assert_eq!(v.frames[1].height(), 24);
        assert!(v.encode_gif(100).unwrap().starts_with(b"GIF8"));
    }
}
