//! Extraction in tiles, for footage too large to solve whole (docs/math.md §17): peak memory
//! set by one tile, not by the frame.
//!
//! 1. **One pass over the footage.** Frame after frame is decoded and cut into the tiles'
//!    regions (core and margin), each appended to its tile's scratch file ([`spill`]); a
//!    central square (for the drift) and the *proxy*, a mosaic of patches spread over the
//!    frame ([`plan::proxy_patches`]), each one tile large, are kept in memory, and max I
//!    is taken on the way.
//! 2. **The clip-wide quantities, on the proxy.** The camera's drift (phase correlation of
//!    the central square), and a whole solve of the proxy, which records every clip-wide quantity
//!    step by step ([`crate::bake::solve::Schedule`]): C⁰, C_k after every C-step, D_k after
//!    every direction step, the rounds of every phase, the prior's noise model and floors.
//! 3. **Each tile, on its own.** Its region is read back, aligned with the clip's drift,
//!    and solved following the proxy ([`crate::bake::solve::solve_part`]): its own median,
//!    ν_i, α and S — the steps that are local — with C, D and the rounds taken from the
//!    proxy. Its core's S goes into the clean plate; its core's α into a scratch file of
//!    whole frames; its core's static α (per-pixel median over time) into one image.
//! 4. **Whole frames again.** Each frame's α is read back for the rain direction (one FFT
//!    of the whole frame) and the strokes (`bake::strokes`, frame by frame, with the same
//!    ranking as the whole extraction), then the light, atlas and pack as always.

pub mod plan;
pub(crate) mod spill;

use crate::bake::baked::{Baked, ClipInfo, Solved, drift_note, file_name};
use crate::bake::direction::{DirectionEstimate, DirectionFinder};
use crate::bake::report::{ExtractError, TilingReport, Timings};
use crate::bake::settings::{
    BYTES_PER_PIXEL, BYTES_PER_PIXEL_FRAME, ExtractSettings, memory_estimate as whole_estimate,
};
use crate::bake::{align, solve, strokes};
use crate::clip::{ClipError, FrameSource, LoadOptions};
use crate::progress::{NoProgress, Progress};
use ndarray::{Array2, Array3, s};
use plan::{ALIGN_RESERVE, Rect, Tile, TileSize, WHOLE_CLIP_LIMIT};
use rayon::prelude::*;
use spill::{AlphaSpill, Scratch, TileWriter};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// How `extract` is told to tile.
#[derive(Clone, Debug)]
pub struct TileOptions {
    pub size: TileSize,
    /// Margin solved around each core and dropped ([`plan::DEFAULT_OVERLAP`]).
    pub overlap: usize,
    /// Where the scratch files go; `None`: the system's temporary folder (`TMPDIR`).
    pub temp_dir: Option<PathBuf>,
}

impl Default for TileOptions {
    fn default() -> Self {
        TileOptions {
            size: TileSize::Auto,
            overlap: plan::DEFAULT_OVERLAP,
            temp_dir: None,
        }
    }
}

impl TileOptions {
    /// The core side for a clip of `frames` × `width` × `height`, or `None` to solve it
    /// whole: `off`, a tile that holds the frame, or (`auto`) a clip whose whole solve fits
    /// [`WHOLE_CLIP_LIMIT`].
    pub fn core_for(
        &self,
        frames: usize,
        width: usize,
        height: usize,
        settings: &ExtractSettings,
    ) -> Option<usize> {
        let margin = self.margin();
        let core = match self.size {
            TileSize::Off => return None,
            TileSize::Size(n) => n,
            TileSize::Auto => {
                let whole = whole_estimate(frames, width, height, settings);
                if whole.total() <= WHOLE_CLIP_LIMIT {
                    return None;
                }
                plan::auto_core(frames, margin, BYTES_PER_PIXEL_FRAME, BYTES_PER_PIXEL)
            }
        };
        (core < width || core < height).then_some(core)
    }

    /// The margin read around each core: the overlap and the alignment's reserve.
    pub fn margin(&self) -> usize {
        self.overlap + ALIGN_RESERVE
    }

    /// The scratch root.
    pub fn scratch_root(&self) -> PathBuf {
        self.temp_dir.clone().unwrap_or_else(std::env::temp_dir)
    }
}

/// The proxy's solve stops at this share of the tolerance (see its call).
const PROXY_TOLERANCE_SHARE: f64 = 0.5;

/// The peak memory of a tiled extraction: one tile's (or the proxy's) solve, the clean
/// plate, static α and the direction finder over the whole frame, and the strokes of the
/// frames in flight.
pub fn memory_estimate(
    frames: usize,
    width: usize,
    height: usize,
    core: usize,
    margin: usize,
    settings: &ExtractSettings,
) -> crate::budget::Estimate {
    let side = plan::proxy_side(core + 2 * margin);
    let (w, h) = (side.min(width), side.min(height));
    let px = (width * height) as f64;
    let proxy = whole_estimate(frames, w, h, settings);
    let mut e = crate::budget::Estimate::default();
    e.add(
        format!("the proxy's solve ({w}×{h}, {frames} frames; a tile's is smaller)"),
        proxy.total(),
    )
    // S, static α, a frame of α, the FFT and stroke images of the frames in flight.
    .add("whole-frame images", WHOLE_FRAME_BYTES_PER_PIXEL * px);
    e
}

/// Bytes per pixel of the frame that a tiled extraction holds whole: the clean plate (12),
/// static α (4), and per frame in flight (one per core) its α read back (4), the direction's
/// FFT (16) and the strokes' rotated, opened, blurred and labelled images (~40).
pub const WHOLE_FRAME_BYTES_PER_PIXEL: f64 = 16.0 + 60.0 * 2.0;

/// The tiled bake of `source` up to its strokes (module docs, stages 1–4).
pub fn bake_source(
    source: &dyn FrameSource,
    load: &LoadOptions,
    settings: &ExtractSettings,
    tiling: &TileOptions,
    core: usize,
    progress: &dyn Progress,
) -> Result<TiledBake, ExtractError> {
    let t0 = Instant::now();
    let (width, height) = source.size();
    let k = source.len();
    if k < solve::MIN_FRAMES {
        return Err(solve::SolveError::TooFewFrames { count: k }.into());
    }
    let margin = tiling.margin();
    let tiles = plan::grid(width, height, core, margin);
    let side = core + 2 * margin;
    let centre = plan::central(width, height, side);
    let patches = plan::proxy_patches(width, height, plan::proxy_side(side));
    let scratch_bytes = spill::bytes_needed(&tiles, k, width, height, settings.solve.motion);
    let scratch = Arc::new(Scratch::new(&tiling.scratch_root(), scratch_bytes)?);

    // 1. One pass over the footage.
    let read = read_once(source, load, &scratch, &tiles, centre, &patches, progress)?;
    let digest = source.digest()?;
    let t_load = t0.elapsed().as_secs_f64();

    // 2. Drift and the clip-wide quantities, on the proxy.
    let t_a = Instant::now();
    let mut notes = Vec::new();
    progress.stage("align", 0);
    let reference = k / 2;
    let shifts = align::estimate_shifts(&read.centre, reference);
    drop(read.centre);
    let drift = align::max_drift(&shifts);
    let aligned = drift >= align::MIN_SHIFT_PX && settings.align;
    if drift >= align::MIN_SHIFT_PX {
        let msg = drift_note(drift, reference, settings.align);
        progress.note(&msg);
        notes.push(msg);
    }
    if aligned && drift > ALIGN_RESERVE as f64 {
        let msg = format!(
            "the drift ({drift:.1} px) exceeds the {ALIGN_RESERVE} px the tiles reserve for \
             it: their overlap shrinks by {:.0} px (--tile-overlap to widen it)",
            drift - ALIGN_RESERVE as f64
        );
        progress.note(&msg);
        notes.push(msg);
    }
    let t_align = t_a.elapsed().as_secs_f64();
    let t_s = Instant::now();
    let lead = {
        let proxy_frames = if aligned {
            align::align(&read.proxy, &shifts)
        } else {
            read.proxy
        };
        // The proxy's rounds are every tile's, and a mosaic of patches settles at its own
        // round, which may come before the whole frame's (the heavy sample clip: 5 EM
        // rounds against the whole solve's 6, and 0.6 dB of background): so it runs to a
        // stricter tolerance, and the tiles to no fewer rounds than the whole would.
        let lead = solve::SolveSettings {
            tolerance: settings.solve.tolerance * PROXY_TOLERANCE_SHARE,
            ..settings.solve.clone()
        };
        solve::solve(&proxy_frames, &lead, progress)?
    };
    let follow = solve::Follow {
        schedule: &lead.schedule,
        i_max: read.i_max,
    };

    // 3. Each tile, on its own.
    progress.stage("tiles", tiles.len() as u64);
    let alpha = AlphaSpill::new(scratch.clone(), "alpha", width, height, k)?;
    // The moving-object masks (docs/math.md §19), 0/1, filled as the tiles find them.
    let motion = match settings.solve.motion {
        true => Some(AlphaSpill::new(
            scratch.clone(),
            "motion",
            width,
            height,
            k,
        )?),
        false => None,
    };
    let mut moving_px = vec![0usize; k];
    let mut motion_scale = None;
    let remove_static = settings.strokes.remove_static && k >= 3;
    let mut background = Array3::<f32>::zeros((height, width, 3));
    let mut static_alpha = Array2::<f32>::zeros((height, width));
    for (tile, path) in tiles.iter().zip(&read.tile_files) {
        let mut frames = spill::read_tile(path, tile.region, k)?;
        if aligned {
            frames = align::align(&frames, &shifts);
        }
        let part = solve::solve_part(&frames, &settings.solve, follow, &NoProgress)?;
        drop(frames);
        let (r, c) = (tile.region, tile.core);
        let core_of = |y0: usize, x0: usize| s![y0..y0 + c.height, x0..x0 + c.width];
        background
            .slice_mut(s![c.y..c.y + c.height, c.x..c.x + c.width, ..])
            .assign(&part.background.slice(s![
                c.y - r.y..c.y - r.y + c.height,
                c.x - r.x..c.x - r.x + c.width,
                ..
            ]));
        for (f, a) in part.alpha.iter().enumerate() {
            alpha.put(f, r, c, a)?;
        }
        if let (Some(spill), Some(m)) = (&motion, &part.motion) {
            motion_scale = Some(m.scale);
            for (f, mask) in m.masks.iter().enumerate() {
                let core_mask = mask.slice(core_of(c.y - r.y, c.x - r.x));
                moving_px[f] += core_mask.iter().filter(|&&v| v).count();
                spill.put(f, r, c, &mask.mapv(|v| if v { 1.0 } else { 0.0 }))?;
            }
        }
        if remove_static {
            let clean: Vec<Array2<f32>> = part.alpha.par_iter().map(strokes::sanitized).collect();
            static_alpha
                .slice_mut(core_of(c.y, c.x))
                .assign(&strokes::static_alpha(&clean).slice(core_of(c.y - r.y, c.x - r.x)));
        }
        progress.advance(1);
    }
    let t_solve = t_s.elapsed().as_secs_f64();

    // 4. Whole frames: the direction, then the strokes.
    let t_st = Instant::now();
    progress.stage("direction", k as u64);
    let estimates: Vec<DirectionEstimate> = (0..k)
        .into_par_iter()
        .map_init(
            || DirectionFinder::new(width, height),
            |finder, f| {
                let a = alpha.frame(f)?;
                progress.advance(1);
                Ok(finder.estimate(&a))
            },
        )
        .collect::<Result<_, spill::SpillError>>()?;
    let (direction, used) = solve::used_angles(&estimates, settings.solve.direction_min_confidence);
    let motion_report = motion_scale.map(|scale| {
        let px = (width * height) as f64;
        let frame_shares: Vec<f64> = moving_px.iter().map(|&n| n as f64 / px).collect();
        crate::bake::motion::MotionReport {
            share: frame_shares.iter().sum::<f64>() / k as f64,
            frame_shares,
            threshold: scale.threshold,
            size_px: scale.size_px,
            too_dense: scale.too_dense,
        }
    });
    let clear_of = motion
        .as_ref()
        .zip(motion_report.as_ref())
        .filter(|(_, r)| r.share > 0.0)
        .map(|(spill, r)| (spill, r.size_px));
    let cut = pick_strokes(
        &alpha,
        &used,
        remove_static.then_some(&static_alpha),
        clear_of,
        settings,
        progress,
    )?;
    let t_strokes = t_st.elapsed().as_secs_f64();

    let paths: Vec<PathBuf> = (0..k).map(|f| source.frame_path(f)).collect();
    let info = ClipInfo {
        frames: paths.iter().map(|p| file_name(p)).collect(),
        width,
        height,
        digest,
        encoding: load.encoding,
        video: source.video(),
    };
    let solved = Solved {
        background,
        color: lead.color,
        direction,
        directions_deg: estimates.iter().map(|d| d.angle_deg).collect(),
        camera_shift_px: shifts,
        aligned,
        reference_frame: reference,
        noise_model: lead.noise_model,
        noise_ratio: lead.noise_ratio,
        sparsity: lead.sparsity_kappa.filter(|&k| k > 0.0),
        // The proxy's record: every tile follows its steps, each on its own region.
        energy: lead.energy.clone(),
        iterations: lead.iterations,
        converged: lead.converged,
        motion: motion_report,
    };
    let timings = Timings {
        load: t_load,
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
    let tiling = TilingReport {
        tiles: tiles.len(),
        core_px: core,
        margin_px: margin,
        proxy: patches.iter().map(|(r, _)| *r).collect(),
        scratch_bytes,
    };
    Ok(TiledBake {
        baked,
        alpha,
        motion,
        paths,
        tiling,
    })
}

/// A source baked in tiles up to its strokes ([`bake_source`]).
pub struct TiledBake {
    pub baked: Baked,
    pub alpha: AlphaSpill,
    /// Every frame's moving-object mask (1 moving), when the detector ran.
    pub motion: Option<AlphaSpill>,
    pub paths: Vec<PathBuf>,
    pub tiling: TilingReport,
}

/// What the one pass over the footage leaves.
struct ReadOnce {
    tile_files: Vec<PathBuf>,
    /// The central square of every frame, for the drift.
    centre: Vec<Array3<f32>>,
    /// The proxy mosaic of every frame.
    proxy: Vec<Array3<f32>>,
    i_max: f32,
}

/// Decodes every frame once (several at a time, unless the source is a stream), checks it,
/// appends its tile regions to the scratch files and keeps its central square and proxy.
fn read_once(
    source: &dyn FrameSource,
    load: &LoadOptions,
    scratch: &Scratch,
    tiles: &[Tile],
    centre: Rect,
    patches: &[(Rect, [usize; 2])],
    progress: &dyn Progress,
) -> Result<ReadOnce, ExtractError> {
    let (width, height) = source.size();
    let k = source.len();
    for s in source.skipped() {
        progress.note(&crate::clip::skip_note(s));
    }
    progress.stage("decode", k as u64);
    let mut writer = TileWriter::new(scratch, tiles)?;
    let mut out = ReadOnce {
        tile_files: Vec::new(),
        centre: Vec::with_capacity(k),
        proxy: Vec::with_capacity(k),
        i_max: 0.0,
    };
    let batch = if source.sequential() {
        1
    } else {
        rayon::current_num_threads().max(1)
    };
    for start in (0..k).step_by(batch) {
        let end = (start + batch).min(k);
        let decoded: Vec<Result<Array3<f32>, ClipError>> = (start..end)
            .into_par_iter()
            .map(|f| {
                let img = source.read(f, load.encoding, load.limits)?;
                check_frame(&source.frame_path(f), &img, width, height)?;
                Ok(img)
            })
            .collect();
        for img in decoded {
            let img = img?;
            out.i_max = img.iter().copied().fold(out.i_max, f32::max);
            out.centre.push(crop(&img, centre));
            let (mw, mh) = plan::mosaic_size(patches);
            let mut mosaic = Array3::<f32>::zeros((mh, mw, 3));
            for (r, [x, y]) in patches {
                mosaic
                    .slice_mut(s![*y..y + r.height, *x..x + r.width, ..])
                    .assign(&crop(&img, *r));
            }
            out.proxy.push(mosaic);
            writer.push(&img)?;
            progress.advance(1);
        }
    }
    out.tile_files = writer.finish()?;
    Ok(out)
}

fn crop(img: &Array3<f32>, r: Rect) -> Array3<f32> {
    img.slice(s![r.y..r.y + r.height, r.x..r.x + r.width, ..])
        .to_owned()
}

fn check_frame(
    path: &Path,
    img: &Array3<f32>,
    width: usize,
    height: usize,
) -> Result<(), ClipError> {
    crate::clip::check_frame(path, img, width, height)?;
    // The solver's own check (finite values) runs on each tile; a NaN is refused here with
    // the file's name instead.
    if let Some(((y, x, c), v)) = img.indexed_iter().find(|(_, v)| !v.is_finite()) {
        return Err(ClipError::NonFinite {
            path: path.to_path_buf(),
            value: *v,
            x,
            y,
            channel: c,
        });
    }
    Ok(())
}

/// The strokes of every frame, read back from `alpha` one frame at a time: the whole
/// extraction's choice ([`strokes::extract_strokes`]), frame by frame.
fn pick_strokes(
    alpha: &AlphaSpill,
    angles: &[f64],
    static_alpha: Option<&Array2<f32>>,
    clear_of: Option<(&AlphaSpill, usize)>,
    settings: &ExtractSettings,
    progress: &dyn Progress,
) -> Result<Vec<strokes::Stroke>, ExtractError> {
    let s = &settings.strokes;
    if let Err(e) = s.validate() {
        progress.note(&format!("no strokes extracted: {e}"));
        return Ok(Vec::new());
    }
    if s.count == 0 {
        return Ok(Vec::new());
    }
    progress.stage("strokes", alpha.frames as u64);
    let per_frame: Vec<Vec<_>> = (0..alpha.frames)
        .into_par_iter()
        .map(|f| {
            let mut a = strokes::sanitized(&alpha.frame(f)?);
            // No stroke from a moving object (docs/math.md §19), as in the whole bake.
            if let Some((spill, radius)) = clear_of {
                let mask = spill.frame(f)?.mapv(|v| v > 0.5);
                crate::bake::motion::clear(&mut a, &mask, radius);
            }
            let clean = match static_alpha {
                Some(m) => strokes::without_static(&a, m),
                None => a,
            };
            progress.advance(1);
            Ok(strokes::best_in_frame(&clean, angles[f], f, s))
        })
        .collect::<Result<_, spill::SpillError>>()?;
    Ok(strokes::best_overall(
        per_frame.into_iter().flatten().collect(),
        s.count,
    ))
}
