//! Projected successive over-relaxation (PSOR) on one frame's α problem (docs/math.md §1,
//! step 2): the default [`AlphaSolver`]. Each coordinate update exactly or over-relaxedly
//! minimises the convex quadratic q along that coordinate and projects onto [0, 1], so q
//! never rises, and the fixed point satisfies the KKT conditions.

use super::problem::{AlphaProblem, AlphaSolver, AlphaWork, HELD_B};

/// PSOR with the solve's `alpha_sweeps`, `alpha_tolerance` and `alpha_relaxation`. Cost:
/// one pass over the frame per sweep (a 3×3 stencil per pixel); warm-started, a few sweeps
/// per α-step suffice (docs/accuracy.md, §2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Psor {
    /// Most sweeps.
    pub sweeps: u32,
    /// Stop when no α moved by more than this in a sweep.
    pub tolerance: f64,
    /// ω in (0, 2); 1 is projected Gauss–Seidel.
    pub relaxation: f64,
}

impl AlphaSolver for Psor {
    fn solve(&self, problem: &AlphaProblem, alpha: &mut [f32]) -> AlphaWork {
        let (iterations, change) =
            problem.solve_psor(alpha, self.sweeps, self.tolerance, self.relaxation);
        AlphaWork { iterations, change }
    }
}

impl AlphaProblem {
    /// Projected SOR sweeps on `alpha` (row-major, values in [0, 1] on entry), until no
    /// value moves by more than `tolerance` or after `max_sweeps`. Returns (sweeps done,
    /// largest change in the last sweep).
    ///
    /// GᵀG couples a pixel only with its 3×3 neighbourhood, so pixels of one colour
    /// `(x mod 2, y mod 2)` are independent: a sweep visits the four colours in turn
    /// (reversed on odd sweeps, a symmetric ordering), which removes the pixel-to-pixel
    /// dependency chain of lexicographic Gauss–Seidel. Every update is still an exact (or
    /// over-relaxed, ω < 2) coordinate minimisation projected onto [0, 1], so q never rises.
    ///
    /// The four colour passes run as one wavefront down the frame ([`Self::sweep`]), which
    /// updates every pixel from exactly the values the passes one after another would
    /// give it, in one pass over the memory instead of four.
    pub fn solve_psor(
        &self,
        alpha: &mut [f32],
        max_sweeps: u32,
        tolerance: f64,
        omega: f64,
    ) -> (u32, f64) {
        let mut last = 0.0f64;
        let mut done = 0;
        for sweep in 0..max_sweeps {
            let change = self.sweep(alpha, sweep % 2 == 1, omega);
            done = sweep + 1;
            last = change;
            if change <= tolerance {
                break;
            }
        }
        (done, last)
    }

    /// One sweep: the colours (0, 0), (1, 0), (0, 1), (1, 1) in turn, or in reverse when
    /// `reversed`; returns the largest change.
    ///
    /// A row's pixels depend only on the rows above and below, so the passes of the row
    /// parity that goes first (even rows, or odd ones when reversed: both of their
    /// colours, in the sweep's order) and of the other parity interleave: a row of the
    /// second parity is updated as soon as the first-parity rows on either side of it are,
    /// and before the first-parity row below those (which reads it as the separate passes
    /// would: not yet updated in this sweep).
    fn sweep(&self, alpha: &mut [f32], reversed: bool, omega: f64) -> f64 {
        let h = self.height;
        let (first, xs) = if reversed { (1, [1, 0]) } else { (0, [0, 1]) };
        let consts = self.row_constants(omega);
        let mut change = 0.0f64;
        let mut row = |alpha: &mut [f32], y: usize| {
            for cx in xs {
                change = change.max(self.sweep_row(alpha, cx, y, omega, &consts));
            }
        };
        for q in (first..h).step_by(2) {
            row(alpha, q);
            if q >= 1 {
                row(alpha, q - 1);
            }
        }
        // The last row of the second parity, when no first-parity row follows it.
        if h >= 1 && (h - 1) % 2 != first {
            row(alpha, h - 1);
        }
        change
    }

    /// μ·stencil in f32 for the interior kernel (row-major over the 3×3 neighbourhood),
    /// ω in f32, and whether the AVX2 kernel may run.
    fn row_constants(&self, omega: f64) -> RowConstants {
        let st = self.op.stencil;
        let mut sf = [0.0f32; 9];
        for (n, v) in sf.iter_mut().enumerate() {
            *v = (self.mu * st[n / 3][n % 3]) as f32;
        }
        RowConstants {
            sf,
            omega: omega as f32,
            simd: simd_enabled(),
            held: self.held.is_some(),
        }
    }

    /// One projected over-relaxed update of the pixels of row y with x ≡ cx (mod 2).
    fn sweep_row(
        &self,
        alpha: &mut [f32],
        cx: usize,
        y: usize,
        omega: f64,
        k: &RowConstants,
    ) -> f64 {
        let (w, h) = (self.width, self.height);
        let (wi, hi) = (w as isize, h as isize);
        let mu = self.mu;
        let mut change = 0.0f64;
        let border = |alpha: &mut [f32], x: usize, y: usize| -> f64 {
            let i = y * w + x;
            let (dg, off) = self.op.border_row(alpha, x as isize, y as isize, wi, hi);
            let d = self.diag[i] as f64 + mu * dg;
            if d.is_nan() || d <= 0.0 {
                return 0.0;
            }
            let old = alpha[i] as f64;
            let star = (self.b[i] as f64 - mu * off) / d;
            alpha[i] = (old + omega * (star - old)).clamp(0.0, 1.0) as f32;
            (alpha[i] as f64 - old).abs()
        };
        if y == 0 || y + 1 >= h || w < 3 {
            for x in (cx..w).step_by(2) {
                change = change.max(border(alpha, x, y));
            }
            return change;
        }
        {
            let (before, rest) = alpha.split_at_mut(y * w);
            let (cur, after) = rest.split_at_mut(w);
            let prev = &before[(y - 1) * w..];
            let next = &after[..w];
            let diag = &self.diag[y * w..(y + 1) * w];
            let b = &self.b[y * w..(y + 1) * w];
            let row = InteriorRow {
                prev,
                cur,
                next,
                diag,
                b,
                sf: k.sf,
                omega: k.omega,
                skip_held: k.held,
            };
            let row_change = row.update(if cx == 1 { 1 } else { 2 }, k.simd);
            change = change.max(row_change as f64);
        }
        if cx == 0 {
            change = change.max(border(alpha, 0, y));
        }
        if (w - 1) % 2 == cx {
            change = change.max(border(alpha, w - 1, y));
        }
        change
    }
}

/// What every row of a sweep shares ([`AlphaProblem::row_constants`]).
struct RowConstants {
    sf: [f32; 9],
    omega: f32,
    simd: bool,
    /// Whether the problem holds α at 0 somewhere ([`AlphaProblem::restrict_to`]).
    held: bool,
}

/// One interior row of a PSOR colour pass (`y` neither the first nor the last row): the
/// pixels x = x0, x0 + 2, … with x + 1 < w, each updated from its 3×3 neighbourhood, none of
/// which is of its own colour, so the updates are independent and may run side by side.
struct InteriorRow<'a> {
    prev: &'a [f32],
    cur: &'a mut [f32],
    next: &'a [f32],
    diag: &'a [f32],
    b: &'a [f32],
    /// μ·stencil, row-major over the 3×3 neighbourhood.
    sf: [f32; 9],
    omega: f32,
    /// Pass over the vector blocks whose eight pixels are all held at 0 (b = [`HELD_B`],
    /// α = 0): their update would store 0 again and change nothing, bit for bit.
    skip_held: bool,
}

/// Whether the AVX2 path of [`InteriorRow::update`] may run on this processor.
fn simd_enabled() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

impl InteriorRow<'_> {
    /// Updates the row from `x0` (with eight pixels at a time where `simd` allows) and
    /// returns the largest change. Both paths do the same f32 operations in the same order
    /// on each pixel, so they give the same bits (tested).
    fn update(mut self, x0: usize, simd: bool) -> f32 {
        let mut x = x0;
        let mut change = 0.0f32;
        #[cfg(target_arch = "x86_64")]
        if simd {
            // SAFETY: `simd` is only true where AVX2 was detected (simd_enabled).
            let (next_x, c) = unsafe { self.update_avx2(x0) };
            x = next_x;
            change = c;
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = simd;
        let w = self.cur.len();
        let sf = self.sf;
        let centre = sf[4];
        while x + 1 < w {
            // docs/math.md §1, α normal equations: interior rows of GᵀG are the constant
            // 3×3 stencil (f32 here: each update is a coordinate step, so round-off only
            // perturbs it, and the f64 energy check guards E).
            let (p, c, n) = (self.prev, &self.cur, self.next);
            let off = sf[0] * p[x - 1]
                + sf[1] * p[x]
                + sf[2] * p[x + 1]
                + sf[3] * c[x - 1]
                + sf[5] * c[x + 1]
                + sf[6] * n[x - 1]
                + sf[7] * n[x]
                + sf[8] * n[x + 1];
            let old = c[x];
            let star = (self.b[x] - off) / (self.diag[x] + centre);
            let new = (old + self.omega * (star - old)).clamp(0.0, 1.0);
            self.cur[x] = new;
            change = change.max((new - old).abs());
            x += 2;
        }
        change
    }

    /// The AVX2 form of [`InteriorRow::update`]'s loop, eight pixels (sixteen columns) at a
    /// time while the block's last read stays inside the row; returns where the scalar loop
    /// takes over and the largest change so far.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn update_avx2(&mut self, x0: usize) -> (usize, f32) {
        use std::arch::x86_64::*;
        let w = self.cur.len();
        // The pixels x, x + 2, …, x + 14 of a slice, in the lane order
        // (x, x + 2, x + 8, x + 10 | x + 4, x + 6, x + 12, x + 14): two loads and one shuffle
        // within each 128-bit half. Every operand is loaded in this order, so each lane holds
        // one pixel's values throughout, and the store puts them back in place.
        // The caller keeps `start + 16 <= s.len()`: every slice here is one row (w long,
        // checked below) and a block at x reads from x − 1 to x + 16 < w. The check is
        // left to debug builds: in the loop its compare-and-branch per load cost more
        // than the loads.
        #[inline(always)]
        unsafe fn evens(s: &[f32], start: usize) -> __m256 {
            debug_assert!(start + 16 <= s.len());
            // SAFETY: the sixteen floats from `start` lie inside `s` (above).
            unsafe {
                let a = _mm256_loadu_ps(s.as_ptr().add(start));
                let b = _mm256_loadu_ps(s.as_ptr().add(start + 8));
                _mm256_shuffle_ps::<0b10_00_10_00>(a, b)
            }
        }
        assert!(
            [
                self.prev.len(),
                self.next.len(),
                self.diag.len(),
                self.b.len()
            ]
            .iter()
            .all(|&l| l == w),
            "PSOR rows of unequal lengths"
        );
        let sf = self.sf.map(|v| _mm256_set1_ps(v));
        let centre = sf[4];
        let omega = _mm256_set1_ps(self.omega);
        let (zero, one) = (_mm256_setzero_ps(), _mm256_set1_ps(1.0));
        let abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff));
        let held_b = _mm256_set1_ps(HELD_B);
        let mut change = zero;
        let mut x = x0;
        // This row's reads for the block at x: columns x − 1 ..= x + 16, as the odd
        // neighbours left and right and the sixteen columns the block stores back.
        // They are made before the previous block's store, which writes columns up to the
        // x − 1 read here (its value unchanged: an odd column): a load that overlapped that
        // store in part would wait for it to reach the cache.
        #[inline(always)]
        unsafe fn own_row(c: &[f32], x: usize) -> (__m256, __m256, __m256, __m256) {
            // SAFETY: as for `evens`: columns x − 1 ..= x + 16 lie inside the row.
            unsafe {
                let left = evens(c, x - 1);
                let right = evens(c, x + 1);
                let lo = _mm256_loadu_ps(c.as_ptr().add(x));
                let hi = _mm256_loadu_ps(c.as_ptr().add(x + 8));
                (left, right, lo, hi)
            }
        }
        // SAFETY: AVX2 is enabled here; the block at x reads columns x − 1 ..= x + 16 < w
        // of rows asserted w long above.
        let mut ahead = (x + 16 < w).then(|| unsafe { own_row(self.cur, x) });
        // The block reads columns x − 1 ..= x + 16.
        while let Some((cl, cr, lo, hi)) = ahead {
            // SAFETY: AVX2 is enabled here; every read and the two stores lie in columns
            // x − 1 ..= x + 16 < w of rows w long (asserted above).
            unsafe {
                let (p, n) = (self.prev, self.next);
                // The same sum, term by term, as the scalar loop.
                let mut off = _mm256_mul_ps(sf[0], evens(p, x - 1));
                off = _mm256_add_ps(off, _mm256_mul_ps(sf[1], evens(p, x)));
                off = _mm256_add_ps(off, _mm256_mul_ps(sf[2], evens(p, x + 1)));
                off = _mm256_add_ps(off, _mm256_mul_ps(sf[3], cl));
                off = _mm256_add_ps(off, _mm256_mul_ps(sf[5], cr));
                off = _mm256_add_ps(off, _mm256_mul_ps(sf[6], evens(n, x - 1)));
                off = _mm256_add_ps(off, _mm256_mul_ps(sf[7], evens(n, x)));
                off = _mm256_add_ps(off, _mm256_mul_ps(sf[8], evens(n, x + 1)));
                let old = _mm256_shuffle_ps::<0b10_00_10_00>(lo, hi);
                let bv = evens(self.b, x);
                if self.skip_held {
                    // b = HELD_B and α = 0 in every lane: star is hugely negative (the
                    // diagonal is positive and finite, the neighbours' sum bounded), so
                    // the update would clamp to the 0 already there, a change of 0.
                    let held = _mm256_and_ps(
                        _mm256_cmp_ps::<_CMP_EQ_OQ>(bv, held_b),
                        _mm256_cmp_ps::<_CMP_EQ_OQ>(old, zero),
                    );
                    if _mm256_movemask_ps(held) == 0xff {
                        let next = x + 16;
                        ahead = (next + 16 < w).then(|| own_row(self.cur, next));
                        x = next;
                        continue;
                    }
                }
                let star = _mm256_div_ps(
                    _mm256_sub_ps(bv, off),
                    _mm256_add_ps(evens(self.diag, x), centre),
                );
                let mut new = _mm256_add_ps(old, _mm256_mul_ps(omega, _mm256_sub_ps(star, old)));
                // f32::clamp(0, 1): below 0 → 0, above 1 → 1, NaN kept.
                new = _mm256_blendv_ps(new, zero, _mm256_cmp_ps::<_CMP_LT_OQ>(new, zero));
                new = _mm256_blendv_ps(new, one, _mm256_cmp_ps::<_CMP_GT_OQ>(new, one));
                // max(d, acc) returns acc where d is NaN, as f32::max ignores a NaN.
                let d = _mm256_and_ps(_mm256_sub_ps(new, old), abs_mask);
                change = _mm256_max_ps(d, change);
                let next = x + 16;
                ahead = (next + 16 < w).then(|| own_row(self.cur, next));
                // Back in place: the even columns from `new`, the odd ones as they were:
                // (n0, a1, n2, a3 | n4, a5, n6, a7) and (n8, b1, n10, b3 | n12, b5, n14, b7).
                let lo_odd = _mm256_shuffle_ps::<0b11_01_11_01>(lo, lo);
                let hi_odd = _mm256_shuffle_ps::<0b11_01_11_01>(hi, hi);
                let dst = self.cur.as_mut_ptr().add(x);
                _mm256_storeu_ps(dst, _mm256_unpacklo_ps(new, lo_odd));
                _mm256_storeu_ps(dst.add(8), _mm256_unpackhi_ps(new, hi_odd));
                x = next;
            }
        }
        let mut lanes = [0.0f32; 8];
        // SAFETY: an unaligned store into a local array of eight floats.
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), change) };
        (x, lanes.iter().fold(0.0f32, |m, &v| m.max(v)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The wavefront sweep gives the bits of the four colour passes run one after another
    /// (the order the sweep stands for), on odd and even sizes, forwards and reversed.
    #[test]
    fn wavefront_matches_colour_passes() {
        let val = |seed: usize, i: usize| ((i * 7919 + seed * 104_729) % 1000) as f32 / 997.0;
        for (w, h) in [(37, 29), (40, 30), (5, 2), (3, 1), (1, 4), (64, 3)] {
            let n = w * h;
            let p = AlphaProblem {
                width: w,
                height: h,
                diag: std::sync::Arc::new((0..n).map(|i| 0.01 + val(5, i) * 0.3).collect()),
                b: (0..n).map(|i| val(6, i) * 0.4 - 0.1).collect(),
                mu: 0.25,
                op: super::super::operator::DirectionalDifference::new([-0.2, 0.98]),
                held: None,
            };
            let start: Vec<f32> = (0..n).map(|i| val(7, i)).collect();
            let omega = 1.5;
            let k = p.row_constants(omega);
            for reversed in [false, true] {
                let mut want = start.clone();
                let order = [(0, 0), (1, 0), (0, 1), (1, 1)];
                let mut c_want = 0.0f64;
                for m in 0..4 {
                    let (cx, cy) = if reversed { order[3 - m] } else { order[m] };
                    for y in (cy..h).step_by(2) {
                        c_want = c_want.max(p.sweep_row(&mut want, cx, y, omega, &k));
                    }
                }
                let mut got = start.clone();
                let c_got = p.sweep(&mut got, reversed, omega);
                assert_eq!(c_got.to_bits(), c_want.to_bits(), "{w}×{h}");
                for (g, x) in got.iter().zip(&want) {
                    assert_eq!(g.to_bits(), x.to_bits(), "{w}×{h}");
                }
            }
        }
    }

    /// The AVX2 row update gives the scalar loop's bits (values, changes), on rows long
    /// enough for several vector blocks and a scalar tail, from both colours' starts.
    #[test]
    fn simd_row_matches_scalar_bit_for_bit() {
        if !simd_enabled() {
            return;
        }
        // Widths where the block loop ends one, two and a few columns short of the row,
        // so the loads made ahead of each store meet every way a row can end.
        // Held pixels too: a run long enough to hold whole blocks, and lone ones, which
        // the AVX2 path passes over where a whole block is held.
        for w in [17, 18, 33, 34, 35, 77, 80] {
            row_matches(w, false);
            row_matches(w, true);
        }
    }

    fn row_matches(w: usize, with_held: bool) {
        let val = |seed: usize, i: usize| ((i * 7919 + seed * 104_729) % 1000) as f32 / 997.0;
        let rows: Vec<Vec<f32>> = (0..3)
            .map(|r| (0..w).map(|i| val(r, i)).collect())
            .collect();
        let diag: Vec<f32> = (0..w).map(|i| 0.01 + val(5, i) * 0.3).collect();
        let held = |i: usize| with_held && ((3..3 + 40).contains(&i) || i.is_multiple_of(9));
        let b: Vec<f32> = (0..w)
            .map(|i| {
                if held(i) {
                    HELD_B
                } else {
                    val(6, i) * 0.4 - 0.1
                }
            })
            .collect();
        let mut rows = rows;
        for (i, v) in rows[1].iter_mut().enumerate() {
            if held(i) {
                *v = 0.0;
            }
        }
        let op = super::super::operator::DirectionalDifference::new([-0.2, 0.98]);
        let mut sf = [0.0f32; 9];
        for (n, v) in sf.iter_mut().enumerate() {
            *v = (0.25 * op.stencil[n / 3][n % 3]) as f32;
        }
        for x0 in [1, 2] {
            let run = |simd: bool| {
                let mut cur = rows[1].clone();
                let change = InteriorRow {
                    prev: &rows[0],
                    cur: &mut cur,
                    next: &rows[2],
                    diag: &diag,
                    b: &b,
                    sf,
                    omega: 1.5,
                    skip_held: with_held,
                }
                .update(x0, simd);
                (cur, change)
            };
            let (want, c_want) = run(false);
            let (got, c_got) = run(true);
            assert_eq!(c_got.to_bits(), c_want.to_bits());
            for (i, (g, e)) in got.iter().zip(&want).enumerate() {
                assert_eq!(g.to_bits(), e.to_bits(), "width {w}, start {x0}, x {i}");
                if held(i) {
                    assert_eq!(*e, 0.0, "a held pixel left 0");
                }
            }
            assert!(c_want > 0.0);
        }
    }
}
