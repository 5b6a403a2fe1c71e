//! `[effects.wind]`: the table. Wind has no pass of its own: it moves the particles (`sim::wind`).

use crate::runtime::scene::table::default_seed;
use crate::runtime::scene::table::{Context, Invalid, Table};
use serde::Deserialize;

/// The frame `[effects.wind].velocity` is given in.
#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WindFrame {
    /// The world: y up; yaw 0 looks along −z (the camera pose's frame).
    #[default]
    World,
    /// The camera: x right, y up, −z ahead (after pitch and roll).
    Camera,
}

/// `[effects.wind]`: a wind velocity added to the drops' fall.
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WindSpec {
    /// m/s.
    pub velocity: [f64; 3],
    #[serde(default)]
    pub frame: WindFrame,
    /// Relative gust amplitude in [0, 1]: speed × (1 + gust·g(t)), |g| ≤ 1.
    #[serde(default)]
    pub gust: f64,
    /// Typical gust period (seconds).
    #[serde(default = "default_gust_period")]
    pub gust_period_s: f64,
    #[serde(default = "default_seed")]
    pub seed: u64,
}

fn default_gust_period() -> f64 {
    4.0
}

impl Table for WindSpec {
    const FIXED_ARRAYS: &'static [(&'static str, usize)] = &[("velocity", 3)];

    fn validate(&self, ctx: &Context) -> Result<(), Invalid> {
        let bad = |k: &str, m: String| Err((k.to_string(), m));
        let has_depth = ctx.has_depth;
        let _ = has_depth;
        let w = self;
        if w.velocity.iter().any(|v| !v.is_finite()) {
            return bad(
                "effects.wind.velocity",
                format!("{:?}: every component must be a finite number", w.velocity),
            );
        }
        let speed = w.velocity.iter().map(|v| v * v).sum::<f64>().sqrt();
        if speed > 100.0 {
            return bad(
                "effects.wind.velocity",
                format!("{speed:.1} m/s: at most 100 m/s"),
            );
        }
        if !(w.gust.is_finite() && (0.0..=1.0).contains(&w.gust)) {
            return bad(
                "effects.wind.gust",
                format!("{}: must be between 0 and 1", w.gust),
            );
        }
        if !(w.gust_period_s.is_finite() && w.gust_period_s > 0.01 && w.gust_period_s <= 1e4) {
            return bad(
                "effects.wind.gust_period_s",
                format!("{}: must be above 0.01 and at most 1e4 s", w.gust_period_s),
            );
        }
        Ok(())
    }
}
