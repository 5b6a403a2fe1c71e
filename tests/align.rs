//! Camera drift (src/bake/align.rs): shifts applied by hand are measured back, and a
//! panned clip still extracts.

mod common;

use ndarray::Array3;
use rainbake::bake::align::{align, estimate_shifts, translate};

/// A real photograph (the sample clip's clean background: scikit-image's "chelsea", CC0),
/// whose broad spectrum is what phase correlation relies on.
fn photo() -> Array3<f32> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/truth/sample-clip/background.png");
    rainbake::imageio::read_rgb(
        &path,
        rainbake::imageio::Encoding::Linear,
        rainbake::imageio::DecodeLimits::default(),
    )
    .expect("sample background")
}

/// The photo moved so that its content sits at reference position + d (pixel x shows the
/// scene point x − d), bilinear, border extended.
fn moved(img: &Array3<f32>, d: [f64; 2]) -> Array3<f32> {
    translate(img, [-d[0], -d[1]])
}

/// Each f × f block averaged into one pixel.
fn binned(img: &Array3<f32>, f: usize) -> Array3<f32> {
    let (h, w, c) = img.dim();
    Array3::from_shape_fn((h / f, w / f, c), |(y, x, ch)| {
        let mut acc = 0.0f32;
        for dy in 0..f {
            for dx in 0..f {
                acc += img[[y * f + dy, x * f + dx, ch]];
            }
        }
        acc / (f * f) as f32
    })
}

#[test]
fn known_translations_are_measured_to_a_tenth_of_a_pixel_on_binned_frames() {
    let img = photo();
    // Sub-pixel shifts made the way a camera makes them: the photo moved by whole pixels,
    // then each 4 × 4 block averaged into one pixel, so a move of n pixels is exactly n/4.
    let truth = [
        [0.0, 0.0],
        [3.0, -2.0],
        [-1.5, 0.25],
        [0.75, 4.5],
        [-7.0, -3.25],
    ];
    let frames: Vec<Array3<f32>> = truth
        .iter()
        .map(|&d| binned(&moved(&img, [4.0 * d[0], 4.0 * d[1]]), 4))
        .collect();
    let shifts = estimate_shifts(&frames, 0);
    for (s, d) in shifts.iter().zip(&truth) {
        assert!(
            (s.px[0] - d[0]).abs() < 0.1 && (s.px[1] - d[1]).abs() < 0.1,
            "measured {:?}, applied {d:?}",
            s.px
        );
    }
    assert!(
        shifts[0].peak > 0.99,
        "self-correlation peak {}",
        shifts[0].peak
    );
}

#[test]
fn aligned_frames_match_the_reference_away_from_the_border() {
    let img = photo();
    let (h, w, _) = img.dim();
    let truth = [[0.0, 0.0], [2.5, -1.0], [-3.0, 2.0], [1.0, 1.0]];
    let frames: Vec<Array3<f32>> = truth.iter().map(|&d| moved(&img, d)).collect();
    let shifts = estimate_shifts(&frames, 0);
    let out = align(&frames, &shifts);
    let interior_mad = |f: &Array3<f32>| {
        let mut acc = 0.0f64;
        let mut n = 0usize;
        for y in 6..h - 6 {
            for x in 6..w - 6 {
                for c in 0..3 {
                    acc += (f[[y, x, c]] - frames[0][[y, x, c]]).abs() as f64;
                    n += 1;
                }
            }
        }
        acc / n as f64
    };
    for k in 1..frames.len() {
        let (before, after) = (interior_mad(&frames[k]), interior_mad(&out[k]));
        // Two bilinear resamplings blur a little, but the misregistration they remove is
        // several times larger.
        assert!(
            after < 0.25 * before,
            "frame {k}: mean |difference| {after} after alignment, {before} before"
        );
    }
}

#[test]
fn translate_by_whole_pixels_moves_values_exactly() {
    let img = Array3::from_shape_fn((5, 6, 1), |(y, x, _)| (10 * y + x) as f32);
    let out = translate(&img, [2.0, -1.0]);
    // out(x, y) = img(x + 2, y − 1), border extended.
    assert_eq!(out[[3, 1, 0]], img[[2, 3, 0]]);
    assert_eq!(out[[0, 0, 0]], img[[0, 2, 0]]);
    assert_eq!(out[[4, 5, 0]], img[[3, 5, 0]]);
}
