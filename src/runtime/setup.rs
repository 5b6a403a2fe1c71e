//! What a render is made of before any pixel is read, shared by the renderer and
//! `render --plan`: the simulation (camera, rain, strokes), the environment the rain is
//! lit by, the scene's passes declared, and the plan. This is the boundary where the
//! scene's TOML types end: what lies below (the GPU, the passes' GPU code) gets runtime
//! types (e.g. [`crate::runtime::lighting::Prt`]).

use crate::pack::Pack;
use crate::runtime::error::{RuntimeError, input};
use crate::runtime::lighting;
use crate::runtime::pass::Context;
use crate::runtime::passes::rain::RainPass;
use crate::runtime::passes::{self, Passes, Plan};
use crate::runtime::scene::{self, Depth, FallDirection, Scene};
use crate::runtime::sim::{Camera, Rain, StrokeShape, check_drop_count, stroke_shapes};
use std::path::PathBuf;

/// A scene with a pack, declared.
pub(crate) struct Setup {
    pub camera: Camera,
    pub rain: Rain,
    pub shapes: Vec<StrokeShape>,
    /// The environment's SH: the pack's, or the scene's panorama projected.
    pub env_sh: Vec<[f32; 3]>,
    pub prt: lighting::Prt,
    pub depth: Depth,
    pub passes: Passes,
    pub plan: Plan,
}

/// The environment's SH the rain is lit by (and the fog's default colour comes from): the
/// pack's own, or `lighting.env`'s panorama projected to the pack's bands.
pub fn environment(pack: &Pack, scene: &Scene) -> Result<Vec<[f32; 3]>, RuntimeError> {
    if scene.lighting.env == "pack" {
        return Ok(pack.light.env_sh.clone());
    }
    let p = PathBuf::from(&scene.lighting.env);
    let pano = crate::light::envmap::load_panorama(&p).map_err(|e| input(&p, e))?;
    Ok(crate::light::envmap::project_equirect(
        &pano,
        pack.light.optics.bands,
    ))
}

/// The scene's `lighting.prt` as the renderer's own type.
pub(crate) fn prt(p: scene::Prt) -> lighting::Prt {
    match p {
        scene::Prt::Table => lighting::Prt::Table,
        scene::Prt::ClosedForm => lighting::Prt::ClosedForm,
    }
}

impl Setup {
    /// Declares a scene with a pack: reads the environment and the headers the passes
    /// need, never a plate, depth or matte's pixels.
    pub(crate) fn new(pack: &Pack, scene: &Scene) -> Result<Setup, RuntimeError> {
        check_drop_count(scene)?;
        let camera = Camera::from_scene(scene);
        let shapes = stroke_shapes(pack);
        let mut rain = Rain::from_scene(scene, shapes.len() as u32);
        if scene.rain.direction == FallDirection::Pack {
            rain.fall_along(&camera, pack.manifest.rain.direction_deg);
        }
        let env_sh = environment(pack, scene)?;
        let depth = scene.depth();
        let (width, height) = (scene.camera.width, scene.camera.height);
        let passes = passes::declare(
            &scene.effects,
            &Context {
                width,
                height,
                camera: &camera,
                rain: &rain,
                env_sh: &env_sh,
                depth: &depth,
            },
        )?;
        let prt = prt(scene.lighting.prt);
        let depth_clip = scene.effects.depth_clip.is_some();
        let rain_pass = RainPass::new(pack, width, height, rain.count, prt, depth_clip);
        let plan = Plan::new(scene, &camera, &rain, &passes, &rain_pass);
        Ok(Setup {
            camera,
            rain,
            shapes,
            env_sh,
            prt,
            depth,
            passes,
            plan,
        })
    }

    /// What the passes read when they load (the same as when they were declared).
    pub(crate) fn context(&self) -> Context<'_> {
        Context {
            width: self.camera.width,
            height: self.camera.height,
            camera: &self.camera,
            rain: &self.rain,
            env_sh: &self.env_sh,
            depth: &self.depth,
        }
    }
}

/// The plan of a scene with a pack, as the renderer would run it (`render --plan`): reads
/// the environment and file headers, decodes no image.
pub fn plan(pack: &Pack, scene: &Scene) -> Result<Plan, RuntimeError> {
    Setup::new(pack, scene).map(|s| s.plan)
}
