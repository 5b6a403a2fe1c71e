//! `extract --derained DIR` (docs/math.md §18): every frame with its rain removed, scored
//! per frame against the sample clips' true background (data/truth/, drawn independently of
//! rainbake; the scenes are static, so each clean frame is that background), with the rainy
//! frames as the baseline. Whole and tiled (`--tile 64`) extractions alike.

mod common;

use common::{psnr, rainbake, repo};
use rainbake::imageio::{self, DecodeLimits, Encoding};

fn read(p: &std::path::Path) -> ndarray::Array3<f32> {
    imageio::read_rgb(p, Encoding::Linear, DecodeLimits::default()).unwrap()
}

fn check(name: &str, extra: &[&str], min_gain_db: f64) {
    let tmp = tempfile::tempdir().unwrap();
    let clip = repo().join("data").join(name);
    let out = tmp.path().join("derained");
    let pack = tmp.path().join("p.rainpack");
    let mut args: Vec<&std::ffi::OsStr> = vec![
        "extract".as_ref(),
        clip.as_os_str(),
        "-o".as_ref(),
        pack.as_os_str(),
        "--derained".as_ref(),
        out.as_os_str(),
        "-q".as_ref(),
    ];
    args.extend(extra.iter().map(|s| std::ffi::OsStr::new(*s)));
    let (code, _, err) = rainbake(&args);
    assert_eq!(code, 0, "{err}");
    let truth = read(&repo().join("data/truth").join(name).join("background.png"));
    let mut gains = Vec::new();
    for k in 1..=20 {
        let rainy = read(&clip.join(format!("frame_{k:04}.png")));
        let clean = read(&out.join(format!("derained_frame_{k:04}.png")));
        let (before, after) = (psnr(&rainy, &truth), psnr(&clean, &truth));
        assert!(
            after > before,
            "{name} {extra:?} frame {k}: derained {after:.2} dB, rainy {before:.2} dB"
        );
        gains.push(after - before);
    }
    let mean = gains.iter().sum::<f64>() / gains.len() as f64;
    let worst = gains.iter().copied().fold(f64::INFINITY, f64::min);
    println!(
        "{name} {extra:?}: PSNR gain over the rainy frames: mean {mean:.2} dB, worst {worst:.2} dB"
    );
    assert!(
        worst >= min_gain_db,
        "{name} {extra:?}: worst gain {worst:.2} dB"
    );
}

#[test]
fn derained_heavy_rain_frames_come_close_to_the_true_background() {
    check("sample-clip", &[], 20.0);
    check("sample-clip", &["--tile", "64"], 20.0);
}

#[test]
fn derained_light_rain_frames_come_close_to_the_true_background() {
    check("sample-clip-light", &[], 15.0);
    check("sample-clip-light", &["--tile", "64"], 15.0);
}
