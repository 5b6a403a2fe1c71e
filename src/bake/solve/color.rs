//! The rain colour: C⁰ (docs/math.md §1, step 1), the C-step (step 5), and the clip's
//! colour from per-frame ones.

use super::samples::{samples2, samples3};
use ndarray::{Array2, Array3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How the rain colour C is found (docs/math.md §1, steps 1 and 5).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ColorFit {
    /// C⁰ where the rain samples' lines from S⁰ meet ([`converging_lines`]), held through
    /// the solve; where they do not meet in one colour, as [`ColorFit::Energy`].
    #[default]
    Lines,
    /// The paper's: C⁰ a high percentile of the brightened samples, then the C-steps.
    Energy,
}

impl ColorFit {
    pub fn name(self) -> &'static str {
        match self {
            ColorFit::Lines => "lines",
            ColorFit::Energy => "energy",
        }
    }
}

impl std::fmt::Display for ColorFit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for ColorFit {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "lines" => Ok(ColorFit::Lines),
            "energy" => Ok(ColorFit::Energy),
            _ => Err(format!("'{s}' is not a colour fit (lines or energy)")),
        }
    }
}

/// C⁰ and where it came from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InitialColor {
    pub color: [f32; 3],
    /// The point where the lines meet ([`converging_lines`]), with the number of lines
    /// that agreed on it; None where C⁰ is the percentile.
    pub lines: Option<usize>,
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

/// C⁰ (docs/math.md §1, step 1) from the samples whose mean channel exceeds the median
/// background by more than `threshold`: with [`ColorFit::Lines`], where they are consistent
/// with one colour, the point their lines from S⁰ through I meet ([`converging_lines`]);
/// otherwise the `percentile` of each channel over them. The lines' colour must lie within
/// the C-step's bound `[0, c_max]`. None when fewer than 16 such samples exist (no rain to
/// speak of).
pub fn initial_color(
    frames: &[Array3<f32>],
    median: &Array3<f32>,
    threshold: f64,
    percentile: f64,
    fit: ColorFit,
    c_max: f32,
) -> Option<InitialColor> {
    let bg = samples3(median);
    let n = bg.len() / 3;
    let total = n * frames.len();
    // Cap the candidate set near a million samples: a percentile needs no more.
    let stride = (total / 1_000_000).max(1);
    let per_frame: Vec<Vec<Sample>> = frames
        .par_iter()
        .enumerate()
        .map(|(k, f)| {
            let img = samples3(f);
            let mut out = Vec::new();
            let mut i = (k * 7919) % stride;
            while i < n {
                let d = (0..3)
                    .map(|j| (img[3 * i + j] - bg[3 * i + j]) as f64)
                    .sum::<f64>()
                    / 3.0;
                if d > threshold {
                    out.push(Sample {
                        image: [img[3 * i], img[3 * i + 1], img[3 * i + 2]],
                        background: [bg[3 * i], bg[3 * i + 1], bg[3 * i + 2]],
                    });
                }
                i += stride;
            }
            out
        })
        .collect();
    let samples: Vec<Sample> = per_frame.into_iter().flatten().collect();
    if samples.len() < 16 {
        return None;
    }
    let mut c = [0.0f32; 3];
    for (j, c) in c.iter_mut().enumerate() {
        let mut v: Vec<f32> = samples.iter().map(|s| s.image[j]).collect();
        let idx = ((v.len() - 1) as f64 * percentile).round() as usize;
        let (_, x, _) = v.select_nth_unstable_by(idx, |a, b| a.total_cmp(b));
        *c = *x;
    }
    let met = match fit {
        ColorFit::Lines => converging_lines(&samples, c, c_max),
        ColorFit::Energy => None,
    };
    Some(match met {
        Some((color, n)) => InitialColor {
            color,
            lines: Some(n),
        },
        None => InitialColor {
            color: c,
            lines: None,
        },
    })
}

/// A sample brighter than the median background: I and S⁰ at one pixel of one frame.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    pub image: [f32; 3],
    pub background: [f32; 3],
}

/// The rain colour where the samples' lines meet, and how many samples agreed on it
/// (docs/math.md §1, step 1). Under rain I = S + α(C − S): C lies on the line from S through
/// I, beyond I (α ≤ 1), for every rain sample, whatever its background, and a background
/// biased towards C by the rain (the median of a pixel wet in most frames) still lies on
/// that line. So C is fitted to the samples with a free α per sample and no regulariser:
/// C minimises Σ |I − S − α(C − S)|², the distance of each I from the line S→C, measured
/// at I where the noise is (so noise does not pull C towards the backgrounds, as it would
/// a fit of the lines' meeting point with directions read from the noisy I − S). α is
/// eliminated (variable projection; Gauss–Newton in C, Kaufman's Jacobian), starting from
/// `start`; each round keeps the samples within 3 robust deviations of their lines, so
/// samples that are not rain's (a passing object, a clipped highlight) drop out. None where
/// the samples do not agree on one colour within `[0, c_max]`: fewer than half of them
/// kept, more than 5% of the kept ones would need α > 1, the lines all but parallel
/// (backgrounds of one hue leave C free along that hue), or C beyond the bound (lines that
/// are parallel rather than meeting, or that meet behind the backgrounds).
pub fn converging_lines(
    samples: &[Sample],
    start: [f32; 3],
    c_max: f32,
) -> Option<([f32; 3], usize)> {
    let brightest = samples
        .iter()
        .map(|s| s.image.iter().copied().fold(0.0f32, f32::max))
        .fold(0.0f32, f32::max);
    // (S, I − S) per sample; clipped samples sit off their lines. A quarter of a million
    // samples fix three unknowns to far below the noise, and each round passes over them.
    let stride = samples.len().div_ceil(MAX_LINE_SAMPLES).max(1);
    let pairs: Vec<([f64; 3], [f64; 3])> = samples
        .iter()
        .step_by(stride)
        .filter(|s| s.image.iter().all(|&v| v < 0.99 * brightest))
        .map(|s| {
            let bg = s.background.map(f64::from);
            (bg, std::array::from_fn(|j| s.image[j] as f64 - bg[j]))
        })
        .collect();
    if pairs.len() < 16 {
        return None;
    }
    let dot = |a: &[f64; 3], b: &[f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    // For C = c: the sample's α along S→C, the direction S→C (unit) and the residual
    // r − α d (the part of I − S off the line); None where C sits on the background.
    let fit = |c: &[f64; 3], (bg, r): &([f64; 3], [f64; 3])| {
        let d: [f64; 3] = std::array::from_fn(|j| c[j] - bg[j]);
        let dd = dot(&d, &d);
        (dd > 1e-12).then(|| {
            let a = dot(r, &d) / dd;
            let e: [f64; 3] = std::array::from_fn(|j| r[j] - a * d[j]);
            let n = dd.sqrt();
            (a, d.map(|x| x / n), e)
        })
    };
    // Every sample's fit at `c`, the samples within 3 robust deviations (1.4826 × the
    // median) of their lines kept; a sample whose background is C is dropped.
    let kept_fits = |c: &[f64; 3]| {
        let fits: Vec<_> = pairs.iter().map(|p| fit(c, p)).collect();
        let mut dist: Vec<f64> = fits
            .iter()
            .map(|f| f.map_or(f64::INFINITY, |(_, _, e)| dot(&e, &e).sqrt()))
            .collect();
        let mid = dist.len() / 2;
        let (_, &mut med, _) = dist.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
        let cut = 3.0 * 1.4826 * med;
        fits.into_iter()
            .flatten()
            .filter(move |(_, _, e)| dot(e, e).sqrt() <= cut)
    };
    let mut c = start.map(f64::from);
    for _ in 0..50 {
        // Gauss–Newton: Σ α² P and Σ α P r over the kept samples, P = 1 − d̂d̂ᵀ; P r is the
        // residual e itself (e ⟂ d).
        let mut a = [[0.0f64; 3]; 3];
        let mut b = [0.0f64; 3];
        for (al, u, e) in kept_fits(&c) {
            for r in 0..3 {
                for q in 0..3 {
                    let proj = if r == q { 1.0 } else { 0.0 } - u[r] * u[q];
                    a[r][q] += al * al * proj;
                }
                b[r] += al * e[r];
            }
        }
        let mut step = solve3(a, b)?;
        // A step longer than a fifth of the range is cut to it (the fit is far off).
        let len = dot(&step, &step).sqrt();
        if len > 0.2 {
            step = step.map(|x| x * 0.2 / len);
        }
        for j in 0..3 {
            c[j] += step[j];
        }
        if len < 1e-7 {
            break;
        }
    }
    // Beyond the C-step's bound is the fit running off along lines that do not meet (they
    // are parallel, or meet behind the backgrounds, as under a flicker of exposure).
    if !c
        .iter()
        .all(|v| v.is_finite() && *v >= 0.0 && *v <= c_max as f64)
    {
        return None;
    }
    let mut inside = 0usize;
    let mut beyond = 0usize;
    for (a, _, _) in kept_fits(&c) {
        inside += 1;
        if a > 1.0 {
            beyond += 1;
        }
    }
    let agree = 2 * inside >= pairs.len() && (beyond as f64) <= 0.05 * inside as f64;
    agree.then(|| (c.map(|v| v as f32), inside))
}

/// The most samples [`converging_lines`] fits (evenly spaced among them).
const MAX_LINE_SAMPLES: usize = 250_000;

/// The solution of the symmetric 3×3 system `a x = b` by Cramer's rule; None where `a` is
/// all but singular (its determinant below 10⁻⁶ of a well-spread matrix of its trace).
fn solve3(a: [[f64; 3]; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(a);
    let scale = (a[0][0] + a[1][1] + a[2][2]) / 3.0;
    if d.is_nan() || d <= 1e-6 * scale * scale * scale {
        return None;
    }
    Some(std::array::from_fn(|c| {
        let mut m = a;
        for r in 0..3 {
            m[r][c] = b[r];
        }
        det(m) / d
    }))
}

/// The α²-weighted mean of the per-frame colours (their plain mean when α ≡ 0).
pub(super) fn clip_color(colors: &[[f32; 3]], alpha: &[Array2<f32>]) -> [f32; 3] {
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

    /// A small deterministic generator (xorshift64*), uniform in [0, 1).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f32 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            ((self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 40) as f32) / (1u64 << 24) as f32
        }
        /// Roughly normal, σ = 1 (sum of four uniforms).
        fn normal(&mut self) -> f32 {
            (0..4).map(|_| self.next()).sum::<f32>() * (3.0f32).sqrt() - 2.0 * (3.0f32).sqrt()
        }
    }

    /// Rain samples I = S + α(C − S) + noise over backgrounds of many hues.
    fn rain(c: [f32; 3], n: usize, noise: f32, rng: &mut Lcg) -> Vec<Sample> {
        (0..n)
            .map(|_| {
                let background = [
                    0.05 + 0.5 * rng.next(),
                    0.05 + 0.5 * rng.next(),
                    0.05 + 0.5 * rng.next(),
                ];
                let a = 0.2 + 0.8 * rng.next();
                let image = std::array::from_fn(|j| {
                    background[j] + a * (c[j] - background[j]) + noise * rng.normal()
                });
                Sample { image, background }
            })
            .collect()
    }

    #[test]
    fn lines_meet_at_the_rain_colour() {
        let truth = [0.7f32, 0.8, 0.9];
        let mut rng = Lcg(0x9e37_79b9_7f4a_7c15);
        let samples = rain(truth, 4000, 0.003, &mut rng);
        // Started far off (grey, dim), as the percentile would be.
        let (c, n) = converging_lines(&samples, [0.5, 0.5, 0.5], 1.0).expect("lines meet");
        for j in 0..3 {
            assert!((c[j] - truth[j]).abs() < 0.01, "{c:?} against {truth:?}");
        }
        assert!(n > 3000, "{n} lines kept");
    }

    #[test]
    fn lines_from_other_things_drop_out() {
        let truth = [0.7f32, 0.8, 0.9];
        let mut rng = Lcg(7);
        let mut samples = rain(truth, 3000, 0.003, &mut rng);
        // A quarter more samples brightened in random directions (a passing car's lights).
        for _ in 0..1000 {
            let background = [
                0.1 + 0.3 * rng.next(),
                0.1 + 0.3 * rng.next(),
                0.1 + 0.3 * rng.next(),
            ];
            let image = std::array::from_fn(|j| background[j] + 0.05 + 0.3 * rng.next());
            samples.push(Sample { image, background });
        }
        let start = [0.6, 0.6, 0.6];
        let (c, _) = converging_lines(&samples, start, 1.0).expect("lines meet");
        for j in 0..3 {
            assert!((c[j] - truth[j]).abs() < 0.02, "{c:?} against {truth:?}");
        }
    }

    #[test]
    fn lines_of_one_hue_leave_the_colour_free() {
        // Grey backgrounds, grey rain: every line is the grey axis, so no point is nearer all
        // of them than another along it.
        let mut rng = Lcg(3);
        let samples: Vec<Sample> = (0..2000)
            .map(|_| {
                let g = 0.05 + 0.5 * rng.next();
                let a = 0.2 + 0.8 * rng.next();
                let v = g + a * (0.8 - g);
                Sample {
                    image: [v; 3],
                    background: [g; 3],
                }
            })
            .collect();
        assert_eq!(converging_lines(&samples, [0.6; 3], 1.0), None);
    }

    #[test]
    fn a_flicker_is_not_rain() {
        // Brightening by exposure, I = 1.3 S: the lines all meet at black, behind every
        // background (α < 0), where no rain colour can be.
        let mut rng = Lcg(11);
        let samples: Vec<Sample> = (0..2000)
            .map(|_| {
                let background = [
                    0.1 + 0.5 * rng.next(),
                    0.1 + 0.5 * rng.next(),
                    0.1 + 0.5 * rng.next(),
                ];
                let image = std::array::from_fn(|j| 1.3 * background[j] + 0.002 * rng.normal());
                Sample { image, background }
            })
            .collect();
        assert_eq!(converging_lines(&samples, [0.8; 3], 1.0), None);
    }

    #[test]
    fn solve3_matches_a_hand_solution() {
        // [[2,1,0],[1,3,1],[0,1,4]] x = [3,5,5] has x = (1, 1, 1).
        let x = solve3(
            [[2.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 4.0]],
            [3.0, 5.0, 5.0],
        )
        .unwrap();
        for v in x {
            assert!((v - 1.0).abs() < 1e-12, "{x:?}");
        }
        assert_eq!(
            solve3(
                [[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                [1.0; 3]
            ),
            None
        );
    }
}
