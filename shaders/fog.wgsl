// Homogeneous rain fog over the plate (docs/math.md §6): α_fog = 1 − exp(−ε d) with d the
// plate's depth in metres, out = (1 − α_fog)·B + α_fog·F. Pixels without a surface
// (depth ≥ 3e38, the loader's "no surface") are all fog. src/runtime/passes/fog/twin.rs is
// the CPU twin.

struct Params {
    width: u32,
    height: u32,
    density: f32,
    _pad: u32,
    color: vec4<f32>,
};

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;
@group(0) @binding(3) var<storage, read> depth: array<f32>;

@compute @workgroup_size(8, 8)
fn cs_fog(@builtin(global_invocation_id) g: vec3<u32>) {
    if (g.x >= p.width || g.y >= p.height) {
        return;
    }
    let n = g.y * p.width + g.x;
    let d = depth[n];
    var a = 1.0;
    if (d < 3.0e38) {
        a = 1.0 - exp(-p.density * d);
    }
    let i = n * 3u;
    let keep = 1.0 - a;
    dst[i] = keep * src[i] + a * p.color.x;
    dst[i + 1u] = keep * src[i + 1u] + a * p.color.y;
    dst[i + 2u] = keep * src[i + 2u] + a * p.color.z;
}
