//! The registry of scene effects: every `[effects.X]` table, once. The scene's
//! `EffectsSpec` (one optional table each), the pass ids and the plan's pass list are all
//! generated from this list, so adding an effect is its folder, one line here and its row
//! in the effects table of docs/scenes.md.
//!
//! `passes`: the effects that are a pass of their own, in plan order (after them come the
//! rain and the composite): `key Id table`, the key its `[effects.key]` table, `Id` its
//! [`PassId`](crate::runtime::pass::PassId) variant, the table's type (its folder's
//! `table.rs`; the module `passes::key` implements `pass::Effect` for it). `riders`: the
//! effects without a pass of their own, read by the rain pass or the simulation.

/// Calls `$then!` with the list.
macro_rules! effects {
    ($then:ident) => {
        $then! {
            passes: [
                darken Darken crate::runtime::passes::darken::table::DarkenSpec,
                blur Blur crate::runtime::passes::blur::table::BlurSpec,
                fog Fog crate::runtime::passes::fog::table::FogSpec,
                splatter Splatter crate::runtime::passes::splatter::table::SplatterSpec,
            ],
            riders: [
                depth_clip crate::runtime::passes::rain::table::DepthClipSpec,
                wind crate::runtime::sim::wind::table::WindSpec,
            ],
        }
    };
}
pub(crate) use effects;
