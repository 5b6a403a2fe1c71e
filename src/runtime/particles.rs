//! Deterministic particles (docs/math.md §7): frame t is a pure function of (seed, t), so any
//! frame renders the same whether or not the frames before it were rendered.
//!
//! Every particle id draws its random numbers from a counter-based hash (SplitMix64 of
//! seed, id and a draw index): no generator state is carried between particles or frames.
//! Positions are uniform in a box in front of the camera; each drop falls at its terminal
//! velocity and is wrapped to the box's top when it leaves the bottom, by modular
//! arithmetic on the fall distance (so frame t needs no history).
//!
//! Frames: the box lives in the "yaw frame", the world turned by the camera's yaw about
//! +y and centred on the camera (x right, y up, −z ahead). Camera coordinates come from it
//! by the pitch and roll; world directions (for the lighting) by the yaw.

use crate::pack::Pack;
use crate::runtime::scene::{Intrinsics, Scene};

/// The SplitMix64 finaliser (Steele, Lea & Flood 2014): a bijective 64-bit mix.
#[inline]
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The `k`-th random 64-bit word of particle `id` under `seed`.
#[inline]
pub fn draw(seed: u64, id: u64, k: u64) -> u64 {
    splitmix64(splitmix64(seed ^ splitmix64(id)).wrapping_add(k))
}

/// The `k`-th uniform number in [0, 1) of particle `id`.
#[inline]
pub fn uniform(seed: u64, id: u64, k: u64) -> f64 {
    (draw(seed, id, k) >> 11) as f64 / (1u64 << 53) as f64
}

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

/// Rain as the renderer moves it: wind (docs/math.md §6) on top of the fall.
pub use crate::runtime::passes::wind::Wind;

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

pub use crate::runtime::scene::Opacity;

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

/// What the particle system needs from one of the pack's strokes: its atlas cell, and the
/// stroke's extent there in cell pixels as [`crate::pack::Atlas::cell_extent`] measures
/// it (the half-maximum definition the manifest uses; docs/math.md §7: the matte is stretched
/// onto the streak).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StrokeShape {
    /// The atlas cell the stroke is drawn from (its manifest `cell` rectangle).
    pub cell: u32,
    /// Half-maximum length along the stroke and width across it, in cell pixels.
    pub length_px: f32,
    pub width_px: f32,
    /// The matte's integral over its half-maximum rectangle, Σα / (length × width): the
    /// stroke's ∫α on screen is `fill` × its drawn length × width (photometry, [`project`]).
    pub fill: f32,
    /// The matte's largest α (α × scale stays ≤ 1).
    pub peak: f32,
    /// Cell columns `[lo, hi]` (cell pixels, 0 ≤ lo < hi ≤ cell width) outside which the
    /// stroke's bilinear matte (`cpu::sample_matte`) is exactly zero: a stroke is a few
    /// pixels wide in a wider cell, and its quad is cropped to these columns, so no
    /// fragment is spent where the matte cannot be non-zero ([`matte_support`]).
    pub support: [f32; 2],
}

impl StrokeShape {
    /// The shape of the stroke in atlas cell `cell`, measured there.
    pub fn of_cell(atlas: &crate::pack::Atlas, cell: u32) -> StrokeShape {
        let (cw, ch) = (atlas.cell_width as f32, atlas.cell_height as f32);
        let e = atlas.cell_extent(cell as usize);
        // An empty or degenerate cell (a hand-painted atlas) still gives finite numbers;
        // it draws nothing, as its matte is zero.
        let length_px = e.length_px.clamp(1.0, ch);
        let width_px = e.width_px.clamp(0.5, cw);
        StrokeShape {
            cell,
            length_px,
            width_px,
            fill: e.integral / (length_px * width_px),
            peak: e.peak,
            support: matte_support(atlas, cell),
        }
    }
}

/// Stroke shapes from a pack: stroke i is drawn from the cell its manifest entry names
/// (the loader checked it is one of the atlas's cells), measured in atlas.png itself, so
/// a repainted cell is stretched by its new extent.
pub fn stroke_shapes(pack: &Pack) -> Vec<StrokeShape> {
    pack.manifest
        .strokes
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let cell = pack.atlas.cell_index(s.cell).unwrap_or(i as u32);
            StrokeShape::of_cell(&pack.atlas, cell)
        })
        .collect()
}

/// The columns `[lo, hi]` of atlas cell `cell` (cell pixels) outside which its bilinear
/// matte is exactly zero. With c0 and c1 the first and last columns holding a non-zero
/// texel, sampling at cell column `col` reads texels ⌊col − ½⌋ and ⌊col − ½⌋ + 1, so it
/// can be non-zero only for col ∈ (c0 − ½, c1 + 3/2); clamped to the cell. An empty cell
/// (or one beyond the atlas) keeps the whole width.
pub fn matte_support(atlas: &crate::pack::Atlas, cell: u32) -> [f32; 2] {
    let (cw, ch) = (atlas.cell_width as usize, atlas.cell_height as usize);
    let full = [0.0, cw as f32];
    let cols = atlas.columns.max(1);
    let (ox, oy) = ((cell % cols) as usize * cw, (cell / cols) as usize * ch);
    let w = atlas.width() as usize;
    if cw == 0 || ox + cw > w || (oy + ch) * w > atlas.pixels.len() {
        return full;
    }
    let lit = |x: usize| (0..ch).any(|y| atlas.pixels[(oy + y) * w + ox + x] != 0);
    match ((0..cw).find(|&x| lit(x)), (0..cw).rev().find(|&x| lit(x))) {
        (Some(c0), Some(c1)) => [(c0 as f32 - 0.5).max(0.0), (c1 as f32 + 1.5).min(cw as f32)],
        _ => full,
    }
}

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

/// A drop's stroke on screen: an oriented rectangle in pixel coordinates, with the cell
/// stretched over it. Shared verbatim by the CPU twin and the GPU's instance buffer.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Quad {
    /// Centre in pixels.
    pub center: [f32; 2],
    /// Unit vector along the streak, pointing the way the drop moves on screen (cell rows
    /// increase along it).
    pub axis: [f32; 2],
    /// Half length along `axis` and half width across it, in pixels.
    pub half: [f32; 2],
    /// Multiplies the matte's α: the stroke's brightness ([`project`]'s opacity rules).
    pub alpha_scale: f32,
    /// Camera depth of the drop (metres), for the plate-depth test and the draw order.
    pub depth: f32,
    /// Unit world direction from the eye through the drop.
    pub dir: [f32; 3],
    /// Atlas cell.
    pub cell: u32,
    /// The offsets across the streak, in pixels from `center` (within ±`half[1]`),
    /// between which the stroke's matte can be non-zero ([`StrokeShape::support`]): the
    /// quad is drawn only there, while the matte keeps its full width `2·half[1]`.
    pub across: [f32; 2],
}

/// The narrowest stroke drawn, in pixels. A narrower matte profile sampled at pixel
/// centres aliases: its sum over a row swings with the sub-pixel position of the stroke
/// (by ±6 % for a Gaussian of 1 px half-maximum width, under ±0.1 % at 1.5 px), so a
/// sub-pixel drop is drawn 1.5 px wide with its α lowered to keep its coverage.
pub const MIN_WIDTH_PX: f64 = 1.5;

/// Projects a particle to its stroke quad, or `None` when it is culled: an end behind the
/// camera or at/before the near plane (no giant quads), beyond the far plane, non-finite,
/// or entirely off screen.
///
/// Geometry (docs/math.md §7, §14): the streak's length is the screen distance the drop travels
/// during the exposure plus its projected diameter d = √(fx·fy)·D/z (at least one pixel;
/// a sphere moving a distance L paints a streak L + d long), its width d (at least
/// [`MIN_WIDTH_PX`]); with a lens (depth of field) both grow by the circle of confusion b
/// ([`Lens::coc_px`]). The stroke's half-maximum length and width in its cell
/// ([`StrokeShape`]) are stretched to these, so the drawn stroke's half-maximum extent is
/// the drop's.
///
/// Opacity (`lighting.opacity`, docs/math.md §14): the matte gives the shape, and
/// * `Physical` (the default) sets its brightness: the stroke's ∫α dA over the image is the
///   drop's projected area π d²/4 (Garg & Nayar 2007: a drop covers each pixel it
///   crosses for the time it takes to cross it, so its time-integrated coverage is its
///   cross-section whatever the exposure; a fast shutter gives a short opaque dash, a slow
///   one a long faint streak). The α scale is that area over the matte's integral on the
///   quad, `fill` × length × width;
/// * `Matte` keeps the paper's rule: the matte's own α, scaled by d below one pixel.
///
/// Either way α is multiplied by `opacity_gain`, and the scale is clamped so that the
/// matte's peak stays at α ≤ 1: a stroke that would need more (a matte much fainter than
/// its half-maximum box, a large gain) is drawn opaque and falls short of its area. Depth
/// of field spreads the same ∫α over the larger stroke.
pub fn project(
    p: &Particle,
    camera: &Camera,
    shape: StrokeShape,
    cell: (u32, u32),
) -> Option<Quad> {
    project_with(p, camera, shape, cell, None)
}

/// Strokes narrower than this (pixels) get their α scale from the pixels they actually
/// cover ([`project_onto`]).
pub const EXACT_COVERAGE_WIDTH_PX: f64 = 4.0;

/// [`project`], sampling `atlas` for the narrow strokes (drawn under
/// [`EXACT_COVERAGE_WIDTH_PX`] wide, most drops of most scenes): a matte a few texels wide,
/// stretched onto one or two pixels, is interpolated bilinearly between texels less than
/// a pixel apart, a profile with kinks that pixel centres sample unevenly; its sum over a
/// stroke then swings with the stroke's sub-pixel position (by ±6 % for a vertical 1.5 px
/// wide stroke of a Gaussian matte) around the matte's integral. So for those strokes the
/// α scale is set from that sum, to the ∫α the opacity rule means (the drop's area, or
/// the matte's coverage `fill` × length × width × scale) — the twins' own arithmetic (`cpu::quad_alpha` at pixel
/// centres, what the GPU draws too), over the pixels the quad covers: about as many
/// samples per frame as the CPU twin's drawing of those strokes. Wider strokes keep the
/// integral (their sampling error is about 1 %). The draw list ([`quads`]) is made with
/// it.
pub fn project_onto(
    p: &Particle,
    camera: &Camera,
    shape: StrokeShape,
    atlas: &crate::pack::Atlas,
) -> Option<Quad> {
    project_with(
        p,
        camera,
        shape,
        (atlas.cell_width, atlas.cell_height),
        Some(atlas),
    )
}

/// Σ of the quad's matte α over the pixel centres inside its drawn rectangle (not clipped
/// to any image), row by row over the pixels each row can hold.
fn sampled_alpha(q: &Quad, atlas: &crate::pack::Atlas) -> f64 {
    let (ax, ay) = (q.axis[0] as f64, q.axis[1] as f64);
    let (cx, cy) = (q.center[0] as f64, q.center[1] as f64);
    let hl = q.half[0] as f64;
    let (b0, b1) = (q.across[0] as f64, q.across[1] as f64);
    let ext = (ax * hl).abs().max((ay * hl).abs()) + b0.abs().max(b1.abs()) + 1.0;
    let (y0, y1) = ((cy - ext).floor() as i64, (cy + ext).ceil() as i64);
    let mut sum = 0.0;
    for y in y0..=y1 {
        let dy = y as f64 + 0.5 - cy;
        // a = dx·ax + dy·ay ∈ [−hl, hl] and b = dx·ay − dy·ax ∈ [b0, b1], as intervals of dx.
        let mut lo = f64::NEG_INFINITY;
        let mut hi = f64::INFINITY;
        let mut cut = |k: f64, c: f64, min: f64, max: f64| {
            if k.abs() < 1e-12 {
                if c < min - 1e-6 || c > max + 1e-6 {
                    lo = f64::INFINITY;
                }
            } else {
                let (u, v) = ((min - c) / k, (max - c) / k);
                lo = lo.max(u.min(v));
                hi = hi.min(u.max(v));
            }
        };
        cut(ax, dy * ay, -hl, hl);
        cut(ay, -dy * ax, b0, b1);
        if lo > hi {
            continue;
        }
        // Pixel centres x + ½ in [cx + lo, cx + hi], one pixel of slack each side (the
        // exact test is quad_alpha's own).
        let (x0, x1) = (
            (cx + lo - 0.5).floor() as i64 - 1,
            (cx + hi - 0.5).ceil() as i64 + 1,
        );
        for x in x0..=x1 {
            let pc = [x as f32 + 0.5, y as f32 + 0.5];
            sum += crate::runtime::cpu::quad_alpha(atlas, q, pc) as f64;
        }
    }
    sum
}

fn project_with(
    p: &Particle,
    camera: &Camera,
    shape: StrokeShape,
    cell: (u32, u32),
    atlas: Option<&crate::pack::Atlas>,
) -> Option<Quad> {
    let (z0, z1) = (-p.start[2], -p.end[2]);
    let ok = |z: f64| z.is_finite() && z > camera.near && z <= camera.far;
    if !(ok(z0) && ok(z1)) {
        return None;
    }
    let s0 = camera.project(p.start);
    let s1 = camera.project(p.end);
    let zm = 0.5 * (z0 + z1);
    let k = &camera.intrinsics;
    let diameter_px = (k.fx * k.fy).sqrt() * p.diameter_m / zm;
    let (dx, dy) = (s1[0] - s0[0], s1[1] - s0[1]);
    let travel = (dx * dx + dy * dy).sqrt();
    let axis = if travel > 1e-9 {
        [dx / travel, dy / travel]
    } else {
        [0.0, 1.0]
    };
    let coc = camera.lens.map_or(0.0, |l| l.coc_px(zm));
    let (streak, w_eff, scale) = match camera.opacity {
        Opacity::Physical => {
            let streak = travel + (diameter_px + coc).max(1.0);
            let w_eff = (diameter_px + coc).max(MIN_WIDTH_PX);
            let area = 0.25 * std::f64::consts::PI * diameter_px * diameter_px;
            let matte = shape.fill as f64 * streak * w_eff;
            (streak, w_eff, if matte > 0.0 { area / matte } else { 0.0 })
        }
        Opacity::Matte => {
            // The paper's stroke: one pixel wide at least, α scaled by the width below it;
            // a lens spreads its ∫α over the larger stroke.
            let (l0, w0) = (travel + diameter_px.max(1.0), diameter_px.max(1.0));
            let streak = travel + (diameter_px + coc).max(1.0);
            let w_eff = (diameter_px + coc).max(1.0);
            (
                streak,
                w_eff,
                diameter_px.min(1.0) * (l0 * w0) / (streak * w_eff),
            )
        }
    };
    let max_scale = 1.0 / (shape.peak as f64).max(1e-6);
    let mut alpha_scale = (scale * camera.opacity_gain).min(max_scale);
    let half_len = 0.5 * cell.1 as f64 * streak / shape.length_px as f64;
    let half_wid = 0.5 * cell.0 as f64 * w_eff / shape.width_px as f64;
    let center = [0.5 * (s0[0] + s1[0]), 0.5 * (s0[1] + s1[1])];
    // Cell column → offset across the streak: the cell's width spans ±half_wid.
    let across = |col: f32| ((2.0 * col as f64 / cell.0 as f64 - 1.0) * half_wid) as f32;
    let vals = [center[0], center[1], half_len, half_wid, alpha_scale];
    if vals.iter().any(|v| !v.is_finite()) || alpha_scale <= 0.0 {
        return None;
    }
    // Off screen: the quad's bounding box misses the image.
    let ex = (axis[0] * half_len).abs() + (axis[1] * half_wid).abs();
    let ey = (axis[1] * half_len).abs() + (axis[0] * half_wid).abs();
    if center[0] + ex < 0.0
        || center[0] - ex > camera.width as f64
        || center[1] + ey < 0.0
        || center[1] - ey > camera.height as f64
    {
        return None;
    }
    let mut q = Quad {
        center: [center[0] as f32, center[1] as f32],
        axis: [axis[0] as f32, axis[1] as f32],
        half: [half_len as f32, half_wid as f32],
        alpha_scale: 1.0,
        depth: zm as f32,
        dir: [
            p.view_dir[0] as f32,
            p.view_dir[1] as f32,
            p.view_dir[2] as f32,
        ],
        cell: shape.cell,
        across: [across(shape.support[0]), across(shape.support[1])],
    };
    if let Some(atlas) = atlas
        && w_eff < EXACT_COVERAGE_WIDTH_PX
    {
        // The ∫α the rule means (the drop's area, or the matte's own coverage), met by
        // the pixels actually sampled.
        let coverage = scale * camera.opacity_gain * shape.fill as f64 * streak * w_eff;
        let sum = sampled_alpha(&q, atlas);
        if sum > 0.0 {
            alpha_scale = (coverage / sum).min(max_scale);
        }
    }
    q.alpha_scale = alpha_scale as f32;
    Some(q)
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

/// The draw list of frame `frame`: visible quads sorted far to near (ties by particle
/// id), the compositing order both the CPU twin and the GPU use. Returns the quads and the
/// id of the particle each came from.
pub fn quads(
    rain: &Rain,
    camera: &Camera,
    shapes: &[StrokeShape],
    atlas: &crate::pack::Atlas,
    frame: u64,
) -> (Vec<Quad>, Vec<u64>) {
    use rayon::prelude::*;
    if rain.mattes == 0 || shapes.is_empty() {
        return (Vec::new(), Vec::new());
    }
    let mut list: Vec<(Quad, u64)> = (0..rain.count)
        .into_par_iter()
        .filter_map(|id| {
            let p = particle(rain, camera, id, frame);
            let shape = shapes[(p.matte as usize).min(shapes.len() - 1)];
            project_onto(&p, camera, shape, atlas).map(|q| (q, id))
        })
        .collect();
    list.sort_by(|a, b| b.0.depth.total_cmp(&a.0.depth).then(a.1.cmp(&b.1)));
    list.into_iter().unzip()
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

    #[test]
    fn uniform_draws_are_spread() {
        // Mean of U[0,1) over 10k ids: 0.5 ± 4σ, σ = 1/sqrt(12·10⁴) = 0.0029.
        let m: f64 = (0..10_000).map(|i| uniform(7, i, 0)).sum::<f64>() / 1e4;
        assert!((m - 0.5).abs() < 0.012, "{m}");
    }
}
