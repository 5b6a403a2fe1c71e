//! Frames asked for by timecode, and the command line's own manners: every option's
//! default in the help, "1 frame" in the singular, and no loader complaint about
//! XDG_RUNTIME_DIR among rainbake's messages. The videos are made here with the ffmpeg
//! program (as tests/video.rs makes them) from the sample clip, losslessly, so a frame
//! picked by timecode can be held to the PNG it was encoded from.

mod common;

use common::rainbake;
use rainbake::clip::{self, FrameRange, FrameSpan, LoadOptions};
use rainbake::progress::NoProgress;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;

fn sample_clip() -> PathBuf {
    common::repo().join("data/sample-clip")
}

/// The sample clip's 20 frames played three times (60 frames, 2.5 s at 24 fps) into a
/// lossless FFV1 Matroska file, with `extra` (a `-timecode`) before the output: frame n of
/// the video is the sample's `frame_{n % 20 + 1:04}.png`.
fn looped_video(path: &Path, extra: &[&str]) {
    let pattern = sample_clip().join("frame_%04d.png");
    let out = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-stream_loop", "2", "-framerate", "24"])
        .args(["-start_number", "1", "-i"])
        .arg(&pattern)
        .args(["-c:v", "ffv1", "-pix_fmt", "bgr0"])
        .args(extra)
        .arg(path)
        .output()
        .expect("the ffmpeg program (scripts/test.sh installs it: apt install ffmpeg)");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The sample-clip PNG that video frame `n` was encoded from.
fn source_frame(n: u64) -> PathBuf {
    sample_clip().join(format!("frame_{:04}.png", n % 20 + 1))
}

fn span(s: &str) -> FrameSpan {
    s.parse().unwrap()
}

/// Frames `range` of `video`, decoded, against the PNGs they were made from.
fn assert_frames_are_the_sources(video: &Path, range: FrameRange) {
    let opts = LoadOptions {
        range: Some(range),
        ..Default::default()
    };
    let got = clip::load(video, &opts, &NoProgress).unwrap();
    assert_eq!(got.len() as u64, range.last - range.first + 1);
    for (k, frame) in got.frames.iter().enumerate() {
        let n = range.first + k as u64;
        let want = rainbake::imageio::read_rgb(
            &source_frame(n),
            rainbake::imageio::Encoding::Linear,
            Default::default(),
        )
        .unwrap();
        assert_eq!(frame, &want, "video frame {n}");
    }
}

#[test]
fn a_timecode_range_picks_the_frames_its_numbers_pick() {
    let dir = tempfile::tempdir().unwrap();
    let with = dir.path().join("tc.mkv");
    let without = dir.path().join("plain.mkv");
    looped_video(&with, &["-timecode", "01:00:00:00"]);
    looped_video(&without, &[]);
    // 24 fps from 01:00:00:00: one second in is frame 24, two seconds frame 48.
    let r = clip::resolve_span(&with, &span("01:00:01:00-01:00:02:00")).unwrap();
    assert_eq!(
        r.range,
        FrameRange {
            first: 24,
            last: 48
        }
    );
    assert_eq!(r.note, None);
    let r = clip::resolve_span(&with, &span("01:00:00:05-01:00:00:09")).unwrap();
    assert_eq!(r.range, FrameRange { first: 5, last: 9 });
    // Without a start timecode the count starts at the first frame, and a note says so.
    let r = clip::resolve_span(&without, &span("00:00:01:00-00:00:02:00")).unwrap();
    assert_eq!(
        r.range,
        FrameRange {
            first: 24,
            last: 48
        }
    );
    let note = r.note.expect("a note");
    assert!(
        note.contains("plain.mkv") && note.contains("00:00:00:00"),
        "{note}"
    );
    assert_frames_are_the_sources(&without, r.range);
    // Frame numbers pass through untouched, on any source.
    let numbers = clip::resolve_span(&sample_clip(), &span("3-7")).unwrap();
    assert_eq!(numbers.range, FrameRange { first: 3, last: 7 });

    // Through the binary: the pack's manifest records the frame numbers the timecode
    // picked, and its frames are the PNGs at those numbers.
    let pack = dir.path().join("w.rainpack");
    let (code, _, err) = rainbake(&[
        "extract".as_ref(),
        with.as_os_str(),
        "-o".as_ref(),
        pack.as_os_str(),
        "--frames".as_ref(),
        "01:00:01:00-01:00:01:05".as_ref(),
        "-q".as_ref(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        !err.contains("no start timecode"),
        "the file has one: {err}"
    );
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(pack.join("manifest.json")).unwrap()).unwrap();
    let v = &m["source"]["video"];
    assert_eq!(
        (v["first_frame"].as_u64(), v["last_frame"].as_u64()),
        (Some(24), Some(29)),
        "{v}"
    );
    assert_frames_are_the_sources(
        &with,
        FrameRange {
            first: 24,
            last: 29,
        },
    );
    let (code, _, err) = rainbake(&[
        "extract".as_ref(),
        without.as_os_str(),
        "-o".as_ref(),
        dir.path().join("n.rainpack").as_os_str(),
        "--frames".as_ref(),
        "00:00:00:10-00:00:00:15".as_ref(),
        "-q".as_ref(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("note:") && err.contains("no start timecode"),
        "{err}"
    );
}

#[test]
fn a_timecode_outside_the_file_or_without_a_frame_rate_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let with = dir.path().join("tc.mkv");
    looped_video(&with, &["-timecode", "01:00:00:00"]);
    let extract = |clip: &Path, frames: &str| {
        rainbake(&[
            "extract".as_ref(),
            clip.as_os_str(),
            "-o".as_ref(),
            dir.path().join("x.rainpack").as_os_str(),
            "--frames".as_ref(),
            frames.as_ref(),
            "-q".as_ref(),
        ])
    };
    for (frames, why) in [
        ("00:59:59:23-01:00:00:10", "before the file's first frame"),
        ("01:00:02:00-01:00:02:12", "past the file's last frame"),
        (
            "01:00:00:24-01:00:01:00",
            "does not exist at 24 frames a second",
        ),
        ("01:00:00;00-01:00:01;00", "drop-frame"),
    ] {
        let (code, _, err) = extract(&with, frames);
        assert_eq!(code, 2, "{frames}: {err}");
        assert!(
            err.contains("tc.mkv") && err.contains(why),
            "{frames}: {err}"
        );
        assert!(!dir.path().join("x.rainpack").exists());
    }
    // 60 frames from 01:00:00:00: the last is 01:00:02:11, and it may be asked for.
    assert_eq!(
        clip::resolve_span(&with, &span("01:00:02:11"))
            .unwrap()
            .range,
        FrameRange {
            first: 59,
            last: 59
        }
    );
    // A folder of frames has no frame rate.
    let (code, _, err) = extract(&sample_clip(), "00:00:00:00-00:00:00:10");
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("sample-clip") && err.contains("give frame numbers"),
        "{err}"
    );
}

/// A small pack and a scene of 320×240 over any plate, in `dir`.
fn pack_and_scene(dir: &Path) -> (PathBuf, PathBuf) {
    let pack = dir.join("p.rainpack");
    common::grey_test_pack(8).save(&pack).unwrap();
    let scene = dir.join("s.toml");
    std::fs::write(
        &scene,
        "[camera]\nwidth = 320\nheight = 240\nhfov_deg = 36\n[rain]\ncount = 3000\n[plate]\ncolor = [0.1, 0.1, 0.1]\n",
    )
    .unwrap();
    (pack, scene)
}

fn render(pack: &Path, scene: &Path, extra: &[&OsStr]) -> (i32, String, String) {
    let mut args: Vec<&OsStr> = vec![
        "render".as_ref(),
        pack.as_os_str(),
        "--scene".as_ref(),
        scene.as_os_str(),
    ];
    args.extend_from_slice(extra);
    rainbake(&args)
}

#[test]
fn a_video_plate_takes_a_timecode_range_and_a_folder_plate_refuses_one() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("plate.mkv");
    looped_video(&video, &["-timecode", "10:00:00:00"]);
    let (pack, scene) = pack_and_scene(dir.path());
    let run = |plate: &Path, out: &str, frames: &str| {
        render(
            &pack,
            &scene,
            &[
                "--plate".as_ref(),
                plate.as_os_str(),
                "--out".as_ref(),
                dir.path().join(out).as_os_str(),
                "--device".as_ref(),
                "cpu".as_ref(),
                "--frames".as_ref(),
                frames.as_ref(),
                "-q".as_ref(),
            ],
        )
    };
    let (code, _, err) = run(&video, "by_timecode", "10:00:00:17-10:00:00:19");
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = run(&video, "by_number", "17-19");
    assert_eq!(code, 0, "{err}");
    for k in 17..=19 {
        let name = format!("frame_{k:05}.png");
        assert_eq!(
            std::fs::read(dir.path().join("by_timecode").join(&name)).unwrap(),
            std::fs::read(dir.path().join("by_number").join(&name)).unwrap(),
            "{name}"
        );
    }
    let (code, _, err) = run(&sample_clip(), "x", "00:00:00:01-00:00:00:03");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("give frame numbers"), "{err}");
    // The scene's own colour plate has no frame rate either.
    let (code, _, err) = render(
        &pack,
        &scene,
        &[
            "--out".as_ref(),
            dir.path().join("y").as_os_str(),
            "--device".as_ref(),
            "cpu".as_ref(),
            "--frames".as_ref(),
            "00:00:00:00".as_ref(),
        ],
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("give frame numbers"), "{err}");
}

#[test]
fn one_frame_is_one_frame() {
    let dir = tempfile::tempdir().unwrap();
    let (pack, scene) = pack_and_scene(dir.path());
    let (code, out, err) = render(
        &pack,
        &scene,
        &[
            "--out".as_ref(),
            dir.path().join("f").as_os_str(),
            "--device".as_ref(),
            "cpu".as_ref(),
            "--frames".as_ref(),
            "4".as_ref(),
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains(": 1 frame (4-4)"), "{out}");
    assert!(!out.contains("1 frames"), "{out}");
}

/// The option blocks of a `--help` text: each starts at a line whose first word is an
/// option (`-q, --quiet`, `--frames <A-B>`) and runs to the next.
fn option_blocks(help: &str) -> Vec<String> {
    let mut blocks: Vec<String> = Vec::new();
    for line in help.lines() {
        let t = line.trim_start();
        if t.starts_with('-') && line.len() - t.len() <= 6 {
            blocks.push(String::new());
        } else if line.trim().is_empty() || !line.starts_with(' ') {
            // A blank line or a heading ends the block but starts none.
            if !line.starts_with(' ') {
                blocks.push(String::new());
            }
            continue;
        }
        if let Some(b) = blocks.last_mut() {
            b.push_str(t);
            b.push(' ');
        }
    }
    blocks.retain(|b| b.starts_with('-'));
    blocks
}

#[test]
fn every_option_that_takes_a_value_says_its_default() {
    for verb in ["extract", "render", "inspect", "optics"] {
        let (code, help, err) = rainbake(&[verb.as_ref(), "--help".as_ref()]);
        assert_eq!(code, 0, "{err}");
        let blocks = option_blocks(&help);
        assert!(blocks.len() >= 3, "{verb}: {help}");
        for b in blocks {
            let name = b.split_whitespace().next().unwrap_or("");
            // A switch (no <VALUE>) is off unless given; --help and --version need none.
            let takes_value = b.split("  ").next().is_some_and(|head| head.contains('<'));
            // render's --scene and --out are required: they have no default to show.
            if !takes_value || (verb == "render" && ["--scene", "--out"].contains(&name)) {
                continue;
            }
            assert!(
                b.contains("default"),
                "{verb} {name}: no default in its help: {b}"
            );
        }
    }
}

#[test]
fn a_gpu_render_without_xdg_runtime_dir_prints_no_loader_error() {
    if !common::gpu_wanted() {
        eprintln!("RAINBAKE_NO_GPU=1: GPU render skipped");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (pack, scene) = pack_and_scene(dir.path());
    let out = Command::new(env!("CARGO_BIN_EXE_rainbake"))
        .args(["render".as_ref(), pack.as_os_str(), "--scene".as_ref()])
        .arg(&scene)
        .arg("--out")
        .arg(dir.path().join("g"))
        .args(["--device", "gpu", "--frames", "0", "-q"])
        .env_remove("XDG_RUNTIME_DIR")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        !err.lines().any(|l| l.contains("XDG_RUNTIME_DIR")),
        "the Vulkan loader's complaint reached stderr: {err}"
    );
    assert!(
        !err.lines().any(|l| l.starts_with("error:")),
        "an error line from a render that succeeded: {err}"
    );
}
