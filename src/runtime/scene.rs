//! The scene file (TOML): camera, rain, lighting, plate and depth. Every table rejects
//! unknown keys; every error names the file, the key and its line.
//!
//! ```toml
//! [camera]
//! width = 640
//! height = 480
//! hfov_deg = 36            # or [camera.intrinsics] fx, fy, cx, cy (pixels)
//! exposure_s = 0.016       # shutter open time: sets the streak length
//! fps = 24                 # frame t is at time t / fps
//! # f_number = 2.8         # depth of field (thin lens, with focus_m; default: pinhole)
//! # focus_m = 3.0
//! # sensor_width_mm = 36
//! [camera.pose]            # optional; y up, yaw 0 looks along −z
//! position = [0.0, 0.0, 0.0]
//! yaw_deg = 0.0
//! pitch_deg = 0.0
//! roll_deg = 0.0
//!
//! [rain]
//! count = 20000            # or rate_mm_h = 5 (Marshall–Palmer count and sizes)
//! diameter_mm = [0.5, 3.0]
//! near = 0.5               # the particle volume: distances along the view (metres)
//! far = 15.0
//! # extent = [w, h]        # volume width/height in metres (default: the frustum at far)
//! speed_scale = 1.0
//! seed = 1
//! direction = "physics"    # or "pack": tilted to the pack's measured screen direction
//!
//! [lighting]
//! env = "pack"             # or a panorama file (.hdr/.exr/PNG, equirectangular)
//! prt = "table"            # or "closed_form"
//! compensation = 0.7       # c in C' = C + c·B
//! opacity = "physical"     # ∫α per stroke = the drop's area π d²/4; or "matte" (the paper)
//! opacity_gain = 1.0       # the artist's lever on α (α stays ≤ 1)
//!
//! [plate]
//! frames = "plate/"        # or one image, or color = [r, g, b] (linear); a still serves
//!                          # any frame, count = N sets the default range
//!
//! [depth]                  # optional: image = "depth.exr" or folder = "depth/"
//! image = "depth.png"      # 16-bit PNG or EXR; metres = stored value × scale
//! scale = 0.001            # (16-bit PNG: the integer 0..65535; EXR: the float)
//!
//! # Scene effects (docs/math.md §6): each exists only when its table is present.
//! [effects.depth_clip]     # rain behind the plate's depth is discarded (needs [depth])
//! [effects.darken]         # Starik–Werman: mix with the luminance, then × factor
//! amount = 0.4             # 0 keeps the colour, 1 is grey
//! factor = 0.85            # optional extra darkening (default 1)
//! # reference = "grey-day.png"  # instead of the luminance: the plate's histogram matched
//! #                             # to this image's (amount then defaults to 1)
//! [effects.blur]
//! sigma = 1.5              # Gaussian σ in pixels, 0 < σ ≤ 50
//! [effects.fog]            # α_fog = 1 − exp(−density·d) (needs [depth])
//! density = 0.08           # per metre
//! # color = [r, g, b]      # default: the environment's average radiance
//! [effects.splatter]
//! height = 1.6             # ground plane, metres below the camera (default: from [depth])
//! # mattes = "my-splats/"  # greyscale PNGs; default: the built-in data/splatters set
//! [effects.wind]
//! velocity = [3.0, 0.0, 0.0]   # m/s, in the world frame (or frame = "camera")
//! gust = 0.3                   # optional relative gust amplitude, 0..1
//! ```
//!
//! A `[depth]` without `[effects.depth_clip]` does not clip the rain: it is then read only
//! by the effects that need it (fog, and splatter's ground when `height` is not given),
//! and ignored when no effect does.
//!
//! Relative paths are taken relative to the scene file's folder.

use serde::Deserialize;
use std::path::{Path, PathBuf};

/// A scene file larger than this is refused unread (a real one is a few KiB).
pub const MAX_SCENE_BYTES: u64 = 1 << 20;

/// A scene file that could not be read or is wrong.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Syntax, unknown key or wrong type, with the line toml's span gives.
    #[error("{path}: line {line}: {message}")]
    Parse {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// A value outside its range. `key` is the dotted name (`rain.count`).
    #[error("{path}: line {line}: {key}: {message}")]
    Invalid {
        path: PathBuf,
        key: String,
        line: usize,
        message: String,
    },
}

/// The parsed scene, as written (paths already resolved against the scene's folder).
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    pub camera: CameraSpec,
    #[serde(default)]
    pub rain: RainSpec,
    #[serde(default)]
    pub lighting: LightingSpec,
    pub plate: PlateSpec,
    #[serde(default)]
    pub depth: Option<DepthSpec>,
    /// The scene effects asked for (docs/math.md §6); none by default.
    #[serde(default)]
    pub effects: EffectsSpec,
}

/// `[effects.*]`: one optional table per effect. An absent table means the effect does not
/// exist for this scene (no pass, no resource, no per-frame work).
#[derive(Deserialize, Clone, Debug, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct EffectsSpec {
    #[serde(default)]
    pub depth_clip: Option<DepthClipSpec>,
    #[serde(default)]
    pub darken: Option<DarkenSpec>,
    #[serde(default)]
    pub blur: Option<BlurSpec>,
    #[serde(default)]
    pub fog: Option<FogSpec>,
    #[serde(default)]
    pub splatter: Option<SplatterSpec>,
    #[serde(default)]
    pub wind: Option<WindSpec>,
}

/// `[effects.depth_clip]`: rain fragments deeper than the plate's surface are discarded.
#[derive(Deserialize, Clone, Debug, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct DepthClipSpec {}

/// `[effects.darken]`: Starik–Werman scene colour (docs/math.md §6),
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

/// `[effects.blur]`: separable Gaussian blur of the plate.
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BlurSpec {
    /// σ in pixels; the kernel radius is ⌈3σ⌉.
    pub sigma: f64,
}

/// `[effects.fog]`: homogeneous fog over the plate, α_fog = 1 − exp(−density·d).
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FogSpec {
    /// ε in 1/m (the paper's 1.35–1.8 were in its own depth units).
    pub density: f64,
    /// Linear RGB; default the environment's average radiance e_00·Y_00.
    #[serde(default)]
    pub color: Option<[f32; 3]>,
}

/// `[effects.splatter]`: splatter mattes on a ground plane.
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SplatterSpec {
    /// Ground plane, metres below the camera; default: estimated from the depth map.
    #[serde(default)]
    pub height: Option<f64>,
    /// A folder of greyscale PNG mattes; default: the built-in set (data/splatters).
    #[serde(default)]
    pub mattes: Option<PathBuf>,
    /// Live splatters per m² of ground at rain magnitude 1.
    #[serde(default = "default_splat_density")]
    pub density: f64,
    /// Splatter diameter in metres at rain magnitude 1.
    #[serde(default = "default_splat_size")]
    pub size_m: f64,
    /// How long one splatter lives (seconds); it fades out linearly.
    #[serde(default = "default_splat_life")]
    pub lifetime_s: f64,
    /// Peak opacity of a fresh splatter.
    #[serde(default = "default_splat_opacity")]
    pub opacity: f64,
    /// Default: the rain's seed.
    #[serde(default)]
    pub seed: Option<u64>,
}

fn default_splat_density() -> f64 {
    2.0
}
fn default_splat_size() -> f64 {
    0.06
}
fn default_splat_life() -> f64 {
    0.08
}
fn default_splat_opacity() -> f64 {
    0.8
}

/// The frame `[effects.wind].velocity` is given in.
#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WindFrame {
    /// The world: y up; yaw 0 looks along −z (the camera pose's frame).
    #[default]
    World,
    /// The camera: x right, y up, −z ahead (after pitch and roll).
    Camera,
}

/// `[effects.wind]`: a wind velocity added to the drops' fall.
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WindSpec {
    /// m/s.
    pub velocity: [f64; 3],
    #[serde(default)]
    pub frame: WindFrame,
    /// Relative gust amplitude in [0, 1]: speed × (1 + gust·g(t)), |g| ≤ 1.
    #[serde(default)]
    pub gust: f64,
    /// Typical gust period (seconds).
    #[serde(default = "default_gust_period")]
    pub gust_period_s: f64,
    #[serde(default = "default_seed")]
    pub seed: u64,
}

#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum FallDirection {
    #[default]
    Physics,
    Pack,
}

/// How a stroke's α is set (particles::project).
#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Opacity {
    /// ∫α over the image = the drop's projected area π(f·D/2z)²; the matte is the shape.
    #[default]
    Physical,
    /// The paper's rule: the matte's own α, scaled only for sub-pixel width.
    Matte,
}

fn default_gust_period() -> f64 {
    4.0
}

#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    pub width: u32,
    pub height: u32,
    /// Horizontal field of view; square pixels, principal point at the centre.
    #[serde(default)]
    pub hfov_deg: Option<f64>,
    /// Pinhole intrinsics in pixels (instead of `hfov_deg`).
    #[serde(default)]
    pub intrinsics: Option<Intrinsics>,
    #[serde(default = "default_exposure")]
    pub exposure_s: f64,
    #[serde(default = "default_fps")]
    pub fps: f64,
    #[serde(default)]
    pub pose: Pose,
    /// Depth of field: the aperture's f-number; none means a pinhole.
    #[serde(default)]
    pub f_number: Option<f64>,
    /// The distance in focus, metres (needed with `f_number`).
    #[serde(default)]
    pub focus_m: Option<f64>,
    /// Sensor width in mm: with the field of view it gives the focal length in metres.
    #[serde(default = "default_sensor")]
    pub sensor_width_mm: f64,
}

fn default_sensor() -> f64 {
    36.0
}

fn default_exposure() -> f64 {
    1.0 / 60.0
}
fn default_fps() -> f64 {
    24.0
}

#[derive(Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// Camera pose in the world (y up). Yaw turns about +y (0 looks along −z, the plate
/// environment's convention), then pitch about the camera's x, then roll about its z.
#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    #[serde(default)]
    pub position: [f64; 3],
    #[serde(default)]
    pub yaw_deg: f64,
    #[serde(default)]
    pub pitch_deg: f64,
    #[serde(default)]
    pub roll_deg: f64,
}

#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RainSpec {
    #[serde(default)]
    pub count: Option<u64>,
    /// Rain rate in mm/h instead of `count`: the drop count and the diameters follow
    /// Marshall–Palmer over `diameter_mm` (docs/math.md §7).
    #[serde(default)]
    pub rate_mm_h: Option<f64>,
    #[serde(default = "default_diameter")]
    pub diameter_mm: [f64; 2],
    #[serde(default = "default_near")]
    pub near: f64,
    #[serde(default = "default_far")]
    pub far: f64,
    #[serde(default)]
    pub extent: Option<[f64; 2]>,
    #[serde(default = "one")]
    pub speed_scale: f64,
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Which way the drops fall: "physics" (down, plus any wind) or "pack" (tilted to the
    /// pack's measured screen direction, to re-render over the source plate).
    #[serde(default)]
    pub direction: FallDirection,
}

fn default_diameter() -> [f64; 2] {
    [0.5, 3.0]
}
fn default_near() -> f64 {
    0.5
}
fn default_far() -> f64 {
    15.0
}
fn one() -> f64 {
    1.0
}
fn default_seed() -> u64 {
    1
}

/// Drops when the scene gives neither `rain.count` nor `rain.rate_mm_h` (with or without a
/// `[rain]` table).
pub const DEFAULT_DROP_COUNT: u64 = 10_000;

impl Default for RainSpec {
    fn default() -> Self {
        RainSpec {
            count: None,
            rate_mm_h: None,
            diameter_mm: default_diameter(),
            near: default_near(),
            far: default_far(),
            extent: None,
            speed_scale: 1.0,
            seed: default_seed(),
            direction: FallDirection::Physics,
        }
    }
}

/// How the rain colour C is computed (docs/math.md §4).
#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Prt {
    /// Bilinear lookup in the pack's baked cube map of t_lm(v).
    #[default]
    Table,
    /// t_lm(v) = sqrt(4π/(2l+1)) z_l Y_lm(v), evaluated per drop.
    ClosedForm,
}

#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LightingSpec {
    /// "pack" or a path to an equirectangular panorama.
    #[serde(default = "default_env")]
    pub env: String,
    #[serde(default)]
    pub prt: Prt,
    #[serde(default = "default_c")]
    pub compensation: f64,
    #[serde(default)]
    pub opacity: Opacity,
    /// Multiplies every stroke's α (the artist's lever; the render log states it when ≠ 1).
    #[serde(default = "one")]
    pub opacity_gain: f64,
}

fn default_env() -> String {
    "pack".into()
}
fn default_c() -> f64 {
    0.7
}

impl Default for LightingSpec {
    fn default() -> Self {
        LightingSpec {
            env: default_env(),
            prt: Prt::Table,
            compensation: default_c(),
            opacity: Opacity::Physical,
            opacity_gain: 1.0,
        }
    }
}

#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlateSpec {
    /// A folder of frames (natural order; frame t is the t-th file, from 0), or one image:
    /// a still plate repeated for `count` frames.
    #[serde(default)]
    pub frames: Option<PathBuf>,
    /// A solid linear RGB colour instead of frames.
    #[serde(default)]
    pub color: Option<[f32; 3]>,
    /// With `color` or a still image: how many frames the shot has (default 1).
    #[serde(default)]
    pub count: Option<u64>,
}

#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DepthSpec {
    /// One depth image for every frame.
    #[serde(default)]
    pub image: Option<PathBuf>,
    /// A folder with one depth image per plate frame.
    #[serde(default)]
    pub folder: Option<PathBuf>,
    /// Metres per stored unit (16-bit PNG: per integer step; EXR: per float unit).
    #[serde(default = "one")]
    pub scale: f64,
}

/// The plate, as the renderer uses it.
#[derive(Clone, Debug, PartialEq)]
pub enum Plate {
    Frames(PathBuf),
    Color { rgb: [f32; 3], count: u64 },
}

/// The depth, as the renderer uses it.
#[derive(Clone, Debug, PartialEq)]
pub enum Depth {
    None,
    Image { path: PathBuf, scale: f64 },
    Folder { path: PathBuf, scale: f64 },
}

impl Scene {
    /// Reads and validates a scene file.
    pub fn load(path: &Path) -> Result<Scene, SceneError> {
        let text = crate::files::read_input_text(path, MAX_SCENE_BYTES).map_err(|source| {
            SceneError::Io {
                path: path.to_path_buf(),
                source,
            }
        })?;
        let mut scene = Scene::parse(&text, path)?;
        let base = path.parent().unwrap_or(Path::new("")).to_path_buf();
        scene.resolve_paths(&base);
        Ok(scene)
    }

    /// Parses and validates scene text; `path` names the file in errors. Paths stay as
    /// written.
    pub fn parse(text: &str, path: &Path) -> Result<Scene, SceneError> {
        // Array lengths first: serde's own complaint about a short array names no key.
        if let Some((key, message)) = check_array_lengths(text) {
            return Err(SceneError::Invalid {
                path: path.to_path_buf(),
                line: key_line(text, &key).unwrap_or(1),
                key,
                message,
            });
        }
        let parse_err = |e: toml::de::Error, key: String| SceneError::Parse {
            path: path.to_path_buf(),
            line: e.span().map(|s| line_of(text, s.start)).unwrap_or(1),
            // toml's message names the key only for unknown fields; the path adds it for a
            // wrong type ("rain.count: invalid type: floating point `inf`, expected u64").
            message: if key.is_empty() || key == "." || e.message().contains("unknown field") {
                e.message().trim().to_string()
            } else {
                format!("{key}: {}", e.message().trim())
            },
        };
        let de = toml::Deserializer::parse(text).map_err(|e| parse_err(e, String::new()))?;
        let scene: Scene = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            parse_err(e.into_inner(), key)
        })?;
        scene
            .validate()
            .map_err(|(key, message)| SceneError::Invalid {
                path: path.to_path_buf(),
                line: key_line(text, &key).unwrap_or(1),
                key,
                message,
            })?;
        Ok(scene)
    }

    fn resolve_paths(&mut self, base: &Path) {
        let fix = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        if let Some(p) = &mut self.plate.frames {
            fix(p);
        }
        if let Some(d) = &mut self.depth {
            if let Some(p) = &mut d.image {
                fix(p);
            }
            if let Some(p) = &mut d.folder {
                fix(p);
            }
        }
        if let Some(s) = &mut self.effects.splatter
            && let Some(p) = &mut s.mattes
        {
            fix(p);
        }
        if let Some(d) = &mut self.effects.darken
            && let Some(p) = &mut d.reference
        {
            fix(p);
        }
        if self.lighting.env != "pack" {
            let mut p = PathBuf::from(&self.lighting.env);
            fix(&mut p);
            self.lighting.env = p.to_string_lossy().into_owned();
        }
    }

    /// The plate source.
    pub fn plate(&self) -> Plate {
        match (&self.plate.frames, self.plate.color) {
            (Some(p), _) => Plate::Frames(p.clone()),
            (None, Some(rgb)) => Plate::Color {
                rgb,
                count: self.plate.count.unwrap_or(1),
            },
            (None, None) => Plate::Color {
                rgb: [0.0; 3],
                count: 1,
            },
        }
    }

    /// The depth source.
    pub fn depth(&self) -> Depth {
        match &self.depth {
            None => Depth::None,
            Some(d) => match (&d.image, &d.folder) {
                (Some(p), _) => Depth::Image {
                    path: p.clone(),
                    scale: d.scale,
                },
                (None, Some(p)) => Depth::Folder {
                    path: p.clone(),
                    scale: d.scale,
                },
                (None, None) => Depth::None,
            },
        }
    }

    /// Intrinsics in pixels: given, or from `hfov_deg` with square pixels and a centred
    /// principal point.
    pub fn intrinsics(&self) -> Intrinsics {
        let c = &self.camera;
        if let Some(k) = c.intrinsics {
            return k;
        }
        let hfov = c.hfov_deg.unwrap_or(36.0).to_radians();
        let f = 0.5 * c.width as f64 / (0.5 * hfov).tan();
        Intrinsics {
            fx: f,
            fy: f,
            cx: 0.5 * c.width as f64,
            cy: 0.5 * c.height as f64,
        }
    }

    /// The number of drops: `rain.count`, or with `rain.rate_mm_h` the Marshall–Palmer
    /// density over the diameter range times the particle volume (docs/math.md §7).
    pub fn drop_count(&self) -> u64 {
        match (self.rain.count, self.rain.rate_mm_h) {
            (Some(n), _) => n,
            (None, Some(rate)) => {
                let v = crate::runtime::particles::Volume::from_scene(self);
                let n = crate::runtime::particles::mp_density(rate, self.rain.diameter_mm)
                    * v.size.iter().product::<f64>();
                if n.is_finite() {
                    n.round() as u64
                } else {
                    u64::MAX
                }
            }
            (None, None) => DEFAULT_DROP_COUNT,
        }
    }

    fn validate_effects(&self) -> Result<(), (String, String)> {
        let bad = |k: &str, m: String| Err((k.to_string(), m));
        let e = &self.effects;
        let has_depth = self.depth.is_some();
        if e.depth_clip.is_some() && !has_depth {
            return bad(
                "effects.depth_clip",
                "needs the plate's depth: add [depth] image = \"…\" or folder = \"…\"".into(),
            );
        }
        if let Some(d) = &e.darken {
            if d.amount.is_none() && d.reference.is_none() {
                return bad(
                    "effects.darken.amount",
                    "missing: how far to move towards the luminance (0 to 1), or give \
                     reference = \"image\" for a histogram transfer"
                        .into(),
                );
            }
            let amount = d.amount();
            if !(amount.is_finite() && (0.0..=1.0).contains(&amount)) {
                return bad(
                    "effects.darken.amount",
                    format!("{amount}: must be between 0 and 1"),
                );
            }
            if !(d.factor.is_finite() && (0.0..=1.0).contains(&d.factor)) {
                return bad(
                    "effects.darken.factor",
                    format!("{}: must be between 0 and 1", d.factor),
                );
            }
        }
        if let Some(b) = &e.blur
            && !(b.sigma.is_finite() && b.sigma > 0.0 && b.sigma <= MAX_BLUR_SIGMA)
        {
            return bad(
                "effects.blur.sigma",
                format!(
                    "{}: must be above 0 and at most {MAX_BLUR_SIGMA} pixels",
                    b.sigma
                ),
            );
        }
        if let Some(f) = &e.fog {
            if !(f.density.is_finite() && f.density >= 0.0 && f.density <= 1000.0) {
                return bad(
                    "effects.fog.density",
                    format!(
                        "{}: must be between 0 and 1000 per metre (not negative)",
                        f.density
                    ),
                );
            }
            if let Some(c) = f.color
                && c.iter().any(|v| !(v.is_finite() && *v >= 0.0))
            {
                return bad(
                    "effects.fog.color",
                    format!("{c:?}: components must be finite and not negative"),
                );
            }
            if !has_depth {
                return bad(
                    "effects.fog",
                    "fog needs the plate's depth: add [depth] image = \"…\" or folder = \"…\""
                        .into(),
                );
            }
        }
        if let Some(s) = &e.splatter {
            match s.height {
                Some(h) if !(h.is_finite() && h > 0.0 && h <= 1e4) => {
                    return bad(
                        "effects.splatter.height",
                        format!("{h}: must be above 0 and at most 1e4 metres"),
                    );
                }
                None if !has_depth => {
                    return bad(
                        "effects.splatter.height",
                        "give the ground's height below the camera, or a [depth] to find it".into(),
                    );
                }
                _ => {}
            }
            let checks = [
                ("effects.splatter.density", s.density, 0.0, 1e4),
                ("effects.splatter.size_m", s.size_m, 1e-4, 10.0),
                ("effects.splatter.lifetime_s", s.lifetime_s, 1e-3, 100.0),
                ("effects.splatter.opacity", s.opacity, 0.0, 1.0),
            ];
            for (k, v, lo, hi) in checks {
                if !(v.is_finite() && v >= lo && v <= hi) {
                    return bad(k, format!("{v}: must be between {lo} and {hi}"));
                }
            }
        }
        if let Some(w) = &e.wind {
            if w.velocity.iter().any(|v| !v.is_finite()) {
                return bad(
                    "effects.wind.velocity",
                    format!("{:?}: every component must be a finite number", w.velocity),
                );
            }
            let speed = w.velocity.iter().map(|v| v * v).sum::<f64>().sqrt();
            if speed > 100.0 {
                return bad(
                    "effects.wind.velocity",
                    format!("{speed:.1} m/s: at most 100 m/s"),
                );
            }
            if !(w.gust.is_finite() && (0.0..=1.0).contains(&w.gust)) {
                return bad(
                    "effects.wind.gust",
                    format!("{}: must be between 0 and 1", w.gust),
                );
            }
            if !(w.gust_period_s.is_finite() && w.gust_period_s > 0.01 && w.gust_period_s <= 1e4) {
                return bad(
                    "effects.wind.gust_period_s",
                    format!("{}: must be above 0.01 and at most 1e4 s", w.gust_period_s),
                );
            }
        }
        Ok(())
    }

    fn validate(&self) -> Result<(), (String, String)> {
        let bad = |k: &str, m: String| Err((k.to_string(), m));
        let c = &self.camera;
        if c.width == 0 || c.height == 0 || c.width > 16_384 || c.height > 16_384 {
            return bad(
                "camera.width",
                format!(
                    "{}×{} px: width and height must be 1..=16384",
                    c.width, c.height
                ),
            );
        }
        match (c.hfov_deg, c.intrinsics) {
            (Some(_), Some(_)) => {
                return bad(
                    "camera.intrinsics",
                    "give hfov_deg or intrinsics, not both".into(),
                );
            }
            (Some(h), None) if !(h.is_finite() && h > 0.0 && h < 179.0) => {
                return bad(
                    "camera.hfov_deg",
                    format!("{h}: must be between 0 and 179 degrees"),
                );
            }
            (None, Some(k)) => {
                let ok = [k.fx, k.fy].iter().all(|v| v.is_finite() && *v > 0.0)
                    && k.cx.is_finite()
                    && k.cy.is_finite();
                if !ok {
                    return bad(
                        "camera.intrinsics",
                        format!(
                            "fx={} fy={} cx={} cy={}: fx and fy must be positive, all finite",
                            k.fx, k.fy, k.cx, k.cy
                        ),
                    );
                }
            }
            (None, None) => {
                return bad(
                    "camera.hfov_deg",
                    "the camera needs hfov_deg or [camera.intrinsics]".into(),
                );
            }
            _ => {}
        }
        if !(c.exposure_s.is_finite() && c.exposure_s >= 0.0 && c.exposure_s <= 10.0) {
            return bad(
                "camera.exposure_s",
                format!("{}: must be between 0 and 10 seconds", c.exposure_s),
            );
        }
        if !(c.fps.is_finite() && c.fps > 0.0 && c.fps <= 10_000.0) {
            return bad(
                "camera.fps",
                format!("{}: must be above 0 and at most 10000", c.fps),
            );
        }
        let p = &c.pose;
        let pose_vals = [
            p.position[0],
            p.position[1],
            p.position[2],
            p.yaw_deg,
            p.pitch_deg,
            p.roll_deg,
        ];
        if pose_vals.iter().any(|v| !v.is_finite()) {
            return bad("camera.pose", "every value must be a finite number".into());
        }
        if !(c.sensor_width_mm.is_finite() && c.sensor_width_mm > 0.0 && c.sensor_width_mm <= 1e3) {
            let m = format!("{}: must be above 0 and at most 1000 mm", c.sensor_width_mm);
            return bad("camera.sensor_width_mm", m);
        }
        match (c.f_number, c.focus_m) {
            (Some(n), _) if !(n.is_finite() && n > 0.0 && n <= 1e3) => {
                return bad(
                    "camera.f_number",
                    format!("{n}: must be above 0 and at most 1000"),
                );
            }
            (Some(_), None) => return bad("camera.f_number", "needs camera.focus_m".into()),
            (None, Some(_)) => return bad("camera.focus_m", "only with camera.f_number".into()),
            (Some(_), Some(z)) => {
                let f = self.intrinsics().fx * c.sensor_width_mm * 1e-3 / c.width as f64;
                if !(z.is_finite() && z > f && z <= 1e6) {
                    let m = format!("{z}: must be beyond the focal length ({f:.4} m), at most 1e6");
                    return bad("camera.focus_m", m);
                }
            }
            (None, None) => {}
        }

        let r = &self.rain;
        match (r.count, r.rate_mm_h) {
            (Some(_), Some(_)) => {
                return bad("rain.rate_mm_h", "give count or rate_mm_h, not both".into());
            }
            (None, Some(rate)) if !(rate.is_finite() && rate > 0.0 && rate <= 500.0) => {
                return bad(
                    "rain.rate_mm_h",
                    format!("{rate}: must be above 0 and at most 500 mm/h"),
                );
            }
            (Some(n), None) if n > MAX_PARTICLES => {
                return bad(
                    "rain.count",
                    format!("{n}: at most {MAX_PARTICLES} particles"),
                );
            }
            _ => {}
        }
        let [d0, d1] = r.diameter_mm;
        if !(d0.is_finite() && d1.is_finite() && d0 > 0.0 && d0 <= d1 && d1 <= 10.0) {
            return bad(
                "rain.diameter_mm",
                format!("[{d0}, {d1}]: need 0 < min ≤ max ≤ 10 mm"),
            );
        }
        if !(r.near.is_finite() && r.near > 0.0) {
            return bad("rain.near", format!("{}: must be above 0 metres", r.near));
        }
        if !(r.far.is_finite() && r.far > r.near && r.far <= 1e5) {
            return bad(
                "rain.far",
                format!(
                    "{}: must be above near ({}) and at most 1e5 m",
                    r.far, r.near
                ),
            );
        }
        if let Some([w, h]) = r.extent
            && !(w.is_finite() && h.is_finite() && w > 0.0 && h > 0.0 && w <= 1e5 && h <= 1e5)
        {
            return bad(
                "rain.extent",
                format!("[{w}, {h}]: width and height must be above 0 and at most 1e5 m"),
            );
        }
        if !(r.speed_scale.is_finite() && r.speed_scale >= 0.0 && r.speed_scale <= 100.0) {
            return bad(
                "rain.speed_scale",
                format!("{}: must be between 0 and 100", r.speed_scale),
            );
        }

        if let Some(rate) = r.rate_mm_h {
            let n = self.drop_count();
            if n > MAX_PARTICLES {
                let v = crate::runtime::particles::Volume::from_scene(self);
                return bad(
                    "rain.rate_mm_h",
                    format!(
                        "{rate} mm/h gives {n} drops (Marshall–Palmer, {:.1} drops/m³ over {:.0} m³); \
                         at most {MAX_PARTICLES}: lower the rate, rain.far or rain.extent",
                        crate::runtime::particles::mp_density(rate, r.diameter_mm),
                        v.size.iter().product::<f64>()
                    ),
                );
            }
        }
        self.validate_effects()?;

        let l = &self.lighting;
        if !(l.compensation.is_finite() && (0.0..=10.0).contains(&l.compensation)) {
            return bad(
                "lighting.compensation",
                format!("{}: must be between 0 and 10", l.compensation),
            );
        }
        if l.env.is_empty() {
            return bad("lighting.env", "must be \"pack\" or a panorama file".into());
        }
        if !(l.opacity_gain.is_finite() && l.opacity_gain > 0.0 && l.opacity_gain <= 1e3) {
            let m = format!("{}: must be above 0 and at most 1000", l.opacity_gain);
            return bad("lighting.opacity_gain", m);
        }

        let pl = &self.plate;
        match (&pl.frames, pl.color) {
            (Some(_), Some(_)) => {
                return bad("plate.color", "give frames or color, not both".into());
            }
            (None, None) => {
                return bad(
                    "plate",
                    "give frames = \"folder\" or color = [r, g, b]".into(),
                );
            }
            (None, Some(rgb)) if rgb.iter().any(|v| !(v.is_finite() && *v >= 0.0)) => {
                return bad(
                    "plate.color",
                    format!("{rgb:?}: components must be finite and not negative"),
                );
            }
            (Some(_), None) if pl.count.is_some() => {
                return bad(
                    "plate.count",
                    "only with color (a folder has as many frames as files)".into(),
                );
            }
            _ => {}
        }
        match pl.count {
            Some(0) => return bad("plate.count", "0: must be at least 1".into()),
            Some(n) if n > MAX_PLATE_FRAMES => {
                return bad(
                    "plate.count",
                    format!("{n}: at most {MAX_PLATE_FRAMES} frames (11 hours at 24 fps)"),
                );
            }
            _ => {}
        }
        if let Some(d) = &self.depth {
            match (&d.image, &d.folder) {
                (Some(_), Some(_)) => {
                    return bad("depth.folder", "give image or folder, not both".into());
                }
                (None, None) => {
                    return bad(
                        "depth",
                        "give image = \"file\" or folder = \"dir\" (or drop [depth])".into(),
                    );
                }
                _ => {}
            }
            if !(d.scale.is_finite() && d.scale > 0.0) {
                return bad("depth.scale", format!("{}: must be above 0", d.scale));
            }
        }
        Ok(())
    }
}

/// Largest `effects.blur.sigma` (pixels): a kernel of 301 taps.
pub const MAX_BLUR_SIGMA: f64 = 50.0;

/// Most frames a colour or still plate may be given.
pub const MAX_PLATE_FRAMES: u64 = 1_000_000;

/// Most particles a scene may ask for (a 64 MiB instance buffer at most).
pub const MAX_PARTICLES: u64 = 1_000_000;

/// 1-based line of byte offset `pos`.
fn line_of(text: &str, pos: usize) -> usize {
    text.as_bytes()[..pos.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// Line of the dotted key (or of its closest existing parent) in the document.
/// Keys holding fixed-length arrays, with their length. serde reads the first N elements
/// of a longer TOML array and ignores the rest, so the length is checked on the document.
const FIXED_ARRAYS: [(&str, usize); 6] = [
    ("camera.pose.position", 3),
    ("rain.diameter_mm", 2),
    ("rain.extent", 2),
    ("plate.color", 3),
    ("effects.fog.color", 3),
    ("effects.wind.velocity", 3),
];

/// The first key of [`FIXED_ARRAYS`] whose array has another length, with its message.
fn check_array_lengths(text: &str) -> Option<(String, String)> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    'keys: for (key, n) in FIXED_ARRAYS {
        let mut table = doc.get_ref();
        let parts: Vec<&str> = key.split('.').collect();
        for (i, part) in parts.iter().enumerate() {
            let Some((_, v)) = table.iter().find(|(k, _)| k.get_ref().as_ref() == *part) else {
                continue 'keys;
            };
            if i + 1 == parts.len() {
                if let Some(a) = v.get_ref().as_array()
                    && a.len() != n
                {
                    return Some((
                        key.to_string(),
                        format!("{} values given; exactly {n} are needed", a.len()),
                    ));
                }
                continue 'keys;
            }
            match v.get_ref().as_table() {
                Some(t) => table = t,
                None => continue 'keys,
            }
        }
    }
    None
}

fn key_line(text: &str, key: &str) -> Option<usize> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut table = doc.get_ref();
    let mut line = None;
    for part in key.split('.') {
        let (k, v) = table.iter().find(|(k, _)| k.get_ref().as_ref() == part)?;
        line = Some(line_of(text, k.span().start));
        match v.get_ref().as_table() {
            Some(t) => table = t,
            None => break,
        }
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[camera]
width = 160
height = 120
hfov_deg = 40

[rain]
count = 100

[plate]
color = [0.1, 0.2, 0.3]
"#;

    #[test]
    fn defaults_fill_in() {
        let s = Scene::parse(GOOD, Path::new("s.toml")).unwrap();
        assert_eq!(s.rain.count, Some(100));
        assert_eq!(s.lighting.compensation, 0.7);
        assert_eq!(s.lighting.prt, Prt::Table);
        assert_eq!(s.depth(), Depth::None);
        // f = (w/2)/tan(hfov/2), by hand: 80 / tan(20°) = 219.80
        assert!((s.intrinsics().fx - 219.7985).abs() < 1e-3);
    }

    #[test]
    fn unknown_key_names_key_and_line() {
        let text = GOOD.replace("count = 100", "count = 100\ncolour = 3");
        let e = Scene::parse(&text, Path::new("s.toml")).unwrap_err();
        let m = e.to_string();
        assert!(m.contains("colour") && m.contains("line 9"), "{m}");
    }

    #[test]
    fn range_errors_name_key_and_line() {
        let text = GOOD.replace("hfov_deg = 40", "hfov_deg = 400");
        let m = Scene::parse(&text, Path::new("s.toml"))
            .unwrap_err()
            .to_string();
        assert!(m.contains("camera.hfov_deg") && m.contains("line 5"), "{m}");
        let text = GOOD.replace("count = 100", "count = 100\nfar = -2");
        let m = Scene::parse(&text, Path::new("s.toml"))
            .unwrap_err()
            .to_string();
        assert!(m.contains("rain.far") && m.contains("line 9"), "{m}");
    }
}
