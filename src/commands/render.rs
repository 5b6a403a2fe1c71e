//! `rainbake render`: lit rain from a pack over plate frames, as a scene file describes.
//!
//! ```no_run
//! use rainbake::commands::render::{prepare, RenderJob};
//! use rainbake::progress::NoProgress;
//!
//! let job = RenderJob::new("rain.rainpack".into(), "scene.toml".into(), "frames".into());
//! let prepared = prepare(&job).expect("scene and pack");
//! for line in &prepared.log {
//!     println!("{line}");
//! }
//! let done = prepared.render(&NoProgress).expect("render");
//! println!("{} frames on {}", done.frames, done.device);
//! ```

use super::{Failure, MadeFolders, tidy, write_output};
use crate::budget::Bytes;
use crate::clip::{FrameRange, FrameSpan};
use crate::files::{OutputKind, check_output, check_overlap};
use crate::pack::Pack;
use crate::progress::Progress;
use crate::runtime::preview::{PREVIEW_EXTENSIONS, Preview, check_ffmpeg};
use crate::runtime::scene::{MAX_PLATE_FRAMES, Scene};
use crate::runtime::{Device, Format, Renderer, write_frame};
use std::path::PathBuf;
use std::time::Instant;

/// Everything one render needs.
#[derive(Clone, Debug)]
pub struct RenderJob {
    pub pack: PathBuf,
    pub scene: PathBuf,
    /// The folder the frames go into (`frame_00000.png`, …), created if missing.
    pub out: PathBuf,
    /// Frames A to B, or a timecode range of a video plate; `None`: every frame of the
    /// plate (a still: `plate.count`).
    pub frames: Option<FrameSpan>,
    pub device: Device,
    pub format: Format,
    /// Render over this plate (a folder of frames or one image) instead of the scene's.
    pub plate: Option<PathBuf>,
    /// Also write the rain's α of every frame as a 16-bit PNG into this folder.
    pub alpha: Option<PathBuf>,
    /// Also write every frame's particles and quads as JSON here.
    pub dump_particles: Option<PathBuf>,
    /// Also encode the frames as an H.264 preview here (.mp4, .mov or .mkv; needs ffmpeg).
    pub preview: Option<PathBuf>,
    /// Refuse to start above this peak memory; `None`: [`crate::budget::default_budget`].
    pub memory_budget: Option<Bytes>,
    /// Write over frame files in `out` (or `alpha`) that no earlier render wrote.
    pub force: bool,
}

impl RenderJob {
    /// A job with every default: all frames, on the GPU, as PNG, no extra outputs.
    pub fn new(pack: PathBuf, scene: PathBuf, out: PathBuf) -> RenderJob {
        RenderJob {
            pack,
            scene,
            out,
            frames: None,
            device: Device::Gpu,
            format: Format::Png,
            plate: None,
            alpha: None,
            dump_particles: None,
            preview: None,
            memory_budget: None,
            force: false,
        }
    }
}

/// The pack and the scene, with the job's plate applied.
fn load(job: &RenderJob) -> Result<(Pack, Scene), Failure> {
    let pack = Pack::load(&job.pack)?;
    let mut scene = Scene::load(&job.scene).map_err(Failure::input)?;
    if let Some(p) = &job.plate {
        if !p.exists() {
            return Err(Failure::Input(format!(
                "{}: --plate: no such file or folder",
                p.display()
            )));
        }
        scene.plate.frames = Some(p.clone());
        scene.plate.color = None;
    }
    Ok((pack, scene))
}

/// The passes the job would run, in order, with the resources each allocates (`--plan`):
/// nothing is rendered and no output is written.
pub fn plan(job: &RenderJob) -> Result<String, Failure> {
    let (pack, scene) = load(job)?;
    check_paths(job, &scene)?;
    let plan = crate::runtime::plan(&pack, &scene)?;
    Ok(plan.to_string())
}

/// A render ready to run: the renderer built, the frame range settled.
pub struct Prepared {
    job: RenderJob,
    renderer: Renderer,
    first: u64,
    last: u64,
    started: Instant,
    /// What the render will do, for the log: the drop count and where it comes from, the
    /// passes, the opacity gain when it is not 1.
    pub log: Vec<String>,
    /// Remarks for the user (a depth map no effect reads).
    pub notes: Vec<String>,
}

/// What a finished render reports.
pub struct RenderDone {
    pub frames: u64,
    pub first: u64,
    pub last: u64,
    pub device: String,
    /// Wall-clock seconds from building the renderer to the last frame written.
    pub seconds: f64,
}

/// Loads the pack and the scene, checks every output, builds the renderer within the
/// memory budget and settles the frame range; renders nothing yet.
pub fn prepare(job: &RenderJob) -> Result<Prepared, Failure> {
    let (pack, scene) = load(job)?;
    check_paths(job, &scene)?;
    let started = Instant::now();
    let budget = job
        .memory_budget
        .unwrap_or_else(crate::budget::default_budget);
    let renderer = Renderer::with_budget(&pack, &scene, job.device, budget)?;
    let mut log = Vec::new();
    let mut notes = Vec::new();
    {
        let plan = renderer.plan();
        let names: Vec<&str> = plan.passes.iter().map(|p| p.id.name()).collect();
        log.push(format!(
            "rain: {} drops ({}); passes: {}",
            plan.drops,
            plan.drops_from,
            names.join(" → ")
        ));
        if plan.depth_use.starts_with("given but unused") {
            notes.push(format!("depth {}", plan.depth_use));
        }
        if pack.manifest.strokes.is_empty() {
            notes.push(format!(
                "{} holds no strokes: every frame is the plate with no rain (extract with --strokes N, N > 0)",
                job.pack.display()
            ));
        }
        let gain = scene.lighting.opacity_gain;
        if gain != 1.0 {
            log.push(format!(
                "opacity_gain {gain}: every stroke's α × {gain} (the physical default is 1)"
            ));
        }
    }
    let (first, last) = match frames_asked(job, &scene, &mut notes)? {
        Some(r) => (r.first, r.last),
        None => (0, renderer.frame_count().saturating_sub(1)),
    };
    // One run renders at most as many frames as a plate may hold: a still serves any
    // range, and `--frames 0-18446744073709551615` would otherwise run for ever.
    if last - first >= MAX_PLATE_FRAMES {
        return Err(Failure::Input(format!(
            "--frames {first}-{last}: {} frames; one render makes at most {MAX_PLATE_FRAMES} (split the range)",
            (last - first) as u128 + 1
        )));
    }
    // A still image or a colour serves any frame; a folder only its own.
    if let Some(n) = renderer.frame_limit()
        && last >= n
    {
        return Err(Failure::Input(format!(
            "--frames {first}-{last}: the plate has {} (0 to {})",
            crate::clip::frames_count(n),
            n.saturating_sub(1)
        )));
    }
    let ext = match job.format {
        Format::Png => "png",
        Format::Exr => "exr",
    };
    super::check_frame_names(
        &job.out,
        (first..=last).map(|i| format!("frame_{i:05}.{ext}")),
        job.force,
    )?;
    if let Some(dir) = &job.alpha {
        super::check_frame_names(
            dir,
            (first..=last).map(|i| format!("alpha_{i:05}.png")),
            job.force,
        )?;
    }
    Ok(Prepared {
        job: job.clone(),
        renderer,
        first,
        last,
        started,
        log,
        notes,
    })
}

/// The frame numbers the job asks for: its numbers, or its timecodes counted in the video
/// plate's own timecode (a note says when the plate records none).
fn frames_asked(
    job: &RenderJob,
    scene: &Scene,
    notes: &mut Vec<String>,
) -> Result<Option<FrameRange>, Failure> {
    let Some(span) = &job.frames else {
        return Ok(None);
    };
    if let FrameSpan::Numbers(r) = span {
        return Ok(Some(*r));
    }
    let Some(plate) = &scene.plate.frames else {
        return Err(Failure::Input(format!(
            "--frames {span}: a timecode needs a video plate, and this one is a colour: give frame numbers (--frames A-B)"
        )));
    };
    let resolved = crate::clip::resolve_span(plate, span).map_err(Failure::input)?;
    notes.extend(resolved.note);
    Ok(Some(resolved.range))
}

impl Prepared {
    /// Renders every frame of the range and writes it (and its α, and the particle dump)
    /// atomically.
    pub fn render(mut self, progress: &dyn Progress) -> Result<RenderDone, Failure> {
        let job = &self.job;
        let mut made = MadeFolders::default();
        for dir in std::iter::once(&job.out).chain(&job.alpha) {
            made.create(dir)?;
        }
        let ext = match job.format {
            Format::Png => "png",
            Format::Exr => "exr",
        };
        let mut preview = match &job.preview {
            Some(path) => {
                let c = self.renderer.camera();
                Some(Preview::start(
                    path,
                    c.width as usize,
                    c.height as usize,
                    c.fps,
                )?)
            }
            None => None,
        };
        progress.stage("render", self.last - self.first + 1);
        let mut dumps = Vec::new();
        for index in self.first..=self.last {
            let frame = self.renderer.render_frame(index)?;
            write_frame(
                &frame,
                &job.out.join(format!("frame_{index:05}.{ext}")),
                job.format,
            )?;
            if let Some(dir) = &job.alpha {
                let p = dir.join(format!("alpha_{index:05}.png"));
                crate::imageio::write_png_gray16(&p, &frame.alpha).map_err(Failure::other)?;
            }
            if index == self.first {
                // Once a frame is there (a folder left empty by a failure is removed).
                for dir in std::iter::once(&job.out).chain(&job.alpha) {
                    super::mark_frames_folder(dir)?;
                }
                if let Some(n) = visibility_note(&mut self.renderer, index)? {
                    progress.note(&n);
                }
            }
            if job.dump_particles.is_some() {
                dumps.push(self.renderer.dump(index));
            }
            if let Some(p) = preview.as_mut() {
                p.push(&frame)?;
            }
            progress.advance(1);
        }
        if let Some(p) = preview {
            p.finish()?;
        }
        let device = self.renderer.device_name();
        if let Some(path) = &job.dump_particles {
            let v = serde_json::json!({ "device": device, "frames": dumps });
            write_output(path, &serde_json::to_vec(&v).map_err(Failure::other)?)?;
        }
        made.keep();
        Ok(RenderDone {
            frames: self.last - self.first + 1,
            first: self.first,
            last: self.last,
            device,
            seconds: self.started.elapsed().as_secs_f64(),
        })
    }
}

/// The render's outputs (the frames folder, the α folder, the particle dump) may not
/// replace anything rainbake did not write, nor lie inside or around any of its inputs.
fn check_paths(job: &RenderJob, scene: &Scene) -> Result<(), Failure> {
    super::check_frames_folder(&job.out)?;
    let mut outputs = vec![("frames folder", job.out.as_path())];
    if let Some(p) = &job.alpha {
        super::check_frames_folder(p)?;
        outputs.push(("α folder", p.as_path()));
    }
    if let Some(p) = &job.dump_particles {
        check_output(p, OutputKind::Bytes, false)?;
        outputs.push(("particle dump", p.as_path()));
    }
    if let Some(p) = &job.preview {
        super::check_extension(p, PREVIEW_EXTENSIONS, "--preview")?;
        check_output(p, OutputKind::File, false)?;
        check_ffmpeg(p)?;
        outputs.push(("preview", p.as_path()));
    }
    let env = (scene.lighting.env != "pack").then(|| PathBuf::from(&scene.lighting.env));
    let mut inputs: Vec<(&str, &std::path::Path)> =
        vec![("pack", job.pack.as_path()), ("scene", job.scene.as_path())];
    inputs.extend(scene.plate.frames.as_deref().map(|p| ("plate", p)));
    if let Some(d) = &scene.depth {
        inputs.extend(d.image.as_deref().map(|p| ("depth", p)));
        inputs.extend(d.folder.as_deref().map(|p| ("depth folder", p)));
    }
    inputs.extend(env.as_deref().map(|p| ("panorama", p)));
    if let Some(s) = &scene.effects.splatter {
        inputs.extend(s.mattes.as_deref().map(|p| ("splatter mattes", p)));
    }
    if let Some(d) = &scene.effects.darken {
        inputs.extend(d.reference.as_deref().map(|p| ("darken reference", p)));
    }
    check_overlap(&outputs, &inputs)?;
    tidy(
        &job.dump_particles,
        std::iter::once(&job.out).chain(&job.alpha),
    );
    Ok(())
}

/// The note for a first frame whose rain will hardly show (`runtime::visibility`): its
/// strokes drawn over the plate against the plate alone (both with the scene's plate
/// passes), the drops' median diameter and speed for the reason.
fn visibility_note(renderer: &mut Renderer, index: u64) -> Result<Option<String>, Failure> {
    let plate = renderer.plate(index)?;
    let depth = renderer.depth(index)?;
    let (quads, _) = renderer.quads(index);
    let wet = renderer.render_quads(&quads, &plate, depth.as_ref())?;
    let dry = renderer.render_quads(&[], &plate, depth.as_ref())?;
    let v = crate::runtime::visibility::measure(&wet.rgb, &dry.rgb);
    let camera = renderer.camera();
    let exposure = camera.exposure_s;
    let particles = renderer.particles(index);
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    let d_mm = median(particles.iter().map(|p| p.diameter_m * 1e3).collect());
    let speed = median(
        particles
            .iter()
            .map(|p| {
                let d: f64 = (0..3).map(|i| (p.end[i] - p.start[i]).powi(2)).sum();
                d.sqrt() / exposure.max(1e-12)
            })
            .collect(),
    );
    Ok(crate::runtime::visibility::note(
        &v,
        index,
        d_mm,
        speed,
        exposure,
        camera.opacity_gain,
    ))
}
