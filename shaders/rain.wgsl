// The rain stroke pass (docs/math.md §4, §6, §7). Its executable specification is the CPU
// twin (src/runtime/passes/rain/twin.rs, src/runtime/sim/quad.rs, src/runtime/lighting.rs):
// every function below has a twin there with the same arithmetic.
//
// A compute pass lights each drop once (cs_colors) into a buffer the stroke pass reads as
// a second per-instance vertex input; then one instance per stroke quad (computed by
// src/runtime/sim/strokes.rs), drawn far to near
// with premultiplied "over" blending into a transparent Rgba16Float rain layer (L, A); the
// host composites it over the plate: out = L + (1 − A + c·A)·B (passes/composite.rs doc).

struct Params {
    size: vec2<f32>,        // target width, height in pixels
    compensation: f32,      // c (unused here: applied in the host composite)
    bands: u32,
    table_res: u32,
    prt: u32,               // 0: table lookup, 1: closed-form zonal rotation
    cell_w: u32,
    cell_h: u32,
    atlas_cols: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
};

@group(0) @binding(0) var<uniform> params: Params;
// Compute stage (cs_colors): the drop colours, once per instance.
// Table: the colour cube (R, G, B, 0) per texel, with a one-texel border around each
// face (TransferTable::bordered): texel (face, row, col) at
// (face * (res + 2) + row + 1) * (res + 2) + col + 1, border texels holding the seam and
// corner values TransferTable::lookup would compute, so the lookup needs no branches.
@group(0) @binding(1) var<storage, read> table: array<vec4<f32>>;
// Closed form: per coefficient k, the colour weights W_k (rgb, a unused); runtime/lighting.rs `Lighting`.
@group(0) @binding(2) var<storage, read> weights: array<vec4<f32>>;
// The instance buffer read as floats: 14 per quad (sim/quad.rs `Quad`), dir at 8..11.
@group(0) @binding(6) var<storage, read> quads_in: array<f32>;
@group(0) @binding(7) var<storage, read_write> colors_out: array<vec4<f32>>;
// Render stages.
@group(0) @binding(3) var atlas: texture_2d<f32>;
@group(0) @binding(5) var depth_map: texture_2d<f32>;

// Set when the pipeline is built: true only when the scene asks for depth_clip and gives
// a depth (passes/rain), so any other scene compiles no depth test at all.
override HAS_DEPTH: bool = false;

struct Instance {
    @location(0) center: vec2<f32>,
    @location(1) axis: vec2<f32>,
    @location(2) half_size: vec2<f32>,   // half length (along axis), half width
    @location(3) alpha_scale: f32,
    @location(4) depth: f32,
    @location(5) dir: vec3<f32>,
    @location(6) cell: u32,
    @location(8) across: vec2<f32>,      // the drawn offsets across the streak (sim/quad.rs Quad)
};

struct VsOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) @interpolate(flat) center: vec2<f32>,
    @location(1) @interpolate(flat) axis: vec2<f32>,
    // Half length, and the offsets across the streak between which the quad is drawn.
    @location(2) @interpolate(flat) bounds: vec3<f32>,
    // Premultiplied by the stroke's α scale: (C·s, s); the fragment multiplies by the matte.
    @location(3) @interpolate(flat) color: vec4<f32>,
    // The matte's texel coordinates as affine functions of (b, a), as sim/quad.rs quad_alpha
    // computes them (k_x, k_y, then the cell's origin x, y in the atlas).
    @location(4) @interpolate(flat) tex_map: vec4<f32>,
    @location(5) @interpolate(flat) depth: f32,
};

// ---- Cube-map table lookup: TransferTable::lookup (src/light/table.rs) ----------------

// cube_face_uv: face and (u, v) of a direction; zero or non-finite reads as +Z.
fn face_uv(d: vec3<f32>) -> vec3<f32> {
    let a = abs(d);
    var face = 4.0;
    var sc = 0.0;
    var tc = 0.0;
    var ma = 0.0;
    if (a.x >= a.y && a.x >= a.z) {
        ma = a.x;
        if (d.x > 0.0) { face = 0.0; sc = -d.z; tc = -d.y; } else { face = 1.0; sc = d.z; tc = -d.y; }
    } else if (a.y >= a.z) {
        ma = a.y;
        if (d.y > 0.0) { face = 2.0; sc = d.x; tc = d.z; } else { face = 3.0; sc = d.x; tc = -d.z; }
    } else {
        ma = a.z;
        if (d.z > 0.0) { face = 4.0; sc = d.x; tc = -d.y; } else { face = 5.0; sc = -d.x; tc = -d.y; }
    }
    // Non-finite is tested on the bits (any component: exponent all ones), not with
    // comparisons a compiler may assume NaN-free, so it matches cube_face_uv exactly.
    let bits = bitcast<vec3<u32>>(d) & vec3<u32>(0x7f800000u);
    if (!(ma > 0.0) || any(bits == vec3<u32>(0x7f800000u))) {
        return vec3<f32>(4.0, 0.5, 0.5);
    }
    return vec3<f32>(face, 0.5 * (sc / ma + 1.0), 0.5 * (tc / ma + 1.0));
}

// TransferTable::lookup through the bordered table: bilinear between the four nearest
// texel centres, the taps off the face read from the border.
fn table_color(dir: vec3<f32>) -> vec3<f32> {
    let res = params.table_res;
    let n = res + 2u;
    let f = face_uv(dir);
    let face = u32(f.x);
    let x = f.y * f32(res) - 0.5;
    let y = f.z * f32(res) - 0.5;
    let xf = floor(x);
    let yf = floor(y);
    let fx = x - xf;
    let fy = y - yf;
    // x ∈ [−0.5, res − 0.5], so the taps x0, x0 + 1 are border columns 0..=res + 1.
    let bx = min(u32(max(xf + 1.0, 0.0)), res);
    let by = min(u32(max(yf + 1.0, 0.0)), res);
    let o = (face * n + by) * n + bx;
    let c = table[o] * ((1.0 - fx) * (1.0 - fy))
        + table[o + 1u] * (fx * (1.0 - fy))
        + table[o + n] * ((1.0 - fx) * fy)
        + table[o + n + 1u] * (fx * fy);
    return c.xyz;
}

// ---- Closed form: ShBasis::eval (src/light/sh.rs), no Condon–Shortley phase ----------

fn sh_color(dir_in: vec3<f32>) -> vec3<f32> {
    let bands = params.bands;
    var d = vec3<f32>(0.0, 0.0, 1.0);
    let len = length(dir_in);
    if (len > 0.0 && len < 3.0e38) { d = dir_in / len; }
    var c = vec3<f32>(0.0);
    var cr = 1.0;   // Re (x + iy)^m
    var si = 0.0;   // Im (x + iy)^m
    var n_mm = 0.28209479177387814; // N_00 = 1 / (2 sqrt(pi))
    for (var m = 0u; m < bands; m = m + 1u) {
        if (m > 0u) {
            let fm = f32(m);
            n_mm = n_mm * sqrt((2.0 * fm + 1.0) / (2.0 * fm));
            let c1 = cr * d.x - si * d.y;
            let s1 = cr * d.y + si * d.x;
            cr = c1;
            si = s1;
        }
        var n_prev2 = 0.0;
        var n_prev = n_mm;
        c = c + sh_put(m, m, n_prev, cr, si);
        if (m + 1u < bands) {
            let n1 = d.z * sqrt(f32(2u * m + 3u)) * n_mm;
            c = c + sh_put(m + 1u, m, n1, cr, si);
            n_prev2 = n_prev;
            n_prev = n1;
        }
        for (var l = m + 2u; l < bands; l = l + 1u) {
            let lf = f32(l);
            let mf = f32(m);
            let a = sqrt((4.0 * lf * lf - 1.0) / (lf * lf - mf * mf));
            let b = sqrt(((lf - 1.0) * (lf - 1.0) - mf * mf) / (4.0 * (lf - 1.0) * (lf - 1.0) - 1.0));
            let nl = a * (d.z * n_prev - b * n_prev2);
            c = c + sh_put(l, m, nl, cr, si);
            n_prev2 = n_prev;
            n_prev = nl;
        }
    }
    return c;
}

fn sh_put(l: u32, m: u32, n: f32, cr: f32, si: f32) -> vec3<f32> {
    let base = l * (l + 1u);
    if (m == 0u) {
        return n * weights[base].xyz;
    }
    let r = 1.4142135623730951 * n;
    return r * cr * weights[base + m].xyz + r * si * weights[base - m].xyz;
}

// ---- Vertex stage: expand the quad -----------------------------------------------------

// ---- Compute stage: one colour per drop (the lookup is too costly to repeat per vertex)

@compute @workgroup_size(64)
fn cs_colors(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= arrayLength(&colors_out) || i * 14u + 13u >= arrayLength(&quads_in)) {
        return;
    }
    let dir = vec3<f32>(quads_in[i * 14u + 8u], quads_in[i * 14u + 9u], quads_in[i * 14u + 10u]);
    var c = vec3<f32>(0.0);
    if (params.prt == 0u) {
        c = table_color(dir);
    } else {
        c = sh_color(dir);
    }
    colors_out[i] = vec4<f32>(c, 0.0);
}

// Grows each quad by this many pixels so rasteriser snapping (1/256 px in Vulkan) never
// drops a pixel that the exact in-quad test of the fragment stage keeps.
const MARGIN: f32 = 0.125;

// The quad of one stroke (corner vi of a 4-vertex strip), shared by the rain pass and the
// bare benchmark pipeline (shaders/bare.wgsl, appended to this file with the bench-bare
// feature) so both cover exactly the same pixels.
fn stroke_quad(vi: u32, inst: Instance) -> VsOut {
    let sx = select(-1.0, 1.0, (vi & 1u) == 1u);
    let sy = select(-1.0, 1.0, (vi & 2u) == 2u);
    let perp = vec2<f32>(inst.axis.y, -inst.axis.x);
    let b = select(inst.across.x - MARGIN, inst.across.y + MARGIN, sx > 0.0);
    let p = inst.center + b * perp + sy * (inst.half_size.x + MARGIN) * inst.axis;
    var out: VsOut;
    out.pos = vec4<f32>(p.x / params.size.x * 2.0 - 1.0, 1.0 - p.y / params.size.y * 2.0, 0.0, 1.0);
    out.center = inst.center;
    out.axis = inst.axis;
    out.bounds = vec3<f32>(inst.half_size.x, inst.across);
    out.color = vec4<f32>(0.0);
    out.tex_map = vec4<f32>(0.0);
    out.depth = inst.depth;
    return out;
}

// Everything per stroke is done here, once per vertex, not per fragment: the α scale
// folded into the colour, the matte's texel mapping, the cell's place in the atlas.
@vertex
fn vs_main(@builtin(vertex_index) vi: u32, inst: Instance, @location(7) color: vec4<f32>) -> VsOut {
    var out = stroke_quad(vi, inst);
    out.color = vec4<f32>(color.xyz * inst.alpha_scale, inst.alpha_scale);
    let cw = f32(params.cell_w);
    let ch = f32(params.cell_h);
    out.tex_map = vec4<f32>(
        0.5 * cw / inst.half_size.y,
        0.5 * ch / inst.half_size.x,
        f32((inst.cell % params.atlas_cols) * params.cell_w),
        f32((inst.cell / params.atlas_cols) * params.cell_h),
    );
    return out;
}

// ---- Fragment stage: matte, C' = C + c·B, depth test ----------------------------------

// sim/quad.rs quad_alpha at the pixel centre: the in-quad test, then the matte bilinear
// between texel centres, clamped to the cell. Each atlas texel holds its 2×2
// neighbourhood, already clamped to the cell (passes/rain/gpu.rs gather_atlas), so the four taps are
// one fetch.
@fragment
fn fs_main(v: VsOut) -> @location(0) vec4<f32> {
    let ip = vec2<i32>(floor(v.pos.xy));
    // docs/math.md §6: fragments behind the plate's surface are discarded.
    if (HAS_DEPTH && v.depth > textureLoad(depth_map, ip, 0).r) {
        discard;
    }
    let p = vec2<f32>(ip) + vec2<f32>(0.5);
    let d = p - v.center;
    let a = d.x * v.axis.x + d.y * v.axis.y;
    let b = d.x * v.axis.y - d.y * v.axis.x;
    if (abs(a) > v.bounds.x || b < v.bounds.y || b > v.bounds.z) {
        discard;
    }
    let cw = f32(params.cell_w);
    let ch = f32(params.cell_h);
    let x = clamp(b * v.tex_map.x + (0.5 * cw - 0.5), 0.0, cw - 1.0);
    let y = clamp(a * v.tex_map.y + (0.5 * ch - 0.5), 0.0, ch - 1.0);
    let xf = floor(x);
    let yf = floor(y);
    let fx = x - xf;
    let fy = y - yf;
    let q = textureLoad(atlas, vec2<i32>(vec2<f32>(xf, yf) + v.tex_map.zw), 0);
    let top = q.r * (1.0 - fx) + q.g * fx;
    let bot = q.b * (1.0 - fx) + q.a * fx;
    // Premultiplied (α·C, α) with α = matte × scale; the blend adds (1 − α)·dst. A zero
    // matte writes nothing. The c·B of C' = C + c·B (docs/math.md §4) is added once per pixel
    // in the host composite (passes/composite.rs doc).
    return (top * (1.0 - fy) + bot * fy) * v.color;
}
