//! `[rain]`: how many drops (a count, or a rain rate for Marshall–Palmer), their sizes, the
//! particle volume, speed, seed and direction. The drop count a rate gives, and its bound,
//! are the simulation's (`sim::rate`): this table holds only what the file says.

use super::table::{Invalid, default_seed, one};
use serde::Deserialize;

/// Most particles a scene may ask for (a 64 MiB instance buffer at most).
pub const MAX_PARTICLES: u64 = 1_000_000;

#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum FallDirection {
    #[default]
    Physics,
    Pack,
}

#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RainSpec {
    #[serde(default)]
    pub count: Option<u64>,
    /// Rain rate in mm/h instead of `count`: the drop count and the diameters follow
    /// Marshall–Palmer over `diameter_mm` (docs/math.md §7).
    #[serde(default)]
    pub rate_mm_h: Option<f64>,
    #[serde(default = "default_diameter")]
    pub diameter_mm: [f64; 2],
    #[serde(default = "default_near")]
    pub near: f64,
    #[serde(default = "default_far")]
    pub far: f64,
    #[serde(default)]
    pub extent: Option<[f64; 2]>,
    #[serde(default = "one")]
    pub speed_scale: f64,
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Which way the drops fall: "physics" (down, plus any wind) or "pack" (tilted to the
    /// pack's measured screen direction, to re-render over the source plate).
    #[serde(default)]
    pub direction: FallDirection,
}

fn default_diameter() -> [f64; 2] {
    [0.5, 3.0]
}
fn default_near() -> f64 {
    0.5
}
fn default_far() -> f64 {
    15.0
}

/// Drops when the scene gives neither `rain.count` nor `rain.rate_mm_h` (with or without a
/// `[rain]` table).
pub const DEFAULT_DROP_COUNT: u64 = 10_000;

impl Default for RainSpec {
    fn default() -> Self {
        RainSpec {
            count: None,
            rate_mm_h: None,
            diameter_mm: default_diameter(),
            near: default_near(),
            far: default_far(),
            extent: None,
            speed_scale: 1.0,
            seed: default_seed(),
            direction: FallDirection::Physics,
        }
    }
}

impl RainSpec {
    pub(super) fn validate(&self) -> Result<(), Invalid> {
        let bad = |k: &str, m: String| Err((k.to_string(), m));
        let r = self;
        match (r.count, r.rate_mm_h) {
            (Some(_), Some(_)) => {
                return bad("rain.rate_mm_h", "give count or rate_mm_h, not both".into());
            }
            (None, Some(rate)) if !(rate.is_finite() && rate > 0.0 && rate <= 500.0) => {
                return bad(
                    "rain.rate_mm_h",
                    format!("{rate}: must be above 0 and at most 500 mm/h"),
                );
            }
            (Some(n), None) if n > MAX_PARTICLES => {
                return bad(
                    "rain.count",
                    format!("{n}: at most {MAX_PARTICLES} particles"),
                );
            }
            _ => {}
        }
        let [d0, d1] = r.diameter_mm;
        if !(d0.is_finite() && d1.is_finite() && d0 > 0.0 && d0 <= d1 && d1 <= 10.0) {
            return bad(
                "rain.diameter_mm",
                format!("[{d0}, {d1}]: need 0 < min ≤ max ≤ 10 mm"),
            );
        }
        if !(r.near.is_finite() && r.near > 0.0) {
            return bad("rain.near", format!("{}: must be above 0 metres", r.near));
        }
        if !(r.far.is_finite() && r.far > r.near && r.far <= 1e5) {
            return bad(
                "rain.far",
                format!(
                    "{}: must be above near ({}) and at most 1e5 m",
                    r.far, r.near
                ),
            );
        }
        if let Some([w, h]) = r.extent
            && !(w.is_finite() && h.is_finite() && w > 0.0 && h > 0.0 && w <= 1e5 && h <= 1e5)
        {
            return bad(
                "rain.extent",
                format!("[{w}, {h}]: width and height must be above 0 and at most 1e5 m"),
            );
        }
        if !(r.speed_scale.is_finite() && r.speed_scale >= 0.0 && r.speed_scale <= 100.0) {
            return bad(
                "rain.speed_scale",
                format!("{}: must be between 0 and 100", r.speed_scale),
            );
        }

        Ok(())
    }
}
