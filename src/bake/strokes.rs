//! Rain strokes from converged α mattes (docs/math.md §1, "After convergence ..."): rotate each
//! α_k so its rain direction is vertical, erode then dilate, blur vertically, then pick the
//! best individual strokes automatically and cut them into atlas cells.
//!
//! Conventions (shared with the rest of the crate, see ARCHITECTURE.md "Invariants"):
//! - α per frame is an `Array2<f32>` shaped (height, width), values in [0, 1].
//! - A direction angle θ is in degrees from vertical, positive clockwise on screen, in
//!   (−90°, 90°]. In pixel coordinates (x right, y down) the direction of fall is
//!   D = (−sin θ, cos θ): positive θ means the streak's top leans right.
//! - Radii given as `[usize; 2]` are `[x, y]` (horizontal, vertical).
//!
//! The operations are separate functions with plain inputs and outputs so each can be
//! compared with OpenCV / scikit-image (tests/strokes.rs, scripts/ref_morph.py).
//!
//! Why the score does not pick scene edges (static edges leak into α weakly):
//! 1. With `remove_static` (default) and three or more equally sized frames, the per-pixel
//!    temporal median of α is subtracted first. Rain is transient, so its median is ≈ 0;
//!    an edge that leaks into α in every frame is removed whatever its orientation.
//! 2. The opening uses a tall, narrow rectangle (default 1 × 5 px): a thin line that is not
//!    close to the rain direction has a vertical thickness below 5 px after rotation and
//!    disappears.
//! 3. A surviving component must be aligned with the rain (its centre line may tilt by at
//!    most `max_tilt_deg` from vertical), thin for its length (`min_elongation`), of one
//!    width along its length, and fully inside the frame.
//! 4. The score is proportional to the contrast of the component's peak α against its
//!    surroundings, so a weak leak ranks below real rain.

use ndarray::{Array2, Axis, Zip};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::progress::Progress;

/// Settings of the stroke extraction. Every field has a default (`#[serde(default)]`), so a
/// partial settings file is valid.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct StrokeSettings {
    /// How many strokes to keep over all frames (the paper's atlas holds 64).
    pub count: usize,
    /// Atlas cell width in pixels (default 16).
    pub cell_width: u32,
    /// Atlas cell height in pixels (default 64); the stroke runs vertically in it.
    pub cell_height: u32,
    /// Erosion rectangle half-sizes `[x, y]` in pixels: the rectangle is (2x+1) × (2y+1).
    /// Tall and narrow by default so that thin streaks survive but specks and lines across
    /// the rain do not.
    pub erode_radius: [usize; 2],
    /// Dilation rectangle half-sizes `[x, y]`, applied after the erosion.
    pub dilate_radius: [usize; 2],
    /// σ in pixels of the vertical Gaussian blur after the opening (0 disables it).
    pub blur_sigma: f32,
    /// A pixel of the smoothed α belongs to a stroke candidate when it exceeds this.
    pub threshold: f32,
    /// Shortest accepted stroke (its half-maximum length along the rain), in pixels.
    pub min_length_px: f32,
    /// Smallest accepted length / width ratio; wider components are blobs or merges.
    pub min_elongation: f32,
    /// Largest accepted tilt of a component's centre line from the rain direction, degrees.
    pub max_tilt_deg: f32,
    /// Smallest accepted contrast (peak smoothed α minus the mean α around the stroke).
    pub min_contrast: f32,
    /// A row of a component counts as "wide" when its run is at least this many times the
    /// component's median run width (and 2 px wider); components with more than 10% wide
    /// rows or more than 10% rows with two runs are merges of neighbouring streaks.
    pub merge_width_ratio: f32,
    /// Pixels of context kept around a stroke when it is cut out, and the radius within
    /// which α still belongs to the stroke (other strokes' α beyond it is masked out).
    pub margin_px: usize,
    /// A component with a pixel closer than this to the original frame's border (seen
    /// through the rotation) is cut off by the frame and rejected.
    pub border_px: usize,
    /// Subtract the per-pixel temporal median of α before anything else (needs three or
    /// more frames of one size; otherwise skipped with a note).
    pub remove_static: bool,
}

impl Default for StrokeSettings {
    fn default() -> Self {
        StrokeSettings {
            count: 64,
            cell_width: 16,
            cell_height: 64,
            erode_radius: [0, 2],
            dilate_radius: [0, 2],
            blur_sigma: 1.5,
            threshold: 0.1,
            min_length_px: 8.0,
            min_elongation: 3.0,
            max_tilt_deg: 5.0,
            min_contrast: 0.05,
            merge_width_ratio: 1.6,
            margin_px: 2,
            border_px: 2,
            remove_static: true,
        }
    }
}

/// A setting that makes extraction meaningless.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum StrokeSettingsError {
    #[error("stroke cell size {width}×{height} px: both must be at least 1")]
    EmptyCell { width: u32, height: u32 },
    #[error("stroke setting `{name}` = {value} is not a finite number ≥ 0")]
    BadNumber { name: &'static str, value: f32 },
}

impl StrokeSettings {
    /// Checks the settings; [`extract_strokes`] returns no strokes (with a note) when this fails.
    pub fn validate(&self) -> Result<(), StrokeSettingsError> {
        if self.cell_width == 0 || self.cell_height == 0 {
            return Err(StrokeSettingsError::EmptyCell {
                width: self.cell_width,
                height: self.cell_height,
            });
        }
        for (name, value) in [
            ("blur_sigma", self.blur_sigma),
            ("threshold", self.threshold),
            ("min_length_px", self.min_length_px),
            ("min_elongation", self.min_elongation),
            ("max_tilt_deg", self.max_tilt_deg),
            ("min_contrast", self.min_contrast),
            ("merge_width_ratio", self.merge_width_ratio),
        ] {
            if !value.is_finite() || value < 0.0 {
                return Err(StrokeSettingsError::BadNumber { name, value });
            }
        }
        Ok(())
    }
}

/// One stroke cut out of a frame's α, ready for the atlas.
#[derive(Clone, Debug)]
pub struct Stroke {
    /// The matte, `cell_height × cell_width`, from the smoothed α (not the binary mask).
    pub matte: Array2<f32>,
    /// Index of the frame it came from.
    pub source_frame: usize,
    /// Its α-weighted centre (x, y) in the original frame's pixels.
    pub source_position: [f32; 2],
    /// Length along the rain: the span over which its line density (α summed across the
    /// stroke) is at least half of its typical (90th percentile) value, in pixels.
    pub length_px: f32,
    /// Width across the rain: the span over which the column sums (α summed along the
    /// stroke) are at least half of their maximum, in pixels.
    pub width_px: f32,
    /// Largest smoothed α in the stroke.
    pub peak_alpha: f32,
    /// The ranking score (see [`Candidate::score`]); higher is better.
    pub score: f32,
}

/// Why a connected component was not accepted as a stroke.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Verdict {
    Accepted,
    /// Within `border_px` of the original frame's border: the stroke may be cut off.
    TouchesBorder,
    /// Shorter than `min_length_px`.
    TooShort,
    /// Two streaks joined: several runs per row, wide rows, or two peaks across the stroke.
    Merged,
    /// Not thin enough for its length (`min_elongation`).
    NotElongated,
    /// Its centre line leans away from the rain direction by more than `max_tilt_deg`.
    Tilted,
    /// Peak α too close to the α around it (`min_contrast`).
    LowContrast,
}

/// A measured connected component of one frame, accepted or not. Positions and sizes are in
/// the rotated frame (rain vertical) except `source_position`.
#[derive(Clone, Debug)]
pub struct Candidate {
    pub frame: usize,
    pub verdict: Verdict,
    /// α-weighted centre (x, y) in the original frame.
    pub source_position: [f32; 2],
    /// α-weighted centre (x, y) in the rotated frame.
    pub rotated_position: [f32; 2],
    /// Bounding box in the rotated frame: `[x0, y0, x1, y1]`, inclusive.
    pub bbox: [usize; 4],
    pub pixel_count: usize,
    pub length_px: f32,
    pub width_px: f32,
    pub elongation: f32,
    /// Tilt of the centre line from vertical in the rotated frame, degrees.
    pub tilt_deg: f32,
    pub peak_alpha: f32,
    /// Mean α (after static removal, before the opening) in a ring around the stroke.
    pub surround_alpha: f32,
    /// Ranking score (docs/math.md §11), 0 unless accepted:
    /// `contrast · E/(E + min_elongation) · sqrt(min(L / cell_height, 1)) · (1 − ½|tilt|/max_tilt)`
    /// with E the elongation and L the length: high contrast first, then thin, long enough
    /// to fill a cell without much stretching, and straight.
    pub score: f32,
}

/// The exact geometry of [`rotate`]: the output canvas is expanded to hold the whole frame.
///
/// With c = cos θ, s = sin θ, source centre (cx, cy) = ((w−1)/2, (h−1)/2) and output centre
/// (cx', cy') = ((W−1)/2, (H−1)/2), a source pixel (x, y) lands at
/// `x' = c(x−cx) + s(y−cy) + cx'`, `y' = −s(x−cx) + c(y−cy) + cy'`, which maps
/// D = (−sin θ, cos θ) to (0, 1). This is OpenCV's `getRotationMatrix2D(centre, θ, 1)`
/// plus the centre shift. W = ⌈w|c| + h|s|⌉, H = ⌈w|s| + h|c|⌉.
#[derive(Clone, Copy, Debug)]
pub struct Rotation {
    /// Angle used (non-finite angles become 0).
    pub angle_deg: f64,
    /// Source (height, width).
    pub source_dim: (usize, usize),
    /// Output (height, width).
    pub rotated_dim: (usize, usize),
    cos: f64,
    sin: f64,
    src_centre: (f64, f64),
    dst_centre: (f64, f64),
}

impl Rotation {
    /// Geometry for a `height × width` frame whose rain falls at `angle_deg`.
    ///
    /// ```
    /// use rainbake::bake::strokes::Rotation;
    /// let r = Rotation::new(10, 20, 90.0);
    /// assert_eq!(r.rotated_dim, (20, 10));
    /// ```
    pub fn new(height: usize, width: usize, angle_deg: f64) -> Rotation {
        let angle_deg = if angle_deg.is_finite() {
            angle_deg
        } else {
            0.0
        };
        let (sin, cos) = angle_deg.to_radians().sin_cos();
        let (h, w) = (height as f64, width as f64);
        // The epsilon keeps 90° (cos ≈ 6e-17) from growing the canvas by one pixel.
        let out_w = if width == 0 || height == 0 {
            0
        } else {
            ((w * cos.abs() + h * sin.abs() - 1e-6).ceil() as usize).max(1)
        };
        let out_h = if width == 0 || height == 0 {
            0
        } else {
            ((w * sin.abs() + h * cos.abs() - 1e-6).ceil() as usize).max(1)
        };
        Rotation {
            angle_deg,
            source_dim: (height, width),
            rotated_dim: (out_h, out_w),
            cos,
            sin,
            src_centre: ((w - 1.0) / 2.0, (h - 1.0) / 2.0),
            dst_centre: ((out_w as f64 - 1.0) / 2.0, (out_h as f64 - 1.0) / 2.0),
        }
    }

    /// Original-frame pixel coordinates → rotated-frame coordinates.
    pub fn to_rotated(&self, x: f64, y: f64) -> (f64, f64) {
        let (dx, dy) = (x - self.src_centre.0, y - self.src_centre.1);
        (
            self.cos * dx + self.sin * dy + self.dst_centre.0,
            -self.sin * dx + self.cos * dy + self.dst_centre.1,
        )
    }

    /// Rotated-frame coordinates → original-frame pixel coordinates.
    pub fn to_original(&self, x: f64, y: f64) -> (f64, f64) {
        let (dx, dy) = (x - self.dst_centre.0, y - self.dst_centre.1);
        (
            self.cos * dx - self.sin * dy + self.src_centre.0,
            self.sin * dx + self.cos * dy + self.src_centre.1,
        )
    }

    /// Whether a rotated-frame point sees the original frame at least `margin` pixels away
    /// from its border (rotation keeps distances, so this is the distance in either frame).
    pub fn is_inside(&self, x: f64, y: f64, margin: f64) -> bool {
        let (sx, sy) = self.to_original(x, y);
        let (h, w) = self.source_dim;
        sx >= margin
            && sy >= margin
            && sx <= w as f64 - 1.0 - margin
            && sy <= h as f64 - 1.0 - margin
    }
}

/// Rotates α about its centre so that rain falling at `angle_deg` becomes vertical.
///
/// Output size: expanded to hold the whole frame ([`Rotation`] gives the exact mapping).
/// Interpolation: bilinear in f64 coordinates, each tap outside the frame counts as 0
/// (like `cv2.warpAffine(..., BORDER_CONSTANT, 0)` and `skimage.transform.warp(order=1,
/// mode="constant")`). An angle of 0 returns an exact copy.
///
/// ```
/// use ndarray::Array2;
/// use rainbake::bake::strokes::rotate;
/// let a = Array2::<f32>::ones((4, 6));
/// assert_eq!(rotate(&a, 0.0), a);
/// assert_eq!(rotate(&a, 90.0).dim(), (6, 4));
/// ```
pub fn rotate(alpha: &Array2<f32>, angle_deg: f64) -> Array2<f32> {
    let (h, w) = alpha.dim();
    let rot = Rotation::new(h, w, angle_deg);
    let mut out = Array2::<f32>::zeros(rot.rotated_dim);
    if h == 0 || w == 0 {
        return out;
    }
    let tap = |x: i64, y: i64| -> f64 {
        if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
            alpha[[y as usize, x as usize]] as f64
        } else {
            0.0
        }
    };
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(yo, mut row)| {
            for (xo, v) in row.iter_mut().enumerate() {
                let (sx, sy) = rot.to_original(xo as f64, yo as f64);
                if sx <= -1.0 || sy <= -1.0 || sx >= w as f64 || sy >= h as f64 {
                    continue;
                }
                let (x0, y0) = (sx.floor(), sy.floor());
                let (fx, fy) = (sx - x0, sy - y0);
                let (x0, y0) = (x0 as i64, y0 as i64);
                let top = tap(x0, y0) * (1.0 - fx) + tap(x0 + 1, y0) * fx;
                let bottom = tap(x0, y0 + 1) * (1.0 - fx) + tap(x0 + 1, y0 + 1) * fx;
                *v = (top * (1.0 - fy) + bottom * fy) as f32;
            }
        });
    out
}

/// Running min (or max) over windows of `2r+1` samples, pixels outside ignored, in O(1) per
/// sample (van Herk / Gil–Werman: block prefix and suffix extrema).
fn extremum_1d(src: &[f32], r: usize, take_max: bool, out: &mut [f32]) {
    let n = src.len();
    if r == 0 || n == 0 {
        out.copy_from_slice(src);
        return;
    }
    let k = 2 * r + 1;
    let (ident, op): (f32, fn(f32, f32) -> f32) = if take_max {
        (f32::NEG_INFINITY, f32::max)
    } else {
        (f32::INFINITY, f32::min)
    };
    // Padded signal: r identities, the data, then identities up to a whole number of blocks.
    let padded_len = (n + 2 * r).div_ceil(k) * k;
    let at = |i: usize| -> f32 {
        if i >= r && i - r < n {
            src[i - r]
        } else {
            ident
        }
    };
    let padded: Vec<f32> = (0..padded_len).map(at).collect();
    let mut g = padded.clone();
    let mut hbuf = padded;
    for block in g.chunks_mut(k) {
        for i in 1..block.len() {
            block[i] = op(block[i - 1], block[i]);
        }
    }
    for block in hbuf.chunks_mut(k) {
        for i in (0..block.len() - 1).rev() {
            block[i] = op(block[i + 1], block[i]);
        }
    }
    for (i, o) in out.iter_mut().enumerate() {
        // Window over padded[i ..= i + 2r] is centred on data sample i.
        *o = op(hbuf[i], g[i + 2 * r]);
    }
}

fn rank_filter(
    alpha: &Array2<f32>,
    radius_x: usize,
    radius_y: usize,
    take_max: bool,
) -> Array2<f32> {
    let mut tmp = alpha.clone();
    if radius_x > 0 {
        Zip::from(tmp.lanes_mut(Axis(1)))
            .and(alpha.lanes(Axis(1)))
            .par_for_each(|mut o, i| {
                let src: Vec<f32> = i.to_vec();
                let mut dst = vec![0.0; src.len()];
                extremum_1d(&src, radius_x, take_max, &mut dst);
                o.assign(&ndarray::ArrayView1::from(&dst));
            });
    }
    if radius_y > 0 {
        let mid = tmp.clone();
        Zip::from(tmp.lanes_mut(Axis(0)))
            .and(mid.lanes(Axis(0)))
            .par_for_each(|mut o, i| {
                let src: Vec<f32> = i.to_vec();
                let mut dst = vec![0.0; src.len()];
                extremum_1d(&src, radius_y, take_max, &mut dst);
                o.assign(&ndarray::ArrayView1::from(&dst));
            });
    }
    tmp
}

/// Grey-level erosion: the minimum over a (2·radius_x+1) × (2·radius_y+1) rectangle.
/// Pixels outside the image are ignored (the same as OpenCV's default border for
/// `cv2.erode`). Separable, O(1) per pixel (van Herk / Gil–Werman).
///
/// ```
/// use ndarray::array;
/// use rainbake::bake::strokes::erode;
/// let a = array![[1.0f32, 0.5, 1.0, 1.0]];
/// assert_eq!(erode(&a, 1, 0), array![[0.5f32, 0.5, 0.5, 1.0]]);
/// ```
pub fn erode(alpha: &Array2<f32>, radius_x: usize, radius_y: usize) -> Array2<f32> {
    rank_filter(alpha, radius_x, radius_y, false)
}

/// Grey-level dilation: the maximum over a (2·radius_x+1) × (2·radius_y+1) rectangle,
/// pixels outside ignored (OpenCV's default border for `cv2.dilate`).
///
/// ```
/// use ndarray::array;
/// use rainbake::bake::strokes::dilate;
/// let a = array![[0.0f32], [0.25], [0.0], [0.0]];
/// assert_eq!(dilate(&a, 0, 1), array![[0.25f32], [0.25], [0.25], [0.0]]);
/// ```
pub fn dilate(alpha: &Array2<f32>, radius_x: usize, radius_y: usize) -> Array2<f32> {
    rank_filter(alpha, radius_x, radius_y, true)
}

/// OpenCV's BORDER_REFLECT_101 index (`gfedcb|abcdefgh|gfedcba`), repeated for windows
/// wider than the signal.
fn reflect_101(mut p: i64, len: usize) -> usize {
    let len = len as i64;
    if len == 1 {
        return 0;
    }
    while p < 0 || p >= len {
        if p < 0 {
            p = -p;
        } else {
            p = 2 * len - 2 - p;
        }
    }
    p as usize
}

/// Radius of the Gaussian kernel used by [`vertical_blur`]: ⌈3σ⌉ (0 when σ ≤ 0 or not finite).
pub fn blur_radius(sigma: f32) -> usize {
    if sigma.is_finite() && sigma > 0.0 {
        (3.0 * sigma as f64).ceil() as usize
    } else {
        0
    }
}

/// Gaussian blur along y only, σ in pixels, kernel radius [`blur_radius`] = ⌈3σ⌉, weights
/// normalised to sum 1, borders reflect-101 (OpenCV's default). σ ≤ 0 or non-finite returns
/// a copy. Accumulates in f64.
///
/// ```
/// use ndarray::Array2;
/// use rainbake::bake::strokes::vertical_blur;
/// let a = Array2::<f32>::from_elem((9, 3), 0.5);
/// let b = vertical_blur(&a, 1.0);
/// assert!(b.iter().all(|v| (v - 0.5).abs() < 1e-6));
/// ```
pub fn vertical_blur(alpha: &Array2<f32>, sigma: f32) -> Array2<f32> {
    let r = blur_radius(sigma);
    let (h, _) = alpha.dim();
    if r == 0 || h == 0 {
        return alpha.clone();
    }
    let s = sigma as f64;
    let mut kernel: Vec<f64> = (-(r as i64)..=r as i64)
        .map(|i| (-(i * i) as f64 / (2.0 * s * s)).exp())
        .collect();
    let total: f64 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= total);
    let mut out = Array2::<f32>::zeros(alpha.dim());
    Zip::from(out.lanes_mut(Axis(0)))
        .and(alpha.lanes(Axis(0)))
        .par_for_each(|mut o, col| {
            for (y, v) in o.iter_mut().enumerate() {
                let mut acc = 0.0f64;
                for (j, k) in kernel.iter().enumerate() {
                    let p = reflect_101(y as i64 + j as i64 - r as i64, h);
                    acc += k * col[p] as f64;
                }
                *v = acc as f32;
            }
        });
    out
}

/// Connected components of `mask` with 8-connectivity. Returns the label image (0 =
/// background, components 1..=n numbered in raster order of their first pixel) and n.
/// The partition equals `skimage.measure.label(mask, connectivity=2)`.
///
/// ```
/// use ndarray::array;
/// use rainbake::bake::strokes::label_components;
/// let m = array![[true, false, false], [false, true, false], [false, false, false], [true, true, false]];
/// let (labels, n) = label_components(&m);
/// assert_eq!(n, 2);
/// assert_eq!(labels[[1, 1]], 1);
/// assert_eq!(labels[[3, 0]], 2);
/// ```
pub fn label_components(mask: &Array2<bool>) -> (Array2<u32>, u32) {
    let (h, w) = mask.dim();
    let mut labels = Array2::<u32>::zeros((h, w));
    let mut next = 0u32;
    let mut stack: Vec<(usize, usize)> = Vec::new();
    for y in 0..h {
        for x in 0..w {
            if !mask[[y, x]] || labels[[y, x]] != 0 {
                continue;
            }
            next += 1;
            labels[[y, x]] = next;
            stack.push((y, x));
            while let Some((cy, cx)) = stack.pop() {
                for ny in cy.saturating_sub(1)..=(cy + 1).min(h - 1) {
                    for nx in cx.saturating_sub(1)..=(cx + 1).min(w - 1) {
                        if mask[[ny, nx]] && labels[[ny, nx]] == 0 {
                            labels[[ny, nx]] = next;
                            stack.push((ny, nx));
                        }
                    }
                }
            }
        }
    }
    (labels, next)
}

/// α with non-finite values as 0 and everything clamped to [0, 1].
fn sanitize(alpha: &Array2<f32>) -> Array2<f32> {
    alpha.mapv(|v| {
        if v.is_finite() {
            v.clamp(0.0, 1.0)
        } else {
            0.0
        }
    })
}

/// Per-pixel temporal median, subtracted and clamped at 0 (see the module notes, point 1).
fn remove_static(frames: &[Array2<f32>]) -> Vec<Array2<f32>> {
    let dim = frames[0].dim();
    let k = frames.len();
    let mut median = Array2::<f32>::zeros(dim);
    median
        .axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut row)| {
            let mut buf = vec![0.0f32; k];
            for (x, m) in row.iter_mut().enumerate() {
                for (b, f) in buf.iter_mut().zip(frames) {
                    *b = f[[y, x]];
                }
                buf.sort_unstable_by(f32::total_cmp);
                *m = if k % 2 == 1 {
                    buf[k / 2]
                } else {
                    0.5 * (buf[k / 2 - 1] + buf[k / 2])
                };
            }
        });
    frames
        .par_iter()
        .map(|f| {
            let mut d = f - &median;
            d.mapv_inplace(|v| v.max(0.0));
            d
        })
        .collect()
}

/// One frame after rotation, opening and blur: everything measurement and cutting need.
struct Prepared {
    rot: Rotation,
    /// Rotated α before the opening (static removal applied).
    raw: Array2<f32>,
    /// Rotated, opened, blurred α.
    smooth: Array2<f32>,
    labels: Array2<u32>,
    /// Pixels of each component (index = label − 1), in raster order.
    components: Vec<Vec<(usize, usize)>>,
}

fn prepare(alpha: &Array2<f32>, angle_deg: f64, settings: &StrokeSettings) -> Prepared {
    let (h, w) = alpha.dim();
    let rot = Rotation::new(h, w, angle_deg);
    let raw = rotate(alpha, rot.angle_deg);
    let [ex, ey] = settings.erode_radius;
    let [dx, dy] = settings.dilate_radius;
    let opened = dilate(&erode(&raw, ex, ey), dx, dy);
    let smooth = vertical_blur(&opened, settings.blur_sigma);
    let mask = smooth.mapv(|v| v > settings.threshold);
    let (labels, n) = label_components(&mask);
    let mut components = vec![Vec::new(); n as usize];
    for ((y, x), &l) in labels.indexed_iter() {
        if l > 0 {
            components[l as usize - 1].push((y, x));
        }
    }
    Prepared {
        rot,
        raw,
        smooth,
        labels,
        components,
    }
}

fn measure(p: &Prepared, label: usize, frame: usize, settings: &StrokeSettings) -> Candidate {
    let pixels = &p.components[label];
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for &(y, x) in pixels {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let rows = y1 - y0 + 1;
    let cols = x1 - x0 + 1;
    let mut line_density = vec![0.0f64; rows];
    let mut row_moment = vec![0.0f64; rows];
    let mut row_width = vec![0usize; rows];
    let mut row_runs = vec![0usize; rows];
    let mut col_sum = vec![0.0f64; cols];
    let mut last_x: Vec<Option<usize>> = vec![None; rows];
    let (mut mass, mut mx, mut my, mut peak) = (0.0f64, 0.0f64, 0.0f64, 0.0f32);
    let mut touches_border = false;
    let margin = settings.border_px as f64;
    for &(y, x) in pixels {
        let a = p.smooth[[y, x]];
        let av = a as f64;
        let r = y - y0;
        line_density[r] += av;
        row_moment[r] += av * x as f64;
        row_width[r] += 1;
        // Raster order: pixels of a row arrive left to right, so a gap starts a new run.
        if last_x[r].is_none_or(|lx| x != lx + 1) {
            row_runs[r] += 1;
        }
        last_x[r] = Some(x);
        col_sum[x - x0] += av;
        mass += av;
        mx += av * x as f64;
        my += av * y as f64;
        peak = peak.max(a);
        if !touches_border && !p.rot.is_inside(x as f64, y as f64, margin) {
            touches_border = true;
        }
    }
    let (cx, cy) = if mass > 0.0 {
        (mx / mass, my / mass)
    } else {
        ((x0 + x1) as f64 / 2.0, (y0 + y1) as f64 / 2.0)
    };

    // Length: half-maximum span of the line density, the maximum taken as its 90th
    // percentile so one bright row does not shorten the stroke.
    let mut sorted = line_density.clone();
    sorted.sort_unstable_by(f64::total_cmp);
    let reference = sorted[((rows - 1) as f64 * 0.9).round() as usize];
    // The shared definition (pack::atlas::half_max_span), so the manifest's source
    // lengths and the renderer's cell lengths are measured alike.
    let length_px = crate::pack::atlas::half_max_span(&line_density, reference);
    // Width: the half-maximum span of the column sums (α summed along the stroke).
    let col_max = col_sum.iter().cloned().fold(0.0, f64::max);
    let width_px = if col_max > 0.0 {
        crate::pack::atlas::half_max_span(&col_sum, col_max)
    } else {
        cols as f64
    };
    let elongation = if width_px > 0.0 {
        length_px / width_px
    } else {
        0.0
    };

    // Tilt: weighted least-squares slope of the row centroids x(y).
    let (mut sw, mut sy, mut sx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for r in 0..rows {
        let wgt = line_density[r];
        if wgt <= 0.0 {
            continue;
        }
        let xc = row_moment[r] / wgt;
        let yy = (y0 + r) as f64;
        sw += wgt;
        sy += wgt * yy;
        sx += wgt * xc;
        syy += wgt * yy * yy;
        sxy += wgt * yy * xc;
    }
    let var_y = syy * sw - sy * sy;
    let slope = if var_y > 1e-9 * sw * sw {
        (sxy * sw - sx * sy) / var_y
    } else {
        0.0
    };
    let tilt_deg = slope.atan().to_degrees();

    // Merges: rows with two runs, rows much wider than usual, or two peaks across.
    let mut widths = row_width.clone();
    widths.sort_unstable();
    let median_width = widths[rows / 2] as f64;
    let wide_limit = (settings.merge_width_ratio as f64 * median_width).max(median_width + 2.0);
    let wide_rows = row_width
        .iter()
        .filter(|&&w| w as f64 >= wide_limit)
        .count();
    let split_rows = row_runs.iter().filter(|&&n| n > 1).count();
    let two_peaks = has_two_peaks(&col_sum);
    let merged =
        wide_rows as f64 > 0.1 * rows as f64 || split_rows as f64 > 0.1 * rows as f64 || two_peaks;

    let surround_alpha = surround(p, [x0, y0, x1, y1], settings.margin_px + 2);
    let contrast = (peak - surround_alpha).max(0.0);

    let verdict = if touches_border {
        Verdict::TouchesBorder
    } else if (length_px as f32) < settings.min_length_px {
        Verdict::TooShort
    } else if merged {
        Verdict::Merged
    } else if (elongation as f32) < settings.min_elongation {
        Verdict::NotElongated
    } else if tilt_deg.abs() as f32 > settings.max_tilt_deg {
        Verdict::Tilted
    } else if contrast < settings.min_contrast {
        Verdict::LowContrast
    } else {
        Verdict::Accepted
    };
    let score = if verdict == Verdict::Accepted {
        let e = elongation as f32;
        let shape = e / (e + settings.min_elongation.max(1e-3));
        let fill = (length_px as f32 / settings.cell_height as f32)
            .min(1.0)
            .sqrt();
        let straight = if settings.max_tilt_deg > 0.0 {
            1.0 - 0.5 * (tilt_deg.abs() as f32 / settings.max_tilt_deg)
        } else {
            1.0
        };
        contrast * shape * fill * straight
    } else {
        0.0
    };
    let (ox, oy) = p.rot.to_original(cx, cy);
    Candidate {
        frame,
        verdict,
        source_position: [ox as f32, oy as f32],
        rotated_position: [cx as f32, cy as f32],
        bbox: [x0, y0, x1, y1],
        pixel_count: pixels.len(),
        length_px: length_px as f32,
        width_px: width_px as f32,
        elongation: elongation as f32,
        tilt_deg: tilt_deg as f32,
        peak_alpha: peak,
        surround_alpha,
        score,
    }
}

/// Whether a cross profile has two maxima with a dip below 70% of the smaller one between.
fn has_two_peaks(profile: &[f64]) -> bool {
    let n = profile.len();
    if n < 3 {
        return false;
    }
    let global = profile.iter().cloned().fold(0.0, f64::max);
    let mut peaks = Vec::new();
    for i in 0..n {
        let left = if i > 0 {
            profile[i - 1]
        } else {
            f64::NEG_INFINITY
        };
        let right = if i + 1 < n {
            profile[i + 1]
        } else {
            f64::NEG_INFINITY
        };
        if profile[i] >= left && profile[i] > right && profile[i] >= 0.3 * global {
            peaks.push(i);
        }
    }
    for pair in peaks.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let dip = profile[a..=b].iter().cloned().fold(f64::INFINITY, f64::min);
        if dip < 0.7 * profile[a].min(profile[b]) {
            return true;
        }
    }
    false
}

/// Mean pre-opening α over the pixels of a ring `grow` pixels around the bounding box that
/// belong to no component and see the original frame.
fn surround(p: &Prepared, bbox: [usize; 4], grow: usize) -> f32 {
    let (h, w) = p.raw.dim();
    let [x0, y0, x1, y1] = bbox;
    let (gx0, gy0) = (x0.saturating_sub(grow), y0.saturating_sub(grow));
    let (gx1, gy1) = ((x1 + grow).min(w - 1), (y1 + grow).min(h - 1));
    let (mut sum, mut n) = (0.0f64, 0usize);
    for y in gy0..=gy1 {
        for x in gx0..=gx1 {
            let inner = x >= x0 && x <= x1 && y >= y0 && y <= y1;
            if inner || p.labels[[y, x]] != 0 || !p.rot.is_inside(x as f64, y as f64, 0.0) {
                continue;
            }
            sum += p.raw[[y, x]] as f64;
            n += 1;
        }
    }
    if n > 0 { (sum / n as f64) as f32 } else { 0.0 }
}

/// Bilinear sample of `a` at (x, y), zero outside.
fn sample(a: &Array2<f32>, x: f64, y: f64) -> f64 {
    let (h, w) = a.dim();
    let (xf, yf) = (x.floor(), y.floor());
    let (fx, fy) = (x - xf, y - yf);
    let (xi, yi) = (xf as i64, yf as i64);
    let tap = |x: i64, y: i64| -> f64 {
        if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
            a[[y as usize, x as usize]] as f64
        } else {
            0.0
        }
    };
    let top = tap(xi, yi) * (1.0 - fx) + tap(xi + 1, yi) * fx;
    let bottom = tap(xi, yi + 1) * (1.0 - fx) + tap(xi + 1, yi + 1) * fx;
    top * (1.0 - fy) + bottom * fy
}

/// Cuts a candidate out of its prepared frame into a `cell_height × cell_width` matte.
///
/// Vertically the component's rows plus `margin_px` above and below are stretched (or
/// shrunk) to the cell height; horizontally pixels keep their size (so the matte's width is
/// the stroke's true width) unless the cut is wider than the cell, which then shrinks it to
/// fit; the stroke's centre sits at the cell's centre. When a cell pixel covers more than
/// one source pixel it averages ⌈1/scale⌉ bilinear samples per axis (area-like). α beyond
/// `margin_px` of the component (neighbouring strokes) is masked out.
fn cut(p: &Prepared, label: usize, c: &Candidate, settings: &StrokeSettings) -> Array2<f32> {
    let (cw, ch) = (settings.cell_width as usize, settings.cell_height as usize);
    let m = settings.margin_px;
    let [x0, y0, x1, y1] = c.bbox;
    let crop_h = (y1 - y0 + 1 + 2 * m) as f64;
    let crop_w = (x1 - x0 + 1 + 2 * m) as f64;
    let sy = ch as f64 / crop_h;
    let sx = (cw as f64 / crop_w).min(1.0);
    let cx = c.rotated_position[0] as f64;
    let top = y0 as f64 - m as f64 - 0.5;

    // Local window holding the cell's footprint and the component with its margin.
    let (h, w) = p.smooth.dim();
    let half_span = cw as f64 / (2.0 * sx);
    let lx0 = ((cx - half_span).floor() as i64 - 1)
        .min(x0 as i64 - m as i64 - 1)
        .max(0) as usize;
    let lx1 = (((cx + half_span).ceil() as i64 + 1).max((x1 + m + 1) as i64) as usize).min(w - 1);
    let ly0 = y0.saturating_sub(m + 1);
    let ly1 = (y1 + m + 1).min(h - 1);
    let mut own = Array2::<f32>::zeros((ly1 - ly0 + 1, lx1 - lx0 + 1));
    for &(y, x) in &p.components[label] {
        own[[y - ly0, x - lx0]] = 1.0;
    }
    let own = dilate(&own, m, m);
    let mut local = p.smooth.slice(ndarray::s![ly0..=ly1, lx0..=lx1]).to_owned();
    local.zip_mut_with(&own, |a, &k| *a *= k);

    let nx = (1.0 / sx).ceil().max(1.0) as usize;
    let ny = (1.0 / sy).ceil().max(1.0) as usize;
    let mut matte = Array2::<f32>::zeros((ch, cw));
    for ((v, u), out) in matte.indexed_iter_mut() {
        let mut acc = 0.0;
        for j in 0..ny {
            let fy = (v as f64 + (j as f64 + 0.5) / ny as f64) / sy;
            let y = top + fy;
            for i in 0..nx {
                let fx = (u as f64 + (i as f64 + 0.5) / nx as f64 - cw as f64 / 2.0) / sx;
                let x = cx + fx;
                acc += sample(&local, x - lx0 as f64, y - ly0 as f64);
            }
        }
        *out = ((acc / (nx * ny) as f64) as f32).clamp(0.0, 1.0);
    }
    matte
}

/// Measures every connected component of one frame (rotation, opening, blur, threshold and
/// labelling as in [`extract_strokes`]), accepted or not, so a caller (an artist's override,
/// a report) can see why each was kept or rejected. `alpha` is used as given (no static
/// removal, which needs the whole clip).
///
/// ```
/// use ndarray::Array2;
/// use rainbake::bake::strokes::{frame_candidates, StrokeSettings};
/// let a = Array2::<f32>::zeros((32, 32));
/// assert!(frame_candidates(&a, 0.0, 0, &StrokeSettings::default()).is_empty());
/// ```
pub fn frame_candidates(
    alpha: &Array2<f32>,
    angle_deg: f64,
    frame: usize,
    settings: &StrokeSettings,
) -> Vec<Candidate> {
    let p = prepare(&sanitize(alpha), angle_deg, settings);
    (0..p.components.len())
        .map(|l| measure(&p, l, frame, settings))
        .collect()
}

/// Sanitised α with its per-pixel temporal median subtracted (clamped at 0), as
/// [`extract_strokes`] does with `remove_static`; `None` when there are fewer than three
/// frames or their sizes differ. Use it before [`frame_candidates`] / [`stroke_at`] to see
/// a frame the way the automatic choice saw it.
pub fn remove_static_alpha(frames: &[Array2<f32>]) -> Option<Vec<Array2<f32>>> {
    if frames.len() < 3 || frames.iter().any(|a| a.dim() != frames[0].dim()) {
        return None;
    }
    let clean: Vec<Array2<f32>> = frames.par_iter().map(sanitize).collect();
    Some(remove_static(&clean))
}

/// An artist's override: cuts the component under (or nearest, within `settings.margin_px +
/// 2` pixels, to) `position` (x, y in the original frame's pixels), whatever its verdict.
/// `None` when no component is there. Its `score` is the automatic one (0 if it was
/// rejected).
///
/// ```
/// use ndarray::Array2;
/// use rainbake::bake::strokes::{stroke_at, StrokeSettings};
/// let a = Array2::<f32>::zeros((32, 32));
/// assert!(stroke_at(&a, 0.0, 0, [16.0, 16.0], &StrokeSettings::default()).is_none());
/// ```
pub fn stroke_at(
    alpha: &Array2<f32>,
    angle_deg: f64,
    frame: usize,
    position: [f32; 2],
    settings: &StrokeSettings,
) -> Option<Stroke> {
    if settings.validate().is_err() || !position.iter().all(|v| v.is_finite()) {
        return None;
    }
    let p = prepare(&sanitize(alpha), angle_deg, settings);
    let (rx, ry) = p.rot.to_rotated(position[0] as f64, position[1] as f64);
    let reach = (settings.margin_px + 2) as f64;
    let mut best: Option<(f64, usize)> = None;
    for (l, pixels) in p.components.iter().enumerate() {
        let d = pixels
            .iter()
            .map(|&(y, x)| ((x as f64 - rx).powi(2) + (y as f64 - ry).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min);
        if d <= reach && best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, l));
        }
    }
    let (_, l) = best?;
    let c = measure(&p, l, frame, settings);
    let matte = cut(&p, l, &c, settings);
    Some(to_stroke(c, matte))
}

fn to_stroke(c: Candidate, matte: Array2<f32>) -> Stroke {
    Stroke {
        matte,
        source_frame: c.frame,
        source_position: c.source_position,
        length_px: c.length_px,
        width_px: c.width_px,
        peak_alpha: c.peak_alpha,
        score: c.score,
    }
}

fn rank(a: &Candidate, b: &Candidate) -> std::cmp::Ordering {
    b.score
        .total_cmp(&a.score)
        .then(a.frame.cmp(&b.frame))
        .then(a.bbox[1].cmp(&b.bbox[1]))
        .then(a.bbox[0].cmp(&b.bbox[0]))
}

/// Picks the best `settings.count` rain strokes of a clip's α mattes and cuts them into
/// atlas cells, sorted by score (descending; ties by frame, then top row, then left column).
///
/// Per frame (in parallel): rotate so that its rain (`angles_deg[k]`) is vertical
/// ([`rotate`]), [`erode`] then [`dilate`], [`vertical_blur`], threshold,
/// [`label_components`], measure and judge each component (see [`Verdict`] and
/// [`Candidate::score`]) and cut the accepted ones ([`Stroke`]). α is sanitised first
/// (non-finite → 0, clamped to [0, 1]); with `remove_static` its temporal median is
/// subtracted. A missing or non-finite angle is taken as 0° (vertical) with a note; invalid
/// settings give no strokes and a note.
///
/// ```
/// use ndarray::Array2;
/// use rainbake::bake::strokes::{extract_strokes, StrokeSettings};
/// use rainbake::progress::NoProgress;
/// let mut a = Array2::<f32>::zeros((64, 32));
/// for y in 12..52 {
///     for x in 15..18 {
///         a[[y, x]] = 0.6;
///     }
/// }
/// let strokes = extract_strokes(&[a], &[0.0], &StrokeSettings::default(), &NoProgress);
/// assert_eq!(strokes.len(), 1);
/// assert!((strokes[0].length_px - 40.0).abs() < 2.0);
/// ```
pub fn extract_strokes(
    alpha: &[Array2<f32>],
    angles_deg: &[f64],
    settings: &StrokeSettings,
    progress: &dyn Progress,
) -> Vec<Stroke> {
    if let Err(e) = settings.validate() {
        progress.note(&format!("no strokes extracted: {e}"));
        return Vec::new();
    }
    if alpha.is_empty() || settings.count == 0 {
        return Vec::new();
    }
    if angles_deg.len() < alpha.len() {
        progress.note(&format!(
            "{} rain angles for {} α frames: frames without an angle are taken as vertical",
            angles_deg.len(),
            alpha.len()
        ));
    }
    let angles: Vec<f64> = (0..alpha.len())
        .map(|k| match angles_deg.get(k) {
            Some(&a) if a.is_finite() => a,
            Some(&a) => {
                progress.note(&format!(
                    "frame {k}: rain angle {a} is not finite; taken as vertical"
                ));
                0.0
            }
            None => 0.0,
        })
        .collect();
    let clean: Vec<Array2<f32>> = alpha.par_iter().map(sanitize).collect();
    let same_size = clean.iter().all(|a| a.dim() == clean[0].dim());
    let clean = if settings.remove_static && clean.len() >= 3 && same_size {
        remove_static(&clean)
    } else {
        if settings.remove_static && clean.len() > 1 {
            progress.note(&format!(
                "static α not removed: needs three or more frames of one size ({} frames{})",
                clean.len(),
                if same_size { "" } else { ", sizes differ" }
            ));
        }
        clean
    };

    progress.stage("strokes", clean.len() as u64);
    let per_frame: Vec<Vec<(Candidate, Array2<f32>)>> = clean
        .par_iter()
        .enumerate()
        .map(|(k, a)| {
            let p = prepare(a, angles[k], settings);
            let mut accepted: Vec<(usize, Candidate)> = (0..p.components.len())
                .map(|l| (l, measure(&p, l, k, settings)))
                .filter(|(_, c)| c.verdict == Verdict::Accepted)
                .collect();
            accepted.sort_by(|a, b| rank(&a.1, &b.1));
            accepted.truncate(settings.count);
            let cut_frame = accepted
                .into_iter()
                .map(|(l, c)| {
                    let matte = cut(&p, l, &c, settings);
                    (c, matte)
                })
                .collect();
            progress.advance(1);
            cut_frame
        })
        .collect();
    let mut all: Vec<(Candidate, Array2<f32>)> = per_frame.into_iter().flatten().collect();
    all.sort_by(|a, b| rank(&a.0, &b.0));
    all.truncate(settings.count);
    all.into_iter()
        .map(|(c, matte)| to_stroke(c, matte))
        .collect()
}
