//! `extract --derained DIR` (docs/math.md §18): every frame with its rain removed, scored
//! per frame against the sample clips' true background (data/truth/, drawn independently of
//! rainbake; the scenes are static, so each clean frame is that background), with the rainy
//! frames as the baseline. Whole and tiled (`--tile 64`) extractions alike; and a scene that
//! moves, made here from the light clip's truth.

mod common;

use common::{psnr, rainbake, repo};
use rainbake::imageio::{self, DecodeLimits, Encoding};

fn read(p: &std::path::Path) -> ndarray::Array3<f32> {
    imageio::read_rgb(p, Encoding::Linear, DecodeLimits::default()).unwrap()
}

/// Runs `extract CLIP --derained` (and `extra`) into `dir`; the derained folder.
fn extract_derained(
    clip: &std::path::Path,
    dir: &std::path::Path,
    extra: &[&str],
) -> std::path::PathBuf {
    let out = dir.join("derained");
    let pack = dir.join("p.rainpack");
    let mut args: Vec<&std::ffi::OsStr> = vec![
        "extract".as_ref(),
        clip.as_os_str(),
        "-o".as_ref(),
        pack.as_os_str(),
        "--derained".as_ref(),
        out.as_os_str(),
        "-q".as_ref(),
    ];
    args.extend(extra.iter().map(|s| std::ffi::OsStr::new(*s)));
    let (code, _, err) = rainbake(&args);
    assert_eq!(code, 0, "{err}");
    out
}

fn mean_and_worst(gains: &[f64]) -> (f64, f64) {
    let mean = gains.iter().sum::<f64>() / gains.len() as f64;
    (mean, gains.iter().copied().fold(f64::INFINITY, f64::min))
}

fn check(name: &str, extra: &[&str], min_gain_db: f64) {
    let tmp = tempfile::tempdir().unwrap();
    let clip = repo().join("data").join(name);
    let out = extract_derained(&clip, tmp.path(), extra);
    let truth = read(&repo().join("data/truth").join(name).join("background.png"));
    let mut gains = Vec::new();
    for k in 1..=20 {
        let rainy = read(&clip.join(format!("frame_{k:04}.png")));
        let clean = read(&out.join(format!("derained_frame_{k:04}.png")));
        let (before, after) = (psnr(&rainy, &truth), psnr(&clean, &truth));
        assert!(
            after > before,
            "{name} {extra:?} frame {k}: derained {after:.2} dB, rainy {before:.2} dB"
        );
        gains.push(after - before);
    }
    let (mean, worst) = mean_and_worst(&gains);
    println!(
        "{name} {extra:?}: PSNR gain over the rainy frames: mean {mean:.2} dB, worst {worst:.2} dB"
    );
    assert!(
        worst >= min_gain_db,
        "{name} {extra:?}: worst gain {worst:.2} dB"
    );
}

#[test]
fn derained_heavy_rain_frames_come_close_to_the_true_background() {
    check("sample-clip", &[], 20.0);
    check("sample-clip", &["--tile", "64"], 20.0);
}

#[test]
fn derained_light_rain_frames_come_close_to_the_true_background() {
    check("sample-clip-light", &[], 15.0);
    check("sample-clip-light", &["--tile", "64"], 15.0);
}

/// A scene that moves: the light clip's true background with a dark "car" (48 × 32 px)
/// driving 10 px a frame across it, and the light clip's true rain drawn over every frame by
/// §1's model, I_k = (1 − α_k) S_k + α_k C (linear EXR, no quantisation). No single static
/// background explains the clip, so the clean plate S is wrong where the car is or was;
/// each derained frame must still come closer to its own clean frame S_k than the rainy
/// frame does.
#[test]
fn derained_frames_of_a_moving_scene_beat_the_rainy_ones_frame_by_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let clip = tmp.path().join("moving");
    std::fs::create_dir_all(&clip).unwrap();
    let truth_dir = repo().join("data/truth/sample-clip-light");
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(truth_dir.join("truth.json")).unwrap()).unwrap();
    let c: Vec<f32> = json["rain_color"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect();
    let bg = read(&truth_dir.join("background.png"));
    let (h, w, _) = bg.dim();
    let mut clean = Vec::new();
    for k in 0..20usize {
        let mut s = bg.clone();
        let x0 = 10 * k;
        for y in 150..182 {
            for x in x0..(x0 + 48).min(w) {
                for j in 0..3 {
                    s[[y, x, j]] = 0.05;
                }
            }
        }
        let a = imageio::read_gray(
            &truth_dir.join(format!("alpha_{:04}.png", k + 1)),
            DecodeLimits::default(),
        )
        .unwrap();
        let frame = ndarray::Array3::from_shape_fn((h, w, 3), |(y, x, j)| {
            (1.0 - a[[y, x]]) * s[[y, x, j]] + a[[y, x]] * c[j]
        });
        imageio::write_rgb_auto(&clip.join(format!("frame_{:04}.exr", k + 1)), &frame).unwrap();
        clean.push((s, frame));
    }
    let out = extract_derained(&clip, tmp.path(), &[]);
    let mut gains = Vec::new();
    for (k, (s, rainy)) in clean.iter().enumerate() {
        let d = read(&out.join(format!("derained_frame_{:04}.png", k + 1)));
        let (before, after) = (psnr(rainy, s), psnr(&d, s));
        println!(
            "frame {}: rainy {before:.2} dB, derained {after:.2} dB",
            k + 1
        );
        gains.push(after - before);
    }
    let (mean, worst) = mean_and_worst(&gains);
    println!(
        "moving scene: PSNR gain over the rainy frames: mean {mean:.2} dB, worst {worst:.2} dB"
    );
    assert!(
        worst > 0.0,
        "a derained frame is further from its clean frame than the rainy one"
    );
    let (mean_static, _) = {
        let off = tmp.path().join("off");
        std::fs::create_dir_all(&off).unwrap();
        let out = extract_derained(&clip, &off, &["--no-motion"]);
        let gains: Vec<f64> = clean
            .iter()
            .enumerate()
            .map(|(k, (s, rainy))| {
                let d = read(&out.join(format!("derained_frame_{:04}.png", k + 1)));
                psnr(&d, s) - psnr(rainy, s)
            })
            .collect();
        mean_and_worst(&gains)
    };
    println!("--no-motion: mean gain {mean_static:.2} dB");
    assert!(
        mean > mean_static + 6.0,
        "{mean:.2} dB with the detector, {mean_static:.2} without"
    );
    // Measured: mean 23.8 dB, worst +13.1 dB with the moving-object detector (docs/math.md
    // §19); with `--no-motion` (the paper's static model) mean 10.2 dB, worst +1.2 dB,
    // where the car's edges leak into α.
    assert!(mean >= 18.0, "mean gain {mean:.2} dB");
    assert!(worst >= 8.0, "worst gain {worst:.2} dB");
}
