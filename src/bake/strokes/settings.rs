//! The stroke extractor's settings and their checks.

use serde::{Deserialize, Serialize};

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
    /// Checks the settings; [`extract_strokes`](super::extract_strokes) returns no strokes (with a note) when this fails.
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
