//! The thin runtime: renders physically lit rain strokes from a pack over plate
//! frames, as a scene file describes (docs/math.md §4, §6, §7).
//!
//! Data flow per frame t: [`particles::quads`] (a pure function of the seed and t) →
//! colour per drop from PRT ([`cpu::Lighting`]) → the stroke pass, on the GPU
//! ([`gpu::GpuRenderer`], `shaders/rain.wgsl`) or its CPU twin ([`cpu::rasterize`]) → the
//! rain layer composited over the plate with C' = C + c·B ([`cpu::composite`]) → PNG or
//! EXR. Scene effects (docs/math.md §6) are passes around that: the plate passes
//! before, splatters in the layer, fog on the strokes — only those the scene asks for,
//! in the order [`passes`] documents ([`Renderer::plan`] lists them).
//!
//! ```no_run
//! use rainbake::runtime::{Device, Renderer, scene::Scene};
//! let pack = rainbake::pack::Pack::load("rain.rainpack".as_ref()).unwrap();
//! let scene = Scene::load("scene.toml".as_ref()).unwrap();
//! let mut r = Renderer::new(&pack, &scene, Device::Cpu).unwrap();
//! let frame = r.render_frame(7).unwrap(); // linear RGB and the rain's own α
//! # let _ = frame;
//! ```

pub mod cpu;
pub mod gpu;
pub mod particles;
pub mod passes;
pub mod scene;

use crate::imageio::{DecodeLimits, Encoding};
use crate::pack::{Atlas, Pack};
use ndarray::{Array2, Array3};
use particles::{Camera, Particle, Quad, Rain, StrokeShape};
use scene::{Depth, Plate, Scene, SceneError};
use std::borrow::Cow;
use std::path::{Path, PathBuf};

/// Where the stroke pass runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Device {
    /// wgpu, headless (any Vulkan/Metal/DX12 adapter, lavapipe included).
    Gpu,
    /// The CPU twin (`cpu.rs`).
    Cpu,
}

/// Output file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// 8-bit sRGB PNG (the rain α is not stored).
    Png,
    /// 32-bit float linear OpenEXR: channels R, G, B and the rain's own α as `rain.A`.
    Exr,
}

#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error(transparent)]
    Gpu(#[from] gpu::GpuError),
    /// A plate, depth or panorama file that is missing or wrong.
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    /// A frame outside the plate.
    #[error("frame {index}: {message}")]
    Frame { index: u64, message: String },
    #[error("{path}: cannot write: {message}")]
    Write { path: PathBuf, message: String },
    /// The scene would need more memory or drawing than the budget allows.
    #[error("{0}")]
    Budget(String),
}

impl RuntimeError {
    /// True when the user's input is at fault (the CLI's exit code 2).
    pub fn is_input(&self) -> bool {
        matches!(
            self,
            RuntimeError::Scene(_)
                | RuntimeError::Input { .. }
                | RuntimeError::Frame { .. }
                | RuntimeError::Budget(_)
        )
    }
}

/// Most pixels the strokes and splatters of one frame may cover, summed over quads (each
/// counted at most once over the whole image). A normal scene draws a few million; a drop
/// in front of a 0.001° lens covers the frame, and 10,000 of them run for half a minute
/// on the CPU twin (about 25 million pixels a second in a debug build).
pub const MAX_FRAGMENTS_PER_FRAME: f64 = 2e8;
/// Bytes per pixel of a frame while rendering: the plate (12), the rain layer (16), the
/// composite (12), the readback (16), depth (4), the plate passes' ping-pong (32) and the
/// GPU's textures (64).
pub const RENDER_BYTES_PER_PIXEL: f64 = 156.0;

/// A quad's covered area in pixels, bounded by the image it is drawn on.
fn quad_fragments(q: &Quad, width: u32, height: u32) -> f64 {
    let area = 4.0 * q.half[0] as f64 * q.half[1].max(0.5) as f64;
    area.min(width as f64 * height as f64)
}

/// Sizes a render before anything is allocated: the memory of its drops, splatters, frame
/// buffers and light data against `budget`, then (only once that fits) the pixels frame 0
/// would cover against [`MAX_FRAGMENTS_PER_FRAME`].
fn check_budget(
    pack: &Pack,
    camera: &Camera,
    rain: &Rain,
    shapes: &[StrokeShape],
    splatters: Option<&passes::splatter::Splatters>,
    device: Device,
    budget: crate::budget::Bytes,
) -> Result<(), RuntimeError> {
    let per_quad = (std::mem::size_of::<Quad>() + 8) as f64;
    let px = camera.width as f64 * camera.height as f64;
    let splats = splatters.map_or(0, |s| s.count);
    let mut e = crate::budget::Estimate::default();
    // Collected, sorted, split into quads and ids, then the GPU's instances, colours and
    // the driver's copies: six quads' worth, against 334 B per drop measured on lavapipe
    // (peak RSS of 10⁴ and 10⁶ drops at 640×480; ARCHITECTURE.md, "Budgets").
    e.add(
        format!("{} drops", rain.count),
        rain.count as f64 * 6.0 * per_quad,
    )
    .add(
        format!("{splats} splatters"),
        splats as f64 * 3.0 * per_quad,
    )
    .add(
        format!("frame buffers at {}×{}", camera.width, camera.height),
        RENDER_BYTES_PER_PIXEL * px,
    )
    .add(
        "the transfer table",
        3.0 * 4.0 * pack.light.table.data.len() as f64,
    )
    .add("the program", 64.0 * (1u64 << 20) as f64);
    if device == Device::Gpu {
        // A software driver (lavapipe) compiles and runs the shaders in this process.
        e.add("the GPU driver", 128.0 * (1u64 << 20) as f64);
    }
    e.check(budget, "this render")
        .map_err(RuntimeError::Budget)?;
    let (quads, _) = particles::quads(rain, camera, shapes, &pack.atlas, 0);
    let mut fragments: f64 = quads
        .iter()
        .map(|q| quad_fragments(q, camera.width, camera.height))
        .sum();
    if let Some(s) = splatters {
        fragments += s
            .quads(camera, 0)
            .iter()
            .map(|q| quad_fragments(q, camera.width, camera.height))
            .sum::<f64>();
    }
    if fragments > MAX_FRAGMENTS_PER_FRAME {
        return Err(RuntimeError::Budget(format!(
            "frame 0 would cover {:.2e} pixels with strokes ({} quads; at most {:.0e}, about {:.0} full frames): \
             drops this close to the lens or this magnified fill the image many times over; \
             widen the field of view, raise rain.near, or lower the drop count",
            fragments,
            quads.len(),
            MAX_FRAGMENTS_PER_FRAME,
            MAX_FRAGMENTS_PER_FRAME / px
        )));
    }
    Ok(())
}

/// A rendered frame: linear RGB `(h, w, 3)` and the rain's own α `(h, w)`,
/// `1 − Π(1 − α_i)` over the strokes that survived the depth test.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub rgb: Array3<f32>,
    pub alpha: Array2<f32>,
}

enum PlateFrames {
    Folder {
        dir: PathBuf,
        files: Vec<PathBuf>,
    },
    /// One image for every frame; `count` is only the default range's length.
    Still {
        file: PathBuf,
        count: u64,
    },
    Color {
        rgb: [f32; 3],
        count: u64,
    },
}

enum DepthFrames {
    None,
    One(Array2<f32>),
    Folder { files: Vec<PathBuf>, scale: f64 },
}

enum Backend {
    Cpu,
    Gpu(Box<gpu::GpuRenderer>),
}

/// Renders frames of one scene with one pack.
pub struct Renderer {
    camera: Camera,
    rain: Rain,
    shapes: Vec<StrokeShape>,
    atlas: Atlas,
    lighting: cpu::Lighting,
    compensation: f32,
    plate: PlateFrames,
    depth: DepthFrames,
    backend: Backend,
    env_sh: Vec<[f32; 3]>,
    zonal: Vec<[f64; 3]>,
    plan: passes::Plan,
    effects: passes::Effects,
}

/// An input error about `path`. Errors of the image and clip readers already start with
/// the path; it is not repeated.
fn input(path: &Path, message: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Input {
        path: path.to_path_buf(),
        message: crate::files::strip_path(path, &message.to_string()),
    }
}

fn list_folder(dir: &Path) -> Result<Vec<PathBuf>, RuntimeError> {
    let (files, _) = crate::clip::list_frames(dir).map_err(|e| input(dir, e))?;
    if files.is_empty() {
        return Err(input(dir, "holds no image files (PNG, JPEG, TIFF, EXR)"));
    }
    Ok(files)
}

/// Reads a depth image as camera depth in metres: a 16-bit greyscale PNG (metres = the
/// integer × `scale`) or a float image such as EXR (metres = value × `scale`). Values that
/// are zero, negative or not finite mean "no surface" and become `f32::MAX`.
pub fn load_depth(
    path: &Path,
    scale: f64,
    width: u32,
    height: u32,
) -> Result<Array2<f32>, RuntimeError> {
    let reader = crate::imageio::open_image(path).map_err(|e| input(path, e))?;
    let format = reader.format();
    let (w, h) = reader
        .into_dimensions()
        .map_err(|e| input(path, format!("not a readable image: {e}")))?;
    if w != width || h != height {
        return Err(input(
            path,
            format!("depth is {w}×{h}, the camera is {width}×{height}"),
        ));
    }
    let raw: Vec<f32> = if format == Some(image::ImageFormat::Png) {
        let img = crate::imageio::open_image(path)
            .map_err(|e| input(path, e))?
            .decode()
            .map_err(|e| input(path, format!("corrupt image: {e}")))?;
        match img {
            image::DynamicImage::ImageLuma16(g) => {
                g.into_raw().into_iter().map(|v| v as f32).collect()
            }
            image::DynamicImage::ImageLumaA16(g) => {
                g.into_raw().chunks(2).map(|v| v[0] as f32).collect()
            }
            _ => {
                return Err(input(
                    path,
                    "a depth PNG must be 16-bit greyscale (value × depth.scale = metres)",
                ));
            }
        }
    } else {
        crate::imageio::read_gray(path, DecodeLimits::default())
            .map_err(|e| input(path, e))?
            .into_raw_vec_and_offset()
            .0
    };
    let m = raw
        .into_iter()
        .map(|v| {
            let d = v as f64 * scale;
            if d.is_finite() && d > 0.0 {
                d as f32
            } else {
                f32::MAX
            }
        })
        .collect();
    Ok(Array2::from_shape_vec((height as usize, width as usize), m).expect("shape checked"))
}

impl Renderer {
    /// Prepares a scene: particles, lighting (the pack's environment or the scene's
    /// panorama), the plate and depth sources, and the device; within the default memory
    /// budget ([`crate::budget::default_budget`]).
    pub fn new(pack: &Pack, scene: &Scene, device: Device) -> Result<Renderer, RuntimeError> {
        Renderer::with_budget(pack, scene, device, crate::budget::default_budget())
    }

    /// [`Renderer::new`] with a memory budget: a scene that would need more (drops,
    /// splatters, frame buffers), or draw more than [`MAX_FRAGMENTS_PER_FRAME`] pixels a
    /// frame, is refused ([`RuntimeError::Budget`]) before anything is allocated.
    pub fn with_budget(
        pack: &Pack,
        scene: &Scene,
        device: Device,
        budget: crate::budget::Bytes,
    ) -> Result<Renderer, RuntimeError> {
        let camera = Camera::from_scene(scene);
        let shapes = particles::stroke_shapes(pack);
        let mut rain = Rain::from_scene(scene, shapes.len() as u32);
        if scene.rain.direction == scene::FallDirection::Pack {
            rain.fall_along(&camera, pack.manifest.rain.direction_deg);
        }
        let bands = pack.light.optics.bands;
        let env_sh = if scene.lighting.env == "pack" {
            pack.light.env_sh.clone()
        } else {
            let p = PathBuf::from(&scene.lighting.env);
            let pano = crate::light::envmap::load_panorama(&p).map_err(|e| input(&p, e))?;
            crate::light::envmap::project_equirect(&pano, bands)
        };
        let lighting = cpu::Lighting::new(&pack.light, &env_sh, scene.lighting.prt);
        let (plan, effects) = passes::Plan::build(pack, scene, &env_sh)?;
        check_budget(
            pack,
            &camera,
            &rain,
            &shapes,
            effects.splatter.as_ref().map(|(s, _)| s),
            device,
            budget,
        )?;
        let (w, h) = (scene.camera.width, scene.camera.height);
        let plate = match scene.plate() {
            // One image: a still plate, under any frame (`plate.count` is the default
            // range).
            Plate::Frames(file) if file.is_file() => PlateFrames::Still {
                file,
                count: scene.plate.count.unwrap_or(1).max(1),
            },
            Plate::Frames(dir) => {
                let files = list_folder(&dir)?;
                PlateFrames::Folder { dir, files }
            }
            Plate::Color { rgb, count } => PlateFrames::Color { rgb, count },
        };
        // A depth no effect reads is not even loaded (passes/mod.rs).
        let depth = match scene.depth() {
            _ if !effects.needs_depth() => DepthFrames::None,
            Depth::None => DepthFrames::None,
            Depth::Image { path, scale } => DepthFrames::One(load_depth(&path, scale, w, h)?),
            Depth::Folder { path, scale } => DepthFrames::Folder {
                files: list_folder(&path)?,
                scale,
            },
        };
        let compensation = scene.lighting.compensation as f32;
        let backend = match device {
            Device::Cpu => Backend::Cpu,
            Device::Gpu => Backend::Gpu(Box::new(gpu::GpuRenderer::new(
                w,
                h,
                &pack.atlas,
                &lighting,
                compensation,
                effects.depth_clip && !matches!(depth, DepthFrames::None),
                &effects,
            )?)),
        };
        Ok(Renderer {
            camera,
            rain,
            shapes,
            atlas: pack.atlas.clone(),
            lighting,
            compensation,
            plate,
            depth,
            backend,
            env_sh,
            zonal: pack.light.zonal.clone(),
            plan,
            effects,
        })
    }

    /// The passes this renderer runs, in order, with their resources.
    pub fn plan(&self) -> &passes::Plan {
        &self.plan
    }

    /// The scene's effects, as the passes run them.
    pub fn effects(&self) -> &passes::Effects {
        &self.effects
    }

    /// What the GPU backend allocated, per pass (`None` on the CPU).
    pub fn gpu_allocations(&self) -> Option<Vec<(passes::PassId, passes::Resource)>> {
        match &self.backend {
            Backend::Gpu(g) => Some(g.allocations()),
            Backend::Cpu => None,
        }
    }

    /// The splatter quads of frame `index` (far to near; empty without the effect).
    pub fn splatter_quads(&self, index: u64) -> Vec<Quad> {
        match &self.effects.splatter {
            Some((s, _)) => s.quads(&self.camera, index),
            None => Vec::new(),
        }
    }

    /// Frames rendered by default: a folder's file count, or a still image's or solid
    /// colour's `plate.count` (default 1).
    pub fn frame_count(&self) -> u64 {
        match &self.plate {
            PlateFrames::Folder { files, .. } => files.len() as u64,
            PlateFrames::Still { count, .. } | PlateFrames::Color { count, .. } => *count,
        }
    }

    /// The last frame the plate can serve plus one: a folder's file count, or `None` for
    /// a still image or a colour, which serve any frame.
    pub fn frame_limit(&self) -> Option<u64> {
        match &self.plate {
            PlateFrames::Folder { files, .. } => Some(files.len() as u64),
            _ => None,
        }
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    pub fn rain(&self) -> &Rain {
        &self.rain
    }

    pub fn lighting(&self) -> &cpu::Lighting {
        &self.lighting
    }

    /// The environment SH the rain is lit by.
    pub fn env_sh(&self) -> &[[f32; 3]] {
        &self.env_sh
    }

    pub fn compensation(&self) -> f32 {
        self.compensation
    }

    /// The device in words ("cpu" or the GPU adapter).
    pub fn device_name(&self) -> String {
        match &self.backend {
            Backend::Cpu => "cpu".into(),
            Backend::Gpu(g) => g.adapter().to_string(),
        }
    }

    /// The GPU renderer, when the stroke pass runs there (benchmarks use it directly).
    pub fn gpu(&mut self) -> Option<&mut gpu::GpuRenderer> {
        match &mut self.backend {
            Backend::Gpu(g) => Some(g),
            Backend::Cpu => None,
        }
    }

    /// Every particle of frame `index`, in id order, culled or not.
    pub fn particles(&self, index: u64) -> Vec<Particle> {
        particles::particles(&self.rain, &self.camera, index)
    }

    /// The draw list of frame `index` (far to near) and the particle id of each quad.
    pub fn quads(&self, index: u64) -> (Vec<Quad>, Vec<u64>) {
        particles::quads(&self.rain, &self.camera, &self.shapes, &self.atlas, index)
    }

    /// Rain colour C of each quad (the CPU twin's; the GPU computes its own in the colour
    /// pass, `cs_colors`, with the same arithmetic, and the stroke pass reads it as a
    /// per-instance vertex input).
    pub fn colors(&self, quads: &[Quad]) -> Vec<[f32; 3]> {
        use rayon::prelude::*;
        quads
            .par_iter()
            .map_init(Vec::new, |s, q| self.lighting.color(q.dir, s))
            .collect()
    }

    /// The plate of frame `index`, linear RGB.
    pub fn plate(&self, index: u64) -> Result<Array3<f32>, RuntimeError> {
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        if let Some(n) = self.frame_limit()
            && index >= n
        {
            return Err(RuntimeError::Frame {
                index,
                message: format!("the plate has {n} frames (0 to {})", n.saturating_sub(1)),
            });
        }
        let read = |path: &Path, what: &str| {
            let img = crate::imageio::read_rgb(path, Encoding::Linear, DecodeLimits::default())
                .map_err(|e| input(path, e))?;
            let (ih, iw, _) = img.dim();
            if (iw, ih) != (w, h) {
                return Err(input(
                    path,
                    format!("plate {what} is {iw}×{ih} but the scene's camera is {w}×{h}"),
                ));
            }
            Ok(img)
        };
        match &self.plate {
            PlateFrames::Still { file, .. } => read(file, "image"),
            PlateFrames::Color { rgb, .. } => {
                Ok(Array3::from_shape_fn((h, w, 3), |(_, _, c)| rgb[c]))
            }
            PlateFrames::Folder { dir, files } => read(
                &files[index as usize],
                &format!("frame (folder {})", dir.display()),
            ),
        }
    }

    /// The plate depth of frame `index` (metres, `f32::MAX` for no surface), if the scene
    /// has one and an effect reads it (depth_clip, fog); otherwise `None`.
    pub fn depth(&self, index: u64) -> Result<Option<Array2<f32>>, RuntimeError> {
        match &self.depth {
            DepthFrames::None => Ok(None),
            DepthFrames::One(d) => Ok(Some(d.clone())),
            DepthFrames::Folder { files, scale } => {
                let path = files
                    .get(index as usize)
                    .ok_or_else(|| RuntimeError::Frame {
                        index,
                        message: format!("the depth folder has {} frames", files.len()),
                    })?;
                load_depth(path, *scale, self.camera.width, self.camera.height).map(Some)
            }
        }
    }

    /// Renders frame `index` (0-based into the plate).
    pub fn render_frame(&mut self, index: u64) -> Result<Frame, RuntimeError> {
        let plate = self.plate(index)?;
        let depth = self.depth(index)?;
        let (quads, _) = self.quads(index);
        let splatters = self.splatter_quads(index);
        self.render_layers(&splatters, &quads, &plate, depth.as_ref())
    }

    /// Renders a given draw list over a given plate (tests and benchmarks feed their own),
    /// with the scene's plate passes and fog, without splatters.
    pub fn render_quads(
        &mut self,
        quads: &[Quad],
        plate: &Array3<f32>,
        depth: Option<&Array2<f32>>,
    ) -> Result<Frame, RuntimeError> {
        self.render_layers(&[], quads, plate, depth)
    }

    /// The whole frame from given draw lists: the plate passes, then splatters and rain
    /// into one layer (fog-veiled, depth-clipped as the scene says), then the composite
    /// (passes/mod.rs, the order).
    pub fn render_layers(
        &mut self,
        splatters: &[Quad],
        quads: &[Quad],
        plate: &Array3<f32>,
        depth: Option<&Array2<f32>>,
    ) -> Result<Frame, RuntimeError> {
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let (ph, pw, pc) = plate.dim();
        if (pw, ph) != (w, h) || pc < 3 || depth.is_some_and(|d| d.dim() != (h, w)) {
            return Err(RuntimeError::Frame {
                index: 0,
                message: format!(
                    "a {pw}×{ph}×{pc} plate (or its depth) does not fit the {w}×{h} camera"
                ),
            });
        }
        let fx = &self.effects;
        if fx.fog.is_some() && depth.is_none() {
            return Err(RuntimeError::Frame {
                index: 0,
                message: "effects.fog needs the plate's depth, and none was given".into(),
            });
        }
        let fx_plate: Cow<Array3<f32>> = if fx.touches_plate() {
            match &mut self.backend {
                Backend::Gpu(g) => Cow::Owned(g.run_plate(plate, depth)?.ok_or_else(|| {
                    gpu::GpuError::Validation("the plate passes were not built".into())
                })?),
                Backend::Cpu => {
                    let mut p = plate.to_owned();
                    fx.apply_plate(&mut p, depth)?;
                    Cow::Owned(p)
                }
            }
        } else {
            Cow::Borrowed(plate)
        };
        let fx = &self.effects;
        fn veil<'a>(fog: Option<&passes::fog::Fog>, q: &'a [Quad]) -> Cow<'a, [Quad]> {
            match fog {
                Some(f) => {
                    let mut v = q.to_vec();
                    f.veil(&mut v);
                    Cow::Owned(v)
                }
                None => Cow::Borrowed(q),
            }
        }
        let splatters: Cow<[Quad]> = if fx.splatter.is_some() {
            veil(fx.fog.as_ref(), splatters)
        } else {
            Cow::Borrowed(&[])
        };
        let quads = veil(fx.fog.as_ref(), quads);
        let clip = if fx.depth_clip { depth } else { None };
        let layer = match &mut self.backend {
            Backend::Gpu(g) => g.render_layers(&splatters, &quads, clip)?,
            Backend::Cpu => {
                let mut layer = vec![[0.0f32; 4]; w * h];
                if let Some((_, satlas)) = &self.effects.splatter
                    && !splatters.is_empty()
                {
                    let colors = self.colors(&splatters);
                    cpu::rasterize_into(&mut layer, &splatters, &colors, satlas, w, clip);
                }
                let colors = self.colors(&quads);
                cpu::rasterize_into(&mut layer, &quads, &colors, &self.atlas, w, clip);
                layer
            }
        };
        let (rgb, alpha) = cpu::composite(&layer, &fx_plate, self.compensation);
        Ok(Frame { rgb, alpha })
    }

    /// The particles and quads of frame `index` as JSON, with everything an independent
    /// implementation needs to redo the frame (camera, lighting weights, compensation).
    pub fn dump(&self, index: u64) -> serde_json::Value {
        let parts = self.particles(index);
        let (quads, ids) = self.quads(index);
        let k = &self.camera.intrinsics;
        let light = &self.lighting;
        serde_json::json!({
            "frame": index,
            "camera": {
                "width": self.camera.width, "height": self.camera.height,
                "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy,
                "exposure_s": self.camera.exposure_s, "fps": self.camera.fps,
                "near": self.camera.near, "far": self.camera.far,
            },
            "atlas": {
                "cell_width": self.atlas.cell_width, "cell_height": self.atlas.cell_height,
                "columns": self.atlas.columns,
            },
            // Per stroke: its atlas cell (the reference measures the cell itself).
            "strokes": self.shapes.iter().map(|s| s.cell).collect::<Vec<_>>(),
            "opacity": self.camera.opacity,
            "opacity_gain": self.camera.opacity_gain,
            "min_width_px": particles::MIN_WIDTH_PX,
            "exact_width_px": particles::EXACT_COVERAGE_WIDTH_PX,
            // Depth of field's thin lens: [focal length m, f-number, focus m, px per m].
            "lens": self.camera.lens.map(|l| [l.focal_m, l.f_number, l.focus_m, l.px_per_m]),
            "lighting": {
                "prt": light.prt, "bands": light.bands, "env_sh": self.env_sh,
                "zonal": self.zonal,
                "compensation": self.compensation,
            },
            "particles": parts,
            "quads": quads,
            "quad_ids": ids,
            // With [effects.splatter]: the splatter quads, far to near, drawn before the
            // rain with the splatter atlas (empty otherwise).
            "splatters": self.splatter_quads(index),
        })
    }
}

/// Writes a frame atomically: PNG (8-bit sRGB of the RGB) or EXR (linear f32 R, G, B and
/// the rain's α as channel `rain.A`).
pub fn write_frame(frame: &Frame, path: &Path, format: Format) -> Result<(), RuntimeError> {
    let werr = |m: String| RuntimeError::Write {
        path: path.to_path_buf(),
        message: m,
    };
    // Inputs are bounded so this cannot happen; if it ever does, no NaN reaches a file.
    let bad = frame
        .rgb
        .iter()
        .chain(frame.alpha.iter())
        .filter(|v| !v.is_finite())
        .count();
    if bad > 0 {
        return Err(werr(format!(
            "the rendered frame holds {bad} values that are NaN or infinite (a bug: please report it with the scene and pack)"
        )));
    }
    match format {
        Format::Png => {
            crate::imageio::write_png_srgb(path, &frame.rgb).map_err(|e| werr(e.to_string()))
        }
        Format::Exr => {
            use exr::prelude::*;
            let (h, w, _) = frame.rgb.dim();
            let chan = |name: &str, v: Vec<f32>| AnyChannel::new(name, FlatSamples::F32(v));
            let plane = |j: usize| frame.rgb.iter().skip(j).step_by(3).copied().collect();
            let channels = AnyChannels::sort(SmallVec::from_vec(vec![
                chan("R", plane(0)),
                chan("G", plane(1)),
                chan("B", plane(2)),
                chan("rain.A", frame.alpha.iter().copied().collect()),
            ]));
            let layer = Layer::new(
                (w, h),
                LayerAttributes::default(),
                // Increasing line order, not FAST_LOSSLESS's "unspecified": parallel
                // compression would otherwise write the tiles in whatever order the
                // threads finish, and two renders of one frame would differ in bytes.
                exr::image::Encoding {
                    compression: Compression::RLE,
                    blocks: Blocks::Tiles(Vec2(64, 64)),
                    line_order: LineOrder::Increasing,
                },
                channels,
            );
            let mut bytes = std::io::Cursor::new(Vec::new());
            Image::from_layer(layer)
                .write()
                .to_buffered(&mut bytes)
                .map_err(|e| werr(e.to_string()))?;
            crate::atomic::write_file(path, bytes.get_ref()).map_err(|e| werr(e.to_string()))
        }
    }
}
