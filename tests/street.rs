//! The street sample (`data/scene-street.toml`, the README's render): its data agree with
//! the camera the scene states, and the scene renders rain that a fast shutter makes
//! visible. Expected values come from the scene's own numbers through the pinhole model,
//! the CIE overcast sky and the physical opacity rule, computed here; the scene is read
//! with the `toml` crate, not with rainbake's parser.

mod common;

use common::{grey_test_pack, rainbake};
use std::path::PathBuf;

fn data() -> PathBuf {
    common::repo().join("data")
}

fn scene() -> toml::Table {
    std::fs::read_to_string(data().join("scene-street.toml"))
        .unwrap()
        .parse()
        .unwrap()
}

fn num(t: &toml::Table, table: &str, key: &str) -> f64 {
    let mut v = &toml::Value::Table(t.clone());
    for part in table.split('.').chain([key]) {
        v = &v[part];
    }
    v.as_float()
        .or_else(|| v.as_integer().map(|i| i as f64))
        .unwrap()
}

fn srgb_to_linear(v: f64) -> f64 {
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

#[test]
fn street_depth_is_the_road_the_scene_stands_on() {
    let s = scene();
    let (w, h) = (num(&s, "camera", "width"), num(&s, "camera", "height"));
    let f = 0.5 * w / (num(&s, "camera", "hfov_deg").to_radians() / 2.0).tan();
    let pitch = num(&s, "camera.pose", "pitch_deg").to_radians();
    // The splashes land on the road, so their plane is the road the depth map holds.
    let height = num(&s, "effects.splatter", "height");
    let scale = num(&s, "depth", "scale");
    let depth = image::open(data().join("street/depth.png"))
        .unwrap()
        .to_luma16();
    assert_eq!((depth.width() as f64, depth.height() as f64), (w, h));
    for py in (0..h as u32).step_by(17) {
        for px in (0..w as u32).step_by(23) {
            // A pixel's ray (x/f, y/f, −1) in the camera frame (y up); pitched by `pitch`
            // about x, its upward component is y·cos p + sin p, and it meets the road
            // `height` below after t = height / −up, which is the camera depth itself
            // (the ray's component along the view axis is 1).
            let y = -(py as f64 + 0.5 - 0.5 * h) / f;
            let up = y * pitch.cos() + pitch.sin();
            assert!(up < 0.0, "pixel ({px}, {py}) sees above the road");
            let expected = height / -up;
            let stored = depth.get_pixel(px, py)[0] as f64 * scale;
            assert!(
                (stored - expected).abs() <= 0.5e-3 + 1e-9,
                "({px}, {py}): {stored} m stored, {expected} m on the road"
            );
        }
    }
}

#[test]
fn street_sky_is_as_bright_as_the_plate_road_says() {
    let sky = image::open(data().join("street/sky.hdr"))
        .unwrap()
        .to_rgb32f();
    let (pw, ph) = (sky.width(), sky.height());
    let row = |r: u32| sky.get_pixel(pw / 2, r)[1] as f64;
    // CIE overcast: L(θ) = L_z (1 + 2 cos θ) / 3 at the row's centre latitude.
    let lat = |r: u32| (0.5 - (r as f64 + 0.5) / ph as f64) * std::f64::consts::PI;
    let zenith = row(0) * 3.0 / (1.0 + 2.0 * lat(0).sin());
    for r in 0..ph / 2 {
        let expected = zenith * (1.0 + 2.0 * lat(r).sin()) / 3.0;
        // Radiance RGBE keeps 8 bits of mantissa: 1/128 relative at worst, 1/256 typical.
        assert!(
            (row(r) - expected).abs() <= expected / 100.0,
            "sky row {r}: {} against {expected}",
            row(r)
        );
    }
    // Below the horizon: a Lambertian road of albedo ρ under that sky has radiance
    // ρ E / π = ρ (7/9) L_z; it must be the plate's own road, in linear light.
    let ground = row(ph - 1);
    let plate = image::open(data().join("street/plate.png"))
        .unwrap()
        .to_rgb8();
    let (w, h) = (plate.width(), plate.height());
    let (mut sum, mut n) = (0.0, 0.0);
    for y in h / 3..h - 20 {
        for x in 40..w - 40 {
            for c in 0..3 {
                sum += srgb_to_linear(plate.get_pixel(x, y)[c] as f64 / 255.0);
                n += 1.0;
            }
        }
    }
    let road = sum / n;
    assert!(
        (ground - road).abs() <= road * 0.01,
        "ground radiance {ground}, plate road {road}"
    );
    let albedo = ground / (7.0 / 9.0 * zenith);
    assert!(
        (0.1..=0.2).contains(&albedo),
        "the road's albedo {albedo} is not asphalt's"
    );
}

#[test]
fn street_scene_renders_visible_streaks_at_its_shutter() {
    let dir = tempfile::tempdir().unwrap();
    let pack_path = dir.path().join("p.rainpack");
    grey_test_pack(8).save(&pack_path).unwrap();
    // The scene without its splashes (opaque water on the road, drawn into the same rain
    // layer), its paths made absolute so it can be read from the temporary folder.
    let mut s = scene();
    s["effects"].as_table_mut().unwrap().remove("splatter");
    let street = data().join("street");
    s["lighting"]["env"] = street.join("sky.hdr").to_str().unwrap().into();
    s["plate"]["frames"] = street.join("plate.png").to_str().unwrap().into();
    s["depth"]["image"] = street.join("depth.png").to_str().unwrap().into();
    let scene_path = dir.path().join("street.toml");
    std::fs::write(&scene_path, toml::to_string(&s).unwrap()).unwrap();
    let (out, alpha) = (dir.path().join("frames"), dir.path().join("alpha"));
    let (code, _, err) = rainbake(&[
        "render".as_ref(),
        pack_path.as_os_str(),
        "--scene".as_ref(),
        scene_path.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--alpha".as_ref(),
        alpha.as_os_str(),
        "--device".as_ref(),
        "cpu".as_ref(),
        "--frames".as_ref(),
        "0-0".as_ref(),
        "-q".as_ref(),
    ]);
    assert_eq!(code, 0, "{err}");
    let a = image::open(alpha.join("alpha_00000.png"))
        .unwrap()
        .to_luma16();
    assert_eq!((a.width(), a.height()), (640, 360));
    let peak = a.pixels().map(|p| p[0]).max().unwrap() as f64 / 65535.0;
    // A streak's mean α is (π/4)·D/(v·T + D) whatever its distance. For the scene's largest
    // drops (4 mm, terminal speed 9.65 − 10.3·e^(−0.6·4) ≈ 8.7 m/s, Atlas) at its shutter,
    // that is the brightest any streak is on average; its core is brighter than its mean
    // (the matte tapers across and along), and a few streaks overlap, but not by more than
    // a small factor. The matte's own opacity (the paper's rule) would put α near 1; a
    // 1/60 s shutter would put the whole layer near 0.05.
    let s = scene();
    let t = num(&s, "camera", "exposure_s");
    let d_max = 4e-3;
    let v = 9.65 - 10.3 * (-0.6f64 * 4.0).exp();
    let mean_alpha = std::f64::consts::FRAC_PI_4 * d_max / (v * t + d_max);
    assert!(
        (0.5 * mean_alpha..=2.5 * mean_alpha).contains(&peak),
        "the rain layer peaks at {peak}; a 4 mm drop's streak averages {mean_alpha}"
    );
}
