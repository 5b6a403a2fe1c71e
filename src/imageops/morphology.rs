//! Grey-level erosion and dilation by a rectangle, separable: a pass along x, then one along
//! y over whole rows. Small radii take the direct extremum of the window's taps; larger
//! ones van Herk / Gil–Werman (block prefix and suffix extrema, O(1) per pixel).

use ndarray::Array2;
use rayon::prelude::*;

use super::bands::fused;
use super::border::Border;
use super::simd::dispatch;

/// The border rule of [`erode`] and [`dilate`]: pixels outside the image take no part in a
/// window. For a minimum or maximum over a rectangle that is the same as
/// [`Border::Replicate`] (a window that reaches past an edge already holds the edge pixel,
/// so its copies change nothing), and the same as OpenCV's default for `cv2.erode` /
/// `cv2.dilate` (`BORDER_CONSTANT` with ±∞).
pub const BORDER: Border = Border::Replicate;

/// Whether small windows take the direct extremum of their 2r + 1 taps: for r ≤ this, that
/// is fewer operations per sample than van Herk's three passes.
const DIRECT_MAX_RADIUS: usize = 4;

/// The extremum a filter takes, with its identity (the value outside the image stands for,
/// see [`BORDER`]).
#[derive(Clone, Copy)]
struct Extremum {
    take_max: bool,
}

impl Extremum {
    fn identity(self) -> f32 {
        if self.take_max {
            f32::NEG_INFINITY
        } else {
            f32::INFINITY
        }
    }

    /// `acc[i] = op(acc[i], src[i])` over a whole run of samples (vectorises).
    #[inline]
    fn fold_into(self, acc: &mut [f32], src: &[f32]) {
        if self.take_max {
            fold_max(acc, src);
        } else {
            fold_min(acc, src);
        }
    }
}

dispatch! {
    /// `acc[i] = acc[i].min(src[i])` over a run of samples.
    fn fold_min / fold_min_baseline(acc: &mut [f32], src: &[f32]) {
        acc.iter_mut().zip(src).for_each(|(a, &b)| *a = a.min(b));
    }
}

dispatch! {
    /// `acc[i] = acc[i].max(src[i])` over a run of samples.
    fn fold_max / fold_max_baseline(acc: &mut [f32], src: &[f32]) {
        acc.iter_mut().zip(src).for_each(|(a, &b)| *a = a.max(b));
    }
}

/// Running extremum over windows of 2r + 1 items of a signal of `n` items, each item a run
/// of `lane` samples stored one after another (lane = 1: a row's pixels; lane > 1: rows of
/// a strip of columns, so a vertical pass works on whole rows). Items outside are ignored.
/// Along a row, small radii take the direct extremum; otherwise van Herk. `scratch` is
/// reused between calls (van Herk needs two padded copies).
fn running_extremum(
    src: &[f32],
    lane: usize,
    r: usize,
    e: Extremum,
    out: &mut [f32],
    scratch: &mut Vec<f32>,
) {
    let n = src.len() / lane.max(1);
    if r == 0 || n == 0 {
        out.copy_from_slice(src);
        return;
    }
    if r <= DIRECT_MAX_RADIUS && lane == 1 {
        // Along a row: the row padded with r identities each side, then tap j of every
        // pixel is the padded row shifted by j, folded in whole.
        scratch.clear();
        scratch.resize(n + 2 * r, e.identity());
        scratch[r..r + n].copy_from_slice(src);
        out.copy_from_slice(&scratch[..n]);
        for j in 1..=2 * r {
            e.fold_into(out, &scratch[j..j + n]);
        }
        return;
    }
    // van Herk / Gil–Werman: the signal padded with r identities in front and identities up
    // to a whole number of blocks of k = 2r + 1 items; g holds each block's prefix extrema,
    // h its suffix extrema, and the window over padded items i ..= i + 2r (centred on data
    // item i) is op(h[i], g[i + 2r]).
    let k = 2 * r + 1;
    let padded_len = (n + 2 * r).div_ceil(k) * k * lane;
    scratch.clear();
    scratch.resize(2 * padded_len, e.identity());
    let (g, h) = scratch.split_at_mut(padded_len);
    g[r * lane..(r + n) * lane].copy_from_slice(src);
    h[r * lane..(r + n) * lane].copy_from_slice(src);
    if lane == 1 {
        // Along a row the items are single samples: the same folds, in the same order, as
        // plain loops (a call per sample to the run-wide fold cost more than the fold).
        let op = |a: f32, b: f32| if e.take_max { a.max(b) } else { a.min(b) };
        for block in g.chunks_exact_mut(k) {
            for i in 1..k {
                block[i] = op(block[i], block[i - 1]);
            }
        }
        for block in h.chunks_exact_mut(k) {
            for i in (0..k - 1).rev() {
                block[i] = op(block[i], block[i + 1]);
            }
        }
        for (i, dst) in out.iter_mut().enumerate() {
            *dst = op(h[i], g[i + 2 * r]);
        }
        return;
    }
    for block in g.chunks_exact_mut(k * lane) {
        for i in 1..k {
            let (done, rest) = block.split_at_mut(i * lane);
            e.fold_into(&mut rest[..lane], &done[(i - 1) * lane..]);
        }
    }
    for block in h.chunks_exact_mut(k * lane) {
        for i in (0..k - 1).rev() {
            let (head, tail) = block.split_at_mut((i + 1) * lane);
            e.fold_into(&mut head[i * lane..], &tail[..lane]);
        }
    }
    for (i, dst) in out.chunks_exact_mut(lane).enumerate() {
        dst.copy_from_slice(&h[i * lane..(i + 1) * lane]);
        e.fold_into(dst, &g[(i + 2 * r) * lane..(i + 2 * r + 1) * lane]);
    }
}

/// The direct vertical extremum of output row y of an image of `h` rows: the rows
/// `row(y − r ..= y + r)` that lie inside, folded in order.
fn vertical_extremum<'a>(
    dst: &mut [f32],
    y: usize,
    h: usize,
    r: usize,
    e: Extremum,
    row: impl Fn(usize) -> &'a [f32],
) {
    let (lo, hi) = (y.saturating_sub(r), (y + r).min(h - 1));
    dst.copy_from_slice(row(lo));
    for j in lo + 1..=hi {
        e.fold_into(dst, row(j));
    }
}

fn rank_filter(image: &Array2<f32>, radius_x: usize, radius_y: usize, e: Extremum) -> Array2<f32> {
    let (h, w) = image.dim();
    let src = image.as_standard_layout();
    let src = src.as_slice().expect("standard layout");
    if w == 0 || h == 0 || (radius_x == 0 && radius_y == 0) {
        return image.clone();
    }
    let mut tmp = vec![0.0f32; w * h];
    let horizontal = |dst: &mut [f32], scratch: &mut Vec<f32>, y: usize| {
        running_extremum(&src[y * w..(y + 1) * w], 1, radius_x, e, dst, scratch)
    };
    if radius_y == 0 {
        tmp.par_chunks_mut(w)
            .enumerate()
            .for_each_init(Vec::new, |scratch, (y, dst)| horizontal(dst, scratch, y));
    } else if radius_y <= DIRECT_MAX_RADIUS && radius_x == 0 {
        // Output rows are independent: each reads 2r + 1 rows of the image.
        tmp.par_chunks_mut(w).enumerate().for_each(|(y, dst)| {
            vertical_extremum(dst, y, h, radius_y, e, |p| &src[p * w..(p + 1) * w])
        });
    } else if radius_y <= DIRECT_MAX_RADIUS {
        // Both passes per band of rows, the horizontal rows kept in a ring (bands.rs).
        fused(
            h,
            w,
            radius_y,
            &mut tmp,
            Vec::new,
            |scratch, p, dst| horizontal(dst, scratch, p),
            |_, y, ring, dst| vertical_extremum(dst, y, h, radius_y, e, |p| ring.row(p)),
        );
    } else {
        // The vertical pass reads the horizontal one's output (or the image itself).
        let mut horizontal_rows = Vec::new();
        if radius_x > 0 {
            horizontal_rows = vec![0.0f32; w * h];
            horizontal_rows
                .par_chunks_mut(w)
                .enumerate()
                .for_each_init(Vec::new, |scratch, (y, dst)| horizontal(dst, scratch, y));
        }
        let mid: &[f32] = if radius_x > 0 { &horizontal_rows } else { src };
        {
            // Whole rows are the items; strips of columns run in parallel.
            let strip = w.div_ceil(rayon::current_num_threads().max(1)).max(64);
            let strips: Vec<(usize, Vec<f32>)> = (0..w)
                .step_by(strip)
                .collect::<Vec<_>>()
                .into_par_iter()
                .map(|x0| {
                    let sw = strip.min(w - x0);
                    let cols: Vec<f32> = (0..h)
                        .flat_map(|y| mid[y * w + x0..y * w + x0 + sw].iter().copied())
                        .collect();
                    let mut out = vec![0.0; cols.len()];
                    running_extremum(&cols, sw, radius_y, e, &mut out, &mut Vec::new());
                    (x0, out)
                })
                .collect();
            for (x0, out) in strips {
                let sw = out.len() / h;
                for (y, part) in out.chunks_exact(sw).enumerate() {
                    tmp[y * w + x0..y * w + x0 + sw].copy_from_slice(part);
                }
            }
        }
    }
    Array2::from_shape_vec((h, w), tmp).expect("same shape")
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
    rank_filter(image, radius_x, radius_y, Extremum { take_max: false })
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
    rank_filter(image, radius_x, radius_y, Extremum { take_max: true })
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
        // Direct windows (r ≤ 4), van Herk (r ≥ 5), and windows wider than the image.
        for (rx, ry) in [(0, 2), (3, 3), (1, 0), (4, 5), (5, 4), (9, 12), (30, 1)] {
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
        // Wide enough for the vertical van Herk pass to split into strips of columns.
        let wide = Array2::from_shape_fn((11, 150), |_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1);
            (s >> 40) as f32 / (1u64 << 24) as f32
        });
        for (rx, ry) in [(0, 6), (2, 7)] {
            assert_eq!(erode(&wide, rx, ry), brute(&wide, rx, ry, false));
            assert_eq!(dilate(&wide, rx, ry), brute(&wide, rx, ry, true));
        }
    }

    #[test]
    fn avx2_folds_match_the_baseline_bit_for_bit() {
        let special = [
            0.0f32,
            -0.0,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            0.5,
        ];
        let a: Vec<f32> = (0..101)
            .map(|i| special[i % 6] + (i % 5) as f32 * 0.0)
            .collect();
        let b: Vec<f32> = (0..101).map(|i| special[(i * 7 + 3) % 6]).collect();
        for len in [1, 7, 8, 9, 33, 101] {
            for (fast, base) in [
                (
                    fold_min as fn(&mut [f32], &[f32]),
                    fold_min_baseline as fn(&mut [f32], &[f32]),
                ),
                (fold_max, fold_max_baseline),
            ] {
                let (mut x, mut y) = (a[..len].to_vec(), a[..len].to_vec());
                fast(&mut x, &b[..len]);
                base(&mut y, &b[..len]);
                let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&x), bits(&y), "length {len}");
            }
        }
    }

    #[test]
    fn radius_zero_is_a_copy() {
        let a = array![[0.3f32, 0.1], [0.7, 0.5]];
        assert_eq!(erode(&a, 0, 0), a);
        assert_eq!(dilate(&a, 0, 0), a);
    }
}
