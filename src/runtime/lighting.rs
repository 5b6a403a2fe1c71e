//! The rain's colour per drop (docs/math.md §4), shared by the CPU twin and the GPU's
//! colour pass: the pack's transfer data lit by the scene's environment.

use crate::light::LightData;
use crate::light::sh::ShBasis;
use crate::light::table::TransferTable;
use rayon::prelude::*;

/// How the rain colour C is computed: the renderer's own copy of the scene's
/// `lighting.prt` (the scene's TOML type stays at the boundary, `runtime::setup`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Prt {
    /// Bilinear lookup in the pack's baked cube map of t_lm(v).
    Table,
    /// t_lm(v) = sqrt(4π/(2l+1)) z_l Y_lm(v), evaluated per drop.
    ClosedForm,
}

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
