//! A loss-curve PNG drawn directly into an RGB image (no plotting dependency): white
//! background, axes, light grid lines at the quarter marks, the training loss in blue and,
//! when given, the validation loss as red dots. The y axis is linear from 0 to the maximum.

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::error::Result;

const W: u32 = 640;
const H: u32 = 400;
const M: u32 = 40;

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn line(img: &mut RgbImage, (x0, y0): (i64, i64), (x1, y1): (i64, i64), c: Rgb<u8>) {
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let (mut x, mut y, mut err) = (x0, y0, dx + dy);
    loop {
        put(img, x, y, c);
        put(img, x, y + 1, c);
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

/// Draws `train` (step, loss) as a line and `val` (step, loss) as dots.
#[must_use]
pub fn loss_chart(train: &[(f64, f64)], val: &[(f64, f64)]) -> RgbImage {
    let mut img = RgbImage::from_pixel(W, H, Rgb([255, 255, 255]));
    let all = train.iter().chain(val).filter(|(_, l)| l.is_finite());
    let (mut xmax, mut ymax) = (1f64, 0f64);
    for &(s, l) in all {
        xmax = xmax.max(s);
        ymax = ymax.max(l);
    }
    if ymax <= 0.0 {
        ymax = 1.0;
    }
    let (pw, ph) = (f64::from(W - 2 * M), f64::from(H - 2 * M));
    let to_px = |s: f64, l: f64| -> (i64, i64) {
        (
            (f64::from(M) + s / xmax * pw).round() as i64,
            (f64::from(H - M) - l / ymax * ph).round() as i64,
        )
    };
    let grid = Rgb([225, 225, 225]);
    for q in 1..=4 {
        let y = f64::from(H - M) - ph * f64::from(q) / 4.0;
        let x = f64::from(M) + pw * f64::from(q) / 4.0;
        line(
            &mut img,
            (i64::from(M), y as i64),
            (i64::from(W - M), y as i64),
            grid,
        );
        line(
            &mut img,
            (x as i64, i64::from(M)),
            (x as i64, i64::from(H - M)),
            grid,
        );
    }
    let axis = Rgb([0, 0, 0]);
    line(
        &mut img,
        (i64::from(M), i64::from(H - M)),
        (i64::from(W - M), i64::from(H - M)),
        axis,
    );
    line(
        &mut img,
        (i64::from(M), i64::from(M)),
        (i64::from(M), i64::from(H - M)),
        axis,
    );
    let pts: Vec<(i64, i64)> = train
        .iter()
        .filter(|(_, l)| l.is_finite())
        .map(|&(s, l)| to_px(s, l))
        .collect();
    let blue = Rgb([31, 119, 180]);
    for w in pts.windows(2) {
        line(&mut img, w[0], w[1], blue);
    }
    if let [p] = pts.as_slice() {
        put(&mut img, p.0, p.1, blue);
    }
    let red = Rgb([214, 39, 40]);
    for &(s, l) in val.iter().filter(|(_, l)| l.is_finite()) {
        let (x, y) = to_px(s, l);
        for dx in -2..=2 {
            for dy in -2..=2 {
                put(&mut img, x + dx, y + dy, red);
            }
        }
    }
    img
}

/// Writes the chart as a PNG, atomically.
pub fn write_loss_png(path: &Path, train: &[(f64, f64)], val: &[(f64, f64)]) -> Result<()> {
    let img = loss_chart(train, val);
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| crate::error::TrainError::Data(format!("{}: PNG: {e}", path.display())))?;
    st_core::io::write_atomic(path, &bytes)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_the_curve_inside_the_frame() {
        let pts: Vec<(f64, f64)> = (0..50)
            .map(|i| (f64::from(i), 5.0 / (1.0 + f64::from(i))))
            .collect();
        let img = loss_chart(&pts, &[(25.0, 1.0)]);
        let blue = img.pixels().filter(|p| p.0 == [31, 119, 180]).count();
        let red = img.pixels().filter(|p| p.0 == [214, 39, 40]).count();
        assert!(blue > 100 && red == 25, "{blue} {red}");
        // The first point (highest loss) is at the top-left of the plot area.
        assert_eq!(img.get_pixel(M, M).0, [31, 119, 180]);
    }
}
