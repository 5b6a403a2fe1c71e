//! `[effects.fog]`: the table (the pass is `passes/fog`).

use crate::runtime::scene::table::{Context, Invalid, Table, bad};
use serde::Deserialize;

#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FogSpec {
    /// ε in 1/m (the paper's 1.35–1.8 were in its own depth units).
    pub density: f64,
    /// Linear RGB; default the environment's average radiance e_00·Y_00.
    #[serde(default)]
    pub color: Option<[f32; 3]>,
}

impl Table for FogSpec {
    const FIXED_ARRAYS: &'static [(&'static str, usize)] = &[("color", 3)];

    fn validate(&self, ctx: &Context) -> Result<(), Invalid> {
        if !(self.density.is_finite() && self.density >= 0.0 && self.density <= 1000.0) {
            return bad(
                "effects.fog.density",
                format!(
                    "{}: must be between 0 and 1000 per metre (not negative)",
                    self.density
                ),
            );
        }
        if let Some(c) = self.color
            && c.iter().any(|v| !(v.is_finite() && *v >= 0.0))
        {
            return bad(
                "effects.fog.color",
                format!("{c:?}: components must be finite and not negative"),
            );
        }
        if !ctx.has_depth {
            return bad(
                "effects.fog",
                "fog needs the plate's depth: add [depth] image = \"…\" or folder = \"…\"",
            );
        }
        Ok(())
    }
}
