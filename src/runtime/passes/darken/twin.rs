//! `[effects.darken]`: Starik–Werman scene colour (docs/math.md §6). The CPU twin of
//! `shaders/darken.wgsl`: `out = factor · ((1 − amount)·B + amount·T(B))`, with T(B) the
//! Rec. 709 luminance Y(B) of linear RGB (rain-soaked scenes look greyer and darker), or,
//! with a reference image, B's histogram transferred to the reference's channel by channel
//! ([`HistogramTarget`]), so a plate shot on a sunny day takes a grey day's colours.

use ndarray::Array3;
use std::sync::Arc;

/// The pass's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct Darken {
    /// 0 keeps the colour, 1 gives the target (luminance or matched histogram).
    pub amount: f32,
    /// Extra multiplicative darkening (1 = none).
    pub factor: f32,
    /// With a reference image: the histogram the plate is matched to.
    pub target: Option<Arc<HistogramTarget>>,
}

/// A reference image's colour distribution, per channel: its distinct values ascending
/// and their cumulative share of the pixels (the empirical quantile function).
#[derive(Clone, Debug, PartialEq)]
pub struct HistogramTarget {
    pub values: [Vec<f32>; 3],
    pub quantiles: [Vec<f64>; 3],
}

/// The histogram transfer of one plate, per channel: the plate's distinct values
/// ascending (`from`) and what each becomes (`to`). The GPU pass looks a value up by
/// binary search in `from`, which finds it exactly: the plate it reads is this plate.
#[derive(Clone, Debug, PartialEq)]
pub struct Lut {
    pub from: [Vec<f32>; 3],
    pub to: [Vec<f32>; 3],
}

/// Distinct values of `v` ascending and their cumulative share (sorts `v`).
fn distribution(v: &mut [f32]) -> (Vec<f32>, Vec<f64>) {
    v.sort_unstable_by(f32::total_cmp);
    let n = v.len() as f64;
    let (mut values, mut quantiles) = (Vec::new(), Vec::new());
    for (i, &x) in v.iter().enumerate() {
        if values.last() == Some(&x) {
            *quantiles.last_mut().expect("pushed with values") = (i + 1) as f64 / n;
        } else {
            values.push(x);
            quantiles.push((i + 1) as f64 / n);
        }
    }
    (values, quantiles)
}

fn channels(img: &Array3<f32>) -> [Vec<f32>; 3] {
    let mut c: [Vec<f32>; 3] = Default::default();
    for px in img.rows() {
        for j in 0..3 {
            c[j].push(px[j]);
        }
    }
    c
}

impl HistogramTarget {
    /// The distribution of a linear RGB image `(h, w, 3)` (non-empty, finite).
    pub fn new(reference: &Array3<f32>) -> HistogramTarget {
        let [mut r, mut g, mut b] = channels(reference);
        let (rv, rq) = distribution(&mut r);
        let (gv, gq) = distribution(&mut g);
        let (bv, bq) = distribution(&mut b);
        HistogramTarget {
            values: [rv, gv, bv],
            quantiles: [rq, gq, bq],
        }
    }

    /// Histogram matching as `skimage.exposure.match_histograms` does it: each distinct
    /// plate value goes to the reference value at the same cumulative share, linearly
    /// interpolated between the reference's distinct values (clamped at the ends).
    pub fn lut(&self, plate: &Array3<f32>) -> Lut {
        let mut from: [Vec<f32>; 3] = Default::default();
        let mut to: [Vec<f32>; 3] = Default::default();
        for (j, mut c) in channels(plate).into_iter().enumerate() {
            let (values, quantiles) = distribution(&mut c);
            let (tv, tq) = (&self.values[j], &self.quantiles[j]);
            to[j] = quantiles.iter().map(|&q| interp(q, tq, tv)).collect();
            from[j] = values;
        }
        Lut { from, to }
    }
}

/// `numpy.interp(x, xp, fp)` for ascending `xp`.
fn interp(x: f64, xp: &[f64], fp: &[f32]) -> f32 {
    let k = xp.partition_point(|&v| v < x);
    if k == 0 {
        return fp[0];
    }
    if k >= xp.len() {
        return fp[fp.len() - 1];
    }
    let (x0, x1) = (xp[k - 1], xp[k]);
    let (y0, y1) = (fp[k - 1] as f64, fp[k] as f64);
    (y0 + (x - x0) / (x1 - x0) * (y1 - y0)) as f32
}

impl Lut {
    /// What `x` (one of the plate's values in channel `j`) becomes.
    pub fn map(&self, j: usize, x: f32) -> f32 {
        let f = &self.from[j];
        let i = f.partition_point(|&v| v < x).min(f.len().saturating_sub(1));
        self.to[j].get(i).copied().unwrap_or(x)
    }
}

impl Darken {
    pub fn from_spec(
        spec: &super::table::DarkenSpec,
        target: Option<Arc<HistogramTarget>>,
    ) -> Darken {
        Darken {
            amount: spec.amount() as f32,
            factor: spec.factor as f32,
            target,
        }
    }

    /// Darkens a linear RGB plate `(h, w, 3)` in place.
    ///
    /// ```
    /// use rainbake::runtime::passes::darken::Darken;
    /// let mut p = ndarray::Array3::from_elem((1, 1, 3), 0.0f32);
    /// p[[0, 0, 1]] = 1.0; // pure green: Y = 0.7152
    /// Darken { amount: 1.0, factor: 0.5, target: None }.apply(&mut p);
    /// assert!((p[[0, 0, 0]] - 0.3576).abs() < 1e-6);
    /// ```
    pub fn apply(&self, plate: &mut Array3<f32>) {
        let keep = 1.0 - self.amount;
        if let Some(t) = &self.target {
            let lut = t.lut(plate);
            for mut px in plate.rows_mut() {
                for j in 0..3 {
                    // Same expression order as the WGSL.
                    let x = px[j];
                    px[j] = self.factor * (keep * x + self.amount * lut.map(j, x));
                }
            }
            return;
        }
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
