//! The offline baker: from a clip of real rain to an asset pack (docs/math.md §1, §2), in
//! stages that each do one thing:
//!
//! 0. [`align`] — camera drift: frames translated onto the middle frame's grid;
//! 1. [`median`] — temporal median, the solver's initial background;
//! 2. [`solve`] — EM on the energy of docs/math.md §1 for α, S, C (with [`direction`] per frame);
//! 3. [`strokes`] — rotate, erode, dilate, blur, label, score, cut into atlas cells;
//! 4. [`transfer`] and [`crate::light`] — zonal coefficients, the transfer table, and the
//!    environment's SH from the clean plate (or a panorama);
//! 5. [`crate::pack`] — the asset pack an artist receives.

pub mod align;
pub mod derain;
pub mod direction;
pub mod median;
pub mod motion;
pub mod solve;
pub mod sorting;
pub mod strokes;
pub mod tiles;
pub mod transfer;
pub mod window;

use crate::clip::Clip;
use crate::light::envmap::{self, PlateEnvSettings};
use crate::light::{LightData, OpticsSettings};
use crate::pack::manifest::{self, AtlasInfo, LightInfo, Manifest, RainInfo, Source, StrokeEntry};
use crate::pack::{Atlas, Pack};
use crate::progress::Progress;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Instant;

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
    pub proxy: Vec<tiles::plan::Rect>,
    /// Scratch space the frames and α took on disk.
    pub scratch_bytes: u64,
}

/// What `extract` produces: the pack, the solver's solution (for `--background` and
/// `--alpha`), and the report.
pub struct Extraction {
    pub pack: Pack,
    /// The solver's solution, in the values it solved on (see [`Extraction::background_linear`]).
    pub solution: solve::Solution,
    /// The clean plate in linear light, whatever encoding the solver worked on.
    pub background_linear: ndarray::Array3<f32>,
    pub report: Report,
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
    Spill(#[from] tiles::spill::SpillError),
}

/// Runs the whole bake on a loaded clip: align, solve, direction, strokes, light. The
/// `rainbake extract` command ([`crate::commands::extract`]) adds the checks of its
/// outputs, the memory budget and the files it writes. The clip's frames serve as the
/// solve's scratch ([`bake_clip`]) and are as loaded again when it returns.
///
/// ```no_run
/// use rainbake::bake::{EnvSource, ExtractSettings, extract};
/// use rainbake::progress::NoProgress;
///
/// let mut clip = rainbake::clip::load("shots/rain_a".as_ref(), &Default::default(), &NoProgress)?;
/// let out = extract(&mut clip, &ExtractSettings::default(), &EnvSource::Plate, &NoProgress)?;
/// println!("direction {:+.2}°, {} strokes", out.report.direction_deg, out.report.strokes);
/// let mut pack = out.pack;
/// pack.save("shots/rain_a.rainpack".as_ref())?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn extract(
    clip: &mut Clip,
    settings: &ExtractSettings,
    env: &EnvSource,
    progress: &dyn Progress,
) -> Result<Extraction, ExtractError> {
    let t0 = Instant::now();
    let (baked, solution) = bake_clip(clip, settings, progress)?;
    let (pack, background_linear, report) = finish(baked, settings, env, t0, progress)?;
    Ok(Extraction {
        pack,
        solution,
        background_linear,
        report,
    })
}

/// The bake of a loaded clip up to its strokes (align, solve, direction, strokes), and the
/// solver's solution: what [`finish`] turns into a pack, and what a windowed extraction
/// pools across windows. The frames the solve reads are its scratch while it runs (the
/// clip's own, or their aligned copy where the camera drifted), so that moving objects'
/// pixels are filled in them rather than in another copy; the clip's frames are as loaded
/// when this returns.
pub fn bake_clip(
    clip: &mut Clip,
    settings: &ExtractSettings,
    progress: &dyn Progress,
) -> Result<(Baked, solve::Solution), ExtractError> {
    let t0 = Instant::now();
    let mut notes = Vec::new();
    solve::validate_frames(&clip.frames)?;
    progress.stage("align", 0);
    let reference = clip.frames.len() / 2;
    let shifts = align::estimate_shifts(&clip.frames, reference);
    let drift = align::max_drift(&shifts);
    let moved = drift >= align::MIN_SHIFT_PX;
    let mut aligned_frames;
    // The solve's scratch: it fills moving objects' pixels in these frames and puts the
    // footage back before it returns (`solve::solve_in_place`).
    let frames: &mut [ndarray::Array3<f32>] = if moved && settings.align {
        aligned_frames = align::align(&clip.frames, &shifts);
        &mut aligned_frames
    } else {
        &mut clip.frames
    };
    if moved {
        let msg = drift_note(drift, reference, settings.align);
        progress.note(&msg);
        notes.push(msg);
    }
    let t_align = t0.elapsed().as_secs_f64();

    let t_s = Instant::now();
    let solution = solve::solve_in_place(frames, &settings.solve, progress)?;
    let t_solve = t_s.elapsed().as_secs_f64();

    let t1 = Instant::now();
    // The strokes are cut along the final α's directions, as a tiled extraction cuts them.
    let (_, angles) = solve::used_angles(
        &solution.directions,
        settings.solve.direction_min_confidence,
    );
    // Strokes never come from a moving object (docs/math.md §19).
    let clear = solution
        .motion
        .as_ref()
        .filter(|m| m.any())
        .map(|m| m.clear_of(&solution.alpha));
    let alpha = clear.as_ref().unwrap_or(&solution.alpha);
    let cut = strokes::extract_strokes(alpha, &angles, &settings.strokes, progress);
    let t_strokes = t1.elapsed().as_secs_f64();
    let solved = Solved {
        background: solution.background.clone(),
        color: solution.color,
        direction: solution.direction,
        directions_deg: solution.directions.iter().map(|d| d.angle_deg).collect(),
        camera_shift_px: shifts,
        aligned: moved && settings.align,
        reference_frame: reference,
        noise_model: solution.noise_model,
        noise_ratio: solution.noise_ratio,
        sparsity: solution.sparsity_kappa.filter(|&k| k > 0.0),
        energy: solution.energy.clone(),
        iterations: solution.iterations,
        converged: solution.converged,
        motion: solution.motion.as_ref().map(motion::Motion::report),
    };
    if let Some(m) = solved.motion.as_ref().filter(|m| m.too_dense) {
        let msg = format!(
            "the rain is too dense to tell moving objects from it (its sheets survive every \
             opening up to {} px; docs/math.md §19): every pixel was solved as static",
            m.size_px
        );
        progress.note(&msg);
        notes.push(msg);
    }
    if let Some(m) = &solved.motion
        && m.share > 0.0
    {
        let msg = format!(
            "moving objects cover {:.1}% of the pixel-frames (docs/math.md §19): they were \
             kept out of the static background and the strokes, and their α solved against \
             their own surface",
            100.0 * m.share
        );
        progress.note(&msg);
        notes.push(msg);
    }
    let info = ClipInfo::of(clip);
    let timings = Timings {
        align: t_align,
        solve: t_solve,
        strokes: t_strokes,
        ..Timings::default()
    };
    let baked = Baked {
        info,
        solved,
        cut,
        notes,
        timings,
    };
    Ok((baked, solution))
}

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
    pub video: Option<crate::pack::manifest::VideoOrigin>,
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

/// A clip baked up to its strokes ([`bake_clip`], the tiled [`tiles::bake_source`]): what
/// [`finish`] turns into a pack and a report.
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

/// The stages after the strokes, shared by the whole and the tiled extraction: the light
/// (from the clean plate or a panorama), the atlas, the manifest and the report.
/// `t0` is when the work began, for the report's total.
pub fn finish(
    baked: Baked,
    settings: &ExtractSettings,
    env: &EnvSource,
    t0: Instant,
    progress: &dyn Progress,
) -> Result<(Pack, ndarray::Array3<f32>, Report), ExtractError> {
    let Baked {
        info,
        solved,
        cut,
        mut notes,
        mut timings,
    } = baked;
    if cut.is_empty() {
        let msg = "no rain strokes found: the clip's α is (nearly) empty; the pack has no strokes"
            .to_string();
        progress.note(&msg);
        notes.push(msg);
    }

    // With `--encoding encoded` the solver worked on stored sRGB values; light and every
    // output are linear, so decode the plate and the colour here, once.
    let encoded = info.encoding == crate::imageio::Encoding::Encoded;
    let background_linear = if encoded {
        solved.background.mapv(crate::imageio::srgb_to_linear)
    } else {
        solved.background.clone()
    };
    let rain_color = if encoded {
        solved.color.map(crate::imageio::srgb_to_linear)
    } else {
        solved.color
    };
    let t2 = Instant::now();
    progress.stage("light", 0);
    let bands = settings.optics.bands;
    let (env_sh, env_source) = match env {
        EnvSource::Plate => {
            let pano =
                envmap::from_plate(&background_linear, settings.hfov_deg, &settings.plate_env);
            (
                envmap::project_equirect(&pano, bands),
                format!("clean plate, hfov {}°", settings.hfov_deg),
            )
        }
        EnvSource::Panorama(path) => {
            let pano = envmap::load_panorama(path)?;
            (
                envmap::project_equirect(&pano, bands),
                format!("panorama {}", path.display()),
            )
        }
    };
    let light: LightData = transfer::bake_light(&settings.optics, env_sh);
    timings.light = t2.elapsed().as_secs_f64();
    timings.total = t0.elapsed().as_secs_f64();

    let mattes: Vec<_> = cut.iter().map(|s| s.matte.clone()).collect();
    let atlas = Atlas::from_mattes(
        &mattes,
        settings.strokes.cell_width,
        settings.strokes.cell_height,
        settings.atlas_columns,
    );
    let cell: Vec<_> = (0..cut.len()).map(|i| atlas.cell_extent(i)).collect();
    let entries = cut
        .iter()
        .enumerate()
        .map(|(i, s)| StrokeEntry {
            cell: atlas.cell_rect(i),
            source_frame: s.source_frame as u32,
            source_position: s.source_position,
            source_length_px: s.length_px,
            source_width_px: s.width_px,
            cell_length_px: cell[i].length_px,
            cell_width_px: cell[i].width_px,
            peak_alpha: s.peak_alpha,
            score: s.score,
        })
        .collect();
    let manifest = Manifest {
        format: manifest::PACK_FORMAT.into(),
        format_version: manifest::PACK_FORMAT_VERSION,
        rainbake_version: env!("CARGO_PKG_VERSION").into(),
        source: Source {
            digest: info.digest.clone(),
            frames: info.frames.clone(),
            width: info.width as u32,
            height: info.height as u32,
            video: info.video.clone(),
        },
        settings: serde_json::to_value(settings).unwrap_or(serde_json::Value::Null),
        rain: RainInfo {
            direction_deg: solved.direction.angle_deg,
            direction_confidence: solved.direction.confidence,
            color: rain_color,
        },
        atlas: AtlasInfo {
            file: crate::pack::ATLAS_FILE.into(),
            cell_width: atlas.cell_width,
            cell_height: atlas.cell_height,
            columns: atlas.columns,
            rows: atlas.rows,
        },
        light: LightInfo {
            file: crate::pack::LIGHT_FILE.into(),
            bytes: 0, // filled in by Pack::save
            bands: light.optics.bands,
            table_resolution: light.optics.table_resolution,
            orders: light.optics.orders,
            ior: light.optics.ior,
        },
        strokes: entries,
    };
    let report = Report {
        frames: info.frames.len(),
        width: info.width,
        height: info.height,
        direction_deg: solved.direction.angle_deg,
        directions_deg: solved.directions_deg,
        direction_confidence: solved.direction.confidence,
        rain_color,
        camera_shift_px: solved.camera_shift_px,
        aligned: solved.aligned,
        reference_frame: solved.reference_frame,
        noise_model: solved.noise_model,
        noise_ratio: solved.noise_ratio,
        sparsity: solved.sparsity,
        energy: solved.energy,
        iterations: solved.iterations,
        converged: solved.converged,
        motion: solved.motion,
        strokes: cut.len(),
        encoding: info.encoding,
        env_source,
        timings_s: timings,
        notes,
        windows: None,
        tiling: None,
        pack: None,
    };
    Ok((
        Pack {
            manifest,
            atlas,
            light,
        },
        background_linear,
        report,
    ))
}
