//! Projected successive over-relaxation (PSOR) on one frame's α problem (docs/math.md §1,
//! step 2): the default [`AlphaSolver`]. Each coordinate update exactly or over-relaxedly
//! minimises the convex quadratic q along that coordinate and projects onto [0, 1], so q
//! never rises, and the fixed point satisfies the KKT conditions.

use super::problem::{AlphaProblem, AlphaSolver, AlphaWork};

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
    pub fn solve_psor(
        &self,
        alpha: &mut [f32],
        max_sweeps: u32,
        tolerance: f64,
        omega: f64,
    ) -> (u32, f64) {
        const ORDER: [(usize, usize); 4] = [(0, 0), (1, 0), (0, 1), (1, 1)];
        let mut last = 0.0f64;
        let mut done = 0;
        for sweep in 0..max_sweeps {
            let mut change = 0.0f64;
            for n in 0..4 {
                let (cx, cy) = if sweep % 2 == 0 {
                    ORDER[n]
                } else {
                    ORDER[3 - n]
                };
                change = change.max(self.sweep_colour(alpha, cx, cy, omega));
            }
            done = sweep + 1;
            last = change;
            if change <= tolerance {
                break;
            }
        }
        (done, last)
    }

    /// One projected over-relaxed update of every pixel of colour (cx, cy).
    fn sweep_colour(&self, alpha: &mut [f32], cx: usize, cy: usize, omega: f64) -> f64 {
        let (w, h) = (self.width, self.height);
        let (wi, hi) = (w as isize, h as isize);
        let mu = self.mu;
        let st = self.op.stencil;
        // μ·stencil in f32 for the interior kernel, row-major over the 3×3 neighbourhood.
        let mut sf = [0.0f32; 9];
        for (n, v) in sf.iter_mut().enumerate() {
            *v = (mu * st[n / 3][n % 3]) as f32;
        }
        let centre_f = sf[4];
        let omega_f = omega as f32;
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
        for y in (cy..h).step_by(2) {
            if y == 0 || y + 1 >= h || w < 3 {
                for x in (cx..w).step_by(2) {
                    change = change.max(border(alpha, x, y));
                }
                continue;
            }
            {
                let (before, rest) = alpha.split_at_mut(y * w);
                let (cur, after) = rest.split_at_mut(w);
                let prev = &before[(y - 1) * w..];
                let next = &after[..w];
                let diag = &self.diag[y * w..(y + 1) * w];
                let b = &self.b[y * w..(y + 1) * w];
                let mut x = if cx == 1 { 1 } else { 2 };
                let mut row_change = 0.0f32;
                while x + 1 < w {
                    // docs/math.md §1, α normal equations: interior rows of GᵀG are the
                    // constant 3×3 stencil (f32 here: each update is a coordinate step, so
                    // round-off only perturbs it, and the f64 energy check guards E).
                    let off = sf[0] * prev[x - 1]
                        + sf[1] * prev[x]
                        + sf[2] * prev[x + 1]
                        + sf[3] * cur[x - 1]
                        + sf[5] * cur[x + 1]
                        + sf[6] * next[x - 1]
                        + sf[7] * next[x]
                        + sf[8] * next[x + 1];
                    let old = cur[x];
                    let star = (b[x] - off) / (diag[x] + centre_f);
                    let new = (old + omega_f * (star - old)).clamp(0.0, 1.0);
                    cur[x] = new;
                    row_change = row_change.max((new - old).abs());
                    x += 2;
                }
                change = change.max(row_change as f64);
            }
            if cx == 0 {
                change = change.max(border(alpha, 0, y));
            }
            if (w - 1) % 2 == cx {
                change = change.max(border(alpha, w - 1, y));
            }
        }
        change
    }
}
