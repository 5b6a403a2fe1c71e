//! Grey-level erosion and dilation by a rectangle, separable, O(1) per pixel (van Herk /
//! Gil–Werman: block prefix and suffix extrema).

use ndarray::{Array2, Axis, Zip};

use super::border::Border;

/// The border rule of [`erode`] and [`dilate`]: pixels outside the image take no part in a
/// window. For a minimum or maximum over a rectangle that is the same as
/// [`Border::Replicate`] (a window that reaches past an edge already holds the edge pixel,
/// so its copies change nothing), and the same as OpenCV's default for `cv2.erode` /
/// `cv2.dilate` (`BORDER_CONSTANT` with ±∞).
pub const BORDER: Border = Border::Replicate;

/// Running min (or max) over windows of `2r+1` samples, pixels outside ignored ([`BORDER`]),
/// in O(1) per sample.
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

/// Grey-level erosion: the minimum over a (2·radius_x+1) × (2·radius_y+1) rectangle
/// centred on each pixel, border rule [`BORDER`].
///
/// ```
/// use ndarray::array;
/// use rainbake::imageops::morphology::erode;
/// let a = array![[1.0f32, 0.5, 1.0, 1.0]];
/// assert_eq!(erode(&a, 1, 0), array![[0.5f32, 0.5, 0.5, 1.0]]);
/// ```
pub fn erode(image: &Array2<f32>, radius_x: usize, radius_y: usize) -> Array2<f32> {
    rank_filter(image, radius_x, radius_y, false)
}

/// Grey-level dilation: the maximum over a (2·radius_x+1) × (2·radius_y+1) rectangle
/// centred on each pixel, border rule [`BORDER`].
///
/// ```
/// use ndarray::array;
/// use rainbake::imageops::morphology::dilate;
/// let a = array![[0.0f32], [0.25], [0.0], [0.0]];
/// assert_eq!(dilate(&a, 0, 1), array![[0.25f32], [0.25], [0.25], [0.0]]);
/// ```
pub fn dilate(image: &Array2<f32>, radius_x: usize, radius_y: usize) -> Array2<f32> {
    rank_filter(image, radius_x, radius_y, true)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    /// The definition, pixel by pixel: the extremum over the window's taps, each read
    /// through [`BORDER`].
    fn brute(a: &Array2<f32>, rx: usize, ry: usize, take_max: bool) -> Array2<f32> {
        let (h, w) = a.dim();
        Array2::from_shape_fn((h, w), |(y, x)| {
            let mut v = if take_max {
                f32::NEG_INFINITY
            } else {
                f32::INFINITY
            };
            for dy in -(ry as i64)..=ry as i64 {
                for dx in -(rx as i64)..=rx as i64 {
                    let yy = BORDER.index(y as i64 + dy, h).unwrap();
                    let xx = BORDER.index(x as i64 + dx, w).unwrap();
                    v = if take_max {
                        v.max(a[[yy, xx]])
                    } else {
                        v.min(a[[yy, xx]])
                    };
                }
            }
            v
        })
    }

    #[test]
    fn erosion_of_a_cross_by_hand() {
        // A plus sign of 1s on 0s: a 3 × 3 erosion keeps nothing, a 1 × 3 (vertical)
        // erosion keeps the centre of the vertical bar only.
        let a = array![
            [0.0f32, 0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0, 0.0],
            [1.0, 1.0, 1.0, 1.0, 1.0],
            [0.0, 0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0, 0.0],
        ];
        assert!(erode(&a, 1, 1).iter().all(|&v| v == 0.0));
        let v = erode(&a, 0, 1);
        let mut want = Array2::<f32>::zeros((5, 5));
        // Column 2 is all 1s; with the border ignored, its edge pixels keep 1 too.
        for y in 0..5 {
            want[[y, 2]] = 1.0;
        }
        assert_eq!(v, want);
        // Dilation by 1 × 1 horizontally widens the vertical bar to three columns.
        let d = dilate(&a, 1, 0);
        for y in [0usize, 1, 3, 4] {
            assert_eq!(d.row(y).to_vec(), [0.0, 1.0, 1.0, 1.0, 0.0]);
        }
    }

    #[test]
    fn border_pixels_are_ignored_not_zero() {
        // A bright edge column survives erosion: outside reads as the edge (no 0 pulled in).
        let a = array![[0.9f32, 0.2, 0.2, 0.9]];
        assert_eq!(erode(&a, 1, 0), array![[0.2f32, 0.2, 0.2, 0.2]]);
        let b = array![[0.9f32, 0.9, 0.2, 0.2]];
        assert_eq!(erode(&b, 1, 0), array![[0.9f32, 0.2, 0.2, 0.2]]);
        assert_eq!(dilate(&b, 1, 0), array![[0.9f32, 0.9, 0.9, 0.2]]);
    }

    #[test]
    fn matches_the_definition_on_noise() {
        let mut s = 7u64;
        let a = Array2::from_shape_fn((23, 17), |_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1);
            (s >> 40) as f32 / (1u64 << 24) as f32
        });
        for (rx, ry) in [(0, 2), (3, 3), (1, 0), (9, 12), (30, 1)] {
            assert_eq!(
                erode(&a, rx, ry),
                brute(&a, rx, ry, false),
                "erode {rx} {ry}"
            );
            assert_eq!(
                dilate(&a, rx, ry),
                brute(&a, rx, ry, true),
                "dilate {rx} {ry}"
            );
        }
    }

    #[test]
    fn radius_zero_is_a_copy() {
        let a = array![[0.3f32, 0.1], [0.7, 0.5]];
        assert_eq!(erode(&a, 0, 0), a);
        assert_eq!(dilate(&a, 0, 0), a);
    }
}
