//! Criterion benches for the rain solver (docs/math.md §1, §2): temporal median, FFT direction,
//! the whole EM solve on a 20-frame 640×480 clip, and the α-step kernel (projected SOR)
//! against argmin's L-BFGS on the same frame (time here; final energies printed once).

use criterion::{Criterion, criterion_group, criterion_main};
use ndarray::{Array2, Array3};
use rainbake::bake::direction::{DirectionFinder, direction_vector};
use rainbake::bake::median::temporal_median;
use rainbake::bake::solve::{AlphaProblem, SolveSettings, solve, solve_alpha_lbfgs};
use rainbake::progress::NoProgress;
use std::hint::black_box;

/// SplitMix64 for reproducible synthetic clips.
struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// Streaks as thick line segments at `angle_deg` (crate convention D = (−sin θ, cos θ)).
fn streaks(w: usize, h: usize, angle_deg: f64, count: usize, rng: &mut Rng) -> Array2<f32> {
    let d = direction_vector(angle_deg);
    let mut a = Array2::<f32>::zeros((h, w));
    for _ in 0..count {
        let (cx, cy) = (rng.uniform() * w as f32, rng.uniform() * h as f32);
        let v = 0.3 + 0.5 * rng.uniform();
        let len = 30 + (rng.uniform() * 40.0) as i32;
        for t in -len / 2..len / 2 {
            for off in [-0.5f32, 0.5] {
                let x = cx + t as f32 * d[0] as f32 - off * d[1] as f32;
                let y = cy + t as f32 * d[1] as f32 + off * d[0] as f32;
                if x >= 0.0 && y >= 0.0 && (x as usize) < w && (y as usize) < h {
                    let p = &mut a[[y as usize, x as usize]];
                    *p = p.max(v);
                }
            }
        }
    }
    a
}

fn clip(w: usize, h: usize, k: usize) -> Vec<Array3<f32>> {
    let mut rng = Rng(7);
    let c = [0.85f32, 0.9, 0.95];
    let s = Array3::from_shape_fn((h, w, 3), |(y, x, j)| {
        0.25 + 0.1 * j as f32 + 0.1 * ((x as f32 / 90.0).sin() + (y as f32 / 70.0).cos())
    });
    (0..k)
        .map(|_| {
            let a = streaks(w, h, 12.0, 400, &mut rng);
            Array3::from_shape_fn((h, w, 3), |(y, x, j)| {
                let al = a[[y, x]];
                (1.0 - al) * s[[y, x, j]] + al * c[j] + 0.01 * (rng.uniform() - 0.5)
            })
        })
        .collect()
}

fn bench_median(c: &mut Criterion) {
    let frames = clip(640, 480, 20);
    c.bench_function("median_20x640x480", |b| {
        b.iter(|| black_box(temporal_median(black_box(&frames))))
    });
}

fn bench_direction(c: &mut Criterion) {
    let mut rng = Rng(11);
    let a = streaks(640, 480, 12.0, 400, &mut rng);
    let mut finder = DirectionFinder::new(640, 480);
    c.bench_function("direction_640x480", |b| {
        b.iter(|| black_box(finder.estimate(black_box(&a))))
    });
}

fn bench_solve(c: &mut Criterion) {
    let frames = clip(640, 480, 20);
    let settings = SolveSettings::default();
    let sol = solve(&frames, &settings, &NoProgress).unwrap();
    eprintln!(
        "solve 20×640×480: {} iterations (converged {}), E {:.3} → {:.3}, direction {:.2}° (conf {:.2}), C {:?}",
        sol.iterations,
        sol.converged,
        sol.energy[0].total,
        sol.energy.last().unwrap().total,
        sol.direction.angle_deg,
        sol.direction.confidence,
        sol.color
    );
    let mut group = c.benchmark_group("solve");
    group.sample_size(10);
    group.bench_function("solve_20x640x480", |b| {
        b.iter(|| black_box(solve(black_box(&frames), &settings, &NoProgress).unwrap()))
    });
    group.finish();
}

/// The α-step of one 160×120 frame: PSOR (the solver's kernel) vs argmin's L-BFGS with a
/// bound penalty, both from the same pointwise start.
fn bench_alpha_kernels(c: &mut Criterion) {
    let frames = clip(160, 120, 8);
    let median = temporal_median(&frames);
    let settings = SolveSettings::default();
    let p = AlphaProblem::new(
        &frames[0],
        &median,
        [0.85, 0.9, 0.95],
        direction_vector(12.0),
        &settings,
    );
    let start = p.pointwise();
    let psor = |sweeps: u32| {
        let mut a = start.clone();
        p.solve_psor(&mut a, sweeps, 0.0, settings.alpha_relaxation);
        a
    };
    let exact = psor(5000);
    let e_ref = p.cost(&exact);
    for sweeps in [12u32, 50] {
        eprintln!(
            "alpha 160×120: PSOR {sweeps} sweeps: q − q* = {:.3e}",
            p.cost(&psor(sweeps)) - e_ref
        );
    }
    for iters in [50u64, 200] {
        let lb = solve_alpha_lbfgs(&p, &start, iters, 1e4).unwrap();
        eprintln!(
            "alpha 160×120: L-BFGS {iters} iterations: q − q* = {:.3e}",
            p.cost(&lb) - e_ref
        );
    }
    let mut group = c.benchmark_group("alpha_step_160x120");
    group.sample_size(10);
    group.bench_function("psor_12_sweeps", |b| b.iter(|| black_box(psor(12))));
    group.bench_function("psor_50_sweeps", |b| b.iter(|| black_box(psor(50))));
    group.bench_function("argmin_lbfgs_50_iters", |b| {
        b.iter(|| black_box(solve_alpha_lbfgs(&p, &start, 50, 1e4).unwrap()))
    });
    group.bench_function("argmin_lbfgs_200_iters", |b| {
        b.iter(|| black_box(solve_alpha_lbfgs(&p, &start, 200, 1e4).unwrap()))
    });
    group.finish();
}

criterion_group!(
    benches,
    bench_median,
    bench_direction,
    bench_alpha_kernels,
    bench_solve
);
criterion_main!(benches);
