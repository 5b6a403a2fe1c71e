//! The plate passes on the GPU (`shaders/darken.wgsl`, `blur.wgsl`, `fog.wgsl`): compute
//! dispatches over the plate as a storage buffer of 3 f32 per pixel, ping-ponging between
//! two buffers, in the plan's order; the result is read back for the host composite.
//! Built only when the scene has a plate pass; each pipeline only when its effect is
//! there. Every allocation is recorded (label, bytes), so tests can hold the GPU to the
//! plan.

use super::{Effects, PassId, Resource, ResourceKind, plate_bytes};
use crate::runtime::gpu::{GpuError, read_buffer};
use ndarray::{Array2, Array3};

pub struct PlateGpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    width: u32,
    height: u32,
    bufs: [wgpu::Buffer; 2],
    readback: wgpu::Buffer,
    fog_depth: Option<wgpu::Buffer>,
    /// The histogram transfer's table and the target it is built for.
    darken_lut: Option<(wgpu::Buffer, std::sync::Arc<super::darken::HistogramTarget>)>,
    steps: Vec<(wgpu::ComputePipeline, wgpu::BindGroup)>,
    allocations: Vec<(PassId, Resource)>,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Size4 {
    width: u32,
    height: u32,
    a: u32,
    b: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct FogParams {
    width: u32,
    height: u32,
    density: f32,
    pad: u32,
    color: [f32; 4],
}

impl PlateGpu {
    /// The plate chain of `effects`, or `None` when no pass touches the plate.
    pub fn new(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        width: u32,
        height: u32,
        effects: &Effects,
    ) -> Result<Option<PlateGpu>, GpuError> {
        if !effects.touches_plate() {
            return Ok(None);
        }
        use wgpu::util::DeviceExt;
        let pb = plate_bytes(width, height);
        let limit = device.limits().max_storage_buffer_binding_size;
        if pb > limit {
            return Err(GpuError::Limits(format!(
                "the plate passes need a {pb} B storage buffer, the adapter allows {limit}"
            )));
        }
        let mut allocations = Vec::new();
        let first = if effects.darken.is_some() {
            PassId::Darken
        } else if effects.blur.is_some() {
            PassId::Blur
        } else {
            PassId::Fog
        };
        let mut record = |pass: PassId, kind: ResourceKind, label: &str, bytes: u64| {
            allocations.push((pass, Resource::new(kind, label, bytes)));
        };
        let storage = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC;
        let plate_buf = |label: &str| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: pb,
                usage: storage,
                mapped_at_creation: false,
            })
        };
        let bufs = [plate_buf("plate A"), plate_buf("plate B")];
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("plate readback"),
            size: pb,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        for (b, l) in [
            (&bufs[0], "plate A"),
            (&bufs[1], "plate B"),
            (&readback, "plate readback"),
        ] {
            record(first, ResourceKind::Buffer, l, b.size());
        }

        use wgpu::ShaderStages as S;
        let entry = |binding: u32, ty: wgpu::BufferBindingType| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: S::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let ro = wgpu::BufferBindingType::Storage { read_only: true };
        let rw = wgpu::BufferBindingType::Storage { read_only: false };
        let layout = |extra: bool| {
            let mut e = vec![
                entry(0, wgpu::BufferBindingType::Uniform),
                entry(1, ro),
                entry(2, rw),
            ];
            if extra {
                e.push(entry(3, ro));
            }
            device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("plate pass"),
                entries: &e,
            })
        };
        let pipeline = |src: &str, entry_point: &str, layout: &wgpu::BindGroupLayout| {
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(entry_point),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            });
            let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(entry_point),
                bind_group_layouts: &[Some(layout)],
                immediate_size: 0,
            });
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry_point),
                layout: Some(&pl),
                module: &module,
                entry_point: Some(entry_point),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let uniform = |label: &str, bytes: &[u8]| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: bytes,
                usage: wgpu::BufferUsages::UNIFORM,
            })
        };
        let group = |layout: &wgpu::BindGroupLayout, bufs4: &[&wgpu::Buffer]| {
            let entries: Vec<wgpu::BindGroupEntry> = bufs4
                .iter()
                .enumerate()
                .map(|(i, b)| wgpu::BindGroupEntry {
                    binding: i as u32,
                    resource: b.as_entire_binding(),
                })
                .collect();
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("plate pass"),
                layout,
                entries: &entries,
            })
        };
        let mut steps = Vec::new();
        let mut darken_lut = None;
        let src_dst = |n: usize| (&bufs[n % 2], &bufs[(n + 1) % 2]);
        if let Some(d) = &effects.darken {
            let l = layout(d.target.is_some());
            let entry = if d.target.is_some() {
                "cs_match"
            } else {
                "cs_darken"
            };
            let p = pipeline(super::darken::WGSL, entry, &l);
            record(
                PassId::Darken,
                ResourceKind::Pipeline,
                &format!("darken.wgsl:{entry}"),
                0,
            );
            let params = Size4 {
                width,
                height,
                a: d.amount.to_bits(),
                b: d.factor.to_bits(),
            };
            let u = uniform("darken params", bytemuck::bytes_of(&params));
            record(
                PassId::Darken,
                ResourceKind::Buffer,
                "darken params",
                u.size(),
            );
            let (s, t) = src_dst(steps.len());
            let g = match &d.target {
                None => group(&l, &[&u, s, t]),
                Some(target) => {
                    let lb = device.create_buffer(&wgpu::BufferDescriptor {
                        label: Some("darken lut"),
                        size: super::darken_lut_bytes(width, height),
                        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                        mapped_at_creation: false,
                    });
                    record(
                        PassId::Darken,
                        ResourceKind::Buffer,
                        "darken lut",
                        lb.size(),
                    );
                    let g = group(&l, &[&u, s, t, &lb]);
                    darken_lut = Some((lb, target.clone()));
                    g
                }
            };
            steps.push((p, g));
        }
        if let Some(b) = &effects.blur {
            let l = layout(true);
            let p = pipeline(super::blur::WGSL, "cs_blur", &l);
            record(PassId::Blur, ResourceKind::Pipeline, "blur.wgsl:cs_blur", 0);
            let wb = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("blur weights"),
                contents: bytemuck::cast_slice(&b.weights),
                usage: wgpu::BufferUsages::STORAGE,
            });
            record(
                PassId::Blur,
                ResourceKind::Buffer,
                "blur weights",
                wb.size(),
            );
            for (horizontal, label) in [(1u32, "blur params x"), (0, "blur params y")] {
                let params = Size4 {
                    width,
                    height,
                    a: b.radius() as u32,
                    b: horizontal,
                };
                let u = uniform(label, bytemuck::bytes_of(&params));
                record(PassId::Blur, ResourceKind::Buffer, label, u.size());
                let (s, t) = src_dst(steps.len());
                let g = group(&l, &[&u, s, t, &wb]);
                steps.push((p.clone(), g));
            }
        }
        let mut fog_depth = None;
        if let Some(f) = &effects.fog {
            let l = layout(true);
            let p = pipeline(super::fog::WGSL, "cs_fog", &l);
            record(PassId::Fog, ResourceKind::Pipeline, "fog.wgsl:cs_fog", 0);
            let params = FogParams {
                width,
                height,
                density: f.density,
                pad: 0,
                color: [f.color[0], f.color[1], f.color[2], 0.0],
            };
            let u = uniform("fog params", bytemuck::bytes_of(&params));
            record(PassId::Fog, ResourceKind::Buffer, "fog params", u.size());
            let db = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("fog depth"),
                size: width as u64 * height as u64 * 4,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            record(PassId::Fog, ResourceKind::Buffer, "fog depth", db.size());
            let (s, t) = src_dst(steps.len());
            let g = group(&l, &[&u, s, t, &db]);
            steps.push((p, g));
            fog_depth = Some(db);
        }
        Ok(Some(PlateGpu {
            device: device.clone(),
            queue: queue.clone(),
            width,
            height,
            bufs,
            readback,
            fog_depth,
            darken_lut,
            steps,
            allocations,
        }))
    }

    /// What this chain allocated, per pass.
    pub fn allocations(&self) -> &[(PassId, Resource)] {
        &self.allocations
    }

    /// Runs the plate passes over `plate` (linear RGB `(h, w, 3)`); `depth` is needed with
    /// fog. The caller checks errors through the device's error sink.
    pub fn run(
        &mut self,
        plate: &Array3<f32>,
        depth: Option<&Array2<f32>>,
    ) -> Result<Array3<f32>, GpuError> {
        let (h, w) = (self.height as usize, self.width as usize);
        if plate.dim() != (h, w, 3) {
            return Err(GpuError::Validation(format!(
                "a {:?} plate given to a {w}×{h} plate chain",
                plate.dim()
            )));
        }
        let flat = plate.as_standard_layout();
        self.queue.write_buffer(
            &self.bufs[0],
            0,
            bytemuck::cast_slice(flat.as_slice().expect("standard layout")),
        );
        if let Some((lb, target)) = &self.darken_lut {
            // Darken runs first, so the table is built from the plate the pass reads.
            let lut = target.lut(plate);
            let cap = (self.width * self.height) as usize;
            let mut table = vec![0.0f32; 4 + 6 * cap];
            for j in 0..3 {
                table[j] = lut.from[j].len() as f32;
                let from = 4 + 2 * j * cap;
                table[from..from + lut.from[j].len()].copy_from_slice(&lut.from[j]);
                table[from + cap..from + cap + lut.to[j].len()].copy_from_slice(&lut.to[j]);
            }
            self.queue.write_buffer(lb, 0, bytemuck::cast_slice(&table));
        }
        if let Some(db) = &self.fog_depth {
            let d = depth.ok_or_else(|| {
                GpuError::Validation("effects.fog needs the plate's depth".into())
            })?;
            let d = d.as_standard_layout();
            self.queue
                .write_buffer(db, 0, bytemuck::cast_slice(d.as_slice().expect("std")));
        }
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("plate passes"),
            });
        for (p, g) in &self.steps {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("plate pass"),
                timestamp_writes: None,
            });
            pass.set_pipeline(p);
            pass.set_bind_group(0, g, &[]);
            pass.dispatch_workgroups(self.width.div_ceil(8), self.height.div_ceil(8), 1);
        }
        let last = &self.bufs[self.steps.len() % 2];
        enc.copy_buffer_to_buffer(last, 0, &self.readback, 0, last.size());
        self.queue.submit([enc.finish()]);
        let v: Vec<f32> = read_buffer(&self.device, &self.readback, |data| {
            bytemuck::cast_slice(data).to_vec()
        })?;
        Ok(Array3::from_shape_vec((h, w, 3), v).expect("plate size"))
    }
}
