//! A loss-curve PNG drawn directly into an RGB image (no plotting dependency): white
//! background, a title with the legend, axes with the step and loss values at the quarter marks
//! (light grid lines), the training loss in blue and, when given, the validation loss as red
//! dots. The y axis is linear from 0 to the maximum.

use std::path::Path;

use image::{Rgb, RgbImage};
use st_core::font::{draw_text, text_width};

use crate::error::Result;

const W: u32 = 640;
const H: u32 = 400;
const M: u32 = 40;
/// Left margin: room for the loss values.
const ML: u32 = 56;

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
    let (pw, ph) = (f64::from(W - ML - M), f64::from(H - 2 * M));
    let to_px = |s: f64, l: f64| -> (i64, i64) {
        (
            (f64::from(ML) + s / xmax * pw).round() as i64,
            (f64::from(H - M) - l / ymax * ph).round() as i64,
        )
    };
    let grid = Rgb([225, 225, 225]);
    let ink = [60, 60, 60];
    for q in 0..=4 {
        let y = f64::from(H - M) - ph * f64::from(q) / 4.0;
        let x = f64::from(ML) + pw * f64::from(q) / 4.0;
        if q > 0 {
            line(
                &mut img,
                (i64::from(ML), y as i64),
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
        let value = tick_label(ymax * f64::from(q) / 4.0);
        let tw = i64::from(text_width(&value, 1));
        draw_text(
            &mut img,
            i64::from(ML) - 6 - tw,
            y as i64 - 3,
            &value,
            1,
            ink,
        );
        let step = format!("{:.0}", xmax * f64::from(q) / 4.0);
        let sw = i64::from(text_width(&step, 1));
        draw_text(
            &mut img,
            x as i64 - sw / 2,
            i64::from(H - M) + 6,
            &step,
            1,
            ink,
        );
    }
    draw_text(
        &mut img,
        i64::from(W - M) - 24,
        i64::from(H - M) + 18,
        "STEP",
        1,
        ink,
    );
    let blue = Rgb([31, 119, 180]);
    let red = Rgb([214, 39, 40]);
    draw_text(&mut img, i64::from(ML), 12, "LOSS: TRAINING", 2, blue.0);
    let x_val = i64::from(ML + text_width("LOSS: TRAINING ", 2));
    draw_text(&mut img, x_val, 12, "VALIDATION", 2, red.0);
    let axis = Rgb([0, 0, 0]);
    line(
        &mut img,
        (i64::from(ML), i64::from(H - M)),
        (i64::from(W - M), i64::from(H - M)),
        axis,
    );
    line(
        &mut img,
        (i64::from(ML), i64::from(M)),
        (i64::from(ML), i64::from(H - M)),
        axis,
    );
    let pts: Vec<(i64, i64)> = train
        .iter()
        .filter(|(_, l)| l.is_finite())
        .map(|&(s, l)| to_px(s, l))
        .collect();
    for w in pts.windows(2) {
        line(&mut img, w[0], w[1], blue);
    }
    if let [p] = pts.as_slice() {
        put(&mut img, p.0, p.1, blue);
    }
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

/// A loss value for an axis label: three significant digits.
fn tick_label(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v >= 100.0 {
        format!("{v:.0}")
    } else if v >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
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
        // The red of the validation dot (5 x 5) and of the legend's word, which is drawn in the
        // title band above the plot area.
        let in_plot = |x: u32, y: u32| x >= ML && (M..=H - M).contains(&y);
        let red = |p: &Rgb<u8>| p.0 == [214, 39, 40];
        let red_plot = img
            .enumerate_pixels()
            .filter(|(x, y, p)| in_plot(*x, *y) && red(p))
            .count();
        let red_title = img
            .enumerate_pixels()
            .filter(|(_, y, p)| *y < M && red(p))
            .count();
        let blue = img.pixels().filter(|p| p.0 == [31, 119, 180]).count();
        assert!(
            blue > 100 && red_plot == 25 && red_title > 20,
            "{blue} {red_plot} {red_title}"
        );
        // The first point (highest loss) is at the top-left of the plot area.
        assert_eq!(img.get_pixel(ML, M).0, [31, 119, 180]);
        // Tick labels left of the y axis and below the x axis.
        let ink = |x0: u32, x1: u32, y0: u32, y1: u32| {
            (x0..x1)
                .flat_map(|x| (y0..y1).map(move |y| (x, y)))
                .filter(|&(x, y)| img.get_pixel(x, y).0 == [60, 60, 60])
                .count()
        };
        assert!(
            ink(0, ML, M - 5, H - M + 5) > 40,
            "no loss values on the y axis"
        );
        assert!(ink(ML, W, H - M + 4, H) > 40, "no steps on the x axis");
        assert_eq!(tick_label(5.0), "5.00");
        assert_eq!(tick_label(12.5), "12.5");
    }
}
