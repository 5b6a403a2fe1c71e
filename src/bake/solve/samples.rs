//! Row-major views of the solver's arrays, which every step reads sample by sample.

use ndarray::{Array2, Array3};
use std::borrow::Cow;

/// Row-major samples of an image, borrowed when it is already contiguous.
pub(super) fn samples3(a: &Array3<f32>) -> Cow<'_, [f32]> {
    match a.as_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(a.iter().copied().collect()),
    }
}

/// Row-major samples of a matte, borrowed when it is already contiguous.
pub(super) fn samples2(a: &Array2<f32>) -> Cow<'_, [f32]> {
    match a.as_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(a.iter().copied().collect()),
    }
}
