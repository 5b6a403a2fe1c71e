//! `[effects.darken]`: Starik–Werman scene colour (math.md §6). The CPU twin of
//! `shaders/darken.wgsl`: `out = factor · ((1 − amount)·B + amount·Y(B))`, with Y the
//! Rec. 709 luminance of linear RGB (rain-soaked scenes look greyer and darker).

use ndarray::Array3;

/// The WGSL of the pass.
pub const WGSL: &str = include_str!("../../../shaders/darken.wgsl");

/// The pass's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Darken {
    /// 0 keeps the colour, 1 gives the luminance.
    pub amount: f32,
    /// Extra multiplicative darkening (1 = none).
    pub factor: f32,
}

impl Darken {
    pub fn from_spec(spec: &crate::runtime::scene::DarkenSpec) -> Darken {
        Darken {
            amount: spec.amount as f32,
            factor: spec.factor as f32,
        }
    }

    /// Darkens a linear RGB plate `(h, w, 3)` in place.
    ///
    /// ```
    /// use rainbake::runtime::passes::darken::Darken;
    /// let mut p = ndarray::Array3::from_elem((1, 1, 3), 0.0f32);
    /// p[[0, 0, 1]] = 1.0; // pure green: Y = 0.7152
    /// Darken { amount: 1.0, factor: 0.5 }.apply(&mut p);
    /// assert!((p[[0, 0, 0]] - 0.3576).abs() < 1e-6);
    /// ```
    pub fn apply(&self, plate: &mut Array3<f32>) {
        let keep = 1.0 - self.amount;
        for mut px in plate.rows_mut() {
            let (r, g, b) = (px[0], px[1], px[2]);
            // Same expression order as the WGSL.
            let y = 0.2126 * r + 0.7152 * g + 0.0722 * b;
            px[0] = self.factor * (keep * r + self.amount * y);
            px[1] = self.factor * (keep * g + self.amount * y);
            px[2] = self.factor * (keep * b + self.amount * y);
        }
    }
}
