//! α under the moving pixels (docs/math.md §19), after the static solve.

use super::alpha::alpha_step_with;
use super::energy::Objective;
use super::phases;
use super::problem::AlphaSolver;
use crate::bake::motion::{self, Motion};
use ndarray::{Array2, Array3, s};
use rayon::prelude::*;
use std::ops::Range;

/// How far past the object's surface taps a frame's window reaches (px). The α-problem
/// couples pixels only through μ‖D·∇α‖², and a coordinate step passes on at most
/// μ/(a + ε + 2μ) < 1/2 of a neighbour's change, so what the window's edge changes has
/// shrunk below 2⁻³² by the time it reaches a moving pixel: the whole frame's α, to f32
/// round-off. (Measured when this came in: the 16-bit α mattes of the benchmark clips and
/// of docs/accuracy.md §8's corpus were identical to the whole frame's; docs/performance.md.)
const WINDOW_MARGIN: usize = 32;

/// α under the moving pixels (docs/math.md §19): each frame with motion solved again on
/// its own pixels, against S where the scene is static and, under a moving object, the
/// object's own surface where that explains the pixel better
/// ([`motion::local_background`], across the frame's D_k); first with
/// the solve's prior, then (when the solve was debiased) without it on the support that
/// found. Only the moving pixels take the new α; the static solve's α stands elsewhere.
///
/// Each frame is solved on the window around its moving pixels ([`window`]) rather than
/// the whole frame: the objects cover a small share of the frame, and the pixels outside
/// the window would be solved only to be thrown away.
pub(super) fn moving_alpha(
    frames: &[Array3<f32>],
    motion: &Motion,
    state: &mut phases::State,
    with_prior: &Objective,
    plain: &Objective,
    solver: &dyn AlphaSolver,
    debias: bool,
) {
    let r = motion.scale.size_px / 2 + 1;
    let background = &state.background;
    let updated: Vec<Option<Array2<f32>>> = (0..frames.len())
        .into_par_iter()
        .map(|k| {
            let mask = &motion.masks[k];
            let (rows, cols) = window(mask, r + WINDOW_MARGIN)?;
            let cut = s![rows.clone(), cols.clone()];
            let cut3 = s![rows.clone(), cols.clone(), ..];
            let frame = frames[k].slice(cut3).to_owned();
            let mask_w = mask.slice(cut).to_owned();
            let local = motion::local_background(
                &frame,
                &mask_w,
                &background.slice(cut3).to_owned(),
                state.colors[k],
                state.used_angles[k],
                r,
                motion.scale.threshold,
            );
            let width = mask.dim().1;
            let within = |o: &Objective| Objective {
                prior: o.prior.window(width, rows.clone(), cols.clone()),
                ..o.clone()
            };
            let one = std::slice::from_ref(&frame);
            let (c, d) = ([state.colors[k]], [state.dirs[k]]);
            let mut a = [state.alpha[k].slice(cut).to_owned()];
            alpha_step_with(
                one,
                &local,
                &c,
                &d,
                &mut a,
                &within(with_prior),
                solver,
                None,
            );
            if debias {
                let support = [a[0].iter().map(|&v| v > 0.0).collect::<Vec<bool>>()];
                alpha_step_with(
                    one,
                    &local,
                    &c,
                    &d,
                    &mut a,
                    &within(plain),
                    solver,
                    Some(&support),
                );
            }
            let [a] = a;
            let mut out = state.alpha[k].clone();
            ndarray::Zip::from(out.slice_mut(cut))
                .and(&mask_w)
                .and(&a)
                .for_each(|o, &m, &v| {
                    if m {
                        *o = v;
                    }
                });
            Some(out)
        })
        .collect();
    for (k, a) in updated.into_iter().enumerate() {
        if let Some(a) = a {
            state.alpha[k] = a;
        }
    }
}

/// The rows and columns of the smallest rectangle holding every pixel of `mask`, widened
/// by `margin` on each side within the frame; None when no pixel is set.
fn window(mask: &Array2<bool>, margin: usize) -> Option<(Range<usize>, Range<usize>)> {
    let (h, w) = mask.dim();
    let (mut y0, mut y1, mut x0, mut x1) = (usize::MAX, 0, usize::MAX, 0);
    for (y, row) in mask.outer_iter().enumerate() {
        let Some(first) = row.iter().position(|&v| v) else {
            continue;
        };
        let last = row.iter().rposition(|&v| v).unwrap_or(first);
        y0 = y0.min(y);
        y1 = y + 1;
        x0 = x0.min(first);
        x1 = x1.max(last + 1);
    }
    (y1 > 0).then(|| {
        (
            y0.saturating_sub(margin)..(y1 + margin).min(h),
            x0.saturating_sub(margin)..(x1 + margin).min(w),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_window_holds_the_mask_and_its_margin_inside_the_frame() {
        let mut m = Array2::from_elem((20, 30), false);
        assert_eq!(window(&m, 3), None);
        m[[5, 7]] = true;
        m[[9, 2]] = true;
        m[[6, 28]] = true;
        // Rows 5..=9 and columns 2..=28, by hand; widened by 3 and cut at the frame.
        assert_eq!(window(&m, 0), Some((5..10, 2..29)));
        assert_eq!(window(&m, 3), Some((2..13, 0..30)));
    }
}
