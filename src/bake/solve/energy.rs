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
use std::borrow::Cow;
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

    /// The prior over the window `rows` × `cols` of a frame `width` pixels wide (a per-pixel
    /// map cut to the window, row-major; the others as they are).
    pub fn window(
        &self,
        width: usize,
        rows: std::ops::Range<usize>,
        cols: std::ops::Range<usize>,
    ) -> Prior {
        match self {
            Prior::PerPixel(m) => Prior::PerPixel(Arc::new(
                rows.flat_map(|y| {
                    m[y * width + cols.start..y * width + cols.end]
                        .iter()
                        .copied()
                })
                .collect(),
            )),
            other => other.clone(),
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
    Extrapolate,
    Debias,
    DebiasAlpha,
    DebiasBackground,
    DebiasColor,
    DebiasExtrapolate,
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
            StepName::Extrapolate => "extrapolate",
            StepName::Debias => "debias",
            StepName::DebiasAlpha => "debias-alpha",
            StepName::DebiasBackground => "debias-background",
            StepName::DebiasColor => "debias-color",
            StepName::DebiasExtrapolate => "debias-extrapolate",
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
    let inputs = EnergyInputs {
        frames,
        alpha,
        background,
        colors,
        directions,
        objective,
    };
    EnergyParts::new(&inputs).terms(objective)
}

/// What E is evaluated on: the state of the solve and the energy's definition.
pub(super) struct EnergyInputs<'a> {
    pub frames: &'a [Array3<f32>],
    pub alpha: &'a [Array2<f32>],
    pub background: &'a Array3<f32>,
    pub colors: &'a [[f32; 3]],
    pub directions: &'a [[f64; 2]],
    pub objective: &'a Objective,
}

/// Which of E's sums a change of the state touches: each step of the solve changes only
/// some (docs/math.md §1: the direction step only μ‖D·∇α‖², the S-step the data term and
/// λ‖∇S‖², the C-step the data term), so the others are kept from the last evaluation,
/// which gives E bit for bit as a full evaluation would. (After the α-step that precedes
/// an S-step, and after the S-step, the data term comes from the S-step's sums instead,
/// [`EnergyParts::update_with_data`]: the same value up to f64 round-off, without a pass
/// of its own over the frames.)
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Changed {
    /// The data term (α, S or C changed).
    pub data: bool,
    /// Σ (D_k·∇α_k)² (α or D changed).
    pub smooth_alpha: bool,
    /// Σ α² and Σ ν α (α or ν changed).
    pub alpha_sums: bool,
    /// Σ ‖∇S‖² (S changed).
    pub smooth_background: bool,
}

impl Changed {
    /// α changed: every term but the background's smoothness.
    pub(super) const ALPHA: Changed = Changed {
        data: true,
        smooth_alpha: true,
        alpha_sums: true,
        smooth_background: false,
    };
    /// D changed.
    pub(super) const DIRECTION: Changed = Changed {
        data: false,
        smooth_alpha: true,
        alpha_sums: false,
        smooth_background: false,
    };
    /// S changed.
    pub(super) const BACKGROUND: Changed = Changed {
        data: true,
        smooth_alpha: false,
        alpha_sums: false,
        smooth_background: true,
    };
    /// α and S changed (an extrapolated round).
    pub(super) const ALPHA_AND_BACKGROUND: Changed = Changed {
        data: true,
        smooth_alpha: true,
        alpha_sums: true,
        smooth_background: true,
    };
    /// C changed.
    pub(super) const COLOR: Changed = Changed {
        data: true,
        smooth_alpha: false,
        alpha_sums: false,
        smooth_background: false,
    };
    /// ν changed (the energy's definition, at the start of a phase).
    pub(super) const PRIOR: Changed = Changed {
        data: false,
        smooth_alpha: false,
        alpha_sums: true,
        smooth_background: false,
    };
}

/// E's sums, per frame where they are per frame, before the weights λ, μ, ε are applied.
#[derive(Clone, Debug)]
pub(super) struct EnergyParts {
    data: Vec<f64>,
    smooth_alpha: Vec<f64>,
    ridge: Vec<f64>,
    sparsity: Vec<f64>,
    smooth_background: f64,
}

/// Frames whose sums one task forms side by side: each frame's sum keeps its own order
/// (so its value), and the frames' independent additions overlap in the pipeline instead
/// of waiting on one chain of f64 additions.
const FRAME_GROUP: usize = 5;

impl EnergyParts {
    /// Every sum, for the state `inputs`.
    pub(super) fn new(inputs: &EnergyInputs) -> EnergyParts {
        let k = inputs.frames.len();
        let mut parts = EnergyParts {
            data: vec![0.0; k],
            smooth_alpha: vec![0.0; k],
            ridge: vec![0.0; k],
            sparsity: vec![0.0; k],
            smooth_background: 0.0,
        };
        let all = Changed {
            data: true,
            smooth_alpha: true,
            alpha_sums: true,
            smooth_background: true,
        };
        parts.update(inputs, all);
        parts
    }

    /// Recomputes the sums `changed` names from `inputs`; the others are kept.
    pub(super) fn update(&mut self, inputs: &EnergyInputs, changed: Changed) {
        let (h, w, _) = inputs.background.dim();
        let bg = samples3(inputs.background);
        if changed.data || changed.alpha_sums {
            let imgs: Vec<Cow<[f32]>> = inputs.frames.iter().map(samples3).collect();
            let alphas: Vec<Cow<[f32]>> = inputs.alpha.iter().map(samples2).collect();
            let prior = &inputs.objective.prior;
            let groups: Vec<usize> = (0..inputs.frames.len()).step_by(FRAME_GROUP).collect();
            let sums: Vec<FrameSums> = groups
                .par_iter()
                .flat_map_iter(|&f0| {
                    let f1 = (f0 + FRAME_GROUP).min(imgs.len());
                    let group = FrameGroup {
                        imgs: &imgs[f0..f1],
                        alphas: &alphas[f0..f1],
                        colors: &inputs.colors[f0..f1],
                        bg: &bg,
                        prior,
                    };
                    group.sums(w * h, changed.data, changed.alpha_sums)
                })
                .collect();
            for (f, s) in sums.into_iter().enumerate() {
                if changed.data {
                    self.data[f] = s.data;
                }
                if changed.alpha_sums {
                    self.ridge[f] = s.ridge;
                    self.sparsity[f] = s.sparsity;
                }
            }
        }
        if changed.smooth_alpha {
            self.smooth_alpha = inputs
                .alpha
                .par_iter()
                .zip(inputs.directions.par_iter())
                .map(|(a, &d)| DirectionalDifference::new(d).norm_sq(&samples2(a), w, h))
                .collect();
        }
        if changed.smooth_background {
            self.smooth_background = gradient_sq(&bg, w, h);
        }
    }

    /// [`EnergyParts::update`] after a step that gives the data term itself (the closed
    /// form of the S-step's sums, `BackgroundSums::data_at`, after the α-step that formed
    /// them and after the S-step): the clip's data term is `data`, and the other sums
    /// `changed` names are recomputed.
    pub(super) fn update_with_data(&mut self, inputs: &EnergyInputs, changed: Changed, data: f64) {
        self.update(
            inputs,
            Changed {
                data: false,
                ..changed
            },
        );
        // Held as the first frame's share, the others 0: [`EnergyParts::terms`] adds them
        // to exactly `data`, and every later step that moves the data term recomputes all
        // frames' shares.
        self.data.iter_mut().for_each(|d| *d = 0.0);
        if let Some(first) = self.data.first_mut() {
            *first = data;
        }
    }

    /// E's terms under `objective` (whose ν the sums were formed with).
    pub(super) fn terms(&self, objective: &Objective) -> EnergyTerms {
        let data: f64 = self.data.iter().sum();
        let smooth_alpha = objective.mu * self.smooth_alpha.iter().sum::<f64>();
        let ridge = objective.epsilon * self.ridge.iter().sum::<f64>();
        let sparsity = self.sparsity.iter().sum::<f64>();
        let smooth_background = objective.lambda * self.smooth_background;
        EnergyTerms {
            data,
            smooth_background,
            smooth_alpha,
            ridge,
            sparsity,
            total: data + smooth_background + smooth_alpha + ridge + sparsity,
        }
    }
}

/// One frame's data term, Σ α² and Σ ν α.
#[derive(Clone, Copy, Debug, Default)]
struct FrameSums {
    data: f64,
    ridge: f64,
    sparsity: f64,
}

/// A few frames whose sums are formed in one pass ([`FRAME_GROUP`]).
struct FrameGroup<'a> {
    imgs: &'a [Cow<'a, [f32]>],
    alphas: &'a [Cow<'a, [f32]>],
    colors: &'a [[f32; 3]],
    bg: &'a [f32],
    prior: &'a Prior,
}

impl FrameGroup<'_> {
    /// The group's sums over `n` pixels: the data term when `data`, Σ α² and Σ ν α when
    /// `alpha_sums` (the others are left 0).
    fn sums(&self, n: usize, data: bool, alpha_sums: bool) -> Vec<FrameSums> {
        match self.imgs.len() {
            5 => self.sums_n::<5>(n, data, alpha_sums).to_vec(),
            4 => self.sums_n::<4>(n, data, alpha_sums).to_vec(),
            3 => self.sums_n::<3>(n, data, alpha_sums).to_vec(),
            2 => self.sums_n::<2>(n, data, alpha_sums).to_vec(),
            1 => self.sums_n::<1>(n, data, alpha_sums).to_vec(),
            g => unreachable!("a frame group of {g}"),
        }
    }

    // Pixel i indexes every frame of the group in lockstep, which is the point.
    #[allow(clippy::needless_range_loop)]
    fn sums_n<const G: usize>(&self, n: usize, data: bool, alpha_sums: bool) -> [FrameSums; G] {
        let img: [&[f32]; G] = std::array::from_fn(|g| &self.imgs[g][..3 * n]);
        let a: [&[f32]; G] = std::array::from_fn(|g| &self.alphas[g][..n]);
        let c: [[f64; 3]; G] = std::array::from_fn(|g| self.colors[g].map(f64::from));
        let bg = &self.bg[..3 * n];
        let nu = match self.prior {
            Prior::PerPixel(m) => Nu::PerPixel(&m[..n]),
            Prior::Uniform(v) if *v > 0.0 => Nu::Uniform(*v as f32 as f64),
            _ => Nu::None,
        };
        let what = Sums {
            data,
            alpha: alpha_sums,
        };
        let simd = residual_simd();
        // Block by block, every frame of the group in turn, so that S's block (and ν's) is
        // read from memory once for the group; each frame's lanes carry on across blocks.
        const BLOCK: usize = 256;
        let mut lanes = [Lanes::default(); G];
        let mut i0 = 0;
        while i0 < n {
            let i1 = (i0 + BLOCK).min(n);
            for g in 0..G {
                let block = Block {
                    img: &img[g][3 * i0..3 * i1],
                    a: &a[g][i0..i1],
                    bg: &bg[3 * i0..3 * i1],
                    nu: nu.slice(i0, i1),
                    c: c[g],
                };
                lanes[g].add(&block, what, simd);
            }
            i0 = i1;
        }
        lanes.map(|l| l.total())
    }
}

/// What [`Lanes::add`] sums.
#[derive(Clone, Copy)]
struct Sums {
    data: bool,
    alpha: bool,
}

/// ν over a run of pixels, as [`Prior`] gives it (f32 per pixel, read in f64).
#[derive(Clone, Copy)]
enum Nu<'a> {
    None,
    Uniform(f64),
    PerPixel(&'a [f32]),
}

impl<'a> Nu<'a> {
    fn slice(self, i0: usize, i1: usize) -> Nu<'a> {
        match self {
            Nu::PerPixel(m) => Nu::PerPixel(&m[i0..i1]),
            other => other,
        }
    }
}

/// One frame's samples over a run of pixels whose first is a multiple of four.
struct Block<'a> {
    img: &'a [f32],
    a: &'a [f32],
    bg: &'a [f32],
    nu: Nu<'a>,
    c: [f64; 3],
}

/// One frame's partial sums, in a fixed order that does not depend on threads or on the
/// processor (docs/math.md §1, eq. 1): the squared residual of sample q = 3p + j (pixel p,
/// channel j) goes to `data[(q / 4) % 3][q % 4]`, and pixel p's α² and ν α to lane p % 4,
/// each lane added to in pixel order, all in f64. Twelve (and four) independent chains of
/// additions, where one chain per frame waited on every addition before; the AVX2 path
/// holds them in registers and gives the scalar path's bits.
#[derive(Clone, Copy, Default)]
struct Lanes {
    data: [[f64; 4]; 3],
    ridge: [f64; 4],
    sparsity: [f64; 4],
}

impl Lanes {
    /// Adds a block's samples; pixels are taken four at a time, then one by one at the
    /// frame's end (a block's first pixel is a multiple of four, so the lanes line up).
    fn add(&mut self, b: &Block, what: Sums, simd: bool) {
        let m = b.a.len();
        let mut p = 0;
        #[cfg(target_arch = "x86_64")]
        if simd {
            // SAFETY: `simd` is only true where AVX2 was detected (residual_simd).
            p = unsafe { self.add_avx2(b, what) };
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = simd;
        for p in p..m {
            let ai = b.a[p] as f64;
            if what.data {
                for j in 0..3 {
                    let q = 3 * p + j;
                    let s = b.bg[q] as f64;
                    let r = b.img[q] as f64 - (1.0 - ai) * s - ai * b.c[j];
                    self.data[(q / 4) % 3][q % 4] += r * r;
                }
            }
            if what.alpha {
                self.ridge[p % 4] += ai * ai;
                match b.nu {
                    Nu::PerPixel(m) => self.sparsity[p % 4] += m[p] as f64 * ai,
                    Nu::Uniform(v) => self.sparsity[p % 4] += v * ai,
                    Nu::None => {}
                }
            }
        }
    }

    /// The AVX2 form of [`Lanes::add`]'s loop, four pixels (twelve samples, three vectors)
    /// at a time; returns the pixels done.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn add_avx2(&mut self, b: &Block, what: Sums) -> usize {
        use std::arch::x86_64::*;
        let m = b.a.len();
        assert!(b.img.len() >= 3 * m && b.bg.len() >= 3 * m);
        if let Nu::PerPixel(nu) = b.nu {
            assert!(nu.len() >= m);
        }
        // SAFETY (every load and store below): pixels p..p + 4 are inside the slices
        // (asserted above), and the lane arrays are four f64 each.
        unsafe {
            // Samples 4v..4v + 4 of four pixels: their channels' C and their pixels' α.
            let c = b.c;
            let cv = [
                _mm256_setr_pd(c[0], c[1], c[2], c[0]),
                _mm256_setr_pd(c[1], c[2], c[0], c[1]),
                _mm256_setr_pd(c[2], c[0], c[1], c[2]),
            ];
            let one = _mm256_set1_pd(1.0);
            let mut acc = [
                _mm256_loadu_pd(self.data[0].as_ptr()),
                _mm256_loadu_pd(self.data[1].as_ptr()),
                _mm256_loadu_pd(self.data[2].as_ptr()),
            ];
            let mut ridge = _mm256_loadu_pd(self.ridge.as_ptr());
            let mut sparsity = _mm256_loadu_pd(self.sparsity.as_ptr());
            let uniform = match b.nu {
                Nu::Uniform(v) => _mm256_set1_pd(v),
                _ => _mm256_setzero_pd(),
            };
            let mut p = 0;
            while p + 4 <= m {
                let av = _mm256_cvtps_pd(_mm_loadu_ps(b.a.as_ptr().add(p)));
                if what.data {
                    let al = [
                        _mm256_permute4x64_pd::<0b01_00_00_00>(av),
                        _mm256_permute4x64_pd::<0b10_10_01_01>(av),
                        _mm256_permute4x64_pd::<0b11_11_11_10>(av),
                    ];
                    for v in 0..3 {
                        let q = 3 * p + 4 * v;
                        let iv = _mm256_cvtps_pd(_mm_loadu_ps(b.img.as_ptr().add(q)));
                        let sv = _mm256_cvtps_pd(_mm_loadu_ps(b.bg.as_ptr().add(q)));
                        let keep = _mm256_mul_pd(_mm256_sub_pd(one, al[v]), sv);
                        let r = _mm256_sub_pd(_mm256_sub_pd(iv, keep), _mm256_mul_pd(al[v], cv[v]));
                        acc[v] = _mm256_add_pd(acc[v], _mm256_mul_pd(r, r));
                    }
                }
                if what.alpha {
                    ridge = _mm256_add_pd(ridge, _mm256_mul_pd(av, av));
                    match b.nu {
                        Nu::PerPixel(nu) => {
                            let nv = _mm256_cvtps_pd(_mm_loadu_ps(nu.as_ptr().add(p)));
                            sparsity = _mm256_add_pd(sparsity, _mm256_mul_pd(nv, av));
                        }
                        Nu::Uniform(_) => {
                            sparsity = _mm256_add_pd(sparsity, _mm256_mul_pd(uniform, av));
                        }
                        Nu::None => {}
                    }
                }
                p += 4;
            }
            for (lanes, v) in self.data.iter_mut().zip(acc) {
                _mm256_storeu_pd(lanes.as_mut_ptr(), v);
            }
            _mm256_storeu_pd(self.ridge.as_mut_ptr(), ridge);
            _mm256_storeu_pd(self.sparsity.as_mut_ptr(), sparsity);
            p
        }
    }

    /// The frame's sums from its lanes, in a fixed order.
    fn total(&self) -> FrameSums {
        let four = |l: &[f64; 4]| (l[0] + l[1]) + (l[2] + l[3]);
        FrameSums {
            data: (four(&self.data[0]) + four(&self.data[1])) + four(&self.data[2]),
            ridge: four(&self.ridge),
            sparsity: four(&self.sparsity),
        }
    }
}

/// Whether [`Lanes::add`] may take its AVX2 path on this processor.
fn residual_simd() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Σ ‖∇S‖² over 4-neighbour pairs inside the image, each once (module docs).
fn gradient_sq(bg: &[f32], w: usize, h: usize) -> f64 {
    // Row by row in parallel, each row's sum in one chain, the rows then added in order:
    // the same total on any thread count.
    let rows: Vec<f64> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut grad = 0.0f64;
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
            grad
        })
        .collect();
    rows.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 lanes are the scalar loop's bits, over blocks with a scalar tail (n not a
    /// multiple of four), for every prior; and the lanes add up to the data term's formula.
    #[test]
    fn simd_lanes_match_scalar_bit_for_bit() {
        let n = 23;
        let val = |seed: usize, i: usize| ((i * 7919 + seed * 104_729) % 1000) as f32 / 997.0;
        let img: Vec<f32> = (0..3 * n).map(|i| val(1, i)).collect();
        let bg: Vec<f32> = (0..3 * n).map(|i| val(2, i)).collect();
        let a: Vec<f32> = (0..n).map(|i| val(3, i)).collect();
        let nu: Vec<f32> = (0..n).map(|i| val(4, i)).collect();
        let c = [0.81f32, 0.87, 0.93].map(f64::from);
        let what = Sums {
            data: true,
            alpha: true,
        };
        for prior in [Nu::None, Nu::Uniform(0.37), Nu::PerPixel(&nu)] {
            // Two blocks, as sums_n feeds them: pixels 0..8 and 8..23.
            let run = |simd: bool| {
                let mut l = Lanes::default();
                for (i0, i1) in [(0, 8), (8, n)] {
                    let block = Block {
                        img: &img[3 * i0..3 * i1],
                        a: &a[i0..i1],
                        bg: &bg[3 * i0..3 * i1],
                        nu: prior.slice(i0, i1),
                        c,
                    };
                    l.add(&block, what, simd);
                }
                l.total()
            };
            let want = run(false);
            if residual_simd() {
                let got = run(true);
                assert_eq!(got.data.to_bits(), want.data.to_bits());
                assert_eq!(got.ridge.to_bits(), want.ridge.to_bits());
                assert_eq!(got.sparsity.to_bits(), want.sparsity.to_bits());
            }
            // The formula, summed plainly.
            let (mut data, mut ridge, mut sparsity) = (0.0f64, 0.0f64, 0.0f64);
            for i in 0..n {
                let ai = a[i] as f64;
                for j in 0..3 {
                    let r = img[3 * i + j] as f64 - (1.0 - ai) * bg[3 * i + j] as f64 - ai * c[j];
                    data += r * r;
                }
                ridge += ai * ai;
                sparsity += ai
                    * match prior {
                        Nu::None => 0.0,
                        Nu::Uniform(v) => v,
                        Nu::PerPixel(m) => m[i] as f64,
                    };
            }
            assert!((want.data - data).abs() <= 1e-12 * data);
            assert!((want.ridge - ridge).abs() <= 1e-12 * ridge);
            assert!((want.sparsity - sparsity).abs() <= 1e-12 * sparsity.max(1e-300));
        }
    }
}
