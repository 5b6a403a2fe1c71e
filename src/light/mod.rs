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

/// Most SH bands a pack may hold (256 coefficients).
pub const MAX_BANDS: u32 = 16;
/// Largest cube-map face resolution of the transfer table.
pub const MAX_TABLE_RESOLUTION: u32 = 1024;

/// `value` is finite and within `lo..=hi`, or the error names `name` and both bounds.
pub fn check_range(name: &str, value: f64, lo: f64, hi: f64) -> Result<(), String> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(format!(
            "{name} {}: must be between {lo} and {hi}",
            crate::budget::Number(value)
        ))
    }
}

impl OpticsSettings {
    /// The bounds every optics setting must keep, for `extract`, `optics` and packs alike:
    /// an index of refraction in (1, 4] (water is 1.333; above 4 no liquid drop is), 1 to
    /// [`MAX_ORDERS`] orders, 1 to [`MAX_BANDS`] bands, a table face of 1 to
    /// [`MAX_TABLE_RESOLUTION`] texels. Errors name the CLI option that sets the value.
    pub fn check(&self) -> Result<(), String> {
        if self
            .ior
            .iter()
            .any(|p| !p.is_finite() || *p <= 1.0 || *p > 4.0)
        {
            let shown: Vec<String> = self
                .ior
                .iter()
                .map(|p| crate::budget::Number(*p).to_string())
                .collect();
            return Err(format!(
                "--ior {}: each index must be above 1 and at most 4, e.g. 1.333 or 1.331,1.333,1.337",
                shown.join(",")
            ));
        }
        check_range("--orders", self.orders as f64, 1.0, MAX_ORDERS as f64)?;
        check_range("--bands", self.bands as f64, 1.0, MAX_BANDS as f64)?;
        check_range(
            "--table-resolution",
            self.table_resolution as f64,
            1.0,
            MAX_TABLE_RESOLUTION as f64,
        )
    }
}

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
