//! The benchmark's bare pipeline (the `bench-bare` feature; benches/render.rs measures the
//! stroke pass against it for docs/render.md): the rain pass's own quads, bind group and
//! instance buffer through `shaders/bare.wgsl`, a constant colour with no colour pass and
//! no texture or table reads. The product never builds it.

/// Its plan entry's label.
pub(crate) const LABEL: &str = "bare.wgsl:vs_bare/fs_bare";

/// `shaders/bare.wgsl`, appended to `rain.wgsl` (it uses its quad).
pub(crate) const BARE_WGSL: &str = include_str!("../../../../shaders/bare.wgsl");

/// The bare pipeline over the rain pass's bind group layout.
pub(crate) fn pipeline(
    device: &wgpu::Device,
    render_layout: &wgpu::BindGroupLayout,
) -> wgpu::RenderPipeline {
    let src = format!("{}\n{BARE_WGSL}", super::pipeline::RAIN_WGSL);
    let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("bare.wgsl"),
        source: wgpu::ShaderSource::Wgsl(src.into()),
    });
    super::pipeline::stroke_pipeline(
        device,
        render_layout,
        &shader,
        ["vs_bare", "fs_bare"],
        &[],
        false,
    )
}
