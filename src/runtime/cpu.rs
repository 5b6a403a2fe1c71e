//! The CPU twin: the executable specification of `shaders/rain.wgsl`, and the fallback
//! renderer (`--device cpu`). Every stage here has its WGSL counterpart with the same
//! arithmetic, in the same order; tests compare the two pixel by pixel.
//!
//! # The compositing model (docs/math.md §16)
//!
//! Strokes are drawn far to near (the order [`crate::runtime::particles::quads`] returns),
//! each with the premultiplied "over" operator. Per stroke, docs/math.md §4 asks for
//!
//! ```text
//! C' = C + c·B,   out = α C' + (1 − α)·out_before      (B = the plate pixel)
//! ```
//!
//! Unrolled over strokes i (far to near) with A = 1 − Π(1 − α_i) this is
//!
//! ```text
//! out = Σ_i α_i (C_i + c B) Π_{j>i} (1 − α_j) + (1 − A) B  =  L + (1 − A + c A)·B,
//! L   = Σ_i α_i C_i Π_{j>i} (1 − α_j)
//! ```
//!
//! because Σ_i α_i Π_{j>i}(1 − α_j) = A. So both twins draw only the rain layer (L, A) —
//! `layer = (α C, α) + (1 − α)·layer` from transparent — and the plate enters once, in
//! [`composite`]. The stroke pass never reads the plate; the rain's own α (A) comes for
//! free; pixels without rain keep the plate bit for bit. (scripts/ref_composite.py applies
//! C' = C + c·B stroke by stroke, as written, and agrees.)

use crate::light::LightData;
use crate::light::sh::ShBasis;
use crate::light::table::TransferTable;
use crate::pack::Atlas;
use crate::runtime::particles::Quad;
use crate::runtime::scene::Prt;
use ndarray::{Array2, Array3};
use rayon::prelude::*;

/// The lighting both twins use: per SH coefficient k, three weights (one per channel) that
/// turn the drop's transfer data into colour, `C_j = Σ_k x_k(v) · W_k,j` (docs/math.md §4).
///
/// * Table: `x_k = t_k(v)`, the bilinear cube-map lookup of the table baked for the green
///   index, and `W_k,j = e_k,j · z_l,j / z_l,1` (zonal rotation is linear in z_l, so band l
///   of channel j is the green band rescaled; a band with z_l,1 = 0 is left unscaled).
///   The environment is fixed for a scene, so the table is multiplied by W once, texel by
///   texel, into a colour cube map (RGB + padding per texel); the bilinear lookup is
///   linear, so looking up the colour cube equals Σ_k lookup(t)_k W_k, with 4 numbers per
///   texel read instead of bands².
/// * Closed form: `x_k = Y_k(v)` and `W_k,j = sqrt(4π/(2l+1)) z_l,j e_k,j`, i.e.
///   `t_lm(v) = sqrt(4π/(2l+1)) z_l Y_lm(v)` folded into the weights.
#[derive(Clone, Debug)]
pub struct Lighting {
    pub prt: Prt,
    pub bands: u32,
    /// bands² weights, linear RGB.
    pub weights: Vec<[f32; 3]>,
    /// With [`Prt::Table`]: the colour cube, a table of "2 bands" whose 4 values per texel
    /// are R, G, B, 0 (same face layout and lookup as the transfer table).
    pub color_table: Option<TransferTable>,
    basis: ShBasis,
}

impl Lighting {
    /// Weights from the pack's light data and an environment's SH (the pack's own or a
    /// panorama's), for the chosen PRT.
    pub fn new(light: &LightData, env_sh: &[[f32; 3]], prt: Prt) -> Lighting {
        let bands = light.optics.bands;
        let n = (bands * bands) as usize;
        let weights = (0..n)
            .map(|k| {
                let l = (k as f64).sqrt().floor() as usize;
                let z = light.zonal.get(l).copied().unwrap_or([0.0; 3]);
                let e = env_sh.get(k).copied().unwrap_or([0.0; 3]);
                let mut w = [0.0f32; 3];
                for j in 0..3 {
                    let f = match prt {
                        Prt::Table => {
                            if z[1].abs() > 1e-300 {
                                z[j] / z[1]
                            } else {
                                1.0
                            }
                        }
                        // docs/math.md §4: Funk–Hecke factor of the zonal kernel.
                        Prt::ClosedForm => {
                            (4.0 * std::f64::consts::PI / (2 * l + 1) as f64).sqrt() * z[j]
                        }
                    };
                    w[j] = (f * e[j] as f64) as f32;
                }
                w
            })
            .collect::<Vec<[f32; 3]>>();
        let color_table = (prt == Prt::Table).then(|| color_cube(&light.table, &weights));
        Lighting {
            prt,
            bands,
            weights,
            color_table,
            basis: ShBasis::new(bands),
        }
    }

    /// Rain colour C for a drop seen along the unit world direction `dir`.
    pub fn color(&self, dir: [f32; 3], scratch: &mut Vec<f64>) -> [f32; 3] {
        if let Some(t) = &self.color_table {
            let mut c = [0.0f32; 4];
            t.lookup(dir, &mut c);
            return [c[0], c[1], c[2]];
        }
        let n = self.weights.len();
        scratch.resize(n, 0.0);
        self.basis
            .eval([dir[0] as f64, dir[1] as f64, dir[2] as f64], scratch);
        let mut c = [0.0f64; 3];
        for (x, w) in scratch.iter().zip(&self.weights) {
            for j in 0..3 {
                c[j] += x * w[j] as f64;
            }
        }
        [c[0] as f32, c[1] as f32, c[2] as f32]
    }
}

/// The colour cube: per texel of `table`, `Σ_k t_k W_k` (f64 sums) as R, G, B, 0.
pub fn color_cube(table: &TransferTable, weights: &[[f32; 3]]) -> TransferTable {
    let nc = table.coefficients().max(1);
    let data = table
        .data
        .par_chunks(nc)
        .flat_map_iter(|t| {
            let mut c = [0.0f64; 3];
            for (tk, w) in t.iter().zip(weights) {
                for j in 0..3 {
                    c[j] += *tk as f64 * w[j] as f64;
                }
            }
            [c[0] as f32, c[1] as f32, c[2] as f32, 0.0]
        })
        .collect();
    TransferTable {
        resolution: table.resolution,
        bands: 2,
        data,
    }
}

/// Bilinear sample of atlas cell `cell` at cell-pixel coordinates (x, y) measured between
/// texel centres (texel (0,0)'s centre is at (0,0)), clamped to the cell's edge so a
/// stroke never bleeds into its neighbour.
pub fn sample_matte(atlas: &Atlas, cell: u32, x: f32, y: f32) -> f32 {
    let (cw, ch) = (atlas.cell_width as i32, atlas.cell_height as i32);
    let cols = atlas.columns.max(1);
    let ox = ((cell % cols) * atlas.cell_width) as i32;
    let oy = ((cell / cols) * atlas.cell_height) as i32;
    let x = x.clamp(0.0, (cw - 1) as f32);
    let y = y.clamp(0.0, (ch - 1) as f32);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (x0, y0) = (x0 as i32, y0 as i32);
    let (x1, y1) = ((x0 + 1).min(cw - 1), (y0 + 1).min(ch - 1));
    let w = atlas.width() as usize;
    let at =
        |xx: i32, yy: i32| atlas.pixels[(oy + yy) as usize * w + (ox + xx) as usize] as f32 / 255.0;
    let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
    let bot = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
    top * (1.0 - fy) + bot * fy
}

/// Matte α of `q` at the pixel whose centre is `p` (pixel coordinates), or 0 outside the
/// quad. The stroke's cell is stretched over the quad: columns across, rows along `axis`.
///
/// With (a, b) the pixel's offsets along and across the stroke, the cell coordinate
/// between texel centres is `x = (b / half_width + 1)·cw/2 − ½`, computed as
/// `b·k_x + (cw/2 − ½)` with `k_x = (cw/2) / half_width` (and likewise y), the form the
/// shader uses: `k` is per stroke (the vertex stage), the rest per pixel.
pub fn quad_alpha(atlas: &Atlas, q: &Quad, p: [f32; 2]) -> f32 {
    let d = [p[0] - q.center[0], p[1] - q.center[1]];
    let a = d[0] * q.axis[0] + d[1] * q.axis[1];
    let b = d[0] * q.axis[1] - d[1] * q.axis[0];
    // Outside the quad, or outside the columns where the matte can be non-zero (where it
    // would read zero anyway).
    if a.abs() > q.half[0] || b < q.across[0] || b > q.across[1] {
        return 0.0;
    }
    let (cw, ch) = (atlas.cell_width as f32, atlas.cell_height as f32);
    let (kx, ky) = (0.5 * cw / q.half[1], 0.5 * ch / q.half[0]);
    let x = b * kx + (0.5 * cw - 0.5);
    let y = a * ky + (0.5 * ch - 0.5);
    sample_matte(atlas, q.cell, x, y) * q.alpha_scale
}

/// Pixel bounds [x0, x1) × [y0, y1) a quad can touch inside a `width` × `height` image.
pub fn quad_bounds(q: &Quad, width: u32, height: u32) -> (usize, usize, usize, usize) {
    // The drawn rectangle: ±half[0] along the axis, `across` across it.
    let (mid, hw) = (
        0.5 * (q.across[0] + q.across[1]),
        0.5 * (q.across[1] - q.across[0]),
    );
    let c = [q.center[0] + mid * q.axis[1], q.center[1] - mid * q.axis[0]];
    let ex = (q.axis[0] * q.half[0]).abs() + (q.axis[1] * hw).abs();
    let ey = (q.axis[1] * q.half[0]).abs() + (q.axis[0] * hw).abs();
    let clampx = |v: f32| (v.max(0.0) as usize).min(width as usize);
    let clampy = |v: f32| (v.max(0.0) as usize).min(height as usize);
    (
        clampx((c[0] - ex).floor()),
        clampx((c[0] + ex).ceil() + 1.0),
        clampy((c[1] - ey).floor()),
        clampy((c[1] + ey).ceil() + 1.0),
    )
}

/// Draws the quads in order into the premultiplied RGBA rain layer (L, A) (row-major,
/// width × height), as the fragment stage and the blend state do on the GPU. `colors[i]`
/// is quad i's C; `depth` holds the plate's camera depth per pixel (metres; `f32::MAX`
/// where there is no surface), and a fragment whose drop is deeper is discarded
/// (docs/math.md §6).
pub fn rasterize(
    quads: &[Quad],
    colors: &[[f32; 3]],
    atlas: &Atlas,
    width: usize,
    height: usize,
    depth: Option<&Array2<f32>>,
) -> Vec<[f32; 4]> {
    let mut layer = vec![[0.0f32; 4]; width * height];
    rasterize_into(&mut layer, quads, colors, atlas, width, depth);
    layer
}

/// [`rasterize`] over an existing layer (`width` pixels a row): the quads are laid over
/// what is there, as a second draw into the same render target (splatters, then rain).
pub fn rasterize_into(
    layer: &mut [[f32; 4]],
    quads: &[Quad],
    colors: &[[f32; 3]],
    atlas: &Atlas,
    width: usize,
    depth: Option<&Array2<f32>>,
) {
    let w = width;
    if w == 0 || layer.is_empty() {
        return;
    }
    let h = layer.len() / w;
    const BAND: usize = 8;
    let bounds: Vec<_> = quads
        .iter()
        .map(|q| quad_bounds(q, w as u32, h as u32))
        .collect();
    layer
        .par_chunks_mut(w * BAND)
        .enumerate()
        .for_each(|(band, rows)| {
            let r0 = band * BAND;
            let r1 = r0 + rows.len() / w;
            for (i, q) in quads.iter().enumerate() {
                let (x0, x1, y0, y1) = bounds[i];
                if y1 <= r0 || y0 >= r1 || x0 >= x1 {
                    continue;
                }
                let c = colors[i];
                for y in y0.max(r0)..y1.min(r1) {
                    for x in x0..x1 {
                        if let Some(dm) = depth
                            && q.depth > dm[[y, x]]
                        {
                            continue;
                        }
                        let alpha = quad_alpha(atlas, q, [x as f32 + 0.5, y as f32 + 0.5]);
                        if alpha <= 0.0 {
                            continue;
                        }
                        let dst = &mut rows[(y - r0) * w + x];
                        let keep = 1.0 - alpha;
                        for j in 0..3 {
                            dst[j] = alpha * c[j] + keep * dst[j];
                        }
                        dst[3] = alpha + keep * dst[3];
                    }
                }
            }
        });
}

/// `out = L + (1 − A + c·A)·B` and the rain's α A (module doc; docs/math.md §4, C' = C + c·B).
pub fn composite(
    layer: &[[f32; 4]],
    plate: &Array3<f32>,
    compensation: f32,
) -> (Array3<f32>, Array2<f32>) {
    let (h, w, _) = plate.dim();
    let mut rgb = plate.clone();
    let mut alpha = Array2::<f32>::zeros((h, w));
    for y in 0..h {
        for x in 0..w {
            let l = layer[y * w + x];
            if l == [0.0; 4] {
                continue;
            }
            let keep = 1.0 - l[3] + compensation * l[3];
            for j in 0..3 {
                rgb[[y, x, j]] = l[j] + keep * plate[[y, x, j]];
            }
            alpha[[y, x]] = l[3];
        }
    }
    (rgb, alpha)
}
