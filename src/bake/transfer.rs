//! Baking the light data: zonal coefficients per channel and the cube-map table of
//! transfer vectors t_lm(v) (docs/math.md §4, paper §4.3).

use crate::light::optics::{power_sum, zonal_coefficients};
use crate::light::sh::{ShBasis, sh_count, transfer_vector_with};
use crate::light::table::{TransferTable, texel_center_direction};
use crate::light::{LightData, OpticsSettings};
use rayon::prelude::*;

/// Bakes `t_lm(v) = sqrt(4π/(2l+1)) z_l Y_lm(v)` at every texel centre of a cube map with
/// `resolution`² texels per face and `bands` bands (face order and orientation in
/// [`crate::light::table::FACE_NAMES`]). Bands beyond `zonal.len()` are zero. Rows are
/// baked in parallel.
pub fn bake_table(zonal: &[f64], resolution: u32, bands: u32) -> TransferTable {
    let nc = sh_count(bands);
    let res = resolution as usize;
    let len = TransferTable::expected_len(resolution, bands).unwrap_or(0);
    let mut data = vec![0.0f32; len];
    if len > 0 {
        let basis = ShBasis::new(bands);
        data.par_chunks_mut(res * nc).enumerate().for_each_init(
            || vec![0.0f64; nc],
            |t, (i, row_data)| {
                let (face, row) = (i / res, i % res);
                for (col, texel) in row_data.chunks_exact_mut(nc).enumerate() {
                    let v = texel_center_direction(resolution, face, row, col);
                    transfer_vector_with(&basis, zonal, v, t);
                    for (d, s) in texel.iter_mut().zip(t.iter()) {
                        *d = *s as f32;
                    }
                }
            },
        );
    }
    TransferTable {
        resolution,
        bands,
        data,
    }
}

/// Everything `light.bin` carries: zonal coefficients per channel (from `settings.ior`,
/// window applied), the power the kept orders carry per channel, the transfer table baked
/// for the green channel's index, and the environment's SH as given.
pub fn bake_light(settings: &OpticsSettings, env_sh: Vec<[f32; 3]>) -> LightData {
    let per_channel: Vec<Vec<f64>> = settings
        .ior
        .iter()
        .map(|&p| zonal_coefficients(p, settings.orders, settings.bands, settings.window))
        .collect();
    let zonal: Vec<[f64; 3]> = (0..settings.bands as usize)
        .map(|l| [per_channel[0][l], per_channel[1][l], per_channel[2][l]])
        .collect();
    let power_kept = settings.ior.map(|p| power_sum(settings.orders, p));
    let table = bake_table(&per_channel[1], settings.table_resolution, settings.bands);
    LightData {
        optics: settings.clone(),
        power_kept,
        zonal,
        table,
        env_sh,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_shape_and_band0_constant() {
        let z = [0.25, 0.1, -0.05];
        let t = bake_table(&z, 8, 3);
        t.validate().unwrap();
        // t_00 = sqrt(4π) z_0 Y_00 = z_0 everywhere.
        for texel in t.data.chunks(9) {
            assert!((texel[0] - 0.25).abs() < 1e-7);
        }
    }
}
