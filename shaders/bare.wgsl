// The benchmark's baseline (benches/render.rs, the `bench-bare` feature): the rain pass's
// quads (rain.wgsl's stroke_quad, to which this file is appended) with a constant colour,
// no colour pass, texture or table reads. Not part of the product.

@fragment
fn fs_bare(v: VsOut) -> @location(0) vec4<f32> {
    let p = floor(v.pos.xy) + vec2<f32>(0.5);
    let d = p - v.center;
    let a = d.x * v.axis.x + d.y * v.axis.y;
    let b = d.x * v.axis.y - d.y * v.axis.x;
    if (abs(a) > v.bounds.x || b < v.bounds.y || b > v.bounds.z) {
        discard;
    }
    return vec4<f32>(0.5, 0.5, 0.5, 0.5);
}

@vertex
fn vs_bare(@builtin(vertex_index) vi: u32, inst: Instance) -> VsOut {
    return stroke_quad(vi, inst);
}
