//! Extrapolation of a round (docs/math.md §9, "Extrapolated rounds"): alternating α- and
//! S-steps converge slowly where the two are tightly coupled (pixels that rain covers in
//! most frames, whose S is seen through α), and there each round moves α and S a little
//! further the same way. After a round, the state is tried further along that round's
//! move, `x + β (x − x_start)`, with α clamped to [0, 1] and held at 0 off a held support;
//! the trial is kept only where it lowers E, so E still never rises. β grows after a trial
//! that lowered E and shrinks after one that did not.

use ndarray::{Array2, Array3, Zip};
use rayon::prelude::*;

/// The first round of a phase that is extrapolated: the first two move C and D the most,
/// so their moves are not yet a direction worth following.
pub(super) const FROM_ROUND: u32 = 3;
/// β of the first trial, and its bounds.
pub(super) const BETA_START: f32 = 1.0;
pub(super) const BETA_MIN: f32 = 0.25;
pub(super) const BETA_MAX: f32 = 4.0;
/// β after a trial that lowered E, and after one that did not.
pub(super) const GROW: f32 = 1.5;
pub(super) const SHRINK: f32 = 0.5;

/// The next β after a trial with `beta` that did (or did not) lower E.
pub(super) fn next_beta(beta: f32, lowered: bool) -> f32 {
    if lowered {
        (beta * GROW).min(BETA_MAX)
    } else {
        (beta * SHRINK).max(BETA_MIN)
    }
}

/// Overwrites `start` (the state at the round's start) with the trial point
/// `x + β (x − start)` of `x` (the state after the round): α clamped to [0, 1], and, with
/// `hold_support`, left at 0 wherever `x`'s α is 0.
pub(super) fn trial_into(
    start_alpha: &mut [Array2<f32>],
    start_background: &mut Array3<f32>,
    alpha: &[Array2<f32>],
    background: &Array3<f32>,
    beta: f32,
    hold_support: bool,
) {
    start_alpha
        .par_iter_mut()
        .zip(alpha.par_iter())
        .for_each(|(s, a)| {
            Zip::from(s).and(a).for_each(|s, &x| {
                *s = if hold_support && x <= 0.0 {
                    0.0
                } else {
                    (x + beta * (x - *s)).clamp(0.0, 1.0)
                };
            });
        });
    Zip::from(start_background)
        .and(background)
        .par_for_each(|s, &x| *s = x + beta * (x - *s));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trial_steps_on_clamps_and_keeps_the_support() {
        // α: 0.2 → 0.3 goes on to 0.4 at β = 1; 0.5 → 0.9 would reach 1.3 and is clamped;
        // 0.4 → 0 with the support held stays 0; S 1 → 2 goes on to 3 (by hand).
        let mut sa = vec![Array2::from_shape_vec((1, 3), vec![0.2f32, 0.5, 0.4]).unwrap()];
        let a = vec![Array2::from_shape_vec((1, 3), vec![0.3f32, 0.9, 0.0]).unwrap()];
        let mut ss = Array3::from_elem((1, 1, 3), 1.0f32);
        let s = Array3::from_elem((1, 1, 3), 2.0f32);
        trial_into(&mut sa, &mut ss, &a, &s, 1.0, true);
        assert!((sa[0][[0, 0]] - 0.4).abs() < 1e-6);
        assert_eq!(sa[0][[0, 1]], 1.0);
        assert_eq!(sa[0][[0, 2]], 0.0);
        assert!(ss.iter().all(|&v| (v - 3.0).abs() < 1e-6));
        // Without a held support, a falling α goes on falling, down to 0.
        let mut sa = vec![Array2::from_elem((1, 1), 0.4f32)];
        let a = vec![Array2::from_elem((1, 1), 0.1f32)];
        let mut ss = Array3::zeros((1, 1, 3));
        trial_into(&mut sa, &mut ss, &a, &Array3::zeros((1, 1, 3)), 1.0, false);
        assert_eq!(sa[0][[0, 0]], 0.0);
    }

    #[test]
    fn beta_grows_and_shrinks_within_its_bounds() {
        assert_eq!(next_beta(1.0, true), 1.5);
        assert_eq!(next_beta(1.0, false), 0.5);
        assert_eq!(next_beta(BETA_MAX, true), BETA_MAX);
        assert_eq!(next_beta(BETA_MIN, false), BETA_MIN);
    }
}
