//! Scene effects as passes (docs/math.md §6): a pass exists only when the scene asks
//! for it. [`Plan::build`] turns a scene into the ordered list of passes that will run,
//! each with the resources it allocates; nothing outside the plan is created, uploaded or
//! run per frame (a scene with no `[effects]` costs what rain alone costs).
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
pub mod darken;
pub mod fog;
pub mod gpu;
pub mod splatter;
pub mod wind;

use crate::pack::{Atlas, Pack};
use crate::runtime::RuntimeError;
use crate::runtime::particles::{Camera, Rain};
use crate::runtime::scene::{Depth, Prt, Scene};
use ndarray::{Array2, Array3};
use std::fmt;

/// A pass of the plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PassId {
    Darken,
    Blur,
    Fog,
    Splatter,
    Rain,
    Composite,
}

impl PassId {
    pub fn name(self) -> &'static str {
        match self {
            PassId::Darken => "darken",
            PassId::Blur => "blur",
            PassId::Fog => "fog",
            PassId::Splatter => "splatter",
            PassId::Rain => "rain",
            PassId::Composite => "composite",
        }
    }
}

/// What a resource is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ResourceKind {
    Pipeline,
    Texture,
    Buffer,
}

/// One allocation a pass makes on the GPU (the CPU twin allocates the same sizes on the
/// host, per frame). `grows`: sized by the draw list, so `bytes` is its starting size.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Resource {
    pub kind: ResourceKind,
    pub label: String,
    pub bytes: u64,
    pub grows: bool,
}

impl Resource {
    pub fn new(kind: ResourceKind, label: impl Into<String>, bytes: u64) -> Resource {
        Resource {
            kind,
            label: label.into(),
            bytes,
            grows: false,
        }
    }
}

/// A pass: what it does and what it allocates.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Pass {
    pub id: PassId,
    /// Its settings in words.
    pub detail: String,
    /// The declared effects it carries (`depth_clip`, `wind` and the fog's veil ride on
    /// `rain`).
    pub effects: Vec<&'static str>,
    pub resources: Vec<Resource>,
}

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
    pub passes: Vec<Pass>,
}

/// The effects of a scene, ready to run (CPU twins' settings; the GPU builds its
/// pipelines from them).
#[derive(Clone, Debug, PartialEq)]
pub struct Effects {
    pub depth_clip: bool,
    pub darken: Option<darken::Darken>,
    pub blur: Option<blur::Blur>,
    pub fog: Option<fog::Fog>,
    pub splatter: Option<(splatter::Splatters, Atlas)>,
    pub wind: bool,
}

impl Effects {
    /// True when some pass changes the plate (it then goes through the plate passes).
    pub fn touches_plate(&self) -> bool {
        self.darken.is_some() || self.blur.is_some() || self.fog.is_some()
    }

    /// True when frames need their depth read.
    pub fn needs_depth(&self) -> bool {
        self.depth_clip || self.fog.is_some()
    }

    /// The CPU twin of the plate passes, in the plan's order.
    pub fn apply_plate(
        &self,
        plate: &mut Array3<f32>,
        depth: Option<&Array2<f32>>,
    ) -> Result<(), RuntimeError> {
        if let Some(d) = &self.darken {
            d.apply(plate);
        }
        if let Some(b) = &self.blur {
            b.apply(plate);
        }
        if let Some(f) = &self.fog {
            let depth = depth.ok_or_else(|| RuntimeError::Frame {
                index: 0,
                message: "effects.fog needs the plate's depth, and none was given".into(),
            })?;
            f.apply(plate, depth);
        }
        Ok(())
    }
}

fn buffer(label: &str, bytes: u64) -> Resource {
    Resource::new(ResourceKind::Buffer, label, bytes)
}

fn growing(label: &str, bytes: u64) -> Resource {
    Resource {
        grows: true,
        ..buffer(label, bytes)
    }
}

/// Bytes of a plate on the GPU: 3 f32 per pixel.
pub fn plate_bytes(width: u32, height: u32) -> u64 {
    width as u64 * height as u64 * 12
}

/// Bytes of the histogram-transfer table on the GPU (`shaders/darken.wgsl` cs_match): a
/// 4-float header, then per channel up to one `from` and one `to` value per pixel.
pub fn darken_lut_bytes(width: u32, height: u32) -> u64 {
    (4 + 6 * width as u64 * height as u64) * 4
}

/// The starting capacity of an instance buffer (quads).
pub const INSTANCE_START: u64 = 64;

impl Plan {
    /// The plan and the ready effects of a scene with a pack. Reads the splatter mattes
    /// and, for splatters without a `height`, frame 0's depth (to find the ground).
    pub fn build(
        pack: &Pack,
        scene: &Scene,
        env_sh: &[[f32; 3]],
    ) -> Result<(Plan, Effects), RuntimeError> {
        let (w, h) = (scene.camera.width, scene.camera.height);
        let camera = Camera::from_scene(scene);
        let shapes = crate::runtime::particles::stroke_shapes(pack);
        let rain = Rain::from_scene(scene, shapes.len() as u32);
        let fx = &scene.effects;
        let splatter = match &fx.splatter {
            None => None,
            Some(spec) => {
                let (atlas, cells) = splatter::load_set(spec.mattes.as_deref())?;
                let height = match spec.height {
                    Some(hm) => hm,
                    None => {
                        let d = first_depth(scene)?;
                        splatter::ground_height(&d, &camera).ok_or_else(|| RuntimeError::Input {
                            path: depth_path(scene),
                            message: "effects.splatter.height: the depth map shows no ground \
                                      below the camera in its bottom quarter; give height"
                                .into(),
                        })?
                    }
                };
                Some((splatter::Splatters::new(spec, &rain, height, cells), atlas))
            }
        };
        let darken = match &fx.darken {
            None => None,
            Some(spec) => {
                let target = match &spec.reference {
                    None => None,
                    Some(path) => {
                        let img = crate::imageio::read_rgb(
                            path,
                            crate::imageio::Encoding::Linear,
                            crate::imageio::DecodeLimits::default(),
                        )
                        .map_err(|e| RuntimeError::Input {
                            path: path.clone(),
                            message: format!("effects.darken.reference: {e}"),
                        })?;
                        Some(std::sync::Arc::new(darken::HistogramTarget::new(&img)))
                    }
                };
                Some(darken::Darken::from_spec(spec, target))
            }
        };
        let effects = Effects {
            depth_clip: fx.depth_clip.is_some(),
            darken,
            blur: fx.blur.as_ref().map(|b| blur::Blur::new(b.sigma)),
            fog: fx.fog.as_ref().map(|f| fog::Fog::from_spec(f, env_sh)),
            splatter,
            wind: fx.wind.is_some(),
        };

        let mut passes = Vec::new();
        let mut staging = effects.touches_plate();
        let mut plate_stage = |res: &mut Vec<Resource>| {
            if std::mem::take(&mut staging) {
                let pb = plate_bytes(w, h);
                res.push(buffer("plate A", pb));
                res.push(buffer("plate B", pb));
                res.push(buffer("plate readback", pb));
            }
        };
        use ResourceKind::*;
        if let Some(d) = &effects.darken {
            let mut r = if d.target.is_some() {
                vec![
                    Resource::new(Pipeline, "darken.wgsl:cs_match", 0),
                    buffer("darken params", 16),
                    buffer("darken lut", darken_lut_bytes(w, h)),
                ]
            } else {
                vec![
                    Resource::new(Pipeline, "darken.wgsl:cs_darken", 0),
                    buffer("darken params", 16),
                ]
            };
            plate_stage(&mut r);
            let towards = match &fx.darken.as_ref().and_then(|s| s.reference.as_ref()) {
                Some(p) => format!("histogram of {}", p.display()),
                None => "luminance".into(),
            };
            passes.push(Pass {
                id: PassId::Darken,
                detail: format!(
                    "amount {} towards the {towards}, factor {}",
                    d.amount, d.factor
                ),
                effects: vec!["darken"],
                resources: r,
            });
        }
        if let Some(b) = &effects.blur {
            let mut r = vec![
                Resource::new(Pipeline, "blur.wgsl:cs_blur", 0),
                buffer("blur weights", b.weights.len() as u64 * 4),
                buffer("blur params x", 16),
                buffer("blur params y", 16),
            ];
            plate_stage(&mut r);
            passes.push(Pass {
                id: PassId::Blur,
                detail: format!("σ {} px, {} taps (x then y)", b.sigma, b.weights.len()),
                effects: vec!["blur"],
                resources: r,
            });
        }
        if let Some(f) = &effects.fog {
            let mut r = vec![
                Resource::new(Pipeline, "fog.wgsl:cs_fog", 0),
                buffer("fog params", 32),
                buffer("fog depth", w as u64 * h as u64 * 4),
            ];
            plate_stage(&mut r);
            passes.push(Pass {
                id: PassId::Fog,
                detail: format!(
                    "density {} /m, colour [{:.4}, {:.4}, {:.4}]",
                    f.density, f.color[0], f.color[1], f.color[2]
                ),
                effects: vec!["fog"],
                resources: r,
            });
        }
        if let Some((s, atlas)) = &effects.splatter {
            passes.push(Pass {
                id: PassId::Splatter,
                detail: format!(
                    "{} live, {:.3} m across, {} s, ground {:.2} m below, {} mattes",
                    s.count, s.size_m, s.lifetime_s, s.height_m, s.cells
                ),
                effects: vec!["splatter"],
                resources: vec![
                    buffer("splatter params", 48),
                    Resource::new(Texture, "splatter atlas", 4 * atlas.pixels.len() as u64),
                    growing("splatter instances", INSTANCE_START * 48),
                    growing("splatter colours", INSTANCE_START * 16),
                ],
            });
        }
        let mut rain_fx = Vec::new();
        if effects.depth_clip {
            rain_fx.push("depth_clip");
        }
        if effects.wind {
            rain_fx.push("wind");
        }
        if effects.fog.is_some() {
            rain_fx.push("fog (α × exp(−ε z))");
        }
        let table_bytes = match scene.lighting.prt {
            // TransferTable::bordered: each face with a one-texel border.
            Prt::Table => (pack.light.table.resolution as u64 + 2).pow(2) * 6 * 16,
            Prt::ClosedForm => 16,
        };
        let bands = pack.light.optics.bands as u64;
        let (dw, dh) = if effects.depth_clip { (w, h) } else { (1, 1) };
        passes.push(Pass {
            id: PassId::Rain,
            detail: format!(
                "{} drops, {} PRT, {} strokes",
                rain.count,
                match scene.lighting.prt {
                    Prt::Table => "table",
                    Prt::ClosedForm => "closed-form",
                },
                shapes.len()
            ),
            effects: rain_fx,
            resources: vec![
                Resource::new(Pipeline, "rain.wgsl:cs_colors", 0),
                Resource::new(Pipeline, "rain.wgsl:vs_main/fs_main", 0),
                Resource::new(Pipeline, "rain.wgsl:vs_bare/fs_bare", 0),
                buffer("params", 48),
                buffer("colour cube", table_bytes),
                buffer("colour weights", (bands * bands).max(1) * 16),
                Resource::new(
                    Texture,
                    "atlas",
                    (4 * pack.atlas.pixels.len()).max(4) as u64,
                ),
                Resource::new(Texture, "depth", dw as u64 * dh as u64 * 4),
                Resource::new(Texture, "rain layer", w as u64 * h as u64 * 8),
                buffer("readback", (w as u64 * 8).div_ceil(256) * 256 * h as u64),
                growing("instances", INSTANCE_START * 48),
                growing("drop colours", INSTANCE_START * 16),
            ],
        });
        passes.push(Pass {
            id: PassId::Composite,
            detail: format!(
                "out = L + (1 − A + c·A)·B, c = {} (host)",
                scene.lighting.compensation
            ),
            effects: vec![],
            resources: vec![],
        });
        let depth_use = match (scene.depth(), effects.depth_clip, effects.fog.is_some()) {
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
        };
        let drops_from = match (scene.rain.count, scene.rain.rate_mm_h) {
            (None, Some(r)) => format!(
                "Marshall–Palmer at {r} mm/h: {:.1} drops/m³ over {:.1} m³, diameters {:?} mm",
                crate::runtime::particles::mp_density(r, scene.rain.diameter_mm),
                rain.volume.size.iter().product::<f64>(),
                scene.rain.diameter_mm
            ),
            (Some(_), _) => "rain.count".to_string(),
            (None, None) => format!(
                "the default count ({})",
                crate::runtime::scene::DEFAULT_DROP_COUNT
            ),
        };
        let lens = match camera.lens {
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
        };
        let opacity = match camera.opacity {
            crate::runtime::scene::Opacity::Physical => {
                "physical: each stroke's ∫α = its drop's projected area π d²/4".to_string()
            }
            crate::runtime::scene::Opacity::Matte => {
                "matte: the matte's own α (scaled below one pixel of width)".to_string()
            }
        } + &format!(", opacity_gain {}", camera.opacity_gain);
        Ok((
            Plan {
                width: w,
                height: h,
                drops: rain.count,
                drops_from,
                depth_use,
                lens,
                opacity,
                passes,
            },
            effects,
        ))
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

fn depth_path(scene: &Scene) -> std::path::PathBuf {
    match scene.depth() {
        Depth::Image { path, .. } | Depth::Folder { path, .. } => path,
        Depth::None => "[depth]".into(),
    }
}

fn first_depth(scene: &Scene) -> Result<Array2<f32>, RuntimeError> {
    let (w, h) = (scene.camera.width, scene.camera.height);
    match scene.depth() {
        Depth::Image { path, scale } => crate::runtime::load_depth(&path, scale, w, h),
        Depth::Folder { path, scale } => {
            let (files, _) = crate::clip::list_frames(&path).map_err(|e| RuntimeError::Input {
                path: path.clone(),
                message: e.to_string(),
            })?;
            let first = files.first().ok_or_else(|| RuntimeError::Input {
                path: path.clone(),
                message: "the depth folder holds no images".into(),
            })?;
            crate::runtime::load_depth(first, scale, w, h)
        }
        Depth::None => Err(RuntimeError::Input {
            path: "[depth]".into(),
            message: "effects.splatter.height: not given, and no [depth] to find it".into(),
        }),
    }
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
