//! The sparsity prior's noise model (docs/math.md §9, an extension beyond §1).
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
//! κ = [`super::SolveSettings::sparsity`] (default 4) robust standard deviations. ν is a constant
//! of the energy for the whole solve, so every non-direction step still never raises E, and
//! the term is reported on its own ([`super::EnergyRecord::sparsity`]). κ = 0 gives the paper's
//! energy exactly (and skips debiasing, `phases.rs`).

use super::energy::Prior;
use super::samples::samples3;
use super::stats::inverse_normal_cdf;
use crate::bake::sorting::{LANES, Network, from_order_key, order_key};
use crate::progress::Progress;
use ndarray::Array3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::sync::Arc;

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

/// [`NoiseModel::Auto`] takes [`NoiseModel::SceneMotion`] only on clips of at least this
/// many frames. Its spread below the median is read from the samples below it: half the
/// clip. With fewer, a pixel that rain covers in one or two frames has its median raised and
/// its few samples below it read that rain as noise, and ν swallows the rain: on a 4-frame
/// clip of a traffic camera with light rain the background fell to 29.9 dB against 46.9 dB
/// with the static reading, on a 10-frame one to 22.4 against 39.3 (docs/accuracy.md §8).
pub const SCENE_MOTION_MIN_FRAMES: usize = 16;

/// With the κ it was not given (`SolveSettings::sparsity_adapts`), a solve under the
/// static reading scales κ by (ratio / [`DENSE_RAIN_RATIO`])⁻², down to this fraction of
/// it: the denser the rain, the less of it is near the noise, and the more a large κ costs
/// (it erases faint rain into S). On the corpus of docs/accuracy.md §8 the best κ fell from
/// 4 at a ratio near 1.8, through 1–2 at 3.1–3.9, to the smallest tried (0.5) in rain that
/// covers half the frame or more (ratios of 4.4 and above).
pub const MIN_KAPPA_FRACTION: f64 = 1.0 / 8.0;

/// With the κ it was not given, a solve under [`NoiseModel::SceneMotion`] takes this
/// fraction of it. That reading's σ_i is the spread below the median, which already takes in
/// what the scene does besides rain (the static reading's bottom gap does not), so fewer of
/// them clear it: on the four clips of docs/accuracy.md §8 where scene-motion is chosen,
/// κ = 2 gave a lower α error than κ = 4 on every one (a traffic camera with light rain,
/// 30 frames: 0.0134 against 0.0172) and a background within 0.3 dB (NTURain a1: 45.3
/// against 45.0 dB).
pub const SCENE_MOTION_KAPPA_FRACTION: f64 = 0.5;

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
    /// The clip-wide medians of σ_i (bottom gap, spread below the median) that floor every
    /// pixel's noise: what a part of the frame takes from the whole (`--tile`).
    pub floors: [f32; 2],
    /// The κ the weights were made with: the one given, or its adapted value
    /// ([`adapted_kappa`]).
    pub kappa: f64,
}

/// κ for a clip whose noise was read `model` with dense ratio `ratio`, from the κ given
/// for noise-level rain under the static reading:
/// * [`NoiseModel::SceneMotion`] takes [`SCENE_MOTION_KAPPA_FRACTION`] of it;
/// * the static reading takes it up to [`DENSE_RAIN_RATIO`], then scaled by
///   (ratio / DENSE_RAIN_RATIO)⁻², never below [`MIN_KAPPA_FRACTION`] of it.
pub fn adapted_kappa(kappa: f64, model: NoiseModel, ratio: f64) -> f64 {
    if model == NoiseModel::SceneMotion {
        return kappa * SCENE_MOTION_KAPPA_FRACTION;
    }
    // A NaN ratio (no estimate) leaves κ as given.
    if ratio.is_nan() || ratio <= DENSE_RAIN_RATIO as f64 {
        return kappa;
    }
    let scale = (DENSE_RAIN_RATIO as f64 / ratio).powi(2);
    kappa * scale.clamp(MIN_KAPPA_FRACTION, 1.0)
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
    sparsity_weights_with(frames, median, color, kappa, noise, None, false)
}

/// [`sparsity_weights`] with the clip-wide floors (and so the dense ratio) given rather than
/// read from these frames: a tile of a larger frame uses the floors of the whole, or of a
/// proxy of it, so that its ν matches the whole frame's (the floors are the only clip-wide
/// statistic of the prior; with `noise` Auto they also decide the model). With `adapt`, κ
/// is [`adapted_kappa`]'s for the model and ratio found.
pub(super) fn sparsity_weights_with(
    frames: &[Array3<f32>],
    median: &Array3<f32>,
    color: [f32; 3],
    kappa: f64,
    noise: NoiseModel,
    floors: Option<[f32; 2]>,
    adapt: bool,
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
            floors: [0.0; 2],
            kappa: kappa.max(0.0),
        };
    }
    let imgs: Vec<Cow<[f32]>> = frames.iter().map(samples3).collect();
    let gap_rank = (imgs.len() / 8).max(1).min(imgs.len() - 1);
    let gap_scale = expected_normal_gap(imgs.len(), gap_rank) as f32;
    // Both estimates per pixel: [bottom gap, spread below the median].
    let mut both = vec![[0.0f32; 2]; n];
    // Pixel i's samples projected on C − S, less the median's projection.
    let sample = |img: &[f32], i: usize, centre: f32| {
        (0..3)
            .map(|j| (color[j] - bg[3 * i + j]) * img[3 * i + j])
            .sum::<f32>()
            - centre
    };
    let centre_of = |i: usize| -> f32 {
        (0..3)
            .map(|j| (color[j] - bg[3 * i + j]) * bg[3 * i + j])
            .sum()
    };
    // Both estimates from one pixel's samples, sorted ascending.
    let estimates = |sorted: &[f32]| {
        let gap = (sorted[gap_rank] - sorted[0]) / gap_scale;
        // The samples below the median are sorted[..below], ascending; the median of
        // their distances to it is the one at rank below/2 counted from the top.
        let below = sorted.partition_point(|&b| b < 0.0);
        let spread = if below == 0 {
            0.0
        } else {
            -1.4826 * sorted[below - 1 - below / 2]
        };
        [gap, spread]
    };
    let net = Network::new(imgs.len());
    both.par_chunks_mut(1024).enumerate().for_each_init(
        || {
            (
                Vec::with_capacity(imgs.len()),
                vec![[0u32; LANES]; imgs.len()],
            )
        },
        |(buf, keys): &mut (Vec<f32>, Vec<[u32; LANES]>), (c, chunk)| {
            let mut o0 = 0;
            if let Some(net) = &net {
                // Eight pixels at a time, their samples sorted side by side (the same
                // sorted values as sort_unstable_by(total_cmp): bake::sorting).
                while o0 + LANES <= chunk.len() {
                    let i0 = c * 1024 + o0;
                    let centres: [f32; LANES] = std::array::from_fn(|l| centre_of(i0 + l));
                    for (key, img) in keys.iter_mut().zip(&imgs) {
                        for l in 0..LANES {
                            key[l] = order_key(sample(img, i0 + l, centres[l]));
                        }
                    }
                    net.sort(keys);
                    for l in 0..LANES {
                        buf.clear();
                        buf.extend(keys.iter().map(|key| from_order_key(key[l])));
                        chunk[o0 + l] = estimates(buf);
                    }
                    o0 += LANES;
                }
            }
            for (o, v) in chunk.iter_mut().enumerate().skip(o0) {
                let i = c * 1024 + o;
                let centre = centre_of(i);
                buf.clear();
                buf.extend(imgs.iter().map(|img| sample(img, i, centre)));
                buf.sort_unstable_by(|p, q| p.total_cmp(q));
                *v = estimates(buf);
            }
        },
    );
    let [gap_floor, spread_floor] =
        floors.unwrap_or_else(|| [clip_floor(&both, 0), clip_floor(&both, 1)]);
    let dense_ratio = if gap_floor > 0.0 {
        (spread_floor / gap_floor) as f64
    } else if spread_floor > 0.0 {
        f64::INFINITY
    } else {
        1.0
    };
    let model = match noise {
        NoiseModel::Auto
            if imgs.len() < SCENE_MOTION_MIN_FRAMES
                || resolved_ratio(&both, gap_floor, spread_floor, dense_ratio)
                    >= DENSE_RAIN_RATIO as f64 =>
        {
            NoiseModel::Static
        }
        NoiseModel::Auto => NoiseModel::SceneMotion,
        m => m,
    };
    let kappa = if adapt {
        adapted_kappa(kappa, model, dense_ratio)
    } else {
        kappa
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
        floors: [gap_floor, spread_floor],
        kappa,
    }
}

/// The dense ratio [`NoiseModel::Auto`] decides on. Where quantisation ties the darkest
/// samples at most pixels ([`clip_floor`] fell back from a zero median), the clip-wide
/// ratio compares the spread with a gap that quantisation has shrunk, so it reads noise
/// as dense rain (a traffic camera's 8-bit clip with light rain: 111); it is then read
/// over the pixels whose gap the quantisation left (gap > 0) only, where both estimates
/// see the same noise.
fn resolved_ratio(both: &[[f32; 2]], gap_floor: f32, spread_floor: f32, ratio: f64) -> f64 {
    let tied = both.iter().filter(|v| v[0] <= 0.0).count();
    if tied * 2 < both.len() || gap_floor <= 0.0 && spread_floor <= 0.0 {
        return ratio;
    }
    let resolved: Vec<[f32; 2]> = both.iter().copied().filter(|v| v[0] > 0.0).collect();
    if resolved.is_empty() {
        return ratio;
    }
    let (gap, spread) = (clip_floor(&resolved, 0), clip_floor(&resolved, 1));
    if gap > 0.0 {
        (spread / gap) as f64
    } else {
        ratio
    }
}

/// The clip-wide σ of estimate `k` (0: bottom gap, 1: spread below the median): the median
/// over pixels, robust to the pixels rain raises. Footage quantised to 8 bits (or compressed
/// flat) ties its darkest samples at most pixels of a smooth region, so the median of the
/// bottom gap can be exactly 0 although the footage is noisy — and ν would vanish with it
/// (a traffic camera's clip: every κ gave the paper's energy). There the floor is the mean
/// of the lower three quarters of the estimates instead: each estimate is scaled to σ in
/// expectation ([`expected_normal_gap`]), quantisation moves that expectation little, and
/// the quarter left out keeps rain-raised pixels from inflating it.
fn clip_floor(both: &[[f32; 2]], k: usize) -> f32 {
    let mut col: Vec<f32> = both.iter().map(|v| v[k]).collect();
    if col.is_empty() {
        return 0.0;
    }
    let mid = col.len() / 2;
    let median = *col.select_nth_unstable_by(mid, |p, q| p.total_cmp(q)).1;
    if median > 0.0 {
        return median;
    }
    let q3 = (col.len() * 3 / 4).max(1);
    col.select_nth_unstable_by(q3 - 1, |p, q| p.total_cmp(q));
    let lower = &col[..q3];
    (lower.iter().map(|&v| v as f64).sum::<f64>() / lower.len() as f64) as f32
}

/// E[X₍ᵣ₊₁₎ − X₍₁₎] for `k` standard normal samples (order statistics counted from 1), by
/// Blom's approximation E[X₍ᵢ₎] ≈ Φ⁻¹((i − 0.375)/(k + 0.25)), within 2% of the exact
/// values for k ≥ 4 (e.g. k = 8, r = 1: 0.581 against 0.572; k = 16, r = 2: 0.777
/// against 0.776, from tables of normal order statistics).
pub fn expected_normal_gap(k: usize, r: usize) -> f64 {
    let e = |i: usize| inverse_normal_cdf((i as f64 - 0.375) / (k as f64 + 0.25));
    e(r + 1) - e(1)
}

/// The prior a solve runs with, and how its noise was read.
#[derive(Clone, Debug)]
pub(super) struct ChosenPrior {
    pub prior: Prior,
    /// The model used ([`NoiseModel::Auto`] resolved; as asked when ν was given).
    pub model: NoiseModel,
    /// [`NoiseEstimate::dense_ratio`]; None when ν was given or κ = 0.
    pub ratio: Option<f64>,
    /// [`NoiseEstimate::floors`]; None when ν was given.
    pub floors: Option<[f32; 2]>,
    /// The κ the prior was made with ([`NoiseEstimate::kappa`]); None when ν was given.
    pub kappa: Option<f64>,
}

/// The solve's prior: ν = `weight` for every pixel when given, else ν_i from
/// [`sparsity_weights`] with κ = `kappa` (S⁰ = `median`, C⁰ = `color`); notes the model
/// chosen. Fixed before the first step, so E is one function through the EM phase. With
/// `floors` (a tile following the whole frame) the clip-wide floors are those given.
#[allow(clippy::too_many_arguments)]
pub(super) fn choose_prior(
    frames: &[Array3<f32>],
    median: &Array3<f32>,
    color: [f32; 3],
    kappa: f64,
    weight: Option<f64>,
    noise: NoiseModel,
    floors: Option<[f32; 2]>,
    adapt: bool,
    progress: &dyn Progress,
) -> ChosenPrior {
    if let Some(v) = weight {
        return ChosenPrior {
            prior: Prior::Uniform(v),
            model: noise,
            ratio: None,
            floors: None,
            kappa: None,
        };
    }
    let est = sparsity_weights_with(frames, median, color, kappa, noise, floors, adapt);
    if kappa > 0.0 {
        progress.note(&match est.model {
            NoiseModel::Static => format!(
                "solve: each pixel's noise measured from its darkest samples over {} frame{}, \
                 which rain cannot brighten (--noise static); rain counts where it stands {:.2} \
                 noise levels above the background (--sparsity)",
                frames.len(),
                if frames.len() == 1 { "" } else { "s" },
                est.kappa
            ),
            _ => format!(
                "solve: each pixel's noise measured from how far its samples fall below its \
                 median, which takes in what the scene does besides rain (--noise \
                 scene-motion); rain counts where it stands {:.2} noise levels above the \
                 background (--sparsity)",
                est.kappa
            ),
        });
    }
    ChosenPrior {
        prior: Prior::PerPixel(Arc::new(est.weights)),
        model: est.model,
        ratio: (kappa > 0.0).then_some(est.dense_ratio),
        floors: Some(est.floors),
        kappa: Some(est.kappa),
    }
}
