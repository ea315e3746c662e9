//! Episode videos: the frames a policy saw, its traces drawn on them, as an animated GIF or, when
//! an `ffmpeg` is found, as an MP4.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use st_core::Rgb8Image;
use st_traces::{draw_traces_rgb, RgbRenderConfig, Trace};

use crate::error::{EvalError, Result};

/// How episode videos are written.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum VideoFormat {
    /// Animated GIF (no external tool).
    Gif,
    /// MP4, encoded by this `ffmpeg` binary (its default codec for `.mp4`: H.264 where built in).
    Mp4(PathBuf),
}

impl VideoFormat {
    /// `auto` (MP4 when [`find_ffmpeg`] finds one, else GIF), `gif`, or `mp4` (an error without
    /// an ffmpeg).
    ///
    /// # Errors
    /// [`EvalError::Invalid`] for another word, or `mp4` with no ffmpeg.
    pub fn parse(text: &str) -> Result<Self> {
        match text {
            "gif" => Ok(Self::Gif),
            "auto" => Ok(find_ffmpeg().map_or(Self::Gif, Self::Mp4)),
            "mp4" => find_ffmpeg().map(Self::Mp4).ok_or_else(|| {
                EvalError::Invalid(
                    "--video-format mp4 needs ffmpeg: none on PATH and STVLA_FFMPEG is not set \
                     (apt-get install ffmpeg, or STVLA_FFMPEG=/path/to/ffmpeg); or use gif"
                        .into(),
                )
            }),
            other => Err(EvalError::Invalid(format!(
                "--video-format {other:?}: expected auto, gif or mp4"
            ))),
        }
    }

    /// The episode video's file name.
    #[must_use]
    pub fn file_name(&self) -> &'static str {
        match self {
            Self::Gif => "episode.gif",
            Self::Mp4(_) => "episode.mp4",
        }
    }
}

/// The `ffmpeg` to encode MP4 with: `$STVLA_FFMPEG` (empty or `none`: no MP4), else `ffmpeg` on
/// `PATH`.
#[must_use]
pub fn find_ffmpeg() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("STVLA_FFMPEG") {
        return (!p.is_empty() && p != "none").then(|| PathBuf::from(p));
    }
    std::env::split_paths(&std::env::var_os("PATH")?)
        .map(|d| d.join("ffmpeg"))
        .find(|p| p.is_file())
}

/// Collects downscaled frames and encodes them as a looping GIF or an MP4.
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

    /// Writes the video to `path` (atomically) in `format`, `fps` frames per second.
    ///
    /// # Errors
    /// [`EvalError::Output`] when encoding fails (naming ffmpeg and its message).
    pub fn write(self, format: &VideoFormat, path: &Path, fps: u32) -> Result<()> {
        match format {
            VideoFormat::Gif => {
                st_core::io::write_atomic(path, &self.encode_gif(1000 / fps.max(1))?)?;
                Ok(())
            }
            VideoFormat::Mp4(ffmpeg) => self.write_mp4(ffmpeg, path, fps),
        }
    }

    /// Pipes the frames as raw RGB into `ffmpeg`, which writes a temporary file beside `path`
    /// that is then renamed (frame sides padded to even numbers, as yuv420p needs).
    fn write_mp4(self, ffmpeg: &Path, path: &Path, fps: u32) -> Result<()> {
        let Some(first) = self.frames.first() else {
            return Ok(());
        };
        let (w, h) = first.dimensions();
        let tmp = path.with_extension("tmp.mp4");
        let fail = |m: String| {
            EvalError::Output(format!(
                "encoding {} with {}: {m}",
                path.display(),
                ffmpeg.display()
            ))
        };
        let mut child = Command::new(ffmpeg)
            .args([
                "-y",
                "-loglevel",
                "error",
                "-f",
                "rawvideo",
                "-pix_fmt",
                "rgb24",
            ])
            .args(["-s", &format!("{w}x{h}"), "-r", &fps.to_string(), "-i", "-"])
            .args([
                "-vf",
                "pad=ceil(iw/2)*2:ceil(ih/2)*2",
                "-pix_fmt",
                "yuv420p",
            ])
            .arg(&tmp)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| fail(e.to_string()))?;
        if let Some(mut stdin) = child.stdin.take() {
            for f in &self.frames {
                let rgb: Vec<u8> = f.pixels().flat_map(|p| [p.0[0], p.0[1], p.0[2]]).collect();
                if stdin.write_all(&rgb).is_err() {
                    break; // ffmpeg stopped reading: its status and message say why
                }
            }
        }
        let out = child.wait_with_output().map_err(|e| fail(e.to_string()))?;
        if !out.status.success() {
            let _ = std::fs::remove_file(&tmp);
            return Err(fail(format!(
                "{} ({})",
                String::from_utf8_lossy(&out.stderr).trim(),
                out.status
            )));
        }
        std::fs::rename(&tmp, path).map_err(|e| fail(format!("moving the video into place: {e}")))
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

    #[test]
    fn formats_parse_and_mp4_needs_an_encoder() {
        assert_eq!(VideoFormat::parse("gif").unwrap(), VideoFormat::Gif);
        assert!(VideoFormat::parse("webm")
            .unwrap_err()
            .to_string()
            .contains("auto, gif or mp4"));
        let bogus = VideoFormat::Mp4(PathBuf::from("/nonexistent/ffmpeg"));
        let mut v = Video::new(16);
        v.push(&Rgb8Image::new(32, 24), &[]).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let e = v
            .write(&bogus, &dir.path().join("e.mp4"), 5)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("/nonexistent/ffmpeg") && e.contains("e.mp4"),
            "{e}"
        );
    }
}
