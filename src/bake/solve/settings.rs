//! The solve's settings ([`SolveSettings`]): the energy's weights, the steps' limits, the
//! prior and the phases to run (docs/math.md §1, §9), with their checks.

use super::alpha::AlphaMethod;
use super::background::BackgroundSystem;
use super::color::ColorFit;
use super::energy::{Objective, Prior};
use super::error::SolveError;
use super::noise::NoiseModel;
use super::psor::Psor;
use crate::bake::direction::MIN_CONFIDENCE;
use serde::{Deserialize, Serialize};

/// Settings of the EM solve (docs/math.md §1).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct SolveSettings {
    /// λ, weight of the background smoothness term (paper: 1/20).
    pub lambda: f64,
    /// μ, weight of the α smoothness along the rain direction (paper: 1/4).
    pub mu: f64,
    /// Cap on EM iterations (one iteration = α, direction, S and C steps), before the
    /// debiasing and robust phases. Default 8; the loop stops earlier at the first iteration
    /// that lowers E by less than `tolerance` (docs/accuracy.md §1 and §8 measure both).
    pub max_iterations: u32,
    /// Stop when one iteration lowers E by less than this fraction of E.
    pub tolerance: f64,
    /// ε, the ridge that keeps the α system definite where a_i = 0 (docs/math.md §1: 1e-6).
    pub epsilon: f64,
    /// Cap on PSOR sweeps per frame in one α-step. Default 5: each α-step is warm-started
    /// from the last, so the EM loop finishes what one step leaves; on the sample clips 5
    /// sweeps matched 8 within run-to-run scatter (heavy: 50.26 against 50.19 dB, α RMSE
    /// 0.0102 against 0.0101; light: α RMSE 0.0018 against 0.0019) in 3/8 less PSOR time,
    /// while 4 already cost the light clip's α (0.0024).
    pub alpha_sweeps: u32,
    /// The α-step stops when no α changed by more than this in a sweep.
    pub alpha_tolerance: f64,
    /// PSOR relaxation factor ω in (0, 2); 1 is projected Gauss–Seidel.
    pub alpha_relaxation: f64,
    /// The α-step's solver ([`AlphaMethod`]): PSOR (default; the three settings above) or
    /// argmin's L-BFGS. Left out of the serialised settings when PSOR, so a pack's manifest
    /// names it only when it is not the default.
    #[serde(skip_serializing_if = "AlphaMethod::is_psor")]
    pub alpha_solver: AlphaMethod,
    /// Cap on conjugate-gradient iterations per channel in one S-step.
    pub background_iterations: u32,
    /// The S-step stops at this relative residual ‖r‖/‖b‖.
    pub background_tolerance: f64,
    /// A pixel is "clearly brighter" for C⁰ when its mean channel exceeds S⁰ by this much.
    pub init_color_threshold: f64,
    /// C⁰ is this percentile (0..1) of the clearly brighter pixels, per channel, where it
    /// does not come from the lines ([`ColorFit`]).
    pub init_color_percentile: f64,
    /// How C is found ([`ColorFit`]). Default [`ColorFit::Lines`]: where the rain samples'
    /// lines from S⁰ meet in one colour, C is that point and the C-steps are skipped
    /// (docs/math.md §1, step 1): along the valley where α and C trade scale, the energy's
    /// smoothness, ridge and prior all favour a smaller α, so the C-steps move C brighter
    /// than the truth and α dimmer (corpus, docs/accuracy.md §8).
    pub color_fit: ColorFit,
    /// A frame whose direction confidence is below this uses the clip's direction.
    pub direction_min_confidence: f64,
    /// Solve one rain colour per frame (C_jk) instead of one for the clip.
    pub per_frame_color: bool,
    /// Re-estimate D_k after every α-step (otherwise D stays vertical).
    pub update_direction: bool,
    /// κ of the sparsity prior ν Σ α (docs/math.md §9; beyond §1): unless
    /// `sparsity_weight` is given, ν_i/2 is κ robust standard deviations of pixel i's rain
    /// evidence ([`sparsity_weights`](super::sparsity_weights)). 0 gives the paper's energy exactly.
    ///
    /// Default 4: on the synthetic clips of `data/` κ = 3…4 keeps the heavy clip's
    /// background above 52 dB and the light clip's α error below the per-pixel baseline,
    /// and on real footage (NTURain a1, with [`NoiseModel::SceneMotion`]) κ = 4 is the
    /// smallest value whose background is no worse than the temporal median.
    pub sparsity: f64,
    /// Adapt κ to the clip ([`adapted_kappa`](super::adapted_kappa)): `sparsity` is then κ for rain at
    /// the noise's level, and denser rain under the static reading gets less (down to an
    /// eighth). The CLI sets this when `--sparsity` is not given; false uses `sparsity`
    /// exactly.
    pub sparsity_adapts: bool,
    /// ν itself, for every pixel, when the caller fixes it; None (the default) lets
    /// [`solve`](super::solve) choose ν_i per pixel from `sparsity` and `noise`. The functions below that
    /// take settings ([`energy`](super::energy), [`alpha_step`](super::alpha_step), [`AlphaProblem::new`](super::AlphaProblem::new)) read ν from here
    /// (None counts as 0, the paper's energy). What the solve chose is solver state
    /// ([`Solution::sparsity_weight`](super::Solution::sparsity_weight) reports its mean), never written back here.
    pub sparsity_weight: Option<f64>,
    /// Debiasing iterations after a sparse solve (docs/math.md §9; `phases.rs`): α re-solved with
    /// ν = 0 on the support the sparse solve found, then S and C. 0 skips the phase; it
    /// never runs when the solve had no sparsity prior.
    pub debias_iterations: u32,
    /// Under the sparsity prior, the C-step runs in the first this many EM iterations only,
    /// and C is held after them (docs/math.md §9, "The colour under the prior"): the prior
    /// shrinks every α by ν/2a, the C-step answers with a brighter C, and E keeps falling
    /// along that valley while α drifts from the truth (heavy sample clip, 8 iterations:
    /// C 6–9% too bright, α RMSE 0.026 against 0.005 with C held after 2). The debiasing
    /// phase (ν = 0, where the C-step has no such bias) then re-estimates C. Without the
    /// prior (κ = 0) the C-step runs in every iteration.
    pub color_iterations: u32,
    /// How the sparsity prior reads each pixel's noise ([`NoiseModel`]).
    pub noise: NoiseModel,
    /// Finish with the robust background (docs/math.md §9; `phases.rs`): S becomes the
    /// per-pixel weighted median of the de-rained samples, the minimiser of the data term's
    /// L1 form, followed by one α-step against it.
    pub robust_background: bool,
    /// Tell moving objects from rain (docs/math.md §19; [`crate::bake::motion`]): pixels a
    /// moving object covers are taken out of the static solve and their α is solved against
    /// the object's own surface. Off, every pixel is solved as static (the paper's model).
    pub motion: bool,
}

/// The one default, which the CLI's `rainbake extract` also starts from (its flags only
/// override): tested against the settings a default extract records in its manifest.
impl Default for SolveSettings {
    fn default() -> Self {
        SolveSettings {
            lambda: 1.0 / 20.0,
            mu: 1.0 / 4.0,
            max_iterations: 8,
            tolerance: 1e-3,
            epsilon: 1e-6,
            alpha_sweeps: 5,
            alpha_tolerance: 1e-3,
            alpha_relaxation: 1.5,
            alpha_solver: AlphaMethod::Psor,
            background_iterations: 50,
            background_tolerance: 1e-5,
            init_color_threshold: 0.02,
            init_color_percentile: 0.99,
            color_fit: ColorFit::Lines,
            direction_min_confidence: MIN_CONFIDENCE,
            per_frame_color: false,
            update_direction: true,
            sparsity: 4.0,
            sparsity_adapts: true,
            sparsity_weight: None,
            debias_iterations: 12,
            color_iterations: 2,
            noise: NoiseModel::Auto,
            robust_background: true,
            motion: true,
        }
    }
}

impl SolveSettings {
    /// Checks every number; the error names the offending setting.
    pub fn validate(&self) -> Result<(), SolveError> {
        let bad = |name: &'static str, value: f64| Err(SolveError::BadSetting { name, value });
        let nonneg = [
            ("lambda", self.lambda),
            ("mu", self.mu),
            ("tolerance", self.tolerance),
            ("epsilon", self.epsilon),
            ("alpha_tolerance", self.alpha_tolerance),
            ("background_tolerance", self.background_tolerance),
            ("init_color_threshold", self.init_color_threshold),
            ("direction_min_confidence", self.direction_min_confidence),
            ("sparsity", self.sparsity),
            ("sparsity_weight", self.sparsity_weight.unwrap_or(0.0)),
        ];
        for (name, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, v);
            }
        }
        if !(self.alpha_relaxation > 0.0 && self.alpha_relaxation < 2.0) {
            return bad("alpha_relaxation", self.alpha_relaxation);
        }
        if let AlphaMethod::Lbfgs(l) = self.alpha_solver
            && !(l.penalty.is_finite() && l.penalty > 0.0)
        {
            return bad("alpha_solver.penalty", l.penalty);
        }
        if !(0.0..=1.0).contains(&self.init_color_percentile) {
            return bad("init_color_percentile", self.init_color_percentile);
        }
        Ok(())
    }

    /// E as these settings define it: λ, μ, ε, and ν = `sparsity_weight` (or 0).
    pub fn objective(&self) -> Objective {
        Objective {
            lambda: self.lambda,
            mu: self.mu,
            epsilon: self.epsilon,
            prior: match self.sparsity_weight {
                Some(v) => Prior::Uniform(v),
                None => Prior::None,
            },
        }
    }

    /// PSOR with `alpha_sweeps`, `alpha_tolerance` and `alpha_relaxation`.
    pub fn psor(&self) -> Psor {
        Psor {
            sweeps: self.alpha_sweeps,
            tolerance: self.alpha_tolerance,
            relaxation: self.alpha_relaxation,
        }
    }

    /// The S-step's λ and CG limits.
    pub fn background_system(&self) -> BackgroundSystem {
        BackgroundSystem {
            lambda: self.lambda,
            max_iterations: self.background_iterations,
            tolerance: self.background_tolerance,
        }
    }
}
