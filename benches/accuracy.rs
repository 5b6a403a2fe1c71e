//! What accuracy costs in time: every accuracy knob of the solver and of the light
//! bake, each point measured (error and seconds), one plot per knob in docs/accuracy/, and
//! docs/accuracy.md written from the numbers of this run.
//!
//! `cargo bench --bench accuracy` regenerates everything (about 3–5 minutes on the 2-core
//! development box). `RAINBAKE_ACCURACY_RUNS=n` sets the timing repeats (default 3; the
//! median is reported), `RAINBAKE_ACCURACY_QUICK=1` runs one repeat and fewer solver
//! points (for checking the script, not for the doc). A filter argument runs only the
//! knobs it names (`cargo bench --bench accuracy -- 7`); with `RAINBAKE_ACCURACY_MERGE=1`
//! their sections replace the same-numbered ones in docs/accuracy.md (added if missing),
//! the rest left as measured.

use ndarray::{Array2, Array3};
use plotters::prelude::*;
use rainbake::bake::direction::direction_vector;
use rainbake::bake::solve::{
    AlphaMethod, AlphaProblem, Lbfgs, Solution, SolveSettings, StepName, solve, solve_alpha_lbfgs,
};
use rainbake::bake::transfer::{bake_light, bake_table};
use rainbake::imageio::{self, DecodeLimits, Encoding};
use rainbake::light::envmap::{project_equirect, rain_color_exact};
use rainbake::light::optics::{TOTAL_ORDERS, power_sum, zonal_coefficients};
use rainbake::light::sh::{sh_count, transfer_vector};
use rainbake::light::{OpticsSettings, WATER_IOR, ZonalWindow};
use rainbake::progress::NoProgress;
use rainbake::runtime::lighting::{Lighting, Prt};
use serde_json::{Value, json};
use std::f64::consts::PI;
use std::fmt::Write as _;
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Instant;

// ---------------------------------------------------------------- harness pieces

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn runs() -> usize {
    if quick() {
        return 1;
    }
    std::env::var("RAINBAKE_ACCURACY_RUNS")
        .ok()
        .and_then(|s| s.parse().ok())
        .filter(|&n: &usize| n >= 1)
        .unwrap_or(3)
}

/// Repeats of a whole solve (seconds each): `RAINBAKE_ACCURACY_SOLVE_RUNS`, else [`runs`].
fn solve_runs() -> usize {
    if quick() {
        return 1;
    }
    std::env::var("RAINBAKE_ACCURACY_SOLVE_RUNS")
        .ok()
        .and_then(|s| s.parse().ok())
        .filter(|&n: &usize| n >= 1)
        .unwrap_or_else(runs)
}

fn quick() -> bool {
    std::env::var("RAINBAKE_ACCURACY_QUICK").is_ok_and(|v| v == "1")
}

/// Median wall time of `n` runs of `f`, and the last run's result.
fn timed<T>(n: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut times = Vec::with_capacity(n);
    let mut last = None;
    for _ in 0..n.max(1) {
        let t0 = Instant::now();
        let r = black_box(f());
        times.push(t0.elapsed().as_secs_f64());
        last = Some(r);
    }
    times.sort_by(|a, b| a.total_cmp(b));
    let m = times.len() / 2;
    let median = if times.len() % 2 == 1 {
        times[m]
    } else {
        0.5 * (times[m - 1] + times[m])
    };
    (median, last.expect("at least one run"))
}

/// SplitMix64: reproducible directions.
struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform on the sphere (Archimedes: z uniform, azimuth uniform).
    fn direction(&mut self) -> [f64; 3] {
        let z = 2.0 * self.uniform() - 1.0;
        let phi = 2.0 * PI * self.uniform();
        let r = (1.0 - z * z).max(0.0).sqrt();
        [r * phi.cos(), r * phi.sin(), z]
    }
}

fn norm3(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

fn fmt_sig(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        format!("{v:.2e}")
    } else if a >= 100.0 {
        format!("{v:.1}")
    } else if a >= 1.0 {
        format!("{v:.3}")
    } else {
        format!("{v:.4}")
    }
}

fn fmt_ms(s: f64) -> String {
    fmt_sig(s * 1e3)
}

/// One knob's section of the doc.
struct Section {
    title: String,
    intro: String,
    header: Vec<String>,
    rows: Vec<Vec<String>>,
    plots: Vec<String>,
    why: String,
}

fn md_table(header: &[String], rows: &[Vec<String>]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "| {} |", header.join(" | "));
    let _ = writeln!(s, "|{}", header.iter().map(|_| "---|").collect::<String>());
    for r in rows {
        let _ = writeln!(s, "| {} |", r.join(" | "));
    }
    s
}

// ---------------------------------------------------------------- plotting

struct Series {
    label: String,
    color: RGBColor,
    points: Vec<(f64, f64)>,
    /// Text drawn next to each point (the knob's value).
    point_labels: Vec<String>,
}

struct Plot<'a> {
    path: &'a Path,
    title: String,
    xlabel: String,
    ylabel: String,
    logx: bool,
    logy: bool,
    series: Vec<Series>,
    /// (series index, point index, label) of the default setting.
    default: Option<(usize, usize, String)>,
}

const PALETTE: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
];
const DEFAULT_COLOR: RGBColor = RGBColor(214, 39, 40);

/// Draws ASCII text with the 8×8 font, clipped to the buffer (no font file needed).
fn blit_text(buf: &mut [u8], w: u32, h: u32, x0: i32, y0: i32, text: &str, rgb: [u8; 3]) {
    use font8x8::UnicodeFonts;
    for (i, ch) in text.chars().enumerate() {
        let Some(glyph) = font8x8::BASIC_FONTS.get(ch) else {
            continue;
        };
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) != 0 {
                    let x = x0 + 8 * i as i32 + col;
                    let y = y0 + row as i32;
                    if x >= 0 && y >= 0 && (x as u32) < w && (y as u32) < h {
                        let o = ((y as u32 * w + x as u32) * 3) as usize;
                        buf[o..o + 3].copy_from_slice(&rgb);
                    }
                }
            }
        }
    }
}

fn axis_range(vals: &[f64], log: bool) -> (f64, f64) {
    let lo = vals.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    if log {
        let (mut a, mut b) = (lo.floor(), hi.ceil());
        if b - a < 1.0 {
            a -= 0.5;
            b += 0.5;
        }
        (a, b)
    } else {
        let span = (hi - lo).max(1e-12 * hi.abs().max(1.0));
        (lo - 0.08 * span, hi + 0.08 * span)
    }
}

fn ticks(lo: f64, hi: f64, log: bool) -> Vec<(f64, String)> {
    if log {
        let step = ((hi - lo) / 8.0).ceil().max(1.0) as i32;
        (lo.ceil() as i32..=hi.floor() as i32)
            .step_by(step as usize)
            .map(|e| (e as f64, format!("1e{e}")))
            .collect()
    } else {
        // A 1-2-5 step giving about five ticks.
        let raw = (hi - lo) / 5.0;
        let mag = 10f64.powf(raw.log10().floor());
        let step = [1.0, 2.0, 5.0, 10.0]
            .iter()
            .map(|m| m * mag)
            .find(|s| *s >= raw)
            .unwrap_or(10.0 * mag);
        let first = (lo / step).ceil() as i64;
        let last = (hi / step).floor() as i64;
        (first..=last)
            .map(|i| {
                let v = i as f64 * step;
                (v, fmt_sig(v))
            })
            .collect()
    }
}

fn draw_plot(p: &Plot) -> Result<(), String> {
    const W: u32 = 900;
    const H: u32 = 560;
    let (ml, mr, mt, mb) = (88i32, 24i32, 40i32, 48i32);
    let tx = |v: f64, log: bool| if log { v.max(1e-300).log10() } else { v };
    let xs: Vec<f64> = p
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|q| tx(q.0, p.logx)))
        .collect();
    let ys: Vec<f64> = p
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|q| tx(q.1, p.logy)))
        .collect();
    let (x0, x1) = axis_range(&xs, p.logx);
    let (y0, y1) = axis_range(&ys, p.logy);
    let mut buf = vec![255u8; (W * H * 3) as usize];
    let mut texts: Vec<(i32, i32, String, [u8; 3])> = Vec::new();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (W, H)).into_drawing_area();
        let e = |e: &dyn std::fmt::Display| e.to_string();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let mut chart = ChartBuilder::on(&root)
            .margin_left(ml as u32)
            .margin_right(mr as u32)
            .margin_top(mt as u32)
            .margin_bottom(mb as u32)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|x| e(&x))?;
        let grid = RGBColor(225, 225, 225);
        for (v, label) in ticks(x0, x1, p.logx) {
            chart
                .draw_series(LineSeries::new([(v, y0), (v, y1)], grid))
                .map_err(|x| e(&x))?;
            let (px, py) = chart.backend_coord(&(v, y0));
            texts.push((px - 4 * label.len() as i32, py + 8, label, [0, 0, 0]));
        }
        for (v, label) in ticks(y0, y1, p.logy) {
            chart
                .draw_series(LineSeries::new([(x0, v), (x1, v)], grid))
                .map_err(|x| e(&x))?;
            let (px, py) = chart.backend_coord(&(x0, v));
            texts.push((px - 8 * label.len() as i32 - 8, py - 4, label, [0, 0, 0]));
        }
        for s in &p.series {
            let pts: Vec<(f64, f64)> = s
                .points
                .iter()
                .map(|q| (tx(q.0, p.logx), tx(q.1, p.logy)))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), s.color.stroke_width(2)))
                .map_err(|x| e(&x))?;
            chart
                .draw_series(pts.iter().map(|&q| Circle::new(q, 4, s.color.filled())))
                .map_err(|x| e(&x))?;
            for (q, l) in pts.iter().zip(&s.point_labels) {
                let (px, py) = chart.backend_coord(q);
                texts.push((px + 7, py - 12, l.clone(), [80, 80, 80]));
            }
        }
        if let Some((si, pi, label)) = &p.default {
            let q = p.series[*si].points[*pi];
            let q = (tx(q.0, p.logx), tx(q.1, p.logy));
            chart
                .draw_series([Circle::new(q, 10, DEFAULT_COLOR.stroke_width(3))])
                .map_err(|x| e(&x))?;
            let (px, py) = chart.backend_coord(&q);
            let lx = if px > (W as i32) * 2 / 3 {
                px - 14 - 8 * label.len() as i32
            } else {
                px + 14
            };
            texts.push((lx, py + 14, label.clone(), [214, 39, 40]));
        }
        chart
            .draw_series(LineSeries::new(
                [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)],
                BLACK,
            ))
            .map_err(|x| e(&x))?;
        // Legend swatches, top right.
        if p.series.len() > 1 {
            for (i, s) in p.series.iter().enumerate() {
                let y = mt + 12 + 14 * i as i32;
                let x = W as i32 - mr - 12 - 8 * s.label.len() as i32 - 28;
                root.draw(&PathElement::new(
                    [(x, y + 4), (x + 20, y + 4)],
                    s.color.stroke_width(3),
                ))
                .map_err(|x| e(&x))?;
                texts.push((x + 26, y, s.label.clone(), [0, 0, 0]));
            }
        }
        root.present().map_err(|x| e(&x))?;
    }
    for (x, y, t, c) in &texts {
        blit_text(&mut buf, W, H, *x, *y, t, *c);
    }
    blit_text(&mut buf, W, H, ml, 14, &p.title, [0, 0, 0]);
    let xl = format!("{}{}", p.xlabel, if p.logx { " (log)" } else { "" });
    blit_text(
        &mut buf,
        W,
        H,
        (W as i32) / 2 - 4 * xl.len() as i32,
        H as i32 - 16,
        &xl,
        [0, 0, 0],
    );
    let yl = format!("{}{}", p.ylabel, if p.logy { " (log)" } else { "" });
    blit_text(&mut buf, W, H, 4, mt - 14, &yl, [0, 0, 0]);
    let img = image::RgbImage::from_raw(W, H, buf).ok_or("buffer size")?;
    img.save(p.path).map_err(|e| e.to_string())
}

// ---------------------------------------------------------------- the sample clip

struct Truth {
    frames: Vec<Array3<f32>>,
    background: Array3<f32>,
    alpha: Vec<Array2<f32>>,
    color: [f32; 3],
    direction_deg: f64,
}

fn load_truth() -> Truth {
    load_truth_of("sample-clip")
}

/// `data/<name>` and its ground truth `data/truth/<name>`.
fn load_truth_of(name: &str) -> Truth {
    let clip = rainbake::clip::load(
        &repo().join("data").join(name),
        &Default::default(),
        &NoProgress,
    )
    .expect("sample clip");
    let dir = repo().join("data/truth").join(name);
    let json: Value =
        serde_json::from_slice(&std::fs::read(dir.join("truth.json")).expect("truth.json"))
            .expect("truth.json parses");
    let c = &json["rain_color"];
    let alpha = (1..=clip.len())
        .map(|k| {
            imageio::read_gray(
                &dir.join(format!("alpha_{k:04}.png")),
                DecodeLimits::default(),
            )
            .expect("truth alpha")
        })
        .collect();
    Truth {
        background: imageio::read_rgb(
            &dir.join("background.png"),
            Encoding::Linear,
            DecodeLimits::default(),
        )
        .expect("truth background"),
        frames: clip.frames,
        alpha,
        color: [0, 1, 2].map(|j| c[j].as_f64().expect("rain_color") as f32),
        direction_deg: json["direction_deg"].as_f64().expect("direction_deg"),
    }
}

fn psnr(a: &Array3<f32>, b: &Array3<f32>) -> f64 {
    let mse = a
        .iter()
        .zip(b.iter())
        .map(|(x, y)| ((x - y) as f64).powi(2))
        .sum::<f64>()
        / a.len() as f64;
    10.0 * (1.0 / mse).log10()
}

fn alpha_rmse(a: &[Array2<f32>], b: &[Array2<f32>]) -> f64 {
    let (mut s, mut n) = (0.0f64, 0usize);
    for (x, y) in a.iter().zip(b) {
        for (p, q) in x.iter().zip(y.iter()) {
            s += ((p - q) as f64).powi(2);
            n += 1;
        }
    }
    (s / n as f64).sqrt()
}

/// E after the last C-step of the EM phase (before debiasing, whose energy has no prior).
fn em_energy(sol: &Solution) -> f64 {
    sol.energy
        .iter()
        .rev()
        .find(|r| r.step == StepName::Color)
        .or(sol.energy.last())
        .map(|r| r.total)
        .unwrap_or(f64::NAN)
}

struct SolvePoint {
    label: String,
    seconds: f64,
    energy: f64,
    iterations: u32,
    rmse: f64,
    psnr: f64,
}

fn solve_point(t: &Truth, s: &SolveSettings, label: String, n: usize) -> SolvePoint {
    let (seconds, sol) = timed(n, || solve(&t.frames, s, &NoProgress).expect("solve"));
    let p = SolvePoint {
        label,
        seconds,
        energy: em_energy(&sol),
        iterations: sol.iterations,
        rmse: alpha_rmse(&sol.alpha, &t.alpha),
        psnr: psnr(&sol.background, &t.background),
    };
    eprintln!(
        "  {}: {:.3} s, E {:.4}, {} it, α RMSE {:.4}, S {:.2} dB",
        p.label, p.seconds, p.energy, p.iterations, p.rmse, p.psnr
    );
    p
}

fn solve_rows(pts: &[SolvePoint]) -> Vec<Vec<String>> {
    pts.iter()
        .map(|p| {
            vec![
                p.label.clone(),
                p.iterations.to_string(),
                format!("{:.5}", p.energy),
                format!("{:.4}", p.rmse),
                format!("{:.2}", p.psnr),
                format!("{:.2}", p.seconds),
            ]
        })
        .collect()
}

fn solve_json(pts: &[SolvePoint]) -> Value {
    Value::Array(
        pts.iter()
            .map(|p| {
                json!({"setting": p.label, "iterations": p.iterations, "energy": p.energy,
                       "alpha_rmse": p.rmse, "background_psnr_db": p.psnr, "seconds": p.seconds})
            })
            .collect(),
    )
}

fn solve_header() -> Vec<String> {
    [
        "Setting",
        "EM iterations run",
        "E (after last C-step)",
        "α RMSE",
        "Background PSNR (dB)",
        "Seconds",
    ]
    .map(String::from)
    .to_vec()
}

/// α RMSE against seconds, one series per sweep, the default marked.
fn solve_plot(
    path: &Path,
    title: &str,
    groups: &[(&str, &[SolvePoint], Vec<String>)],
    default: Option<(usize, usize)>,
) {
    let series = groups
        .iter()
        .enumerate()
        .map(|(i, (name, pts, labels))| Series {
            label: name.to_string(),
            color: PALETTE[i % PALETTE.len()],
            points: pts.iter().map(|p| (p.seconds, p.rmse)).collect(),
            point_labels: labels.clone(),
        })
        .collect();
    draw_plot(&Plot {
        path,
        title: title.into(),
        xlabel: "solve time (s)".into(),
        ylabel: "alpha RMSE vs truth".into(),
        logx: false,
        logy: false,
        series,
        default: default.map(|(s, p)| (s, p, "default".to_string())),
    })
    .expect("plot");
}

// ---------------------------------------------------------------- knob 1: EM

fn knob_em(t: &Truth, out: &Path, json: &mut Value) -> Section {
    eprintln!("knob 1: EM iterations and tolerance");
    let n = solve_runs();
    let d = SolveSettings::default();
    let iters: Vec<u32> = if quick() {
        vec![1, 4]
    } else {
        (1..=8).collect()
    };
    let by_iter: Vec<SolvePoint> = iters
        .iter()
        .map(|&it| {
            let s = SolveSettings {
                max_iterations: it,
                ..d.clone()
            };
            solve_point(t, &s, format!("max_iterations {it}"), n)
        })
        .collect();
    let tols: Vec<f64> = if quick() {
        vec![1e-2]
    } else {
        vec![1e-1, 3e-2, 1e-2]
    };
    let by_tol: Vec<SolvePoint> = tols
        .iter()
        .map(|&tol| {
            let s = SolveSettings {
                max_iterations: 8,
                tolerance: tol,
                ..d.clone()
            };
            solve_point(t, &s, format!("tolerance {tol:e} (cap 8)"), n)
        })
        .collect();
    let di = iters
        .iter()
        .position(|&i| i == d.max_iterations)
        .unwrap_or(0);
    solve_plot(
        &out.join("em.png"),
        "EM iterations / tolerance: alpha RMSE vs solve time (sample-clip 320x240x20)",
        &[
            (
                "max_iterations 1..8",
                &by_iter,
                iters.iter().map(|i| i.to_string()).collect(),
            ),
            (
                "tolerance, cap 8",
                &by_tol,
                tols.iter().map(|x| format!("{x:e}")).collect(),
            ),
        ],
        Some((0, di)),
    );
    json["em"] =
        json!({"by_iterations": solve_json(&by_iter), "by_tolerance": solve_json(&by_tol)});
    let best = by_iter
        .iter()
        .min_by(|a, b| a.rmse.total_cmp(&b.rmse))
        .expect("points");
    let best_bg = by_iter
        .iter()
        .max_by(|a, b| a.psnr.total_cmp(&b.psnr))
        .expect("points");
    let dp = &by_iter[di];
    let mut rows = solve_rows(&by_iter);
    rows.extend(solve_rows(&by_tol));
    Section {
        title: "1. EM iterations and tolerance".into(),
        intro: format!(
            "The whole solve (`bake::solve::solve`, defaults otherwise: debiasing {} rounds, robust background on) on `data/sample-clip` (320×240×20, heavy rain), scored against `data/truth/sample-clip`. `max_iterations` caps the EM loop; the tolerance rows use a cap of 8 so the tolerance decides. Time: median of {n} solves.",
            d.debias_iterations
        ),
        header: solve_header(),
        rows,
        plots: vec!["accuracy/em.png".into()],
        why: format!(
            "The default cap of {} iterations (tolerance {:e}) ran {} here and {} (α RMSE {:.4}, background {:.2} dB, in {:.2} s; the lowest α RMSE of the sweep is {:.4} at {}, background {:.2} dB; the best background is {:.2} dB at {}). Under the prior the C-step is held after {} iterations (docs/math.md §9), so later iterations go on improving S without α drifting in scale against C, and the tolerance ends the loop once E settles.",
            d.max_iterations,
            d.tolerance,
            dp.iterations,
            if best.label == dp.label {
                "is where α comes closest to the truth".to_string()
            } else {
                format!(
                    "is within {:.4} of the best α of the sweep",
                    dp.rmse - best.rmse
                )
            },
            dp.rmse,
            dp.psnr,
            dp.seconds,
            best.rmse,
            best.label,
            best.psnr,
            best_bg.psnr,
            best_bg.label,
            d.color_iterations
        ),
    }
}

// ---------------------------------------------------------------- knob 2: α and S steps

fn knob_steps(t: &Truth, out: &Path, json: &mut Value) -> Section {
    eprintln!("knob 2: α-step and S-step solvers");
    let n = solve_runs();
    let d = SolveSettings::default();
    let q = quick();
    // The default is always one of the measured points, whatever it is.
    let mut sweeps: Vec<u32> = if q { vec![2, 8] } else { vec![1, 2, 4, 8, 16] };
    sweeps.push(d.alpha_sweeps);
    sweeps.sort_unstable();
    sweeps.dedup();
    let by_sweeps: Vec<SolvePoint> = sweeps
        .iter()
        .map(|&k| {
            let s = SolveSettings {
                alpha_sweeps: k,
                ..d.clone()
            };
            solve_point(t, &s, format!("alpha_sweeps {k}"), n)
        })
        .collect();
    let atols: Vec<f64> = if q { vec![1e-2] } else { vec![1e-2, 1e-4] };
    let by_atol: Vec<SolvePoint> = atols
        .iter()
        .map(|&x| {
            let s = SolveSettings {
                alpha_sweeps: 64,
                alpha_tolerance: x,
                ..d.clone()
            };
            solve_point(t, &s, format!("alpha_tolerance {x:e} (cap 64 sweeps)"), n)
        })
        .collect();
    let bits: Vec<u32> = if q {
        vec![10, 50]
    } else {
        vec![5, 15, 50, 150]
    };
    let by_bits: Vec<SolvePoint> = bits
        .iter()
        .map(|&k| {
            let s = SolveSettings {
                background_iterations: k,
                ..d.clone()
            };
            solve_point(t, &s, format!("background_iterations {k}"), n)
        })
        .collect();
    let btols: Vec<f64> = if q { vec![1e-3] } else { vec![1e-3, 1e-7] };
    let by_btol: Vec<SolvePoint> = btols
        .iter()
        .map(|&x| {
            let s = SolveSettings {
                background_iterations: 400,
                background_tolerance: x,
                ..d.clone()
            };
            solve_point(t, &s, format!("background_tolerance {x:e} (cap 400 CG)"), n)
        })
        .collect();
    let ds = sweeps
        .iter()
        .position(|&k| k == d.alpha_sweeps)
        .unwrap_or(0);
    let db = bits
        .iter()
        .position(|&k| k == d.background_iterations)
        .unwrap_or(0);
    solve_plot(
        &out.join("alpha_step.png"),
        "alpha step: PSOR sweeps / tolerance, whole solve (sample-clip)",
        &[
            (
                "alpha_sweeps",
                &by_sweeps,
                sweeps.iter().map(|i| i.to_string()).collect(),
            ),
            (
                "alpha_tolerance, cap 64",
                &by_atol,
                atols.iter().map(|x| format!("{x:e}")).collect(),
            ),
        ],
        Some((0, ds)),
    );
    solve_plot(
        &out.join("background_step.png"),
        "S step: CG iterations / tolerance, whole solve (sample-clip)",
        &[
            (
                "background_iterations",
                &by_bits,
                bits.iter().map(|i| i.to_string()).collect(),
            ),
            (
                "background_tolerance, cap 400",
                &by_btol,
                btols.iter().map(|x| format!("{x:e}")).collect(),
            ),
        ],
        Some((0, db)),
    );

    // PSOR against argmin's L-BFGS on one frame's α problem (truth S and C, ν = 0).
    let settings = SolveSettings::default();
    let prob = AlphaProblem::new(
        &t.frames[0],
        &t.background,
        t.color,
        direction_vector(t.direction_deg),
        &settings,
    );
    let start = prob.pointwise();
    let psor = |k: u32| {
        let mut a = start.clone();
        prob.solve_psor(&mut a, k, 0.0, settings.alpha_relaxation);
        a
    };
    let q_ref = prob.cost(&psor(3000));
    let q0 = prob.cost(&start);
    let kn = runs().max(3);
    let mut kernel_rows = Vec::new();
    let mut ps_pts = Vec::new();
    let mut ps_labels = Vec::new();
    for k in [1u32, 2, 4, 8, 16, 32, 64, 128] {
        let (sec, a) = timed(kn, || psor(k));
        let gap = ((prob.cost(&a) - q_ref) / (q0 - q_ref)).max(1e-12);
        eprintln!("  PSOR {k}: {sec:.4} s, gap {gap:.3e}");
        kernel_rows.push((format!("PSOR, {k} sweeps"), prob.cost(&a), gap, sec));
        ps_pts.push((sec, gap));
        ps_labels.push(k.to_string());
    }
    let mut lb_pts = Vec::new();
    let mut lb_labels = Vec::new();
    let lb_iters: &[u64] = if q {
        &[10, 50]
    } else {
        &[5, 10, 20, 50, 100, 200]
    };
    for &k in lb_iters {
        let (sec, a) = timed(kn, || {
            solve_alpha_lbfgs(&prob, &start, k, 1e4).expect("lbfgs")
        });
        let gap = ((prob.cost(&a) - q_ref) / (q0 - q_ref)).max(1e-12);
        eprintln!("  L-BFGS {k}: {sec:.4} s, gap {gap:.3e}");
        kernel_rows.push((
            format!("argmin L-BFGS, {k} iterations"),
            prob.cost(&a),
            gap,
            sec,
        ));
        lb_pts.push((sec, gap));
        lb_labels.push(k.to_string());
    }
    let dk = [1u32, 2, 4, 8, 16, 32, 64, 128]
        .iter()
        .position(|&k| k == d.alpha_sweeps)
        .unwrap_or(0);
    draw_plot(&Plot {
        path: &out.join("alpha_kernel.png"),
        title: "One frame's alpha problem (320x240): PSOR vs argmin L-BFGS".into(),
        xlabel: "seconds".into(),
        ylabel: "(q - q*) / (q0 - q*)".into(),
        logx: true,
        logy: true,
        series: vec![
            Series {
                label: "PSOR (sweeps)".into(),
                color: PALETTE[0],
                points: ps_pts,
                point_labels: ps_labels,
            },
            Series {
                label: "argmin L-BFGS (iterations)".into(),
                color: PALETTE[3],
                points: lb_pts,
                point_labels: lb_labels,
            },
        ],
        default: Some((0, dk, "default 8 sweeps".into())),
    })
    .expect("plot");

    json["steps"] = json!({
        "alpha_sweeps": solve_json(&by_sweeps),
        "alpha_tolerance": solve_json(&by_atol),
        "background_iterations": solve_json(&by_bits),
        "background_tolerance": solve_json(&by_btol),
        "alpha_kernel": {
            "q_star": q_ref, "q0": q0,
            "points": kernel_rows.iter().map(|(l, c, g, s)| json!({"setting": l, "objective": c, "relative_gap": g, "seconds": s})).collect::<Vec<_>>()
        }
    });
    let mut rows = solve_rows(&by_sweeps);
    rows.extend(solve_rows(&by_atol));
    rows.extend(solve_rows(&by_bits));
    rows.extend(solve_rows(&by_btol));
    let psor8 = kernel_rows
        .iter()
        .find(|r| r.0 == format!("PSOR, {} sweeps", d.alpha_sweeps))
        .cloned()
        .unwrap_or_default();
    let lb_close = kernel_rows
        .iter()
        .filter(|r| r.0.starts_with("argmin"))
        .find(|r| r.2 <= psor8.2)
        .map(|r| format!("{} reaches that gap in {} ms", r.0, fmt_ms(r.3)))
        .unwrap_or_else(|| {
            let best = kernel_rows
                .iter()
                .filter(|r| r.0.starts_with("argmin"))
                .min_by(|a, b| a.2.total_cmp(&b.2))
                .cloned()
                .unwrap_or_default();
            format!(
                "no L-BFGS run measured reaches it (best: {}, gap {:.2e} in {} ms)",
                best.0,
                best.2,
                fmt_ms(best.3)
            )
        });
    let sd = &by_sweeps[ds];
    let sl = by_sweeps.last().expect("points");
    let sf = &by_sweeps[0];
    let bf = &by_bits[0];
    let bd = &by_bits[db];
    let bl = by_bits.last().expect("points");
    let e_spread = by_bits
        .iter()
        .map(|p| (p.energy - bd.energy).abs() / bd.energy.abs())
        .fold(0.0, f64::max);
    let s_step = if e_spread < 1e-9 {
        format!(
            "every CG cap from {} to {} gives the same E (to 9 digits), α and background ({:.2} dB), so on this clip none of these caps binds and the default of {} is only a safety bound",
            bf.label, bl.label, bd.psnr, d.background_iterations
        )
    } else {
        format!(
            "{} CG iterations per S-step give {:.4} / {:.2} dB in {:.2} s, against {:.4} / {:.2} dB at {} and {:.4} / {:.2} dB at {}",
            d.background_iterations,
            bd.rmse,
            bd.psnr,
            bd.seconds,
            bf.rmse,
            bf.psnr,
            bf.label,
            bl.rmse,
            bl.psnr,
            bl.label
        )
    };
    let mut kernel_table = String::from(
        "\n\nOne frame's α problem (frame 1, truth background and colour, ν = 0, D at the truth's 12°), from the pointwise start; q* is PSOR after 3,000 sweeps, the gap is (q − q*)/(q₀ − q*):\n\n",
    );
    kernel_table += &md_table(
        &["Solver", "Objective q", "Relative gap", "ms (median)"].map(String::from),
        &kernel_rows
            .iter()
            .map(|(l, c, g, s)| {
                let gap = if *g <= 1e-12 {
                    "< 1e-12".to_string()
                } else {
                    format!("{g:.2e}")
                };
                vec![l.clone(), format!("{c:.6}"), gap, fmt_ms(*s)]
            })
            .collect::<Vec<_>>(),
    );
    Section {
        title: "2. The α-step and S-step solvers".into(),
        intro: format!(
            "Whole solves as in §1 with one inner-solver setting changed (median of {n}); then the α-step kernel alone.{kernel_table}\nWhole-solve sweeps:"
        ),
        header: solve_header(),
        rows,
        plots: vec![
            "accuracy/alpha_step.png".into(),
            "accuracy/background_step.png".into(),
            "accuracy/alpha_kernel.png".into(),
        ],
        why: format!(
            "{} PSOR sweeps per α-step is where the whole solve has stopped changing (E {:.5} against {:.5} at {}, a {:.2}% difference; α RMSE {:.4} against {:.4}: each α-step is warm-started from the last, so the EM loop finishes what one step leaves), while fewer sweeps trade α for background ({}: α RMSE {:.4}, {:.2} dB, in {:.2} s, against {:.2} s at {}); {}; on one frame PSOR's {} sweeps reach a relative gap of {:.2e} in {} ms, and {}.",
            d.alpha_sweeps,
            sd.energy,
            sl.energy,
            sl.label,
            100.0 * (sd.energy - sl.energy).abs() / sl.energy.abs(),
            sd.rmse,
            sl.rmse,
            sf.label,
            sf.rmse,
            sf.psnr,
            sf.seconds,
            sd.seconds,
            sd.label,
            s_step,
            d.alpha_sweeps,
            psor8.2,
            fmt_ms(psor8.3),
            lb_close
        ),
    }
}

// ---------------------------------------------------------------- knob 7: the α solver

/// One whole solve with one α solver, scored against the truth and against PSOR's α.
struct SolverPoint {
    clip: &'static str,
    solver: String,
    point: SolvePoint,
    /// RMSE between this solve's α and the default (PSOR) solve's.
    rmse_vs_psor: f64,
}

fn knob_alpha_solver(out: &Path, json: &mut Value) -> Section {
    eprintln!("knob 7: the α solver (PSOR against argmin's L-BFGS), whole solves");
    let n = solve_runs();
    let d = SolveSettings::default();
    let iters: Vec<u32> = if quick() { vec![5] } else { vec![10, 20] };
    let mut pts: Vec<SolverPoint> = Vec::new();
    let mut groups: Vec<(String, Vec<usize>, Vec<String>)> = Vec::new();
    for clip in ["sample-clip", "sample-clip-light"] {
        let t = load_truth_of(clip);
        let (_, psor_sol) = timed(1, || solve(&t.frames, &d, &NoProgress).expect("solve"));
        let mut push = |solver: String, s: &SolveSettings| {
            let (seconds, sol) = timed(n, || solve(&t.frames, s, &NoProgress).expect("solve"));
            let point = SolvePoint {
                label: format!("{clip}, {solver}"),
                seconds,
                energy: em_energy(&sol),
                iterations: sol.iterations,
                rmse: alpha_rmse(&sol.alpha, &t.alpha),
                psnr: psnr(&sol.background, &t.background),
            };
            let rmse_vs_psor = alpha_rmse(&sol.alpha, &psor_sol.alpha);
            eprintln!(
                "  {}: {:.2} s, E {:.4}, α RMSE {:.4} (vs PSOR's α {:.4}), S {:.2} dB",
                point.label, point.seconds, point.energy, point.rmse, rmse_vs_psor, point.psnr
            );
            pts.push(SolverPoint {
                clip,
                solver,
                point,
                rmse_vs_psor,
            });
            pts.len() - 1
        };
        let p0 = push(format!("PSOR, {} sweeps (default)", d.alpha_sweeps), &d);
        groups.push((format!("{clip}: PSOR"), vec![p0], vec!["psor".into()]));
        let mut lb = Vec::new();
        for &k in &iters {
            let s = SolveSettings {
                alpha_solver: AlphaMethod::Lbfgs(Lbfgs {
                    iterations: k,
                    ..Lbfgs::DEFAULT
                }),
                ..d.clone()
            };
            let default = if k == Lbfgs::DEFAULT.iterations {
                ", `--alpha-solver lbfgs`"
            } else {
                ""
            };
            lb.push(push(format!("L-BFGS, {k} iterations{default}"), &s));
        }
        groups.push((
            format!("{clip}: L-BFGS"),
            lb,
            iters.iter().map(|k| format!("{k} it")).collect(),
        ));
    }
    draw_plot(&Plot {
        path: &out.join("alpha_solvers.png"),
        title: "alpha solver: PSOR vs argmin L-BFGS, whole solves (both sample clips)".into(),
        xlabel: "solve time (s)".into(),
        ylabel: "alpha RMSE vs truth".into(),
        logx: true,
        logy: false,
        series: groups
            .iter()
            .enumerate()
            .map(|(i, (name, idx, labels))| Series {
                label: name.clone(),
                color: PALETTE[i % PALETTE.len()],
                points: idx
                    .iter()
                    .map(|&j| (pts[j].point.seconds, pts[j].point.rmse))
                    .collect(),
                point_labels: labels.clone(),
            })
            .collect(),
        default: Some((0, 0, "default".into())),
    })
    .expect("plot");
    json["alpha_solver"] = Value::Array(
        pts.iter()
            .map(|p| {
                json!({"clip": p.clip, "solver": p.solver, "iterations": p.point.iterations,
                       "energy": p.point.energy, "alpha_rmse": p.point.rmse,
                       "alpha_rmse_vs_psor": p.rmse_vs_psor,
                       "background_psnr_db": p.point.psnr, "seconds": p.point.seconds})
            })
            .collect(),
    );
    let psor_of = |clip: &str| {
        pts.iter()
            .find(|p| p.clip == clip && p.solver.starts_with("PSOR"))
            .expect("PSOR point")
    };
    let rows = pts
        .iter()
        .map(|p| {
            let base = psor_of(p.clip);
            vec![
                p.clip.to_string(),
                p.solver.clone(),
                format!("{:.5}", p.point.energy),
                format!("{:.4}", p.point.rmse),
                format!("{:.4}", p.rmse_vs_psor),
                format!("{:.2}", p.point.psnr),
                format!("{:.2}", p.point.seconds),
                format!("{:.1}×", p.point.seconds / base.point.seconds),
            ]
        })
        .collect();
    let lb_default = |clip: &str| {
        pts.iter()
            .filter(|p| p.clip == clip && !p.solver.starts_with("PSOR"))
            .find(|p| p.solver.contains("--alpha-solver"))
            .or_else(|| pts.iter().rfind(|p| p.clip == clip))
            .expect("L-BFGS point")
    };
    let summary = ["sample-clip", "sample-clip-light"]
        .iter()
        .map(|c| {
            let (a, b) = (psor_of(c), lb_default(c));
            format!(
                "on {c}, {} reaches α RMSE {:.4} and {:.2} dB against PSOR's {:.4} and {:.2} dB (its α within {:.4} RMSE of PSOR's), at {:.1}× PSOR's time ({:.2} s against {:.2} s)",
                b.solver.split(',').next().unwrap_or("L-BFGS"),
                b.point.rmse,
                b.point.psnr,
                a.point.rmse,
                a.point.psnr,
                b.rmse_vs_psor,
                b.point.seconds / a.point.seconds,
                b.point.seconds,
                a.point.seconds
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    Section {
        title: "7. The α solver: PSOR against argmin's L-BFGS".into(),
        intro: format!(
            "The whole solve (defaults otherwise, as the CLI runs it) with each α solver behind the `AlphaSolver` seam (`rainbake extract --alpha-solver psor|lbfgs`), on both sample clips (`data/sample-clip`, heavy rain, and `data/sample-clip-light`, 320×240×20 each), scored against `data/truth/`. L-BFGS is argmin's (More–Thuente line search, memory {}) on the box as a penalty of weight {:e}, result clamped; every α-step is warm-started, like PSOR's. \"α RMSE vs PSOR\" compares the two solves' α with each other. Time: median of {n} solves; measured on {} (the 2-core development box, 1-minute load {} when the section started). This section alone: `RAINBAKE_ACCURACY_MERGE=1 cargo bench --bench accuracy -- 7` (a few minutes), which replaces it here and leaves the others as they were measured.",
            rainbake::bake::solve::LBFGS_MEMORY,
            Lbfgs::DEFAULT.penalty,
            machine(),
            loadavg()
        ),
        header: [
            "Clip",
            "α solver",
            "E (after last C-step)",
            "α RMSE",
            "α RMSE vs PSOR",
            "Background PSNR (dB)",
            "Seconds",
            "Time / PSOR",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        plots: vec!["accuracy/alpha_solvers.png".into()],
        why: format!(
            "PSOR stays the default: {summary}. Each PSOR sweep is an exact coordinate minimisation on the box in f32 with a 3×3 stencil, while each L-BFGS iteration evaluates the penalised q and its gradient in f64 at least once in its line search, and the penalty only approximates the box. L-BFGS is kept as a real, selectable second solver, to check PSOR against on new footage."
        ),
    }
}

// ---------------------------------------------------------------- light: shared data

/// Environments as in tests/light.rs: a sky gradient, and the same with a 3° sun of 40.
fn environments() -> Vec<(&'static str, Array3<f32>)> {
    let (w, h) = (256usize, 128usize);
    let pano = |f: &dyn Fn([f64; 3]) -> [f32; 3]| {
        let mut a = Array3::<f32>::zeros((h, w, 3));
        for r in 0..h {
            for c in 0..w {
                let d = rainbake::light::envmap::equirect_direction(w, h, r, c);
                let v = f(d);
                for j in 0..3 {
                    a[[r, c, j]] = v[j];
                }
            }
        }
        a
    };
    let sky = pano(&|d| {
        let up = d[1].max(0.0) as f32;
        let g = (-d[1]).max(0.0) as f32;
        [
            0.3 + 0.5 * up - 0.2 * g,
            0.4 + 0.5 * up - 0.25 * g,
            0.6 + 0.6 * up - 0.4 * g,
        ]
    });
    let sun_dir = norm3([0.3, 0.5, -0.8]);
    let sunny = pano(&|d| {
        let c = d[0] * sun_dir[0] + d[1] * sun_dir[1] + d[2] * sun_dir[2];
        let s = if c > 3f64.to_radians().cos() {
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
    vec![("sky gradient", sky), ("sky + 3° sun", sunny)]
}

fn views(n: usize) -> Vec<[f64; 3]> {
    let mut v = vec![
        [0.0, 0.0, -1.0],
        [0.0, -0.3, -1.0],
        [1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.3, 0.5, -0.8], // towards the sun
    ];
    let mut rng = Rng(21);
    while v.len() < n {
        v.push(rng.direction());
    }
    v.into_iter().map(norm3).collect()
}

/// The exact colours (γ-φ quadrature, no SH) per environment and view.
struct Exact {
    envs: Vec<(&'static str, Array3<f32>)>,
    views: Vec<[f64; 3]>,
    colors: Vec<Vec<[f64; 3]>>,
}

fn exact_colors() -> Exact {
    let envs = environments();
    let views = views(16);
    let colors = envs
        .iter()
        .map(|(_, p)| {
            views
                .iter()
                .map(|&v| rain_color_exact(WATER_IOR, 9, p, v))
                .collect()
        })
        .collect();
    Exact {
        envs,
        views,
        colors,
    }
}

/// Mean over views of |C_PRT − C_exact| / |C_exact| per environment, and the most negative
/// colour channel seen, for a light bake of `settings`.
fn prt_error(ex: &Exact, settings: &OpticsSettings) -> (Vec<f64>, f64) {
    let mut errs = Vec::new();
    let mut most_negative = f64::INFINITY;
    for ((_, pano), exact) in ex.envs.iter().zip(&ex.colors) {
        let env = project_equirect(pano, settings.bands);
        let light = bake_light(settings, env.clone());
        let lighting = Lighting::new(&light, &env, Prt::ClosedForm);
        let mut scratch = Vec::new();
        let mut sum = 0.0;
        for (v, c_ex) in ex.views.iter().zip(exact) {
            let c = lighting.color([v[0] as f32, v[1] as f32, v[2] as f32], &mut scratch);
            let d: f64 = (0..3).map(|j| (c[j] as f64 - c_ex[j]).powi(2)).sum();
            let nrm: f64 = (0..3).map(|j| c_ex[j].powi(2)).sum();
            sum += (d / nrm).sqrt();
            for &x in &c {
                most_negative = most_negative.min(x as f64);
            }
        }
        errs.push(sum / ex.views.len() as f64);
    }
    (errs, most_negative)
}

/// Seconds per drop of the runtime's colour (`Lighting::color`), over `dirs`.
fn shading_seconds(lighting: &Lighting, dirs: &[[f32; 3]], n: usize) -> f64 {
    // A pass is a few milliseconds: more repeats than elsewhere keep the median steady.
    let (sec, _) = timed(n.max(9), || {
        let mut scratch = Vec::new();
        let mut acc = 0.0f32;
        for d in dirs {
            acc += lighting.color(*d, &mut scratch)[1];
        }
        acc
    });
    sec / dirs.len() as f64
}

fn random_dirs32(n: usize, seed: u64) -> Vec<[f32; 3]> {
    let mut rng = Rng(seed);
    (0..n)
        .map(|_| {
            let d = rng.direction();
            [d[0] as f32, d[1] as f32, d[2] as f32]
        })
        .collect()
}

// ---------------------------------------------------------------- knob 3: SH bands

fn knob_bands(ex: &Exact, out: &Path, json: &mut Value) -> Section {
    eprintln!("knob 3: SH bands");
    let n = runs();
    let d = OpticsSettings::default();
    let dirs = random_dirs32(40_000, 9);
    let env_sky = project_equirect(&ex.envs[0].1, 8);
    let mut rows = Vec::new();
    let mut pts = Vec::new();
    let mut labels = Vec::new();
    let mut jrows = Vec::new();
    let mut recs = Vec::new();
    for bands in 2..=8u32 {
        let s = OpticsSettings { bands, ..d.clone() };
        let (errs, _) = prt_error(ex, &s);
        let mean = errs.iter().sum::<f64>() / errs.len() as f64;
        let env = env_sky[..sh_count(bands)].to_vec();
        let (bake_s, light) = timed(n, || bake_light(&s, env.clone()));
        let closed = Lighting::new(&light, &env, Prt::ClosedForm);
        let table = Lighting::new(&light, &env, Prt::Table);
        let shade_cf = shading_seconds(&closed, &dirs, n);
        let shade_tb = shading_seconds(&table, &dirs, n);
        eprintln!(
            "  bands {bands}: err {:?}, bake {bake_s:.3} s, closed {:.1} ns, table {:.1} ns",
            errs,
            shade_cf * 1e9,
            shade_tb * 1e9
        );
        rows.push(vec![
            bands.to_string(),
            sh_count(bands).to_string(),
            format!("{:.2}%", 100.0 * errs[0]),
            format!("{:.2}%", 100.0 * errs[1]),
            format!("{:.2}%", 100.0 * mean),
            fmt_ms(bake_s),
            format!("{:.1}", shade_cf * 1e9),
            format!("{:.1}", shade_tb * 1e9),
        ]);
        pts.push((shade_cf * 1e9, mean));
        labels.push(bands.to_string());
        recs.push((bands, mean, bake_s, shade_cf));
        jrows.push(json!({"bands": bands, "coefficients": sh_count(bands), "rel_error": errs, "rel_error_mean": mean,
            "bake_seconds": bake_s, "closed_form_ns_per_drop": shade_cf * 1e9, "table_ns_per_drop": shade_tb * 1e9}));
    }
    json["bands"] = Value::Array(jrows);
    let di = (d.bands - 2) as usize;
    draw_plot(&Plot {
        path: &out.join("bands.png"),
        title: "SH bands 2..8: rain-colour error vs per-drop shading time (closed form)".into(),
        xlabel: "ns per drop (closed-form PRT)".into(),
        ylabel: "mean relative colour error vs exact".into(),
        logx: false,
        logy: true,
        series: vec![Series {
            label: "bands".into(),
            color: PALETTE[0],
            points: pts,
            point_labels: labels,
        }],
        default: Some((0, di, "default: 4 bands".into())),
    })
    .expect("plot");
    let r4 = recs[di];
    let r8 = *recs.last().expect("rows");
    let r3 = recs[di - 1];
    Section {
        title: "3. SH bands".into(),
        intro: format!(
            "Rain colour `C = Σ t_lm e_lm` (closed-form PRT, `runtime::lighting::Lighting`, no 0.7·B compensation) against the exact γ-φ integral `light::envmap::rain_color_exact` (1,024 γ nodes × 256 φ nodes, no SH) for {} view directions in two environments (a sky gradient, and the same with a 3° sun of radiance 40), 9 orders, no window. Error: mean over views of ‖C − C_exact‖ / ‖C_exact‖. Bake: `bake_light` (zonal coefficients + the 128² table), median of {n}. Shading: `Lighting::color` per drop over 40,000 random directions on one core (median of ≥ 9 passes), closed form (cost grows with bands²) and table (a colour-cube lookup, independent of bands).",
            ex.views.len()
        ),
        header: [
            "Bands",
            "Coefficients",
            "Error, sky",
            "Error, sky + sun",
            "Error, mean",
            "Bake (ms)",
            "Closed form (ns/drop)",
            "Table (ns/drop)",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        plots: vec!["accuracy/bands.png".into()],
        why: format!(
            "The default of 4 bands (the paper's 16 coefficients, the 4-float-per-texel GPU layout) has a mean error of {:.2}% against {:.2}% at 3 bands and {:.2}% at 8, where the closed form costs {:.1}× as much per drop ({:.1} vs {:.1} ns) and the table {:.1}× the memory.",
            100.0 * r4.1,
            100.0 * r3.1,
            100.0 * r8.1,
            r8.3 / r4.3,
            r8.3 * 1e9,
            r4.3 * 1e9,
            (64.0 / 16.0)
        ),
    }
}

// ---------------------------------------------------------------- knob 4: orders

fn knob_orders(ex: &Exact, out: &Path, json: &mut Value) -> Section {
    eprintln!("knob 4: scattering orders");
    let n = runs();
    let d = OpticsSettings::default();
    let total = power_sum(TOTAL_ORDERS, WATER_IOR);
    let mut rows = Vec::new();
    let mut pts = Vec::new();
    let mut labels = Vec::new();
    let mut jrows = Vec::new();
    let mut recs = Vec::new();
    let env = project_equirect(&ex.envs[0].1, d.bands);
    for orders in 1..=12u32 {
        let s = OpticsSettings {
            orders,
            ..d.clone()
        };
        let kept = power_sum(orders, WATER_IOR);
        let (bake_s, _) = timed(n, || bake_light(&s, env.clone()));
        let (zs, _) = timed(n.max(5), || {
            zonal_coefficients(WATER_IOR, orders, d.bands, d.window)
        });
        let lost = (total - kept).max(1e-16);
        eprintln!("  orders {orders}: kept {kept:.6}, lost {lost:.2e}, bake {bake_s:.4} s");
        rows.push(vec![
            orders.to_string(),
            format!("{kept:.6}"),
            format!("{lost:.2e}"),
            fmt_ms(zs),
            fmt_ms(bake_s),
        ]);
        pts.push((zs * 1e3, lost));
        labels.push(orders.to_string());
        recs.push((orders, kept, lost, bake_s, zs));
        jrows.push(json!({"orders": orders, "power_kept": kept, "power_lost": lost, "zonal_seconds": zs, "bake_seconds": bake_s}));
    }
    json["orders"] = Value::Array(jrows);
    let di = (d.orders - 1) as usize;
    draw_plot(&Plot {
        path: &out.join("orders.png"),
        title: "Scattering orders 1..12: power lost vs zonal-coefficient time".into(),
        xlabel: "zonal coefficients, ms".into(),
        ylabel: "power lost, sum_{n<=60} P_n - sum_{n<=N} P_n".into(),
        logx: false,
        logy: true,
        series: vec![Series {
            label: "orders".into(),
            color: PALETTE[0],
            points: pts,
            point_labels: labels,
        }],
        default: Some((0, di, "default: 9 orders (paper)".into())),
    })
    .expect("plot");
    let r9 = recs[di];
    let r12 = *recs.last().expect("rows");
    let r1 = recs[0];
    Section {
        title: "4. Scattering orders".into(),
        intro: format!(
            "Power kept Σ_{{n ≤ N}} P_n (`light::optics::power_sum`, water, p = {WATER_IOR}) against the {TOTAL_ORDERS}-order total {total:.8}; times: `zonal_coefficients` alone (the only part of the bake that depends on N) and the whole `bake_light` with the 128² table (median of {n}, ≥ 5 for the zonal part)."
        ),
        header: [
            "Orders N",
            "Power kept",
            "Power lost",
            "Zonal coefficients (ms)",
            "Whole bake (ms)",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        plots: vec!["accuracy/orders.png".into()],
        why: format!(
            "The default of 9 orders (the paper's) keeps {:.5} of the light, losing {:.1e} — below what an 8-bit frame can show (1/255 ≈ 3.9e-3) — where order 1 alone keeps only {:.4}; going to 12 gains {:.1e} for zonal coefficients of {:.2} ms instead of {:.2} ms (the whole bake, {:.1} ms, is dominated by the table, which does not depend on N), so 12 buys nothing visible.",
            r9.1,
            r9.2,
            r1.1,
            r9.2 - r12.2,
            r12.4 * 1e3,
            r9.4 * 1e3,
            r9.3 * 1e3
        ),
    }
}

// ---------------------------------------------------------------- knob 5: table resolution

fn knob_table(ex: &Exact, out: &Path, json: &mut Value) -> Section {
    eprintln!("knob 5: table resolution");
    let n = runs();
    let d = OpticsSettings::default();
    let z = zonal_coefficients(WATER_IOR, d.orders, d.bands, d.window);
    let zmax = z.iter().map(|v| v.abs()).fold(0.0, f64::max);
    let nc = sh_count(d.bands);
    let mut rng = Rng(3);
    let test_dirs: Vec<[f64; 3]> = (0..4000).map(|_| rng.direction()).collect();
    let frame_dirs = random_dirs32(40_000, 17);
    let env = project_equirect(&ex.envs[1].1, d.bands);
    // Colour scale for the relative colour difference: the closed-form colours' largest norm.
    let base = bake_light(
        &OpticsSettings {
            table_resolution: 16,
            ..d.clone()
        },
        env.clone(),
    );
    let closed = Lighting::new(&base, &env, Prt::ClosedForm);
    let mut scratch = Vec::new();
    let closed_colors: Vec<[f32; 3]> = frame_dirs
        .iter()
        .map(|v| closed.color(*v, &mut scratch))
        .collect();
    let cscale = closed_colors
        .iter()
        .map(|c| (c.iter().map(|x| (*x as f64).powi(2)).sum::<f64>()).sqrt())
        .fold(0.0, f64::max);
    let frame_closed = shading_seconds(&closed, &frame_dirs, n) * frame_dirs.len() as f64;
    let mut rows = Vec::new();
    let mut pts_lookup = Vec::new();
    let mut labels = Vec::new();
    let mut jrows = Vec::new();
    let mut recs = Vec::new();
    for res in [16u32, 32, 64, 128, 256] {
        let (bake_s, table) = timed(n, || bake_table(&z, res, d.bands));
        let mem = table.data.len() * 4;
        let (mut worst, mut sq) = (0.0f64, 0.0f64);
        let (mut exact, mut got) = (vec![0.0f64; nc], vec![0.0f32; nc]);
        for dir in &test_dirs {
            transfer_vector(&z, *dir, &mut exact);
            table.lookup([dir[0] as f32, dir[1] as f32, dir[2] as f32], &mut got);
            for (a, b) in exact.iter().zip(&got) {
                let e = (a - *b as f64).abs();
                worst = worst.max(e);
                sq += e * e;
            }
        }
        let rms = (sq / (test_dirs.len() * nc) as f64).sqrt();
        let light = bake_light(
            &OpticsSettings {
                table_resolution: res,
                ..d.clone()
            },
            env.clone(),
        );
        let lighting = Lighting::new(&light, &env, Prt::Table);
        let mut cworst = 0.0f64;
        for (v, cc) in frame_dirs.iter().zip(&closed_colors) {
            let c = lighting.color(*v, &mut scratch);
            let dd: f64 = (0..3)
                .map(|j| ((c[j] - cc[j]) as f64).powi(2))
                .sum::<f64>()
                .sqrt();
            cworst = cworst.max(dd / cscale);
        }
        let frame_table = shading_seconds(&lighting, &frame_dirs, n) * frame_dirs.len() as f64;
        eprintln!(
            "  res {res}: worst {worst:.2e}, rms {rms:.2e}, {mem} B, bake {bake_s:.4} s, colour {cworst:.2e}, frame {frame_table:.4} s"
        );
        rows.push(vec![
            res.to_string(),
            format!("{:.2e}", worst),
            format!("{:.2e}", worst / zmax),
            format!("{:.2e}", rms),
            format!("{:.2}", mem as f64 / (1024.0 * 1024.0)),
            fmt_ms(bake_s),
            format!("{:.2e}", cworst),
            fmt_ms(frame_table),
        ]);
        pts_lookup.push((bake_s * 1e3, worst));
        labels.push(res.to_string());
        recs.push((res, worst, mem, bake_s, cworst, frame_table));
        jrows.push(json!({"resolution": res, "lookup_max_abs": worst, "lookup_max_rel_zmax": worst / zmax, "lookup_rms": rms,
            "bytes": mem, "bake_seconds": bake_s, "color_max_rel_vs_closed_form": cworst, "frame_seconds_40k_drops": frame_table}));
    }
    json["table"] = json!({"points": jrows, "closed_form_frame_seconds_40k_drops": frame_closed});
    let di = recs
        .iter()
        .position(|r| r.0 == d.table_resolution)
        .unwrap_or(0);
    draw_plot(&Plot {
        path: &out.join("table.png"),
        title: "Table resolution 16..256 per face: max lookup error vs bake time".into(),
        xlabel: "bake_table, ms".into(),
        ylabel: "max |lookup - closed form|".into(),
        logx: true,
        logy: true,
        series: vec![Series {
            label: "resolution".into(),
            color: PALETTE[0],
            points: pts_lookup,
            point_labels: labels,
        }],
        default: Some((0, di, "default: 128".into())),
    })
    .expect("plot");
    let r = recs[di];
    let r64 = recs[di - 1];
    let r256 = *recs.last().expect("rows");
    let mut rows_all = rows;
    rows_all.push(vec![
        "closed form".into(),
        "0".into(),
        "0".into(),
        "0".into(),
        "0".into(),
        "—".into(),
        "0".into(),
        fmt_ms(frame_closed),
    ]);
    Section {
        title: "5. Transfer-table resolution, and table against closed form".into(),
        intro: format!(
            "`bake_table` at each face resolution (4 bands, 9 orders); lookup error: `TransferTable::lookup` (bilinear, across seams) against `transfer_vector` (closed form) over 4,000 random directions, all 16 coefficients (max |z_l| = {zmax:.4}). Colour difference and frame time: `Lighting` with `Prt::Table` against `Prt::ClosedForm` in the sky + sun environment, 40,000 random drop directions (the paper's Table 3 middle), max ‖ΔC‖ relative to the largest closed-form colour; frame time is the colour of all 40,000 drops on one core (median of ≥ 9 passes; the rest median of {n})."
        ),
        header: [
            "Resolution",
            "Max lookup error",
            "… / max |z_l|",
            "RMS lookup error",
            "Memory (MiB)",
            "Bake (ms)",
            "Max colour diff (rel.)",
            "Colour, 40k drops (ms)",
        ]
        .map(String::from)
        .to_vec(),
        rows: rows_all,
        plots: vec!["accuracy/table.png".into()],
        why: format!(
            "At the default 128² (the paper's 98,304 directions, {:.1} MiB) the worst lookup error is {:.1e} and the worst colour difference {:.1e} of the brightest colour, well under 8-bit quantisation (3.9e-3); 64² would already pass at {:.1e} in a quarter of the memory, and 256² ({:.1} MiB, {:.1e}) buys nothing visible, so 128 keeps the paper's layout with {:.1}× less lookup error than 64² for {:.1}× its bake time; the table's per-drop cost ({} ms per 40k drops) is independent of bands, while the closed form costs {} ms at 4 bands.",
            r.2 as f64 / 1048576.0,
            r.1,
            r.4,
            r64.4,
            r256.2 as f64 / 1048576.0,
            r256.4,
            r64.1 / r.1,
            r.3 / r64.3,
            fmt_ms(r.5),
            fmt_ms(frame_closed)
        ),
    }
}

// ---------------------------------------------------------------- knob 6: SH window

fn knob_window(ex: &Exact, out: &Path, json: &mut Value) -> Section {
    eprintln!("knob 6: SH window");
    let n = runs();
    let d = OpticsSettings::default();
    let env = project_equirect(&ex.envs[0].1, d.bands);
    let mut rows = Vec::new();
    let mut series = Vec::new();
    let mut jrows = Vec::new();
    let mut recs = Vec::new();
    for (wi, window) in [ZonalWindow::None, ZonalWindow::Hann, ZonalWindow::Lanczos]
        .into_iter()
        .enumerate()
    {
        let mut pts = Vec::new();
        let mut labels = Vec::new();
        for bands in [4u32, 8] {
            let s = OpticsSettings {
                bands,
                window,
                ..d.clone()
            };
            // docs/math.md §4: the truncated, windowed D(θ) = Σ_l z_l Y_l0(θ).
            let z = zonal_coefficients(WATER_IOR, d.orders, bands, window);
            let (mut dmin, mut dmax) = (f64::INFINITY, f64::NEG_INFINITY);
            for i in 0..=1800 {
                let x = (PI * i as f64 / 1800.0).cos();
                let mut p = [1.0, x];
                let mut val = z[0] * (1.0 / (4.0 * PI)).sqrt();
                for (l, zl) in z.iter().enumerate().skip(1) {
                    let pl = if l == 1 {
                        x
                    } else {
                        let next =
                            ((2 * l - 1) as f64 * x * p[1] - (l - 1) as f64 * p[0]) / l as f64;
                        p = [p[1], next];
                        next
                    };
                    val += zl * ((2 * l + 1) as f64 / (4.0 * PI)).sqrt() * pl;
                }
                dmin = dmin.min(val);
                dmax = dmax.max(val);
            }
            let (errs, cneg) = prt_error(ex, &s);
            let mean = errs.iter().sum::<f64>() / errs.len() as f64;
            let (bake_s, _) = timed(n, || bake_light(&s, env.clone()));
            eprintln!(
                "  {window:?} bands {bands}: D min {dmin:.4e} (max {dmax:.4}), colour min {cneg:.4}, err {errs:?}"
            );
            rows.push(vec![
                format!("{window:?}"),
                bands.to_string(),
                format!("{dmin:.4}"),
                format!("{:.1}%", 100.0 * dmin / dmax),
                format!("{cneg:.4}"),
                format!("{:.2}%", 100.0 * errs[0]),
                format!("{:.2}%", 100.0 * errs[1]),
                fmt_ms(bake_s),
            ]);
            pts.push(((-dmin / dmax).max(1e-6), mean));
            labels.push(format!("{bands} bands"));
            recs.push((window, bands, dmin / dmax, mean, cneg));
            jrows.push(json!({"window": format!("{window:?}"), "bands": bands, "d_min": dmin, "d_max": dmax,
                "most_negative_color": cneg, "rel_error": errs, "rel_error_mean": mean, "bake_seconds": bake_s}));
        }
        series.push(Series {
            label: format!("{window:?}"),
            color: PALETTE[wi],
            points: pts,
            point_labels: labels,
        });
    }
    json["window"] = Value::Array(jrows);
    draw_plot(&Plot {
        path: &out.join("window.png"),
        title: "SH window: ringing (negative lobe of truncated D) vs colour error".into(),
        xlabel: "-min D / max D".into(),
        ylabel: "mean relative colour error vs exact".into(),
        logx: true,
        logy: false,
        series,
        default: Some((0, 0, "default: none, 4 bands".into())),
    })
    .expect("plot");
    let none4 = recs
        .iter()
        .find(|r| r.0 == ZonalWindow::None && r.1 == 4)
        .expect("row");
    let none_cneg = none4.4;
    let hann4 = recs
        .iter()
        .find(|r| r.0 == ZonalWindow::Hann && r.1 == 4)
        .expect("row");
    let lan4 = recs
        .iter()
        .find(|r| r.0 == ZonalWindow::Lanczos && r.1 == 4)
        .expect("row");
    Section {
        title: "6. The SH window".into(),
        intro: format!(
            "The zonal window (docs/math.md §4) applied to z_l. Ringing: the most negative value of the reconstructed, truncated D(θ) = Σ_l z_l Y_l0(θ) over 1,801 angles (and as a fraction of its peak), and the most negative rain-colour channel over the views of §3; error as in §3. Bake time (median of {n}) is the same for every window: the σ-factors are {} multiplications.",
            d.bands
        ),
        header: [
            "Window",
            "Bands",
            "min D",
            "min D / max D",
            "Most negative colour",
            "Error, sky",
            "Error, sky + sun",
            "Bake (ms)",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        plots: vec!["accuracy/window.png".into()],
        why: format!(
            "No window is the default because it is the paper's PRT and the most accurate colour here (mean error {:.2}% at 4 bands against {:.2}% with Hann and {:.2}% with Lanczos), while its ringing (min D = {:.1}% of the peak) {}; the windows cut the negative lobe to {:.1}% / {:.1}% for whoever needs that, at no cost in time.",
            100.0 * none4.3,
            100.0 * hann4.3,
            100.0 * lan4.3,
            100.0 * none4.2,
            if none_cneg >= 0.0 {
                "never made a rain colour negative in these environments".to_string()
            } else {
                format!("made a colour channel negative ({none_cneg:.4}) in these environments")
            },
            100.0 * hann4.2,
            100.0 * lan4.2
        ),
    }
}

/// One section as markdown: title, intro, table, plots, the default's reason.
fn section_md(s: &Section) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "## {}\n\n{}\n", s.title, s.intro);
    md += &md_table(&s.header, &s.rows);
    md.push('\n');
    for p in &s.plots {
        let _ = writeln!(md, "![{}]({p})\n", s.title);
    }
    let _ = writeln!(md, "**Why the default is where it is:** {}\n", s.why);
    md
}

/// `doc` with the sections numbered as in `new` ("## N. …" up to the next "## ")
/// replaced, or added in number order; the rest kept as it was.
/// The number of a "## N. Title" heading line.
fn section_number(line: &str) -> Option<usize> {
    line.strip_prefix("## ")?
        .split('.')
        .next()?
        .trim()
        .parse()
        .ok()
}

fn merge_sections(doc: &str, new: &[(usize, String)]) -> String {
    let number = section_number;
    let mut head = String::new();
    let mut chunks: Vec<(usize, String)> = Vec::new();
    for line in doc.split_inclusive('\n') {
        if let Some(k) = number(line) {
            chunks.push((k, String::new()));
        }
        match chunks.last_mut() {
            Some((_, c)) => c.push_str(line),
            None => head.push_str(line),
        }
    }
    for (k, text) in new {
        match chunks.iter_mut().find(|c| c.0 == *k) {
            Some(c) => c.1 = text.clone(),
            None => chunks.push((*k, text.clone())),
        }
    }
    chunks.sort_by_key(|c| c.0);
    head + &chunks.into_iter().map(|c| c.1).collect::<String>()
}

// ---------------------------------------------------------------- main

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let mem = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("MemTotal"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|k| k.parse::<f64>().ok())
        })
        .map(|k| format!("{:.0} GiB RAM", k / 1048576.0))
        .unwrap_or_default();
    let rustc = std::process::Command::new("rustc")
        .arg("--version")
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    format!("{cpu}, {cores} cores, {mem}; {rustc}")
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(String::from))
        .unwrap_or_else(|| "?".into())
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument picks knobs by number ("1", "35").
    let only: Option<String> = std::env::args()
        .skip(1)
        .find(|a| !a.starts_with('-'))
        .filter(|a| a.chars().all(|c| c.is_ascii_digit()));
    let want = |k: char| only.as_ref().is_none_or(|s| s.contains(k));
    let docs = repo().join("docs");
    let out = docs.join("accuracy");
    std::fs::create_dir_all(&out).expect("docs/accuracy");
    let load_before = loadavg();
    let t0 = Instant::now();
    let mut json = json!({});
    let mut sections = Vec::new();
    if want('3') || want('4') || want('5') || want('6') {
        eprintln!("exact rain colours (γ-φ quadrature) …");
        let ex = exact_colors();
        if want('3') {
            sections.push((3, knob_bands(&ex, &out, &mut json)));
        }
        if want('4') {
            sections.push((4, knob_orders(&ex, &out, &mut json)));
        }
        if want('5') {
            sections.push((5, knob_table(&ex, &out, &mut json)));
        }
        if want('6') {
            sections.push((6, knob_window(&ex, &out, &mut json)));
        }
    }
    if want('7') {
        sections.push((7, knob_alpha_solver(&out, &mut json)));
    }
    if want('1') || want('2') {
        let t = load_truth();
        if want('1') {
            sections.push((1, knob_em(&t, &out, &mut json)));
        }
        if want('2') {
            sections.push((2, knob_steps(&t, &out, &mut json)));
        }
    }
    sections.sort_by_key(|s| s.0);
    let elapsed = t0.elapsed().as_secs_f64();
    let load_after = loadavg();
    json["machine"] = json!({"description": machine(), "loadavg_1min_before": load_before,
        "loadavg_1min_after": load_after, "seconds": elapsed, "runs": runs()});
    let text = serde_json::to_string_pretty(&json).expect("json");
    println!("{text}");
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("target"));
    let _ = std::fs::create_dir_all(&target);
    let _ = std::fs::write(target.join("accuracy.json"), &text);

    let merge = std::env::var("RAINBAKE_ACCURACY_MERGE").is_ok_and(|v| v == "1");
    if only.is_some() && merge && !quick() {
        let path = docs.join("accuracy.md");
        let old = std::fs::read_to_string(&path).expect("docs/accuracy.md");
        let new: Vec<(usize, String)> = sections.iter().map(|(k, s)| (*k, section_md(s))).collect();
        std::fs::write(&path, merge_sections(&old, &new)).expect("docs/accuracy.md");
        eprintln!(
            "merged knob(s) {} into docs/accuracy.md",
            only.unwrap_or_default()
        );
        return;
    }
    if only.is_some() || quick() {
        eprintln!(
            "partial or quick run: docs/accuracy.md left as it is (RAINBAKE_ACCURACY_MERGE=1 merges a partial run's sections)"
        );
        return;
    }
    let mut md = String::new();
    let _ = writeln!(md, "# What accuracy costs in time\n");
    let _ = writeln!(
        md,
        "Regenerate everything here (tables, plots, the sentences' numbers) with one command:\n\n    cargo bench --bench accuracy\n\n(`benches/accuracy.rs`; release build; the plots go to `docs/accuracy/*.png`, the raw numbers to `$CARGO_TARGET_DIR/accuracy.json`; `RAINBAKE_ACCURACY_MERGE=1 cargo bench --bench accuracy -- 7` re-measures only the knobs named, here §7, and replaces their sections, which then say their own machine and load; §8, the defaults against a sweep on a corpus, comes from `scripts/bench/sweep_defaults.py` and is kept as it is.) Every point below was measured in that run; times are the median of {} runs unless a section says otherwise. On each plot the default is circled in red.\n",
        runs()
    );
    let _ = writeln!(
        md,
        "- **Machine:** {} (the 2-core development box).\n- **Load:** 1-minute load average {} before and {} after the run, which took {:.0} s. {}\n",
        machine(),
        load_before,
        load_after,
        elapsed,
        if load_before.parse::<f64>().unwrap_or(0.0) > 1.5
            || load_after.parse::<f64>().unwrap_or(0.0) > 1.5
        {
            "Other work was running on the box, so absolute times are inflated and noisy; the shape of each trade-off is what to read."
        } else {
            "The box was close to idle."
        }
    );
    for (_, s) in &sections {
        md += &section_md(s);
    }
    // Sections this bench does not write (§8, the defaults against a sweep on a corpus, from
    // scripts/bench/sweep_defaults.py) are kept as they were.
    if let Ok(old) = std::fs::read_to_string(docs.join("accuracy.md")) {
        let mut keep = false;
        for line in old.split_inclusive('\n') {
            if let Some(k) = section_number(line) {
                keep = !sections.iter().any(|(n, _)| *n == k);
            }
            if keep {
                md.push_str(line);
            }
        }
    }
    std::fs::write(docs.join("accuracy.md"), md).expect("docs/accuracy.md");
    eprintln!("wrote docs/accuracy.md and docs/accuracy/*.png in {elapsed:.0} s");
}
