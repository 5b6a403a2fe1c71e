//! `[effects.blur]`: separable Gaussian blur of the plate with σ in pixels (docs/math.md §6),
//! the CPU twin of `shaders/blur.wgsl`. Radius ⌈3σ⌉ (at least 1), weights
//! exp(−k²/2σ²) normalised to sum 1, borders replicated (OpenCV's BORDER_REPLICATE).

use ndarray::Array3;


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
        let r = ((3.0 * sigma).ceil() as i64).max(1);
        let raw: Vec<f64> = (-r..=r)
            .map(|k| (-((k * k) as f64) / (2.0 * sigma * sigma)).exp())
            .collect();
        let sum: f64 = raw.iter().sum();
        Blur {
            sigma,
            weights: raw.iter().map(|w| (w / sum) as f32).collect(),
        }
    }

    pub fn radius(&self) -> usize {
        self.weights.len() / 2
    }

    /// Blurs a linear RGB plate `(h, w, 3)`: along x, then along y.
    pub fn apply(&self, plate: &mut Array3<f32>) {
        let (h, w, _) = plate.dim();
        if h == 0 || w == 0 {
            return;
        }
        let src = plate.as_standard_layout().into_owned();
        let tmp = self.pass(src.as_slice().expect("standard layout"), w, h, true);
        let out = self.pass(&tmp, w, h, false);
        *plate = Array3::from_shape_vec((h, w, 3), out).expect("same shape");
    }

    /// One direction, taps summed from −r to r in f32 as the shader does.
    fn pass(&self, src: &[f32], w: usize, h: usize, horizontal: bool) -> Vec<f32> {
        use rayon::prelude::*;
        let r = self.radius() as i64;
        let mut dst = vec![0.0f32; w * h * 3];
        dst.par_chunks_mut(w * 3).enumerate().for_each(|(y, row)| {
            for x in 0..w {
                let mut acc = [0.0f32; 3];
                for k in -r..=r {
                    let (sx, sy) = if horizontal {
                        ((x as i64 + k).clamp(0, w as i64 - 1) as usize, y)
                    } else {
                        (x, (y as i64 + k).clamp(0, h as i64 - 1) as usize)
                    };
                    let j = (sy * w + sx) * 3;
                    let wt = self.weights[(k + r) as usize];
                    for c in 0..3 {
                        acc[c] += wt * src[j + c];
                    }
                }
                row[x * 3..x * 3 + 3].copy_from_slice(&acc);
            }
        });
        dst
    }
}
