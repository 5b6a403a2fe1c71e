//! `atlas.png`: the stroke mattes, 8-bit greyscale, in a grid of fixed cells. Cell i sits
//! at column i % columns, row i / columns. Artists may repaint it in any paint program.

use ndarray::Array2;

/// Default number of columns of the grid (64 strokes → 8 × 8 cells, a 128 × 512 image).
pub(crate) const DEFAULT_COLUMNS: u32 = 8;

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

/// Where a profile (a line density) is at least half of `reference`: the distance between
/// its first and last half-level crossings, each interpolated linearly between samples one
/// unit apart, with zero assumed beyond both ends. 0 for an empty profile or a reference
/// that is not positive.
///
/// This is the one definition of a stroke's length and width in rainbake (docs/math.md
/// §11): the baker measures strokes in the footage with it (`bake::strokes`), and the
/// renderer measures each atlas cell with it ([`Atlas::cell_extent`]), so a length in the
/// manifest and a length on screen mean the same thing.
///
/// ```
/// use rainbake::pack::atlas::half_max_span;
/// // Half of 1 is crossed halfway up the first ramp and halfway down the last one.
/// assert!((half_max_span(&[0.0, 1.0, 1.0, 1.0, 0.0], 1.0) - 3.0).abs() < 1e-12);
/// ```
pub fn half_max_span(profile: &[f64], reference: f64) -> f64 {
    let half = 0.5 * reference;
    if reference.is_nan() || reference <= 0.0 {
        return 0.0;
    }
    let Some(first) = profile.iter().position(|&m| m >= half) else {
        return 0.0;
    };
    let last = profile.iter().rposition(|&m| m >= half).unwrap_or(first);
    let crossing = |a: f64, b: f64| {
        if (b - a).abs() < 1e-12 {
            0.5
        } else {
            ((half - a) / (b - a)).clamp(0.0, 1.0)
        }
    };
    let before = if first > 0 { profile[first - 1] } else { 0.0 };
    let after = profile.get(last + 1).copied().unwrap_or(0.0);
    let start = first as f64 - 1.0 + crossing(before, profile[first]);
    let end = last as f64 + crossing(profile[last], after);
    (end - start).max(0.0)
}

/// A cell's stroke as the renderer uses it, in cell pixels (rows along the stroke,
/// columns across).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellExtent {
    /// Half-maximum span of the row sums (α summed across the stroke), in rows.
    pub length_px: f32,
    /// Half-maximum span of the column sums (α summed along the stroke), in columns.
    pub width_px: f32,
    /// Σ α over the cell's texels: the matte's integral, in cell pixels² (the bilinear
    /// matte the twins sample integrates to this when its border is zero).
    pub integral: f32,
    /// The largest α in the cell.
    pub peak: f32,
}

impl Atlas {
    /// The pixel rectangle `[x, y, w, h]` → the cell's index, when it is exactly one of
    /// this atlas's cells.
    pub fn cell_index(&self, rect: [u32; 4]) -> Option<u32> {
        let [x, y, w, h] = rect;
        let (cw, ch) = (self.cell_width, self.cell_height);
        let fits = cw > 0
            && ch > 0
            && x % cw == 0
            && y % ch == 0
            && w == cw
            && h == ch
            && x / cw < self.columns
            && y / ch < self.rows;
        fits.then(|| (y / ch) * self.columns + x / cw)
    }

    /// Length, width (by [`half_max_span`], the maximum as reference), integral and peak
    /// of the stroke in cell `i`.
    pub fn cell_extent(&self, i: usize) -> CellExtent {
        let m = self.matte(i);
        let rows: Vec<f64> = m
            .rows()
            .into_iter()
            .map(|r| r.iter().map(|&v| v as f64).sum())
            .collect();
        let cols: Vec<f64> = m
            .columns()
            .into_iter()
            .map(|c| c.iter().map(|&v| v as f64).sum())
            .collect();
        let max = |v: &[f64]| v.iter().cloned().fold(0.0, f64::max);
        CellExtent {
            length_px: half_max_span(&rows, max(&rows)) as f32,
            width_px: half_max_span(&cols, max(&cols)) as f32,
            integral: rows.iter().sum::<f64>() as f32,
            peak: m.iter().cloned().fold(0.0, f32::max),
        }
    }
}
