// Separable Gaussian blur of the plate (docs/math.md §6): one dispatch along x, one along y,
// each a (2r+1)-tap filter with the host's normalised weights; coordinates outside the
// image are clamped (OpenCV's BORDER_REPLICATE). src/runtime/passes/blur/twin.rs is the CPU
// twin (same taps, same order of summation).

struct Params {
    width: u32,
    height: u32,
    radius: u32,
    horizontal: u32,
};

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;
@group(0) @binding(3) var<storage, read> weights: array<f32>;

@compute @workgroup_size(8, 8)
fn cs_blur(@builtin(global_invocation_id) g: vec3<u32>) {
    if (g.x >= p.width || g.y >= p.height) {
        return;
    }
    let r = i32(p.radius);
    var acc = vec3<f32>(0.0);
    for (var k = -r; k <= r; k = k + 1) {
        var x = i32(g.x);
        var y = i32(g.y);
        if (p.horizontal == 1u) {
            x = clamp(x + k, 0, i32(p.width) - 1);
        } else {
            y = clamp(y + k, 0, i32(p.height) - 1);
        }
        let j = (u32(y) * p.width + u32(x)) * 3u;
        let w = weights[u32(k + r)];
        acc = acc + w * vec3<f32>(src[j], src[j + 1u], src[j + 2u]);
    }
    let i = (g.y * p.width + g.x) * 3u;
    dst[i] = acc.x;
    dst[i + 1u] = acc.y;
    dst[i + 2u] = acc.z;
}
