//! The rain colour: C⁰ (docs/math.md §1, step 1), the C-step (step 5), and the clip's
//! colour from per-frame ones.

use super::samples::{samples2, samples3};
use ndarray::{Array2, Array3};
use rayon::prelude::*;

/// The C-step (docs/math.md §1, step 5): `C_j = Σ α (I − (1 − α) S) / Σ α²` over all frames (or
/// per frame with `per_frame`), clamped to `[0, c_max]`. Where Σ α² is negligible the
/// colour is left as it was; returns false when that happened for any colour.
pub fn color_step(
    frames: &[Array3<f32>],
    alpha: &[Array2<f32>],
    background: &Array3<f32>,
    colors: &mut [[f32; 3]],
    per_frame: bool,
    c_max: f32,
) -> bool {
    let bg = samples3(background);
    let sums: Vec<([f64; 3], f64)> = frames
        .par_iter()
        .zip(alpha.par_iter())
        .map(|(f, a)| {
            let img = samples3(f);
            let a = samples2(a);
            let mut num = [0.0f64; 3];
            let mut den = 0.0f64;
            for i in 0..a.len() {
                let ai = a[i] as f64;
                if ai == 0.0 {
                    continue;
                }
                den += ai * ai;
                for j in 0..3 {
                    num[j] += ai * (img[3 * i + j] as f64 - (1.0 - ai) * bg[3 * i + j] as f64);
                }
            }
            (num, den)
        })
        .collect();
    // Σα² below this carries no information about C (less than one pixel at α = 0.01).
    const MIN_DEN: f64 = 1e-4;
    let solve = |num: [f64; 3], den: f64, old: [f32; 3]| -> Option<[f32; 3]> {
        if den < MIN_DEN {
            return None;
        }
        let mut c = old;
        for j in 0..3 {
            c[j] = ((num[j] / den) as f32).clamp(0.0, c_max);
        }
        Some(c)
    };
    if per_frame {
        let mut all = true;
        for (k, (num, den)) in sums.iter().enumerate() {
            match solve(*num, *den, colors[k]) {
                Some(c) => colors[k] = c,
                None => all = false,
            }
        }
        all
    } else {
        let mut num = [0.0f64; 3];
        let mut den = 0.0;
        for (n, d) in &sums {
            for j in 0..3 {
                num[j] += n[j];
            }
            den += d;
        }
        match solve(num, den, colors[0]) {
            Some(c) => {
                colors.iter_mut().for_each(|x| *x = c);
                true
            }
            None => false,
        }
    }
}

/// C⁰ (docs/math.md §1, step 1): the `percentile` of each channel over the samples whose mean
/// channel exceeds the median background by more than `threshold`. None when fewer than 16
/// such samples exist (no rain to speak of).
pub fn initial_color(
    frames: &[Array3<f32>],
    median: &Array3<f32>,
    threshold: f64,
    percentile: f64,
) -> Option<[f32; 3]> {
    let bg = samples3(median);
    let n = bg.len() / 3;
    let total = n * frames.len();
    // Cap the candidate set near a million samples: a percentile needs no more.
    let stride = (total / 1_000_000).max(1);
    let per_frame: Vec<[Vec<f32>; 3]> = frames
        .par_iter()
        .enumerate()
        .map(|(k, f)| {
            let img = samples3(f);
            let mut out: [Vec<f32>; 3] = [Vec::new(), Vec::new(), Vec::new()];
            let mut i = (k * 7919) % stride;
            while i < n {
                let d = (0..3)
                    .map(|j| (img[3 * i + j] - bg[3 * i + j]) as f64)
                    .sum::<f64>()
                    / 3.0;
                if d > threshold {
                    for (j, o) in out.iter_mut().enumerate() {
                        o.push(img[3 * i + j]);
                    }
                }
                i += stride;
            }
            out
        })
        .collect();
    let mut chans: [Vec<f32>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    for f in per_frame {
        for (c, v) in chans.iter_mut().zip(f) {
            c.extend(v);
        }
    }
    if chans[0].len() < 16 {
        return None;
    }
    let mut c = [0.0f32; 3];
    for (j, v) in chans.iter_mut().enumerate() {
        let idx = ((v.len() - 1) as f64 * percentile).round() as usize;
        let (_, x, _) = v.select_nth_unstable_by(idx, |a, b| a.total_cmp(b));
        c[j] = *x;
    }
    Some(c)
}

/// The α²-weighted mean of the per-frame colours (their plain mean when α ≡ 0).
pub fn clip_color(colors: &[[f32; 3]], alpha: &[Array2<f32>]) -> [f32; 3] {
    let weights: Vec<f64> = alpha
        .iter()
        .map(|a| a.iter().map(|&v| (v as f64) * (v as f64)).sum())
        .collect();
    let total: f64 = weights.iter().sum();
    let mut c = [0.0f64; 3];
    for (col, &wt) in colors.iter().zip(&weights) {
        let wt = if total > 0.0 {
            wt / total
        } else {
            1.0 / colors.len() as f64
        };
        for j in 0..3 {
            c[j] += wt * col[j] as f64;
        }
    }
    [c[0] as f32, c[1] as f32, c[2] as f32]
}
