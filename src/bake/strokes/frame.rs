//! One frame made ready for measuring: α rotated so its rain is vertical, opened (erosion
//! then dilation), blurred along the rain, thresholded and labelled.

use ndarray::{Array2, Axis};
use rayon::prelude::*;

use super::settings::StrokeSettings;
use crate::imageops::Border;
use crate::imageops::gaussian;
use crate::imageops::label::label_components;
use crate::imageops::morphology::{dilate, erode};
use crate::imageops::rotation::{Rotation, rotate};

/// The border rule of the extractor's blur along the rain: reflect-101, OpenCV's default,
/// which `cv2.GaussianBlur` applies in the reference tests.
pub const BLUR_BORDER: Border = Border::Reflect101;

/// α with non-finite values as 0 and everything clamped to [0, 1].
pub(super) fn sanitize(alpha: &Array2<f32>) -> Array2<f32> {
    alpha.mapv(|v| {
        if v.is_finite() {
            v.clamp(0.0, 1.0)
        } else {
            0.0
        }
    })
}

/// Per-pixel temporal median, subtracted and clamped at 0 (see the notes of `bake::strokes`, point 1).
pub(super) fn remove_static(frames: &[Array2<f32>]) -> Vec<Array2<f32>> {
    let median = static_alpha(frames);
    frames
        .par_iter()
        .map(|f| without_static(f, &median))
        .collect()
}

/// The per-pixel temporal median of `frames` (the clip's static α): the clip's median
/// ([`crate::bake::median`]) over one channel, so the mean of the middle two for an even
/// count, ordered by `f32::total_cmp`.
pub(super) fn static_alpha(frames: &[Array2<f32>]) -> Array2<f32> {
    let views: Vec<_> = frames
        .iter()
        .map(|a| a.view().insert_axis(Axis(2)))
        .collect();
    crate::bake::median::temporal_median_of(&views).remove_axis(Axis(2))
}

/// `frame − median`, clamped at 0.
pub(super) fn without_static(frame: &Array2<f32>, median: &Array2<f32>) -> Array2<f32> {
    let mut d = frame - median;
    d.mapv_inplace(|v| v.max(0.0));
    d
}

/// One frame after rotation, opening and blur: everything measurement and cutting need.
pub(super) struct Prepared {
    pub(super) rot: Rotation,
    /// Rotated α before the opening (static removal applied).
    pub(super) raw: Array2<f32>,
    /// Rotated, opened, blurred α.
    pub(super) smooth: Array2<f32>,
    pub(super) labels: Array2<u32>,
    /// Pixels of each component (index = label − 1), in raster order.
    pub(super) components: Vec<Vec<(usize, usize)>>,
}

pub(super) fn prepare(alpha: &Array2<f32>, angle_deg: f64, settings: &StrokeSettings) -> Prepared {
    let (h, w) = alpha.dim();
    let rot = Rotation::new(h, w, angle_deg);
    let raw = rotate(alpha, rot.angle_deg);
    let [ex, ey] = settings.erode_radius;
    let [dx, dy] = settings.dilate_radius;
    let opened = dilate(&erode(&raw, ex, ey), dx, dy);
    let smooth = gaussian::vertical_blur(&opened, settings.blur_sigma, BLUR_BORDER);
    let mask = smooth.mapv(|v| v > settings.threshold);
    let (labels, n) = label_components(&mask);
    let mut components = vec![Vec::new(); n as usize];
    // In raster order, row by row over the labels' storage (standard layout).
    for (y, row) in labels.rows().into_iter().enumerate() {
        let row = row.to_slice().expect("standard layout");
        for (x, &l) in row.iter().enumerate() {
            if l > 0 {
                components[l as usize - 1].push((y, x));
            }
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
