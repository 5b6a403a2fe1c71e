//! Tests of the light module (docs/math.md §3–§5) against independent references: textbook
//! Fresnel, analytic rainbow angles, a ray tracer written here, scipy, hand-derived SH
//! coefficients, and direct quadrature.

// Index loops over (k, channel) mirror the formulas' subscripts.
#![allow(clippy::needless_range_loop)]

mod common;

use rainbake::bake::transfer::{bake_light, bake_table};
use rainbake::light::envmap::{
    PlateEnvSettings, from_plate, project_equirect, rain_color_exact, sample_equirect,
};
use rainbake::light::optics::{
    self, Distribution, caustic_gamma, caustic_theta, fresnel_r, plot_distribution, power_n,
    power_sum, theta_n, w_n, xi_n, zonal_coefficients,
};
use rainbake::light::sh::{
    rain_color, rain_color_dispersed, sh_basis, sh_count, transfer_vector, window_factors,
};
use rainbake::light::table::TransferTable;
use rainbake::light::{OpticsSettings, WATER_IOR, ZonalWindow};
use rayon::prelude::*;
use std::f64::consts::{FRAC_PI_2, PI};

// ---------- small independent tools ----------

use common::Rng;

/// Gauss–Legendre on [−1, 1] by Golub–Welsch-free Newton iteration (written here, not the
/// library's).
fn gl(n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|i| {
            let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
            let legendre = |x: f64| {
                let (mut a, mut b) = (1.0, x);
                for k in 2..=n {
                    let c = ((2 * k - 1) as f64 * x * b - (k - 1) as f64 * a) / k as f64;
                    a = b;
                    b = c;
                }
                (b, n as f64 * (x * b - a) / (x * x - 1.0))
            };
            for _ in 0..60 {
                let (p, dp) = legendre(x);
                x -= p / dp;
            }
            let (_, dp) = legendre(x);
            (x, 2.0 / ((1.0 - x * x) * dp * dp))
        })
        .collect()
}

/// Composite Gauss–Legendre on [a, b] with uniform panels.
fn composite(a: f64, b: f64, panels: usize, order: usize) -> Vec<(f64, f64)> {
    let base = gl(order);
    let h = (b - a) / panels as f64;
    let mut out = Vec::with_capacity(panels * order);
    for i in 0..panels {
        let mid = a + (i as f64 + 0.5) * h;
        for &(x, w) in &base {
            out.push((mid + 0.5 * h * x, 0.5 * h * w));
        }
    }
    out
}

/// Textbook unpolarised Fresnel reflectance, indices n1 → n2, from both cosines.
fn fresnel_textbook(n1: f64, n2: f64, cos_i: f64, cos_t: f64) -> f64 {
    let rs = ((n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t)).powi(2);
    let rp = ((n1 * cos_t - n2 * cos_i) / (n1 * cos_t + n2 * cos_i)).powi(2);
    0.5 * (rs + rp)
}

fn norm(v: [f64; 3]) -> [f64; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / l, v[1] / l, v[2] / l]
}

/// Mass of Σ_{n ≤ orders} w_n sin 2γ dγ falling in each θ bin (edges in degrees), by
/// splitting γ finely and spreading each piece's mass evenly over the θ interval it
/// sweeps (the closed form integrated per bin, not D sampled on a grid).
fn binned_closed_form(p: f64, orders: u32, edges_deg: &[f64], pieces: usize) -> Vec<f64> {
    let nb = edges_deg.len() - 1;
    (1..=orders)
        .into_par_iter()
        .map(|n| {
            let mut hist = vec![0.0f64; nb];
            let h = FRAC_PI_2 / pieces as f64;
            let mut ta = theta_n(n, 0.0, p).to_degrees();
            for i in 0..pieces {
                let (ga, gb) = (i as f64 * h, (i + 1) as f64 * h);
                let tb = theta_n(n, gb, p).to_degrees();
                // Two-point Gauss in γ for the piece's mass.
                let (c, d) = (0.5 * (ga + gb), 0.5 * h / 3f64.sqrt());
                let m = 0.5
                    * h
                    * [c - d, c + d]
                        .iter()
                        .map(|&g| w_n(n, g, p) * (2.0 * g).sin())
                        .sum::<f64>();
                let (lo, hi) = (ta.min(tb), ta.max(tb));
                if hi - lo < 1e-12 {
                    let k = edges_deg.partition_point(|&e| e <= lo).clamp(1, nb) - 1;
                    hist[k] += m;
                } else {
                    let k0 = edges_deg.partition_point(|&e| e <= lo).clamp(1, nb) - 1;
                    let k1 = edges_deg.partition_point(|&e| e < hi).clamp(1, nb) - 1;
                    for (k, slot) in hist.iter_mut().enumerate().take(k1 + 1).skip(k0) {
                        let a = lo.max(edges_deg[k]);
                        let b = hi.min(edges_deg[k + 1]);
                        if b > a {
                            *slot += m * (b - a) / (hi - lo);
                        }
                    }
                }
                ta = tb;
            }
            hist
        })
        .reduce(
            || vec![0.0; nb],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    *x += y;
                }
                a
            },
        )
}

// ---------- docs/math.md §3: Fresnel, orders, powers, caustics ----------

#[test]
fn fresnel_equals_textbook_average_of_s_and_p() {
    for p in [1.0001, 1.1, 1.331, 1.333, 1.337, 1.5, 2.0, 2.5] {
        for i in 0..=200 {
            let g = FRAC_PI_2 * i as f64 / 200.0 * 0.999_999;
            let sb = g.sin() / p;
            let want = fresnel_textbook(1.0, p, g.cos(), (1.0 - sb * sb).sqrt());
            let got = fresnel_r(g, p);
            assert!((got - want).abs() < 1e-13, "p={p} γ={g}: {got} vs {want}");
        }
    }
    let r0 = fresnel_r(0.0, 1.333);
    assert!((r0 - (0.333f64 / 2.333).powi(2)).abs() < 1e-15);
    assert!((r0 - 0.02037).abs() < 5e-6, "R(0) = {r0}");
}

#[test]
fn fresnel_is_one_at_grazing_and_stable_near_it() {
    for p in [1.0001, 1.333, 2.5] {
        // cos(FRAC_PI_2) = 6e-17 in f64, so R there is 1 to ~1e-14.
        assert!(1.0 - fresnel_r(FRAC_PI_2, p) < 1e-13);
        assert_eq!(
            fresnel_r(FRAC_PI_2 + 1e-15, p).min(1.0),
            fresnel_r(FRAC_PI_2 + 1e-15, p)
        );
        let mut prev = 0.0;
        for e in [1e-3, 1e-6, 1e-9, 1e-12, 1e-15] {
            let r = fresnel_r(FRAC_PI_2 - e, p);
            assert!(
                r.is_finite() && (0.0..=1.0).contains(&r),
                "p={p} ε={e}: {r}"
            );
            assert!(r >= prev, "R must grow towards grazing");
            prev = r;
        }
        assert!(1.0 - prev < 1e-10);
    }
}

#[test]
fn powers_of_sixty_orders_sum_to_one() {
    for p in [1.1, 1.333, 1.5, 2.0] {
        let total = power_sum(60, p);
        let each: f64 = (1..=60).map(|n| power_n(n, p)).sum();
        println!("p = {p}: Σ_60 P_n = {total:.12}");
        assert!((total - 1.0).abs() < 1e-6, "p={p}: {total}");
        assert!((each - total).abs() < 1e-12);
    }
}

#[test]
fn powers_match_scipy_quad() {
    for p in [1.333, 1.5] {
        let out = common::run_python("scripts/ref/ref_sh.py", &["power", &p.to_string(), "12"]);
        let want: Vec<f64> = serde_json::from_str(&out).unwrap();
        for (i, w) in want.iter().enumerate() {
            let got = power_n(i as u32 + 1, p);
            assert!(
                (got - w).abs() < 1e-9,
                "p={p} n={}: {got} vs scipy {w}",
                i + 1
            );
        }
    }
    let kept = power_sum(9, WATER_IOR);
    println!(
        "orders 1..9 carry {:.4}% of the power at p = 1.333",
        100.0 * kept
    );
}

#[test]
fn caustics_at_the_rainbow_condition() {
    let p = 1.333;
    for (n, want_deg) in [(3u32, 137.92), (4, 129.11)] {
        let k = (n - 2) as f64;
        let g_analytic = ((p * p - 1.0) / (k * k + 2.0 * k)).sqrt().acos();
        let g = caustic_gamma(n, p).unwrap();
        assert!((g - g_analytic).to_degrees().abs() < 0.01);
        // Independent: the extremum of θ_n(γ) by golden-section search.
        let (mut a, mut b) = (0.01, FRAC_PI_2 - 0.01);
        let f = |g: f64| {
            let t = theta_n(n, g, p);
            if n == 3 { t } else { -t }
        };
        let r = (5f64.sqrt() - 1.0) / 2.0;
        for _ in 0..200 {
            let (c, d) = (b - r * (b - a), a + r * (b - a));
            if f(c) < f(d) {
                b = d;
            } else {
                a = c;
            }
        }
        let g_num = 0.5 * (a + b);
        assert!(
            (g - g_num).to_degrees().abs() < 0.01,
            "n={n}: {g} vs {g_num}"
        );
        let t = caustic_theta(n, p).unwrap().to_degrees();
        println!("order {n}: caustic γ = {:.3}°, θ = {t:.3}°", g.to_degrees());
        assert!((t - want_deg).abs() < 0.01, "n={n}: θ = {t}");
    }
    assert!(caustic_gamma(1, p).is_none() && caustic_gamma(2, p).is_none());
    // p = 2.5 > n − 1 = 2: order 3 has no caustic; order 4 does.
    assert!(caustic_gamma(3, 2.5).is_none());
    assert!(caustic_gamma(4, 2.5).is_some());
}

/// A ray tracer written here. The drop is a sphere and the light a parallel beam, so every
/// ray stays in the plane through the sphere's axis that contains it (the normal at each
/// hit lies in that plane): tracing in 2-D over the impact parameter b is exact, and
/// sampling b² uniformly is sampling uniformly over the drop's cross-section.
#[test]
fn monte_carlo_ray_tracer_matches_closed_form() {
    const RAYS: u64 = 10_000_000;
    const BOUNCES: u32 = 30;
    let p = WATER_IOR;
    let nbins = 180;
    let hist = (0..RAYS)
        .into_par_iter()
        .fold(
            || vec![0.0f64; nbins],
            |mut h, i| {
                let mut rng = Rng(i.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ 0x1234_5678);
                // Jittered stratification of b² over [0, 1).
                let b = ((i as f64 + rng.uniform()) / RAYS as f64).sqrt();
                let mut bin = |d: [f64; 2], w: f64| {
                    let c = d[1].clamp(-1.0, 1.0); // forward = +z
                    let t = c.acos().to_degrees();
                    h[(t as usize).min(nbins - 1)] += w;
                };
                let dir = [0.0, 1.0];
                let x = [b, -(1.0 - b * b).sqrt()];
                // External hit: normal = x (outward).
                let cos_i = -(dir[0] * x[0] + dir[1] * x[1]);
                let eta = 1.0 / p;
                let cos_t = (1.0 - eta * eta * (1.0 - cos_i * cos_i)).sqrt();
                let r = fresnel_textbook(1.0, p, cos_i, cos_t);
                let refl = [dir[0] + 2.0 * cos_i * x[0], dir[1] + 2.0 * cos_i * x[1]];
                bin(refl, r);
                let mut w = 1.0 - r;
                let mut d = [
                    eta * dir[0] + (eta * cos_i - cos_t) * x[0],
                    eta * dir[1] + (eta * cos_i - cos_t) * x[1],
                ];
                let mut pos = x;
                for _ in 0..=BOUNCES {
                    let t = -2.0 * (pos[0] * d[0] + pos[1] * d[1]);
                    pos = [pos[0] + t * d[0], pos[1] + t * d[1]];
                    let ln = (pos[0] * pos[0] + pos[1] * pos[1]).sqrt();
                    pos = [pos[0] / ln, pos[1] / ln];
                    let n = pos; // outward
                    let ci = d[0] * n[0] + d[1] * n[1];
                    let ct = (1.0 - p * p * (1.0 - ci * ci)).max(0.0).sqrt();
                    let ri = fresnel_textbook(p, 1.0, ci, ct);
                    // Out through the surface: n' = −n faces the incident side.
                    let out = [
                        p * d[0] + (ct - p * ci) * n[0],
                        p * d[1] + (ct - p * ci) * n[1],
                    ];
                    bin(out, w * (1.0 - ri));
                    w *= ri;
                    d = [d[0] - 2.0 * ci * n[0], d[1] - 2.0 * ci * n[1]];
                    if w < 1e-17 {
                        break;
                    }
                }
                h
            },
        )
        .reduce(
            || vec![0.0; nbins],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    *x += y;
                }
                a
            },
        );
    let edges: Vec<f64> = (0..=nbins).map(|i| i as f64).collect();
    let cf = binned_closed_form(p, BOUNCES + 2, &edges, 200_000);
    let (sm, sc) = (hist.iter().sum::<f64>(), cf.iter().sum::<f64>());
    let l1: f64 = hist
        .iter()
        .zip(&cf)
        .map(|(a, b)| (a / sm - b / sc).abs())
        .sum();
    println!(
        "MC {RAYS} rays: captured power {:.6} (closed form {sc:.6}), L1 of normalised histograms = {:.5}%",
        sm / RAYS as f64,
        100.0 * l1
    );
    assert!(l1 < 0.005, "L1 = {l1}");
    assert!((sm / RAYS as f64 - sc).abs() < 1e-3);
}

#[test]
fn distribution_matches_the_binned_measure() {
    // D(θ) from the inverse tables vs mass per solid angle of narrow bins of the γ-measure,
    // away from the singularities (θ = 0, π and the caustics).
    let p = WATER_IOR;
    let dist = Distribution::new(p, 9);
    let caustics: Vec<f64> = (3..=9)
        .filter_map(|n| caustic_theta(n, p))
        .map(f64::to_degrees)
        .collect();
    let mut worst = 0.0f64;
    for deg in (10..=175).step_by(10) {
        let t = deg as f64 + 0.37;
        if caustics.iter().any(|c| (c - t).abs() < 2.0) {
            continue;
        }
        let h = 0.1;
        let mass = binned_closed_form(p, 9, &[t - h, t + h], 100_000)[0];
        let omega = 2.0 * PI * ((t - h).to_radians().cos() - (t + h).to_radians().cos());
        let want = mass / omega;
        let got = dist.eval(t.to_radians());
        let rel = (got - want).abs() / want;
        worst = worst.max(rel);
        assert!(rel < 2e-3, "θ={t}: D = {got} vs binned {want}");
    }
    println!("D(θ) vs binned measure: worst relative difference {worst:.2e}");
}

// ---------- docs/math.md §4: SH ----------

#[test]
fn sh_orthonormal_by_quadrature() {
    let bands = 8u32;
    let nc = sh_count(bands);
    let zs = gl(32);
    let nphi = 64;
    let mut gram = vec![0.0f64; nc * nc];
    let mut y = vec![0.0; nc];
    for &(z, wz) in &zs {
        let s = (1.0 - z * z).sqrt();
        for j in 0..nphi {
            let phi = 2.0 * PI * (j as f64 + 0.3) / nphi as f64;
            sh_basis(bands, [s * phi.cos(), s * phi.sin(), z], &mut y);
            let w = wz * 2.0 * PI / nphi as f64;
            for a in 0..nc {
                for b in 0..nc {
                    gram[a * nc + b] += w * y[a] * y[b];
                }
            }
        }
    }
    let mut worst = 0.0f64;
    for a in 0..nc {
        for b in 0..nc {
            let want = if a == b { 1.0 } else { 0.0 };
            worst = worst.max((gram[a * nc + b] - want).abs());
        }
    }
    println!("SH Gram matrix, 8 bands: max |G − I| = {worst:.2e}");
    assert!(worst < 1e-6);
}

#[test]
fn sh_matches_scipy_sph_harm_y() {
    let mut rng = Rng(7);
    let mut dirs: Vec<[f64; 3]> = vec![
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
        [1.0, 0.0, 0.0],
        [0.0, -1.0, 0.0],
    ];
    while dirs.len() < 50 {
        dirs.push(rng.direction());
    }
    let args: Vec<String> = std::iter::once("sh".to_string())
        .chain(std::iter::once("8".to_string()))
        .chain(
            dirs.iter()
                .map(|d| format!("{:.17e},{:.17e},{:.17e}", d[0], d[1], d[2])),
        )
        .collect();
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = common::run_python("scripts/ref/ref_sh.py", &argv);
    let want: Vec<Vec<f64>> = serde_json::from_str(&out).unwrap();
    let mut y = vec![0.0; 64];
    let mut worst = 0.0f64;
    for (d, w) in dirs.iter().zip(&want) {
        sh_basis(8, *d, &mut y);
        for k in 0..64 {
            worst = worst.max((y[k] - w[k]).abs());
            assert!(
                (y[k] - w[k]).abs() < 1e-9,
                "dir {d:?} k={k}: {} vs scipy {}",
                y[k],
                w[k]
            );
        }
    }
    println!("SH vs scipy, bands 0–7, 50 directions: max |Δ| = {worst:.2e}");
}

/// Brute force: ∫ D(∠(ω, v)) Y_lm(ω) dω = Σ_n ∫ w_n sin 2γ ⟨Y_lm(ω_n(γ, φ))⟩_φ dγ with
/// ω_n the outgoing ray rotated to v.
fn brute_force_transfer(p: f64, orders: u32, bands: u32, v: [f64; 3]) -> Vec<f64> {
    let nc = sh_count(bands);
    let helper = if v[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let a = norm([
        v[1] * helper[2] - v[2] * helper[1],
        v[2] * helper[0] - v[0] * helper[2],
        v[0] * helper[1] - v[1] * helper[0],
    ]);
    let b = [
        v[1] * a[2] - v[2] * a[1],
        v[2] * a[0] - v[0] * a[2],
        v[0] * a[1] - v[1] * a[0],
    ];
    let nphi = 32;
    let mut out = vec![0.0; nc];
    let mut y = vec![0.0; nc];
    for (g, wg) in composite(0.0, FRAC_PI_2, 300, 12) {
        for n in 1..=orders {
            let w = wg * w_n(n, g, p) * (2.0 * g).sin() / nphi as f64;
            let t = theta_n(n, g, p);
            for j in 0..nphi {
                let phi = 2.0 * PI * j as f64 / nphi as f64;
                let d = [0, 1, 2]
                    .map(|i| t.cos() * v[i] + t.sin() * (phi.cos() * a[i] + phi.sin() * b[i]));
                sh_basis(bands, d, &mut y);
                for k in 0..nc {
                    out[k] += w * y[k];
                }
            }
        }
    }
    out
}

#[test]
fn zonal_rotation_matches_brute_force_projection() {
    let (p, orders, bands) = (WATER_IOR, 9, 4);
    let z = zonal_coefficients(p, orders, bands, ZonalWindow::None);
    let mut rng = Rng(11);
    let mut dirs = vec![[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]];
    for _ in 0..4 {
        dirs.push(rng.direction());
    }
    let mut t = vec![0.0; 16];
    let mut worst = 0.0f64;
    for v in dirs {
        transfer_vector(&z, v, &mut t);
        let bf = brute_force_transfer(p, orders, bands, v);
        for k in 0..16 {
            worst = worst.max((t[k] - bf[k]).abs());
            assert!(
                (t[k] - bf[k]).abs() < 1e-5,
                "v={v:?} k={k}: {} vs {}",
                t[k],
                bf[k]
            );
        }
    }
    println!("zonal rotation vs brute force: max |Δ| = {worst:.2e}");
    // z_0 carries the total power: z_0 = Σ P_n / sqrt(4π).
    assert!((z[0] * (4.0 * PI).sqrt() - power_sum(orders, p)).abs() < 1e-10);
}

#[test]
fn windows_scale_bands_only() {
    let raw = zonal_coefficients(WATER_IOR, 9, 4, ZonalWindow::None);
    for w in [ZonalWindow::Hann, ZonalWindow::Lanczos] {
        let s = window_factors(w, 4);
        let z = zonal_coefficients(WATER_IOR, 9, 4, w);
        for l in 0..4 {
            assert!((z[l] - raw[l] * s[l]).abs() < 1e-15);
        }
    }
    // Hann with width 4: σ = (1, (1+cos π/4)/2, 1/2, (1+cos 3π/4)/2) by hand.
    let h = window_factors(ZonalWindow::Hann, 4);
    let want = [1.0, 0.853_553_390_593_273_7, 0.5, 0.146_446_609_406_726_24];
    for l in 0..4 {
        assert!((h[l] - want[l]).abs() < 1e-12);
    }
}

// ---------- the table ----------

fn special_directions() -> Vec<[f64; 3]> {
    let mut v = vec![];
    for axis in 0..3 {
        for s in [-1.0, 1.0] {
            let mut d = [0.0; 3];
            d[axis] = s;
            v.push(d);
        }
    }
    // Corners.
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                v.push([sx, sy, sz]);
            }
        }
    }
    // Points exactly on the 12 seams, and just either side of them.
    for i in 0..=8 {
        let t = -1.0 + 2.0 * i as f64 / 8.0;
        for (a, b) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
            for e in [0.0, 1e-7, -1e-7] {
                v.push([a + e, b, t]);
                v.push([a, t, b + e]);
                v.push([t, a, b - e]);
            }
        }
    }
    v
}

/// `TransferTable::bordered` (the GPU's table) read with plain bilinear, written here the
/// way `shaders/rain.wgsl` reads it, equals `TransferTable::lookup` — the seam and corner
/// rule included — on the seams, the corners, near them, and at random directions.
#[test]
fn bordered_table_read_plainly_equals_the_lookup() {
    let mut rng = Rng(77);
    for (res, bands) in [(1u32, 2u32), (3, 2), (6, 3)] {
        let nc = (bands * bands) as usize;
        let len = TransferTable::expected_len(res, bands).unwrap();
        let table = TransferTable {
            resolution: res,
            bands,
            data: (0..len).map(|_| rng.range(-1.0, 1.0) as f32).collect(),
        };
        let bordered = table.bordered();
        let n = res as usize + 2;
        assert_eq!(bordered.len(), 6 * n * n * nc);
        let mut dirs = special_directions();
        dirs.extend((0..2000).map(|_| rng.direction()));
        let mut want = vec![0.0f32; nc];
        let mut worst = 0.0f64;
        for d in dirs {
            let d32 = [d[0] as f32, d[1] as f32, d[2] as f32];
            table.lookup(d32, &mut want);
            // The shader's arithmetic: face and (u, v) from the f32 direction.
            let df = [d32[0] as f64, d32[1] as f64, d32[2] as f64];
            let (face, u, v) = rainbake::light::table::cube_face_uv(df);
            let x = u * res as f64 - 0.5;
            let y = v * res as f64 - 0.5;
            let (fx, fy) = (x - x.floor(), y - y.floor());
            let bx = ((x.floor() + 1.0).max(0.0) as usize).min(res as usize);
            let by = ((y.floor() + 1.0).max(0.0) as usize).min(res as usize);
            let at =
                |r: usize, c: usize, k: usize| bordered[((face * n + r) * n + c) * nc + k] as f64;
            for k in 0..nc {
                let got = at(by, bx, k) * (1.0 - fx) * (1.0 - fy)
                    + at(by, bx + 1, k) * fx * (1.0 - fy)
                    + at(by + 1, bx, k) * (1.0 - fx) * fy
                    + at(by + 1, bx + 1, k) * fx * fy;
                worst = worst.max((got - want[k] as f64).abs());
            }
        }
        assert!(
            worst < 2e-5,
            "res {res}, bands {bands}: worst |Δ| {worst:.2e}"
        );
    }
}

#[test]
fn table_lookup_vs_closed_form() {
    let (p, orders, bands, res) = (WATER_IOR, 9, 4, 128);
    let z = zonal_coefficients(p, orders, bands, ZonalWindow::None);
    let table = bake_table(&z, res, bands);
    table.validate().unwrap();
    let mut rng = Rng(3);
    let mut dirs: Vec<[f64; 3]> = (0..1000).map(|_| rng.direction()).collect();
    let special = special_directions();
    dirs.extend(&special);
    let (mut exact, mut got) = (vec![0.0; 16], vec![0.0f32; 16]);
    let (mut worst, mut worst_special) = (0.0f64, 0.0f64);
    let scale = z.iter().map(|v| v.abs()).fold(0.0, f64::max);
    for (i, d) in dirs.iter().enumerate() {
        let dn = norm(*d);
        transfer_vector(&z, dn, &mut exact);
        table.lookup([d[0] as f32, d[1] as f32, d[2] as f32], &mut got);
        let e = exact
            .iter()
            .zip(&got)
            .map(|(a, b)| (a - *b as f64).abs())
            .fold(0.0, f64::max);
        worst = worst.max(e);
        if i >= 1000 {
            worst_special = worst_special.max(e);
        }
    }
    println!(
        "table 6×{res}²×16: max |lookup − closed form| = {worst:.2e} ({:.2e} of max |z_l|); poles/seams/corners {worst_special:.2e}",
        worst / scale
    );
    // Bilinear interpolation error ≤ (Δ²/8)(|∂²t/∂s²| + |∂²t/∂u²|), Δ = 2/res in face
    // coordinates. t_3m is a band-3 harmonic of amplitude ≲ 0.3 here, whose second
    // derivatives are ≲ l(l+1)·0.3 = 3.6, giving ≈ 2.2·10⁻⁴ at res 128. A seam or corner
    // scheme that were only first order would exceed it by several times.
    assert!(worst < 2.2e-4, "worst {worst}");
}

#[test]
fn white_environment_gives_the_kept_power_everywhere() {
    let (p, orders) = (WATER_IOR, 9);
    let z = zonal_coefficients(p, orders, 4, ZonalWindow::None);
    let table = bake_table(&z, 32, 4);
    let mut env = vec![[0.0f32; 3]; 16];
    env[0] = [(4.0 * PI).sqrt() as f32; 3];
    let want = power_sum(orders, p);
    let mut rng = Rng(5);
    let (mut t64, mut t32) = (vec![0.0; 16], vec![0.0f32; 16]);
    for _ in 0..1000 {
        let d = rng.direction();
        table.lookup([d[0] as f32, d[1] as f32, d[2] as f32], &mut t32);
        let c = rain_color(&t32, &env);
        transfer_vector(&z, d, &mut t64);
        let t64f: Vec<f32> = t64.iter().map(|v| *v as f32).collect();
        let c2 = rain_color(&t64f, &env);
        for j in 0..3 {
            assert!((c[j] as f64 - want).abs() < 1e-4, "{c:?} vs {want}");
            assert!((c2[j] as f64 - want).abs() < 1e-4);
        }
    }
}

#[test]
fn table_texel_convention_roundtrips_and_validate_rejects_bad_tables() {
    let t = bake_table(&[0.1, 0.2], 16, 2);
    for face in 0..6 {
        for (row, col) in [(0, 0), (3, 11), (15, 15), (8, 0)] {
            let d = t.texel_direction(face, row, col);
            assert_eq!(t.direction_to_texel(d), (face, row, col));
        }
    }
    // GPU convention spot checks: +X face centre is +x, row 0 of +Z is towards +y.
    let c = t.texel_direction(0, 7, 7);
    assert!(c[0] > 0.99);
    let top = t.texel_direction(4, 0, 8);
    assert!(top[1] > 0.0 && top[2] > 0.0);
    let mut bad = t.clone();
    bad.data.pop();
    assert!(bad.validate().is_err());
    let mut nan = t.clone();
    nan.data[5] = f32::NAN;
    assert!(nan.validate().unwrap_err().contains("not finite"));
    assert!(
        TransferTable {
            resolution: 0,
            bands: 4,
            data: vec![]
        }
        .validate()
        .is_err()
    );
}

#[test]
fn bake_light_per_channel_and_dispersion() {
    let settings = OpticsSettings {
        ior: [1.331, 1.333, 1.337],
        table_resolution: 16,
        ..OpticsSettings::default()
    };
    let mut env = vec![[0.0f32; 3]; 16];
    let mut rng = Rng(9);
    for e in env.iter_mut() {
        *e = [
            rng.uniform() as f32,
            rng.uniform() as f32,
            rng.uniform() as f32,
        ];
    }
    let light = bake_light(&settings, env.clone());
    light.table.validate().unwrap();
    for j in 0..3 {
        assert!((light.power_kept[j] - power_sum(9, settings.ior[j])).abs() < 1e-14);
    }
    // Dispersed colour through the green table = closed form with each channel's own z_l.
    let mut t = vec![0.0f32; 16];
    for _ in 0..20 {
        let v = rng.direction();
        light
            .table
            .lookup([v[0] as f32, v[1] as f32, v[2] as f32], &mut t);
        let c = rain_color_dispersed(&light, &t);
        for j in 0..3 {
            let zj = zonal_coefficients(settings.ior[j], 9, 4, ZonalWindow::None);
            let mut tj = [0.0; 16];
            // Same texel interpolation: scale the green lookup's bands instead of re-baking.
            let zg = zonal_coefficients(settings.ior[1], 9, 4, ZonalWindow::None);
            for k in 0..16 {
                let l = (k as f64).sqrt() as usize;
                tj[k] = t[k] as f64 * zj[l] / zg[l];
            }
            let want: f64 = (0..16).map(|k| tj[k] * env[k][j] as f64).sum();
            assert!(
                (c[j] as f64 - want).abs() < 1e-5,
                "channel {j}: {} vs {want}",
                c[j]
            );
        }
    }
}

// ---------- docs/math.md §5: environments ----------

/// Direction of panorama texel (r, c), written from the module's documented convention.
fn pano_dir(w: usize, h: usize, r: usize, c: usize) -> [f64; 3] {
    let th = PI * (r as f64 + 0.5) / h as f64;
    let la = 2.0 * PI * ((c as f64 + 0.5) / w as f64 - 0.5);
    [th.sin() * la.sin(), th.cos(), -th.sin() * la.cos()]
}

fn pano_from(w: usize, h: usize, f: impl Fn([f64; 3]) -> [f32; 3]) -> ndarray::Array3<f32> {
    let mut a = ndarray::Array3::<f32>::zeros((h, w, 3));
    for r in 0..h {
        for c in 0..w {
            let v = f(pano_dir(w, h, r, c));
            for j in 0..3 {
                a[[r, c, j]] = v[j];
            }
        }
    }
    a
}

#[test]
fn constant_panorama_projects_to_band_zero_only() {
    let c = [0.25f32, 0.5, 2.0];
    let pano = pano_from(256, 128, |_| c);
    let e = project_equirect(&pano, 4);
    for j in 0..3 {
        assert!((e[0][j] as f64 - (4.0 * PI).sqrt() * c[j] as f64).abs() < 1e-5);
        for k in 1..16 {
            assert!(
                (e[k][j] as f64).abs() < 1e-4 * c[j] as f64,
                "k={k}: {}",
                e[k][j]
            );
        }
    }
}

#[test]
fn polynomial_panorama_projects_to_analytic_coefficients() {
    // E = 1 + 0.5 y + 0.3 x z. In the documented convention y = sqrt(4π/3) Y_1,−1 and
    // x z = sqrt(4π/15) Y_21 (hand-derived from Y_1,−1 = sqrt(3/4π) y, Y_21 = sqrt(15/4π) xz).
    let pano = pano_from(512, 256, |d| {
        let v = (1.0 + 0.5 * d[1] + 0.3 * d[0] * d[2]) as f32;
        [v, 2.0 * v, 0.5 * v]
    });
    let e = project_equirect(&pano, 4);
    let mut want = [0.0f64; 16];
    want[0] = (4.0 * PI).sqrt();
    want[1] = 0.5 * (4.0 * PI / 3.0).sqrt();
    want[7] = 0.3 * (4.0 * PI / 15.0).sqrt();
    let mut worst = 0.0f64;
    for k in 0..16 {
        for (j, s) in [1.0, 2.0, 0.5].iter().enumerate() {
            let d = (e[k][j] as f64 - s * want[k]).abs();
            worst = worst.max(d / s);
            assert!(d < 1e-4 * s, "k={k} j={j}: {} vs {}", e[k][j], s * want[k]);
        }
    }
    println!("polynomial panorama 512×256: max coefficient error {worst:.2e}");
}

#[test]
fn plate_maps_forward_and_fills_by_nearest() {
    // A plate whose left half is red and right half blue, top row saturated.
    let (h, w) = (60, 80);
    let mut plate = ndarray::Array3::<f32>::zeros((h, w, 3));
    for r in 0..h {
        for c in 0..w {
            let px = if r < 4 {
                [1.0, 1.0, 1.0]
            } else if c < w / 2 {
                [0.5, 0.0, 0.0]
            } else {
                [0.0, 0.0, 0.5]
            };
            for j in 0..3 {
                plate[[r, c, j]] = px[j];
            }
        }
    }
    let s = PlateEnvSettings::default();
    let pano = from_plate(&plate, 60.0, &s);
    assert_eq!(pano.dim(), (128, 256, 3));
    // Slightly left of forward: red. Right: blue. Behind-right (+x, +z): nearest is the
    // right edge → blue. Straight up: nearest is the top edge → saturated radiance.
    let at = |d: [f64; 3]| sample_equirect(&pano, norm(d));
    assert!(at([-0.2, -0.1, -1.0])[0] > 0.45 && at([-0.2, -0.1, -1.0])[2] < 0.05);
    assert!(at([0.2, -0.1, -1.0])[2] > 0.45 && at([0.2, -0.1, -1.0])[0] < 0.05);
    assert!(at([1.0, -0.1, 0.5])[2] > 0.45);
    assert!(at([-1.0, -0.1, 0.5])[0] > 0.45);
    let up = at([0.0, 1.0, 0.0]);
    assert!((up[0] - s.saturated_radiance[0]).abs() < 0.5, "{up:?}");
    assert!(pano.iter().all(|v| v.is_finite()));
}

// ---------- hard cases ----------

#[test]
fn hard_cases_are_finite_and_correct() {
    // γ = 0: ξ_n takes its limit w_n / (4((n−1)/p − 1)²); order 1 is R/4.
    for p in [1.0001, 1.333, 2.5] {
        for n in 1..=60u32 {
            let x0 = xi_n(n, 0.0, p);
            let x1 = xi_n(n, 1e-4, p);
            if n >= 2 && ((n - 1) as f64 - p).abs() > 0.05 {
                assert!(
                    x0.is_finite() && (x0 - x1).abs() <= 1e-3 * x0.max(1e-300),
                    "p={p} n={n}: {x0} {x1}"
                );
            }
            // Grazing: T → 0 so refracted orders vanish; reflection → 1/4.
            let g = xi_n(n, FRAC_PI_2, p);
            assert!(g.is_finite());
            if n == 1 {
                assert!((g - 0.25).abs() < 1e-12);
            } else {
                assert!(g < 1e-30, "p={p} n={n}: {g}");
            }
        }
        let z = zonal_coefficients(p, 60, 8, ZonalWindow::Lanczos);
        assert!(z.iter().all(|v| v.is_finite()), "p={p}: {z:?}");
        let s = power_sum(60, p);
        assert!(
            s.is_finite() && s <= 1.0 + 1e-9 && s > 0.99,
            "p={p}: Σ = {s}"
        );
        let dist = Distribution::new(p, 60);
        for deg in [0.5, 30.0, 90.0, 150.0, 179.5] {
            let d = dist.eval(f64::to_radians(deg));
            assert!(d.is_finite() && d >= 0.0, "p={p} θ={deg}: {d}");
        }
    }
    // Every caustic: ξ is infinite exactly there and huge but finite just beside it; D
    // near the caustic angle is finite.
    for p in [1.0001, 1.333, 2.5] {
        let dist = Distribution::new(p, 12);
        for n in 3..=12 {
            if let Some(g) = caustic_gamma(n, p) {
                let beside = xi_n(n, g + 1e-6, p);
                assert!(beside.is_finite() && beside > xi_n(n, g + 0.1, p).min(1e300));
                let t = caustic_theta(n, p).unwrap();
                let d = dist.eval(t + 1e-7);
                assert!(!d.is_nan() && d >= 0.0, "p={p} n={n}: D = {d}");
            }
        }
    }
    // A single very bright texel: projection and exact colour stay finite and positive.
    let mut pano = ndarray::Array3::<f32>::from_elem((64, 128, 3), 0.01);
    pano[[20, 70, 0]] = 1e6;
    let e = project_equirect(&pano, 4);
    assert!(e.iter().flatten().all(|v| v.is_finite()));
    let domega = 2.0 * PI / 128.0 * ((PI * 20.0 / 64.0).cos() - (PI * 21.0 / 64.0).cos());
    let want = (1e6 - 0.01) * domega / (4.0 * PI).sqrt() + 0.01 * (4.0 * PI).sqrt();
    assert!((e[0][0] as f64 - want).abs() < 1e-4 * want);
    let c = rain_color_exact(WATER_IOR, 9, &pano, [0.0, 0.0, -1.0]);
    assert!(c.iter().all(|v| v.is_finite() && *v > 0.0));
    // Table lookups exactly at poles, seams and corners are finite.
    let table = bake_table(&zonal_coefficients(2.5, 60, 4, ZonalWindow::None), 4, 4);
    let mut t = vec![0.0f32; 16];
    for d in special_directions() {
        table.lookup([d[0] as f32, d[1] as f32, d[2] as f32], &mut t);
        assert!(t.iter().all(|v| v.is_finite()));
    }
    table.lookup([0.0, 0.0, 0.0], &mut t);
    assert!(t.iter().all(|v| v.is_finite()));
}

// ---------- report and plot ----------

#[test]
fn report_and_plot() {
    let r = optics::report(WATER_IOR, 9, 4, ZonalWindow::None);
    println!("{r}");
    assert_eq!(r.orders.len(), 9);
    assert!((r.power_total - 1.0).abs() < 1e-6);
    assert!(r.power_kept > 0.99 && r.power_kept < r.power_total);
    assert!(
        r.caustics_deg
            .iter()
            .any(|c| c.n == 3 && (c.deg - 137.92).abs() < 0.01)
    );
    let json = serde_json::to_string(&r).unwrap();
    assert!(json.contains("\"power_kept\""));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.png");
    plot_distribution(&path, WATER_IOR, 4).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (900, 560));
    let dark = img
        .pixels()
        .filter(|p| p.0[0] < 64 && p.0[1] < 64 && p.0[2] < 64)
        .count();
    assert!(dark > 1000, "plot has {dark} dark pixels");
    // Unwritable path (a file stands where its folder would be made) → an error naming it,
    // not a panic; a merely missing folder is made.
    std::fs::write(dir.path().join("blocker"), b"x").unwrap();
    let bad = dir.path().join("blocker/dir/d.png");
    let err = plot_distribution(&bad, WATER_IOR, 2)
        .unwrap_err()
        .to_string();
    assert!(err.contains("blocker"), "{err}");
    let deep = dir.path().join("missing/dir/d.png");
    plot_distribution(&deep, WATER_IOR, 2).unwrap();
    assert!(deep.is_file());
}

// ---------- exact vs PRT colour (figures printed; physical bounds asserted) ----------

/// A real photograph (scikit-image's astronaut, located through the reference Python)
/// mapped onto the sphere as a 36° plate, as the paper did with its video background.
fn astronaut_panorama() -> ndarray::Array3<f32> {
    let out = std::process::Command::new(common::python())
        .args(["-c", "import os, skimage.data as d; print(os.path.join(os.path.dirname(d.__file__), 'astronaut.png'))"])
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let path = std::path::PathBuf::from(String::from_utf8(out.stdout).unwrap().trim());
    let plate = rainbake::imageio::read_rgb(
        &path,
        rainbake::imageio::Encoding::Linear,
        rainbake::imageio::DecodeLimits::default(),
    )
    .expect("astronaut.png");
    from_plate(&plate, 36.0, &PlateEnvSettings::default())
}

#[test]
fn rain_colour_exact_vs_prt() {
    let (p, orders, bands) = (WATER_IOR, 9, 4);
    let sky = pano_from(256, 128, |d| {
        let up = d[1].max(0.0) as f32;
        let g = (-d[1]).max(0.0) as f32;
        [
            0.3 + 0.5 * up - 0.2 * g,
            0.4 + 0.5 * up - 0.25 * g,
            0.6 + 0.6 * up - 0.4 * g,
        ]
    });
    let sun_dir = norm([0.3, 0.5, -0.8]);
    let sunny = pano_from(256, 128, |d| {
        let c = d[0] * sun_dir[0] + d[1] * sun_dir[1] + d[2] * sun_dir[2];
        let s = if c > (3f64).to_radians().cos() {
            40.0
        } else {
            0.0
        };
        let up = d[1].max(0.0) as f32;
        [
            0.2 + 0.3 * up + s,
            0.25 + 0.35 * up + s,
            0.35 + 0.5 * up + 0.9 * s,
        ]
    });
    let photo = astronaut_panorama();
    let envs = [
        ("sky gradient", sky),
        ("sky + sun (40, 3° disc)", sunny),
        ("astronaut plate 36°", photo),
    ];
    let mut rng = Rng(21);
    let mut views: Vec<[f64; 3]> = vec![
        [0.0, 0.0, -1.0],
        [0.0, -0.3, -1.0],
        [1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0],
    ];
    for _ in 0..3 {
        views.push(rng.direction());
    }
    let views: Vec<[f64; 3]> = views.into_iter().map(norm).collect();
    let kept = power_sum(orders, p);
    println!(
        "rain colour, 16-coefficient PRT vs exact quadrature ({} views):",
        views.len()
    );
    for (name, pano) in &envs {
        let maxe = pano.iter().cloned().fold(0.0f32, f32::max) as f64;
        let mine = pano.iter().cloned().fold(f32::MAX, f32::min) as f64;
        let e = project_equirect(pano, bands);
        let mut rows = Vec::new();
        for &v in &views {
            let c_ex = rain_color_exact(p, orders, pano, v);
            for j in 0..3 {
                assert!(
                    c_ex[j] >= mine * kept - 1e-6 && c_ex[j] <= maxe * kept + 1e-6,
                    "{name}: {c_ex:?}"
                );
            }
            let b = sample_equirect(pano, v);
            rows.push((v, c_ex, b));
        }
        for window in [ZonalWindow::None, ZonalWindow::Hann, ZonalWindow::Lanczos] {
            let z = zonal_coefficients(p, orders, bands, window);
            let mut t = vec![0.0; 16];
            let (mut err0, mut err07) = (0.0, 0.0);
            let (mut num, mut den) = (0.0, 0.0);
            let mut prt_all = Vec::new();
            for (v, c_ex, b) in &rows {
                transfer_vector(&z, *v, &mut t);
                let tf: Vec<f32> = t.iter().map(|x| *x as f32).collect();
                let c = rain_color(&tf, &e);
                assert!(c.iter().all(|x| x.is_finite()));
                let rel = |add: f64| {
                    let d: f64 = (0..3)
                        .map(|j| (c[j] as f64 + add * b[j] as f64 - c_ex[j]).powi(2))
                        .sum();
                    let n: f64 = (0..3).map(|j| c_ex[j].powi(2)).sum();
                    (d / n).sqrt()
                };
                err0 += rel(0.0);
                err07 += rel(0.7);
                for j in 0..3 {
                    num += (c_ex[j] - c[j] as f64) * b[j] as f64;
                    den += (b[j] as f64).powi(2);
                }
                prt_all.push(c);
            }
            let nv = rows.len() as f64;
            let best_c = if den > 0.0 { num / den } else { 0.0 };
            let mut err_best = 0.0;
            for ((_, c_ex, b), c) in rows.iter().zip(&prt_all) {
                let d: f64 = (0..3)
                    .map(|j| (c[j] as f64 + best_c * b[j] as f64 - c_ex[j]).powi(2))
                    .sum();
                let n: f64 = (0..3).map(|j| c_ex[j].powi(2)).sum();
                err_best += (d / n).sqrt();
            }
            println!(
                "  {name:<26} window {window:?}: mean rel. error PRT {:.2}%, PRT + 0.7·B {:.2}%, best c = {best_c:+.3} → {:.2}%",
                100.0 * err0 / nv,
                100.0 * err07 / nv,
                100.0 * err_best / nv
            );
        }
    }
}
