// Starik–Werman scene colour (docs/math.md §6): the plate mixed with its own luminance by
// `amount` (cs_darken), or with its histogram matched to a reference image (cs_match),
// then multiplied by `factor`. src/runtime/passes/darken/twin.rs is the CPU twin (same
// arithmetic, same order). Plates are linear RGB, 3 f32 per pixel, row-major.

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

// The histogram transfer's table (darken.rs Lut), built on the host from this very plate:
// lut[0..3] the distinct value count per channel; channel c's ascending distinct values
// start at 4 + 2·c·cap and what each becomes at 4 + (2c + 1)·cap, cap = width·height.
@group(0) @binding(3) var<storage, read> lut: array<f32>;

fn matched(c: u32, x: f32) -> f32 {
    let cap = p.width * p.height;
    let n = u32(lut[c]);
    let base = 4u + 2u * c * cap;
    // Lower bound: the first distinct value not below x (x is one of them).
    var lo = 0u;
    var hi = n;
    while (lo < hi) {
        let mid = (lo + hi) / 2u;
        if (lut[base + mid] < x) {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    let i = min(lo, max(n, 1u) - 1u);
    return lut[base + cap + i];
}

@compute @workgroup_size(8, 8)
fn cs_match(@builtin(global_invocation_id) g: vec3<u32>) {
    if (g.x >= p.width || g.y >= p.height) {
        return;
    }
    let i = (g.y * p.width + g.x) * 3u;
    let keep = 1.0 - p.amount;
    for (var c = 0u; c < 3u; c = c + 1u) {
        let x = src[i + c];
        dst[i + c] = p.factor * (keep * x + p.amount * matched(c, x));
    }
}
