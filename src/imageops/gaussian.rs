//! The Gaussian: one kernel builder and one separable pass, parameterised by the caller's
//! named [`Border`] and by the accumulator type (the weights' type: f32 sums as a GPU
//! shader does, f64 sums for the baker's precision).
//!
//! Arithmetic, fixed so every caller's output is reproducible bit for bit: the kernel has
//! 2r + 1 taps exp(−k²/2σ²) for k = −r..r, computed and normalised to sum 1 in f64; an
//! output sample starts from 0 and adds `weight · input` tap by tap from k = −r to k = r, in
//! the accumulator type, and is rounded to f32 once at the end.

use ndarray::{Array2, Array3, ArrayView3, Axis};
use rayon::prelude::*;

use super::bands::fused;
use super::border::Border;
use super::simd::dispatch;

/// ⌈3σ⌉, the radius every Gaussian of the crate uses; 0 when σ ≤ 0 or is not finite.
///
/// ```
/// use rainbake::imageops::gaussian::radius;
/// assert_eq!(radius(1.5f32), 5);
/// assert_eq!(radius(1.0f64), 3);
/// assert_eq!(radius(0.0f32), 0);
/// ```
pub fn radius(sigma: impl Into<f64>) -> usize {
    let s: f64 = sigma.into();
    if s.is_finite() && s > 0.0 {
        (3.0 * s).ceil() as usize
    } else {
        0
    }
}

/// The 2·`radius` + 1 weights exp(−k²/2σ²), k = −radius..radius, normalised to sum 1 (in
/// f64; a caller that sums in f32 rounds each weight once).
///
/// ```
/// use rainbake::imageops::gaussian::kernel;
/// let k = kernel(1.0, 3);
/// assert_eq!(k.len(), 7);
/// assert!((k.iter().sum::<f64>() - 1.0).abs() < 1e-15);
/// assert_eq!(k[2], k[4]);
/// ```
pub fn kernel(sigma: f64, radius: usize) -> Vec<f64> {
    let r = radius as i64;
    let raw: Vec<f64> = (-r..=r)
        .map(|k| (-((k * k) as f64) / (2.0 * sigma * sigma)).exp())
        .collect();
    let total: f64 = raw.iter().sum();
    raw.iter().map(|w| w / total).collect()
}

/// The type a pass sums in: the type of its weights.
pub trait Accumulator: Copy + Send + Sync + sealed::Sealed {
    #[doc(hidden)]
    const ZERO: Self;
    /// `self + weight · x`, with `x` widened to `Self` first.
    #[doc(hidden)]
    fn add_product(self, weight: Self, x: f32) -> Self;
    #[doc(hidden)]
    fn to_f32(self) -> f32;
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

impl Accumulator for f32 {
    const ZERO: f32 = 0.0;
    #[inline]
    fn add_product(self, weight: f32, x: f32) -> f32 {
        self + weight * x
    }
    #[inline]
    fn to_f32(self) -> f32 {
        self
    }
}

impl Accumulator for f64 {
    const ZERO: f64 = 0.0;
    #[inline]
    fn add_product(self, weight: f64, x: f32) -> f64 {
        self + weight * x as f64
    }
    #[inline]
    fn to_f32(self) -> f32 {
        self as f32
    }
}

dispatch! {
    /// `dst[i] = Σ_j weights[j] · taps[j][i]`, summed in `T` from j = 0 up and rounded to
    /// f32 once; thirty-two samples at a time (then eight), their sums kept in registers across the taps.
    fn weighted_sum / weighted_sum_baseline<T: Accumulator>(
        dst: &mut [f32],
        taps: &[&[f32]],
        weights: &[T]
    ) {
        const LANES: usize = 8;
        // Four vectors of sums at a time: each sum is a chain of additions across the
        // taps, so one vector alone would wait on the adder's latency at every tap.
        const BLOCK: usize = 4 * LANES;
        let n = dst.len();
        let blocks = n - n % BLOCK;
        for (b, out) in dst[..blocks].chunks_exact_mut(BLOCK).enumerate() {
            let i = b * BLOCK;
            let mut acc = [T::ZERO; BLOCK];
            for (tap, &k) in taps.iter().zip(weights) {
                let src = &tap[i..i + BLOCK];
                for l in 0..BLOCK {
                    acc[l] = acc[l].add_product(k, src[l]);
                }
            }
            for l in 0..BLOCK {
                out[l] = acc[l].to_f32();
            }
        }
        let full = n - n % LANES;
        for (b, out) in dst[blocks..full].chunks_exact_mut(LANES).enumerate() {
            let i = blocks + b * LANES;
            let mut acc = [T::ZERO; LANES];
            for (tap, &k) in taps.iter().zip(weights) {
                let src = &tap[i..i + LANES];
                for l in 0..LANES {
                    acc[l] = acc[l].add_product(k, src[l]);
                }
            }
            for l in 0..LANES {
                out[l] = acc[l].to_f32();
            }
        }
        for i in full..n {
            let mut acc = T::ZERO;
            for (tap, &k) in taps.iter().zip(weights) {
                acc = acc.add_product(k, tap[i]);
            }
            dst[i] = acc.to_f32();
        }
    }
}

/// One output row of the pass along y: the taps are whole rows, `row(p)` for the image's
/// row p (a row outside that `border` reads as zero).
fn vertical_row<'a, T: Accumulator>(
    y: usize,
    h: usize,
    weights: &[T],
    border: Border,
    row: impl Fn(usize) -> &'a [f32],
    zeros: &'a [f32],
    dst: &mut [f32],
) {
    let r = (weights.len() / 2) as i64;
    let taps: Vec<&[f32]> = (0..weights.len() as i64)
        .map(|j| match border.index(y as i64 + j - r, h) {
            Some(p) => row(p),
            None => zeros,
        })
        .collect();
    weighted_sum(dst, &taps, weights);
}

/// One output row of the pass along x of a row of `w` pixels × `c` channels: the row with
/// its border taps laid out once in `padded`; tap j of every pixel is then the same slice
/// shifted by j pixels.
fn horizontal_row<T: Accumulator>(
    row: &[f32],
    c: usize,
    weights: &[T],
    border: Border,
    padded: &mut [f32],
    dst: &mut [f32],
) {
    let row_len = row.len();
    let w = row_len / c;
    let pad = weights.len() / 2;
    padded[pad * c..pad * c + row_len].copy_from_slice(row);
    let ends = (0..pad).chain(pad + w..w + 2 * pad);
    for i in ends {
        let px = &mut padded[i * c..(i + 1) * c];
        match border.index(i as i64 - pad as i64, w) {
            Some(p) => px.copy_from_slice(&row[p * c..(p + 1) * c]),
            None => px.fill(0.0),
        }
    }
    let padded = &*padded;
    let taps: Vec<&[f32]> = (0..weights.len())
        .map(|j| &padded[j * c..j * c + row_len])
        .collect();
    weighted_sum(dst, &taps, weights);
}

/// Correlates an image `(height, width, channels)` with `weights` (odd length 2r + 1,
/// centre in the middle) along `axis` (0: y, 1: x), each channel on its own, taps outside
/// the image read by `border`. Summed in `T` from the first tap to the last (see the module
/// notes); rows are processed in parallel.
///
/// ```
/// use ndarray::{Array3, Axis};
/// use rainbake::imageops::{gaussian::convolve_axis, Border};
/// let mut img = Array3::<f32>::zeros((1, 4, 1));
/// img[[0, 0, 0]] = 1.0;
/// // Replicated, the 1 at the left edge is read twice by the first pixel's window.
/// let out = convolve_axis(img.view(), &[0.25f32, 0.5, 0.25], Axis(1), Border::Replicate);
/// assert_eq!(out.into_raw_vec_and_offset().0, [0.75, 0.25, 0.0, 0.0]);
/// ```
pub fn convolve_axis<T: Accumulator>(
    image: ArrayView3<f32>,
    weights: &[T],
    axis: Axis,
    border: Border,
) -> Array3<f32> {
    assert!(weights.len() % 2 == 1, "a kernel has an odd number of taps");
    let (h, w, c) = image.dim();
    let row_len = w * c;
    let src = image.as_standard_layout();
    let data = src.as_slice().expect("standard layout");
    let mut out = vec![0.0f32; h * row_len];
    if row_len == 0 || h == 0 {
        return Array3::from_shape_vec((h, w, c), out).expect("same shape");
    }
    let zeros = vec![0.0f32; row_len];
    let pad = (weights.len() / 2) * c;
    let rows = out.par_chunks_mut(row_len).enumerate();
    let image_row = |p: usize| &data[p * row_len..(p + 1) * row_len];
    match axis.index() {
        0 => rows.for_each(|(y, dst)| vertical_row(y, h, weights, border, image_row, &zeros, dst)),
        1 => rows.for_each_init(
            || vec![0.0f32; row_len + 2 * pad],
            |padded, (y, dst)| horizontal_row(image_row(y), c, weights, border, padded, dst),
        ),
        _ => panic!("convolve_axis: axis {} of a 3-D image", axis.index()),
    }
    Array3::from_shape_vec((h, w, c), out).expect("same shape")
}

/// [`convolve_axis`] along x and then along y with the same weights and border, as one
/// pass over bands of rows (`bands.rs`: the x-pass rows a band needs stay in cache): the
/// same result, bit for bit, as the two calls.
///
/// ```
/// use ndarray::{Array3, Axis};
/// use rainbake::imageops::{gaussian::{convolve_axis, convolve_xy}, Border};
/// let img = Array3::from_shape_fn((5, 4, 2), |(y, x, c)| (y * 8 + x * 2 + c) as f32);
/// let k = [0.25f32, 0.5, 0.25];
/// let two = convolve_axis(convolve_axis(img.view(), &k, Axis(1), Border::Replicate).view(),
///                         &k, Axis(0), Border::Replicate);
/// assert_eq!(convolve_xy(img.view(), &k, Border::Replicate), two);
/// ```
pub fn convolve_xy<T: Accumulator>(
    image: ArrayView3<f32>,
    weights: &[T],
    border: Border,
) -> Array3<f32> {
    assert!(weights.len() % 2 == 1, "a kernel has an odd number of taps");
    let (h, w, c) = image.dim();
    let row_len = w * c;
    let src = image.as_standard_layout();
    let data = src.as_slice().expect("standard layout");
    let mut out = vec![0.0f32; h * row_len];
    let zeros = vec![0.0f32; row_len];
    let pad = (weights.len() / 2) * c;
    fused(
        h,
        row_len,
        weights.len() / 2,
        &mut out,
        || vec![0.0f32; row_len + 2 * pad],
        |padded, p, dst| {
            let row = &data[p * row_len..(p + 1) * row_len];
            horizontal_row(row, c, weights, border, padded, dst)
        },
        |_, y, ring, dst| vertical_row(y, h, weights, border, |p| ring.row(p), &zeros, dst),
    );
    Array3::from_shape_vec((h, w, c), out).expect("same shape")
}

/// [`convolve_xy`] written over `image` itself (`bands.rs`: each band's rows replaced
/// once read), without an output image: the same result, bit for bit.
pub fn convolve_xy_in_place<T: Accumulator>(
    image: &mut Array3<f32>,
    weights: &[T],
    border: Border,
) {
    assert!(weights.len() % 2 == 1, "a kernel has an odd number of taps");
    let (h, w, c) = image.dim();
    let row_len = w * c;
    if image.as_slice().is_none() {
        *image = image.as_standard_layout().to_owned();
    }
    let data = image.as_slice_mut().expect("standard layout");
    let zeros = vec![0.0f32; row_len];
    let pad = (weights.len() / 2) * c;
    super::bands::fused_in_place(
        h,
        row_len,
        weights.len() / 2,
        data,
        || vec![0.0f32; row_len + 2 * pad],
        |padded, row, dst| horizontal_row(row, c, weights, border, padded, dst),
        |_, y, ring, dst| vertical_row(y, h, weights, border, |p| ring.row(p), &zeros, dst),
    );
}

/// Gaussian blur of a 2-D image along y only: σ in pixels, radius [`radius`] = ⌈3σ⌉,
/// weights [`kernel`] summed in f64, taps outside read by `border`. σ ≤ 0 or not finite
/// returns a copy.
///
/// ```
/// use ndarray::Array2;
/// use rainbake::imageops::{gaussian::vertical_blur, Border};
/// let a = Array2::<f32>::from_elem((9, 3), 0.5);
/// let b = vertical_blur(&a, 1.0, Border::Reflect101);
/// assert!(b.iter().all(|v| (v - 0.5).abs() < 1e-6));
/// ```
pub fn vertical_blur(image: &Array2<f32>, sigma: f32, border: Border) -> Array2<f32> {
    let r = radius(sigma);
    let (h, w) = image.dim();
    if r == 0 || h == 0 {
        return image.clone();
    }
    let weights = kernel(sigma as f64, r);
    let planar = image.as_standard_layout();
    let view = planar
        .view()
        .into_shape_with_order((h, w, 1))
        .expect("standard layout");
    let out = convolve_axis(view, &weights, Axis(0), border);
    out.into_shape_with_order((h, w)).expect("same size")
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    fn column(v: &[f32]) -> Array2<f32> {
        Array2::from_shape_vec((v.len(), 1), v.to_vec()).unwrap()
    }

    #[test]
    fn kernel_matches_hand_values() {
        // σ = 1, r = 1: weights ∝ (e^(−1/2), 1, e^(−1/2)).
        let e = (-0.5f64).exp();
        let k = kernel(1.0, 1);
        let want = [
            e / (1.0 + 2.0 * e),
            1.0 / (1.0 + 2.0 * e),
            e / (1.0 + 2.0 * e),
        ];
        for (g, w) in k.iter().zip(want) {
            assert!((g - w).abs() < 1e-15, "{k:?}");
        }
    }

    #[test]
    fn blur_of_an_impulse_is_the_kernel() {
        let (sigma, r) = (1.5f32, 5usize);
        let mut v = vec![0.0f32; 2 * r + 1 + 6];
        v[r + 3] = 1.0;
        let b = vertical_blur(&column(&v), sigma, Border::Reflect101);
        let k = kernel(sigma as f64, r);
        for (j, kj) in k.iter().enumerate() {
            // The impulse sits r + 3 rows down, so output row 3 + j reads it with tap 2r − j.
            assert_eq!(b[[3 + j, 0]], k[2 * r - j] as f32);
            assert_eq!(*kj, k[2 * r - j], "symmetric");
        }
        assert_eq!(b[[0, 0]], 0.0);
    }

    #[test]
    fn each_border_rule_at_the_edge() {
        // An impulse on the first sample, taps (1/4, 1/2, 1/4).
        let img = Array3::from_shape_vec((3, 1, 1), vec![1.0f32, 0.0, 0.0]).unwrap();
        let k = [0.25f64, 0.5, 0.25];
        let first = |b| convolve_axis(img.view(), &k, Axis(0), b)[[0, 0, 0]];
        // Replicate reads sample 0 again above the edge, reflect-101 reads sample 1 (a 0),
        // zero reads 0.
        assert_eq!(first(Border::Replicate), 0.75);
        assert_eq!(first(Border::Reflect101), 0.5);
        assert_eq!(first(Border::Zero), 0.5);
        // At the far edge (sample 2), replicate reads 0s, reflect-101 reads sample 1 twice.
        let last = |b| convolve_axis(img.view(), &k, Axis(0), b)[[2, 0, 0]];
        assert_eq!(last(Border::Replicate), 0.0);
        let mirrored = Array3::from_shape_vec((3, 1, 1), vec![0.0f32, 1.0, 0.0]).unwrap();
        let out = convolve_axis(mirrored.view(), &k, Axis(0), Border::Reflect101);
        assert_eq!(out[[2, 0, 0]], 0.5);
        assert_eq!(out[[0, 0, 0]], 0.5);
    }

    #[test]
    fn horizontal_pass_keeps_channels_apart() {
        // Two pixels, two channels: channel 0 is (1, 0), channel 1 is (0, 2).
        let img = Array3::from_shape_vec((1, 2, 2), vec![1.0f32, 0.0, 0.0, 2.0]).unwrap();
        let out = convolve_axis(
            img.view(),
            &[0.25f32, 0.5, 0.25],
            Axis(1),
            Border::Replicate,
        );
        // Pixel 0: ch0 = ¼·1 + ½·1 + ¼·0, ch1 = ¼·0 + ½·0 + ¼·2.
        assert_eq!(out.into_raw_vec_and_offset().0, [0.75, 0.5, 0.25, 1.5]);
    }

    #[test]
    fn f32_and_f64_sums_differ_only_in_rounding() {
        let a = array![[0.1f32], [0.7], [0.3], [0.9], [0.2]];
        let img = a.view().into_shape_with_order((5, 1, 1)).unwrap();
        let k64 = kernel(0.8, radius(0.8));
        let k32: Vec<f32> = k64.iter().map(|&w| w as f32).collect();
        let x64 = convolve_axis(img, &k64, Axis(0), Border::Replicate);
        let x32 = convolve_axis(img, &k32, Axis(0), Border::Replicate);
        for (p, q) in x64.iter().zip(x32.iter()) {
            assert!((p - q).abs() < 1e-6);
        }
    }

    #[test]
    fn in_place_matches_two_passes_bit_for_bit() {
        let k: Vec<f32> = kernel(1.5, 5).iter().map(|&w| w as f32).collect();
        for (h, w) in [(37, 23), (3, 4), (1, 9), (64, 1)] {
            let img = Array3::from_shape_fn((h, w, 3), |(y, x, c)| {
                ((y * 131 + x * 17 + c * 7) % 29) as f32 / 7.0
            });
            for border in [Border::Replicate, Border::Reflect101, Border::Zero] {
                let two = convolve_axis(
                    convolve_axis(img.view(), &k, Axis(1), border).view(),
                    &k,
                    Axis(0),
                    border,
                );
                let mut got = img.clone();
                convolve_xy_in_place(&mut got, &k, border);
                assert_eq!(got, two, "{h}×{w} {border:?}");
            }
        }
    }

    #[test]
    fn non_positive_sigma_is_a_copy() {
        let a = array![[0.1f32, 0.2], [0.3, 0.4]];
        for s in [0.0f32, -1.0, f32::NAN, f32::INFINITY] {
            assert_eq!(vertical_blur(&a, s, Border::Replicate), a);
        }
    }
}
