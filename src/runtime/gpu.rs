//! The wgpu renderer: headless, one render pass of instanced quads (`shaders/rain.wgsl`)
//! into a transparent Rgba16Float rain layer, read back to the host.
//!
//! Resources (all plain, nothing filtered, so any Vulkan/Metal/DX12 driver and lavapipe
//! behave alike): the atlas as an Rgba8Unorm texture in which every texel carries its
//! bilinear 2×2 neighbourhood, clamped to its cell ([`gather_atlas`]), read with one
//! `textureLoad` and bilinear arithmetic in the shader (the same as `cpu::sample_matte`);
//! the colour cube (the transfer table multiplied by the scene's environment, see
//! `cpu::Lighting`), with a one-texel border per face holding the seam and corner values
//! of `TransferTable::lookup` (`TransferTable::bordered`, so the shader's lookup is four
//! plain taps), and the colour weights as storage buffers (f32 textures are not filterable
//! everywhere); the depth as R32Float read with `textureLoad`. The plate never goes to the
//! GPU: it enters in the host composite (`cpu::composite`, whose module doc shows why that
//! equals C' = C + c·B per stroke).
//!
//! Where the stroke pass's time goes (docs/render.md measures it against a bare
//! instanced-quad pipeline): the colour pass lights each drop once and writes a buffer the
//! stroke pass reads as a second per-instance vertex input; everything per stroke (the
//! matte's texel mapping, the cell's place in the atlas, the α scale) is computed in the
//! vertex stage, so the fragment stage does the in-quad test, one texel fetch and the
//! bilinear weights; the depth test is an override constant, compiled in only for
//! `depth_clip`; and each quad covers only the columns where its matte can be non-zero
//! (`particles::StrokeShape::support`), about a third less area than the whole cell.

use crate::light::table::TransferTable;
use crate::pack::Atlas;
use crate::runtime::cpu::Lighting;
use crate::runtime::particles::Quad;
use crate::runtime::passes::gpu::PlateGpu;
use crate::runtime::passes::{Effects, PassId, Resource, ResourceKind};
use crate::runtime::scene::Prt;
use ndarray::{Array2, Array3};
use std::sync::{Arc, Mutex};

/// The shader, compiled into the binary.
pub const RAIN_WGSL: &str = include_str!("../../shaders/rain.wgsl");

#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error(
        "no GPU adapter ({0}). Render with `--device cpu`, or install a Vulkan driver \
         (e.g. `apt-get install mesa-vulkan-drivers libvulkan1` for the lavapipe CPU driver)"
    )]
    NoAdapter(String),
    #[error("the GPU refused the device: {0}. Render with `--device cpu`")]
    Device(String),
    #[error("the GPU cannot hold this scene: {0}. Render with `--device cpu`")]
    Limits(String),
    #[error("GPU error: {0}")]
    Validation(String),
    #[error("cannot read the frame back from the GPU: {0}")]
    Readback(String),
}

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

/// The splatter draw (passes/splatter.rs): the stroke pipeline with its own atlas,
/// parameters (cell size) and instances; built only when the scene has splatters.
struct SplatterGpu {
    params_buf: wgpu::Buffer,
    atlas_tex: wgpu::Texture,
    views: [wgpu::TextureView; 2],
    strokes: StrokeBuffers,
}

/// One draw list on the GPU: the instances, the drop colours the colour pass writes for
/// them, and the bind groups of the colour pass and the stroke pass over them (one for
/// the rain, one for the splatters).
struct StrokeBuffers {
    instances: wgpu::Buffer,
    colors: wgpu::Buffer,
    render_group: wgpu::BindGroup,
    compute_group: wgpu::BindGroup,
}

/// What a [`StrokeBuffers`]' bind groups bind besides its own buffers: the layouts, the
/// parameters, the colour cube and weights, the atlas and depth views.
struct StrokeInputs<'a> {
    device: &'a wgpu::Device,
    render_layout: &'a wgpu::BindGroupLayout,
    compute_layout: &'a wgpu::BindGroupLayout,
    params: &'a wgpu::Buffer,
    table: &'a wgpu::Buffer,
    weights: &'a wgpu::Buffer,
    views: &'a [wgpu::TextureView; 2],
}

impl StrokeInputs<'_> {
    /// Buffers for `capacity` quads (at least 64) and their bind groups.
    fn buffers(&self, capacity: usize) -> StrokeBuffers {
        let (instances, colors) = instance_buffers(self.device, capacity);
        let (render_group, compute_group) = bind_groups(
            self.device,
            self.render_layout,
            self.compute_layout,
            [self.params, self.table, self.weights, &instances, &colors],
            self.views,
        );
        StrokeBuffers {
            instances,
            colors,
            render_group,
            compute_group,
        }
    }

    /// Uploads `quads` into `to`, first growing it (to the next power of two) when they do
    /// not fit; true when it grew.
    fn upload(&self, queue: &wgpu::Queue, to: &mut StrokeBuffers, quads: &[Quad]) -> bool {
        let grow = std::mem::size_of_val(quads) as u64 > to.instances.size();
        if grow {
            *to = self.buffers(quads.len().next_power_of_two());
        }
        if !quads.is_empty() {
            queue.write_buffer(&to.instances, 0, bytemuck::cast_slice(quads));
        }
        grow
    }
}

pub struct GpuRenderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline: wgpu::RenderPipeline,
    bare_pipeline: wgpu::RenderPipeline,
    color_pipeline: wgpu::ComputePipeline,
    render_layout: wgpu::BindGroupLayout,
    compute_layout: wgpu::BindGroupLayout,
    params_buf: wgpu::Buffer,
    table_buf: wgpu::Buffer,
    weights_buf: wgpu::Buffer,
    strokes: StrokeBuffers,
    views: [wgpu::TextureView; 2],
    depth_tex: wgpu::Texture,
    target: wgpu::Texture,
    target_view: wgpu::TextureView,
    readback: wgpu::Buffer,
    width: u32,
    height: u32,
    has_depth: bool,
    padded_row: u32,
    memory: GpuMemory,
    adapter: String,
    errors: Arc<Mutex<Vec<String>>>,
    splatter: Option<SplatterGpu>,
    plate: Option<PlateGpu>,
}

/// `particles::Quad`, field by field (location 7 is the colour, [`COLOR_ATTRS`]).
const INSTANCE_ATTRS: [wgpu::VertexAttribute; 8] = wgpu::vertex_attr_array![
    0 => Float32x2, 1 => Float32x2, 2 => Float32x2, 3 => Float32, 4 => Float32,
    5 => Float32x3, 6 => Uint32, 8 => Float32x2
];

/// The drop colour, the stroke pass's second per-instance input (from the colour pass).
const COLOR_ATTRS: [wgpu::VertexAttribute; 1] = wgpu::vertex_attr_array![7 => Float32x4];

fn texture(
    device: &wgpu::Device,
    label: &str,
    w: u32,
    h: u32,
    format: wgpu::TextureFormat,
    usage: wgpu::TextureUsages,
) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage,
        view_formats: &[],
    })
}

/// The atlas for the stroke pass: texel (x, y) of a cell holds, in R, G, B, A, the cell's
/// texels (x, y), (x + 1, y), (x, y + 1), (x + 1, y + 1), the neighbours clamped to the
/// cell as `cpu::sample_matte` clamps them. The shader's bilinear sample then costs one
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
fn atlas_texture(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    label: &str,
    atlas: &Atlas,
) -> wgpu::Texture {
    let tex = texture(
        device,
        label,
        atlas.width().max(1),
        atlas.height().max(1),
        wgpu::TextureFormat::Rgba8Unorm,
        wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
    );
    if atlas.width() > 0 && atlas.height() > 0 {
        // Rows need no padding for write_texture (only buffer copies do).
        write_tex(queue, &tex, &gather_atlas(atlas), 4);
    }
    tex
}

fn write_tex(queue: &wgpu::Queue, tex: &wgpu::Texture, bytes: &[u8], bpp: u32) {
    let size = tex.size();
    queue.write_texture(
        wgpu::TexelCopyTextureInfo {
            texture: tex,
            mip_level: 0,
            origin: wgpu::Origin3d::ZERO,
            aspect: wgpu::TextureAspect::All,
        },
        bytes,
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(size.width * bpp),
            rows_per_image: Some(size.height),
        },
        size,
    );
}

/// The instance buffer (vertex input of the stroke pass, storage input of the colour
/// pass) and the per-drop colours (written by the colour pass, a second per-instance
/// vertex input of the stroke pass), for `capacity` quads.
fn instance_buffers(device: &wgpu::Device, capacity: usize) -> (wgpu::Buffer, wgpu::Buffer) {
    let capacity = capacity.max(64) as u64;
    let instances = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("instances"),
        size: capacity * std::mem::size_of::<Quad>() as u64,
        usage: wgpu::BufferUsages::VERTEX
            | wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let colors = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("drop colours"),
        size: capacity * 16,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::VERTEX,
        mapped_at_creation: false,
    });
    (instances, colors)
}

/// The stroke pass's and the colour pass's bind groups. `bufs`: params, table, weights,
/// instances, colours; `views`: atlas, depth.
fn bind_groups(
    device: &wgpu::Device,
    render_layout: &wgpu::BindGroupLayout,
    compute_layout: &wgpu::BindGroupLayout,
    bufs: [&wgpu::Buffer; 5],
    views: &[wgpu::TextureView; 2],
) -> (wgpu::BindGroup, wgpu::BindGroup) {
    fn buf(binding: u32, b: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
        wgpu::BindGroupEntry {
            binding,
            resource: b.as_entire_binding(),
        }
    }
    fn tex(binding: u32, v: &wgpu::TextureView) -> wgpu::BindGroupEntry<'_> {
        wgpu::BindGroupEntry {
            binding,
            resource: wgpu::BindingResource::TextureView(v),
        }
    }
    let [params, table, weights, instances, colors] = bufs;
    let render = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("strokes"),
        layout: render_layout,
        entries: &[buf(0, params), tex(3, &views[0]), tex(5, &views[1])],
    });
    let compute = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("drop colours"),
        layout: compute_layout,
        entries: &[
            buf(0, params),
            buf(1, table),
            buf(2, weights),
            buf(6, instances),
            buf(7, colors),
        ],
    });
    (render, compute)
}

/// Maps `buffer` for reading once the work already submitted is done, waits for it, and
/// hands its bytes to `read` before unmapping (the rain layer's and the plate passes'
/// readback).
pub(crate) fn read_buffer<T>(
    device: &wgpu::Device,
    buffer: &wgpu::Buffer,
    read: impl FnOnce(&[u8]) -> T,
) -> Result<T, GpuError> {
    let slice = buffer.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    let _ = device.poll(wgpu::PollType::wait_indefinitely());
    rx.recv()
        .map_err(|e| GpuError::Readback(e.to_string()))?
        .map_err(|e| GpuError::Readback(e.to_string()))?;
    let out = {
        let data = slice
            .get_mapped_range()
            .map_err(|e| GpuError::Readback(e.to_string()))?;
        read(&data)
    };
    buffer.unmap();
    Ok(out)
}

/// IEEE binary16 → f32 (the render target's texels).
pub fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h as u32) & 0x8000) << 16;
    let exp = ((h >> 10) & 0x1f) as u32;
    let man = (h & 0x3ff) as u32;
    let bits = match exp {
        0 if man == 0 => sign,
        0 => {
            // Subnormal: value = man · 2^−24.
            let v = man as f32 * (1.0 / 16_777_216.0);
            return if sign != 0 { -v } else { v };
        }
        31 => sign | 0x7f80_0000 | (man << 13),
        e => sign | ((e + 112) << 23) | (man << 13),
    };
    f32::from_bits(bits)
}

impl GpuRenderer {
    /// Opens a headless device and uploads the atlas and the lighting (the colour cube for
    /// [`Prt::Table`], the weights for [`Prt::ClosedForm`]). `has_depth`: the stroke pass
    /// clips against a plate depth (`depth_clip`). Of `effects`, only what is there gets
    /// a pipeline or a buffer: the plate passes and the splatter draw.
    pub fn new(
        width: u32,
        height: u32,
        atlas: &Atlas,
        lighting: &Lighting,
        compensation: f32,
        has_depth: bool,
        effects: &Effects,
    ) -> Result<GpuRenderer, GpuError> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            ..Default::default()
        }))
        .map_err(|e| GpuError::NoAdapter(e.to_string()))?;
        let info = adapter.get_info();
        let alimits = adapter.limits();
        let need = |what: &str, have: u64, want: u64| {
            if want > have {
                Err(GpuError::Limits(format!(
                    "{what} needs {want}, the adapter allows {have}"
                )))
            } else {
                Ok(())
            }
        };
        // With a one-texel border per face, so the shader's lookup has no branches; the
        // closed form reads no table (a 16-byte zero buffer keeps the binding valid).
        let table_data = lighting
            .color_table
            .as_ref()
            .map(TransferTable::bordered)
            .unwrap_or_default();
        let table_bytes = (table_data.len().max(4) * 4) as u64;
        need(
            "the colour cube's storage buffer",
            alimits.max_storage_buffer_binding_size,
            table_bytes,
        )?;
        need(
            "the frame width",
            alimits.max_texture_dimension_2d as u64,
            width.max(height).max(atlas.width()).max(atlas.height()) as u64,
        )?;
        let mut limits = wgpu::Limits::downlevel_defaults().using_resolution(alimits.clone());
        limits.max_storage_buffer_binding_size = alimits.max_storage_buffer_binding_size;
        limits.max_buffer_size = alimits.max_buffer_size;
        limits.max_storage_buffers_per_shader_stage = 4;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("rainbake"),
            required_features: wgpu::Features::empty(),
            required_limits: limits,
            ..Default::default()
        }))
        .map_err(|e| GpuError::Device(e.to_string()))?;
        let errors = Arc::new(Mutex::new(Vec::new()));
        {
            let errors = errors.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                if let Ok(mut v) = errors.lock() {
                    v.push(e.to_string());
                }
            }));
        }

        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("rain.wgsl"),
            source: wgpu::ShaderSource::Wgsl(RAIN_WGSL.into()),
        });

        use wgpu::ShaderStages as S;
        let tex_entry = |binding: u32| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: S::FRAGMENT,
            ty: wgpu::BindingType::Texture {
                sample_type: wgpu::TextureSampleType::Float { filterable: false },
                view_dimension: wgpu::TextureViewDimension::D2,
                multisampled: false,
            },
            count: None,
        };
        let storage_entry =
            |binding: u32, visibility: S, read_only: bool| wgpu::BindGroupLayoutEntry {
                binding,
                visibility,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            };
        let uniform_entry = |visibility: S| wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let compute_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("drop colours"),
            entries: &[
                uniform_entry(S::COMPUTE),
                storage_entry(1, S::COMPUTE, true),
                storage_entry(2, S::COMPUTE, true),
                storage_entry(6, S::COMPUTE, true),
                storage_entry(7, S::COMPUTE, false),
            ],
        });
        let render_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("strokes"),
            entries: &[
                uniform_entry(S::VERTEX | S::FRAGMENT),
                tex_entry(3),
                tex_entry(5),
            ],
        });

        use wgpu::util::DeviceExt;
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
        let params_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("params"),
            contents: bytemuck::bytes_of(&params),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let table_data: &[f32] = if table_data.is_empty() {
            &[0.0; 4]
        } else {
            &table_data
        };
        let table_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("transfer table"),
            contents: bytemuck::cast_slice(table_data),
            usage: wgpu::BufferUsages::STORAGE,
        });
        let mut w4: Vec<[f32; 4]> = lighting
            .weights
            .iter()
            .map(|w| [w[0], w[1], w[2], 0.0])
            .collect();
        if w4.is_empty() {
            w4.push([0.0; 4]);
        }
        let weights_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("colour weights"),
            contents: bytemuck::cast_slice(&w4),
            usage: wgpu::BufferUsages::STORAGE,
        });
        let copy_dst = wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST;
        let atlas_tex = atlas_texture(&device, &queue, "atlas", atlas);
        let (dw, dh) = if has_depth { (width, height) } else { (1, 1) };
        let depth_tex = texture(
            &device,
            "depth",
            dw,
            dh,
            wgpu::TextureFormat::R32Float,
            copy_dst,
        );
        let target = texture(
            &device,
            "rain layer",
            width,
            height,
            wgpu::TextureFormat::Rgba16Float,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let target_view = target.create_view(&Default::default());
        let view = |t: &wgpu::Texture| t.create_view(&Default::default());
        let views = [view(&atlas_tex), view(&depth_tex)];
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("strokes"),
            bind_group_layouts: &[Some(&render_layout)],
            immediate_size: 0,
        });
        let compute_pipeline_layout =
            device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("drop colours"),
                bind_group_layouts: &[Some(&compute_layout)],
                immediate_size: 0,
            });
        let color_pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("cs_colors"),
            layout: Some(&compute_pipeline_layout),
            module: &shader,
            entry_point: Some("cs_colors"),
            compilation_options: Default::default(),
            cache: None,
        });
        // Premultiplied "over", the same in colour and alpha (cpu.rs module doc).
        let over = wgpu::BlendComponent {
            src_factor: wgpu::BlendFactor::One,
            dst_factor: wgpu::BlendFactor::OneMinusSrcAlpha,
            operation: wgpu::BlendOperation::Add,
        };
        let instance_layout = wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<Quad>() as u64,
            step_mode: wgpu::VertexStepMode::Instance,
            attributes: &INSTANCE_ATTRS,
        };
        let color_layout = wgpu::VertexBufferLayout {
            array_stride: 16,
            step_mode: wgpu::VertexStepMode::Instance,
            attributes: &COLOR_ATTRS,
        };
        // The depth test is compiled in only when the scene uses depth (an override
        // constant), so a scene without it pays nothing for it per fragment.
        let constants = [("HAS_DEPTH", if has_depth { 1.0 } else { 0.0 })];
        let make_pipeline = |vs: &str, fs: &str, bare: bool| {
            let options = wgpu::PipelineCompilationOptions {
                constants: if bare { &[] } else { &constants },
                ..Default::default()
            };
            let rain_buffers = [Some(instance_layout.clone()), Some(color_layout.clone())];
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(fs),
                layout: Some(&pipeline_layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some(vs),
                    compilation_options: options.clone(),
                    buffers: if bare {
                        &rain_buffers[..1]
                    } else {
                        &rain_buffers
                    },
                },
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleStrip,
                    cull_mode: None,
                    ..Default::default()
                },
                depth_stencil: None,
                multisample: wgpu::MultisampleState::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &shader,
                    entry_point: Some(fs),
                    compilation_options: options,
                    targets: &[Some(wgpu::ColorTargetState {
                        format: wgpu::TextureFormat::Rgba16Float,
                        blend: Some(wgpu::BlendState {
                            color: over,
                            alpha: over,
                        }),
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let pipeline = make_pipeline("vs_main", "fs_main", false);
        let bare_pipeline = make_pipeline("vs_bare", "fs_bare", true);
        let padded_row = (width * 8).div_ceil(256) * 256;
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: padded_row as u64 * height as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let rain_inputs = StrokeInputs {
            device: &device,
            render_layout: &render_layout,
            compute_layout: &compute_layout,
            params: &params_buf,
            table: &table_buf,
            weights: &weights_buf,
            views: &views,
        };
        let strokes = rain_inputs.buffers(64);
        let splatter = match &effects.splatter {
            None => None,
            Some((_, satlas)) => {
                let sparams = Params {
                    cell_w: satlas.cell_width,
                    cell_h: satlas.cell_height,
                    atlas_cols: satlas.columns.max(1),
                    ..params
                };
                let params_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("splatter params"),
                    contents: bytemuck::bytes_of(&sparams),
                    usage: wgpu::BufferUsages::UNIFORM,
                });
                let atlas_tex = atlas_texture(&device, &queue, "splatter atlas", satlas);
                let views = [
                    atlas_tex.create_view(&Default::default()),
                    depth_tex.create_view(&Default::default()),
                ];
                let strokes = StrokeInputs {
                    params: &params_buf,
                    views: &views,
                    ..rain_inputs
                }
                .buffers(64);
                Some(SplatterGpu {
                    params_buf,
                    atlas_tex,
                    views,
                    strokes,
                })
            }
        };
        let plate = PlateGpu::new(&device, &queue, width, height, effects)?;
        let memory = GpuMemory {
            table_bytes: table_data.len() as u64 * 4,
            weights_bytes: w4.len() as u64 * 16,
            atlas_bytes: 4 * atlas.pixels.len() as u64,
            depth_bytes: dw as u64 * dh as u64 * 4,
            target_bytes: width as u64 * height as u64 * 8,
            instance_bytes: strokes.instances.size() + strokes.colors.size(),
        };
        let r = GpuRenderer {
            device,
            queue,
            pipeline,
            bare_pipeline,
            color_pipeline,
            render_layout,
            compute_layout,
            params_buf,
            table_buf,
            weights_buf,
            strokes,
            views,
            depth_tex,
            target,
            target_view,
            readback,
            width,
            height,
            has_depth,
            padded_row,
            memory,
            adapter: format!("{} ({:?}, {})", info.name, info.backend, info.driver),
            errors,
            splatter,
            plate,
        };
        r.check()?;
        Ok(r)
    }

    /// The adapter in words (name, backend, driver).
    pub fn adapter(&self) -> &str {
        &self.adapter
    }

    pub fn memory(&self) -> GpuMemory {
        self.memory
    }

    fn check(&self) -> Result<(), GpuError> {
        let _ = self.device.poll(wgpu::PollType::wait_indefinitely());
        let mut e = self
            .errors
            .lock()
            .map_err(|_| GpuError::Validation("poisoned".into()))?;
        if e.is_empty() {
            Ok(())
        } else {
            Err(GpuError::Validation(std::mem::take(&mut *e).join("; ")))
        }
    }

    fn upload_instances(&mut self, quads: &[Quad]) {
        let inputs = StrokeInputs {
            device: &self.device,
            render_layout: &self.render_layout,
            compute_layout: &self.compute_layout,
            params: &self.params_buf,
            table: &self.table_buf,
            weights: &self.weights_buf,
            views: &self.views,
        };
        if inputs.upload(&self.queue, &mut self.strokes, quads) {
            self.memory.instance_bytes = self.strokes.instances.size() + self.strokes.colors.size();
        }
    }

    /// Uploads the plate's depth (metres, `f32::MAX` where there is no surface) for the
    /// next [`Self::draw`]; ignored when the renderer was made without depth.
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
            write_tex(&self.queue, &self.depth_tex, bytemuck::cast_slice(&v), 4);
        }
        Ok(())
    }

    /// What this renderer allocated on the GPU, per pass (sizes of the live objects;
    /// instance buffers at their current capacity).
    pub fn allocations(&self) -> Vec<(PassId, Resource)> {
        use ResourceKind::*;
        let tex = |t: &wgpu::Texture| {
            let s = t.size();
            let bpp = t.format().block_copy_size(None).unwrap_or(0) as u64;
            s.width as u64 * s.height as u64 * bpp
        };
        let r = |kind, label: &str, bytes: u64| (PassId::Rain, Resource::new(kind, label, bytes));
        let mut v = vec![
            r(Pipeline, "rain.wgsl:cs_colors", 0),
            r(Pipeline, "rain.wgsl:vs_main/fs_main", 0),
            r(Pipeline, "rain.wgsl:vs_bare/fs_bare", 0),
            r(Buffer, "params", self.params_buf.size()),
            r(Buffer, "colour cube", self.table_buf.size()),
            r(Buffer, "colour weights", self.weights_buf.size()),
            r(Texture, "atlas", self.memory.atlas_bytes.max(4)),
            r(Texture, "depth", tex(&self.depth_tex)),
            r(Texture, "rain layer", tex(&self.target)),
            r(Buffer, "readback", self.readback.size()),
            r(Buffer, "instances", self.strokes.instances.size()),
            r(Buffer, "drop colours", self.strokes.colors.size()),
        ];
        if let Some(s) = &self.splatter {
            let sp = |kind, label: &str, bytes: u64| {
                (PassId::Splatter, Resource::new(kind, label, bytes))
            };
            v.push(sp(Buffer, "splatter params", s.params_buf.size()));
            v.push(sp(Texture, "splatter atlas", tex(&s.atlas_tex)));
            v.push(sp(Buffer, "splatter instances", s.strokes.instances.size()));
            v.push(sp(Buffer, "splatter colours", s.strokes.colors.size()));
        }
        if let Some(p) = &self.plate {
            v.extend(p.allocations().iter().cloned());
        }
        v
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
        self.check()?;
        Ok(Some(out))
    }

    fn upload_splatters(&mut self, splatters: &[Quad]) {
        let Some(s) = &mut self.splatter else {
            return;
        };
        let inputs = StrokeInputs {
            device: &self.device,
            render_layout: &self.render_layout,
            compute_layout: &self.compute_layout,
            params: &s.params_buf,
            table: &self.table_buf,
            weights: &self.weights_buf,
            views: &s.views,
        };
        inputs.upload(&self.queue, &mut s.strokes, splatters);
    }

    /// Draws the quads in order (the rain pipeline, or with `bare` the benchmark's
    /// constant-colour pipeline) and waits for the GPU to finish. No readback.
    pub fn draw(&mut self, quads: &[Quad], bare: bool) -> Result<(), GpuError> {
        self.draw_layers(&[], quads, bare)
    }

    /// Draws the splatters (far to near, with the splatter atlas; ignored when the
    /// renderer has no splatter effect), then the rain quads over them, into the rain
    /// layer, and waits for the GPU to finish. No readback.
    pub fn draw_layers(
        &mut self,
        splatters: &[Quad],
        quads: &[Quad],
        bare: bool,
    ) -> Result<(), GpuError> {
        let splatters = if self.splatter.is_some() && !bare {
            splatters
        } else {
            &[]
        };
        self.upload_splatters(splatters);
        self.upload_instances(quads);
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("rain"),
            });
        if !bare && !quads.is_empty() {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("drop colours"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.color_pipeline);
            pass.set_bind_group(0, &self.strokes.compute_group, &[]);
            pass.dispatch_workgroups((quads.len() as u32).div_ceil(64), 1, 1);
        }
        if let (Some(s), false) = (&self.splatter, splatters.is_empty()) {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("splatter colours"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.color_pipeline);
            pass.set_bind_group(0, &s.strokes.compute_group, &[]);
            pass.dispatch_workgroups((splatters.len() as u32).div_ceil(64), 1, 1);
        }
        {
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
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
            });
            if let (Some(s), false) = (&self.splatter, splatters.is_empty()) {
                pass.set_pipeline(&self.pipeline);
                pass.set_bind_group(0, &s.strokes.render_group, &[]);
                pass.set_vertex_buffer(0, s.strokes.instances.slice(..));
                pass.set_vertex_buffer(1, s.strokes.colors.slice(..));
                pass.draw(0..4, 0..splatters.len() as u32);
            }
            if !quads.is_empty() {
                pass.set_pipeline(if bare {
                    &self.bare_pipeline
                } else {
                    &self.pipeline
                });
                pass.set_bind_group(0, &self.strokes.render_group, &[]);
                pass.set_vertex_buffer(0, self.strokes.instances.slice(..));
                if !bare {
                    pass.set_vertex_buffer(1, self.strokes.colors.slice(..));
                }
                pass.draw(0..4, 0..quads.len() as u32);
            }
        }
        self.queue.submit([enc.finish()]);
        self.check()
    }

    /// Copies the rain layer back: premultiplied RGBA per pixel, row-major.
    pub fn read_layer(&mut self) -> Result<Vec<[f32; 4]>, GpuError> {
        let mut enc = self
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
        self.queue.submit([enc.finish()]);
        let (w, h) = (self.width as usize, self.height as usize);
        let mut out = vec![[0.0f32; 4]; w * h];
        read_buffer(&self.device, &self.readback, |bytes| {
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
        self.check()?;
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

    /// [`Self::render`] with splatters drawn first into the layer.
    pub fn render_layers(
        &mut self,
        splatters: &[Quad],
        quads: &[Quad],
        depth: Option<&Array2<f32>>,
    ) -> Result<Vec<[f32; 4]>, GpuError> {
        self.set_depth(depth)?;
        self.draw_layers(splatters, quads, false)?;
        self.read_layer()
    }
}

#[cfg(test)]
mod tests {
    use super::f16_to_f32;

    #[test]
    fn half_floats_decode() {
        // Bit patterns from the IEEE 754 binary16 table.
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x3555), 0.333_251_95);
        assert_eq!(f16_to_f32(0x7bff), 65504.0);
        assert_eq!(f16_to_f32(0x0001), 5.960_464_5e-8);
        assert_eq!(f16_to_f32(0x0000), 0.0);
        assert!(f16_to_f32(0x7c00).is_infinite());
    }
}
