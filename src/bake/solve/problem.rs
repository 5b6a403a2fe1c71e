//! One frame's α-step problem (docs/math.md §1, step 2), and the seam its solvers plug into
//! ([`AlphaSolver`]: projected SOR in `psor.rs`, argmin's L-BFGS in `lbfgs.rs`).

use super::energy::{Objective, Prior};
use super::operator::DirectionalDifference;
use super::samples::samples3;
use ndarray::Array3;
use std::sync::Arc;

/// b_i where α_i is held at 0 ([`AlphaProblem::restrict_to`]).
pub(super) const HELD_B: f32 = -1e30;

/// a_i + ε per pixel (row-major), which frames that share S and C share, with the copy a
/// solver rearranges for its sweeps made once for all of them ([`Diagonal::arranged`]).
#[derive(Debug, Default)]
pub(super) struct Diagonal {
    values: Vec<f32>,
    arranged: std::sync::OnceLock<Vec<f32>>,
}

impl Diagonal {
    pub(super) fn new(values: Vec<f32>) -> Diagonal {
        Diagonal {
            values,
            arranged: std::sync::OnceLock::new(),
        }
    }

    /// The values as `arrange` rearranges them, made by the first caller; every caller
    /// passes the same rearrangement (PSOR's split rows).
    pub(super) fn arranged(&self, arrange: impl FnOnce(&[f32]) -> Vec<f32>) -> &[f32] {
        self.arranged.get_or_init(|| arrange(&self.values))
    }
}

impl std::ops::Deref for Diagonal {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.values
    }
}

/// One frame's α-step problem (docs/math.md §1, step 2): minimise
/// `q(α) = Σ_i ((a_i + ε) α_i² − 2 b_i α_i) + μ ‖Gα‖²` over `0 ≤ α ≤ 1`, which is that
/// frame's share of E up to a constant.
pub struct AlphaProblem {
    pub width: usize,
    pub height: usize,
    /// a_i + ε.
    pub(super) diag: Arc<Diagonal>,
    pub(super) b: Vec<f32>,
    pub(super) mu: f64,
    pub(super) op: DirectionalDifference,
    /// Where α is held at 0 ([`AlphaProblem::restrict_to`]); None when nowhere.
    pub(super) held: Option<Vec<bool>>,
}

impl AlphaProblem {
    /// Builds frame k's problem from I_k, S, C_k and D_k (docs/math.md §1: a_i = Σ_j (C_j −
    /// S_ij)², b_i = Σ_j (C_j − S_ij)(I_ijk − S_ij), less ν_i/2 for the prior of §9).
    pub fn with_objective(
        frame: &Array3<f32>,
        background: &Array3<f32>,
        color: [f32; 3],
        direction: [f64; 2],
        objective: &Objective,
    ) -> AlphaProblem {
        let diag = Arc::new(Diagonal::new(AlphaProblem::diagonal(
            background,
            color,
            objective.epsilon,
        )));
        AlphaProblem::with_diagonal(frame, background, color, direction, objective, diag)
    }

    /// a_i + ε for every pixel: it depends on S and C only, so frames that share C share it.
    pub(super) fn diagonal(background: &Array3<f32>, color: [f32; 3], epsilon: f64) -> Vec<f32> {
        let bg = samples3(background);
        let eps = epsilon as f32;
        bg.chunks_exact(3)
            .map(|s| {
                let mut ai = 0.0f32;
                for j in 0..3 {
                    let cs = color[j] - s[j];
                    ai += cs * cs;
                }
                ai + eps
            })
            .collect()
    }

    /// [`AlphaProblem::with_objective`] with its diagonal given (from
    /// [`AlphaProblem::diagonal`] of the same S, C and ε).
    pub(super) fn with_diagonal(
        frame: &Array3<f32>,
        background: &Array3<f32>,
        color: [f32; 3],
        direction: [f64; 2],
        objective: &Objective,
        diag: Arc<Diagonal>,
    ) -> AlphaProblem {
        let (h, w, _) = frame.dim();
        let img = samples3(frame);
        let bg = samples3(background);
        let n = w * h;
        // b_i before the prior, pixel by pixel over the interleaved samples.
        let dot = |im: &[f32; 3], s: &[f32; 3]| {
            let mut bi = 0.0f32;
            for j in 0..3 {
                bi += (color[j] - s[j]) * (im[j] - s[j]);
            }
            bi
        };
        let pixels = img[..3 * n]
            .as_chunks::<3>()
            .0
            .iter()
            .zip(bg[..3 * n].as_chunks::<3>().0);
        // The sparsity prior ν_i α_i is linear in α: it shifts b by ν_i/2. One loop per
        // kind of prior, so the per-pixel loop has no branch on it (the same operations as
        // `bi - 0.5 * prior.at(i)` for each).
        let b: Vec<f32> = match &objective.prior {
            Prior::PerPixel(m) => pixels
                .zip(&m[..n])
                .map(|((im, s), &nu)| dot(im, s) - 0.5 * nu)
                .collect(),
            p => {
                let nu = p.at(0);
                pixels.map(|(im, s)| dot(im, s) - 0.5 * nu).collect()
            }
        };
        AlphaProblem {
            width: w,
            height: h,
            diag,
            b,
            mu: objective.mu,
            op: DirectionalDifference::new(direction),
            held: None,
        }
    }

    /// Holds α_i at 0 wherever `support[i]` is false (debiasing, docs/math.md §9): b_i
    /// becomes hugely negative there, so every projected update lands on the bound 0 and
    /// the term −2 b_i α_i stays exactly 0; solvers that do not project read
    /// [`AlphaProblem::is_held`]. α must be 0 there on entry.
    pub fn restrict_to(&mut self, support: &[bool]) {
        for (b, &on) in self.b.iter_mut().zip(support) {
            if !on {
                *b = HELD_B;
            }
        }
        self.held = Some(support.iter().map(|&on| !on).collect());
    }

    /// Whether α_i is held at 0.
    pub fn is_held(&self, i: usize) -> bool {
        self.held.as_ref().is_some_and(|h| h[i])
    }

    /// q(α) in f64.
    pub fn cost(&self, alpha: &[f32]) -> f64 {
        let mut acc = 0.0;
        for ((&a, &d), &b) in alpha.iter().zip(self.diag.iter()).zip(&self.b) {
            let a = a as f64;
            acc += d as f64 * a * a - 2.0 * b as f64 * a;
        }
        acc + self.mu * self.op.norm_sq(alpha, self.width, self.height)
    }

    /// ∇q(α) = 2((diag(a) + εI + μGᵀG) α − b), in f64.
    pub fn gradient(&self, alpha: &[f64], out: &mut [f64]) {
        self.op.apply_normal(alpha, self.width, self.height, out);
        for i in 0..alpha.len() {
            out[i] = 2.0 * (self.diag[i] as f64 * alpha[i] - self.b[i] as f64 + self.mu * out[i]);
        }
    }

    /// The per-pixel minimiser with μ = 0, clamped: α_i = clamp(b_i / (a_i + ε), 0, 1).
    pub fn pointwise(&self) -> Vec<f32> {
        self.diag
            .iter()
            .zip(&self.b)
            .map(|(&d, &b)| {
                if d > 0.0 {
                    (b / d).clamp(0.0, 1.0)
                } else {
                    0.0
                }
            })
            .collect()
    }
}

/// A solver of [`AlphaProblem`]: the seam between the solve and the ways of minimising q
/// over the box (ARCHITECTURE.md, "How to add an α solver").
pub trait AlphaSolver: Sync {
    /// Lowers q over `0 ≤ α ≤ 1` from `alpha` (row-major, in [0, 1] on entry, and 0 where
    /// the problem holds α at 0), keeping the box and the held pixels. It must never return
    /// a higher q than it was given: the solve's record of E relies on it.
    fn solve(&self, problem: &AlphaProblem, alpha: &mut [f32]) -> AlphaWork;
}

/// What one [`AlphaSolver::solve`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AlphaWork {
    /// PSOR sweeps or L-BFGS iterations.
    pub iterations: u32,
    /// The largest change of one α: in the last sweep (PSOR), or over the solve (L-BFGS).
    pub change: f64,
}
