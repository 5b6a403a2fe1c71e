//! `[lighting]`: the environment the rain is lit by, how its colour is computed, the
//! compensation c of C' = C + c·B and the strokes' opacity rule.

use super::table::{Invalid, one};
use serde::Deserialize;

/// How a stroke's α is set (`sim::strokes::project`).
#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Opacity {
    /// ∫α over the image = the drop's projected area π(f·D/2z)²; the matte is the shape.
    #[default]
    Physical,
    /// The paper's rule: the matte's own α, scaled only for sub-pixel width.
    Matte,
}

/// How the rain colour C is computed (docs/math.md §4).
#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Prt {
    /// Bilinear lookup in the pack's baked cube map of t_lm(v).
    #[default]
    Table,
    /// t_lm(v) = sqrt(4π/(2l+1)) z_l Y_lm(v), evaluated per drop.
    ClosedForm,
}

#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LightingSpec {
    /// "pack" or a path to an equirectangular panorama.
    #[serde(default = "default_env")]
    pub env: String,
    #[serde(default)]
    pub prt: Prt,
    #[serde(default = "default_c")]
    pub compensation: f64,
    #[serde(default)]
    pub opacity: Opacity,
    /// Multiplies every stroke's α (the artist's lever; the render log states it when ≠ 1).
    #[serde(default = "one")]
    pub opacity_gain: f64,
}

fn default_env() -> String {
    "pack".into()
}
fn default_c() -> f64 {
    0.7
}

impl Default for LightingSpec {
    fn default() -> Self {
        LightingSpec {
            env: default_env(),
            prt: Prt::Table,
            compensation: default_c(),
            opacity: Opacity::Physical,
            opacity_gain: 1.0,
        }
    }
}

impl LightingSpec {
    pub(super) fn validate(&self) -> Result<(), Invalid> {
        let bad = |k: &str, m: String| Err((k.to_string(), m));
        let l = self;
        if !(l.compensation.is_finite() && (0.0..=10.0).contains(&l.compensation)) {
            return bad(
                "lighting.compensation",
                format!("{}: must be between 0 and 10", l.compensation),
            );
        }
        if l.env.is_empty() {
            return bad("lighting.env", "must be \"pack\" or a panorama file".into());
        }
        if !(l.opacity_gain.is_finite() && l.opacity_gain > 0.0 && l.opacity_gain <= 1e3) {
            let m = format!("{}: must be above 0 and at most 1000", l.opacity_gain);
            return bad("lighting.opacity_gain", m);
        }
        Ok(())
    }
}
