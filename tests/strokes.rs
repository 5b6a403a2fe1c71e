//! Stroke extraction (src/bake/strokes/) and the image operations it composes
//! (src/imageops/) against OpenCV / scikit-image references
//! (scripts/ref/ref_morph.py, run with the venv's Python) and against synthetic α fields whose
//! streaks are drawn here with known geometry.

mod common;

use std::path::Path;
use std::process::Command;

use ndarray::Array2;
use rainbake::bake::strokes::{
    StrokeSettings, Verdict, extract_strokes, frame_candidates, remove_static_alpha, stroke_at,
};
use rainbake::imageops::label::label_components;
use rainbake::imageops::morphology::{dilate, erode};
use rainbake::imageops::rotation::{Rotation, rotate};
use rainbake::imageops::{Border, gaussian};
use rainbake::progress::{CollectNotes, NoProgress};

// ---------------------------------------------------------------------------------------
// Python reference plumbing

use common::{max_abs_diff_where, python, read_npy2, write_npy2};

/// Runs `scripts/ref/ref_morph.py OP in.npy out.npy ARGS...` and returns its output.
fn reference(op: &str, input: &Array2<f32>, args: &[String]) -> Array2<f32> {
    let dir = tempfile::tempdir().unwrap();
    let (src, dst) = (dir.path().join("in.npy"), dir.path().join("out.npy"));
    write_npy2(&src, input);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/ref/ref_morph.py");
    let out = Command::new(python())
        .arg(&script)
        .arg(op)
        .arg(&src)
        .arg(&dst)
        .args(args)
        .output()
        .expect("could not start the reference Python");
    assert!(
        out.status.success(),
        "ref_morph.py {op} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    read_npy2(&dst)
}

// ---------------------------------------------------------------------------------------
// Test fields

/// Deterministic uniform [0, 1) noise (64-bit LCG, top 24 bits).
fn noise(h: usize, w: usize, seed: u64) -> Array2<f32> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    Array2::from_shape_fn((h, w), |_| {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 40) as f32 / (1u64 << 24) as f32
    })
}

/// A smooth field (sum of wide Gaussians): its gradient is small enough (< 0.04 / px) that
/// OpenCV's 1/32-pixel quantisation of warp coordinates stays below 1e-3.
fn smooth_field(h: usize, w: usize) -> Array2<f32> {
    let blobs = [
        (0.3, 0.3, 0.5),
        (0.7, 0.4, 0.4),
        (0.45, 0.75, 0.45),
        (0.8, 0.85, 0.3),
    ];
    Array2::from_shape_fn((h, w), |(y, x)| {
        blobs
            .iter()
            .map(|&(bx, by, a)| {
                let (dx, dy) = (x as f64 - bx * w as f64, y as f64 - by * h as f64);
                a * (-(dx * dx + dy * dy) / (2.0 * 10.0f64.powi(2))).exp()
            })
            .sum::<f64>() as f32
    })
}

/// Adds a streak: a `length × width` rectangle of value `value` centred at (cx, cy), its long
/// axis along the fall direction D = (−sin θ, cos θ), antialiased by 8×8 supersampling.
fn draw_streak(
    a: &mut Array2<f32>,
    cx: f64,
    cy: f64,
    angle_deg: f64,
    length: f64,
    width: f64,
    value: f32,
) {
    let (s, c) = angle_deg.to_radians().sin_cos();
    let (dx, dy) = (-s, c);
    let (nx, ny) = (c, s);
    let (h, w) = a.dim();
    let reach = length / 2.0 + width + 2.0;
    let (x0, x1) = (
        (cx - reach).floor().max(0.0) as usize,
        ((cx + reach).ceil().max(0.0) as usize).min(w),
    );
    let (y0, y1) = (
        (cy - reach).floor().max(0.0) as usize,
        ((cy + reach).ceil().max(0.0) as usize).min(h),
    );
    for y in y0..y1 {
        for x in x0..x1 {
            let mut inside = 0;
            for j in 0..8 {
                for i in 0..8 {
                    let px = x as f64 - 0.5 + (i as f64 + 0.5) / 8.0 - cx;
                    let py = y as f64 - 0.5 + (j as f64 + 0.5) / 8.0 - cy;
                    let along = px * dx + py * dy;
                    let across = px * nx + py * ny;
                    if along.abs() <= length / 2.0 && across.abs() <= width / 2.0 {
                        inside += 1;
                    }
                }
            }
            let v = &mut a[[y, x]];
            *v = (*v + value * inside as f32 / 64.0).min(1.0);
        }
    }
}

// ---------------------------------------------------------------------------------------
// The operations against the references

#[test]
fn rotate_matches_cv2_warp_affine_on_the_interior() {
    let a = smooth_field(60, 80);
    for angle in [20.0, -35.0, 45.0, 85.0, 90.0] {
        let ours = rotate(&a, angle);
        let rot = Rotation::new(60, 80, angle);
        let (oh, ow) = rot.rotated_dim;
        assert_eq!(ours.dim(), (oh, ow));
        let theirs = reference(
            "rotate_cv",
            &a,
            &[angle.to_string(), ow.to_string(), oh.to_string()],
        );
        let (worst, n) = max_abs_diff_where(&ours, &theirs, |y, x| {
            rot.is_inside(x as f64, y as f64, 3.0)
        });
        eprintln!("rotate vs cv2, angle {angle}: max diff {worst:e} over {n} interior pixels");
        assert!(n > 1000, "angle {angle}: only {n} interior pixels compared");
        assert!(
            worst <= 1e-3,
            "angle {angle}: max |ours − cv2| = {worst} over {n} pixels"
        );
    }
}

#[test]
fn rotate_matches_skimage_warp_everywhere_on_noise() {
    // skimage's order-1 warp interpolates in double precision with zero outside, so it pins
    // the bilinear weights and the border handling down on a field with sharp detail.
    let a = noise(41, 57, 7);
    for angle in [13.0, -60.0, 85.0] {
        let ours = rotate(&a, angle);
        let (oh, ow) = Rotation::new(41, 57, angle).rotated_dim;
        let theirs = reference(
            "rotate_sk",
            &a,
            &[angle.to_string(), ow.to_string(), oh.to_string()],
        );
        let (worst, _) = max_abs_diff_where(&ours, &theirs, |_, _| true);
        eprintln!("rotate vs skimage, angle {angle}: max diff {worst:e}");
        assert!(
            worst <= 1e-5,
            "angle {angle}: max |ours − skimage| = {worst}"
        );
    }
}

#[test]
fn rotation_makes_the_fall_direction_vertical() {
    // docs/math.md conventions: D = (−sin θ, cos θ) must map to (0, 1).
    for angle in [-80.0f64, -30.0, 0.0, 12.5, 45.0, 90.0] {
        let r = Rotation::new(50, 70, angle);
        let (s, c) = angle.to_radians().sin_cos();
        let (ax, ay) = r.to_rotated(30.0, 20.0);
        let (bx, by) = r.to_rotated(30.0 - 10.0 * s, 20.0 + 10.0 * c);
        assert!(
            (bx - ax).abs() < 1e-9 && (by - ay - 10.0).abs() < 1e-9,
            "angle {angle}"
        );
        let (ox, oy) = r.to_original(ax, ay);
        assert!((ox - 30.0).abs() < 1e-9 && (oy - 20.0).abs() < 1e-9);
    }
}

#[test]
fn erode_and_dilate_match_cv2_exactly() {
    let a = noise(37, 53, 11);
    for (rx, ry) in [(1, 2), (0, 3), (4, 0), (2, 2), (7, 5), (30, 25)] {
        let args = [rx.to_string(), ry.to_string()];
        let ours = erode(&a, rx, ry);
        let theirs = reference("erode", &a, &args);
        assert_eq!(ours, theirs, "erode radius ({rx}, {ry})");
        let ours = dilate(&a, rx, ry);
        let theirs = reference("dilate", &a, &args);
        assert_eq!(ours, theirs, "dilate radius ({rx}, {ry})");
    }
}

#[test]
fn erode_and_dilate_match_a_naive_window_search() {
    let a = noise(9, 13, 3);
    let (h, w) = a.dim();
    for (rx, ry) in [(0, 0), (1, 0), (0, 1), (2, 3), (6, 10)] {
        let e = erode(&a, rx, ry);
        let d = dilate(&a, rx, ry);
        for y in 0..h {
            for x in 0..w {
                let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
                for yy in y.saturating_sub(ry)..=(y + ry).min(h - 1) {
                    for xx in x.saturating_sub(rx)..=(x + rx).min(w - 1) {
                        lo = lo.min(a[[yy, xx]]);
                        hi = hi.max(a[[yy, xx]]);
                    }
                }
                assert_eq!(e[[y, x]], lo);
                assert_eq!(d[[y, x]], hi);
            }
        }
    }
}

#[test]
fn vertical_blur_matches_cv2_gaussian_blur() {
    for (h, w, sigma) in [
        (40, 23, 1.5f32),
        (31, 7, 0.8),
        (50, 11, 3.0),
        (5, 6, 2.0),
        (1, 9, 1.0),
    ] {
        let a = noise(h, w, 5);
        let ours = gaussian::vertical_blur(&a, sigma, Border::Reflect101);
        let r = gaussian::radius(sigma);
        assert_eq!(r, (3.0 * sigma).ceil() as usize);
        let theirs = reference("vblur", &a, &[sigma.to_string(), r.to_string()]);
        let (worst, _) = max_abs_diff_where(&ours, &theirs, |_, _| true);
        eprintln!("vertical_blur vs cv2, {h}×{w}, σ = {sigma}: max diff {worst:e}");
        assert!(
            worst <= 1e-5,
            "{h}×{w}, σ = {sigma}: max |ours − cv2| = {worst}"
        );
    }
}

#[test]
fn label_components_matches_skimage_up_to_relabelling() {
    for (density, seed) in [(0.45f32, 1u64), (0.6, 2), (0.2, 3)] {
        let field = noise(50, 70, seed);
        let mask = field.mapv(|v| v < density);
        let (ours, n) = label_components(&mask);
        let theirs = reference("label", &mask.mapv(|m| if m { 1.0 } else { 0.0 }), &[]);
        let mut forward = std::collections::HashMap::new();
        let mut backward = std::collections::HashMap::new();
        for ((y, x), &l) in ours.indexed_iter() {
            let t = theirs[[y, x]] as u32;
            assert_eq!(l == 0, t == 0, "background differs at ({x}, {y})");
            if l == 0 {
                continue;
            }
            assert_eq!(
                *forward.entry(l).or_insert(t),
                t,
                "our label {l} maps to two of skimage's"
            );
            assert_eq!(
                *backward.entry(t).or_insert(l),
                l,
                "skimage label {t} maps to two of ours"
            );
        }
        assert_eq!(forward.len() as u32, n);
        assert!(n > 5, "density {density}: only {n} components, a weak test");
    }
}

// ---------------------------------------------------------------------------------------
// Extraction on drawn α fields

struct Truth {
    centre: (f64, f64),
    length: f64,
}

fn nearest(
    strokes: &[rainbake::bake::strokes::Stroke],
    p: (f64, f64),
) -> Option<(&rainbake::bake::strokes::Stroke, f64)> {
    strokes
        .iter()
        .map(|s| {
            let d = ((s.source_position[0] as f64 - p.0).powi(2)
                + (s.source_position[1] as f64 - p.1).powi(2))
            .sqrt();
            (s, d)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

fn check_found(
    strokes: &[rainbake::bake::strokes::Stroke],
    truths: &[Truth],
    settings: &StrokeSettings,
) {
    for t in truths {
        let (s, d) = nearest(strokes, t.centre).expect("no strokes at all");
        eprintln!(
            "streak at {:?}: position error {d:.2} px, length {:.2} (truth {}), width {:.2}, score {:.3}",
            t.centre, s.length_px, t.length, s.width_px, s.score
        );
        assert!(
            d <= 2.0,
            "streak at {:?}: nearest stroke {d:.2} px away",
            t.centre
        );
        let rel = (s.length_px as f64 - t.length).abs() / t.length;
        assert!(
            rel <= 0.10,
            "streak at {:?}: length {} vs {}",
            t.centre,
            s.length_px,
            t.length
        );
        assert_eq!(
            s.matte.dim(),
            (settings.cell_height as usize, settings.cell_width as usize)
        );
        assert!(
            s.matte
                .iter()
                .all(|v| v.is_finite() && (0.0..=1.0).contains(v))
        );
        assert!(s.peak_alpha > 0.3 && s.score > 0.0);
        // Centred horizontally: the matte's α-weighted column is the cell's middle.
        let (mut m, mut mx) = (0.0f64, 0.0f64);
        for ((_, x), &v) in s.matte.indexed_iter() {
            m += v as f64;
            mx += v as f64 * (x as f64 + 0.5);
        }
        let centre = mx / m;
        assert!(
            (centre - settings.cell_width as f64 / 2.0).abs() < 1.0,
            "matte column centre {centre}"
        );
    }
}

#[test]
fn extract_finds_clean_streaks_and_rejects_merged_border_and_edge() {
    let (h, w) = (256, 320);
    let theta = 20.0;
    let (len, wid, val) = (40.0, 3.0, 0.6);
    let mut a = Array2::<f32>::zeros((h, w));
    let clean = [
        (40.0, 50.0),
        (100.0, 50.0),
        (160.0, 50.0),
        (40.0, 200.0),
        (100.0, 200.0),
        (160.0, 200.0),
    ];
    for &(x, y) in &clean {
        draw_streak(&mut a, x, y, theta, len, wid, val);
    }
    // Two streaks touching side by side, one half a length lower: D and N at θ.
    let (s, c) = f64::to_radians(theta).sin_cos();
    let merged_a = (245.0, 45.0);
    let merged_b = (
        245.0 + wid * c - 0.5 * len * s,
        45.0 + wid * s + 0.5 * len * c,
    );
    draw_streak(&mut a, merged_a.0, merged_a.1, theta, len, wid, val);
    draw_streak(&mut a, merged_b.0, merged_b.1, theta, len, wid, val);
    // Cut by the left border.
    let cut_by_border = (5.0, 128.0);
    draw_streak(
        &mut a,
        cut_by_border.0,
        cut_by_border.1,
        theta,
        len,
        wid,
        val,
    );
    // A long, weak static edge across the rain (60° from vertical, 7 px thick so that it
    // survives the opening and must be rejected by its shape).
    let edge = (240.0, 130.0);
    draw_streak(&mut a, edge.0, edge.1, -60.0, 150.0, 7.0, 0.15);

    let settings = StrokeSettings::default();
    let strokes = extract_strokes(std::slice::from_ref(&a), &[theta], &settings, &NoProgress);
    let truths: Vec<Truth> = clean
        .iter()
        .map(|&c| Truth {
            centre: c,
            length: len,
        })
        .collect();
    check_found(&strokes, &truths, &settings);
    assert_eq!(
        strokes.len(),
        clean.len(),
        "extra strokes: {:?}",
        strokes
            .iter()
            .map(|s| s.source_position)
            .collect::<Vec<_>>()
    );
    for s in &strokes {
        assert!((1.5..=4.5).contains(&s.width_px), "width {}", s.width_px);
    }
    for w in strokes.windows(2) {
        assert!(w[0].score >= w[1].score, "not sorted by score");
    }

    // The rejected ones are rejected for the right reason.
    let cands = frame_candidates(&a, theta, 0, &settings);
    let verdict_near = |p: (f64, f64), r: f64| -> Vec<Verdict> {
        cands
            .iter()
            .filter(|c| {
                ((c.source_position[0] as f64 - p.0).powi(2)
                    + (c.source_position[1] as f64 - p.1).powi(2))
                .sqrt()
                    < r
            })
            .map(|c| c.verdict)
            .collect()
    };
    let mid = (
        (merged_a.0 + merged_b.0) / 2.0,
        (merged_a.1 + merged_b.1) / 2.0,
    );
    assert_eq!(verdict_near(mid, 6.0), vec![Verdict::Merged]);
    assert_eq!(
        verdict_near(cut_by_border, 12.0),
        vec![Verdict::TouchesBorder]
    );
    let edge_verdicts = verdict_near(edge, 40.0);
    assert!(
        !edge_verdicts.is_empty(),
        "the thick edge should survive the opening"
    );
    assert!(
        edge_verdicts.iter().all(|v| *v != Verdict::Accepted),
        "{edge_verdicts:?}"
    );
}

#[test]
fn static_edge_along_the_rain_is_removed_by_the_temporal_median() {
    // A vertical band identical in every frame looks exactly like a rain streak in one
    // frame; only its persistence gives it away.
    let (h, w) = (128, 128);
    let mut frames = Vec::new();
    let mut moving = Vec::new();
    for k in 0..5 {
        let mut a = Array2::<f32>::zeros((h, w));
        draw_streak(&mut a, 100.0, 64.0, 0.0, 60.0, 3.0, 0.3);
        let p = (20.0 + 12.0 * k as f64, 30.0 + 15.0 * k as f64);
        draw_streak(&mut a, p.0, p.1, 0.0, 30.0, 2.0, 0.7);
        moving.push(p);
        frames.push(a);
    }
    let angles = [0.0; 5];
    let settings = StrokeSettings::default();
    let strokes = extract_strokes(&frames, &angles, &settings, &NoProgress);
    assert_eq!(strokes.len(), 5);
    for (k, p) in moving.iter().enumerate() {
        let s = strokes
            .iter()
            .find(|s| s.source_frame == k)
            .expect("frame without its stroke");
        let d = ((s.source_position[0] as f64 - p.0).powi(2)
            + (s.source_position[1] as f64 - p.1).powi(2))
        .sqrt();
        assert!(
            d <= 2.0 && (s.length_px - 30.0).abs() <= 3.0,
            "frame {k}: {:?} {}",
            s.source_position,
            s.length_px
        );
    }
    let keep_static = StrokeSettings {
        remove_static: false,
        ..settings
    };
    let with_band = extract_strokes(&frames, &angles, &keep_static, &NoProgress);
    assert_eq!(
        with_band.len(),
        10,
        "without the median the band is a stroke in every frame"
    );
}

#[test]
fn steep_angles_45_and_85_degrees() {
    for (theta, h, w) in [(45.0, 160, 160), (85.0, 96, 256), (-85.0, 96, 256)] {
        let mut a = Array2::<f32>::zeros((h, w));
        let centres = [(50.0, 48.0), (128.0, 48.0), (w as f64 - 50.0, 48.0)];
        let centres = if h > 100 {
            [(50.0, 50.0), (105.0, 55.0), (60.0, 115.0)]
        } else {
            centres
        };
        for &(x, y) in &centres {
            draw_streak(&mut a, x, y, theta, 36.0, 2.5, 0.5);
        }
        let settings = StrokeSettings::default();
        let strokes = extract_strokes(&[a], &[theta], &settings, &NoProgress);
        let truths: Vec<Truth> = centres
            .iter()
            .map(|&c| Truth {
                centre: c,
                length: 36.0,
            })
            .collect();
        check_found(&strokes, &truths, &settings);
        assert_eq!(strokes.len(), 3, "angle {theta}");
    }
}

#[test]
fn degenerate_inputs_give_no_strokes_and_no_nans() {
    let settings = StrokeSettings::default();
    let none = extract_strokes(&[Array2::zeros((64, 64))], &[0.0], &settings, &NoProgress);
    assert!(none.is_empty());
    // All-one α is one component that fills the frame: cut off everywhere, so rejected.
    let ones = extract_strokes(&[Array2::ones((64, 48))], &[30.0], &settings, &NoProgress);
    assert!(ones.is_empty());
    for dim in [(1, 200), (200, 1), (1, 1), (0, 5)] {
        let a = noise(dim.0, dim.1, 9);
        for theta in [0.0, 45.0, 85.0] {
            let r = rotate(&a, theta);
            assert!(r.iter().all(|v| v.is_finite()));
            let s = extract_strokes(std::slice::from_ref(&a), &[theta], &settings, &NoProgress);
            assert!(s.iter().all(|s| s.matte.iter().all(|v| v.is_finite())));
        }
    }
    // NaN and out-of-range α are sanitised; a bad angle is reported and taken as vertical.
    let mut a = Array2::<f32>::zeros((64, 32));
    draw_streak(&mut a, 16.0, 32.0, 0.0, 40.0, 3.0, 0.6);
    a[[3, 3]] = f32::NAN;
    a[[60, 2]] = f32::INFINITY;
    a[[5, 28]] = -4.0;
    let notes = CollectNotes::default();
    let s = extract_strokes(&[a], &[f64::NAN], &settings, &notes);
    assert_eq!(s.len(), 1);
    assert!(s[0].matte.iter().all(|v| v.is_finite()) && s[0].score.is_finite());
    assert!(
        notes
            .notes
            .lock()
            .unwrap()
            .iter()
            .any(|n| n.contains("not finite"))
    );
    // Invalid settings: a note, no strokes, no panic.
    let bad = StrokeSettings {
        cell_width: 0,
        ..StrokeSettings::default()
    };
    let notes = CollectNotes::default();
    assert!(extract_strokes(&[Array2::zeros((8, 8))], &[0.0], &bad, &notes).is_empty());
    assert_eq!(notes.notes.lock().unwrap().len(), 1);
}

#[test]
fn extraction_is_deterministic_and_honours_count() {
    let mut a = Array2::<f32>::zeros((128, 128));
    for i in 0..6 {
        draw_streak(
            &mut a,
            15.0 + 20.0 * i as f64,
            40.0 + 8.0 * i as f64,
            10.0,
            30.0,
            2.0,
            0.3 + 0.1 * i as f32,
        );
    }
    let settings = StrokeSettings {
        count: 4,
        ..StrokeSettings::default()
    };
    let first = extract_strokes(
        &[a.clone(), a.clone()],
        &[10.0, 10.0],
        &settings,
        &NoProgress,
    );
    let second = extract_strokes(
        &[a.clone(), a.clone()],
        &[10.0, 10.0],
        &settings,
        &NoProgress,
    );
    assert_eq!(first.len(), 4);
    for (p, q) in first.iter().zip(&second) {
        assert_eq!(p.matte, q.matte);
        assert_eq!(
            (p.source_frame, p.source_position, p.score),
            (q.source_frame, q.source_position, q.score)
        );
    }
    // Brighter streaks (the last ones drawn) have more contrast, so they rank first, and a
    // tie between the two identical frames goes to frame 0.
    let near = |s: &rainbake::bake::strokes::Stroke, x: f64, y: f64| {
        ((s.source_position[0] as f64 - x).powi(2) + (s.source_position[1] as f64 - y).powi(2))
            .sqrt()
            < 2.0
    };
    assert!(
        near(&first[0], 115.0, 80.0) && near(&first[1], 115.0, 80.0),
        "{:?}",
        first[0].source_position
    );
    assert!(
        near(&first[2], 95.0, 72.0) && near(&first[3], 95.0, 72.0),
        "{:?}",
        first[2].source_position
    );
    assert_eq!((first[0].source_frame, first[1].source_frame), (0, 1));
    assert_eq!((first[2].source_frame, first[3].source_frame), (0, 1));
}

#[test]
fn artist_override_cuts_a_rejected_component() {
    // Two touching streaks (rejected as Merged automatically) can still be picked by hand.
    let mut a = Array2::<f32>::zeros((96, 96));
    draw_streak(&mut a, 40.0, 40.0, 0.0, 30.0, 3.0, 0.6);
    draw_streak(&mut a, 43.0, 55.0, 0.0, 30.0, 3.0, 0.6);
    let settings = StrokeSettings::default();
    assert!(extract_strokes(std::slice::from_ref(&a), &[0.0], &settings, &NoProgress).is_empty());
    let s = stroke_at(&a, 0.0, 3, [41.5, 47.5], &settings).expect("a component is there");
    assert_eq!(s.source_frame, 3);
    assert_eq!(
        s.score, 0.0,
        "a rejected component keeps its automatic score"
    );
    // Equal masses centred at (40, 40) and (43, 55): the α-weighted centre is their mean.
    let (dx, dy) = (s.source_position[0] - 41.5, s.source_position[1] - 47.5);
    assert!(dx.hypot(dy) < 1.0, "centre {:?}", s.source_position);
    assert!(s.matte.iter().any(|&v| v > 0.5));
    assert!(stroke_at(&a, 0.0, 0, [80.0, 80.0], &settings).is_none());
    // Static removal needs three frames of one size.
    assert!(remove_static_alpha(&[a.clone(), a.clone()]).is_none());
    let same = remove_static_alpha(&[a.clone(), a.clone(), a.clone()]).unwrap();
    assert!(same.iter().all(|f| f.iter().all(|&v| v == 0.0)));
}

/// The static α removed is each pixel's temporal median (the mean of the middle two for an
/// even count), by hand, on a row wide enough for eight pixels side by side and a tail.
#[test]
fn static_alpha_is_the_per_pixel_median() {
    let values: [[f32; 5]; 2] = [[0.1, 0.5, 0.3, 0.9, 0.2], [0.7, 0.0, 1.0, 0.25, 0.6]];
    for k in [4usize, 5] {
        let frames: Vec<Array2<f32>> = (0..k)
            .map(|f| Array2::from_shape_fn((3, 11), |(y, x)| values[(x + y) % 2][f]))
            .collect();
        let out = remove_static_alpha(&frames).unwrap();
        for (p, v) in values.iter().enumerate() {
            let mut s: Vec<f32> = v[..k].to_vec();
            s.sort_by(f32::total_cmp);
            let m = if k % 2 == 1 {
                s[k / 2]
            } else {
                (s[k / 2 - 1] + s[k / 2]) / 2.0
            };
            for (f, o) in out.iter().enumerate() {
                for ((y, x), &got) in o.indexed_iter() {
                    if (x + y) % 2 == p {
                        assert_eq!(got, (v[f] - m).max(0.0), "k {k} frame {f} ({x}, {y})");
                    }
                }
            }
        }
    }
}
