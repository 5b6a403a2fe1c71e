//! `[effects.blur]`: separable Gaussian blur of the plate (docs/math.md §6), a plate pass.
//! The table is `table.rs`, the CPU twin and its kernel `twin.rs`, the GPU steps below
//! (`shaders/blur.wgsl`, dispatched along x, then along y).

pub(crate) mod table;
pub(crate) mod twin;

pub use table::{BlurSpec, MAX_BLUR_SIGMA};
pub use twin::Blur;

use crate::runtime::error::RuntimeError;
use crate::runtime::gpu::{Alloc, GpuError, Resource};
use crate::runtime::pass::{Context, Effect, Pass, PlatePass};
use crate::runtime::plate_chain::{PlateBuilder, Size4, Stage, UNIFORM};
use ndarray::{Array2, Array3};

/// The WGSL of the pass.
pub const WGSL: &str = include_str!("../../../../shaders/blur.wgsl");

/// The pass: its twin (σ and the kernel).
pub struct BlurPass {
    pub twin: Blur,
}

impl Effect for BlurSpec {
    fn declare(&self, _: &Context) -> Result<Box<dyn Pass>, RuntimeError> {
        Ok(Box::new(BlurPass {
            twin: Blur::new(self.sigma),
        }))
    }
}

/// The two directions' parameter blocks: (label, 1 along x / 0 along y).
const DIRECTIONS: [(&str, u32); 2] = [("blur params x", 1), ("blur params y", 0)];

impl Pass for BlurPass {
    fn detail(&self) -> String {
        let b = &self.twin;
        format!("σ {} px, {} taps (x then y)", b.sigma, b.weights.len())
    }

    fn resources(&self) -> Vec<Resource> {
        let mut v = vec![
            Resource::pipeline("blur.wgsl:cs_blur"),
            Resource::buffer("blur weights", self.twin.weights.len() as u64 * 4),
        ];
        for (label, _) in DIRECTIONS {
            v.push(Resource::buffer(label, std::mem::size_of::<Size4>() as u64));
        }
        v
    }

    fn plate(&self) -> Option<&dyn PlatePass> {
        Some(self)
    }
}

impl PlatePass for BlurPass {
    fn apply(&self, plate: &mut Array3<f32>, _: Option<&Array2<f32>>) -> Result<(), RuntimeError> {
        self.twin.apply(plate);
        Ok(())
    }

    fn gpu(&self, b: &mut PlateBuilder, alloc: &mut Alloc) -> Result<Stage, GpuError> {
        let l = b.layout(true);
        let p = alloc.pipeline("blur.wgsl:cs_blur", || b.pipeline(WGSL, "cs_blur", &l))?;
        let wb = alloc.buffer_init(
            "blur weights",
            wgpu::BufferUsages::STORAGE,
            bytemuck::cast_slice(&self.twin.weights),
        )?;
        let mut steps = Vec::new();
        for (label, horizontal) in DIRECTIONS {
            let params = Size4 {
                width: b.width,
                height: b.height,
                a: self.twin.radius() as u32,
                b: horizontal,
            };
            let u = alloc.buffer_init(label, UNIFORM, bytemuck::bytes_of(&params))?;
            let g = b.step(&l, &u, &[&wb]);
            steps.push((p.clone(), g));
        }
        Ok(Stage {
            steps,
            upload: None,
        })
    }
}
