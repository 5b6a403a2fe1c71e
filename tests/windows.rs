//! `extract --window N`: a long shot solved as windows, each its own static-background
//! problem, the strokes pooled into one pack. The clip here is a cut: frames 1–10 of the
//! heavy sample clip, then frames 11–20 of the light one, two scenes with different
//! backgrounds (data/truth/), which no single static background explains.

mod common;

use common::{alpha_rmse, extract_with_outputs, psnr, rainbake, repo};
use ndarray::Array2;
use rainbake::imageio::{self, DecodeLimits, Encoding};
use std::path::Path;

fn make_cut(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    for k in 1..=20 {
        let from = if k <= 10 {
            "sample-clip"
        } else {
            "sample-clip-light"
        };
        std::fs::copy(
            repo().join(format!("data/{from}/frame_{k:04}.png")),
            dir.join(format!("frame_{k:04}.png")),
        )
        .unwrap();
    }
}

fn truth_alpha() -> Vec<Array2<f32>> {
    (1..=20)
        .map(|k| {
            let from = if k <= 10 {
                "sample-clip"
            } else {
                "sample-clip-light"
            };
            imageio::read_gray(
                &repo().join(format!("data/truth/{from}/alpha_{k:04}.png")),
                DecodeLimits::default(),
            )
            .unwrap()
        })
        .collect()
}

#[test]
fn a_cut_is_solved_window_by_window_and_pooled_into_one_pack() {
    let tmp = tempfile::tempdir().unwrap();
    let clip = tmp.path().join("cut");
    make_cut(&clip);
    let run = |name: &str, extra: &[&str]| {
        let dir = tmp.path().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let extra: Vec<&std::ffi::OsStr> = extra.iter().map(|s| s.as_ref()).collect();
        let out = extract_with_outputs(&clip, &dir.join("p.rainpack"), &dir, &extra);
        (out, dir.join("p.rainpack"))
    };
    let (windowed, pack) = run("windowed", &["--window", "10"]);
    let (whole, _) = run("whole", &[]);
    let (first, _) = run("first", &["--frames", "1-10"]);
    let (second, _) = run("second", &["--frames", "11-20"]);

    // Each window is exactly the extraction of its frames alone.
    assert_eq!(windowed.alpha.len(), 20);
    assert_eq!(&windowed.alpha[..10], &first.alpha[..]);
    assert_eq!(&windowed.alpha[10..], &second.alpha[..]);
    // The light comes from the middle window (the second of two): its clean plate.
    assert_eq!(windowed.background, second.background);
    let light_truth = imageio::read_rgb(
        &repo().join("data/truth/sample-clip-light/background.png"),
        Encoding::Linear,
        DecodeLimits::default(),
    )
    .unwrap();
    assert!(psnr(&windowed.background, &light_truth) > 40.0);

    // One static background cannot explain the cut; two windows can.
    let truth = truth_alpha();
    let (rw, rs) = (
        alpha_rmse(&windowed.alpha, &truth),
        alpha_rmse(&whole.alpha, &truth),
    );
    println!("α RMSE against the truth: windows {rw:.4}, one problem {rs:.4}");
    assert!(rw < 0.5 * rs, "windows {rw:.4} vs one problem {rs:.4}");

    // The report: a section per window; strokes kept from both.
    let w = windowed.report["windows"].as_array().unwrap();
    assert_eq!(w.len(), 2);
    assert_eq!(w[0]["first_frame"], 0);
    assert_eq!(w[1]["first_frame"], 10);
    assert_eq!(w[1]["frames"], 10);
    for win in w {
        assert!(win["strokes_kept"].as_u64().unwrap() > 0, "{win}");
        assert!(win["strokes_kept"].as_u64() <= win["strokes_found"].as_u64());
    }
    let kept: u64 = w.iter().map(|x| x["strokes_kept"].as_u64().unwrap()).sum();
    assert_eq!(kept, windowed.report["strokes"].as_u64().unwrap());
    // The pack's strokes name frames of both halves, counted in the whole clip.
    let p = rainbake::pack::Pack::load(&pack).unwrap();
    assert_eq!(p.manifest.source.frames.len(), 20);
    assert!(p.manifest.strokes.iter().any(|s| s.source_frame < 10));
    assert!(p.manifest.strokes.iter().any(|s| s.source_frame >= 10));
    let scores: Vec<f32> = p.manifest.strokes.iter().map(|s| s.score).collect();
    assert!(
        scores.windows(2).all(|s| s[0] >= s[1]),
        "strokes best first"
    );
}

#[test]
fn windows_that_cannot_be_solved_are_refused() {
    let clip = repo().join("data/sample-clip");
    for (arg, says) in [
        ("--window=2", "at least 4"),
        ("--window=hann", "--zonal-window"),
        ("--window=x", "not a number"),
    ] {
        let (code, _, err) = rainbake(&["extract".as_ref(), clip.as_os_str(), arg.as_ref()]);
        assert_eq!(code, 2, "{arg}: {err}");
        assert!(err.contains(says), "{arg}: {err}");
    }
}
