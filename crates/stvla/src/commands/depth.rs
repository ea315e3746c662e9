//! `stvla depth`: metric depth from one RGB image with ZoeDepth, as SpatialVLA computes it
//! (reflect pad, bicubic to 384, the model, bicubic back, crop), written as a 16-bit PNG in
//! millimetres at the image's size plus a colour-mapped preview.

use std::path::{Path, PathBuf};

use anyhow::Context;
use st_core::{DepthMap, Rgb8Image};
use st_model::ZoeDepthEstimator;

/// Arguments of `stvla depth`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// RGB image (PNG/JPEG).
    image: PathBuf,
    /// A ZoeDepth checkpoint directory (`model_type: zoedepth`) or a SpatialVLA checkpoint
    /// with ZoeDepth weights (`vision_zoe_model.*`).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Output: 16-bit PNG, depth in millimetres, the size of the image.
    #[arg(long)]
    out: PathBuf,
    /// Colour-mapped preview (near = bright); default: OUT with `_preview` before `.png`.
    #[arg(long)]
    preview: Option<PathBuf>,
    /// Side of the square image the model sees before its own 384 px path (default: the
    /// SpatialVLA checkpoint's image size, else 224).
    #[arg(long)]
    size: Option<usize>,
    #[command(flatten)]
    compute: super::compute::ComputeArgs,
}

fn preview_path(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .map_or_else(|| "depth".into(), |s| s.to_string_lossy().into_owned());
    out.with_file_name(format!("{stem}_preview.png"))
}

/// The model's square input side for `dir`.
fn ramp(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 6] = [
        [0.0, 0.0, 4.0],
        [66.0, 10.0, 104.0],
        [147.0, 38.0, 103.0],
        [221.0, 81.0, 58.0],
        [252.0, 165.0, 10.0],
        [252.0, 255.0, 164.0],
    ];
    let x = t.clamp(0.0, 1.0) * 5.0;
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let i = (x.floor() as usize).min(4);
    #[allow(clippy::cast_precision_loss)]
    let f = x - i as f32;
    let mut c = [0u8; 3];
    for (k, v) in c.iter_mut().enumerate() {
        let a = STOPS[i][k] + (STOPS[i + 1][k] - STOPS[i][k]) * f;
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let b = a.round().clamp(0.0, 255.0) as u8;
        *v = b;
    }
    c
}

/// A colour-mapped view of `depth`: near = bright, over the map's own 2-98 % range.
fn colorize(depth: &DepthMap) -> Rgb8Image {
    let mut v: Vec<f32> = depth
        .data
        .iter()
        .copied()
        .filter(|d| d.is_finite())
        .collect();
    v.sort_by(f32::total_cmp);
    let q = |p: f32| -> f32 {
        if v.is_empty() {
            return 0.0;
        }
        #[allow(
            clippy::cast_possible_truncation,
            clippy::cast_sign_loss,
            clippy::cast_precision_loss
        )]
        let i = ((v.len() - 1) as f32 * p).round() as usize;
        v[i.min(v.len() - 1)]
    };
    let (lo, hi) = (q(0.02), q(0.98));
    let span = (hi - lo).max(1e-6);
    let mut img = Rgb8Image::new(depth.width, depth.height);
    for y in 0..depth.height {
        for x in 0..depth.width {
            let d = depth.get(x, y);
            let c = if d.is_finite() {
                ramp(1.0 - (d - lo) / span)
            } else {
                [0, 0, 0]
            };
            img.set_pixel(x, y, c);
        }
    }
    img
}

/// Runs `stvla depth`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let rgb = st_core::io::load_rgb(&a.image)?;
    let size = match a.size {
        Some(s) => s,
        None => ZoeDepthEstimator::checkpoint_size(&a.checkpoint)?,
    };
    let est = ZoeDepthEstimator::load(&a.checkpoint, size, &a.compute.load_options()?)
        .with_context(|| format!("loading ZoeDepth from {}", a.checkpoint.display()))?;
    let depth = est.estimate_rgb(&rgb)?;
    st_core::io::save_depth_mm(&a.out, &depth)?;
    let preview = a.preview.unwrap_or_else(|| preview_path(&a.out));
    st_core::io::save_rgb_png(&preview, &colorize(&depth))?;
    let finite: Vec<f32> = depth
        .data
        .iter()
        .copied()
        .filter(|d| d.is_finite())
        .collect();
    let (mut lo, mut hi, mut sum) = (f32::INFINITY, f32::NEG_INFINITY, 0f64);
    for &d in &finite {
        lo = lo.min(d);
        hi = hi.max(d);
        sum += f64::from(d);
    }
    #[allow(clippy::cast_precision_loss)]
    let mean = sum / finite.len().max(1) as f64;
    println!(
        "depth {}x{} (model input {size}x{size}): min {lo:.3} m, mean {mean:.3} m, max {hi:.3} m",
        depth.width, depth.height
    );
    println!("wrote {} and {}", a.out.display(), preview.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_ends_and_preview_name() {
        assert_eq!(ramp(0.0), [0, 0, 4]);
        assert_eq!(ramp(1.0), [252, 255, 164]);
        assert_eq!(
            preview_path(Path::new("/tmp/d.png")),
            PathBuf::from("/tmp/d_preview.png")
        );
    }
}
