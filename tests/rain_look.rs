//! Rain that looks like rain: one unit system for stroke geometry, strokes held
//! to their drop's projected path and diameter, physical photometry, the footage's
//! direction on request, stills under any frame range, depth of field, and a render →
//! extract round trip.
//!
//! Every expected value comes from the camera model computed here (pinhole projection of
//! the drop's own start and end, its diameter f·D/z, the thin-lens circle of
//! confusion), never from rainbake's quads; the measurements are made on the rendered
//! rain α (the `rain.A` layer).

mod common;

use common::{angle_diff, gpu_renderer, psnr, rainbake, short_stroke_pack, synthetic_pack};
use ndarray::{Array2, Array3};
use rainbake::light::{OpticsSettings, ZonalWindow};
use rainbake::pack::Pack;
use rainbake::runtime::scene::Scene;
use rainbake::runtime::sim::{self as particles, Particle};
use rainbake::runtime::{Device, Renderer};
use std::path::Path;

fn optics() -> OpticsSettings {
    OpticsSettings {
        ior: [1.331, 1.333, 1.337],
        orders: 9,
        bands: 4,
        window: ZonalWindow::None,
        table_resolution: 16,
    }
}

fn grey_env() -> Vec<[f32; 3]> {
    let mut e = vec![[0.0f32; 3]; 16];
    e[0] = [1.5, 1.5, 1.5];
    e
}

fn scene(text: &str) -> Scene {
    Scene::parse(text, Path::new("test.toml")).unwrap()
}

const W: usize = 640;
const H: usize = 480;

/// A 640×480 camera, hfov 50°, over black, no drops of its own; `extra` adds keys to
/// `[camera]` and `tail` whole tables.
fn camera_scene(extra: &str, tail: &str) -> Scene {
    scene(&format!(
        "[camera]\nwidth = {W}\nheight = {H}\nhfov_deg = 50\nexposure_s = 0.02\n{extra}\n\
         [rain]\ncount = 0\nnear = 0.1\nfar = 40\n[plate]\ncolor = [0.0, 0.0, 0.0]\n{tail}"
    ))
}

/// The pinhole of a 640-px-wide, 50° camera, computed here: f = (W/2) / tan(25°).
fn focal_px() -> f64 {
    0.5 * W as f64 / 25f64.to_radians().tan()
}

/// Camera space (x right, y up, looking along −z) → pixels (x right, y down).
fn pinhole(p: [f64; 3]) -> [f64; 2] {
    let f = focal_px();
    let z = -p[2];
    [0.5 * W as f64 + f * p[0] / z, 0.5 * H as f64 - f * p[1] / z]
}

/// A drop of diameter `d_mm` at camera-space `start` moving with `vel` (m/s) for `t` s.
fn drop(start: [f64; 3], vel: [f64; 3], t: f64, d_mm: f64) -> Particle {
    Particle {
        id: 0,
        matte: 0,
        diameter_m: d_mm * 1e-3,
        start,
        end: [
            start[0] + vel[0] * t,
            start[1] + vel[1] * t,
            start[2] + vel[2] * t,
        ],
        view_dir: [0.0, 0.0, -1.0],
    }
}

/// What the camera model says of a drop: the pixel direction of its motion, its streak
/// length (path over the shutter plus its diameter, at least one pixel) and its projected
/// diameter, at the mean depth.
struct Expected {
    dir: [f64; 2],
    length: f64,
    diameter: f64,
    depth: f64,
}

fn expected(p: &Particle) -> Expected {
    let (a, b) = (pinhole(p.start), pinhole(p.end));
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let travel = dx.hypot(dy);
    let depth = -0.5 * (p.start[2] + p.end[2]);
    let diameter = focal_px() * p.diameter_m / depth;
    Expected {
        dir: [dx / travel, dy / travel],
        length: travel + diameter.max(1.0),
        diameter,
        depth,
    }
}

/// Half-maximum span of a profile sampled one unit apart, crossings interpolated
/// linearly, zero beyond the ends (written here, not rainbake's).
fn half_max(profile: &[f64]) -> f64 {
    let max = profile.iter().cloned().fold(0.0, f64::max);
    let half = 0.5 * max;
    let first = profile.iter().position(|&v| v >= half).unwrap();
    let last = profile.iter().rposition(|&v| v >= half).unwrap();
    let before = if first > 0 { profile[first - 1] } else { 0.0 };
    let after = profile.get(last + 1).copied().unwrap_or(0.0);
    let start = first as f64 - (profile[first] - half) / (profile[first] - before);
    let end = last as f64 + (profile[last] - half) / (profile[last] - after);
    end - start
}

/// The stroke's length along `dir` from its α: the half-maximum span of its row sums
/// (α summed across each row: the line density in y, sampled exactly at the rows) over
/// |dir_y|, the rows' spacing along the stroke.
fn measured_length(alpha: &Array2<f32>, dir: [f64; 2]) -> f64 {
    let rows: Vec<f64> = alpha
        .rows()
        .into_iter()
        .map(|r| r.iter().map(|&v| v as f64).sum())
        .collect();
    half_max(&rows) / dir[1].abs()
}

/// The width of a near-vertical stroke: the half-maximum span of its column sums, times
/// |dir_y| (columns cut a tilted stroke obliquely).
fn measured_width(alpha: &Array2<f32>, dir: [f64; 2]) -> f64 {
    let cols: Vec<f64> = alpha
        .columns()
        .into_iter()
        .map(|c| c.iter().map(|&v| v as f64).sum())
        .collect();
    half_max(&cols) * dir[1].abs()
}

/// The α-weighted principal axis of a stroke, as a unit pixel direction (sign free).
fn principal_axis(alpha: &Array2<f32>) -> [f64; 2] {
    let (mut m, mut mx, mut my) = (0.0, 0.0, 0.0);
    for ((y, x), &a) in alpha.indexed_iter() {
        let a = a as f64;
        m += a;
        mx += a * x as f64;
        my += a * y as f64;
    }
    let (cx, cy) = (mx / m, my / m);
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for ((y, x), &a) in alpha.indexed_iter() {
        let (dx, dy) = (x as f64 - cx, y as f64 - cy);
        let a = a as f64;
        sxx += a * dx * dx;
        syy += a * dy * dy;
        sxy += a * dx * dy;
    }
    let t = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    [t.cos(), t.sin()]
}

fn integral(alpha: &Array2<f32>) -> f64 {
    alpha.iter().map(|&v| v as f64).sum()
}

/// Renders one drop of stroke `stroke` alone; `None` when it is culled or touches the
/// frame's border (its measurements would be cut off).
fn render_one(r: &mut Renderer, pack: &Pack, stroke: usize, p: &Particle) -> Option<Array2<f32>> {
    let shape = particles::stroke_shapes(pack)[stroke];
    let q = particles::project_onto(p, r.camera(), shape, &pack.atlas)?;
    let black = Array3::<f32>::zeros((H, W, 3));
    let f = r.render_quads(&[q], &black, None).unwrap();
    let a = &f.alpha;
    let border = (0..W).any(|x| a[[0, x]] > 0.0 || a[[H - 1, x]] > 0.0)
        || (0..H).any(|y| a[[y, 0]] > 0.0 || a[[y, W - 1]] > 0.0);
    (!border).then_some(f.alpha)
}

/// Drops at three depths, three exposures, with a wind towards the camera and to the side
/// (tilt and perspective), away from the image centre; their positions are picked so
/// that the whole streak is in frame.
fn drops() -> Vec<(Particle, String)> {
    let mut out = Vec::new();
    let v = particles::terminal_velocity(2.0);
    for &z in &[1.5, 4.0, 9.0] {
        for &t in &[1.0 / 250.0, 1.0 / 60.0, 1.0 / 15.0] {
            let vel = [1.5, -v, 0.8];
            // Start so the streak's middle sits left of and above the centre.
            let fall = v * t;
            let start = [-0.12 * z, 0.05 * z + 0.5 * fall, -z];
            out.push((drop(start, vel, t, 2.0), format!("z {z} m, T {t:.4} s")));
        }
    }
    out
}

#[test]
fn drawn_streaks_span_the_drops_path_plus_diameter_on_short_and_long_packs() {
    let s = camera_scene("", "");
    for (name, pack) in [
        (
            "short (6–15 px) strokes",
            short_stroke_pack(10, grey_env(), optics()),
        ),
        ("long strokes", synthetic_pack(10, grey_env(), optics())),
    ] {
        let mut r = Renderer::new(&pack, &s, Device::Cpu).unwrap();
        let mut checked = 0;
        for (k, (p, what)) in drops().into_iter().enumerate() {
            let stroke = k % 10;
            let e = expected(&p);
            if e.length < 4.0 || e.length > 0.9 * H as f64 {
                continue;
            }
            let Some(alpha) = render_one(&mut r, &pack, stroke, &p) else {
                panic!("{name}, {what}: not drawn whole");
            };
            let len = measured_length(&alpha, e.dir);
            let axis = principal_axis(&alpha);
            let off = angle_diff(
                axis[1].atan2(axis[0]).to_degrees(),
                e.dir[1].atan2(e.dir[0]).to_degrees(),
            );
            eprintln!(
                "{name}, {what}, stroke {stroke}: length {len:.2} px, expected {:.2} ({:+.1} %), \
                 axis {off:.2}° off the motion",
                e.length,
                100.0 * (len / e.length - 1.0)
            );
            assert!(
                (len / e.length - 1.0).abs() <= 0.10,
                "{name}, {what}: {len} vs {}",
                e.length
            );
            // Short dashes are nearly round: their axis is only loosely defined.
            let tol = if e.length > 3.0 * e.diameter.max(1.5) {
                1.0
            } else {
                5.0
            };
            assert!(off <= tol, "{name}, {what}: axis {off}° off");
            checked += 1;
        }
        assert!(checked >= 7, "{name}: {checked} drops checked");
    }
}

#[test]
fn every_stroke_of_a_windy_frame_follows_its_drop() {
    // The whole path: particles of a scene (wind, a pitched camera), projected and drawn;
    // each stroke drawn alone and compared with the drop's own projected path.
    let pack = short_stroke_pack(10, grey_env(), optics());
    let s = scene(&format!(
        "[camera]\nwidth = {W}\nheight = {H}\nhfov_deg = 50\nexposure_s = 0.02\n\
         [rain]\ncount = 40\nnear = 1\nfar = 6\nseed = 9\ndiameter_mm = [1.0, 3.0]\n\
         [plate]\ncolor = [0.0, 0.0, 0.0]\n[effects.wind]\nvelocity = [2.0, 0.0, 1.0]\n"
    ));
    let mut r = Renderer::new(&pack, &s, Device::Cpu).unwrap();
    let (quads, ids) = r.quads(4);
    let parts = r.particles(4);
    let black = Array3::<f32>::zeros((H, W, 3));
    let mut checked = 0;
    for (q, id) in quads.iter().zip(&ids) {
        let p = &parts[*id as usize];
        let e = expected(p);
        let f = r
            .render_quads(std::slice::from_ref(q), &black, None)
            .unwrap();
        let a = &f.alpha;
        let border = (0..W).any(|x| a[[0, x]] > 0.0 || a[[H - 1, x]] > 0.0)
            || (0..H).any(|y| a[[y, 0]] > 0.0 || a[[y, W - 1]] > 0.0);
        if border || e.length < 4.0 {
            continue;
        }
        let len = measured_length(a, e.dir);
        assert!(
            (len / e.length - 1.0).abs() <= 0.10,
            "drop {id}: {len} vs {}",
            e.length
        );
        let d_area = 0.25 * std::f64::consts::PI * e.diameter * e.diameter;
        let got = integral(a);
        assert!(
            (got / d_area - 1.0).abs() <= 0.05,
            "drop {id}: ∫α {got} vs {d_area}"
        );
        checked += 1;
    }
    eprintln!("{checked} of {} strokes checked", quads.len());
    assert!(checked >= 15, "{checked}");
}

#[test]
fn integrated_alpha_is_the_drops_projected_area_at_every_size_and_exposure() {
    // Garg & Nayar: a drop's time-integrated coverage is its cross-section, π d²/4 px²,
    // whatever the shutter. Sub-pixel to several pixels wide, three exposures.
    let s = camera_scene("", "");
    let pack = short_stroke_pack(10, grey_env(), optics());
    let mut r = Renderer::new(&pack, &s, Device::Cpu).unwrap();
    let v = particles::terminal_velocity(2.0);
    let f = focal_px();
    let mut peaks = Vec::new();
    for (k, &d_px) in [0.3, 0.7, 1.2, 2.5, 4.2, 6.0].iter().enumerate() {
        // A 2 mm drop at the depth where it is d_px wide.
        let z = f * 2e-3 / d_px;
        for &t in &[1.0 / 8000.0, 1.0 / 250.0, 1.0 / 30.0] {
            // Sub-pixel position varied with the case, so no grid phase is favoured.
            let start = [0.013 * k as f64 * z, 0.5 * v * t + 0.007 * z, -z];
            let p = drop(start, [0.0, -v, 0.0], t, 2.0);
            let e = expected(&p);
            if e.length > 0.9 * H as f64 {
                continue;
            }
            let a = render_one(&mut r, &pack, k, &p).expect("drawn whole");
            let want = 0.25 * std::f64::consts::PI * e.diameter * e.diameter;
            let got = integral(&a);
            let peak = a.iter().cloned().fold(0.0f32, f32::max);
            eprintln!(
                "d {d_px} px, T {t:.4} s: ∫α {got:.4} vs π d²/4 {want:.4} ({:+.2} %), peak α {peak:.3}",
                100.0 * (got / want - 1.0)
            );
            assert!(
                (got / want - 1.0).abs() <= 0.05,
                "d {d_px}, T {t}: {got} vs {want}"
            );
            if d_px == 2.5 {
                peaks.push(peak);
            }
        }
    }
    // Fast shutters: short opaque dashes; slow ones: long faint streaks.
    assert!(peaks[0] > 0.5 && peaks[0] > 3.0 * peaks[2], "{peaks:?}");
}

#[test]
fn opacity_gain_scales_alpha_and_alpha_never_exceeds_one() {
    let pack = short_stroke_pack(1, grey_env(), optics());
    let v = particles::terminal_velocity(2.0);
    // 4.6 px wide: its pixels sample the matte's peak closely.
    let p = drop([0.0, 0.02, -0.3], [0.0, -v, 0.0], 1.0 / 500.0, 2.0);
    let sum_peak = |gain: f64| {
        let s = camera_scene("", &format!("[lighting]\nopacity_gain = {gain}\n"));
        let mut r = Renderer::new(&pack, &s, Device::Cpu).unwrap();
        let a = render_one(&mut r, &pack, 0, &p).unwrap();
        (integral(&a), a.iter().cloned().fold(0.0f32, f32::max))
    };
    let (s1, p1) = sum_peak(1.0);
    let (s2, _) = sum_peak(2.0);
    let (_, p_big) = sum_peak(500.0);
    eprintln!("gain 1: ∫α {s1}, peak {p1}; gain 2: ∫α {s2}; gain 500: peak {p_big}");
    assert!((s2 / s1 - 2.0).abs() < 1e-3, "{s1} {s2}");
    assert!(p1 < 0.5, "{p1}");
    // Clamped: the matte's peak reaches 1 and no further.
    assert!(p_big <= 1.0 && p_big > 0.95, "{p_big}");
}

#[test]
fn matte_opacity_keeps_the_mattes_own_alpha() {
    // opacity = "matte": a drop of ≥ 1 px shows its matte's α unscaled, whatever the
    // shutter.
    let pack = short_stroke_pack(1, grey_env(), optics());
    let s = camera_scene("", "[lighting]\nopacity = \"matte\"\n");
    let mut r = Renderer::new(&pack, &s, Device::Cpu).unwrap();
    let v = particles::terminal_velocity(2.0);
    for t in [1.0 / 2000.0, 1.0 / 60.0] {
        // 4.6 px wide: its pixels sample the matte's peak closely.
        let p = drop([0.0, 0.5 * v * t, -0.3], [0.0, -v, 0.0], t, 2.0);
        let a = render_one(&mut r, &pack, 0, &p).unwrap();
        let peak = a.iter().cloned().fold(0.0f32, f32::max) as f64;
        // The matte's largest texel: 0.6 × the Gaussian (σ = 0.8) half a column off its
        // centre.
        let want = 0.6 * (-0.25f64 / (2.0 * 0.64)).exp();
        assert!((peak - want).abs() < 0.02, "T {t}: peak {peak} vs {want}");
    }
}

#[test]
fn a_strokes_cell_rectangle_picks_the_atlas_cell_it_is_drawn_from() {
    // Two cells: cell 0 holds a stroke, cell 1 is empty. One stroke entry pointing at
    // cell 1 must draw nothing; pointing at cell 0, the stroke.
    let mut pack = short_stroke_pack(2, grey_env(), optics());
    let w = pack.atlas.width() as usize;
    for y in 0..64 {
        for x in 16..32 {
            pack.atlas.pixels[y * w + x] = 0;
        }
    }
    pack.manifest.strokes.truncate(1);
    let s = camera_scene("", "");
    let v = particles::terminal_velocity(2.0);
    let p = drop([0.0, 0.05, -2.0], [0.0, -v, 0.0], 1.0 / 60.0, 2.0);
    let mut r = Renderer::new(&pack, &s, Device::Cpu).unwrap();
    let a = render_one(&mut r, &pack, 0, &p).unwrap();
    assert!(integral(&a) > 0.1);
    pack.manifest.strokes[0].cell = pack.atlas.cell_rect(1);
    assert_eq!(particles::stroke_shapes(&pack)[0].cell, 1);
    let shape = particles::stroke_shapes(&pack)[0];
    // An empty cell has nothing to draw: culled.
    assert!(particles::project(&p, r.camera(), shape, (16, 64)).is_none());
    // And a saved pack with its strokes' cells swapped draws stroke 0 from cell 1.
    let mut two = short_stroke_pack(2, grey_env(), optics());
    two.manifest.strokes.swap(0, 1);
    let dir = tempfile::tempdir().unwrap();
    two.save(&dir.path().join("p.rainpack")).unwrap();
    let back = Pack::load(&dir.path().join("p.rainpack")).unwrap();
    let shapes = particles::stroke_shapes(&back);
    assert_eq!((shapes[0].cell, shapes[1].cell), (1, 0));
    let mut r = Renderer::new(&back, &s, Device::Cpu).unwrap();
    let q = particles::project(&p, r.camera(), shapes[0], (16, 64)).unwrap();
    assert_eq!(q.cell, 1);
    let _ = r
        .render_quads(&[q], &Array3::zeros((H, W, 3)), None)
        .unwrap();
}

#[test]
fn a_version_1_pack_is_refused_with_a_request_to_rebake() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("old.rainpack");
    let mut pack = short_stroke_pack(3, grey_env(), optics());
    pack.save(&path).unwrap();
    let m = path.join("manifest.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&m).unwrap()).unwrap();
    v["format_version"] = 1.into();
    std::fs::write(&m, serde_json::to_vec(&v).unwrap()).unwrap();
    let err = Pack::load(&path).unwrap_err().to_string();
    assert!(
        err.contains("manifest.json") && err.contains("format_version 1"),
        "{err}"
    );
    assert!(err.contains("re-bake"), "{err}");
    let (code, _, stderr) = rainbake(&["inspect".as_ref(), path.as_os_str()]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("format_version 1"), "{stderr}");
}

#[test]
fn inspect_shows_stroke_extents_in_source_and_cell_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.rainpack");
    short_stroke_pack(10, grey_env(), optics())
        .save(&path)
        .unwrap();
    let (code, out, err) = rainbake(&["inspect".as_ref(), "--json".as_ref(), path.as_os_str()]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let g = |k: &str, m: &str| v[k][m].as_f64().unwrap();
    assert_eq!(
        (g("source_length_px", "min"), g("source_length_px", "max")),
        (6.0, 15.0)
    );
    // By hand: a stroke of half-maximum length L with 1 px ramps and 2 px margins is cut
    // from L + 6 source rows stretched to 64, so it spans 64·L/(L + 6) cell rows.
    let (lo, hi) = (64.0 * 6.0 / 12.0, 64.0 * 15.0 / 21.0);
    assert!((g("cell_length_px", "min") - lo).abs() < 0.5, "{v}");
    assert!((g("cell_length_px", "max") - hi).abs() < 0.5, "{v}");
    // Width: the Gaussian of σ = 0.8 sampled at columns 7.5 ± 0.5 (value a) and ± 1.5
    // (b): the two central columns, plus on each side the way from a down to a/2 towards
    // b, (a/2)/(a − b), less the way from b up to a/2, (a/2 − b)/(a − b): 2 + b/(a − b).
    let gauss = |d: f64| (-d * d / (2.0 * 0.64)).exp();
    let (a, b) = (gauss(0.5), gauss(1.5));
    let want = 2.0 + b / (a - b);
    assert!(
        (g("cell_width_px", "median") - want).abs() < 0.05,
        "{v} vs {want}"
    );
    let (code, text, _) = rainbake(&["inspect".as_ref(), path.as_os_str()]);
    assert_eq!(code, 0);
    assert!(
        text.contains("source px") && text.contains("cell px"),
        "{text}"
    );
}

#[test]
fn direction_pack_tilts_the_fall_to_the_packs_measured_direction() {
    let mut pack = short_stroke_pack(4, grey_env(), optics());
    pack.manifest.rain.direction_deg = 20.0;
    let text = |dir: &str| {
        format!(
            "[camera]\nwidth = {W}\nheight = {H}\nhfov_deg = 50\nexposure_s = 0.02\n\
             [rain]\ncount = 3000\nnear = 2\nfar = 8\nseed = 3\n{dir}\n\
             [plate]\ncolor = [0.0, 0.0, 0.0]\n"
        )
    };
    for (dir, want) in [("direction = \"pack\"", 20.0), ("", 0.0)] {
        let s = scene(&text(dir));
        let r = Renderer::new(&pack, &s, Device::Cpu).unwrap();
        let mut n = 0;
        for p in r.particles(2) {
            let c = pinhole(p.start);
            let near_centre = (c[0] - 0.5 * W as f64).hypot(c[1] - 0.5 * H as f64) < 40.0;
            if -p.start[2] < 2.0 || !near_centre {
                continue;
            }
            // D = (−sin θ, cos θ) in pixels (ARCHITECTURE.md): θ = atan2(−D_x, D_y).
            let e = expected(&p);
            let got = (-e.dir[0]).atan2(e.dir[1]).to_degrees();
            assert!((got - want).abs() < 0.5, "{dir}: {got}° vs {want}°");
            n += 1;
        }
        assert!(n >= 5, "{dir}: {n} drops near the centre");
    }
}

/// A pack saved under `dir`, and a scene file there over `plate` (TOML `[plate]` body).
fn cli_setup(dir: &Path, plate: &str, extra: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let pack = dir.join("p.rainpack");
    short_stroke_pack(4, grey_env(), optics())
        .save(&pack)
        .unwrap();
    let scene = dir.join("scene.toml");
    std::fs::write(
        &scene,
        format!(
            "[camera]\nwidth = 64\nheight = 48\nhfov_deg = 50\nexposure_s = 0.02\n{extra}\n\
             [rain]\ncount = 200\nnear = 0.5\nfar = 4\n[plate]\n{plate}\n"
        ),
    )
    .unwrap();
    (pack, scene)
}

fn render_cli(pack: &Path, scene: &Path, out: &Path, more: &[&str]) -> (i32, String, String) {
    let mut args: Vec<&std::ffi::OsStr> = vec![
        "render".as_ref(),
        pack.as_os_str(),
        "--scene".as_ref(),
        scene.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--device".as_ref(),
        "cpu".as_ref(),
    ];
    args.extend(more.iter().map(|s| std::ffi::OsStr::new(*s)));
    rainbake(&args)
}

#[test]
fn a_still_image_or_a_colour_serves_any_frame_range() {
    let dir = tempfile::tempdir().unwrap();
    let still = dir.path().join("still.png");
    image::RgbImage::from_pixel(64, 48, image::Rgb([90, 100, 110]))
        .save(&still)
        .unwrap();
    for plate in ["frames = \"still.png\"", "color = [0.2, 0.2, 0.2]"] {
        let (pack, scene) = cli_setup(dir.path(), plate, "");
        let out = dir.path().join("out");
        let (code, _, err) = render_cli(&pack, &scene, &out, &["--frames", "0-9"]);
        assert_eq!(code, 0, "{plate}: {err}");
        for i in 0..10 {
            assert!(
                out.join(format!("frame_{i:05}.png")).is_file(),
                "{plate}: {i}"
            );
        }
        let (code, _, err) = render_cli(&pack, &scene, &out, &["--frames", "500-501"]);
        assert_eq!(code, 0, "{plate}: {err}");
        std::fs::remove_dir_all(&out).unwrap();
    }
    // The --plate override with one image, too.
    let (pack, scene) = cli_setup(dir.path(), "color = [0.0, 0.0, 0.0]", "");
    let out = dir.path().join("out2");
    let still_s = still.to_str().unwrap();
    let (code, _, err) = render_cli(
        &pack,
        &scene,
        &out,
        &["--plate", still_s, "--frames", "3-5"],
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.join("frame_00005.png").is_file());
}

#[test]
fn a_plate_of_another_size_is_an_error_naming_both_sizes() {
    let dir = tempfile::tempdir().unwrap();
    image::RgbImage::new(50, 40)
        .save(dir.path().join("small.png"))
        .unwrap();
    let (pack, scene) = cli_setup(dir.path(), "frames = \"small.png\"", "");
    let (code, _, err) = render_cli(&pack, &scene, &dir.path().join("o"), &["--frames", "0-1"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("small.png") && err.contains("50×40") && err.contains("64×48"),
        "{err}"
    );
}

#[test]
fn opacity_gain_is_stated_in_the_render_log() {
    let dir = tempfile::tempdir().unwrap();
    let (pack, scene) = cli_setup(dir.path(), "color = [0.1, 0.1, 0.1]", "");
    let (code, out, err) = render_cli(&pack, &scene, &dir.path().join("o"), &[]);
    assert_eq!(code, 0, "{err}");
    assert!(!out.contains("opacity_gain"), "{out}");
    let text = std::fs::read_to_string(&scene).unwrap() + "[lighting]\nopacity_gain = 1.5\n";
    std::fs::write(&scene, text).unwrap();
    let (code, out, err) = render_cli(&pack, &scene, &dir.path().join("o"), &[]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("opacity_gain 1.5"), "{out}");
}

/// The thin-lens circle of confusion in pixels, computed here: f from the 50° field of
/// view on a 36 mm sensor, b = (f²/N)·|z − z_f| / (z·(z_f − f)), over the pixel pitch.
fn coc_px(n: f64, focus: f64, z: f64) -> f64 {
    let sensor = 0.036;
    let f = 0.5 * sensor / 25f64.to_radians().tan();
    (f * f / n) * (z - focus).abs() / (z * (focus - f)) * W as f64 / sensor
}

#[test]
fn depth_of_field_widens_and_lengthens_strokes_by_the_circle_of_confusion() {
    let s = camera_scene("f_number = 2.0\nfocus_m = 2.0", "");
    let pack = synthetic_pack(4, grey_env(), optics());
    let mut r = Renderer::new(&pack, &s, Device::Cpu).unwrap();
    let v = particles::terminal_velocity(2.0);
    for z in [1.0, 4.0, 8.0] {
        let t = 1.0 / 60.0;
        let p = drop([0.05 * z, 0.5 * v * t, -z], [0.0, -v, 0.0], t, 2.0);
        let e = expected(&p);
        let b = coc_px(2.0, 2.0, e.depth);
        let a = render_one(&mut r, &pack, 0, &p).unwrap();
        let width = measured_width(&a, e.dir);
        let want_w = (e.diameter + b).max(1.5);
        let len = measured_length(&a, e.dir);
        let want_l = e.length - e.diameter.max(1.0) + (e.diameter + b).max(1.0);
        let area = 0.25 * std::f64::consts::PI * e.diameter * e.diameter;
        let got = integral(&a);
        eprintln!(
            "z {z} m: b {b:.2} px; width {width:.2} vs {want_w:.2}, length {len:.1} vs \
             {want_l:.1}, ∫α {got:.3} vs {area:.3}"
        );
        assert!(
            (width / want_w - 1.0).abs() <= 0.10,
            "z {z}: width {width} vs {want_w}"
        );
        assert!(
            (len / want_l - 1.0).abs() <= 0.10,
            "z {z}: length {len} vs {want_l}"
        );
        assert!(
            (got / area - 1.0).abs() <= 0.05,
            "z {z}: ∫α {got} vs {area}"
        );
    }
    // In focus: the pinhole's stroke.
    let p = drop([0.1, 0.1, -2.0], [0.0, -v, 0.0], 1.0 / 60.0, 2.0);
    let mut pin = Renderer::new(&pack, &camera_scene("", ""), Device::Cpu).unwrap();
    let a = render_one(&mut r, &pack, 0, &p).unwrap();
    let b = render_one(&mut pin, &pack, 0, &p).unwrap();
    let d = a
        .iter()
        .zip(b.iter())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    assert!(d < 1e-3, "in focus differs from the pinhole by {d}");
}

#[test]
fn plan_says_pinhole_without_an_f_number_and_gives_the_blur_with_one() {
    let dir = tempfile::tempdir().unwrap();
    let (pack, scene) = cli_setup(dir.path(), "color = [0.1, 0.1, 0.1]", "");
    let (code, out, err) = render_cli(&pack, &scene, &dir.path().join("o"), &["--plan"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("lens: pinhole"), "{out}");
    let (pack, scene) = cli_setup(
        dir.path(),
        "color = [0.1, 0.1, 0.1]",
        "f_number = 4\nfocus_m = 3",
    );
    let (code, out, err) = render_cli(&pack, &scene, &dir.path().join("o"), &["--plan"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("lens: thin lens") && out.contains("f/4"),
        "{out}"
    );
    // focus_m without f_number, or inside the focal length: errors naming the key.
    for (extra, key) in [
        ("focus_m = 3", "camera.focus_m"),
        ("f_number = 2\nfocus_m = 0.01", "camera.focus_m"),
        ("f_number = 2", "camera.f_number"),
    ] {
        let (pack, scene) = cli_setup(dir.path(), "color = [0.1, 0.1, 0.1]", extra);
        let (code, _, err) = render_cli(&pack, &scene, &dir.path().join("o"), &["--plan"]);
        assert_eq!(code, 2, "{extra}: {err}");
        assert!(err.contains(key) && err.contains("line"), "{extra}: {err}");
    }
}

#[test]
fn gpu_and_cpu_agree_with_physical_opacity_and_depth_of_field() {
    let pack = short_stroke_pack(10, grey_env(), optics());
    for extra in ["", "f_number = 1.4\nfocus_m = 3.0"] {
        let s = scene(&format!(
            "[camera]\nwidth = 320\nheight = 240\nhfov_deg = 50\nexposure_s = 0.01\n{extra}\n\
             [rain]\ncount = 1500\nnear = 0.3\nfar = 3\nseed = 4\n\
             [plate]\ncolor = [0.1, 0.12, 0.15]\n[effects.wind]\nvelocity = [1.0, 0.0, 0.0]\n"
        ));
        let mut cpu = Renderer::new(&pack, &s, Device::Cpu).unwrap();
        let Some(mut gpu) = gpu_renderer(&pack, &s) else {
            return;
        };
        let a = cpu.render_frame(1).unwrap();
        let b = gpu.render_frame(1).unwrap();
        let covered = a.alpha.iter().filter(|v| **v > 0.005).count();
        assert!(covered > 200, "{extra}: only {covered} pixels of rain");
        let p = psnr(&a.rgb, &b.rgb);
        let pa = psnr(
            &a.alpha.clone().insert_axis(ndarray::Axis(2)),
            &b.alpha.clone().insert_axis(ndarray::Axis(2)),
        );
        eprintln!("{extra:?}: GPU vs CPU RGB {p:.1} dB, α {pa:.1} dB");
        assert!(p >= 40.0 && pa >= 40.0, "{extra}: {p} / {pa} dB");
    }
}

#[test]
fn rendered_rain_extracts_back_to_its_plate_direction_and_stroke_length() {
    // Render 20 frames of windy rain over a still plate (CPU), extract them, and recover
    // the plate, the drops' mean screen direction and their streak length.
    let (w, h) = (160usize, 120usize);
    let dir = tempfile::tempdir().unwrap();
    let still = dir.path().join("plate.png");
    let plate = image::RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let (fx, fy) = (x as f64 / w as f64, y as f64 / h as f64);
        let v = |a: f64, p: f64| (60.0 + 70.0 * a + 20.0 * (p).sin()) as u8;
        image::Rgb([
            v(fx, 6.0 * fy),
            v(0.5 * (fx + fy), 4.0 * fx),
            v(fy, 5.0 * (fx - fy)),
        ])
    });
    plate.save(&still).unwrap();
    let pack = dir.path().join("src.rainpack");
    synthetic_pack(10, grey_env(), optics())
        .save(&pack)
        .unwrap();
    let text = format!(
        "[camera]\nwidth = {w}\nheight = {h}\nhfov_deg = 50\nexposure_s = 0.01\n\
         [rain]\ncount = 40\nnear = 0.5\nfar = 0.6\nseed = 21\ndiameter_mm = [1.5, 2.0]\n\
         [lighting]\nopacity = \"matte\"\n[plate]\nframes = \"plate.png\"\n\
         [effects.wind]\nvelocity = [2.0, 0.0, 0.0]\n"
    );
    let scene_path = dir.path().join("scene.toml");
    std::fs::write(&scene_path, &text).unwrap();
    let frames = dir.path().join("frames");
    let (code, _, err) = render_cli(&pack, &scene_path, &frames, &["--frames", "0-19"]);
    assert_eq!(code, 0, "{err}");

    // What was drawn, from the drops' own projection: per stroke its direction, α mass
    // and length (path + diameter), for strokes wholly inside the frame.
    let f = 0.5 * w as f64 / 25f64.to_radians().tan();
    let proj = |p: [f64; 3]| {
        [
            0.5 * w as f64 + f * p[0] / -p[2],
            0.5 * h as f64 - f * p[1] / -p[2],
        ]
    };
    let s = Scene::load(&scene_path).unwrap();
    let src = Pack::load(&pack).unwrap();
    let mut r = Renderer::new(&src, &s, Device::Cpu).unwrap();
    let black = Array3::<f32>::zeros((h, w, 3));
    let (mut sx, mut sy, mut lengths) = (0.0, 0.0, Vec::new());
    for t in 0..20 {
        let parts = r.particles(t);
        let (quads, ids) = r.quads(t);
        for (q, id) in quads.iter().zip(&ids) {
            let p = &parts[*id as usize];
            let (a, b) = (proj(p.start), proj(p.end));
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let travel = dx.hypot(dy);
            let theta = (-dx).atan2(dy);
            let mass = integral(
                &r.render_quads(std::slice::from_ref(q), &black, None)
                    .unwrap()
                    .alpha,
            );
            // A line's mean direction: average the doubled angle.
            sx += mass * (2.0 * theta).cos();
            sy += mass * (2.0 * theta).sin();
            let inside = [a, b].iter().all(|c| {
                c[0] > 4.0 && c[0] < w as f64 - 4.0 && c[1] > 4.0 && c[1] < h as f64 - 4.0
            });
            if inside {
                let d = f * p.diameter_m / (-0.5 * (p.start[2] + p.end[2]));
                lengths.push(travel + d.max(1.0));
            }
        }
    }
    let want_dir = 0.5 * sy.atan2(sx).to_degrees();
    lengths.sort_by(f64::total_cmp);
    let want_len = lengths[lengths.len() / 2];

    let out =
        common::extract_with_outputs(&frames, &dir.path().join("back.rainpack"), dir.path(), &[]);
    let back = Pack::load(&dir.path().join("back.rainpack")).unwrap();
    let truth = rainbake::imageio::read_rgb(
        &still,
        rainbake::imageio::Encoding::Linear,
        rainbake::imageio::DecodeLimits::default(),
    )
    .unwrap();
    let plate_db = psnr(&out.background, &truth);
    let got_dir = back.manifest.rain.direction_deg;
    let mut got: Vec<f64> = back
        .manifest
        .strokes
        .iter()
        .map(|s| s.source_length_px as f64)
        .collect();
    got.sort_by(f64::total_cmp);
    let got_len = got[got.len() / 2];
    eprintln!(
        "plate {plate_db:.1} dB; direction {got_dir:+.2}° vs {want_dir:+.2}°; median length \
         {got_len:.1} px ({} strokes) vs {want_len:.1} px ({} drawn)",
        got.len(),
        lengths.len()
    );
    assert!(plate_db >= 40.0, "plate {plate_db} dB");
    assert!(
        angle_diff(got_dir, want_dir) <= 1.0,
        "{got_dir} vs {want_dir}"
    );
    assert!(got.len() >= 5, "{} strokes", got.len());
    assert!(
        (got_len / want_len - 1.0).abs() <= 0.15,
        "{got_len} vs {want_len}"
    );
}

#[test]
fn the_new_scene_keys_are_strict_and_name_key_and_line() {
    let base = "[camera]\nwidth = 64\nheight = 48\nhfov_deg = 50\n[rain]\ncount = 1\n\
                [lighting]\n[plate]\ncolor = [0.0, 0.0, 0.0]\n";
    for (add, after, key, line) in [
        ("opacity = \"bright\"", "[lighting]\n", "opacity", 8),
        (
            "opacity_gain = 0",
            "[lighting]\n",
            "lighting.opacity_gain",
            8,
        ),
        ("direction = \"up\"", "count = 1\n", "direction", 7),
        (
            "sensor_width_mm = 0",
            "hfov_deg = 50\n",
            "camera.sensor_width_mm",
            5,
        ),
        (
            "f_number = -1\nfocus_m = 2",
            "hfov_deg = 50\n",
            "camera.f_number",
            5,
        ),
    ] {
        let text = base.replace(after, &format!("{after}{add}\n"));
        let err = Scene::parse(&text, Path::new("s.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(key) || err.contains("unknown variant"),
            "{add}: {err}"
        );
        assert!(err.contains(&format!("line {line}")), "{add}: {err}");
    }
    // Both opacity rules and both fall directions parse.
    for add in ["opacity = \"matte\"", "opacity = \"physical\""] {
        Scene::parse(
            &base.replace("[lighting]\n", &format!("[lighting]\n{add}\n")),
            Path::new("s.toml"),
        )
        .unwrap();
    }
    Scene::parse(
        &base.replace("count = 1\n", "count = 1\ndirection = \"pack\"\n"),
        Path::new("s.toml"),
    )
    .unwrap();
}

#[test]
fn a_render_whose_rain_will_hardly_show_says_so_and_one_that_shows_does_not() {
    let dir = tempfile::tempdir().unwrap();
    // Three drops 30–40 m away through a 1/50 s shutter: a pixel or two of faint streak
    // over a 64×48 frame, far below the 0.05% of its pixels a viewer could find.
    let (pack, scene) = cli_setup(dir.path(), "color = [0.1, 0.1, 0.1]", "");
    let text = std::fs::read_to_string(&scene).unwrap().replace(
        "count = 200\nnear = 0.5\nfar = 4",
        "count = 3\nnear = 30\nfar = 40",
    );
    std::fs::write(&scene, text).unwrap();
    let (code, _, err) = render_cli(&pack, &scene, &dir.path().join("far"), &["--frames", "0-0"]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("the rain will be nearly invisible"), "{err}");
    assert!(err.contains("(π/4)·D/(v·T + D)"), "{err}");
    // The paper's opaque mattes, 2,000 drops within 4 m: plainly visible, no note.
    let (pack, scene) = cli_setup(dir.path(), "color = [0.1, 0.1, 0.1]", "");
    let text = std::fs::read_to_string(&scene)
        .unwrap()
        .replace("count = 200", "count = 2000")
        + "[lighting]\nopacity = \"matte\"\n";
    std::fs::write(&scene, text).unwrap();
    let (code, _, err) = render_cli(
        &pack,
        &scene,
        &dir.path().join("near"),
        &["--frames", "0-0"],
    );
    assert_eq!(code, 0, "{err}");
    assert!(!err.contains("nearly invisible"), "{err}");
}
