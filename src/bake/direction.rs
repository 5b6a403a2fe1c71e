//! The principal rain direction of a frame from the spectrum of its rain matte α
//! (docs/math.md §2).
//!
//! # Angle convention
//!
//! An angle θ is in degrees from the vertical, positive clockwise as seen on screen, in
//! (−90°, 90°]. In pixel coordinates (x to the right, y down) the unit direction of fall is
//!
//! ```text
//! D = (dx, dy) = (−sin θ, cos θ)
//! ```
//!
//! so θ > 0 means the streak's top leans right: the rain falls from the upper right to the
//! lower left. θ = 0 is vertical rain. See [`direction_vector`].
//!
//! # Method
//!
//! Streaks along D put their spectral energy on the line through the origin of the
//! frequency plane perpendicular to D (docs/math.md §2). The finder removes the mean of α,
//! applies a separable Hann window (so the frame border adds no false cross), takes the 2-D
//! FFT, and measures the salience s(ψ) of each radial line at angle ψ ∈ [0°, 180°): the
//! mean of |F| sampled bilinearly at normalised frequencies ρ(cos ψ, sin ψ) (cycles per
//! pixel, so non-square frames are isotropic) for ρ from a few bins above DC up to the
//! Nyquist radius 0.5. The best line on a 0.5° grid is refined with argmin's Brent
//! minimiser on the interpolated −s(ψ). With D ⟂ (cos ψ, sin ψ) the angle is θ = ψ (mod
//! 180°), wrapped into (−90°, 90°].
//!
//! Confidence is the peak's prominence over the typical line, (s_max − median s) / s_max,
//! times a clearance factor `clamp(1 − 6σ / (s_max − median s), 0, 1)` with σ the robust
//! (MAD) spread of the profile, so that it lies in [0, 1]: a flat spectrum (no rain, pure
//! noise), whose best line is only a few σ above the median, gives about 0, a clean streak
//! field a value near 1. Below [`MIN_CONFIDENCE`] the angle falls back to vertical (0°).

use argmin::core::{CostFunction, Error as ArgminError, Executor};
use argmin::solver::brent::BrentOpt;
use ndarray::Array2;
use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};
use serde::Serialize;
use std::sync::Arc;

/// Below this confidence a frame's direction is not trusted and the angle is 0° (vertical).
pub const MIN_CONFIDENCE: f64 = 0.2;

/// A peak less than this many robust standard deviations of the salience profile above
/// its median counts as noise (the best line of a flat spectrum sits 2–4 above).
const NOISE_SIGMAS: f64 = 6.0;

/// Angular step of the coarse search over radial lines, in degrees.
const COARSE_STEP_DEG: f64 = 0.5;

/// Radii below this many frequency bins (of the shorter axis) are skipped: they hold the
/// leakage of the window and the clip's large-scale structure, not streaks.
const SKIP_BINS: f64 = 3.0;

/// A rain direction and how much to trust it.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct DirectionEstimate {
    /// Degrees from vertical, positive clockwise on screen, in (−90°, 90°].
    pub angle_deg: f64,
    /// Peak prominence of the spectral line, in [0, 1].
    pub confidence: f64,
}

impl DirectionEstimate {
    /// Vertical rain with no evidence behind it (the solver's initial D_k).
    pub const VERTICAL: DirectionEstimate = DirectionEstimate {
        angle_deg: 0.0,
        confidence: 0.0,
    };

    /// The unit direction of fall `(dx, dy)` in pixel coordinates (x right, y down).
    pub fn vector(&self) -> [f64; 2] {
        direction_vector(self.angle_deg)
    }
}

/// The unit direction of fall `(dx, dy) = (−sin θ, cos θ)` for an angle θ in degrees.
///
/// ```
/// let d = rainbake::bake::direction::direction_vector(30.0);
/// assert!((d[0] + 0.5).abs() < 1e-12 && (d[1] - 3f64.sqrt() / 2.0).abs() < 1e-12);
/// ```
pub fn direction_vector(angle_deg: f64) -> [f64; 2] {
    let t = angle_deg.to_radians();
    [-t.sin(), t.cos()]
}

/// Wraps any angle in degrees onto the line-angle range (−90°, 90°].
pub fn wrap_line_angle(deg: f64) -> f64 {
    let mut a = deg.rem_euclid(180.0);
    if a > 90.0 {
        a -= 180.0;
    }
    a
}

/// Estimates rain directions for frames of one size; the FFT plans, window and buffers are
/// made once and reused for every frame.
pub struct DirectionFinder {
    width: usize,
    height: usize,
    fft_row: Arc<dyn Fft<f32>>,
    fft_col: Arc<dyn Fft<f32>>,
    window_x: Vec<f32>,
    window_y: Vec<f32>,
    /// Columns kept of the spectrum: α is real, so |F(−k)| = |F(k)| and the columns
    /// 0..=width/2 (+1 for the bilinear neighbour) hold all of it.
    half: usize,
    /// One complex row: two windowed rows of α packed as real and imaginary parts, so one
    /// FFT transforms both.
    pair: Vec<Complex32>,
    /// Row-major (height, half) row transforms.
    rows: Vec<Complex32>,
    /// Column-major transpose of `rows` for the second pass.
    cols: Vec<Complex32>,
    scratch: Vec<Complex32>,
    /// |F| in row-major (height, half) order, unshifted (index 0 is DC).
    magnitude: Vec<f32>,
}

impl DirectionFinder {
    /// Plans the FFTs for `width × height` mattes.
    pub fn new(width: usize, height: usize) -> DirectionFinder {
        let mut planner = FftPlanner::<f32>::new();
        let fft_row = planner.plan_fft_forward(width.max(1));
        let fft_col = planner.plan_fft_forward(height.max(1));
        let scratch_len = fft_row
            .get_inplace_scratch_len()
            .max(fft_col.get_inplace_scratch_len());
        let half = (width / 2 + 2).min(width);
        let n = half * height;
        let zero = Complex32::new(0.0, 0.0);
        DirectionFinder {
            width,
            height,
            fft_row,
            fft_col,
            window_x: hann(width),
            window_y: hann(height),
            half,
            pair: vec![zero; width],
            rows: vec![zero; n],
            cols: vec![zero; n],
            scratch: vec![zero; scratch_len],
            magnitude: vec![0.0; n],
        }
    }

    /// The frame size this finder was planned for, `(width, height)`.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The rain direction of one matte α shaped `(height, width)`. A matte of another size
    /// re-plans the finder for that size. Non-finite values count as 0.
    pub fn estimate(&mut self, alpha: &Array2<f32>) -> DirectionEstimate {
        let (h, w) = alpha.dim();
        if (w, h) != (self.width, self.height) {
            *self = DirectionFinder::new(w, h);
        }
        // Too small for any radial line above the skipped radii.
        if w < 8 || h < 8 {
            return DirectionEstimate::VERTICAL;
        }
        if !self.spectrum(alpha) {
            return DirectionEstimate::VERTICAL;
        }
        let steps = (180.0 / COARSE_STEP_DEG).round() as usize;
        let profile: Vec<f64> = (0..steps)
            .map(|s| self.salience(s as f64 * COARSE_STEP_DEG))
            .collect();
        let (best, &s_max) = profile
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .expect("at least one line");
        if s_max.is_nan() || s_max <= 0.0 {
            return DirectionEstimate::VERTICAL;
        }
        let median = median_of(profile.clone());
        let spread = 1.4826 * median_of(profile.iter().map(|s| (s - median).abs()).collect());
        let lift = s_max - median;
        // Prominence over the typical line, discounted unless the peak stands well clear
        // of the profile's own fluctuation (a flat spectrum's best line is only a few
        // robust standard deviations above its median).
        let prominence = (lift / s_max).clamp(0.0, 1.0);
        let clearance = if lift > 0.0 {
            (1.0 - NOISE_SIGMAS * spread / lift).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let confidence = prominence * clearance;
        if confidence < MIN_CONFIDENCE {
            return DirectionEstimate {
                angle_deg: 0.0,
                confidence,
            };
        }
        let coarse = best as f64 * COARSE_STEP_DEG;
        let psi = self.refine(coarse).unwrap_or(coarse);
        DirectionEstimate {
            angle_deg: wrap_line_angle(psi),
            confidence,
        }
    }

    /// Fills `magnitude` with |FFT(hann · (α − mean))|; false when α is flat.
    fn spectrum(&mut self, alpha: &Array2<f32>) -> bool {
        let (w, h, m) = (self.width, self.height, self.half);
        let finite = |v: f32| if v.is_finite() { v } else { 0.0 };
        let sum: f64 = alpha.iter().map(|&v| finite(v) as f64).sum();
        let mean = (sum / (w * h) as f64) as f32;
        let mut energy = 0.0f64;
        // Rows y and y + 1 as the real and imaginary parts of one complex row; its
        // transform Z gives both, A_k = (Z_k + Z̄_{w−k})/2 and B_k = (Z_k − Z̄_{w−k})/2i.
        let rows: Vec<_> = alpha.rows().into_iter().collect();
        for y in (0..h).step_by(2) {
            let wy0 = self.window_y[y];
            let wy1 = if y + 1 < h { self.window_y[y + 1] } else { 0.0 };
            let (r0, r1) = (&rows[y], rows.get(y + 1));
            for (x, (p, &wx)) in self.pair.iter_mut().zip(&self.window_x).enumerate() {
                let a = (finite(r0[x]) - mean) * wx * wy0;
                let b = r1.map_or(0.0, |r| (finite(r[x]) - mean) * wx * wy1);
                energy += (a as f64) * (a as f64) + (b as f64) * (b as f64);
                *p = Complex32::new(a, b);
            }
            self.fft_row
                .process_with_scratch(&mut self.pair, &mut self.scratch);
            for k in 0..m {
                let z = self.pair[k];
                let zc = self.pair[(w - k) % w].conj();
                self.rows[y * m + k] = (z + zc) * 0.5;
                if y + 1 < h {
                    let d = z - zc;
                    self.rows[(y + 1) * m + k] = Complex32::new(d.im * 0.5, -d.re * 0.5);
                }
            }
        }
        if energy.is_nan() || energy <= 1e-20 {
            return false;
        }
        transpose(&self.rows, &mut self.cols, m, h, |v| v);
        self.fft_col
            .process_with_scratch(&mut self.cols, &mut self.scratch);
        // |F| as glibc's hypotf forms it (the squares and their sum in f64, one square
        // root, rounded to f32), without a library call per sample.
        transpose(&self.cols, &mut self.magnitude, h, m, |v| {
            let (re, im) = (v.re as f64, v.im as f64);
            (re * re + im * im).sqrt() as f32
        });
        true
    }

    /// |F| at fractional frequency indices (periodic, so negative frequencies wrap; a
    /// negative column reads its mirror, |F(−k)| = |F(k)|, bilinear weights and all).
    fn sample(&self, kx: f64, ky: f64) -> f64 {
        let (kx, ky) = if kx < 0.0 { (-kx, -ky) } else { (kx, ky) };
        let x0 = floor(kx);
        let y0 = floor(ky);
        let fx = kx - x0;
        let fy = ky - y0;
        let xi = wrap_index(x0, self.width);
        let yi = wrap_index(y0, self.height);
        // kx ≤ width/2 here, so xi + 1 < half.
        let xj = (xi + 1).min(self.half - 1);
        let yj = if yi + 1 == self.height { 0 } else { yi + 1 };
        let m = |x: usize, y: usize| self.magnitude[y * self.half + x] as f64;
        (1.0 - fy) * ((1.0 - fx) * m(xi, yi) + fx * m(xj, yi))
            + fy * ((1.0 - fx) * m(xi, yj) + fx * m(xj, yj))
    }

    /// s(ψ): mean |F| along the radial line at ψ degrees (docs/math.md §2).
    fn salience(&self, psi_deg: f64) -> f64 {
        let (w, h) = (self.width as f64, self.height as f64);
        let (sin, cos) = psi_deg.to_radians().sin_cos();
        let rho_min = SKIP_BINS / w.min(h);
        let d_rho = 1.0 / w.max(h);
        let n = ((0.5 - rho_min) / d_rho).floor() as usize + 1;
        let mut acc = 0.0;
        for r in 0..n {
            let rho = rho_min + r as f64 * d_rho;
            acc += self.sample(rho * cos * w, rho * sin * h);
        }
        acc / n as f64
    }

    /// Sub-degree refinement of the best coarse line with Brent's method on −s(ψ).
    fn refine(&self, coarse_deg: f64) -> Result<f64, ArgminError> {
        struct NegSalience<'a>(&'a DirectionFinder);
        impl CostFunction for NegSalience<'_> {
            type Param = f64;
            type Output = f64;
            fn cost(&self, psi: &f64) -> Result<f64, ArgminError> {
                Ok(-self.0.salience(*psi))
            }
        }
        let solver = BrentOpt::new(coarse_deg - COARSE_STEP_DEG, coarse_deg + COARSE_STEP_DEG)
            .set_tolerance(1e-8, 1e-4);
        let result = Executor::new(NegSalience(self), solver)
            .configure(|state| state.max_iters(100))
            .run()?;
        let psi = result.state.best_param.unwrap_or(coarse_deg);
        // Brent can settle on a worse local value than the grid point in a flat bracket.
        if self.salience(psi) >= self.salience(coarse_deg) {
            Ok(psi)
        } else {
            Ok(coarse_deg)
        }
    }
}

/// Median of a non-empty vector (mean of the middle two for even lengths).
/// `dst[x·h + y] = f(src[y·w + x])` for a row-major h × w `src`, in tiles that stay in
/// cache (a plain double loop misses the cache on every element of the strided side).
pub(crate) fn transpose<T: Copy, U>(
    src: &[T],
    dst: &mut [U],
    w: usize,
    h: usize,
    f: impl Fn(T) -> U,
) {
    const TILE: usize = 32;
    for y0 in (0..h).step_by(TILE) {
        for x0 in (0..w).step_by(TILE) {
            for y in y0..(y0 + TILE).min(h) {
                for x in x0..(x0 + TILE).min(w) {
                    dst[x * h + y] = f(src[y * w + x]);
                }
            }
        }
    }
}

/// ⌊v⌋, exactly as `f64::floor` for the finite frequencies sampled here, without the
/// library call (the build targets plain x86-64, whose floor is not one instruction).
#[inline]
fn floor(v: f64) -> f64 {
    if v.abs() < 4.5e15 {
        let t = v as i64 as f64;
        if t > v { t - 1.0 } else { t }
    } else {
        v.floor()
    }
}

/// `v.rem_euclid(n)` for the integer-valued `v`: the sampled frequencies lie within one
/// period of 0, so an addition or subtraction replaces the integer division.
#[inline]
fn wrap_index(v: f64, n: usize) -> usize {
    let (v, ni) = (v as isize, n as isize);
    let r = if v < 0 {
        v + ni
    } else if v >= ni {
        v - ni
    } else {
        v
    };
    if (0..ni).contains(&r) {
        r as usize
    } else {
        v.rem_euclid(ni) as usize
    }
}

fn median_of(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    0.5 * (v[(n - 1) / 2] + v[n / 2])
}

/// The symmetric Hann window of numpy's `hanning(n)`: 0.5 − 0.5 cos(2πi/(n − 1)).
fn hann(n: usize) -> Vec<f32> {
    if n <= 1 {
        return vec![1.0; n];
    }
    (0..n)
        .map(|i| {
            (0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / (n - 1) as f64).cos()) as f32
        })
        .collect()
}

/// The clip-level direction: a confidence-weighted circular mean of the per-frame angles
/// on doubled angles (a direction is a line, so θ and θ + 180° are the same). A frame
/// below [`MIN_CONFIDENCE`] carries no angle (its 0° is the finder's fallback, not a
/// measurement) and is left out of the mean, though it still counts in the frame count.
/// The confidence is the weighted resultant's length over the frame count, so frames that
/// disagree, or show no direction, lower it. No frames or zero total confidence →
/// vertical, confidence 0.
///
/// ```
/// use rainbake::bake::direction::{clip_direction, DirectionEstimate};
/// let d = |a| DirectionEstimate { angle_deg: a, confidence: 1.0 };
/// let m = clip_direction(&[d(89.0), d(-89.0)]);
/// assert!((m.angle_deg - 90.0).abs() < 1e-9);
/// ```
pub fn clip_direction(per_frame: &[DirectionEstimate]) -> DirectionEstimate {
    let (mut c, mut s, mut wsum) = (0.0f64, 0.0f64, 0.0f64);
    for e in per_frame {
        // Without this cut, light rain with a few unclear frames is pulled towards
        // vertical by their fallback angle (the light sample clip by 0.5°).
        let wgt = if e.confidence.is_finite() && e.confidence >= MIN_CONFIDENCE {
            e.confidence
        } else {
            0.0
        };
        let a = (2.0 * e.angle_deg).to_radians();
        c += wgt * a.cos();
        s += wgt * a.sin();
        wsum += wgt;
    }
    let len = c.hypot(s);
    if per_frame.is_empty() || wsum.is_nan() || wsum <= 0.0 || len <= 1e-12 * wsum {
        return DirectionEstimate::VERTICAL;
    }
    DirectionEstimate {
        angle_deg: wrap_line_angle(0.5 * s.atan2(c).to_degrees()),
        confidence: (len / per_frame.len() as f64).clamp(0.0, 1.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The half spectrum, read through `sample` at any frequency (negative columns
    /// included), against the magnitude of a direct 2-D DFT in f64 of the windowed,
    /// mean-removed matte, interpolated bilinearly over the full periodic grid.
    #[test]
    fn half_spectrum_samples_match_a_direct_dft() {
        for (w, h) in [(12usize, 10usize), (11, 9), (16, 7)] {
            let mut seed = 11u64;
            let a = Array2::from_shape_fn((h, w), |_| {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
                (seed >> 40) as f32 / (1u64 << 24) as f32
            });
            let mut f = DirectionFinder::new(w, h);
            assert!(f.spectrum(&a));
            let mean = a.iter().map(|&v| v as f64).sum::<f64>() / (w * h) as f64;
            let (wx, wy) = (hann(w), hann(h));
            let full = |kx: usize, ky: usize| {
                let (mut re, mut im) = (0.0f64, 0.0f64);
                for y in 0..h {
                    for x in 0..w {
                        let z = (a[[y, x]] as f64 - mean) * wx[x] as f64 * wy[y] as f64;
                        let t = -2.0
                            * std::f64::consts::PI
                            * (kx as f64 * x as f64 / w as f64 + ky as f64 * y as f64 / h as f64);
                        re += z * t.cos();
                        im += z * t.sin();
                    }
                }
                re.hypot(im)
            };
            let at = |kx: f64, ky: f64| {
                let (x0, y0) = (kx.floor(), ky.floor());
                let (fx, fy) = (kx - x0, ky - y0);
                let wrap = |v: f64, n: usize| v.rem_euclid(n as f64) as usize;
                let (xi, yi) = (wrap(x0, w), wrap(y0, h));
                let (xj, yj) = ((xi + 1) % w, (yi + 1) % h);
                (1.0 - fy) * ((1.0 - fx) * full(xi, yi) + fx * full(xj, yi))
                    + fy * ((1.0 - fx) * full(xi, yj) + fx * full(xj, yj))
            };
            let half = w as f64 / 2.0;
            for (kx, ky) in [
                (0.0, 0.0),
                (1.3, 2.7),
                (-1.3, 2.7),
                (-2.6, -3.1),
                (half, 1.0),
                (-half, -1.5),
                (half - 0.4, 0.25),
                (0.5, -4.2),
            ] {
                let got = f.sample(kx, ky);
                let want = at(kx, ky);
                assert!(
                    (got - want).abs() <= 1e-5 * want.max(1.0),
                    "{w}×{h} at ({kx}, {ky}): {got} against the direct DFT's {want}"
                );
            }
        }
    }

    #[test]
    fn wrap_maps_onto_half_open_range() {
        assert_eq!(wrap_line_angle(90.0), 90.0);
        assert_eq!(wrap_line_angle(-90.0), 90.0);
        assert_eq!(wrap_line_angle(150.0), -30.0);
        assert_eq!(wrap_line_angle(-30.0), -30.0);
        assert_eq!(wrap_line_angle(180.0), 0.0);
    }

    #[test]
    fn hann_matches_numpy_endpoints() {
        let w = hann(5);
        assert_eq!(w[0], 0.0);
        assert_eq!(w[2], 1.0);
        assert!((w[1] - 0.5).abs() < 1e-7);
    }

    #[test]
    fn clip_direction_weights_by_confidence() {
        let e = |a, c| DirectionEstimate {
            angle_deg: a,
            confidence: c,
        };
        let m = clip_direction(&[e(10.0, 1.0), e(10.0, 1.0), e(-60.0, 0.0)]);
        assert!((m.angle_deg - 10.0).abs() < 1e-9);
        assert!((m.confidence - 2.0 / 3.0).abs() < 1e-9);
        assert_eq!(clip_direction(&[]), DirectionEstimate::VERTICAL);
    }

    #[test]
    fn clip_direction_leaves_out_frames_without_a_direction() {
        let e = |a, c| DirectionEstimate {
            angle_deg: a,
            confidence: c,
        };
        // Two frames at −10° (confidence 0.5) and one fallback 0° just below the cut: the
        // mean stays at −10°, the confidence is 2 · 0.5 / 3.
        let m = clip_direction(&[e(-10.0, 0.5), e(-10.0, 0.5), e(0.0, MIN_CONFIDENCE * 0.9)]);
        assert!((m.angle_deg + 10.0).abs() < 1e-9, "{}", m.angle_deg);
        assert!((m.confidence - 1.0 / 3.0).abs() < 1e-9);
        // At the cut the frame counts.
        let m = clip_direction(&[e(-10.0, MIN_CONFIDENCE), e(0.0, MIN_CONFIDENCE)]);
        assert!((m.angle_deg + 5.0).abs() < 1e-9, "{}", m.angle_deg);
    }
}
