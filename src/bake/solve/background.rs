//! The background (S) steps: the least-squares S-step (docs/math.md §1, step 4), a screened
//! Poisson system solved by Jacobi-preconditioned conjugate gradients, and the robust
//! background (docs/math.md §9), S as the minimiser of the data term's L1 form.

use super::samples::{samples2, samples3};
use super::stats::{pack_vote, weighted_median_packed, weighted_median_sorted};
use crate::bake::sorting::{LANES, Network};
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
///
/// The system is strongly diagonal (w_i is about the frame count, λL's diagonal at most
/// 4λ), so CG settles in a few iterations and the pass that forms w and r over every frame
/// is most of the step's time: it runs once, rows in parallel, into one plane per channel.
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
    // w_i and r_ij (one plane per channel), accumulated in f64 per row.
    let mut weight = vec![0.0f64; n];
    let mut rhs = vec![0.0f64; 3 * n];
    let (r0, rest) = rhs.split_at_mut(n);
    let (r1, r2) = rest.split_at_mut(n);
    weight
        .par_chunks_mut(w)
        .zip(r0.par_chunks_mut(w))
        .zip(r1.par_chunks_mut(w))
        .zip(r2.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (((wrow, q0), q1), q2))| {
            for (k, img) in imgs.iter().enumerate() {
                let c = colors[k].map(f64::from);
                let arow = &alphas[k][y * w..(y + 1) * w];
                let irow = img[3 * y * w..3 * (y + 1) * w].as_chunks::<3>().0;
                for x in 0..w {
                    let a = arow[x] as f64;
                    let px = irow[x];
                    let om = 1.0 - a;
                    wrow[x] += om * om;
                    q0[x] += om * (px[0] as f64 - a * c[0]);
                    q1[x] += om * (px[1] as f64 - a * c[1]);
                    q2[x] += om * (px[2] as f64 - a * c[2]);
                }
            }
        });
    let inv_diag = jacobi(&weight, w, h, system.lambda);
    let bg = samples3(background).into_owned();
    let solved: Vec<(Vec<f64>, u32, f64)> = rhs
        .par_chunks(n)
        .enumerate()
        .map(|(j, b)| {
            let x0: Vec<f64> = bg.iter().skip(j).step_by(3).map(|&v| v as f64).collect();
            screened_poisson_cg(
                &weight,
                &inv_diag,
                b,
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
        for (d, v) in dst.iter_mut().skip(j).step_by(3).zip(&x) {
            *d = *v as f32;
        }
    }
    stats
}

/// The Jacobi preconditioner of `diag(w) + λL`: 1 / (w_i + λ·degree_i), degree the
/// pixel's count of 4-neighbours (1 where the diagonal is not positive).
fn jacobi(weight: &[f64], w: usize, h: usize, lambda: f64) -> Vec<f64> {
    let mut inv = vec![0.0f64; weight.len()];
    inv.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let vertical = (y > 0) as u32 + (y + 1 < h) as u32;
        for (xx, v) in row.iter_mut().enumerate() {
            let deg = vertical + (xx > 0) as u32 + (xx + 1 < w) as u32;
            let d = weight[y * w + xx] + lambda * deg as f64;
            *v = if d > 0.0 { 1.0 / d } else { 1.0 };
        }
    });
    inv
}

/// Applies (diag(w) + λL) with L the 4-neighbour Neumann graph Laplacian. Interior
/// pixels take the branch-free five-point form (so the loop vectorises); the first and
/// last column and row count only the neighbours they have.
fn apply_screened(weight: &[f64], x: &[f64], w: usize, h: usize, lambda: f64, out: &mut [f64]) {
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let i0 = y * w;
        let cur = &x[i0..i0 + w];
        let wt = &weight[i0..i0 + w];
        let edge = |xx: usize| {
            let i = i0 + xx;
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
            weight[i] * xi + lambda * lap
        };
        if y == 0 || y + 1 >= h || w < 3 {
            for (xx, o) in row.iter_mut().enumerate() {
                *o = edge(xx);
            }
            return;
        }
        let up = &x[i0 - w..i0];
        let down = &x[i0 + w..i0 + 2 * w];
        for xx in 1..w - 1 {
            let xi = cur[xx];
            // The same additions, in the same order, as `edge` on an interior pixel.
            let lap = (xi - cur[xx - 1]) + (xi - cur[xx + 1]) + (xi - up[xx]) + (xi - down[xx]);
            row[xx] = wt[xx] * xi + lambda * lap;
        }
        row[0] = edge(0);
        row[w - 1] = edge(w - 1);
    });
}

/// Σ a_i b_i in four interleaved lanes (so the loop vectorises), added as
/// ((l0 + l1) + (l2 + l3)) + the tail: the same order on every machine and thread count.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut lanes = [0.0f64; 4];
    let (ca, ta) = a.as_chunks::<4>();
    let (cb, tb) = b.as_chunks::<4>();
    for (p, q) in ca.iter().zip(cb) {
        for l in 0..4 {
            lanes[l] += p[l] * q[l];
        }
    }
    let tail: f64 = ta.iter().zip(tb).map(|(p, q)| p * q).sum();
    ((lanes[0] + lanes[1]) + (lanes[2] + lanes[3])) + tail
}

/// Σ a_i b_i c_i, in [`dot`]'s lanes and order.
fn dot3(a: &[f64], b: &[f64], c: &[f64]) -> f64 {
    let mut lanes = [0.0f64; 4];
    let (ca, ta) = a.as_chunks::<4>();
    let (cb, tb) = b.as_chunks::<4>();
    let (cc, tc) = c.as_chunks::<4>();
    for ((p, q), r) in ca.iter().zip(cb).zip(cc) {
        for l in 0..4 {
            lanes[l] += p[l] * q[l] * r[l];
        }
    }
    let tail: f64 = ta.iter().zip(tb).zip(tc).map(|((p, q), r)| p * q * r).sum();
    ((lanes[0] + lanes[1]) + (lanes[2] + lanes[3])) + tail
}

/// Jacobi-preconditioned CG on the screened Poisson system; returns (x, iterations,
/// relative residual).
#[allow(clippy::too_many_arguments)]
fn screened_poisson_cg(
    weight: &[f64],
    inv_diag: &[f64],
    b: &[f64],
    mut x: Vec<f64>,
    w: usize,
    h: usize,
    lambda: f64,
    max_iter: u32,
    tol: f64,
) -> (Vec<f64>, u32, f64) {
    let n = w * h;
    // z = M⁻¹r is never stored: r·z and p = z + βp read M⁻¹ = `inv_diag` directly.
    let mut ap = vec![0.0; n];
    apply_screened(weight, &x, w, h, lambda, &mut ap);
    let mut r: Vec<f64> = b.iter().zip(&ap).map(|(b, a)| b - a).collect();
    let bnorm = dot(b, b).sqrt().max(1e-300);
    let mut rnorm = dot(&r, &r).sqrt();
    if rnorm <= tol * bnorm {
        return (x, 0, rnorm / bnorm);
    }
    let mut p: Vec<f64> = r.iter().zip(inv_diag).map(|(r, d)| r * d).collect();
    let mut rz = dot(&r, &p);
    let mut it = 0;
    while it < max_iter {
        apply_screened(weight, &p, w, h, lambda, &mut ap);
        let pap = dot(&p, &ap);
        if pap.is_nan() || pap <= 0.0 {
            break;
        }
        let step = rz / pap;
        for ((xi, &pi), (ri, &api)) in x.iter_mut().zip(&p).zip(r.iter_mut().zip(&ap)) {
            *xi += step * pi;
            *ri -= step * api;
        }
        it += 1;
        rnorm = dot(&r, &r).sqrt();
        if rnorm <= tol * bnorm {
            break;
        }
        let rz_new = dot3(&r, &r, inv_diag);
        let beta = rz_new / rz;
        rz = rz_new;
        for ((pi, &ri), &di) in p.iter_mut().zip(&r).zip(inv_diag) {
            *pi = ri * di + beta * *pi;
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
    match Network::new(frames.len()) {
        Some(net) => robust_by_network(&net, &imgs, &alphas, colors, &fb, &mut out),
        None => robust_per_pixel(&imgs, &alphas, colors, &fb, &mut out),
    }
    Array3::from_shape_vec((h, w, 3), out).expect("shape")
}

/// [`robust_background`] pixel by pixel, each pixel's votes sorted (or selected) on their
/// own: any frame count.
fn robust_per_pixel(
    imgs: &[Cow<[f32]>],
    alphas: &[Cow<[f32]>],
    colors: &[[f32; 3]],
    fb: &[f32],
    out: &mut [f32],
) {
    out.par_chunks_mut(3 * 256).enumerate().for_each_init(
        || Vec::with_capacity(imgs.len()),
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
}

/// [`robust_background`] for clips of at most 32 frames: eight pixels' votes sorted side
/// by side by a sorting network ([`Network::sort_u64`]), branch-free, in place of a sort
/// per pixel. A frame that does not vote (α ≥ [`ROBUST_ALPHA_MAX`]) gives its lane a vote
/// above every real one, which sorts last and is left out, so each pixel's votes come out
/// as `sort_unstable` orders them, their weights summed in frame order as before: the same
/// medians, bit for bit (tested).
fn robust_by_network(
    net: &Network,
    imgs: &[Cow<[f32]>],
    alphas: &[Cow<[f32]>],
    colors: &[[f32; 3]],
    fb: &[f32],
    out: &mut [f32],
) {
    const PAD: u64 = u64::MAX;
    let k = imgs.len();
    out.par_chunks_mut(3 * 256).enumerate().for_each_init(
        || vec![[PAD; LANES]; k],
        |keys, (c, chunk)| {
            let pixels = chunk.len() / 3;
            for p0 in (0..pixels).step_by(LANES) {
                let lanes = LANES.min(pixels - p0);
                for j in 0..3 {
                    let mut count = [0usize; LANES];
                    let mut total = [0.0f64; LANES];
                    let mut equal = [true; LANES];
                    for (f, row) in keys.iter_mut().enumerate() {
                        for (l, key) in row.iter_mut().enumerate() {
                            *key = PAD;
                            if l >= lanes {
                                continue;
                            }
                            let i = c * 256 + p0 + l;
                            let a = alphas[f][i];
                            if a < ROBUST_ALPHA_MAX {
                                let derained = (imgs[f][3 * i + j] - a * colors[f][j]) / (1.0 - a);
                                let wt = 1.0 - a;
                                total[l] += wt as f64;
                                equal[l] &= wt == 1.0;
                                count[l] += 1;
                                *key = pack_vote(derained, wt);
                            }
                        }
                    }
                    net.sort_u64(keys);
                    let mut col = [0u64; 32];
                    for l in 0..lanes {
                        for (r, row) in keys.iter().take(count[l]).enumerate() {
                            col[r] = row[l];
                        }
                        let i = c * 256 + p0 + l;
                        chunk[3 * (p0 + l) + j] =
                            weighted_median_sorted(&col[..count[l]], total[l], equal[l])
                                .unwrap_or(fb[3 * i + j]);
                    }
                }
            }
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Solves A x = b by Gaussian elimination with partial pivoting (dense, small).
    fn gauss(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
        let n = b.len();
        for col in 0..n {
            let piv = (col..n)
                .max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))
                .expect("rows");
            a.swap(col, piv);
            b.swap(col, piv);
            let pivot_row = a[col].clone();
            for row in col + 1..n {
                let f = a[row][col] / pivot_row[col];
                for (v, &p) in a[row][col..].iter_mut().zip(&pivot_row[col..]) {
                    *v -= f * p;
                }
                b[row] -= f * b[col];
            }
        }
        let mut x = vec![0.0; n];
        for row in (0..n).rev() {
            let s: f64 = (row + 1..n).map(|k| a[row][k] * x[k]).sum();
            x[row] = (b[row] - s) / a[row][row];
        }
        x
    }

    /// The S-step lands on the solution of docs/math.md §1's normal equations, formed here
    /// as a dense matrix (diag(w) + λL, L the 4-neighbour Neumann Laplacian) and solved by
    /// elimination, on frames of odd and even sizes, with a colour per frame.
    #[test]
    fn s_step_matches_a_dense_solve() {
        let val = |seed: usize, i: usize| ((i * 7919 + seed * 104_729) % 1000) as f64 / 999.0;
        for (w, h) in [(5usize, 4usize), (7, 3), (3, 6), (1, 5)] {
            let n = w * h;
            let k = 6;
            let frames: Vec<Array3<f32>> = (0..k)
                .map(|f| {
                    Array3::from_shape_fn((h, w, 3), |(y, x, c)| {
                        val(f + 1, (y * w + x) * 3 + c) as f32
                    })
                })
                .collect();
            let alpha: Vec<Array2<f32>> = (0..k)
                .map(|f| {
                    Array2::from_shape_fn((h, w), |(y, x)| (0.8 * val(f + 20, y * w + x)) as f32)
                })
                .collect();
            let colors: Vec<[f32; 3]> = (0..k).map(|f| [0.7 + 0.02 * f as f32, 0.8, 0.9]).collect();
            let lambda = 0.3;
            let mut s = Array3::from_elem((h, w, 3), 0.5f32);
            let system = BackgroundSystem {
                lambda,
                max_iterations: 500,
                tolerance: 1e-13,
            };
            let stats = background_step_with(&frames, &alpha, &colors, &mut s, &system);
            assert!(stats.relative_residual <= 1e-12, "{stats:?}");
            for j in 0..3 {
                let mut a = vec![vec![0.0f64; n]; n];
                let mut b = vec![0.0f64; n];
                for y in 0..h {
                    for x in 0..w {
                        let i = y * w + x;
                        for f in 0..k {
                            let al = alpha[f][[y, x]] as f64;
                            a[i][i] += (1.0 - al) * (1.0 - al);
                            b[i] += (1.0 - al)
                                * (frames[f][[y, x, j]] as f64 - al * colors[f][j] as f64);
                        }
                        let mut nb = Vec::new();
                        if x > 0 {
                            nb.push(i - 1);
                        }
                        if x + 1 < w {
                            nb.push(i + 1);
                        }
                        if y > 0 {
                            nb.push(i - w);
                        }
                        if y + 1 < h {
                            nb.push(i + w);
                        }
                        for &q in &nb {
                            a[i][i] += lambda;
                            a[i][q] -= lambda;
                        }
                    }
                }
                let want = gauss(a, b);
                for y in 0..h {
                    for x in 0..w {
                        let got = s[[y, x, j]] as f64;
                        let exp = want[y * w + x];
                        assert!(
                            (got - exp).abs() <= 1e-6,
                            "{w}×{h} ch {j} ({x},{y}): {got} vs {exp}"
                        );
                    }
                }
            }
        }
    }

    /// The sorting network's robust background gives the per-pixel sorts' bits: frame
    /// counts 4 to 32, sizes that leave partial lanes and chunks, pixels where some, all or
    /// no frames vote, weights all 1 and not, ties in value.
    #[test]
    fn robust_network_matches_per_pixel_sorts() {
        let val = |seed: usize, i: usize| ((i * 7919 + seed * 104_729) % 1000) as f32 / 999.0;
        for (k, w, h) in [
            (4usize, 13usize, 7usize),
            (5, 33, 9),
            (20, 37, 8),
            (31, 17, 5),
            (32, 300, 2),
        ] {
            let n = w * h;
            let imgs: Vec<Vec<f32>> = (0..k)
                .map(|f| {
                    (0..3 * n)
                        .map(|i| (val(f + 1, i) * 8.0).round() / 8.0)
                        .collect()
                })
                .collect();
            let alphas: Vec<Vec<f32>> = (0..k)
                .map(|f| {
                    (0..n)
                        .map(|i| match (i + f) % 7 {
                            _ if i % 13 == 3 => 0.95,
                            0 | 1 => 0.0,
                            2 => 0.95,
                            _ if i % 11 == 0 => 0.93,
                            _ if i % 5 == 0 => 0.0,
                            _ => 0.85 * val(f + 50, i),
                        })
                        .collect()
                })
                .collect();
            let colors: Vec<[f32; 3]> = (0..k)
                .map(|f| [0.8, 0.85 + 0.001 * f as f32, 0.9])
                .collect();
            let fb: Vec<f32> = (0..3 * n).map(|i| -1.0 - i as f32).collect();
            let imgs: Vec<Cow<[f32]>> = imgs.iter().map(|v| Cow::Borrowed(&v[..])).collect();
            let alphas: Vec<Cow<[f32]>> = alphas.iter().map(|v| Cow::Borrowed(&v[..])).collect();
            let mut want = vec![0.0f32; 3 * n];
            robust_per_pixel(&imgs, &alphas, &colors, &fb, &mut want);
            let mut got = vec![0.0f32; 3 * n];
            let net = Network::new(k).expect("k ≤ 32");
            robust_by_network(&net, &imgs, &alphas, &colors, &fb, &mut got);
            for (i, (g, e)) in got.iter().zip(&want).enumerate() {
                assert_eq!(
                    g.to_bits(),
                    e.to_bits(),
                    "k {k}, {w}×{h}, sample {i}: {g} vs {e}"
                );
            }
            // Some pixels had no vote at all and took the fallback.
            assert!(
                want.iter().any(|&v| v < 0.0),
                "k {k}: no pixel without votes"
            );
        }
    }

    /// [`dot`] and [`dot3`] against plain sums, on lengths with and without a tail.
    #[test]
    fn dots_match_plain_sums() {
        for n in [0usize, 1, 3, 4, 9, 1000] {
            let a: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
            let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.11).cos()).collect();
            let c: Vec<f64> = (0..n).map(|i| 1.0 + i as f64 * 1e-3).collect();
            let want: f64 = a.iter().zip(&b).map(|(p, q)| p * q).sum();
            let want3: f64 = a.iter().zip(&b).zip(&c).map(|((p, q), r)| p * q * r).sum();
            assert!((dot(&a, &b) - want).abs() <= 1e-12 * (1.0 + want.abs()));
            assert!((dot3(&a, &b, &c) - want3).abs() <= 1e-12 * (1.0 + want3.abs()));
        }
    }
}
