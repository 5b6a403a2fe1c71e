//! What an extraction reports ([`Report`], `--report`: per window and per tile where it
//! had them, with the seconds per stage) and how it fails ([`ExtractError`]).

use crate::bake::tiles::plan::Rect;
use crate::bake::tiles::spill::SpillError;
use crate::bake::{align, motion, solve};
use crate::light::envmap;
use serde::Serialize;

/// Seconds spent in each stage. `load` and `write` are the command's own (reading the
/// frames before, writing the outputs after); `extract` leaves them 0.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Timings {
    pub load: f64,
    pub write: f64,
    pub align: f64,
    pub solve: f64,
    pub strokes: f64,
    pub light: f64,
    pub total: f64,
}

/// The machine-readable account of an extraction (`--report`).
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub frames: usize,
    pub width: usize,
    pub height: usize,
    /// Clip direction: degrees from vertical, positive clockwise as seen on screen.
    pub direction_deg: f64,
    pub directions_deg: Vec<f64>,
    pub direction_confidence: f64,
    pub rain_color: [f32; 3],
    /// The camera's translation of every frame against the reference frame, in pixels
    /// (x right, y down), and the correlation peak that measured it.
    pub camera_shift_px: Vec<align::Shift>,
    /// Whether the frames were aligned before solving (α, the background and the strokes
    /// are then on the reference frame's pixel grid).
    pub aligned: bool,
    /// The frame (0-based) the others were aligned to.
    pub reference_frame: usize,
    /// How the sparsity prior read the noise (`static` or `scene-motion`; `--noise auto`
    /// reports the model it chose).
    pub noise_model: solve::NoiseModel,
    /// The clip's median spread below the temporal median over its median bottom gap: near
    /// 1 for noise alone, ≥ 2 ([`solve::DENSE_RAIN_RATIO`]) where dense rain reaches below the
    /// median. None when the prior was off.
    pub noise_ratio: Option<f64>,
    /// The κ of the sparsity prior the solve used: `--sparsity`, or the default adapted to
    /// the clip (docs/math.md §9). Absent when the prior was off.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sparsity: Option<f64>,
    pub energy: Vec<solve::EnergyRecord>,
    pub iterations: u32,
    pub converged: bool,
    /// The pixels moving objects covered (docs/math.md §19); absent when `--motion off`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub motion: Option<motion::MotionReport>,
    pub strokes: usize,
    pub encoding: crate::imageio::Encoding,
    pub env_source: String,
    pub timings_s: Timings,
    /// Human-readable remarks (e.g. "no rain found").
    pub notes: Vec<String>,
    /// The windows a long shot was solved as (`--window N`), each on its own; absent when
    /// the clip was one problem.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub windows: Option<Vec<WindowReport>>,
    /// How the frame was cut into tiles (`--tile`); absent when it was solved whole.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tiling: Option<TilingReport>,
    /// Where the pack was written (set by the command that saved it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pack: Option<String>,
}

/// One window of a long shot (`--window N`): a static-background problem of its own.
#[derive(Clone, Debug, Serialize)]
pub struct WindowReport {
    /// Its first frame (0-based, in the clip) and how many it has.
    pub first_frame: usize,
    pub frames: usize,
    pub direction_deg: f64,
    pub direction_confidence: f64,
    pub rain_color: [f32; 3],
    /// The camera's translation of each of its frames against its own middle frame.
    pub camera_shift_px: Vec<align::Shift>,
    pub aligned: bool,
    pub noise_model: solve::NoiseModel,
    pub energy: Vec<solve::EnergyRecord>,
    pub iterations: u32,
    pub converged: bool,
    /// Strokes the window offered, and how many of them the pooled pack kept.
    pub strokes_found: usize,
    pub strokes_kept: usize,
    pub timings_s: Timings,
    pub notes: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tiling: Option<TilingReport>,
}

/// How a tiled extraction cut the frame (docs/math.md §17).
#[derive(Clone, Debug, Serialize)]
pub struct TilingReport {
    pub tiles: usize,
    /// Side of a tile's core, and the margin solved around it and dropped (overlap plus
    /// the alignment's reserve).
    pub core_px: usize,
    pub margin_px: usize,
    /// The patches of the frame whose mosaic the clip-wide quantities were solved on.
    pub proxy: Vec<Rect>,
    /// Scratch space the frames and α took on disk.
    pub scratch_bytes: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum ExtractError {
    #[error(transparent)]
    Solve(#[from] solve::SolveError),
    #[error(transparent)]
    Env(#[from] envmap::EnvError),
    #[error(transparent)]
    Clip(#[from] crate::clip::ClipError),
    #[error(transparent)]
    Spill(#[from] SpillError),
}
