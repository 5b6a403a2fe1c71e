// The rain stroke pass (math.md §4, §6, §7). src/runtime/cpu.rs is its executable
// specification: every function below has a twin there with the same arithmetic.
//
// A compute pass lights each drop once (cs_colors); then one instance per stroke quad
// (computed by src/runtime/particles.rs), drawn far to near
// with premultiplied "over" blending into a transparent Rgba16Float rain layer (L, A); the
// host composites it over the plate: out = L + (1 − A + c·A)·B (cpu.rs module doc).

struct Params {
    size: vec2<f32>,        // target width, height in pixels
    compensation: f32,      // c (unused here: applied in the host composite)
    bands: u32,
    table_res: u32,
    prt: u32,               // 0: table lookup, 1: closed-form zonal rotation
    has_depth: u32,
    cell_w: u32,
    cell_h: u32,
    atlas_cols: u32,
    _pad0: u32,
    _pad1: u32,
};

@group(0) @binding(0) var<uniform> params: Params;
// Compute stage (cs_colors): the drop colours, once per instance.
// Table: the colour cube, TransferTable layout with 4 values (R, G, B, 0) per texel:
// ((face * res + row) * res + col) * 4 + j.
@group(0) @binding(1) var<storage, read> table: array<f32>;
// Closed form: per coefficient k, the colour weights W_k (rgb, a unused); cpu.rs `Lighting`.
@group(0) @binding(2) var<storage, read> weights: array<vec4<f32>>;
// The instance buffer read as floats: 12 per quad (particles.rs `Quad`), dir at 8..11.
@group(0) @binding(6) var<storage, read> quads_in: array<f32>;
@group(0) @binding(7) var<storage, read_write> colors_out: array<vec4<f32>>;
// Render stages.
@group(0) @binding(3) var atlas: texture_2d<f32>;
@group(0) @binding(5) var depth_map: texture_2d<f32>;
@group(0) @binding(8) var<storage, read> colors: array<vec4<f32>>;

struct Instance {
    @location(0) center: vec2<f32>,
    @location(1) axis: vec2<f32>,
    @location(2) half_size: vec2<f32>,   // half length (along axis), half width
    @location(3) alpha_scale: f32,
    @location(4) depth: f32,
    @location(5) dir: vec3<f32>,
    @location(6) cell: u32,
};

struct VsOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) @interpolate(flat) center: vec2<f32>,
    @location(1) @interpolate(flat) axis: vec2<f32>,
    @location(2) @interpolate(flat) half_size: vec2<f32>,
    @location(3) @interpolate(flat) alpha_scale: f32,
    @location(4) @interpolate(flat) depth: f32,
    @location(5) @interpolate(flat) color: vec3<f32>,
    @location(6) @interpolate(flat) cell: u32,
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
    if (!(ma > 0.0) || ma > 3.0e38) {
        return vec3<f32>(4.0, 0.5, 0.5);
    }
    return vec3<f32>(face, 0.5 * (sc / ma + 1.0), 0.5 * (tc / ma + 1.0));
}

fn face_point(face: u32, sc: f32, tc: f32) -> vec3<f32> {
    switch face {
        case 0u: { return vec3<f32>(1.0, -tc, -sc); }
        case 1u: { return vec3<f32>(-1.0, -tc, sc); }
        case 2u: { return vec3<f32>(sc, 1.0, tc); }
        case 3u: { return vec3<f32>(sc, -1.0, -tc); }
        case 4u: { return vec3<f32>(sc, -tc, 1.0); }
        default: { return vec3<f32>(-sc, -tc, -1.0); }
    }
}

// Colour of one texel of the colour cube.
fn texel_color(face: u32, row: u32, col: u32) -> vec3<f32> {
    let res = params.table_res;
    let o = ((face * res + row) * res + col) * 4u;
    return vec3<f32>(table[o], table[o + 1u], table[o + 2u]);
}

fn clamped_color(face: u32, u: f32, v: f32) -> vec3<f32> {
    let res = params.table_res;
    let hi = f32(res - 1u);
    let x = clamp(u * f32(res) - 0.5, 0.0, hi);
    let y = clamp(v * f32(res) - 0.5, 0.0, hi);
    let x0 = u32(floor(x));
    let y0 = u32(floor(y));
    let x1 = min(x0 + 1u, res - 1u);
    let y1 = min(y0 + 1u, res - 1u);
    let fx = x - f32(x0);
    let fy = y - f32(y0);
    return texel_color(face, y0, x0) * ((1.0 - fx) * (1.0 - fy))
        + texel_color(face, y0, x1) * (fx * (1.0 - fy))
        + texel_color(face, y1, x0) * ((1.0 - fx) * fy)
        + texel_color(face, y1, x1) * (fx * fy);
}

fn off_face_color(face: u32, cx: i32, cy: i32) -> vec3<f32> {
    let res = f32(params.table_res);
    let sc = 2.0 * (f32(cx) + 0.5) / res - 1.0;
    let tc = 2.0 * (f32(cy) + 0.5) / res - 1.0;
    let f = face_uv(face_point(face, sc, tc));
    return clamped_color(u32(f.x), f.y, f.z);
}

fn table_color(dir: vec3<f32>) -> vec3<f32> {
    let res = i32(params.table_res);
    let f = face_uv(dir);
    let face = u32(f.x);
    let x = f.y * f32(res) - 0.5;
    let y = f.z * f32(res) - 0.5;
    let xf = floor(x);
    let yf = floor(y);
    let fx = x - xf;
    let fy = y - yf;
    let x0 = i32(xf);
    let y0 = i32(yf);
    var c = vec3<f32>(0.0);
    for (var i = 0; i < 4; i = i + 1) {
        let cx = x0 + (i & 1);
        let cy = y0 + (i >> 1u);
        var w = 0.0;
        switch i {
            case 0: { w = (1.0 - fx) * (1.0 - fy); }
            case 1: { w = fx * (1.0 - fy); }
            case 2: { w = (1.0 - fx) * fy; }
            default: { w = fx * fy; }
        }
        if (w == 0.0) { continue; }
        let inx = cx >= 0 && cx < res;
        let iny = cy >= 0 && cy < res;
        if (inx && iny) {
            c = c + w * texel_color(face, u32(cy), u32(cx));
        } else if (inx || iny) {
            c = c + w * off_face_color(face, cx, cy);
        } else {
            // Diagonal tap off a cube corner: f(c + e1 + e2) ≈ f(c + e1) + f(c + e2) − f(c).
            let ix = clamp(cx, 0, res - 1);
            let iy = clamp(cy, 0, res - 1);
            c = c + w * (off_face_color(face, cx, iy) + off_face_color(face, ix, cy)
                - texel_color(face, u32(iy), u32(ix)));
        }
    }
    return c;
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
    if (i >= arrayLength(&colors_out) || i * 12u + 11u >= arrayLength(&quads_in)) {
        return;
    }
    let dir = vec3<f32>(quads_in[i * 12u + 8u], quads_in[i * 12u + 9u], quads_in[i * 12u + 10u]);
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
// bare benchmark pipeline so both cover exactly the same pixels.
fn stroke_quad(vi: u32, inst: Instance) -> VsOut {
    let sx = select(-1.0, 1.0, (vi & 1u) == 1u);
    let sy = select(-1.0, 1.0, (vi & 2u) == 2u);
    let perp = vec2<f32>(inst.axis.y, -inst.axis.x);
    let p = inst.center
        + sx * (inst.half_size.y + MARGIN) * perp
        + sy * (inst.half_size.x + MARGIN) * inst.axis;
    var out: VsOut;
    out.pos = vec4<f32>(p.x / params.size.x * 2.0 - 1.0, 1.0 - p.y / params.size.y * 2.0, 0.0, 1.0);
    out.center = inst.center;
    out.axis = inst.axis;
    out.half_size = inst.half_size;
    out.alpha_scale = inst.alpha_scale;
    out.depth = inst.depth;
    out.cell = inst.cell;
    out.color = vec3<f32>(0.0);
    return out;
}

@vertex
fn vs_main(@builtin(vertex_index) vi: u32, @builtin(instance_index) ii: u32, inst: Instance) -> VsOut {
    var out = stroke_quad(vi, inst);
    out.color = colors[ii].xyz;
    return out;
}

// ---- Fragment stage: matte, C' = C + c·B, depth test ----------------------------------

// cpu.rs sample_matte: bilinear between texel centres, clamped to the cell. Each atlas
// texel holds its 2×2 neighbourhood, already clamped to the cell (gpu.rs gather_atlas), so
// the four taps are one fetch.
fn sample_matte(cell: u32, x_in: f32, y_in: f32) -> f32 {
    let cw = i32(params.cell_w);
    let ch = i32(params.cell_h);
    let ox = i32((cell % params.atlas_cols) * params.cell_w);
    let oy = i32((cell / params.atlas_cols) * params.cell_h);
    let x = clamp(x_in, 0.0, f32(cw - 1));
    let y = clamp(y_in, 0.0, f32(ch - 1));
    let xf = floor(x);
    let yf = floor(y);
    let fx = x - xf;
    let fy = y - yf;
    let q = textureLoad(atlas, vec2<i32>(ox + i32(xf), oy + i32(yf)), 0);
    let top = q.r * (1.0 - fx) + q.g * fx;
    let bot = q.b * (1.0 - fx) + q.a * fx;
    return top * (1.0 - fy) + bot * fy;
}

@fragment
fn fs_main(v: VsOut) -> @location(0) vec4<f32> {
    let ip = vec2<i32>(floor(v.pos.xy));
    // math.md §6: fragments behind the plate's surface are discarded.
    if (params.has_depth == 1u && v.depth > textureLoad(depth_map, ip, 0).r) {
        discard;
    }
    // cpu.rs quad_alpha, at the pixel centre.
    let p = vec2<f32>(ip) + vec2<f32>(0.5);
    let d = p - v.center;
    let a = d.x * v.axis.x + d.y * v.axis.y;
    let b = d.x * v.axis.y - d.y * v.axis.x;
    if (abs(a) > v.half_size.x || abs(b) > v.half_size.y) {
        discard;
    }
    let col = (b / v.half_size.y + 1.0) * 0.5 * f32(params.cell_w);
    let row = (a / v.half_size.x + 1.0) * 0.5 * f32(params.cell_h);
    let alpha = sample_matte(v.cell, col - 0.5, row - 0.5) * v.alpha_scale;
    if (alpha <= 0.0) {
        discard;
    }
    // Premultiplied; the blend adds (1 − α)·dst. The c·B of C' = C + c·B (math.md §4) is
    // added once per pixel in the host composite (cpu.rs module doc).
    return vec4<f32>(alpha * v.color, alpha);
}

// ---- The benchmark's baseline: the same quads, a constant colour, no texture reads ------

@fragment
fn fs_bare(v: VsOut) -> @location(0) vec4<f32> {
    let p = floor(v.pos.xy) + vec2<f32>(0.5);
    let d = p - v.center;
    let a = d.x * v.axis.x + d.y * v.axis.y;
    let b = d.x * v.axis.y - d.y * v.axis.x;
    if (abs(a) > v.half_size.x || abs(b) > v.half_size.y) {
        discard;
    }
    return vec4<f32>(0.5, 0.5, 0.5, 0.5);
}

@vertex
fn vs_bare(@builtin(vertex_index) vi: u32, inst: Instance) -> VsOut {
    return stroke_quad(vi, inst);
}
