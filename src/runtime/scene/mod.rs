//! The scene file (TOML): camera, rain, lighting, plate, depth and effects. Every table
//! rejects unknown keys; every error names the file, the key and its line.
//!
//! Leaf data: this module parses and validates, nothing else. What the values mean in
//! motion (the particle volume, the drop count a rain rate gives) is the simulation's
//! (`runtime::sim`); each `[effects.X]` table is defined by its pass (`passes/X/table.rs`).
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

pub(crate) mod camera;
pub(crate) mod effects;
pub(crate) mod lighting;
pub(crate) mod plate;
pub(crate) mod rain;
pub(crate) mod table;

pub use camera::{CameraSpec, Intrinsics, Pose};
pub use effects::EffectsSpec;
pub use lighting::{LightingSpec, Opacity, Prt};
pub use plate::{Depth, DepthSpec, MAX_PLATE_FRAMES, Plate, PlateSpec};
pub use rain::{DEFAULT_DROP_COUNT, FallDirection, MAX_PARTICLES, RainSpec};

use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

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
    /// The file and text the scene was parsed from, for errors found later.
    #[serde(skip)]
    pub source: Source,
}

/// Where a scene came from: the path its errors name and its text, so that a check made
/// after parsing (the drop count a rain rate gives, `sim::rate`) can name the key's line
/// as parsing does. Not part of the scene's value: any two sources compare equal.
#[derive(Clone, Debug, Default)]
pub struct Source {
    path: PathBuf,
    text: Arc<str>,
}

impl PartialEq for Source {
    fn eq(&self, _: &Source) -> bool {
        true
    }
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
    ///
    /// ```
    /// use rainbake::runtime::scene::Scene;
    ///
    /// let text = "[camera]\nwidth = 64\nheight = 48\nhfov_deg = 40\n[rain]\ncount = 10\n\
    ///             [plate]\ncolor = [0.2, 0.2, 0.2]\n";
    /// let scene = Scene::parse(text, "inline.toml".as_ref()).unwrap();
    /// assert_eq!((scene.camera.width, scene.camera.height), (64, 48));
    /// // Unknown keys are errors that name the key and its line.
    /// let err = Scene::parse("[camera]\nwidht = 64\n", "typo.toml".as_ref()).unwrap_err();
    /// assert!(err.to_string().contains("widht"));
    /// ```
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
        let mut scene: Scene = serde_path_to_error::deserialize(de).map_err(|e| {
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
        scene.source = Source {
            path: path.to_path_buf(),
            text: text.into(),
        };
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
        for p in self.effects.paths_mut() {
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
        self.camera.intrinsics()
    }

    /// A value found wrong after parsing: the error names the scene's file, the key and
    /// its line, as a parse error does.
    pub fn invalid(&self, key: &str, message: String) -> SceneError {
        SceneError::Invalid {
            path: self.source.path.clone(),
            line: key_line(&self.source.text, key).unwrap_or(1),
            key: key.to_string(),
            message,
        }
    }

    /// Every table against its ranges, in the file's order of tables; the first value
    /// out of range is named.
    fn validate(&self) -> Result<(), table::Invalid> {
        self.camera.validate()?;
        self.rain.validate()?;
        let ctx = table::Context {
            has_depth: self.depth.is_some(),
        };
        self.effects.validate(&ctx)?;
        self.lighting.validate()?;
        self.plate.validate()?;
        if let Some(d) = &self.depth {
            d.validate()?;
        }
        Ok(())
    }
}

/// 1-based line of byte offset `pos`.
fn line_of(text: &str, pos: usize) -> usize {
    text.as_bytes()[..pos.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// Keys of the scene's own tables holding fixed-length arrays, with their length (each
/// effect's table lists its own, [`table::Table::FIXED_ARRAYS`]). serde reads the first N
/// elements of a longer TOML array and ignores the rest, so the length is checked on the
/// document.
const FIXED_ARRAYS: [(&str, usize); 4] = [
    ("camera.pose.position", 3),
    ("rain.diameter_mm", 2),
    ("rain.extent", 2),
    ("plate.color", 3),
];

/// The first key of [`FIXED_ARRAYS`] whose array has another length, with its message.
fn check_array_lengths(text: &str) -> Option<(String, String)> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let keys = FIXED_ARRAYS
        .iter()
        .map(|(k, n)| (k.to_string(), *n))
        .chain(EffectsSpec::fixed_arrays());
    'keys: for (key, n) in keys {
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
