//! `[effects.darken]`: the table (the pass is `passes/darken`).

use crate::runtime::scene::table::one;
use crate::runtime::scene::table::{Context, Invalid, Table, bad};
use serde::Deserialize;
use std::path::PathBuf;

/// `out = factor · ((1 − amount)·B + amount·T(B))`, T(B) the Rec. 709 luminance Y(B), or,
/// with `reference`, B's histogram matched to the reference image's, channel by channel.
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DarkenSpec {
    /// Required without `reference`; with it, default 1 (the full transfer).
    #[serde(default)]
    pub amount: Option<f64>,
    #[serde(default = "one")]
    pub factor: f64,
    /// An image whose colour distribution the plate takes (relative to the scene file).
    #[serde(default)]
    pub reference: Option<PathBuf>,
}

impl DarkenSpec {
    /// `amount` with its default (validated: present unless `reference` is).
    pub fn amount(&self) -> f64 {
        self.amount.unwrap_or(1.0)
    }
}

impl Table for DarkenSpec {
    fn validate(&self, _: &Context) -> Result<(), Invalid> {
        if self.amount.is_none() && self.reference.is_none() {
            return bad(
                "effects.darken.amount",
                "missing: how far to move towards the luminance (0 to 1), or give \
                     reference = \"image\" for a histogram transfer",
            );
        }
        let amount = self.amount();
        if !(amount.is_finite() && (0.0..=1.0).contains(&amount)) {
            return bad(
                "effects.darken.amount",
                format!("{amount}: must be between 0 and 1"),
            );
        }
        if !(self.factor.is_finite() && (0.0..=1.0).contains(&self.factor)) {
            return bad(
                "effects.darken.factor",
                format!("{}: must be between 0 and 1", self.factor),
            );
        }
        Ok(())
    }

    fn paths_mut(&mut self) -> Vec<&mut PathBuf> {
        self.reference.iter_mut().collect()
    }
}
