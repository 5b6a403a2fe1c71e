//! The tiled extraction (`--tile N`, docs/math.md §17) against the whole one, both scored
//! against the sample clips' ground truth (data/truth/, drawn with OpenCV independently of
//! rainbake): the tiled result may cost at most 0.3 dB of background, 5% of α RMSE and 0.1°
//! of direction, and its tile seams show no step above the footage's own noise.

mod common;

use common::{alpha_rmse, angle_diff, extract_with_outputs, psnr, rainbake, repo};
use ndarray::{Array2, Array3};
use rainbake::imageio::{self, DecodeLimits, Encoding};
use std::path::Path;

/// 64 px cores on the 320×240 clips: 5 × 4 tiles, seams at x = 64, 128, 192, 256 and y = 64,
/// 128, 192; the proxy is then 4 patches of 113 × 113 (two thirds of the frame).
const CORE: usize = 64;

fn truth(name: &str) -> (Array3<f32>, Vec<Array2<f32>>, f64) {
    let dir = repo().join("data/truth").join(name);
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("truth.json")).unwrap()).unwrap();
    let bg = imageio::read_rgb(
        &dir.join("background.png"),
        Encoding::Linear,
        DecodeLimits::default(),
    )
    .unwrap();
    let alpha = (1..=20)
        .map(|k| {
            imageio::read_gray(
                &dir.join(format!("alpha_{k:04}.png")),
                DecodeLimits::default(),
            )
            .unwrap()
        })
        .collect();
    (bg, alpha, json["direction_deg"].as_f64().unwrap())
}

struct Pair {
    whole: common::ExtractOutputs,
    tiled: common::ExtractOutputs,
    scratch_left: usize,
}

fn both(name: &str) -> Pair {
    let tmp = tempfile::tempdir().unwrap();
    let clip = repo().join("data").join(name);
    let (w, t, scratch) = (
        tmp.path().join("whole"),
        tmp.path().join("tiled"),
        tmp.path().join("scratch"),
    );
    std::fs::create_dir_all(&w).unwrap();
    std::fs::create_dir_all(&t).unwrap();
    let whole = extract_with_outputs(
        &clip,
        &w.join("p.rainpack"),
        &w,
        &["--tile".as_ref(), "off".as_ref()],
    );
    let core = CORE.to_string();
    let tiled = extract_with_outputs(
        &clip,
        &t.join("p.rainpack"),
        &t,
        &[
            "--tile".as_ref(),
            core.as_ref(),
            "--temp-dir".as_ref(),
            scratch.as_os_str(),
        ],
    );
    let scratch_left = std::fs::read_dir(&scratch).map(|d| d.count()).unwrap_or(0);
    Pair {
        whole,
        tiled,
        scratch_left,
    }
}

fn check_against_truth(name: &str) {
    let (bg, alpha, direction) = truth(name);
    let p = both(name);
    assert_eq!(p.scratch_left, 0, "the scratch folder was left behind");
    assert!(p.whole.report.get("tiling").is_none());
    let tiling = &p.tiled.report["tiling"];
    assert_eq!(tiling["tiles"], 20, "{tiling}");
    assert_eq!(tiling["core_px"], CORE);
    let (pw, pt) = (
        psnr(&p.whole.background, &bg),
        psnr(&p.tiled.background, &bg),
    );
    let (rw, rt) = (
        alpha_rmse(&p.whole.alpha, &alpha),
        alpha_rmse(&p.tiled.alpha, &alpha),
    );
    let dw = p.whole.report["direction_deg"].as_f64().unwrap();
    let dt = p.tiled.report["direction_deg"].as_f64().unwrap();
    println!(
        "{name}: background {pw:.2} dB whole, {pt:.2} dB tiled; α RMSE {rw:.5} whole, {rt:.5} tiled; direction {dw:.3}° whole, {dt:.3}° tiled (truth {direction})"
    );
    assert!(
        pt >= pw - 0.3,
        "{name}: tiled background {pt:.2} dB < whole {pw:.2} − 0.3"
    );
    assert!(
        rt <= rw * 1.05,
        "{name}: tiled α RMSE {rt:.5} > 1.05 × whole {rw:.5}"
    );
    // Both report the direction of their final α (the tiled one reads its frames back
    // whole), so they differ only by what tiling changes in α.
    assert!(
        angle_diff(dt, dw) <= 0.1,
        "{name}: direction {dt}° tiled, {dw}° whole"
    );
    for (how, d) in [("tiled", dt), ("whole", dw)] {
        assert!(
            angle_diff(d, direction) <= 0.1,
            "{name}: direction {d}° {how}, truth {direction}°"
        );
    }
    assert!(p.tiled.report["strokes"].as_u64().unwrap() > 0);
}

#[test]
fn tiled_heavy_rain_scores_as_the_whole_solve() {
    check_against_truth("sample-clip");
}

#[test]
fn tiled_light_rain_scores_as_the_whole_solve() {
    check_against_truth("sample-clip-light");
}

/// Mean over the seam's length of |d(i) − d(i − 1)| across line `at` of `d`, along `axis`
/// (1: a vertical seam between columns at − 1 and at; 0: a horizontal one).
fn step(d: &Array2<f64>, axis: usize, at: usize) -> f64 {
    let (h, w) = d.dim();
    if axis == 1 {
        (0..h)
            .map(|y| (d[[y, at]] - d[[y, at - 1]]).abs())
            .sum::<f64>()
            / h as f64
    } else {
        (0..w)
            .map(|x| (d[[at, x]] - d[[at - 1, x]]).abs())
            .sum::<f64>()
            / w as f64
    }
}

/// The worst step across a seam of `d` over the 95th percentile of the steps across the
/// other lines of the same orientation (columns with columns: rain falls near vertically,
/// so α's steps across columns are larger): a seam that the tiling put there stands out
/// of its lines, one that is not is among them.
fn seam_ratio(d: &Array2<f64>) -> f64 {
    let (h, w) = d.dim();
    let mut worst = 0.0f64;
    for (axis, n) in [(1usize, w), (0, h)] {
        let (mut seams, mut others) = (Vec::new(), Vec::new());
        for i in 1..n {
            let s = step(d, axis, i);
            if i % CORE == 0 {
                seams.push(s)
            } else {
                others.push(s)
            }
        }
        others.sort_by(f64::total_cmp);
        let p95 = others[others.len() * 95 / 100].max(1e-9);
        for s in seams {
            worst = worst.max(s / p95);
        }
    }
    worst
}

#[test]
fn tile_seams_show_no_step_above_the_noise() {
    let p = both("sample-clip");
    // The tiled result less the whole one: a seam would be a step of this difference
    // along the seam; the steps across every other row and column (the two solves'
    // ordinary disagreement, noise) are the yardstick.
    let (h, w, _) = p.whole.background.dim();
    let diff_bg = Array2::from_shape_fn((h, w), |(y, x)| {
        (0..3)
            .map(|c| (p.tiled.background[[y, x, c]] - p.whole.background[[y, x, c]]) as f64)
            .sum::<f64>()
            / 3.0
    });
    let bg = seam_ratio(&diff_bg);
    let alpha = p
        .tiled
        .alpha
        .iter()
        .zip(&p.whole.alpha)
        .map(|(a, b)| {
            seam_ratio(&Array2::from_shape_fn(a.dim(), |(y, x)| {
                (a[[y, x]] - b[[y, x]]) as f64
            }))
        })
        .fold(0.0f64, f64::max);
    println!(
        "worst seam step over the other lines' 95th percentile: background {bg:.2}, α {alpha:.2}"
    );
    assert!(
        bg <= 1.5,
        "a background seam steps {bg:.2} × the other lines' 95th percentile"
    );
    assert!(
        alpha <= 1.5,
        "an α seam steps {alpha:.2} × the other lines' 95th percentile"
    );
}

#[test]
fn absurd_tile_options_are_refused_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let clip = repo().join("data/sample-clip");
    let pack = tmp.path().join("p.rainpack");
    for bad in ["8", "0", "-5", "huge", "99999999999999999999"] {
        let arg = format!("--tile={bad}");
        let (code, _, err) = rainbake(&[
            "extract".as_ref(),
            clip.as_os_str(),
            "-o".as_ref(),
            pack.as_os_str(),
            arg.as_ref(),
        ]);
        assert_eq!(code, 2, "--tile {bad}: {err}");
        assert!(err.contains("tile"), "--tile {bad}: {err}");
        assert!(!pack.exists());
    }
    let (code, _, err) = rainbake(&[
        "extract".as_ref(),
        clip.as_os_str(),
        "-o".as_ref(),
        pack.as_os_str(),
        "--tile=64".as_ref(),
        "--tile-overlap=100000".as_ref(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--tile-overlap"), "{err}");
    assert!(!pack.exists());
    // A scratch folder that cannot be made (a file is in the way) is named.
    let file = tmp.path().join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let inside = file.join("scratch");
    let (code, _, err) = rainbake(&[
        "extract".as_ref(),
        clip.as_os_str(),
        "-o".as_ref(),
        pack.as_os_str(),
        "--tile".as_ref(),
        "96".as_ref(),
        "--temp-dir".as_ref(),
        inside.as_os_str(),
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("a-file"), "{err}");
    assert!(!pack.exists());
    assert_eq!(std::fs::read(&file).unwrap(), b"x");
}

/// A video is read once, frame after frame (a stream: no frame decoded twice), and tiles
/// as the folder it was made from does: a lossless FFV1 encode of the sample clip gives
/// the same α and background, bit for bit.
#[test]
fn a_video_tiles_as_the_folder_it_was_made_from() {
    let tmp = tempfile::tempdir().unwrap();
    let video = tmp.path().join("shot.mkv");
    let pattern = repo().join("data/sample-clip/frame_%04d.png");
    let out = std::process::Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-y",
            "-framerate",
            "24",
            "-start_number",
            "1",
            "-i",
        ])
        .arg(&pattern)
        .args(["-c:v", "ffv1", "-pix_fmt", "bgr0"])
        .arg(&video)
        .output()
        .expect("the ffmpeg program (scripts/test.sh installs it: apt install ffmpeg)");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let core = CORE.to_string();
    let run = |clip: &Path, name: &str| {
        let dir = tmp.path().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        extract_with_outputs(
            clip,
            &dir.join("p.rainpack"),
            &dir,
            &["--tile".as_ref(), core.as_ref()],
        )
    };
    let from_video = run(&video, "video");
    let from_folder = run(&repo().join("data/sample-clip"), "folder");
    assert_eq!(from_video.report["tiling"]["tiles"], 20);
    assert_eq!(from_video.alpha, from_folder.alpha);
    assert_eq!(from_video.background, from_folder.background);
}
