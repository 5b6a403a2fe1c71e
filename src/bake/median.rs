//! The temporal median of a clip: the initial background S⁰ of the EM solve (docs/math.md §1,
//! step 1). Rain is sparse in time at any one pixel, so the median of a pixel's K samples
//! is the background wherever rain covers fewer than half of the frames.

use crate::bake::sorting::{LANES, Network, from_order_key, order_key};
use ndarray::{Array3, ArrayView3, Axis};
use rayon::prelude::*;

/// Per-pixel, per-channel median over the frames, each shaped `(height, width, 3)` (any
/// channel count works as long as every frame has the same shape).
///
/// For an even number of frames the result is the mean of the two middle values, computed
/// as `(a + b) / 2` in f32, which is what `numpy.median` returns for float32 input.
/// Values are ordered with [`f32::total_cmp`], so NaNs (which the solver rejects up front)
/// sort above every number instead of poisoning the order. Rows are processed in parallel.
///
/// Returns an empty `(0, 0, 3)` array for an empty slice; panics if the frames differ in
/// shape (callers validate shapes first, see [`crate::bake::solve::solve`]).
///
/// ```
/// use ndarray::Array3;
/// use rainbake::bake::median::temporal_median;
/// let frames: Vec<Array3<f32>> = [0.1f32, 0.9, 0.2, 0.3]
///     .iter()
///     .map(|&v| Array3::from_elem((2, 2, 3), v))
///     .collect();
/// let m = temporal_median(&frames);
/// assert_eq!(m[[0, 0, 0]], (0.2 + 0.3) / 2.0);
/// ```
pub fn temporal_median(frames: &[Array3<f32>]) -> Array3<f32> {
    if frames.is_empty() {
        return Array3::zeros((0, 0, 3));
    }
    let views: Vec<ArrayView3<f32>> = frames.iter().map(|f| f.view()).collect();
    temporal_median_of(&views)
}

/// [`temporal_median`] of views (one channel for a clip of mattes: `a.view().insert_axis
/// (Axis(2))`); panics on an empty slice or on views that differ in shape.
pub fn temporal_median_of(views: &[ArrayView3<f32>]) -> Array3<f32> {
    let (h, w, c) = views[0].dim();
    for f in views {
        assert_eq!(
            f.dim(),
            (h, w, c),
            "temporal_median: frames differ in shape"
        );
    }
    let k = views.len();
    let mut out = Array3::<f32>::zeros((h, w, c));
    let net = Network::new(k);
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each_init(
            || Vec::with_capacity(k),
            |buf, (y, mut row)| {
                // Each frame's row as a slice where it is contiguous (indexing through
                // the 3-D views costs more than the median of a few samples).
                let rows: Option<Vec<&[f32]>> = views
                    .iter()
                    .map(|v| (*v).index_axis_move(Axis(0), y).to_slice())
                    .collect();
                let mut x0 = 0;
                if let (Some(net), Some(rows), Some(out)) = (&net, &rows, row.as_slice_mut()) {
                    // Eight samples of the row at a time, sorted side by side (the same
                    // values as the selection below: bake::sorting).
                    let len = w * c;
                    let mut keys = vec![[0u32; LANES]; k];
                    let mut q = 0;
                    while q + LANES <= len {
                        for (key, r) in keys.iter_mut().zip(rows) {
                            for l in 0..LANES {
                                key[l] = order_key(r[q + l]);
                            }
                        }
                        net.sort(&mut keys);
                        for l in 0..LANES {
                            let upper = from_order_key(keys[k / 2][l]);
                            out[q + l] = if k % 2 == 1 {
                                upper
                            } else {
                                (from_order_key(keys[k / 2 - 1][l]) + upper) / 2.0
                            };
                        }
                        q += LANES;
                    }
                    x0 = q / c;
                    // The samples of pixel x0 before q are done; redo that pixel whole.
                }
                for x in x0..w {
                    for ch in 0..c {
                        buf.clear();
                        match &rows {
                            Some(rows) => buf.extend(rows.iter().map(|r| r[x * c + ch])),
                            None => buf.extend(views.iter().map(|v| v[[y, x, ch]])),
                        }
                        row[[x, ch]] = median_in_place(buf);
                    }
                }
            },
        );
    out
}

/// Median of a non-empty buffer (reordered in place); even length → mean of the middle two.
pub fn median_in_place(buf: &mut [f32]) -> f32 {
    let n = buf.len();
    let mid = n / 2;
    let (lower, upper_mid, _) = buf.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    let upper_mid = *upper_mid;
    if n % 2 == 1 {
        upper_mid
    } else {
        // The lower middle value is the largest of the left partition.
        let lower_mid = lower
            .iter()
            .copied()
            .max_by(|a, b| a.total_cmp(b))
            .unwrap_or(upper_mid);
        (lower_mid + upper_mid) / 2.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odd_and_even_counts_match_hand_values() {
        let mut odd = [5.0f32, 1.0, 3.0];
        assert_eq!(median_in_place(&mut odd), 3.0);
        let mut even = [4.0f32, 1.0, 3.0, 2.0];
        assert_eq!(median_in_place(&mut even), 2.5);
        let mut one = [7.0f32];
        assert_eq!(median_in_place(&mut one), 7.0);
    }

    #[test]
    fn empty_clip_gives_empty_image() {
        assert_eq!(temporal_median(&[]).dim(), (0, 0, 3));
    }
}
