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
//! [camera.pose]            # optional; y up, yaw 0 looks along −z
//! position = [0.0, 0.0, 0.0]
//! yaw_deg = 0.0
//! pitch_deg = 0.0
//! roll_deg = 0.0
//!
//! [rain]
//! count = 20000            # or rate_mm_h (arrives with issue 6)
//! diameter_mm = [0.5, 3.0]
//! near = 0.5               # the particle volume: distances along the view (metres)
//! far = 15.0
//! # extent = [w, h]        # volume width/height in metres (default: the frustum at far)
//! speed_scale = 1.0
//! seed = 1
//!
//! [lighting]
//! env = "pack"             # or a panorama file (.hdr/.exr/PNG, equirectangular)
//! prt = "table"            # or "closed_form"
//! compensation = 0.7       # c in C' = C + c·B
//!
//! [plate]
//! frames = "plate/"        # or color = [r, g, b] (linear) with count = N frames
//!
//! [depth]                  # optional: image = "depth.exr" or folder = "depth/"
//! image = "depth.png"      # 16-bit PNG or EXR; metres = stored value × scale
//! scale = 0.001            # (16-bit PNG: the integer 0..65535; EXR: the float)
//! ```
//!
//! Relative paths are taken relative to the scene file's folder.

use serde::Deserialize;
use std::path::{Path, PathBuf};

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
    /// Rain rate in mm/h (Marshall–Palmer sizes and density): issue 6.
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

impl Default for RainSpec {
    fn default() -> Self {
        RainSpec {
            count: Some(10_000),
            rate_mm_h: None,
            diameter_mm: default_diameter(),
            near: default_near(),
            far: default_far(),
            extent: None,
            speed_scale: 1.0,
            seed: default_seed(),
        }
    }
}

/// How the rain colour C is computed (math.md §4).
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
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut scene = Scene::parse(&text, path)?;
        let base = path.parent().unwrap_or(Path::new("")).to_path_buf();
        scene.resolve_paths(&base);
        Ok(scene)
    }

    /// Parses and validates scene text; `path` names the file in errors. Paths stay as
    /// written.
    pub fn parse(text: &str, path: &Path) -> Result<Scene, SceneError> {
        let scene: Scene = toml::from_str(text).map_err(|e| SceneError::Parse {
            path: path.to_path_buf(),
            line: e.span().map(|s| line_of(text, s.start)).unwrap_or(1),
            message: e.message().trim().to_string(),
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

        let r = &self.rain;
        match (r.count, r.rate_mm_h) {
            (Some(_), Some(_)) => {
                return bad("rain.rate_mm_h", "give count or rate_mm_h, not both".into());
            }
            (None, Some(_)) => {
                return bad(
                    "rain.rate_mm_h",
                    "rain by rate (Marshall–Palmer) arrives with issue 6; give rain.count for now"
                        .into(),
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
        if pl.count == Some(0) {
            return bad("plate.count", "0: must be at least 1".into());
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
