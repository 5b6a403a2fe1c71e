//! Rotation about the image centre onto an expanded canvas, and the bilinear sample it
//! interpolates with.

use ndarray::Array2;
use rayon::prelude::*;

use super::border::Border;

/// The border rule of [`rotate`] and [`bilinear`]: a tap outside the image reads 0.
pub const BORDER: Border = Border::Zero;

/// Bilinear sample of `image` at (x, y) (pixel centres at integers), in f64, border rule
/// [`BORDER`]: with (x₀, y₀) = (⌊x⌋, ⌊y⌋) and (f, g) the fractions,
/// `((1−f)·a₀₀ + f·a₁₀)(1−g) + ((1−f)·a₀₁ + f·a₁₁)·g`.
///
/// ```
/// use ndarray::array;
/// use rainbake::imageops::rotation::bilinear;
/// let a = array![[0.0f32, 1.0], [2.0, 3.0]];
/// assert_eq!(bilinear(&a, 0.5, 0.5), 1.5);
/// // Half a pixel past the right edge: half of a₁₀, half of an outside 0.
/// assert_eq!(bilinear(&a, 1.5, 0.0), 0.5);
/// ```
pub fn bilinear(image: &Array2<f32>, x: f64, y: f64) -> f64 {
    let (h, w) = image.dim();
    let (xf, yf) = (x.floor(), y.floor());
    let (fx, fy) = (x - xf, y - yf);
    let (xi, yi) = (xf as i64, yf as i64);
    let tap = |x: i64, y: i64| -> f64 {
        match (BORDER.index(x, w), BORDER.index(y, h)) {
            (Some(x), Some(y)) => image[[y, x]] as f64,
            _ => 0.0,
        }
    };
    let cell = [
        tap(xi, yi),
        tap(xi + 1, yi),
        tap(xi, yi + 1),
        tap(xi + 1, yi + 1),
    ];
    blend(cell, fx, fy)
}

/// The bilinear blend of a 2 × 2 cell `[a₀₀, a₁₀, a₀₁, a₁₁]` at fractions (fx, fy): the one
/// formula [`bilinear`] and [`rotate`]'s inside path share, so both round alike.
#[inline]
fn blend([a00, a10, a01, a11]: [f64; 4], fx: f64, fy: f64) -> f64 {
    let top = a00 * (1.0 - fx) + a10 * fx;
    let bottom = a01 * (1.0 - fx) + a11 * fx;
    top * (1.0 - fy) + bottom * fy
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
    /// use rainbake::imageops::rotation::Rotation;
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

/// Rotates an image about its centre by `angle_deg` (clockwise on screen), so that a
/// direction D = (−sin θ, cos θ) becomes vertical (rain falling at θ falls straight down).
///
/// Output size: expanded to hold the whole frame ([`Rotation`] gives the exact mapping).
/// Interpolation: [`bilinear`] in f64 coordinates, border rule [`BORDER`] (like
/// `cv2.warpAffine(..., BORDER_CONSTANT, 0)` and `skimage.transform.warp(order=1,
/// mode="constant")`). An angle of 0 returns an exact copy.
///
/// ```
/// use ndarray::Array2;
/// use rainbake::imageops::rotation::rotate;
/// let a = Array2::<f32>::ones((4, 6));
/// assert_eq!(rotate(&a, 0.0), a);
/// assert_eq!(rotate(&a, 90.0).dim(), (6, 4));
/// ```
pub fn rotate(image: &Array2<f32>, angle_deg: f64) -> Array2<f32> {
    let (h, w) = image.dim();
    let rot = Rotation::new(h, w, angle_deg);
    let mut out = Array2::<f32>::zeros(rot.rotated_dim);
    if h == 0 || w == 0 {
        return out;
    }
    let src = image.as_standard_layout();
    let data = src.as_slice().expect("standard layout");
    let ow = rot.rotated_dim.1;
    out.as_slice_mut()
        .expect("a new array")
        .par_chunks_mut(ow)
        .enumerate()
        .for_each(|(yo, row)| rotate_row(&rot, image, data, yo, row));
    out
}

/// Output row `yo` of [`rotate`] (`data`: the image's row-major samples): four pixels at a
/// time in AVX2 where the processor has it ([`rotate_row_avx2`]), else [`rotate_row_baseline`].
fn rotate_row(rot: &Rotation, image: &Array2<f32>, data: &[f32], yo: usize, row: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if super::simd::avx2() && data.len() < i32::MAX as usize {
        // SAFETY: AVX2 was detected on this processor, and every index fits an i32.
        unsafe { rotate_row_avx2(rot, image, data, yo, row) };
        return;
    }
    rotate_row_baseline(rot, image, data, yo, row, 0);
}

/// Output row `yo` of [`rotate`] from column `from` on, one pixel at a time: each output
/// pixel mapped back with [`Rotation::to_original`] and interpolated with [`blend`].
fn rotate_row_baseline(
    rot: &Rotation,
    image: &Array2<f32>,
    data: &[f32],
    yo: usize,
    row: &mut [f32],
    from: usize,
) {
    let (h, w) = image.dim();
    for (xo, v) in row.iter_mut().enumerate().skip(from) {
        *v = rotated_pixel(rot, image, data, (h, w), xo, yo);
    }
}

/// One output pixel of [`rotate`] (0 where its source point lies outside the frame).
#[inline(always)]
fn rotated_pixel(
    rot: &Rotation,
    image: &Array2<f32>,
    data: &[f32],
    (h, w): (usize, usize),
    xo: usize,
    yo: usize,
) -> f32 {
    let (sx, sy) = rot.to_original(xo as f64, yo as f64);
    if sx <= -1.0 || sy <= -1.0 || sx >= w as f64 || sy >= h as f64 {
        return 0.0;
    }
    let (xf, yf) = (sx.floor(), sy.floor());
    let (xi, yi) = (xf as i64, yf as i64);
    // A cell wholly inside reads its taps straight from the row-major samples; only
    // cells over the border go through the border rule.
    if xi >= 0 && yi >= 0 && xi + 1 < w as i64 && yi + 1 < h as i64 {
        let i = yi as usize * w + xi as usize;
        let cell = [data[i], data[i + 1], data[i + w], data[i + w + 1]];
        blend(cell.map(f64::from), sx - xf, sy - yf) as f32
    } else {
        bilinear(image, sx, sy) as f32
    }
}

/// [`rotate_row_baseline`] four output pixels at a time: the same IEEE operations in the same
/// order per pixel ([`Rotation::to_original`], `floor`, [`blend`] in f64; no fused
/// multiply-add), so the same bits; four cells wholly inside are interpolated at once, and
/// a group that touches the border goes through the baseline.
///
/// # Safety
/// The processor must have AVX2, and `data.len()` must fit an i32.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn rotate_row_avx2(
    rot: &Rotation,
    image: &Array2<f32>,
    data: &[f32],
    yo: usize,
    row: &mut [f32],
) {
    use std::arch::x86_64::*;
    let (h, w) = image.dim();
    let groups = row.len() / 4;
    // to_original's terms of the row, as it computes them: sx = (c·dx − s·dy) + cx,
    // sy = (s·dx + c·dy) + cy with dx = xo − cx', dy = yo − cy'.
    let dy = yo as f64 - rot.dst_centre.1;
    let (cos, sin) = (_mm256_set1_pd(rot.cos), _mm256_set1_pd(rot.sin));
    let (sdy, cdy) = (_mm256_set1_pd(rot.sin * dy), _mm256_set1_pd(rot.cos * dy));
    let (cx, cy) = (
        _mm256_set1_pd(rot.src_centre.0),
        _mm256_set1_pd(rot.src_centre.1),
    );
    let (dcx, one, zero) = (
        _mm256_set1_pd(rot.dst_centre.0),
        _mm256_set1_pd(1.0),
        _mm256_setzero_pd(),
    );
    // A cell is wholly inside when 0 ≤ ⌊sx⌋ ≤ w − 2 and 0 ≤ ⌊sy⌋ ≤ h − 2.
    let (x_last, y_last) = (
        _mm256_set1_pd(w as f64 - 2.0),
        _mm256_set1_pd(h as f64 - 2.0),
    );
    let stride = _mm_set1_epi32(w as i32);
    let base = data.as_ptr();
    for g in 0..groups {
        let xo = 4 * g;
        let x0 = xo as f64;
        let dx = _mm256_sub_pd(_mm256_setr_pd(x0, x0 + 1.0, x0 + 2.0, x0 + 3.0), dcx);
        let sx = _mm256_add_pd(_mm256_sub_pd(_mm256_mul_pd(cos, dx), sdy), cx);
        let sy = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(sin, dx), cdy), cy);
        let (xf, yf) = (_mm256_floor_pd(sx), _mm256_floor_pd(sy));
        let inside = _mm256_and_pd(
            _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_GE_OQ>(xf, zero),
                _mm256_cmp_pd::<_CMP_LE_OQ>(xf, x_last),
            ),
            _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_GE_OQ>(yf, zero),
                _mm256_cmp_pd::<_CMP_LE_OQ>(yf, y_last),
            ),
        );
        if _mm256_movemask_pd(inside) != 0b1111 {
            for (k, v) in row[xo..xo + 4].iter_mut().enumerate() {
                *v = rotated_pixel(rot, image, data, (h, w), xo + k, yo);
            }
            continue;
        }
        let i = _mm_add_epi32(
            _mm_mullo_epi32(_mm256_cvttpd_epi32(yf), stride),
            _mm256_cvttpd_epi32(xf),
        );
        // Each cell's two rows are read as pairs of neighbouring samples (one 8-byte load
        // each) and sorted into lanes: gathers are slower here than the loads they replace.
        let mut at = [0i32; 4];
        // SAFETY: `at` holds four i32.
        unsafe { _mm_storeu_si128(at.as_mut_ptr().cast(), i) };
        // SAFETY: every cell is wholly inside, so i, i + 1, i + w and i + w + 1 index data.
        let pair = |j: i32| unsafe { std::ptr::read_unaligned(base.add(j as usize).cast::<i64>()) };
        let rows = |off: i32| {
            let lo = _mm_castsi128_ps(_mm_set_epi64x(pair(at[1] + off), pair(at[0] + off)));
            let hi = _mm_castsi128_ps(_mm_set_epi64x(pair(at[3] + off), pair(at[2] + off)));
            (
                _mm256_cvtps_pd(_mm_shuffle_ps::<0b10_00_10_00>(lo, hi)),
                _mm256_cvtps_pd(_mm_shuffle_ps::<0b11_01_11_01>(lo, hi)),
            )
        };
        let ((a00, a10), (a01, a11)) = (rows(0), rows(w as i32));
        let (fx, fy) = (_mm256_sub_pd(sx, xf), _mm256_sub_pd(sy, yf));
        let (gx, gy) = (_mm256_sub_pd(one, fx), _mm256_sub_pd(one, fy));
        let top = _mm256_add_pd(_mm256_mul_pd(a00, gx), _mm256_mul_pd(a10, fx));
        let bottom = _mm256_add_pd(_mm256_mul_pd(a01, gx), _mm256_mul_pd(a11, fx));
        let v = _mm256_add_pd(_mm256_mul_pd(top, gy), _mm256_mul_pd(bottom, fy));
        // SAFETY: xo + 4 ≤ row.len().
        unsafe { _mm_storeu_ps(row.as_mut_ptr().add(xo), _mm256_cvtpd_ps(v)) };
    }
    rotate_row_baseline(rot, image, data, yo, row, 4 * groups);
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn quarter_turn_moves_pixels_by_hand() {
        // 90° on a 2 × 3 (h × w) image: c = 0, s = 1, centres (1, ½) and (½, 1), so
        // x' = y and y' = 2 − x: the right column becomes the top row.
        let a = array![[1.0f32, 2.0, 3.0], [4.0, 5.0, 6.0]];
        let r = rotate(&a, 90.0);
        assert_eq!(r.dim(), (3, 2));
        assert_eq!(r, array![[3.0f32, 6.0], [2.0, 5.0], [1.0, 4.0]]);
    }

    #[test]
    fn round_trip_of_the_mapping() {
        let rot = Rotation::new(31, 47, 12.0);
        for (x, y) in [(0.0, 0.0), (46.0, 30.0), (10.5, 3.25)] {
            let (u, v) = rot.to_rotated(x, y);
            let (bx, by) = rot.to_original(u, v);
            assert!((bx - x).abs() < 1e-9 && (by - y).abs() < 1e-9);
        }
        // The canvas holds the whole frame: every source corner lands inside it.
        let (oh, ow) = rot.rotated_dim;
        for (x, y) in [(0.0, 0.0), (46.0, 0.0), (0.0, 30.0), (46.0, 30.0)] {
            let (u, v) = rot.to_rotated(x, y);
            assert!(u > -0.5 && v > -0.5 && u < ow as f64 - 0.5 && v < oh as f64 - 0.5);
        }
    }

    #[test]
    fn avx2_rows_match_the_baseline_bit_for_bit() {
        let a = Array2::from_shape_fn((37, 53), |(y, x)| {
            ((y * 53 + x) * 7919 % 1000) as f32 / 999.0
        });
        let data = a.as_slice().unwrap();
        for angle in [12.0, -33.5, 0.25, 90.0, 178.0] {
            let rot = Rotation::new(37, 53, angle);
            let ow = rot.rotated_dim.1;
            for yo in 0..rot.rotated_dim.0 {
                let (mut fast, mut base) = (vec![0.0f32; ow], vec![0.0f32; ow]);
                rotate_row(&rot, &a, data, yo, &mut fast);
                rotate_row_baseline(&rot, &a, data, yo, &mut base, 0);
                let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&fast), bits(&base), "angle {angle}, row {yo}");
            }
        }
    }

    #[test]
    fn taps_outside_read_zero() {
        let a = Array2::<f32>::ones((3, 3));
        // Half a pixel past the left edge: half the weight on an outside tap.
        assert_eq!(bilinear(&a, -0.5, 1.0), 0.5);
        assert_eq!(bilinear(&a, 2.25, 1.0), 0.75);
        assert_eq!(bilinear(&a, 1.0, -1.0), 0.0);
        // A rotated constant image keeps 1 well inside and fades to 0 at the canvas corners.
        let r = rotate(&Array2::<f32>::ones((20, 20)), 45.0);
        let (h, w) = r.dim();
        assert_eq!(r[[h / 2, w / 2]], 1.0);
        assert_eq!(r[[0, 0]], 0.0);
    }
}
