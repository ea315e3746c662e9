//! Image files: RGB (PNG/JPEG) and depth as 16-bit PNG in millimetres. Writes are atomic
//! (a temporary file in the same folder, then a rename).

use std::path::{Path, PathBuf};

use crate::error::{CoreError, Result};
use crate::{DepthMap, Rgb8Image};

fn image_err(path: &Path, e: impl std::fmt::Display) -> CoreError {
    CoreError::Image {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Reads a PNG or JPEG file as 8-bit RGB (alpha dropped, gray expanded).
pub fn load_rgb(path: &Path) -> Result<Rgb8Image> {
    let img = image::ImageReader::open(path)
        .map_err(|source| CoreError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .with_guessed_format()
        .map_err(|source| CoreError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .decode()
        .map_err(|e| image_err(path, e))?
        .into_rgb8();
    let (w, h) = img.dimensions();
    Rgb8Image::from_raw(w as usize, h as usize, img.into_raw())
}

/// Reads a 16-bit (or 8-bit) single-channel PNG of depth in millimetres; 0 stays 0 (invalid).
pub fn load_depth_mm(path: &Path) -> Result<DepthMap> {
    let img = image::ImageReader::open(path)
        .map_err(|source| CoreError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .decode()
        .map_err(|e| image_err(path, e))?;
    if img.color() != image::ColorType::L16 {
        return Err(image_err(
            path,
            format!(
                "expected a single-channel 16-bit depth PNG in millimetres, got {:?}{}",
                img.color(),
                if img.color() == image::ColorType::L8 {
                    " (8 bits cannot hold millimetres: a visualisation, not a depth map?)"
                } else {
                    ""
                }
            ),
        ));
    }
    let img = img.into_luma16();
    let (w, h) = img.dimensions();
    let data = img
        .into_raw()
        .into_iter()
        .map(|mm| f32::from(mm) / 1000.0)
        .collect();
    DepthMap::from_raw(w as usize, h as usize, data)
}

/// Writes `bytes` to `path` atomically: a temporary sibling file, then a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = tmp_sibling(path);
    std::fs::write(&tmp, bytes)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|source| {
            let _ = std::fs::remove_file(&tmp);
            CoreError::Io {
                path: path.to_path_buf(),
                source,
            }
        })
}

fn tmp_sibling(path: &Path) -> PathBuf {
    let mut name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}

fn encode_png(
    path: &Path,
    w: usize,
    h: usize,
    color: image::ExtendedColorType,
    raw: &[u8],
) -> Result<()> {
    let mut bytes = Vec::new();
    let enc = image::codecs::png::PngEncoder::new(&mut bytes);
    image::ImageEncoder::write_image(enc, raw, w as u32, h as u32, color)
        .map_err(|e| image_err(path, e))?;
    write_atomic(path, &bytes)
}

/// Writes an RGB image as PNG, atomically.
pub fn save_rgb_png(path: &Path, img: &Rgb8Image) -> Result<()> {
    encode_png(
        path,
        img.width,
        img.height,
        image::ExtendedColorType::Rgb8,
        &img.data,
    )
}

/// Writes a depth map as a 16-bit PNG in millimetres (rounded, clamped to 0..65535; invalid
/// pixels become 0), atomically.
pub fn save_depth_mm(path: &Path, depth: &DepthMap) -> Result<()> {
    let mut raw = Vec::with_capacity(depth.data.len() * 2);
    for &m in &depth.data {
        let mm = if DepthMap::is_valid(m) {
            (m * 1000.0).round().clamp(0.0, 65535.0) as u16
        } else {
            0
        };
        // `image` takes 16-bit samples in native byte order and writes them big-endian.
        raw.extend_from_slice(&mm.to_ne_bytes());
    }
    encode_png(
        path,
        depth.width,
        depth.height,
        image::ExtendedColorType::L16,
        &raw,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_round_trip_mm() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.png");
        let mut d = DepthMap::filled(3, 2, 1.2346);
        d.set(0, 0, 0.0);
        d.set(1, 0, f32::NAN);
        save_depth_mm(&p, &d).unwrap();
        let back = load_depth_mm(&p).unwrap();
        assert_eq!(back.get(0, 0), 0.0);
        assert_eq!(back.get(1, 0), 0.0);
        assert!((back.get(2, 1) - 1.235).abs() < 1e-6);
    }

    #[test]
    fn an_8_bit_png_is_refused_as_depth() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("vis.png");
        image::GrayImage::from_pixel(4, 3, image::Luma([200u8]))
            .save(&p)
            .unwrap();
        let err = load_depth_mm(&p).unwrap_err().to_string();
        assert!(err.contains("vis.png") && err.contains("16-bit"), "{err}");
    }

    #[test]
    fn rgb_round_trip_and_missing_file_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.png");
        let mut im = Rgb8Image::new(2, 2);
        im.set_pixel(1, 1, [1, 2, 3]);
        save_rgb_png(&p, &im).unwrap();
        assert_eq!(load_rgb(&p).unwrap(), im);
        let err = load_rgb(&dir.path().join("nope.png")).unwrap_err();
        assert!(err.to_string().contains("nope.png"));
    }
}
