//! Physics shared by the baker and the runtime: raindrop optics (docs/math.md §3), spherical
//! harmonics and precomputed radiance transfer (§4), environment maps (§5).

pub mod envmap;
pub mod optics;
pub mod sh;
pub mod table;

use serde::{Deserialize, Serialize};

/// Refractive index of water relative to air (docs/math.md §3).
pub const WATER_IOR: f64 = 1.333;
/// Most scattering orders `optics` and `extract` accept (and a pack may hold).
pub const MAX_ORDERS: u32 = 100;

/// A zonal window applied to the transfer function's SH coefficients to reduce ringing
/// (docs/math.md §4, "Stupid SH tricks"). Off by default: the paper used none.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum ZonalWindow {
    #[default]
    None,
    Hann,
    Lanczos,
}

/// Everything that determines the baked transfer data. Stored in `light.bin` so a pack
/// says exactly how its light was made.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct OpticsSettings {
    /// Relative refractive index per colour channel (R, G, B). Equal entries: no dispersion.
    pub ior: [f64; 3],
    /// Scattering orders kept (n = 1 external reflection, n ≥ 2 refracted; paper: 9).
    pub orders: u32,
    /// SH bands (l = 0..bands-1); coefficient count = bands². Default 4 (16 coefficients).
    pub bands: u32,
    /// Zonal window applied to z_l.
    pub window: ZonalWindow,
    /// Cube-map face resolution of the transfer table (default 128: 98,304 directions).
    pub table_resolution: u32,
}

impl Default for OpticsSettings {
    fn default() -> Self {
        OpticsSettings {
            ior: [WATER_IOR; 3],
            orders: 9,
            bands: 4,
            window: ZonalWindow::None,
            table_resolution: 128,
        }
    }
}

/// The numeric light data a pack carries in `light.bin`: the optics settings,
/// the zonal coefficients, the baked transfer table and the environment's SH.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct LightData {
    pub optics: OpticsSettings,
    /// Σ_{n ≤ orders} P_n per channel: the fraction of power the kept orders carry.
    pub power_kept: [f64; 3],
    /// z_l for l = 0..bands-1, per channel (window already applied) (docs/math.md §4).
    pub zonal: Vec<[f64; 3]>,
    /// t_lm(v) on a cube map, baked with the green channel's index; the runtime scales band
    /// l of channel j by zonal[l][j] / zonal[l][1] (zonal rotation is linear in z_l).
    pub table: table::TransferTable,
    /// Environment coefficients e_lm per channel, bands² entries (docs/math.md §4).
    pub env_sh: Vec<[f32; 3]>,
}
