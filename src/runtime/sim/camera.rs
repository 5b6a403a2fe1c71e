//! The virtual camera: intrinsics, pose, shutter and the thin lens of depth of field,
//! from the scene's `[camera]` (and the culling planes and opacity rule it applies).
//!
//! Frames: the particle box lives in the "yaw frame", the world turned by the camera's
//! yaw about +y and centred on the camera (x right, y up, −z ahead). Camera coordinates
//! come from it by the pitch and roll; world directions (for the lighting) by the yaw.

pub use crate::runtime::scene::Opacity;
use crate::runtime::scene::{Intrinsics, Scene};

/// The virtual camera: intrinsics, pose, shutter.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub intrinsics: Intrinsics,
    pub exposure_s: f64,
    pub fps: f64,
    /// Yaw-frame → camera rotation (rows): Rz(−roll)·Rx(−pitch).
    pub to_camera: [[f64; 3]; 3],
    /// Yaw-frame → world rotation (rows): Ry(yaw).
    pub to_world: [[f64; 3]; 3],
    /// Particles with a camera depth at or below this are culled (metres).
    pub near: f64,
    /// Particles deeper than this are culled (metres).
    pub far: f64,
    /// How each stroke's α is set (`[lighting] opacity`, [`project`]).
    pub opacity: Opacity,
    /// The artist's multiplier on every stroke's α (`[lighting] opacity_gain`).
    pub opacity_gain: f64,
    /// The thin lens for depth of field; `None` (no `camera.f_number`): a pinhole.
    pub lens: Option<Lens>,
}

/// A thin lens focused at `focus_m`, for depth of field.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lens {
    /// Focal length in metres: fx × sensor width / image width (from hfov or intrinsics).
    pub focal_m: f64,
    pub f_number: f64,
    pub focus_m: f64,
    /// Image pixels per metre on the sensor (image width / sensor width).
    pub px_per_m: f64,
}

impl Lens {
    /// Diameter in pixels of the circle of confusion of a point at depth `z` metres: the
    /// thin-lens blur b = (f²/N)·|z − z_f| / (z·(z_f − f)) on the sensor (aperture f/N,
    /// image distances from 1/f = 1/z + 1/z'), times the pixels per metre (docs/math.md §15).
    pub fn coc_px(&self, z: f64) -> f64 {
        let f = self.focal_m;
        (f * f / self.f_number) * (z - self.focus_m).abs() / (z * (self.focus_m - f))
            * self.px_per_m
    }
}

fn mat_mul(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

/// `m · v`.
pub fn apply(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

impl Camera {
    pub fn from_scene(scene: &Scene) -> Camera {
        let p = &scene.camera.pose;
        let (pitch, roll, yaw) = (
            p.pitch_deg.to_radians(),
            p.roll_deg.to_radians(),
            p.yaw_deg.to_radians(),
        );
        // Camera-to-yaw-frame is Rx(pitch)·Rz(roll); its inverse is the transpose.
        let rx_t = [
            [1.0, 0.0, 0.0],
            [0.0, pitch.cos(), pitch.sin()],
            [0.0, -pitch.sin(), pitch.cos()],
        ];
        let rz_t = [
            [roll.cos(), roll.sin(), 0.0],
            [-roll.sin(), roll.cos(), 0.0],
            [0.0, 0.0, 1.0],
        ];
        let ry = [
            [yaw.cos(), 0.0, yaw.sin()],
            [0.0, 1.0, 0.0],
            [-yaw.sin(), 0.0, yaw.cos()],
        ];
        Camera {
            width: scene.camera.width,
            height: scene.camera.height,
            intrinsics: scene.intrinsics(),
            exposure_s: scene.camera.exposure_s,
            fps: scene.camera.fps,
            to_camera: mat_mul(rz_t, rx_t),
            to_world: ry,
            near: scene.rain.near,
            far: scene.rain.far,
            opacity: scene.lighting.opacity,
            opacity_gain: scene.lighting.opacity_gain,
            lens: scene.camera.f_number.map(|n| {
                let k = scene.intrinsics();
                let sensor_m = scene.camera.sensor_width_mm * 1e-3;
                let px_per_m = scene.camera.width as f64 / sensor_m;
                Lens {
                    focal_m: k.fx / px_per_m,
                    f_number: n,
                    focus_m: scene.camera.focus_m.unwrap_or(f64::INFINITY),
                    px_per_m,
                }
            }),
        }
    }

    /// Pixel coordinates (x right, y down; pixel centres at +½) of a camera-space point in
    /// front of the camera (camera looks along −z).
    pub fn project(&self, p: [f64; 3]) -> [f64; 2] {
        let k = &self.intrinsics;
        let z = -p[2];
        [k.cx + k.fx * p[0] / z, k.cy - k.fy * p[1] / z]
    }
}
