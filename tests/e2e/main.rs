//! End to end: one real `rainbake extract` of `data/sample-clip` (with
//! `--report`, `--background`, `--alpha`) and one `rainbake render --device cpu
//! --dump-particles` of the pack it wrote, shared by every test of this binary; then every
//! stage is checked against scikit-image, OpenCV, NumPy or SciPy on the same inputs
//! (`tests/e2e/ref_e2e.py`, `scripts/ref/ref_morph.py`, `scripts/ref/ref_composite.py`).
//!
//! | test | rainbake | reference | tolerance (why) |
//! |---|---|---|---|
//! | `temporal_median_matches_numpy_median` | `bake::median::temporal_median` of the decoded clip | `numpy.median(axis=0)` | exact (both take (a + b)/2 of the same two f32) |
//! | `erosion_and_dilation_match_cv2_and_skimage` | `imageops::morphology::erode`, `dilate` on a rotated α of the bake, the extractor's rectangle | `cv2.erode`/`cv2.dilate`, `skimage.morphology.erosion`/`dilation` | exact (min/max select values; no arithmetic) |
//! | `vertical_blur_matches_cv2_gaussian_blur` | `imageops::gaussian::vertical_blur` (border `strokes::BLUR_BORDER`) of the opened α | `cv2.GaussianBlur` (1, 2⌈3σ⌉+1) | 1e-5 (cv2 accumulates float32 with float32 weights: ~10 ulp at 1) |
//! | `rotation_matches_cv2_and_skimage_on_the_interior` | `imageops::rotation::rotate` of α by the clip angle | `cv2.warpAffine` and skimage `warp` (order 1) | cv2: per pixel, (range of the 2×2 source cell)/32 + 1e-5 (it snaps source coordinates to 1/32 px, 1/64 px per axis); skimage 1e-5 (double-precision bilinear) |
//! | `connected_components_match_skimage_label` | `imageops::label::label_components` of the thresholded α | `skimage.measure.label(connectivity=2)` | identical partition (a bijection between labels) |
//! | `direction_matches_a_numpy_fft_of_math_md_section_2` | the report's per-frame and clip angles | NumPy FFT of the `--alpha` mattes (docs/math.md §2) | 0.2° per frame (the reference's 0.5° grid refined on 0.001°, rainbake's Brent; both interpolate the same spectrum), 0.5° clip against truth |
//! | `background_and_alpha_beat_the_median_baseline_by_skimage_metrics` | `--background`, `--alpha` | `skimage.metrics` PSNR / SSIM against `data/truth` | background ≥ median + 6 dB and higher SSIM; α RMSE below the per-pixel baseline's; rainbake's own PSNR equals skimage's to 1e-6 dB |
//! | `environment_sh_matches_a_scipy_quadrature` | the pack's e_lm (clean plate → panorama → SH) | 4 × 4 Gauss–Legendre per texel with scipy's `sph_harm_y` | 5e-4 · e_00 (rainbake samples a texel at its centre in longitude, the reference integrates over it: for m up to ±3 they differ by ≤ (3Δλ)²/24 ≈ 2.3e-4 of each texel's weight) |
//! | `rendered_frame_matches_a_numpy_composite` | `render --device cpu --format exr` frame 0 | `scripts/ref/ref_composite.py` from the dumped particles, atlas and plate | PSNR ≥ 40 dB (the reference projects and shades in f64 on its own) |
//!
//! Nothing is skipped: a missing Python fails (tests/common/mod.rs).

#[path = "../common/mod.rs"]
mod common;

use common::{
    ExtractOutputs, extract_with_outputs, max_abs_diff_where, psnr, python, rainbake, read_npy,
    read_npy2, repo, write_npy, write_npy2,
};
use ndarray::{Array2, Array3};
use rainbake::bake::median::temporal_median;
use rainbake::bake::strokes::{self, StrokeSettings};
use rainbake::imageio::{self, DecodeLimits, Encoding};
use rainbake::imageops::gaussian;
use rainbake::imageops::label::label_components;
use rainbake::imageops::morphology::{dilate, erode};
use rainbake::imageops::rotation::{Rotation, rotate};
use rainbake::pack::Pack;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// One bake of the sample clip and one render of its pack, shared by every test here.
struct Bake {
    _dir: tempfile::TempDir,
    root: PathBuf,
    pack_dir: PathBuf,
    pack: Pack,
    report: serde_json::Value,
    frames: Vec<Array3<f32>>,
    background: Array3<f32>,
    alpha: Vec<Array2<f32>>,
    /// The rendered frame 0 (linear RGB from the EXR).
    render: Array3<f32>,
    dump: PathBuf,
}

fn bake() -> &'static Bake {
    static BAKE: OnceLock<Bake> = OnceLock::new();
    BAKE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().to_path_buf();
        let clip = repo().join("data/sample-clip");
        let pack_dir = root.join("sample.rainpack");
        let ExtractOutputs {
            report,
            background,
            alpha,
        } = extract_with_outputs(&clip, &pack_dir, &root, &["--quiet".as_ref()]);
        let frames =
            rainbake::clip::load(&clip, &Default::default(), &rainbake::progress::NoProgress)
                .unwrap()
                .frames;
        assert_eq!(alpha.len(), frames.len());
        let pack = Pack::load(&pack_dir).unwrap();

        // The render: data/scene.toml with the closed-form PRT (the NumPy reference
        // reproduces that one) over the sample clip's own frames.
        let scene_text = std::fs::read_to_string(repo().join("data/scene.toml"))
            .unwrap()
            .replace("prt = \"table\"", "prt = \"closed_form\"")
            .replace("count = 40000", "count = 8000")
            // Physical strokes at 1/60 s are faint (α ≈ D/(v·T) at most): the
            // artist's gain makes enough of them count for the comparison.
            .replace("opacity_gain = 1.0", "opacity_gain = 20.0")
            .replace(
                "frames = \"sample-clip\"",
                &format!("frames = \"{}\"", clip.display()),
            );
        assert!(
            scene_text.contains("closed_form")
                && scene_text.contains("count = 8000")
                && scene_text.contains("opacity_gain = 20.0")
        );
        let scene = root.join("scene.toml");
        std::fs::write(&scene, scene_text).unwrap();
        let out = root.join("frames");
        let dump = root.join("dump.json");
        let (code, _, err) = rainbake(&[
            "render".as_ref(),
            pack_dir.as_os_str(),
            "--scene".as_ref(),
            scene.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--frames".as_ref(),
            "0-0".as_ref(),
            "--device".as_ref(),
            "cpu".as_ref(),
            "--format".as_ref(),
            "exr".as_ref(),
            "--dump-particles".as_ref(),
            dump.as_os_str(),
            "--quiet".as_ref(),
        ]);
        assert_eq!(code, 0, "render: {err}");
        let render = imageio::read_rgb(
            &out.join("frame_00000.exr"),
            Encoding::Linear,
            DecodeLimits::default(),
        )
        .unwrap();
        Bake {
            _dir: dir,
            root,
            pack_dir,
            pack,
            report,
            frames,
            background,
            alpha,
            render,
            dump,
        }
    })
}

// ---------------------------------------------------------------------------------------
// Running the reference scripts (the .npy files they read and write: tests/common)

fn e2e_script() -> String {
    "tests/e2e/ref_e2e.py".to_string()
}

fn run_py(script: &str, args: &[&str]) -> String {
    common::run_python(script, args)
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// The matte the stroke extractor sees for frame `k`: α with its per-pixel temporal median
/// removed (StrokeSettings::remove_static), rotated so the rain is vertical.
fn rotated_alpha(b: &Bake, k: usize) -> (Array2<f32>, f64) {
    let angle = b.report["direction_deg"].as_f64().unwrap();
    let stat = strokes::remove_static_alpha(&b.alpha).unwrap();
    (rotate(&stat[k], angle), angle)
}

// ---------------------------------------------------------------------------------------

#[test]
fn temporal_median_matches_numpy_median() {
    let b = bake();
    let (h, w, _) = b.frames[0].dim();
    let k = b.frames.len();
    let input = b.root.join("frames.npy");
    write_npy(
        &input,
        &[k, h, w, 3],
        b.frames.iter().flat_map(|f| f.iter().copied()),
    );
    let out = b.root.join("median_np.npy");
    run_py(&e2e_script(), &["median", p(&input), p(&out)]);
    let theirs = read_npy(&out);
    let ours = temporal_median(&b.frames);
    assert_eq!(theirs.shape(), &[h, w, 3]);
    let worst = ours
        .iter()
        .zip(theirs.iter())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    eprintln!(
        "temporal median vs numpy.median: max |Δ| = {worst:e} over {} values",
        ours.len()
    );
    // Exact: both return the middle value, or (a + b)/2 of the same two float32 for even K.
    assert_eq!(worst, 0.0);
}

#[test]
fn erosion_and_dilation_match_cv2_and_skimage() {
    let b = bake();
    let s = StrokeSettings::default();
    let (a, _) = rotated_alpha(b, 3);
    let input = b.root.join("morph_in.npy");
    write_npy2(&input, &a);
    let [ex, ey] = s.erode_radius;
    let [dx, dy] = s.dilate_radius;
    // The extractor's opening, stage by stage, each stage fed the same input as ours.
    let eroded = erode(&a, ex, ey);
    let e_cv = b.root.join("erode_cv.npy");
    run_py(
        "scripts/ref/ref_morph.py",
        &[
            "erode",
            p(&input),
            p(&e_cv),
            &ex.to_string(),
            &ey.to_string(),
        ],
    );
    assert_eq!(eroded, read_npy2(&e_cv), "erode vs cv2.erode");
    let e_in = b.root.join("dilate_in.npy");
    write_npy2(&e_in, &eroded);
    let d_cv = b.root.join("dilate_cv.npy");
    run_py(
        "scripts/ref/ref_morph.py",
        &[
            "dilate",
            p(&e_in),
            p(&d_cv),
            &dx.to_string(),
            &dy.to_string(),
        ],
    );
    let opened = dilate(&eroded, dx, dy);
    assert_eq!(opened, read_npy2(&d_cv), "dilate vs cv2.dilate");
    // skimage with the same rectangle (its reflect padding repeats pixels already inside the
    // window, so it ignores the outside as cv2 does).
    let (e_sk, d_sk) = (b.root.join("erode_sk.npy"), b.root.join("dilate_sk.npy"));
    run_py(
        &e2e_script(),
        &[
            "morph_sk",
            p(&input),
            p(&e_sk),
            p(&d_sk),
            &ex.to_string(),
            &ey.to_string(),
        ],
    );
    assert_eq!(
        eroded,
        read_npy2(&e_sk),
        "erode vs skimage.morphology.erosion"
    );
    assert_eq!(
        dilate(&a, ex, ey),
        read_npy2(&d_sk),
        "dilate vs skimage.morphology.dilation"
    );
    let changed = eroded.iter().zip(a.iter()).filter(|(x, y)| x != y).count();
    eprintln!(
        "erosion changed {changed} of {} pixels; cv2 and skimage agree exactly",
        a.len()
    );
    assert!(
        changed > 1000,
        "the erosion must do something for the comparison to mean anything"
    );
}

#[test]
fn vertical_blur_matches_cv2_gaussian_blur() {
    let b = bake();
    let s = StrokeSettings::default();
    let (a, _) = rotated_alpha(b, 5);
    let [ex, ey] = s.erode_radius;
    let [dx, dy] = s.dilate_radius;
    let opened = dilate(&erode(&a, ex, ey), dx, dy);
    let input = b.root.join("blur_in.npy");
    write_npy2(&input, &opened);
    let out = b.root.join("blur_cv.npy");
    let r = gaussian::radius(s.blur_sigma);
    run_py(
        "scripts/ref/ref_morph.py",
        &[
            "vblur",
            p(&input),
            p(&out),
            &s.blur_sigma.to_string(),
            &r.to_string(),
        ],
    );
    let ours = gaussian::vertical_blur(&opened, s.blur_sigma, strokes::BLUR_BORDER);
    let (worst, _) = max_abs_diff_where(&ours, &read_npy2(&out), |_, _| true);
    eprintln!(
        "vertical blur (σ = {}) vs cv2.GaussianBlur: max |Δ| = {worst:e}",
        s.blur_sigma
    );
    // cv2 accumulates float32 with float32 weights: ~10 ulp of 1.
    assert!(worst <= 1e-5, "{worst}");
}

#[test]
fn rotation_matches_cv2_and_skimage_on_the_interior() {
    let b = bake();
    let stat = strokes::remove_static_alpha(&b.alpha).unwrap();
    let a = &stat[7];
    let (h, w) = a.dim();
    let angle = b.report["direction_deg"].as_f64().unwrap();
    let ours = rotate(a, angle);
    let rot = Rotation::new(h, w, angle);
    let (oh, ow) = rot.rotated_dim;
    let input = b.root.join("rot_in.npy");
    write_npy2(&input, a);
    let args = [angle.to_string(), ow.to_string(), oh.to_string()];
    // The spread (max − min) of the 2×2 source cell each output pixel interpolates in.
    let cell_range = |y: usize, x: usize| -> f32 {
        let (sx, sy) = rot.to_original(x as f64, y as f64);
        let (x0, y0) = (sx.floor() as i64, sy.floor() as i64);
        let mut lo = f32::INFINITY;
        let mut hi = f32::NEG_INFINITY;
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let (xx, yy) = (x0 + dx, y0 + dy);
            let v = if xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h {
                a[[yy as usize, xx as usize]]
            } else {
                0.0
            };
            lo = lo.min(v);
            hi = hi.max(v);
        }
        hi - lo
    };
    for op in ["rotate_cv", "rotate_sk"] {
        let out = b.root.join(format!("{op}.npy"));
        run_py(
            "scripts/ref/ref_morph.py",
            &[op, p(&input), p(&out), &args[0], &args[1], &args[2]],
        );
        let theirs = read_npy2(&out);
        // Interior: 3 px clear of the rotated frame's edge, where neither side's border
        // handling plays a part.
        let inside = |y: usize, x: usize| rot.is_inside(x as f64, y as f64, 3.0);
        let (worst, n) = max_abs_diff_where(&ours, &theirs, inside);
        let mut excess = f32::NEG_INFINITY;
        for ((y, x), v) in ours.indexed_iter() {
            if !inside(y, x) {
                continue;
            }
            // cv2 snaps source coordinates to 1/32 px (INTER_BITS = 5), moving each axis
            // by up to 1/64 px: the bilinear value moves by at most range/64 per axis.
            // skimage interpolates in double precision: f32 rounding only.
            let tol = if op == "rotate_cv" {
                cell_range(y, x) / 32.0 + 1e-5
            } else {
                1e-5
            };
            excess = excess.max((v - theirs[[y, x]]).abs() - tol);
        }
        eprintln!(
            "rotate {angle:.2}° vs {op}: max |Δ| = {worst:e} over {n} interior pixels; worst excess over its bound {excess:e}"
        );
        assert!(n > 50_000, "{op}: only {n} interior pixels");
        assert!(excess <= 0.0, "{op}: exceeds its bound by {excess}");
    }
}

#[test]
fn connected_components_match_skimage_label() {
    let b = bake();
    let s = StrokeSettings::default();
    let (a, _) = rotated_alpha(b, 9);
    let [ex, ey] = s.erode_radius;
    let [dx, dy] = s.dilate_radius;
    let smooth = gaussian::vertical_blur(
        &dilate(&erode(&a, ex, ey), dx, dy),
        s.blur_sigma,
        strokes::BLUR_BORDER,
    );
    let mask = smooth.mapv(|v| v > s.threshold);
    let (ours, n) = label_components(&mask);
    let input = b.root.join("label_in.npy");
    write_npy2(&input, &mask.mapv(|m| if m { 1.0 } else { 0.0 }));
    let out = b.root.join("label_sk.npy");
    run_py("scripts/ref/ref_morph.py", &["label", p(&input), p(&out)]);
    let theirs = read_npy2(&out).mapv(|v| v as u32);
    let m = theirs.iter().copied().max().unwrap_or(0);
    assert_eq!(n, m, "component count: ours {n}, skimage {m}");
    assert!(
        n > 20,
        "only {n} components: the comparison needs real rain"
    );
    // The same partition: label i ↔ label j one to one, and background to background.
    let mut fwd = vec![u32::MAX; n as usize + 1];
    let mut back = vec![u32::MAX; n as usize + 1];
    for (o, t) in ours.iter().zip(theirs.iter()) {
        let (o, t) = (*o as usize, *t as usize);
        assert!(fwd[o] == u32::MAX || fwd[o] == t as u32, "label {o} splits");
        assert!(
            back[t] == u32::MAX || back[t] == o as u32,
            "skimage label {t} splits"
        );
        fwd[o] = t as u32;
        back[t] = o as u32;
    }
    assert_eq!(fwd[0], 0);
    eprintln!("connected components: {n}, the same partition as skimage.measure.label");
}

#[test]
fn direction_matches_a_numpy_fft_of_math_md_section_2() {
    let b = bake();
    let (h, w) = b.alpha[0].dim();
    let input = b.root.join("alpha_stack.npy");
    write_npy(
        &input,
        &[b.alpha.len(), h, w],
        b.alpha.iter().flat_map(|a| a.iter().copied()),
    );
    let out: serde_json::Value =
        serde_json::from_str(run_py(&e2e_script(), &["direction", p(&input)]).trim()).unwrap();
    let theirs: Vec<f64> = out["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let ours: Vec<f64> = b.report["directions_deg"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(ours.len(), theirs.len());
    let line = |a: f64, b: f64| {
        let d = (a - b).rem_euclid(180.0);
        d.min(180.0 - d)
    };
    let worst = ours
        .iter()
        .zip(&theirs)
        .map(|(a, b)| line(*a, *b))
        .fold(0.0f64, f64::max);
    let truth: serde_json::Value = serde_json::from_slice(
        &std::fs::read(repo().join("data/truth/sample-clip/truth.json")).unwrap(),
    )
    .unwrap();
    let true_deg = truth["direction_deg"].as_f64().unwrap();
    let clip = b.report["direction_deg"].as_f64().unwrap();
    let np_clip = out["clip"].as_f64().unwrap();
    eprintln!(
        "direction: per frame max |ours − numpy| = {worst:.3}°; clip ours {clip:.3}°, numpy {np_clip:.3}°, truth {true_deg}°"
    );
    assert!(worst <= 0.2, "{ours:?} vs {theirs:?}");
    assert!(
        line(clip, true_deg) <= 0.5,
        "clip {clip}° vs truth {true_deg}°"
    );
    assert!(
        line(np_clip, true_deg) <= 0.5,
        "numpy clip {np_clip}° vs truth {true_deg}°"
    );
}

#[test]
fn background_and_alpha_beat_the_median_baseline_by_skimage_metrics() {
    let b = bake();
    let (h, w, _) = b.background.dim();
    let k = b.alpha.len();
    let bg = b.root.join("m_bg.npy");
    write_npy(&bg, &[h, w, 3], b.background.iter().copied());
    let median = temporal_median(&b.frames);
    let med = b.root.join("m_median.npy");
    write_npy(&med, &[h, w, 3], median.iter().copied());
    let al = b.root.join("m_alpha.npy");
    write_npy(
        &al,
        &[k, h, w],
        b.alpha.iter().flat_map(|a| a.iter().copied()),
    );
    let fr = b.root.join("m_frames.npy");
    write_npy(
        &fr,
        &[k, h, w, 3],
        b.frames.iter().flat_map(|f| f.iter().copied()),
    );
    let truth = repo().join("data/truth/sample-clip");
    let m: serde_json::Value = serde_json::from_str(
        run_py(
            &e2e_script(),
            &["metrics", p(&truth), p(&bg), p(&med), p(&al), p(&fr)],
        )
        .trim(),
    )
    .unwrap();
    let f = |k: &str| m[k].as_f64().unwrap_or_else(|| panic!("{k}: {m}"));
    eprintln!(
        "background: PSNR {:.2} dB, SSIM {:.4} (temporal median {:.2} dB, {:.4}); α: RMSE {:.4}, SSIM {:.4} (per-pixel from the median {:.4}, {:.4})",
        f("bg_psnr"),
        f("bg_ssim"),
        f("median_psnr"),
        f("median_ssim"),
        f("alpha_rmse"),
        f("alpha_ssim"),
        f("median_alpha_rmse"),
        f("median_alpha_ssim")
    );
    // The heavy-rain target: at least 6 dB above the median, against the truth.
    assert!(f("bg_psnr") >= f("median_psnr") + 6.0, "{m}");
    assert!(f("bg_ssim") > f("median_ssim"), "{m}");
    // α better than α computed per pixel from the median background.
    assert!(f("alpha_rmse") < f("median_alpha_rmse"), "{m}");
    assert!(f("alpha_ssim") > f("median_alpha_ssim"), "{m}");
    // The truth as this crate decodes it gives the same PSNR as skimage's (both in f64 of
    // the same 16-bit values; rainbake decodes in f32, the script in f64: 1e-3 dB).
    let tb = imageio::read_rgb(
        &truth.join("background.png"),
        Encoding::Linear,
        DecodeLimits::default(),
    )
    .unwrap();
    let ours = psnr(&b.background, &tb);
    assert!(
        (ours - f("bg_psnr")).abs() < 1e-3,
        "ours {ours}, skimage {}",
        f("bg_psnr")
    );
}

#[test]
fn environment_sh_matches_a_scipy_quadrature() {
    let b = bake();
    let settings: rainbake::bake::ExtractSettings =
        serde_json::from_value(b.pack.manifest.settings.clone()).unwrap();
    // The panorama the bake lit the rain with: the clean plate on the sphere (docs/math.md §5).
    let pano =
        rainbake::light::envmap::from_plate(&b.background, settings.hfov_deg, &settings.plate_env);
    let bands = b.pack.light.optics.bands;
    let env = &b.pack.light.env_sh;
    // It is the bake's panorama: projecting it again gives the pack's coefficients.
    let again = rainbake::light::envmap::project_equirect(&pano, bands);
    for (x, y) in again.iter().flatten().zip(env.iter().flatten()) {
        assert!((x - y).abs() <= 1e-6 * env[0][1].abs(), "{x} vs {y}");
    }
    let (ph, pw, _) = pano.dim();
    let input = b.root.join("pano.npy");
    write_npy(&input, &[ph, pw, 3], pano.iter().copied());
    let out: serde_json::Value =
        serde_json::from_str(run_py(&e2e_script(), &["sh", p(&input), &bands.to_string()]).trim())
            .unwrap();
    let theirs: Vec<[f64; 3]> = out["coefficients"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let c = c.as_array().unwrap();
            [
                c[0].as_f64().unwrap(),
                c[1].as_f64().unwrap(),
                c[2].as_f64().unwrap(),
            ]
        })
        .collect();
    assert_eq!(theirs.len(), env.len());
    let scale = theirs[0].iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut worst = 0.0f64;
    for (o, t) in env.iter().zip(&theirs) {
        for j in 0..3 {
            worst = worst.max((o[j] as f64 - t[j]).abs());
        }
    }
    eprintln!(
        "environment SH ({} coefficients, {pw}×{ph} panorama): max |ours − scipy| = {worst:.2e} = {:.2e} · e_00",
        env.len(),
        worst / scale
    );
    assert!(worst <= 5e-4 * scale, "{env:?} vs {theirs:?}");
}

#[test]
fn rendered_frame_matches_a_numpy_composite() {
    let b = bake();
    let out = b.root.join("ref_frame.f32");
    let plate = repo().join("data/sample-clip/frame_0001.png");
    let atlas = b.pack_dir.join("atlas.png");
    let info: serde_json::Value = serde_json::from_str(
        run_py(
            "scripts/ref/ref_composite.py",
            &[p(&b.dump), p(&atlas), p(&plate), p(&out)],
        )
        .trim(),
    )
    .unwrap();
    let (h, w, _) = b.render.dim();
    let bytes = std::fs::read(&out).unwrap();
    let vals: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    assert_eq!(vals.len(), h * w * 4);
    let rgb = Array3::from_shape_fn((h, w, 3), |(y, x, c)| vals[(y * w + x) * 4 + c]);
    let rain = vals.chunks_exact(4).filter(|v| v[3] > 0.05).count();
    let plate_img = imageio::read_rgb(&plate, Encoding::Linear, DecodeLimits::default()).unwrap();
    let changed = psnr(&b.render, &plate_img);
    let db = psnr(&b.render, &rgb);
    eprintln!(
        "render (CPU, {} quads in the reference, {rain} rain pixels) vs NumPy composite: PSNR {db:.1} dB (vs the bare plate: {changed:.1} dB)",
        info["quads"]
    );
    assert!(rain > 1000, "only {rain} pixels of rain");
    // Physical strokes change the plate little (α C' against (1 − α)B with c = 0.7), so
    // the match must beat the bare plate by far, not only pass 40 dB.
    assert!(
        changed < 50.0,
        "the rain must change the plate for the comparison to mean anything"
    );
    assert!(db >= 40.0 && db >= changed + 30.0, "{db:.1} dB");
}

#[test]
fn python_is_the_pinned_one() {
    // The references are only as good as the versions pinned in scripts/ci/requirements.txt.
    let out = Command::new(python())
        .args([
            "-c",
            "import numpy, scipy, skimage, cv2; print(numpy.__version__, scipy.__version__, skimage.__version__, cv2.__version__)",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = String::from_utf8_lossy(&out.stdout);
    let req = std::fs::read_to_string(repo().join("scripts/ci/requirements.txt")).unwrap();
    let pinned = |name: &str| {
        req.lines()
            .find_map(|l| l.strip_prefix(&format!("{name}==")))
            .map(|s| s.split_whitespace().next().unwrap().to_string())
    };
    for (name, got) in ["numpy", "scipy", "scikit-image"]
        .iter()
        .zip(v.split_whitespace())
    {
        if let Some(want) = pinned(name) {
            assert_eq!(got, want, "{name}: {got} installed, {want} pinned");
        }
    }
}
