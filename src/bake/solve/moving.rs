//! α under the moving pixels (docs/math.md §19), after the static solve.

use super::alpha::alpha_step_with;
use super::phases;
use crate::bake::motion::{self, Motion};
use ndarray::Array2;
use rayon::prelude::*;

/// α under the moving pixels (docs/math.md §19): each frame with motion solved again on
/// its own pixels, against S where the scene is static and, under a moving object, the
/// object's own surface where that explains the pixel better
/// ([`motion::local_background`], across the frame's D_k); first with
/// the solve's prior, then (when the solve was debiased) without it on the support that
/// found. Only the moving pixels take the new α; the static solve's α stands elsewhere.
pub(super) fn moving_alpha(
    frames: &[ndarray::Array3<f32>],
    motion: &Motion,
    state: &mut phases::State,
    run: &phases::Run,
    debias: bool,
) {
    let r = motion.scale.size_px / 2 + 1;
    let background = &state.background;
    let updated: Vec<Option<Array2<f32>>> = (0..frames.len())
        .into_par_iter()
        .map(|k| {
            let mask = &motion.masks[k];
            if !mask.iter().any(|&v| v) {
                return None;
            }
            let local = motion::local_background(
                &frames[k],
                mask,
                background,
                state.colors[k],
                state.used_angles[k],
                r,
                motion.scale.threshold,
            );
            let one = std::slice::from_ref(&frames[k]);
            let (c, d) = ([state.colors[k]], [state.dirs[k]]);
            let mut a = [state.alpha[k].clone()];
            alpha_step_with(
                one,
                &local,
                &c,
                &d,
                &mut a,
                &run.with_prior,
                run.solver,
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
                    &run.plain,
                    run.solver,
                    Some(&support),
                );
            }
            let [a] = a;
            let mut out = state.alpha[k].clone();
            ndarray::Zip::from(&mut out)
                .and(mask)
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
