//! Camera drift: the translation of every frame against the middle one, by phase
//! correlation, and frames resampled onto the middle frame's pixel grid.
//!
//! The paper's model (docs/math.md §1) assumes a static camera: a background that moves by even
//! a pixel puts every edge of the scene into α, and the strokes cut from it are edges, not
//! rain (NTURain "ra1" pans 2–3 px per frame). Hand-held or wind-shaken footage drifts by a
//! few pixels, which a translation captures; rotation, zoom and parallax are not modelled
//! and are left in the report's residual as the estimate's confidence.
//!
//! Phase correlation (docs/math.md §10): with `g(x) = f(x − d)`, the normalised
//! cross-power spectrum `conj(F)·G / |conj(F)·G|` is `e^{−2πi k·d/N}`, whose inverse
//! transform is a delta at d.
//! Both frames are windowed (Hann) so the frame border adds no false peak at 0; the peak is
//! refined to sub-pixel precision from its two neighbours per axis (the sinc fit of
//! Foroosh et al. 2002).
//! Rain is sparse and changes from frame to frame, so it only lowers the peak a little.

use crate::bake::direction::transpose;
use ndarray::Array3;
use rayon::prelude::*;
use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};
use serde::Serialize;
use std::sync::Arc;

/// Drift below this (in pixels, on both axes) is taken as no motion. Rain moves between
/// frames and biases the correlation peak by a few tenths of a pixel in heavy rain (0.3 px
/// on a static clip of the heavy sample, upscaled to 640×480), and resampling a frame that
/// did not move would only blur it; half a pixel is also where scene edges start to show
/// in α.
pub const MIN_SHIFT_PX: f64 = 0.5;

/// One frame's translation against the reference frame.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Shift {
    /// `[dx, dy]` in pixels, x right and y down: the content of this frame sits at
    /// `reference position + [dx, dy]`.
    pub px: [f64; 2],
    /// Height of the correlation peak, 0..1 (1 for identical frames up to translation).
    pub peak: f64,
}

/// The largest drift of any frame along either axis, in pixels: what [`MIN_SHIFT_PX`]
/// is compared with.
pub fn max_drift(shifts: &[Shift]) -> f64 {
    shifts
        .iter()
        .map(|s| s.px[0].abs().max(s.px[1].abs()))
        .fold(0.0f64, f64::max)
}

/// The translation of every frame against frame `reference`, by phase correlation of the
/// frames' luminance (module docs).
pub fn estimate_shifts(frames: &[Array3<f32>], reference: usize) -> Vec<Shift> {
    let Some(first) = frames.first() else {
        return Vec::new();
    };
    let (h, w, _) = first.dim();
    if w < 8 || h < 8 {
        return vec![
            Shift {
                px: [0.0, 0.0],
                peak: 1.0
            };
            frames.len()
        ];
    }
    let fft = Fft2::new(w, h);
    let k = frames.len();
    // Two real frames go through one complex FFT each way (luma of frame a as the real
    // part, of frame b as the imaginary): a real signal's spectrum has F(−u) = F(u)*, which
    // parts the two spectra again, and a real correlation's spectrum is Hermitian, so two
    // correlations come back from one inverse as its real and imaginary parts.
    let firsts: Vec<usize> = (0..k).step_by(2).collect();
    let spectra: Vec<Vec<Complex32>> = firsts
        .par_iter()
        .flat_map_iter(|&a| {
            let mut z = windowed_luma(&frames[a]);
            if a + 1 < k {
                for (zi, yi) in z.iter_mut().zip(windowed_luma(&frames[a + 1])) {
                    zi.im = yi.re;
                }
            }
            let z = fft.forward(&z);
            if a + 1 < k {
                let (x, y) = split_spectra(&z, w, h);
                vec![x, y]
            } else {
                vec![z]
            }
        })
        .collect();
    let r = &spectra[reference];
    // The normalised cross-power spectrum of frame g against the reference.
    let cross = |g: &[Complex32]| -> Vec<Complex32> {
        r.iter()
            .zip(g)
            .map(|(a, b)| {
                let c = a.conj() * b;
                let n = c.norm();
                if n > 1e-20 {
                    c / n
                } else {
                    Complex32::new(0.0, 0.0)
                }
            })
            .collect()
    };
    let scale = 1.0 / (w * h) as f32;
    firsts
        .par_iter()
        .flat_map_iter(|&a| {
            let mut p = cross(&spectra[a]);
            let pair = a + 1 < k;
            if pair {
                // p + i q
                for (pi, qi) in p.iter_mut().zip(cross(&spectra[a + 1])) {
                    *pi += Complex32::new(-qi.im, qi.re);
                }
            }
            fft.inverse(&mut p);
            let corr: Vec<f32> = p.iter().map(|c| c.re * scale).collect();
            let mut out = vec![peak_of(&corr, w, h)];
            if pair {
                let corr: Vec<f32> = p.iter().map(|c| c.im * scale).collect();
                out.push(peak_of(&corr, w, h));
            }
            out
        })
        .collect()
}

/// The spectra X and Y of two real signals from the spectrum Z of x + i y (row-major w × h):
/// X(u) = (Z(u) + Z(−u)*) / 2 and Y(u) = (Z(u) − Z(−u)*) / 2i.
fn split_spectra(z: &[Complex32], w: usize, h: usize) -> (Vec<Complex32>, Vec<Complex32>) {
    let mut x = Vec::with_capacity(w * h);
    let mut y = Vec::with_capacity(w * h);
    for ky in 0..h {
        let my = (h - ky) % h;
        for kx in 0..w {
            let zi = z[ky * w + kx];
            let zm = z[my * w + (w - kx) % w].conj();
            x.push((zi + zm) * 0.5);
            y.push((zi - zm) * Complex32::new(0.0, -0.5));
        }
    }
    (x, y)
}

/// Resamples every frame onto the reference grid: `aligned_k(x) = frame_k(x + d_k)`,
/// bilinear, with the border extended (a pixel whose source lies outside the frame takes
/// the nearest edge value, so it stays static and carries no rain). Every frame moves by
/// its own shift, however small: [`MIN_SHIFT_PX`] decides whether a clip is aligned at
/// all, not which of its frames are, since leaving the frames within half a pixel of the
/// reference where they are would keep up to half a pixel of drift at every scene edge
/// (on NTURain a1 that cost 5 dB of background PSNR). Only a zero shift (the reference
/// frame itself) is copied unchanged.
pub fn align(frames: &[Array3<f32>], shifts: &[Shift]) -> Vec<Array3<f32>> {
    frames
        .par_iter()
        .zip(shifts)
        .map(|(f, s)| {
            if s.px == [0.0, 0.0] {
                return f.clone();
            }
            translate(f, s.px)
        })
        .collect()
}

/// `out(x, y) = img(x + d[0], y + d[1])`, bilinear, border extended.
pub fn translate(img: &Array3<f32>, d: [f64; 2]) -> Array3<f32> {
    let (h, w, c) = img.dim();
    let mut out = Array3::<f32>::zeros((h, w, c));
    let clampx = |v: i64| v.clamp(0, w as i64 - 1) as usize;
    let clampy = |v: i64| v.clamp(0, h as i64 - 1) as usize;
    out.axis_iter_mut(ndarray::Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut row)| {
            let sy = y as f64 + d[1];
            let y0 = sy.floor();
            let fy = (sy - y0) as f32;
            let (ya, yb) = (clampy(y0 as i64), clampy(y0 as i64 + 1));
            for x in 0..w {
                let sx = x as f64 + d[0];
                let x0 = sx.floor();
                let fx = (sx - x0) as f32;
                let (xa, xb) = (clampx(x0 as i64), clampx(x0 as i64 + 1));
                for ch in 0..c {
                    let top = img[[ya, xa, ch]] * (1.0 - fx) + img[[ya, xb, ch]] * fx;
                    let bot = img[[yb, xa, ch]] * (1.0 - fx) + img[[yb, xb, ch]] * fx;
                    row[[x, ch]] = top * (1.0 - fy) + bot * fy;
                }
            }
        });
    out
}

fn windowed_luma(f: &Array3<f32>) -> Vec<Complex32> {
    let (h, w, _) = f.dim();
    let hann = |i: usize, n: usize| {
        0.5 - 0.5 * (std::f32::consts::TAU * i as f32 / (n.max(2) - 1) as f32).cos()
    };
    let wx: Vec<f32> = (0..w).map(|x| hann(x, w)).collect();
    let wy: Vec<f32> = (0..h).map(|y| hann(y, h)).collect();
    let owned: Vec<f32>;
    let samples = match f.as_slice() {
        Some(s) => s,
        None => {
            owned = f.iter().copied().collect();
            &owned
        }
    };
    let out: Vec<f32> = samples
        .as_chunks::<3>()
        .0
        .iter()
        .map(|p| 0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2])
        .collect();
    let mean: f64 = out.iter().map(|&l| l as f64).sum();
    // The mean removed first, so the window does not turn it into a broad low-pass bump.
    let mean = (mean / (w * h) as f64) as f32;
    // Sized up front: a flattened iterator cannot tell collect its length, and the buffer
    // grew by copies and fresh pages.
    let mut z = Vec::with_capacity(w * h);
    for (row, &wyv) in out.chunks_exact(w).zip(&wy) {
        z.extend(
            row.iter()
                .zip(&wx)
                .map(|(&l, &wxv)| Complex32::new((l - mean) * wxv * wyv, 0.0)),
        );
    }
    z
}

/// The correlation peak (wrapped to signed shifts), refined per axis (Foroosh et al.).
fn peak_of(corr: &[f32], w: usize, h: usize) -> Shift {
    let (mut best, mut at) = (f32::NEG_INFINITY, 0usize);
    for (i, &v) in corr.iter().enumerate() {
        if v > best {
            best = v;
            at = i;
        }
    }
    let (px, py) = (at % w, at / w);
    let get = |x: isize, y: isize| {
        let xx = x.rem_euclid(w as isize) as usize;
        let yy = y.rem_euclid(h as isize) as usize;
        corr[yy * w + xx] as f64
    };
    // Foroosh, Zerubia & Berthod (2002): a translation by a fraction δ makes the phase
    // correlation peak a sampled Dirichlet kernel ≈ sinc(x − δ), for which the peak c and
    // its larger neighbour c± give δ = c± / (c± + c) exactly (a parabola would pull δ
    // towards the integers).
    let refine = |m: f64, c: f64, p: f64| {
        if c <= 0.0 {
            0.0
        } else if p >= m && p > 0.0 {
            (p / (p + c)).min(0.5)
        } else if m > 0.0 {
            -(m / (m + c)).min(0.5)
        } else {
            0.0
        }
    };
    let (xi, yi) = (px as isize, py as isize);
    let c = get(xi, yi);
    let dx = refine(get(xi - 1, yi), c, get(xi + 1, yi));
    let dy = refine(get(xi, yi - 1), c, get(xi, yi + 1));
    let wrap = |p: usize, n: usize| {
        if p > n / 2 {
            p as f64 - n as f64
        } else {
            p as f64
        }
    };
    Shift {
        px: [wrap(px, w) + dx, wrap(py, h) + dy],
        peak: c.clamp(0.0, 1.0),
    }
}

/// A planned 2-D FFT (rows, then columns) of a w × h row-major image.
struct Fft2 {
    w: usize,
    h: usize,
    row_f: Arc<dyn Fft<f32>>,
    col_f: Arc<dyn Fft<f32>>,
    row_i: Arc<dyn Fft<f32>>,
    col_i: Arc<dyn Fft<f32>>,
}

impl Fft2 {
    fn new(w: usize, h: usize) -> Fft2 {
        let mut p = FftPlanner::<f32>::new();
        Fft2 {
            w,
            h,
            row_f: p.plan_fft_forward(w),
            col_f: p.plan_fft_forward(h),
            row_i: p.plan_fft_inverse(w),
            col_i: p.plan_fft_inverse(h),
        }
    }

    fn forward(&self, data: &[Complex32]) -> Vec<Complex32> {
        let mut v = data.to_vec();
        self.run(&mut v, &self.row_f, &self.col_f);
        v
    }

    fn inverse(&self, data: &mut [Complex32]) {
        self.run(data, &self.row_i, &self.col_i);
    }

    fn run(&self, data: &mut [Complex32], row: &Arc<dyn Fft<f32>>, col: &Arc<dyn Fft<f32>>) {
        let (w, h) = (self.w, self.h);
        row.process(data);
        let mut t = vec![Complex32::new(0.0, 0.0); w * h];
        transpose(data, &mut t, w, h, |v| v);
        col.process(&mut t);
        transpose(&t, data, h, w, |v| v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The two spectra parted from one complex FFT are each real signal's own FFT.
    #[test]
    fn split_spectra_match_separate_transforms() {
        let (w, h) = (8, 6);
        let val = |seed: usize, i: usize| ((i * 7919 + seed * 104_729) % 1000) as f32 / 997.0;
        let x: Vec<Complex32> = (0..w * h).map(|i| Complex32::new(val(1, i), 0.0)).collect();
        let y: Vec<Complex32> = (0..w * h).map(|i| Complex32::new(val(2, i), 0.0)).collect();
        let fft = Fft2::new(w, h);
        let z: Vec<Complex32> = x
            .iter()
            .zip(&y)
            .map(|(a, b)| Complex32::new(a.re, b.re))
            .collect();
        let (sx, sy) = split_spectra(&fft.forward(&z), w, h);
        for (got, want) in [(sx, fft.forward(&x)), (sy, fft.forward(&y))] {
            for (g, v) in got.iter().zip(&want) {
                assert!((g - v).norm() < 1e-4, "{g} against {v}");
            }
        }
    }
}
