//! `[effects.splatter]`: splatter mattes on the ground (docs/math.md §6).
//!
//! Splatters lie on a horizontal ground plane `height` metres below the camera (given, or
//! the median ground height the depth map shows in its bottom quarter). Slot k of N lives
//! for `lifetime_s`, fades out linearly, and is reborn at a new uniform position on the
//! ground rectangle under the particle volume (x across the box, z from near to far) with
//! a new matte: all a pure function of (seed, k, t), like the drops.
//!
//! Number and size grow linearly with the rain's magnitude m = ρ / ρ_ref, ρ the drops per
//! m³ of the particle volume and ρ_ref = [`REFERENCE_DENSITY`]:
//! N = density · A · m (A the ground rectangle's area), diameter = size_m · (1 + m) / 2.
//!
//! Each splatter is a quad like a stroke (the cell stretched over the ellipse the disc
//! projects to), lit with the rain's own PRT colour for its view direction and blended
//! with the same C' = C + c·B model. Both twins draw the splatters first, far to near,
//! then the rain over them, into the one rain layer (passes/mod.rs, the order).

use super::table::SplatterSpec;
use crate::pack::Atlas;
use crate::runtime::error::RuntimeError;
use crate::runtime::passes::fog::NO_SURFACE;
use crate::runtime::sim::{Camera, Quad, Rain, apply, draw, uniform};
use ndarray::Array2;
use std::borrow::Cow;
use std::path::{Path, PathBuf};

/// Rain magnitude 1: 500 drops per m³ (Marshall–Palmer gives that near 3.5 mm/h over
/// diameters 0.5–3 mm).
pub const REFERENCE_DENSITY: f64 = 500.0;

/// Most live splatters.
pub const MAX_SPLATTERS: u64 = 200_000;

/// Splatters are drawn this fraction in front of their ground point for the depth test,
/// so a ground they lie on does not hide them.
pub const DEPTH_BIAS: f32 = 0.03;

/// The built-in set (data/splatters, made by scripts/data/make_splatters.py).
const BUILTIN: [&[u8]; 8] = [
    include_bytes!("../../../../data/splatters/splatter_01.png"),
    include_bytes!("../../../../data/splatters/splatter_02.png"),
    include_bytes!("../../../../data/splatters/splatter_03.png"),
    include_bytes!("../../../../data/splatters/splatter_04.png"),
    include_bytes!("../../../../data/splatters/splatter_05.png"),
    include_bytes!("../../../../data/splatters/splatter_06.png"),
    include_bytes!("../../../../data/splatters/splatter_07.png"),
    include_bytes!("../../../../data/splatters/splatter_08.png"),
];

const KEY: &str = "effects.splatter.mattes";

fn bad(path: &Path, message: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Input {
        path: path.to_path_buf(),
        message: format!("{KEY}: {message}"),
    }
}

/// A matte's size, checked: 1 to 512 px a side.
fn check_size(path: &Path, w: usize, h: usize) -> Result<(), RuntimeError> {
    if w == 0 || h == 0 || w > 512 || h > 512 {
        return Err(bad(
            path,
            format!("{w}×{h}: a matte must be 1 to 512 px a side"),
        ));
    }
    Ok(())
}

fn not_grey(path: &Path, color: image::ColorType) -> RuntimeError {
    bad(
        path,
        format!(
            "not greyscale ({color:?}): a splatter matte is an 8- or 16-bit greyscale PNG \
             (255 = opaque water)"
        ),
    )
}

fn decode(bytes: &[u8], path: &Path) -> Result<Array2<f32>, RuntimeError> {
    let img = image::load_from_memory(bytes).map_err(|e| bad(path, format!("not a PNG: {e}")))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    check_size(path, w, h)?;
    let v: Vec<f32> = match img {
        image::DynamicImage::ImageLuma8(g) => {
            g.into_raw().iter().map(|v| *v as f32 / 255.0).collect()
        }
        image::DynamicImage::ImageLuma16(g) => {
            g.into_raw().iter().map(|v| *v as f32 / 65535.0).collect()
        }
        other => return Err(not_grey(path, other.color())),
    };
    Ok(Array2::from_shape_vec((h, w), v).expect("decoded size"))
}

/// A matte's width and height from its header alone (no pixel decoded), with the checks
/// [`decode`] makes of them: size and greyscale.
fn header(bytes: &[u8], path: &Path) -> Result<(usize, usize), RuntimeError> {
    use image::ImageDecoder;
    let decoder = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| bad(path, format!("not a PNG: {e}")))?
        .into_decoder()
        .map_err(|e| bad(path, format!("not a PNG: {e}")))?;
    let (w, h) = decoder.dimensions();
    let (w, h) = (w as usize, h as usize);
    check_size(path, w, h)?;
    match decoder.color_type() {
        image::ColorType::L8 | image::ColorType::L16 => Ok((w, h)),
        other => Err(not_grey(path, other)),
    }
}

/// A matte's name and bytes.
type Source = (PathBuf, Cow<'static, [u8]>);

/// The mattes' names and bytes: the built-in set, or every `*.png` of `folder` (sorted by
/// name).
fn sources(folder: Option<&Path>) -> Result<Vec<Source>, RuntimeError> {
    let Some(dir) = folder else {
        return Ok(BUILTIN
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let name = PathBuf::from(format!("<built-in splatter_{:02}.png>", i + 1));
                (name, Cow::Borrowed(*b))
            })
            .collect());
    };
    let entries =
        std::fs::read_dir(dir).map_err(|e| bad(dir, format!("cannot read the folder: {e}")))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(bad(dir, "the folder holds no PNG mattes"));
    }
    files
        .into_iter()
        .map(|p| {
            let bytes = crate::files::read_input(&p, 64 << 20)
                .map_err(|e| bad(&p, format!("cannot read: {e}")))?;
            Ok((p, Cow::Owned(bytes)))
        })
        .collect()
}

/// Columns of the splatter atlas.
const COLUMNS: u32 = 8;

/// The atlas [`load_set`] will make, from the mattes' headers: how many mattes, and the
/// atlas's width and height in pixels (each cell as large as the largest matte).
pub fn set_size(folder: Option<&Path>) -> Result<(u32, [u32; 2]), RuntimeError> {
    let sizes: Vec<(usize, usize)> = sources(folder)?
        .iter()
        .map(|(p, b)| header(b, p))
        .collect::<Result<_, _>>()?;
    let cw = sizes.iter().map(|s| s.0).max().unwrap_or(1) as u32;
    let ch = sizes.iter().map(|s| s.1).max().unwrap_or(1) as u32;
    let rows = (sizes.len() as u32).div_ceil(COLUMNS).max(1);
    Ok((sizes.len() as u32, [COLUMNS * cw, rows * ch]))
}

/// The splatter mattes as an atlas, and how many there are: the built-in set, or every
/// `*.png` of `folder` (sorted by name), each centred in a cell as large as the largest.
pub fn load_set(folder: Option<&Path>) -> Result<(Atlas, u32), RuntimeError> {
    let mattes: Vec<Array2<f32>> = sources(folder)?
        .iter()
        .map(|(p, b)| decode(b, p))
        .collect::<Result<_, _>>()?;
    let cw = mattes.iter().map(|m| m.dim().1).max().unwrap_or(1);
    let ch = mattes.iter().map(|m| m.dim().0).max().unwrap_or(1);
    let centred: Vec<Array2<f32>> = mattes
        .iter()
        .map(|m| {
            let (h, w) = m.dim();
            let (ox, oy) = ((cw - w) / 2, (ch - h) / 2);
            Array2::from_shape_fn((ch, cw), |(y, x)| {
                if y >= oy && x >= ox && y - oy < h && x - ox < w {
                    m[[y - oy, x - ox]]
                } else {
                    0.0
                }
            })
        })
        .collect();
    Ok((
        Atlas::from_mattes(&centred, cw as u32, ch as u32, COLUMNS),
        centred.len() as u32,
    ))
}

/// The median height below the camera of the surface seen in the depth map's bottom
/// quarter (the ground, in a plate that shows any), or `None` when no pixel there is a
/// surface below the camera.
pub fn ground_height(depth: &Array2<f32>, camera: &Camera) -> Option<f64> {
    let k = &camera.intrinsics;
    let (h, w) = depth.dim();
    let mut hs: Vec<f64> = Vec::new();
    for y in (h - h / 4).min(h.saturating_sub(1))..h {
        for x in 0..w {
            let d = depth[[y, x]];
            if d >= NO_SURFACE {
                continue;
            }
            let d = d as f64;
            let cam = [
                (x as f64 + 0.5 - k.cx) / k.fx * d,
                -(y as f64 + 0.5 - k.cy) / k.fy * d,
                -d,
            ];
            // Camera → yaw frame: to_camera transposed.
            let m = &camera.to_camera;
            let yy = m[0][1] * cam[0] + m[1][1] * cam[1] + m[2][1] * cam[2];
            if yy < 0.0 {
                hs.push(-yy);
            }
        }
    }
    if hs.is_empty() {
        return None;
    }
    hs.sort_by(f64::total_cmp);
    Some(hs[hs.len() / 2])
}

/// The splatter field of a scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Splatters {
    /// Live splatters at any time.
    pub count: u64,
    /// Diameter in metres.
    pub size_m: f64,
    pub lifetime_s: f64,
    pub opacity: f64,
    /// Ground plane, metres below the camera.
    pub height_m: f64,
    pub seed: u64,
    /// Ground rectangle (yaw frame): x from `x0` over `width`, z from `z0` over `depth`.
    pub x0: f64,
    pub width: f64,
    pub z0: f64,
    pub depth: f64,
    /// Mattes to choose from.
    pub cells: u32,
}

/// A splatter whose α × area (in pixels) is below this is culled: a quarter of one 8-bit
/// step on a single pixel, invisible in any output, yet it would still cost a quad.
pub const MIN_COVERAGE: f64 = 1.0 / 1024.0;

impl Splatters {
    pub fn new(spec: &SplatterSpec, rain: &Rain, height_m: f64, cells: u32) -> Splatters {
        let v = &rain.volume;
        let m = rain.density_per_m3() / REFERENCE_DENSITY;
        let area = v.size[0] * v.size[2];
        let count = (spec.density * area * m)
            .round()
            .clamp(0.0, MAX_SPLATTERS as f64) as u64;
        Splatters {
            count,
            size_m: spec.size_m * (1.0 + m) * 0.5,
            lifetime_s: spec.lifetime_s,
            opacity: spec.opacity,
            height_m,
            seed: spec.seed.unwrap_or(rain.seed) ^ 0x5eed_5a1a_77e2,
            x0: v.min[0],
            width: v.size[0],
            z0: v.min[2],
            depth: v.size[2],
            cells,
        }
    }

    /// The splatter quads of frame `frame`, far to near (ties by slot).
    pub fn quads(&self, camera: &Camera, frame: u64) -> Vec<Quad> {
        use rayon::prelude::*;
        if self.cells == 0 {
            return Vec::new();
        }
        let t = frame as f64 / camera.fps;
        let life = self.lifetime_s;
        let s = self.seed;
        let mut list: Vec<(Quad, u64)> = (0..self.count)
            .into_par_iter()
            .filter_map(|k| {
                let tau = t / life + uniform(s, k, 0);
                let generation = tau.floor();
                let age = tau - generation;
                let g = generation as u64;
                // Fresh draws per life: counters 8 + 4g + j never collide with 0.
                let u = |j: u64| (draw(s, k, 8 + 4 * g + j) >> 11) as f64 / (1u64 << 53) as f64;
                let p = [
                    self.x0 + self.width * u(0),
                    -self.height_m,
                    self.z0 + self.depth * u(1),
                ];
                let cell = ((u(2) * self.cells as f64) as u32).min(self.cells - 1);
                self.quad(camera, p, cell, self.opacity * (1.0 - age))
                    .map(|q| (q, k))
            })
            .collect();
        list.sort_by(|a, b| b.0.depth.total_cmp(&a.0.depth).then(a.1.cmp(&b.1)));
        list.into_iter().map(|(q, _)| q).collect()
    }

    /// The quad of a splatter centred at ground point `p` (yaw frame), or `None` when
    /// culled (outside near/far, off screen, or covering less than [`MIN_COVERAGE`]). A
    /// splatter under a pixel across either way is drawn one pixel across with its α
    /// scaled by its true extent, so its coverage (α × area) is kept, as for thin strokes
    /// (`sim::strokes::project`).
    fn quad(&self, camera: &Camera, p: [f64; 3], cell: u32, alpha: f64) -> Option<Quad> {
        let r = 0.5 * self.size_m;
        let c = apply(&camera.to_camera, p);
        let z = -c[2];
        if !(z.is_finite() && z > camera.near && z <= camera.far) || alpha <= 0.0 {
            return None;
        }
        let far = apply(&camera.to_camera, [p[0], p[1], p[2] - r]);
        let side = apply(&camera.to_camera, [p[0] + r, p[1], p[2]]);
        if -far[2] <= camera.near {
            return None;
        }
        let sc = camera.project(c);
        let sf = camera.project(far);
        let ss = camera.project(side);
        // Rows run from the splatter's far edge to its near edge (down the screen).
        let a = [sc[0] - sf[0], sc[1] - sf[1]];
        let mut half_len = (a[0] * a[0] + a[1] * a[1]).sqrt();
        let mut half_wid = ((ss[0] - sc[0]).powi(2) + (ss[1] - sc[1]).powi(2)).sqrt();
        if !(half_len > 1e-3 && half_wid > 1e-3 && half_len.is_finite() && half_wid.is_finite()) {
            return None;
        }
        if alpha * 4.0 * half_len * half_wid < MIN_COVERAGE {
            return None;
        }
        let axis = [a[0] / half_len, a[1] / half_len];
        let mut alpha = alpha;
        for h in [&mut half_len, &mut half_wid] {
            if *h < 0.5 {
                alpha *= *h / 0.5;
                *h = 0.5;
            }
        }
        let ex = (axis[0] * half_len).abs() + (axis[1] * half_wid).abs();
        let ey = (axis[1] * half_len).abs() + (axis[0] * half_wid).abs();
        if sc[0] + ex < 0.0
            || sc[0] - ex > camera.width as f64
            || sc[1] + ey < 0.0
            || sc[1] - ey > camera.height as f64
        {
            return None;
        }
        let wd = apply(&camera.to_world, p);
        let n = (wd[0] * wd[0] + wd[1] * wd[1] + wd[2] * wd[2]).sqrt();
        Some(Quad {
            center: [sc[0] as f32, sc[1] as f32],
            axis: [axis[0] as f32, axis[1] as f32],
            half: [half_len as f32, half_wid as f32],
            alpha_scale: alpha as f32,
            depth: z as f32 * (1.0 - DEPTH_BIAS),
            dir: [(wd[0] / n) as f32, (wd[1] / n) as f32, (wd[2] / n) as f32],
            cell,
            across: [-half_wid as f32, half_wid as f32],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::scene::Scene;

    /// A level camera 1.6 m over the ground; 10 cm splatters.
    fn setup() -> (Camera, Splatters) {
        let s = Scene::parse(
            "[camera]\nwidth = 640\nheight = 480\nhfov_deg = 40\nexposure_s = 0.016\n\
             [rain]\ncount = 10\nnear = 0.5\nfar = 200.0\n[plate]\ncolor = [0.3, 0.3, 0.3]\n",
            Path::new("t.toml"),
        )
        .unwrap();
        let sp = Splatters {
            count: 1,
            size_m: 0.1,
            lifetime_s: 0.1,
            opacity: 0.8,
            height_m: 1.6,
            seed: 1,
            x0: -1.0,
            width: 2.0,
            z0: -100.0,
            depth: 99.0,
            cells: 1,
        };
        (Camera::from_scene(&s), sp)
    }

    /// Coverage α × area is the same whether a splatter is drawn at its true size or, under
    /// a pixel, one pixel across with α scaled: near (over a pixel both ways), mid (under
    /// a pixel along its foreshortened length only) and far (under a pixel both ways).
    #[test]
    fn sub_pixel_splatters_keep_their_coverage() {
        let (cam, sp) = setup();
        let r = 0.5 * sp.size_m;
        let mut kinds = [0; 3];
        for z in [-7.0, -12.0, -25.0, -60.0, -150.0] {
            let p = [0.0, -sp.height_m, z];
            // True half extents on screen, from the projection of the edge points.
            let sc = cam.project(apply(&cam.to_camera, p));
            let sf = cam.project(apply(&cam.to_camera, [p[0], p[1], p[2] - r]));
            let ss = cam.project(apply(&cam.to_camera, [p[0] + r, p[1], p[2]]));
            let hl = (sc[0] - sf[0]).hypot(sc[1] - sf[1]);
            let hw = (ss[0] - sc[0]).hypot(ss[1] - sc[1]);
            let q = sp
                .quad(&cam, p, 0, sp.opacity)
                .unwrap_or_else(|| panic!("{z}: culled"));
            assert!(q.half[0] >= 0.5 && q.half[1] >= 0.5, "{z}: {:?}", q.half);
            let got = q.alpha_scale as f64 * q.half[0] as f64 * q.half[1] as f64;
            let want = sp.opacity * hl * hw;
            assert!((got - want).abs() <= 1e-5 * want, "{z}: {got} vs {want}");
            kinds[(hl < 0.5) as usize + (hw < 0.5) as usize] += 1;
        }
        // The cases cover all three regimes.
        assert!(kinds.iter().all(|&k| k > 0), "{kinds:?}");
        // Below MIN_COVERAGE (α × area in pixels) a splatter is culled, above it drawn.
        let p = [0.0, -sp.height_m, -12.0];
        let q = sp.quad(&cam, p, 0, 1.0).unwrap();
        let area = q.alpha_scale as f64 * 4.0 * q.half[0] as f64 * q.half[1] as f64;
        assert!(sp.quad(&cam, p, 0, 0.9 * MIN_COVERAGE / area).is_none());
        assert!(sp.quad(&cam, p, 0, 1.1 * MIN_COVERAGE / area).is_some());
    }
}
