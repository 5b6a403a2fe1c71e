//! The renderer: a scene with a pack, frame by frame. It reads the scene and the
//! simulation, declares and loads the passes (`runtime::setup`), and runs them in the
//! plan's order on the GPU (`runtime::backend`) or in their CPU twins.

use crate::pack::{Atlas, Pack};
use crate::runtime::backend::GpuRenderer;
use crate::runtime::error::RuntimeError;
use crate::runtime::frames::{DepthFrames, Frame, PlateFrames};
use crate::runtime::gpu::{GpuError, Resource};
use crate::runtime::lighting::Lighting;
use crate::runtime::pass::PassId;
use crate::runtime::passes::rain::gpu::RainInputs;
use crate::runtime::passes::rain::twin::rasterize_into;
use crate::runtime::passes::{Passes, Plan, composite};
use crate::runtime::scene::Scene;
use crate::runtime::setup::Setup;
use crate::runtime::sim::{self, Camera, Particle, Quad, Rain, StrokeShape};
use ndarray::{Array2, Array3};
use std::borrow::Cow;

/// Where the stroke pass runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Device {
    /// wgpu, headless (any Vulkan/Metal/DX12 adapter, lavapipe included).
    Gpu,
    /// The CPU twins (`passes/*/twin.rs`).
    Cpu,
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

/// Sizes a render before anything is allocated: the memory of its drops, layer quads
/// (splatters), frame buffers and light data against `budget`, then (only once that fits)
/// the pixels frame 0 would cover against [`MAX_FRAGMENTS_PER_FRAME`].
fn check_budget(
    pack: &Pack,
    setup: &Setup,
    device: Device,
    budget: crate::budget::Bytes,
) -> Result<(), RuntimeError> {
    let (camera, rain) = (&setup.camera, &setup.rain);
    let layers: Vec<_> = setup.passes.iter().filter_map(|(_, p)| p.layer()).collect();
    let per_quad = (std::mem::size_of::<Quad>() + 8) as f64;
    let px = camera.width as f64 * camera.height as f64;
    let splats: u64 = layers.iter().map(|l| l.count()).sum();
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
    let (quads, _) = sim::quads(rain, camera, &setup.shapes, &pack.atlas, 0);
    let mut fragments: f64 = quads
        .iter()
        .map(|q| quad_fragments(q, camera.width, camera.height))
        .sum();
    for l in &layers {
        fragments += l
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

enum Backend {
    Cpu,
    Gpu(Box<GpuRenderer>),
}

/// Renders frames of one scene with one pack.
pub struct Renderer {
    camera: Camera,
    rain: Rain,
    shapes: Vec<StrokeShape>,
    atlas: Atlas,
    lighting: Lighting,
    compensation: f32,
    plate: PlateFrames,
    depth: DepthFrames,
    backend: Backend,
    env_sh: Vec<[f32; 3]>,
    zonal: Vec<[f64; 3]>,
    plan: Plan,
    passes: Passes,
    depth_clip: bool,
}

impl Renderer {
    /// Prepares a scene: particles, lighting (the pack's environment or the scene's
    /// panorama), the passes, the plate and depth sources, and the device; within the
    /// default memory budget ([`crate::budget::default_budget`]).
    ///
    /// ```no_run
    /// use rainbake::pack::Pack;
    /// use rainbake::runtime::{Device, Format, Renderer, scene::Scene, write_frame};
    ///
    /// let pack = Pack::load("rain.rainpack".as_ref())?;
    /// let scene = Scene::load("data/scene-street.toml".as_ref())?;
    /// let mut renderer = Renderer::new(&pack, &scene, Device::Gpu)?;
    /// for t in 0..24 {
    ///     // Frame t is a pure function of the seed and t: ranges split across machines.
    ///     let frame = renderer.render_frame(t)?;
    ///     write_frame(&frame, format!("frame_{t:05}.exr").as_ref(), Format::Exr)?;
    /// }
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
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
        let mut setup = Setup::new(pack, scene)?;
        let lighting = Lighting::new(&pack.light, &setup.env_sh, setup.prt);
        let mut passes = std::mem::take(&mut setup.passes);
        for (_, p) in &mut passes {
            p.load(&setup.context())?;
        }
        setup.passes = passes;
        check_budget(pack, &setup, device, budget)?;
        let (w, h) = (scene.camera.width, scene.camera.height);
        let plate = PlateFrames::new(scene.plate(), scene.plate.count)?;
        // A depth no effect reads is not even loaded (passes/mod.rs).
        let depth_clip = scene.effects.depth_clip.is_some();
        let needs_depth = depth_clip || reads_depth(&setup.passes).is_some();
        let depth = DepthFrames::new(scene.depth(), needs_depth, w, h)?;
        let compensation = scene.lighting.compensation as f32;
        let backend = match device {
            Device::Cpu => Backend::Cpu,
            Device::Gpu => Backend::Gpu(Box::new(GpuRenderer::new(
                &setup.plan,
                &setup.passes,
                &RainInputs {
                    width: w,
                    height: h,
                    atlas: &pack.atlas,
                    lighting: &lighting,
                    compensation,
                    has_depth: depth_clip && !matches!(depth, DepthFrames::None),
                },
            )?)),
        };
        Ok(Renderer {
            camera: setup.camera,
            rain: setup.rain,
            shapes: setup.shapes,
            atlas: pack.atlas.clone(),
            lighting,
            compensation,
            plate,
            depth,
            backend,
            env_sh: setup.env_sh,
            zonal: pack.light.zonal.clone(),
            plan: setup.plan,
            passes: setup.passes,
            depth_clip,
        })
    }

    /// The passes this renderer runs, in order, with their resources.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Each pass's settings in words, as loaded (a splatter pass counts the mattes it
    /// read), in the plan's order.
    pub fn pass_details(&self) -> Vec<(PassId, String)> {
        self.passes
            .iter()
            .map(|(id, p)| (*id, p.detail()))
            .collect()
    }

    /// What the GPU backend allocated, per pass (`None` on the CPU).
    pub fn gpu_allocations(&self) -> Option<Vec<(PassId, Resource)>> {
        match &self.backend {
            Backend::Gpu(g) => Some(g.allocations()),
            Backend::Cpu => None,
        }
    }

    /// The splatter quads of frame `index` (far to near; empty without the effect): the
    /// quads of the plan's layer pass.
    pub fn splatter_quads(&self, index: u64) -> Vec<Quad> {
        self.passes
            .iter()
            .find_map(|(_, p)| p.layer())
            .map_or_else(Vec::new, |l| l.quads(&self.camera, index))
    }

    /// Frames rendered by default: a folder's file count, or a still image's or solid
    /// colour's `plate.count` (default 1).
    pub fn frame_count(&self) -> u64 {
        self.plate.count()
    }

    /// The last frame the plate can serve plus one: a folder's file count, or `None` for
    /// a still image or a colour, which serve any frame.
    pub fn frame_limit(&self) -> Option<u64> {
        self.plate.limit()
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    pub fn rain(&self) -> &Rain {
        &self.rain
    }

    pub fn lighting(&self) -> &Lighting {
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
    pub fn gpu(&mut self) -> Option<&mut GpuRenderer> {
        match &mut self.backend {
            Backend::Gpu(g) => Some(g),
            Backend::Cpu => None,
        }
    }

    /// Every particle of frame `index`, in id order, culled or not.
    pub fn particles(&self, index: u64) -> Vec<Particle> {
        sim::particles(&self.rain, &self.camera, index)
    }

    /// The draw list of frame `index` (far to near) and the particle id of each quad.
    pub fn quads(&self, index: u64) -> (Vec<Quad>, Vec<u64>) {
        sim::quads(&self.rain, &self.camera, &self.shapes, &self.atlas, index)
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
        self.plate.read(index, w, h)
    }

    /// The plate depth of frame `index` (metres, `f32::MAX` for no surface), if the scene
    /// has one and an effect reads it (depth_clip, fog); otherwise `None`.
    pub fn depth(&self, index: u64) -> Result<Option<Array2<f32>>, RuntimeError> {
        self.depth
            .read(index, self.camera.width, self.camera.height)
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

    /// The whole frame from given draw lists: the plate passes, then the layer pass's
    /// quads (`splatters`) and the rain into one layer (veiled and depth-clipped as the
    /// scene says), then the composite (passes/mod.rs, the order).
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
        if let (None, Some(id)) = (depth, reads_depth(&self.passes)) {
            return Err(RuntimeError::Frame {
                index: 0,
                message: format!(
                    "effects.{} needs the plate's depth, and none was given",
                    id.name()
                ),
            });
        }
        let fx_plate = self.run_plate(plate, depth)?;
        // The veil of each pass that rides on the rain, on the quads of the rain and of
        // the layers.
        let veil = |q: &[Quad]| -> Vec<Quad> {
            let mut v = q.to_vec();
            for r in self.passes.iter().filter_map(|(_, p)| p.rider()) {
                r.veil(&mut v);
            }
            v
        };
        let veiled = self.passes.iter().any(|(_, p)| p.rider().is_some());
        let layer_pass = self.passes.iter().find_map(|(_, p)| p.layer());
        let splatters: Cow<[Quad]> = match layer_pass {
            None => Cow::Borrowed(&[]),
            Some(_) if veiled => Cow::Owned(veil(splatters)),
            Some(_) => Cow::Borrowed(splatters),
        };
        let quads: Cow<[Quad]> = if veiled {
            Cow::Owned(veil(quads))
        } else {
            Cow::Borrowed(quads)
        };
        let clip = if self.depth_clip { depth } else { None };
        let layer = match &mut self.backend {
            Backend::Gpu(g) => g.render_layers(&[&splatters], &quads, clip)?,
            Backend::Cpu => {
                let mut layer = vec![[0.0f32; 4]; w * h];
                if let Some(l) = layer_pass
                    && !splatters.is_empty()
                {
                    let colors = self.colors(&splatters);
                    rasterize_into(&mut layer, &splatters, &colors, l.atlas(), w, clip);
                }
                let colors = self.colors(&quads);
                rasterize_into(&mut layer, &quads, &colors, &self.atlas, w, clip);
                layer
            }
        };
        let (rgb, alpha) = composite::composite(&layer, &fx_plate, self.compensation);
        Ok(Frame { rgb, alpha })
    }

    /// The plate passes over `plate`, in order (the plate itself when there are none).
    fn run_plate<'a>(
        &mut self,
        plate: &'a Array3<f32>,
        depth: Option<&Array2<f32>>,
    ) -> Result<Cow<'a, Array3<f32>>, RuntimeError> {
        if !self.passes.iter().any(|(_, p)| p.plate().is_some()) {
            return Ok(Cow::Borrowed(plate));
        }
        match &mut self.backend {
            Backend::Gpu(g) => Ok(Cow::Owned(g.run_plate(plate, depth)?.ok_or_else(|| {
                GpuError::Validation("the plate passes were not built".into())
            })?)),
            Backend::Cpu => {
                let mut p = plate.to_owned();
                for pp in self.passes.iter().filter_map(|(_, p)| p.plate()) {
                    pp.apply(&mut p, depth)?;
                }
                Ok(Cow::Owned(p))
            }
        }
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
            "min_width_px": sim::MIN_WIDTH_PX,
            "exact_width_px": sim::EXACT_COVERAGE_WIDTH_PX,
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

/// The first pass that reads every frame's depth, if any.
fn reads_depth(passes: &Passes) -> Option<PassId> {
    passes
        .iter()
        .find(|(_, p)| p.plate().is_some_and(|pp| pp.reads_depth()))
        .map(|(id, _)| *id)
}
