//! `[effects.fog]`: homogeneous rain fog (docs/math.md §6), the CPU twin of `shaders/fog.wgsl`.
//!
//! Over the plate: α_fog = 1 − exp(−ε d) with d the plate's depth (metres), so
//! `B_fog = (1 − α_fog)·B + α_fog·F`; a pixel with no surface is all fog. The fog colour F
//! defaults to the environment's average radiance, its l = 0 SH term times
//! Y_00 = 1/(2√π) (docs/math.md §4).
//!
//! On the rain: the strokes and splatters are veiled by the fog between them and the
//! eye: each stroke's α is multiplied by its transmittance exp(−ε z) at its own depth z,
//! and the faded stroke is laid over the fogged plate. (Exact would lay it over the fog
//! seen from the drop, not from the eye; the difference is α·T·(1 − T)·(F − B_behind),
//! small for thin, faint strokes.)

use crate::runtime::sim::Quad;
use ndarray::{Array2, Array3};

/// Depths at or above this mean "no surface" (the loader stores `f32::MAX`).
pub const NO_SURFACE: f32 = 3.0e38;

/// Y_00 = 1 / (2√π).
pub const Y00: f32 = 0.282_094_8;

/// The pass's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fog {
    /// ε, per metre.
    pub density: f32,
    /// F, linear RGB.
    pub color: [f32; 3],
}

impl Fog {
    /// The scene's fog; without a colour, the environment's average radiance e_00·Y_00.
    pub fn from_spec(spec: &super::table::FogSpec, env_sh: &[[f32; 3]]) -> Fog {
        let e0 = env_sh.first().copied().unwrap_or([0.0; 3]);
        Fog {
            density: spec.density as f32,
            color: spec.color.unwrap_or(e0.map(|v| (v * Y00).max(0.0))),
        }
    }

    /// α_fog of a depth (metres).
    #[inline]
    pub fn alpha(&self, d: f32) -> f32 {
        if d < NO_SURFACE {
            1.0 - (-self.density * d).exp()
        } else {
            1.0
        }
    }

    /// Fogs a linear RGB plate `(h, w, 3)` in place with its depth `(h, w)`.
    pub fn apply(&self, plate: &mut Array3<f32>, depth: &Array2<f32>) {
        for ((y, x), d) in depth.indexed_iter() {
            let a = self.alpha(*d);
            let keep = 1.0 - a;
            for c in 0..3 {
                plate[[y, x, c]] = keep * plate[[y, x, c]] + a * self.color[c];
            }
        }
    }

    /// The strokes seen through the fog: α × exp(−ε z) at each quad's own depth.
    pub fn veil(&self, quads: &mut [Quad]) {
        for q in quads {
            q.alpha_scale *= (-self.density * q.depth).exp();
        }
    }
}
