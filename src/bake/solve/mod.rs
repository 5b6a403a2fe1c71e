//! The rain solver: alternating minimisation ("EM") of the paper's energy (docs/math.md §1,
//! eq. 1; [`energy`] has its terms), with the sparsity prior, debiasing and robust
//! background of docs/math.md §9. One file per part:
//!
//! | file | what it is |
//! |---|---|
//! | `energy.rs` | E and its terms ([`Objective`]: λ, μ, ε, the prior's ν), the records |
//! | `operator.rs` | G = D·∇ with bilinear taps, and GᵀG |
//! | `problem.rs` | one frame's α problem, and the [`AlphaSolver`] seam |
//! | `psor.rs`, `lbfgs.rs` | the α solvers: projected SOR (default), argmin's L-BFGS |
//! | `alpha.rs` | the α-step over the clip, α⁰, [`AlphaMethod`] |
//! | `background.rs` | the S-step: its sums over the frames, and its CG |
//! | `robust.rs` | the robust (L1) background |
//! | `color.rs` | C⁰, the C-step, the clip's colour |
//! | `noise.rs`, `stats.rs` | the prior's noise model; Φ⁻¹ and the weighted median |
//! | `phases.rs` | EM, debiasing and robust background as data, run by one loop |
//!
//! # Steps (docs/math.md §1)
//!
//! 1. S⁰ = temporal median, D = vertical, C⁰ from clearly brighter pixels, the prior's ν
//!    from the footage's noise, α⁰ the per-pixel minimiser with μ = 0, clamped.
//! 2. α-step: per frame (rayon over frames) the box-constrained quadratic
//!    `(diag(a) + μGᵀG + εI) α = b`, `0 ≤ α ≤ 1`, warm-started, by the chosen
//!    [`AlphaSolver`] (PSOR by default).
//! 3. direction step: D_k from the spectrum of α_k ([`crate::bake::direction`]).
//! 4. S-step: per channel `(diag(w) + λL) S_j = r_j` by Jacobi-preconditioned conjugate
//!    gradients warm-started from the previous S (CG lowers the quadratic at every
//!    iteration; pixels with w = 0 take their neighbours' value through L).
//! 5. C-step: the closed-form least-squares colour, clamped to `[0, max(1, max I)]` (the exact
//!    minimiser over that interval, since E is a separate 1-D quadratic per channel); the
//!    bound stops the scale drift between α and C that the α-smoothness term favours.
//!
//! Then debiasing and the robust background (`phases.rs`). E is recorded after every step,
//! and never rises except where a step redefines it.

mod alpha;
mod background;
mod color;
mod energy;
mod extrapolate;
mod lbfgs;
mod moving;
mod noise;
mod operator;
mod phases;
mod problem;
mod psor;
mod robust;
mod samples;
mod stats;

pub use alpha::{AlphaMethod, AlphaStats, alpha_step_with, initial_alpha_with};
pub use background::{BackgroundStats, BackgroundSystem, background_step_with};
pub use color::{ColorFit, InitialColor, color_step, converging_lines, initial_color};
pub use energy::{EnergyRecord, EnergyTerms, Objective, Prior, StepName, energy_terms};
pub use lbfgs::{LBFGS_MEMORY, Lbfgs, solve_alpha_lbfgs};
pub use noise::{
    DENSE_RAIN_RATIO, MIN_KAPPA_FRACTION, NoiseEstimate, NoiseModel, SCENE_MOTION_KAPPA_FRACTION,
    SCENE_MOTION_MIN_FRAMES, STATIC_NOISE_SPREAD, adapted_kappa, expected_normal_gap,
    sparsity_weights,
};
pub use operator::DirectionalDifference;
pub use problem::{AlphaProblem, AlphaSolver, AlphaWork};
pub use psor::Psor;
pub use robust::{ROBUST_ALPHA_MAX, robust_background};
pub use stats::{inverse_normal_cdf, weighted_median};

use crate::bake::direction::{DirectionEstimate, MIN_CONFIDENCE};
use crate::bake::median::temporal_median;
use crate::bake::motion::{self, Motion};
use crate::progress::Progress;
use ndarray::{Array2, Array3};
use phases::Phase;
pub use phases::{PhaseTrace, Schedule, used_angles};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The paper's minimum: "S and α can be solved as long as the video has more than three
/// frames".
pub const MIN_FRAMES: usize = 4;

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
    /// evidence ([`sparsity_weights`]). 0 gives the paper's energy exactly.
    ///
    /// Default 4: on the synthetic clips of `data/` κ = 3…4 keeps the heavy clip's
    /// background above 52 dB and the light clip's α error below the per-pixel baseline,
    /// and on real footage (NTURain a1, with [`NoiseModel::SceneMotion`]) κ = 4 is the
    /// smallest value whose background is no worse than the temporal median.
    pub sparsity: f64,
    /// Adapt κ to the clip ([`noise::adapted_kappa`]): `sparsity` is then κ for rain at
    /// the noise's level, and denser rain under the static reading gets less (down to an
    /// eighth). The CLI sets this when `--sparsity` is not given; false uses `sparsity`
    /// exactly.
    pub sparsity_adapts: bool,
    /// ν itself, for every pixel, when the caller fixes it; None (the default) lets
    /// [`solve`] choose ν_i per pixel from `sparsity` and `noise`. The functions below that
    /// take settings ([`energy`], [`alpha_step`], [`AlphaProblem::new`]) read ν from here
    /// (None counts as 0, the paper's energy). What the solve chose is solver state
    /// ([`Solution::sparsity_weight`] reports its mean), never written back here.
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

/// What can be wrong with the input of [`solve`].
#[derive(Debug, thiserror::Error)]
pub enum SolveError {
    #[error(
        "{count} frame(s) given; at least {MIN_FRAMES} are needed (\"S and α can be solved as long as the video has more than three frames\")"
    )]
    TooFewFrames { count: usize },
    #[error("frame {frame} is {}×{}, but frame 0 is {}×{}", got.0, got.1, expected.0, expected.1)]
    SizeMismatch {
        frame: usize,
        expected: (usize, usize),
        got: (usize, usize),
    },
    #[error(
        "frame {frame} has shape (height, width, channels) = {shape:?}; expected a non-empty (h, w, 3) RGB image"
    )]
    BadShape {
        frame: usize,
        shape: (usize, usize, usize),
    },
    #[error("frame {frame}, pixel (x {x}, y {y}), channel {channel} is {value} (not finite)")]
    NonFinite {
        frame: usize,
        x: usize,
        y: usize,
        channel: usize,
        value: f32,
    },
    #[error("solve setting `{name}` = {value} is out of range")]
    BadSetting { name: &'static str, value: f64 },
}

/// The result of [`solve`].
#[derive(Clone, Debug)]
pub struct Solution {
    /// S, shaped (height, width, 3).
    pub background: Array3<f32>,
    /// α_k per frame, shaped (height, width), in [0, 1].
    pub alpha: Vec<Array2<f32>>,
    /// The clip's rain colour C (with `per_frame_color`, the α²-weighted mean of the
    /// per-frame colours).
    pub color: [f32; 3],
    /// C_k per frame (all equal to `color` unless `per_frame_color`).
    pub frame_colors: Vec<[f32; 3]>,
    /// The per-frame direction estimates from the final α.
    pub directions: Vec<DirectionEstimate>,
    /// The clip-level direction ([`clip_direction`] of `directions`).
    pub direction: DirectionEstimate,
    /// The angles D_k the final energy used (a low-confidence frame takes the clip's angle).
    pub used_angles_deg: Vec<f64>,
    /// E after every step, in order.
    pub energy: Vec<EnergyRecord>,
    pub iterations: u32,
    pub converged: bool,
    /// The temporal median S⁰ the solve started from, kept for reports.
    pub median: Array3<f32>,
    /// The mean ν_i of the sparsity prior the solve used.
    pub sparsity_weight: f64,
    /// How the prior read the noise ([`NoiseModel::Auto`] resolved to the model it chose).
    pub noise_model: NoiseModel,
    /// [`NoiseEstimate::dense_ratio`]; None when ν was given, not estimated.
    pub noise_ratio: Option<f64>,
    /// The κ the prior was made with ([`NoiseEstimate::kappa`]: `sparsity`, adapted to the
    /// clip unless it was given); None when ν was given.
    pub sparsity_kappa: Option<f64>,
    /// The clip-wide quantities this solve used, step by step: what the solve of a tile
    /// of this frame follows ([`solve_part`]).
    pub schedule: Schedule,
    /// The moving pixels of every frame (docs/math.md §19), when `motion` was on.
    pub motion: Option<Motion>,
}

/// What the solve of one part of a frame (a tile with its margin) takes from the solve of
/// the whole, or of a proxy of the whole: the quantities that are not local to a pixel's
/// neighbourhood (docs/math.md §17). C⁰, C_k after every C-step, D_k after every direction
/// step, the rounds of every phase, the prior's noise model and clip-wide floors, and the
/// C-step's bound.
#[derive(Clone, Copy, Debug)]
pub struct Follow<'a> {
    pub schedule: &'a Schedule,
    /// The C-step's bound's argument, max I over the whole clip.
    pub i_max: f32,
}

/// E for a state with one rain colour for the clip, under `settings`' [`Objective`];
/// `directions` are the unit D_k. Panics if the slices' lengths differ from the frame count.
pub fn energy(
    frames: &[Array3<f32>],
    alpha: &[Array2<f32>],
    background: &Array3<f32>,
    color: [f32; 3],
    directions: &[[f64; 2]],
    settings: &SolveSettings,
) -> EnergyTerms {
    let colors = vec![color; frames.len()];
    energy_terms(
        frames,
        alpha,
        background,
        &colors,
        directions,
        &settings.objective(),
    )
}

/// E with one rain colour per frame (docs/math.md §1 allows C_jk), under `settings`.
pub fn energy_with_frame_colors(
    frames: &[Array3<f32>],
    alpha: &[Array2<f32>],
    background: &Array3<f32>,
    colors: &[[f32; 3]],
    directions: &[[f64; 2]],
    settings: &SolveSettings,
) -> EnergyTerms {
    energy_terms(
        frames,
        alpha,
        background,
        colors,
        directions,
        &settings.objective(),
    )
}

impl AlphaProblem {
    /// Frame k's problem under `settings`' [`Objective`] ([`AlphaProblem::with_objective`]).
    pub fn new(
        frame: &Array3<f32>,
        background: &Array3<f32>,
        color: [f32; 3],
        direction: [f64; 2],
        settings: &SolveSettings,
    ) -> AlphaProblem {
        AlphaProblem::with_objective(frame, background, color, direction, &settings.objective())
    }
}

/// The α-step (docs/math.md §1, step 2) for every frame, by `settings`' α solver.
pub fn alpha_step(
    frames: &[Array3<f32>],
    background: &Array3<f32>,
    colors: &[[f32; 3]],
    directions: &[[f64; 2]],
    alpha: &mut [Array2<f32>],
    settings: &SolveSettings,
) -> AlphaStats {
    let psor = settings.psor();
    let solver = settings.alpha_solver.solver(&psor);
    let objective = settings.objective();
    alpha_step_with(
        frames, background, colors, directions, alpha, &objective, solver, None,
    )
}

/// α⁰: each frame's per-pixel minimiser with μ = 0, clamped (docs/math.md §1, step 1).
pub fn initial_alpha(
    frames: &[Array3<f32>],
    background: &Array3<f32>,
    colors: &[[f32; 3]],
    settings: &SolveSettings,
) -> Vec<Array2<f32>> {
    initial_alpha_with(frames, background, colors, &settings.objective())
}

/// The S-step (docs/math.md §1, step 4) with `settings`' λ and CG limits.
pub fn background_step(
    frames: &[Array3<f32>],
    alpha: &[Array2<f32>],
    colors: &[[f32; 3]],
    background: &mut Array3<f32>,
    settings: &SolveSettings,
) -> BackgroundStats {
    background_step_with(
        frames,
        alpha,
        colors,
        background,
        &settings.background_system(),
    )
}

/// Checks the frames: count, shape, equal sizes, finite values.
pub fn validate_frames(frames: &[Array3<f32>]) -> Result<(), SolveError> {
    if frames.len() < MIN_FRAMES {
        return Err(SolveError::TooFewFrames {
            count: frames.len(),
        });
    }
    let (h, w, c) = frames[0].dim();
    if h == 0 || w == 0 || c != 3 {
        return Err(SolveError::BadShape {
            frame: 0,
            shape: (h, w, c),
        });
    }
    for (k, f) in frames.iter().enumerate() {
        let (fh, fw, fc) = f.dim();
        if fc != 3 || fh == 0 || fw == 0 {
            return Err(SolveError::BadShape {
                frame: k,
                shape: (fh, fw, fc),
            });
        }
        if (fh, fw) != (h, w) {
            return Err(SolveError::SizeMismatch {
                frame: k,
                expected: (w, h),
                got: (fw, fh),
            });
        }
    }
    let bad = frames.par_iter().enumerate().find_map_first(|(k, f)| {
        // The flat scan first (it vectorises); the indexed one only names the sample.
        let finite = |c: &[f32]| c.iter().fold(true, |ok, v| ok & v.is_finite());
        if f.as_slice().is_some_and(|s| s.chunks(4096).all(finite)) {
            return None;
        }
        f.indexed_iter()
            .find(|(_, v)| !v.is_finite())
            .map(|((y, x, channel), &value)| SolveError::NonFinite {
                frame: k,
                x,
                y,
                channel,
                value,
            })
    });
    match bad {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// Runs the EM solve of docs/math.md §1 on a static-camera clip (frames `(height, width, 3)`,
/// linear light), then debiasing and the robust background (docs/math.md §9): the phases
/// of `phases.rs`, run in order.
///
/// ```
/// use ndarray::Array3;
/// use rainbake::bake::solve::{solve, SolveSettings};
/// use rainbake::progress::NoProgress;
/// let frames: Vec<Array3<f32>> = (0..4).map(|_| Array3::from_elem((8, 8, 3), 0.3)).collect();
/// let s = solve(&frames, &SolveSettings::default(), &NoProgress).unwrap();
/// assert!((s.background[[0, 0, 0]] - 0.3).abs() < 1e-6);
/// assert!(solve(&frames[..3], &SolveSettings::default(), &NoProgress).is_err());
/// ```
pub fn solve(
    frames: &[Array3<f32>],
    settings: &SolveSettings,
    progress: &dyn Progress,
) -> Result<Solution, SolveError> {
    solve_with(frames, settings, None, progress)
}

/// The solve of one part of a larger frame (a tile and its margin) that follows the solve
/// of the whole ([`Follow`]): its own median, ν_i, α and S (the local steps), with C, D, the
/// rounds and the prior's clip-wide statistics taken from `follow`. Where the part is the
/// whole frame, the result equals [`solve`]'s.
pub fn solve_part(
    frames: &[Array3<f32>],
    settings: &SolveSettings,
    follow: Follow,
    progress: &dyn Progress,
) -> Result<Solution, SolveError> {
    solve_with(frames, settings, Some(follow), progress)
}

fn solve_with(
    frames: &[Array3<f32>],
    settings: &SolveSettings,
    follow: Option<Follow>,
    progress: &dyn Progress,
) -> Result<Solution, SolveError> {
    settings.validate()?;
    validate_frames(frames)?;
    if let Some(f) = follow
        && f.schedule.initial_colors.len() != frames.len()
    {
        return Err(SolveError::TooFewFrames {
            count: frames.len().min(f.schedule.initial_colors.len()),
        });
    }
    progress.stage("solve", settings.max_iterations as u64);

    // Step 1: initialisation.
    let median = temporal_median(frames);
    let i_max = match follow {
        Some(f) => f.i_max,
        None => frames
            .par_iter()
            .map(|f| f.iter().copied().fold(0.0f32, f32::max))
            .reduce(|| 0.0, f32::max),
    };
    // C⁰ (docs/math.md §1, step 1) of these frames and this median, and the number of lines
    // that met at it (None where it is the percentile).
    let initial = |frames: &[Array3<f32>], median: &Array3<f32>| {
        if let Some(f) = follow {
            return (f.schedule.initial_colors.clone(), None);
        }
        let c0 = initial_color(
            frames,
            median,
            settings.init_color_threshold,
            settings.init_color_percentile,
            settings.color_fit,
            i_max.max(1.0),
        )
        .unwrap_or_else(|| {
            progress.note(
                "solve: no pixels clearly brighter than the median background; \
                 the initial rain colour is the clip's brightest value",
            );
            InitialColor {
                color: [i_max; 3],
                lines: None,
            }
        });
        (vec![c0.color; frames.len()], c0.lines)
    };
    let (mut colors, mut lines) = initial(frames, &median);
    // Moving objects (docs/math.md §19), found against S⁰ (C⁰ tells a sheet of rain from an
    // object); then the static solve runs on frames whose moving pixels hold their static
    // samples' median, from that median and its C⁰.
    let found = settings.motion.then(|| {
        motion::find(
            frames,
            &median,
            colors[0],
            follow.and_then(|f| f.schedule.motion),
        )
    });
    let moving = found.as_ref().is_some_and(Motion::any);
    let still;
    let (originals, frames, median) = if moving {
        let m = found.as_ref().expect("found");
        still = motion::static_frames(frames, m, &median);
        let median = temporal_median(&still);
        (colors, lines) = initial(&still, &median);
        (frames, &still[..], median)
    } else {
        (frames, frames, median)
    };
    // C from the lines is held: the C-steps would trade it along the α–C valley (ColorFit).
    // One colour per frame is the C-steps' to find.
    let color_held = match follow {
        Some(f) => f.schedule.color_held,
        None => lines.is_some() && !settings.per_frame_color,
    };
    if follow.is_none() {
        let c = colors[0];
        match lines {
            Some(n) if color_held => progress.note(&format!(
                "solve: rain colour ({:.3}, {:.3}, {:.3}), where the lines from the background \
                 through {n} rain samples meet; held through the solve (--color-fit energy \
                 for the paper's C-steps; docs/math.md §1)",
                c[0], c[1], c[2]
            )),
            None if settings.color_fit == ColorFit::Lines => progress.note(&format!(
                "solve: the rain samples' lines from the background do not meet in one \
                 colour (moving objects or highlights among them, or a background of one \
                 hue), so the rain colour starts from their {}th percentile and the C-steps \
                 refine it (docs/math.md §1)",
                (settings.init_color_percentile * 100.0).round()
            )),
            _ => {}
        }
    }
    let quiet = crate::progress::NoProgress;
    let chosen = noise::choose_prior(
        frames,
        &median,
        colors[0],
        settings.sparsity,
        settings.sparsity_weight,
        follow.map_or(settings.noise, |f| f.schedule.noise_model),
        follow.and_then(|f| f.schedule.noise_floors),
        settings.sparsity_adapts,
        if follow.is_some() { &quiet } else { progress },
    );
    let nu = chosen.prior.mean();
    let sparse = match follow {
        Some(f) => f.schedule.sparse,
        None => chosen.prior.is_active() && nu > 0.0,
    };
    let noise_model = chosen.model;
    let noise_ratio = follow.map_or(chosen.ratio, |f| f.schedule.noise_ratio);
    let noise_floors = chosen.floors;
    let chosen_kappa = chosen.kappa;
    let with_prior = Objective {
        prior: chosen.prior,
        ..settings.objective()
    };
    let psor = settings.psor();
    let run = phases::Run {
        frames,
        plain: with_prior.plain(),
        with_prior,
        solver: settings.alpha_solver.solver(&psor),
        background: settings.background_system(),
        per_frame_color: settings.per_frame_color,
        c_max: i_max.max(1.0),
        min_confidence: settings.direction_min_confidence,
        tolerance: settings.tolerance,
        follow: follow.map(|f| f.schedule),
        progress,
    };
    let initial_colors = colors.clone();
    let alpha = initial_alpha_with(frames, &median, &colors, &run.with_prior);
    let mut state = phases::State::new(alpha, median.clone(), colors, &run);

    let em = state.run(
        &Phase::em(
            settings.max_iterations,
            settings.update_direction,
            if color_held {
                0
            } else if sparse {
                settings.color_iterations
            } else {
                u32::MAX
            },
        ),
        &run,
    );
    state.em_iterations = em.rounds;
    let debias = sparse && settings.debias_iterations > 0;
    let mut later = Vec::new();
    if debias {
        let mut phase = Phase::debias(settings.debias_iterations);
        if color_held {
            phase.color_rounds = 0;
        }
        later.push(phase);
    }
    if settings.robust_background {
        later.push(Phase::robust(debias));
    }
    // C refitted by the lines against the EM's S, which is nearer the truth than S⁰ (a
    // noisy S⁰ tilts the lines), and held through the later phases.
    let refit_colors = match follow {
        Some(f) => f.schedule.refit_colors.clone(),
        None if color_held && !later.is_empty() => initial_color(
            frames,
            &state.background,
            settings.init_color_threshold,
            settings.init_color_percentile,
            ColorFit::Lines,
            i_max.max(1.0),
        )
        .and_then(|c| c.lines.map(|_| vec![c.color; frames.len()])),
        None => None,
    };
    if let Some(c) = &refit_colors {
        state.set_colors(c.clone(), &run);
        for phase in &mut later {
            phase.color_rounds = 0;
        }
    }
    for phase in &later {
        state.run(phase, &run);
    }
    if moving {
        let m = found.as_ref().expect("found");
        moving::moving_alpha(originals, m, &mut state, &run, debias);
    }

    // The directions reported are the final α's, as a tiled solve's (D_k: `used_angles`).
    if follow.is_none() {
        state.estimate_directions(settings.direction_min_confidence);
    }
    if em.color_kept {
        progress.note(
            "solve: the mattes are (nearly) empty, so the rain colour could not be \
             re-estimated and was kept from the previous step",
        );
    }
    if state.reverted > 0 && follow.is_none() {
        progress.note(&format!(
            "solve: {} step(s) gained nothing beyond round-off and were undone",
            state.reverted
        ));
    }
    let schedule = Schedule {
        initial_colors,
        color_held,
        refit_colors,
        noise_model,
        noise_floors,
        noise_ratio,
        sparse,
        phases: std::mem::take(&mut state.trace),
        motion: found.as_ref().map(|m| m.scale),
    };
    Ok(Solution {
        color: color::clip_color(&state.colors, &state.alpha),
        background: state.background,
        alpha: state.alpha,
        frame_colors: state.colors,
        directions: state.estimates,
        direction: state.clip_direction,
        used_angles_deg: state.used_angles,
        energy: state.records,
        iterations: em.rounds,
        converged: em.converged,
        median,
        sparsity_weight: nu,
        noise_model,
        noise_ratio,
        sparsity_kappa: chosen_kappa,
        schedule,
        motion: found,
    })
}
