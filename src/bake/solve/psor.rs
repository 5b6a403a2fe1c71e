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
    /// The four colour passes run as one wavefront down the frame (`Split::sweeps`), which
    /// updates every pixel from exactly the values the passes one after another would
    /// give it, in one pass over the memory instead of four. The sweeps work on a copy of
    /// α, b and the diagonal whose rows hold their even columns first and their odd ones
    /// after (`Split`): a colour's pixels and each of its neighbours then lie side by
    /// side, so eight pixels load as one vector instead of being gathered from sixteen
    /// columns. The updates are the same operations on the same values, so the same bits
    /// (tested against the row-major colour passes).
    pub fn solve_psor(
        &self,
        alpha: &mut [f32],
        max_sweeps: u32,
        tolerance: f64,
        omega: f64,
    ) -> (u32, f64) {
        let mut split = Split::new(self, alpha);
        let mut done = 0u32;
        let mut last = 0.0f64;
        while done < max_sweeps {
            let count = (max_sweeps - done).min(PIPELINE);
            // The batch's start, to go back to if it should have stopped part-way (the
            // first batch's is `alpha` itself).
            let start = (done > 0).then(|| split.alpha.clone());
            let changes = split.sweeps(self, done, count, omega);
            match changes.iter().position(|&c| c <= tolerance) {
                Some(s) if s + 1 < changes.len() => {
                    // One at a time, the sweeps would have stopped after sweep s: run the
                    // batch again from its start with s + 1 sweeps, which gives the same
                    // bits (each sweep's updates depend only on the sweeps before it).
                    split.alpha = match start {
                        Some(a) => a,
                        None => split_rows(&alpha[..split.alpha.len()], split.width),
                    };
                    let again = split.sweeps(self, done, s as u32 + 1, omega);
                    done += s as u32 + 1;
                    last = again[s];
                    break;
                }
                Some(s) => {
                    done += s as u32 + 1;
                    last = changes[s];
                    break;
                }
                None => {
                    done += count;
                    last = changes.last().copied().unwrap_or(0.0);
                }
            }
        }
        split.write_back(alpha);
        (done, last)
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
}

/// Most sweeps run as one pass down the frame ([`Split::sweeps`]).
const PIPELINE: u32 = 8;

/// Rows of its order by which each sweep of a pass trails the one before it. A sweep's
/// order visits row q within one place of position q, and a row update reads the rows
/// beside it, so 4 keeps every read on rows the sweep ahead has finished and the sweep
/// behind has not touched.
const LAG: usize = 4;

/// One frame's α, b and diagonal a_i + ε as PSOR sweeps them: row y at `y * width`, its
/// even columns x = 2j at j and its odd ones x = 2j + 1 at `evens + j`. The diagonal is
/// rearranged once for all the frames that share it.
struct Split<'a> {
    width: usize,
    height: usize,
    /// Even columns per row, ⌈w/2⌉.
    evens: usize,
    alpha: Vec<f32>,
    b: Vec<f32>,
    diag: &'a [f32],
}

/// Row-major rows of `w` values, each rearranged into its even columns and then its odd ones.
fn split_rows(values: &[f32], w: usize) -> Vec<f32> {
    let evens = w.div_ceil(2);
    let n = values.len();
    if n == 0 {
        return Vec::new();
    }
    assert_eq!(n % w, 0, "split_rows: not whole rows");
    // Written into the vector's spare capacity: zeroing it first would be a pass over
    // the frame's memory of its own.
    let mut out: Vec<f32> = Vec::with_capacity(n);
    let spare = &mut out.spare_capacity_mut()[..n];
    for (src, dst) in values.chunks_exact(w).zip(spare.chunks_exact_mut(w)) {
        let (e, o) = dst.split_at_mut(evens);
        for (pair, (e, o)) in src.chunks_exact(2).zip(e.iter_mut().zip(o.iter_mut())) {
            e.write(pair[0]);
            o.write(pair[1]);
        }
        if w % 2 == 1 {
            e[evens - 1].write(src[w - 1]);
        }
    }
    // SAFETY: the rows above wrote all n values (n is a multiple of w, asserted above):
    // ⌊w/2⌋ pairs per row, and the last even column where w is odd.
    unsafe { out.set_len(n) };
    out
}

impl<'a> Split<'a> {
    fn new(problem: &'a AlphaProblem, alpha: &[f32]) -> Split<'a> {
        let w = problem.width;
        let n = w * problem.height;
        Split {
            width: w,
            height: problem.height,
            evens: w.div_ceil(2),
            alpha: split_rows(&alpha[..n], w),
            b: split_rows(&problem.b[..n], w),
            diag: problem.diag.arranged(|d| split_rows(&d[..n], w)),
        }
    }

    /// Where pixel (x, y) is stored.
    #[inline]
    fn at(&self, x: usize, y: usize) -> usize {
        y * self.width
            + if x.is_multiple_of(2) {
                x / 2
            } else {
                self.evens + x / 2
            }
    }

    /// α back into row-major order.
    fn write_back(&self, alpha: &mut [f32]) {
        let (w, evens) = (self.width, self.evens);
        for (src, dst) in self.alpha.chunks_exact(w).zip(alpha.chunks_exact_mut(w)) {
            let (e, o) = src.split_at(evens);
            for (pair, (&e, &o)) in dst.chunks_exact_mut(2).zip(e.iter().zip(o)) {
                pair[0] = e;
                pair[1] = o;
            }
            if w % 2 == 1 {
                dst[w - 1] = e[evens - 1];
            }
        }
    }

    /// The order in which one sweep updates the rows (each row's two colours together), and
    /// the order of its column colours: the colours (0, 0), (1, 0), (0, 1), (1, 1) in turn,
    /// or in reverse when `reversed`.
    ///
    /// A row's pixels depend only on the rows above and below, so the passes of the row
    /// parity that goes first (even rows, or odd ones when reversed: both of their
    /// colours, in the sweep's order) and of the other parity interleave: a row of the
    /// second parity is updated as soon as the first-parity rows on either side of it are,
    /// and before the first-parity row below those (which reads it as the separate passes
    /// would: not yet updated in this sweep).
    fn row_order(h: usize, reversed: bool) -> (Vec<usize>, [usize; 2]) {
        let (first, xs) = if reversed { (1, [1, 0]) } else { (0, [0, 1]) };
        let mut rows = Vec::with_capacity(h);
        for q in (first..h).step_by(2) {
            rows.push(q);
            if q >= 1 {
                rows.push(q - 1);
            }
        }
        // The last row of the second parity, when no first-parity row follows it.
        if h >= 1 && (h - 1) % 2 != first {
            rows.push(h - 1);
        }
        (rows, xs)
    }

    /// Sweeps `first` .. `first + count` (odd ones reversed), as one pass down the frame:
    /// each sweep runs [`LAG`] rows of its order behind the one before it, so a band of
    /// rows is swept `count` times while it is in the cache, instead of the whole frame
    /// streaming through memory once per sweep. Every row update still reads its
    /// neighbours exactly as the sweeps one after another leave them: the sweep ahead
    /// has finished them, the sweep behind has not reached them. Returns each sweep's
    /// largest change.
    fn sweeps(&mut self, p: &AlphaProblem, first: u32, count: u32, omega: f64) -> Vec<f64> {
        let h = self.height;
        let consts = p.row_constants(omega);
        let orders = [Self::row_order(h, false), Self::row_order(h, true)];
        let count = count as usize;
        let mut change = vec![0.0f64; count];
        for t in 0..h + count.saturating_sub(1) * LAG {
            for (s, c) in change.iter_mut().enumerate() {
                let Some(i) = t.checked_sub(s * LAG) else {
                    break;
                };
                let (rows, xs) = &orders[(first as usize + s) % 2];
                let Some(&y) = rows.get(i) else {
                    continue;
                };
                for &cx in xs {
                    *c = c.max(self.sweep_row(p, cx, y, omega, &consts));
                }
            }
        }
        change
    }

    /// One projected over-relaxed update of the pixels of row y with x ≡ cx (mod 2).
    fn sweep_row(
        &mut self,
        p: &AlphaProblem,
        cx: usize,
        y: usize,
        omega: f64,
        k: &RowConstants,
    ) -> f64 {
        let (w, h) = (self.width, self.height);
        let (wi, hi) = (w as isize, h as isize);
        let mu = p.mu;
        let mut change = 0.0f64;
        let border = |s: &mut Split, x: usize, y: usize| -> f64 {
            let read = |i: usize| s.alpha[s.at(i % w, i / w)];
            let (dg, off) = p.op.border_row(read, x as isize, y as isize, wi, hi);
            let i = s.at(x, y);
            let d = s.diag[i] as f64 + mu * dg;
            if d.is_nan() || d <= 0.0 {
                return 0.0;
            }
            let old = s.alpha[i] as f64;
            let star = (s.b[i] as f64 - mu * off) / d;
            s.alpha[i] = (old + omega * (star - old)).clamp(0.0, 1.0) as f32;
            (s.alpha[i] as f64 - old).abs()
        };
        if y == 0 || y + 1 >= h || w < 3 {
            for x in (cx..w).step_by(2) {
                change = change.max(border(self, x, y));
            }
            return change;
        }
        {
            let evens = self.evens;
            // Where this colour's half of a row starts and how long it is, and the other's.
            let (own, other) = if cx == 0 { (0, evens) } else { (evens, 0) };
            let own_len = if cx == 0 { evens } else { w - evens };
            let other_len = w - own_len;
            let (before, rest) = self.alpha.split_at_mut(y * w);
            let (cur, after) = rest.split_at_mut(w);
            let prev = &before[(y - 1) * w..];
            let next = &after[..w];
            let (e, o) = cur.split_at_mut(evens);
            let (cur_own, cur_other) = if cx == 0 { (e, &*o) } else { (o, &*e) };
            let b = &self.b[y * w..(y + 1) * w];
            let diag = &self.diag[y * w..(y + 1) * w];
            let row = InteriorRow {
                prev_own: &prev[own..own + own_len],
                prev_other: &prev[other..other + other_len],
                cur: cur_own,
                cur_other,
                next_own: &next[own..own + own_len],
                next_other: &next[other..other + other_len],
                diag: &diag[own..own + own_len],
                b: &b[own..own + own_len],
                sf: k.sf,
                omega: k.omega,
                skip_held: k.held,
                cx,
            };
            // Interior pixels x = 2j + cx with 1 ≤ x ≤ w − 2.
            let (j0, j1) = (1 - cx, (w - 2 - cx) / 2 + 1);
            let row_change = row.update(j0, j1, k.simd);
            change = change.max(row_change as f64);
        }
        if cx == 0 {
            change = change.max(border(self, 0, y));
        }
        if (w - 1) % 2 == cx {
            change = change.max(border(self, w - 1, y));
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

/// One interior row of a PSOR colour pass (`y` neither the first nor the last row) in the
/// [`Split`] layout: pixel x = 2j + cx of the colour is `cur[j]`, its neighbours above and
/// below `prev_own[j]` and `next_own[j]`, and those left and right (of the other column
/// parity) `*_other[l]` and `*_other[l + 1]` with l = j + cx − 1. None of the neighbours is
/// of the pixel's own colour, so the updates are independent and may run side by side.
struct InteriorRow<'a> {
    prev_own: &'a [f32],
    prev_other: &'a [f32],
    cur: &'a mut [f32],
    cur_other: &'a [f32],
    next_own: &'a [f32],
    next_other: &'a [f32],
    diag: &'a [f32],
    b: &'a [f32],
    /// μ·stencil, row-major over the 3×3 neighbourhood.
    sf: [f32; 9],
    omega: f32,
    /// Pass over the vector blocks whose eight pixels are all held at 0 (b = [`HELD_B`],
    /// α = 0): their update would store 0 again and change nothing, bit for bit.
    skip_held: bool,
    /// The colour's column parity.
    cx: usize,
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
    /// Updates the pixels j0 ≤ j < j1 (eight at a time where `simd` allows) and returns the
    /// largest change. Both paths do the same f32 operations in the same order on each
    /// pixel, so they give the same bits (tested).
    fn update(mut self, j0: usize, j1: usize, simd: bool) -> f32 {
        let mut j = j0;
        let mut change = 0.0f32;
        #[cfg(target_arch = "x86_64")]
        if simd {
            // SAFETY: `simd` is only true where AVX2 was detected (simd_enabled).
            let (next_j, c) = unsafe { self.update_avx2(j0, j1) };
            j = next_j;
            change = c;
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = simd;
        let sf = self.sf;
        let centre = sf[4];
        while j < j1 {
            // docs/math.md §1, α normal equations: interior rows of GᵀG are the constant
            // 3×3 stencil (f32 here: each update is a coordinate step, so round-off only
            // perturbs it, and the f64 energy check guards E).
            let l = j + self.cx - 1;
            let (po, pt) = (self.prev_own, self.prev_other);
            let (no, nt) = (self.next_own, self.next_other);
            let ct = self.cur_other;
            let off = sf[0] * pt[l]
                + sf[1] * po[j]
                + sf[2] * pt[l + 1]
                + sf[3] * ct[l]
                + sf[5] * ct[l + 1]
                + sf[6] * nt[l]
                + sf[7] * no[j]
                + sf[8] * nt[l + 1];
            let old = self.cur[j];
            let star = (self.b[j] - off) / (self.diag[j] + centre);
            let new = (old + self.omega * (star - old)).clamp(0.0, 1.0);
            self.cur[j] = new;
            change = change.max((new - old).abs());
            j += 1;
        }
        change
    }

    /// The AVX2 form of [`InteriorRow::update`]'s loop, eight pixels at a time while the
    /// block lies inside j0..j1; returns where the scalar loop takes over and the largest
    /// change so far.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn update_avx2(&mut self, j0: usize, j1: usize) -> (usize, f32) {
        use std::arch::x86_64::*;
        // Pixel j1 − 1 of the colour is interior (x ≤ w − 2), so its right neighbour
        // l + 1 = j1 + cx − 1 is a column of the other parity: every read below is inside
        // its slice (asserted once here, not per load: in the loop a compare-and-branch
        // per load costs more than the loads).
        let n = j1;
        assert!(
            self.cur.len() >= n
                && self.prev_own.len() >= n
                && self.next_own.len() >= n
                && self.diag.len() >= n
                && self.b.len() >= n
                && [
                    self.prev_other.len(),
                    self.cur_other.len(),
                    self.next_other.len()
                ]
                .iter()
                .all(|&l| l >= n + self.cx),
            "PSOR rows of unequal lengths"
        );
        let sf = self.sf.map(|v| _mm256_set1_ps(v));
        let centre = sf[4];
        let omega = _mm256_set1_ps(self.omega);
        let (zero, one) = (_mm256_setzero_ps(), _mm256_set1_ps(1.0));
        let abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff));
        let held_b = _mm256_set1_ps(HELD_B);
        let mut change = zero;
        // Eight values of `s` from i (inlined into this AVX2 function: a closure would
        // be compiled without the feature, and called per load).
        #[inline(always)]
        unsafe fn ld(s: &[f32], i: usize) -> __m256 {
            debug_assert!(i + 8 <= s.len());
            // SAFETY: the caller keeps i + 8 within `s` (asserted above the loop).
            unsafe { _mm256_loadu_ps(s.as_ptr().add(i)) }
        }
        let mut j = j0;
        while j + 8 <= j1 {
            let l = j + self.cx - 1;
            // SAFETY: AVX2 is enabled here; the eight values from j (own slices) and from
            // l and l + 1 (other-parity slices) lie inside them (asserted above).
            unsafe {
                let (po, pt) = (self.prev_own, self.prev_other);
                let (no, nt) = (self.next_own, self.next_other);
                let ct = self.cur_other;
                // The same sum, term by term, as the scalar loop.
                let mut off = _mm256_mul_ps(sf[0], ld(pt, l));
                off = _mm256_add_ps(off, _mm256_mul_ps(sf[1], ld(po, j)));
                off = _mm256_add_ps(off, _mm256_mul_ps(sf[2], ld(pt, l + 1)));
                off = _mm256_add_ps(off, _mm256_mul_ps(sf[3], ld(ct, l)));
                off = _mm256_add_ps(off, _mm256_mul_ps(sf[5], ld(ct, l + 1)));
                off = _mm256_add_ps(off, _mm256_mul_ps(sf[6], ld(nt, l)));
                off = _mm256_add_ps(off, _mm256_mul_ps(sf[7], ld(no, j)));
                off = _mm256_add_ps(off, _mm256_mul_ps(sf[8], ld(nt, l + 1)));
                let old = ld(self.cur, j);
                let bv = ld(self.b, j);
                if self.skip_held {
                    // b = HELD_B and α = 0 in every lane: star is hugely negative (the
                    // diagonal is positive and finite, the neighbours' sum bounded), so
                    // the update would clamp to the 0 already there, a change of 0.
                    let held = _mm256_and_ps(
                        _mm256_cmp_ps::<_CMP_EQ_OQ>(bv, held_b),
                        _mm256_cmp_ps::<_CMP_EQ_OQ>(old, zero),
                    );
                    if _mm256_movemask_ps(held) == 0xff {
                        j += 8;
                        continue;
                    }
                }
                let star = _mm256_div_ps(
                    _mm256_sub_ps(bv, off),
                    _mm256_add_ps(ld(self.diag, j), centre),
                );
                let mut new = _mm256_add_ps(old, _mm256_mul_ps(omega, _mm256_sub_ps(star, old)));
                // f32::clamp(0, 1): below 0 → 0, above 1 → 1, NaN kept.
                new = _mm256_blendv_ps(new, zero, _mm256_cmp_ps::<_CMP_LT_OQ>(new, zero));
                new = _mm256_blendv_ps(new, one, _mm256_cmp_ps::<_CMP_GT_OQ>(new, one));
                // max(d, acc) returns acc where d is NaN, as f32::max ignores a NaN.
                let d = _mm256_and_ps(_mm256_sub_ps(new, old), abs_mask);
                change = _mm256_max_ps(d, change);
                _mm256_storeu_ps(self.cur.as_mut_ptr().add(j), new);
            }
            j += 8;
        }
        let mut lanes = [0.0f32; 8];
        // SAFETY: an unaligned store into a local array of eight floats.
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), change) };
        (j, lanes.iter().fold(0.0f32, |m, &v| m.max(v)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition the sweeps stand for, on the row-major matte: the four colour passes
    /// one after another, each pixel updated as docs/math.md §1's coordinate step (the
    /// interior stencil in f32 term by term, the border rows of GᵀG in f64).
    fn colour_passes(p: &AlphaProblem, alpha: &mut [f32], reversed: bool, omega: f64) -> f64 {
        let (w, h) = (p.width, p.height);
        let k = p.row_constants(omega);
        let order = [(0, 0), (1, 0), (0, 1), (1, 1)];
        let mut change = 0.0f64;
        for m in 0..4 {
            let (cx, cy) = if reversed { order[3 - m] } else { order[m] };
            for y in (cy..h).step_by(2) {
                for x in (cx..w).step_by(2) {
                    let i = y * w + x;
                    let interior = y > 0 && y + 1 < h && x > 0 && x + 1 < w;
                    let old = alpha[i];
                    let new = if interior {
                        let (sf, a) = (k.sf, &*alpha);
                        let off = sf[0] * a[i - w - 1]
                            + sf[1] * a[i - w]
                            + sf[2] * a[i - w + 1]
                            + sf[3] * a[i - 1]
                            + sf[5] * a[i + 1]
                            + sf[6] * a[i + w - 1]
                            + sf[7] * a[i + w]
                            + sf[8] * a[i + w + 1];
                        let star = (p.b[i] - off) / (p.diag[i] + sf[4]);
                        (old + k.omega * (star - old)).clamp(0.0, 1.0)
                    } else {
                        let (wi, hi) = (w as isize, h as isize);
                        let read = |j: usize| alpha[j];
                        let (dg, off) = p.op.border_row(read, x as isize, y as isize, wi, hi);
                        let d = p.diag[i] as f64 + p.mu * dg;
                        if d.is_nan() || d <= 0.0 {
                            continue;
                        }
                        let star = (p.b[i] as f64 - p.mu * off) / d;
                        let old = old as f64;
                        (old + omega * (star - old)).clamp(0.0, 1.0) as f32
                    };
                    alpha[i] = new;
                    // The interior's change is taken in f32, the border's in f64.
                    let moved = if interior {
                        (new - old).abs() as f64
                    } else {
                        (new as f64 - old as f64).abs()
                    };
                    change = change.max(moved);
                }
            }
        }
        change
    }

    fn problem(w: usize, h: usize, held: bool) -> AlphaProblem {
        let val = |seed: usize, i: usize| ((i * 7919 + seed * 104_729) % 1000) as f32 / 997.0;
        let n = w * h;
        let mut p = AlphaProblem {
            width: w,
            height: h,
            diag: std::sync::Arc::new(super::super::problem::Diagonal::new(
                (0..n).map(|i| 0.01 + val(5, i) * 0.3).collect(),
            )),
            b: (0..n).map(|i| val(6, i) * 0.4 - 0.1).collect(),
            mu: 0.25,
            op: super::super::operator::DirectionalDifference::new([-0.2, 0.98]),
            held: None,
        };
        if held {
            // A run long enough to hold whole vector blocks, and lone pixels, which the
            // AVX2 path passes over only where a whole block is held.
            let support: Vec<bool> = (0..n)
                .map(|i| !((3 * w / 2..3 * w / 2 + 40).contains(&i) || i.is_multiple_of(9)))
                .collect();
            p.restrict_to(&support);
        }
        p
    }

    /// The wavefront sweeps over the split rows give the bits of the four colour passes run
    /// one after another on the row-major matte, on odd and even sizes (rows shorter and
    /// longer than a vector block, ending every way a block can), forwards and reversed,
    /// with and without held pixels, with the AVX2 kernel where the processor has it.
    #[test]
    fn split_wavefront_matches_colour_passes() {
        let val = |seed: usize, i: usize| ((i * 7919 + seed * 104_729) % 1000) as f32 / 997.0;
        let sizes = [
            (37, 29),
            (40, 30),
            (5, 2),
            (3, 1),
            (1, 4),
            (2, 5),
            (64, 3),
            (17, 4),
            (18, 4),
            (33, 5),
            (34, 5),
            (35, 6),
            (77, 7),
            (80, 6),
        ];
        for (w, h) in sizes {
            for held in [false, true] {
                let p = problem(w, h, held);
                let start: Vec<f32> = (0..w * h)
                    .map(|i| if p.is_held(i) { 0.0 } else { val(7, i) })
                    .collect();
                let omega = 1.5;
                // Seven sweeps, forwards and reversed in turn, each from the last: one pass
                // down the frame, whose sweeps trail one another.
                let mut want = start.clone();
                let mut c_want = Vec::new();
                for s in 0..7 {
                    c_want.push(colour_passes(&p, &mut want, s % 2 == 1, omega));
                }
                let mut got = start.clone();
                let mut split = Split::new(&p, &got);
                let c_got = split.sweeps(&p, 0, 7, omega);
                split.write_back(&mut got);
                for (g, e) in c_got.iter().zip(&c_want) {
                    assert_eq!(g.to_bits(), e.to_bits(), "{w}×{h} held {held}: change");
                }
                for (i, (g, e)) in got.iter().zip(&want).enumerate() {
                    assert_eq!(g.to_bits(), e.to_bits(), "{w}×{h} held {held}: pixel {i}");
                    if p.is_held(i) {
                        assert_eq!(*g, 0.0, "a held pixel left 0");
                    }
                }
                if w >= 3 && h >= 3 {
                    assert!(c_want[0] > 0.0, "{w}×{h}: the sweeps moved nothing");
                }
            }
        }
    }

    /// `solve_psor` stops after the first sweep that moves nothing by more than the
    /// tolerance, with the bits of the sweeps one at a time, whether that sweep is inside
    /// a pass down the frame or ends it, and over several passes.
    #[test]
    fn stopping_gives_the_sweeps_one_at_a_time() {
        let val = |i: usize| ((i * 7919 + 11 * 104_729) % 1000) as f32 / 997.0;
        let p = problem(41, 23, false);
        let start: Vec<f32> = (0..41 * 23).map(val).collect();
        let mut reference = start.clone();
        let changes: Vec<f64> = (0..40)
            .map(|s| colour_passes(&p, &mut reference, s % 2 == 1, 1.2))
            .collect();
        // Tolerances that stop at sweeps 1, 2, 5, 8, 9 and 20 (1-based), and never.
        for stop in [1usize, 2, 5, 8, 9, 20, 41] {
            let tol = if stop <= 40 { changes[stop - 1] } else { -1.0 };
            // The sequential reference: the first sweep whose change is within tol.
            let want_sweeps = changes.iter().position(|&c| c <= tol).map_or(40, |s| s + 1);
            let mut want = start.clone();
            let mut c_last = 0.0;
            for s in 0..want_sweeps {
                c_last = colour_passes(&p, &mut want, s % 2 == 1, 1.2);
            }
            let mut got = start.clone();
            let (sweeps, c) = p.solve_psor(&mut got, 40, tol, 1.2);
            assert_eq!(sweeps as usize, want_sweeps, "stop {stop}");
            assert_eq!(c.to_bits(), f64::to_bits(c_last), "stop {stop}");
            for (g, e) in got.iter().zip(&want) {
                assert_eq!(g.to_bits(), e.to_bits(), "stop {stop}");
            }
        }
        // No sweeps at all leaves α as it was.
        let mut got = start.clone();
        assert_eq!(p.solve_psor(&mut got, 0, 0.0, 1.2), (0, 0.0));
        assert_eq!(got, start);
    }

    /// The split layout round-trips every width, odd and even.
    #[test]
    fn split_rows_round_trip() {
        for w in [1, 2, 3, 8, 9] {
            let p = problem(w, 3, false);
            let alpha: Vec<f32> = (0..3 * w).map(|i| i as f32).collect();
            let s = Split::new(&p, &alpha);
            // Row 0 of width 3 is [0, 2, 1]: the even columns, then the odd one (by hand).
            if w == 3 {
                assert_eq!(&s.alpha[..3], &[0.0, 2.0, 1.0]);
            }
            for y in 0..3 {
                for x in 0..w {
                    assert_eq!(s.alpha[s.at(x, y)], alpha[y * w + x]);
                }
            }
            let mut back = vec![0.0f32; 3 * w];
            s.write_back(&mut back);
            assert_eq!(back, alpha);
        }
    }

    /// The AVX2 row update gives the scalar loop's bits (values, changes).
    #[test]
    fn simd_rows_match_scalar_bit_for_bit() {
        if !simd_enabled() {
            return;
        }
        for (w, h) in [
            (17, 3),
            (18, 3),
            (33, 3),
            (34, 3),
            (35, 3),
            (77, 3),
            (80, 3),
        ] {
            for held in [false, true] {
                let p = problem(w, h, held);
                let val = |i: usize| ((i * 7919 + 3 * 104_729) % 1000) as f32 / 997.0;
                let start: Vec<f32> = (0..w * h)
                    .map(|i| if p.is_held(i) { 0.0 } else { val(i) })
                    .collect();
                let run = |simd: bool| {
                    let mut s = Split::new(&p, &start);
                    let mut k = p.row_constants(1.5);
                    k.simd = simd;
                    let c: Vec<u64> = [0, 1]
                        .iter()
                        .map(|&cx| s.sweep_row(&p, cx, 1, 1.5, &k).to_bits())
                        .collect();
                    (s.alpha, c)
                };
                let (want, c_want) = run(false);
                let (got, c_got) = run(true);
                assert_eq!(c_got, c_want, "{w}: change");
                for (g, e) in got.iter().zip(&want) {
                    assert_eq!(g.to_bits(), e.to_bits(), "width {w}");
                }
            }
        }
    }
}
