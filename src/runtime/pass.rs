//! The seam between the renderer and its passes (docs/math.md §6): what a pass is.
//!
//! A pass is one module, `passes/X/`: its `[effects.X]` table (`table.rs`), its CPU twin,
//! its GPU code, its WGSL (in `shaders/`, included by the module) and the resources it
//! allocates, declared once by [`Pass::resources`]. The plan lists those declarations, the
//! GPU allocates from them ([`crate::runtime::gpu::Alloc`], which refuses anything
//! undeclared) and reports what it made. A pass is declared from the scene without reading
//! any pixel ([`Effect::declare`]: `--plan`), and loads its pixel data, if any, only
//! before rendering ([`Pass::load`]).
//!
//! Kinds of pass: a plate pass ([`PlatePass`]) changes the plate before the rain is laid
//! over it; a layer pass ([`LayerPass`]) draws its own quads into the rain layer before
//! the rain. The rain and the composite always run (`passes/rain`, `passes/composite.rs`).

use crate::pack::Atlas;
use crate::runtime::error::RuntimeError;
use crate::runtime::gpu::StrokeLabels;
use crate::runtime::gpu::{Alloc, GpuError, Resource};
use crate::runtime::plate_chain::{PlateBuilder, Stage};
use crate::runtime::scene::Depth;
use crate::runtime::sim::{Camera, Quad, Rain};
use ndarray::{Array2, Array3};

macro_rules! pass_ids {
    (
        passes: [$($key:ident $id:ident $table:path,)*],
        riders: [$($rkey:ident $rtable:path,)*],
    ) => {
        /// A pass of the plan: the registry's passes (`passes/list.rs`), then the rain and
        /// the composite, in plan order.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
        #[serde(rename_all = "snake_case")]
        pub enum PassId {
            $($id,)*
            Rain,
            Composite,
        }

        impl PassId {
            pub fn name(self) -> &'static str {
                match self {
                    $(PassId::$id => stringify!($key),)*
                    PassId::Rain => "rain",
                    PassId::Composite => "composite",
                }
            }
        }
    };
}

crate::runtime::passes::list::effects!(pass_ids);

/// A pass in the plan: what it does and what it allocates.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PassPlan {
    pub id: PassId,
    /// Its settings in words.
    pub detail: String,
    /// The declared effects it carries (`depth_clip`, `wind` and the fog's veil ride on
    /// `rain`).
    pub effects: Vec<&'static str>,
    pub resources: Vec<Resource>,
}

/// What a pass may read when it is declared and when it loads: the frame size, the
/// simulation, the environment, and where the plate's depth comes from.
pub struct Context<'a> {
    pub width: u32,
    pub height: u32,
    pub camera: &'a Camera,
    pub rain: &'a Rain,
    /// The environment's SH (the fog's default colour).
    pub env_sh: &'a [[f32; 3]],
    pub depth: &'a Depth,
}

/// An `[effects.X]` table that is a pass of its own: implemented by the table's type in
/// the pass's module, so the registry turns each table given into its pass.
pub trait Effect {
    /// The pass this table asks for, from the scene and the headers of its files (no
    /// pixel is decoded: `render --plan` runs only this).
    fn declare(&self, ctx: &Context) -> Result<Box<dyn Pass>, RuntimeError>;
}

/// A pass, declared (see the module doc).
pub trait Pass: Send + Sync {
    /// Its settings in words (the plan's line).
    fn detail(&self) -> String;

    /// Everything it allocates on the GPU, declared once.
    fn resources(&self) -> Vec<Resource>;

    /// Reads the pixel data it needs (mattes, a reference image, a depth) before the
    /// first frame; never run for the plan.
    fn load(&mut self, _ctx: &Context) -> Result<(), RuntimeError> {
        Ok(())
    }

    /// The plate pass, if it is one.
    fn plate(&self) -> Option<&dyn PlatePass> {
        None
    }

    /// The layer pass, if it is one.
    fn layer(&self) -> Option<&dyn LayerPass> {
        None
    }

    /// What it does to the strokes of the rain pass, if it rides on it.
    fn rider(&self) -> Option<&dyn RainRider> {
        None
    }
}

/// A pass that also acts on the rain pass's strokes (and the layer passes' quads) before
/// they are drawn, declared by the pass (fog's veil); the plan lists it on the rain pass.
pub trait RainRider {
    /// What it adds to the rain pass, in words.
    fn name(&self) -> &'static str;
    /// Applied to the quads of the rain and of the layers before they are drawn.
    fn veil(&self, quads: &mut [Quad]);
}

/// A pass over the plate (compute on the GPU, in the plan's order; `runtime::plate_chain`).
pub trait PlatePass {
    /// The CPU twin: the pass applied to a linear RGB plate `(h, w, 3)` in place.
    fn apply(
        &self,
        plate: &mut Array3<f32>,
        depth: Option<&Array2<f32>>,
    ) -> Result<(), RuntimeError>;

    /// Its steps of the GPU's plate chain, allocated through `alloc`.
    fn gpu(&self, b: &mut PlateBuilder, alloc: &mut Alloc) -> Result<Stage, GpuError>;

    /// True when every frame's depth must be read for it (`apply` is then given one).
    fn reads_depth(&self) -> bool {
        false
    }
}

/// A pass whose own quads are drawn into the rain layer before the rain, with the stroke
/// pipeline and its own atlas (splatters).
pub trait LayerPass {
    /// Its quads of frame `frame`, far to near.
    fn quads(&self, camera: &Camera, frame: u64) -> Vec<Quad>;
    /// The atlas its quads are drawn from (loaded by [`Pass::load`]).
    fn atlas(&self) -> &Atlas;
    /// The labels of its stroke resources (declared in [`Pass::resources`]).
    fn labels(&self) -> StrokeLabels;
    /// How many quads it may draw a frame at most (the memory budget).
    fn count(&self) -> u64;
}
