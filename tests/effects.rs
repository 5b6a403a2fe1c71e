//! Scene effects: the plan holds only what a scene asks for; every effect's GPU
//! pass agrees with its CPU twin; the CPU twins agree with OpenCV / NumPy references of
//! the formulas; Marshall–Palmer and wind against analytic results; bad input named.

mod common;

use common::{gpu_renderer, gpu_wanted, psnr, repo, sample_frame_path};
use ndarray::{Array2, Array3};
use rainbake::light::{OpticsSettings, ZonalWindow};
use rainbake::pack::Pack;
use rainbake::runtime::passes::{self, PassId, Plan};
use rainbake::runtime::scene::Scene;
use rainbake::runtime::sim::{self as particles, Camera, Rain};
use rainbake::runtime::{Device, Renderer};
use std::collections::BTreeSet;
use std::path::Path;

/// A pack of `strokes` synthetic streak mattes with real optics (4 bands, a 16² table).
fn test_pack(strokes: usize) -> Pack {
    let optics = OpticsSettings {
        ior: [1.331, 1.333, 1.337],
        orders: 9,
        bands: 4,
        window: ZonalWindow::None,
        table_resolution: 16,
    };
    let mut env = vec![[0.0f32; 3]; 16];
    env[0] = [1.6, 1.7, 1.9];
    env[2] = [0.2, 0.15, 0.1];
    env[3] = [0.3, 0.2, 0.1];
    common::synthetic_pack(strokes, env, optics)
}

fn plate(i: usize) -> Array3<f32> {
    rainbake::imageio::read_rgb(
        &sample_frame_path(i),
        rainbake::imageio::Encoding::Linear,
        Default::default(),
    )
    .unwrap()
}

const GROUND_H: f64 = 1.5;

/// The base scene: 320×240 over the sample clip, looking 10° down at a ground 1.5 m below.
fn base_text(effects: &str, depth: Option<&Path>) -> String {
    let depth = depth
        .map(|p| format!("[depth]\nimage = \"{}\"\nscale = 0.001\n", p.display()))
        .unwrap_or_default();
    format!(
        r#"
[camera]
width = 320
height = 240
hfov_deg = 50
exposure_s = 0.02
[camera.pose]
pitch_deg = -10
[rain]
count = 1500
near = 0.6
far = 12
seed = 42
[plate]
frames = "{}"
{depth}
{effects}
"#,
        repo().join("data/sample-clip").display()
    )
}

fn parse(text: &str) -> Scene {
    Scene::parse(text, Path::new("test.toml")).unwrap_or_else(|e| panic!("{e}"))
}

/// A depth map of the ground plane `GROUND_H` below the camera (metres, exact per pixel
/// centre), 60 m where the ray does not meet it; and the same as a 16-bit PNG (mm).
fn ground_depth(scene: &Scene) -> Array2<f32> {
    let cam = Camera::from_scene(scene);
    let k = &cam.intrinsics;
    let m = &cam.to_camera;
    Array2::from_shape_fn((cam.height as usize, cam.width as usize), |(y, x)| {
        let r = [
            (x as f64 + 0.5 - k.cx) / k.fx,
            -(y as f64 + 0.5 - k.cy) / k.fy,
            -1.0,
        ];
        // Camera ray in the level yaw frame: to_camera transposed.
        let ry = m[0][1] * r[0] + m[1][1] * r[1] + m[2][1] * r[2];
        let d = if ry < 0.0 { -GROUND_H / ry } else { 60.0 };
        d.min(60.0) as f32
    })
}

fn write_depth_png(path: &Path, d: &Array2<f32>) {
    let (h, w) = d.dim();
    let img =
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(w as u32, h as u32, |x, y| {
            image::Luma([(d[[y as usize, x as usize]] * 1000.0).round() as u16])
        });
    img.save(path).unwrap();
}

/// A scene with `effects` and a ground depth PNG written into `dir`.
fn scene_with(dir: &Path, effects: &str) -> Scene {
    let depth = dir.join("depth.png");
    if !depth.exists() {
        let s = parse(&base_text("", None));
        write_depth_png(&depth, &ground_depth(&s));
    }
    parse(&base_text(effects, Some(&depth)))
}

const DARKEN: &str = "[effects.darken]\namount = 0.4\nfactor = 0.8\n";
const BLUR: &str = "[effects.blur]\nsigma = 1.7\n";
const FOG: &str = "[effects.fog]\ndensity = 0.12\n";
const SPLATTER: &str =
    "[effects.splatter]\nheight = 1.5\ndensity = 1500\nsize_m = 0.5\nlifetime_s = 0.2\n";
const WIND: &str = "[effects.wind]\nvelocity = [4.0, 0.0, 1.0]\ngust = 0.5\nseed = 3\n";
const CLIP: &str = "[effects.depth_clip]\n";

/// Darkening by histogram transfer towards the heavy clip's true background.
fn darken_reference() -> String {
    format!(
        "[effects.darken]\nreference = \"{}\"\namount = 0.8\nfactor = 0.9\n",
        repo()
            .join("data/truth/sample-clip/background.png")
            .display()
    )
}

fn all_six() -> String {
    [DARKEN, BLUR, FOG, SPLATTER, WIND, CLIP].concat()
}

fn plan_of(pack: &Pack, s: &Scene) -> Plan {
    let r = Renderer::new(pack, s, Device::Cpu).unwrap();
    r.plan().clone()
}

fn labels(plan: &Plan) -> BTreeSet<(PassId, String)> {
    plan.resources()
        .into_iter()
        .map(|(p, r)| (p, r.label.clone()))
        .collect()
}

#[test]
fn a_plan_holds_exactly_the_effects_the_scene_names() {
    let dir = tempfile::tempdir().unwrap();
    let pack = test_pack(8);
    let none = plan_of(&pack, &scene_with(dir.path(), ""));
    assert_eq!(none.ids(), vec![PassId::Rain, PassId::Composite]);
    // No effect resource at all, and a 1×1 placeholder depth (no depth_clip).
    for (_, r) in none.resources() {
        for word in ["fog", "blur", "darken", "splatter", "plate"] {
            assert!(
                !r.label.contains(word),
                "{} in a plan without effects",
                r.label
            );
        }
        if r.label == "depth" {
            assert_eq!(r.bytes, 4);
        }
    }
    assert!(none.depth_use.contains("unused"), "{}", none.depth_use);
    let base = labels(&none);
    for (text, id) in [
        (DARKEN, PassId::Darken),
        (BLUR, PassId::Blur),
        (FOG, PassId::Fog),
        (SPLATTER, PassId::Splatter),
    ] {
        let plan = plan_of(&pack, &scene_with(dir.path(), text));
        let mut want = none.ids();
        want.insert(0, id);
        assert_eq!(plan.ids(), want, "{text}");
        // What it adds is its own pass's resources, nothing in any other pass.
        let added: Vec<_> = labels(&plan).difference(&base).cloned().collect();
        assert!(!added.is_empty());
        assert!(added.iter().all(|(p, _)| *p == id), "{text}: {added:?}");
        assert!(labels(&plan).is_superset(&base));
    }
    // The plan order with everything: darken → blur → fog → splatter → rain → composite.
    let all = plan_of(&pack, &scene_with(dir.path(), &all_six()));
    assert_eq!(
        all.ids(),
        vec![
            PassId::Darken,
            PassId::Blur,
            PassId::Fog,
            PassId::Splatter,
            PassId::Rain,
            PassId::Composite
        ]
    );
    // depth_clip and wind ride on the rain pass: no pass of their own.
    let clip = plan_of(&pack, &scene_with(dir.path(), CLIP));
    assert_eq!(clip.ids(), none.ids());
    let rain = clip.passes.iter().find(|p| p.id == PassId::Rain).unwrap();
    assert_eq!(rain.effects, vec!["depth_clip"]);
    let d = rain.resources.iter().find(|r| r.label == "depth").unwrap();
    assert_eq!(d.bytes, 320 * 240 * 4);
    let wind = plan_of(&pack, &scene_with(dir.path(), WIND));
    assert_eq!(wind.ids(), none.ids());
    assert_eq!(labels(&wind), base);
}

#[test]
fn the_gpu_allocates_what_the_plan_lists_and_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    let pack = test_pack(8);
    for text in [
        String::new(),
        FOG.to_string(),
        SPLATTER.to_string(),
        darken_reference(),
        all_six(),
    ] {
        let s = scene_with(dir.path(), &text);
        let Some(r) = gpu_renderer(&pack, &s) else {
            return;
        };
        let got = r.gpu_allocations().unwrap();
        let plan = r.plan();
        let got_labels: BTreeSet<_> = got.iter().map(|(p, r)| (*p, r.label.clone())).collect();
        assert_eq!(got_labels, labels(plan), "{text}");
        for (p, res) in plan.resources() {
            let g = got
                .iter()
                .find(|(q, x)| *q == p && x.label == res.label)
                .unwrap();
            if !res.grows && res.kind != passes::ResourceKind::Pipeline {
                assert_eq!(g.1.bytes, res.bytes, "{}", res.label);
            }
        }
    }
}

#[test]
fn every_effect_on_the_gpu_agrees_with_its_cpu_twin() {
    let dir = tempfile::tempdir().unwrap();
    let pack = test_pack(8);
    let cases = [
        ("darken", DARKEN.to_string()),
        ("darken towards a reference", darken_reference()),
        ("blur", BLUR.to_string()),
        ("fog", FOG.to_string()),
        ("splatter", SPLATTER.to_string()),
        ("wind", WIND.to_string()),
        ("depth_clip", CLIP.to_string()),
        ("all six", all_six()),
    ];
    let plain = {
        let s = scene_with(dir.path(), "");
        Renderer::new(&pack, &s, Device::Cpu)
            .unwrap()
            .render_frame(3)
            .unwrap()
    };
    for (name, text) in cases {
        let s = scene_with(dir.path(), &text);
        let mut cpu = Renderer::new(&pack, &s, Device::Cpu).unwrap();
        let a = cpu.render_frame(3).unwrap();
        // The effect must change the frame for the comparison to mean anything.
        assert!(a.rgb != plain.rgb, "{name}: no effect");
        if name == "splatter" {
            let n = cpu.splatter_quads(3).len();
            assert!(n > 50, "only {n} splatters");
        }
        let Some(mut g) = gpu_renderer(&pack, &s) else {
            return;
        };
        let b = g.render_frame(3).unwrap();
        let p = psnr(&a.rgb, &b.rgb);
        let pa = psnr(
            &a.alpha.clone().insert_axis(ndarray::Axis(2)),
            &b.alpha.clone().insert_axis(ndarray::Axis(2)),
        );
        eprintln!("{name}: GPU vs CPU RGB {p:.1} dB, α {pa:.1} dB");
        assert!(p >= 40.0 && pa >= 40.0, "{name}: {p:.1} / {pa:.1} dB");
    }
}

fn write_f32(path: &Path, v: impl Iterator<Item = f32>) {
    let bytes: Vec<u8> = v.flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(path, bytes).unwrap();
}

fn read_rgb_f32(path: &Path, h: usize, w: usize) -> Array3<f32> {
    let b = std::fs::read(path).unwrap();
    let v: Vec<f32> = b
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Array3::from_shape_vec((h, w, 3), v).unwrap()
}

#[test]
fn blur_matches_opencv_gaussian_blur() {
    let dir = tempfile::tempdir().unwrap();
    let p = plate(2);
    let (h, w, _) = p.dim();
    let src = dir.path().join("in.f32");
    write_f32(&src, p.iter().copied());
    for sigma in [0.8, 1.7, 4.0] {
        let out = dir.path().join("out.f32");
        common::run_python(
            "scripts/ref/ref_effects.py",
            &[
                "blur",
                src.to_str().unwrap(),
                &h.to_string(),
                &w.to_string(),
                &sigma.to_string(),
                out.to_str().unwrap(),
            ],
        );
        let want = read_rgb_f32(&out, h, w);
        let mut got = p.clone();
        passes::blur::Blur::new(sigma).apply(&mut got);
        let q = psnr(&got, &want);
        eprintln!(
            "blur σ {sigma}: CPU vs OpenCV {q:.1} dB (vs unblurred {:.1} dB)",
            psnr(&p, &want)
        );
        assert!(q >= 45.0, "σ {sigma}: {q:.1} dB");
        assert!(psnr(&p, &want) < 40.0, "the blur must be visible");
    }
}

#[test]
fn darken_and_fog_match_numpy_formulas() {
    let dir = tempfile::tempdir().unwrap();
    let p = plate(4);
    let (h, w, _) = p.dim();
    let src = dir.path().join("in.f32");
    write_f32(&src, p.iter().copied());
    let out = dir.path().join("out.f32");
    let run = |args: &[&str]| common::run_python("scripts/ref/ref_effects.py", args);
    let (hs, ws) = (h.to_string(), w.to_string());
    for (amount, factor) in [(0.5f32, 1.0f32), (0.9, 0.7)] {
        run(&[
            "darken",
            src.to_str().unwrap(),
            &hs,
            &ws,
            &amount.to_string(),
            &factor.to_string(),
            out.to_str().unwrap(),
        ]);
        let want = read_rgb_f32(&out, h, w);
        let mut got = p.clone();
        passes::darken::Darken {
            amount,
            factor,
            target: None,
        }
        .apply(&mut got);
        let q = psnr(&got, &want);
        eprintln!("darken {amount}/{factor}: CPU vs NumPy {q:.1} dB");
        assert!(q >= 45.0, "{q}");
        assert!(psnr(&p, &want) < 40.0);
    }
    // Fog over a ground depth with a band of "no surface" rows.
    let s = parse(&base_text("", None));
    let mut depth = ground_depth(&s);
    depth.slice_mut(ndarray::s![0..10, ..]).fill(f32::MAX);
    let dpath = dir.path().join("depth.f32");
    write_f32(&dpath, depth.iter().copied());
    let fog = passes::fog::Fog {
        density: 0.15,
        color: [0.4, 0.45, 0.5],
    };
    run(&[
        "fog",
        src.to_str().unwrap(),
        dpath.to_str().unwrap(),
        &hs,
        &ws,
        "0.15",
        "0.4",
        "0.45",
        "0.5",
        out.to_str().unwrap(),
    ]);
    let want = read_rgb_f32(&out, h, w);
    let mut got = p.clone();
    fog.apply(&mut got, &depth);
    let q = psnr(&got, &want);
    eprintln!("fog: CPU vs NumPy {q:.1} dB");
    assert!(q >= 45.0, "{q}");
    assert!(psnr(&p, &want) < 40.0);
    // No surface is all fog.
    assert_eq!(got[[0, 0, 1]], 0.45);
}

#[test]
fn the_fog_colour_defaults_to_the_environment_average() {
    // e_00·Y_00: a uniform radiance L has e_00 = L·sqrt(4π), so the default is L.
    let mut env = vec![[0.0f32; 3]; 16];
    let l = [0.3f32, 0.5, 0.7];
    env[0] = l.map(|v| v * (4.0 * std::f32::consts::PI).sqrt());
    let spec = rainbake::runtime::passes::fog::FogSpec {
        density: 1.0,
        color: None,
    };
    let f = passes::fog::Fog::from_spec(&spec, &env);
    for (got, want) in f.color.iter().zip(l) {
        assert!((got - want).abs() < 1e-6, "{:?}", f.color);
    }
}

fn rate_scene(rate: f64) -> Scene {
    parse(&format!(
        r#"
[camera]
width = 160
height = 120
hfov_deg = 40
[rain]
rate_mm_h = {rate}
diameter_mm = [0.5, 3.0]
near = 1.0
far = 6.0
extent = [4.0, 3.0]
seed = 7
[plate]
color = [0.0, 0.0, 0.0]
"#
    ))
}

#[test]
fn rain_rate_gives_the_marshall_palmer_count() {
    for rate in [1.0, 5.0, 25.0] {
        let s = rate_scene(rate);
        // By hand: V = 4 × 3 × (6 − 1) = 60 m³; the density by a midpoint-rule integral
        // of N₀ e^(−Λd) over [0.5, 3] mm with Λ = 4.1 R^(−0.21).
        let lambda = 4.1 * f64::powf(rate, -0.21);
        let n = 100_000;
        let h = 2.5 / n as f64;
        let density: f64 = (0..n)
            .map(|i| 8000.0 * (-lambda * (0.5 + (i as f64 + 0.5) * h)).exp() * h)
            .sum();
        let want = density * 60.0;
        let got = s.drop_count() as f64;
        eprintln!("{rate} mm/h: {got} drops, integral {want:.1}");
        assert!((got - want).abs() <= 1.0, "{rate}: {got} vs {want}");
        let rain = Rain::from_scene(&s, 4);
        assert_eq!(rain.count, s.drop_count());
    }
}

#[test]
fn rain_rate_diameters_have_the_truncated_exponential_mean() {
    let s = rate_scene(5.0);
    let rain = Rain::from_scene(&s, 4);
    let lambda = 4.1 * f64::powf(5.0, -0.21);
    let (d0, d1) = (0.5, 3.0);
    let span: f64 = d1 - d0;
    // Mean of e^(−Λd) on [d0, d1]: d0 + 1/Λ − Δ e^(−ΛΔ) / (1 − e^(−ΛΔ)).
    let want = d0 + 1.0 / lambda - span * (-lambda * span).exp() / (1.0 - (-lambda * span).exp());
    let n = 40_000u64;
    let ds: Vec<f64> = (0..n).map(|id| rain.diameter_mm(id)).collect();
    assert!(ds.iter().all(|d| (d0..=d1).contains(d)));
    let mean = ds.iter().sum::<f64>() / n as f64;
    // σ of the truncated exponential ≤ 1/Λ; 5σ/√n.
    let tol = 5.0 / lambda / (n as f64).sqrt();
    eprintln!("mean diameter {mean:.4} mm, analytic {want:.4} ± {tol:.4}");
    assert!((mean - want).abs() < tol, "{mean} vs {want}");
    // And it is not the uniform mean (1.75 mm).
    assert!((mean - 1.75).abs() > 10.0 * tol);
}

#[test]
fn a_horizontal_wind_tilts_strokes_by_atan_w_over_v() {
    let w = 3.0;
    let s = parse(&format!(
        r#"
[camera]
width = 320
height = 240
hfov_deg = 50
exposure_s = 0.02
[rain]
count = 400
near = 1.0
far = 10
seed = 11
[plate]
color = [0.0, 0.0, 0.0]
[effects.wind]
velocity = [{w}, 0.0, 0.0]
"#
    ));
    let cam = Camera::from_scene(&s);
    let rain = Rain::from_scene(&s, 4);
    let shape = particles::StrokeShape {
        cell: 0,
        length_px: 44.0,
        width_px: 2.0,
        fill: 0.8,
        peak: 0.8,
        support: [0.0, 16.0],
    };
    let mut checked = 0;
    for id in 0..rain.count {
        let p = particles::particle(&rain, &cam, id, 5);
        let Some(q) = particles::project(&p, &cam, shape, (16, 64)) else {
            continue;
        };
        let v = particles::terminal_velocity(rain.diameter_mm(id));
        // Screen y points down: the drop moves (+w, +v) on screen, so the axis is at
        // atan(w/v) from straight down, clockwise towards +x.
        let want = (w / v).atan();
        let got = (q.axis[0] as f64).atan2(q.axis[1] as f64);
        assert!((got - want).abs() < 1e-4, "{id}: {got} vs {want}");
        // Stretched: the streak spans e·sqrt(w² + v²) in the world.
        let travel = 2.0 * q.half[0] as f64 * shape.length_px as f64 / 64.0;
        let z = q.depth as f64;
        let d_px = cam.intrinsics.fx * p.diameter_m / z;
        let want_len = cam.intrinsics.fx * 0.02 * (w * w + v * v).sqrt() / z + d_px.max(1.0);
        assert!(
            (travel / want_len - 1.0).abs() < 1e-3,
            "{travel} vs {want_len}"
        );
        checked += 1;
    }
    assert!(checked > 100, "{checked}");
}

#[test]
fn the_ground_is_found_from_the_depth_map() {
    let s = parse(&base_text("", None));
    let cam = Camera::from_scene(&s);
    let h = passes::splatter::ground_height(&ground_depth(&s), &cam).unwrap();
    assert!((h - GROUND_H).abs() < 0.01 * GROUND_H, "{h}");
}

#[test]
fn a_depth_without_depth_clip_clips_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let pack = test_pack(8);
    let with = scene_with(dir.path(), "");
    let mut without = with.clone();
    without.depth = None;
    let a = Renderer::new(&pack, &with, Device::Cpu)
        .unwrap()
        .render_frame(1)
        .unwrap();
    let b = Renderer::new(&pack, &without, Device::Cpu)
        .unwrap()
        .render_frame(1)
        .unwrap();
    assert!(a == b);
    let clipped = scene_with(dir.path(), CLIP);
    let c = Renderer::new(&pack, &clipped, Device::Cpu)
        .unwrap()
        .render_frame(1)
        .unwrap();
    assert!(c != a, "depth_clip changes nothing");
}

#[test]
fn all_six_effects_compose_deterministically_on_the_sample_scene() {
    let pack = test_pack(8);
    let s = Scene::load(&repo().join("data/scene-effects.toml")).unwrap();
    for e in ["depth_clip", "darken", "blur", "fog", "splatter", "wind"] {
        let fx = &s.effects;
        let present = match e {
            "depth_clip" => fx.depth_clip.is_some(),
            "darken" => fx.darken.is_some(),
            "blur" => fx.blur.is_some(),
            "fog" => fx.fog.is_some(),
            "splatter" => fx.splatter.is_some(),
            _ => fx.wind.is_some(),
        };
        assert!(present, "the sample effects scene lacks {e}");
    }
    assert!(s.rain.rate_mm_h.is_some());
    let device = if gpu_wanted() {
        Device::Gpu
    } else {
        Device::Cpu
    };
    let mut a = Renderer::new(&pack, &s, device).unwrap();
    let mut b = Renderer::new(&pack, &s, device).unwrap();
    let fa = a.render_frame(6).unwrap();
    let fb = b.render_frame(6).unwrap();
    assert!(fa == fb, "two renders of one frame differ");
    assert!(a.render_frame(7).unwrap() != fa);
    // Physical opacity: each stroke's ∫α is its drop's projected area, so
    // most of this 2 mm/h rain is faint.
    let covered = fa.alpha.iter().filter(|v| **v > 0.005).count();
    assert!(covered > 500, "{covered}");
    assert!(!a.splatter_quads(6).is_empty());
}

fn bad(effects: &str, key: &str) {
    let dir = tempfile::tempdir().unwrap();
    let depth = dir.path().join("depth.png");
    write_depth_png(&depth, &Array2::from_elem((240, 320), 5.0));
    let text = base_text(effects, Some(&depth));
    let e = Scene::parse(&text, Path::new("bad.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains(key), "{effects}: {e}");
}

#[test]
fn bad_effect_values_are_named_by_their_key() {
    bad("[effects.fog]\ndensity = -0.5\n", "effects.fog.density");
    bad("[effects.blur]\nsigma = 0\n", "effects.blur.sigma");
    bad("[effects.blur]\nsigma = 1e6\n", "effects.blur.sigma");
    bad("[effects.blur]\nsigma = nan\n", "effects.blur.sigma");
    bad(
        "[effects.wind]\nvelocity = [nan, 0.0, 0.0]\n",
        "effects.wind.velocity",
    );
    bad(
        "[effects.wind]\nvelocity = [1.0, inf, 0.0]\n",
        "effects.wind.velocity",
    );
    bad("[effects.darken]\namount = 1.5\n", "effects.darken.amount");
    bad("[effects.darken]\nfactor = 0.5\n", "effects.darken.amount");
    bad(
        "[effects.splatter]\nheight = -1\n",
        "effects.splatter.height",
    );
    bad(
        "[effects.fog]\ndensity = 0.1\ncolour = [1, 1, 1]\n",
        "colour",
    );
    // Fog with no depth at all.
    let text = base_text(FOG, None);
    let e = Scene::parse(&text, Path::new("bad.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("effects.fog") && e.contains("depth"), "{e}");
    let text = base_text(CLIP, None);
    let e = Scene::parse(&text, Path::new("bad.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("effects.depth_clip"), "{e}");
}

#[test]
fn splatter_mattes_missing_or_not_greyscale_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let pack = test_pack(4);
    let with_mattes = |folder: &Path| {
        scene_with(
            dir.path(),
            &format!(
                "[effects.splatter]\nheight = 1.5\nmattes = \"{}\"\n",
                folder.display()
            ),
        )
    };
    // A folder that does not exist.
    let missing = dir.path().join("nope");
    let e = Renderer::new(&pack, &with_mattes(&missing), Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("effects.splatter.mattes") && e.contains("nope"),
        "{e}"
    );
    // An RGB PNG among greyscale ones.
    let folder = dir.path().join("splats");
    std::fs::create_dir(&folder).unwrap();
    image::GrayImage::from_pixel(16, 16, image::Luma([200]))
        .save(folder.join("a.png"))
        .unwrap();
    image::RgbImage::from_pixel(16, 16, image::Rgb([200, 10, 10]))
        .save(folder.join("b.png"))
        .unwrap();
    let e = Renderer::new(&pack, &with_mattes(&folder), Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("effects.splatter.mattes") && e.contains("b.png") && e.contains("greyscale"),
        "{e}"
    );
    // The greyscale one alone is a good set.
    std::fs::remove_file(folder.join("b.png")).unwrap();
    let r = Renderer::new(&pack, &with_mattes(&folder), Device::Cpu).unwrap();
    let details = r.pass_details();
    let (_, splatter) = details
        .iter()
        .find(|(id, _)| *id == rainbake::runtime::pass::PassId::Splatter)
        .unwrap();
    assert!(splatter.ends_with(", 1 mattes"), "{splatter}");
}

#[test]
fn render_plan_prints_the_passes_and_renders_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let pack_dir = dir.path().join("p.rainpack");
    test_pack(8).save(&pack_dir).unwrap();
    let run = |effects: &str| {
        let scene = scene_with(dir.path(), "");
        let _ = scene;
        let path = dir.path().join("scene.toml");
        std::fs::write(
            &path,
            base_text(effects, Some(&dir.path().join("depth.png"))),
        )
        .unwrap();
        let out = dir.path().join("out");
        let args: Vec<&std::ffi::OsStr> = vec![
            "render".as_ref(),
            pack_dir.as_os_str(),
            "--scene".as_ref(),
            path.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--plan".as_ref(),
        ];
        let (code, stdout, err) = common::rainbake(&args);
        assert_eq!(code, 0, "{err}");
        assert!(!out.exists(), "--plan rendered something");
        stdout
    };
    // A render logs the drop count; by rate it is Marshall–Palmer's (the plan states it).
    let rate_scene = base_text("", None)
        .replace("count = 1500", "rate_mm_h = 0.5\ndiameter_mm = [1.0, 3.0]")
        .replace(
            &format!("frames = \"{}\"", repo().join("data/sample-clip").display()),
            "color = [0.1, 0.1, 0.1]",
        );
    let want = parse(&rate_scene).drop_count();
    assert!(want > 1000);
    let path = dir.path().join("rate.toml");
    std::fs::write(&path, &rate_scene).unwrap();
    let out = dir.path().join("rate-out");
    let render = |extra: &[&str]| {
        let mut args: Vec<&std::ffi::OsStr> = vec![
            "render".as_ref(),
            pack_dir.as_os_str(),
            "--scene".as_ref(),
            path.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--device".as_ref(),
            "cpu".as_ref(),
        ];
        args.extend(extra.iter().map(|s| std::ffi::OsStr::new(*s)));
        common::rainbake(&args)
    };
    let (code, stdout, err) = render(&[]);
    assert_eq!(code, 0, "{err}");
    assert!(
        stdout.contains(&format!("rain: {want} drops (Marshall–Palmer at 0.5 mm/h")),
        "{stdout}"
    );
    assert!(out.join("frame_00000.png").is_file());
    // Quiet is quiet: the same render says nothing on standard output.
    let (code, stdout, err) = render(&["--quiet"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(stdout, "", "--quiet printed to standard output");
    let plain = run("");
    assert!(plain.contains("rain") && !plain.contains("fog"), "{plain}");
    let fogged = run(FOG);
    assert!(
        fogged.contains("fog.wgsl:cs_fog") && fogged.contains("fog depth"),
        "{fogged}"
    );
    let pos = |s: &str, w: &str| s.find(w).unwrap_or_else(|| panic!("{w} in {s}"));
    let all = run(&all_six());
    let order = [
        "1. darken",
        "2. blur",
        "3. fog",
        "4. splatter",
        "5. rain",
        "6. composite",
    ];
    for w in order.windows(2) {
        assert!(pos(&all, w[0]) < pos(&all, w[1]), "{all}");
    }
}

#[test]
fn render_plan_reads_headers_and_decodes_no_pixel() {
    // A depth PNG whose header is whole (320×240, 16-bit grey) but whose pixel data is cut
    // off: the plan, which needs the depth only to know the splatters' ground will be
    // found there, reads the header and succeeds; a render, which decodes it to find the
    // ground, fails naming the file.
    let dir = tempfile::tempdir().unwrap();
    let pack_dir = dir.path().join("p.rainpack");
    test_pack(8).save(&pack_dir).unwrap();
    let s = parse(&base_text("", None));
    let depth = dir.path().join("depth.png");
    write_depth_png(&depth, &ground_depth(&s));
    let bytes = std::fs::read(&depth).unwrap();
    std::fs::write(&depth, &bytes[..bytes.len() / 3]).unwrap();
    assert!(
        image::ImageReader::open(&depth)
            .unwrap()
            .into_dimensions()
            .is_ok()
    );
    assert!(image::open(&depth).is_err(), "the cut PNG still decodes");
    let scene = dir.path().join("scene.toml");
    let splatter = "[effects.splatter]\ndensity = 2.0\n";
    std::fs::write(&scene, base_text(splatter, Some(&depth))).unwrap();
    let run = |extra: &[&str], out: &str| {
        let out = dir.path().join(out);
        let mut args: Vec<&std::ffi::OsStr> = vec![
            "render".as_ref(),
            pack_dir.as_os_str(),
            "--scene".as_ref(),
            scene.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ];
        args.extend(extra.iter().map(std::ffi::OsStr::new));
        common::rainbake(&args)
    };
    let (code, stdout, err) = run(&["--plan"], "plan");
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains(". splatter"), "{stdout}");
    assert!(stdout.contains("ground from the depth"), "{stdout}");
    let (code, _, err) = run(&["--device", "cpu", "--frames", "0-0", "--quiet"], "frames");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("depth.png"), "{err}");
    // A depth of the wrong size is found from its header alone, by the plan too.
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(32, 24)
        .save(&depth)
        .unwrap();
    let (code, _, err) = run(&["--plan"], "plan");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("depth is 32×24"), "{err}");
}

#[test]
fn darkening_towards_a_reference_matches_skimage_histogram_matching() {
    use rainbake::runtime::passes::darken::{Darken, HistogramTarget};
    use std::sync::Arc;
    let dir = tempfile::tempdir().unwrap();
    let p = plate(2);
    // The reference: another image, of another size (the light clip's true background,
    // cropped), so the two histograms differ in shape and count.
    let r = rainbake::imageio::read_rgb(
        &repo().join("data/truth/sample-clip-light/background.png"),
        rainbake::imageio::Encoding::Linear,
        Default::default(),
    )
    .unwrap()
    .slice(ndarray::s![20..200, 10..300, ..])
    .to_owned();
    let (h, w, _) = p.dim();
    let (rh, rw, _) = r.dim();
    let (src, refp, out) = (
        dir.path().join("in.f32"),
        dir.path().join("ref.f32"),
        dir.path().join("out.f32"),
    );
    write_f32(&src, p.iter().copied());
    write_f32(&refp, r.iter().copied());
    let target = Arc::new(HistogramTarget::new(&r));
    for (amount, factor) in [(1.0f32, 1.0f32), (0.6, 0.85)] {
        common::run_python(
            "scripts/ref/ref_effects.py",
            &[
                "match",
                src.to_str().unwrap(),
                &h.to_string(),
                &w.to_string(),
                refp.to_str().unwrap(),
                &rh.to_string(),
                &rw.to_string(),
                &amount.to_string(),
                &factor.to_string(),
                out.to_str().unwrap(),
            ],
        );
        let want = read_rgb_f32(&out, h, w);
        let mut got = p.clone();
        Darken {
            amount,
            factor,
            target: Some(target.clone()),
        }
        .apply(&mut got);
        let q = psnr(&got, &want);
        eprintln!("histogram transfer {amount}/{factor}: CPU vs skimage {q:.1} dB");
        // The same algorithm in f32 against skimage's float64: round-off only.
        assert!(q >= 45.0, "{q:.1} dB");
        assert!(psnr(&p, &want) < 40.0, "the transfer must change the plate");
    }
}

#[test]
fn a_missing_darken_reference_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no-such-reference.png");
    let text = format!("[effects.darken]\nreference = \"{}\"\n", missing.display());
    let s = scene_with(dir.path(), &text);
    let e = Renderer::new(&test_pack(8), &s, Device::Cpu)
        .err()
        .expect("a missing reference is an error")
        .to_string();
    assert!(
        e.contains("effects.darken.reference") && e.contains("no-such-reference.png"),
        "{e}"
    );
}

/// `--dump-particles` lists the splatters with the drops: the same quads the renderer
/// draws, and none without `[effects.splatter]`.
#[test]
fn the_particle_dump_lists_the_splatters() {
    let dir = tempfile::tempdir().unwrap();
    let pack = test_pack(8);
    let with = Renderer::new(&pack, &scene_with(dir.path(), SPLATTER), Device::Cpu).unwrap();
    let dump = with.dump(3);
    let listed = dump["splatters"].as_array().unwrap();
    let drawn = with.splatter_quads(3);
    assert!(!drawn.is_empty());
    assert_eq!(listed.len(), drawn.len());
    assert_eq!(listed[0], serde_json::to_value(drawn[0]).unwrap());
    let without = Renderer::new(&pack, &scene_with(dir.path(), ""), Device::Cpu).unwrap();
    assert!(without.dump(3)["splatters"].as_array().unwrap().is_empty());
}
