//! argmin's L-BFGS (More–Thuente line search) on one frame's α problem (docs/math.md §1,
//! step 2): the second [`AlphaSolver`], and the comparator PSOR is measured against
//! (docs/accuracy.md). L-BFGS is unconstrained, so the box 0 ≤ α ≤ 1 becomes the quadratic
//! penalty `penalty · Σ (min(α, 0)² + max(α − 1, 0)²)` and the result is clamped; pixels
//! the problem holds at 0 get no gradient, so they never move.

use super::problem::{AlphaProblem, AlphaSolver, AlphaWork};
use argmin::core::{CostFunction, Error, Executor, Gradient};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use ndarray::Array1;
use serde::{Deserialize, Serialize};

/// Corrections L-BFGS keeps (its memory m).
pub const LBFGS_MEMORY: usize = 7;

/// L-BFGS with a bound penalty. Cost: each iteration evaluates q and ∇q (a pass over the
/// frame each, in f64) once or more in its line search, and a unit of its progress costs
/// far more than a PSOR sweep: the whole solve takes 8–18× as long (docs/accuracy.md
/// §7). It is here as an independent second solver to check PSOR against, not for speed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Lbfgs {
    /// Most L-BFGS iterations per α-step.
    pub iterations: u32,
    /// Weight of the box penalty; the clamped result is within about
    /// ‖KKT multipliers‖ / (4 √(penalty · min_i (a_i + ε))) of the box minimiser.
    pub penalty: f64,
}

impl Lbfgs {
    /// 10 iterations per α-step (warm-started, like PSOR's sweeps), penalty 10⁴: on the
    /// sample clips 20 took twice the time and left α further from the truth
    /// (docs/accuracy.md §7).
    pub const DEFAULT: Lbfgs = Lbfgs {
        iterations: 10,
        penalty: 1e4,
    };
}

impl Default for Lbfgs {
    fn default() -> Lbfgs {
        Lbfgs::DEFAULT
    }
}

impl AlphaSolver for Lbfgs {
    /// Keeps the start when L-BFGS fails or its clamped result would raise q (the clamp
    /// can, since the penalised minimiser lies slightly outside the box).
    fn solve(&self, problem: &AlphaProblem, alpha: &mut [f32]) -> AlphaWork {
        let Ok((x, iterations)) = minimise(problem, alpha, self.iterations as u64, self.penalty)
        else {
            return AlphaWork::default();
        };
        if problem.cost(&x) > problem.cost(alpha) {
            return AlphaWork {
                iterations,
                change: 0.0,
            };
        }
        let change = x
            .iter()
            .zip(alpha.iter())
            .map(|(p, q)| (p - q).abs() as f64)
            .fold(0.0, f64::max);
        alpha.copy_from_slice(&x);
        AlphaWork { iterations, change }
    }
}

/// Runs L-BFGS for at most `max_iters` iterations from `alpha0` on the penalised problem
/// (module docs) and returns the clamped α.
pub fn solve_alpha_lbfgs(
    problem: &AlphaProblem,
    alpha0: &[f32],
    max_iters: u64,
    penalty: f64,
) -> Result<Vec<f32>, String> {
    minimise(problem, alpha0, max_iters, penalty).map(|r| r.0)
}

/// q plus the box penalty, for argmin.
struct Penalised<'a> {
    p: &'a AlphaProblem,
    penalty: f64,
}

/// How far v lies outside [0, 1] (negative below).
fn outside(v: f64) -> f64 {
    if v < 0.0 {
        v
    } else if v > 1.0 {
        v - 1.0
    } else {
        0.0
    }
}

impl CostFunction for Penalised<'_> {
    type Param = Array1<f64>;
    type Output = f64;
    /// In f64 throughout, μ‖Gα‖² as αᵀ(GᵀG α), so that the cost agrees with the gradient to
    /// f64 round-off: the line search compares costs that differ by far less than f32
    /// rounding of α would move them near the minimiser.
    fn cost(&self, x: &Array1<f64>) -> Result<f64, Error> {
        let xs = x.as_slice().expect("contiguous");
        let mut gtg = vec![0.0; xs.len()];
        self.p
            .op
            .apply_normal(xs, self.p.width, self.p.height, &mut gtg);
        let mut pen = 0.0;
        let mut exact = 0.0;
        let mut smooth = 0.0;
        for (i, &v) in xs.iter().enumerate() {
            smooth += v * gtg[i];
            if self.p.is_held(i) {
                continue;
            }
            let d = self.p.diag[i] as f64;
            exact += d * v * v - 2.0 * self.p.b[i] as f64 * v;
            let o = outside(v);
            pen += o * o;
        }
        Ok(exact + self.p.mu * smooth + self.penalty * pen)
    }
}

impl Gradient for Penalised<'_> {
    type Param = Array1<f64>;
    type Gradient = Array1<f64>;
    fn gradient(&self, x: &Array1<f64>) -> Result<Array1<f64>, Error> {
        let xs = x.as_slice().expect("contiguous");
        let mut g = vec![0.0; xs.len()];
        self.p.gradient(xs, &mut g);
        for (i, (gi, &v)) in g.iter_mut().zip(xs).enumerate() {
            if self.p.is_held(i) {
                *gi = 0.0;
            } else {
                *gi += 2.0 * self.penalty * outside(v);
            }
        }
        Ok(Array1::from(g))
    }
}

/// L-BFGS on [`Penalised`]: the clamped best α and the iterations run.
fn minimise(
    problem: &AlphaProblem,
    alpha0: &[f32],
    max_iters: u64,
    penalty: f64,
) -> Result<(Vec<f32>, u32), String> {
    let x0 = Array1::from_iter(alpha0.iter().map(|&v| v as f64));
    let solver = LBFGS::new(MoreThuenteLineSearch::new(), LBFGS_MEMORY);
    let res = Executor::new(
        Penalised {
            p: problem,
            penalty,
        },
        solver,
    )
    .configure(|s| s.param(x0).max_iters(max_iters))
    .run()
    .map_err(|e| e.to_string())?;
    let iterations = res.state.iter.min(u32::MAX as u64) as u32;
    let best = res
        .state
        .best_param
        .ok_or_else(|| "L-BFGS returned no parameters".to_string())?;
    Ok((
        best.iter()
            .enumerate()
            .map(|(i, &v)| {
                if problem.is_held(i) {
                    0.0
                } else {
                    (v as f32).clamp(0.0, 1.0)
                }
            })
            .collect(),
        iterations,
    ))
}
