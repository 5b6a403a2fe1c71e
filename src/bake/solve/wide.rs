//! Plain loops compiled a second time for AVX2, taken where the processor has it.
//!
//! The crate builds for baseline x86-64, whose vectors are 128 bits wide; the solver's
//! sums over frames and mattes are plain Rust loops that the compiler vectorises. Run
//! through [`run`], the same loops are compiled again inside an AVX2 function, with vectors
//! twice as wide. The operations and their order are the Rust source's either way (Rust
//! never fuses a multiply and an add, nor reorders a floating-point sum, on its own), so
//! both builds give the same bits; `tests` checks it on the loops that use it.

use std::sync::OnceLock;

/// Whether this processor runs AVX2 (asked once).
pub(super) fn avx2() -> bool {
    static HAS: OnceLock<bool> = OnceLock::new();
    *HAS.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            std::is_x86_feature_detected!("avx2")
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    })
}

/// Runs `f`, compiled for AVX2 where the processor has it (`f` and what it calls with
/// `#[inline(always)]` are compiled into the AVX2 function), else as built.
#[inline(always)]
pub(super) fn run<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(test)]
    if tests::PLAIN.load(std::sync::atomic::Ordering::Relaxed) {
        return f();
    }
    #[cfg(target_arch = "x86_64")]
    if avx2() {
        // SAFETY: the processor has AVX2 (asked above).
        return unsafe { run_avx2(f) };
    }
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn run_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(test)]
pub(super) mod tests {
    use super::super::background::{BackgroundSystem, background_step_with};
    use super::super::energy::{Objective, Prior};
    use super::super::operator::DirectionalDifference;
    use super::super::problem::AlphaProblem;
    use ndarray::{Array2, Array3};
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicBool, Ordering};

    /// Makes [`super::run`] take the portable build (for every thread: the loops run on rayon's).
    /// Another test that runs meanwhile gets the same bits either way, which is the claim.
    pub(in super::super) static PLAIN: AtomicBool = AtomicBool::new(false);
    static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

    /// `f` with the AVX2 build, then with the portable one.
    fn both<R>(f: impl Fn() -> R) -> (R, R) {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let wide = f();
        PLAIN.store(true, Ordering::Relaxed);
        let plain = f();
        PLAIN.store(false, Ordering::Relaxed);
        (wide, plain)
    }

    fn val(seed: usize, i: usize) -> f32 {
        ((i * 7919 + seed * 104_729) % 1000) as f32 / 997.0
    }

    /// The loops run through [`super::run`] give the portable build's bits: ‖Gα‖², the S-step
    /// (its S and data term) and the α-step's b, on sizes with vector tails.
    #[test]
    fn avx2_builds_give_the_portable_bits() {
        if !super::avx2() {
            return;
        }
        for (w, h) in [(37usize, 29usize), (64, 9), (5, 3), (130, 17)] {
            let alpha: Vec<f32> = (0..w * h).map(|i| val(1, i)).collect();
            for d in [[0.0, 1.0], [-0.31, 0.95], [0.7, 0.71]] {
                let g = DirectionalDifference::new(d);
                let (a, b) = both(|| g.norm_sq(&alpha, w, h));
                assert_eq!(a.to_bits(), b.to_bits(), "norm_sq {w}×{h}");
            }
            let k = 4;
            let frames: Vec<Array3<f32>> = (0..k)
                .map(|f| {
                    Array3::from_shape_fn((h, w, 3), |(y, x, c)| val(f + 2, (y * w + x) * 3 + c))
                })
                .collect();
            let mattes: Vec<Array2<f32>> = (0..k)
                .map(|f| Array2::from_shape_fn((h, w), |(y, x)| 0.8 * val(f + 9, y * w + x)))
                .collect();
            let colors = vec![[0.8f32, 0.85, 0.9]; k];
            let start = Array3::from_shape_fn((h, w, 3), |(y, x, c)| val(20, (y * w + x) * 3 + c));
            let system = BackgroundSystem {
                lambda: 0.05,
                max_iterations: 5,
                tolerance: 1e-9,
            };
            let (a, b) = both(|| {
                let mut s = start.clone();
                let stats = background_step_with(&frames, &mattes, &colors, &mut s, &system);
                (s, stats.data)
            });
            assert_eq!(a.1.to_bits(), b.1.to_bits(), "S-step data term {w}×{h}");
            assert!(
                a.0.iter()
                    .zip(&b.0)
                    .all(|(x, y)| x.to_bits() == y.to_bits())
            );
            let nu: Vec<f32> = (0..w * h).map(|i| 0.1 * val(30, i)).collect();
            for prior in [
                Prior::None,
                Prior::Uniform(0.02),
                Prior::PerPixel(nu.into()),
            ] {
                let objective = Objective {
                    lambda: 0.05,
                    mu: 0.25,
                    epsilon: 1e-6,
                    prior,
                };
                let (a, b) = both(|| {
                    AlphaProblem::with_objective(&frames[1], &start, colors[1], d_of(), &objective)
                        .pointwise()
                });
                assert!(
                    a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "b {w}×{h}"
                );
            }
        }
    }

    fn d_of() -> [f64; 2] {
        [-0.2, 0.98]
    }
}
