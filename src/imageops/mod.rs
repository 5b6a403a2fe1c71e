//! General image operations on `ndarray` images (f32 samples; 2-D `(height, width)` or 3-D
//! `(height, width, channels)`), one file per family. Each operation has exactly one
//! [`Border`] rule, named where a reader of a call site can see it:
//!
//! | operation | border rule | reference it matches |
//! |---|---|---|
//! | [`morphology::erode`], [`morphology::dilate`] (rectangle) | [`morphology::BORDER`] = replicate (outside ignored) | `cv2.erode` / `cv2.dilate` default |
//! | [`gaussian::convolve_axis`], [`gaussian::vertical_blur`] | the caller's, an argument | `cv2.GaussianBlur` with that border |
//! | [`rotation::rotate`], [`rotation::bilinear`] | [`rotation::BORDER`] = zero | `cv2.warpAffine(BORDER_CONSTANT, 0)`, `skimage.transform.warp(mode="constant")` |
//! | [`label::label_components`] (8-connected) | [`label::BORDER`] = zero (outside is background) | `skimage.measure.label(connectivity=2)` |
//!
//! The stroke extractor (`bake::strokes`) and the plate blur (`runtime::passes::blur`) are
//! their callers; ARCHITECTURE.md ("Image operations") says why these are hand-written
//! rather than imageproc's.

mod bands;
mod border;
pub mod gaussian;
pub mod label;
pub mod morphology;
pub mod rotation;
mod simd;

pub use border::Border;
