//! `[effects.blur]`: separable Gaussian blur of the plate with σ in pixels (docs/math.md §6),
//! the CPU twin of `shaders/blur.wgsl`. Radius ⌈3σ⌉ (at least 1), weights
//! exp(−k²/2σ²) normalised to sum 1, borders replicated (OpenCV's BORDER_REPLICATE).

use ndarray::Array3;

use crate::imageops::{Border, gaussian};

/// The pass's settings and its kernel.
#[derive(Clone, Debug, PartialEq)]
pub struct Blur {
    pub sigma: f64,
    /// 2·radius + 1 normalised taps, centre in the middle.
    pub weights: Vec<f32>,
}

impl Blur {
    /// ```
    /// let b = rainbake::runtime::passes::blur::Blur::new(1.0);
    /// assert_eq!(b.radius(), 3);
    /// assert!((b.weights.iter().sum::<f32>() - 1.0).abs() < 1e-6);
    /// ```
    pub fn new(sigma: f64) -> Blur {
        let r = gaussian::radius(sigma).max(1);
        Blur {
            sigma,
            weights: gaussian::kernel(sigma, r)
                .iter()
                .map(|&w| w as f32)
                .collect(),
        }
    }

    pub fn radius(&self) -> usize {
        self.weights.len() / 2
    }

    /// Blurs a linear RGB plate `(h, w, 3)`: along x, then along y, taps summed from −r to r
    /// in f32 as the shader does.
    pub fn apply(&self, plate: &mut Array3<f32>) {
        let (h, w, _) = plate.dim();
        if h == 0 || w == 0 {
            return;
        }
        // Along x then y, fused per band of rows and written over the plate (bit-identical
        // to the two passes).
        gaussian::convolve_xy_in_place(plate, &self.weights, Border::Replicate);
    }
}
