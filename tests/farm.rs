//! The Ray farm front end (`farm/rainbake_farm`) against one `rainbake render` of the same
//! range: over a local Ray cluster of 2 CPUs that each run starts and stops itself, frames
//! 0–39 come out byte-identical, frame by frame, even when a worker is killed mid-task;
//! a rerun after frames were lost or damaged renders only those. Needs Ray in the Python
//! of `RAINBAKE_PYTHON` (scripts/ci/requirements.txt pins it); skipped, saying so, without it.

mod common;

use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Whether the test Python can import Ray.
fn ray_available() -> bool {
    Command::new(common::python())
        .args(["-c", "import ray"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn farm(args: &[&std::ffi::OsStr]) -> Command {
    let mut c = Command::new(common::python());
    c.args(["-m", "rainbake_farm"])
        .args(args)
        .env("PYTHONPATH", common::repo().join("farm"))
        .stdin(Stdio::null());
    c
}

fn text(o: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The pid of a `rainbake render` that a Ray worker started (its parent), when one runs.
fn busy_worker() -> Option<i32> {
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        if e.file_name().to_string_lossy().parse::<i32>().is_err() {
            continue;
        }
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let argv: Vec<&[u8]> = cmd.split(|b| *b == 0).collect();
        let is_task = argv.len() > 2
            && argv[0].ends_with(b"bin/rainbake")
            && String::from_utf8_lossy(argv[0]).contains("rainbake-farm-")
            && argv[1] == b"render";
        if !is_task {
            continue;
        }
        let status = std::fs::read_to_string(e.path().join("status")).ok()?;
        let ppid = status
            .lines()
            .find_map(|l| l.strip_prefix("PPid:"))
            .and_then(|v| v.trim().parse::<i32>().ok())?;
        return Some(ppid);
    }
    None
}

fn sha256_hex(path: &Path) -> String {
    Sha256::digest(std::fs::read(path).unwrap())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Every frame of `range` in `got` is the reference's bytes, and the folder's manifest
/// records each with its SHA-256.
fn assert_same_frames(reference: &Path, got: &Path, range: std::ops::RangeInclusive<u32>) {
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(got.join("rainbake-farm.json")).unwrap()).unwrap();
    for t in range {
        let name = format!("frame_{t:05}.png");
        let (a, b) = (reference.join(&name), got.join(&name));
        assert!(b.is_file(), "{name} missing");
        assert!(
            std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
            "{name} differs from one process's render"
        );
        assert_eq!(
            m["frames"][&name]["sha256"].as_str(),
            Some(sha256_hex(&b).as_str()),
            "{name} in the manifest"
        );
    }
    // Nothing half-written is left behind.
    for e in std::fs::read_dir(got).unwrap().flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        assert!(!n.starts_with('.'), "a leftover: {n}");
    }
}

#[test]
fn a_farm_render_is_the_single_process_render_even_when_a_worker_dies() {
    if !ray_available() {
        eprintln!(
            "SKIPPED: Ray is not importable from {} (pip install -r scripts/ci/requirements.txt)",
            common::python().display()
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let pack = d.join("p.rainpack");
    common::grey_test_pack(8).save(&pack).unwrap();
    // The scene reads a still plate beside it: the bundle must carry it to the workers.
    std::fs::copy(common::sample_frame_path(1), d.join("plate.png")).unwrap();
    let scene = d.join("s.toml");
    std::fs::write(
        &scene,
        "[camera]\nwidth = 320\nheight = 240\nhfov_deg = 36\nfps = 24\n[rain]\ncount = 60000\nseed = 7\n[plate]\nframes = \"plate.png\"\n",
    )
    .unwrap();
    let reference = d.join("one");
    let (code, _, err) = common::rainbake(&[
        "render".as_ref(),
        pack.as_os_str(),
        "--scene".as_ref(),
        scene.as_os_str(),
        "--out".as_ref(),
        reference.as_os_str(),
        "--frames".as_ref(),
        "0-39".as_ref(),
        "--device".as_ref(),
        "cpu".as_ref(),
        "-q".as_ref(),
    ]);
    assert_eq!(code, 0, "{err}");

    let out = d.join("farm");
    let binary = PathBuf::from(env!("CARGO_BIN_EXE_rainbake"));
    let args = |transfer: &str| -> Vec<std::ffi::OsString> {
        [
            "render".as_ref(),
            pack.as_os_str(),
            "--scene".as_ref(),
            scene.as_os_str(),
            "--frames".as_ref(),
            "0-39".as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
            "--chunk".as_ref(),
            "2".as_ref(),
            "--num-cpus".as_ref(),
            "2".as_ref(),
            "--transfer".as_ref(),
            transfer.as_ref(),
            "--rainbake".as_ref(),
            binary.as_os_str(),
        ]
        .iter()
        .map(|s| s.to_os_string())
        .collect()
    };
    let a = args("store");
    let refs: Vec<&std::ffi::OsStr> = a.iter().map(|s| s.as_os_str()).collect();
    let mut child = farm(&refs)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Kill the first worker seen running a task (SIGKILL: no clean-up of any kind).
    let t0 = Instant::now();
    let mut killed = false;
    while t0.elapsed() < Duration::from_secs(120) && child.try_wait().unwrap().is_none() {
        if let Some(worker) = busy_worker() {
            // SAFETY: kill(2) on a pid read just now; the worst case is a signal to a
            // process that already exited.
            unsafe { libc::kill(worker, libc::SIGKILL) };
            killed = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let o = child.wait_with_output().unwrap();
    let log = text(&o);
    assert_eq!(o.status.code(), Some(0), "{log}");
    assert!(killed, "no task was seen running: {log}");
    let retries: u32 = log
        .split(" retries,")
        .next()
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no retry count in {log}"));
    assert!(retries >= 1, "the killed task was not retried: {log}");
    assert_same_frames(&reference, &out, 0..=39);

    // Lose two frames and damage one: the rerun (this time through the shared path)
    // renders those three, and skips the 37 it verifies.
    std::fs::remove_file(out.join("frame_00005.png")).unwrap();
    std::fs::remove_file(out.join("frame_00031.png")).unwrap();
    std::fs::write(out.join("frame_00017.png"), b"not a frame").unwrap();
    let a = args("shared");
    let refs: Vec<&std::ffi::OsStr> = a.iter().map(|s| s.as_os_str()).collect();
    let o = farm(&refs).arg("-q").output().unwrap();
    let log = text(&o);
    assert_eq!(o.status.code(), Some(0), "{log}");
    assert!(
        log.contains("3 rendered, 37 already done and verified"),
        "{log}"
    );
    assert_same_frames(&reference, &out, 0..=39);

    // Bad input is the binary's exit 2, before any task.
    let o = farm(&[
        "render".as_ref(),
        d.join("nope.rainpack").as_os_str(),
        "--scene".as_ref(),
        scene.as_os_str(),
        "--frames".as_ref(),
        "0-3".as_ref(),
        "--out".as_ref(),
        d.join("x").as_os_str(),
        "--rainbake".as_ref(),
        binary.as_os_str(),
    ])
    .output()
    .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("nope.rainpack"), "{}", text(&o));
}

#[test]
fn a_farm_extract_of_windows_merges_into_one_pack() {
    if !ray_available() {
        eprintln!(
            "SKIPPED: Ray is not importable from {}",
            common::python().display()
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("long.rainpack");
    let windows = dir.path().join("windows");
    let clip = common::repo().join("data/sample-clip");
    let o = farm(&[
        "extract".as_ref(),
        clip.as_os_str(),
        "--window".as_ref(),
        "10".as_ref(),
        "-o".as_ref(),
        out.as_os_str(),
        "--windows".as_ref(),
        windows.as_os_str(),
        "--num-cpus".as_ref(),
        "2".as_ref(),
        "--rainbake".as_ref(),
        env!("CARGO_BIN_EXE_rainbake").as_ref(),
        "-q".as_ref(),
    ])
    .output()
    .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    // Each window is the binary's own extract of those frames.
    let (code, _, err) = common::rainbake(&[
        "extract".as_ref(),
        clip.as_os_str(),
        "--frames".as_ref(),
        "11-20".as_ref(),
        "-o".as_ref(),
        dir.path().join("w1.rainpack").as_os_str(),
        "-q".as_ref(),
    ]);
    assert_eq!(code, 0, "{err}");
    for f in ["manifest.json", "atlas.png", "light.bin"] {
        assert!(
            std::fs::read(windows.join("w0001.rainpack").join(f)).unwrap()
                == std::fs::read(dir.path().join("w1.rainpack").join(f)).unwrap(),
            "{f}"
        );
    }
    let m = rainbake::pack::Pack::load(&out).unwrap();
    assert_eq!(m.manifest.source.frames.len(), 20);
    let packs = m.manifest.settings["merge"]["packs"].as_array().unwrap();
    assert_eq!(packs.len(), 2);
}
