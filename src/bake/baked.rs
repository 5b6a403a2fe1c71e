//! A clip baked up to its strokes, whole or tiled: what identifies the footage, the solve's
//! results and the chosen strokes, which `finish` turns into a pack. The whole
//! (`bake_clip`), tiled (`tiles`) and windowed bakes all build these.

use crate::bake::report::Timings;
use crate::bake::{align, direction, motion, solve, strokes};
use crate::clip::Clip;

/// The note for a camera that drifted `drift` px against frame `reference` (0-based).
pub(crate) fn drift_note(drift: f64, reference: usize, align: bool) -> String {
    if align {
        format!(
            "the camera moves: up to {drift:.1} px against frame {} (translation by phase \
             correlation); frames were aligned onto it before solving, so α, the \
             background and the strokes are on that frame's grid (--no-align to solve \
             the frames as they are)",
            reference + 1
        )
    } else {
        format!(
            "the camera moves: up to {drift:.1} px against frame {}; the frames were \
             solved unaligned (--no-align), so scene edges may appear in α",
            reference + 1
        )
    }
}

/// What identifies the footage in the pack and the report.
pub struct ClipInfo {
    /// Each frame's file name (for a video, the file and frame).
    pub frames: Vec<String>,
    pub width: usize,
    pub height: usize,
    pub digest: String,
    pub encoding: crate::imageio::Encoding,
    pub video: Option<crate::clip::VideoOrigin>,
}

impl ClipInfo {
    pub fn of(clip: &Clip) -> ClipInfo {
        ClipInfo {
            frames: clip.paths.iter().map(|p| file_name(p)).collect(),
            width: clip.width,
            height: clip.height,
            digest: clip.digest.clone(),
            encoding: clip.encoding,
            video: clip.video.clone(),
        }
    }
}

pub(crate) fn file_name(p: &std::path::Path) -> String {
    p.file_name()
        .unwrap_or_default()
        .to_string_lossy()
        .into_owned()
}

/// A clip baked up to its strokes (`bake::bake_clip`, the tiled `bake::tiles::bake_source`):
/// what `bake::finish` turns into a pack and a report.
pub struct Baked {
    pub info: ClipInfo,
    pub solved: Solved,
    /// The chosen strokes, best first.
    pub cut: Vec<strokes::Stroke>,
    pub notes: Vec<String>,
    pub timings: Timings,
}

/// The solve's results that the pack and the report take, whole clip or tiled.
pub struct Solved {
    /// S in the values the solver worked on.
    pub background: ndarray::Array3<f32>,
    pub color: [f32; 3],
    pub direction: direction::DirectionEstimate,
    pub directions_deg: Vec<f64>,
    pub camera_shift_px: Vec<align::Shift>,
    pub aligned: bool,
    pub reference_frame: usize,
    pub noise_model: solve::NoiseModel,
    pub noise_ratio: Option<f64>,
    pub sparsity: Option<f64>,
    pub energy: Vec<solve::EnergyRecord>,
    pub iterations: u32,
    pub converged: bool,
    /// The moving pixels' account (docs/math.md §19), when the detector ran.
    pub motion: Option<motion::MotionReport>,
}
