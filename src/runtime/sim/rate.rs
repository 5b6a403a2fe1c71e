//! How much rain, and how fast (docs/math.md §7): terminal velocity, the Marshall–Palmer
//! drop-size distribution, the particle volume, and the drop count a scene's `[rain]`
//! gives, with its bound.

use crate::runtime::scene::{DEFAULT_DROP_COUNT, MAX_PARTICLES, Scene, SceneError};

/// Terminal fall speed of a drop of diameter `d_mm` in m/s (docs/math.md §7, Atlas et al.
/// 1973), never negative (the fit crosses zero near 0.1 mm).
pub fn terminal_velocity(d_mm: f64) -> f64 {
    (9.65 - 10.3 * (-0.6 * d_mm).exp()).max(0.0)
}

/// Marshall–Palmer intercept N₀ in m⁻³ mm⁻¹ (docs/math.md §7).
pub const MP_N0: f64 = 8000.0;

/// Marshall–Palmer slope Λ = 4.1 R^(−0.21) in mm⁻¹ for a rain rate R in mm/h (docs/math.md §7).
pub fn mp_lambda(rate_mm_h: f64) -> f64 {
    4.1 * rate_mm_h.powf(-0.21)
}

/// Drops per m³ with a diameter in `[d0, d1]` mm: ∫ N₀ e^(−Λd) dd
/// = N₀/Λ · (e^(−Λ d0) − e^(−Λ d1)) (docs/math.md §7).
pub fn mp_density(rate_mm_h: f64, [d0, d1]: [f64; 2]) -> f64 {
    let l = mp_lambda(rate_mm_h);
    MP_N0 / l * ((-l * d0).exp() - (-l * d1).exp())
}

/// Inverse CDF of the exponential of slope `lambda` truncated to `[d0, d1]`, at u ∈ [0, 1):
/// d = d0 − ln(1 − u·(1 − e^(−Λ(d1−d0)))) / Λ.
pub fn truncated_exp_quantile(u: f64, lambda: f64, [d0, d1]: [f64; 2]) -> f64 {
    let q = -(-lambda * (d1 - d0)).exp_m1();
    (d0 - (-u * q).ln_1p() / lambda).clamp(d0, d1)
}

/// The particle volume: a box in the yaw frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Volume {
    /// Lower corner (x, y, z) in metres.
    pub min: [f64; 3],
    /// Size along x, y, z in metres.
    pub size: [f64; 3],
}

impl Volume {
    /// The scene's box: z from −far to −near; width and height as given, or by default
    /// the frustum's cross-section at `far` (so the far plane is filled edge to edge).
    pub fn from_scene(scene: &Scene) -> Volume {
        let r = &scene.rain;
        let k = scene.intrinsics();
        let [w, h] = r.extent.unwrap_or_else(|| {
            let (cw, ch) = (scene.camera.width as f64, scene.camera.height as f64);
            let tx = k.cx.max(cw - k.cx) / k.fx;
            let ty = k.cy.max(ch - k.cy) / k.fy;
            [2.0 * r.far * tx, 2.0 * r.far * ty]
        });
        Volume {
            min: [-0.5 * w, -0.5 * h, -r.far],
            size: [w, h, r.far - r.near],
        }
    }
}

impl Scene {
    /// The number of drops: `rain.count`, or with `rain.rate_mm_h` the Marshall–Palmer
    /// density over the diameter range times the particle volume (docs/math.md §7).
    /// (Defined here, with the physics it needs; the scene module itself is plain data.)
    pub fn drop_count(&self) -> u64 {
        match (self.rain.count, self.rain.rate_mm_h) {
            (Some(n), _) => n,
            (None, Some(rate)) => {
                let v = Volume::from_scene(self);
                let n = mp_density(rate, self.rain.diameter_mm) * v.size.iter().product::<f64>();
                if n.is_finite() {
                    n.round() as u64
                } else {
                    u64::MAX
                }
            }
            (None, None) => DEFAULT_DROP_COUNT,
        }
    }
}

/// A rain rate whose Marshall–Palmer count exceeds [`MAX_PARTICLES`] is refused, naming
/// `rain.rate_mm_h` and its line (a count given as such is bounded by the scene itself).
pub fn check_drop_count(scene: &Scene) -> Result<(), SceneError> {
    let r = &scene.rain;
    if let (None, Some(rate)) = (r.count, r.rate_mm_h) {
        let n = scene.drop_count();
        if n > MAX_PARTICLES {
            let v = Volume::from_scene(scene);
            return Err(scene.invalid(
                "rain.rate_mm_h",
                format!(
                    "{rate} mm/h gives {n} drops (Marshall–Palmer, {:.1} drops/m³ over {:.0} m³); \
                     at most {MAX_PARTICLES}: lower the rate, rain.far or rain.extent",
                    mp_density(rate, r.diameter_mm),
                    v.size.iter().product::<f64>()
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn terminal_velocity_matches_the_fit_by_hand() {
        // 9.65 − 10.3·e^(−1.2) = 9.65 − 10.3 × 0.301194 = 6.5477
        assert!((terminal_velocity(2.0) - 6.5477).abs() < 1e-3);
        assert_eq!(terminal_velocity(0.05), 0.0);
    }

    #[test]
    fn marshall_palmer_density_matches_a_hand_integral() {
        // R = 1 mm/h: Λ = 4.1 mm⁻¹; ∫_0^∞ N₀e^(−Λd) dd = 8000/4.1 = 1951.2 m⁻³.
        assert!((mp_lambda(1.0) - 4.1).abs() < 1e-12);
        assert!((mp_density(1.0, [0.0, 1e3]) - 8000.0 / 4.1).abs() < 1e-6);
        // The quantile's ends are the range's ends.
        assert_eq!(truncated_exp_quantile(0.0, 2.0, [0.5, 3.0]), 0.5);
        assert!((truncated_exp_quantile(1.0 - 1e-16, 2.0, [0.5, 3.0]) - 3.0).abs() < 1e-9);
    }
}
