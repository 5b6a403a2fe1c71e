//! `[effects.depth_clip]`: rain fragments behind the plate's depth are discarded. It has no pass of its own: it rides on the rain pass (`passes/rain`).

use crate::runtime::scene::table::{Context, Invalid, Table, bad};
use serde::Deserialize;

/// `[effects.depth_clip]`: rain fragments deeper than the plate's surface are discarded.
#[derive(Deserialize, Clone, Debug, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct DepthClipSpec {}

impl Table for DepthClipSpec {
    fn validate(&self, ctx: &Context) -> Result<(), Invalid> {
        if !ctx.has_depth {
            return bad(
                "effects.depth_clip",
                "needs the plate's depth: add [depth] image = \"…\" or folder = \"…\"",
            );
        }
        Ok(())
    }
}
