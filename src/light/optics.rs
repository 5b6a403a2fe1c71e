//! Raindrop optics (docs/math.md §3, paper appendices A–C): Fresnel reflectance, the orders of
//! scattering of a spherical drop, the outgoing distribution D(θ) and its zonal SH
//! coefficients (docs/math.md §4).
//!
//! Angles are radians unless a name ends in `_deg`. γ is the incidence angle on the drop
//! (γ ∈ [0, π/2]), β the refraction angle, θ the scattering angle measured from the
//! forward (incident) direction, p the relative refractive index (> 1 for water in air).
//!
//! D(θ) has integrable singularities at θ = 0, θ = π and at every caustic, so every
//! integral over D is done in γ, where the measure `w_n(γ) sin 2γ dγ` is smooth:
//! `∫ D f dω = Σ_n ∫ w_n sin 2γ f(θ_n(γ)) dγ` (docs/math.md §3).

use crate::light::ZonalWindow;
use crate::light::sh::window_factors;
use serde::Serialize;
use std::f64::consts::{FRAC_PI_2, PI};
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Orders summed for [`OpticsReport::power_total`]: Σ_{n ≤ 60} P_n differs from 1 by less
/// than 1e-6 for 1.1 ≤ p ≤ 2.
pub const TOTAL_ORDERS: u32 = 60;

/// Unpolarised Fresnel reflectance `R(γ)` (docs/math.md §3, appendix A), for incidence γ on a
/// medium of relative index p. The formula is multiplied through by cos⁴γ so that
/// `m = cos β / cos γ → ∞` never appears: R(π/2) = 1 exactly. Total internal reflection
/// (possible only for p < 1) gives 1.
///
/// ```
/// let r0 = rainbake::light::optics::fresnel_r(0.0, 1.333);
/// assert!((r0 - (0.333f64 / 2.333).powi(2)).abs() < 1e-15);
/// ```
pub fn fresnel_r(gamma: f64, p: f64) -> f64 {
    let sg = gamma.sin().abs();
    let cg = gamma.cos().abs();
    let sb = sg / p;
    if sb.is_nan() || sb >= 1.0 {
        return 1.0;
    }
    let cb = (1.0 - sb * sb).sqrt();
    let (cg2, cb2, p2) = (cg * cg, cb * cb, p * p);
    // R = [(1−p²)² m² + (1−m²)² p²] / [m(1+p²) + p(1+m²)]², times cos⁴γ / cos⁴γ.
    let num = (1.0 - p2).powi(2) * cb2 * cg2 + (cg2 - cb2).powi(2) * p2;
    let den = cb * cg * (1.0 + p2) + p * (cg2 + cb2);
    if den.is_nan() || den <= 0.0 {
        return 1.0;
    }
    (num / (den * den)).clamp(0.0, 1.0)
}

/// Refraction angle β with sin γ = p sin β (clamped to π/2 under total internal reflection).
pub fn refraction_beta(gamma: f64, p: f64) -> f64 {
    (gamma.sin() / p).clamp(-1.0, 1.0).asin()
}

/// The unfolded outgoing angle `π − 2γ − (n−1)(π − 2β)` (appendix B).
fn raw_angle(n: u32, gamma: f64, beta: f64) -> f64 {
    if n <= 1 {
        PI - 2.0 * gamma
    } else {
        PI - 2.0 * gamma - (n - 1) as f64 * (PI - 2.0 * beta)
    }
}

/// Θ(x) = |mod(x + π, 2π) − π| ∈ [0, π] (docs/math.md §3).
fn fold(x: f64) -> f64 {
    ((x + PI).rem_euclid(2.0 * PI) - PI).abs()
}

/// Outgoing polar angle of order n, from the forward direction (docs/math.md §3):
/// `θ_n(γ) = Θ(π − 2γ − (n−1)(π − 2β))`. Order 1 is the external reflection.
pub fn theta_n(n: u32, gamma: f64, p: f64) -> f64 {
    fold(raw_angle(n, gamma, refraction_beta(gamma, p)))
}

/// Fraction of power into order n (docs/math.md §3): `w_1 = R`, `w_n = T² R^(n−2)`. n = 0 → 0.
pub fn w_n(n: u32, gamma: f64, p: f64) -> f64 {
    let r = fresnel_r(gamma, p);
    w_from_r(n, r)
}

#[inline]
fn w_from_r(n: u32, r: f64) -> f64 {
    match n {
        0 => 0.0,
        1 => r,
        _ => (1.0 - r) * (1.0 - r) * r.powi((n - 2) as i32),
    }
}

/// Outgoing intensity of order n relative to the incident one (docs/math.md §3, eq. 6):
/// `ξ_1 = R/4`, `ξ_n = w_n sin 2γ / (4 |sin(2(n−1)β − 2γ)| |(n−1) cos γ/(p cos β) − 1|)`.
/// At γ = 0 (n ≥ 2) the 0/0 is replaced by its limit `w_n / (4 ((n−1)/p − 1)²)`. At a
/// caustic the value is infinite (an integrable singularity of D) and `f64::INFINITY` is
/// returned. n = 0 → 0.
pub fn xi_n(n: u32, gamma: f64, p: f64) -> f64 {
    if n == 0 {
        return 0.0;
    }
    let r = fresnel_r(gamma, p);
    let w = w_from_r(n, r);
    if n == 1 {
        return r / 4.0;
    }
    let beta = refraction_beta(gamma, p);
    let k = (n - 1) as f64;
    let slope = (k * gamma.cos() / (p * beta.cos()) - 1.0).abs();
    if gamma.abs() < 1e-9 {
        let d = k / p - 1.0;
        return w / (4.0 * d * d);
    }
    let den = 4.0 * (2.0 * k * beta - 2.0 * gamma).sin().abs() * slope;
    if den == 0.0 {
        return if w == 0.0 { 0.0 } else { f64::INFINITY };
    }
    w * (2.0 * gamma).sin() / den
}

/// P_n(t) and P_n'(t) by the three-term recurrence (n ≥ 1, |t| < 1).
fn legendre_with_derivative(n: usize, t: f64) -> (f64, f64) {
    let (mut p0, mut p1) = (1.0, t);
    for k in 2..=n {
        let p2 = ((2 * k - 1) as f64 * t * p1 - (k - 1) as f64 * p0) / k as f64;
        p0 = p1;
        p1 = p2;
    }
    (p1, n as f64 * (t * p1 - p0) / (t * t - 1.0))
}

/// Gauss–Legendre nodes and weights on [−1, 1] (Newton on the three-term recurrence).
fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut x = vec![0.0; n];
    let mut w = vec![0.0; n];
    for i in 0..n {
        let mut t = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        for _ in 0..100 {
            let (p, dp) = legendre_with_derivative(n, t);
            let dt = p / dp;
            t -= dt;
            if dt.abs() < 1e-16 {
                break;
            }
        }
        let (_, dp) = legendre_with_derivative(n, t);
        x[i] = t;
        w[i] = 2.0 / ((1.0 - t * t) * dp * dp);
    }
    (x, w)
}

/// A quadrature rule in γ on [0, π/2]: composite 16-point Gauss–Legendre on panels graded
/// towards grazing incidence, where high orders (R^(n−2) with R → 1) and indices near 1
/// (β changes fast) put their structure. The integrands are analytic in γ for p > 1.
#[derive(Clone, Debug)]
pub struct GammaRule {
    pub nodes: Vec<f64>,
    pub weights: Vec<f64>,
}

impl GammaRule {
    pub fn new(panels: usize) -> GammaRule {
        let (gx, gw) = gauss_legendre(16);
        let edge = |i: usize| {
            let t = i as f64 / panels as f64;
            FRAC_PI_2 * (1.0 - (1.0 - t) * (1.0 - t))
        };
        let mut nodes = Vec::with_capacity(panels * 16);
        let mut weights = Vec::with_capacity(panels * 16);
        for i in 0..panels {
            let (a, b) = (edge(i), edge(i + 1));
            let (mid, half) = (0.5 * (a + b), 0.5 * (b - a));
            for (x, w) in gx.iter().zip(&gw) {
                nodes.push(mid + half * x);
                weights.push(half * w);
            }
        }
        GammaRule { nodes, weights }
    }

    /// The rule every library integral uses (128 panels, 2,048 nodes).
    pub fn standard() -> &'static GammaRule {
        static RULE: OnceLock<GammaRule> = OnceLock::new();
        RULE.get_or_init(|| GammaRule::new(128))
    }
}

/// Power into order n per unit incident flux: `P_n = ∫_0^{π/2} w_n(γ) sin 2γ dγ`
/// (docs/math.md §3), by γ-quadrature (accurate to ~1e-12 for 1.0001 ≤ p ≤ 2.5, n ≤ 60).
pub fn power_n(n: u32, p: f64) -> f64 {
    let rule = GammaRule::standard();
    let mut s = 0.0;
    for (&g, &w) in rule.nodes.iter().zip(&rule.weights) {
        s += w * w_n(n, g, p) * (2.0 * g).sin();
    }
    s
}

/// Σ_{n=1}^{orders} P_n in one pass.
pub fn power_sum(orders: u32, p: f64) -> f64 {
    let rule = GammaRule::standard();
    let mut s = 0.0;
    for (&g, &w) in rule.nodes.iter().zip(&rule.weights) {
        let r = fresnel_r(g, p);
        let sin2 = (2.0 * g).sin();
        for n in 1..=orders {
            s += w * w_from_r(n, r) * sin2;
        }
    }
    s
}

/// Incidence angle of the caustic (rainbow) of order n: dθ_n/dγ = 0 ⇔
/// `cos²γ = (p² − 1)/((n−1)² − 1)` (appendix B). Orders 1 and 2 have none; an order has
/// one only when p ≤ n − 1.
pub fn caustic_gamma(n: u32, p: f64) -> Option<f64> {
    if n < 3 || p.is_nan() || p <= 1.0 {
        return None;
    }
    let k = (n - 1) as f64;
    let c2 = (p * p - 1.0) / (k * k - 1.0);
    if !(0.0..=1.0).contains(&c2) {
        return None;
    }
    Some(c2.sqrt().acos())
}

/// Scattering angle of the caustic of order n (θ_n at [`caustic_gamma`]).
pub fn caustic_theta(n: u32, p: f64) -> Option<f64> {
    caustic_gamma(n, p).map(|g| theta_n(n, g, p))
}

/// One monotone piece of θ_n(γ), sampled for inversion.
#[derive(Clone, Debug)]
struct Branch {
    n: u32,
    gamma: Vec<f64>,
    theta: Vec<f64>,
    increasing: bool,
    lo: f64,
    hi: f64,
}

/// The outgoing distribution D(θ) (docs/math.md §3) with per-order, per-monotone-branch
/// inverse tables of θ_n(γ), for pointwise evaluation (plots and comparisons; never for
/// integration).
#[derive(Clone, Debug)]
pub struct Distribution {
    p: f64,
    orders: u32,
    branches: Vec<Branch>,
}

const BRANCH_SAMPLES: usize = 257;

/// Bisection for a root of f in [a, b] with f(a), f(b) of opposite signs (or zero).
fn bisect(mut a: f64, mut b: f64, f: impl Fn(f64) -> f64) -> f64 {
    let mut fa = f(a);
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if m <= a || m >= b {
            break;
        }
        let fm = f(m);
        if (fm < 0.0) == (fa < 0.0) {
            a = m;
            fa = fm;
        } else {
            b = m;
        }
    }
    0.5 * (a + b)
}

/// The γ ends of the monotone pieces of order n's unfolded angle: 0, the caustic (if any)
/// and π/2, in order.
fn monotone_cuts(n: u32, p: f64) -> Vec<f64> {
    let mut cuts = vec![0.0, FRAC_PI_2];
    if let Some(gc) = caustic_gamma(n, p).filter(|g| *g > 0.0 && *g < FRAC_PI_2) {
        cuts.push(gc);
    }
    cuts.sort_by(f64::total_cmp);
    cuts
}

impl Distribution {
    pub fn new(p: f64, orders: u32) -> Distribution {
        let mut branches = Vec::new();
        for n in 1..=orders {
            let raw = |g: f64| raw_angle(n, g, refraction_beta(g, p));
            // Monotone pieces of the unfolded angle: split at the caustic.
            let cuts = monotone_cuts(n, p);
            let mut all = cuts.clone();
            // Then split at every fold of Θ (raw angle a multiple of π), where θ turns at 0 or π.
            for w in cuts.windows(2) {
                let (a, b) = (w[0], w[1]);
                let (ra, rb) = (raw(a), raw(b));
                let (lo, hi) = (ra.min(rb), ra.max(rb));
                let mut k = (lo / PI).floor() as i64 + 1;
                while (k as f64) * PI < hi {
                    let target = k as f64 * PI;
                    if target > lo {
                        all.push(bisect(a, b, |g| raw(g) - target));
                    }
                    k += 1;
                }
            }
            all.sort_by(f64::total_cmp);
            all.dedup_by(|x, y| (*x - *y).abs() < 1e-15);
            for w in all.windows(2) {
                let (a, b) = (w[0], w[1]);
                if b - a < 1e-14 {
                    continue;
                }
                let gamma: Vec<f64> = (0..BRANCH_SAMPLES)
                    .map(|i| {
                        // Cosine spacing: dense near the ends, where θ turns.
                        let t = 0.5 - 0.5 * (PI * i as f64 / (BRANCH_SAMPLES - 1) as f64).cos();
                        a + (b - a) * t
                    })
                    .collect();
                let theta: Vec<f64> = gamma.iter().map(|&g| theta_n(n, g, p)).collect();
                let increasing = theta[BRANCH_SAMPLES - 1] >= theta[0];
                let lo = theta[0].min(theta[BRANCH_SAMPLES - 1]);
                let hi = theta[0].max(theta[BRANCH_SAMPLES - 1]);
                branches.push(Branch {
                    n,
                    gamma,
                    theta,
                    increasing,
                    lo,
                    hi,
                });
            }
        }
        Distribution {
            p,
            orders,
            branches,
        }
    }

    pub fn p(&self) -> f64 {
        self.p
    }

    pub fn orders(&self) -> u32 {
        self.orders
    }

    /// All (order, γ) with θ_n(γ) = θ.
    pub fn preimages(&self, theta: f64) -> Vec<(u32, f64)> {
        self.preimages_where(theta, |_| true)
    }

    /// The preimages of orders that `keep` accepts: a branch of another order costs
    /// nothing (its bisection is not run).
    fn preimages_where(&self, theta: f64, keep: impl Fn(u32) -> bool) -> Vec<(u32, f64)> {
        let mut out = Vec::new();
        for b in &self.branches {
            if !keep(b.n) || theta < b.lo || theta > b.hi {
                continue;
            }
            // Binary search in the sampled table, then refine on the exact θ_n.
            let key = |t: f64| if b.increasing { t } else { -t };
            let target = key(theta);
            let idx = b.theta.partition_point(|&t| key(t) < target);
            let i1 = idx.clamp(1, BRANCH_SAMPLES - 1);
            let (ga, gb) = (b.gamma[i1 - 1], b.gamma[i1]);
            let n = b.n;
            let p = self.p;
            let g = bisect(ga, gb, |g| key(theta_n(n, g, p)) - target);
            out.push((n, g));
        }
        out
    }

    /// D(θ) = (1/π) Σ_n Σ_{γ: θ_n(γ)=θ} ξ_n(γ) (docs/math.md §3, appendix C). Infinite (or very
    /// large) at θ = 0, θ = π and at the caustics.
    pub fn eval(&self, theta: f64) -> f64 {
        self.preimages(theta)
            .into_iter()
            .map(|(n, g)| xi_n(n, g, self.p))
            .sum::<f64>()
            / PI
    }

    /// D(θ) of a single order.
    pub fn eval_order(&self, n: u32, theta: f64) -> f64 {
        self.preimages_where(theta, |m| m == n)
            .into_iter()
            .map(|(n, g)| xi_n(n, g, self.p))
            .sum::<f64>()
            / PI
    }
}

/// Zonal SH coefficients of D about its own axis (docs/math.md §4):
/// `z_l = Σ_{n ≤ orders} ∫_0^{π/2} w_n sin 2γ · Y_l0(θ_n(γ)) dγ`, l < bands, times the
/// window's σ_l. γ-quadrature only; D is never sampled on a θ grid.
pub fn zonal_coefficients(p: f64, orders: u32, bands: u32, window: ZonalWindow) -> Vec<f64> {
    let rule = GammaRule::standard();
    let nb = bands as usize;
    let mut z = vec![0.0f64; nb];
    let mut pl = vec![0.0f64; nb];
    for (&g, &wq) in rule.nodes.iter().zip(&rule.weights) {
        let r = fresnel_r(g, p);
        let beta = refraction_beta(g, p);
        let base = wq * (2.0 * g).sin();
        for n in 1..=orders {
            let w = w_from_r(n, r);
            if w == 0.0 {
                continue;
            }
            // Y_l0 depends on cos θ only, and cos Θ(x) = cos x: no folding needed.
            let x = raw_angle(n, g, beta).cos();
            legendre(x, &mut pl);
            for l in 0..nb {
                z[l] += base * w * pl[l];
            }
        }
    }
    let sigma = window_factors(window, bands);
    for l in 0..nb {
        z[l] *= ((2 * l + 1) as f64 / (4.0 * PI)).sqrt() * sigma[l];
    }
    z
}

/// Legendre polynomials P_0..P_{len−1} at x.
fn legendre(x: f64, out: &mut [f64]) {
    if out.is_empty() {
        return;
    }
    out[0] = 1.0;
    if out.len() > 1 {
        out[1] = x;
    }
    for l in 2..out.len() {
        out[l] = ((2 * l - 1) as f64 * x * out[l - 1] - (l - 1) as f64 * out[l - 2]) / l as f64;
    }
}

#[derive(Serialize, Clone, Debug, PartialEq)]
pub struct OrderPower {
    pub n: u32,
    pub power: f64,
}

#[derive(Serialize, Clone, Debug, PartialEq)]
pub struct Caustic {
    pub n: u32,
    /// Scattering angle from the forward direction, degrees.
    pub deg: f64,
}

/// What the optics of one index of refraction amount to (for `rainbake optics`).
#[derive(Serialize, Clone, Debug, PartialEq)]
pub struct OpticsReport {
    pub ior: f64,
    /// P_n for the kept orders.
    pub orders: Vec<OrderPower>,
    /// Σ P_n over [`TOTAL_ORDERS`] orders (≈ 1: energy conservation).
    pub power_total: f64,
    /// Σ P_n over the kept orders (paper: "about 99.8%" for 9).
    pub power_kept: f64,
    pub caustics_deg: Vec<Caustic>,
    /// z_l, window applied.
    pub zonal: Vec<f64>,
}

/// Builds the [`OpticsReport`] for index p.
pub fn report(p: f64, orders: u32, bands: u32, window: ZonalWindow) -> OpticsReport {
    let order_powers: Vec<OrderPower> = (1..=orders)
        .map(|n| OrderPower {
            n,
            power: power_n(n, p),
        })
        .collect();
    let power_kept = order_powers.iter().map(|o| o.power).sum();
    let caustics_deg = (1..=orders)
        .filter_map(|n| {
            caustic_theta(n, p).map(|t| Caustic {
                n,
                deg: t.to_degrees(),
            })
        })
        .collect();
    OpticsReport {
        ior: p,
        orders: order_powers,
        power_total: power_sum(TOTAL_ORDERS, p),
        power_kept,
        caustics_deg,
        zonal: zonal_coefficients(p, orders, bands, window),
    }
}

impl fmt::Display for OpticsReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "raindrop optics, relative index p = {}", self.ior)?;
        writeln!(f, "  order   power P_n     caustic θ")?;
        for o in &self.orders {
            let c = self
                .caustics_deg
                .iter()
                .find(|c| c.n == o.n)
                .map(|c| format!("{:8.3}°", c.deg))
                .unwrap_or_else(|| "       —".into());
            writeln!(f, "  {:5}   {:.7}   {}", o.n, o.power, c)?;
        }
        writeln!(
            f,
            "  kept orders carry {:.4}% of the power (Σ over {} orders = {:.9})",
            100.0 * self.power_kept,
            TOTAL_ORDERS,
            self.power_total
        )?;
        write!(f, "  zonal z_l:")?;
        for z in &self.zonal {
            write!(f, " {z:+.6}")?;
        }
        writeln!(f)
    }
}

/// Why a plot could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("drawing the plot failed: {0}")]
    Draw(String),
    #[error("encoding the plot as PNG failed: {0}")]
    Encode(String),
    #[error("{path}: cannot write the plot: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// Plots D(θ) on a log scale against θ in degrees (the paper's Figure 3): the total in
/// black, each order in a light colour. Written as a PNG (atomically). Tick labels are
/// font8x8 glyphs blitted into the buffer, so no font file is needed.
/// θ samples of [`plot_distribution`]'s curves.
const PLOT_SAMPLES: usize = 1800;
/// Most θ_n evaluations a plot may cost (a few seconds on one core in a release build;
/// 1e9 took 43 s in a debug build).
pub const MAX_PLOT_EVALUATIONS: f64 = 3e8;

/// The monotone branches [`Distribution::new`] would build: per order, one per fold of the
/// unfolded angle over each side of the caustic, plus one. Near p = 1 the angle of order
/// n sweeps about (n − 1)π, so the count grows as orders²; computed from the ends of each
/// piece only, without building anything.
pub fn branch_count(p: f64, orders: u32) -> f64 {
    let mut total = 0.0;
    for n in 1..=orders {
        let raw = |g: f64| raw_angle(n, g, refraction_beta(g, p));
        for w in monotone_cuts(n, p).windows(2) {
            total += ((raw(w[1]) - raw(w[0])).abs() / PI).floor() + 1.0;
        }
    }
    total
}

/// Refuses a plot whose cost is out of proportion before any of it is spent: each θ
/// sample of each curve inverts every branch of its order by bisection (about 60 θ_n
/// evaluations), and the total curve inverts them all.
pub fn check_plot_cost(p: f64, orders: u32) -> Result<(), String> {
    let branches = branch_count(p, orders);
    let evaluations = (PLOT_SAMPLES + 1) as f64 * 2.0 * branches * 60.0;
    if evaluations > MAX_PLOT_EVALUATIONS {
        return Err(format!(
            "--plot at ior {p} with {orders} orders: D(θ) has {branches:.0} monotone branches \
             and would take about {:.0e} evaluations (at most {MAX_PLOT_EVALUATIONS:.0e}); \
             near an ior of 1 every order folds many times, so keep fewer orders or a larger ior",
            evaluations
        ));
    }
    Ok(())
}

pub fn plot_distribution(path: &Path, p: f64, orders: u32) -> Result<(), PlotError> {
    use plotters::prelude::*;
    const W: u32 = 900;
    const H: u32 = 560;
    let (ml, mr, mt, mb) = (72i32, 20i32, 36i32, 44i32);
    let dist = Distribution::new(p, orders);
    let samples = PLOT_SAMPLES;
    let (ymin, ymax) = (-4.0f64, 2.0f64);
    let clampy = |d: f64| {
        if d > 0.0 {
            d.log10().clamp(ymin, ymax)
        } else {
            ymin
        }
    };
    let thetas: Vec<f64> = (0..=samples)
        .map(|i| 180.0 * i as f64 / samples as f64)
        .collect();
    let mut buf = vec![255u8; (W * H * 3) as usize];
    let mut ticks_px: Vec<(i32, i32, String, bool)> = Vec::new();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (W, H)).into_drawing_area();
        let derr = |e: &dyn std::fmt::Display| PlotError::Draw(e.to_string());
        root.fill(&WHITE).map_err(|e| derr(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .margin_left(ml as u32)
            .margin_right(mr as u32)
            .margin_top(mt as u32)
            .margin_bottom(mb as u32)
            .build_cartesian_2d(0f64..180f64, ymin..ymax)
            .map_err(|e| derr(&e))?;
        let grid = RGBColor(225, 225, 225);
        for deg in (0..=180).step_by(30) {
            let x = deg as f64;
            chart
                .draw_series(LineSeries::new([(x, ymin), (x, ymax)], grid))
                .map_err(|e| derr(&e))?;
            let (px, py) = chart.backend_coord(&(x, ymin));
            ticks_px.push((px, py, format!("{deg}"), true));
        }
        for e in (ymin as i32)..=(ymax as i32) {
            let y = e as f64;
            chart
                .draw_series(LineSeries::new([(0.0, y), (180.0, y)], grid))
                .map_err(|e| derr(&e))?;
            let (px, py) = chart.backend_coord(&(0.0, y));
            ticks_px.push((px, py, format!("1e{e}"), false));
        }
        let palette = [
            RGBColor(230, 120, 120),
            RGBColor(120, 170, 230),
            RGBColor(120, 200, 120),
            RGBColor(220, 170, 80),
            RGBColor(170, 120, 220),
        ];
        for n in 1..=orders {
            let color = palette[(n as usize - 1) % palette.len()];
            let pts: Vec<(f64, f64)> = thetas
                .iter()
                .map(|&t| (t, clampy(dist.eval_order(n, t.to_radians()))))
                .collect();
            chart
                .draw_series(LineSeries::new(pts, color))
                .map_err(|e| derr(&e))?;
        }
        let total: Vec<(f64, f64)> = thetas
            .iter()
            .map(|&t| (t, clampy(dist.eval(t.to_radians()))))
            .collect();
        chart
            .draw_series(LineSeries::new(total, BLACK.stroke_width(2)))
            .map_err(|e| derr(&e))?;
        // Frame.
        chart
            .draw_series(LineSeries::new(
                [
                    (0.0, ymin),
                    (180.0, ymin),
                    (180.0, ymax),
                    (0.0, ymax),
                    (0.0, ymin),
                ],
                BLACK,
            ))
            .map_err(|e| derr(&e))?;
        root.present().map_err(|e| derr(&e))?;
    }
    for (px, py, label, is_x) in &ticks_px {
        let tw = 8 * label.len() as i32;
        if *is_x {
            blit_text(&mut buf, W, H, px - tw / 2, py + 8, label);
        } else {
            blit_text(&mut buf, W, H, px - tw - 8, py - 4, label);
        }
    }
    blit_text(
        &mut buf,
        W,
        H,
        ml,
        12,
        &format!("D(theta), log scale, p = {p}, orders 1..{orders}"),
    );
    blit_text(
        &mut buf,
        W,
        H,
        (W as i32) / 2 - 60,
        H as i32 - 18,
        "theta (degrees)",
    );
    let img = image::RgbImage::from_raw(W, H, buf)
        .ok_or_else(|| PlotError::Encode("buffer size".into()))?;
    let mut bytes = Vec::new();
    image::DynamicImage::ImageRgb8(img)
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .map_err(|e| PlotError::Encode(e.to_string()))?;
    crate::atomic::write_file(path, &bytes).map_err(|source| PlotError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// Draws ASCII text with the 8×8 font (black), clipped to the buffer.
fn blit_text(buf: &mut [u8], w: u32, h: u32, x0: i32, y0: i32, text: &str) {
    use font8x8::UnicodeFonts;
    for (i, ch) in text.chars().enumerate() {
        let Some(glyph) = font8x8::BASIC_FONTS.get(ch) else {
            continue;
        };
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) != 0 {
                    let x = x0 + 8 * i as i32 + col;
                    let y = y0 + row as i32;
                    if x >= 0 && y >= 0 && (x as u32) < w && (y as u32) < h {
                        let o = ((y as u32 * w + x as u32) * 3) as usize;
                        buf[o..o + 3].copy_from_slice(&[0, 0, 0]);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_legendre_integrates_polynomials() {
        let (x, w) = gauss_legendre(16);
        // ∫_{-1}^{1} t^30 dt = 2/31, exact for a 16-point rule (degree ≤ 31).
        let s: f64 = x.iter().zip(&w).map(|(t, w)| w * t.powi(30)).sum();
        assert!((s - 2.0 / 31.0).abs() < 1e-14, "{s}");
    }

    #[test]
    fn fold_range() {
        for x in [-7.0, -PI, -1.0, 0.0, 1.0, PI, 4.0, 10.0] {
            let t = fold(x);
            assert!((0.0..=PI).contains(&t));
            assert!((t.cos() - x.cos()).abs() < 1e-12);
        }
    }
}
