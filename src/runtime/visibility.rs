//! Will the rain show? A render's rain measured against the plate it lies on, as a viewer
//! of the 8-bit frame would see it (docs/math.md §20): a pixel shows rain when the rain
//! changes its encoded luma by more than the plate's own noise (three standard deviations,
//! estimated from the plate alone) and by at least one code value. A scene whose rain
//! makes almost no pixel stand out gets a note that says so, with the numbers and why.

use crate::imageio::linear_to_srgb;
use ndarray::{Array2, Array3};

/// Below this share of a frame's pixels showing rain, the rain is called nearly invisible
/// (real heavy rain covers about 1% of a frame; light rain a tenth of that).
pub const VISIBLE_SHARE: f64 = 5e-4;

/// How many of the plate's noise standard deviations a change must exceed to be seen.
pub const NOISE_SIGMAS: f64 = 3.0;

/// What the rain of one frame does to it, in 8-bit code values of encoded (sRGB) luma.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Visibility {
    /// The largest change the rain makes to a pixel's luma, in code values (0–255).
    pub peak_codes: f64,
    /// The plate's noise, one standard deviation, in code values.
    pub noise_codes: f64,
    /// The change a pixel needs to show rain: max(3σ, 1 code value).
    pub threshold_codes: f64,
    /// Pixels whose change reaches the threshold.
    pub visible_pixels: usize,
    pub pixels: usize,
}

impl Visibility {
    /// The share of the frame's pixels that show rain.
    pub fn share(&self) -> f64 {
        self.visible_pixels as f64 / self.pixels.max(1) as f64
    }

    /// True when almost no pixel shows rain ([`VISIBLE_SHARE`]).
    pub fn nearly_invisible(&self) -> bool {
        self.share() < VISIBLE_SHARE
    }
}

/// Encoded luma (Rec. 709 weights on the sRGB-encoded channels, as a viewer's 8-bit frame
/// holds it), in code values.
fn luma_codes(img: &Array3<f32>) -> Array2<f64> {
    let (h, w, _) = img.dim();
    Array2::from_shape_fn((h, w), |(y, x)| {
        let e = |c: usize| linear_to_srgb(img[[y, x, c]].clamp(0.0, 1.0)) as f64 * 255.0;
        0.2126 * e(0) + 0.7152 * e(1) + 0.0722 * e(2)
    })
}

/// The noise standard deviation of an image by Immerkær's estimator ("Fast noise variance
/// estimation", 1996): the mean absolute response to the 3×3 mask that cancels every
/// plane and ramp, σ = √(π/2) · Σ|I∗N| / (6 (W−2)(H−2)) (docs/math.md §20). Images
/// smaller than 3×3 have no interior and give 0.
pub fn noise_sigma(img: &Array2<f64>) -> f64 {
    let (h, w) = img.dim();
    if h < 3 || w < 3 {
        return 0.0;
    }
    const N: [[f64; 3]; 3] = [[1.0, -2.0, 1.0], [-2.0, 4.0, -2.0], [1.0, -2.0, 1.0]];
    let mut sum = 0.0;
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let mut r = 0.0;
            for (dy, row) in N.iter().enumerate() {
                for (dx, k) in row.iter().enumerate() {
                    r += k * img[[y + dy - 1, x + dx - 1]];
                }
            }
            sum += r.abs();
        }
    }
    (std::f64::consts::PI / 2.0).sqrt() * sum / (6.0 * (w - 2) as f64 * (h - 2) as f64)
}

/// The rain of `wet` (a frame with rain) against `dry` (the same frame without it), both
/// linear RGB `(h, w, 3)` of one size; the noise is the dry frame's own.
pub fn measure(wet: &Array3<f32>, dry: &Array3<f32>) -> Visibility {
    let (a, b) = (luma_codes(wet), luma_codes(dry));
    let noise = noise_sigma(&b);
    let threshold = (NOISE_SIGMAS * noise).max(1.0);
    let mut peak = 0.0f64;
    let mut visible = 0;
    for (p, q) in a.iter().zip(b.iter()) {
        let d = (p - q).abs();
        peak = peak.max(d);
        if d >= threshold {
            visible += 1;
        }
    }
    Visibility {
        peak_codes: peak,
        noise_codes: noise,
        threshold_codes: threshold,
        visible_pixels: visible,
        pixels: a.len(),
    }
}

/// A streak's mean α under the physical opacity (docs/math.md §14) for a drop of `d_mm`
/// falling at `speed` m/s through an exposure of `exposure_s`: its disc's area over the
/// area its path sweeps, (π/4)·D / (v·T + D).
pub fn mean_streak_alpha(d_mm: f64, speed: f64, exposure_s: f64) -> f64 {
    let d = d_mm * 1e-3;
    std::f64::consts::FRAC_PI_4 * d / (speed * exposure_s + d)
}

/// The note for a frame whose rain will hardly show, or `None` when it shows. `index` is
/// the frame, `d_mm` a typical drop diameter of the scene, `speed` its fall speed (m/s),
/// `exposure_s` the shutter and `opacity_gain` the artist's lever in force.
pub fn note(
    v: &Visibility,
    index: u64,
    d_mm: f64,
    speed: f64,
    exposure_s: f64,
    opacity_gain: f64,
) -> Option<String> {
    if !v.nearly_invisible() {
        return None;
    }
    let alpha = mean_streak_alpha(d_mm, speed, exposure_s) * opacity_gain;
    Some(format!(
        "the rain will be nearly invisible: in frame {index}, {} of {} pixels ({:.3}%) change by \
         {:.1} code values or more, the least a viewer can see over this plate (its noise is \
         {:.2} code values; {NOISE_SIGMAS}σ, at least one code value), and the brightest \
         streak changes the plate by {:.1}. Why: a streak's opacity is its drop's area over \
         the path it sweeps in the shutter, (π/4)·D/(v·T + D); a {d_mm:.1} mm drop falling \
         {speed:.1} m/s through 1/{:.0} s gives α ≈ {alpha:.3}{} (docs/math.md §14). A \
         shorter exposure_s, more or bigger drops, a brighter sky to refract, or \
         [lighting] opacity_gain makes the rain show",
        v.visible_pixels,
        v.pixels,
        100.0 * v.share(),
        v.threshold_codes,
        v.noise_codes,
        v.peak_codes,
        1.0 / exposure_s,
        if opacity_gain != 1.0 {
            format!(" with opacity_gain {opacity_gain}")
        } else {
            String::new()
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic normal deviate stream (Box–Muller on an LCG), independent of the
    /// crate's own generators.
    fn normals(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        let mut u = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| {
                let (a, b) = (u(), u());
                (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
            })
            .collect()
    }

    #[test]
    fn immerkaer_recovers_the_noise_added_to_a_ramp() {
        // A plane plus a ramp (which the mask cancels) plus noise of σ = 2: the estimate
        // must come back within 5%.
        let (h, w) = (200, 300);
        let n = normals(h * w, 7);
        let img = Array2::from_shape_fn((h, w), |(y, x)| {
            40.0 + 0.3 * x as f64 + 0.1 * y as f64 + 2.0 * n[y * w + x]
        });
        let s = noise_sigma(&img);
        assert!((s - 2.0).abs() < 0.1, "σ {s}");
        // A noiseless ramp has none.
        let ramp = Array2::from_shape_fn((h, w), |(y, x)| 0.5 * x as f64 + 2.0 * y as f64);
        assert!(noise_sigma(&ramp) < 1e-9);
    }

    #[test]
    fn a_frame_counts_the_pixels_the_rain_changes_past_the_threshold() {
        // A flat grey plate (no noise: the threshold is one code value); 30 pixels made
        // brighter by about 8 codes and 10 by a tenth of a code.
        let dry = Array3::from_elem((40, 50, 3), 0.2f32);
        let mut wet = dry.clone();
        for i in 0..30 {
            for c in 0..3 {
                wet[[i % 40, i, c]] = 0.22;
            }
        }
        for i in 30..40 {
            for c in 0..3 {
                wet[[5, i, c]] = 0.2002;
            }
        }
        let v = measure(&wet, &dry);
        assert_eq!(v.noise_codes, 0.0);
        assert_eq!(v.threshold_codes, 1.0);
        assert_eq!(v.visible_pixels, 30);
        // By hand: 255·(1.055·0.22^(1/2.4) − 0.055) = 129.13 and the same of 0.2 = 123.55.
        let by_hand = (linear_to_srgb(0.22) - linear_to_srgb(0.2)) as f64 * 255.0;
        assert!((v.peak_codes - by_hand).abs() < 1e-6, "{v:?}");
        assert!((by_hand - 5.58).abs() < 0.05, "{by_hand}");
        // 30 of 2,000 pixels is 1.5%: visible; a frame with 1 of them is not.
        assert!(!v.nearly_invisible());
        // One pixel of 10,000 is 0.01%: nearly invisible.
        let dry = Array3::from_elem((100, 100, 3), 0.2f32);
        let mut one = dry.clone();
        one[[0, 0, 1]] = 0.5;
        let v = measure(&one, &dry);
        assert_eq!(v.visible_pixels, 1);
        assert!(v.nearly_invisible());
        assert!(note(&v, 0, 2.0, 6.5, 1.0 / 50.0, 1.0).is_some());
    }

    #[test]
    fn a_streaks_mean_alpha_is_its_area_over_its_sweep() {
        // A 2 mm drop at 6.5 m/s through 1/50 s sweeps 130 mm: (π/4)·2/132.
        let a = mean_streak_alpha(2.0, 6.5, 1.0 / 50.0);
        assert!((a - std::f64::consts::FRAC_PI_4 * 2.0 / 132.0).abs() < 1e-12);
        // At rest the disc covers its own square's π/4.
        assert!((mean_streak_alpha(2.0, 0.0, 0.02) - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
    }
}
