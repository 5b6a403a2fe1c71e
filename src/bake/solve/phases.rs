//! The phases of the solve as data ([`Phase`]: which [`Step`]s, how many rounds, which
//! energy), driven by one loop ([`State::run`]): step, evaluate E, undo a step that raised
//! it, record (docs/math.md §1 step 6, §9).
//!
//! 1. **EM** (docs/math.md §1): α, direction, S and C in turn under the energy with the
//!    sparsity prior, until one round lowers E by less than the tolerance.
//! 2. **Debiasing** (docs/math.md §9): the L1 prior shrinks every α by ν/(2a), and the
//!    S-step then reads the shrunk rain as background. So after a sparse solve the paper's
//!    energy (ν = 0) is minimised again for `debias_iterations` rounds of α-, S- and
//!    C-steps, with α held at 0 outside the support the sparse solve found (the "relaxed
//!    lasso"). Held support keeps the degenerate "darker S, more α" trade of ν = 0 away from
//!    the frames that rain missed, which anchor S. The energy's definition changes at the
//!    record "debias" (ν drops out); within the phase E never rises.
//! 3. **Robust background** (docs/math.md §9): real footage breaks the static-camera model
//!    a little everywhere (drift of a pixel or two, leaves in wind), and a least-squares S
//!    is then the *mean* of the samples that rain missed, while a median is what stays
//!    sharp. S becomes the minimiser of the data term's L1 form, the weighted median of the
//!    de-rained samples ([`robust_background`]); with exact α every de-rained sample is S
//!    itself, so on footage that fits the model it changes nothing. A last α-step (on the
//!    same support) then fits α to the new S. The record "robust-background" changes the
//!    objective for S, so E may rise there.
//!
//! From the third round of EM and of debiasing on, a round ends with a trial further along
//! its own move, kept only where it lowers E ([`super::extrapolate`]; docs/math.md §9,
//! "Extrapolated rounds").
//!
//! After every step E is evaluated in f64 and recorded. A step that minimises E over its
//! own variables and still came out higher (only possible through f32 round-off in a step
//! that had nothing left to gain) is undone and counted, so the record never rises except
//! at the steps that change the energy's definition ([`Step`]).

use super::alpha::alpha_step_with;
use super::background::{BackgroundSums, BackgroundSystem, background_step_from};
use super::color::color_step;
use super::energy::{
    Changed, EnergyInputs, EnergyParts, EnergyRecord, EnergyTerms, Objective, StepName,
};
use super::extrapolate;
use super::problem::AlphaSolver;
use super::robust::robust_background;
use crate::bake::direction::{
    DirectionEstimate, DirectionFinder, clip_direction, direction_vector,
};
use crate::progress::Progress;
use ndarray::{Array2, Array3};
use rayon::prelude::*;

/// One step of a phase, named by what it changes. [`Step::Direction`] changes the energy's
/// definition (D_k) and [`Step::RobustBackground`] minimises another objective (the L1 S), so
/// E may rise at those two, and they are never undone; the others are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Step {
    /// α by the solve's [`AlphaSolver`] (docs/math.md §1, step 2).
    Alpha,
    /// D_k from the spectrum of α_k (docs/math.md §2; §1, step 3).
    Direction,
    /// S by least squares (docs/math.md §1, step 4).
    Background,
    /// S by the data term's L1 form (docs/math.md §9).
    RobustBackground,
    /// C in closed form, clamped (docs/math.md §1, step 5).
    Color,
}

/// Which energy a phase minimises.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Energy {
    /// With the sparsity prior the solve chose ([`Run::with_prior`]).
    WithPrior,
    /// The paper's, ν = 0 ([`Run::plain`]).
    Plain,
}

/// The iteration a phase's records carry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Numbering {
    /// The round (EM).
    Round,
    /// The EM iterations run, plus the round (debiasing continues the count).
    AfterEm,
    /// The EM iterations run (a closing phase).
    AtEm,
}

/// A phase of the solve, as data.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Phase {
    /// The steps of one round, in order, each with the name its record carries.
    pub steps: Vec<(Step, StepName)>,
    /// Most rounds; a round that lowers E by less than the tolerance is the last.
    pub rounds: u32,
    pub energy: Energy,
    /// Hold α at 0 off the support it has when the phase starts.
    pub hold_support: bool,
    /// Record E under the phase's energy before the first round, under this name.
    pub opening: Option<StepName>,
    pub numbering: Numbering,
    /// Advance the progress bar once per round.
    pub reports_progress: bool,
    /// The C-step runs in the first this many rounds only, and C is held after them
    /// (docs/math.md §9, "the colour under the prior"); `u32::MAX` runs it in every round.
    pub color_rounds: u32,
    /// From round [`extrapolate::FROM_ROUND`] on, each round ends with a trial further
    /// along its move ([`super::extrapolate`]), recorded under this name.
    pub extrapolate: Option<StepName>,
}

impl Phase {
    /// EM: α, direction (when `update_direction`), S and C, under the prior; the C-step in
    /// the first `color_rounds` rounds only.
    pub(super) fn em(rounds: u32, update_direction: bool, color_rounds: u32) -> Phase {
        let mut steps = vec![(Step::Alpha, StepName::Alpha)];
        if update_direction {
            steps.push((Step::Direction, StepName::Direction));
        }
        steps.push((Step::Background, StepName::Background));
        steps.push((Step::Color, StepName::Color));
        Phase {
            steps,
            rounds,
            energy: Energy::WithPrior,
            hold_support: false,
            opening: None,
            numbering: Numbering::Round,
            reports_progress: true,
            color_rounds,
            extrapolate: Some(StepName::Extrapolate),
        }
    }

    /// Debiasing: α, S and C under ν = 0 on the sparse solve's support.
    pub(super) fn debias(rounds: u32) -> Phase {
        Phase {
            steps: vec![
                (Step::Alpha, StepName::DebiasAlpha),
                (Step::Background, StepName::DebiasBackground),
                (Step::Color, StepName::DebiasColor),
            ],
            rounds,
            energy: Energy::Plain,
            hold_support: true,
            opening: Some(StepName::Debias),
            numbering: Numbering::AfterEm,
            reports_progress: false,
            color_rounds: u32::MAX,
            extrapolate: Some(StepName::DebiasExtrapolate),
        }
    }

    /// The robust background and a last α-step, under the energy (and support) the solve
    /// ended with: ν = 0 on the support after debiasing, else the prior's.
    pub(super) fn robust(after_debias: bool) -> Phase {
        Phase {
            steps: vec![
                (Step::RobustBackground, StepName::RobustBackground),
                (Step::Alpha, StepName::RobustAlpha),
            ],
            rounds: 1,
            energy: if after_debias {
                Energy::Plain
            } else {
                Energy::WithPrior
            },
            hold_support: after_debias,
            opening: None,
            numbering: Numbering::AtEm,
            reports_progress: false,
            color_rounds: u32::MAX,
            extrapolate: None,
        }
    }
}

/// A direction step that changes E by less than this share of what ends a phase (the
/// tolerance's share of E) is the last: D is held from there. D enters E only through α's
/// smoothness along it, and once α's streaks have formed a new D_k moves E by a few
/// millionths (heavy sample clip at 640×480: 1–6 × 10⁻⁶ of E from the second round on,
/// against the tolerance's 10⁻³), while each step costs one FFT per frame.
pub(super) const DIRECTION_SETTLED_SHARE: f64 = 0.01;

/// What stays fixed through a solve: the frames, the energies (with the prior chosen for
/// this clip, solver state rather than a setting), the α solver and the steps' limits.
pub(super) struct Run<'a> {
    pub frames: &'a [Array3<f32>],
    /// E with the sparsity prior the solve chose.
    pub with_prior: Objective,
    /// E with ν = 0.
    pub plain: Objective,
    pub solver: &'a dyn AlphaSolver,
    pub background: BackgroundSystem,
    pub per_frame_color: bool,
    /// The C-step's upper bound, max(1, max I).
    pub c_max: f32,
    /// A frame's direction below this confidence takes the clip's.
    pub min_confidence: f64,
    /// A round that lowers E by less than this fraction of E is a phase's last.
    pub tolerance: f64,
    /// The clip-wide quantities to take instead of estimating them (a tile of a larger
    /// frame following the whole: [`super::Follow`]): each C-step and direction step sets
    /// C_k and D_k to the followed solve's values at the same phase and round, and a phase
    /// runs the rounds the followed one ran.
    pub follow: Option<&'a Schedule>,
    pub progress: &'a dyn Progress,
}

impl Run<'_> {
    fn objective(&self, energy: Energy) -> &Objective {
        match energy {
            Energy::WithPrior => &self.with_prior,
            Energy::Plain => &self.plain,
        }
    }
}

/// What one phase did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct PhaseRun {
    pub rounds: u32,
    /// Whether a round lowered E by less than the tolerance.
    pub converged: bool,
    /// Whether a C-step found the mattes too empty and kept the colour.
    pub color_kept: bool,
}

/// The unknowns of the solve (α, S, C, D) and what it has recorded.
pub(super) struct State {
    pub alpha: Vec<Array2<f32>>,
    pub background: Array3<f32>,
    pub colors: Vec<[f32; 3]>,
    /// The unit D_k the energy uses.
    pub dirs: Vec<[f64; 2]>,
    /// D_k's angles (a low-confidence frame takes the clip's).
    pub used_angles: Vec<f64>,
    pub estimates: Vec<DirectionEstimate>,
    pub clip_direction: DirectionEstimate,
    /// E now, under the energy of the phase running.
    pub e: EnergyTerms,
    pub records: Vec<EnergyRecord>,
    /// Steps undone because they raised E.
    pub reverted: u32,
    /// EM iterations run, which the later phases' records count from.
    pub em_iterations: u32,
    /// α and S at the start of an extrapolated round ([`super::extrapolate`]); the round's
    /// α-step restores from it instead of keeping a copy of its own, so an extrapolated
    /// round holds no more copies of α than a plain one.
    round_start: Option<(Vec<Array2<f32>>, Array3<f32>)>,
    /// A direction step changed E by less than [`DIRECTION_SETTLED_SHARE`] of the
    /// tolerance's share, so the later ones hold D (docs/math.md §1, step 3).
    direction_settled: bool,
    /// C_k and D_k after every C-step and direction step, per phase and round: what a part
    /// of the frame follows.
    pub trace: Vec<PhaseTrace>,
    /// E's sums for the state as it is, so a step recomputes only the ones it changed.
    parts: EnergyParts,
    /// The energy whose ν `parts` was formed with.
    parts_energy: Energy,
    /// The S-step's sums over the frames at the α and C of the state, formed by the
    /// α-step's E for the S-step that follows it (they do not depend on S or D), and
    /// dropped by any step that changes α or C.
    sums: Option<BackgroundSums>,
}

/// The clip-wide quantities one phase of a solve used: per round, C_k after its C-step and
/// D_k's angles after its direction step (empty where the phase has no such step).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PhaseTrace {
    /// Rounds the phase ran.
    pub rounds: u32,
    pub colors: Vec<Vec<[f32; 3]>>,
    pub angles: Vec<Vec<f64>>,
    /// Per extrapolated round, whether its trial was kept.
    pub extrapolated: Vec<bool>,
}

/// What a solve of the whole frame hands to the solves of its tiles ([`super::Follow`]):
/// everything clip-wide that the α- and S-steps, which are local, cannot see from a tile.
#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    /// C⁰ per frame.
    pub initial_colors: Vec<[f32; 3]>,
    /// Whether C⁰ came from the lines and was held (no C-step ran).
    pub color_held: bool,
    /// C refitted by the lines against the EM's S, before the later phases, when it was.
    pub refit_colors: Option<Vec<[f32; 3]>>,
    /// The noise model the prior used (never Auto) and its clip-wide floors.
    pub noise_model: super::noise::NoiseModel,
    pub noise_floors: Option<[f32; 2]>,
    pub noise_ratio: Option<f64>,
    /// Whether the prior was active (so debiasing ran).
    pub sparse: bool,
    /// The phases in the order they ran.
    pub phases: Vec<PhaseTrace>,
    /// The moving-object detector's scale (docs/math.md §19), when it ran.
    pub motion: Option<crate::bake::motion::MotionScale>,
}

impl State {
    /// The state at α⁰, S⁰, C⁰ with D vertical, and its record "init" under the prior.
    pub(super) fn new(
        alpha: Vec<Array2<f32>>,
        background: Array3<f32>,
        colors: Vec<[f32; 3]>,
        run: &Run,
    ) -> State {
        let k = alpha.len();
        let used_angles = vec![0.0f64; k];
        let dirs: Vec<[f64; 2]> = used_angles.iter().map(|&a| direction_vector(a)).collect();
        let mut s = State {
            parts: EnergyParts::new(&EnergyInputs {
                frames: run.frames,
                alpha: &alpha,
                background: &background,
                colors: &colors,
                directions: &dirs,
                objective: &run.with_prior,
            }),
            parts_energy: Energy::WithPrior,
            dirs,
            used_angles,
            alpha,
            background,
            colors,
            estimates: vec![DirectionEstimate::VERTICAL; k],
            clip_direction: DirectionEstimate::VERTICAL,
            e: EnergyTerms {
                data: 0.0,
                smooth_background: 0.0,
                smooth_alpha: 0.0,
                ridge: 0.0,
                sparsity: 0.0,
                total: 0.0,
            },
            records: Vec::new(),
            reverted: 0,
            em_iterations: 0,
            round_start: None,
            direction_settled: false,
            trace: Vec::new(),
            sums: None,
        };
        s.e = s.parts.terms(&run.with_prior);
        s.records.push(EnergyRecord::new(StepName::Init, 0, s.e));
        s
    }

    /// E under `objective` after a change of the state that touched the sums `changed`
    /// names (the others are kept: the same E, bit for bit, as evaluating it whole).
    fn evaluate(&mut self, run: &Run, objective: &Objective, changed: Changed) -> EnergyTerms {
        self.evaluate_known(run, objective, changed, None)
    }

    /// [`State::evaluate`], with the data term given where the step knows it (`data`, from
    /// the S-step's own sums).
    fn evaluate_known(
        &mut self,
        run: &Run,
        objective: &Objective,
        changed: Changed,
        data: Option<f64>,
    ) -> EnergyTerms {
        let inputs = EnergyInputs {
            frames: run.frames,
            alpha: &self.alpha,
            background: &self.background,
            colors: &self.colors,
            directions: &self.dirs,
            objective,
        };
        match data {
            Some(d) => self.parts.update_with_data(&inputs, changed, d),
            None => self.parts.update(&inputs, changed),
        }
        self.parts.terms(objective)
    }

    /// Runs one phase: its rounds of steps, each evaluated, undone if it raised E (unless
    /// it redefines E), and recorded.
    pub(super) fn run(&mut self, phase: &Phase, run: &Run) -> PhaseRun {
        let objective = run.objective(phase.energy);
        let support: Option<Vec<Vec<bool>>> = phase.hold_support.then(|| {
            self.alpha
                .iter()
                .map(|a| a.iter().map(|&v| v > 0.0).collect())
                .collect()
        });
        let em = self.em_iterations;
        let iteration = |round: u32| match phase.numbering {
            Numbering::Round => round,
            Numbering::AfterEm => em + round,
            Numbering::AtEm => em,
        };
        if phase.opening.is_none() && phase.energy != self.parts_energy {
            // The sums follow the new ν; E itself is recorded at the first step, as before.
            self.evaluate(run, objective, Changed::PRIOR);
        }
        self.parts_energy = phase.energy;
        if let Some(name) = phase.opening {
            // Only ν differs between the phases' energies.
            self.e = self.evaluate(run, objective, Changed::PRIOR);
            self.records
                .push(EnergyRecord::new(name, iteration(0), self.e));
        }
        // The α-step forms the S-step's sums where an S-step follows it in the phase.
        let feeds_background = phase.steps.iter().any(|&(s, _)| s == Step::Background);
        self.sums = None;
        let mut out = PhaseRun::default();
        let index = self.trace.len();
        self.trace.push(PhaseTrace::default());
        let followed = run
            .follow
            .map(|f| f.phases.get(index).cloned().unwrap_or_default());
        // A follower runs the rounds its leader ran, and stops early only where its own E
        // stands still.
        let rounds = match &followed {
            Some(t) => phase.rounds.min(t.rounds),
            None => phase.rounds,
        };
        let mut beta = extrapolate::BETA_START;
        for round in 1..=rounds {
            let e_start = self.e.total;
            let extrapolated = phase
                .extrapolate
                .filter(|_| round >= extrapolate::FROM_ROUND);
            self.round_start = extrapolated
                .is_some()
                .then(|| (self.alpha.clone(), self.background.clone()));
            for &(step, name) in &phase.steps {
                if step == Step::Color && round > phase.color_rounds {
                    continue;
                }
                let lead = followed.as_ref().map(|t| (t, round as usize - 1));
                let support = support.as_deref();
                self.take(
                    step,
                    run,
                    objective,
                    support,
                    feeds_background,
                    lead,
                    &mut out,
                );
                self.records
                    .push(EnergyRecord::new(name, iteration(round), self.e));
            }
            if let (Some(name), Some(start)) = (extrapolated, self.round_start.take()) {
                // A follower keeps the trial where its leader kept it, as it takes C and D.
                let led = followed.as_ref().map(|t| {
                    let i = (round - extrapolate::FROM_ROUND) as usize;
                    t.extrapolated.get(i).copied().unwrap_or(false)
                });
                let kept = self.extrapolate(run, objective, start, beta, phase.hold_support, led);
                beta = extrapolate::next_beta(beta, kept);
                self.trace[index].extrapolated.push(kept);
                self.records
                    .push(EnergyRecord::new(name, iteration(round), self.e));
            }
            if phase.reports_progress {
                run.progress.advance(1);
            }
            out.rounds = round;
            let change = (e_start - self.e.total).abs();
            let still = match followed {
                Some(_) => change == 0.0,
                None => change <= run.tolerance * e_start.abs().max(1e-30),
            };
            if still {
                out.converged = true;
                break;
            }
        }
        self.trace[index].rounds = out.rounds;
        out
    }

    /// One step, leaving `self.e` at E after it. With `lead` (the followed phase's trace and
    /// this round's index in it) the C- and direction steps take the leader's values. With
    /// `feeds_background`, the α-step forms the sums of the S-step that follows it.
    #[allow(clippy::too_many_arguments)]
    fn take(
        &mut self,
        step: Step,
        run: &Run,
        objective: &Objective,
        support: Option<&[Vec<bool>]>,
        feeds_background: bool,
        lead: Option<(&PhaseTrace, usize)>,
        out: &mut PhaseRun,
    ) {
        // The sums hold for the α and C they were formed at: the S-step takes them, a
        // direction step leaves them, every other step changes α or C.
        let sums = match step {
            Step::Background => self.sums.take(),
            Step::Direction => None,
            _ => {
                self.sums = None;
                None
            }
        };
        let led_colors = lead.and_then(|(t, r)| t.colors.get(r));
        let led_angles = lead.and_then(|(t, r)| t.angles.get(r));
        match step {
            Step::Color if led_colors.is_some() => {
                self.colors = led_colors.cloned().unwrap_or_default();
                self.e = self.evaluate(run, objective, Changed::COLOR);
            }
            Step::Direction if led_angles.is_some() => {
                self.used_angles = led_angles.cloned().unwrap_or_default();
                self.dirs = self
                    .used_angles
                    .iter()
                    .map(|&a| direction_vector(a))
                    .collect();
                self.e = self.evaluate(run, objective, Changed::DIRECTION);
            }
            Step::Alpha => {
                let step = |s: &mut State| {
                    alpha_step_with(
                        run.frames,
                        &s.background,
                        &s.colors,
                        &s.dirs,
                        &mut s.alpha,
                        objective,
                        run.solver,
                        support,
                    );
                    // One pass over the frames gives both the S-step's sums and, from
                    // them, E's data term at this α and the S the step kept
                    // (docs/math.md §1, step 4).
                    feeds_background.then(|| {
                        let sums = BackgroundSums::gather(run.frames, &s.alpha, &s.colors);
                        let data = sums.data_at(&s.background);
                        s.sums = Some(sums);
                        data
                    })
                };
                if self.round_start.is_some() {
                    // The round's first step: α is still the round's start, which is kept
                    // there, so the step restores from it rather than from a copy of its own.
                    self.undo_if_raised(run, objective, Changed::ALPHA, step, |s| {
                        if let Some((start, _)) = &s.round_start {
                            s.alpha.clone_from(start);
                        }
                    });
                } else {
                    self.guarded(run, objective, Changed::ALPHA, |s| &mut s.alpha, step);
                }
            }
            Step::Background => self.guarded(
                run,
                objective,
                Changed::BACKGROUND,
                |s| &mut s.background,
                |s| {
                    // The step's own sums give the data term at the S it leaves.
                    let sums = sums
                        .unwrap_or_else(|| BackgroundSums::gather(run.frames, &s.alpha, &s.colors));
                    let stats = background_step_from(&sums, &mut s.background, &run.background);
                    Some(stats.data)
                },
            ),
            Step::Color => self.guarded(
                run,
                objective,
                Changed::COLOR,
                |s| &mut s.colors,
                |s| {
                    let all = color_step(
                        run.frames,
                        &s.alpha,
                        &s.background,
                        &mut s.colors,
                        run.per_frame_color,
                        run.c_max,
                    );
                    out.color_kept |= !all;
                    None
                },
            ),
            // D has settled: holding it changes E by nothing a step could see, and spares
            // the FFT of every frame.
            Step::Direction if self.direction_settled => {}
            Step::Direction => {
                let e_before = self.e.total;
                self.used_angles = self.estimate_directions(run.min_confidence);
                self.dirs = self
                    .used_angles
                    .iter()
                    .map(|&a| direction_vector(a))
                    .collect();
                self.e = self.evaluate(run, objective, Changed::DIRECTION);
                self.direction_settled = (e_before - self.e.total).abs()
                    <= DIRECTION_SETTLED_SHARE * run.tolerance * e_before.abs();
            }
            Step::RobustBackground => {
                self.background =
                    robust_background(run.frames, &self.alpha, &self.colors, &self.background);
                self.e = self.evaluate(run, objective, Changed::BACKGROUND);
            }
        }
        if let Some(t) = self.trace.last_mut() {
            match step {
                Step::Color => t.colors.push(self.colors.clone()),
                Step::Direction => t.angles.push(self.used_angles.clone()),
                _ => {}
            }
        }
    }

    /// The trial at the end of an extrapolated round that started at `start`: the state
    /// moves to it if that lowers E, and stays otherwise; with `led`, the leader's decision
    /// is taken instead. Returns whether the state moved.
    fn extrapolate(
        &mut self,
        run: &Run,
        objective: &Objective,
        start: (Vec<Array2<f32>>, Array3<f32>),
        beta: f32,
        hold_support: bool,
        led: Option<bool>,
    ) -> bool {
        self.sums = None;
        if led == Some(false) {
            return false;
        }
        let (mut alpha, mut background) = start;
        extrapolate::trial_into(
            &mut alpha,
            &mut background,
            &self.alpha,
            &self.background,
            beta,
            hold_support,
        );
        std::mem::swap(&mut self.alpha, &mut alpha);
        std::mem::swap(&mut self.background, &mut background);
        let parts_before = self.parts.clone();
        let e_new = self.evaluate(run, objective, Changed::ALPHA_AND_BACKGROUND);
        if led == Some(true) || e_new.total < self.e.total {
            self.e = e_new;
            true
        } else {
            self.alpha = alpha;
            self.background = background;
            self.parts = parts_before;
            false
        }
    }

    /// Runs `step` on the part of the state it changes, and restores that part (counting
    /// it) if E rose: a step minimises E over its own variables, so a rise can only be f32
    /// round-off in a step that had nothing left to gain.
    fn guarded<T: Clone>(
        &mut self,
        run: &Run,
        objective: &Objective,
        changed: Changed,
        part: fn(&mut State) -> &mut T,
        step: impl FnOnce(&mut State) -> Option<f64>,
    ) {
        let before = part(self).clone();
        self.undo_if_raised(run, objective, changed, step, |s| *part(s) = before);
    }

    /// Runs `step`, and if E rose, runs `undo` (which puts back what the step changed),
    /// restores E's sums and counts it. A step that returns the data term it leaves (the
    /// α- and S-steps, from the S-step's sums) spares E's pass over the frames.
    fn undo_if_raised(
        &mut self,
        run: &Run,
        objective: &Objective,
        changed: Changed,
        step: impl FnOnce(&mut State) -> Option<f64>,
        undo: impl FnOnce(&mut State),
    ) {
        let parts_before = self.parts.clone();
        let data = step(self);
        let e_new = self.evaluate_known(run, objective, changed, data);
        if e_new.total > self.e.total {
            undo(self);
            self.sums = None;
            self.parts = parts_before;
            self.reverted += 1;
        } else {
            self.e = e_new;
        }
    }

    /// Sets C between phases (the colour refitted by the lines against the solved S,
    /// docs/math.md §1 step 1) and E's data term with it. The next phase starts a new energy
    /// (debiasing drops ν, the robust background an L1 S), and its first record says so.
    pub(super) fn set_colors(&mut self, colors: Vec<[f32; 3]>, run: &Run) {
        self.colors = colors;
        self.sums = None;
        let objective = run.objective(self.parts_energy);
        self.e = self.evaluate(run, objective, Changed::COLOR);
    }

    /// Sets the per-frame and clip directions from α, and returns the angles D_k would take
    /// (a frame below `min_confidence` takes the clip's); D_k itself is left as it is.
    pub(super) fn estimate_directions(&mut self, min_confidence: f64) -> Vec<f64> {
        let (est, clip, used) = estimate_directions(&self.alpha, min_confidence);
        self.estimates = est;
        self.clip_direction = clip;
        used
    }
}

/// Per-frame directions from α, and the D_k the energy will use: a frame below
/// `min_confidence` takes the clip's direction.
fn estimate_directions(
    alpha: &[Array2<f32>],
    min_confidence: f64,
) -> (Vec<DirectionEstimate>, DirectionEstimate, Vec<f64>) {
    let (h, w) = alpha[0].dim();
    let est: Vec<DirectionEstimate> = alpha
        .par_iter()
        .map_init(|| DirectionFinder::new(w, h), |f, a| f.estimate(a))
        .collect();
    let (clip, used) = used_angles(&est, min_confidence);
    (est, clip, used)
}

/// The clip's direction from the per-frame estimates, and the angle D_k of every frame: its
/// own, unless its confidence is below `min_confidence`, where it takes the clip's (or
/// vertical, when the clip's is no better).
pub fn used_angles(
    est: &[DirectionEstimate],
    min_confidence: f64,
) -> (DirectionEstimate, Vec<f64>) {
    let clip = clip_direction(est);
    let clip_angle = if clip.confidence >= min_confidence {
        clip.angle_deg
    } else {
        0.0
    };
    let used = est
        .iter()
        .map(|e| {
            if e.confidence >= min_confidence {
                e.angle_deg
            } else {
                clip_angle
            }
        })
        .collect();
    (clip, used)
}
