//! The plate chain on the GPU, below every plate pass (`pass::PlatePass`): compute
//! dispatches over the plate as a storage buffer of 3 f32 per pixel, ping-ponging between
//! two buffers in the plan's order; the result is read back for the host composite. Each
//! plate pass adds its own steps (pipelines, bind groups) and per-frame uploads through a
//! [`PlateBuilder`]; the chain's own buffers are declared once, by [`resources`], and
//! belong to the first plate pass of the plan.

use crate::runtime::gpu::{Alloc, Gpu, GpuError, Resource, read_buffer};
use ndarray::{Array2, Array3};

/// Bytes of a plate on the GPU: 3 f32 per pixel.
pub(crate) fn plate_bytes(width: u32, height: u32) -> u64 {
    width as u64 * height as u64 * 12
}

/// The chain's own buffers: the two ping-pong plates and the readback.
pub(crate) fn resources(width: u32, height: u32) -> Vec<Resource> {
    let pb = plate_bytes(width, height);
    ["plate A", "plate B", "plate readback"]
        .into_iter()
        .map(|l| Resource::buffer(l, pb))
        .collect()
}

/// What a plate pass uploads before each frame's dispatches (the plate it reads and its
/// depth are given).
pub(crate) type Upload = Box<
    dyn Fn(&wgpu::Queue, &Array3<f32>, Option<&Array2<f32>>) -> Result<(), GpuError> + Send + Sync,
>;

/// What a plate pass adds to the chain: its dispatches, in order, and its upload.
pub struct Stage {
    pub steps: Vec<(wgpu::ComputePipeline, wgpu::BindGroup)>,
    pub upload: Option<Upload>,
}

/// The layouts, pipelines, uniforms and bind groups a plate pass builds its steps from,
/// over the chain's ping-pong buffers.
pub struct PlateBuilder<'a> {
    pub device: &'a wgpu::Device,
    pub width: u32,
    pub height: u32,
    bufs: &'a [wgpu::Buffer; 2],
    /// Steps already in the chain (which buffer the next one reads).
    steps: usize,
}

impl PlateBuilder<'_> {
    /// A layout of params (uniform), source (read), destination (write) and, with
    /// `extra`, one more read-only storage buffer.
    pub fn layout(&self, extra: bool) -> wgpu::BindGroupLayout {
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
        let mut e = vec![
            entry(0, wgpu::BufferBindingType::Uniform),
            entry(1, ro),
            entry(2, rw),
        ];
        if extra {
            e.push(entry(3, ro));
        }
        self.device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("plate pass"),
                entries: &e,
            })
    }

    /// The compute pipeline of `entry_point` in `src`.
    pub fn pipeline(
        &self,
        src: &str,
        entry_point: &str,
        layout: &wgpu::BindGroupLayout,
    ) -> wgpu::ComputePipeline {
        let device = self.device;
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
    }

    /// The next step's bind group: `params`, the plate it reads, the plate it writes, then
    /// `extra` buffers. Each call is one step of the chain.
    pub fn step(
        &mut self,
        layout: &wgpu::BindGroupLayout,
        params: &wgpu::Buffer,
        extra: &[&wgpu::Buffer],
    ) -> wgpu::BindGroup {
        let (s, t) = (&self.bufs[self.steps % 2], &self.bufs[(self.steps + 1) % 2]);
        self.steps += 1;
        let bufs: Vec<&wgpu::Buffer> = [params, s, t]
            .into_iter()
            .chain(extra.iter().copied())
            .collect();
        let entries: Vec<wgpu::BindGroupEntry> = bufs
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("plate pass"),
            layout,
            entries: &entries,
        })
    }
}

/// Usage of a uniform parameter block.
pub(crate) const UNIFORM: wgpu::BufferUsages = wgpu::BufferUsages::UNIFORM;

/// Usage of a per-frame storage input (uploaded before the dispatches).
pub(crate) const STORAGE_IN: wgpu::BufferUsages =
    wgpu::BufferUsages::STORAGE.union(wgpu::BufferUsages::COPY_DST);

/// The plate chain: the ping-pong buffers, the readback, and every plate pass's steps and
/// uploads in the plan's order.
pub(crate) struct PlateChain {
    device: wgpu::Device,
    queue: wgpu::Queue,
    width: u32,
    height: u32,
    bufs: [wgpu::Buffer; 2],
    readback: wgpu::Buffer,
    steps: Vec<(wgpu::ComputePipeline, wgpu::BindGroup)>,
    uploads: Vec<Upload>,
}

impl PlateChain {
    /// The chain's buffers, allocated through the first plate pass's `alloc`.
    pub(crate) fn new(alloc: &mut Alloc, width: u32, height: u32) -> Result<PlateChain, GpuError> {
        let gpu: &Gpu = alloc.gpu();
        let pb = plate_bytes(width, height);
        let limit = gpu.device.limits().max_storage_buffer_binding_size;
        if pb > limit {
            return Err(GpuError::Limits(format!(
                "the plate passes need a {pb} B storage buffer, the adapter allows {limit}"
            )));
        }
        let storage = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC;
        let bufs = [
            alloc.buffer("plate A", storage)?,
            alloc.buffer("plate B", storage)?,
        ];
        let readback = alloc.buffer(
            "plate readback",
            wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        )?;
        Ok(PlateChain {
            device: gpu.device.clone(),
            queue: gpu.queue.clone(),
            width,
            height,
            bufs,
            readback,
            steps: Vec::new(),
            uploads: Vec::new(),
        })
    }

    /// Adds a plate pass: `build` makes its stage with a builder over this chain.
    pub(crate) fn add(
        &mut self,
        build: impl FnOnce(&mut PlateBuilder) -> Result<Stage, GpuError>,
    ) -> Result<(), GpuError> {
        let mut b = PlateBuilder {
            device: &self.device,
            width: self.width,
            height: self.height,
            bufs: &self.bufs,
            steps: self.steps.len(),
        };
        let stage = build(&mut b)?;
        self.steps.extend(stage.steps);
        self.uploads.extend(stage.upload);
        Ok(())
    }

    /// Runs the plate passes over `plate` (linear RGB `(h, w, 3)`); `depth` is needed with
    /// fog. The caller checks errors through the device's error sink.
    pub(crate) fn run(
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
        for up in &self.uploads {
            up(&self.queue, plate, depth)?;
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

/// Parameters of a plate step: the plate's size and two pass-specific words.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct Size4 {
    pub width: u32,
    pub height: u32,
    pub a: u32,
    pub b: u32,
}
