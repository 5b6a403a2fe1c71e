//! Real spherical harmonics and zonal-rotation PRT (docs/math.md §4).
//!
//! # Convention
//!
//! * Directions are world-space unit vectors `[x, y, z]`; the SH polar axis is **+z**,
//!   θ = acos z, φ = atan2(y, x). (The world is y-up, but the SH frame does not care which
//!   way is up: every function here takes and returns plain world vectors.)
//! * Real, orthonormal over the unit sphere, index `k = l(l+1) + m`, `-l ≤ m ≤ l`.
//! * **No Condon–Shortley phase**: with `K_lm = sqrt((2l+1)/(4π) · (l−|m|)!/(l+|m|)!)` and
//!   `P_l^m` the associated Legendre function *without* the `(−1)^m` factor,
//!
//!   ```text
//!   Y_l0      = K_l0 P_l(cos θ)
//!   Y_lm      = √2 K_lm P_l^m(cos θ) cos(mφ)     (m > 0)
//!   Y_l,−m    = √2 K_lm P_l^m(cos θ) sin(mφ)     (m > 0)
//!   ```
//!
//!   so the first bands are `Y_00 = 1/(2√π)`, `(Y_1,−1, Y_10, Y_11) = √(3/4π) (y, z, x)`,
//!   `Y_21 = √(15/4π) x z` — every linear and bilinear term has a plus sign. A WGSL port
//!   must use the same signs.
//!
//! The basis is evaluated with the normalised recurrences in `z` and `(x + iy)^m`, which
//! are polynomial in the direction: exact at the poles, no `atan2`, stable to high bands.

use crate::light::{LightData, ZonalWindow};
use std::f64::consts::PI;

/// Number of coefficients of an SH expansion with `bands` bands (l = 0..bands−1).
pub fn sh_count(bands: u32) -> usize {
    (bands as usize) * (bands as usize)
}

/// Index of `Y_lm` in a coefficient vector: `l(l+1) + m`.
pub fn sh_index(l: u32, m: i32) -> usize {
    (l as i64 * (l as i64 + 1) + m as i64) as usize
}

/// Precomputed recurrence coefficients for evaluating the basis many times.
#[derive(Clone, Debug)]
pub struct ShBasis {
    bands: u32,
    /// `N_mm` / `N_{m-1,m-1}` factors: sqrt((2m+1)/(2m)).
    diag: Vec<f64>,
    /// For each (l, m) with l ≥ m + 2: (a_lm, b_lm) of
    /// `N_lm = a_lm (z N_{l−1,m} − b_lm N_{l−2,m})`, stored at index k(l, m).
    ab: Vec<(f64, f64)>,
}

impl ShBasis {
    pub fn new(bands: u32) -> ShBasis {
        let n = sh_count(bands);
        let mut diag = vec![0.0; bands as usize];
        for (m, d) in diag.iter_mut().enumerate().skip(1) {
            let m = m as f64;
            *d = ((2.0 * m + 1.0) / (2.0 * m)).sqrt();
        }
        let mut ab = vec![(0.0, 0.0); n];
        for l in 2..bands {
            for m in 0..l.saturating_sub(1) {
                let (lf, mf) = (l as f64, m as f64);
                let a = ((4.0 * lf * lf - 1.0) / (lf * lf - mf * mf)).sqrt();
                let b = (((lf - 1.0) * (lf - 1.0) - mf * mf)
                    / (4.0 * (lf - 1.0) * (lf - 1.0) - 1.0))
                    .sqrt();
                ab[sh_index(l, m as i32)] = (a, b);
            }
        }
        ShBasis { bands, diag, ab }
    }

    pub fn bands(&self) -> u32 {
        self.bands
    }

    /// Writes `Y_k(dir)` for k < bands² into `out[..bands²]`. `dir` need not be unit length;
    /// a zero or non-finite vector is taken as +z.
    ///
    /// # Panics
    /// If `out` is shorter than `bands²`.
    pub fn eval(&self, dir: [f64; 3], out: &mut [f64]) {
        let bands = self.bands as usize;
        let out = &mut out[..bands * bands];
        if bands == 0 {
            return;
        }
        let [x, y, z] = normalize_or_z(dir);
        // N_lm(z) = K_lm P_l^m(z) / sin^m θ; the sin^m θ e^{imφ} part is (x + iy)^m.
        let mut c = 1.0; // Re (x+iy)^m
        let mut s = 0.0; // Im (x+iy)^m
        let mut n_mm = 0.5 / PI.sqrt(); // N_00
        for m in 0..bands {
            if m > 0 {
                n_mm *= self.diag[m];
                let (c1, s1) = (c * x - s * y, c * y + s * x);
                c = c1;
                s = s1;
            }
            // l = m
            let mut n_prev2 = 0.0;
            let mut n_prev = n_mm;
            put(out, m, m, n_prev, c, s);
            if m + 1 < bands {
                let n1 = z * ((2 * m + 3) as f64).sqrt() * n_mm;
                put(out, m + 1, m, n1, c, s);
                n_prev2 = n_prev;
                n_prev = n1;
            }
            for l in (m + 2)..bands {
                let (a, b) = self.ab[l * (l + 1) + m];
                let nl = a * (z * n_prev - b * n_prev2);
                put(out, l, m, nl, c, s);
                n_prev2 = n_prev;
                n_prev = nl;
            }
        }
    }
}

#[inline]
fn put(out: &mut [f64], l: usize, m: usize, n: f64, c: f64, s: f64) {
    let base = l * (l + 1);
    if m == 0 {
        out[base] = n;
    } else {
        let r = std::f64::consts::SQRT_2 * n;
        out[base + m] = r * c;
        out[base - m] = r * s;
    }
}

pub(crate) fn normalize_or_z(d: [f64; 3]) -> [f64; 3] {
    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    if !(len.is_finite() && len > 0.0) {
        return [0.0, 0.0, 1.0];
    }
    [d[0] / len, d[1] / len, d[2] / len]
}

/// Real SH basis `Y_k(dir)`, k = l(l+1)+m < bands², written to `out[..bands²]` (convention
/// in the module doc). For many evaluations build one [`ShBasis`] and reuse it.
///
/// ```
/// let mut y = [0.0; 4];
/// rainbake::light::sh::sh_basis(2, [1.0, 0.0, 0.0], &mut y);
/// let c1 = (3.0 / (4.0 * std::f64::consts::PI)).sqrt();
/// assert!((y[3] - c1).abs() < 1e-12); // Y_11 = c1 · x
/// ```
///
/// # Panics
/// If `out.len() < bands²`.
pub fn sh_basis(bands: u32, dir: [f64; 3], out: &mut [f64]) {
    ShBasis::new(bands).eval(dir, out);
}

/// Zonal window σ-factors per band (docs/math.md §4, Sloan's "Stupid SH tricks"), with window
/// width `bands`: Hann `σ_l = (1 + cos(π l / bands)) / 2`, Lanczos
/// `σ_l = sinc(π l / bands)`; `None` gives all ones. σ_0 = 1 always, so the total power
/// (and hence a uniform environment's colour) is untouched.
pub fn window_factors(window: ZonalWindow, bands: u32) -> Vec<f64> {
    let w = bands.max(1) as f64;
    (0..bands)
        .map(|l| {
            let x = PI * l as f64 / w;
            match window {
                ZonalWindow::None => 1.0,
                ZonalWindow::Hann => 0.5 * (1.0 + x.cos()),
                ZonalWindow::Lanczos => {
                    if l == 0 {
                        1.0
                    } else {
                        x.sin() / x
                    }
                }
            }
        })
        .collect()
}

/// Transfer vector of a zonal transfer function rotated to the view direction `v`:
/// `t_lm(v) = sqrt(4π/(2l+1)) z_l Y_lm(v)` (docs/math.md §4), bands = `zonal.len()`.
///
/// `v` is the unit vector from the eye through the drop. Scattering angle θ = 0 (light
/// passing straight through) then pairs with the environment direction ω = v, i.e. the
/// radiance straight behind the drop: `Σ t_lm(v) e_lm = ∫ D(∠(ω, v)) E(ω) dω`.
///
/// # Panics
/// If `out.len() < zonal.len()²`.
pub fn transfer_vector(zonal: &[f64], v: [f64; 3], out: &mut [f64]) {
    let basis = ShBasis::new(zonal.len() as u32);
    transfer_vector_with(&basis, zonal, v, out);
}

/// [`transfer_vector`] with a prebuilt basis; bands = `basis.bands()`, missing `zonal`
/// entries count as zero.
pub fn transfer_vector_with(basis: &ShBasis, zonal: &[f64], v: [f64; 3], out: &mut [f64]) {
    basis.eval(v, out);
    for l in 0..basis.bands() as usize {
        let z = zonal.get(l).copied().unwrap_or(0.0);
        // docs/math.md §4: Funk–Hecke factor of a zonal kernel.
        let f = (4.0 * PI / (2 * l + 1) as f64).sqrt() * z;
        for v in &mut out[l * l..(l + 1) * (l + 1)] {
            *v *= f;
        }
    }
}

/// Rain colour `C_j = Σ_k t_k e_k,j` (docs/math.md §4), over the coefficients both have.
pub fn rain_color(t: &[f32], env_sh: &[[f32; 3]]) -> [f32; 3] {
    let mut c = [0.0f64; 3];
    for (tk, e) in t.iter().zip(env_sh) {
        for j in 0..3 {
            c[j] += *tk as f64 * e[j] as f64;
        }
    }
    [c[0] as f32, c[1] as f32, c[2] as f32]
}

/// Rain colour with dispersion: `t` was computed for the green channel's index (as the
/// baked table is), so band l of channel j is rescaled by `zonal[l][j] / zonal[l][1]`
/// (zonal rotation is linear in z_l). A band whose green coefficient is zero carries no
/// transfer in `t` and cannot be rescaled: it is left as is.
pub fn rain_color_dispersed(light: &LightData, t: &[f32]) -> [f32; 3] {
    let mut c = [0.0f64; 3];
    for (k, (tk, e)) in t.iter().zip(&light.env_sh).enumerate() {
        let l = (k as f64).sqrt().floor() as usize;
        let z = light.zonal.get(l).copied().unwrap_or([1.0; 3]);
        for j in 0..3 {
            let scale = if z[1].abs() > 1e-300 {
                z[j] / z[1]
            } else {
                1.0
            };
            c[j] += *tk as f64 * scale * e[j] as f64;
        }
    }
    [c[0] as f32, c[1] as f32, c[2] as f32]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn explicit_low_bands() {
        // Hand table (module doc convention) at an arbitrary unit direction.
        let d = [0.36, 0.48, 0.8];
        let mut y = vec![0.0; 9];
        sh_basis(3, d, &mut y);
        let [x, yy, z] = d;
        let c0 = 0.5 / PI.sqrt();
        let c1 = (3.0 / (4.0 * PI)).sqrt();
        let c2 = (15.0 / (4.0 * PI)).sqrt();
        let c20 = (5.0 / (16.0 * PI)).sqrt();
        let c22 = (15.0 / (16.0 * PI)).sqrt();
        let want = [
            c0,
            c1 * yy,
            c1 * z,
            c1 * x,
            c2 * x * yy,
            c2 * yy * z,
            c20 * (3.0 * z * z - 1.0),
            c2 * x * z,
            c22 * (x * x - yy * yy),
        ];
        for k in 0..9 {
            assert!(
                (y[k] - want[k]).abs() < 1e-12,
                "k={k}: {} vs {}",
                y[k],
                want[k]
            );
        }
    }

    #[test]
    fn windows_keep_band0() {
        for w in [ZonalWindow::None, ZonalWindow::Hann, ZonalWindow::Lanczos] {
            let f = window_factors(w, 4);
            assert_eq!(f[0], 1.0);
            assert!(f.iter().all(|v| (0.0..=1.0).contains(v)));
        }
        let h = window_factors(ZonalWindow::Hann, 4);
        assert!((h[2] - 0.5).abs() < 1e-15); // (1 + cos(π/2))/2
    }
}
