//! `[effects.fog]`: homogeneous rain fog (docs/math.md §6), a plate pass that also veils the
//! strokes. The table is `table.rs`, the CPU twin `twin.rs` (over the plate and on the
//! quads), the GPU step below (`shaders/fog.wgsl`); the veil rides on the rain pass.

pub(crate) mod table;
pub(crate) mod twin;

pub use table::FogSpec;
pub use twin::{Fog, NO_SURFACE, Y00};

use crate::runtime::error::RuntimeError;
use crate::runtime::gpu::{Alloc, GpuError, Resource};
use crate::runtime::pass::{Context, Effect, Pass, PlatePass, RainRider};
use crate::runtime::plate_chain::{PlateBuilder, STORAGE_IN, Stage, UNIFORM};
use crate::runtime::sim::Quad;
use ndarray::{Array2, Array3};

/// The WGSL of the pass.
pub const WGSL: &str = include_str!("../../../../shaders/fog.wgsl");

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct FogParams {
    width: u32,
    height: u32,
    density: f32,
    pad: u32,
    color: [f32; 4],
}

/// The pass: its twin, over a plate of `width` × `height`.
pub struct FogPass {
    pub twin: Fog,
    width: u32,
    height: u32,
}

impl Effect for FogSpec {
    fn declare(&self, ctx: &Context) -> Result<Box<dyn Pass>, RuntimeError> {
        Ok(Box::new(FogPass {
            twin: Fog::from_spec(self, ctx.env_sh),
            width: ctx.width,
            height: ctx.height,
        }))
    }
}

impl Pass for FogPass {
    fn detail(&self) -> String {
        let f = &self.twin;
        format!(
            "density {} /m, colour [{:.4}, {:.4}, {:.4}]",
            f.density, f.color[0], f.color[1], f.color[2]
        )
    }

    fn resources(&self) -> Vec<Resource> {
        vec![
            Resource::pipeline("fog.wgsl:cs_fog"),
            Resource::buffer("fog params", std::mem::size_of::<FogParams>() as u64),
            Resource::buffer("fog depth", self.width as u64 * self.height as u64 * 4),
        ]
    }

    fn plate(&self) -> Option<&dyn PlatePass> {
        Some(self)
    }

    fn rider(&self) -> Option<&dyn RainRider> {
        Some(self)
    }
}

impl RainRider for FogPass {
    fn name(&self) -> &'static str {
        "fog (α × exp(−ε z))"
    }

    fn veil(&self, quads: &mut [Quad]) {
        self.twin.veil(quads);
    }
}

/// The error of a fogged frame without its depth.
fn no_depth() -> String {
    "effects.fog needs the plate's depth, and none was given".into()
}

impl PlatePass for FogPass {
    fn apply(
        &self,
        plate: &mut Array3<f32>,
        depth: Option<&Array2<f32>>,
    ) -> Result<(), RuntimeError> {
        let depth = depth.ok_or_else(|| RuntimeError::Frame {
            index: 0,
            message: no_depth(),
        })?;
        self.twin.apply(plate, depth);
        Ok(())
    }

    fn reads_depth(&self) -> bool {
        true
    }

    fn gpu(&self, b: &mut PlateBuilder, alloc: &mut Alloc) -> Result<Stage, GpuError> {
        let f = &self.twin;
        let l = b.layout(true);
        let p = alloc.pipeline("fog.wgsl:cs_fog", || b.pipeline(WGSL, "cs_fog", &l))?;
        let params = FogParams {
            width: b.width,
            height: b.height,
            density: f.density,
            pad: 0,
            color: [f.color[0], f.color[1], f.color[2], 0.0],
        };
        let u = alloc.buffer_init("fog params", UNIFORM, bytemuck::bytes_of(&params))?;
        let db = alloc.buffer("fog depth", STORAGE_IN)?;
        let g = b.step(&l, &u, &[&db]);
        let upload = move |queue: &wgpu::Queue, _: &Array3<f32>, depth: Option<&Array2<f32>>| {
            let d = depth.ok_or_else(|| {
                GpuError::Validation("effects.fog needs the plate's depth".into())
            })?;
            let d = d.as_standard_layout();
            queue.write_buffer(&db, 0, bytemuck::cast_slice(d.as_slice().expect("std")));
            Ok(())
        };
        Ok(Stage {
            steps: vec![(p, g)],
            upload: Some(Box::new(upload)),
        })
    }
}
