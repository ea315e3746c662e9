//! Contact sheets: a grid of `[rgb | depth view]` thumbnails, one per step (`stvla trace`'s
//! `contact_sheet.png`), and the box-filter shrink they use.

use st_core::Rgb8Image;

/// A grid of `[rgb | depth view]` thumbnails, one per step, in step order.
pub struct ContactSheet {
    columns: usize,
    cells: Vec<Rgb8Image>,
}

impl ContactSheet {
    /// The width a cell's images are shrunk towards (an integer factor).
    pub const CELL_WIDTH: usize = 160;

    /// An empty sheet of `columns` cells per row.
    #[must_use]
    pub fn new(columns: usize) -> Self {
        Self {
            columns,
            cells: Vec::new(),
        }
    }

    /// Appends one cell: `rgb` and `vis` side by side, shrunk to about 160 px wide each.
    pub fn add(&mut self, rgb: &Rgb8Image, vis: &Rgb8Image) {
        let f = rgb.width.div_ceil(Self::CELL_WIDTH).max(1);
        let (a, b) = (shrink(rgb, f), shrink(vis, f));
        let mut cell = Rgb8Image::new(a.width * 2 + 2, a.height);
        for y in 0..a.height {
            for x in 0..a.width {
                cell.set_pixel(x, y, a.pixel(x, y));
                cell.set_pixel(x + a.width + 2, y, b.pixel(x, y));
            }
        }
        self.cells.push(cell);
    }

    /// The sheet (a 1x1 image when no cell was added).
    #[must_use]
    pub fn finish(self) -> Rgb8Image {
        let Some(first) = self.cells.first() else {
            return Rgb8Image::new(1, 1);
        };
        let (cw, ch) = (first.width + 4, first.height + 4);
        let cols = self.columns.min(self.cells.len());
        let rows = self.cells.len().div_ceil(cols);
        let mut sheet = Rgb8Image::new(cols * cw, rows * ch);
        for (i, cell) in self.cells.iter().enumerate() {
            let (ox, oy) = ((i % cols) * cw + 2, (i / cols) * ch + 2);
            for y in 0..cell.height {
                for x in 0..cell.width {
                    sheet.set_pixel(ox + x, oy + y, cell.pixel(x, y));
                }
            }
        }
        sheet
    }
}

/// Box-filter downscale by an integer factor.
#[must_use]
pub fn shrink(img: &Rgb8Image, f: usize) -> Rgb8Image {
    if f <= 1 {
        return img.clone();
    }
    let (w, h) = ((img.width / f).max(1), (img.height / f).max(1));
    let mut out = Rgb8Image::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0u32; 3];
            let mut count = 0u32;
            for yy in y * f..((y + 1) * f).min(img.height) {
                for xx in x * f..((x + 1) * f).min(img.width) {
                    for (a, v) in acc.iter_mut().zip(img.pixel(xx, yy)) {
                        *a += u32::from(v);
                    }
                    count += 1;
                }
            }
            let px = acc.map(|v| u8::try_from(v / count.max(1)).unwrap_or(u8::MAX));
            out.set_pixel(x, y, px);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_fill_rows_in_order() {
        let mut a = Rgb8Image::new(4, 2);
        a.set_pixel(0, 0, [200, 0, 0]);
        let b = Rgb8Image::new(4, 2);
        let mut sheet = ContactSheet::new(2);
        for _ in 0..3 {
            sheet.add(&a, &b);
        }
        let img = sheet.finish();
        // Cells of (4 + 2 + 4) x 2 with a 2 px border each side: 2 columns, 2 rows.
        assert_eq!((img.width, img.height), (2 * 14, 2 * 6));
        assert_eq!(img.pixel(2, 2), [200, 0, 0]);
        assert_eq!(img.pixel(16, 2), [200, 0, 0]);
        assert_eq!(img.pixel(2, 8), [200, 0, 0]);
        assert_eq!(img.pixel(3, 2), [0, 0, 0]);
        // No fourth cell.
        assert_eq!(img.pixel(16, 8), [0, 0, 0]);
        assert_eq!(ContactSheet::new(3).finish().width, 1);
    }

    #[test]
    fn shrink_averages_boxes() {
        let mut img = Rgb8Image::new(4, 2);
        img.set_pixel(0, 0, [100, 40, 0]);
        img.set_pixel(1, 1, [100, 0, 8]);
        let s = shrink(&img, 2);
        assert_eq!((s.width, s.height), (2, 1));
        assert_eq!(s.pixel(0, 0), [50, 10, 2]);
        assert_eq!(s.pixel(1, 0), [0, 0, 0]);
    }
}
