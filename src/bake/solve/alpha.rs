//! The α-step over a clip (docs/math.md §1, steps 1–2): α⁰, and each frame's
//! [`AlphaProblem`] handed to the [`AlphaSolver`] that [`AlphaMethod`] names.

use super::energy::Objective;
use super::lbfgs::Lbfgs;
use super::problem::{AlphaProblem, AlphaSolver, Diagonal};
use super::psor::Psor;
use ndarray::{Array2, Array3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Which [`AlphaSolver`] the α-step uses (`rainbake extract --alpha-solver psor|lbfgs`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AlphaMethod {
    /// Projected SOR ([`Psor`], with the settings' `alpha_sweeps`, `alpha_tolerance` and
    /// `alpha_relaxation`): exact coordinate steps on the box.
    #[default]
    Psor,
    /// argmin's L-BFGS on a penalised box ([`Lbfgs`]).
    Lbfgs(Lbfgs),
}

impl AlphaMethod {
    /// L-BFGS with its default iterations and penalty.
    pub const LBFGS: AlphaMethod = AlphaMethod::Lbfgs(Lbfgs::DEFAULT);

    /// Whether this is the default, PSOR (which the pack's manifest leaves unnamed).
    pub fn is_psor(&self) -> bool {
        *self == AlphaMethod::Psor
    }

    /// The solver: `psor` (the settings' PSOR parameters) for [`AlphaMethod::Psor`].
    pub fn solver<'a>(&'a self, psor: &'a Psor) -> &'a dyn AlphaSolver {
        match self {
            AlphaMethod::Psor => psor,
            AlphaMethod::Lbfgs(l) => l,
        }
    }

    /// The name `--alpha-solver` takes.
    pub fn name(&self) -> &'static str {
        match self {
            AlphaMethod::Psor => "psor",
            AlphaMethod::Lbfgs(_) => "lbfgs",
        }
    }
}

impl std::fmt::Display for AlphaMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for AlphaMethod {
    type Err = String;
    fn from_str(s: &str) -> Result<AlphaMethod, String> {
        match s {
            "psor" => Ok(AlphaMethod::Psor),
            "lbfgs" => Ok(AlphaMethod::LBFGS),
            _ => Err(format!("unknown α solver `{s}` (expected psor or lbfgs)")),
        }
    }
}

/// Work done by one α-step.
#[derive(Clone, Copy, Debug, Default)]
pub struct AlphaStats {
    /// Most PSOR sweeps (or L-BFGS iterations) any frame needed.
    pub max_sweeps: u32,
    /// Largest last-sweep change over the frames (≤ tolerance when all converged).
    pub max_change: f64,
}

/// The α-step (docs/math.md §1, step 2) for every frame, rayon-parallel over frames,
/// warm-started from `alpha`, with α held at 0 outside `support` (per frame, row-major)
/// when given.
#[allow(clippy::too_many_arguments)]
pub fn alpha_step_with(
    frames: &[Array3<f32>],
    background: &Array3<f32>,
    colors: &[[f32; 3]],
    directions: &[[f64; 2]],
    alpha: &mut [Array2<f32>],
    objective: &Objective,
    solver: &dyn AlphaSolver,
    support: Option<&[Vec<bool>]>,
) -> AlphaStats {
    // One rain colour for the clip (the default) gives every frame the same diagonal.
    let shared = colors.iter().all(|c| *c == colors[0]).then(|| {
        Arc::new(Diagonal::new(AlphaProblem::diagonal(
            background,
            colors[0],
            objective.epsilon,
        )))
    });
    let stats: Vec<(u32, f64)> = alpha
        .par_iter_mut()
        .enumerate()
        .map(|(k, a)| {
            let (frame, c, d) = (&frames[k], colors[k], directions[k]);
            let mut p = match &shared {
                Some(diag) => {
                    AlphaProblem::with_diagonal(frame, background, c, d, objective, diag.clone())
                }
                None => AlphaProblem::with_objective(frame, background, c, d, objective),
            };
            if let Some(sup) = support {
                p.restrict_to(&sup[k]);
            }
            if a.as_slice().is_none() {
                *a = a.as_standard_layout().to_owned();
            }
            let s = a.as_slice_mut().expect("standard layout");
            for v in s.iter_mut() {
                *v = if v.is_finite() {
                    v.clamp(0.0, 1.0)
                } else {
                    0.0
                };
            }
            let work = solver.solve(&p, s);
            (work.iterations, work.change)
        })
        .collect();
    AlphaStats {
        max_sweeps: stats.iter().map(|s| s.0).max().unwrap_or(0),
        max_change: stats.iter().map(|s| s.1).fold(0.0, f64::max),
    }
}

/// α⁰: each frame's per-pixel minimiser with μ = 0, clamped (docs/math.md §1, step 1).
pub fn initial_alpha_with(
    frames: &[Array3<f32>],
    background: &Array3<f32>,
    colors: &[[f32; 3]],
    objective: &Objective,
) -> Vec<Array2<f32>> {
    let (h, w, _) = background.dim();
    frames
        .par_iter()
        .enumerate()
        .map(|(k, f)| {
            let p = AlphaProblem::with_objective(f, background, colors[k], [0.0, 1.0], objective);
            Array2::from_shape_vec((h, w), p.pointwise()).expect("shape")
        })
        .collect()
}
