//! Environment maps (docs/math.md §5): equirectangular panoramas loaded from files or made from
//! a clean plate, their SH projection (docs/math.md §4), and the exact rain colour by direct
//! quadrature for accuracy checks.
//!
//! # Axis convention (shared with the runtime's camera)
//!
//! World space is **y up**; the camera looks along **−z** with **+x to its right** (OpenGL).
//! A panorama is an `(height, width, 3)` array, linear light. Row `r`, column `c` is the
//! direction with polar angle from +y `θ = π (r + ½)/h` (row 0 at the top = up) and
//! longitude `λ = 2π ((c + ½)/w − ½)`:
//!
//! ```text
//! dir = (sin θ sin λ, cos θ, −sin θ cos λ)
//! ```
//!
//! so the centre column looks forward (−z), the column at three quarters looks right (+x),
//! and the left/right edges meet behind the camera (+z). A value `E(ω)` is the radiance
//! seen from the drop looking in direction ω.

use crate::imageio::{self, DecodeLimits, Encoding, ImageIoError};
use crate::light::optics::{GammaRule, fresnel_r, theta_n};
use crate::light::sh::{ShBasis, normalize_or_z, sh_count};
use ndarray::Array3;
use rayon::prelude::*;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error(transparent)]
    Image(#[from] ImageIoError),
    #[error(
        "{path}: a {width}×{height} image is not an equirectangular panorama (its width must be about twice its height)"
    )]
    NotEquirect {
        path: PathBuf,
        width: usize,
        height: usize,
    },
    #[error(
        "{path}: pixel ({x}, {y}) channel {channel} is {value}, beyond ±{MAX_PANORAMA_SAMPLE:e}: not light a panorama records"
    )]
    OutOfRange {
        path: PathBuf,
        x: usize,
        y: usize,
        channel: usize,
        value: String,
    },
}

/// Loads an equirectangular panorama: `.hdr` and `.exr` as stored (linear), PNG/JPEG/TIFF
/// decoded from sRGB to linear. The aspect ratio must be 2:1 within 5%.
pub fn load_panorama(path: &Path) -> Result<Array3<f32>, EnvError> {
    let img = imageio::read_rgb(path, Encoding::Linear, DecodeLimits::default())?;
    let (h, w, _) = img.dim();
    let ratio = w as f64 / h.max(1) as f64;
    if h < 1 || w < 2 || !(1.9..=2.1).contains(&ratio) {
        return Err(EnvError::NotEquirect {
            path: path.to_path_buf(),
            width: w,
            height: h,
        });
    }
    // The same bounds as a clip's frames: a sample beyond them is no light a camera or a
    // renderer records, and its SH projection would not fit a pack.
    if let Some(((y, x, c), v)) = img
        .indexed_iter()
        .find(|(_, v)| v.is_nan() || v.abs() > MAX_PANORAMA_SAMPLE)
    {
        return Err(EnvError::OutOfRange {
            path: path.to_path_buf(),
            x,
            y,
            channel: c,
            value: format!("{v:e}"),
        });
    }
    Ok(img)
}

/// The largest panorama sample accepted, as for a clip's frames (`clip::MAX_SAMPLE`).
pub const MAX_PANORAMA_SAMPLE: f32 = 1e6;

/// Direction of panorama texel centre (row, col) (module-doc convention).
pub fn equirect_direction(width: usize, height: usize, row: usize, col: usize) -> [f64; 3] {
    let theta = PI * (row as f64 + 0.5) / height as f64;
    let lambda = 2.0 * PI * ((col as f64 + 0.5) / width as f64 - 0.5);
    let s = theta.sin();
    [s * lambda.sin(), theta.cos(), -s * lambda.cos()]
}

/// Continuous texel coordinates (x = column, y = row, texel centres at integers) of a
/// direction; x ∈ [−½, w − ½), y ∈ [−½, h − ½].
pub fn equirect_coords(width: usize, height: usize, dir: [f64; 3]) -> (f64, f64) {
    let [x, y, z] = normalize_or_z(dir);
    let theta = y.clamp(-1.0, 1.0).acos();
    let lambda = x.atan2(-z);
    let u = lambda / (2.0 * PI) + 0.5;
    (u * width as f64 - 0.5, theta / PI * height as f64 - 0.5)
}

/// Bilinear sample of a panorama in direction `dir`: wraps in longitude, clamps at the poles.
pub fn sample_equirect(pano: &Array3<f32>, dir: [f64; 3]) -> [f32; 3] {
    let (h, w, _) = pano.dim();
    if h == 0 || w == 0 {
        return [0.0; 3];
    }
    let (x, y) = equirect_coords(w, h, dir);
    let y = y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
    let xi = |c: f64| (c as i64).rem_euclid(w as i64) as usize;
    let (xa, xb) = (xi(x0), xi(x0 + 1.0));
    let ya = y0 as usize;
    let yb = (ya + 1).min(h - 1);
    let mut out = [0.0f32; 3];
    for (j, o) in out.iter_mut().enumerate() {
        let top = pano[[ya, xa, j]] * (1.0 - fx) + pano[[ya, xb, j]] * fx;
        let bot = pano[[yb, xa, j]] * (1.0 - fx) + pano[[yb, xb, j]] * fx;
        *o = top * (1.0 - fy) + bot * fy;
    }
    out
}

/// SH coefficients `e_lm,j = ∫ E_j(ω) Y_lm(ω) dω` of an equirectangular panorama (docs/math.md
/// §4), bands² entries. Texels are constant over their area in θ (the row's solid angle is
/// integrated exactly: two-point Gauss–Legendre in cos θ, exact for the polynomial part of
/// Y) and sampled at their centre in longitude (exact for the trigonometric polynomials Y
/// is in λ). Separable, so fast: per row, the column sums `Σ_c E_c cos kλ_c`,
/// `Σ_c E_c sin kλ_c` (k < bands) meet the Fourier coefficients of Y_lm along that row,
/// obtained from 2·bands samples. Rows run in parallel, sums in f64.
pub fn project_equirect(pano: &Array3<f32>, bands: u32) -> Vec<[f32; 3]> {
    let (h, w, _) = pano.dim();
    let nc = sh_count(bands);
    let nb = bands as usize;
    if h == 0 || w == 0 || nc == 0 {
        return vec![[0.0; 3]; nc];
    }
    let basis = ShBasis::new(bands);
    // trig[k][c] = (cos kλ_c, sin kλ_c).
    let trig: Vec<Vec<(f64, f64)>> = (0..nb)
        .map(|k| {
            (0..w)
                .map(|c| (k as f64 * 2.0 * PI * ((c as f64 + 0.5) / w as f64 - 0.5)).sin_cos())
                .map(|(s, c)| (c, s))
                .collect()
        })
        .collect();
    let m = 2 * nb;
    let lam: Vec<(f64, f64)> = (0..m)
        .map(|i| (2.0 * PI * i as f64 / m as f64).sin_cos())
        .collect();
    let dlambda = 2.0 * PI / w as f64;
    let node = 0.5 / 3f64.sqrt();
    let sums = (0..h)
        .into_par_iter()
        .fold(
            || vec![0.0f64; 3 * nc],
            |mut acc, r| {
                // Column Fourier sums of this row, per channel.
                let row = pano.index_axis(ndarray::Axis(0), r);
                let owned;
                let px: &[f32] = match row.as_slice() {
                    Some(sl) => sl,
                    None => {
                        owned = row.iter().copied().collect::<Vec<f32>>();
                        &owned
                    }
                };
                let mut f = vec![[0.0f64; 3]; nb];
                let mut g = vec![[0.0f64; 3]; nb];
                for k in 0..nb {
                    let (mut fk, mut gk) = ([0.0f64; 3], [0.0f64; 3]);
                    for (e, &(ck, sk)) in px.chunks_exact(3).zip(&trig[k]) {
                        for j in 0..3 {
                            fk[j] += e[j] as f64 * ck;
                            gk[j] += e[j] as f64 * sk;
                        }
                    }
                    f[k] = fk;
                    g[k] = gk;
                }
                let u0 = (PI * r as f64 / h as f64).cos();
                let u1 = (PI * (r + 1) as f64 / h as f64).cos();
                let (mid, du) = (0.5 * (u0 + u1), u0 - u1);
                let mut y = vec![0.0f64; nc];
                let mut ys = vec![0.0f64; m * nc];
                for u in [mid - node * du, mid + node * du] {
                    let st = (1.0 - u * u).max(0.0).sqrt();
                    for (i, &(sl, cl)) in lam.iter().enumerate() {
                        basis.eval([st * sl, u, -st * cl], &mut y);
                        ys[i * nc..(i + 1) * nc].copy_from_slice(&y);
                    }
                    let weight = 0.5 * du * dlambda;
                    for kk in 0..nc {
                        let mut s = [0.0f64; 3];
                        for k in 0..nb {
                            let (mut a, mut b) = (0.0, 0.0);
                            for i in 0..m {
                                // λ_i = 2πi/m, so cos kλ_i = cos of (k·i mod m) steps.
                                let (sn, cs) = lam[(k * i) % m];
                                a += ys[i * nc + kk] * cs;
                                b += ys[i * nc + kk] * sn;
                            }
                            let norm = if k == 0 {
                                1.0 / m as f64
                            } else {
                                2.0 / m as f64
                            };
                            for j in 0..3 {
                                s[j] += norm * (a * f[k][j] + b * g[k][j]);
                            }
                        }
                        for j in 0..3 {
                            acc[3 * kk + j] += weight * s[j];
                        }
                    }
                }
                acc
            },
        )
        .reduce(
            || vec![0.0f64; 3 * nc],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    *x += y;
                }
                a
            },
        );
    (0..nc)
        .map(|k| {
            [
                sums[3 * k] as f32,
                sums[3 * k + 1] as f32,
                sums[3 * k + 2] as f32,
            ]
        })
        .collect()
}

/// How a clean plate becomes an environment panorama ([`from_plate`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct PlateEnvSettings {
    /// A plate pixel with any channel above this is a light source (default 0.98).
    pub saturation_threshold: f32,
    /// The radiance that replaces saturated pixels (user-given; default 4.0 in every
    /// channel, i.e. four times diffuse white).
    pub saturated_radiance: [f32; 3],
    /// Panorama size (default 256 × 128).
    pub width: usize,
    pub height: usize,
}

impl Default for PlateEnvSettings {
    fn default() -> Self {
        PlateEnvSettings {
            saturation_threshold: 0.98,
            saturated_radiance: [4.0; 3],
            width: 256,
            height: 128,
        }
    }
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Maps a clean plate onto an equirectangular environment (docs/math.md §5). The plate is seen
/// by a pinhole camera at the origin looking along −z, y up (module doc), with horizontal
/// field of view `hfov_deg` (clamped to [0.1°, 179°]) and square pixels. Saturated plate
/// pixels are replaced by `settings.saturated_radiance` first; the plate is box-filtered
/// down to about the panorama's texel size and sampled bilinearly. A direction outside the
/// plate's frustum takes the colour of the angularly nearest direction inside it (the
/// nearest point of the frustum's spherical rectangle). An empty plate gives a black
/// panorama.
pub fn from_plate(plate: &Array3<f32>, hfov_deg: f64, settings: &PlateEnvSettings) -> Array3<f32> {
    let (pw, ph) = (settings.width.max(2), settings.height.max(1));
    let (h, w, ch) = plate.dim();
    let mut pano = Array3::<f32>::zeros((ph, pw, 3));
    if h == 0 || w == 0 || ch < 3 {
        return pano;
    }
    let hfov = hfov_deg.clamp(0.1, 179.0).to_radians();
    let tx = (hfov / 2.0).tan();
    let ty = tx * h as f64 / w as f64;
    // Saturated pixels → the user's radiance, then box-downsample by k.
    let thr = settings.saturation_threshold;
    let px_per_rad = w as f64 / hfov;
    let texel_per_rad = pw as f64 / (2.0 * PI);
    let k = ((px_per_rad / texel_per_rad).floor() as usize).clamp(1, w.min(h));
    let (dh, dw) = (h / k, w / k);
    let mut small = Array3::<f32>::zeros((dh, dw, 3));
    for r in 0..dh {
        for c in 0..dw {
            let mut s = [0.0f32; 3];
            for rr in r * k..(r + 1) * k {
                for cc in c * k..(c + 1) * k {
                    let px = [plate[[rr, cc, 0]], plate[[rr, cc, 1]], plate[[rr, cc, 2]]];
                    let px = if px.iter().any(|v| *v > thr) {
                        settings.saturated_radiance
                    } else {
                        px
                    };
                    for j in 0..3 {
                        s[j] += px[j];
                    }
                }
            }
            for j in 0..3 {
                small[[r, c, j]] = s[j] / (k * k) as f32;
            }
        }
    }
    // The downsampled image covers the same frustum (up to the dropped remainder pixels).
    let (ew, eh) = (
        (dw * k) as f64 / w as f64 * tx,
        (dh * k) as f64 / h as f64 * ty,
    );
    let corners = [
        [-ew, eh, -1.0],
        [ew, eh, -1.0],
        [ew, -eh, -1.0],
        [-ew, -eh, -1.0],
    ]
    .map(normalize_or_z);
    let sample = |d: [f64; 3]| -> [f32; 3] {
        // d is inside or on the frustum, d.z < 0.
        let (x, y) = (d[0] / -d[2], d[1] / -d[2]);
        let col = ((x / ew + 1.0) * 0.5 * dw as f64 - 0.5).clamp(0.0, (dw - 1) as f64);
        let row = ((1.0 - y / eh) * 0.5 * dh as f64 - 0.5).clamp(0.0, (dh - 1) as f64);
        let (c0, r0) = (col.floor() as usize, row.floor() as usize);
        let (c1, r1) = ((c0 + 1).min(dw - 1), (r0 + 1).min(dh - 1));
        let (fx, fy) = ((col - c0 as f64) as f32, (row - r0 as f64) as f32);
        let mut o = [0.0f32; 3];
        for (j, v) in o.iter_mut().enumerate() {
            let top = small[[r0, c0, j]] * (1.0 - fx) + small[[r0, c1, j]] * fx;
            let bot = small[[r1, c0, j]] * (1.0 - fx) + small[[r1, c1, j]] * fx;
            *v = top * (1.0 - fy) + bot * fy;
        }
        o
    };
    let nearest_inside = |d: [f64; 3]| -> [f64; 3] {
        if d[2] < 0.0 && (d[0] / -d[2]).abs() <= ew && (d[1] / -d[2]).abs() <= eh {
            return d;
        }
        let mut best = corners[0];
        let mut best_dot = dot(d, best);
        for i in 0..4 {
            let (a, b) = (corners[i], corners[(i + 1) % 4]);
            if dot(d, a) > best_dot {
                best = a;
                best_dot = dot(d, a);
            }
            let n = cross(a, b);
            let nn = dot(n, n);
            let s = dot(d, n) / nn;
            let q = normalize_or_z([d[0] - s * n[0], d[1] - s * n[1], d[2] - s * n[2]]);
            if dot(cross(a, q), n) >= 0.0 && dot(cross(q, b), n) >= 0.0 && dot(d, q) > best_dot {
                best = q;
                best_dot = dot(d, q);
            }
        }
        best
    };
    for r in 0..ph {
        for c in 0..pw {
            let d = equirect_direction(pw, ph, r, c);
            let v = sample(nearest_inside(d));
            for j in 0..3 {
                pano[[r, c, j]] = v[j];
            }
        }
    }
    pano
}

/// An orthonormal pair perpendicular to unit vector v.
fn frame(v: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let helper = if v[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let a = normalize_or_z(cross(v, helper));
    let b = cross(v, a);
    (a, b)
}

/// Exact rain colour `C(v) = ∫ D(∠(ω, v)) E(ω) dω` for a drop seen along `v` (docs/math.md §3,
/// §4, §12), without SH: `Σ_n ∫ w_n sin 2γ · (1/2π) ∫ E(ω_n(γ, φ)) dφ dγ`, where ω_n is the
/// direction at angle θ_n(γ) from v with azimuth φ. Composite Gauss–Legendre in γ
/// (1,024 nodes), 256 uniform nodes in φ, bilinear panorama samples.
pub fn rain_color_exact(p: f64, orders: u32, pano: &Array3<f32>, v: [f64; 3]) -> [f64; 3] {
    const PHI_NODES: usize = 256;
    let v = normalize_or_z(v);
    let (a, b) = frame(v);
    let rule = GammaRule::new(64);
    let trig: Vec<(f64, f64)> = (0..PHI_NODES)
        .map(|i| (2.0 * PI * (i as f64 + 0.5) / PHI_NODES as f64).sin_cos())
        .collect();
    let (s0, s1, s2) = rule
        .nodes
        .par_iter()
        .zip(&rule.weights)
        .map(|(&g, &wq)| {
            let r = fresnel_r(g, p);
            let mut acc = [0.0f64; 3];
            let mut w = r;
            for n in 1..=orders {
                if n == 2 {
                    w = (1.0 - r) * (1.0 - r);
                } else if n > 2 {
                    w *= r;
                }
                let theta = theta_n(n, g, p);
                let (st, ct) = theta.sin_cos();
                let weight = wq * w * (2.0 * g).sin() / PHI_NODES as f64;
                if weight == 0.0 {
                    continue;
                }
                for &(sp, cp) in &trig {
                    let d = [
                        ct * v[0] + st * (cp * a[0] + sp * b[0]),
                        ct * v[1] + st * (cp * a[1] + sp * b[1]),
                        ct * v[2] + st * (cp * a[2] + sp * b[2]),
                    ];
                    let e = sample_equirect(pano, d);
                    for j in 0..3 {
                        acc[j] += weight * e[j] as f64;
                    }
                }
            }
            (acc[0], acc[1], acc[2])
        })
        .reduce(|| (0.0, 0.0, 0.0), |x, y| (x.0 + y.0, x.1 + y.1, x.2 + y.2));
    [s0, s1, s2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn direction_coords_roundtrip() {
        let (w, h) = (64, 32);
        for (r, c) in [(0, 0), (5, 17), (31, 63), (16, 32)] {
            let d = equirect_direction(w, h, r, c);
            let (x, y) = equirect_coords(w, h, d);
            assert!(
                (x - c as f64).abs() < 1e-9 && (y - r as f64).abs() < 1e-9,
                "{r},{c}: {x},{y}"
            );
        }
        // Forward is −z at the centre column, up is row 0.
        let up = equirect_direction(w, h, 0, 10);
        assert!(up[1] > 0.99);
        let (x, _) = equirect_coords(w, h, [0.0, 0.0, -1.0]);
        assert!((x - (w as f64 / 2.0 - 0.5)).abs() < 1e-9);
    }
}
