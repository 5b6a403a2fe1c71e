//! The directional difference G = D·∇ of the α-smoothness term μ Σ_k ‖D_k·∇α_k‖²
//! (docs/math.md §1, eq. 1), and its normal operator GᵀG.
//!
//! D·∇α uses bilinear taps: `(Gα)_r = α(r + D) − α(r)`, with α(r + D) interpolated
//! bilinearly from the four pixels around `r + D` (|dx|, |dy| ≤ 1). A row r of G exists
//! only where every tap with non-zero weight lies inside the image. For vertical D this is
//! the plain forward difference `α(x, y + 1) − α(x, y)`.

/// The directional difference G = D·∇ with bilinear taps (module docs).
#[derive(Clone, Copy, Debug)]
pub struct DirectionalDifference {
    /// (dx, dy, weight) of each tap; taps with zero weight are left out.
    taps: [(isize, isize, f64); 4],
    count: usize,
    /// GᵀG's interior stencil, indexed [oy + 1][ox + 1].
    pub(super) stencil: [[f64; 3]; 3],
}

impl DirectionalDifference {
    /// G for the unit direction of fall `d = (dx, dy)` in pixel coordinates.
    pub fn new(d: [f64; 2]) -> DirectionalDifference {
        let (ax, ay) = (d[0].abs().min(1.0), d[1].abs().min(1.0));
        let sx = if d[0] < 0.0 { -1 } else { 1 };
        let sy = if d[1] < 0.0 { -1 } else { 1 };
        let all = [
            (0, 0, (1.0 - ax) * (1.0 - ay) - 1.0),
            (sx, 0, ax * (1.0 - ay)),
            (0, sy, (1.0 - ax) * ay),
            (sx, sy, ax * ay),
        ];
        let mut taps = [(0, 0, 0.0); 4];
        let mut count = 0;
        for (i, t) in all.iter().enumerate() {
            if i == 0 || t.2.abs() > 1e-12 {
                taps[count] = *t;
                count += 1;
            }
        }
        let mut stencil = [[0.0; 3]; 3];
        for p in &taps[..count] {
            for q in &taps[..count] {
                let (ox, oy) = (q.0 - p.0, q.1 - p.1);
                stencil[(oy + 1) as usize][(ox + 1) as usize] += p.2 * q.2;
            }
        }
        DirectionalDifference {
            taps,
            count,
            stencil,
        }
    }

    fn taps(&self) -> &[(isize, isize, f64)] {
        &self.taps[..self.count]
    }

    /// Whether G has a row at pixel (x, y) of a w × h image.
    fn has_row(&self, x: isize, y: isize, w: isize, h: isize) -> bool {
        self.taps().iter().all(|&(tx, ty, _)| {
            let (u, v) = (x + tx, y + ty);
            u >= 0 && v >= 0 && u < w && v < h
        })
    }

    /// The rectangle of pixels that have a row of G: x in `x0..x1`, y in `y0..y1`.
    fn row_range(&self, w: usize, h: usize) -> (usize, usize, usize, usize) {
        let (mut x0, mut x1, mut y0, mut y1) = (0isize, w as isize, 0isize, h as isize);
        for &(tx, ty, _) in self.taps() {
            x0 = x0.max(-tx);
            x1 = x1.min(w as isize - tx);
            y0 = y0.max(-ty);
            y1 = y1.min(h as isize - ty);
        }
        let c = |v: isize| v.max(0) as usize;
        (c(x0), c(x1).max(c(x0)), c(y0), c(y1).max(c(y0)))
    }

    /// ‖Gα‖² for one row-major w × h matte, in f64.
    pub fn norm_sq(&self, alpha: &[f32], w: usize, h: usize) -> f64 {
        let (x0, x1, y0, y1) = self.row_range(w, h);
        // Four taps always (unused ones weigh 0 at offset 0), so the inner loop is
        // branch-free; f32 products summed per row in f64.
        let mut off = [0isize; 4];
        let mut wt = [0.0f32; 4];
        for (n, &(tx, ty, c)) in self.taps().iter().enumerate() {
            off[n] = ty * w as isize + tx;
            wt[n] = c as f32;
        }
        // Each row's sum is one chain of f64 additions; ROWS rows' chains run side by side
        // (each in its own order, so its value is unchanged) and are added to the total in
        // row order. The squares themselves are formed first, a row at a time, in a loop
        // free of the chain (so it vectorises).
        const ROWS: usize = 4;
        let len = x1 - x0;
        if len == 0 || y1 <= y0 {
            return 0.0;
        }
        let mut sq = vec![0.0f64; ROWS * len];
        let mut acc = 0.0f64;
        let mut y = y0;
        while y < y1 {
            let rows = ROWS.min(y1 - y);
            for (r, out) in sq.chunks_exact_mut(len).take(rows).enumerate() {
                let base = ((y + r) * w) as isize;
                let row = |o: isize| {
                    let start = (base + o + x0 as isize) as usize;
                    &alpha[start..start + len]
                };
                let (r0, r1, r2, r3) = (row(off[0]), row(off[1]), row(off[2]), row(off[3]));
                for ((((o, &p0), &p1), &p2), &p3) in out.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3)
                {
                    let g = wt[0] * p0 + wt[1] * p1 + wt[2] * p2 + wt[3] * p3;
                    *o = (g * g) as f64;
                }
            }
            let mut racc = [0.0f64; ROWS];
            if rows == ROWS {
                let (s0, rest) = sq.split_at(len);
                let (s1, rest) = rest.split_at(len);
                let (s2, s3) = rest.split_at(len);
                for x in 0..len {
                    racc[0] += s0[x];
                    racc[1] += s1[x];
                    racc[2] += s2[x];
                    racc[3] += s3[x];
                }
            } else {
                for (r, a) in racc.iter_mut().enumerate().take(rows) {
                    for &v in &sq[r * len..(r + 1) * len] {
                        *a += v;
                    }
                }
            }
            for a in racc.iter().take(rows) {
                acc += a;
            }
            y += rows;
        }
        acc
    }

    /// Row i of GᵀG at a border pixel: (diagonal, Σ_{j≠i} (GᵀG)_ij α_j), with α read
    /// through `alpha`, which takes a pixel's row-major index (the matte may be stored
    /// otherwise: PSOR keeps each row's even columns before its odd ones).
    pub(super) fn border_row(
        &self,
        alpha: impl Fn(usize) -> f32,
        x: isize,
        y: isize,
        w: isize,
        h: isize,
    ) -> (f64, f64) {
        let mut diag = 0.0;
        let mut full = 0.0;
        for &(px, py, cp) in self.taps() {
            let (rx, ry) = (x - px, y - py);
            if !self.has_row(rx, ry, w, h) {
                continue;
            }
            diag += cp * cp;
            let g: f64 = self
                .taps()
                .iter()
                .map(|&(qx, qy, cq)| cq * alpha(((ry + qy) * w + rx + qx) as usize) as f64)
                .sum();
            full += cp * g;
        }
        let own = alpha((y * w + x) as usize) as f64;
        (diag, full - diag * own)
    }

    /// (GᵀG α) for a row-major matte, in f64 (used for gradients and checks).
    pub fn apply_normal(&self, alpha: &[f64], w: usize, h: usize, out: &mut [f64]) {
        let (wi, hi) = (w as isize, h as isize);
        out.iter_mut().for_each(|v| *v = 0.0);
        for y in 0..hi {
            for x in 0..wi {
                if !self.has_row(x, y, wi, hi) {
                    continue;
                }
                let g: f64 = self
                    .taps()
                    .iter()
                    .map(|&(tx, ty, c)| c * alpha[((y + ty) * wi + x + tx) as usize])
                    .sum();
                for &(tx, ty, c) in self.taps() {
                    out[((y + ty) * wi + x + tx) as usize] += c * g;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bake::direction::direction_vector;

    #[test]
    fn vertical_operator_is_forward_difference() {
        let g = DirectionalDifference::new([0.0, 1.0]);
        assert_eq!(g.taps().len(), 2);
        // GᵀG of a forward difference is the 1-D Laplacian [-1, 2, -1] along y.
        assert_eq!(g.stencil[1][1], 2.0);
        assert_eq!(g.stencil[0][1], -1.0);
        assert_eq!(g.stencil[2][1], -1.0);
        assert_eq!(g.stencil[1][0], 0.0);
        // 2 × 3 image, one column of values 0, 1: rows exist only for y = 0.
        let a = [0.0f32, 0.0, 0.0, 1.0, 1.0, 1.0];
        assert_eq!(g.norm_sq(&a, 3, 2), 3.0);
    }

    #[test]
    fn norm_sq_matches_row_by_row_definition() {
        let (w, h) = (7usize, 5usize);
        let a: Vec<f32> = (0..w * h).map(|i| ((i * 37) % 11) as f32 / 10.0).collect();
        for angle in [-70.0, -20.0, 0.0, 33.0, 90.0] {
            let g = DirectionalDifference::new(direction_vector(angle));
            let mut want = 0.0;
            for y in 0..h as isize {
                for x in 0..w as isize {
                    if g.has_row(x, y, w as isize, h as isize) {
                        let v: f64 = g
                            .taps()
                            .iter()
                            .map(|&(tx, ty, c)| {
                                c * a[((y + ty) * w as isize + x + tx) as usize] as f64
                            })
                            .sum();
                        want += v * v;
                    }
                }
            }
            // norm_sq forms each difference in f32 (the speed of the hot loop), so it agrees
            // with this f64 definition to f32 rounding, not to f64's.
            let got = g.norm_sq(&a, w, h);
            assert!(
                (got - want).abs() <= 1e-6 * want.max(1.0),
                "{angle}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn operator_annihilates_constants() {
        for angle in [-80.0, -30.0, 12.5, 45.0, 90.0] {
            let g = DirectionalDifference::new(direction_vector(angle));
            let s: f64 = g.stencil.iter().flatten().sum();
            assert!(s.abs() < 1e-12, "{angle}: {s}");
            assert!(g.norm_sq(&[0.7f32; 30], 6, 5) < 1e-10);
        }
    }
}
