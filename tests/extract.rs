//! `rainbake extract` end to end on the shipped sample clips, scored against their ground
//! truth (data/truth/, drawn with OpenCV independently of rainbake), and the hard cases a
//! user can feed the command.

mod common;

use common::{ExtractOutputs, alpha_rmse, angle_diff, extract_with_outputs, psnr, rainbake, repo};
use ndarray::{Array2, Array3};
use rainbake::imageio::{self, DecodeLimits, Encoding};
use std::ffi::OsStr;
use std::path::Path;

fn extract(clip: &Path, out: &Path) -> ExtractOutputs {
    let pack = out.join("p.rainpack");
    let run = extract_with_outputs(clip, &pack, out, &[]);
    // The pack it wrote loads and validates.
    rainbake::pack::Pack::load(&pack).unwrap();
    run
}

struct Truth {
    frames: Vec<Array3<f32>>,
    background: Array3<f32>,
    alpha: Vec<Array2<f32>>,
    color: [f32; 3],
    direction_deg: f64,
}

fn truth(name: &str) -> Truth {
    let clip = rainbake::clip::load(
        &repo().join("data").join(name),
        &Default::default(),
        &rainbake::progress::NoProgress,
    )
    .unwrap();
    let dir = repo().join("data/truth").join(name);
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("truth.json")).unwrap()).unwrap();
    let c = json["rain_color"].as_array().unwrap();
    let alpha = (1..=clip.len())
        .map(|k| {
            imageio::read_gray(
                &dir.join(format!("alpha_{k:04}.png")),
                DecodeLimits::default(),
            )
            .unwrap()
        })
        .collect();
    Truth {
        background: imageio::read_rgb(
            &dir.join("background.png"),
            Encoding::Linear,
            DecodeLimits::default(),
        )
        .unwrap(),
        frames: clip.frames,
        alpha,
        color: [
            c[0].as_f64().unwrap() as f32,
            c[1].as_f64().unwrap() as f32,
            c[2].as_f64().unwrap() as f32,
        ],
        direction_deg: json["direction_deg"].as_f64().unwrap(),
    }
}

/// numpy-style median per pixel and channel (mean of the middle two for even K), written
/// here independently of bake::median.
fn median(frames: &[Array3<f32>]) -> Array3<f32> {
    let (h, w, c) = frames[0].dim();
    Array3::from_shape_fn((h, w, c), |(y, x, j)| {
        let mut v: Vec<f32> = frames.iter().map(|f| f[[y, x, j]]).collect();
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let n = v.len();
        if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        }
    })
}

/// α per pixel from a known background and colour, the closed form with no smoothness
/// (docs/math.md §1, μ = 0), clamped: the baseline the solver must beat.
fn pointwise_alpha(frame: &Array3<f32>, s: &Array3<f32>, c: [f32; 3]) -> Array2<f32> {
    let (h, w, _) = frame.dim();
    Array2::from_shape_fn((h, w), |(y, x)| {
        let (mut a, mut b) = (0.0f64, 0.0f64);
        for j in 0..3 {
            let d = (c[j] - s[[y, x, j]]) as f64;
            a += d * d;
            b += d * (frame[[y, x, j]] - s[[y, x, j]]) as f64;
        }
        if a > 1e-12 {
            (b / a).clamp(0.0, 1.0) as f32
        } else {
            0.0
        }
    })
}

fn score(name: &str) -> (Truth, ExtractOutputs, f64, f64, f64, f64) {
    let t = truth(name);
    let tmp = tempfile::tempdir().unwrap();
    let run = extract(&repo().join("data").join(name), tmp.path());
    let med = median(&t.frames);
    let psnr_ours = psnr(&run.background, &t.background);
    let psnr_median = psnr(&med, &t.background);
    let rmse_ours = alpha_rmse(&run.alpha, &t.alpha);
    let pointwise: Vec<_> = t
        .frames
        .iter()
        .map(|f| pointwise_alpha(f, &med, t.color))
        .collect();
    let rmse_pointwise = alpha_rmse(&pointwise, &t.alpha);
    println!(
        "{name}: background PSNR {psnr_ours:.2} dB (median {psnr_median:.2} dB); α RMSE {rmse_ours:.4} (per-pixel from median {rmse_pointwise:.4}); direction {:.3}° (truth {})",
        run.report["direction_deg"], t.direction_deg
    );
    (t, run, psnr_ours, psnr_median, rmse_ours, rmse_pointwise)
}

#[test]
fn heavy_rain_beats_the_temporal_median_by_six_db() {
    let (t, run, ours, median, rmse, rmse_pointwise) = score("sample-clip");
    assert!(
        ours >= median + 6.0,
        "background {ours:.2} dB vs median {median:.2} dB"
    );
    assert!(
        rmse < rmse_pointwise,
        "α RMSE {rmse} vs per-pixel {rmse_pointwise}"
    );
    let d = run.report["direction_deg"].as_f64().unwrap();
    assert!(
        angle_diff(d, t.direction_deg) <= 0.5,
        "direction {d} vs {}",
        t.direction_deg
    );
    // The report has what the issue names, one energy entry per step.
    let r = &run.report;
    for key in [
        "frames",
        "width",
        "height",
        "directions_deg",
        "direction_confidence",
        "rain_color",
        "iterations",
        "strokes",
        "timings_s",
    ] {
        assert!(!r[key].is_null(), "report lacks {key}");
    }
    assert_eq!(r["frames"], 20);
    assert_eq!(r["directions_deg"].as_array().unwrap().len(), 20);
    let energy = r["energy"].as_array().unwrap();
    assert!(
        energy.len() >= 5
            && energy
                .iter()
                .all(|e| e["total"].is_f64() && e["data"].is_f64())
    );
    // The solver's rain colour against the colour the rain was drawn with. Only the rain's
    // contribution α·(C − S) is observable, and the sparsity prior's shrinkage would leave α
    // and C trading scale along a shallow valley; under the prior the C-step is held after
    // the first iterations and C re-estimated without it (docs/math.md §9), so both the hue
    // and the magnitude are held to 3% (with the C-step in every iteration, 8 iterations
    // left the magnitude 7% too bright).
    let c: Vec<f64> = (0..3)
        .map(|j| r["rain_color"][j].as_f64().unwrap())
        .collect();
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let truth: Vec<f64> = t.color.iter().map(|&x| x as f64).collect();
    let (nc, nt) = (norm(&c), norm(&truth));
    for j in 0..3 {
        assert!(
            (c[j] / nc - truth[j] / nt).abs() < 0.03,
            "rain hue {c:?} vs {truth:?}"
        );
    }
    assert!(
        (nc / nt - 1.0).abs() < 0.03,
        "rain colour {c:?} vs {truth:?}"
    );
    assert!(r["strokes"].as_u64().unwrap() > 0);
}

#[test]
fn light_rain_is_no_worse_than_the_median() {
    let (t, run, ours, median, rmse, rmse_pointwise) = score("sample-clip-light");
    assert!(
        ours >= median - 1.0 || ours >= 45.0,
        "background {ours:.2} dB vs median {median:.2} dB"
    );
    // α closer to the truth than α computed per pixel from the median background
    // (the baseline uses the true rain colour, which favours it).
    assert!(
        rmse < rmse_pointwise,
        "α RMSE {rmse} vs per-pixel {rmse_pointwise}"
    );
    let d = run.report["direction_deg"].as_f64().unwrap();
    assert!(
        angle_diff(d, t.direction_deg) <= 0.5,
        "direction {d} vs {}",
        t.direction_deg
    );
}

/// `rainbake extract clip -o pack` and then `extra`: (exit code, stdout, stderr).
fn extract_cli(clip: &Path, pack: &Path, extra: &[&OsStr]) -> (i32, String, String) {
    let mut args: Vec<&OsStr> = vec![
        "extract".as_ref(),
        clip.as_os_str(),
        "-o".as_ref(),
        pack.as_os_str(),
    ];
    args.extend_from_slice(extra);
    rainbake(&args)
}

fn write_clip(dir: &Path, frames: &[Array3<f32>]) {
    std::fs::create_dir_all(dir).unwrap();
    for (k, f) in frames.iter().enumerate() {
        imageio::write_png_srgb16(&dir.join(format!("f{:03}.png", k + 1)), f).unwrap();
    }
}

#[test]
fn a_clip_without_rain_gives_no_strokes_and_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let frames: Vec<_> = (0..5)
        .map(|_| {
            Array3::from_shape_fn((48, 64, 3), |(y, x, c)| {
                0.2 + 0.5 * (x as f32 / 64.0) + 0.1 * (y as f32 / 48.0) + 0.05 * c as f32
            })
        })
        .collect();
    let clip = tmp.path().join("dry");
    write_clip(&clip, &frames);
    let pack = tmp.path().join("dry.rainpack");
    let (code, out, err) = extract_cli(&clip, &pack, &[]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("0 strokes") && out.contains("no rain"),
        "{out}"
    );
    // Quiet: no summary, and the note still reaches standard error.
    let (code, out, err) = extract_cli(&clip, &pack, &["-q".as_ref()]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(out, "", "-q printed to standard output");
    assert!(err.contains("no rain"), "{err}");
    let p = rainbake::pack::Pack::load(&pack).unwrap();
    assert!(p.manifest.strokes.is_empty());
    assert!(p.manifest.rain.direction_confidence < 0.2);
    assert_eq!(p.manifest.rain.direction_deg, 0.0);
}

#[test]
fn three_frames_exit_2_and_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let frames: Vec<_> = (0..3)
        .map(|_| Array3::from_elem((16, 16, 3), 0.5f32))
        .collect();
    let clip = tmp.path().join("short");
    write_clip(&clip, &frames);
    let pack = tmp.path().join("short.rainpack");
    let (code, _, err) = extract_cli(&clip, &pack, &[]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("more than three frames") && err.contains("short"),
        "{err}"
    );
    assert!(!pack.exists());
}

#[test]
fn a_failed_extract_leaves_an_existing_pack_untouched() {
    let tmp = tempfile::tempdir().unwrap();
    let pack = tmp.path().join("keep.rainpack");
    std::fs::create_dir_all(&pack).unwrap();
    // Identified as a pack by its manifest's format, so only the bad frame stops the run.
    let precious = br#"{"format": "rainbake-pack", "note": "precious"}"#;
    std::fs::write(pack.join("manifest.json"), precious).unwrap();
    let clip = tmp.path().join("bad");
    write_clip(
        &clip,
        &(0..4)
            .map(|_| Array3::from_elem((16, 16, 3), 0.5f32))
            .collect::<Vec<_>>(),
    );
    std::fs::write(clip.join("f002.png"), b"\x89PNG\r\n\x1a\nbroken").unwrap();
    let (code, _, err) = extract_cli(&clip, &pack, &[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("f002.png"), "{err}");
    assert_eq!(std::fs::read(pack.join("manifest.json")).unwrap(), precious);
}

#[test]
fn panned_frames_and_saturated_frames_still_give_a_result() {
    // A camera that pans 2 px per frame breaks the static-camera model: the extraction must
    // still finish with finite outputs (the report tells the story), not crash.
    let tmp = tempfile::tempdir().unwrap();
    let base = Array3::from_shape_fn((40, 60, 3), |(y, x, c)| {
        (0.5 + 0.4 * ((x as f32 * 0.3).sin() * (y as f32 * 0.2).cos())) * (0.8 + 0.1 * c as f32)
    });
    let mut frames: Vec<_> = (0..6)
        .map(|k| Array3::from_shape_fn((40, 40, 3), |(y, x, c)| base[[y, x + 2 * k, c]]))
        .collect();
    frames.push(Array3::from_elem((40, 40, 3), 1.0));
    frames.push(Array3::from_elem((40, 40, 3), 0.0));
    let clip = tmp.path().join("pan");
    write_clip(&clip, &frames);
    let report = tmp.path().join("r.json");
    let pack = tmp.path().join("pan.rainpack");
    let (code, _, err) = extract_cli(
        &clip,
        &pack,
        &["--report".as_ref(), report.as_os_str(), "-q".as_ref()],
    );
    assert_eq!(code, 0, "{err}");
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert!(
        r["energy"]
            .as_array()
            .unwrap()
            .iter()
            .all(|e| e["total"].as_f64().is_some_and(f64::is_finite))
    );
    rainbake::pack::Pack::load(&pack).unwrap();
}

#[test]
fn a_panning_camera_is_measured_reported_and_aligned() {
    // Six crops of a photograph 2 px apart: the content moves by −2 px per frame.
    let tmp = tempfile::tempdir().unwrap();
    let photo = rainbake::imageio::read_rgb(
        &repo().join("data/truth/sample-clip/background.png"),
        rainbake::imageio::Encoding::Linear,
        rainbake::imageio::DecodeLimits::default(),
    )
    .unwrap();
    let frames: Vec<_> = (0..6)
        .map(|k| {
            Array3::from_shape_fn((96, 128, 3), |(y, x, c)| photo[[60 + y, 40 + x + 2 * k, c]])
        })
        .collect();
    let clip = tmp.path().join("pan");
    write_clip(&clip, &frames);
    let report = tmp.path().join("r.json");
    let pack = tmp.path().join("pan.rainpack");
    let (code, _, err) = extract_cli(&clip, &pack, &["--report".as_ref(), report.as_os_str()]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("the camera moves"), "{err}");
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(r["aligned"], true);
    let reference = r["reference_frame"].as_u64().unwrap() as f64;
    for (k, s) in r["camera_shift_px"].as_array().unwrap().iter().enumerate() {
        let dx = s["px"][0].as_f64().unwrap();
        let dy = s["px"][1].as_f64().unwrap();
        // The frames go through 16-bit sRGB PNGs; 0.15 px is the estimator's precision on
        // 96×128 frames (tests/align.rs measures it to 0.04 px on binned photographs).
        assert!(
            (dx + 2.0 * (k as f64 - reference)).abs() < 0.15 && dy.abs() < 0.15,
            "frame {k}: shift ({dx}, {dy})"
        );
    }
}
