//! The background (S) steps: the least-squares S-step (docs/math.md §1, step 4), a screened
//! Poisson system solved by Jacobi-preconditioned conjugate gradients, and the robust
//! background (docs/math.md §9), S as the minimiser of the data term's L1 form.

use super::samples::{samples2, samples3};
use super::stats::{pack_vote, weighted_median_packed};
use ndarray::{Array2, Array3};
use rayon::prelude::*;
use std::borrow::Cow;

/// The S-step's system `(diag(w) + λL) S_j = r_j` and the limits of its CG solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BackgroundSystem {
    /// λ, the background's smoothness.
    pub lambda: f64,
    /// Most CG iterations per channel.
    pub max_iterations: u32,
    /// Stop at this relative residual ‖r‖/‖b‖.
    pub tolerance: f64,
}

/// Work done by one S-step.
#[derive(Clone, Copy, Debug, Default)]
pub struct BackgroundStats {
    /// Most CG iterations any channel needed.
    pub iterations: u32,
    /// Largest final relative residual over the channels.
    pub relative_residual: f64,
}

/// The S-step (docs/math.md §1, step 4): per channel `(diag(w) + λL) S_j = r_j`,
/// `w_i = Σ_k (1 − α_ik)²`, `r_ij = Σ_k (1 − α_ik)(I_ijk − α_ik C_jk)`, by Jacobi-
/// preconditioned CG warm-started from `background`.
pub fn background_step_with(
    frames: &[Array3<f32>],
    alpha: &[Array2<f32>],
    colors: &[[f32; 3]],
    background: &mut Array3<f32>,
    system: &BackgroundSystem,
) -> BackgroundStats {
    let (h, w, _) = background.dim();
    let n = w * h;
    let imgs: Vec<Cow<[f32]>> = frames.iter().map(samples3).collect();
    let alphas: Vec<Cow<[f32]>> = alpha.iter().map(samples2).collect();
    // w_i and r_ij, accumulated in f64 per row.
    let mut weight = vec![0.0f64; n];
    let mut rhs = vec![[0.0f64; 3]; n];
    weight
        .par_chunks_mut(w)
        .zip(rhs.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (wrow, rrow))| {
            for (k, img) in imgs.iter().enumerate() {
                let c = colors[k].map(f64::from);
                let arow = &alphas[k][y * w..(y + 1) * w];
                let irow = img[3 * y * w..3 * (y + 1) * w].as_chunks::<3>().0;
                for (((wx, rx), &a), px) in wrow.iter_mut().zip(rrow.iter_mut()).zip(arow).zip(irow)
                {
                    let a = a as f64;
                    let om = 1.0 - a;
                    *wx += om * om;
                    for j in 0..3 {
                        rx[j] += om * (px[j] as f64 - a * c[j]);
                    }
                }
            }
        });
    let bg = samples3(background).into_owned();
    let solved: Vec<(Vec<f64>, u32, f64)> = (0..3)
        .into_par_iter()
        .map(|j| {
            let b: Vec<f64> = rhs.iter().map(|r| r[j]).collect();
            let x0: Vec<f64> = (0..n).map(|i| bg[3 * i + j] as f64).collect();
            screened_poisson_cg(
                &weight,
                &b,
                x0,
                w,
                h,
                system.lambda,
                system.max_iterations,
                system.tolerance,
            )
        })
        .collect();
    let mut stats = BackgroundStats::default();
    if background.as_slice().is_none() {
        *background = background.as_standard_layout().to_owned();
    }
    let dst = background.as_slice_mut().expect("standard layout");
    for (j, (x, it, res)) in solved.into_iter().enumerate() {
        stats.iterations = stats.iterations.max(it);
        stats.relative_residual = stats.relative_residual.max(res);
        for i in 0..n {
            dst[3 * i + j] = x[i] as f32;
        }
    }
    stats
}

/// Applies (diag(w) + λL) with L the 4-neighbour Neumann graph Laplacian.
fn apply_screened(weight: &[f64], x: &[f64], w: usize, h: usize, lambda: f64, out: &mut [f64]) {
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (xx, o) in row.iter_mut().enumerate() {
            let i = y * w + xx;
            let xi = x[i];
            let mut lap = 0.0;
            if xx > 0 {
                lap += xi - x[i - 1];
            }
            if xx + 1 < w {
                lap += xi - x[i + 1];
            }
            if y > 0 {
                lap += xi - x[i - w];
            }
            if y + 1 < h {
                lap += xi - x[i + w];
            }
            *o = weight[i] * xi + lambda * lap;
        }
    });
}

/// Jacobi-preconditioned CG on the screened Poisson system; returns (x, iterations,
/// relative residual).
#[allow(clippy::too_many_arguments)]
fn screened_poisson_cg(
    weight: &[f64],
    b: &[f64],
    mut x: Vec<f64>,
    w: usize,
    h: usize,
    lambda: f64,
    max_iter: u32,
    tol: f64,
) -> (Vec<f64>, u32, f64) {
    let n = w * h;
    let dot = |a: &[f64], b: &[f64]| -> f64 { a.iter().zip(b).map(|(p, q)| p * q).sum() };
    let inv_diag: Vec<f64> = (0..n)
        .map(|i| {
            let (xx, y) = (i % w, i / w);
            let deg = (xx > 0) as u32 + (xx + 1 < w) as u32 + (y > 0) as u32 + (y + 1 < h) as u32;
            let d = weight[i] + lambda * deg as f64;
            if d > 0.0 { 1.0 / d } else { 1.0 }
        })
        .collect();
    let mut ax = vec![0.0; n];
    apply_screened(weight, &x, w, h, lambda, &mut ax);
    let mut r: Vec<f64> = b.iter().zip(&ax).map(|(b, a)| b - a).collect();
    let bnorm = dot(b, b).sqrt().max(1e-300);
    let mut rnorm = dot(&r, &r).sqrt();
    if rnorm <= tol * bnorm {
        return (x, 0, rnorm / bnorm);
    }
    let mut z: Vec<f64> = r.iter().zip(&inv_diag).map(|(r, d)| r * d).collect();
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let mut ap = vec![0.0; n];
    let mut it = 0;
    while it < max_iter {
        apply_screened(weight, &p, w, h, lambda, &mut ap);
        let pap = dot(&p, &ap);
        if pap.is_nan() || pap <= 0.0 {
            break;
        }
        let step = rz / pap;
        // The updates of x and r, z = M⁻¹r, and the sums r·r and r·z in one pass: each sum
        // keeps the order (and the -0.0 start) of `dot`, so its value; the two chains of
        // additions run side by side. z and r·z are only used when the loop goes on.
        let (mut rr, mut rz_new) = (-0.0f64, -0.0f64);
        for i in 0..n {
            x[i] += step * p[i];
            r[i] -= step * ap[i];
            z[i] = r[i] * inv_diag[i];
            rr += r[i] * r[i];
            rz_new += r[i] * z[i];
        }
        it += 1;
        rnorm = rr.sqrt();
        if rnorm <= tol * bnorm {
            break;
        }
        let beta = rz_new / rz;
        rz = rz_new;
        for i in 0..n {
            p[i] = z[i] + beta * p[i];
        }
    }
    (x, it, rnorm / bnorm)
}

/// Samples whose α is at least this carry too little of the background to vote for it
/// in [`robust_background`] (their de-rained value divides the noise by 1 − α ≤ 0.1).
pub const ROBUST_ALPHA_MAX: f32 = 0.9;

/// The robust background (docs/math.md §9; `phases.rs`): per pixel and channel, the weighted median over
/// the frames of the de-rained samples `(I_ijk − α_ik C_jk) / (1 − α_ik)` with weights
/// `1 − α_ik`, which minimises `Σ_k |I_ijk − (1 − α_ik) S_ij − α_ik C_jk|` over S_ij (the
/// L1 form of docs/math.md §1's data term; each term is `(1 − α)·|S − de-rained sample|`).
/// Samples with α ≥ [`ROBUST_ALPHA_MAX`] do not vote; a pixel left with no vote keeps
/// `fallback`'s value (the least-squares S, which fills such pixels from neighbours).
pub fn robust_background(
    frames: &[Array3<f32>],
    alpha: &[Array2<f32>],
    colors: &[[f32; 3]],
    fallback: &Array3<f32>,
) -> Array3<f32> {
    let (h, w, _) = fallback.dim();
    let imgs: Vec<Cow<[f32]>> = frames.iter().map(samples3).collect();
    let alphas: Vec<Cow<[f32]>> = alpha.iter().map(samples2).collect();
    let fb = samples3(fallback);
    let mut out = vec![0.0f32; w * h * 3];
    out.par_chunks_mut(3 * 256).enumerate().for_each_init(
        || Vec::with_capacity(frames.len()),
        |votes: &mut Vec<u64>, (c, chunk)| {
            for (o, px) in chunk.chunks_mut(3).enumerate() {
                let i = c * 256 + o;
                for j in 0..3 {
                    // weighted_median's votes, packed for an integer sort (the same
                    // median: stats::weighted_median_packed), their weights summed in
                    // the same order.
                    votes.clear();
                    let mut total = 0.0f64;
                    let mut equal = true;
                    for (k, img) in imgs.iter().enumerate() {
                        let a = alphas[k][i];
                        if a < ROBUST_ALPHA_MAX {
                            let derained = (img[3 * i + j] - a * colors[k][j]) / (1.0 - a);
                            let wt = 1.0 - a;
                            total += wt as f64;
                            equal &= wt == 1.0;
                            votes.push(pack_vote(derained, wt));
                        }
                    }
                    px[j] = weighted_median_packed(votes, total, equal).unwrap_or(fb[3 * i + j]);
                }
            }
        },
    );
    Array3::from_shape_vec((h, w, 3), out).expect("shape")
}
