//! The rain's width across its direction, measured on the changed pixels (docs/math.md §19,
//! step 2): what the opening's side L must exceed so that no streak survives it.
//!
//! The piece-count granulometry infers the width from where the count of pieces stops
//! falling. When the streaks are many pixels wide (heavy rain seen at a high resolution),
//! the count is already flat between the smallest openings, and L comes out narrower than
//! the rain. So the width is also read directly: for every changed pixel, the run of changed
//! pixels through it along n ⟂ D (D the frame's rain direction, from the spectrum of its
//! changed pixels as in §2); a piece (8-connected) is as wide as the median of its pixels'
//! runs. A piece is a streak when it is at least [`ELONGATION`] times longer along D (its
//! extent there) than it is wide: rain is drawn out along D by its fall during the
//! exposure, while the fringes of faint streaks where they cross τ and the ragged pieces of
//! objects are not. The rain is as wide as the [`WIDTH_QUANTILE`] of its streaks' widths.
//! Counted by pieces, not by pixels, since rain is many pieces and objects few: a car
//! outweighs every streak of a frame in pixels, but not in pieces.

use crate::bake::direction::{DirectionFinder, MIN_CONFIDENCE};
use crate::imageops::label::label_components;
use ndarray::Array2;

/// Pieces of fewer pixels than this are not measured: the fringe of a streak where it
/// crosses τ, or a speck of noise, and not a streak.
pub(crate) const MIN_PIECE_PX: usize = 4;
/// A piece is a streak when its extent along D is at least this many times its width.
pub(crate) const ELONGATION: f32 = 3.0;
/// The rain's width is this quantile of its streaks' widths: past a tenth of them lie the
/// merged sheets of overlapping streaks.
pub(crate) const WIDTH_QUANTILE: f64 = 0.9;

/// The widths across the rain (px) of the streaks among the pieces of one frame's changed
/// pixels (0/1), the rain direction read from their spectrum (none when that direction is
/// not clear: confidence under [`MIN_CONFIDENCE`]).
pub(crate) fn streak_widths(changed: &Array2<f32>) -> Vec<f32> {
    let (h, w) = changed.dim();
    let mut finder = DirectionFinder::new(w, h);
    let direction = finder.estimate(changed);
    if direction.confidence < MIN_CONFIDENCE {
        // No rain direction shows in these changes (objects fill them), so there is no
        // "across" to measure along.
        return Vec::new();
    }
    let angle = direction.angle_deg;
    // D = (−sin θ, cos θ); across it n = (cos θ, sin θ), stepped to the nearest pixel.
    let (s, c) = angle.to_radians().sin_cos();
    let reach = h.max(w) as isize;
    let steps: Vec<(isize, isize)> = (1..=reach)
        .map(|t| {
            (
                (t as f64 * c).round() as isize,
                (t as f64 * s).round() as isize,
            )
        })
        .collect();
    let on = changed.mapv(|v| v > 0.5);
    let (labels, count) = label_components(&on);
    let mut runs: Vec<Vec<u32>> = vec![Vec::new(); count as usize + 1];
    // Each piece's extent along D: the range of its pixels' projections on D.
    let mut extent = vec![(f64::INFINITY, f64::NEG_INFINITY); count as usize + 1];
    for y in 0..h {
        for x in 0..w {
            let piece = labels[[y, x]] as usize;
            if piece == 0 {
                continue;
            }
            let along = -s * x as f64 + c * y as f64;
            let e = &mut extent[piece];
            *e = (e.0.min(along), e.1.max(along));
            let mut run = 1u32;
            for sign in [1isize, -1] {
                for &(dx, dy) in &steps {
                    let (xx, yy) = (x as isize + sign * dx, y as isize + sign * dy);
                    if xx < 0 || yy < 0 || xx >= w as isize || yy >= h as isize {
                        break;
                    }
                    if !on[[yy as usize, xx as usize]] {
                        break;
                    }
                    run += 1;
                }
            }
            runs[piece].push(run);
        }
    }
    runs.into_iter()
        .zip(extent)
        .skip(1)
        .filter(|(r, _)| r.len() >= MIN_PIECE_PX)
        .filter_map(|(mut r, (lo, hi))| {
            let mid = r.len() / 2;
            let width = *r.select_nth_unstable(mid).1 as f32;
            ((hi - lo + 1.0) as f32 >= ELONGATION * width).then_some(width)
        })
        .collect()
}

/// The rain's width (px) from the streaks of a few frames ([`streak_widths`]), None when
/// there are none.
pub(crate) fn rain_width(mut widths: Vec<f32>) -> Option<f32> {
    if widths.is_empty() {
        return None;
    }
    let i = ((WIDTH_QUANTILE * widths.len() as f64) as usize).min(widths.len() - 1);
    Some(*widths.select_nth_unstable_by(i, f32::total_cmp).1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slanted_streaks_are_as_wide_as_drawn() {
        // Streaks 5 px wide across, 40 long, leaning 20° (D = (−sin θ, cos θ)).
        let (h, w) = (160, 200);
        let mut m = Array2::<f32>::zeros((h, w));
        let (s, c) = 20f64.to_radians().sin_cos();
        for k in 0..8 {
            let (cx, cy) = (25.0 + 22.0 * k as f64, 40.0 + 10.0 * (k % 3) as f64);
            for y in 0..h {
                for x in 0..w {
                    let (px, py) = (x as f64 - cx, y as f64 - cy);
                    let along = -s * px + c * py;
                    let across = c * px + s * py;
                    if (0.0..40.0).contains(&along) && across.abs() < 2.5 {
                        m[[y, x]] = 1.0;
                    }
                }
            }
        }
        let widths = streak_widths(&m);
        assert_eq!(widths.len(), 8);
        let width = rain_width(widths).expect("pieces");
        assert!((4.0..=6.0).contains(&width), "width {width}");
    }
}
