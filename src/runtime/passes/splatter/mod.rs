//! `[effects.splatter]`: splatter mattes on the ground (docs/math.md §6), a layer pass: its
//! quads are drawn into the rain layer before the rain, with the rain's stroke pipeline
//! and its own atlas (`passes/rain/gpu.rs`, a [`StrokeSet`] of its own). The table is
//! `table.rs`; the field (where the splatters are, frame by frame: the CPU twin's input)
//! `field.rs`. Declared from the mattes' headers; the mattes are decoded, and the ground
//! found in frame 0's depth when `height` is not given, only by [`Pass::load`].
//!
//! [`StrokeSet`]: crate::runtime::passes::rain::gpu::StrokeSet

pub(crate) mod field;
pub(crate) mod table;

pub use field::{
    DEPTH_BIAS, MAX_SPLATTERS, MIN_COVERAGE, REFERENCE_DENSITY, Splatters, ground_height, load_set,
    set_size,
};
pub use table::SplatterSpec;

use crate::pack::Atlas;
use crate::runtime::error::RuntimeError;
use crate::runtime::frames::{depth_header, first_depth};
use crate::runtime::gpu::Resource;
use crate::runtime::gpu::StrokeLabels;
use crate::runtime::pass::{Context, Effect, LayerPass, Pass};
use crate::runtime::passes::rain::gpu::stroke_set_resources;
use crate::runtime::scene::Depth;
use crate::runtime::sim::{Camera, Quad};
use std::path::PathBuf;

/// The labels of the splatters' stroke set.
const LABELS: StrokeLabels = StrokeLabels {
    params: "splatter params",
    atlas: "splatter atlas",
    instances: "splatter instances",
    colours: "splatter colours",
};

/// The pass: the field, and what it loads (the mattes' atlas; the ground, when `height`
/// is not given).
pub struct SplatterPass {
    pub field: Splatters,
    /// The ground was given (`height`), not found in the depth.
    height_given: bool,
    mattes: Option<PathBuf>,
    /// The atlas's size from the mattes' headers, in pixels.
    atlas_size: [u32; 2],
    /// Loaded by [`Pass::load`].
    atlas: Atlas,
}

impl Effect for SplatterSpec {
    fn declare(&self, ctx: &Context) -> Result<Box<dyn Pass>, RuntimeError> {
        let (cells, atlas_size) = set_size(self.mattes.as_deref())?;
        if self.height.is_none() {
            // The ground will be found in frame 0's depth: its header must fit the camera.
            depth_header(ctx.depth, ctx.width, ctx.height, no_depth)?;
        }
        Ok(Box::new(SplatterPass {
            field: Splatters::new(self, ctx.rain, self.height.unwrap_or(f64::NAN), cells),
            height_given: self.height.is_some(),
            mattes: self.mattes.clone(),
            atlas_size,
            atlas: Atlas::from_mattes(&[], 1, 1, 1),
        }))
    }
}

fn no_depth() -> RuntimeError {
    RuntimeError::Input {
        path: "[depth]".into(),
        message: "effects.splatter.height: not given, and no [depth] to find it".into(),
    }
}

fn depth_path(depth: &Depth) -> PathBuf {
    match depth {
        Depth::Image { path, .. } | Depth::Folder { path, .. } => path.clone(),
        Depth::None => "[depth]".into(),
    }
}

impl Pass for SplatterPass {
    fn detail(&self) -> String {
        let s = &self.field;
        let ground = if self.height_given {
            format!("ground {:.2} m below", s.height_m)
        } else {
            "ground from the depth's frame 0".to_string()
        };
        format!(
            "{} live, {:.3} m across, {} s, {ground}, {} mattes",
            s.count, s.size_m, s.lifetime_s, s.cells
        )
    }

    fn resources(&self) -> Vec<Resource> {
        let [w, h] = self.atlas_size;
        stroke_set_resources(LABELS, 4 * w.max(1) as u64 * h.max(1) as u64).to_vec()
    }

    fn load(&mut self, ctx: &Context) -> Result<(), RuntimeError> {
        let (atlas, cells) = load_set(self.mattes.as_deref())?;
        self.atlas = atlas;
        self.field.cells = cells;
        if !self.height_given {
            let d = first_depth(ctx.depth, ctx.width, ctx.height, no_depth)?;
            self.field.height_m =
                ground_height(&d, ctx.camera).ok_or_else(|| RuntimeError::Input {
                    path: depth_path(ctx.depth),
                    message: "effects.splatter.height: the depth map shows no ground \
                              below the camera in its bottom quarter; give height"
                        .into(),
                })?;
        }
        Ok(())
    }

    fn layer(&self) -> Option<&dyn LayerPass> {
        Some(self)
    }
}

impl LayerPass for SplatterPass {
    fn quads(&self, camera: &Camera, frame: u64) -> Vec<Quad> {
        self.field.quads(camera, frame)
    }

    fn atlas(&self) -> &Atlas {
        &self.atlas
    }

    fn labels(&self) -> StrokeLabels {
        LABELS
    }

    fn count(&self) -> u64 {
        self.field.count
    }
}
