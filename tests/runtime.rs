//! The runtime: GPU against its CPU twin, the CPU twin against an independent
//! NumPy implementation, and the invariants a renderer of rain must keep.

mod common;

use common::{gpu_renderer, psnr, rainbake, repo, sample_frame_path};
use ndarray::Array3;
use rainbake::light::{OpticsSettings, ZonalWindow};
use rainbake::pack::Pack;
use rainbake::runtime::scene::Scene;
use rainbake::runtime::sim::{self as particles, Camera, Particle, StrokeShape};
use rainbake::runtime::{Device, Frame, Renderer};
use std::path::Path;

/// A pack with `strokes` synthetic streak mattes (a Gaussian profile across, a taper
/// along), real optics (p = 1.333, 9 orders, 4 bands) and a 16² table.
fn test_pack(strokes: usize, env_sh: Vec<[f32; 3]>) -> Pack {
    test_pack_orders(strokes, env_sh, 9)
}

/// [`test_pack`] keeping `orders` scattering orders.
fn test_pack_orders(strokes: usize, env_sh: Vec<[f32; 3]>, orders: u32) -> Pack {
    common::synthetic_pack(
        strokes,
        env_sh,
        OpticsSettings {
            ior: [1.331, 1.333, 1.337],
            orders,
            bands: 4,
            window: ZonalWindow::None,
            table_resolution: 16,
        },
    )
}

/// A sky-like environment: bright above, darker below, a warm side (16 coefficients).
fn sky_env() -> Vec<[f32; 3]> {
    let mut e = vec![[0.0f32; 3]; 16];
    e[0] = [1.6, 1.7, 1.9];
    e[1] = [0.1, 0.1, 0.12];
    e[2] = [0.2, 0.15, 0.1];
    e[3] = [0.3, 0.2, 0.1];
    e[6] = [-0.1, -0.1, -0.05];
    e[9] = [0.05, 0.02, 0.0];
    e[12] = [0.03, 0.03, 0.04];
    e
}

fn scene(text: &str) -> Scene {
    Scene::parse(text, Path::new("test.toml")).unwrap()
}

/// The fixed scene of the comparisons: 320×240 over a frame of the sample clip.
fn fixed_scene(prt: &str, count: u64) -> Scene {
    let plate = repo().join("data/sample-clip");
    let mut s = scene(&format!(
        r#"
[camera]
width = 320
height = 240
hfov_deg = 50
exposure_s = 0.02
[camera.pose]
pitch_deg = 5
roll_deg = 3
[rain]
count = {count}
near = 0.6
far = 12
seed = 42
[lighting]
prt = "{prt}"
# Physical strokes are faint at this size; the artist's lever makes them count.
opacity_gain = 25
[plate]
frames = "{}"
"#,
        plate.display()
    ));
    s.plate.frames = Some(plate);
    s
}

/// The fixed scene with `prt`, and a CPU and a GPU renderer of it over the sky pack;
/// `None` when GPU tests are switched off.
fn twin_renderers(prt: &str) -> Option<(Scene, Renderer, Renderer)> {
    let pack = test_pack(12, sky_env());
    let s = fixed_scene(prt, 1500);
    let cpu = Renderer::new(&pack, &s, Device::Cpu).unwrap();
    let gpu = gpu_renderer(&pack, &s)?;
    Some((s, cpu, gpu))
}

#[test]
fn gpu_and_cpu_twin_agree_on_a_fixed_scene() {
    for prt in ["table", "closed_form"] {
        let Some((_, mut cpu, mut gpu)) = twin_renderers(prt) else {
            return;
        };
        let a = cpu.render_frame(3).unwrap();
        let b = gpu.render_frame(3).unwrap();
        // The rain must actually be there for the comparison to mean anything.
        let covered = a.alpha.iter().filter(|v| **v > 0.02).count();
        let max = a.alpha.iter().cloned().fold(0.0f32, f32::max);
        assert!(
            covered > 200,
            "{prt}: only {covered} pixels of rain (max α {max})"
        );
        let p = psnr(&a.rgb, &b.rgb);
        let pa = psnr(
            &a.alpha.clone().insert_axis(ndarray::Axis(2)),
            &b.alpha.clone().insert_axis(ndarray::Axis(2)),
        );
        eprintln!(
            "{prt}: GPU ({}) vs CPU: RGB PSNR {p:.1} dB, α PSNR {pa:.1} dB",
            gpu.device_name()
        );
        assert!(p >= 40.0, "{prt}: RGB PSNR {p:.1} dB");
        assert!(pa >= 40.0, "{prt}: α PSNR {pa:.1} dB");
    }
}

#[test]
fn cpu_twin_matches_an_independent_numpy_composite() {
    let dir = tempfile::tempdir().unwrap();
    let mut pack = test_pack(12, sky_env());
    pack.save(&dir.path().join("p.rainpack")).unwrap();
    let s = fixed_scene("closed_form", 1500);
    let mut r = Renderer::new(&pack, &s, Device::Cpu).unwrap();
    let frame = r.render_frame(3).unwrap();
    let dump = dir.path().join("dump.json");
    std::fs::write(&dump, serde_json::to_vec(&r.dump(3)).unwrap()).unwrap();
    let out = dir.path().join("ref.f32");
    let atlas = dir.path().join("p.rainpack/atlas.png");
    let stdout = common::run_python(
        "scripts/ref/ref_composite.py",
        &[
            dump.to_str().unwrap(),
            atlas.to_str().unwrap(),
            sample_frame_path(3).to_str().unwrap(),
            out.to_str().unwrap(),
        ],
    );
    let info: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    // The reference culls and projects on its own; it must keep the same drops (it does
    // not cull off-screen quads, which draw nothing, so it may keep more).
    let (quads, _) = r.quads(3);
    assert!(info["quads"].as_u64().unwrap() as usize >= quads.len());
    let bytes = std::fs::read(&out).unwrap();
    let vals: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let (h, w) = (240, 320);
    assert_eq!(vals.len(), h * w * 4);
    let rgb = Array3::from_shape_fn((h, w, 3), |(y, x, c)| vals[(y * w + x) * 4 + c]);
    let alpha = Array3::from_shape_fn((h, w, 1), |(y, x, _)| vals[(y * w + x) * 4 + 3]);
    let covered = frame.alpha.iter().filter(|v| **v > 0.02).count();
    assert!(covered > 200, "only {covered} pixels of rain");
    let p = psnr(&frame.rgb, &rgb);
    let pa = psnr(&frame.alpha.clone().insert_axis(ndarray::Axis(2)), &alpha);
    eprintln!(
        "CPU vs NumPy: RGB PSNR {p:.1} dB, α PSNR {pa:.1} dB over {} quads",
        quads.len()
    );
    assert!(p >= 40.0, "RGB PSNR {p:.1} dB");
    assert!(pa >= 40.0, "α PSNR {pa:.1} dB");
}

/// A 160×120 camera over a solid colour, strokes of the matte's own α (these tests are
/// about colour and compositing; the physical opacity has tests/rain_look.rs).
fn solid_scene(count: u64, color: [f32; 3], prt: &str, c: f64) -> Scene {
    scene(&format!(
        r#"
[camera]
width = 160
height = 120
hfov_deg = 45
exposure_s = 0.02
[rain]
count = {count}
near = 0.4
far = 8
seed = 5
[lighting]
prt = "{prt}"
compensation = {c}
opacity = "matte"
[plate]
color = [{}, {}, {}]
count = 12
"#,
        color[0], color[1], color[2]
    ))
}

fn renderers(pack: &Pack, s: &Scene) -> Vec<Renderer> {
    let mut v = vec![Renderer::new(pack, s, Device::Cpu).unwrap()];
    v.extend(gpu_renderer(pack, s));
    v
}

#[test]
fn no_strokes_give_the_plate_back_bit_for_bit() {
    let plate = rainbake::imageio::read_rgb(
        &sample_frame_path(2),
        rainbake::imageio::Encoding::Linear,
        Default::default(),
    )
    .unwrap();
    // No particles, and a pack without strokes (particles, but nothing to wear).
    for (strokes, count) in [(12, 0), (0, 1500)] {
        let pack = test_pack(strokes, sky_env());
        let s = fixed_scene("table", count);
        for mut r in renderers(&pack, &s) {
            let f = r.render_frame(2).unwrap();
            assert!(f.rgb == plate, "{}: plate changed", r.device_name());
            assert!(f.alpha.iter().all(|a| *a == 0.0));
        }
    }
}

#[test]
fn a_white_environment_over_black_gives_strokes_of_colour_sum_of_p_n_times_alpha() {
    // e_00 = sqrt(4π), all else 0: radiance 1 from every direction (docs/math.md §4 check).
    let mut env = vec![[0.0f32; 3]; 16];
    env[0] = [(4.0 * std::f32::consts::PI).sqrt(); 3];
    // Two orders only, so Σ P_n is far from 1 and the check discriminates.
    let pack = test_pack_orders(12, env, 2);
    let ior = [1.331, 1.333, 1.337];
    let want: Vec<f64> = ior
        .iter()
        .map(|&p| rainbake::light::optics::power_sum(2, p))
        .collect();
    assert!(want.iter().all(|p| *p < 0.99 && *p > 0.5), "{want:?}");
    for prt in ["table", "closed_form"] {
        let s = solid_scene(2000, [0.0; 3], prt, 0.0);
        for mut r in renderers(&pack, &s) {
            let gpu = r.device_name() != "cpu";
            let f = r.render_frame(4).unwrap();
            let covered = f.alpha.iter().filter(|a| **a > 0.05).count();
            assert!(covered > 100, "only {covered} rain pixels");
            // f16 storage on the GPU: ~2^-11 relative per blend.
            let tol = if gpu { 4e-3 } else { 2e-5 };
            let mut worst = 0.0f64;
            for ((y, x), a) in f.alpha.indexed_iter() {
                for (j, p) in want.iter().enumerate() {
                    let e = (f.rgb[[y, x, j]] as f64 - p * *a as f64).abs();
                    worst = worst.max(e);
                }
            }
            eprintln!(
                "{prt} on {}: worst |rgb − ΣP_n·α| = {worst:.2e}",
                r.device_name()
            );
            assert!(worst <= tol, "{prt} on {}: {worst}", r.device_name());
        }
    }
}

#[test]
fn particles_behind_the_camera_or_on_the_near_plane_are_culled() {
    let s = solid_scene(1, [0.0; 3], "table", 0.7);
    let cam = Camera::from_scene(&s);
    let shape = StrokeShape {
        cell: 0,
        length_px: 40.0,
        width_px: 2.0,
        fill: 0.8,
        peak: 0.8,
        support: [0.0, 16.0],
    };
    let drop = |z0: f64, z1: f64| Particle {
        id: 0,
        matte: 0,
        diameter_m: 2e-3,
        start: [0.01, 0.0, z0],
        end: [0.01, -0.1, z1],
        view_dir: [0.0, 0.0, -1.0],
    };
    let near = s.rain.near;
    assert!(
        particles::project(&drop(1.0, 1.0), &cam, shape, (16, 64)).is_none(),
        "behind"
    );
    assert!(
        particles::project(&drop(-near, -near), &cam, shape, (16, 64)).is_none(),
        "on near"
    );
    assert!(
        particles::project(&drop(-0.1, 0.2), &cam, shape, (16, 64)).is_none(),
        "crossing"
    );
    assert!(
        particles::project(&drop(-1e-6, -1e-6), &cam, shape, (16, 64)).is_none(),
        "at eye"
    );
    assert!(
        particles::project(&drop(-9.0, -9.0), &cam, shape, (16, 64)).is_none(),
        "beyond far"
    );
    // Just in front of the near plane: drawn, and no bigger than its physics says: the
    // streak of a 0.1 m fall seen at depth d is fy·0.1/d px long (plus the drop).
    let d = near * 1.001;
    let q = particles::project(&drop(-d, -d), &cam, shape, (16, 64)).expect("in front");
    let k = s.intrinsics();
    let streak = k.fy * 0.1 / d + k.fx * 2e-3 / d;
    let half_len = 0.5 * 64.0 * streak / 40.0;
    assert!(
        (q.half[0] as f64 - half_len).abs() < 1e-2 * half_len,
        "{q:?} vs {half_len}"
    );
}

#[test]
fn a_frame_renders_the_same_alone_or_inside_a_range() {
    let pack = test_pack(12, sky_env());
    let s = fixed_scene("table", 1500);
    let mut alone = Renderer::new(&pack, &s, Device::Cpu).unwrap();
    let f7 = alone.render_frame(7).unwrap();
    let mut seq = Renderer::new(&pack, &s, Device::Cpu).unwrap();
    let frames: Vec<Frame> = (0..10).map(|i| seq.render_frame(i).unwrap()).collect();
    assert!(frames[7] == f7);
    // The rain moves between frames (so equality above is not trivial).
    assert!(frames[8].alpha != f7.alpha);
    assert_eq!(alone.quads(7), seq.quads(7));
}

fn write_depth(path: &Path, w: u32, h: u32, f: impl Fn(u32, u32) -> u16) {
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(w, h, |x, y| {
        image::Luma([f(x, y)])
    });
    img.save(path).unwrap();
}

#[test]
fn fragments_behind_the_plate_depth_are_discarded() {
    let dir = tempfile::tempdir().unwrap();
    let depth = dir.path().join("depth.png");
    // Left half: a wall at 0.1 m, nearer than any drop; right half: 60 m, beyond all.
    write_depth(&depth, 320, 240, |x, _| if x < 160 { 100 } else { 60_000 });
    let pack = test_pack(12, sky_env());
    let plain = fixed_scene("table", 1500);
    let mut walled = plain.clone();
    walled.depth = Some(rainbake::runtime::scene::DepthSpec {
        image: Some(depth),
        folder: None,
        scale: 0.001,
    });
    // The clip is a declared effect; a depth alone clips nothing.
    walled.effects.depth_clip = Some(Default::default());
    let plate = rainbake::imageio::read_rgb(
        &sample_frame_path(5),
        rainbake::imageio::Encoding::Linear,
        Default::default(),
    )
    .unwrap();
    for (mut a, mut b) in renderers(&pack, &plain)
        .into_iter()
        .zip(renderers(&pack, &walled))
    {
        let fa = a.render_frame(5).unwrap();
        let fb = b.render_frame(5).unwrap();
        let left = ndarray::s![.., ..160, ..];
        let right = ndarray::s![.., 160.., ..];
        assert!(
            fb.rgb.slice(left) == plate.slice(left),
            "{}: rain in front of the wall",
            b.device_name()
        );
        assert!(
            fa.rgb.slice(left) != plate.slice(left),
            "no rain at all on the left"
        );
        assert!(
            fb.rgb.slice(right) == fa.rgb.slice(right),
            "{}: far surface",
            b.device_name()
        );
    }
}

const CLI_SCENE: &str = r#"[camera]
width = 160
height = 120
hfov_deg = 45

[rain]
count = 500
seed = 3

[plate]
color = [0.2, 0.3, 0.4]
count = 4
"#;

#[test]
fn render_cli_writes_frames_and_rejects_bad_scenes_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let pack_dir = dir.path().join("p.rainpack");
    test_pack(12, sky_env()).save(&pack_dir).unwrap();
    let scene_path = dir.path().join("scene.toml");
    let out = dir.path().join("out");
    let dump = dir.path().join("dump.json");
    std::fs::write(&scene_path, CLI_SCENE).unwrap();
    let run = |extra: &[&str]| {
        let mut args: Vec<&std::ffi::OsStr> = vec![
            "render".as_ref(),
            pack_dir.as_os_str(),
            "--scene".as_ref(),
            scene_path.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--device".as_ref(),
            "cpu".as_ref(),
            "--quiet".as_ref(),
        ];
        args.extend(extra.iter().map(|s| std::ffi::OsStr::new(*s)));
        rainbake(&args)
    };
    let (code, _, err) = run(&[
        "--frames",
        "1-2",
        "--format",
        "exr",
        "--dump-particles",
        dump.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.join("frame_00001.exr").is_file() && out.join("frame_00002.exr").is_file());
    assert!(!out.join("frame_00000.exr").exists());
    let d: serde_json::Value = serde_json::from_slice(&std::fs::read(&dump).unwrap()).unwrap();
    assert_eq!(d["frames"].as_array().unwrap().len(), 2);
    // The EXR carries the rain's α as its own channel.
    let img = exr::prelude::read_all_flat_layers_from_file(out.join("frame_00001.exr")).unwrap();
    let names: Vec<String> = img.layer_data[0]
        .channel_data
        .list
        .iter()
        .map(|c| c.name.to_string())
        .collect();
    assert!(names.contains(&"rain.A".to_string()), "{names:?}");

    // A colour serves any frame; a frame range past a folder's frames is bad
    // input.
    let (code, _, err) = run(&["--frames", "3-4"]);
    assert_eq!(code, 0, "{err}");
    let folder = dir.path().join("plate");
    std::fs::create_dir(&folder).unwrap();
    for i in 0..2 {
        image::RgbImage::new(160, 120)
            .save(folder.join(format!("f{i}.png")))
            .unwrap();
    }
    let (code, _, err) = run(&["--plate", folder.to_str().unwrap(), "--frames", "1-2"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("the plate has 2 frames"), "{err}");

    // An unknown key: exit 2, the key and its line named.
    std::fs::write(
        &scene_path,
        CLI_SCENE.replace("seed = 3", "seed = 3\nsped_scale = 2"),
    )
    .unwrap();
    let (code, _, err) = run(&[]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("sped_scale") && err.contains("line 9"),
        "{err}"
    );

    // A negative count: exit 2, the key and its line named.
    std::fs::write(&scene_path, CLI_SCENE.replace("count = 500", "count = -5")).unwrap();
    let (code, _, err) = run(&[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("line 7") && err.contains("-5"), "{err}");

    // A range error found after parsing names its dotted key and line.
    std::fs::write(
        &scene_path,
        CLI_SCENE.replace("hfov_deg = 45", "hfov_deg = 0"),
    )
    .unwrap();
    let (code, _, err) = run(&[]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("camera.hfov_deg") && err.contains("line 4"),
        "{err}"
    );
}

#[test]
fn thin_drops_keep_their_coverage_as_reduced_alpha() {
    // Coverage Σα of one drop's stroke must scale with its projected width: linearly below
    // a pixel (the quad stays 1 px wide, α shrinks), and as width × streak length above.
    // The paper's rule, `opacity = "matte"` (the physical default is tested in
    // tests/rain_look.rs).
    let pack = test_pack(1, sky_env());
    let s = solid_scene(0, [0.0; 3], "table", 0.0);
    let mut r = Renderer::new(&pack, &s, Device::Cpu).unwrap();
    let cam = r.camera().clone();
    let k = s.intrinsics();
    let depth = 4.0;
    let shape = particles::stroke_shapes(&pack)[0];
    let black = Array3::<f32>::zeros((120, 160, 3));
    let mut coverage = |px: f64| {
        let p = Particle {
            id: 0,
            matte: 0,
            diameter_m: px * depth / k.fx,
            start: [0.0, 0.05, -depth],
            end: [0.0, -0.05, -depth],
            view_dir: [0.0, 0.0, -1.0],
        };
        let q = particles::project_onto(&p, &cam, shape, &pack.atlas).unwrap();
        let f = r.render_quads(&[q], &black, None).unwrap();
        f.alpha.iter().map(|a| *a as f64).sum::<f64>()
    };
    let travel = k.fy * 0.1 / depth; // the streak's screen length, px
    let (c025, c05, c1a, c1b, c2) = (
        coverage(0.25),
        coverage(0.5),
        coverage(0.999),
        coverage(1.001),
        coverage(2.0),
    );
    assert!(c05 > 1.0, "{c05}");
    assert!((c025 / c05 - 0.5).abs() < 1e-3, "{c025} {c05}");
    assert!(
        (c1a / c1b - 1.0).abs() < 0.01,
        "jump at one pixel: {c1a} {c1b}"
    );
    let want = 2.0 * (travel + 2.0) / (travel + 1.0);
    assert!(
        (c2 / c1b / want - 1.0).abs() < 0.05,
        "{} vs {want}",
        c2 / c1b
    );
}

#[test]
fn the_gathered_atlas_holds_each_texels_neighbourhood_clamped_to_its_cell() {
    use rainbake::pack::Atlas;
    use rainbake::runtime::passes::rain::gpu::gather_atlas;
    // Two 2×2 cells side by side: [1 2 | 5 6] over [3 4 | 7 8].
    let atlas = Atlas {
        cell_width: 2,
        cell_height: 2,
        columns: 2,
        rows: 1,
        pixels: vec![1, 2, 5, 6, 3, 4, 7, 8],
    };
    let g = gather_atlas(&atlas);
    // Texel (x, y) → (itself, right, below, below-right), each clamped inside its own cell
    // (hand-written; the right neighbour of texel 2 is itself, not cell 2's 5).
    let want: Vec<u8> = vec![
        1, 2, 3, 4, /**/ 2, 2, 4, 4, /**/ 5, 6, 7, 8, /**/ 6, 6, 8, 8, //
        3, 4, 3, 4, /**/ 4, 4, 4, 4, /**/ 7, 8, 7, 8, /**/ 8, 8, 8, 8,
    ];
    assert_eq!(g, want);
}

/// The quads are drawn only over the columns where their matte can be non-zero
/// (`StrokeShape::support`): a hand case of the support rule, and for a real frame, every
/// pixel of every full-width quad has the same α with the crop as without it, while the
/// crop leaves out a good part of the area.
#[test]
fn quads_cropped_to_the_matte_support_lose_no_pixel() {
    use rainbake::pack::Atlas;
    use rainbake::runtime::sim::quad_alpha;
    // One 16×4 cell lit in columns 5..=9: bilinear sampling reads columns ⌊col − ½⌋ and the
    // next, so the matte can be non-zero for col ∈ (4.5, 10.5).
    let m = ndarray::Array2::from_shape_fn(
        (4, 16),
        |(_, x)| if (5..=9).contains(&x) { 0.5 } else { 0.0 },
    );
    let atlas = Atlas::from_mattes(&[m], 16, 4, 1);
    assert_eq!(particles::matte_support(&atlas, 0), [4.5, 10.5]);
    let edge =
        ndarray::Array2::from_shape_fn((4, 16), |(_, x)| if x == 0 || x == 15 { 0.5 } else { 0.0 });
    assert_eq!(
        particles::matte_support(&Atlas::from_mattes(&[edge], 16, 4, 1), 0),
        [0.0, 16.0]
    );
    let empty = ndarray::Array2::<f32>::zeros((4, 16));
    assert_eq!(
        particles::matte_support(&Atlas::from_mattes(&[empty], 16, 4, 1), 0),
        [0.0, 16.0]
    );

    let pack = test_pack(8, vec![[1.0; 3]; 16]);
    let s = solid_scene(3000, [0.0; 3], "table", 0.7);
    let r = Renderer::new(&pack, &s, Device::Cpu).unwrap();
    let (quads, _) = r.quads(0);
    assert!(quads.len() > 100, "{} quads", quads.len());
    let (mut full_area, mut crop_area) = (0.0f64, 0.0f64);
    for q in &quads {
        let full = particles::Quad {
            across: [-q.half[1], q.half[1]],
            ..*q
        };
        assert!(q.across[0] >= full.across[0] && q.across[1] <= full.across[1]);
        full_area += (2.0 * q.half[1]) as f64;
        crop_area += (q.across[1] - q.across[0]) as f64;
        let (x0, x1, y0, y1) =
            rainbake::runtime::sim::quad_bounds(&full, s.camera.width, s.camera.height);
        for y in y0..y1 {
            for x in x0..x1 {
                let p = [x as f32 + 0.5, y as f32 + 0.5];
                assert_eq!(
                    quad_alpha(&pack.atlas, q, p),
                    quad_alpha(&pack.atlas, &full, p)
                );
            }
        }
    }
    eprintln!(
        "cropped quads cover {:.0}% of the full width",
        100.0 * crop_area / full_area
    );
    assert!(crop_area < 0.9 * full_area, "{crop_area} of {full_area}");
}

/// A drop direction with a non-finite component reads as +Z on the GPU exactly as in the
/// CPU twin (`cube_face_uv`), for the table and the closed form, and no NaN reaches the
/// frame. (The matte is zero over much of each quad, and 0 × NaN would spread one bad
/// colour over the whole quad.)
#[test]
fn non_finite_drop_directions_light_as_plus_z_on_both_devices() {
    for prt in ["table", "closed_form"] {
        let Some((s, mut cpu, mut gpu)) = twin_renderers(prt) else {
            return;
        };
        let (mut quads, _) = cpu.quads(3);
        let bad = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY];
        for (i, q) in quads.iter_mut().enumerate() {
            q.dir[i % 3] = bad[i % 3];
        }
        let want = [0.0f32, 0.0, 1.0];
        let plus_z = cpu.colors(&[particles::Quad {
            dir: want,
            ..quads[0]
        }])[0];
        assert_eq!(cpu.colors(&quads[..1])[0], plus_z, "{prt}: CPU");
        let plate = Array3::from_elem(
            (s.camera.height as usize, s.camera.width as usize, 3),
            0.2f32,
        );
        let a = cpu.render_quads(&quads, &plate, None).unwrap();
        let b = gpu.render_quads(&quads, &plate, None).unwrap();
        assert!(
            b.rgb.iter().all(|v| v.is_finite()),
            "{prt}: GPU frame has non-finite values"
        );
        let p = psnr(&a.rgb, &b.rgb);
        eprintln!("{prt}: non-finite directions, GPU vs CPU {p:.1} dB");
        assert!(p >= 40.0, "{prt}: {p:.1} dB");
    }
}
