//! `[effects.splatter]`: the table (the pass is `passes/splatter`).

use crate::runtime::scene::table::{Context, Invalid, Table, bad};
use serde::Deserialize;
use std::path::PathBuf;

#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SplatterSpec {
    /// Ground plane, metres below the camera; default: estimated from the depth map.
    #[serde(default)]
    pub height: Option<f64>,
    /// A folder of greyscale PNG mattes; default: the built-in set (data/splatters).
    #[serde(default)]
    pub mattes: Option<PathBuf>,
    /// Live splatters per m² of ground at rain magnitude 1.
    #[serde(default = "default_splat_density")]
    pub density: f64,
    /// Splatter diameter in metres at rain magnitude 1.
    #[serde(default = "default_splat_size")]
    pub size_m: f64,
    /// How long one splatter lives (seconds); it fades out linearly.
    #[serde(default = "default_splat_life")]
    pub lifetime_s: f64,
    /// Peak opacity of a fresh splatter.
    #[serde(default = "default_splat_opacity")]
    pub opacity: f64,
    /// Default: the rain's seed.
    #[serde(default)]
    pub seed: Option<u64>,
}

fn default_splat_density() -> f64 {
    2.0
}
fn default_splat_size() -> f64 {
    0.06
}
fn default_splat_life() -> f64 {
    0.08
}
fn default_splat_opacity() -> f64 {
    0.8
}

impl Table for SplatterSpec {
    fn validate(&self, ctx: &Context) -> Result<(), Invalid> {
        match self.height {
            Some(h) if !(h.is_finite() && h > 0.0 && h <= 1e4) => {
                return bad(
                    "effects.splatter.height",
                    format!("{h}: must be above 0 and at most 1e4 metres"),
                );
            }
            None if !ctx.has_depth => {
                return bad(
                    "effects.splatter.height",
                    "give the ground's height below the camera, or a [depth] to find it",
                );
            }
            _ => {}
        }
        let checks = [
            ("effects.splatter.density", self.density, 0.0, 1e4),
            ("effects.splatter.size_m", self.size_m, 1e-4, 10.0),
            ("effects.splatter.lifetime_s", self.lifetime_s, 1e-3, 100.0),
            ("effects.splatter.opacity", self.opacity, 0.0, 1.0),
        ];
        for (k, v, lo, hi) in checks {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return bad(k, format!("{v}: must be between {lo} and {hi}"));
            }
        }
        Ok(())
    }

    fn paths_mut(&mut self) -> Vec<&mut PathBuf> {
        self.mattes.iter_mut().collect()
    }
}
