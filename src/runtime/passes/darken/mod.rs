//! `[effects.darken]`: Starik–Werman scene colour (docs/math.md §6), a plate pass. The table
//! is `table.rs`, the CPU twin `twin.rs`, the GPU step below (`shaders/darken.wgsl`:
//! `cs_darken` towards the luminance, or `cs_match` for the histogram transfer towards a
//! reference image, whose table is built on the host from each frame's plate).

pub(crate) mod table;
pub(crate) mod twin;

pub use table::DarkenSpec;
pub use twin::{Darken, HistogramTarget, Lut};

use crate::runtime::error::RuntimeError;
use crate::runtime::gpu::{Alloc, GpuError, Resource};
use crate::runtime::pass::{Context, Effect, Pass, PlatePass};
use crate::runtime::plate_chain::{PlateBuilder, STORAGE_IN, Size4, Stage, UNIFORM};
use ndarray::{Array2, Array3};
use std::path::PathBuf;
use std::sync::Arc;

/// The WGSL of the pass.
pub const WGSL: &str = include_str!("../../../../shaders/darken.wgsl");

/// Bytes of the histogram-transfer table on the GPU (`shaders/darken.wgsl` cs_match): a
/// 4-float header, then per channel up to one `from` and one `to` value per pixel.
pub fn darken_lut_bytes(width: u32, height: u32) -> u64 {
    (4 + 6 * width as u64 * height as u64) * 4
}

/// The pass: its twin, and the reference image whose histogram it matches (read by
/// [`Pass::load`] into the twin's target).
pub struct DarkenPass {
    pub twin: Darken,
    reference: Option<PathBuf>,
    width: u32,
    height: u32,
}

impl Effect for DarkenSpec {
    fn declare(&self, ctx: &Context) -> Result<Box<dyn Pass>, RuntimeError> {
        Ok(Box::new(DarkenPass {
            twin: Darken::from_spec(self, None),
            reference: self.reference.clone(),
            width: ctx.width,
            height: ctx.height,
        }))
    }
}

impl DarkenPass {
    fn entry(&self) -> &'static str {
        if self.reference.is_some() {
            "cs_match"
        } else {
            "cs_darken"
        }
    }
}

impl Pass for DarkenPass {
    fn detail(&self) -> String {
        let towards = match &self.reference {
            Some(p) => format!("histogram of {}", p.display()),
            None => "luminance".into(),
        };
        format!(
            "amount {} towards the {towards}, factor {}",
            self.twin.amount, self.twin.factor
        )
    }

    fn resources(&self) -> Vec<Resource> {
        let mut v = vec![
            Resource::pipeline(format!("darken.wgsl:{}", self.entry())),
            Resource::buffer("darken params", std::mem::size_of::<Size4>() as u64),
        ];
        if self.reference.is_some() {
            v.push(Resource::buffer(
                "darken lut",
                darken_lut_bytes(self.width, self.height),
            ));
        }
        v
    }

    fn load(&mut self, _: &Context) -> Result<(), RuntimeError> {
        if let Some(path) = &self.reference {
            let img = crate::imageio::read_rgb(
                path,
                crate::imageio::Encoding::Linear,
                crate::imageio::DecodeLimits::default(),
            )
            .map_err(|e| RuntimeError::Input {
                path: path.clone(),
                message: format!("effects.darken.reference: {e}"),
            })?;
            self.twin.target = Some(Arc::new(HistogramTarget::new(&img)));
        }
        Ok(())
    }

    fn plate(&self) -> Option<&dyn PlatePass> {
        Some(self)
    }
}

impl PlatePass for DarkenPass {
    fn apply(&self, plate: &mut Array3<f32>, _: Option<&Array2<f32>>) -> Result<(), RuntimeError> {
        self.twin.apply(plate);
        Ok(())
    }

    fn gpu(&self, b: &mut PlateBuilder, alloc: &mut Alloc) -> Result<Stage, GpuError> {
        let d = &self.twin;
        let l = b.layout(d.target.is_some());
        let entry = self.entry();
        let p = alloc.pipeline(&format!("darken.wgsl:{entry}"), || {
            b.pipeline(WGSL, entry, &l)
        })?;
        let params = Size4 {
            width: b.width,
            height: b.height,
            a: d.amount.to_bits(),
            b: d.factor.to_bits(),
        };
        let u = alloc.buffer_init("darken params", UNIFORM, bytemuck::bytes_of(&params))?;
        let Some(target) = d.target.clone() else {
            let g = b.step(&l, &u, &[]);
            return Ok(Stage {
                steps: vec![(p, g)],
                upload: None,
            });
        };
        let lb = alloc.buffer("darken lut", STORAGE_IN)?;
        let g = b.step(&l, &u, &[&lb]);
        let cap = (b.width * b.height) as usize;
        // Darken runs first, so the table is built from the plate the pass reads.
        let upload = move |queue: &wgpu::Queue, plate: &Array3<f32>, _: Option<&Array2<f32>>| {
            let lut = target.lut(plate);
            let mut table = vec![0.0f32; 4 + 6 * cap];
            for j in 0..3 {
                table[j] = lut.from[j].len() as f32;
                let from = 4 + 2 * j * cap;
                table[from..from + lut.from[j].len()].copy_from_slice(&lut.from[j]);
                table[from + cap..from + cap + lut.to[j].len()].copy_from_slice(&lut.to[j]);
            }
            queue.write_buffer(&lb, 0, bytemuck::cast_slice(&table));
            Ok(())
        };
        Ok(Stage {
            steps: vec![(p, g)],
            upload: Some(Box::new(upload)),
        })
    }
}
