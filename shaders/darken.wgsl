// Starik–Werman scene colour (math.md §6): the plate mixed with its own luminance by
// `amount`, then multiplied by `factor`. src/runtime/passes/darken.rs is the CPU twin
// (same arithmetic, same order). Plates are linear RGB, 3 f32 per pixel, row-major.

struct Params {
    width: u32,
    height: u32,
    amount: f32,
    factor: f32,
};

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(8, 8)
fn cs_darken(@builtin(global_invocation_id) g: vec3<u32>) {
    if (g.x >= p.width || g.y >= p.height) {
        return;
    }
    let i = (g.y * p.width + g.x) * 3u;
    let r = src[i];
    let gr = src[i + 1u];
    let b = src[i + 2u];
    // Rec. 709 luminance of linear RGB.
    let y = 0.2126 * r + 0.7152 * gr + 0.0722 * b;
    let keep = 1.0 - p.amount;
    dst[i] = p.factor * (keep * r + p.amount * y);
    dst[i + 1u] = p.factor * (keep * gr + p.amount * y);
    dst[i + 2u] = p.factor * (keep * b + p.amount * y);
}
