//! The energy the solver minimises (docs/math.md §1, eq. 1, with the prior of §9):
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
//! ∇S uses forward differences between 4-neighbours that both lie inside the image (each
//! pair once), so its normal-equation operator is the graph Laplacian L with Neumann
//! boundaries; D·∇α is [`DirectionalDifference`].

use super::operator::DirectionalDifference;
use super::samples::{samples2, samples3};
use ndarray::{Array2, Array3};
use rayon::prelude::*;
use serde::Serialize;
use std::sync::Arc;

/// ν of the sparsity prior ν Σ α (docs/math.md §9) as E and the α-step read it. It is
/// fixed for a whole phase of the solve, so it is part of the energy's definition.
#[derive(Clone, Debug, Default)]
pub enum Prior {
    /// ν = 0: the paper's energy.
    #[default]
    None,
    /// One ν for every pixel.
    Uniform(f64),
    /// ν_i per pixel, row-major.
    PerPixel(Arc<Vec<f32>>),
}

impl Prior {
    /// ν_i at pixel i.
    #[inline]
    pub fn at(&self, i: usize) -> f32 {
        match self {
            Prior::PerPixel(m) => m[i],
            Prior::Uniform(v) => *v as f32,
            Prior::None => 0.0,
        }
    }

    /// Whether the term ν Σ α is part of E (a per-pixel map always is, even all zeros).
    pub fn is_active(&self) -> bool {
        match self {
            Prior::PerPixel(_) => true,
            Prior::Uniform(v) => *v > 0.0,
            Prior::None => false,
        }
    }

    /// The mean ν_i.
    pub fn mean(&self) -> f64 {
        match self {
            Prior::PerPixel(m) => m.iter().map(|&v| v as f64).sum::<f64>() / m.len().max(1) as f64,
            Prior::Uniform(v) => *v,
            Prior::None => 0.0,
        }
    }
}

/// The weights that define E: λ, μ, ε and the prior's ν.
#[derive(Clone, Debug)]
pub struct Objective {
    /// λ, the background's smoothness.
    pub lambda: f64,
    /// μ, α's smoothness along the rain.
    pub mu: f64,
    /// ε, the ridge.
    pub epsilon: f64,
    pub prior: Prior,
}

impl Objective {
    /// The same energy without the prior (ν = 0), the paper's.
    pub fn plain(&self) -> Objective {
        Objective {
            prior: Prior::None,
            ..self.clone()
        }
    }
}

/// The terms of E for one state (docs/math.md §1, eq. 1, plus the ridge ε‖α‖²).
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct EnergyTerms {
    pub data: f64,
    pub smooth_background: f64,
    pub smooth_alpha: f64,
    pub ridge: f64,
    /// ν Σ α, the sparsity prior (docs/math.md §9).
    pub sparsity: f64,
    /// data + smooth_background + smooth_alpha + ridge + sparsity.
    pub total: f64,
}

/// Which step of the solve an [`EnergyRecord`] follows: the steps of each phase
/// (docs/math.md §1 steps 2–5 for EM; §9 for debiasing and the robust background), and the
/// points where the energy's definition changes ("init", "debias").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepName {
    Init,
    Alpha,
    Direction,
    Background,
    Color,
    Debias,
    DebiasAlpha,
    DebiasBackground,
    DebiasColor,
    RobustBackground,
    RobustAlpha,
}

impl StepName {
    /// The name the report uses.
    pub fn as_str(self) -> &'static str {
        match self {
            StepName::Init => "init",
            StepName::Alpha => "alpha",
            StepName::Direction => "direction",
            StepName::Background => "background",
            StepName::Color => "color",
            StepName::Debias => "debias",
            StepName::DebiasAlpha => "debias-alpha",
            StepName::DebiasBackground => "debias-background",
            StepName::DebiasColor => "debias-color",
            StepName::RobustBackground => "robust-background",
            StepName::RobustAlpha => "robust-alpha",
        }
    }
}

impl std::fmt::Display for StepName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Serialize for StepName {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

/// E after one step of the solve.
#[derive(Clone, Debug, Serialize)]
pub struct EnergyRecord {
    pub step: StepName,
    /// EM iteration (0 for "init"; the debiasing rounds count on from the last).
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
    pub fn new(step: StepName, iteration: u32, e: EnergyTerms) -> EnergyRecord {
        EnergyRecord {
            step,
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

/// E with one rain colour per frame (docs/math.md §1 allows C_jk); `directions` are the
/// unit D_k. Panics if the slices' lengths differ from the frame count.
pub fn energy_terms(
    frames: &[Array3<f32>],
    alpha: &[Array2<f32>],
    background: &Array3<f32>,
    colors: &[[f32; 3]],
    directions: &[[f64; 2]],
    objective: &Objective,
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
            let sparse = objective.prior.is_active();
            for i in 0..w * h {
                let ai = a[i] as f64;
                ridge += ai * ai;
                if sparse {
                    sum += objective.prior.at(i) as f64 * ai;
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
    let smooth_alpha = objective.mu * per_frame.iter().map(|t| t.1).sum::<f64>();
    let ridge = objective.epsilon * per_frame.iter().map(|t| t.2).sum::<f64>();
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
    let smooth_background = objective.lambda * grad;
    EnergyTerms {
        data,
        smooth_background,
        smooth_alpha,
        ridge,
        sparsity,
        total: data + smooth_background + smooth_alpha + ridge + sparsity,
    }
}
