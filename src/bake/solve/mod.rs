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
//! | `settings.rs` | [`SolveSettings`] and their checks |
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
mod error;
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
mod settings;
mod stats;

pub use alpha::{AlphaMethod, AlphaStats, alpha_step_with, initial_alpha_with};
pub use background::{BackgroundStats, BackgroundSystem, background_step_with};
pub use color::{ColorFit, InitialColor, color_step, converging_lines, initial_color};
pub use energy::{EnergyRecord, EnergyTerms, Objective, Prior, StepName, energy_terms};
pub use error::{MIN_FRAMES, SolveError};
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
pub use settings::SolveSettings;
pub use stats::{inverse_normal_cdf, weighted_median};

use crate::bake::direction::DirectionEstimate;
use crate::bake::median::temporal_median;
use crate::bake::motion::{self, Motion};
use crate::progress::Progress;
use ndarray::{Array2, Array3};
use phases::Phase;
pub use phases::{PhaseTrace, Schedule, used_angles};
use rayon::prelude::*;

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
    /// The clip-level direction ([`clip_direction`](crate::bake::direction::clip_direction) of `directions`).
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
    solve_with(Footage::Shared(frames), settings, None, progress)
}

/// [`solve`], with `frames` as its scratch: where objects move, the static solve fills their
/// pixels in the frames themselves instead of in a copy (docs/math.md §19), and puts the
/// footage's samples back, bit for bit, before it returns (an error is found before the
/// frames are touched; a panic in between would leave them filled). The same solution as
/// [`solve`]'s, holding the clip in memory once instead of twice.
pub fn solve_in_place(
    frames: &mut [Array3<f32>],
    settings: &SolveSettings,
    progress: &dyn Progress,
) -> Result<Solution, SolveError> {
    solve_with(Footage::Scratch(frames), settings, None, progress)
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
    solve_with(Footage::Shared(frames), settings, Some(follow), progress)
}

/// The footage a solve reads, and whether it may fill the moving objects' pixels in place.
enum Footage<'a> {
    /// Read only: the static solve's frames are a copy where objects move.
    Shared(&'a [Array3<f32>]),
    /// The caller's, filled in place for the static solve and restored before it returns.
    Scratch(&'a mut [Array3<f32>]),
}

impl Footage<'_> {
    fn frames(&self) -> &[Array3<f32>] {
        match self {
            Footage::Shared(f) => f,
            Footage::Scratch(f) => f,
        }
    }
}

fn solve_with(
    mut footage: Footage,
    settings: &SolveSettings,
    follow: Option<Follow>,
    progress: &dyn Progress,
) -> Result<Solution, SolveError> {
    let frames = footage.frames();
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
    // The frames with the moving pixels filled: a copy of shared footage, or the footage
    // itself, its own samples kept aside to be put back.
    let mut still = Vec::new();
    let mut moved = None;
    let (frames, median) = match found.as_ref().filter(|_| moving) {
        Some(m) => {
            let frames = match &mut footage {
                Footage::Shared(f) => {
                    still = motion::static_frames(f, &m.masks, &median);
                    &still[..]
                }
                Footage::Scratch(f) => {
                    moved = Some(motion::fill_static(f, &m.masks, &median));
                    &f[..]
                }
            };
            let median = temporal_median(frames);
            (colors, lines) = initial(frames, &median);
            (frames, median)
        }
        None => (footage.frames(), median),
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
                "solve: rain colour ({:.3}, {:.3}, {:.3}) in linear RGB, measured from {n} \
                 rain pixels (each lies between its background and the rain colour) and kept \
                 fixed through the solve (--color-fit energy lets the solve refine it; \
                 docs/math.md §1)",
                c[0], c[1], c[2]
            )),
            None if settings.color_fit == ColorFit::Lines => progress.note(&format!(
                "solve: the rain pixels do not point to one rain colour (moving objects or \
                 highlights among them, or a background of one hue), so the rain colour \
                 starts from their {}th percentile and the solve refines it (docs/math.md §1)",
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
    if let Some(m) = found.as_ref().filter(|_| moving) {
        // The footage's own samples back under the moving pixels (the static frames' part
        // of the solve ends here), for α against the objects' surfaces.
        let phases::Run {
            with_prior, plain, ..
        } = run;
        drop(still);
        if let (Footage::Scratch(f), Some(kept)) = (&mut footage, moved) {
            kept.restore(f, &m.masks);
        }
        let solver = settings.alpha_solver.solver(&psor);
        let originals = footage.frames();
        moving::moving_alpha(
            originals,
            m,
            &mut state,
            &with_prior,
            &plain,
            solver,
            debias,
        );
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
