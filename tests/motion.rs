//! Moving objects are not rain (docs/math.md §19): scenes made here from the light sample
//! clip's truth (its true background, its true α and rain colour, drawn by scripts/data/
//! make_sample_data.py with OpenCV, independently of rainbake), with objects that move
//! drawn into the background of each frame, and the rain drawn over it all by §1's model,
//! I_k = (1 − α_k) S_k + α_k C (linear EXR). The truth of what moves is where the object
//! was drawn. Scored: α's RMSE on the object's pixels against the static pixels' (with
//! the detector, and without it as the baseline), the masks against the drawn objects,
//! the strokes' sources, and E never rising within the solve.

mod common;

use common::{rainbake, repo};
use ndarray::{Array2, Array3};
use rainbake::imageio::{self, DecodeLimits, Encoding};
use std::ffi::OsStr;
use std::path::{Path, PathBuf};

/// The light clip's true background, α per frame, and rain colour.
fn truth() -> (Array3<f32>, Vec<Array2<f32>>, [f32; 3]) {
    let dir = repo().join("data/truth/sample-clip-light");
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("truth.json")).unwrap()).unwrap();
    let c: Vec<f32> = json["rain_color"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect();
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
    (bg, alpha, [c[0], c[1], c[2]])
}

/// A clip in `dir` of `frames` frames: the true background with `paint(k, y, x)` (Some =
/// that colour) drawn over it in frame k, then the true rain. Returns each frame's moving
/// pixels (where `paint` drew).
fn scene(
    dir: &Path,
    frames: usize,
    paint: impl Fn(usize, usize, usize) -> Option<[f32; 3]>,
) -> Vec<Array2<bool>> {
    std::fs::create_dir_all(dir).unwrap();
    let (frames, moving) = scene_frames(frames, paint);
    for (k, frame) in frames.iter().enumerate() {
        imageio::write_rgb_auto(&dir.join(format!("frame_{:04}.exr", k + 1)), frame).unwrap();
    }
    moving
}

/// [`scene`]'s frames in memory, and each frame's moving pixels.
fn scene_frames(
    frames: usize,
    paint: impl Fn(usize, usize, usize) -> Option<[f32; 3]>,
) -> (Vec<Array3<f32>>, Vec<Array2<bool>>) {
    let (bg, alpha, c) = truth();
    let (h, w, _) = bg.dim();
    let mut out = Vec::new();
    let mut moving = Vec::new();
    for k in 0..frames {
        let a = &alpha[k % alpha.len()];
        let mut m = Array2::from_elem((h, w), false);
        let frame = Array3::from_shape_fn((h, w, 3), |(y, x, j)| {
            let s = match paint(k, y, x) {
                Some(p) => p[j],
                None => bg[[y, x, j]],
            };
            (1.0 - a[[y, x]]) * s + a[[y, x]] * c[j]
        });
        for y in 0..h {
            for x in 0..w {
                m[[y, x]] = paint(k, y, x).is_some();
            }
        }
        out.push(frame);
        moving.push(m);
    }
    (out, moving)
}

struct Run {
    alpha: Vec<Array2<f32>>,
    masks: Vec<Array2<bool>>,
    report: serde_json::Value,
    manifest: serde_json::Value,
}

fn read_dir_sorted(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    v.sort();
    v
}

/// `extract` with α, the masks and the report written into `out` (and `extra`).
fn extract(clip: &Path, out: &Path, extra: &[&str]) -> Run {
    let pack = out.join("p.rainpack");
    let (report, alpha, motion) = (out.join("r.json"), out.join("alpha"), out.join("motion"));
    let mut args: Vec<&OsStr> = vec![
        "extract".as_ref(),
        clip.as_os_str(),
        "-o".as_ref(),
        pack.as_os_str(),
        "--report".as_ref(),
        report.as_os_str(),
        "--alpha".as_ref(),
        alpha.as_os_str(),
        "--motion-mask".as_ref(),
        motion.as_os_str(),
        "-q".as_ref(),
    ];
    args.extend(extra.iter().map(OsStr::new));
    let (code, _, err) = rainbake(&args);
    assert_eq!(code, 0, "{err}");
    let limits = DecodeLimits::default();
    Run {
        alpha: read_dir_sorted(&alpha)
            .iter()
            .map(|p| imageio::read_gray(p, limits).unwrap())
            .collect(),
        masks: read_dir_sorted(&motion)
            .iter()
            .map(|p| imageio::read_gray(p, limits).unwrap().mapv(|v| v > 0.5))
            .collect(),
        report: serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap(),
        manifest: serde_json::from_slice(&std::fs::read(pack.join("manifest.json")).unwrap())
            .unwrap(),
    }
}

/// α's RMSE against the truth on the moving pixels and on the static ones.
fn rmse_split(alpha: &[Array2<f32>], truth: &[Array2<f32>], moving: &[Array2<bool>]) -> (f64, f64) {
    let (mut e, mut n) = ([0.0f64; 2], [0usize; 2]);
    for ((a, t), m) in alpha.iter().zip(truth).zip(moving) {
        ndarray::Zip::from(a).and(t).and(m).for_each(|&a, &t, &m| {
            let i = m as usize;
            e[i] += ((a - t) as f64).powi(2);
            n[i] += 1;
        });
    }
    ((e[1] / n[1] as f64).sqrt(), (e[0] / n[0] as f64).sqrt())
}

/// Every stroke's source position, against the drawn objects grown by `margin` px.
fn strokes_on_objects(manifest: &serde_json::Value, moving: &[Array2<bool>], margin: i64) -> usize {
    let strokes = manifest["strokes"].as_array().unwrap();
    strokes
        .iter()
        .filter(|s| {
            let k = s["source_frame"].as_u64().unwrap() as usize;
            let p = s["source_position"].as_array().unwrap();
            let (x, y) = (p[0].as_f64().unwrap() as i64, p[1].as_f64().unwrap() as i64);
            let m = &moving[k];
            let (h, w) = (m.nrows() as i64, m.ncols() as i64);
            (y - margin..=y + margin).any(|yy| {
                (x - margin..=x + margin).any(|xx| {
                    yy >= 0 && xx >= 0 && yy < h && xx < w && m[[yy as usize, xx as usize]]
                })
            })
        })
        .count()
}

/// E after every step of the solve, from the report: it never rises (docs/math.md §19
/// keeps the energy of §1 and §9 on the static frames), except where a step redefines it
/// (a direction step changes D_k in the α term, §1 step 3; §9: "debias" drops the prior,
/// "robust-background" is the L1 minimiser).
fn energy_never_rises(report: &serde_json::Value) {
    let records = report["energy"].as_array().unwrap();
    assert!(records.len() > 4);
    for pair in records.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        if ["direction", "debias", "robust-background"].contains(&b["step"].as_str().unwrap()) {
            continue;
        }
        let (ea, eb) = (a["total"].as_f64().unwrap(), b["total"].as_f64().unwrap());
        assert!(
            eb <= ea * (1.0 + 1e-9) + 1e-12,
            "E rose from {ea} to {eb}: {b}"
        );
    }
}

fn car(k: usize, y: usize, x: usize) -> Option<[f32; 3]> {
    let x0 = 8 * k;
    ((150..182).contains(&y) && (x0..x0 + 48).contains(&x)).then_some([0.05, 0.06, 0.07])
}

/// A dark car 48 × 32 px driving 8 px a frame across the light clip. Without the detector
/// (the paper's model) the car's edges are α. With it, α's error on the car must fall to
/// under a third of that, the static pixels' must not rise, the mask must find the car,
/// and no stroke may come from it.
#[test]
fn a_passing_car_is_not_rain() {
    let tmp = tempfile::tempdir().unwrap();
    let clip = tmp.path().join("car");
    let moving = scene(&clip, 20, car);
    let (_, truth_alpha, _) = truth();
    let on = extract(&clip, &tmp.path().join("on"), &[]);
    let off = extract(&clip, &tmp.path().join("off"), &["--no-motion"]);
    let (m_on, s_on) = rmse_split(&on.alpha, &truth_alpha, &moving);
    let (m_off, s_off) = rmse_split(&off.alpha, &truth_alpha, &moving);
    println!(
        "α RMSE moving / static: detector {m_on:.4} / {s_on:.4} ({:.2}×), \
         --no-motion {m_off:.4} / {s_off:.4} ({:.2}×)",
        m_on / s_on,
        m_off / s_off
    );
    // Measured: moving 0.0227, static 0.0037 with the detector; 0.0813 and 0.0124 without.
    assert!(
        m_on <= m_off / 3.0,
        "moving {m_on:.4} with, {m_off:.4} without the detector"
    );
    assert!(
        s_on <= s_off,
        "static {s_on:.4} with, {s_off:.4} without the detector"
    );
    // The mask: every car pixel of every frame marked, nothing far from the car.
    for (k, (m, t)) in on.masks.iter().zip(&moving).enumerate() {
        let car_px = t.iter().filter(|&&v| v).count();
        let found = ndarray::Zip::from(m)
            .and(t)
            .fold(0, |n, &a, &b| n + (a && b) as usize);
        assert!(
            found as f64 >= 0.98 * car_px as f64,
            "frame {k}: {found} of {car_px}"
        );
        let grown = rainbake::imageops::morphology::dilate(&t.mapv(|v| v as u8 as f32), 12, 12);
        let stray = ndarray::Zip::from(m)
            .and(&grown)
            .fold(0, |n, &a, &g| n + (a && g < 0.5) as usize);
        assert_eq!(
            stray, 0,
            "frame {k}: {stray} pixels marked away from the car"
        );
    }
    let share = on.report["motion"]["share"].as_f64().unwrap();
    let truth_share = moving
        .iter()
        .map(|m| m.iter().filter(|&&v| v).count())
        .sum::<usize>() as f64
        / (moving.len() * moving[0].len()) as f64;
    assert!(
        share >= truth_share && share < 3.0 * truth_share,
        "share {share} vs {truth_share}"
    );
    assert_eq!(strokes_on_objects(&on.manifest, &moving, 2), 0);
    assert!(on.manifest["strokes"].as_array().unwrap().len() >= 16);
    energy_never_rises(&on.report);
}

/// The same car in a tiled extraction (64 px tiles): every car pixel marked, α's error on
/// the car under a third of the paper's model's (whole), and no stroke from the car.
#[test]
fn a_passing_car_in_tiles() {
    let tmp = tempfile::tempdir().unwrap();
    let clip = tmp.path().join("car");
    let moving = scene(&clip, 20, car);
    let (_, truth_alpha, _) = truth();
    let tiled = extract(&clip, &tmp.path().join("t"), &["--tile", "64"]);
    let off = extract(&clip, &tmp.path().join("off"), &["--no-motion"]);
    let (m, s) = rmse_split(&tiled.alpha, &truth_alpha, &moving);
    let (m_off, _) = rmse_split(&off.alpha, &truth_alpha, &moving);
    println!("tiled: α RMSE moving {m:.4}, static {s:.4}; whole, --no-motion: moving {m_off:.4}");
    assert!(
        m <= m_off / 3.0,
        "moving {m:.4} tiled, {m_off:.4} without the detector"
    );
    assert_eq!(strokes_on_objects(&tiled.manifest, &moving, 2), 0);
    for (k, (mk, t)) in tiled.masks.iter().zip(&moving).enumerate() {
        let car_px = t.iter().filter(|&&v| v).count();
        let found = ndarray::Zip::from(mk)
            .and(t)
            .fold(0, |n, &a, &b| n + (a && b) as usize);
        assert!(
            found as f64 >= 0.98 * car_px as f64,
            "frame {k}: {found} of {car_px}"
        );
    }
}

/// Static rain clips: nothing moves, so nothing is marked, and the solve is the paper's
/// (with §9) bit for bit: the pack's α and strokes equal those of `--no-motion`.
#[test]
fn static_clips_mark_nothing() {
    for name in ["sample-clip", "sample-clip-light"] {
        let tmp = tempfile::tempdir().unwrap();
        let clip = repo().join("data").join(name);
        let on = extract(&clip, &tmp.path().join("on"), &[]);
        let off = extract(&clip, &tmp.path().join("off"), &["--no-motion"]);
        assert!(
            on.masks.iter().all(|m| m.iter().all(|&v| !v)),
            "{name}: pixels marked"
        );
        assert_eq!(on.report["motion"]["share"].as_f64(), Some(0.0));
        assert!(off.report.get("motion").is_none());
        assert_eq!(on.alpha, off.alpha, "{name}: α differs");
        assert_eq!(on.manifest["strokes"], off.manifest["strokes"], "{name}");
    }
}

/// The extract's solve fills the moving pixels in the footage itself, not in a copy, and
/// puts the footage back: its solution is, bit for bit, that of the solve that reads the
/// footage and fills a copy, and the frames are as they were, bit for bit.
#[test]
fn the_solve_in_place_gives_the_footage_back() {
    use rainbake::bake::solve::{SolveSettings, solve, solve_in_place};
    use rainbake::progress::NoProgress;
    let (frames, _) = scene_frames(10, car);
    let settings = SolveSettings::default();
    let shared = solve(&frames, &settings, &NoProgress).unwrap();
    assert!(
        shared.motion.as_ref().is_some_and(|m| m.any()),
        "the car must be found for the fill to be tried"
    );
    let mut scratch = frames.clone();
    let in_place = solve_in_place(&mut scratch, &settings, &NoProgress).unwrap();
    let bits = |a: &[f32]| a.iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
    for (k, (f, g)) in frames.iter().zip(&scratch).enumerate() {
        assert!(
            bits(f.as_slice().unwrap()) == bits(g.as_slice().unwrap()),
            "frame {k} was not put back"
        );
    }
    for (k, (a, b)) in shared.alpha.iter().zip(&in_place.alpha).enumerate() {
        assert!(
            bits(a.as_slice().unwrap()) == bits(b.as_slice().unwrap()),
            "α of frame {k}"
        );
    }
    assert!(
        bits(shared.background.as_slice().unwrap())
            == bits(in_place.background.as_slice().unwrap())
    );
    let totals = |s: &rainbake::bake::solve::Solution| {
        s.energy
            .iter()
            .map(|r| r.total.to_bits())
            .collect::<Vec<u64>>()
    };
    assert_eq!(totals(&shared), totals(&in_place));
}
