//! `[effects.wind]` (docs/math.md §6, the paper's §7 extension): a wind velocity added to every
//! drop's fall, optionally gusting. It has no GPU resource and no pass of its own: it
//! changes where the particles are (`sim::drops::particle`), so the
//! strokes tilt and stretch along the drop's velocity relative to the (static) camera.
//!
//! Gusts: the speed is multiplied by g(t) = 1 + gust · Σ_k a_k sin(ω_k t + φ_k) with
//! Σ a_k = 1 (so |g − 1| ≤ gust ≤ 1 and the wind never reverses); the frequencies and
//! phases come from the seed. The displacement ∫_0^t g is closed-form, so a drop's
//! position at t needs no history (frame t renders the same alone or in a range).

pub(crate) mod table;

use super::camera::Camera;
use super::random::uniform;
use table::{WindFrame, WindSpec};

/// Sinusoids in the gust signal.
const GUSTS: usize = 3;

/// The wind, in the particles' yaw frame (world turned by the camera's yaw; y up).
#[derive(Clone, Debug, PartialEq)]
pub struct Wind {
    /// Mean velocity in m/s, yaw frame.
    pub velocity: [f64; 3],
    /// Relative gust amplitude in [0, 1].
    pub gust: f64,
    /// (a_k, ω_k in rad/s, φ_k).
    waves: [(f64, f64, f64); GUSTS],
}

impl Wind {
    /// Converts the scene's velocity into the yaw frame: a world vector is turned back by
    /// the yaw (`to_world` transposed); a camera vector by pitch and roll (`to_camera`
    /// transposed, both rotations).
    pub fn from_spec(spec: &WindSpec, camera: &Camera) -> Wind {
        let m = match spec.frame {
            WindFrame::World => camera.to_world,
            WindFrame::Camera => camera.to_camera,
        };
        let v = spec.velocity;
        // Transpose of a rotation = its inverse.
        let velocity = [0, 1, 2].map(|j| m[0][j] * v[0] + m[1][j] * v[1] + m[2][j] * v[2]);
        let mut waves = [(0.0, 0.0, 0.0); GUSTS];
        let raw: Vec<f64> = (0..GUSTS as u64)
            .map(|k| 0.5 + uniform(spec.seed, k, 0))
            .collect();
        let total: f64 = raw.iter().sum();
        for (k, w) in waves.iter_mut().enumerate() {
            let id = k as u64;
            let omega =
                2.0 * std::f64::consts::PI / spec.gust_period_s * (0.5 + uniform(spec.seed, id, 1));
            *w = (
                raw[k] / total,
                omega,
                2.0 * std::f64::consts::PI * uniform(spec.seed, id, 2),
            );
        }
        Wind {
            velocity,
            gust: spec.gust,
            waves,
        }
    }

    /// g(t), the gust factor on the mean velocity.
    pub fn factor(&self, t: f64) -> f64 {
        let s: f64 = self
            .waves
            .iter()
            .map(|(a, w, p)| a * (w * t + p).sin())
            .sum();
        1.0 + self.gust * s
    }

    /// ∫_0^t g(s) ds, closed form.
    pub fn factor_integral(&self, t: f64) -> f64 {
        let s: f64 = self
            .waves
            .iter()
            .map(|(a, w, p)| a * (p.cos() - (w * t + p).cos()) / w)
            .sum();
        t + self.gust * s
    }

    /// Wind velocity at time t (m/s, yaw frame).
    pub fn velocity_at(&self, t: f64) -> [f64; 3] {
        let g = self.factor(t);
        self.velocity.map(|v| v * g)
    }

    /// How far the wind has carried a drop from time 0 to t (metres, yaw frame).
    pub fn displacement(&self, t: f64) -> [f64; 3] {
        let g = self.factor_integral(t);
        self.velocity.map(|v| v * g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wind(gust: f64) -> Wind {
        let spec = WindSpec {
            velocity: [3.0, 0.0, -1.0],
            frame: WindFrame::World,
            gust,
            gust_period_s: 2.0,
            seed: 5,
        };
        let scene = crate::runtime::scene::Scene::parse(
            "[camera]\nwidth = 8\nheight = 8\nhfov_deg = 40\n[camera.pose]\nyaw_deg = 90\n[plate]\ncolor = [0.0, 0.0, 0.0]\n",
            std::path::Path::new("w.toml"),
        )
        .unwrap();
        Wind::from_spec(&spec, &Camera::from_scene(&scene))
    }

    #[test]
    fn displacement_is_the_integral_of_the_velocity() {
        // A midpoint-rule integral of g against the closed form, and |g − 1| ≤ gust.
        let w = wind(0.8);
        let (t1, n) = (7.3, 200_000);
        let h = t1 / n as f64;
        let num: f64 = (0..n).map(|i| w.factor((i as f64 + 0.5) * h) * h).sum();
        assert!((num - w.factor_integral(t1)).abs() < 1e-6, "{num}");
        assert!((0..1000).all(|i| (w.factor(i as f64 * 0.01) - 1.0).abs() <= 0.8 + 1e-12));
    }

    #[test]
    fn a_world_vector_is_turned_into_the_yaw_frame() {
        // Yaw 90°: to_world = Ry(90°) maps the yaw frame's +z to world +x, so by hand
        // Ry(90°)ᵀ · (3, 0, −1) = (1, 0, 3).
        let w = wind(0.0);
        let v = w.velocity;
        assert!(
            (v[0] - 1.0).abs() < 1e-12 && v[1].abs() < 1e-12 && (v[2] - 3.0).abs() < 1e-12,
            "{v:?}"
        );
    }
}
