//! Loading a clip: formats, order, ranges, and every error naming the offending file.

mod common;

use common::png_header;
use rainbake::clip::{self, ClipError, LoadOptions};
use rainbake::imageio::{DecodeLimits, ImageIoError};
use rainbake::progress::{CollectNotes, NoProgress};
use std::path::Path;

fn write_gray_png(path: &Path, w: u32, h: u32, v: u8) {
    image::RgbImage::from_pixel(w, h, image::Rgb([v, v, v]))
        .save(path)
        .unwrap();
}

fn clip_of(dir: &Path, names: &[&str], w: u32, h: u32) {
    for (i, n) in names.iter().enumerate() {
        write_gray_png(&dir.join(n), w, h, (10 * i) as u8);
    }
}

#[test]
fn frames_load_in_natural_order_and_decode_srgb_to_linear() {
    let t = tempfile::tempdir().unwrap();
    // Written so that lexical order would differ from natural order.
    for (name, v) in [
        ("f10.png", 40u8),
        ("f2.png", 20),
        ("f1.png", 10),
        ("f3.png", 30),
        ("f9.png", 128),
    ] {
        write_gray_png(&t.path().join(name), 8, 6, v);
    }
    std::fs::write(t.path().join("notes.txt"), "shot notes").unwrap();
    let notes = CollectNotes::default();
    let c = clip::load(t.path(), &LoadOptions::default(), &notes).unwrap();
    let names: Vec<_> = c
        .paths
        .iter()
        .map(|p| p.file_name().unwrap().to_str().unwrap().to_string())
        .collect();
    assert_eq!(names, ["f1.png", "f2.png", "f3.png", "f9.png", "f10.png"]);
    assert_eq!((c.width, c.height), (8, 6));
    // sRGB 128/255 is 0.21586 in linear light (IEC 61966-2-1 tables).
    assert!((c.frames[3][[2, 3, 1]] - 0.215_861).abs() < 1e-5);
    let n = notes.notes.lock().unwrap();
    assert!(n.iter().any(|m| m.contains("notes.txt")), "{n:?}");
}

#[test]
fn sixteen_bit_png_tiff_jpeg_and_exr_all_load() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    let p16 = image::ImageBuffer::<image::Rgb<u16>, _>::from_pixel(
        4,
        4,
        image::Rgb([32768u16, 0, 65535]),
    );
    image::DynamicImage::ImageRgb16(p16)
        .save(d.join("a1.png"))
        .unwrap();
    write_gray_png(&d.join("a2.tif"), 4, 4, 255);
    image::RgbImage::from_pixel(4, 4, image::Rgb([255, 255, 255]))
        .save(d.join("a3.jpg"))
        .unwrap();
    let exr = image::Rgb32FImage::from_pixel(4, 4, image::Rgb([0.25f32, 2.0, 0.0]));
    image::DynamicImage::ImageRgb32F(exr)
        .save(d.join("a4.exr"))
        .unwrap();
    let c = clip::load(d, &LoadOptions::default(), &NoProgress).unwrap();
    // 16-bit: 32768/65535 decoded through the sRGB curve.
    let v = 32768.0f32 / 65535.0;
    let lin = ((v + 0.055) / 1.055).powf(2.4);
    assert!((c.frames[0][[1, 1, 0]] - lin).abs() < 1e-5);
    assert!((c.frames[0][[1, 1, 2]] - 1.0).abs() < 1e-6);
    assert!((c.frames[1][[0, 0, 0]] - 1.0).abs() < 1e-6);
    assert!(c.frames[2][[0, 0, 0]] > 0.98);
    // EXR is linear already: values pass through, above 1 too.
    assert_eq!(c.frames[3][[2, 2, 0]], 0.25);
    assert_eq!(c.frames[3][[2, 2, 1]], 2.0);
}

#[test]
fn a_frame_range_selects_by_frame_number() {
    let t = tempfile::tempdir().unwrap();
    let names: Vec<String> = (1..=8).map(|i| format!("{i:05}.png")).collect();
    clip_of(
        t.path(),
        &names.iter().map(|s| s.as_str()).collect::<Vec<_>>(),
        4,
        4,
    );
    let opts = LoadOptions {
        range: Some("3-6".parse().unwrap()),
        ..Default::default()
    };
    let c = clip::load(t.path(), &opts, &NoProgress).unwrap();
    let got: Vec<_> = c
        .paths
        .iter()
        .map(|p| clip::frame_number(p).unwrap())
        .collect();
    assert_eq!(got, [3, 4, 5, 6]);
    let opts = LoadOptions {
        range: Some("3-5".parse().unwrap()),
        ..Default::default()
    };
    assert!(matches!(
        clip::load(t.path(), &opts, &NoProgress),
        Err(ClipError::TooFewFrames { count: 3, .. })
    ));
}

#[test]
fn three_frames_is_an_error_quoting_the_paper() {
    let t = tempfile::tempdir().unwrap();
    clip_of(t.path(), &["a.png", "b.png", "c.png"], 4, 4);
    let e = clip::load(t.path(), &LoadOptions::default(), &NoProgress).unwrap_err();
    let m = e.to_string();
    assert!(
        m.contains("3 frame(s)") && m.contains("more than three frames"),
        "{m}"
    );
}

#[test]
fn frames_of_different_sizes_name_the_odd_one() {
    let t = tempfile::tempdir().unwrap();
    clip_of(t.path(), &["a1.png", "a2.png", "a3.png"], 6, 4);
    write_gray_png(&t.path().join("a4.png"), 6, 5, 0);
    let m = clip::load(t.path(), &LoadOptions::default(), &NoProgress)
        .unwrap_err()
        .to_string();
    assert!(
        m.contains("a4.png") && m.contains("6×5") && m.contains("6×4"),
        "{m}"
    );
}

#[test]
fn a_truncated_frame_is_named_as_corrupt() {
    let t = tempfile::tempdir().unwrap();
    clip_of(t.path(), &["a1.png", "a2.png", "a3.png", "a4.png"], 32, 32);
    let p = t.path().join("a3.png");
    let b = std::fs::read(&p).unwrap();
    std::fs::write(&p, &b[..b.len() / 2]).unwrap();
    let e = clip::load(t.path(), &LoadOptions::default(), &NoProgress).unwrap_err();
    let m = e.to_string();
    assert!(
        m.contains("a3.png") && m.contains("corrupt or truncated"),
        "{m}"
    );
}

#[test]
fn an_unsupported_format_is_named() {
    let t = tempfile::tempdir().unwrap();
    clip_of(t.path(), &["a1.png", "a2.png", "a3.png"], 4, 4);
    // A GIF (not a frame format rainbake reads) saved with a .png name.
    let gif: &[u8] =
        b"GIF89a\x01\x00\x01\x00\x00\x00\x00,\x00\x00\x00\x00\x01\x00\x01\x00\x00\x02\x00;";
    std::fs::write(t.path().join("a4.png"), gif).unwrap();
    let m = clip::load(t.path(), &LoadOptions::default(), &NoProgress)
        .unwrap_err()
        .to_string();
    assert!(
        m.contains("a4.png") && m.contains("not a supported image format"),
        "{m}"
    );
}

#[test]
fn an_oversized_frame_is_refused_from_its_header() {
    let t = tempfile::tempdir().unwrap();
    clip_of(t.path(), &["a1.png", "a2.png", "a3.png"], 4, 4);
    std::fs::write(t.path().join("a4.png"), png_header(10_000, 10_000)).unwrap();
    let e = clip::load(t.path(), &LoadOptions::default(), &NoProgress).unwrap_err();
    assert!(
        matches!(
            &e,
            ClipError::Image(ImageIoError::TooLarge {
                width: 10_000,
                height: 10_000,
                ..
            })
        ),
        "{e}"
    );
    assert!(e.to_string().contains("a4.png"));
    // The same limit holds when reading one image directly.
    let r = rainbake::imageio::read_rgb(
        &t.path().join("a4.png"),
        Default::default(),
        DecodeLimits::default(),
    );
    assert!(matches!(r, Err(ImageIoError::TooLarge { .. })));
}

#[test]
fn nan_inside_an_exr_frame_is_an_error() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    for i in 0..4 {
        let mut img = image::Rgb32FImage::from_pixel(4, 4, image::Rgb([0.5f32, 0.5, 0.5]));
        if i == 2 {
            img.put_pixel(1, 1, image::Rgb([f32::NAN, f32::INFINITY, 0.0]));
        }
        image::DynamicImage::ImageRgb32F(img)
            .save(d.join(format!("e{i}.exr")))
            .unwrap();
    }
    let m = clip::load(d, &LoadOptions::default(), &NoProgress)
        .unwrap_err()
        .to_string();
    assert!(m.contains("e2.exr") && m.contains("NaN or infinite"), "{m}");
}

#[test]
fn a_missing_folder_is_named() {
    let m = clip::load(
        Path::new("/no/such/clip"),
        &LoadOptions::default(),
        &NoProgress,
    )
    .unwrap_err()
    .to_string();
    assert!(m.contains("/no/such/clip"), "{m}");
}
