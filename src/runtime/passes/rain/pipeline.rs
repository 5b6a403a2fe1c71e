//! The rain pass's pipelines and their bindings (`shaders/rain.wgsl`): the bind group
//! layouts and groups of the colour pass and the stroke pass, the instance layout, and the
//! pipeline builders, shared by the rain pass (`gpu.rs`) and the benchmark's bare pipeline
//! (`bare.rs`).

use crate::runtime::sim::Quad;

/// The shader, compiled into the binary.
pub(crate) const RAIN_WGSL: &str = include_str!("../../../../shaders/rain.wgsl");

/// Bytes of one instance and of one drop colour.
pub(crate) const INSTANCE_BYTES: u64 = std::mem::size_of::<Quad>() as u64;
pub(crate) const COLOUR_BYTES: u64 = 16;

/// `sim::Quad`, field by field (location 7 is the colour, [`COLOR_ATTRS`]).
const INSTANCE_ATTRS: [wgpu::VertexAttribute; 8] = wgpu::vertex_attr_array![
    0 => Float32x2, 1 => Float32x2, 2 => Float32x2, 3 => Float32, 4 => Float32,
    5 => Float32x3, 6 => Uint32, 8 => Float32x2
];

/// The drop colour, the stroke pass's second per-instance input (from the colour pass).
const COLOR_ATTRS: [wgpu::VertexAttribute; 1] = wgpu::vertex_attr_array![7 => Float32x4];

/// The stroke pass's and the colour pass's bind groups. `bufs`: params, table, weights,
/// instances, colours; `views`: atlas, depth.
pub(crate) fn bind_groups(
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

/// The stroke pass's and the colour pass's bind group layouts.
pub(crate) fn layouts(device: &wgpu::Device) -> (wgpu::BindGroupLayout, wgpu::BindGroupLayout) {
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
    let storage_entry = |binding: u32, visibility: S, read_only: bool| wgpu::BindGroupLayoutEntry {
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
    (render_layout, compute_layout)
}

/// The colour pass: one invocation per instance lights its drop.
pub(crate) fn color_pipeline(
    device: &wgpu::Device,
    compute_layout: &wgpu::BindGroupLayout,
    shader: &wgpu::ShaderModule,
) -> wgpu::ComputePipeline {
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("drop colours"),
        bind_group_layouts: &[Some(compute_layout)],
        immediate_size: 0,
    });
    device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("cs_colors"),
        layout: Some(&layout),
        module: shader,
        entry_point: Some("cs_colors"),
        compilation_options: Default::default(),
        cache: None,
    })
}

/// A pipeline of instanced quads blended premultiplied "over" into the Rgba16Float layer:
/// entry points `[vs, fs]` of `shader`, with the drop colours as a second per-instance
/// input when `colored`.
pub(crate) fn stroke_pipeline(
    device: &wgpu::Device,
    render_layout: &wgpu::BindGroupLayout,
    shader: &wgpu::ShaderModule,
    [vs, fs]: [&str; 2],
    constants: &[(&str, f64)],
    colored: bool,
) -> wgpu::RenderPipeline {
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("strokes"),
        bind_group_layouts: &[Some(render_layout)],
        immediate_size: 0,
    });
    // Premultiplied "over", the same in colour and alpha (passes/composite.rs doc).
    let over = wgpu::BlendComponent {
        src_factor: wgpu::BlendFactor::One,
        dst_factor: wgpu::BlendFactor::OneMinusSrcAlpha,
        operation: wgpu::BlendOperation::Add,
    };
    let buffers = [
        Some(wgpu::VertexBufferLayout {
            array_stride: INSTANCE_BYTES,
            step_mode: wgpu::VertexStepMode::Instance,
            attributes: &INSTANCE_ATTRS,
        }),
        Some(wgpu::VertexBufferLayout {
            array_stride: COLOUR_BYTES,
            step_mode: wgpu::VertexStepMode::Instance,
            attributes: &COLOR_ATTRS,
        }),
    ];
    let options = wgpu::PipelineCompilationOptions {
        constants,
        ..Default::default()
    };
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(fs),
        layout: Some(&layout),
        vertex: wgpu::VertexState {
            module: shader,
            entry_point: Some(vs),
            compilation_options: options.clone(),
            buffers: if colored { &buffers } else { &buffers[..1] },
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleStrip,
            cull_mode: None,
            ..Default::default()
        },
        depth_stencil: None,
        multisample: wgpu::MultisampleState::default(),
        fragment: Some(wgpu::FragmentState {
            module: shader,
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
}
