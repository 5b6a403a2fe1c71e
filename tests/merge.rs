//! `rainbake merge`: window packs of the sample clip pooled into one. The expectations come
//! from the input packs themselves (their strokes, scores, colours and cells) and from the
//! rules as stated in src/pack/merge.rs, checked as properties of the output.

mod common;

use common::rainbake;
use rainbake::pack::{Pack, StrokeEntry};
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Two window packs of the sample clip (frames 1–10 and 11–20, each solved on its own) and
/// a pack of the second window baked with other optics, made once for every test.
struct Windows {
    _dir: tempfile::TempDir,
    w0: PathBuf,
    w1: PathBuf,
    other_optics: PathBuf,
}

fn windows() -> &'static Windows {
    static W: OnceLock<Windows> = OnceLock::new();
    W.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let clip = common::repo().join("data/sample-clip");
        let extract = |frames: &str, name: &str, extra: &[&str]| {
            let out = dir.path().join(name);
            let mut args: Vec<&OsStr> = vec![
                "extract".as_ref(),
                clip.as_os_str(),
                "--frames".as_ref(),
                frames.as_ref(),
                "-o".as_ref(),
                out.as_os_str(),
                "-q".as_ref(),
            ];
            args.extend(extra.iter().map(OsStr::new));
            let (code, _, err) = rainbake(&args);
            assert_eq!(code, 0, "{err}");
            out
        };
        Windows {
            w0: extract("1-10", "w0.rainpack", &[]),
            w1: extract("11-20", "w1.rainpack", &[]),
            other_optics: extract("11-20", "w2.rainpack", &["--orders", "5"]),
            _dir: dir,
        }
    })
}

fn merge(packs: &[&Path], out: &Path, extra: &[&str]) -> (i32, String, String) {
    let mut args: Vec<&OsStr> = vec!["merge".as_ref()];
    args.extend(packs.iter().map(|p| p.as_os_str()));
    args.extend(["-o".as_ref(), out.as_os_str()]);
    args.extend(extra.iter().map(OsStr::new));
    rainbake(&args)
}

/// A stroke's identity in the footage: its source frame's name and its position.
fn key(p: &Pack, s: &StrokeEntry) -> (String, [u32; 2]) {
    (
        p.manifest.source.frames[s.source_frame as usize].clone(),
        s.source_position.map(f32::to_bits),
    )
}

/// The matte of a stroke's cell, as bytes.
fn cell_bytes(p: &Pack, s: &StrokeEntry) -> Vec<u8> {
    let i = p.atlas.cell_index(s.cell).expect("a cell of the atlas") as usize;
    p.atlas
        .matte(i)
        .iter()
        .map(|v| (v * 255.0).round() as u8)
        .collect()
}

fn luminance(c: [f32; 3]) -> f64 {
    0.2126 * c[0] as f64 + 0.7152 * c[1] as f64 + 0.0722 * c[2] as f64
}

#[test]
fn a_pack_merged_with_itself_is_the_same_pack() {
    let w = windows();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("self.rainpack");
    let (code, stdout, err) = merge(&[&w.w0, &w.w0], &out, &[]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("64 duplicates dropped"), "{stdout}");
    let (a, m) = (Pack::load(&w.w0).unwrap(), Pack::load(&out).unwrap());
    assert_eq!(m.manifest.source.frames, a.manifest.source.frames);
    assert_eq!(m.manifest.strokes.len(), a.manifest.strokes.len());
    for (x, y) in a.manifest.strokes.iter().zip(&m.manifest.strokes) {
        assert_eq!(key(&a, x), key(&m, y));
        assert_eq!(
            (x.score, x.source_length_px, x.peak_alpha),
            (y.score, y.source_length_px, y.peak_alpha)
        );
        assert_eq!(cell_bytes(&a, x), cell_bytes(&m, y));
    }
    assert_eq!(m.light, a.light);
    assert_eq!(m.manifest.rain.color, a.manifest.rain.color);
    assert!((m.manifest.rain.direction_deg - a.manifest.rain.direction_deg).abs() < 1e-9);
}

#[test]
fn two_windows_pool_every_stroke_on_one_scale() {
    let w = windows();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("all.rainpack");
    let (code, _, err) = merge(&[&w.w0, &w.w1], &out, &["--strokes", "1000"]);
    assert_eq!(code, 0, "{err}");
    let (a, b, m) = (
        Pack::load(&w.w0).unwrap(),
        Pack::load(&w.w1).unwrap(),
        Pack::load(&out).unwrap(),
    );
    assert_eq!(
        m.manifest.strokes.len(),
        a.manifest.strokes.len() + b.manifest.strokes.len()
    );
    assert_eq!(m.manifest.source.frames.len(), 20);
    // The pooled colour is the frame-weighted mean (10 frames each); each window's scores
    // are scaled by its colour's luminance over the pooled one's.
    let pooled: [f32; 3] =
        std::array::from_fn(|c| (a.manifest.rain.color[c] + b.manifest.rain.color[c]) / 2.0);
    let merged: std::collections::HashMap<_, _> =
        m.manifest.strokes.iter().map(|s| (key(&m, s), s)).collect();
    for p in [&a, &b] {
        let factor = luminance(p.manifest.rain.color) / luminance(pooled);
        for s in &p.manifest.strokes {
            let got = merged.get(&key(p, s)).expect("every stroke kept");
            let want = s.score as f64 * factor;
            assert!(
                (got.score as f64 - want).abs() <= 1e-5 * want.abs(),
                "{} vs {want}",
                got.score
            );
            assert_eq!(cell_bytes(p, s), cell_bytes(&m, got));
        }
    }
    // In score order, as extract writes a pack, and each stroke's pack is recorded.
    let scores: Vec<f32> = m.manifest.strokes.iter().map(|s| s.score).collect();
    assert!(scores.windows(2).all(|p| p[0] >= p[1]), "{scores:?}");
    let from = m.manifest.settings["merge"]["stroke_pack"]
        .as_array()
        .unwrap();
    assert_eq!(from.len(), m.manifest.strokes.len());
    for (s, k) in m.manifest.strokes.iter().zip(from) {
        let window = k.as_u64().unwrap();
        assert_eq!(
            window,
            u64::from(s.source_frame >= 10),
            "frames 0–9 are w0's"
        );
    }
}

#[test]
fn a_few_strokes_are_the_best_of_both_windows_spread_over_the_frame() {
    let w = windows();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("few.rainpack");
    let (code, _, err) = merge(&[&w.w0, &w.w1], &out, &["--strokes", "8"]);
    assert_eq!(code, 0, "{err}");
    let m = Pack::load(&out).unwrap();
    let all_path = dir.path().join("all.rainpack");
    let (code, _, err) = merge(&[&w.w0, &w.w1], &all_path, &["--strokes", "1000"]);
    assert_eq!(code, 0, "{err}");
    let all = Pack::load(&all_path).unwrap();
    let window = |s: &StrokeEntry| usize::from(s.source_frame >= 10);
    let chosen: Vec<&StrokeEntry> = m.manifest.strokes.iter().collect();
    assert_eq!(chosen.len(), 8);
    // Both windows give strokes, at most ⌈8 / 2⌉ each.
    for k in 0..2 {
        let n = chosen.iter().filter(|s| window(s) == k).count();
        assert_eq!(n, 4, "window {k}");
    }
    let dist = |a: &StrokeEntry, b: &StrokeEntry| {
        let (p, q) = (a.source_position, b.source_position);
        (p[0] - q[0]).hypot(p[1] - q[1])
    };
    for (i, a) in chosen.iter().enumerate() {
        for b in &chosen[i + 1..] {
            assert!(dist(a, b) >= 16.0, "two strokes {} px apart", dist(a, b));
        }
    }
    // No stroke left out outranks a chosen one of its window unless it lies near a chosen
    // stroke: within the caps, the choice is the best by score.
    let is_chosen = |s: &StrokeEntry| {
        chosen
            .iter()
            .any(|c| c.source_frame == s.source_frame && c.source_position == s.source_position)
    };
    for s in all.manifest.strokes.iter().filter(|s| !is_chosen(s)) {
        let lowest = chosen
            .iter()
            .filter(|c| window(c) == window(s))
            .map(|c| c.score)
            .fold(f32::INFINITY, f32::min);
        let near = chosen.iter().any(|c| dist(c, s) < 16.0);
        assert!(
            near || s.score <= lowest,
            "{} left out, {lowest} kept",
            s.score
        );
    }
}

#[test]
fn packs_of_other_light_or_a_path_that_is_not_a_pack_are_refused() {
    let w = windows();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.rainpack");
    let (code, _, err) = merge(&[&w.w0, &w.other_optics], &out, &[]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("w2.rainpack") && err.contains("optics"),
        "{err}"
    );
    assert!(!out.exists());
    // A file where the pack would go is not replaced; with --force it is.
    let file = dir.path().join("notes.txt");
    std::fs::write(&file, b"mine").unwrap();
    let (code, _, err) = merge(&[&w.w0, &w.w1], &file, &[]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(std::fs::read(&file).unwrap(), b"mine");
    // Not inside an input pack, and not an input.
    let (code, _, err) = merge(&[&w.w0, &w.w1], &w.w0.join("m.rainpack"), &[]);
    assert_eq!(code, 2, "{err}");
    let (code, _, err) = merge(&[&w.w0, &w.w1], &w.w1, &[]);
    assert_eq!(code, 2, "{err}");
    // A missing pack names itself.
    let (code, _, err) = merge(&[&w.w0, &dir.path().join("gone.rainpack")], &out, &[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("gone.rainpack"), "{err}");
    // An earlier merged pack is replaced in place.
    assert_eq!(merge(&[&w.w0, &w.w1], &out, &["--strokes", "4"]).0, 0);
    assert_eq!(merge(&[&w.w0, &w.w1], &out, &["--strokes", "6"]).0, 0);
    assert_eq!(Pack::load(&out).unwrap().manifest.strokes.len(), 6);
}

#[test]
fn packs_whose_rain_falls_other_ways_are_named_in_a_note() {
    let w = windows();
    let dir = tempfile::tempdir().unwrap();
    // Windows of one shot agree: no note.
    let out = dir.path().join("m.rainpack");
    let (code, _, err) = merge(&[&w.w0, &w.w1], &out, &[]);
    assert_eq!(code, 0, "{err}");
    assert!(!err.contains("different directions"), "{err}");
    // The second window's copy, its rain turned by 40° (the pooled axis then lies about 20°
    // from each, past the note's 10°).
    let turned = dir.path().join("turned.rainpack");
    std::fs::create_dir(&turned).unwrap();
    for e in std::fs::read_dir(&w.w1).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), turned.join(e.file_name())).unwrap();
    }
    let manifest = turned.join("manifest.json");
    let mut m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&manifest).unwrap()).unwrap();
    let d0 = Pack::load(&w.w0).unwrap().manifest.rain.direction_deg;
    m["rain"]["direction_deg"] = serde_json::json!(d0 + 40.0);
    std::fs::write(&manifest, serde_json::to_vec_pretty(&m).unwrap()).unwrap();
    let out = dir.path().join("mixed.rainpack");
    let (code, _, err) = merge(&[&w.w0, &turned], &out, &[]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("different directions"), "{err}");
    assert!(
        err.contains("w0.rainpack") && err.contains("turned.rainpack"),
        "{err}"
    );
}
