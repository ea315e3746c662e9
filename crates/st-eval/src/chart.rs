//! The paper's figure: a grouped bar chart of mean GCS and SR per method, as a PNG.

use image::{Rgb, RgbImage};

use st_core::font::{draw_text, text_width};

const GCS_COLOR: [u8; 3] = [66, 114, 196];
const SR_COLOR: [u8; 3] = [237, 125, 49];
const INK: [u8; 3] = [40, 40, 40];
const GRID: [u8; 3] = [225, 225, 225];

/// One group of the chart: a method and its rates as fractions in `0..=1`.
#[derive(Clone, Debug, PartialEq)]
pub struct Bars {
    /// The method's label.
    pub label: String,
    /// Mean grasp-correct rate.
    pub gcs: f64,
    /// Mean success rate.
    pub sr: f64,
}

fn fill(img: &mut RgbImage, x0: u32, y0: u32, x1: u32, y1: u32, c: [u8; 3]) {
    for y in y0.min(img.height())..y1.min(img.height()) {
        for x in x0.min(img.width())..x1.min(img.width()) {
            img.put_pixel(x, y, Rgb(c));
        }
    }
}

/// Draws the chart: per method a GCS and an SR bar with their percentages on top, a 0-100 %
/// axis with grid lines every 25 %, method labels below (wrapped at spaces), and a legend.
#[must_use]
pub fn bar_chart(title: &str, groups: &[Bars]) -> RgbImage {
    let (left, top, plot_h, group_w, bottom) = (60u32, 50u32, 260u32, 150u32, 70u32);
    let width = (left + group_w * groups.len().max(1) as u32 + 20).max(360);
    let height = top + plot_h + bottom;
    let mut img = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    let y_of = |v: f64| top + plot_h - (v.clamp(0.0, 1.0) * f64::from(plot_h)).round() as u32;
    for i in 0..=4 {
        let v = f64::from(i) * 0.25;
        let y = y_of(v);
        fill(&mut img, left, y, width - 20, y + 1, GRID);
        let label = format!("{}%", i * 25);
        draw_text(
            &mut img,
            i64::from(left) - 8 - i64::from(text_width(&label, 1)),
            i64::from(y) - 3,
            &label,
            1,
            INK,
        );
    }
    fill(&mut img, left, top, left + 1, top + plot_h + 1, INK);
    fill(
        &mut img,
        left,
        top + plot_h,
        width - 20,
        top + plot_h + 1,
        INK,
    );
    draw_text(&mut img, i64::from(left), 8, title, 2, INK);
    let legend_x = i64::from(width) - 150;
    for (k, (name, c)) in [("GCS", GCS_COLOR), ("SR", SR_COLOR)].iter().enumerate() {
        let x = legend_x + k as i64 * 70;
        fill(&mut img, x as u32, 28, x as u32 + 12, 40, *c);
        draw_text(&mut img, x + 16, 30, name, 1, INK);
    }
    for (g, bars) in groups.iter().enumerate() {
        let gx = left + g as u32 * group_w + 25;
        for (k, (v, c)) in [(bars.gcs, GCS_COLOR), (bars.sr, SR_COLOR)]
            .iter()
            .enumerate()
        {
            let x = gx + k as u32 * 50;
            let y = y_of(*v);
            fill(&mut img, x, y, x + 44, top + plot_h, *c);
            let label = format!("{:.1}", v * 100.0);
            let lx = i64::from(x) + 22 - i64::from(text_width(&label, 1)) / 2;
            draw_text(&mut img, lx, i64::from(y) - 10, &label, 1, INK);
        }
        let mut line = String::new();
        let mut row = 0i64;
        let max_chars = (group_w / 6) as usize - 1;
        let words: Vec<&str> = bars.label.split_whitespace().collect();
        for (i, w) in words.iter().enumerate() {
            if !line.is_empty() && line.len() + 1 + w.len() > max_chars {
                let y = i64::from(top + plot_h) + 8 + row * 10;
                draw_text(&mut img, i64::from(gx) - 10, y, &line, 1, INK);
                line.clear();
                row += 1;
            }
            if !line.is_empty() {
                line.push(' ');
            }
            line.push_str(w);
            if i + 1 == words.len() {
                let y = i64::from(top + plot_h) + 8 + row * 10;
                draw_text(&mut img, i64::from(gx) - 10, y, &line, 1, INK);
            }
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bar_heights_follow_the_rates() {
        let img = bar_chart(
            "t",
            &[Bars {
                label: "a method".into(),
                gcs: 1.0,
                sr: 0.5,
            }],
        );
        let column_height = |x: u32| {
            (0..img.height())
                .filter(|&y| {
                    img.get_pixel(x, y).0 == GCS_COLOR || img.get_pixel(x, y).0 == SR_COLOR
                })
                .count()
        };
        // Bars start at x = 60 + 25 (GCS) and + 50 (SR), 44 px wide; the plot is 260 px high.
        assert_eq!(column_height(60 + 25 + 30), 260);
        assert_eq!(column_height(60 + 75 + 30), 130);
    }
}
