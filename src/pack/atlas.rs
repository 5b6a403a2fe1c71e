//! `atlas.png`: the stroke mattes, 8-bit greyscale, in a grid of fixed cells. Cell i sits
//! at column i % columns, row i / columns. Artists may repaint it in any paint program.

use ndarray::Array2;

/// Default cell: 16 × 64 px, 1,024 bytes, as in the paper.
pub const DEFAULT_CELL: (u32, u32) = (16, 64);
/// Default number of columns of the grid (64 strokes → 8 × 8 cells, a 128 × 512 image).
pub const DEFAULT_COLUMNS: u32 = 8;

#[derive(Clone, Debug, PartialEq)]
pub struct Atlas {
    pub cell_width: u32,
    pub cell_height: u32,
    pub columns: u32,
    pub rows: u32,
    /// Row-major 8-bit greyscale pixels, (rows·cell_height) × (columns·cell_width).
    pub pixels: Vec<u8>,
}

impl Atlas {
    pub fn width(&self) -> u32 {
        self.columns * self.cell_width
    }

    pub fn height(&self) -> u32 {
        self.rows * self.cell_height
    }

    pub fn cells(&self) -> usize {
        (self.columns * self.rows) as usize
    }

    /// The pixel rectangle [x, y, w, h] of cell `i`.
    pub fn cell_rect(&self, i: usize) -> [u32; 4] {
        let i = i as u32;
        [
            (i % self.columns) * self.cell_width,
            (i / self.columns) * self.cell_height,
            self.cell_width,
            self.cell_height,
        ]
    }

    /// Packs mattes (each cell_height × cell_width, values in [0, 1]) into a grid.
    pub fn from_mattes(
        mattes: &[Array2<f32>],
        cell_width: u32,
        cell_height: u32,
        columns: u32,
    ) -> Atlas {
        let columns = columns.max(1);
        let rows = (mattes.len() as u32).div_ceil(columns).max(1);
        let mut atlas = Atlas {
            cell_width,
            cell_height,
            columns,
            rows,
            pixels: vec![0; (columns * cell_width * rows * cell_height) as usize],
        };
        let w = atlas.width() as usize;
        for (i, m) in mattes.iter().enumerate() {
            let [x0, y0, cw, ch] = atlas.cell_rect(i);
            for y in 0..ch as usize {
                for x in 0..cw as usize {
                    let v = m.get((y, x)).copied().unwrap_or(0.0);
                    let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
                    atlas.pixels[(y0 as usize + y) * w + x0 as usize + x] = (v * 255.0 + 0.5) as u8;
                }
            }
        }
        atlas
    }

    /// Cell `i` as f32 values in [0, 1] (cell_height × cell_width).
    pub fn matte(&self, i: usize) -> Array2<f32> {
        let [x0, y0, cw, ch] = self.cell_rect(i);
        let w = self.width() as usize;
        Array2::from_shape_fn((ch as usize, cw as usize), |(y, x)| {
            self.pixels[(y0 as usize + y) * w + x0 as usize + x] as f32 / 255.0
        })
    }

    pub fn to_image(&self) -> image::GrayImage {
        image::GrayImage::from_raw(self.width(), self.height(), self.pixels.clone())
            .expect("atlas size")
    }
}
