//! The runtime (issue 5): GPU against its CPU twin, the CPU twin against an independent
//! NumPy implementation, and the invariants a renderer of rain must keep.

mod common;

use ndarray::{Array2, Array3};
use rainbake::bake::transfer::bake_light;
use rainbake::light::{OpticsSettings, ZonalWindow};
use rainbake::pack::manifest::{
    self, AtlasInfo, LightInfo, Manifest, RainInfo, Source, StrokeEntry,
};
use rainbake::pack::{Atlas, Pack};
use rainbake::runtime::particles::{self, Camera, Particle};
use rainbake::runtime::scene::Scene;
use rainbake::runtime::{Device, Frame, Renderer};
use std::path::{Path, PathBuf};
use std::process::Command;

/// A pack with `strokes` synthetic streak mattes (a Gaussian profile across, a taper
/// along), real optics (p = 1.333, 9 orders, 4 bands) and a 16² table.
fn test_pack(strokes: usize, env_sh: Vec<[f32; 3]>) -> Pack {
    let optics = OpticsSettings {
        ior: [1.331, 1.333, 1.337],
        orders: 9,
        bands: 4,
        window: ZonalWindow::None,
        table_resolution: 16,
    };
    let light = bake_light(&optics, env_sh);
    let mattes: Vec<Array2<f32>> = (0..strokes)
        .map(|k| {
            let sigma = 1.0 + 0.3 * (k % 4) as f32;
            let len = 40.0 + 5.0 * (k % 5) as f32;
            Array2::from_shape_fn((64, 16), |(y, x)| {
                let across = (-(x as f32 - 7.5).powi(2) / (2.0 * sigma * sigma)).exp();
                let t = (y as f32 + 0.5 - 32.0).abs() / (0.5 * len);
                let along = (1.0 - t * t).max(0.0);
                0.8 * across * along
            })
        })
        .collect();
    let atlas = Atlas::from_mattes(&mattes, 16, 64, 8);
    let entries = (0..strokes)
        .map(|i| StrokeEntry {
            cell: atlas.cell_rect(i),
            source_frame: 0,
            source_position: [10.0, 20.0],
            length_px: 40.0 + 5.0 * (i % 5) as f32,
            width_px: 2.0 * (1.0 + 0.3 * (i % 4) as f32),
            peak_alpha: 0.8,
            score: 1.0,
        })
        .collect();
    let manifest = Manifest {
        format: manifest::PACK_FORMAT.into(),
        format_version: manifest::PACK_FORMAT_VERSION,
        rainbake_version: "test".into(),
        source: Source {
            digest: "ab".repeat(32),
            frames: vec!["f.png".into()],
            width: 160,
            height: 120,
        },
        settings: serde_json::json!({}),
        rain: RainInfo {
            direction_deg: 0.0,
            direction_confidence: 1.0,
            color: [0.8, 0.8, 0.8],
        },
        atlas: AtlasInfo {
            file: "atlas.png".into(),
            cell_width: 16,
            cell_height: 64,
            columns: atlas.columns,
            rows: atlas.rows,
        },
        light: LightInfo {
            file: "light.bin".into(),
            bytes: 0,
            bands: 4,
            table_resolution: 16,
            orders: 9,
            ior: optics.ior,
        },
        strokes: entries,
    };
    Pack {
        manifest,
        atlas,
        light,
    }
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

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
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
[plate]
frames = "{}"
"#,
        plate.display()
    ));
    s.plate.frames = Some(plate);
    s
}

fn psnr(a: &Array3<f32>, b: &Array3<f32>) -> f64 {
    assert_eq!(a.dim(), b.dim());
    let mse: f64 = a
        .iter()
        .zip(b.iter())
        .map(|(x, y)| ((*x as f64) - (*y as f64)).powi(2))
        .sum::<f64>()
        / a.len() as f64;
    10.0 * (1.0 / mse.max(1e-30)).log10()
}

fn gpu_wanted() -> bool {
    std::env::var_os("RAINBAKE_NO_GPU").is_none_or(|v| v != "1")
}

/// A GPU renderer, or a failed test unless RAINBAKE_NO_GPU=1 says there is none.
fn gpu_renderer(pack: &Pack, s: &Scene) -> Option<Renderer> {
    if !gpu_wanted() {
        eprintln!("RAINBAKE_NO_GPU=1: GPU comparison skipped");
        return None;
    }
    match Renderer::new(pack, s, Device::Gpu) {
        Ok(r) => Some(r),
        Err(e) => panic!("no GPU for the GPU test (set RAINBAKE_NO_GPU=1 to skip it): {e}"),
    }
}

#[test]
fn gpu_and_cpu_twin_agree_on_a_fixed_scene() {
    let pack = test_pack(12, sky_env());
    for prt in ["table", "closed_form"] {
        let s = fixed_scene(prt, 1500);
        let mut cpu = Renderer::new(&pack, &s, Device::Cpu).unwrap();
        let Some(mut gpu) = gpu_renderer(&pack, &s) else {
            return;
        };
        let a = cpu.render_frame(3).unwrap();
        let b = gpu.render_frame(3).unwrap();
        // The rain must actually be there for the comparison to mean anything.
        let covered = a.alpha.iter().filter(|v| **v > 0.05).count();
        assert!(covered > 200, "{prt}: only {covered} pixels of rain");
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
