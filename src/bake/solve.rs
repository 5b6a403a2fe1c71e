//! The rain solver: alternating minimisation ("EM") of the paper's energy (docs/math.md §1, eq. 1)
//!
//! ```text
//! E(α, S, C) = Σ_k Σ_i Σ_j ( I_ijk − (1 − α_ik) S_ij − α_ik C_j )²      data
//!            + λ Σ_i Σ_j ‖∇S_ij‖²                                        smooth_background
//!            + μ Σ_k Σ_i ( D_k · ∇α_ik )²                                smooth_alpha
//!            + ε Σ_k Σ_i α_ik²                                           ridge
//!            + ν Σ_k Σ_i α_ik                                            sparsity
//! ```
//!
//! The ridge term is the `ε I` of docs/math.md's α normal equations written into the energy, so
//! that the α-step minimises exactly the energy that is reported (ε = 1e-6 makes it
//! negligible; it keeps α finite where a_i = 0).
//!
//! # The sparsity prior (docs/math.md §9, an extension beyond §1)
//!
//! The paper's energy (ν = 0) is degenerate on real footage. Whenever S lies below the
//! darkest observation of a pixel, every I between S and C is explained exactly by a
//! fractional α, so lowering S and letting α absorb every temporal variation (sensor noise,
//! moving foliage, compression) lowers the data term by as much as the scene varies; on a
//! real 16-frame clip (NTURain a1) the background came out 21.3 dB Y-PSNR against 40.5 dB
//! for the plain temporal median. Rain is *sparse*: most pixels of most frames carry none.
//! The linear prior ν Σ α (an L1 penalty, α ≥ 0) says so: it costs ν per unit of α, so a
//! pixel only takes rain when its evidence b_i = Σ_j (C_j − S_ij)(I_ijk − S_ij) exceeds
//! ν/2 (the α-step's b_i becomes b_i − ν/2; S- and C-steps do not see it, since α is fixed
//! there). ν must scale with the footage, so it is set once, before the first step, from a
//! robust noise estimate per pixel ([`sparsity_weights`], [`NoiseModel`], chosen per clip), as
//! κ = [`SolveSettings::sparsity`] (default 4) robust standard deviations. ν is a constant
//! of the energy for the whole solve, so every non-direction step still never raises E, and
//! the term is reported on its own ([`EnergyRecord::sparsity`]). κ = 0 gives the paper's
//! energy exactly (and skips the two phases below).
//!
//! # Debiasing
//!
//! The L1 prior shrinks every α by ν/(2a), and the S-step then reads the shrunk rain as
//! background. So after the sparse solve the paper's energy (ν = 0) is minimised again for
//! [`SolveSettings::debias_iterations`] rounds of α-, S- and C-steps, with α held at 0
//! outside the support the sparse solve found (the "relaxed lasso"). Held support keeps the
//! degenerate trade away from the frames that rain missed, which anchor S. The energy's
//! definition changes at the step recorded as "debias" (ν drops out); within the phase E
//! never rises.
//!
//! # Robust background
//!
//! Real footage breaks the static-camera model a little everywhere (drift of a pixel or two,
//! leaves in wind), and a least-squares S is then the *mean* of the samples that rain
//! missed, while a median is what stays sharp. With
//! [`SolveSettings::robust_background`] the solve ends with S minimising the data term's L1
//! form `Σ_k |I_ijk − (1 − α_ik) S_ij − α_ik C_jk|` per pixel and channel: the weighted
//! median of the de-rained samples ([`robust_background`]). With exact α every de-rained
//! sample is S itself, so on footage that fits the model it changes nothing; a last α-step
//! (on the same support) then fits α to the new S. The step recorded as
//! "robust-background" changes the objective for S, so E may rise there.
//!
//! # Discretisation
//!
//! * ∇S uses forward differences between 4-neighbours that both lie inside the image (each
//!   pair once), so its normal-equation operator is the graph Laplacian L with Neumann
//!   boundaries.
//! * D·∇α uses bilinear taps: `(Gα)_r = α(r + D) − α(r)`, with α(r + D) interpolated
//!   bilinearly from the four pixels around `r + D` (|dx|, |dy| ≤ 1). A row r of G exists
//!   only where every tap with non-zero weight lies inside the image. For vertical D this is
//!   the plain forward difference `α(x, y + 1) − α(x, y)`.
//!
//! # Steps (docs/math.md §1)
//!
//! 1. S⁰ = temporal median, D = vertical, C⁰ from clearly brighter pixels, α⁰ the per-pixel
//!    minimiser with μ = 0, clamped.
//! 2. α-step: per frame (rayon over frames) the box-constrained quadratic
//!    `(diag(a) + μGᵀG + εI) α = b`, `0 ≤ α ≤ 1`, solved by projected successive
//!    over-relaxation (PSOR), warm-started. Each coordinate update exactly or over-relaxedly
//!    minimises the convex quadratic along that coordinate and projects onto [0, 1], so the
//!    frame's energy never rises, and the fixed point satisfies the KKT conditions.
//! 3. direction step: D_k from the spectrum of α_k ([`crate::bake::direction`]).
//! 4. S-step: per channel `(diag(w) + λL) S_j = r_j` by Jacobi-preconditioned conjugate
//!    gradients warm-started from the previous S (CG lowers the quadratic at every
//!    iteration; pixels with w = 0 take their neighbours' value through L).
//! 5. C-step: the closed-form least-squares colour, clamped to `[0, max(1, max I)]` (the exact
//!    minimiser over that interval, since E is a separate 1-D quadratic per channel); the
//!    bound stops the scale drift between α and C that the α-smoothness term favours.
//!
//! After every step the energy is evaluated in f64 and recorded. A non-direction step whose
//! energy came out higher than before (only possible through f32 round-off in a step that
//! had nothing left to gain) is undone and noted, so the recorded energy never rises except
//! at direction steps, which change the energy's definition.

use crate::bake::direction::{
    DirectionEstimate, DirectionFinder, MIN_CONFIDENCE, clip_direction, direction_vector,
};
use crate::bake::median::temporal_median;
use crate::progress::Progress;
use ndarray::{Array2, Array3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::sync::Arc;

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
    /// debiasing and robust phases.
    ///
    /// The energy keeps falling slowly long after S has settled: α and C trade scale along
    /// a shallow valley (μ and the sparsity prior favour smaller α, so C creeps up towards
    /// its bound). On the sample clips of `data/` the α error is lowest at 3–4 iterations
    /// (heavy clip: α RMSE 0.011 at 4, 0.028 at 8, background 50.0 and 53.1 dB; light clip
    /// α RMSE 0.0019 at 4), and each iteration costs about a ninth of the solve, so the
    /// default stops at 4.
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
    /// Cap on conjugate-gradient iterations per channel in one S-step.
    pub background_iterations: u32,
    /// The S-step stops at this relative residual ‖r‖/‖b‖.
    pub background_tolerance: f64,
    /// A pixel is "clearly brighter" for C⁰ when its mean channel exceeds S⁰ by this much.
    pub init_color_threshold: f64,
    /// C⁰ is this percentile (0..1) of the clearly brighter pixels, per channel.
    pub init_color_percentile: f64,
    /// A frame whose direction confidence is below this uses the clip's direction.
    pub direction_min_confidence: f64,
    /// Solve one rain colour per frame (C_jk) instead of one for the clip.
    pub per_frame_color: bool,
    /// Re-estimate D_k after every α-step (otherwise D stays vertical).
    pub update_direction: bool,
    /// κ of the sparsity prior ν Σ α (module docs; beyond docs/math.md §1): unless
    /// `sparsity_weight` is given, ν_i/2 is κ robust standard deviations of pixel i's rain
    /// evidence ([`sparsity_weights`]). 0 gives the paper's energy exactly.
    ///
    /// Default 4: on the synthetic clips of `data/` κ = 3…4 keeps the heavy clip's
    /// background above 52 dB and the light clip's α error below the per-pixel baseline,
    /// and on real footage (NTURain a1, with [`NoiseModel::SceneMotion`]) κ = 4 is the
    /// smallest value whose background is no worse than the temporal median.
    pub sparsity: f64,
    /// ν itself. [`solve`] fills it from `sparsity` when None; the energy and the α-step
    /// read it from here (None counts as 0, the paper's energy).
    pub sparsity_weight: Option<f64>,
    /// ν_i per pixel (row-major), which overrides `sparsity_weight`; [`solve`] fills it
    /// from [`sparsity_weights`] when `sparsity_weight` is None. Not serialised.
    #[serde(skip)]
    pub sparsity_map: Option<Arc<Vec<f32>>>,
    /// Debiasing iterations after a sparse solve (module docs, "Debiasing"): α re-solved with
    /// ν = 0 on the support the sparse solve found, then S and C. 0 skips the phase; it
    /// never runs when the solve had no sparsity prior.
    pub debias_iterations: u32,
    /// How the sparsity prior reads each pixel's noise ([`NoiseModel`]).
    pub noise: NoiseModel,
    /// Finish with the robust background (module docs, "Robust background"): S becomes the
    /// per-pixel weighted median of the de-rained samples, the minimiser of the data term's
    /// L1 form, followed by one α-step against it.
    pub robust_background: bool,
}

impl Default for SolveSettings {
    fn default() -> Self {
        SolveSettings {
            lambda: 1.0 / 20.0,
            mu: 1.0 / 4.0,
            max_iterations: 4,
            tolerance: 1e-3,
            epsilon: 1e-6,
            alpha_sweeps: 5,
            alpha_tolerance: 1e-3,
            alpha_relaxation: 1.5,
            background_iterations: 50,
            background_tolerance: 1e-5,
            init_color_threshold: 0.02,
            init_color_percentile: 0.99,
            direction_min_confidence: MIN_CONFIDENCE,
            per_frame_color: false,
            update_direction: true,
            sparsity: 4.0,
            sparsity_weight: None,
            sparsity_map: None,
            debias_iterations: 2,
            noise: NoiseModel::Static,
            robust_background: true,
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
        if !(0.0..=1.0).contains(&self.init_color_percentile) {
            return bad("init_color_percentile", self.init_color_percentile);
        }
        Ok(())
    }

    /// ν_i of the sparsity prior at pixel i as the energy uses it: the map, else the
    /// scalar, else 0.
    #[inline]
    pub fn nu_at(&self, i: usize) -> f32 {
        match &self.sparsity_map {
            Some(m) => m[i],
            None => self.sparsity_weight.unwrap_or(0.0) as f32,
        }
    }

    fn has_sparsity(&self) -> bool {
        self.sparsity_map.is_some() || self.sparsity_weight.is_some_and(|v| v > 0.0)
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

/// The terms of E for one state (docs/math.md §1, eq. 1, plus the ridge ε‖α‖²).
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct EnergyTerms {
    pub data: f64,
    pub smooth_background: f64,
    pub smooth_alpha: f64,
    pub ridge: f64,
    /// ν Σ α, the sparsity prior (module docs; beyond docs/math.md §1).
    pub sparsity: f64,
    /// data + smooth_background + smooth_alpha + ridge + sparsity.
    pub total: f64,
}

/// E after one step of the solve.
#[derive(Clone, Debug, Serialize)]
pub struct EnergyRecord {
    /// "init", "alpha", "direction", "background" or "color".
    pub step: String,
    /// EM iteration (0 for "init").
    pub iteration: u32,
    pub total: f64,
    pub data: f64,
    pub smooth_background: f64,
    pub smooth_alpha: f64,
    /// ε Σ α², the α-system's ridge written into E (part of `total`).
    pub ridge: f64,
    /// ν Σ α, the sparsity prior (part of `total`; beyond docs/math.md §1).
    pub sparsity: f64,
}

impl EnergyRecord {
    fn new(step: &str, iteration: u32, e: EnergyTerms) -> EnergyRecord {
        EnergyRecord {
            step: step.to_string(),
            iteration,
            total: e.total,
            data: e.data,
            smooth_background: e.smooth_background,
            smooth_alpha: e.smooth_alpha,
            ridge: e.ridge,
            sparsity: e.sparsity,
        }
    }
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
}

/// Row-major samples of an array, borrowed when it is already contiguous.
fn samples3(a: &Array3<f32>) -> Cow<'_, [f32]> {
    match a.as_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(a.iter().copied().collect()),
    }
}

fn samples2(a: &Array2<f32>) -> Cow<'_, [f32]> {
    match a.as_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(a.iter().copied().collect()),
    }
}

/// The directional difference G = D·∇ with bilinear taps (see the module docs).
#[derive(Clone, Copy, Debug)]
pub struct DirectionalDifference {
    /// (dx, dy, weight) of each tap; taps with zero weight are left out.
    taps: [(isize, isize, f64); 4],
    count: usize,
    /// GᵀG's interior stencil, indexed [oy + 1][ox + 1].
    stencil: [[f64; 3]; 3],
}

impl DirectionalDifference {
    /// G for the unit direction of fall `d = (dx, dy)` in pixel coordinates.
    pub fn new(d: [f64; 2]) -> DirectionalDifference {
        let (ax, ay) = (d[0].abs().min(1.0), d[1].abs().min(1.0));
        let sx = if d[0] < 0.0 { -1 } else { 1 };
        let sy = if d[1] < 0.0 { -1 } else { 1 };
        let all = [
            (0, 0, (1.0 - ax) * (1.0 - ay) - 1.0),
            (sx, 0, ax * (1.0 - ay)),
            (0, sy, (1.0 - ax) * ay),
            (sx, sy, ax * ay),
        ];
        let mut taps = [(0, 0, 0.0); 4];
        let mut count = 0;
        for (i, t) in all.iter().enumerate() {
            if i == 0 || t.2.abs() > 1e-12 {
                taps[count] = *t;
                count += 1;
            }
        }
        let mut stencil = [[0.0; 3]; 3];
        for p in &taps[..count] {
            for q in &taps[..count] {
                let (ox, oy) = (q.0 - p.0, q.1 - p.1);
                stencil[(oy + 1) as usize][(ox + 1) as usize] += p.2 * q.2;
            }
        }
        DirectionalDifference {
            taps,
            count,
            stencil,
        }
    }

    fn taps(&self) -> &[(isize, isize, f64)] {
        &self.taps[..self.count]
    }

    /// Whether G has a row at pixel (x, y) of a w × h image.
    fn has_row(&self, x: isize, y: isize, w: isize, h: isize) -> bool {
        self.taps().iter().all(|&(tx, ty, _)| {
            let (u, v) = (x + tx, y + ty);
            u >= 0 && v >= 0 && u < w && v < h
        })
    }

    /// The rectangle of pixels that have a row of G: x in `x0..x1`, y in `y0..y1`.
    fn row_range(&self, w: usize, h: usize) -> (usize, usize, usize, usize) {
        let (mut x0, mut x1, mut y0, mut y1) = (0isize, w as isize, 0isize, h as isize);
        for &(tx, ty, _) in self.taps() {
            x0 = x0.max(-tx);
            x1 = x1.min(w as isize - tx);
            y0 = y0.max(-ty);
            y1 = y1.min(h as isize - ty);
        }
        let c = |v: isize| v.max(0) as usize;
        (c(x0), c(x1).max(c(x0)), c(y0), c(y1).max(c(y0)))
    }

    /// ‖Gα‖² for one row-major w × h matte, in f64.
    pub fn norm_sq(&self, alpha: &[f32], w: usize, h: usize) -> f64 {
        let (x0, x1, y0, y1) = self.row_range(w, h);
        // Four taps always (unused ones weigh 0 at offset 0), so the inner loop is
        // branch-free; f32 products summed per row in f64.
        let mut off = [0isize; 4];
        let mut wt = [0.0f32; 4];
        for (n, &(tx, ty, c)) in self.taps().iter().enumerate() {
            off[n] = ty * w as isize + tx;
            wt[n] = c as f32;
        }
        let mut acc = 0.0f64;
        for y in y0..y1 {
            let base = (y * w) as isize;
            let row = |o: isize| {
                let start = (base + o + x0 as isize) as usize;
                &alpha[start..start + (x1 - x0)]
            };
            let (r0, r1, r2, r3) = (row(off[0]), row(off[1]), row(off[2]), row(off[3]));
            let mut racc = 0.0f64;
            for (((&p0, &p1), &p2), &p3) in r0.iter().zip(r1).zip(r2).zip(r3) {
                let g = wt[0] * p0 + wt[1] * p1 + wt[2] * p2 + wt[3] * p3;
                racc += (g * g) as f64;
            }
            acc += racc;
        }
        acc
    }

    /// Row i of GᵀG at a border pixel: (diagonal, Σ_{j≠i} (GᵀG)_ij α_j).
    fn border_row(&self, alpha: &[f32], x: isize, y: isize, w: isize, h: isize) -> (f64, f64) {
        let mut diag = 0.0;
        let mut full = 0.0;
        for &(px, py, cp) in self.taps() {
            let (rx, ry) = (x - px, y - py);
            if !self.has_row(rx, ry, w, h) {
                continue;
            }
            diag += cp * cp;
            let g: f64 = self
                .taps()
                .iter()
                .map(|&(qx, qy, cq)| cq * alpha[((ry + qy) * w + rx + qx) as usize] as f64)
                .sum();
            full += cp * g;
        }
        let own = alpha[(y * w + x) as usize] as f64;
        (diag, full - diag * own)
    }

    /// (GᵀG α) for a row-major matte, in f64 (used for gradients and checks).
    pub fn apply_normal(&self, alpha: &[f64], w: usize, h: usize, out: &mut [f64]) {
        let (wi, hi) = (w as isize, h as isize);
        out.iter_mut().for_each(|v| *v = 0.0);
        for y in 0..hi {
            for x in 0..wi {
                if !self.has_row(x, y, wi, hi) {
                    continue;
                }
                let g: f64 = self
                    .taps()
                    .iter()
                    .map(|&(tx, ty, c)| c * alpha[((y + ty) * wi + x + tx) as usize])
                    .sum();
                for &(tx, ty, c) in self.taps() {
                    out[((y + ty) * wi + x + tx) as usize] += c * g;
                }
            }
        }
    }
}

/// One frame's α-step problem (docs/math.md §1, step 2): minimise
/// `q(α) = Σ_i ((a_i + ε) α_i² − 2 b_i α_i) + μ ‖Gα‖²` over `0 ≤ α ≤ 1`, which is that
/// frame's share of E up to a constant.
pub struct AlphaProblem {
    pub width: usize,
    pub height: usize,
    /// a_i + ε.
    diag: Vec<f32>,
    b: Vec<f32>,
    mu: f64,
    op: DirectionalDifference,
}

impl AlphaProblem {
    /// Builds frame k's problem from I_k, S, C_k and D_k (docs/math.md §1: a_i = Σ_j (C_j −
    /// S_ij)², b_i = Σ_j (C_j − S_ij)(I_ijk − S_ij)).
    pub fn new(
        frame: &Array3<f32>,
        background: &Array3<f32>,
        color: [f32; 3],
        direction: [f64; 2],
        settings: &SolveSettings,
    ) -> AlphaProblem {
        let (h, w, _) = frame.dim();
        let img = samples3(frame);
        let bg = samples3(background);
        let eps = settings.epsilon as f32;
        let mut diag = vec![0.0f32; w * h];
        let mut b = vec![0.0f32; w * h];
        for i in 0..w * h {
            let (mut ai, mut bi) = (0.0f32, 0.0f32);
            for j in 0..3 {
                let s = bg[3 * i + j];
                let cs = color[j] - s;
                ai += cs * cs;
                bi += cs * (img[3 * i + j] - s);
            }
            diag[i] = ai + eps;
            // The sparsity prior ν_i α_i is linear in α: it shifts b by ν_i/2.
            b[i] = bi - 0.5 * settings.nu_at(i);
        }
        AlphaProblem {
            width: w,
            height: h,
            diag,
            b,
            mu: settings.mu,
            op: DirectionalDifference::new(direction),
        }
    }

    /// Holds α_i at 0 wherever `support[i]` is false (the debiasing phase, module docs):
    /// b_i becomes hugely negative there, so every projected update lands on the bound 0
    /// and the term −2 b_i α_i stays exactly 0. α must be 0 there on entry.
    pub fn restrict_to(&mut self, support: &[bool]) {
        for (b, &on) in self.b.iter_mut().zip(support) {
            if !on {
                *b = -1e30;
            }
        }
    }

    /// q(α) in f64.
    pub fn cost(&self, alpha: &[f32]) -> f64 {
        let mut acc = 0.0;
        for ((&a, &d), &b) in alpha.iter().zip(&self.diag).zip(&self.b) {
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

/// The same per-frame α problem solved by argmin's L-BFGS (More–Thuente line search) for
/// comparison with [`AlphaProblem::solve_psor`]. L-BFGS is unconstrained, so the box is a
/// quadratic penalty `penalty · Σ (min(α, 0)² + max(α − 1, 0)²)` and the result is clamped.
pub fn solve_alpha_lbfgs(
    problem: &AlphaProblem,
    alpha0: &[f32],
    max_iters: u64,
    penalty: f64,
) -> Result<Vec<f32>, String> {
    use argmin::core::{CostFunction, Error, Executor, Gradient};
    use argmin::solver::linesearch::MoreThuenteLineSearch;
    use argmin::solver::quasinewton::LBFGS;
    use ndarray::Array1;

    struct Penalised<'a> {
        p: &'a AlphaProblem,
        penalty: f64,
    }
    impl CostFunction for Penalised<'_> {
        type Param = Array1<f64>;
        type Output = f64;
        fn cost(&self, x: &Array1<f64>) -> Result<f64, Error> {
            let a: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            let mut pen = 0.0;
            let mut exact = 0.0;
            for (i, &v) in x.iter().enumerate() {
                let d = self.p.diag[i] as f64;
                exact += d * v * v - 2.0 * self.p.b[i] as f64 * v;
                let o = if v < 0.0 {
                    v
                } else if v > 1.0 {
                    v - 1.0
                } else {
                    0.0
                };
                pen += o * o;
            }
            let smooth = self.p.mu * self.p.op.norm_sq(&a, self.p.width, self.p.height);
            Ok(exact + smooth + self.penalty * pen)
        }
    }
    impl Gradient for Penalised<'_> {
        type Param = Array1<f64>;
        type Gradient = Array1<f64>;
        fn gradient(&self, x: &Array1<f64>) -> Result<Array1<f64>, Error> {
            let xs = x.as_slice().expect("contiguous");
            let mut g = vec![0.0; xs.len()];
            self.p.gradient(xs, &mut g);
            for (gi, &v) in g.iter_mut().zip(xs) {
                if v < 0.0 {
                    *gi += 2.0 * self.penalty * v;
                } else if v > 1.0 {
                    *gi += 2.0 * self.penalty * (v - 1.0);
                }
            }
            Ok(Array1::from(g))
        }
    }
    let x0 = Array1::from_iter(alpha0.iter().map(|&v| v as f64));
    let solver = LBFGS::new(MoreThuenteLineSearch::new(), 7);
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
    let best = res
        .state
        .best_param
        .ok_or_else(|| "L-BFGS returned no parameters".to_string())?;
    Ok(best.iter().map(|&v| (v as f32).clamp(0.0, 1.0)).collect())
}

/// E for a state with one rain colour for the clip; `directions` are the unit D_k.
/// Panics if the slices' lengths differ from the frame count.
pub fn energy(
    frames: &[Array3<f32>],
    alpha: &[Array2<f32>],
    background: &Array3<f32>,
    color: [f32; 3],
    directions: &[[f64; 2]],
    settings: &SolveSettings,
) -> EnergyTerms {
    let colors = vec![color; frames.len()];
    energy_with_frame_colors(frames, alpha, background, &colors, directions, settings)
}

/// E with one rain colour per frame (docs/math.md §1 allows C_jk).
pub fn energy_with_frame_colors(
    frames: &[Array3<f32>],
    alpha: &[Array2<f32>],
    background: &Array3<f32>,
    colors: &[[f32; 3]],
    directions: &[[f64; 2]],
    settings: &SolveSettings,
) -> EnergyTerms {
    let k = frames.len();
    assert!(
        alpha.len() == k && colors.len() == k && directions.len() == k,
        "energy: {} frames but {} mattes, {} colours, {} directions",
        k,
        alpha.len(),
        colors.len(),
        directions.len()
    );
    let (h, w, _) = background.dim();
    let bg = samples3(background);
    let per_frame: Vec<(f64, f64, f64, f64)> = (0..k)
        .into_par_iter()
        .map(|f| {
            let img = samples3(&frames[f]);
            let a = samples2(&alpha[f]);
            let c = colors[f];
            let mut data = 0.0f64;
            let mut ridge = 0.0f64;
            let mut sum = 0.0f64;
            let sparse = settings.has_sparsity();
            for i in 0..w * h {
                let ai = a[i] as f64;
                ridge += ai * ai;
                if sparse {
                    sum += settings.nu_at(i) as f64 * ai;
                }
                for j in 0..3 {
                    // docs/math.md §1, eq. 1, data term.
                    let r = img[3 * i + j] as f64
                        - (1.0 - ai) * bg[3 * i + j] as f64
                        - ai * c[j] as f64;
                    data += r * r;
                }
            }
            let smooth = DirectionalDifference::new(directions[f]).norm_sq(&a, w, h);
            (data, smooth, ridge, sum)
        })
        .collect();
    let data: f64 = per_frame.iter().map(|t| t.0).sum();
    let smooth_alpha = settings.mu * per_frame.iter().map(|t| t.1).sum::<f64>();
    let ridge = settings.epsilon * per_frame.iter().map(|t| t.2).sum::<f64>();
    let sparsity = per_frame.iter().map(|t| t.3).sum::<f64>();
    let mut grad = 0.0f64;
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            for j in 0..3 {
                let s = bg[3 * i + j] as f64;
                if x + 1 < w {
                    let d = bg[3 * (i + 1) + j] as f64 - s;
                    grad += d * d;
                }
                if y + 1 < h {
                    let d = bg[3 * (i + w) + j] as f64 - s;
                    grad += d * d;
                }
            }
        }
    }
    let smooth_background = settings.lambda * grad;
    EnergyTerms {
        data,
        smooth_background,
        smooth_alpha,
        ridge,
        sparsity,
        total: data + smooth_background + smooth_alpha + ridge + sparsity,
    }
}

/// Work done by one α-step.
#[derive(Clone, Copy, Debug, Default)]
pub struct AlphaStats {
    /// Most PSOR sweeps any frame needed.
    pub max_sweeps: u32,
    /// Largest last-sweep change over the frames (≤ tolerance when all converged).
    pub max_change: f64,
}

/// The α-step (docs/math.md §1, step 2) for every frame, rayon-parallel over frames, warm-started
/// from `alpha`.
pub fn alpha_step(
    frames: &[Array3<f32>],
    background: &Array3<f32>,
    colors: &[[f32; 3]],
    directions: &[[f64; 2]],
    alpha: &mut [Array2<f32>],
    settings: &SolveSettings,
) -> AlphaStats {
    alpha_step_on(
        frames, background, colors, directions, alpha, settings, None,
    )
}

/// The α-step with α held at 0 outside `support` (per frame, row-major) when given.
fn alpha_step_on(
    frames: &[Array3<f32>],
    background: &Array3<f32>,
    colors: &[[f32; 3]],
    directions: &[[f64; 2]],
    alpha: &mut [Array2<f32>],
    settings: &SolveSettings,
    support: Option<&[Vec<bool>]>,
) -> AlphaStats {
    let stats: Vec<(u32, f64)> = alpha
        .par_iter_mut()
        .enumerate()
        .map(|(k, a)| {
            let mut p =
                AlphaProblem::new(&frames[k], background, colors[k], directions[k], settings);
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
            p.solve_psor(
                s,
                settings.alpha_sweeps,
                settings.alpha_tolerance,
                settings.alpha_relaxation,
            )
        })
        .collect();
    AlphaStats {
        max_sweeps: stats.iter().map(|s| s.0).max().unwrap_or(0),
        max_change: stats.iter().map(|s| s.1).fold(0.0, f64::max),
    }
}

/// α⁰: each frame's per-pixel minimiser with μ = 0, clamped (docs/math.md §1, step 1).
pub fn initial_alpha(
    frames: &[Array3<f32>],
    background: &Array3<f32>,
    colors: &[[f32; 3]],
    settings: &SolveSettings,
) -> Vec<Array2<f32>> {
    let (h, w, _) = background.dim();
    frames
        .par_iter()
        .enumerate()
        .map(|(k, f)| {
            let p = AlphaProblem::new(f, background, colors[k], [0.0, 1.0], settings);
            Array2::from_shape_vec((h, w), p.pointwise()).expect("shape")
        })
        .collect()
}

/// Work done by one S-step.
#[derive(Clone, Copy, Debug, Default)]
pub struct BackgroundStats {
    /// Most CG iterations any channel needed.
    pub iterations: u32,
    /// Largest final relative residual over the channels.
    pub relative_residual: f64,
}

/// The S-step (docs/math.md §1, step 4): per channel `(diag(w) + λL) S_j = r_j`,
/// `w_i = Σ_k (1 − α_ik)²`, `r_ij = Σ_k (1 − α_ik)(I_ijk − α_ik C_jk)`, by Jacobi-
/// preconditioned CG warm-started from `background`.
pub fn background_step(
    frames: &[Array3<f32>],
    alpha: &[Array2<f32>],
    colors: &[[f32; 3]],
    background: &mut Array3<f32>,
    settings: &SolveSettings,
) -> BackgroundStats {
    let (h, w, _) = background.dim();
    let n = w * h;
    let imgs: Vec<Cow<[f32]>> = frames.iter().map(samples3).collect();
    let alphas: Vec<Cow<[f32]>> = alpha.iter().map(samples2).collect();
    // w_i and r_ij, accumulated in f64 per row.
    let mut weight = vec![0.0f64; n];
    let mut rhs = vec![[0.0f64; 3]; n];
    weight
        .par_chunks_mut(w)
        .zip(rhs.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (wrow, rrow))| {
            for (k, img) in imgs.iter().enumerate() {
                let c = colors[k];
                for x in 0..w {
                    let i = y * w + x;
                    let a = alphas[k][i] as f64;
                    let om = 1.0 - a;
                    wrow[x] += om * om;
                    for j in 0..3 {
                        rrow[x][j] += om * (img[3 * i + j] as f64 - a * c[j] as f64);
                    }
                }
            }
        });
    let bg = samples3(background).into_owned();
    let solved: Vec<(Vec<f64>, u32, f64)> = (0..3)
        .into_par_iter()
        .map(|j| {
            let b: Vec<f64> = rhs.iter().map(|r| r[j]).collect();
            let x0: Vec<f64> = (0..n).map(|i| bg[3 * i + j] as f64).collect();
            screened_poisson_cg(
                &weight,
                &b,
                x0,
                w,
                h,
                settings.lambda,
                settings.background_iterations,
                settings.background_tolerance,
            )
        })
        .collect();
    let mut stats = BackgroundStats::default();
    if background.as_slice().is_none() {
        *background = background.as_standard_layout().to_owned();
    }
    let dst = background.as_slice_mut().expect("standard layout");
    for (j, (x, it, res)) in solved.into_iter().enumerate() {
        stats.iterations = stats.iterations.max(it);
        stats.relative_residual = stats.relative_residual.max(res);
        for i in 0..n {
            dst[3 * i + j] = x[i] as f32;
        }
    }
    stats
}

/// Applies (diag(w) + λL) with L the 4-neighbour Neumann graph Laplacian.
fn apply_screened(weight: &[f64], x: &[f64], w: usize, h: usize, lambda: f64, out: &mut [f64]) {
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (xx, o) in row.iter_mut().enumerate() {
            let i = y * w + xx;
            let xi = x[i];
            let mut lap = 0.0;
            if xx > 0 {
                lap += xi - x[i - 1];
            }
            if xx + 1 < w {
                lap += xi - x[i + 1];
            }
            if y > 0 {
                lap += xi - x[i - w];
            }
            if y + 1 < h {
                lap += xi - x[i + w];
            }
            *o = weight[i] * xi + lambda * lap;
        }
    });
}

/// Jacobi-preconditioned CG on the screened Poisson system; returns (x, iterations,
/// relative residual).
#[allow(clippy::too_many_arguments)]
fn screened_poisson_cg(
    weight: &[f64],
    b: &[f64],
    mut x: Vec<f64>,
    w: usize,
    h: usize,
    lambda: f64,
    max_iter: u32,
    tol: f64,
) -> (Vec<f64>, u32, f64) {
    let n = w * h;
    let dot = |a: &[f64], b: &[f64]| -> f64 { a.iter().zip(b).map(|(p, q)| p * q).sum() };
    let inv_diag: Vec<f64> = (0..n)
        .map(|i| {
            let (xx, y) = (i % w, i / w);
            let deg = (xx > 0) as u32 + (xx + 1 < w) as u32 + (y > 0) as u32 + (y + 1 < h) as u32;
            let d = weight[i] + lambda * deg as f64;
            if d > 0.0 { 1.0 / d } else { 1.0 }
        })
        .collect();
    let mut ax = vec![0.0; n];
    apply_screened(weight, &x, w, h, lambda, &mut ax);
    let mut r: Vec<f64> = b.iter().zip(&ax).map(|(b, a)| b - a).collect();
    let bnorm = dot(b, b).sqrt().max(1e-300);
    let mut rnorm = dot(&r, &r).sqrt();
    if rnorm <= tol * bnorm {
        return (x, 0, rnorm / bnorm);
    }
    let mut z: Vec<f64> = r.iter().zip(&inv_diag).map(|(r, d)| r * d).collect();
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let mut ap = vec![0.0; n];
    let mut it = 0;
    while it < max_iter {
        apply_screened(weight, &p, w, h, lambda, &mut ap);
        let pap = dot(&p, &ap);
        if pap.is_nan() || pap <= 0.0 {
            break;
        }
        let step = rz / pap;
        for i in 0..n {
            x[i] += step * p[i];
            r[i] -= step * ap[i];
        }
        it += 1;
        rnorm = dot(&r, &r).sqrt();
        if rnorm <= tol * bnorm {
            break;
        }
        for i in 0..n {
            z[i] = r[i] * inv_diag[i];
        }
        let rz_new = dot(&r, &z);
        let beta = rz_new / rz;
        rz = rz_new;
        for i in 0..n {
            p[i] = z[i] + beta * p[i];
        }
    }
    (x, it, rnorm / bnorm)
}

/// The C-step (docs/math.md §1, step 5): `C_j = Σ α (I − (1 − α) S) / Σ α²` over all frames (or
/// per frame with `per_frame`), clamped to `[0, c_max]`. Where Σ α² is negligible the
/// colour is left as it was; returns false when that happened for any colour.
pub fn color_step(
    frames: &[Array3<f32>],
    alpha: &[Array2<f32>],
    background: &Array3<f32>,
    colors: &mut [[f32; 3]],
    per_frame: bool,
    c_max: f32,
) -> bool {
    let bg = samples3(background);
    let sums: Vec<([f64; 3], f64)> = frames
        .par_iter()
        .zip(alpha.par_iter())
        .map(|(f, a)| {
            let img = samples3(f);
            let a = samples2(a);
            let mut num = [0.0f64; 3];
            let mut den = 0.0f64;
            for i in 0..a.len() {
                let ai = a[i] as f64;
                if ai == 0.0 {
                    continue;
                }
                den += ai * ai;
                for j in 0..3 {
                    num[j] += ai * (img[3 * i + j] as f64 - (1.0 - ai) * bg[3 * i + j] as f64);
                }
            }
            (num, den)
        })
        .collect();
    // Σα² below this carries no information about C (less than one pixel at α = 0.01).
    const MIN_DEN: f64 = 1e-4;
    let solve = |num: [f64; 3], den: f64, old: [f32; 3]| -> Option<[f32; 3]> {
        if den < MIN_DEN {
            return None;
        }
        let mut c = old;
        for j in 0..3 {
            c[j] = ((num[j] / den) as f32).clamp(0.0, c_max);
        }
        Some(c)
    };
    if per_frame {
        let mut all = true;
        for (k, (num, den)) in sums.iter().enumerate() {
            match solve(*num, *den, colors[k]) {
                Some(c) => colors[k] = c,
                None => all = false,
            }
        }
        all
    } else {
        let mut num = [0.0f64; 3];
        let mut den = 0.0;
        for (n, d) in &sums {
            for j in 0..3 {
                num[j] += n[j];
            }
            den += d;
        }
        match solve(num, den, colors[0]) {
            Some(c) => {
                colors.iter_mut().for_each(|x| *x = c);
                true
            }
            None => false,
        }
    }
}

/// C⁰ (docs/math.md §1, step 1): the `percentile` of each channel over the samples whose mean
/// channel exceeds the median background by more than `threshold`. None when fewer than 16
/// such samples exist (no rain to speak of).
pub fn initial_color(
    frames: &[Array3<f32>],
    median: &Array3<f32>,
    threshold: f64,
    percentile: f64,
) -> Option<[f32; 3]> {
    let bg = samples3(median);
    let n = bg.len() / 3;
    let total = n * frames.len();
    // Cap the candidate set near a million samples: a percentile needs no more.
    let stride = (total / 1_000_000).max(1);
    let per_frame: Vec<[Vec<f32>; 3]> = frames
        .par_iter()
        .enumerate()
        .map(|(k, f)| {
            let img = samples3(f);
            let mut out: [Vec<f32>; 3] = [Vec::new(), Vec::new(), Vec::new()];
            let mut i = (k * 7919) % stride;
            while i < n {
                let d = (0..3)
                    .map(|j| (img[3 * i + j] - bg[3 * i + j]) as f64)
                    .sum::<f64>()
                    / 3.0;
                if d > threshold {
                    for (j, o) in out.iter_mut().enumerate() {
                        o.push(img[3 * i + j]);
                    }
                }
                i += stride;
            }
            out
        })
        .collect();
    let mut chans: [Vec<f32>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    for f in per_frame {
        for (c, v) in chans.iter_mut().zip(f) {
            c.extend(v);
        }
    }
    if chans[0].len() < 16 {
        return None;
    }
    let mut c = [0.0f32; 3];
    for (j, v) in chans.iter_mut().enumerate() {
        let idx = ((v.len() - 1) as f64 * percentile).round() as usize;
        let (_, x, _) = v.select_nth_unstable_by(idx, |a, b| a.total_cmp(b));
        c[j] = *x;
    }
    Some(c)
}

/// Under [`NoiseModel::Static`], the most a pixel's noise may exceed the clip's median noise.
pub const STATIC_NOISE_SPREAD: f32 = 3.0;

/// [`NoiseModel::Auto`] reads the clip's rain as dense, and so takes
/// [`NoiseModel::Static`], when the clip's median spread below the temporal median is at
/// least this many times its median bottom gap. Both are calibrated to σ for normal noise,
/// so noise alone gives a ratio near 1 (8-bit quantisation and heavy tails raise it a
/// little: 1.37 on NTURain a1, 1.69 on the light sample clip), while rain that reaches
/// below the median at most pixels raises it far more (3.06 on the heavy sample clip).
/// Erring low is the safer side: Static on real footage costs a few dB of background,
/// SceneMotion under dense rain leaves the rain in it.
pub const DENSE_RAIN_RATIO: f32 = 2.0;

/// How [`sparsity_weights`] reads a pixel's noise from its samples (module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoiseModel {
    /// Chooses per clip ([`DENSE_RAIN_RATIO`]): [`NoiseModel::SceneMotion`], unless the
    /// rain is so dense that it reaches below the temporal median at most pixels, which
    /// only [`NoiseModel::Static`] survives.
    #[default]
    Auto,
    /// A static scene: noise is the spread at the bottom of a pixel's samples, which rain
    /// (it only brightens) cannot reach unless it covers nearly every frame, so dense rain is
    /// never mistaken for noise. Real footage is noisier than its darkest samples say
    /// (compression, flicker, leaves), so there α also takes some of the scene.
    Static,
    /// The background itself moves (foliage in wind, camera drift, compression): noise is
    /// the spread below the temporal median, which takes in that motion so α does not
    /// absorb it, at the price of reading rain that covers most frames of a pixel as noise.
    SceneMotion,
}

/// The sparsity prior's ν per pixel and how its noise was read ([`sparsity_weights`]).
#[derive(Clone, Debug)]
pub struct NoiseEstimate {
    /// ν_i, row-major per pixel.
    pub weights: Vec<f32>,
    /// The model used: [`NoiseModel::Static`] or [`NoiseModel::SceneMotion`] (never Auto).
    pub model: NoiseModel,
    /// The clip's median spread below the median over its median bottom gap, the statistic
    /// [`NoiseModel::Auto`] decides on ([`DENSE_RAIN_RATIO`]); 1 when both are zero.
    pub dense_ratio: f64,
}

/// ν_i of the sparsity prior from the footage (module docs), row-major per pixel:
/// `ν_i = 2κ · σ_i`, σ_i a robust standard deviation of pixel i's rain evidence
/// `b_ik = Σ_j (C⁰_j − S⁰_ij) I_ijk` (up to a constant per pixel; S⁰ the median, C⁰ the
/// initial rain colour), which rain only ever raises:
///
/// * [`NoiseModel::Static`]: σ_i = (b₍ᵣ₎ − b₍₀₎) / g(K, r), the gap from the lowest sample
///   to the r-th lowest above it, r = max(1, K/8), over that gap's expected value for K
///   standard normal samples ([`expected_normal_gap`]: 0.73 at K = 4, 0.58 at K = 8, 0.78
///   at K = 16); rain reaches it only where it covers more than 7 frames out of 8.
/// * [`NoiseModel::SceneMotion`]: σ_i = 1.4826 · median |b_ik − b_i(S⁰)| over the samples
///   below the median (a half-normal's median is 0.674σ, like a MAD).
/// * [`NoiseModel::Auto`]: both are computed; their clip medians' ratio picks one.
///
/// The clip-wide median of σ_i is a floor, so a pixel whose few samples happen to agree is
/// not made over-sensitive; under [`NoiseModel::Static`], [`STATIC_NOISE_SPREAD`] floors is
/// also a ceiling. All zeros when κ = 0.
pub fn sparsity_weights(
    frames: &[Array3<f32>],
    median: &Array3<f32>,
    color: [f32; 3],
    kappa: f64,
    noise: NoiseModel,
) -> NoiseEstimate {
    let bg = samples3(median);
    let n = bg.len() / 3;
    if kappa <= 0.0 || frames.is_empty() {
        return NoiseEstimate {
            weights: vec![0.0; n],
            model: match noise {
                NoiseModel::Auto => NoiseModel::SceneMotion,
                m => m,
            },
            dense_ratio: 1.0,
        };
    }
    let imgs: Vec<Cow<[f32]>> = frames.iter().map(samples3).collect();
    let gap_rank = (imgs.len() / 8).max(1).min(imgs.len() - 1);
    let gap_scale = expected_normal_gap(imgs.len(), gap_rank) as f32;
    // Both estimates per pixel: [bottom gap, spread below the median].
    let mut both = vec![[0.0f32; 2]; n];
    both.par_chunks_mut(1024).enumerate().for_each_init(
        || Vec::with_capacity(imgs.len()),
        |buf: &mut Vec<f32>, (c, chunk)| {
            for (o, v) in chunk.iter_mut().enumerate() {
                let i = c * 1024 + o;
                let centre: f32 = (0..3)
                    .map(|j| (color[j] - bg[3 * i + j]) * bg[3 * i + j])
                    .sum();
                buf.clear();
                buf.extend(imgs.iter().map(|img| {
                    (0..3)
                        .map(|j| (color[j] - bg[3 * i + j]) * img[3 * i + j])
                        .sum::<f32>()
                        - centre
                }));
                buf.sort_unstable_by(|p, q| p.total_cmp(q));
                let gap = (buf[gap_rank] - buf[0]) / gap_scale;
                // The samples below the median are buf[..below], ascending; the median of
                // their distances to it is the one at rank below/2 counted from the top.
                let below = buf.partition_point(|&b| b < 0.0);
                let spread = if below == 0 {
                    0.0
                } else {
                    -1.4826 * buf[below - 1 - below / 2]
                };
                *v = [gap, spread];
            }
        },
    );
    let median_of = |k: usize| {
        let mut col: Vec<f32> = both.iter().map(|v| v[k]).collect();
        let mid = col.len() / 2;
        *col.select_nth_unstable_by(mid, |p, q| p.total_cmp(q)).1
    };
    let (gap_floor, spread_floor) = (median_of(0), median_of(1));
    let dense_ratio = if gap_floor > 0.0 {
        (spread_floor / gap_floor) as f64
    } else if spread_floor > 0.0 {
        f64::INFINITY
    } else {
        1.0
    };
    let model = match noise {
        NoiseModel::Auto if dense_ratio >= DENSE_RAIN_RATIO as f64 => NoiseModel::Static,
        NoiseModel::Auto => NoiseModel::SceneMotion,
        m => m,
    };
    let (k, floor) = match model {
        NoiseModel::Static => (0, gap_floor),
        _ => (1, spread_floor),
    };
    // A static scene's noise varies little across the frame (shot noise grows only with the
    // square root of brightness), so there σ_i is also capped at STATIC_NOISE_SPREAD floors:
    // a pixel that rain covers in nearly every frame would otherwise read its rain as noise.
    let cap = match model {
        NoiseModel::Static => STATIC_NOISE_SPREAD * floor,
        _ => f32::INFINITY,
    };
    let scale = (2.0 * kappa) as f32;
    let weights = both
        .iter()
        .map(|v| scale * v[k].clamp(floor, cap.max(floor)))
        .collect();
    NoiseEstimate {
        weights,
        model,
        dense_ratio,
    }
}

/// E[X₍ᵣ₊₁₎ − X₍₁₎] for `k` standard normal samples (order statistics counted from 1), by
/// Blom's approximation E[X₍ᵢ₎] ≈ Φ⁻¹((i − 0.375)/(k + 0.25)), within 2% of the exact
/// values for k ≥ 4 (e.g. k = 8, r = 1: 0.581 against 0.572; k = 16, r = 2: 0.777
/// against 0.776, from tables of normal order statistics).
pub fn expected_normal_gap(k: usize, r: usize) -> f64 {
    let e = |i: usize| inverse_normal_cdf((i as f64 - 0.375) / (k as f64 + 0.25));
    e(r + 1) - e(1)
}

/// Φ⁻¹(p) for 0 < p < 1, Acklam's rational approximation (relative error below 1.2e-9).
pub fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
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
    let clip = clip_direction(&est);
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
    (est, clip, used)
}

/// Runs the EM solve of docs/math.md §1 on a static-camera clip (frames `(height, width, 3)`,
/// linear light).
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
    settings.validate()?;
    validate_frames(frames)?;
    let k = frames.len();
    progress.stage("solve", settings.max_iterations as u64);

    // Step 1: initialisation.
    let median = temporal_median(frames);
    let mut background = median.clone();
    let i_max = frames
        .par_iter()
        .map(|f| f.iter().copied().fold(0.0f32, f32::max))
        .reduce(|| 0.0, f32::max);
    let c_max = i_max.max(1.0);
    let c0 = match initial_color(
        frames,
        &median,
        settings.init_color_threshold,
        settings.init_color_percentile,
    ) {
        Some(c) => c,
        None => {
            progress.note(
                "solve: no pixels clearly brighter than the median background; \
                 the initial rain colour is the clip's brightest value",
            );
            [i_max; 3]
        }
    };
    let mut colors = vec![c0; k];
    // The sparsity prior's ν is fixed for the whole solve, so E is one function throughout.
    let mut resolved = settings.clone();
    let mut noise_model = settings.noise;
    let mut noise_ratio = None;
    if settings.sparsity_weight.is_none() && settings.sparsity_map.is_none() {
        let est = sparsity_weights(frames, &median, c0, settings.sparsity, settings.noise);
        noise_model = est.model;
        noise_ratio = (settings.sparsity > 0.0).then_some(est.dense_ratio);
        if settings.sparsity > 0.0 {
            progress.note(&match est.model {
                NoiseModel::Static => format!(
                    "solve: dense rain (spread below the median {:.1}× the bottom gap): \
                     noise read from each pixel's darkest samples (--noise static)",
                    est.dense_ratio
                ),
                _ => format!(
                    "solve: noise read from each pixel's spread below the median \
                     (--noise scene-motion; spread {:.2}× the bottom gap)",
                    est.dense_ratio
                ),
            });
        }
        resolved.sparsity_map = Some(Arc::new(est.weights));
    }
    let nu = match &resolved.sparsity_map {
        Some(m) => m.iter().map(|&v| v as f64).sum::<f64>() / m.len().max(1) as f64,
        None => resolved.sparsity_weight.unwrap_or(0.0),
    };
    let settings = &resolved;
    let sparse_phase = settings.has_sparsity() && nu > 0.0;
    let mut alpha = initial_alpha(frames, &background, &colors, settings);
    let mut used_angles = vec![0.0f64; k];
    let mut dirs: Vec<[f64; 2]> = used_angles.iter().map(|&a| direction_vector(a)).collect();
    let eval = |alpha: &[Array2<f32>], bg: &Array3<f32>, colors: &[[f32; 3]], d: &[[f64; 2]]| {
        energy_with_frame_colors(frames, alpha, bg, colors, d, settings)
    };
    let mut e = eval(&alpha, &background, &colors, &dirs);
    let mut records = vec![EnergyRecord::new("init", 0, e)];
    let mut converged = false;
    let mut iterations = 0;
    let mut estimates = vec![DirectionEstimate::VERTICAL; k];
    let mut clip_dir = DirectionEstimate::VERTICAL;
    let mut reverted = 0u32;
    let mut no_color = false;

    for it in 1..=settings.max_iterations {
        let e_start = e.total;

        // Step 2: α.
        let before = alpha.clone();
        alpha_step(frames, &background, &colors, &dirs, &mut alpha, settings);
        let e_new = eval(&alpha, &background, &colors, &dirs);
        keep_if_not_higher(&mut alpha, before, &mut e, e_new, &mut reverted);
        records.push(EnergyRecord::new("alpha", it, e));

        // Step 3: direction (redefines E; may raise it).
        if settings.update_direction {
            let (est, clip, used) = estimate_directions(&alpha, settings.direction_min_confidence);
            estimates = est;
            clip_dir = clip;
            used_angles = used;
            dirs = used_angles.iter().map(|&a| direction_vector(a)).collect();
            e = eval(&alpha, &background, &colors, &dirs);
            records.push(EnergyRecord::new("direction", it, e));
        }

        // Step 4: S.
        let before = background.clone();
        background_step(frames, &alpha, &colors, &mut background, settings);
        let e_new = eval(&alpha, &background, &colors, &dirs);
        keep_if_not_higher(&mut background, before, &mut e, e_new, &mut reverted);
        records.push(EnergyRecord::new("background", it, e));

        // Step 5: C.
        let before = colors.clone();
        if !color_step(
            frames,
            &alpha,
            &background,
            &mut colors,
            settings.per_frame_color,
            c_max,
        ) {
            no_color = true;
        }
        let e_new = eval(&alpha, &background, &colors, &dirs);
        keep_if_not_higher(&mut colors, before, &mut e, e_new, &mut reverted);
        records.push(EnergyRecord::new("color", it, e));

        progress.advance(1);
        iterations = it;
        let scale = e_start.abs().max(1e-30);
        if (e_start - e.total).abs() <= settings.tolerance * scale {
            converged = true;
            break;
        }
    }
    if !settings.update_direction || iterations == 0 {
        let (est, clip, _) = estimate_directions(&alpha, settings.direction_min_confidence);
        estimates = est;
        clip_dir = clip;
    }

    // Debiasing (module docs): the paper's energy (ν = 0) minimised again with α held at 0
    // off the support the sparse solve chose. This removes the L1 shrinkage of α, and the
    // upward pull on S that the shrunk α left behind, while the support keeps the
    // degenerate "darker S, more α" trade of ν = 0 away from the frames that rain missed.
    let debias = sparse_phase && settings.debias_iterations > 0;
    // The paper's energy (ν = 0), which the debiasing and robust phases minimise.
    let plain = SolveSettings {
        sparsity: 0.0,
        sparsity_weight: None,
        sparsity_map: None,
        ..settings.clone()
    };
    if debias {
        let support: Vec<Vec<bool>> = alpha
            .iter()
            .map(|a| a.iter().map(|&v| v > 0.0).collect())
            .collect();
        let eval0 = |alpha: &[Array2<f32>], bg: &Array3<f32>, colors: &[[f32; 3]]| {
            energy_with_frame_colors(frames, alpha, bg, colors, &dirs, &plain)
        };
        // The energy's definition changes here (ν drops out), like at a direction step.
        e = eval0(&alpha, &background, &colors);
        records.push(EnergyRecord::new("debias", iterations, e));
        for it in 1..=settings.debias_iterations {
            let e_start = e.total;
            let before = alpha.clone();
            alpha_step_on(
                frames,
                &background,
                &colors,
                &dirs,
                &mut alpha,
                &plain,
                Some(&support),
            );
            let e_new = eval0(&alpha, &background, &colors);
            keep_if_not_higher(&mut alpha, before, &mut e, e_new, &mut reverted);
            records.push(EnergyRecord::new("debias-alpha", iterations + it, e));

            let before = background.clone();
            background_step(frames, &alpha, &colors, &mut background, &plain);
            let e_new = eval0(&alpha, &background, &colors);
            keep_if_not_higher(&mut background, before, &mut e, e_new, &mut reverted);
            records.push(EnergyRecord::new("debias-background", iterations + it, e));

            let before = colors.clone();
            color_step(
                frames,
                &alpha,
                &background,
                &mut colors,
                settings.per_frame_color,
                c_max,
            );
            let e_new = eval0(&alpha, &background, &colors);
            keep_if_not_higher(&mut colors, before, &mut e, e_new, &mut reverted);
            records.push(EnergyRecord::new("debias-color", iterations + it, e));
            if (e_start - e.total).abs() <= settings.tolerance * e_start.abs().max(1e-30) {
                break;
            }
        }
    }
    if settings.robust_background {
        let support: Option<Vec<Vec<bool>>> = debias.then(|| {
            alpha
                .iter()
                .map(|a| a.iter().map(|&v| v > 0.0).collect())
                .collect()
        });
        // Redefines the objective for S (L1 data term), so E may rise here.
        background = robust_background(frames, &alpha, &colors, &background);
        let s_set = if debias { &plain } else { settings };
        e = energy_with_frame_colors(frames, &alpha, &background, &colors, &dirs, s_set);
        records.push(EnergyRecord::new("robust-background", iterations, e));
        let before = alpha.clone();
        alpha_step_on(
            frames,
            &background,
            &colors,
            &dirs,
            &mut alpha,
            s_set,
            support.as_deref(),
        );
        let e_new = energy_with_frame_colors(frames, &alpha, &background, &colors, &dirs, s_set);
        keep_if_not_higher(&mut alpha, before, &mut e, e_new, &mut reverted);
        records.push(EnergyRecord::new("robust-alpha", iterations, e));
    }
    if no_color {
        progress.note(
            "solve: the mattes are (nearly) empty, so the rain colour could not be \
             re-estimated and was kept from the previous step",
        );
    }
    if reverted > 0 {
        progress.note(&format!(
            "solve: {reverted} step(s) gained nothing beyond round-off and were undone"
        ));
    }
    let color = clip_color(&colors, &alpha);
    Ok(Solution {
        background,
        alpha,
        color,
        frame_colors: colors,
        directions: estimates,
        direction: clip_dir,
        used_angles_deg: used_angles,
        energy: records,
        iterations,
        converged,
        median,
        sparsity_weight: nu,
        noise_model,
        noise_ratio,
    })
}

/// Keeps a step's result unless it raised E (then restores `before` and counts it): a step
/// minimises E over its own variables, so a rise can only be f32 round-off in a step that
/// had nothing left to gain (module docs).
fn keep_if_not_higher<T>(
    state: &mut T,
    before: T,
    e: &mut EnergyTerms,
    e_new: EnergyTerms,
    reverted: &mut u32,
) {
    if e_new.total > e.total {
        *state = before;
        *reverted += 1;
    } else {
        *e = e_new;
    }
}

/// Samples whose α is at least this carry too little of the background to vote for it
/// in [`robust_background`] (their de-rained value divides the noise by 1 − α ≤ 0.1).
pub const ROBUST_ALPHA_MAX: f32 = 0.9;

/// The robust background (module docs): per pixel and channel, the weighted median over
/// the frames of the de-rained samples `(I_ijk − α_ik C_jk) / (1 − α_ik)` with weights
/// `1 − α_ik`, which minimises `Σ_k |I_ijk − (1 − α_ik) S_ij − α_ik C_jk|` over S_ij (the
/// L1 form of docs/math.md §1's data term; each term is `(1 − α)·|S − de-rained sample|`).
/// Samples with α ≥ [`ROBUST_ALPHA_MAX`] do not vote; a pixel left with no vote keeps
/// `fallback`'s value (the least-squares S, which fills such pixels from neighbours).
pub fn robust_background(
    frames: &[Array3<f32>],
    alpha: &[Array2<f32>],
    colors: &[[f32; 3]],
    fallback: &Array3<f32>,
) -> Array3<f32> {
    let (h, w, _) = fallback.dim();
    let imgs: Vec<Cow<[f32]>> = frames.iter().map(samples3).collect();
    let alphas: Vec<Cow<[f32]>> = alpha.iter().map(samples2).collect();
    let fb = samples3(fallback);
    let mut out = vec![0.0f32; w * h * 3];
    out.par_chunks_mut(3 * 256).enumerate().for_each_init(
        || Vec::with_capacity(frames.len()),
        |votes: &mut Vec<(f32, f32)>, (c, chunk)| {
            for (o, px) in chunk.chunks_mut(3).enumerate() {
                let i = c * 256 + o;
                for j in 0..3 {
                    votes.clear();
                    for (k, img) in imgs.iter().enumerate() {
                        let a = alphas[k][i];
                        if a < ROBUST_ALPHA_MAX {
                            let derained = (img[3 * i + j] - a * colors[k][j]) / (1.0 - a);
                            votes.push((derained, 1.0 - a));
                        }
                    }
                    px[j] = weighted_median(votes).unwrap_or(fb[3 * i + j]);
                }
            }
        },
    );
    Array3::from_shape_vec((h, w, 3), out).expect("shape")
}

/// The weighted median of (value, weight) pairs: the smallest value at which the
/// cumulative weight reaches half the total, or, when it reaches exactly half there (an
/// even split, e.g. an even number of equal weights), the midpoint of that value and the
/// next. Every value between the two minimises Σ w·|S − x|; the lower one would bias a
/// background drawn from an even number of clean frames downward by half the gap between
/// its middle samples (about 0.1 σ of the noise at 16 frames, far more at scene edges
/// where the samples spread), and the midpoint is `numpy.median` for equal weights.
/// None when the total weight is not positive.
pub fn weighted_median(votes: &mut [(f32, f32)]) -> Option<f32> {
    let total: f64 = votes.iter().map(|v| v.1 as f64).sum();
    if total.is_nan() || total <= 0.0 {
        return None;
    }
    votes.sort_unstable_by(|p, q| p.0.total_cmp(&q.0));
    let half = 0.5 * total;
    let mut acc = 0.0f64;
    for (n, &(v, wt)) in votes.iter().enumerate() {
        acc += wt as f64;
        if acc >= half {
            // An exact split, up to the round-off of summing the weights.
            let tie = acc - half <= 1e-9 * total;
            return Some(match votes[n + 1..].iter().find(|p| p.1 > 0.0) {
                Some(next) if tie => 0.5 * (v + next.0),
                _ => v,
            });
        }
    }
    votes.last().map(|v| v.0)
}

/// The α²-weighted mean of the per-frame colours (their plain mean when α ≡ 0).
fn clip_color(colors: &[[f32; 3]], alpha: &[Array2<f32>]) -> [f32; 3] {
    let weights: Vec<f64> = alpha
        .iter()
        .map(|a| a.iter().map(|&v| (v as f64) * (v as f64)).sum())
        .collect();
    let total: f64 = weights.iter().sum();
    let mut c = [0.0f64; 3];
    for (col, &wt) in colors.iter().zip(&weights) {
        let wt = if total > 0.0 {
            wt / total
        } else {
            1.0 / colors.len() as f64
        };
        for j in 0..3 {
            c[j] += wt * col[j] as f64;
        }
    }
    [c[0] as f32, c[1] as f32, c[2] as f32]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vertical_operator_is_forward_difference() {
        let g = DirectionalDifference::new([0.0, 1.0]);
        assert_eq!(g.taps().len(), 2);
        // GᵀG of a forward difference is the 1-D Laplacian [-1, 2, -1] along y.
        assert_eq!(g.stencil[1][1], 2.0);
        assert_eq!(g.stencil[0][1], -1.0);
        assert_eq!(g.stencil[2][1], -1.0);
        assert_eq!(g.stencil[1][0], 0.0);
        // 2 × 3 image, one column of values 0, 1: rows exist only for y = 0.
        let a = [0.0f32, 0.0, 0.0, 1.0, 1.0, 1.0];
        assert_eq!(g.norm_sq(&a, 3, 2), 3.0);
    }

    #[test]
    fn norm_sq_matches_row_by_row_definition() {
        let (w, h) = (7usize, 5usize);
        let a: Vec<f32> = (0..w * h).map(|i| ((i * 37) % 11) as f32 / 10.0).collect();
        for angle in [-70.0, -20.0, 0.0, 33.0, 90.0] {
            let g = DirectionalDifference::new(direction_vector(angle));
            let mut want = 0.0;
            for y in 0..h as isize {
                for x in 0..w as isize {
                    if g.has_row(x, y, w as isize, h as isize) {
                        let v: f64 = g
                            .taps()
                            .iter()
                            .map(|&(tx, ty, c)| {
                                c * a[((y + ty) * w as isize + x + tx) as usize] as f64
                            })
                            .sum();
                        want += v * v;
                    }
                }
            }
            // norm_sq forms each difference in f32 (the speed of the hot loop), so it agrees
            // with this f64 definition to f32 rounding, not to f64's.
            let got = g.norm_sq(&a, w, h);
            assert!(
                (got - want).abs() <= 1e-6 * want.max(1.0),
                "{angle}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn operator_annihilates_constants() {
        for angle in [-80.0, -30.0, 12.5, 45.0, 90.0] {
            let g = DirectionalDifference::new(direction_vector(angle));
            let s: f64 = g.stencil.iter().flatten().sum();
            assert!(s.abs() < 1e-12, "{angle}: {s}");
            assert!(g.norm_sq(&[0.7f32; 30], 6, 5) < 1e-10);
        }
    }
}
