//! The plan: the passes a scene runs, in order, each with the resources it allocates, and
//! what the render is made of in words (drops, depth, lens, opacity). It is derived from
//! the declared passes alone, so `render --plan` and the renderer print the same, and
//! decodes nothing.

use crate::runtime::gpu::{Resource, ResourceKind};
use crate::runtime::pass::{Pass, PassId, PassPlan};
use crate::runtime::passes::composite;
use crate::runtime::passes::rain::RainPass;
use crate::runtime::plate_chain;
use crate::runtime::scene::{Depth, Opacity, Scene};
use crate::runtime::sim::{Camera, Rain, mp_density};
use std::fmt;

/// The passes that will run, in order.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Plan {
    pub width: u32,
    pub height: u32,
    /// Drops in the particle volume.
    pub drops: u64,
    /// How the count came about (e.g. Marshall–Palmer at a rate).
    pub drops_from: String,
    /// What the depth is used for, in words.
    pub depth_use: String,
    /// The lens (pinhole, or depth of field's thin lens) and the strokes' opacity rule.
    pub lens: String,
    pub opacity: String,
    pub passes: Vec<PassPlan>,
}

impl Plan {
    /// The plan of a scene's declared passes (`passes`, in order), its rain and its
    /// composite. The plate chain's buffers belong to the first plate pass.
    pub fn new(
        scene: &Scene,
        camera: &Camera,
        rain: &Rain,
        passes: &[(PassId, Box<dyn Pass>)],
        rain_pass: &RainPass,
    ) -> Plan {
        let (w, h) = (scene.camera.width, scene.camera.height);
        let mut chain = Some(plate_chain::resources(w, h));
        let mut entries: Vec<PassPlan> = passes
            .iter()
            .map(|(id, p)| {
                let mut resources = p.resources();
                if p.plate().is_some() {
                    resources.extend(chain.take().unwrap_or_default());
                }
                PassPlan {
                    id: *id,
                    detail: p.detail(),
                    effects: vec![id.name()],
                    resources,
                }
            })
            .collect();
        let fx = &scene.effects;
        let mut riders = Vec::new();
        if fx.depth_clip.is_some() {
            riders.push("depth_clip");
        }
        if fx.wind.is_some() {
            riders.push("wind");
        }
        riders.extend(
            passes
                .iter()
                .filter_map(|(_, p)| p.rider().map(|r| r.name())),
        );
        entries.push(rain_pass.plan(riders));
        entries.push(composite::plan(scene.lighting.compensation));
        let fogged = passes
            .iter()
            .any(|(_, p)| p.plate().is_some_and(|pp| pp.reads_depth()));
        Plan {
            width: w,
            height: h,
            drops: rain.count,
            drops_from: drops_from(scene, rain),
            depth_use: depth_use(scene, fogged),
            lens: lens(scene, camera),
            opacity: opacity(camera),
            passes: entries,
        }
    }

    /// The pass ids, in order.
    pub fn ids(&self) -> Vec<PassId> {
        self.passes.iter().map(|p| p.id).collect()
    }

    pub fn has(&self, id: PassId) -> bool {
        self.passes.iter().any(|p| p.id == id)
    }

    /// Every resource of every pass, with its pass.
    pub fn resources(&self) -> Vec<(PassId, &Resource)> {
        self.passes
            .iter()
            .flat_map(|p| p.resources.iter().map(move |r| (p.id, r)))
            .collect()
    }
}

/// What the depth is used for, in words; `fogged`: a pass reads every frame's depth.
fn depth_use(scene: &Scene, fogged: bool) -> String {
    let fx = &scene.effects;
    match (scene.depth(), fx.depth_clip.is_some(), fogged) {
        (Depth::None, _, _) => "none".to_string(),
        (_, clip, fogged) => {
            let mut uses = Vec::new();
            if clip {
                uses.push("depth_clip");
            }
            if fogged {
                uses.push("fog");
            }
            if fx.splatter.as_ref().is_some_and(|s| s.height.is_none()) {
                uses.push("splatter ground (frame 0)");
            }
            if uses.is_empty() {
                "given but unused: no effect reads it (add [effects.depth_clip] to clip \
                 the rain)"
                    .to_string()
            } else {
                uses.join(", ")
            }
        }
    }
}

/// How the drop count came about.
fn drops_from(scene: &Scene, rain: &Rain) -> String {
    match (scene.rain.count, scene.rain.rate_mm_h) {
        (None, Some(r)) => format!(
            "Marshall–Palmer at {r} mm/h: {:.1} drops/m³ over {:.1} m³, diameters {:?} mm",
            mp_density(r, scene.rain.diameter_mm),
            rain.volume.size.iter().product::<f64>(),
            scene.rain.diameter_mm
        ),
        (Some(_), _) => "rain.count".to_string(),
        (None, None) => format!(
            "the default count ({})",
            crate::runtime::scene::DEFAULT_DROP_COUNT
        ),
    }
}

/// The lens in words: a pinhole, or depth of field's thin lens and its blur at near and far.
fn lens(scene: &Scene, camera: &Camera) -> String {
    match camera.lens {
        None => "pinhole (no camera.f_number): no depth of field is computed".to_string(),
        Some(l) => format!(
            "thin lens f = {:.1} mm at f/{}, focus {} m: circle of confusion {:.1} px at {} m, \
             {:.1} px at {} m",
            l.focal_m * 1e3,
            l.f_number,
            l.focus_m,
            l.coc_px(scene.rain.near),
            scene.rain.near,
            l.coc_px(scene.rain.far),
            scene.rain.far
        ),
    }
}

/// The strokes' opacity rule in words.
fn opacity(camera: &Camera) -> String {
    let rule = match camera.opacity {
        Opacity::Physical => {
            "physical: each stroke's ∫α = its drop's projected area π d²/4".to_string()
        }
        Opacity::Matte => "matte: the matte's own α (scaled below one pixel of width)".to_string(),
    };
    format!("{rule}, opacity_gain {}", camera.opacity_gain)
}

impl fmt::Display for Plan {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "plan: {}×{}, {} drops ({})",
            self.width, self.height, self.drops, self.drops_from
        )?;
        writeln!(f, "depth: {}", self.depth_use)?;
        writeln!(f, "lens: {}", self.lens)?;
        writeln!(f, "opacity: {}", self.opacity)?;
        writeln!(
            f,
            "passes in order, with their GPU allocations (the CPU twin allocates the same \
             sizes on the host):"
        )?;
        for (i, p) in self.passes.iter().enumerate() {
            write!(f, "{}. {:<9} {}", i + 1, p.id.name(), p.detail)?;
            if !p.effects.is_empty() && p.effects != [p.id.name()] {
                write!(f, "  [with {}]", p.effects.join(", "))?;
            }
            writeln!(f)?;
            for r in &p.resources {
                let kind = match r.kind {
                    ResourceKind::Pipeline => "pipeline",
                    ResourceKind::Texture => "texture",
                    ResourceKind::Buffer => "buffer",
                };
                if r.kind == ResourceKind::Pipeline {
                    writeln!(f, "     {kind:<8} {}", r.label)?;
                } else {
                    writeln!(
                        f,
                        "     {kind:<8} {:<22} {} B{}",
                        r.label,
                        r.bytes,
                        if r.grows {
                            " (grows with the draw list)"
                        } else {
                            ""
                        }
                    )?;
                }
            }
        }
        Ok(())
    }
}
