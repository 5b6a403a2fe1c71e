//! `[camera]`: size, field of view or intrinsics, shutter, pose and the thin lens of depth
//! of field.

use super::table::Invalid;
use serde::Deserialize;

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

impl CameraSpec {
    /// Intrinsics in pixels: given, or from `hfov_deg` with square pixels and a centred
    /// principal point.
    pub fn intrinsics(&self) -> Intrinsics {
        let c = self;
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

    pub(super) fn validate(&self) -> Result<(), Invalid> {
        let c = self;
        let bad = |k: &str, m: String| Err((k.to_string(), m));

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

        Ok(())
    }
}
