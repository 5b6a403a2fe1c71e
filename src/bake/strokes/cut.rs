//! Cutting an accepted component out of its frame into an atlas cell.

use ndarray::Array2;

use super::frame::Prepared;
use super::score::Candidate;
use super::settings::StrokeSettings;
use crate::imageops::morphology::dilate;
use crate::imageops::rotation::bilinear;

/// Cuts a candidate out of its prepared frame into a `cell_height × cell_width` matte.
///
/// Vertically the component's rows plus `margin_px` above and below are stretched (or
/// shrunk) to the cell height; horizontally pixels keep their size (so the matte's width is
/// the stroke's true width) unless the cut is wider than the cell, which then shrinks it to
/// fit; the stroke's centre sits at the cell's centre. When a cell pixel covers more than
/// one source pixel it averages ⌈1/scale⌉ bilinear samples per axis (area-like). α beyond
/// `margin_px` of the component (neighbouring strokes) is masked out.
pub(super) fn cut(
    p: &Prepared,
    label: usize,
    c: &Candidate,
    settings: &StrokeSettings,
) -> Array2<f32> {
    let (cw, ch) = (settings.cell_width as usize, settings.cell_height as usize);
    let m = settings.margin_px;
    let [x0, y0, x1, y1] = c.bbox;
    let crop_h = (y1 - y0 + 1 + 2 * m) as f64;
    let crop_w = (x1 - x0 + 1 + 2 * m) as f64;
    let sy = ch as f64 / crop_h;
    let sx = (cw as f64 / crop_w).min(1.0);
    let cx = c.rotated_position[0] as f64;
    let top = y0 as f64 - m as f64 - 0.5;

    // Local window holding the cell's footprint and the component with its margin.
    let (h, w) = p.smooth.dim();
    let half_span = cw as f64 / (2.0 * sx);
    let lx0 = ((cx - half_span).floor() as i64 - 1)
        .min(x0 as i64 - m as i64 - 1)
        .max(0) as usize;
    let lx1 = (((cx + half_span).ceil() as i64 + 1).max((x1 + m + 1) as i64) as usize).min(w - 1);
    let ly0 = y0.saturating_sub(m + 1);
    let ly1 = (y1 + m + 1).min(h - 1);
    let mut own = Array2::<f32>::zeros((ly1 - ly0 + 1, lx1 - lx0 + 1));
    for &(y, x) in &p.components[label] {
        own[[y - ly0, x - lx0]] = 1.0;
    }
    let own = dilate(&own, m, m);
    let mut local = p.smooth.slice(ndarray::s![ly0..=ly1, lx0..=lx1]).to_owned();
    local.zip_mut_with(&own, |a, &k| *a *= k);

    let nx = (1.0 / sx).ceil().max(1.0) as usize;
    let ny = (1.0 / sy).ceil().max(1.0) as usize;
    let mut matte = Array2::<f32>::zeros((ch, cw));
    for ((v, u), out) in matte.indexed_iter_mut() {
        let mut acc = 0.0;
        for j in 0..ny {
            let fy = (v as f64 + (j as f64 + 0.5) / ny as f64) / sy;
            let y = top + fy;
            for i in 0..nx {
                let fx = (u as f64 + (i as f64 + 0.5) / nx as f64 - cw as f64 / 2.0) / sx;
                let x = cx + fx;
                acc += bilinear(&local, x - lx0 as f64, y - ly0 as f64);
            }
        }
        *out = ((acc / (nx * ny) as f64) as f32).clamp(0.0, 1.0);
    }
    matte
}
