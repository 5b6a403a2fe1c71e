//! Deterministic particles (docs/math.md §7): frame t is a pure function of (seed, t), so
//! any frame renders the same whether or not the frames before it were rendered.
//!
//! Positions are uniform in a box in front of the camera ([`Volume`], the yaw frame of
//! `camera.rs`); each drop falls at its terminal velocity and is wrapped to the box's top
//! when it leaves the bottom, by modular arithmetic on the fall distance (so frame t needs
//! no history); wind (`wind.rs`) adds its closed-form displacement.

use super::camera::{Camera, apply};
use super::random::uniform;
use super::rate::{Volume, mp_lambda, terminal_velocity, truncated_exp_quantile};
use super::wind::Wind;
use crate::runtime::scene::Scene;

/// The rain: a count, a seed, sizes and speed, in a volume.
#[derive(Clone, Debug, PartialEq)]
pub struct Rain {
    pub count: u64,
    pub seed: u64,
    pub diameter_mm: [f64; 2],
    pub speed_scale: f64,
    pub volume: Volume,
    /// Mattes to choose from.
    pub mattes: u32,
    /// With `rain.rate_mm_h`: the Marshall–Palmer slope Λ (mm⁻¹) diameters are drawn from;
    /// `None`: uniform in `diameter_mm`.
    pub size_lambda: Option<f64>,
    /// `[effects.wind]`, in the yaw frame.
    pub wind: Option<Wind>,
    /// Unit direction of the fall in the yaw frame: straight down (physics), or tilted to
    /// the pack's screen direction ([`Rain::fall_along`], `rain.direction = "pack"`).
    pub fall: [f64; 3],
}

impl Rain {
    pub fn from_scene(scene: &Scene, mattes: u32) -> Rain {
        let camera = Camera::from_scene(scene);
        Rain {
            count: scene.drop_count(),
            seed: scene.rain.seed,
            diameter_mm: scene.rain.diameter_mm,
            speed_scale: scene.rain.speed_scale,
            volume: Volume::from_scene(scene),
            mattes,
            size_lambda: if scene.rain.count.is_none() {
                scene.rain.rate_mm_h.map(mp_lambda)
            } else {
                None
            },
            wind: scene
                .effects
                .wind
                .as_ref()
                .map(|w| Wind::from_spec(w, &camera)),
            fall: [0.0, -1.0, 0.0],
        }
    }

    /// Tilts the fall so that, at the image centre, drops move along the screen direction
    /// `direction_deg` (degrees from vertical, positive clockwise on screen: pixel
    /// direction D = (−sin θ, cos θ), ARCHITECTURE.md), e.g. the pack's measured
    /// direction, to re-render over the source plate. In camera space (y up) that is
    /// (−sin θ, −cos θ, 0), taken back to the yaw frame; away from the centre perspective
    /// turns it as it turns real rain. Wind, if any, still adds to it.
    pub fn fall_along(&mut self, camera: &Camera, direction_deg: f64) {
        let t = direction_deg.to_radians();
        let u = [-t.sin(), -t.cos(), 0.0];
        let r = &camera.to_camera;
        self.fall = [0, 1, 2].map(|j| (0..3).map(|i| r[i][j] * u[i]).sum());
    }

    /// Diameter (mm) of drop `id`: uniform over the range, or Marshall–Palmer's truncated
    /// exponential by inverse CDF (docs/math.md §7); a pure function of (seed, id).
    pub fn diameter_mm(&self, id: u64) -> f64 {
        let u = uniform(self.seed, id, 3);
        let [d0, d1] = self.diameter_mm;
        match self.size_lambda {
            Some(l) => truncated_exp_quantile(u, l, self.diameter_mm),
            None => d0 + (d1 - d0) * u,
        }
    }

    /// Drops per m³ in the particle volume (the "magnitude" splatters scale with).
    pub fn density_per_m3(&self) -> f64 {
        let v: f64 = self.volume.size.iter().product();
        if v > 0.0 { self.count as f64 / v } else { 0.0 }
    }
}

/// One drop during one frame's exposure.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Particle {
    pub id: u64,
    /// Index of the stroke it wears (into the manifest's strokes; the stroke names its
    /// atlas cell, [`StrokeShape::cell`]).
    pub matte: u32,
    pub diameter_m: f64,
    /// Camera-space position when the shutter opens and when it closes (metres).
    pub start: [f64; 3],
    pub end: [f64; 3],
    /// Unit world-space direction from the eye through the drop (for PRT, docs/math.md §4).
    pub view_dir: [f64; 3],
}

/// Particle `id` during frame `frame`: a pure function of (seed, id, frame).
pub fn particle(rain: &Rain, camera: &Camera, id: u64, frame: u64) -> Particle {
    let s = rain.seed;
    let vol = &rain.volume;
    let d_mm = rain.diameter_mm(id);
    let matte =
        ((uniform(s, id, 4) * rain.mattes as f64) as u32).min(rain.mattes.saturating_sub(1));
    // docs/math.md §7: v(d), scaled by the artist's speed_scale.
    let v = terminal_velocity(d_mm) * rain.speed_scale;
    let t = frame as f64 / camera.fps;
    let e = camera.exposure_s;
    // docs/math.md §6 wind: displacement is the integral of the (gusting) wind, so position
    // stays a pure function of t; the streak spans the exposure's true displacement.
    let (wind_t, wind_shutter) = match &rain.wind {
        Some(w) => {
            let a = w.displacement(t);
            let b = w.displacement(t + e);
            (a, [b[0] - a[0], b[1] - a[1], b[2] - a[2]])
        }
        None => ([0.0; 3], [0.0; 3]),
    };
    let wrap = |lo: f64, size: f64, u: f64| lo + u.rem_euclid(size.max(f64::MIN_POSITIVE));
    // The fall (straight down unless tilted, Rain::fall_along) over t and over the shutter.
    let f = rain.fall;
    let x = wrap(
        vol.min[0],
        vol.size[0],
        vol.size[0] * uniform(s, id, 0) + f[0] * v * t + wind_t[0],
    );
    // Wrapped fall: position in the box's height, modulo the height.
    let y = wrap(
        vol.min[1],
        vol.size[1],
        vol.size[1] * uniform(s, id, 1) + f[1] * v * t + wind_t[1],
    );
    let z = if rain.wind.is_some() || f[2] != 0.0 {
        wrap(
            vol.min[2],
            vol.size[2],
            vol.size[2] * uniform(s, id, 2) + f[2] * v * t + wind_t[2],
        )
    } else {
        vol.min[2] + vol.size[2] * uniform(s, id, 2)
    };
    let p0 = [x, y, z];
    let d = [
        wind_shutter[0] + f[0] * v * e,
        wind_shutter[1] + f[1] * v * e,
        wind_shutter[2] + f[2] * v * e,
    ];
    let p1 = [x + d[0], y + d[1], z + d[2]];
    let mid = [x + 0.5 * d[0], y + 0.5 * d[1], z + 0.5 * d[2]];
    let w = apply(&camera.to_world, mid);
    let len = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    Particle {
        id,
        matte,
        diameter_m: d_mm * 1e-3,
        start: apply(&camera.to_camera, p0),
        end: apply(&camera.to_camera, p1),
        view_dir: if len > 0.0 {
            [w[0] / len, w[1] / len, w[2] / len]
        } else {
            [0.0, 0.0, -1.0]
        },
    }
}

/// Every particle of frame `frame`, in id order.
pub fn particles(rain: &Rain, camera: &Camera, frame: u64) -> Vec<Particle> {
    if rain.mattes == 0 {
        return Vec::new();
    }
    (0..rain.count)
        .map(|id| particle(rain, camera, id, frame))
        .collect()
}
