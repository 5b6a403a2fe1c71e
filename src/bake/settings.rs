//! What an extraction is told ([`ExtractSettings`], recorded in the pack's manifest), the
//! checks of those settings, and the memory a bake of a given size needs, estimated
//! before any work.

use crate::bake::{solve, strokes};
use crate::light::OpticsSettings;
use crate::light::envmap::PlateEnvSettings;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Everything `extract` can be told. Recorded in the pack's manifest.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ExtractSettings {
    pub solve: solve::SolveSettings,
    pub strokes: strokes::StrokeSettings,
    pub optics: OpticsSettings,
    /// Horizontal field of view of the camera that shot the clip, for the environment map
    /// built from the clean plate (docs/math.md §5; the paper's footage: about 36°).
    pub hfov_deg: f64,
    pub plate_env: PlateEnvSettings,
    /// Columns of the atlas grid.
    pub atlas_columns: u32,
    /// Estimate the camera's drift per frame and align the frames onto the middle one
    /// before solving ([`align`]); off, the frames are solved as they are (the drift is
    /// still measured and reported).
    #[serde(default = "yes")]
    pub align: bool,
}

fn yes() -> bool {
    true
}

impl Default for ExtractSettings {
    fn default() -> Self {
        ExtractSettings {
            solve: solve::SolveSettings::default(),
            strokes: strokes::StrokeSettings::default(),
            optics: OpticsSettings::default(),
            hfov_deg: 36.0,
            plate_env: PlateEnvSettings::default(),
            atlas_columns: crate::pack::atlas::DEFAULT_COLUMNS,
            align: true,
        }
    }
}

/// Bytes of extraction state per pixel of every frame: the frames (f32 RGB, 12), their
/// aligned copies while aligning (12), α (4) and the solver's per-frame weights. Fitted
/// to peak RSS (`/usr/bin/time -v`) of 640×480 × 20, 1280×720 × 8 and 1280×720 × 20
/// extracts: 30.3 bytes per pixel-frame, 194 per pixel, 16.5 MB fixed (ARCHITECTURE.md,
/// "Budgets"); rounded up, plus the α an extrapolated round keeps of its start (4;
/// docs/math.md §9).
pub const BYTES_PER_PIXEL_FRAME: f64 = 36.0;
/// Bytes per pixel of the frame independent of the count: S, the median, the sparsity
/// map, the direction's FFT buffers, stroke images.
pub const BYTES_PER_PIXEL: f64 = 200.0;
/// The program, its libraries and thread stacks.
pub const BASE_BYTES: f64 = 64.0 * (1u64 << 20) as f64;

/// Checks the settings before any frame is read: every value within its bounds (this is the
/// one place they are written; the CLI only parses), and the transfer table small enough
/// to fit in a `light.bin` the loader accepts ([`crate::pack::codec::MAX_PAYLOAD`]).
pub fn check_settings(settings: &ExtractSettings) -> Result<(), String> {
    use crate::light::check_range;
    let s = &settings.solve;
    check_range("--tolerance", s.tolerance, 0.0, 1.0)?;
    check_range("--lambda", s.lambda, 0.0, 1e6)?;
    check_range("--mu", s.mu, 0.0, 1e6)?;
    check_range("--sparsity", s.sparsity, 0.0, 100.0)?;
    check_range("--strokes", settings.strokes.count as f64, 1.0, 65_536.0)?;
    check_range("--hfov", settings.hfov_deg, 1.0, 179.0)?;
    let o = &settings.optics;
    o.check()?;
    let values = crate::light::table::TransferTable::expected_len(o.table_resolution, o.bands)
        .map(|n| n as f64)
        .unwrap_or(f64::INFINITY);
    let bytes = 4.0 * values;
    let limit = crate::pack::codec::MAX_PAYLOAD as f64;
    if bytes > limit {
        let mut max_r = 1u32;
        while 4.0 * 6.0 * ((max_r + 1) as f64).powi(2) * (o.bands * o.bands) as f64 <= limit {
            max_r += 1;
        }
        return Err(format!(
            "--table-resolution {} with {} bands makes a {} transfer table, above the {} a \
             pack may hold; at {} bands the largest resolution is {max_r}",
            o.table_resolution,
            o.bands,
            crate::budget::Bytes(bytes.min(u64::MAX as f64) as u64),
            crate::budget::Bytes(limit as u64),
            o.bands
        ));
    }
    Ok(())
}

/// The peak memory of extracting `frames` frames of `width` × `height` (see
/// [`BYTES_PER_PIXEL_FRAME`]), for [`crate::budget::Estimate::check`].
pub fn memory_estimate(
    frames: usize,
    width: usize,
    height: usize,
    settings: &ExtractSettings,
) -> crate::budget::Estimate {
    let px = width as f64 * height as f64;
    let o = &settings.optics;
    let table = crate::light::table::TransferTable::expected_len(o.table_resolution, o.bands)
        .map(|n| n as f64 * 4.0)
        .unwrap_or(f64::INFINITY);
    let mut e = crate::budget::Estimate::default();
    e.add(
        format!("{frames} frames of {width}×{height}"),
        BYTES_PER_PIXEL_FRAME * px * frames as f64,
    )
    .add("per-pixel solver state", BYTES_PER_PIXEL * px)
    // Baked, bordered for the GPU, and encoded: three copies at the peak.
    .add("the transfer table", 3.0 * table)
    .add("the program", BASE_BYTES);
    e
}

/// Where the environment lighting comes from.
#[derive(Clone, Debug)]
pub enum EnvSource {
    /// The extracted clean plate, mapped onto the sphere with `hfov_deg`.
    Plate,
    /// An equirectangular panorama (.hdr, .exr, or sRGB PNG/JPEG).
    Panorama(PathBuf),
}
