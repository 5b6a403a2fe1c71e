//! The GPU backend: the device, and every pass's GPU side in the plan's order (the plate
//! chain, the layer passes' stroke sets, the rain), each allocated from its plan entry.
//! Only the passes the plan lists get a pipeline or a buffer.

use crate::runtime::gpu::{Alloc, Gpu, GpuError, Resource};
use crate::runtime::pass::PassId;
use crate::runtime::passes::rain::gpu::{GpuMemory, RainGpu, RainInputs, StrokeSet};
use crate::runtime::passes::{Passes, Plan};
use crate::runtime::plate_chain::PlateChain;
use crate::runtime::sim::Quad;
use ndarray::{Array2, Array3};

pub struct GpuRenderer {
    gpu: Gpu,
    plate: Option<PlateChain>,
    /// The layer passes' stroke sets, in plan order.
    layers: Vec<(PassId, StrokeSet)>,
    rain: RainGpu,
    /// What was allocated, per pass, at creation.
    made: Vec<(PassId, Resource)>,
}

impl GpuRenderer {
    /// Opens a headless device and builds every pass of `plan` (`passes` and the rain,
    /// from `rain`) there, each allocating what its plan entry declares.
    pub fn new(plan: &Plan, passes: &Passes, rain: &RainInputs) -> Result<GpuRenderer, GpuError> {
        let gpu = Gpu::open()?;
        let declared = |id: PassId| {
            plan.passes
                .iter()
                .find(|p| p.id == id)
                .map_or(&[][..], |p| &p.resources[..])
        };
        let mut made = Vec::new();
        let mut a = Alloc::new(&gpu, declared(PassId::Rain));
        let rain_gpu = RainGpu::new(&mut a, rain)?;
        made.extend(a.made().into_iter().map(|r| (PassId::Rain, r)));
        let mut plate: Option<PlateChain> = None;
        let mut layers = Vec::new();
        for (id, p) in passes {
            let mut a = Alloc::new(&gpu, declared(*id));
            if let Some(pp) = p.plate() {
                let chain = match &mut plate {
                    Some(c) => c,
                    None => plate.insert(PlateChain::new(&mut a, rain.width, rain.height)?),
                };
                chain.add(|b| pp.gpu(b, &mut a))?;
            }
            if let Some(l) = p.layer() {
                let set = rain_gpu.kit().stroke_set(&mut a, l.labels(), l.atlas())?;
                layers.push((*id, set));
            }
            made.extend(a.made().into_iter().map(|r| (*id, r)));
        }
        let r = GpuRenderer {
            gpu,
            plate,
            layers,
            rain: rain_gpu,
            made,
        };
        r.gpu.check()?;
        Ok(r)
    }

    /// The adapter in words (name, backend, driver).
    pub fn adapter(&self) -> &str {
        self.gpu.adapter()
    }

    pub fn memory(&self) -> GpuMemory {
        self.rain.memory()
    }

    /// What this renderer allocated on the GPU, per pass (sizes of the live objects;
    /// instance buffers at their current capacity).
    pub fn allocations(&self) -> Vec<(PassId, Resource)> {
        let live: Vec<(PassId, &'static str, u64)> =
            std::iter::once((PassId::Rain, self.rain.strokes()))
                .chain(self.layers.iter().map(|(id, s)| (*id, s)))
                .flat_map(|(id, s)| s.live().map(|(l, b)| (id, l, b)))
                .collect();
        self.made
            .iter()
            .map(|(id, r)| {
                let mut r = r.clone();
                if let Some((_, _, b)) = live.iter().find(|(i, l, _)| i == id && *l == r.label) {
                    r.bytes = *b;
                }
                (*id, r)
            })
            .collect()
    }

    /// Runs the plate passes (darken, blur, fog) on the GPU; `None` when the scene has
    /// none (the plate is then used as it is).
    pub fn run_plate(
        &mut self,
        plate: &Array3<f32>,
        depth: Option<&Array2<f32>>,
    ) -> Result<Option<Array3<f32>>, GpuError> {
        let Some(p) = &mut self.plate else {
            return Ok(None);
        };
        let out = p.run(plate, depth)?;
        self.gpu.check()?;
        Ok(Some(out))
    }

    /// Uploads the plate's depth for the next draw (ignored without `depth_clip`).
    pub fn set_depth(&mut self, depth: Option<&Array2<f32>>) -> Result<(), GpuError> {
        self.rain.set_depth(depth)
    }

    /// Draws the quads in order and waits for the GPU to finish. No readback.
    pub fn draw(&mut self, quads: &[Quad]) -> Result<(), GpuError> {
        self.draw_layers(&[], quads)
    }

    /// Draws each layer pass's quads (`layers[i]` for the i-th layer pass of the plan; a
    /// missing one draws nothing), then the rain quads over them, into the rain layer, and
    /// waits for the GPU to finish. No readback.
    pub fn draw_layers(&mut self, layers: &[&[Quad]], quads: &[Quad]) -> Result<(), GpuError> {
        let mut sets: Vec<(&mut StrokeSet, &[Quad])> = self
            .layers
            .iter_mut()
            .enumerate()
            .map(|(i, (_, s))| (s, layers.get(i).copied().unwrap_or(&[])))
            .collect();
        self.rain.draw(&mut sets, quads);
        self.gpu.check()
    }

    /// The benchmark's bare pipeline over the same quads (`bench-bare`), waited for.
    #[cfg(feature = "bench-bare")]
    pub fn draw_bare(&mut self, quads: &[Quad]) -> Result<(), GpuError> {
        self.rain.draw_bare(quads);
        self.gpu.check()
    }

    /// Copies the rain layer back: premultiplied RGBA per pixel, row-major.
    pub fn read_layer(&mut self) -> Result<Vec<[f32; 4]>, GpuError> {
        let out = self.rain.read_layer()?;
        self.gpu.check()?;
        Ok(out)
    }

    /// One frame's rain layer (L, A): uploads the depth, draws, reads back.
    pub fn render(
        &mut self,
        quads: &[Quad],
        depth: Option<&Array2<f32>>,
    ) -> Result<Vec<[f32; 4]>, GpuError> {
        self.render_layers(&[], quads, depth)
    }

    /// [`Self::render`] with the layer passes' quads drawn first into the layer.
    pub fn render_layers(
        &mut self,
        layers: &[&[Quad]],
        quads: &[Quad],
        depth: Option<&Array2<f32>>,
    ) -> Result<Vec<[f32; 4]>, GpuError> {
        self.set_depth(depth)?;
        self.draw_layers(layers, quads)?;
        self.read_layer()
    }
}
