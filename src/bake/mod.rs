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
pub(crate) mod baked;
pub mod derain;
pub mod direction;
pub mod median;
pub(crate) mod motion;
pub(crate) mod report;
pub(crate) mod settings;
pub mod solve;
pub(crate) mod sorting;
pub mod strokes;
pub mod tiles;
pub mod transfer;
pub(crate) mod window;

use crate::clip::Clip;
use crate::light::LightData;
use crate::light::envmap;
use crate::pack::manifest::{self, AtlasInfo, LightInfo, Manifest, RainInfo, Source, StrokeEntry};
use crate::pack::{Atlas, Pack};
use crate::progress::Progress;
use std::time::Instant;

pub(crate) use baked::drift_note;
pub use baked::{Baked, ClipInfo, Solved};
pub use report::{ExtractError, Report, TilingReport, Timings, WindowReport};
pub use settings::{
    BASE_BYTES, BYTES_PER_PIXEL, BYTES_PER_PIXEL_FRAME, EnvSource, ExtractSettings, check_settings,
    memory_estimate,
};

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
