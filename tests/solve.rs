//! Tests of the rain solver (docs/math.md §1, §2): temporal median, rain direction, EM steps.
//! Expected values come from independent sources: a naive median, numpy, a NumPy FFT
//! re-implementation of docs/math.md §2, dense Gaussian elimination, finite differences of an
//! energy written here from docs/math.md, and synthetic clips with known S, α, C.

mod common;

use ndarray::{Array2, Array3};
use proptest::prelude::*;
use rainbake::bake::direction::{DirectionEstimate, DirectionFinder, clip_direction};
use rainbake::bake::median::temporal_median;
use rainbake::bake::solve::{
    AlphaMethod, AlphaProblem, AlphaSolver, ColorFit, Lbfgs, NoiseModel, SolveError, SolveSettings,
    alpha_step, background_step, color_step, energy, initial_alpha, solve, solve_alpha_lbfgs,
};
use rainbake::progress::NoProgress;
use std::process::Command;

// ---------------------------------------------------------------------------------------
// Helpers

use common::{alpha_rmse, angle_diff, psnr, python};

fn run_python(script: &str, args: &[&str]) -> String {
    let out = Command::new(python())
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "python failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn write_f32(path: &std::path::Path, values: impl Iterator<Item = f32>) {
    let bytes: Vec<u8> = values.flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(path, bytes).unwrap();
}

use common::Rng;

/// A matte of streaks drawn as rotated rectangles (4×4 supersampled coverage × value).
/// `angle_deg` follows the crate's convention: D = (−sin θ, cos θ) in pixel coordinates.
fn streak_field(
    w: usize,
    h: usize,
    angle_deg: f64,
    count: usize,
    length: f64,
    width: f64,
    rng: &mut Rng,
) -> Array2<f32> {
    let t = angle_deg.to_radians();
    let d = (-t.sin(), t.cos());
    let n = (-d.1, d.0);
    let mut a = Array2::<f32>::zeros((h, w));
    for _ in 0..count {
        let cx = rng.range(-0.1 * w as f64, 1.1 * w as f64);
        let cy = rng.range(-0.1 * h as f64, 1.1 * h as f64);
        let value = rng.range(0.3, 0.8) as f32;
        let reach = length / 2.0 + width;
        let (x0, x1) = (
            (cx - reach).floor().max(0.0) as usize,
            ((cx + reach).ceil().max(0.0) as usize).min(w),
        );
        let (y0, y1) = (
            (cy - reach).floor().max(0.0) as usize,
            ((cy + reach).ceil().max(0.0) as usize).min(h),
        );
        for y in y0..y1 {
            for x in x0..x1 {
                let mut cover = 0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let px = x as f64 + (sx as f64 + 0.5) / 4.0 - cx;
                        let py = y as f64 + (sy as f64 + 0.5) / 4.0 - cy;
                        let along = px * d.0 + py * d.1;
                        let across = px * n.0 + py * n.1;
                        if along.abs() <= length / 2.0 && across.abs() <= width / 2.0 {
                            cover += 1;
                        }
                    }
                }
                let v = value * cover as f32 / 16.0;
                if v > a[[y, x]] {
                    a[[y, x]] = v;
                }
            }
        }
    }
    a
}

/// A smooth, colourful background: a few low-frequency waves per channel in [0.1, 0.6].
fn smooth_background(w: usize, h: usize, rng: &mut Rng) -> Array3<f32> {
    let mut s = Array3::<f32>::zeros((h, w, 3));
    for j in 0..3 {
        let waves: Vec<(f64, f64, f64, f64)> = (0..3)
            .map(|_| {
                (
                    rng.range(0.5, 2.0) / w as f64,
                    rng.range(0.5, 2.0) / h as f64,
                    rng.range(0.0, std::f64::consts::TAU),
                    rng.range(0.03, 0.08),
                )
            })
            .collect();
        let base = 0.2 + 0.12 * j as f64;
        for y in 0..h {
            for x in 0..w {
                let mut v = base;
                for &(fx, fy, ph, amp) in &waves {
                    v += amp * (std::f64::consts::TAU * (fx * x as f64 + fy * y as f64) + ph).sin();
                }
                s[[y, x, j]] = v.clamp(0.1, 0.6) as f32;
            }
        }
    }
    s
}

/// I_k = (1 − α_k) S + α_k C + noise (docs/math.md §1 model).
fn compose(
    s: &Array3<f32>,
    alpha: &[Array2<f32>],
    c: [f32; 3],
    noise: f64,
    rng: &mut Rng,
) -> Vec<Array3<f32>> {
    let (h, w, _) = s.dim();
    alpha
        .iter()
        .map(|a| {
            Array3::from_shape_fn((h, w, 3), |(y, x, j)| {
                let al = a[[y, x]];
                ((1.0 - al) * s[[y, x, j]] + al * c[j]) + (noise * rng.normal()) as f32
            })
        })
        .collect()
}

// ---------------------------------------------------------------------------------------
// Median

fn random_frames(k: usize, h: usize, w: usize, rng: &mut Rng) -> Vec<Array3<f32>> {
    (0..k)
        .map(|_| Array3::from_shape_fn((h, w, 3), |_| rng.uniform() as f32))
        .collect()
}

#[test]
fn median_matches_sorted_naive_median() {
    let mut rng = Rng(1);
    for k in [4, 5, 8, 9] {
        let frames = random_frames(k, 7, 5, &mut rng);
        let m = temporal_median(&frames);
        for y in 0..7 {
            for x in 0..5 {
                for j in 0..3 {
                    let mut v: Vec<f32> = frames.iter().map(|f| f[[y, x, j]]).collect();
                    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
                    let want = if k % 2 == 1 {
                        v[k / 2]
                    } else {
                        (v[k / 2 - 1] + v[k / 2]) / 2.0
                    };
                    assert_eq!(m[[y, x, j]], want, "k={k} ({x},{y},{j})");
                }
            }
        }
    }
}

#[test]
fn median_matches_numpy_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng(2);
    for k in [6usize, 7] {
        let (h, w) = (9, 11);
        let frames = random_frames(k, h, w, &mut rng);
        let input = dir.path().join(format!("frames{k}.f32"));
        let output = dir.path().join(format!("median{k}.f32"));
        write_f32(
            &input,
            frames
                .iter()
                .flat_map(|f| f.iter().copied().collect::<Vec<_>>()),
        );
        let script = "import numpy as np, sys\n\
            k,h,w=int(sys.argv[3]),int(sys.argv[4]),int(sys.argv[5])\n\
            a=np.fromfile(sys.argv[1],dtype='<f4').reshape(k,h,w,3)\n\
            m=np.median(a,axis=0).astype('<f4')\n\
            assert m.dtype==np.float32\n\
            m.tofile(sys.argv[2])\n";
        run_python(
            script,
            &[
                input.to_str().unwrap(),
                output.to_str().unwrap(),
                &k.to_string(),
                &h.to_string(),
                &w.to_string(),
            ],
        );
        let bytes = std::fs::read(&output).unwrap();
        let numpy: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let ours = temporal_median(&frames);
        assert_eq!(numpy.len(), ours.len());
        for (a, b) in ours.iter().zip(&numpy) {
            assert_eq!(a.to_bits(), b.to_bits(), "k={k}: {a} vs numpy {b}");
        }
    }
}

// ---------------------------------------------------------------------------------------
// Direction (docs/math.md §2)

// Real rain streaks are long; the spectral line of a streak L pixels long is about
// 1/(L·ρ) radians wide, so sub-half-degree accuracy needs L in the tens of pixels.
const DIR_W: usize = 256;
const DIR_H: usize = 192;

#[test]
fn direction_of_synthetic_streaks_within_half_degree() {
    let mut finder = DirectionFinder::new(DIR_W, DIR_H);
    for (n, &angle) in [-30.0, 0.0, 12.5, 45.0, 85.0].iter().enumerate() {
        let mut rng = Rng(100 + n as u64);
        let a = streak_field(DIR_W, DIR_H, angle, 120, 80.0, 1.5, &mut rng);
        let e = finder.estimate(&a);
        assert!(
            angle_diff(e.angle_deg, angle) <= 0.5,
            "true {angle}°, estimated {:.3}° (confidence {:.3})",
            e.angle_deg,
            e.confidence
        );
        assert!(e.confidence > 0.5, "{angle}°: confidence {}", e.confidence);
    }
}

#[test]
fn direction_of_noise_is_low_confidence_vertical() {
    let mut finder = DirectionFinder::new(DIR_W, DIR_H);
    for seed in 0..4 {
        let mut rng = Rng(200 + seed);
        let a = Array2::from_shape_fn((DIR_H, DIR_W), |_| rng.uniform() as f32);
        let e = finder.estimate(&a);
        assert!(e.confidence < 0.2, "noise confidence {}", e.confidence);
        assert_eq!(e.angle_deg, 0.0);
    }
    let flat = finder.estimate(&Array2::from_elem((DIR_H, DIR_W), 0.3));
    assert_eq!(flat, DirectionEstimate::VERTICAL);
    // A different size re-plans instead of failing.
    let e = finder.estimate(&Array2::zeros((33, 17)));
    assert_eq!(e.angle_deg, 0.0);
    assert_eq!(finder.size(), (17, 33));
}

/// docs/math.md §2 in NumPy, written independently: same definition of the salience (mean of
/// bilinear |F| along radial lines from 3 bins to Nyquist), dense 0.001° refinement.
const NUMPY_DIRECTION: &str = r#"
import numpy as np, sys
h, w = int(sys.argv[2]), int(sys.argv[3])
a = np.fromfile(sys.argv[1], dtype='<f4').reshape(h, w).astype(np.float64)
a = a - a.mean()
F = np.abs(np.fft.fft2(a * np.outer(np.hanning(h), np.hanning(w))))
rmin = 3.0 / min(w, h); dr = 1.0 / max(w, h)
n = int(np.floor((0.5 - rmin) / dr)) + 1
rho = rmin + np.arange(n) * dr
def sal(psi):
    p = np.deg2rad(np.atleast_1d(psi))[:, None]
    kx = rho[None, :] * np.cos(p) * w; ky = rho[None, :] * np.sin(p) * h
    x0 = np.floor(kx); y0 = np.floor(ky); fx = kx - x0; fy = ky - y0
    xi = x0.astype(int) % w; yi = y0.astype(int) % h; xj = (xi + 1) % w; yj = (yi + 1) % h
    v = (1 - fy) * ((1 - fx) * F[yi, xi] + fx * F[yi, xj]) + fy * ((1 - fx) * F[yj, xi] + fx * F[yj, xj])
    return v.mean(axis=1)
coarse = np.arange(360) * 0.5
b = coarse[np.argmax(sal(coarse))]
fine = b + np.linspace(-0.5, 0.5, 1001)
psi = fine[np.argmax(sal(fine))] % 180.0
print(psi - 180.0 if psi > 90.0 else psi)
"#;

#[test]
fn direction_matches_numpy_reference() {
    let dir = tempfile::tempdir().unwrap();
    let mut finder = DirectionFinder::new(DIR_W, DIR_H);
    for (n, &angle) in [-63.0, -30.0, 7.3, 45.0, 85.0].iter().enumerate() {
        let mut rng = Rng(300 + n as u64);
        let a = streak_field(DIR_W, DIR_H, angle, 100, 60.0, 2.0, &mut rng);
        let path = dir.path().join(format!("a{n}.f32"));
        write_f32(&path, a.iter().copied());
        let out = run_python(
            NUMPY_DIRECTION,
            &[
                path.to_str().unwrap(),
                &DIR_H.to_string(),
                &DIR_W.to_string(),
            ],
        );
        let numpy: f64 = out.trim().parse().unwrap();
        let ours = finder.estimate(&a).angle_deg;
        assert!(
            angle_diff(ours, numpy) <= 0.2,
            "true {angle}°: ours {ours:.3}°, numpy {numpy:.3}°"
        );
    }
}

#[test]
fn clip_direction_is_a_line_mean() {
    let e = |a: f64, c: f64| DirectionEstimate {
        angle_deg: a,
        confidence: c,
    };
    // Averaging 80° and −80° as lines gives 90°, not 0°.
    let m = clip_direction(&[e(80.0, 1.0), e(-80.0, 1.0)]);
    assert!(angle_diff(m.angle_deg, 90.0) < 1e-9);
    // Hand value: weights 3 and 1 at 0° and 60°: atan2(sin120·1, 3 + cos120·1)/2.
    let m = clip_direction(&[e(0.0, 0.75), e(60.0, 0.25)]);
    let want = 0.5
        * (0.25 * 120f64.to_radians().sin())
            .atan2(0.75 + 0.25 * 120f64.to_radians().cos())
            .to_degrees();
    assert!((m.angle_deg - want).abs() < 1e-9);
}

// ---------------------------------------------------------------------------------------
// α-step: box constraint and KKT conditions

/// q(α) for one frame written from docs/math.md §1 (data term + μ(D·∇α)² with bilinear taps +
/// ε α²), in f64, independently of the solver's code.
fn frame_energy(
    frame: &Array3<f32>,
    s: &Array3<f32>,
    c: [f32; 3],
    d: [f64; 2],
    alpha: &[f64],
    mu: f64,
    eps: f64,
) -> f64 {
    let (h, w, _) = frame.dim();
    let mut e = 0.0;
    for y in 0..h {
        for x in 0..w {
            let a = alpha[y * w + x];
            for j in 0..3 {
                let r = frame[[y, x, j]] as f64 - (1.0 - a) * s[[y, x, j]] as f64 - a * c[j] as f64;
                e += r * r;
            }
            e += eps * a * a;
        }
    }
    // α(p + D) by bilinear interpolation over the taps with non-zero weight.
    let (ax, ay) = (d[0].abs(), d[1].abs());
    let sx: isize = if d[0] < 0.0 { -1 } else { 1 };
    let sy: isize = if d[1] < 0.0 { -1 } else { 1 };
    let taps = [
        (0, 0, (1.0 - ax) * (1.0 - ay)),
        (sx, 0, ax * (1.0 - ay)),
        (0, sy, (1.0 - ax) * ay),
        (sx, sy, ax * ay),
    ];
    for y in 0..h as isize {
        for x in 0..w as isize {
            let mut interp = 0.0;
            let mut inside = true;
            for &(tx, ty, wt) in &taps {
                if wt.abs() <= 1e-12 {
                    continue;
                }
                let (u, v) = (x + tx, y + ty);
                if u < 0 || v < 0 || u >= w as isize || v >= h as isize {
                    inside = false;
                    break;
                }
                interp += wt * alpha[(v * w as isize + u) as usize];
            }
            if inside {
                let g = interp - alpha[(y * w as isize + x) as usize];
                e += mu * g * g;
            }
        }
    }
    e
}

fn kkt_case(angle: f64, seed: u64) {
    let (h, w) = (10usize, 12usize);
    let mut rng = Rng(seed);
    let s = smooth_background(w, h, &mut rng);
    let c = [0.8f32, 0.85, 0.9];
    // Some pixels brighter than C (α wants > 1), some at C's colour (a = 0), some darker
    // than S (α wants < 0).
    let mut frame = Array3::from_shape_fn((h, w, 3), |(y, x, j)| {
        let a = if (x + 2 * y) % 5 == 0 { 0.6 } else { 0.05 };
        (1.0 - a) * s[[y, x, j]] + a * c[j] + 0.02 * rng.normal() as f32
    });
    let mut s2 = s.clone();
    for y in 0..3 {
        for x in 0..4 {
            for j in 0..3 {
                s2[[y, x, j]] = c[j];
            }
        }
        for j in 0..3 {
            frame[[y, 10, j]] = 1.0;
            frame[[y + 5, 7, j]] = 0.0;
        }
    }
    let settings = SolveSettings::default();
    let d = rainbake::bake::direction::direction_vector(angle);
    let p = AlphaProblem::new(&frame, &s2, c, d, &settings);
    let mut alpha = p.pointwise();
    let (_, change) = p.solve_psor(&mut alpha, 100_000, 1e-9, 1.0);
    assert!(change <= 1e-7, "PSOR did not converge: {change}");
    assert!(alpha.iter().all(|v| (0.0..=1.0).contains(v)));
    // Gradient by central differences of the independent energy (exact for a quadratic
    // up to round-off).
    let a64: Vec<f64> = alpha.iter().map(|&v| v as f64).collect();
    let hstep = 1e-3;
    let (mut lower, mut upper, mut interior) = (0, 0, 0);
    for i in 0..a64.len() {
        let mut plus = a64.clone();
        plus[i] += hstep;
        let mut minus = a64.clone();
        minus[i] -= hstep;
        let g = (frame_energy(&frame, &s2, c, d, &plus, settings.mu, settings.epsilon)
            - frame_energy(&frame, &s2, c, d, &minus, settings.mu, settings.epsilon))
            / (2.0 * hstep);
        let tol = 1e-4;
        if a64[i] <= 0.0 {
            lower += 1;
            assert!(g >= -tol, "pixel {i} at 0 with gradient {g}");
        } else if a64[i] >= 1.0 {
            upper += 1;
            assert!(g <= tol, "pixel {i} at 1 with gradient {g}");
        } else {
            interior += 1;
            assert!(
                g.abs() <= tol,
                "interior pixel {i} (α={}) gradient {g}",
                a64[i]
            );
        }
    }
    assert!(
        lower > 0 && upper > 0 && interior > 0,
        "{lower} {upper} {interior}"
    );
    // argmin's L-BFGS on the same problem may not beat the projected solver.
    let lb = solve_alpha_lbfgs(&p, &p.pointwise(), 500, 1e4).unwrap();
    assert!(p.cost(&alpha) <= p.cost(&lb) + 1e-6 * p.cost(&lb).abs().max(1.0));
}

#[test]
fn alpha_step_satisfies_box_and_kkt() {
    kkt_case(0.0, 11);
    kkt_case(-37.0, 12);
    kkt_case(45.0, 13);
}

// ---------------------------------------------------------------------------------------
// S-step against a dense direct solve

#[test]
fn background_step_matches_dense_gaussian_elimination() {
    let (h, w, k) = (4usize, 5usize, 4usize);
    let mut rng = Rng(21);
    let frames = random_frames(k, h, w, &mut rng);
    let mut alpha: Vec<Array2<f32>> = (0..k)
        .map(|_| Array2::from_shape_fn((h, w), |_| rng.uniform() as f32))
        .collect();
    // One pixel rained on in every frame (w_i = 0) must take its value from neighbours.
    for a in alpha.iter_mut() {
        a[[1, 2]] = 1.0;
    }
    let colors = vec![[0.9f32, 0.8, 0.7]; k];
    let settings = SolveSettings {
        background_iterations: 10_000,
        background_tolerance: 1e-13,
        ..SolveSettings::default()
    };
    let mut s = Array3::<f32>::zeros((h, w, 3));
    background_step(&frames, &alpha, &colors, &mut s, &settings);
    let n = h * w;
    let lambda = settings.lambda;
    for j in 0..3 {
        // (diag(w) + λL) S_j = r_j built densely from docs/math.md §1 step 4.
        let mut m = vec![vec![0.0f64; n + 1]; n];
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let mut wi = 0.0;
                let mut ri = 0.0;
                for f in 0..k {
                    let a = alpha[f][[y, x]] as f64;
                    wi += (1.0 - a) * (1.0 - a);
                    ri += (1.0 - a) * (frames[f][[y, x, j]] as f64 - a * colors[f][j] as f64);
                }
                m[i][i] += wi;
                m[i][n] = ri;
                let mut link = |q: usize| {
                    m[i][i] += lambda;
                    m[i][q] -= lambda;
                };
                if x > 0 {
                    link(i - 1);
                }
                if x + 1 < w {
                    link(i + 1);
                }
                if y > 0 {
                    link(i - w);
                }
                if y + 1 < h {
                    link(i + w);
                }
            }
        }
        // Gaussian elimination with partial pivoting.
        for col in 0..n {
            let piv = (col..n)
                .max_by(|&a, &b| m[a][col].abs().partial_cmp(&m[b][col].abs()).unwrap())
                .unwrap();
            m.swap(col, piv);
            let pivot_row = m[col].clone();
            for (row, r) in m.iter_mut().enumerate() {
                if row != col {
                    let f = r[col] / pivot_row[col];
                    for (v, p) in r[col..].iter_mut().zip(&pivot_row[col..]) {
                        *v -= f * p;
                    }
                }
            }
        }
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let exact = m[i][n] / m[i][i];
                let got = s[[y, x, j]] as f64;
                assert!(
                    (got - exact).abs() <= 1e-5,
                    "({x},{y},{j}): {got} vs {exact}"
                );
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Energy never increases over α, S, C steps

fn random_clip(k: usize, seed: u64) -> (Vec<Array3<f32>>, Array3<f32>, [f32; 3]) {
    let (h, w) = (10usize, 12usize);
    let mut rng = Rng(seed);
    let s = Array3::from_shape_fn((h, w, 3), |_| rng.range(0.0, 0.7) as f32);
    let c = [
        rng.range(0.5, 1.0) as f32,
        rng.range(0.5, 1.0) as f32,
        rng.range(0.5, 1.0) as f32,
    ];
    let alpha: Vec<Array2<f32>> = (0..k)
        .map(|_| {
            Array2::from_shape_fn((h, w), |_| {
                if rng.uniform() < 0.2 {
                    rng.uniform() as f32
                } else {
                    0.0
                }
            })
        })
        .collect();
    let frames = compose(&s, &alpha, c, 0.02, &mut rng);
    (frames, s, c)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn energy_never_increases_over_alpha_background_color_steps(k in 4usize..=6, seed in 0u64..1_000_000) {
        let (frames, _, _) = random_clip(k, seed);
        let settings = SolveSettings::default();
        let scale: f64 = frames.iter().flat_map(|f| f.iter()).map(|&v| (v as f64).powi(2)).sum::<f64>() + 1.0;
        let tol = 1e-9 * scale;
        let mut s = temporal_median(&frames);
        let mut colors = vec![[0.9f32; 3]; k];
        let mut alpha = initial_alpha(&frames, &s, &colors, &settings);
        let mut dirs = vec![[0.0f64, 1.0]; k];
        let mut e = energy(&frames, &alpha, &s, colors[0], &dirs, &settings).total;
        for _ in 0..3 {
            alpha_step(&frames, &s, &colors, &dirs, &mut alpha, &settings);
            let e1 = energy(&frames, &alpha, &s, colors[0], &dirs, &settings).total;
            prop_assert!(e1 <= e + tol, "alpha step raised E: {} -> {}", e, e1);
            prop_assert!(alpha.iter().flat_map(|a| a.iter()).all(|v| (0.0..=1.0).contains(v)));
            // Direction step: redefines E; not checked.
            let mut f = DirectionFinder::new(12, 10);
            dirs = alpha.iter().map(|a| f.estimate(a).vector()).collect();
            let e2 = energy(&frames, &alpha, &s, colors[0], &dirs, &settings).total;
            background_step(&frames, &alpha, &colors, &mut s, &settings);
            let e3 = energy(&frames, &alpha, &s, colors[0], &dirs, &settings).total;
            prop_assert!(e3 <= e2 + tol, "background step raised E: {} -> {}", e2, e3);
            color_step(&frames, &alpha, &s, &mut colors, false, 1.0);
            let e4 = energy(&frames, &alpha, &s, colors[0], &dirs, &settings).total;
            prop_assert!(e4 <= e3 + tol, "color step raised E: {} -> {}", e3, e4);
            e = e4;
        }
    }

    #[test]
    fn solve_records_never_rise_except_at_direction_steps(k in 4usize..=5, seed in 0u64..1_000_000) {
        let (frames, _, _) = random_clip(k, seed);
        let sol = solve(&frames, &SolveSettings { max_iterations: 4, ..SolveSettings::default() }, &NoProgress).unwrap();
        for pair in sol.energy.windows(2) {
            // Steps that change the energy's definition: the direction step (D_k), the start
            // of debiasing (ν drops out) and the robust background (an L1 objective for S).
            if !matches!(pair[1].step.as_str(), "direction" | "debias" | "robust-background") {
                prop_assert!(pair[1].total <= pair[0].total, "{} raised E: {} -> {}", pair[1].step, pair[0].total, pair[1].total);
            }
            let t = &pair[1];
            prop_assert!((t.data + t.smooth_background + t.smooth_alpha + t.ridge + t.sparsity - t.total).abs() <= 1e-9 * t.total.max(1.0));
        }
    }
}

// ---------------------------------------------------------------------------------------
// Synthetic clip with known S, α, C

struct Synthetic {
    frames: Vec<Array3<f32>>,
    s: Array3<f32>,
    alpha: Vec<Array2<f32>>,
    c: [f32; 3],
}

fn synthetic(w: usize, h: usize, k: usize, angle: f64, streaks: usize, seed: u64) -> Synthetic {
    let mut rng = Rng(seed);
    let s = smooth_background(w, h, &mut rng);
    let alpha: Vec<Array2<f32>> = (0..k)
        .map(|_| streak_field(w, h, angle, streaks, 30.0, 2.0, &mut rng))
        .collect();
    let c = [0.85f32, 0.9, 0.95];
    let frames = compose(&s, &alpha, c, 0.02, &mut rng);
    Synthetic {
        frames,
        s,
        alpha,
        c,
    }
}

#[test]
fn solver_beats_median_on_synthetic_clip() {
    let syn = synthetic(64, 48, 8, 10.0, 25, 31);
    let sol = solve(&syn.frames, &SolveSettings::default(), &NoProgress).unwrap();
    let p_solve = psnr(&sol.background, &syn.s);
    let p_median = psnr(&sol.median, &syn.s);
    assert!(
        p_solve > p_median,
        "background PSNR {p_solve:.2} dB vs median {p_median:.2} dB"
    );
    // Per-pixel α from the median background and the true colour (docs/math.md §1 closed form,
    // μ = 0, clamped).
    let (h, w, _) = syn.s.dim();
    let baseline: Vec<Array2<f32>> = syn
        .frames
        .iter()
        .map(|f| {
            Array2::from_shape_fn((h, w), |(y, x)| {
                let (mut a, mut b) = (0.0f64, 0.0f64);
                for j in 0..3 {
                    let sm = sol.median[[y, x, j]] as f64;
                    let cs = syn.c[j] as f64 - sm;
                    a += cs * cs;
                    b += cs * (f[[y, x, j]] as f64 - sm);
                }
                (b / (a + 1e-6)).clamp(0.0, 1.0) as f32
            })
        })
        .collect();
    let r_solve = alpha_rmse(&sol.alpha, &syn.alpha);
    let r_base = alpha_rmse(&baseline, &syn.alpha);
    eprintln!(
        "synthetic: PSNR solve {p_solve:.2} dB, median {p_median:.2} dB; α RMSE solve {r_solve:.4}, median {r_base:.4}; ν {}; C {:?}; direction {:?}; {} iterations, converged {}",
        sol.sparsity_weight, sol.color, sol.direction, sol.iterations, sol.converged
    );
    assert!(
        r_solve < r_base,
        "α RMSE {r_solve:.4} vs median-based {r_base:.4}"
    );
    // Only α·(C − S) is observable; with the sparsity prior's shrinkage α and C trade scale
    // along a shallow valley, so the hue (unit colour vector) is held to 0.04 (this clip's
    // noise, σ = 0.02, is large, and C's bound at 1 clips the brightest channel) and the
    // magnitude to 15%.
    let norm = |v: &[f32; 3]| v.iter().map(|x| (x * x) as f64).sum::<f64>().sqrt();
    let (nc, nt) = (norm(&sol.color), norm(&syn.c));
    for j in 0..3 {
        assert!(
            (sol.color[j] as f64 / nc - syn.c[j] as f64 / nt).abs() < 0.04,
            "C {:?} vs {:?}",
            sol.color,
            syn.c
        );
    }
    assert!(
        (nc / nt - 1.0).abs() < 0.15,
        "C {:?} vs {:?}",
        sol.color,
        syn.c
    );
    assert!(
        angle_diff(sol.direction.angle_deg, 10.0) < 2.0,
        "{:?}",
        sol.direction
    );
}

#[test]
fn rain_colour_from_the_lines_is_held_and_finds_the_scale() {
    // Only α·(C − S) is observable pixel by pixel, but the lines from S through every rain
    // sample meet at C (docs/math.md §1, step 1), so the lines give C's scale as well as its
    // hue; the energy's C-steps, which trade scale against α, are then skipped. This clip's
    // noise (σ = 0.02) tilts the lines from the 8-frame median S⁰; refitted against the EM's
    // S, C is held to 3% of the truth in every channel.
    let syn = synthetic(64, 48, 8, 10.0, 25, 31);
    let sol = solve(&syn.frames, &SolveSettings::default(), &NoProgress).unwrap();
    let norm = |v: &[f32; 3]| v.iter().map(|x| (x * x) as f64).sum::<f64>().sqrt();
    let (nc, nt) = (norm(&sol.color), norm(&syn.c));
    eprintln!("lines: C {:?} against {:?}", sol.color, syn.c);
    for j in 0..3 {
        assert!(
            (sol.color[j] - syn.c[j]).abs() < 0.03,
            "C {:?} vs {:?}",
            sol.color,
            syn.c
        );
    }
    assert!(
        (nc / nt - 1.0).abs() < 0.03,
        "C {:?} vs {:?}",
        sol.color,
        syn.c
    );
    assert!(
        sol.energy
            .iter()
            .all(|r| !r.step.as_str().ends_with("color")),
        "a C-step ran: {:?}",
        sol.energy
            .iter()
            .map(|r| r.step.as_str())
            .collect::<Vec<_>>()
    );
    // The paper's way runs its C-steps.
    let energy = SolveSettings {
        color_fit: ColorFit::Energy,
        ..SolveSettings::default()
    };
    let sol = solve(&syn.frames, &energy, &NoProgress).unwrap();
    assert!(
        sol.energy
            .iter()
            .any(|r| r.step.as_str().ends_with("color"))
    );
}

// ---------------------------------------------------------------------------------------
// Hard cases

fn all_finite(sol: &rainbake::bake::solve::Solution) -> bool {
    sol.background.iter().all(|v| v.is_finite())
        && sol
            .alpha
            .iter()
            .flat_map(|a| a.iter())
            .all(|v| v.is_finite() && (0.0..=1.0).contains(v))
        && sol.color.iter().all(|v| v.is_finite())
        && sol.energy.iter().all(|e| e.total.is_finite())
}

#[test]
fn exactly_four_frames_solve_and_three_are_an_error() {
    let syn = synthetic(32, 24, 4, 0.0, 15, 41);
    let sol = solve(&syn.frames, &SolveSettings::default(), &NoProgress).unwrap();
    assert!(all_finite(&sol));
    assert_eq!(sol.alpha.len(), 4);
    let err = solve(&syn.frames[..3], &SolveSettings::default(), &NoProgress).unwrap_err();
    assert!(matches!(err, SolveError::TooFewFrames { count: 3 }));
    assert!(err.to_string().contains("more than three frames"), "{err}");
}

#[test]
fn bad_input_is_an_error_naming_the_frame() {
    let syn = synthetic(16, 12, 5, 0.0, 5, 42);
    let mut frames = syn.frames.clone();
    frames[3][[2, 5, 1]] = f32::NAN;
    match solve(&frames, &SolveSettings::default(), &NoProgress) {
        Err(SolveError::NonFinite {
            frame: 3,
            x: 5,
            y: 2,
            channel: 1,
            ..
        }) => {}
        other => panic!("{other:?}"),
    }
    let mut frames = syn.frames.clone();
    frames[2] = Array3::zeros((12, 15, 3));
    assert!(matches!(
        solve(&frames, &SolveSettings::default(), &NoProgress),
        Err(SolveError::SizeMismatch { frame: 2, .. })
    ));
    let bad = SolveSettings {
        alpha_relaxation: 2.5,
        ..SolveSettings::default()
    };
    assert!(matches!(
        solve(&syn.frames, &bad, &NoProgress),
        Err(SolveError::BadSetting {
            name: "alpha_relaxation",
            ..
        })
    ));
}

#[test]
fn no_rain_gives_near_zero_alpha_and_guarded_color() {
    let mut rng = Rng(51);
    let s = smooth_background(32, 24, &mut rng);
    let zero: Vec<Array2<f32>> = (0..6).map(|_| Array2::zeros((24, 32))).collect();
    let frames = compose(&s, &zero, [0.0; 3], 0.005, &mut rng);
    let notes = rainbake::progress::CollectNotes::default();
    let sol = solve(&frames, &SolveSettings::default(), &notes).unwrap();
    assert!(all_finite(&sol));
    let mean_alpha: f64 = sol
        .alpha
        .iter()
        .flat_map(|a| a.iter())
        .map(|&v| v as f64)
        .sum::<f64>()
        / (6 * 24 * 32) as f64;
    assert!(mean_alpha < 0.02, "mean α {mean_alpha}");
    assert!(psnr(&sol.background, &s) > 40.0);
    assert!(sol.direction.confidence < 0.2, "{:?}", sol.direction);
}

#[test]
fn background_of_rain_colour_keeps_alpha_finite() {
    let mut syn = synthetic(32, 24, 6, 0.0, 15, 61);
    // The left half of the background is exactly the rain colour: a_i = 0 there.
    for f in syn.frames.iter_mut() {
        for y in 0..24 {
            for x in 0..16 {
                for j in 0..3 {
                    f[[y, x, j]] = syn.c[j];
                }
            }
        }
    }
    let sol = solve(&syn.frames, &SolveSettings::default(), &NoProgress).unwrap();
    assert!(all_finite(&sol));
}

#[test]
fn pixel_rained_on_in_every_frame_is_explained_and_finite() {
    // A pixel at the rain colour in every frame is ambiguous under eq. 1 (α = 1 over any
    // S, or α = 0 over S = C); either way the solve must stay finite and explain it. The
    // w_i = 0 branch of the S-step itself is checked against the dense solve above.
    let mut syn = synthetic(32, 24, 6, 0.0, 10, 71);
    for (f, a) in syn.frames.iter_mut().zip(syn.alpha.iter_mut()) {
        for y in 10..14 {
            a[[y, 16]] = 1.0;
            for j in 0..3 {
                f[[y, 16, j]] = syn.c[j];
            }
        }
    }
    let sol = solve(&syn.frames, &SolveSettings::default(), &NoProgress).unwrap();
    assert!(all_finite(&sol));
    for (f, a) in syn.frames.iter().zip(&sol.alpha) {
        for y in 10..14 {
            let al = a[[y, 16]];
            for j in 0..3 {
                let model = (1.0 - al) * sol.background[[y, 16, j]] + al * sol.color[j];
                assert!(
                    (model - f[[y, 16, j]]).abs() < 0.1,
                    "({y}, {j}): {model} vs {}",
                    f[[y, 16, j]]
                );
            }
        }
    }
}

#[test]
fn saturated_and_black_frames_stay_finite() {
    for v in [1.0f32, 0.0] {
        let frames: Vec<Array3<f32>> = (0..5).map(|_| Array3::from_elem((16, 20, 3), v)).collect();
        let sol = solve(&frames, &SolveSettings::default(), &NoProgress).unwrap();
        assert!(all_finite(&sol));
        assert!(sol.background.iter().all(|&b| (b - v).abs() < 1e-5));
    }
}

#[test]
fn steep_rain_directions_are_recovered() {
    for (n, angle) in [45.0, 85.0].into_iter().enumerate() {
        let syn = synthetic(64, 48, 6, angle, 40, 81 + n as u64);
        let sol = solve(&syn.frames, &SolveSettings::default(), &NoProgress).unwrap();
        assert!(all_finite(&sol));
        assert!(
            angle_diff(sol.direction.angle_deg, angle) < 2.0,
            "{angle}°: {:?}",
            sol.direction
        );
    }
}

#[test]
fn per_frame_colour_option_solves() {
    let syn = synthetic(32, 24, 5, 0.0, 15, 91);
    let settings = SolveSettings {
        per_frame_color: true,
        ..SolveSettings::default()
    };
    let sol = solve(&syn.frames, &settings, &NoProgress).unwrap();
    assert!(all_finite(&sol));
    assert_eq!(sol.frame_colors.len(), 5);
    for c in &sol.frame_colors {
        for j in 0..3 {
            assert!((c[j] - syn.c[j]).abs() < 0.15, "{c:?}");
        }
    }
}

// ---------------------------------------------------------------------------------------
// Robust background (the L1 S-step)

#[test]
fn weighted_median_matches_hand_values() {
    use rainbake::bake::solve::weighted_median;
    // Equal weights: the middle value.
    assert_eq!(
        weighted_median(&mut [(10.0, 1.0), (1.0, 1.0), (2.0, 1.0)]),
        Some(2.0)
    );
    // A heavy weight wins: cumulative 3 of 5 is reached at 1.
    assert_eq!(
        weighted_median(&mut [(5.0, 1.0), (1.0, 3.0), (9.0, 1.0)]),
        Some(1.0)
    );
    // Even split: every value between the two middle ones minimises Σ w|S − x|; the
    // midpoint is numpy.median's answer for equal weights.
    assert_eq!(weighted_median(&mut [(4.0, 1.0), (3.0, 1.0)]), Some(3.5));
    assert_eq!(
        weighted_median(&mut [(8.0, 1.0), (1.0, 1.0), (2.0, 1.0), (4.0, 1.0)]),
        Some(3.0)
    );
    // Split exactly at half by unequal weights (1 + 1 of 4): between 2 and 6.
    assert_eq!(
        weighted_median(&mut [(6.0, 2.0), (1.0, 1.0), (2.0, 1.0)]),
        Some(4.0)
    );
    // A zero-weight sample between the two does not count as the next value.
    assert_eq!(
        weighted_median(&mut [(1.0, 1.0), (2.0, 0.0), (5.0, 1.0)]),
        Some(3.0)
    );
    assert_eq!(weighted_median(&mut []), None);
    assert_eq!(weighted_median(&mut [(1.0, 0.0)]), None);
}

#[test]
fn robust_background_is_exact_for_exact_alpha_and_ignores_an_outlier_frame() {
    use rainbake::bake::solve::robust_background;
    let syn = synthetic(40, 30, 7, 10.0, 12, 5);
    // Noise-free frames from the true S, α, C: every de-rained sample is S itself.
    let mut rng = Rng(9);
    let mut frames = compose(&syn.s, &syn.alpha, syn.c, 0.0, &mut rng);
    // One frame carries something the model does not know (a passing object) at a few
    // pixels: a median over 7 samples ignores one outlier, a mean would not.
    for x in 5..9 {
        for j in 0..3 {
            frames[3][[12, x, j]] = 0.0;
        }
    }
    let colors = vec![syn.c; frames.len()];
    let fallback = Array3::<f32>::zeros(syn.s.dim());
    let s = robust_background(&frames, &syn.alpha, &colors, &fallback);
    let mut worst = 0.0f32;
    for ((y, x, j), &v) in s.indexed_iter() {
        // Pixels where rain covered ≥ 0.9 in every frame would fall back; the streaks here
        // peak at 0.8, so every pixel has votes.
        worst = worst.max((v - syn.s[[y, x, j]]).abs());
    }
    assert!(worst < 1e-5, "largest error {worst}");
}

// ---------------------------------------------------------------------------------------
// The sparsity prior's noise models

/// A flat grey clip (S = 0.4) with normal noise σ = 0.01 per channel; with `dense`, every
/// pixel is rained on (α = 0.5, C = 0.9) in 12 of its 20 frames, at positions that differ
/// per pixel.
fn noise_clip(dense: bool) -> (Vec<Array3<f32>>, Array3<f32>) {
    let (h, w, k) = (24, 32, 20);
    let mut rng = Rng(11);
    let s = Array3::from_elem((h, w, 3), 0.4f32);
    let alpha: Vec<Array2<f32>> = (0..k)
        .map(|f| {
            Array2::from_shape_fn((h, w), |(y, x)| {
                let phase = (7 * y + 3 * x) % k;
                if dense && (f + phase) % k < 12 {
                    0.5
                } else {
                    0.0
                }
            })
        })
        .collect();
    let frames = compose(&s, &alpha, [0.9; 3], 0.01, &mut rng);
    let median = temporal_median(&frames);
    (frames, median)
}

#[test]
fn both_noise_models_read_normal_noise_as_its_sigma() {
    use rainbake::bake::solve::{NoiseModel, sparsity_weights};
    let (frames, median) = noise_clip(false);
    let c = [0.9f32; 3];
    // b = Σ_j (C_j − S_j) n_j has σ_b = σ·‖C − S‖ = 0.01·0.5·√3 (hand computation), and
    // ν = 2κσ_b; the clip-wide floor (a median of per-pixel estimates) holds ν_i at or
    // above the typical estimate, so the median ν_i is that estimate.
    let sigma_b = 0.01 * 0.5 * 3f64.sqrt();
    for model in [NoiseModel::Static, NoiseModel::SceneMotion] {
        let est = sparsity_weights(&frames, &median, c, 4.0, model);
        let mut w: Vec<f32> = est.weights.clone();
        w.sort_by(f32::total_cmp);
        let nu = w[w.len() / 2] as f64;
        // 20 samples per pixel: the estimates scatter by ~20% per pixel, their median by
        // far less; the median S⁰ sits within a few % of σ of the truth.
        assert!(
            (nu / (8.0 * sigma_b) - 1.0).abs() < 0.15,
            "{model:?}: median ν {nu} vs 2κσ_b {}",
            8.0 * sigma_b
        );
        assert_eq!(est.model, model);
    }
    let auto = sparsity_weights(&frames, &median, c, 4.0, NoiseModel::Auto);
    assert_eq!(auto.model, NoiseModel::SceneMotion);
    assert!(
        (0.7..1.5).contains(&auto.dense_ratio),
        "noise alone: ratio {}",
        auto.dense_ratio
    );
}

#[test]
fn auto_noise_model_takes_static_under_dense_rain() {
    use rainbake::bake::solve::{DENSE_RAIN_RATIO, NoiseModel, sparsity_weights};
    let (frames, median) = noise_clip(true);
    let est = sparsity_weights(&frames, &median, [0.9; 3], 4.0, NoiseModel::Auto);
    // 12 rained frames of 20: the median is a rained sample, and the samples below it
    // include rain (0.25 above S per channel), while the bottom gap is noise only.
    assert!(
        est.dense_ratio >= DENSE_RAIN_RATIO as f64,
        "dense rain: ratio {}",
        est.dense_ratio
    );
    assert_eq!(est.model, NoiseModel::Static);
    // And the static reading stays at the noise: ν within the cap of 3 floors of 2κσ_b.
    let sigma_b = 0.01 * 0.5 * 3f64.sqrt();
    let max = est.weights.iter().copied().fold(0.0f32, f32::max) as f64;
    assert!(max < 3.0 * 1.3 * 8.0 * sigma_b, "ν max {max}");
}

#[test]
fn adapted_kappa_follows_the_noise_model_and_the_ratio() {
    use rainbake::bake::solve::{NoiseModel, adapted_kappa};
    // docs/math.md §9, by hand: scene motion takes half; the static reading keeps κ up to
    // ρ = 2, then κ (2/ρ)² (ρ = 4: a quarter), never below an eighth.
    assert_eq!(adapted_kappa(4.0, NoiseModel::SceneMotion, 1.2), 2.0);
    assert_eq!(adapted_kappa(4.0, NoiseModel::Static, 1.5), 4.0);
    assert_eq!(adapted_kappa(4.0, NoiseModel::Static, 2.0), 4.0);
    assert!((adapted_kappa(4.0, NoiseModel::Static, 4.0) - 1.0).abs() < 1e-12);
    assert!((adapted_kappa(8.0, NoiseModel::Static, 2.5) - 8.0 * 0.64).abs() < 1e-12);
    assert_eq!(adapted_kappa(4.0, NoiseModel::Static, 100.0), 0.5);
    assert_eq!(adapted_kappa(4.0, NoiseModel::Static, f64::INFINITY), 0.5);
    assert_eq!(adapted_kappa(0.0, NoiseModel::Static, 9.0), 0.0);
}

#[test]
fn auto_noise_model_takes_static_on_a_short_clip() {
    use rainbake::bake::solve::{NoiseModel, SCENE_MOTION_MIN_FRAMES, sparsity_weights};
    // Noise alone reads as scene motion on 20 frames (the test above); on fewer than 16
    // the samples below the median are too few to tell noise from rain.
    let (frames, _) = noise_clip(false);
    let short = frames[..SCENE_MOTION_MIN_FRAMES - 1].to_vec();
    let median = temporal_median(&short);
    let est = sparsity_weights(&short, &median, [0.9; 3], 4.0, NoiseModel::Auto);
    assert_eq!(est.model, NoiseModel::Static);
    let full = sparsity_weights(
        &frames,
        &temporal_median(&frames),
        [0.9; 3],
        4.0,
        NoiseModel::Auto,
    );
    assert_eq!(full.model, NoiseModel::SceneMotion);
}

/// A flat grey clip (code 102 of 255) with normal noise of `sigma_codes` 8-bit codes,
/// rounded to whole codes as 8-bit footage stores it; 20 frames.
fn quantised_clip(sigma_codes: f64, seed: u64) -> (Vec<Array3<f32>>, Array3<f32>) {
    let mut rng = Rng(seed);
    let frames: Vec<Array3<f32>> = (0..20)
        .map(|_| {
            // One draw per pixel for all three channels (a grey sensor), so that the
            // channels' sum ties exactly when the code does.
            let grey =
                Array2::from_shape_fn((32, 40), |_| (102.0 + sigma_codes * rng.normal()).round());
            Array3::from_shape_fn((32, 40, 3), |(y, x, _)| (grey[[y, x]] / 255.0) as f32)
        })
        .collect();
    let median = temporal_median(&frames);
    (frames, median)
}

/// The share of pixels whose two samples `a` and `b` places up the sorted channel sums are
/// equal (the static reading's bottom gap is then 0: b is affine in the sum on a flat clip).
fn tied_share(frames: &[Array3<f32>], rank: usize) -> f64 {
    let (h, w, _) = frames[0].dim();
    let mut tied = 0;
    for y in 0..h {
        for x in 0..w {
            let mut v: Vec<f32> = frames
                .iter()
                .map(|f| f[[y, x, 0]] + f[[y, x, 1]] + f[[y, x, 2]])
                .collect();
            v.sort_by(f32::total_cmp);
            tied += usize::from(v[rank] == v[0]);
        }
    }
    tied as f64 / (h * w) as f64
}

#[test]
fn quantised_footage_keeps_a_static_noise_floor() {
    use rainbake::bake::solve::{NoiseModel, sparsity_weights};
    // σ = 0.25 codes: a sample leaves code 102 with probability 2Φ(−2) = 4.6%, so the
    // lowest and third-lowest of 20 samples (the gap at r = 20/8) tie at most pixels, and
    // the median gap is 0. The floor must not be: a 0 floor gave ν = 0, the paper's energy,
    // on 8-bit footage whatever κ asked.
    let (frames, median) = quantised_clip(0.25, 5);
    let tied = tied_share(&frames, 2);
    assert!(
        tied > 0.5 && tied < 0.75,
        "premise: {tied} of the pixels tie"
    );
    let est = sparsity_weights(&frames, &median, [0.9; 3], 4.0, NoiseModel::Static);
    // b = Σ_j (C − S) I_j moves by 3 (0.9 − 0.4)/255 per code of the grey value: the floor
    // is above 0 and below one code's evidence (the noise is a quarter code).
    let code = 1.5 / 255.0;
    assert!(
        est.floors[0] > 0.0 && (est.floors[0] as f64) < code,
        "floor {} (one code {code})",
        est.floors[0]
    );
    let mut w = est.weights.clone();
    w.sort_by(f32::total_cmp);
    assert!(w[w.len() / 2] > 0.0, "median ν {}", w[w.len() / 2]);
}

#[test]
fn quantised_noise_alone_still_reads_as_scene_motion() {
    use rainbake::bake::solve::{DENSE_RAIN_RATIO, NoiseModel, sparsity_weights};
    // σ = 0.6 codes: the darkest samples tie at about 80% of the pixels, so the clip-wide
    // gap floor is 0 and the spread over it infinite, which read as dense rain (static)
    // although there is no rain at all. Read over the pixels whose gap is above 0, both
    // estimates see the same noise and Auto takes scene motion.
    let (frames, median) = quantised_clip(0.6, 9);
    let tied = tied_share(&frames, 2);
    assert!(tied > 0.5, "premise: {tied} of the pixels tie");
    let est = sparsity_weights(&frames, &median, [0.9; 3], 4.0, NoiseModel::Auto);
    assert_eq!(
        est.model,
        NoiseModel::SceneMotion,
        "ratio {}",
        est.dense_ratio
    );
    // The clip-wide ratio itself still says "dense": only the decision reads around it.
    assert!(
        est.dense_ratio >= DENSE_RAIN_RATIO as f64,
        "ratio {}",
        est.dense_ratio
    );
}

#[test]
fn expected_normal_gap_matches_scipy_order_statistics() {
    use rainbake::bake::solve::{expected_normal_gap, inverse_normal_cdf};
    // Exact expected order statistics of k normal samples by quadrature in SciPy (an
    // independent computation): E[X_(i)] = ∫ x f_(i)(x) dx.
    let script = r#"
import numpy as np
from scipy import stats, integrate, special
out = []
for k, r in [(4, 1), (8, 1), (16, 2), (20, 2), (24, 3)]:
    def e(i):
        c = special.factorial(k) / (special.factorial(i - 1) * special.factorial(k - i))
        f = lambda x: x * c * stats.norm.cdf(x) ** (i - 1) * stats.norm.sf(x) ** (k - i) * stats.norm.pdf(x)
        return integrate.quad(f, -12, 12, epsabs=1e-12)[0]
    out.append(e(r + 1) - e(1))
out += [stats.norm.ppf(p) for p in (1e-6, 0.01, 0.3, 0.5, 0.9, 0.999)]
print(" ".join(repr(float(v)) for v in out))
"#;
    let vals: Vec<f64> = run_python(script, &[])
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    for (n, (k, r)) in [(4, 1), (8, 1), (16, 2), (20, 2), (24, 3)]
        .iter()
        .enumerate()
    {
        let g = expected_normal_gap(*k, *r);
        // Blom's approximation is good to a few per cent (its documented accuracy).
        assert!(
            (g / vals[n] - 1.0).abs() < 0.03,
            "k {k} r {r}: {g} vs {}",
            vals[n]
        );
    }
    for (p, want) in [1e-6, 0.01, 0.3, 0.5, 0.9, 0.999].iter().zip(&vals[5..]) {
        let got = inverse_normal_cdf(*p);
        assert!(
            (got - want).abs() <= 1e-8 * want.abs().max(1.0),
            "Φ⁻¹({p}) {got} vs {want}"
        );
    }
}

// ---------------------------------------------------------------------------------------
// The α solvers behind one seam: PSOR (default) and argmin's L-BFGS

/// A frame whose α problem has pixels beyond C (α wants > 1), below S (α wants < 0) and in
/// between, over a background that stays well away from the rain colour, so that
/// a_i + ε ≥ m > 0 and the minimiser is unique.
fn box_problem(seed: u64) -> (Array3<f32>, Array3<f32>, [f32; 3]) {
    let (h, w) = (10usize, 12usize);
    let mut rng = Rng(seed);
    let s = smooth_background(w, h, &mut rng);
    let c = [0.95f32, 0.95, 0.95];
    let frame = Array3::from_shape_fn((h, w, 3), |(y, x, j)| {
        let a = match (x + 3 * y) % 7 {
            0 => 1.4,
            1 => -0.4,
            2 | 3 => 0.5,
            _ => 0.05,
        };
        (1.0 - a) * s[[y, x, j]] + a * c[j] + 0.01 * rng.normal() as f32
    });
    (frame, s, c)
}

fn l2(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| ((p - q) as f64).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn lbfgs_reaches_the_psor_minimiser_within_its_penalty_bound() {
    for (angle, seed) in [(0.0, 3u64), (-30.0, 4), (50.0, 5)] {
        let (frame, s, c) = box_problem(seed);
        let d = rainbake::bake::direction::direction_vector(angle);
        let settings = SolveSettings::default();
        let p = AlphaProblem::new(&frame, &s, c, d, &settings);
        // α*: PSOR run to convergence (held to the KKT conditions by the test above).
        let mut star = p.pointwise();
        let (_, change) = p.solve_psor(&mut star, 100_000, 1e-10, 1.0);
        assert!(change <= 1e-9, "PSOR did not converge: {change}");
        // ν* = −∇q(α*), by central differences of the independent frame energy: the
        // multipliers of the active bounds (≈ 0 at interior pixels).
        let a64: Vec<f64> = star.iter().map(|&v| v as f64).collect();
        let (mut nu2, mut lower, mut upper, mut interior) = (0.0f64, 0, 0, 0);
        for i in 0..a64.len() {
            let (mut plus, mut minus) = (a64.clone(), a64.clone());
            plus[i] += 1e-3;
            minus[i] -= 1e-3;
            let g = (frame_energy(&frame, &s, c, d, &plus, settings.mu, settings.epsilon)
                - frame_energy(&frame, &s, c, d, &minus, settings.mu, settings.epsilon))
                / 2e-3;
            if a64[i] <= 0.0 {
                lower += 1;
            } else if a64[i] >= 1.0 {
                upper += 1;
            } else {
                interior += 1;
            }
            nu2 += g * g;
        }
        assert!(
            lower > 0 && upper > 0 && interior > 0,
            "{lower} {upper} {interior}"
        );
        // m = min_i (a_i + ε), a_i = Σ_j (C_j − S_ij)²: q's Hessian is at least 2m·I.
        let m = s
            .outer_iter()
            .flat_map(|row| {
                row.outer_iter()
                    .map(|px| (0..3).map(|j| ((c[j] - px[j]) as f64).powi(2)).sum::<f64>())
                    .collect::<Vec<_>>()
            })
            .fold(f64::INFINITY, f64::min)
            + settings.epsilon;
        // The penalised minimiser α_ρ of q + ρ·dist(α, box)² satisfies
        // 2m‖α_ρ − α*‖² ≤ max_v (v·ν* − 2ρ‖v‖²) = ‖ν*‖²/(8ρ), so
        // ‖α_ρ − α*‖ ≤ ‖ν*‖ / (4√(ρm)); clamping onto the box only moves it closer.
        let rho = 1e4;
        let bound = nu2.sqrt() / (4.0 * (rho * m).sqrt());
        let start = p.pointwise();
        assert!(
            bound < 0.1 * l2(&start, &star),
            "bound {bound} too loose to test anything"
        );
        let mut a = start.clone();
        let work = Lbfgs {
            iterations: 2000,
            penalty: rho,
        }
        .solve(&p, &mut a);
        let dist = l2(&a, &star);
        assert!(
            dist <= 1.05 * bound + 1e-5,
            "{angle}°: ‖α_L-BFGS − α*‖ = {dist:.3e} over the bound {bound:.3e} ({} iterations)",
            work.iterations
        );
        assert!(a.iter().all(|v| (0.0..=1.0).contains(v)));
        assert!(p.cost(&a) <= p.cost(&start));
    }
}

#[test]
fn lbfgs_keeps_held_pixels_at_zero() {
    let (frame, s, c) = box_problem(8);
    let mut p = AlphaProblem::new(&frame, &s, c, [0.0, 1.0], &SolveSettings::default());
    let mut a = p.pointwise();
    let support: Vec<bool> = a.iter().map(|&v| v > 0.3).collect();
    for (v, &on) in a.iter_mut().zip(&support) {
        if !on {
            *v = 0.0;
        }
    }
    p.restrict_to(&support);
    let before = p.cost(&a);
    let work = Lbfgs::DEFAULT.solve(&p, &mut a);
    assert!(work.iterations > 0, "{work:?}");
    assert!(p.cost(&a) < before, "{} vs {before}", p.cost(&a));
    for (v, &on) in a.iter().zip(&support) {
        assert!(on || *v == 0.0, "held pixel moved to {v}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    #[test]
    fn lbfgs_alpha_steps_never_raise_energy(k in 4usize..=5, seed in 0u64..1_000_000) {
        let (frames, _, _) = random_clip(k, seed);
        let settings = SolveSettings { alpha_solver: AlphaMethod::LBFGS, ..SolveSettings::default() };
        let scale: f64 = frames.iter().flat_map(|f| f.iter()).map(|&v| (v as f64).powi(2)).sum::<f64>() + 1.0;
        let tol = 1e-9 * scale;
        let s = temporal_median(&frames);
        let colors = vec![[0.9f32; 3]; k];
        let mut alpha = initial_alpha(&frames, &s, &colors, &settings);
        let dirs = vec![rainbake::bake::direction::direction_vector(20.0); k];
        let e0 = energy(&frames, &alpha, &s, colors[0], &dirs, &settings).total;
        let mut e = e0;
        for _ in 0..3 {
            alpha_step(&frames, &s, &colors, &dirs, &mut alpha, &settings);
            let e1 = energy(&frames, &alpha, &s, colors[0], &dirs, &settings).total;
            prop_assert!(e1 <= e + tol, "L-BFGS α-step raised E: {} -> {}", e, e1);
            prop_assert!(alpha.iter().flat_map(|a| a.iter()).all(|v| (0.0..=1.0).contains(v)));
            e = e1;
        }
        // α⁰ ignores μ, so there is something to gain.
        prop_assert!(e < e0 - tol, "three α-steps gained nothing: {} -> {}", e0, e);
    }
}

#[test]
fn lbfgs_solve_records_never_rise_and_beat_the_median() {
    let syn = synthetic(32, 24, 5, 10.0, 15, 17);
    let settings = SolveSettings {
        alpha_solver: AlphaMethod::LBFGS,
        ..SolveSettings::default()
    };
    let sol = solve(&syn.frames, &settings, &NoProgress).unwrap();
    assert!(all_finite(&sol));
    for pair in sol.energy.windows(2) {
        if !matches!(
            pair[1].step.as_str(),
            "direction" | "debias" | "robust-background"
        ) {
            assert!(pair[1].total <= pair[0].total, "{}: {pair:?}", pair[1].step);
        }
    }
    let (p_solve, p_median) = (psnr(&sol.background, &syn.s), psnr(&sol.median, &syn.s));
    assert!(
        p_solve > p_median,
        "{p_solve:.2} dB vs median {p_median:.2} dB"
    );
}

// ---------------------------------------------------------------------------------------
// One default for the library and the CLI

#[test]
fn cli_default_extract_records_the_library_default_settings() {
    use rainbake::bake::ExtractSettings;
    use std::ffi::OsString;
    assert_eq!(SolveSettings::default().noise, NoiseModel::Auto);
    let dir = tempfile::tempdir().unwrap();
    let clip = dir.path().join("clip");
    std::fs::create_dir(&clip).unwrap();
    let mut rng = Rng(5);
    for k in 0..4u32 {
        let img = image::RgbImage::from_fn(32, 24, |x, y| {
            if (x + 2 * k) % 9 == 0 && y > 3 {
                image::Rgb([230, 235, 240])
            } else {
                let v = (60.0 + 30.0 * rng.uniform()) as u8;
                image::Rgb([v, v + 10, v + 20])
            }
        });
        img.save(clip.join(format!("frame_{k}.png"))).unwrap();
    }
    // The manifest records the settings the extract ran with; a default CLI run must have
    // run with the library's default, and a flag must change only what it names.
    let check = |extra: &[&str], solver: AlphaMethod| {
        let pack = dir.path().join(format!("{solver}.rainpack"));
        let mut args: Vec<OsString> = vec![
            "extract".into(),
            clip.clone().into(),
            "-o".into(),
            pack.clone().into(),
            "-q".into(),
        ];
        args.extend(extra.iter().map(OsString::from));
        let refs: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
        let (code, _, err) = common::rainbake(&refs);
        assert_eq!(code, 0, "{err}");
        let manifest: serde_json::Value =
            serde_json::from_slice(&std::fs::read(pack.join("manifest.json")).unwrap()).unwrap();
        let want = ExtractSettings {
            solve: SolveSettings {
                alpha_solver: solver,
                ..SolveSettings::default()
            },
            ..ExtractSettings::default()
        };
        // The way the manifest was written (a value, then text) and read, so both sides
        // meet the same f32 widening and the same float parser.
        let want = serde_json::to_value(&want).unwrap().to_string();
        let want: serde_json::Value = serde_json::from_str(&want).unwrap();
        assert_eq!(manifest["settings"], want);
    };
    check(&[], AlphaMethod::Psor);
    check(&["--alpha-solver", "lbfgs"], AlphaMethod::LBFGS);
}

/// The data term the S-step reports is the residuals' sum at the S it leaves, summed
/// here directly sample by sample (I − (1 − α)S − αC, in f64 from the stored f32
/// values), on frames of several sizes, with a colour per frame and a CG stopped early.
#[test]
fn s_step_reports_the_data_term_it_leaves() {
    let val = |seed: usize, i: usize| ((i * 7919 + seed * 104_729) % 1000) as f32 / 999.0;
    for (w, h, iterations) in [(9usize, 7usize, 50u32), (16, 3, 1), (1, 5, 2), (40, 30, 3)] {
        let k = 5;
        let frames: Vec<Array3<f32>> = (0..k)
            .map(|f| Array3::from_shape_fn((h, w, 3), |(y, x, c)| val(f + 1, (y * w + x) * 3 + c)))
            .collect();
        let alpha: Vec<Array2<f32>> = (0..k)
            .map(|f| Array2::from_shape_fn((h, w), |(y, x)| 0.8 * val(f + 20, y * w + x)))
            .collect();
        let colors: Vec<[f32; 3]> = (0..k).map(|f| [0.7 + 0.02 * f as f32, 0.8, 0.9]).collect();
        let mut s = Array3::from_shape_fn((h, w, 3), |(y, x, c)| val(40, (y * w + x) * 3 + c));
        let system = rainbake::bake::solve::BackgroundSystem {
            lambda: 0.05,
            max_iterations: iterations,
            tolerance: 1e-12,
        };
        let stats =
            rainbake::bake::solve::background_step_with(&frames, &alpha, &colors, &mut s, &system);
        let mut direct = 0.0f64;
        for f in 0..k {
            for ((y, x, j), &v) in frames[f].indexed_iter() {
                let a = alpha[f][[y, x]] as f64;
                let r = v as f64 - (1.0 - a) * s[[y, x, j]] as f64 - a * colors[f][j] as f64;
                direct += r * r;
            }
        }
        assert!(direct > 0.0);
        let rel = (stats.data - direct).abs() / direct;
        assert!(
            rel < 1e-11,
            "{w}×{h}: {} against {direct} ({rel:e})",
            stats.data
        );
    }
}

/// The last record of a solve is E of the state it returns, evaluated here afresh from the
/// frames (every term summed directly): the records after α- and S-steps take the data
/// term from the S-step's sums, formed once at the α-step and carried to the S-step, so
/// sums handed to the S-step from another α show up here (an undone step's or a trial's
/// are not exercised: this solve takes neither). Debiasing on (its energy has ν = 0) for
/// two rounds, too few for an extrapolated trial (whose E is summed directly), and the
/// robust background off, so that the last record is a debiasing S-step's, from its sums;
/// few EM rounds, so that α still moves in every step.
#[test]
fn the_last_record_is_e_of_the_state_the_solve_returns() {
    for (w, h, k, seed) in [(64usize, 48usize, 8usize, 31u64), (40, 33, 6, 7)] {
        let syn = synthetic(w, h, k, 12.0, 20, seed);
        let settings = SolveSettings {
            robust_background: false,
            max_iterations: 2,
            debias_iterations: 2,
            ..SolveSettings::default()
        };
        let sol = solve(&syn.frames, &settings, &NoProgress).unwrap();
        let last = sol.energy.last().expect("records");
        assert!(
            last.step.as_str() == "debias-background",
            "{w}×{h}: the solve ended at {}",
            last.step.as_str()
        );
        let dirs: Vec<[f64; 2]> = sol
            .used_angles_deg
            .iter()
            .map(|&a| rainbake::bake::direction::direction_vector(a))
            .collect();
        let plain = SolveSettings {
            sparsity_weight: Some(0.0),
            ..settings.clone()
        };
        let direct = rainbake::bake::solve::energy_with_frame_colors(
            &syn.frames,
            &sol.alpha,
            &sol.background,
            &sol.frame_colors,
            &dirs,
            &plain,
        );
        let rel = (last.total - direct.total).abs() / direct.total;
        assert!(
            rel < 1e-9,
            "{w}×{h}: recorded {} against {} afresh ({rel:e})",
            last.total,
            direct.total
        );
        let rel_data = (last.data - direct.data).abs() / direct.data;
        assert!(rel_data < 1e-9, "{w}×{h}: data term {rel_data:e} apart");
    }
}
