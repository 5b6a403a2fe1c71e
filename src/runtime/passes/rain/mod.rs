//! The rain pass (always in the plan, after the registry's passes): the strokes, far to
//! near, over the layer passes' quads, into the rain layer. Its CPU twin is `twin.rs`, its
//! GPU side `gpu.rs` (`shaders/rain.wgsl`). It carries the riders: `[effects.depth_clip]`
//! (its table is `table.rs`: fragments behind the plate's depth are discarded, the
//! layers' too), `[effects.wind]` (the simulation moves the particles; no resource) and
//! the fog's veil (α × exp(−ε z), `passes/fog`).

#[cfg(feature = "bench-bare")]
pub(crate) mod bare;
pub mod gpu;
pub(crate) mod pipeline;
pub(crate) mod table;
pub(crate) mod twin;

use crate::pack::Pack;
use crate::runtime::gpu::Resource;
use crate::runtime::lighting::Prt;
use crate::runtime::pass::{PassId, PassPlan};
use gpu::{RAIN_LABELS, atlas_bytes, stroke_set_resources};

/// The rain pass as declared.
#[derive(Clone, Debug, PartialEq)]
pub struct RainPass {
    pub width: u32,
    pub height: u32,
    pub drops: u64,
    pub strokes: usize,
    pub prt: Prt,
    /// `[effects.depth_clip]`: the depth texture is the frame's size (else 1×1).
    pub depth_clip: bool,
    /// Bytes of the colour cube (table PRT) or of its 16-byte placeholder.
    table_bytes: u64,
    /// SH bands of the colour weights.
    bands: u32,
    /// Its own stroke set: parameters, atlas, instances and colours.
    set: [Resource; 4],
}

impl RainPass {
    pub fn new(
        pack: &Pack,
        width: u32,
        height: u32,
        drops: u64,
        prt: Prt,
        depth_clip: bool,
    ) -> RainPass {
        let res = pack.light.table.resolution as u64;
        // TransferTable::bordered: each face with a one-texel border, R, G, B, 0 per texel.
        let table_bytes = match prt {
            Prt::Table if res > 0 => (res + 2).pow(2) * 6 * 16,
            _ => 16,
        };
        RainPass {
            width,
            height,
            drops,
            strokes: pack.manifest.strokes.len(),
            prt,
            depth_clip,
            table_bytes,
            bands: pack.light.optics.bands,
            set: stroke_set_resources(RAIN_LABELS, atlas_bytes(&pack.atlas)),
        }
    }

    /// Everything the pass allocates on the GPU (`gpu.rs` allocates from this list).
    pub fn resources(&self) -> Vec<Resource> {
        let (w, h) = (self.width as u64, self.height as u64);
        let (dw, dh) = if self.depth_clip { (w, h) } else { (1, 1) };
        let bands = self.bands as u64;
        let [params, atlas, instances, colours] = self.set.clone();
        let mut v = vec![
            Resource::pipeline("rain.wgsl:cs_colors"),
            Resource::pipeline("rain.wgsl:vs_main/fs_main"),
        ];
        #[cfg(feature = "bench-bare")]
        v.push(Resource::pipeline(bare::LABEL));
        v.extend([
            params,
            Resource::buffer("colour cube", self.table_bytes),
            Resource::buffer("colour weights", (bands * bands).max(1) * 16),
            atlas,
            Resource::texture("depth", dw * dh * 4),
            Resource::texture("rain layer", w * h * 8),
            Resource::buffer("readback", (w * 8).div_ceil(256) * 256 * h),
            instances,
            colours,
        ]);
        v
    }

    /// Its plan entry; `riders`: the effects it carries, in words.
    pub fn plan(&self, riders: Vec<&'static str>) -> PassPlan {
        PassPlan {
            id: PassId::Rain,
            detail: format!(
                "{} drops, {} PRT, {} strokes",
                self.drops,
                match self.prt {
                    Prt::Table => "table",
                    Prt::ClosedForm => "closed-form",
                },
                self.strokes
            ),
            effects: riders,
            resources: self.resources(),
        }
    }
}
