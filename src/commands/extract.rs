//! `rainbake extract`: a clip in, a pack (and on request its report, clean plate and α
//! mattes) out.
//!
//! ```no_run
//! use rainbake::commands::extract::{run, ExtractJob};
//! use rainbake::progress::NoProgress;
//!
//! let job = ExtractJob::new("shots/rain_a".into());
//! let done = run(&job, &NoProgress).expect("extract");
//! println!("{}: {} strokes", done.pack_path.display(), done.report.strokes);
//! ```

use super::{Failure, MadeFolders, tidy, write_output};
use crate::bake::tiles::TileOptions;
use crate::bake::{self, EnvSource, ExtractError, ExtractSettings, Report};
use crate::budget::Bytes;
use crate::clip::LoadOptions;
use crate::files::{OutputKind, check_output, check_overlap};
use crate::progress::Progress;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Everything one extraction needs.
#[derive(Clone, Debug)]
pub struct ExtractJob {
    /// The clip: a folder of frames or a video file (`clip::open`).
    pub clip: PathBuf,
    /// The pack to write; `None`: [`default_pack_path`] of the clip.
    pub output: Option<PathBuf>,
    /// Replace whatever is at `output`, even what rainbake did not write (never a special
    /// file, never an input).
    pub force: bool,
    /// Refuse to start above this peak memory; `None`: [`crate::budget::default_budget`].
    pub memory_budget: Option<Bytes>,
    /// Also write the JSON report here.
    pub report: Option<PathBuf>,
    /// Also write the clean plate here (.exr linear, else 16-bit sRGB PNG).
    pub background: Option<PathBuf>,
    /// Also write every frame's α as a 16-bit PNG into this folder.
    pub alpha: Option<PathBuf>,
    /// Also write every frame with its rain removed (docs/math.md §18) into this folder.
    pub derained: Option<PathBuf>,
    /// Also write every frame's moving-object mask (docs/math.md §19) as an 8-bit PNG into
    /// this folder.
    pub motion_mask: Option<PathBuf>,
    /// Light with this panorama instead of the clean plate.
    pub env: Option<PathBuf>,
    /// Which frames, decoded how.
    pub load: LoadOptions,
    /// Whether and how to solve in tiles.
    pub tiles: TileOptions,
    /// Solve a long clip as windows of this many frames, each on its own, and pool their
    /// strokes (`--window N`); `None`: the clip is one problem.
    pub window: Option<usize>,
    pub settings: ExtractSettings,
}

impl ExtractJob {
    /// A job with every default: the pack beside the clip, no extra outputs.
    pub fn new(clip: PathBuf) -> ExtractJob {
        ExtractJob {
            clip,
            output: None,
            force: false,
            memory_budget: None,
            report: None,
            background: None,
            alpha: None,
            derained: None,
            motion_mask: None,
            env: None,
            load: LoadOptions::default(),
            tiles: TileOptions::default(),
            window: None,
            settings: ExtractSettings::default(),
        }
    }

    /// The pack path this job writes.
    pub fn pack_path(&self) -> PathBuf {
        self.output
            .clone()
            .unwrap_or_else(|| default_pack_path(&self.clip))
    }
}

/// What a finished extraction reports.
pub struct ExtractDone {
    pub pack_path: PathBuf,
    pub report: Report,
    /// Wall-clock seconds of the whole job.
    pub seconds: f64,
}

/// `shots/rain_a/` → `shots/rain_a.rainpack`.
pub fn default_pack_path(clip: &Path) -> PathBuf {
    let name = clip
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .filter(|n| !n.is_empty() && n != "." && n != "..")
        .unwrap_or_else(|| "rain".into());
    clip.parent()
        .unwrap_or(Path::new("."))
        .join(format!("{name}.rainpack"))
}

/// Runs the job: checks the settings and every output, sizes the job against the budget,
/// loads the clip, extracts, and writes the pack and the outputs asked for.
pub fn run(job: &ExtractJob, progress: &dyn Progress) -> Result<ExtractDone, Failure> {
    let settings = &job.settings;
    bake::check_settings(settings).map_err(Failure::Input)?;
    if job.tiles.overlap > bake::tiles::plan::MAX_OVERLAP {
        return Err(Failure::Input(format!(
            "--tile-overlap {} is out of range: at most {} pixels",
            job.tiles.overlap,
            bake::tiles::plan::MAX_OVERLAP
        )));
    }
    // A --temp-dir that is missing is made, and removed again at the end once its scratch
    // is gone (this guard is never kept); one that holds a file is refused.
    let mut made_temp = MadeFolders::default();
    if let Some(t) = &job.tiles.temp_dir {
        let pack = job.pack_path();
        if crate::files::absolute(t).starts_with(crate::files::absolute(&pack)) {
            return Err(Failure::Input(format!(
                "--temp-dir {}: inside the pack {}, which is replaced as a whole when it is written; choose a folder outside it",
                t.display(),
                pack.display()
            )));
        }
        match std::fs::metadata(t) {
            Ok(m) if m.is_dir() => {}
            Ok(m) => {
                return Err(Failure::Input(format!(
                    "--temp-dir {}: {} is there, not a folder",
                    t.display(),
                    crate::files::describe(m.file_type())
                )));
            }
            Err(_) => made_temp.create(t)?,
        }
    }
    let pack_path = job.pack_path();
    // Every output is checked before any work, so a refusal costs nothing; the pack's
    // target is locked for the whole run, so a second extract to it stops here.
    let pack_target = check_output(&pack_path, crate::pack::PACK_OUTPUT, job.force)?;
    if let Some(p) = &job.report {
        check_output(p, OutputKind::Bytes, false)?;
    }
    if let Some(p) = &job.background {
        super::check_extension(p, &["png", "exr"], "--background")?;
        check_output(p, OutputKind::File, false)?;
    }
    for p in job
        .alpha
        .iter()
        .chain(&job.derained)
        .chain(&job.motion_mask)
    {
        super::check_frames_folder(p)?;
    }
    let mut outputs = vec![("pack", pack_path.as_path())];
    outputs.extend(job.report.as_deref().map(|p| ("report", p)));
    outputs.extend(job.background.as_deref().map(|p| ("background", p)));
    outputs.extend(job.alpha.as_deref().map(|p| ("α folder", p)));
    outputs.extend(job.derained.as_deref().map(|p| ("derained folder", p)));
    outputs.extend(
        job.motion_mask
            .as_deref()
            .map(|p| ("motion-mask folder", p)),
    );
    let mut inputs = vec![("clip", job.clip.as_path())];
    inputs.extend(job.env.as_deref().map(|p| ("panorama", p)));
    check_overlap(&outputs, &inputs)?;
    // The panorama is read and checked now, not after the solve: a value out of bounds
    // would otherwise surface only when the finished pack failed to load back.
    if let Some(p) = &job.env {
        crate::light::envmap::load_panorama(p).map_err(Failure::input)?;
    }
    tidy(job.report.iter().chain(&job.background), &job.alpha);
    let _lock = crate::atomic::TargetLock::acquire(&pack_target)
        .map_err(|e| Failure::Other(format!("{}: {e}", pack_path.display())))?;

    let t0 = Instant::now();
    let source = crate::clip::scan(&job.clip, &job.load).map_err(Failure::input)?;
    if let Some(r) = job.load.range {
        // A range past the clip's end (or over gaps in a folder's numbers) keeps the
        // frames it finds; say so, since the user asked for more.
        let asked = r.last.saturating_sub(r.first).saturating_add(1);
        if asked > source.len() as u64 {
            progress.note(&format!(
                "--frames {}-{} asks for {asked} frames; {} has {} of them, and uses those",
                r.first,
                r.last,
                job.clip.display(),
                source.len()
            ));
        }
    }
    let budget = job
        .memory_budget
        .unwrap_or_else(crate::budget::default_budget);
    let (width, height) = source.size();
    let env = match &job.env {
        Some(p) => EnvSource::Panorama(p.clone()),
        None => EnvSource::Plate,
    };
    let spans = match job.window {
        Some(n) => crate::clip::windows(source.len(), n, crate::clip::MIN_FRAMES),
        None => vec![(0, source.len())],
    };
    let longest = spans.iter().map(|w| w.1).max().unwrap_or(0);
    let core = job.tiles.core_for(longest, width, height, settings);
    let estimate = match core {
        Some(c) => {
            bake::tiles::memory_estimate(longest, width, height, c, job.tiles.margin(), settings)
        }
        None => bake::memory_estimate(longest, width, height, settings),
    };
    estimate
        .check(budget, "this extract")
        .map_err(Failure::Input)?;
    let mut made = MadeFolders::default();
    for dir in job
        .alpha
        .iter()
        .chain(&job.derained)
        .chain(&job.motion_mask)
    {
        made.create(dir)?;
    }
    let (baked, tiling, windows) = if spans.len() == 1 {
        let (baked, tiling) = bake_part(source.as_ref(), job, core, t0, progress)?;
        (baked, tiling, None)
    } else {
        let mut parts = Vec::with_capacity(spans.len());
        for (i, &(first, len)) in spans.iter().enumerate() {
            progress.note(&format!(
                "window {} of {}: frames {first}–{}",
                i + 1,
                spans.len(),
                first + len - 1
            ));
            let part = crate::clip::FrameWindow {
                inner: source.as_ref(),
                first,
                len,
            };
            let (mut baked, tiling) = bake_part(&part, job, core, Instant::now(), progress)?;
            // Only the middle window's clean plate is used (the pack's light, --background):
            // the others are let go at once, so a long shot holds one plate, not one a window.
            if i != spans.len() / 2 {
                baked.solved.background = ndarray::Array3::zeros((0, 0, 3));
            }
            parts.push(bake::window::WindowBake {
                first_frame: first,
                baked,
                tiling,
            });
        }
        let (baked, reports) = bake::window::pool(parts, settings.strokes.count);
        (baked, None, Some(reports))
    };
    let (mut pack, background_linear, mut report) =
        bake::finish(baked, settings, &env, t0, progress).map_err(failure)?;
    report.tiling = tiling;
    report.windows = windows;

    let t1 = Instant::now();
    // Checked before the work began; `save` checks again, in case something else took the
    // path since.
    if job.force {
        pack.save_over(&pack_target)
    } else {
        pack.save(&pack_target)
    }?;
    if let Some(path) = &job.background {
        crate::imageio::write_rgb_auto(path, &background_linear).map_err(Failure::other)?;
    }
    report.timings_s.write = t1.elapsed().as_secs_f64();
    report.pack = Some(pack_path.display().to_string());
    if let Some(path) = &job.report {
        write_output(path, &report_json(&report)?)?;
    }
    made.keep();
    Ok(ExtractDone {
        pack_path,
        report,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// The report as the file `--report` writes: pretty JSON, its keys sorted (through a JSON
/// value), so that its layout does not move when a field is added to the struct.
pub fn report_json(report: &Report) -> Result<Vec<u8>, Failure> {
    let value = serde_json::to_value(report).map_err(Failure::other)?;
    let mut bytes = serde_json::to_vec_pretty(&value).map_err(Failure::other)?;
    bytes.push(b'\n');
    Ok(bytes)
}

/// One part of the job (the clip, or one window of it) baked up to its strokes, whole or
/// in tiles (`core`), and its per-frame outputs written as soon as they are known.
fn bake_part(
    source: &dyn crate::clip::FrameSource,
    job: &ExtractJob,
    core: Option<usize>,
    t0: Instant,
    progress: &dyn Progress,
) -> Result<(bake::Baked, Option<bake::TilingReport>), Failure> {
    let settings = &job.settings;
    match core {
        Some(core) => {
            let t =
                bake::tiles::bake_source(source, &job.load, settings, &job.tiles, core, progress)
                    .map_err(failure)?;
            write_per_frame(job, &t.baked.solved, &Frames::Tiled { source, bake: &t })?;
            Ok((t.baked, Some(t.tiling)))
        }
        None => {
            let mut clip =
                crate::clip::load_source(source, &job.load, progress).map_err(Failure::input)?;
            let t_load = t0.elapsed().as_secs_f64();
            let (mut baked, solution) =
                bake::bake_clip(&mut clip, settings, progress).map_err(failure)?;
            baked.timings.load = t_load;
            let frames = Frames::Whole {
                clip: &clip,
                solution: &solution,
            };
            write_per_frame(job, &baked.solved, &frames)?;
            Ok((baked, None))
        }
    }
}

/// Where the per-frame outputs read a bake's frames, α and motion masks from: memory (a
/// whole bake) or the source and the scratch files (a tiled one), one frame at a time.
enum Frames<'a> {
    Whole {
        clip: &'a crate::clip::Clip,
        solution: &'a bake::solve::Solution,
    },
    Tiled {
        source: &'a dyn crate::clip::FrameSource,
        bake: &'a bake::tiles::TiledBake,
    },
}

impl Frames<'_> {
    fn paths(&self) -> &[PathBuf] {
        match self {
            Frames::Whole { clip, .. } => &clip.paths,
            Frames::Tiled { bake, .. } => &bake.paths,
        }
    }

    fn alpha(&self, k: usize) -> Result<ndarray::Array2<f32>, Failure> {
        match self {
            Frames::Whole { solution, .. } => Ok(solution.alpha[k].clone()),
            Frames::Tiled { bake, .. } => bake.alpha.frame(k).map_err(Failure::other),
        }
    }

    fn frame(&self, k: usize, job: &ExtractJob) -> Result<ndarray::Array3<f32>, Failure> {
        match self {
            Frames::Whole { clip, .. } => Ok(clip.frames[k].clone()),
            Frames::Tiled { source, .. } => source
                .read(k, job.load.encoding, job.load.limits)
                .map_err(Failure::input),
        }
    }

    /// Frame `k`'s moving objects (`None`: the detector did not run).
    fn motion(&self, k: usize) -> Result<Option<ndarray::Array2<bool>>, Failure> {
        match self {
            Frames::Whole { solution, .. } => {
                Ok(solution.motion.as_ref().map(|m| m.masks[k].clone()))
            }
            Frames::Tiled { bake, .. } => match &bake.motion {
                Some(spill) => Ok(Some(
                    spill.frame(k).map_err(Failure::other)?.mapv(|v| v > 0.5),
                )),
                None => Ok(None),
            },
        }
    }

    fn size(&self) -> (usize, usize) {
        match self {
            Frames::Whole { clip, .. } => (clip.width, clip.height),
            Frames::Tiled { source, .. } => source.size(),
        }
    }
}

/// Writes `--alpha`, `--derained` and `--motion-mask`, frame by frame: the one place they
/// are written, for whole and tiled bakes alike.
fn write_per_frame(
    job: &ExtractJob,
    solved: &bake::Solved,
    frames: &Frames,
) -> Result<(), Failure> {
    let paths = frames.paths();
    if let Some(dir) = &job.alpha {
        for (k, path) in paths.iter().enumerate() {
            write_matte(dir, path, k, &frames.alpha(k)?)?;
        }
    }
    if let Some(dir) = &job.derained {
        for (k, path) in paths.iter().enumerate() {
            let img = frames.frame(k, job)?;
            let img = if solved.aligned {
                aligned(&img, solved.camera_shift_px[k])
            } else {
                img
            };
            let a = frames.alpha(k)?;
            write_derained(dir, path, k, &img, &a, solved, job.load.encoding)?;
        }
    }
    if let Some(dir) = &job.motion_mask {
        let (w, h) = frames.size();
        for (k, path) in paths.iter().enumerate() {
            write_motion(dir, path, k, frames.motion(k)?.as_ref(), w, h)?;
        }
    }
    Ok(())
}

/// A frame moved onto the reference frame's grid, as the solve saw it.
fn aligned(img: &ndarray::Array3<f32>, shift: bake::align::Shift) -> ndarray::Array3<f32> {
    if shift.px == [0.0, 0.0] {
        img.clone()
    } else {
        bake::align::translate(img, shift.px)
    }
}

/// Frame `k` with its rain removed (docs/math.md §18) as `derained_<stem>.png` (16-bit
/// sRGB) in `dir`, decoded to linear first when the solver worked on stored values.
fn write_derained(
    dir: &Path,
    src: &Path,
    k: usize,
    frame: &ndarray::Array3<f32>,
    alpha: &ndarray::Array2<f32>,
    solved: &bake::Solved,
    encoding: crate::imageio::Encoding,
) -> Result<(), Failure> {
    let mut out = bake::derain::derain(frame, alpha, &solved.background, solved.color);
    if encoding == crate::imageio::Encoding::Encoded {
        out.mapv_inplace(crate::imageio::srgb_to_linear);
    }
    let stem = frame_stem(src, k);
    crate::imageio::write_rgb_auto(&dir.join(format!("derained_{stem}.png")), &out)
        .map_err(Failure::other)
}

/// Frame `k`'s moving-object mask as `motion_<stem>.png` (8-bit, 255 moving) in `dir`; all
/// 0 when the detector did not run or found nothing.
fn write_motion(
    dir: &Path,
    src: &Path,
    k: usize,
    mask: Option<&ndarray::Array2<bool>>,
    width: usize,
    height: usize,
) -> Result<(), Failure> {
    let gray = match mask {
        Some(m) => m.mapv(|v| if v { 1.0f32 } else { 0.0 }),
        None => ndarray::Array2::zeros((height, width)),
    };
    let stem = frame_stem(src, k);
    crate::imageio::write_png_gray8(&dir.join(format!("motion_{stem}.png")), &gray)
        .map_err(Failure::other)
}

/// The name a per-frame output takes from its frame: the file's stem, else the number.
fn frame_stem(src: &Path, k: usize) -> String {
    src.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| format!("{k:05}"))
}

/// Frame `k`'s α as `alpha_<stem of its file>.png` (16-bit) in `dir`.
fn write_matte(
    dir: &Path,
    src: &Path,
    k: usize,
    alpha: &ndarray::Array2<f32>,
) -> Result<(), Failure> {
    let stem = frame_stem(src, k);
    crate::imageio::write_png_gray16(&dir.join(format!("alpha_{stem}.png")), alpha)
        .map_err(Failure::other)
}

/// Bad footage or settings are the user's to fix (exit 2); scratch space that runs out or
/// cannot be written is the machine's (exit 1).
fn failure(e: ExtractError) -> Failure {
    match e {
        ExtractError::Spill(e) => Failure::other(e),
        e => Failure::input(e),
    }
}
