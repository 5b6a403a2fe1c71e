//! The frames as the static solve sees them (docs/math.md §19): each moving pixel filled
//! with the median of its static samples, in a copy or in the frames themselves with their
//! own samples kept to be put back.

use ndarray::{Array2, Array3};
use rayon::prelude::*;

/// The frames as the static solve sees them: every moving pixel replaced by the median of
/// that pixel's static samples (or by S⁰ where it moves in every frame), so moving objects
/// neither feed the S-step nor become α (docs/math.md §19). A copy: [`fill_static`] does
/// the same to the frames themselves.
pub(crate) fn static_frames(
    frames: &[Array3<f32>],
    masks: &[Array2<bool>],
    median: &Array3<f32>,
) -> Vec<Array3<f32>> {
    let mut out = frames.to_vec();
    fill_static(&mut out, masks, median);
    out
}

/// The moving pixels' own samples, taken out of the frames by [`fill_static`]: per frame,
/// in raster order of its mask.
pub(crate) struct Moved(Vec<Vec<[f32; 3]>>);

impl Moved {
    /// Puts the samples back: the frames are again, bit for bit, what [`fill_static`] was
    /// given.
    pub(crate) fn restore(self, frames: &mut [Array3<f32>], masks: &[Array2<bool>]) {
        assert!(
            frames.len() == masks.len() && masks.len() == self.0.len(),
            "the frames and masks that were filled"
        );
        frames
            .par_iter_mut()
            .zip(masks)
            .zip(self.0)
            .for_each(|((f, m), kept)| {
                let mut kept = kept.into_iter();
                for ((y, x), _) in m.indexed_iter().filter(|(_, v)| **v) {
                    let px = kept.next().expect("one sample kept per moving pixel");
                    for (c, v) in px.into_iter().enumerate() {
                        f[[y, x, c]] = v;
                    }
                }
                assert!(kept.next().is_none(), "one sample kept per moving pixel");
            });
    }
}

/// [`static_frames`] in place: the frames become what the static solve sees, and the
/// samples they held at the moving pixels are returned, so that [`Moved::restore`] gives
/// the footage back. The extract's path: the static solve then holds the frames once, not
/// twice (at 1920×1080 × 20, 0.5 GB).
pub(crate) fn fill_static(
    frames: &mut [Array3<f32>],
    masks: &[Array2<bool>],
    median: &Array3<f32>,
) -> Moved {
    let w = median.dim().1;
    // Where any frame moves, from the masks' rows side by side (one pass over each mask
    // instead of a lookup in every mask per pixel).
    let any: Vec<bool> = {
        let mut any = vec![false; median.dim().0 * w];
        for m in masks {
            for (a, &v) in any.iter_mut().zip(m.iter()) {
                *a |= v;
            }
        }
        any
    };
    let mut fill = median.clone();
    fill.axis_iter_mut(ndarray::Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut row)| {
            let mut values = Vec::with_capacity(frames.len());
            for x in 0..w {
                if !any[y * w + x] {
                    continue;
                }
                for c in 0..3 {
                    values.clear();
                    values.extend(
                        frames
                            .iter()
                            .zip(masks)
                            .filter(|(_, m)| !m[[y, x]])
                            .map(|(f, _)| f[[y, x, c]]),
                    );
                    if !values.is_empty() {
                        row[[x, c]] = crate::bake::median::median_in_place(&mut values);
                    }
                }
            }
        });
    Moved(
        frames
            .par_iter_mut()
            .zip(masks)
            .map(|(f, m)| {
                let mut kept = Vec::new();
                // Rows with nothing moving are left as they are.
                for (y, row) in m.outer_iter().enumerate() {
                    if !row.iter().any(|&v| v) {
                        continue;
                    }
                    for (x, &moving) in row.iter().enumerate() {
                        if moving {
                            kept.push([f[[y, x, 0]], f[[y, x, 1]], f[[y, x, 2]]]);
                            for c in 0..3 {
                                f[[y, x, c]] = fill[[y, x, c]];
                            }
                        }
                    }
                }
                kept
            })
            .collect(),
    )
}
