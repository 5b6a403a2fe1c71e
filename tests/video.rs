//! Footage as users have it: video files read through ffmpeg. The tests make their own
//! videos with the ffmpeg program (scripts/test.sh installs it) from the sample clip and
//! from 16-bit frames they write, then hold rainbake's decode to the frames that went in:
//! exactly for a lossless codec, and within each lossy codec's known loss.

mod common;

use common::rainbake;
use rainbake::clip::{self, FrameRange, LoadOptions};
use rainbake::imageio::Encoding;
use rainbake::progress::NoProgress;
use std::path::{Path, PathBuf};
use std::process::Command;

fn sample_clip() -> PathBuf {
    common::repo().join("data/sample-clip")
}

/// Runs ffmpeg quietly; the tests need it (scripts/test.sh installs the package).
fn ffmpeg(args: &[&str]) {
    let out = Command::new("ffmpeg")
        .args(["-v", "error", "-y"])
        .args(args)
        .output()
        .expect("the ffmpeg program (scripts/test.sh installs it: apt install ffmpeg)");
    assert!(
        out.status.success(),
        "ffmpeg {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Encodes the sample clip's 20 PNG frames into `path` with these codec arguments.
fn encode_sample(path: &Path, codec: &[&str]) {
    let pattern = sample_clip().join("frame_%04d.png");
    let mut args = vec![
        "-framerate",
        "24",
        "-start_number",
        "1",
        "-i",
        pattern.to_str().unwrap(),
    ];
    args.extend_from_slice(codec);
    args.push(path.to_str().unwrap());
    ffmpeg(&args);
}

fn encoded() -> LoadOptions {
    LoadOptions {
        encoding: Encoding::Encoded,
        ..Default::default()
    }
}

/// PSNR (dB, peak 1) of a clip's frames against the sample clip's PNG frames, both in the
/// stored (encoded) values.
fn psnr_against_sample(video: &Path) -> f64 {
    let theirs = clip::load(&sample_clip(), &encoded(), &NoProgress).unwrap();
    let ours = clip::load(video, &encoded(), &NoProgress).unwrap();
    assert_eq!(ours.len(), theirs.len());
    assert_eq!((ours.width, ours.height), (theirs.width, theirs.height));
    let (mut se, mut n) = (0.0f64, 0.0f64);
    for (a, b) in ours.frames.iter().zip(&theirs.frames) {
        for (x, y) in a.iter().zip(b.iter()) {
            se += ((x - y) as f64).powi(2);
            n += 1.0;
        }
    }
    10.0 * (n / se).log10()
}

#[test]
fn a_lossless_16_bit_video_decodes_to_the_exact_samples() {
    let dir = tempfile::tempdir().unwrap();
    // 16-bit frames whose codes are not multiples of 257, so an 8-bit path would show.
    let (w, h) = (64u32, 48u32);
    let code =
        |k: u32, x: u32, y: u32, c: u32| ((x * 977 + y * 613 + c * 331 + k * 1031) % 65536) as u16;
    for k in 0..5u32 {
        let img = image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_fn(w, h, |x, y| {
            image::Rgb([code(k, x, y, 0), code(k, x, y, 1), code(k, x, y, 2)])
        });
        img.save(dir.path().join(format!("f_{k}.png"))).unwrap();
    }
    let video = dir.path().join("lossless.mkv");
    let pattern = dir.path().join("f_%d.png");
    ffmpeg(&[
        "-framerate",
        "25",
        "-i",
        pattern.to_str().unwrap(),
        "-c:v",
        "ffv1",
        "-pix_fmt",
        "gbrp16le",
        video.to_str().unwrap(),
    ]);
    let source = clip::open(&video, &encoded()).unwrap();
    assert_eq!(source.len(), 5);
    assert_eq!(source.size(), (w as usize, h as usize));
    let c = clip::load_source(source.as_ref(), &encoded(), &NoProgress).unwrap();
    // One frame at a time (as a plate is read): in order, the decoder is continued; out of
    // order, it starts again at the frame asked for. Either way, the same samples.
    let limits = rainbake::imageio::DecodeLimits::default();
    for k in [3usize, 4, 1, 2, 4] {
        let one = source.read(k, Encoding::Encoded, limits).unwrap();
        assert_eq!(one, c.frames[k], "frame {k} read alone");
    }
    for (k, frame) in c.frames.iter().enumerate() {
        for ((y, x, ch), v) in frame.indexed_iter() {
            let want = code(k as u32, x as u32, y as u32, ch as u32) as f32 / 65535.0;
            assert_eq!(*v, want, "frame {k} ({x}, {y}) channel {ch}");
        }
    }
}

#[test]
fn h264_and_10_bit_prores_decode_within_their_codecs_loss() {
    let dir = tempfile::tempdir().unwrap();
    // 8-bit H.264 at CRF 18 with 4:2:0 chroma: visually lossless, but the thin rain
    // streaks lose colour resolution; 30 dB is a safe floor for it on this clip.
    let h264 = dir.path().join("clip.mp4");
    encode_sample(
        &h264,
        &["-c:v", "libx264", "-crf", "18", "-pix_fmt", "yuv420p"],
    );
    let p = psnr_against_sample(&h264);
    assert!(p >= 30.0, "H.264: {p:.2} dB");
    // 10-bit ProRes 422 HQ: intra-only, near-lossless; 4:2:2 chroma still costs a little.
    let prores = dir.path().join("clip.mov");
    encode_sample(
        &prores,
        &[
            "-c:v",
            "prores_ks",
            "-profile:v",
            "3",
            "-pix_fmt",
            "yuv422p10le",
        ],
    );
    let q = psnr_against_sample(&prores);
    eprintln!("round trip against the PNG frames: H.264 {p:.2} dB, ProRes 10-bit {q:.2} dB");
    assert!(q >= 35.0 && q > p, "ProRes: {q:.2} dB (H.264 {p:.2} dB)");
}

#[test]
fn extract_reads_a_video_and_its_frame_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("shot.mkv");
    encode_sample(&video, &["-c:v", "ffv1", "-pix_fmt", "bgr0"]);
    let pack = dir.path().join("shot.rainpack");
    let report = dir.path().join("r.json");
    let (code, _, err) = rainbake(&[
        "extract".as_ref(),
        video.as_os_str(),
        "-o".as_ref(),
        pack.as_os_str(),
        "--report".as_ref(),
        report.as_os_str(),
        "--frames".as_ref(),
        "4-15".as_ref(),
        "-q".as_ref(),
    ]);
    assert_eq!(code, 0, "{err}");
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(r["frames"], 12, "frames 4 to 15 inclusive");
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(pack.join("manifest.json")).unwrap()).unwrap();
    let v = &m["source"]["video"];
    assert_eq!(v["codec"], "ffv1", "{v}");
    assert!(v["container"].as_str().unwrap().contains("matroska"), "{v}");
    assert_eq!(
        (v["first_frame"].as_u64(), v["last_frame"].as_u64()),
        (Some(4), Some(15))
    );
    assert_eq!(v["fps"].as_f64(), Some(24.0));
    assert_eq!(m["source"]["frames"][0], "frame_00004");
    // The same range of the folder (1-based names: frame_0005 … frame_0016 are video frames
    // 4 … 15) solves to the same direction: the lossless video holds the same pixels.
    let folder = clip::load(
        &sample_clip(),
        &LoadOptions {
            range: Some(FrameRange { first: 5, last: 16 }),
            ..Default::default()
        },
        &NoProgress,
    )
    .unwrap();
    let from_video = clip::load(
        &video,
        &LoadOptions {
            range: Some(FrameRange { first: 4, last: 15 }),
            ..Default::default()
        },
        &NoProgress,
    )
    .unwrap();
    assert_eq!(folder.frames, from_video.frames);
    // Frames beyond the video are an error naming the file and its frame count.
    let (code, _, err) = rainbake(&[
        "extract".as_ref(),
        video.as_os_str(),
        "-o".as_ref(),
        dir.path().join("x.rainpack").as_os_str(),
        "--frames".as_ref(),
        "30-40".as_ref(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("shot.mkv") && err.contains("20 frames"),
        "{err}"
    );
}

#[test]
fn a_damaged_video_or_a_missing_ffmpeg_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("clip.mp4");
    encode_sample(
        &video,
        &["-c:v", "libx264", "-crf", "18", "-pix_fmt", "yuv420p"],
    );
    let bytes = std::fs::read(&video).unwrap();
    // Not a video at all, under a video's name.
    let junk = dir.path().join("junk.mov");
    std::fs::write(&junk, b"this is not a QuickTime file").unwrap();
    // The first third of a real file: the header survives, most frames do not.
    let cut = dir.path().join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    for bad in [&junk, &cut] {
        let (code, _, err) = rainbake(&[
            "extract".as_ref(),
            bad.as_os_str(),
            "-o".as_ref(),
            dir.path().join("p.rainpack").as_os_str(),
        ]);
        assert_eq!(code, 2, "{}: {err}", bad.display());
        let name = bad.file_name().unwrap().to_str().unwrap();
        assert!(err.contains(name), "{err}");
        assert!(!dir.path().join("p.rainpack").exists());
    }
    // Without ffmpeg on PATH: the error names the program and how to install it, and a
    // folder of frames still works.
    let empty = tempfile::tempdir().unwrap();
    let run = |input: &Path, out: &str| {
        Command::new(env!("CARGO_BIN_EXE_rainbake"))
            .args(["extract".as_ref(), input.as_os_str(), "-o".as_ref()])
            .arg(dir.path().join(out))
            .arg("-q")
            .env("PATH", empty.path())
            .output()
            .unwrap()
    };
    let o = run(&video, "v.rainpack");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("ffmpeg") && err.contains("apt install ffmpeg"),
        "{err}"
    );
    let o = run(&sample_clip(), "f.rainpack");
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn a_video_plate_renders_like_the_folder_it_was_made_from() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("plate.mkv");
    encode_sample(&video, &["-c:v", "ffv1", "-pix_fmt", "bgr0"]);
    let pack = dir.path().join("p.rainpack");
    common::grey_test_pack(8).save(&pack).unwrap();
    let scene = dir.path().join("s.toml");
    std::fs::write(
        &scene,
        "[camera]\nwidth = 320\nheight = 240\nhfov_deg = 36\n[rain]\ncount = 3000\n[plate]\ncolor = [0.1, 0.1, 0.1]\n",
    )
    .unwrap();
    let render = |plate: &Path, out: &str, frames: &str| {
        rainbake(&[
            "render".as_ref(),
            pack.as_os_str(),
            "--scene".as_ref(),
            scene.as_os_str(),
            "--plate".as_ref(),
            plate.as_os_str(),
            "--out".as_ref(),
            dir.path().join(out).as_os_str(),
            "--device".as_ref(),
            "cpu".as_ref(),
            "--frames".as_ref(),
            frames.as_ref(),
            "-q".as_ref(),
        ])
    };
    for (plate, out) in [(&video, "from_video"), (&sample_clip(), "from_folder")] {
        let (code, _, err) = render(plate, out, "17-19");
        assert_eq!(code, 0, "{err}");
    }
    let (a, b) = (
        dir.path().join("from_video"),
        dir.path().join("from_folder"),
    );
    for k in 17..=19 {
        let name = format!("frame_{k:05}.png");
        assert_eq!(
            std::fs::read(a.join(&name)).unwrap(),
            std::fs::read(b.join(&name)).unwrap(),
            "{name}"
        );
    }
    // The plate's 20 frames are its limit, for a video as for a folder.
    let (code, _, err) = render(&video, "x", "18-20");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("20 frames"), "{err}");
}

#[test]
fn render_encodes_an_h264_preview_of_its_frames() {
    let dir = tempfile::tempdir().unwrap();
    let pack = dir.path().join("p.rainpack");
    common::grey_test_pack(8).save(&pack).unwrap();
    let scene = dir.path().join("s.toml");
    std::fs::write(
        &scene,
        "[camera]\nwidth = 320\nheight = 240\nhfov_deg = 36\nfps = 30\nexposure_s = 0.004\n\
         [rain]\ncount = 20000\n[plate]\ncolor = [0.05, 0.06, 0.08]\n",
    )
    .unwrap();
    let (out, preview) = (dir.path().join("frames"), dir.path().join("rain.mp4"));
    let args = |preview: &Path| {
        vec![
            "render".into(),
            pack.clone().into_os_string(),
            "--scene".into(),
            scene.clone().into_os_string(),
            "--out".into(),
            out.clone().into_os_string(),
            "--device".into(),
            "cpu".into(),
            "--frames".into(),
            "0-5".into(),
            "--preview".into(),
            preview.as_os_str().to_owned(),
            "-q".into(),
        ]
    };
    let a = args(&preview);
    let refs: Vec<&std::ffi::OsStr> = a.iter().map(|s| s.as_os_str()).collect();
    let (code, _, err) = rainbake(&refs);
    assert_eq!(code, 0, "{err}");
    // The preview holds the six frames at the scene's rate, and decodes (through rainbake's
    // own video reader) to the PNG frames within H.264's loss at CRF 18.
    let source = clip::open(&preview, &encoded()).unwrap();
    assert_eq!((source.len(), source.size()), (6, (320, 240)));
    let c = clip::load_source(source.as_ref(), &encoded(), &NoProgress).unwrap();
    assert_eq!(c.video.as_ref().unwrap().fps, 30.0);
    let (mut se, mut n) = (0.0f64, 0.0f64);
    for (k, frame) in c.frames.iter().enumerate() {
        let png = image::open(out.join(format!("frame_{k:05}.png")))
            .unwrap()
            .to_rgb8();
        for ((y, x, ch), v) in frame.indexed_iter() {
            let want = png.get_pixel(x as u32, y as u32)[ch] as f64 / 255.0;
            se += (*v as f64 - want).powi(2);
            n += 1.0;
        }
    }
    let psnr = 10.0 * (n / se).log10();
    assert!(psnr >= 30.0, "preview against the frames: {psnr:.2} dB");
    // Without ffmpeg the render is refused before its first frame, naming the program.
    let empty = tempfile::tempdir().unwrap();
    let other = dir.path().join("other.mp4");
    let o = Command::new(env!("CARGO_BIN_EXE_rainbake"))
        .args(args(&other))
        .env("PATH", empty.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("ffmpeg") && !other.exists(), "{err}");
}
