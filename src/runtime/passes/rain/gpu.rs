//! The rain pass on the GPU: one render pass of instanced quads (`shaders/rain.wgsl`) into
//! a transparent Rgba16Float rain layer, read back to the host.
//!
//! Resources: the atlas as an Rgba8Unorm texture in which every texel carries its bilinear
//! 2×2 neighbourhood, clamped to its cell ([`gather_atlas`]), read with one `textureLoad`
//! and bilinear arithmetic in the shader (the same as `sim::quad::sample_matte`); the
//! colour cube (the transfer table multiplied by the scene's environment, see
//! `runtime::lighting`), with a one-texel border per face holding the seam and corner
//! values of `TransferTable::lookup` (`TransferTable::bordered`, so the shader's lookup is
//! four plain taps), and the colour weights as storage buffers (f32 textures are not
//! filterable everywhere); the depth as R32Float read with `textureLoad`. The plate never
//! goes to the GPU: it enters in the host composite (`passes/composite.rs`, whose doc
//! shows why that equals C' = C + c·B per stroke).
//!
//! Where the stroke pass's time goes (docs/render.md measures it against a bare
//! instanced-quad pipeline, the `bench-bare` feature): the colour pass lights each drop
//! once and writes a buffer the stroke pass reads as a second per-instance vertex input;
//! everything per stroke (the matte's texel mapping, the cell's place in the atlas, the α
//! scale) is computed in the vertex stage, so the fragment stage does the in-quad test,
//! one texel fetch and the bilinear weights; the depth test is an override constant,
//! compiled in only for `depth_clip`; and each quad covers only the columns where its
//! matte can be non-zero (`sim::StrokeShape::support`), about a third less area than the
//! whole cell.
//!
//! A layer pass (splatters) draws with the same pipelines from its own [`StrokeSet`] (its
//! atlas, parameters and instances), first, in the same render pass.

use super::pipeline::{
    COLOUR_BYTES, INSTANCE_BYTES, RAIN_WGSL, bind_groups, color_pipeline, layouts, stroke_pipeline,
};
use crate::light::table::TransferTable;
use crate::pack::Atlas;
use crate::runtime::gpu::{
    Alloc, Gpu, GpuError, Resource, StrokeLabels, f16_to_f32, read_buffer, write_tex,
};
use crate::runtime::lighting::{Lighting, Prt};
use crate::runtime::sim::Quad;
use ndarray::Array2;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    size: [f32; 2],
    compensation: f32,
    bands: u32,
    table_res: u32,
    prt: u32,
    cell_w: u32,
    cell_h: u32,
    atlas_cols: u32,
    _pad: [u32; 3],
}

/// Bytes the renderer keeps on the GPU, per resource.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct GpuMemory {
    pub table_bytes: u64,
    pub weights_bytes: u64,
    pub atlas_bytes: u64,
    pub depth_bytes: u64,
    pub target_bytes: u64,
    pub instance_bytes: u64,
}

/// The rain's own stroke set.
pub const RAIN_LABELS: StrokeLabels = StrokeLabels {
    params: "params",
    atlas: "atlas",
    instances: "instances",
    colours: "drop colours",
};

/// The starting capacity of an instance buffer (quads).
pub const INSTANCE_START: u64 = 64;

/// Bytes of an atlas on the GPU: Rgba8Unorm, at least 1×1 ([`atlas_texture`]).
pub fn atlas_bytes(atlas: &Atlas) -> u64 {
    4 * atlas.width().max(1) as u64 * atlas.height().max(1) as u64
}

/// A stroke set's own resources, in the plan's order: its parameters, its atlas (of
/// `atlas_bytes`, [`atlas_bytes`]) and
/// (growing with the draw list) its instances and their colours.
pub fn stroke_set_resources(labels: StrokeLabels, atlas_bytes: u64) -> [Resource; 4] {
    [
        Resource::buffer(labels.params, std::mem::size_of::<Params>() as u64),
        Resource::texture(labels.atlas, atlas_bytes),
        Resource::growing(labels.instances, INSTANCE_START * INSTANCE_BYTES),
        Resource::growing(labels.colours, INSTANCE_START * COLOUR_BYTES),
    ]
}

/// One draw list on the GPU: the instances, the drop colours the colour pass writes for
/// them, and the bind groups of the colour pass and the stroke pass over them.
struct StrokeBuffers {
    instances: wgpu::Buffer,
    colors: wgpu::Buffer,
    render_group: wgpu::BindGroup,
    compute_group: wgpu::BindGroup,
}

/// An atlas with its parameters and its draw list: the rain's own, or a layer pass's.
pub struct StrokeSet {
    params: wgpu::Buffer,
    _atlas: wgpu::Texture,
    views: [wgpu::TextureView; 2],
    buffers: StrokeBuffers,
    labels: StrokeLabels,
    /// Quads uploaded for the next draw.
    count: u32,
}

impl StrokeSet {
    /// (label, current bytes) of its growing buffers.
    pub fn live(&self) -> [(&'static str, u64); 2] {
        [
            (self.labels.instances, self.buffers.instances.size()),
            (self.labels.colours, self.buffers.colors.size()),
        ]
    }
}

/// The atlas for the stroke pass: texel (x, y) of a cell holds, in R, G, B, A, the cell's
/// texels (x, y), (x + 1, y), (x, y + 1), (x + 1, y + 1), the neighbours clamped to the
/// cell as `sim::sample_matte` clamps them. The shader's bilinear sample then costs one
/// texel fetch instead of four: on lavapipe, where each fetch is software, that took the
/// stroke pass at 80k strokes from 2.2× to about 1.7× the bare quads' time (benches/
/// render.rs), for 4× the atlas's 64 KiB. The values are the atlas's own bytes, so the
/// result is unchanged.
pub fn gather_atlas(atlas: &Atlas) -> Vec<u8> {
    let (w, h) = (atlas.width() as usize, atlas.height() as usize);
    let (cw, ch) = (atlas.cell_width as usize, atlas.cell_height as usize);
    let mut out = vec![0u8; w * h * 4];
    if cw == 0 || ch == 0 {
        return out;
    }
    for y in 0..h {
        let y1 = if y % ch + 1 < ch { y + 1 } else { y };
        for x in 0..w {
            let x1 = if x % cw + 1 < cw { x + 1 } else { x };
            let px = |xx: usize, yy: usize| atlas.pixels[yy * w + xx];
            out[4 * (y * w + x)..4 * (y * w + x) + 4].copy_from_slice(&[
                px(x, y),
                px(x1, y),
                px(x, y1),
                px(x1, y1),
            ]);
        }
    }
    out
}

/// An atlas on the GPU: Rgba8Unorm, each texel its gathered neighbourhood
/// ([`gather_atlas`]); a 1×1 placeholder for an empty atlas.
fn atlas_texture(alloc: &mut Alloc, label: &str, atlas: &Atlas) -> Result<wgpu::Texture, GpuError> {
    let tex = alloc.texture(
        label,
        [atlas.width().max(1), atlas.height().max(1)],
        wgpu::TextureFormat::Rgba8Unorm,
        wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
    )?;
    if atlas.width() > 0 && atlas.height() > 0 {
        // Rows need no padding for write_texture (only buffer copies do).
        write_tex(&alloc.gpu().queue, &tex, &gather_atlas(atlas), 4);
    }
    Ok(tex)
}

/// What every stroke set binds besides its own buffers, and the device to build them on:
/// the layouts, the colour cube and weights, the depth, and the parameters a set starts
/// from (its own atlas's cells replace those of the rain's).
pub struct StrokeKit {
    device: wgpu::Device,
    queue: wgpu::Queue,
    render_layout: wgpu::BindGroupLayout,
    compute_layout: wgpu::BindGroupLayout,
    table_buf: wgpu::Buffer,
    weights_buf: wgpu::Buffer,
    depth_tex: wgpu::Texture,
    params: Params,
}

impl StrokeKit {
    /// A stroke set for `atlas`, its resources (labelled `labels`) allocated through
    /// `alloc`.
    pub fn stroke_set(
        &self,
        alloc: &mut Alloc,
        labels: StrokeLabels,
        atlas: &Atlas,
    ) -> Result<StrokeSet, GpuError> {
        let params = Params {
            cell_w: atlas.cell_width,
            cell_h: atlas.cell_height,
            atlas_cols: atlas.columns.max(1),
            ..self.params
        };
        let params_buf = alloc.buffer_init(
            labels.params,
            wgpu::BufferUsages::UNIFORM,
            bytemuck::bytes_of(&params),
        )?;
        let atlas_tex = atlas_texture(alloc, labels.atlas, atlas)?;
        let views = [
            atlas_tex.create_view(&Default::default()),
            self.depth_tex.create_view(&Default::default()),
        ];
        let instances = alloc.buffer(
            labels.instances,
            wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        )?;
        let colors = alloc.buffer(
            labels.colours,
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::VERTEX,
        )?;
        let buffers = self.buffers(&params_buf, &views, instances, colors);
        Ok(StrokeSet {
            params: params_buf,
            _atlas: atlas_tex,
            views,
            buffers,
            labels,
            count: 0,
        })
    }

    fn buffers(
        &self,
        params: &wgpu::Buffer,
        views: &[wgpu::TextureView; 2],
        instances: wgpu::Buffer,
        colors: wgpu::Buffer,
    ) -> StrokeBuffers {
        let (render_group, compute_group) = bind_groups(
            &self.device,
            &self.render_layout,
            &self.compute_layout,
            [
                params,
                &self.table_buf,
                &self.weights_buf,
                &instances,
                &colors,
            ],
            views,
        );
        StrokeBuffers {
            instances,
            colors,
            render_group,
            compute_group,
        }
    }

    /// Uploads `quads` into `set`, first growing its buffers (to the next power of two
    /// quads) when they do not fit.
    pub fn upload(&self, set: &mut StrokeSet, quads: &[Quad]) {
        if std::mem::size_of_val(quads) as u64 > set.buffers.instances.size() {
            let n = quads.len().next_power_of_two() as u64;
            let buffer = |label: &str, size: u64, usage: wgpu::BufferUsages| {
                self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size,
                    usage,
                    mapped_at_creation: false,
                })
            };
            let instances = buffer(
                set.labels.instances,
                n * INSTANCE_BYTES,
                wgpu::BufferUsages::VERTEX
                    | wgpu::BufferUsages::STORAGE
                    | wgpu::BufferUsages::COPY_DST,
            );
            let colors = buffer(
                set.labels.colours,
                n * COLOUR_BYTES,
                wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::VERTEX,
            );
            set.buffers = self.buffers(&set.params, &set.views, instances, colors);
        }
        if !quads.is_empty() {
            self.queue
                .write_buffer(&set.buffers.instances, 0, bytemuck::cast_slice(quads));
        }
        set.count = quads.len() as u32;
    }
}

/// The rain pass's GPU side: the colour and stroke pipelines, the rain layer and its
/// readback, the kit every stroke set binds, and the rain's own stroke set.
pub struct RainGpu {
    kit: StrokeKit,
    pipeline: wgpu::RenderPipeline,
    #[cfg(feature = "bench-bare")]
    bare_pipeline: wgpu::RenderPipeline,
    color_pipeline: wgpu::ComputePipeline,
    target: wgpu::Texture,
    target_view: wgpu::TextureView,
    readback: wgpu::Buffer,
    width: u32,
    height: u32,
    has_depth: bool,
    padded_row: u32,
    memory: GpuMemory,
    strokes: StrokeSet,
}

/// What the rain pass's GPU side is built from.
pub struct RainInputs<'a> {
    pub width: u32,
    pub height: u32,
    pub atlas: &'a Atlas,
    pub lighting: &'a Lighting,
    pub compensation: f32,
    /// The stroke pass clips against a plate depth (`depth_clip`).
    pub has_depth: bool,
}

impl RainGpu {
    /// Uploads the atlas and the lighting (the colour cube for [`Prt::Table`], the
    /// weights for [`Prt::ClosedForm`]) and builds the pipelines, all through `alloc`.
    pub fn new(alloc: &mut Alloc, inputs: &RainInputs) -> Result<RainGpu, GpuError> {
        let gpu: &Gpu = alloc.gpu();
        let device = gpu.device.clone();
        let RainInputs {
            width,
            height,
            atlas,
            lighting,
            compensation,
            has_depth,
        } = *inputs;
        let limits = device.limits();
        // With a one-texel border per face, so the shader's lookup has no branches; the
        // closed form reads no table (a 16-byte zero buffer keeps the binding valid).
        let table_data = lighting
            .color_table
            .as_ref()
            .map(TransferTable::bordered)
            .unwrap_or_default();
        let table_bytes = (table_data.len().max(4) * 4) as u64;
        Gpu::need(
            "the colour cube's storage buffer",
            limits.max_storage_buffer_binding_size,
            table_bytes,
        )?;
        Gpu::need(
            "the frame width",
            limits.max_texture_dimension_2d as u64,
            width.max(height).max(atlas.width()).max(atlas.height()) as u64,
        )?;
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("rain.wgsl"),
            source: wgpu::ShaderSource::Wgsl(RAIN_WGSL.into()),
        });
        let (render_layout, compute_layout) = layouts(&device);
        let params = Params {
            size: [width as f32, height as f32],
            compensation,
            bands: lighting.bands,
            table_res: lighting.color_table.as_ref().map_or(1, |t| t.resolution),
            prt: match lighting.prt {
                Prt::Table => 0,
                Prt::ClosedForm => 1,
            },
            cell_w: atlas.cell_width,
            cell_h: atlas.cell_height,
            atlas_cols: atlas.columns.max(1),
            _pad: [0; 3],
        };
        let table_data: &[f32] = if table_data.is_empty() {
            &[0.0; 4]
        } else {
            &table_data
        };
        let storage = wgpu::BufferUsages::STORAGE;
        let table_buf =
            alloc.buffer_init("colour cube", storage, bytemuck::cast_slice(table_data))?;
        let mut w4: Vec<[f32; 4]> = lighting
            .weights
            .iter()
            .map(|w| [w[0], w[1], w[2], 0.0])
            .collect();
        if w4.is_empty() {
            w4.push([0.0; 4]);
        }
        let weights_buf =
            alloc.buffer_init("colour weights", storage, bytemuck::cast_slice(&w4))?;
        let copy_dst = wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST;
        let (dw, dh) = if has_depth { (width, height) } else { (1, 1) };
        let depth_tex =
            alloc.texture("depth", [dw, dh], wgpu::TextureFormat::R32Float, copy_dst)?;
        let target = alloc.texture(
            "rain layer",
            [width, height],
            wgpu::TextureFormat::Rgba16Float,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        )?;
        let target_view = target.create_view(&Default::default());
        let color_pipeline = alloc.pipeline("rain.wgsl:cs_colors", || {
            color_pipeline(&device, &compute_layout, &shader)
        })?;
        // The depth test is compiled in only when the scene uses depth (an override
        // constant), so a scene without it pays nothing for it per fragment.
        let constants = [("HAS_DEPTH", if has_depth { 1.0 } else { 0.0 })];
        let pipeline = alloc.pipeline("rain.wgsl:vs_main/fs_main", || {
            stroke_pipeline(
                &device,
                &render_layout,
                &shader,
                ["vs_main", "fs_main"],
                &constants,
                true,
            )
        })?;
        #[cfg(feature = "bench-bare")]
        let bare_pipeline = alloc.pipeline(super::bare::LABEL, || {
            super::bare::pipeline(&device, &render_layout)
        })?;
        let padded_row = (width * 8).div_ceil(256) * 256;
        let readback = alloc.buffer(
            "readback",
            wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        )?;
        let kit = StrokeKit {
            device,
            queue: gpu.queue.clone(),
            render_layout,
            compute_layout,
            table_buf,
            weights_buf,
            depth_tex,
            params,
        };
        let strokes = kit.stroke_set(alloc, RAIN_LABELS, atlas)?;
        let memory = GpuMemory {
            table_bytes: table_data.len() as u64 * 4,
            weights_bytes: w4.len() as u64 * 16,
            atlas_bytes: 4 * atlas.pixels.len() as u64,
            depth_bytes: dw as u64 * dh as u64 * 4,
            target_bytes: width as u64 * height as u64 * 8,
            instance_bytes: strokes.buffers.instances.size() + strokes.buffers.colors.size(),
        };
        Ok(RainGpu {
            kit,
            pipeline,
            #[cfg(feature = "bench-bare")]
            bare_pipeline,
            color_pipeline,
            target,
            target_view,
            readback,
            width,
            height,
            has_depth,
            padded_row,
            memory,
            strokes,
        })
    }

    /// What every layer pass's stroke set is built from.
    pub fn kit(&self) -> &StrokeKit {
        &self.kit
    }

    pub fn memory(&self) -> GpuMemory {
        self.memory
    }

    /// The rain's own stroke set.
    pub fn strokes(&self) -> &StrokeSet {
        &self.strokes
    }

    /// Uploads the plate's depth (metres, `f32::MAX` where there is no surface) for the
    /// next draw; ignored when the pass was made without depth.
    pub fn set_depth(&mut self, depth: Option<&Array2<f32>>) -> Result<(), GpuError> {
        if let Some(d) = depth
            && d.dim() != (self.height as usize, self.width as usize)
        {
            return Err(GpuError::Validation(format!(
                "a {}×{} depth given to a {}×{} renderer",
                d.dim().1,
                d.dim().0,
                self.width,
                self.height
            )));
        }
        if self.has_depth
            && let Some(d) = depth
        {
            let v: Vec<f32> = d.iter().copied().collect();
            write_tex(
                &self.kit.queue,
                &self.kit.depth_tex,
                bytemuck::cast_slice(&v),
                4,
            );
        }
        Ok(())
    }

    /// Draws each layer's quads (uploaded into its set, far to near), then the rain's
    /// `quads` over them, into the rain layer, and submits. No readback; the caller waits
    /// for the device and checks its errors.
    pub fn draw(&mut self, layers: &mut [(&mut StrokeSet, &[Quad])], quads: &[Quad]) {
        for (set, q) in layers.iter_mut() {
            self.kit.upload(set, q);
        }
        self.kit.upload(&mut self.strokes, quads);
        self.memory.instance_bytes =
            self.strokes.buffers.instances.size() + self.strokes.buffers.colors.size();
        let mut enc = self
            .kit
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("rain"),
            });
        // The rain's colours, then each layer's (their order does not matter: they write
        // different buffers).
        for set in std::iter::once(&self.strokes).chain(layers.iter().map(|(s, _)| &**s)) {
            if set.count == 0 {
                continue;
            }
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("drop colours"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.color_pipeline);
            pass.set_bind_group(0, &set.buffers.compute_group, &[]);
            pass.dispatch_workgroups(set.count.div_ceil(64), 1, 1);
        }
        {
            let mut pass = self.begin(&mut enc);
            for set in layers.iter().map(|(s, _)| &**s).chain([&self.strokes]) {
                if set.count == 0 {
                    continue;
                }
                pass.set_pipeline(&self.pipeline);
                pass.set_bind_group(0, &set.buffers.render_group, &[]);
                pass.set_vertex_buffer(0, set.buffers.instances.slice(..));
                pass.set_vertex_buffer(1, set.buffers.colors.slice(..));
                pass.draw(0..4, 0..set.count);
            }
        }
        self.kit.queue.submit([enc.finish()]);
    }

    /// The benchmark's baseline: the same quads through a constant-colour pipeline (no
    /// colour pass, no texture or table reads), into the same layer, submitted.
    #[cfg(feature = "bench-bare")]
    pub fn draw_bare(&mut self, quads: &[Quad]) {
        self.kit.upload(&mut self.strokes, quads);
        let mut enc = self
            .kit
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("rain"),
            });
        {
            let mut pass = self.begin(&mut enc);
            if !quads.is_empty() {
                pass.set_pipeline(&self.bare_pipeline);
                pass.set_bind_group(0, &self.strokes.buffers.render_group, &[]);
                pass.set_vertex_buffer(0, self.strokes.buffers.instances.slice(..));
                pass.draw(0..4, 0..quads.len() as u32);
            }
        }
        self.kit.queue.submit([enc.finish()]);
    }

    /// The render pass over the rain layer, cleared to transparent.
    fn begin<'e>(&self, enc: &'e mut wgpu::CommandEncoder) -> wgpu::RenderPass<'e> {
        enc.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("rain"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &self.target_view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: None,
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        })
    }

    /// Copies the rain layer back: premultiplied RGBA per pixel, row-major.
    pub fn read_layer(&mut self) -> Result<Vec<[f32; 4]>, GpuError> {
        let mut enc = self
            .kit
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("readback"),
            });
        enc.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &self.target,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &self.readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(self.padded_row),
                    rows_per_image: Some(self.height),
                },
            },
            self.target.size(),
        );
        self.kit.queue.submit([enc.finish()]);
        let (w, h) = (self.width as usize, self.height as usize);
        let mut out = vec![[0.0f32; 4]; w * h];
        read_buffer(&self.kit.device, &self.readback, |bytes| {
            for y in 0..h {
                let row = &bytes[y * self.padded_row as usize..][..w * 8];
                for x in 0..w {
                    let px = &row[x * 8..x * 8 + 8];
                    for j in 0..4 {
                        out[y * w + x][j] =
                            f16_to_f32(u16::from_le_bytes([px[2 * j], px[2 * j + 1]]));
                    }
                }
            }
        })?;
        Ok(out)
    }
}
