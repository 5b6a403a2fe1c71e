//! The least-squares background (S) step (docs/math.md §1, step 4): its sums over the
//! frames, and the screened Poisson system they give, solved by Jacobi-preconditioned
//! conjugate gradients. (The robust background, the L1 form, is `robust.rs`.)

use super::samples::{samples2, samples3};
use ndarray::{Array2, Array3};
use rayon::prelude::*;
use std::borrow::Cow;

/// Pixels of a row that the S-step's sums take over every frame in turn
/// ([`BackgroundSums::gather`]): their sums stay in the L1 cache meanwhile.
const CHUNK: usize = 256;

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
    /// The data term Σ_k ‖I_k − α_k C_k − (1 − α_k) S‖² at the S the step leaves (its
    /// f32 values), from the step's own sums: with t = I − αC it is Σ t² − 2⟨S, r⟩ +
    /// ⟨w, S²⟩ (docs/math.md §1, step 4), so E after the step needs no pass over the
    /// frames. It equals the residuals' direct sum up to f64 round-off.
    pub data: f64,
}

/// The S-step's sums over the frames at one α and C (docs/math.md §1, step 4):
/// `w_i = Σ_k (1 − α_ik)²`, `r_ij = Σ_k (1 − α_ik)(I_ijk − α_ik C_jk)` and, per row,
/// Σ_k Σ_j t² with t = I − αC. They do not depend on S, so the α-step's E can form them
/// ([`BackgroundSums::data_at`] gives the data term at the S it leaves) and the S-step that
/// follows solve from them, both with one pass over the frames.
pub(super) struct BackgroundSums {
    width: usize,
    /// w_i.
    weight: Vec<f64>,
    /// r_ij in rows of the three channels one after another ([`Rows3`]).
    rhs: Vec<f64>,
    /// Σ_k Σ_j t² per row.
    t_sq: Vec<f64>,
}

impl BackgroundSums {
    /// The sums over `frames` at `alpha` and `colors`, rows in parallel, each pixel adding
    /// its frames in order in f64.
    pub(super) fn gather(
        frames: &[Array3<f32>],
        alpha: &[Array2<f32>],
        colors: &[[f32; 3]],
    ) -> BackgroundSums {
        let (h, w) = match frames.first() {
            Some(f) => (f.dim().0, f.dim().1),
            None => (0, 0),
        };
        let n = w * h;
        let imgs: Vec<Cow<[f32]>> = frames.iter().map(samples3).collect();
        let alphas: Vec<Cow<[f32]>> = alpha.iter().map(samples2).collect();
        let mut weight = vec![0.0f64; n];
        let mut rhs = vec![0.0f64; 3 * n];
        // Summed per pixel first, so that the sum vectorises.
        let mut t_sq = vec![0.0f64; h];
        // An empty frame has nothing to sum (and rows of width 0 cannot be chunked).
        if n > 0 {
            weight
                .par_chunks_mut(w)
                .zip(rhs.par_chunks_mut(3 * w))
                .zip(t_sq.par_iter_mut())
                .enumerate()
                .for_each_init(
                    || (vec![0.0f32; 3 * w], vec![0.0f64; w]),
                    |(planar, tt), (y, ((wrow, q), t_row))| {
                        tt.iter_mut().for_each(|v| *v = 0.0);
                        let (q0, rest) = q.split_at_mut(w);
                        let (q1, q2) = rest.split_at_mut(w);
                        let (p0, rest) = planar.split_at_mut(w);
                        let (p1, p2) = rest.split_at_mut(w);
                        // The row in chunks whose sums stay in the L1 cache while every
                        // frame adds to them (each pixel still adds its frames in order).
                        for x0 in (0..w).step_by(CHUNK) {
                            let x1 = (x0 + CHUNK).min(w);
                            let n = x1 - x0;
                            let (wr, tc) = (&mut wrow[x0..x1], &mut tt[x0..x1]);
                            let (q0, q1, q2) = (&mut q0[x0..x1], &mut q1[x0..x1], &mut q2[x0..x1]);
                            let (p0, p1, p2) = (&mut p0[..n], &mut p1[..n], &mut p2[..n]);
                            for (k, img) in imgs.iter().enumerate() {
                                let c = colors[k].map(f64::from);
                                let (i0, i1) = (y * w + x0, y * w + x1);
                                let arow = &alphas[k][i0..i1];
                                // The chunk's samples one channel after another first, so
                                // that the sums below run over plain slices and vectorise
                                // (the same operations, in the same order, on every pixel).
                                let irow = img[3 * i0..3 * i1].as_chunks::<3>().0;
                                for (x, px) in irow.iter().enumerate() {
                                    p0[x] = px[0];
                                    p1[x] = px[1];
                                    p2[x] = px[2];
                                }
                                for x in 0..n {
                                    let a = arow[x] as f64;
                                    let om = 1.0 - a;
                                    let t = [
                                        p0[x] as f64 - a * c[0],
                                        p1[x] as f64 - a * c[1],
                                        p2[x] as f64 - a * c[2],
                                    ];
                                    wr[x] += om * om;
                                    q0[x] += om * t[0];
                                    q1[x] += om * t[1];
                                    q2[x] += om * t[2];
                                    tc[x] += t[0] * t[0] + t[1] * t[1] + t[2] * t[2];
                                }
                            }
                        }
                        *t_row = tt.iter().sum();
                    },
                );
        }
        BackgroundSums {
            width: w,
            weight,
            rhs,
            t_sq,
        }
    }

    /// The data term Σ_k ‖I_k − α_k C_k − (1 − α_k) S‖² at `background` (its f32 values)
    /// from the sums: Σ t² − 2⟨S, r⟩ + ⟨w, S²⟩ (docs/math.md §1, step 4), row by row, the
    /// rows then added in order. It equals the residuals' direct sum up to f64 round-off.
    pub(super) fn data_at(&self, background: &Array3<f32>) -> f64 {
        let w = self.width;
        if w == 0 {
            return self.t_sq.iter().sum();
        }
        let s = samples3(background);
        assert_eq!(
            s.len(),
            3 * self.weight.len(),
            "the sums' frame size is S's"
        );
        let rows: Vec<f64> = s
            .par_chunks(3 * w)
            .zip(self.weight.par_chunks(w))
            .zip(self.rhs.par_chunks(3 * w))
            .zip(self.t_sq.par_iter())
            .map(|(((sr, wr), q), &t)| {
                let mut acc = 0.0f64;
                for (x, px) in sr.as_chunks::<3>().0.iter().enumerate() {
                    for (j, &v) in px.iter().enumerate() {
                        let v = v as f64;
                        acc += v * (wr[x] * v - 2.0 * q[j * w + x]);
                    }
                }
                t + acc
            })
            .collect();
        rows.iter().sum()
    }
}

/// The S-step (docs/math.md §1, step 4): per channel `(diag(w) + λL) S_j = r_j` with the
/// sums of `BackgroundSums`, by Jacobi-preconditioned CG warm-started from `background`.
pub fn background_step_with(
    frames: &[Array3<f32>],
    alpha: &[Array2<f32>],
    colors: &[[f32; 3]],
    background: &mut Array3<f32>,
    system: &BackgroundSystem,
) -> BackgroundStats {
    background_step_from(
        &BackgroundSums::gather(frames, alpha, colors),
        background,
        system,
    )
}

/// [`background_step_with`] from sums already formed at the state's α and C.
///
/// The system is strongly diagonal (w_i is about the frame count, λL's diagonal at most
/// 4λ), so CG settles in one or two iterations and the pass that forms w and r over every
/// frame is most of the step's time. The three channels' solves run side by side
/// ([`screened_poisson_cg3`]).
pub(super) fn background_step_from(
    sums: &BackgroundSums,
    background: &mut Array3<f32>,
    system: &BackgroundSystem,
) -> BackgroundStats {
    let (h, w, _) = background.dim();
    let n = w * h;
    if n == 0 {
        return BackgroundStats::default();
    }
    assert_eq!(
        sums.weight.len(),
        n,
        "the sums' frame size is the background's"
    );
    let (weight, rhs) = (&sums.weight, &sums.rhs);
    let inv_diag = jacobi(weight, w, h, system.lambda);
    if background.as_slice().is_none() {
        *background = background.as_standard_layout().to_owned();
    }
    let dst = background.as_slice_mut().expect("standard layout");
    // The warm start, in the same rows of three channels.
    let mut x = vec![0.0f64; 3 * n];
    x.par_chunks_mut(3 * w)
        .zip(dst.par_chunks(3 * w))
        .for_each(|(xr, sr)| {
            for (xx, s) in sr.as_chunks::<3>().0.iter().enumerate() {
                for j in 0..3 {
                    xr[j * w + xx] = s[j] as f64;
                }
            }
        });
    let solved = screened_poisson_cg3(
        &Rows3 {
            weight,
            inv_diag: &inv_diag,
            w,
            h,
            lambda: system.lambda,
        },
        rhs,
        &mut x,
        system.max_iterations,
        system.tolerance,
    );
    dst.par_chunks_mut(3 * w)
        .zip(x.par_chunks(3 * w))
        .for_each(|(sr, xr)| {
            for (xx, s) in sr.as_chunks_mut::<3>().0.iter_mut().enumerate() {
                for j in 0..3 {
                    s[j] = xr[j * w + xx] as f32;
                }
            }
        });
    let mut stats = BackgroundStats {
        data: sums.data_at(background),
        ..BackgroundStats::default()
    };
    for (it, res) in solved {
        stats.iterations = stats.iterations.max(it);
        stats.relative_residual = stats.relative_residual.max(res);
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

/// The S-step's operator `diag(w) + λL` (L the 4-neighbour Neumann graph Laplacian) and
/// its Jacobi preconditioner, on vectors of three channels laid out by rows: row y of
/// channel j is `v[(3y + j)w .. (3y + j + 1)w]`, so one chunk of 3w holds a row of every
/// channel and a row-parallel pass serves all three.
struct Rows3<'a> {
    weight: &'a [f64],
    inv_diag: &'a [f64],
    w: usize,
    h: usize,
    lambda: f64,
}

impl Rows3<'_> {
    /// Row y of channel j of `(diag(w) + λL) v`, into `out` (w values). Interior pixels
    /// take the branch-free five-point form (so the loop vectorises); the first and last
    /// column and row count only the neighbours they have.
    fn apply_row(&self, v: &[f64], y: usize, j: usize, out: &mut [f64]) {
        let (w, h, lambda) = (self.w, self.h, self.lambda);
        let row = |y: usize| &v[(3 * y + j) * w..(3 * y + j + 1) * w];
        let cur = row(y);
        let wt = &self.weight[y * w..(y + 1) * w];
        let up = (y > 0).then(|| row(y - 1));
        let down = (y + 1 < h).then(|| row(y + 1));
        let edge = |xx: usize| {
            let xi = cur[xx];
            let mut lap = 0.0;
            if xx > 0 {
                lap += xi - cur[xx - 1];
            }
            if xx + 1 < w {
                lap += xi - cur[xx + 1];
            }
            if let Some(u) = up {
                lap += xi - u[xx];
            }
            if let Some(d) = down {
                lap += xi - d[xx];
            }
            wt[xx] * xi + lambda * lap
        };
        let (Some(up), Some(down), true) = (up, down, w >= 3) else {
            for (xx, o) in out.iter_mut().enumerate() {
                *o = edge(xx);
            }
            return;
        };
        for xx in 1..w - 1 {
            let xi = cur[xx];
            // The same additions, in the same order, as `edge` on an interior pixel.
            let lap = (xi - cur[xx - 1]) + (xi - cur[xx + 1]) + (xi - up[xx]) + (xi - down[xx]);
            out[xx] = wt[xx] * xi + lambda * lap;
        }
        out[0] = edge(0);
        out[w - 1] = edge(w - 1);
    }

    /// Row y of the preconditioner.
    fn inv_row(&self, y: usize) -> &[f64] {
        &self.inv_diag[y * self.w..(y + 1) * self.w]
    }
}

/// Sums of per-row values in row order, per channel: each row's share comes from [`dot`]
/// (four lanes), so the total is the same on any thread count.
fn row_sums(rows: impl IntoIterator<Item = [f64; 3]>) -> [f64; 3] {
    let mut t = [0.0f64; 3];
    for r in rows {
        for j in 0..3 {
            t[j] += r[j];
        }
    }
    t
}

/// Jacobi-preconditioned CG on each channel's screened Poisson system, the three run side
/// by side: `x` holds the warm start and ends at the solution, both laid out as [`Rows3`],
/// as is `b`. Per channel this is textbook preconditioned CG (z = M⁻¹r is never stored:
/// r·z and p = z + βp read M⁻¹ directly), stopping at ‖r‖ ≤ tol·‖b‖, after `max_iter`
/// iterations, or where pᵀAp is not positive; each pass over the pixels (apply A, update
/// x and r, update p) runs rows in parallel for every channel still iterating. Returns
/// each channel's (iterations, relative residual).
fn screened_poisson_cg3(
    op: &Rows3,
    b: &[f64],
    x: &mut [f64],
    max_iter: u32,
    tol: f64,
) -> [(u32, f64); 3] {
    let w = op.w;
    let n3 = b.len();
    let mut r = vec![0.0f64; n3];
    let mut p = vec![0.0f64; n3];
    let mut ap = vec![0.0f64; n3];
    // r = b − Ax, p = M⁻¹r, and per row b·b, r·r and r·p.
    let init: Vec<[[f64; 3]; 3]> = r
        .par_chunks_mut(3 * w)
        .zip(p.par_chunks_mut(3 * w))
        .zip(ap.par_chunks_mut(3 * w))
        .enumerate()
        .map(|(y, ((rr, pr), ar))| {
            let inv = op.inv_row(y);
            let mut sums = [[0.0f64; 3]; 3];
            for j in 0..3 {
                let seg = j * w..(j + 1) * w;
                let out = &mut ar[seg.clone()];
                op.apply_row(x, y, j, out);
                let bj = &b[(3 * y + j) * w..(3 * y + j + 1) * w];
                let (rj, pj) = (&mut rr[seg.clone()], &mut pr[seg]);
                for i in 0..w {
                    rj[i] = bj[i] - out[i];
                    pj[i] = rj[i] * inv[i];
                }
                sums[0][j] = dot(bj, bj);
                sums[1][j] = dot(rj, rj);
                sums[2][j] = dot(rj, pj);
            }
            sums
        })
        .collect();
    let part = |k: usize| row_sums(init.iter().map(|s| s[k]));
    let (bb, rr0, rz0) = (part(0), part(1), part(2));
    let bnorm = bb.map(|v| v.sqrt().max(1e-300));
    let mut rnorm = rr0.map(f64::sqrt);
    let mut rz = rz0;
    let mut iterations = [0u32; 3];
    // Channels still iterating.
    let mut active: [bool; 3] = std::array::from_fn(|j| rnorm[j] > tol * bnorm[j]);
    while active.iter().any(|&a| a) {
        let on: Vec<usize> = (0..3)
            .filter(|&j| active[j] && iterations[j] < max_iter)
            .collect();
        for (j, a) in active.iter_mut().enumerate() {
            *a = on.contains(&j);
        }
        if on.is_empty() {
            break;
        }
        // Ap and p·Ap.
        let pap_rows: Vec<[f64; 3]> = ap
            .par_chunks_mut(3 * w)
            .enumerate()
            .map(|(y, ar)| {
                let mut s = [0.0f64; 3];
                for &j in &on {
                    let out = &mut ar[j * w..(j + 1) * w];
                    op.apply_row(&p, y, j, out);
                    s[j] = dot(&p[(3 * y + j) * w..(3 * y + j + 1) * w], out);
                }
                s
            })
            .collect();
        let pap = row_sums(pap_rows);
        let mut step = [0.0f64; 3];
        let mut stepping = Vec::with_capacity(3);
        for &j in &on {
            if pap[j].is_nan() || pap[j] <= 0.0 {
                active[j] = false;
            } else {
                step[j] = rz[j] / pap[j];
                stepping.push(j);
            }
        }
        if stepping.is_empty() {
            break;
        }
        // x += step·p, r −= step·Ap, and per row r·r and r·M⁻¹r.
        let sums: Vec<[[f64; 3]; 2]> = x
            .par_chunks_mut(3 * w)
            .zip(r.par_chunks_mut(3 * w))
            .zip(p.par_chunks(3 * w).zip(ap.par_chunks(3 * w)))
            .enumerate()
            .map(|(y, ((xr, rr), (pr, ar)))| {
                let inv = op.inv_row(y);
                let mut s = [[0.0f64; 3]; 2];
                for &j in &stepping {
                    let seg = j * w..(j + 1) * w;
                    let (xj, rj) = (&mut xr[seg.clone()], &mut rr[seg.clone()]);
                    let (pj, aj) = (&pr[seg.clone()], &ar[seg]);
                    let st = step[j];
                    for i in 0..w {
                        xj[i] += st * pj[i];
                        rj[i] -= st * aj[i];
                    }
                    s[0][j] = dot(rj, rj);
                    s[1][j] = dot3(rj, rj, inv);
                }
                s
            })
            .collect();
        let rr = row_sums(sums.iter().map(|s| s[0]));
        let rz_new = row_sums(sums.iter().map(|s| s[1]));
        let mut beta = [0.0f64; 3];
        let mut continuing = Vec::with_capacity(3);
        for &j in &stepping {
            iterations[j] += 1;
            rnorm[j] = rr[j].sqrt();
            if rnorm[j] <= tol * bnorm[j] {
                active[j] = false;
            } else {
                beta[j] = rz_new[j] / rz[j];
                rz[j] = rz_new[j];
                continuing.push(j);
            }
        }
        if continuing.is_empty() {
            break;
        }
        // p = M⁻¹r + βp.
        p.par_chunks_mut(3 * w)
            .zip(r.par_chunks(3 * w))
            .enumerate()
            .for_each(|(y, (pr, rr))| {
                let inv = op.inv_row(y);
                for &j in &continuing {
                    let seg = j * w..(j + 1) * w;
                    let (pj, rj) = (&mut pr[seg.clone()], &rr[seg]);
                    for i in 0..w {
                        pj[i] = rj[i] * inv[i] + beta[j] * pj[i];
                    }
                }
            });
    }
    std::array::from_fn(|j| (iterations[j], rnorm[j] / bnorm[j]))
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

    /// The sums' data term at any S (not only the S-step's): Σ t² − 2⟨S, r⟩ + ⟨w, S²⟩
    /// against the residuals summed directly, on frames narrower and wider than a chunk,
    /// one of them of a width that leaves a partial chunk, and a background in a
    /// transposed (non-standard) layout.
    #[test]
    fn sums_give_the_data_term_at_any_background() {
        let val = |seed: usize, i: usize| ((i * 7919 + seed * 104_729) % 1000) as f32 / 999.0;
        for (w, h, k) in [
            (1usize, 1usize, 1usize),
            (7, 5, 3),
            (CHUNK + 37, 3, 4),
            (2 * CHUNK, 2, 2),
        ] {
            let frames: Vec<Array3<f32>> = (0..k)
                .map(|f| {
                    Array3::from_shape_fn((h, w, 3), |(y, x, c)| val(f + 1, (y * w + x) * 3 + c))
                })
                .collect();
            let alpha: Vec<Array2<f32>> = (0..k)
                .map(|f| Array2::from_shape_fn((h, w), |(y, x)| val(f + 9, y * w + x)))
                .collect();
            let colors: Vec<[f32; 3]> = (0..k).map(|f| [0.9, 0.5 + 0.1 * f as f32, 1.2]).collect();
            let sums = BackgroundSums::gather(&frames, &alpha, &colors);
            let plain = Array3::from_shape_fn((h, w, 3), |(y, x, c)| val(77, (y * w + x) * 3 + c));
            let mut transposed = Array3::from_shape_fn((3, w, h), |(c, x, y)| plain[[y, x, c]]);
            transposed.swap_axes(0, 2);
            assert!(w * h == 1 || transposed.as_slice().is_none());
            for s in [&plain, &transposed] {
                let mut direct = 0.0f64;
                for f in 0..k {
                    for ((y, x, j), &v) in frames[f].indexed_iter() {
                        let a = alpha[f][[y, x]] as f64;
                        let r =
                            v as f64 - (1.0 - a) * s[[y, x, j]] as f64 - a * colors[f][j] as f64;
                        direct += r * r;
                    }
                }
                let got = sums.data_at(s);
                assert!(
                    (got - direct).abs() <= 1e-11 * direct.max(1.0),
                    "{w}×{h}×{k}: {got} against {direct}"
                );
            }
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
