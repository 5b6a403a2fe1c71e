//! `[plate]` and `[depth]`: the frames the rain is laid over, and the plate's camera depth.

use super::table::{Invalid, one};
use serde::Deserialize;
use std::path::PathBuf;

/// Most frames a colour or still plate may be given.
pub const MAX_PLATE_FRAMES: u64 = 1_000_000;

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

impl PlateSpec {
    pub(super) fn validate(&self) -> Result<(), Invalid> {
        let bad = |k: &str, m: String| Err((k.to_string(), m));
        let pl = self;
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
        Ok(())
    }
}

impl DepthSpec {
    pub(super) fn validate(&self) -> Result<(), Invalid> {
        let bad = |k: &str, m: String| Err((k.to_string(), m));
        let d = self;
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
        Ok(())
    }
}
