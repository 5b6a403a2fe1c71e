//! `[effects.blur]`: the table (the pass is `passes/blur`).

use crate::runtime::scene::table::{Context, Invalid, Table, bad};
use serde::Deserialize;

/// Largest `effects.blur.sigma` (pixels): a kernel of 301 taps.
pub const MAX_BLUR_SIGMA: f64 = 50.0;

#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BlurSpec {
    /// σ in pixels; the kernel radius is ⌈3σ⌉.
    pub sigma: f64,
}

impl Table for BlurSpec {
    fn validate(&self, _: &Context) -> Result<(), Invalid> {
        if !(self.sigma.is_finite() && self.sigma > 0.0 && self.sigma <= MAX_BLUR_SIGMA) {
            return bad(
                "effects.blur.sigma",
                format!(
                    "{}: must be above 0 and at most {MAX_BLUR_SIGMA} pixels",
                    self.sigma
                ),
            );
        }
        Ok(())
    }
}
