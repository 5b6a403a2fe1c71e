//! Scene effects as passes (docs/math.md §6): a pass exists only when the scene asks
//! for it. The registry (`list.rs`) names every effect once; each pass is one module
//! (`passes/X/`: table, CPU twin, GPU code, WGSL, resources; see `runtime::pass`). The
//! plan (`plan.rs`) is the declared passes in order, each with the resources it
//! allocates; nothing outside the plan is created, uploaded or run per frame (a scene with
//! no `[effects]` costs what rain alone costs).
//!
//! # The order (the same on the GPU and in the CPU twin)
//!
//! ```text
//! plate ─► darken ─► blur ─► fog ─┐                         (plate passes, compute)
//!                                 ▼
//!          splatter ─► rain ─► composite: out = L + (1 − A + c·A)·B_fx
//! ```
//!
//! 1. `darken` (Starik–Werman), 2. `blur` (Gaussian), 3. `fog` over the plate with its
//!    depth: the plate-space effects, in that order, because the colour of the scene is
//!    graded first, then softened, then veiled by the fog in front of it.
//! 4. `splatter`: splatter quads on the ground, drawn first into the rain layer; they lie
//!    on the ground, behind every drop that can be seen in front of it.
//! 5. `rain`: the strokes, far to near, over the splatters. It carries `depth_clip` (its
//!    fragments behind the plate's depth are discarded, splatters' too), `wind` (particle
//!    motion, no resource), and with `fog` each stroke's and splatter's α × exp(−ε z).
//! 6. `composite` (always): the layer over the effected plate, on the host.
//!
//! A `[depth]` without `depth_clip` clips nothing: fog and splatter read it; with neither
//! it is not even loaded (the plan says so).

pub mod blur;
pub(crate) mod composite;
pub mod darken;
pub mod fog;
pub(crate) mod list;
pub(crate) mod plan;
pub mod rain;
pub mod splatter;

pub use crate::runtime::gpu::{Resource, ResourceKind};
pub use crate::runtime::pass::{PassId, PassPlan};
pub use plan::Plan;

use crate::runtime::error::RuntimeError;
use crate::runtime::pass::{Context, Effect, Pass};
use crate::runtime::scene::EffectsSpec;

/// The scene's passes, declared, in the plan's order (its rain and composite come after).
pub type Passes = Vec<(PassId, Box<dyn Pass>)>;

macro_rules! registry {
    (
        passes: [$($key:ident $id:ident $table:path,)*],
        riders: [$($rkey:ident $rtable:path,)*],
    ) => {
        /// Every pass the scene's effects ask for, declared from the scene alone (no pixel
        /// read), in the registry's order.
        pub fn declare(spec: &EffectsSpec, ctx: &Context) -> Result<Passes, RuntimeError> {
            let mut v: Passes = Vec::new();
            $(
                if let Some(t) = &spec.$key {
                    v.push((PassId::$id, <$table as Effect>::declare(t, ctx)?));
                }
            )*
            Ok(v)
        }
    };
}

crate::runtime::passes::list::effects!(registry);
