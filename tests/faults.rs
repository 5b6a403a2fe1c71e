//! The fault corpus: what a hostile user, a kill or a broken pipe does to rainbake. Each
//! test is one class of fault; every one runs the real binary and checks both the exit
//! code and that nothing the user had was damaged.

mod common;

use common::rainbake;
use std::ffi::OsStr;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;

fn os(s: &str) -> &OsStr {
    OsStr::new(s)
}

/// A small clip: 6 frames of the sample clip, copied so tests can put things beside it.
fn clip_in(dir: &Path) -> PathBuf {
    let clip = dir.join("clip");
    fs::create_dir_all(&clip).unwrap();
    for i in 1..=6 {
        let src = common::sample_frame_path(i);
        fs::copy(&src, clip.join(src.file_name().unwrap())).unwrap();
    }
    clip
}

/// Fast settings: a small transfer table.
const FAST: [&str; 3] = ["--table-resolution", "8", "-q"];

fn extract(clip: &Path, pack: &Path, extra: &[&str]) -> (i32, String, String) {
    let mut args: Vec<&OsStr> = vec![os("extract"), clip.as_os_str(), os("-o"), pack.as_os_str()];
    args.extend(FAST.iter().map(|s| os(s)));
    args.extend(extra.iter().map(|s| os(s)));
    rainbake(&args)
}

fn extract_env(clip: &Path, pack: &Path, extra: &[&str], env: &[(&str, &str)]) -> i32 {
    extract_env_err(clip, pack, extra, env).0
}

/// A pack built once for the tests that only read one.
fn shared_pack() -> &'static Path {
    static P: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &P.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        let clip = clip_in(d.path());
        let pack = d.path().join("shared.rainpack");
        let (code, _, err) = extract(&clip, &pack, &[]);
        assert_eq!(code, 0, "{err}");
        (d, pack)
    })
    .1
}

/// `rainbake render PACK --scene SCENE --out OUT --device cpu` and `extra`.
fn cpu_render<'a>(
    pack: &'a Path,
    scene: &'a Path,
    out: &'a Path,
    extra: &[&'a str],
) -> Vec<&'a OsStr> {
    let mut args = vec![
        os("render"),
        pack.as_os_str(),
        os("--scene"),
        scene.as_os_str(),
        os("--out"),
        out.as_os_str(),
        os("--device"),
        os("cpu"),
    ];
    args.extend(extra.iter().map(|s| os(s)));
    args
}

/// Writes a scene file `s.toml` in `dir`.
fn write_scene(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("s.toml");
    fs::write(&p, text).unwrap();
    p
}

/// Leftover temporary names beside `target`.
fn leftovers(target: &Path) -> Vec<String> {
    let name = format!(
        ".{}.rainbake-",
        target.file_name().unwrap().to_string_lossy()
    );
    names_in(target.parent().unwrap(), |n| n.starts_with(&name))
}

/// The names of the entries of `dir` that `keep` keeps.
fn names_in(dir: &Path, keep: impl Fn(&str) -> bool) -> Vec<String> {
    fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| keep(n))
        .collect()
}

fn strokes_setting(pack: &Path) -> u64 {
    let m: serde_json::Value =
        serde_json::from_slice(&fs::read(pack.join("manifest.json")).unwrap()).unwrap();
    m["settings"]["strokes"]["count"].as_u64().unwrap()
}

#[test]
fn outputs_that_are_not_ours_are_refused_and_left_as_they_were() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    // A folder holding the user's work.
    let x = d.path().join("x");
    fs::create_dir_all(x.join("sub")).unwrap();
    fs::write(x.join("sub/data.txt"), "precious").unwrap();
    let (code, _, err) = extract(&clip, &x, &[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("sub") && err.contains("--force"), "{err}");
    assert_eq!(
        fs::read_to_string(x.join("sub/data.txt")).unwrap(),
        "precious"
    );
    // The clip itself, a folder inside it, and its parent: refused even with --force.
    for target in [
        clip.clone(),
        clip.join("p.rainpack"),
        d.path().to_path_buf(),
    ] {
        let (code, _, err) = extract(&clip, &target, &["--force"]);
        assert_eq!(code, 2, "{}: {err}", target.display());
        assert!(err.contains("clip"), "{err}");
    }
    assert_eq!(
        fs::read_dir(&clip).unwrap().count(),
        6,
        "the frames are all there"
    );
    // A regular file: refused, untouched, and not moved aside.
    let f = d.path().join("f.rainpack");
    fs::write(&f, "mine").unwrap();
    let (code, _, err) = extract(&clip, &f, &[]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(fs::read_to_string(&f).unwrap(), "mine");
    assert!(leftovers(&f).is_empty());
    // --force replaces it with a pack that loads.
    let (code, _, err) = extract(&clip, &f, &["--force"]);
    assert_eq!(code, 0, "{err}");
    rainbake::pack::Pack::load(&f).unwrap();
    // A pack rainbake wrote is replaced without --force.
    let (code, _, err) = extract(&clip, &f, &["--strokes", "4"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(strokes_setting(&f), 4);
    // A report that is a folder is refused before any work.
    let (code, _, err) = extract(
        &clip,
        &d.path().join("q.rainpack"),
        &["--report", x.to_str().unwrap()],
    );
    assert_eq!(code, 2, "{err}");
    assert!(!d.path().join("q.rainpack").exists());
}

#[test]
fn symlinks_are_written_through_and_special_files_refused() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let real = d.path().join("real.json");
    fs::write(&real, "{}").unwrap();
    let link = d.path().join("link.json");
    std::os::unix::fs::symlink("real.json", &link).unwrap();
    let pack = d.path().join("p.rainpack");
    let (code, _, err) = extract(&clip, &pack, &["--report", link.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(
        fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink(),
        "the link stays"
    );
    let v: serde_json::Value = serde_json::from_slice(&fs::read(&real).unwrap()).unwrap();
    assert_eq!(
        v["frames"], 6,
        "the report went into the file the link names"
    );
    // A FIFO and /dev/null are never replaced: a report is written into them as a stream
    // (what `--report /dev/stdout` or a shell's `>(jq ...)` needs); an image output, which
    // is written by name, and any other device are refused before the work.
    use std::os::unix::fs::FileTypeExt;
    let fifo = d.path().join("pipe.json");
    mkfifo(&fifo);
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || fs::read(&fifo).unwrap())
    };
    let (code, _, err) = extract(&clip, &pack, &["--report", fifo.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_slice(&reader.join().unwrap()).unwrap();
    assert_eq!(v["frames"], 6, "the report came down the FIFO");
    assert!(fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
    let (code, _, err) = extract(&clip, &pack, &["--report", "/dev/null"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        fs::metadata("/dev/null")
            .unwrap()
            .file_type()
            .is_char_device()
    );
    let fifo_png = d.path().join("plate.png");
    mkfifo(&fifo_png);
    let (code, _, err) = extract(
        &clip,
        &pack,
        &["--background", fifo_png.to_str().unwrap(), "--force"],
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("FIFO"), "{err}");
    let (code, _, err) = extract(&clip, &pack, &["--report", "/dev/full", "--force"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("character device"), "{err}");
    // --plot with another extension than .png is refused, not written as PNG bytes.
    let (code, _, err) = rainbake(&[
        os("optics"),
        os("--plot"),
        d.path().join("x.jpg").as_os_str(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(!d.path().join("x.jpg").exists());
}

/// `--report -` puts the report, and only it, on standard output: a pipe reads JSON, and
/// the summary line goes to standard error.
#[test]
fn report_to_standard_output() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let pack = d.path().join("p.rainpack");
    let (code, out, err) = extract(&clip, &pack, &["--report", "-"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("standard output is JSON");
    assert_eq!(v["frames"], 6);
    assert_eq!(v["pack"], pack.display().to_string());
    assert!(
        err.contains("6 frames"),
        "the summary is on standard error: {err}"
    );
    assert!(!d.path().join("-").exists(), "no file named -");
    rainbake::pack::Pack::load(&pack).unwrap();
}

/// A contact sheet goes into a FIFO as PNG bytes (no extension to check there), and through
/// a link by the extension of the file it names.
#[test]
fn a_contact_sheet_goes_into_a_stream_or_through_a_link() {
    let d = tempfile::tempdir().unwrap();
    let fifo = d.path().join("sheet");
    mkfifo(&fifo);
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || fs::read(&fifo).unwrap())
    };
    let inspect = |sheet: &Path| {
        rainbake(&[
            os("inspect"),
            shared_pack().as_os_str(),
            os("--contact-sheet"),
            sheet.as_os_str(),
        ])
    };
    let (code, _, err) = inspect(&fifo);
    assert_eq!(code, 0, "{err}");
    let bytes = reader.join().unwrap();
    let fed = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png).unwrap();
    let link = d.path().join("link");
    std::os::unix::fs::symlink("sheet.png", &link).unwrap();
    let (code, _, err) = inspect(&link);
    assert_eq!(code, 0, "{err}");
    let named = image::open(d.path().join("sheet.png")).unwrap();
    assert_eq!(
        named.to_rgba8(),
        fed.to_rgba8(),
        "the same sheet either way"
    );
    let bad = d.path().join("bad");
    std::os::unix::fs::symlink("sheet.jpg", &bad).unwrap();
    let (code, _, err) = inspect(&bad);
    assert_eq!(code, 2, "{err}");
    assert!(!d.path().join("sheet.jpg").exists());
}

/// Kills the extract at every file-system step of the pack swap and checks that the target
/// holds the old pack or the new one after each kill (with the exchange), or that the next
/// run restores the old one (the documented fallback's gap), and that a clean run leaves
/// no temporary folder behind.
fn kill_at_every_step(fallback: bool) {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let pack = d.path().join("p.rainpack");
    let (code, _, err) = extract(&clip, &pack, &["--strokes", "3"]);
    assert_eq!(code, 0, "{err}");
    let mode = if fallback { "1" } else { "0" };
    let mut completed = false;
    for step in 1..40 {
        let s = step.to_string();
        let env = [
            ("RAINBAKE_FAULT_STEP", s.as_str()),
            ("RAINBAKE_NO_EXCHANGE", mode),
        ];
        let code = extract_env(&clip, &pack, &["--strokes", "5"], &env);
        if code == 0 {
            completed = true;
            assert_eq!(strokes_setting(&pack), 5);
            break;
        }
        assert_eq!(code, -9, "step {step}: killed");
        if pack.exists() {
            let strokes = strokes_setting(&pack);
            assert!(strokes == 3 || strokes == 5, "step {step}: {strokes}");
            rainbake::pack::Pack::load(&pack).unwrap();
        } else {
            // Only the fallback has a gap, and it leaves the old pack aside.
            assert!(
                fallback,
                "step {step}: no pack at the target with the exchange"
            );
            assert!(
                leftovers(&pack).iter().any(|n| n.contains("-old-")),
                "step {step}"
            );
            // The next run, even one killed at its first step, restores it first.
            let env = [("RAINBAKE_FAULT_STEP", "1"), ("RAINBAKE_NO_EXCHANGE", mode)];
            assert_eq!(extract_env(&clip, &pack, &[], &env), -9);
            assert_eq!(
                strokes_setting(&pack),
                3,
                "step {step}: the old pack is back"
            );
        }
        // Put the old pack back for the next step.
        let (code, _, err) = extract(&clip, &pack, &["--strokes", "3"]);
        assert_eq!(code, 0, "{err}");
        assert!(
            leftovers(&pack).iter().all(|n| n.ends_with("-lock")),
            "{:?}",
            leftovers(&pack)
        );
    }
    assert!(completed, "the swap has fewer than 40 steps");
    assert!(leftovers(&pack).is_empty(), "{:?}", leftovers(&pack));
}

#[test]
fn a_kill_at_any_step_leaves_the_old_pack_or_the_new_one() {
    kill_at_every_step(false);
}

#[test]
fn a_kill_in_the_fallback_swap_is_recovered_by_the_next_run() {
    kill_at_every_step(true);
}

/// `extract` with `env`, returning the exit code and stderr (-9 for a SIGKILL).
fn extract_env_err(
    clip: &Path,
    pack: &Path,
    extra: &[&str],
    env: &[(&str, &str)],
) -> (i32, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rainbake"));
    c.arg("extract").arg(clip).arg("-o").arg(pack);
    c.args(FAST).args(extra);
    for (k, v) in env {
        c.env(k, v);
    }
    let out = c.output().unwrap();
    // A SIGKILL has no exit code.
    (
        out.status.code().unwrap_or(-9),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_caught_signal_at_any_step_leaves_no_leftovers_and_one_whole_pack() {
    // SIGTERM after each file-system step in turn: the handler (on its own thread, while the
    // run goes on) must leave the old pack or the new one, nothing beside it, and exit 143;
    // a run that finished first exits 0 with the new pack.
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let pack = d.path().join("p.rainpack");
    let (code, _, err) = extract(&clip, &pack, &["--strokes", "3"]);
    assert_eq!(code, 0, "{err}");
    let mut stopped = 0;
    let mut completed = false;
    for step in 1..40 {
        let s = step.to_string();
        let env = [
            ("RAINBAKE_FAULT_STEP", s.as_str()),
            ("RAINBAKE_FAULT_SIGNAL", "TERM"),
        ];
        let (code, err) = extract_env_err(&clip, &pack, &["--strokes", "5"], &env);
        assert!(code == 143 || code == 0, "step {step}: exit {code}: {err}");
        let strokes = strokes_setting(&pack);
        rainbake::pack::Pack::load(&pack).unwrap();
        if code == 143 {
            stopped += 1;
            assert!(strokes == 3 || strokes == 5, "step {step}: {strokes}");
            assert!(err.contains("stopped by SIGTERM"), "step {step}: {err}");
        }
        assert!(
            leftovers(&pack).is_empty(),
            "step {step}: {:?}",
            leftovers(&pack)
        );
        if code == 0 {
            // The signal came after the last step, or too late to stop the run.
            assert_eq!(strokes, 5, "step {step}");
            completed = true;
            break;
        }
        let (code, _, err) = extract(&clip, &pack, &["--strokes", "3"]);
        assert_eq!(code, 0, "{err}");
    }
    assert!(completed, "the write has fewer than 40 steps");
    assert!(stopped > 0, "no run was stopped by its signal");
}

#[test]
fn an_interrupted_tiled_extract_removes_its_scratch() {
    // SIGINT right after the scratch folder is made (the tiled run's first file-system step
    // in this module): the folder goes with the run, and no pack appears.
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let scratch = d.path().join("scratch");
    fs::create_dir(&scratch).unwrap();
    let pack = d.path().join("t.rainpack");
    let env = [
        ("RAINBAKE_FAULT_STEP", "1"),
        ("RAINBAKE_FAULT_SIGNAL", "INT"),
    ];
    let temp = scratch.to_str().unwrap();
    let (code, err) = extract_env_err(&clip, &pack, &["--tile", "64", "--temp-dir", temp], &env);
    assert_eq!(code, 130, "{err}");
    assert!(err.contains("stopped by SIGINT"), "{err}");
    assert!(
        err.contains(".tiles.rainbake-tmp-"),
        "names the scratch: {err}"
    );
    let left: Vec<_> = fs::read_dir(&scratch).unwrap().collect();
    assert!(left.is_empty(), "{left:?}");
    assert!(!pack.exists());
    assert!(leftovers(&pack).is_empty(), "{:?}", leftovers(&pack));
}

#[test]
fn an_interrupted_run_removes_the_empty_folders_it_made() {
    // A --temp-dir and a render --out that did not exist are made for the run; a signal
    // before anything is finished in them takes them away again, with the parents made for
    // them, and leaves the folders that were there.
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let pack = d.path().join("t.rainpack");
    let env = [
        ("RAINBAKE_FAULT_STEP", "1"),
        ("RAINBAKE_FAULT_SIGNAL", "INT"),
    ];
    let scratch = d.path().join("new").join("scratch");
    let temp = scratch.to_str().unwrap();
    let (code, err) = extract_env_err(&clip, &pack, &["--tile", "64", "--temp-dir", temp], &env);
    assert_eq!(code, 130, "{err}");
    assert!(!d.path().join("new").exists(), "{err}");
    assert!(d.path().exists() && clip.exists());

    let (code, _, err) = extract(&clip, &pack, &["--strokes", "4"]);
    assert_eq!(code, 0, "{err}");
    let scene = common::repo().join("data/scene.toml");
    let out = d.path().join("renders").join("frames");
    let args = cpu_render(&pack, &scene, &out, &["--frames", "0-1", "-q"]);
    // The signal's handler runs beside the render, which may publish the frame it is
    // writing before the handler takes the lock: then that frame, and its folder, stay.
    // Either way no empty folder and no unfinished file is left.
    let mut kept = 0;
    for step in 1..=4 {
        let o = Command::new(env!("CARGO_BIN_EXE_rainbake"))
            .args(&args)
            .env("RAINBAKE_FAULT_STEP", step.to_string())
            .env("RAINBAKE_FAULT_SIGNAL", "TERM")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(143), "step {step}: {err}");
        if !d.path().join("renders").exists() {
            continue;
        }
        let left: Vec<String> = fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(!left.is_empty(), "step {step}: an empty folder is left");
        // The folder's marker says rainbake writes frames there; it is whole or absent.
        for f in left.iter().filter(|f| *f != ".rainbake-frames") {
            assert!(
                f.starts_with("frame_") && f.ends_with(".png"),
                "step {step}: {f}"
            );
            image::open(out.join(f)).unwrap();
        }
        kept += 1;
        fs::remove_dir_all(d.path().join("renders")).unwrap();
    }
    assert!(kept > 0, "no run got as far as a finished frame");
}

#[test]
fn leftovers_of_dead_runs_are_removed_and_live_ones_kept() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let pack = d.path().join("p.rainpack");
    // pid 0x7ffffff0 is above Linux's pid_max (at most 2^22), so it cannot be alive. A
    // temporary carries a marker beside it, `<name>.owner`, naming its pid and token.
    let dead = d.path().join(".p.rainpack.rainbake-tmp-2147483632-0a1b");
    let live = d.path().join(format!(
        ".p.rainpack.rainbake-tmp-{}-0a1b",
        std::process::id()
    ));
    let lone = d
        .path()
        .join(".p.rainpack.rainbake-tmp-2147483632-77.owner");
    fs::write(&lone, "rainbake 2147483632 77\n").unwrap();
    for (t, pid) in [(&dead, 2147483632u32), (&live, std::process::id())] {
        fs::create_dir(t).unwrap();
        fs::write(t.join("light.bin"), vec![0u8; 1000]).unwrap();
        let mut marker = t.as_os_str().to_os_string();
        marker.push(".owner");
        fs::write(marker, format!("rainbake {pid} 0a1b\n")).unwrap();
    }
    let (code, _, err) = extract(&clip, &pack, &[]);
    assert_eq!(code, 0, "{err}");
    assert!(!dead.exists(), "a dead run's folder is removed");
    assert!(live.exists(), "a live process's folder is kept");
    assert!(!lone.exists(), "a dead run's lone marker is removed");
}

#[test]
fn a_second_writer_of_one_pack_stops_with_a_message() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let pack = d.path().join("p.rainpack");
    {
        let _held = rainbake::atomic::TargetLock::acquire(&pack).unwrap();
        let (code, _, err) = extract(&clip, &pack, &[]);
        assert_eq!(code, 1, "{err}");
        assert!(
            err.contains("another rainbake") && err.contains(&std::process::id().to_string()),
            "{err}"
        );
        assert!(!pack.exists());
    }
    // Two at once: each either wins or says why not; one pack, nothing orphaned.
    let spawn = || {
        Command::new(env!("CARGO_BIN_EXE_rainbake"))
            .arg("extract")
            .arg(&clip)
            .arg("-o")
            .arg(&pack)
            .args(FAST)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn(), spawn());
    let outs = [a.wait_with_output().unwrap(), b.wait_with_output().unwrap()];
    assert!(outs.iter().any(|o| o.status.success()));
    for o in &outs {
        if !o.status.success() {
            assert!(String::from_utf8_lossy(&o.stderr).contains("another rainbake"));
        }
    }
    rainbake::pack::Pack::load(&pack).unwrap();
    assert!(leftovers(&pack).is_empty(), "{:?}", leftovers(&pack));
}

#[test]
fn an_unloadable_pack_is_refused_before_work_and_the_old_one_stays() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let pack = d.path().join("p.rainpack");
    let (code, _, err) = extract(&clip, &pack, &["--strokes", "3"]);
    assert_eq!(code, 0, "{err}");
    // A table the loader would refuse (above its byte limit) is refused up front.
    let (code, _, err) = rainbake(&[
        os("extract"),
        clip.as_os_str(),
        os("-o"),
        pack.as_os_str(),
        os("--table-resolution"),
        os("1024"),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("largest resolution"), "{err}");
    assert_eq!(strokes_setting(&pack), 3);
}

#[test]
fn a_closed_or_full_stdout_never_panics() {
    for args in [
        vec!["optics"],
        vec!["optics", "--json"],
        vec!["inspect", shared_pack().to_str().unwrap()],
    ] {
        // The reader closes its end at once.
        let mut child = Command::new(env!("CARGO_BIN_EXE_rainbake"))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        assert_eq!(
            out.status.code(),
            Some(0),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            out.stderr.is_empty(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        // A full device: exit 1 with a message.
        let full = fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_rainbake"))
            .args(&args)
            .stdout(full)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1));
        assert!(String::from_utf8_lossy(&out.stderr).contains("standard output"));
    }
}

#[test]
fn work_above_the_memory_budget_is_refused_with_what_it_needs() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let pack = d.path().join("p.rainpack");
    let (code, _, err) = extract(&clip, &pack, &["--memory-budget", "8M"]);
    assert_eq!(code, 2, "{err}");
    // 6 frames of 320×240 at 32 bytes per pixel-frame (14.7 MB) plus the program: above 8M.
    assert!(
        err.contains("would need about") && err.contains("6 frames of 320×240"),
        "{err}"
    );
    assert!(!pack.exists());
    let scene = write_scene(
        d.path(),
        "[camera]\nwidth = 16384\nheight = 16384\nhfov_deg = 40\n[rain]\ncount = 1000000\n[plate]\ncolor = [0.1, 0.1, 0.1]\n",
    );
    let frames = d.path().join("frames");
    let (code, _, err) = rainbake(&cpu_render(
        shared_pack(),
        &scene,
        &frames,
        &["--memory-budget", "1G"],
    ));
    assert_eq!(code, 2, "{err}");
    // 16384² × 156 bytes = 39 GiB of frame buffers.
    assert!(err.contains("frame buffers at 16384×16384"), "{err}");
    assert!(!frames.exists());
}

/// Runs with a deadline: a hang is a failure, not a stuck test suite.
fn run_with_deadline(args: &[&OsStr], secs: u64) -> (i32, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_rainbake"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            use std::io::Read;
            child
                .stderr
                .take()
                .unwrap()
                .read_to_string(&mut err)
                .unwrap();
            return (status.code().unwrap_or(-1), err);
        }
        if t0.elapsed().as_secs() > secs {
            let _ = child.kill();
            panic!("{args:?} hung for {secs} s");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

#[test]
fn fifos_and_costly_numbers_are_refused_without_hanging() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let fifo = clip.join("frame_9999.png");
    mkfifo(&fifo);
    let pack = d.path().join("p.rainpack");
    let (code, err) = run_with_deadline(
        &[
            os("extract"),
            clip.as_os_str(),
            os("-o"),
            pack.as_os_str(),
            os("-q"),
        ],
        60,
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("frame_9999.png") && err.contains("FIFO"),
        "{err}"
    );
    // A FIFO where a pack's atlas should be.
    let bad_pack = d.path().join("fifo.rainpack");
    fs::create_dir(&bad_pack).unwrap();
    for f in ["manifest.json", "light.bin"] {
        fs::copy(shared_pack().join(f), bad_pack.join(f)).unwrap();
    }
    mkfifo(&bad_pack.join("atlas.png"));
    let (code, err) = run_with_deadline(&[os("inspect"), bad_pack.as_os_str()], 60);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("atlas.png") && err.contains("FIFO"), "{err}");
    // atlas.png as a folder says so, not "missing".
    fs::remove_file(bad_pack.join("atlas.png")).unwrap();
    fs::create_dir(bad_pack.join("atlas.png")).unwrap();
    let (code, err) = run_with_deadline(&[os("inspect"), bad_pack.as_os_str()], 60);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("a folder") && !err.contains("missing"),
        "{err}"
    );
    // Optics near p = 1 with many orders: every order folds ~n times, so a plot would take
    // minutes; it is refused up front.
    let plot = d.path().join("d.png");
    let (code, err) = run_with_deadline(
        &[
            os("optics"),
            os("--ior"),
            os("1.000001"),
            os("--orders"),
            os("100"),
            os("--plot"),
            plot.as_os_str(),
        ],
        60,
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("branches"), "{err}");
    assert!(!plot.exists());
    // A 0.001° lens makes every near drop fill the frame.
    let scene = write_scene(
        d.path(),
        "[camera]\nwidth = 320\nheight = 240\nhfov_deg = 0.001\n[rain]\ncount = 10000\n[plate]\ncolor = [0.2, 0.2, 0.2]\n",
    );
    let out = d.path().join("frames");
    let (code, err) = run_with_deadline(&cpu_render(shared_pack(), &scene, &out, &[]), 60);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("full frames"), "{err}");
}

#[test]
fn truncated_images_are_errors() {
    let d = tempfile::tempdir().unwrap();
    let img = image::RgbImage::from_fn(64, 48, |x, y| {
        image::Rgb([(x * 4) as u8, (y * 5) as u8, 90])
    });
    for (name, format) in [
        ("a.jpg", image::ImageFormat::Jpeg),
        ("a.png", image::ImageFormat::Png),
    ] {
        let mut bytes = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut bytes), format)
            .unwrap();
        let whole = d.path().join(format!("whole_{name}"));
        fs::write(&whole, &bytes).unwrap();
        let limits = rainbake::imageio::DecodeLimits::default();
        let enc = rainbake::imageio::Encoding::Linear;
        assert!(
            rainbake::imageio::read_rgb(&whole, enc, limits).is_ok(),
            "{name}"
        );
        for keep in [bytes.len() / 20, bytes.len() / 2, bytes.len() - 2] {
            let cut = d.path().join(format!("cut_{keep}_{name}"));
            fs::write(&cut, &bytes[..keep]).unwrap();
            let e = rainbake::imageio::read_rgb(&cut, enc, limits)
                .expect_err(name)
                .to_string();
            assert!(
                e.contains("truncated") || e.contains("corrupt"),
                "{name} {keep}: {e}"
            );
            assert_eq!(
                e.matches(&*cut.display().to_string()).count(),
                1,
                "path once: {e}"
            );
        }
    }
}

/// Rewrites `light.bin` with `edit` applied to its payload and a fixed-up checksum, so
/// that only the values are wrong.
fn forge_light(pack: &Path, edit: impl FnOnce(&mut rainbake::light::LightData)) -> PathBuf {
    let d = tempfile::tempdir().unwrap().keep();
    let out = d.join("forged.rainpack");
    fs::create_dir(&out).unwrap();
    for f in ["manifest.json", "atlas.png"] {
        fs::copy(pack.join(f), out.join(f)).unwrap();
    }
    let mut light =
        rainbake::pack::codec::decode_light(&fs::read(pack.join("light.bin")).unwrap()).unwrap();
    edit(&mut light);
    let bytes = rainbake::pack::codec::encode_light(&light).unwrap();
    let mut m: serde_json::Value =
        serde_json::from_slice(&fs::read(pack.join("manifest.json")).unwrap()).unwrap();
    m["light"]["bytes"] = bytes.len().into();
    m["light"]["orders"] = light.optics.orders.into();
    fs::write(out.join("manifest.json"), serde_json::to_vec(&m).unwrap()).unwrap();
    fs::write(out.join("light.bin"), bytes).unwrap();
    out
}

#[test]
fn absurd_light_values_are_refused() {
    type Edit = Box<dyn FnOnce(&mut rainbake::light::LightData)>;
    let cases: Vec<(&str, Edit)> = vec![
        ("transfer table value", Box::new(|l| l.table.data[5] = 1e30)),
        (
            "environment coefficient",
            Box::new(|l| l.env_sh[0][0] = f32::INFINITY),
        ),
        ("zonal coefficient", Box::new(|l| l.zonal[1][2] = 1e300)),
        ("orders", Box::new(|l| l.optics.orders = 1000)),
        ("power_kept", Box::new(|l| l.power_kept[0] = 7.0)),
    ];
    for (what, edit) in cases {
        let forged = forge_light(shared_pack(), edit);
        let (code, _, err) = rainbake(&[os("inspect"), forged.as_os_str()]);
        assert_eq!(code, 2, "{what}: {err}");
        assert!(err.contains(what), "{what}: {err}");
        assert!(err.contains("light.bin"), "{err}");
    }
    // The untouched values pass the same bounds.
    let same = forge_light(shared_pack(), |_| {});
    assert_eq!(rainbake(&[os("inspect"), same.as_os_str()]).0, 0);
}

fn scene_error(text: &str) -> String {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("s.toml");
    fs::write(&p, text).unwrap();
    match rainbake::runtime::scene::Scene::load(&p) {
        Ok(_) => String::new(),
        Err(e) => e.to_string(),
    }
}

#[test]
fn scene_arrays_have_their_length_and_rain_one_default() {
    let base = "[camera]\nwidth = 64\nheight = 48\nhfov_deg = 40\n";
    let e = scene_error(&format!(
        "{base}[camera.pose]\nposition = [0.0, 0.0, 0.0, 5.0]\n[plate]\ncolor = [0.1, 0.1, 0.1]\n"
    ));
    assert!(
        e.contains("camera.pose.position") && e.contains("4 values") && e.contains("line 6"),
        "{e}"
    );
    let e = scene_error(&format!(
        "{base}[rain]\ndiameter_mm = [1.0]\n[plate]\ncolor = [0.1, 0.1, 0.1]\n"
    ));
    assert!(e.contains("rain.diameter_mm"), "{e}");
    let e = scene_error(&format!("{base}[plate]\ncolor = [0.1, 0.1, 0.1, 0.1]\n"));
    assert!(e.contains("plate.color") && e.contains("exactly 3"), "{e}");
    // No [rain] and a [rain] without a count: the same documented default.
    let d = tempfile::tempdir().unwrap();
    for (i, rain) in ["", "[rain]\nseed = 3\n"].iter().enumerate() {
        let p = d.path().join(format!("s{i}.toml"));
        fs::write(
            &p,
            format!("{base}{rain}[plate]\ncolor = [0.1, 0.1, 0.1]\n"),
        )
        .unwrap();
        let s = rainbake::runtime::scene::Scene::load(&p).unwrap();
        assert_eq!(
            s.drop_count(),
            rainbake::runtime::scene::DEFAULT_DROP_COUNT,
            "{rain}"
        );
        assert_eq!(s.drop_count(), 10_000);
    }
    // A plate count that would size a vector of a trillion frames.
    let e = scene_error(&format!(
        "{base}[plate]\ncolor = [0.1, 0.1, 0.1]\ncount = 1000000000000\n"
    ));
    assert!(e.contains("plate.count"), "{e}");
}

#[test]
fn manifest_errors_name_the_key() {
    let d = tempfile::tempdir().unwrap();
    let pack = d.path().join("m.rainpack");
    fs::create_dir(&pack).unwrap();
    for f in ["atlas.png", "light.bin"] {
        fs::copy(shared_pack().join(f), pack.join(f)).unwrap();
    }
    let mut m: serde_json::Value =
        serde_json::from_slice(&fs::read(shared_pack().join("manifest.json")).unwrap()).unwrap();
    m["strokes"][2]["peak_alpha"] = "bright".into();
    fs::write(pack.join("manifest.json"), serde_json::to_vec(&m).unwrap()).unwrap();
    let (code, _, err) = rainbake(&[os("inspect"), pack.as_os_str()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("strokes[2].peak_alpha"), "{err}");
    assert_eq!(err.matches("manifest.json").count(), 1, "path once: {err}");
}

#[test]
fn an_extreme_pixel_gives_a_pack_that_loads_or_a_clear_error() {
    use rainbake::imageio::{self, DecodeLimits, Encoding};
    let d = tempfile::tempdir().unwrap();
    for (k, value) in [(0, 3.0e38f32), (1, 1.0e20), (2, 65504.0)] {
        let clip = d.path().join(format!("exr{k}"));
        fs::create_dir(&clip).unwrap();
        for i in 1..=6 {
            let mut img = imageio::read_rgb(
                &common::sample_frame_path(i),
                Encoding::Linear,
                DecodeLimits::default(),
            )
            .unwrap();
            if i == 3 {
                img[[40, 50, 0]] = value;
            }
            imageio::write_exr_rgb(&clip.join(format!("f{i}.exr")), &img).unwrap();
        }
        let pack = d.path().join(format!("p{k}.rainpack"));
        let (code, out, err) = extract(&clip, &pack, &[]);
        if code == 0 {
            rainbake::pack::Pack::load(&pack).unwrap();
            assert!(!out.contains("NaN"), "{out}");
        } else {
            assert_eq!(code, 2, "{value}: {err}");
            assert!(err.contains("f3.exr"), "{value}: {err}");
        }
    }
}

/// Every entry under `dir`, recursively (to find anything a run wrote where it should not).
fn tree(dir: &Path) -> std::collections::BTreeSet<PathBuf> {
    let mut out = std::collections::BTreeSet::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                stack.push(p.clone());
            }
            out.insert(p);
        }
    }
    out
}

/// Random values for a scene: ordinary, or (when `hostile`) now and then at an edge or
/// absurd. Half the scenes (odd seeds) are not hostile, so the render path itself is
/// fuzzed as well as the checks in front of it.
struct Gen {
    r: common::Rng,
    hostile: bool,
}

impl Gen {
    fn num(&mut self, lo: f64, hi: f64) -> String {
        let pick = if self.hostile {
            self.r.next_u64() % 6
        } else {
            5
        };
        match pick {
            0 => ["0", "-1", "1e308", "-0.0", "1e-300", "nan", "inf"]
                [(self.r.next_u64() % 7) as usize]
                .into(),
            1 => format!("{}", (self.r.next_u64() % 100_000_000) as i64),
            _ => format!("{:.4}", self.r.range(lo, hi)),
        }
    }

    fn array(&mut self, n: usize, lo: f64, hi: f64) -> String {
        let len = if self.hostile && self.r.uniform() < 0.2 {
            (self.r.next_u64() % 5) as usize
        } else {
            n
        };
        let v: Vec<String> = (0..len).map(|_| self.num(lo, hi)).collect();
        format!("[{}]", v.join(", "))
    }

    fn maybe(&mut self, p: f64) -> bool {
        self.r.uniform() < p
    }
}

/// A random scene: every table the format knows, each present or not, with values from
/// ordinary to absurd, and now and then a key that does not exist.
fn random_scene(seed: u64, dir: &Path) -> String {
    let mut g = Gen {
        r: common::Rng(seed),
        hostile: seed.is_multiple_of(2),
    };
    let mut s = String::new();
    let dims = if g.hostile {
        ["64", "48", "1", "0", "16384", "100000"]
    } else {
        ["64", "48", "96", "32", "80", "1"]
    };
    let w = dims[(g.r.next_u64() % 6) as usize];
    let h = dims[(g.r.next_u64() % 6) as usize];
    s += &format!(
        "[camera]\nwidth = {w}\nheight = {h}\nexposure_s = {}\n",
        g.num(0.0, 0.05)
    );
    if g.maybe(0.9) {
        s += &format!("hfov_deg = {}\n", g.num(5.0, 120.0));
    } else {
        s += &format!(
            "[camera.intrinsics]\nfx = {}\nfy = {}\ncx = 32\ncy = 24\n",
            g.num(20.0, 500.0),
            g.num(20.0, 500.0)
        );
    }
    if g.maybe(0.5) {
        s += &format!(
            "[camera.pose]\nposition = {}\npitch_deg = {}\n",
            g.array(3, -10.0, 10.0),
            g.num(-60.0, 60.0)
        );
    }
    if g.maybe(0.8) {
        s += "[rain]\n";
        match g.r.next_u64() % 3 {
            0 => {
                s += &format!(
                    "count = {}\n",
                    g.num(0.0, 3000.0).split('.').next().unwrap()
                )
            }
            1 => s += &format!("rate_mm_h = {}\n", g.num(0.5, 20.0)),
            _ => {}
        }
        let d0 = g.num(0.2, 1.0);
        s += &format!(
            "diameter_mm = [{d0}, {}]\nnear = {}\nfar = {}\n",
            g.num(1.0, 4.0),
            g.num(0.2, 2.0),
            g.num(3.0, 20.0)
        );
    }
    s += "[plate]\n";
    match g.r.next_u64() % 4 {
        0 => s += &format!("frames = \"{}\"\n", dir.join("nowhere").display()),
        1 => s += &format!("frames = \"{}\"\n", common::sample_frame_path(1).display()),
        _ => {
            s += &format!(
                "color = {}\ncount = {}\n",
                g.array(3, 0.0, 1.0),
                1 + g.r.next_u64() % 3
            )
        }
    }
    if g.maybe(0.3) {
        s += &format!("[effects.blur]\nsigma = {}\n", g.num(0.3, 5.0));
    }
    if g.maybe(0.3) {
        s += &format!(
            "[effects.wind]\nvelocity = {}\ngust = {}\n",
            g.array(3, -10.0, 10.0),
            g.num(0.0, 1.0)
        );
    }
    if g.maybe(0.3) {
        s += &format!("[effects.darken]\namount = {}\n", g.num(0.0, 1.0));
    }
    if g.maybe(0.2) {
        s += &format!(
            "[effects.splatter]\nheight = {}\ndensity = {}\n",
            g.num(0.5, 3.0),
            g.num(0.0, 20.0)
        );
    }
    if g.hostile && g.maybe(0.1) {
        s += "[lighting]\nnonsense = 1\n";
    }
    s
}

fn render_in(dir: &Path, pack: &Path, scene: &Path) -> i32 {
    let out = dir.join("frames");
    let extra = ["--frames", "0-0", "--memory-budget", "1G", "-q"];
    let (code, err) = run_with_deadline(&cpu_render(pack, scene, &out, &extra), 120);
    assert!(
        [0, 1, 2].contains(&code),
        "exit {code} (101 is a panic, 134 an abort):\n{}\n{err}",
        fs::read_to_string(scene).unwrap()
    );
    if code != 0 {
        assert!(
            err.starts_with("error: "),
            "a failure explains itself: {err}"
        );
        let first = err.lines().next().unwrap_or("");
        let path = first
            .trim_start_matches("error: ")
            .split(": ")
            .next()
            .unwrap_or("");
        assert!(
            path.is_empty() || first.matches(path).count() == 1,
            "the path once: {first}"
        );
    }
    code
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig { cases: 40, failure_persistence: None, ..Default::default() })]

    /// Random scenes: no panic, no abort, no hang, and nothing written outside the frames
    /// folder (the only output the run names).
    #[test]
    fn random_scenes_fail_cleanly(seed in proptest::prelude::any::<u64>()) {
        let d = tempfile::tempdir().unwrap();
        let scene = d.path().join("s.toml");
        fs::write(&scene, random_scene(seed, d.path())).unwrap();
        let before = tree(d.path());
        render_in(d.path(), shared_pack(), &scene);
        let frames = d.path().join("frames");
        let stray: Vec<_> = tree(d.path()).difference(&before).filter(|p| !p.starts_with(&frames)).cloned().collect();
        proptest::prop_assert!(stray.is_empty(), "written outside the output: {stray:?}");
    }

    /// Packs with random damage (bytes flipped, files cut short, manifest values replaced by
    /// absurd ones): inspect and render refuse them or work, never crash.
    #[test]
    fn mutated_packs_fail_cleanly(seed in proptest::prelude::any::<u64>()) {
        let mut r = common::Rng(seed);
        let d = tempfile::tempdir().unwrap();
        let pack = d.path().join("m.rainpack");
        fs::create_dir(&pack).unwrap();
        for f in ["manifest.json", "atlas.png", "light.bin"] {
            fs::copy(shared_pack().join(f), pack.join(f)).unwrap();
        }
        let victim = pack.join(["manifest.json", "atlas.png", "light.bin"][(r.next_u64() % 3) as usize]);
        let mut bytes = fs::read(&victim).unwrap();
        match r.next_u64() % 3 {
            0 => bytes.truncate((r.next_u64() as usize) % bytes.len().max(1)),
            1 => for _ in 0..1 + r.next_u64() % 8 {
                let i = (r.next_u64() as usize) % bytes.len();
                bytes[i] ^= 1 << (r.next_u64() % 8);
            },
            _ => {
                let mut m: serde_json::Value = serde_json::from_slice(&fs::read(pack.join("manifest.json")).unwrap()).unwrap();
                let keys = [("atlas", "cell_width"), ("atlas", "columns"), ("light", "bands"), ("light", "table_resolution"), ("rain", "direction_deg"), ("source", "width")];
                let (a, b) = keys[(r.next_u64() % keys.len() as u64) as usize];
                let vals = [serde_json::json!(0), serde_json::json!(-1), serde_json::json!(4294967295u64), serde_json::json!(1e300), serde_json::json!("x"), serde_json::Value::Null];
                m[a][b] = vals[(r.next_u64() % vals.len() as u64) as usize].clone();
                if r.uniform() < 0.5 {
                    let n = m["strokes"].as_array().map_or(0, |s| s.len());
                    if n > 0 {
                        m["strokes"][(r.next_u64() as usize) % n]["cell"] = serde_json::json!([4294967295u64, 0, 16, 64]);
                    }
                }
                bytes = serde_json::to_vec(&m).unwrap();
                fs::write(pack.join("manifest.json"), &bytes).unwrap();
                bytes = fs::read(&victim).unwrap();
            }
        }
        fs::write(&victim, &bytes).unwrap();
        let (code, err) = run_with_deadline(&[os("inspect"), pack.as_os_str()], 60);
        proptest::prop_assert!([0, 2].contains(&code), "inspect exit {code}: {err}");
        let scene = d.path().join("s.toml");
        fs::write(&scene, "[camera]\nwidth = 64\nheight = 48\nhfov_deg = 40\n[rain]\ncount = 500\n[plate]\ncolor = [0.2, 0.2, 0.2]\n").unwrap();
        let before = tree(d.path());
        render_in(d.path(), &pack, &scene);
        let frames = d.path().join("frames");
        let stray: Vec<_> = tree(d.path()).difference(&before).filter(|p| !p.starts_with(&frames)).cloned().collect();
        proptest::prop_assert!(stray.is_empty(), "written outside the output: {stray:?}");
    }
}

#[test]
fn a_huge_frame_range_or_an_impossible_report_folder_is_refused_before_work() {
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("s.toml");
    fs::write(
        &scene,
        "[camera]\nwidth = 32\nheight = 24\nhfov_deg = 40\n[rain]\ncount = 50\n[lighting]\nopacity_gain = 3.0\n[plate]\ncolor = [0.2, 0.2, 0.2]\n",
    )
    .unwrap();
    let out = d.path().join("frames");
    let render = |frames: &str| {
        Command::new(env!("CARGO_BIN_EXE_rainbake"))
            .args([
                os("render"),
                shared_pack().as_os_str(),
                os("--scene"),
                scene.as_os_str(),
            ])
            .args([
                os("--out"),
                out.as_os_str(),
                os("--device"),
                os("cpu"),
                os("--frames"),
                os(frames),
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    // A colour plate serves any frame, but not 2^64 of them.
    let out_all = render("0-18446744073709551615").wait_with_output().unwrap();
    assert_eq!(out_all.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out_all.stderr).contains("split the range"));
    // The render log (here the opacity gain's line) survives a closed pipe.
    let mut child = render("0-1");
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(out.join("frame_00001.png").is_file());
    // A report into a folder that cannot be made (a regular file stands where it would go)
    // is refused before the extract runs; one into a folder that is merely missing gets it.
    let clip = clip_in(d.path());
    let pack = d.path().join("p.rainpack");
    std::fs::write(d.path().join("afile"), b"mine").unwrap();
    let report = d.path().join("afile/such/r.json");
    let (code, _, err) = extract(&clip, &pack, &["--report", report.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("afile/such/r.json"), "{err}");
    assert!(!pack.exists());
    assert_eq!(std::fs::read(d.path().join("afile")).unwrap(), b"mine");
    let report = d.path().join("no/such/r.json");
    let (code, _, err) = extract(&clip, &pack, &["--report", report.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(report.is_file() && pack.join("manifest.json").is_file());
}

#[test]
fn a_temp_dir_is_made_and_removed_or_refused_and_no_strokes_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let pack = d.path().join("p.rainpack");
    // A missing --temp-dir is made for the run and removed after it (tiled here, so its
    // scratch went through it); a file is not a folder.
    let missing = d.path().join("no-such-dir").join("scratch");
    let (code, _, err) = extract(
        &clip,
        &pack,
        &["--tile", "64", "--temp-dir", missing.to_str().unwrap()],
    );
    assert_eq!(code, 0, "{err}");
    assert!(!d.path().join("no-such-dir").exists());
    fs::remove_dir_all(&pack).unwrap();
    let file = d.path().join("a-file");
    fs::write(&file, b"x").unwrap();
    let (code, _, err) = extract(&clip, &pack, &["--temp-dir", file.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("not a folder"), "{err}");
    let (code, _, err) = extract(&clip, &pack, &["--strokes", "0"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--strokes 0"), "{err}");
    assert!(!pack.exists());
}

#[test]
fn a_depth_map_no_effect_reads_is_still_checked() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("frames");
    // Missing: the error names the file, though no effect would read it.
    let scene = write_scene(
        d.path(),
        "[camera]\nwidth = 64\nheight = 48\nhfov_deg = 40\n[rain]\ncount = 100\n[plate]\ncolor = [0.2, 0.2, 0.2]\n[depth]\nimage = \"nope.png\"\n",
    );
    let (code, _, err) = rainbake(&cpu_render(shared_pack(), &scene, &out, &[]));
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("nope.png"), "{err}");
    // Another size than the camera's.
    let depth = d.path().join("depth.png");
    image::GrayImage::new(32, 24).save(&depth).unwrap();
    let scene = write_scene(
        d.path(),
        "[camera]\nwidth = 64\nheight = 48\nhfov_deg = 40\n[rain]\ncount = 100\n[plate]\ncolor = [0.2, 0.2, 0.2]\n[depth]\nimage = \"depth.png\"\n",
    );
    let (code, _, err) = rainbake(&cpu_render(shared_pack(), &scene, &out, &[]));
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("depth.png") && err.contains("32×24"), "{err}");
}

#[test]
fn manifest_values_no_solve_could_give_are_refused_by_key() {
    // Each edit alone, on a copy of a good pack: the loader names the key.
    type Edit = fn(&mut serde_json::Value);
    let edits: [(&str, Edit); 9] = [
        ("source.width", |m| m["source"]["width"] = 0.into()),
        ("source.height", |m| {
            m["source"]["height"] = 4_294_967_295u64.into()
        }),
        ("source.frames", |m| {
            m["source"]["frames"] = serde_json::json!([])
        }),
        ("rain.direction_deg", |m| {
            m["rain"]["direction_deg"] = 1e30.into()
        }),
        ("rain.direction_confidence", |m| {
            m["rain"]["direction_confidence"] = (-7.0).into()
        }),
        ("rain.color", |m| {
            m["rain"]["color"] = serde_json::json!([-1.0, 1e30, 5.0])
        }),
        ("strokes[1].peak_alpha", |m| {
            m["strokes"][1]["peak_alpha"] = (-3.0).into()
        }),
        ("strokes[0].source_position", |m| {
            m["strokes"][0]["source_position"] = serde_json::json!([1e30, 5.0])
        }),
        ("strokes[2].cell_length_px", |m| {
            m["strokes"][2]["cell_length_px"] = (-1.0).into()
        }),
    ];
    let d = tempfile::tempdir().unwrap();
    let good: serde_json::Value =
        serde_json::from_slice(&fs::read(shared_pack().join("manifest.json")).unwrap()).unwrap();
    for (key, edit) in edits {
        let pack = d
            .path()
            .join(format!("{}.rainpack", key.replace(['[', ']', '.'], "_")));
        fs::create_dir(&pack).unwrap();
        for f in ["atlas.png", "light.bin"] {
            fs::copy(shared_pack().join(f), pack.join(f)).unwrap();
        }
        let mut m = good.clone();
        edit(&mut m);
        fs::write(pack.join("manifest.json"), serde_json::to_vec(&m).unwrap()).unwrap();
        let (code, _, err) = rainbake(&[os("inspect"), pack.as_os_str()]);
        assert_eq!(code, 2, "{key}: {err}");
        assert!(err.contains(key), "{key}: {err}");
        assert!(
            !err.contains("000000000000"),
            "{key}: numbers written short: {err}"
        );
    }
}

#[test]
fn a_pack_is_never_a_frames_folder() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    // A copy of a good pack, so the shared one is never at risk.
    let pack = d.path().join("keep.rainpack");
    fs::create_dir(&pack).unwrap();
    for f in ["manifest.json", "atlas.png", "light.bin"] {
        fs::copy(shared_pack().join(f), pack.join(f)).unwrap();
    }
    let out = d.path().join("new.rainpack");
    let (code, _, err) = extract(&clip, &out, &["--alpha", pack.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("keep.rainpack") && err.contains("pack"),
        "{err}"
    );
    let scene = write_scene(
        d.path(),
        "[camera]\nwidth = 64\nheight = 48\nhfov_deg = 40\n[rain]\ncount = 100\n[plate]\ncolor = [0.2, 0.2, 0.2]\n",
    );
    let (code, _, err) = rainbake(&cpu_render(shared_pack(), &scene, &pack, &[]));
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("keep.rainpack"), "{err}");
    // The pack is untouched and loads.
    assert_eq!(fs::read_dir(&pack).unwrap().count(), 3);
    rainbake::pack::Pack::load(&pack).unwrap();
    assert!(!out.exists());
}

#[test]
fn a_frame_range_past_the_clip_says_how_many_frames_it_found() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let pack = d.path().join("p.rainpack");
    // The copied clip holds frame_0002 to frame_0007: 3-10 finds five of the eight asked for.
    let mut args: Vec<&OsStr> = vec![os("extract"), clip.as_os_str(), os("-o"), pack.as_os_str()];
    args.extend(["--table-resolution", "8", "--frames", "3-10"].map(os));
    let (code, out, err) = rainbake(&args);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("asks for 8 frames") && err.contains("has 5"),
        "{err}"
    );
    assert!(out.contains("5 frames"), "{out}");
    // A range inside the clip says nothing.
    let args: Vec<&OsStr> = [
        os("extract"),
        clip.as_os_str(),
        os("-o"),
        pack.as_os_str(),
        os("--table-resolution"),
        os("8"),
        os("--frames"),
        os("2-5"),
    ]
    .to_vec();
    let (code, _, err) = rainbake(&args);
    assert_eq!(code, 0, "{err}");
    assert!(!err.contains("asks for"), "{err}");
}

/// Makes a FIFO at `p` (the `mkfifo` program).
fn mkfifo(p: &Path) {
    assert!(Command::new("mkfifo").arg(p).status().unwrap().success());
}

// Paths are paths: where a name leads is where the kernel says it leads, a stream is
// written into, ffmpeg sees only local files, a pack is read whole, and every check runs
// before the work.

/// Runs the binary in `dir` with `env`, returning (exit code, stdout, stderr).
fn rainbake_in(dir: &Path, args: &[&OsStr], env: &[(&str, &OsStr)]) -> (i32, String, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rainbake"));
    c.args(args).current_dir(dir).stdin(Stdio::null());
    for (k, v) in env {
        c.env(k, v);
    }
    let out = c.output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The first frame file of a clip folder, by name.
fn first_frame(clip: &Path) -> PathBuf {
    let mut names: Vec<PathBuf> = fs::read_dir(clip)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    names.remove(0)
}

/// A colour-plate scene of `w`×`h` with a few drops, in `dir`.
fn small_scene(dir: &Path, w: u32, h: u32) -> PathBuf {
    write_scene(
        dir,
        &format!(
            "[camera]\nwidth = {w}\nheight = {h}\nhfov_deg = 40\n[rain]\ncount = 200\n[plate]\ncolor = [0.2, 0.2, 0.2]\ncount = 400\n"
        ),
    )
}

#[test]
fn a_link_followed_by_dotdot_cannot_reach_an_input() {
    let d = tempfile::tempdir().unwrap();
    let root = fs::canonicalize(d.path()).unwrap();
    let clip = clip_in(&root);
    fs::create_dir_all(root.join("x/y")).unwrap();
    std::os::unix::fs::symlink(root.join("x/y"), root.join("lnk")).unwrap();
    // The kernel reads lnk/../.. as x/y's grandparent, the root; as text it would be `..`.
    let sneaky = |rest: &str| root.join("lnk/../..").join(rest);
    let frame = first_frame(&clip);
    let frame_name = frame.file_name().unwrap().to_str().unwrap().to_string();
    let before = fs::read(&frame).unwrap();
    let pack = root.join("p.rainpack");
    let bg = sneaky(&format!("clip/{frame_name}"));
    let (code, _, err) = extract(&clip, &pack, &["--background", bg.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("inside the clip"), "{err}");
    assert_eq!(fs::read(&frame).unwrap(), before, "the frame is untouched");
    let (code, _, err) = extract(&clip, &sneaky("clip"), &["--force"]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(fs::read_dir(&clip).unwrap().count(), 6, "the clip is whole");

    let (code, _, err) = extract(&clip, &pack, &[]);
    assert_eq!(code, 0, "{err}");
    let atlas = fs::read(pack.join("atlas.png")).unwrap();
    let sheet = sneaky("p.rainpack/atlas.png");
    let (code, _, err) = rainbake(&[
        os("inspect"),
        pack.as_os_str(),
        os("--contact-sheet"),
        sheet.as_os_str(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(fs::read(pack.join("atlas.png")).unwrap(), atlas);
    let merged = sneaky("p.rainpack");
    let (code, _, err) = rainbake(&[
        os("merge"),
        pack.as_os_str(),
        os("-o"),
        merged.as_os_str(),
        os("--force"),
    ]);
    assert_eq!(code, 2, "{err}");
    let scene = small_scene(&root, 64, 48);
    let out = sneaky("clip/frames");
    let (code, _, err) = rainbake(&cpu_render(
        &pack,
        &scene,
        &out,
        &["--plate", clip.to_str().unwrap(), "--frames", "0-0"],
    ));
    assert_eq!(code, 2, "{err}");
    assert!(!clip.join("frames").exists());
    rainbake::pack::Pack::load(&pack).unwrap();

    // A clip of links into a frame store: the store's frames are the clip's inputs.
    let store = clip;
    let linked = root.join("linked");
    fs::create_dir(&linked).unwrap();
    for e in fs::read_dir(&store).unwrap() {
        let p = e.unwrap().path();
        std::os::unix::fs::symlink(&p, linked.join(p.file_name().unwrap())).unwrap();
    }
    let (code, _, err) = extract(
        &linked,
        &root.join("q.rainpack"),
        &["--background", frame.to_str().unwrap()],
    );
    assert_eq!(code, 2, "{err}");
    assert_eq!(
        fs::read(&frame).unwrap(),
        before,
        "the store's frame is untouched"
    );
}

#[test]
fn a_report_into_redirected_stdout_appends_and_a_named_output_refuses_it() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let log = d.path().join("build.log");
    fs::write(&log, "first line\n").unwrap();
    let append = || fs::OpenOptions::new().append(true).open(&log).unwrap();
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_rainbake"))
            .arg("extract")
            .arg(&clip)
            .arg("-o")
            .arg(d.path().join("p.rainpack"))
            .args(FAST)
            .args(extra)
            .stdout(append())
            .stderr(Stdio::piped())
            .output()
            .unwrap()
    };
    let out = run(&["--report", "/dev/stdout"]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = fs::read_to_string(&log).unwrap();
    let rest = text
        .strip_prefix("first line\n")
        .expect("the log's own line stays first");
    let v: serde_json::Value = serde_json::from_str(rest).expect("the report was appended");
    assert_eq!(v["frames"], 6);
    // An image is written by name, atomically: standard output, even through a link with
    // the right extension, is refused, and the log kept.
    let link = d.path().join("plate.png");
    std::os::unix::fs::symlink("/dev/stdout", &link).unwrap();
    let out = run(&["--background", link.to_str().unwrap(), "--force"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("standard output"));
    assert_eq!(fs::read_to_string(&log).unwrap(), text);
}

/// Makes a `frames`-frame 64×48 video at `path` (named as ffmpeg must not read it: `file:`
/// and the absolute path).
fn test_video(path: &Path, frames: u32) {
    let abs = format!("file:{}", path.display());
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-f", "lavfi", "-i"])
        .arg("testsrc=size=64x48:rate=10")
        .args(["-frames:v", &frames.to_string(), "-pix_fmt", "yuv420p"])
        .arg(abs)
        .status()
        .expect("the ffmpeg program (scripts/test.sh installs it)");
    assert!(status.success());
}

#[test]
fn video_names_are_local_files_never_urls_protocols_or_options() {
    let d = tempfile::tempdir().unwrap();
    let root = fs::canonicalize(d.path()).unwrap();
    test_video(&root.join("x.mp4"), 20);
    // Nothing may connect here: a name that reads as a URL to this port is a local file.
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    listener.set_nonblocking(true).unwrap();
    let port = listener.local_addr().unwrap().port();
    let url_dir = root.join(format!("http:/127.0.0.1:{port}"));
    fs::create_dir_all(&url_dir).unwrap();
    test_video(&url_dir.join("v.mp4"), 5);
    for name in [
        "file:x.mp4",
        "concat:x.mp4|x.mp4",
        "-clip.mp4",
        "pipe:0.mp4",
    ] {
        test_video(&root.join(name), 5);
    }
    let url = format!("http://127.0.0.1:{port}/v.mp4");
    for name in [
        "file:x.mp4",
        "concat:x.mp4|x.mp4",
        "-clip.mp4",
        "pipe:0.mp4",
        url.as_str(),
    ] {
        let (code, out, err) = rainbake_in(
            &root,
            &[
                os("extract"),
                os("-o"),
                os("out.rainpack"),
                os("--force"),
                os("--report"),
                os("-"),
                os("--table-resolution"),
                os("8"),
                os("-q"),
                os("--"),
                os(name),
            ],
            &[],
        );
        assert_eq!(code, 0, "{name}: {err}");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        assert_eq!(
            v["frames"], 5,
            "{name} is read as the 5-frame file of that name"
        );
    }
    // A preview named like a URL is written by rainbake to the local file of that name.
    let scene = small_scene(&root, 64, 48);
    let preview = format!("http://127.0.0.1:{port}/leak.mkv");
    let (code, _, err) = rainbake_in(
        &root,
        &cpu_render(
            shared_pack(),
            &scene,
            Path::new("frames"),
            &["--frames", "0-2", "--preview", &preview, "-q"],
        ),
        &[],
    );
    assert_eq!(code, 0, "{err}");
    assert!(url_dir.join("leak.mkv").is_file());
    assert!(
        matches!(listener.accept(), Err(e) if e.kind() == std::io::ErrorKind::WouldBlock),
        "nothing connected to the port"
    );
}

/// A `bin` folder in `dir` whose `ffprobe` and `ffmpeg` hang without a word (ffmpeg still
/// answers `-version`, as a real one would before it hangs on the work).
fn hanging_tools(dir: &Path) -> std::ffi::OsString {
    use std::os::unix::fs::PermissionsExt;
    let bin = dir.join("bin");
    fs::create_dir_all(&bin).unwrap();
    for (name, text) in [
        ("ffprobe", "#!/bin/sh\nexec sleep 60\n"),
        (
            "ffmpeg",
            "#!/bin/sh\nif [ \"$1\" = -version ]; then echo fake; exit 0; fi\nexec sleep 60\n",
        ),
    ] {
        let p = bin.join(name);
        fs::write(&p, text).unwrap();
        fs::set_permissions(&p, fs::Permissions::from_mode(0o755)).unwrap();
    }
    let mut path = bin.into_os_string();
    path.push(":");
    path.push(std::env::var_os("PATH").unwrap_or_default());
    path
}

#[test]
fn a_hung_ffprobe_or_ffmpeg_is_stopped_by_its_timeout() {
    let d = tempfile::tempdir().unwrap();
    let root = fs::canonicalize(d.path()).unwrap();
    let path = hanging_tools(&root);
    fs::write(root.join("v.mp4"), b"not really a video").unwrap();
    let env = [
        ("PATH", path.as_os_str()),
        ("RAINBAKE_TOOL_TIMEOUT", os("1")),
    ];
    let t0 = std::time::Instant::now();
    let (code, _, err) = rainbake_in(&root, &[os("extract"), os("v.mp4")], &env);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("ffprobe said nothing for 1 s"), "{err}");
    let scene = small_scene(&root, 32, 24);
    let (code, _, err) = rainbake_in(
        &root,
        &cpu_render(
            shared_pack(),
            &scene,
            Path::new("frames"),
            &["--frames", "0-2", "--preview", "p.mp4"],
        ),
        &env,
    );
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("ffmpeg said nothing for 1 s"), "{err}");
    assert!(t0.elapsed().as_secs() < 30, "stopped, not waited out");
    assert!(!root.join("p.mp4").exists());
    let temps = names_in(&root, |n| n.contains(".rainbake-"));
    assert!(temps.is_empty(), "{temps:?}");
}

#[test]
fn a_stopped_render_leaves_no_preview_that_comes_back() {
    let d = tempfile::tempdir().unwrap();
    let root = fs::canonicalize(d.path()).unwrap();
    let scene = small_scene(&root, 320, 240);
    let mut child = Command::new(env!("CARGO_BIN_EXE_rainbake"))
        .args(cpu_render(
            shared_pack(),
            &scene,
            &root.join("frames"),
            &["--frames", "0-399", "--preview", "p.mp4", "-q"],
        ))
        .current_dir(&root)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while fs::read_dir(root.join("frames")).map_or(0, |d| d.count()) < 4 {
        assert!(t0.elapsed().as_secs() < 60, "no frame came");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    unsafe {
        libc::kill(child.id() as i32, libc::SIGTERM);
    }
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(128 + libc::SIGTERM));
    // An encoder left running would write its pending file again after the removal.
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let left = names_in(&root, |n| n.contains("p.mp4"));
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn a_pack_read_while_it_is_replaced_is_one_whole_pack() {
    use rainbake::pack::Pack;
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let (a, b) = (d.path().join("a.rainpack"), d.path().join("b.rainpack"));
    assert_eq!(extract(&clip, &a, &["--strokes", "3"]).0, 0);
    assert_eq!(extract(&clip, &b, &["--strokes", "5"]).0, 0);
    let (pa, pb) = (Pack::load(&a).unwrap(), Pack::load(&b).unwrap());
    assert_ne!(pa.manifest.strokes.len(), pb.manifest.strokes.len());
    let target = d.path().join("p.rainpack");
    pa.clone().save(&target).unwrap();
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let writer = {
        let (target, done) = (target.clone(), done.clone());
        let (mut pa, mut pb) = (pa.clone(), pb.clone());
        std::thread::spawn(move || {
            for i in 0..150 {
                let p = if i % 2 == 0 { &mut pb } else { &mut pa };
                p.save(&target).unwrap();
            }
            done.store(true, std::sync::atomic::Ordering::SeqCst);
        })
    };
    let mut loads = 0;
    while !done.load(std::sync::atomic::Ordering::SeqCst) {
        let p = Pack::load(&target).unwrap_or_else(|e| panic!("load {loads}: {e}"));
        let strokes = p.manifest.strokes.len();
        let whole = if strokes == pa.manifest.strokes.len() {
            p.atlas == pa.atlas && p.light == pa.light
        } else {
            p.atlas == pb.atlas && p.light == pb.light
        };
        assert!(
            whole,
            "load {loads}: one pack's manifest with another's files"
        );
        loads += 1;
    }
    writer.join().unwrap();
    assert!(loads > 10, "{loads} loads");
}

#[test]
fn two_frames_with_one_name_are_refused_before_work() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let frame = first_frame(&clip);
    let twin = frame.with_extension("jpg");
    image::open(&frame).unwrap().to_rgb8().save(&twin).unwrap();
    let pack = d.path().join("p.rainpack");
    let alpha = d.path().join("alpha");
    let (code, _, err) = extract(&clip, &pack, &["--alpha", alpha.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    let (a, b) = (
        frame.file_name().unwrap().to_str().unwrap(),
        twin.file_name().unwrap().to_str().unwrap(),
    );
    assert!(err.contains(a) && err.contains(b), "{err}");
    assert!(!pack.exists() && !alpha.exists());
}

#[test]
fn every_check_runs_before_the_work() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    // A name with no room for its temporary and lock names.
    let long = d.path().join(format!("{}.rainpack", "a".repeat(230)));
    let (code, _, err) = extract(&clip, &long, &[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("too long"), "{err}");
    // A panorama no light could make: refused now, not when the built pack fails to load.
    let pano = d.path().join("pano.exr");
    image::Rgb32FImage::from_pixel(16, 8, image::Rgb([1e30f32, 1.0, 1.0]))
        .save(&pano)
        .unwrap();
    let pack = d.path().join("p.rainpack");
    let (code, _, err) = extract(&clip, &pack, &["--env", pano.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("pano.exr") && err.contains("1e30"), "{err}");
    assert!(!err.contains("load back"), "{err}");
    assert!(!pack.exists());
    // The same bounds in render: a plate, a panorama and a depth out of them.
    let scene = small_scene(d.path(), 16, 8);
    let frames = d.path().join("frames");
    let (code, _, err) = rainbake(&cpu_render(
        shared_pack(),
        &scene,
        &frames,
        &["--plate", pano.to_str().unwrap(), "--frames", "0-0"],
    ));
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("beyond"), "{err}");
    let depth = d.path().join("depth.exr");
    image::Rgb32FImage::from_pixel(16, 8, image::Rgb([f32::NAN; 3]))
        .save(&depth)
        .unwrap();
    let scene = write_scene(
        d.path(),
        &format!(
            "[camera]\nwidth = 16\nheight = 8\nhfov_deg = 40\n[rain]\ncount = 10\n[plate]\ncolor = [0.2, 0.2, 0.2]\n[depth]\nimage = \"{}\"\n[effects.depth_clip]\n",
            depth.display()
        ),
    );
    let (code, _, err) = rainbake(&cpu_render(shared_pack(), &scene, &frames, &[]));
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("depth.exr") && err.contains("no depth"),
        "{err}"
    );
    assert!(!frames.exists());
    // A huge sparse frame is refused by its size, before a byte of it is read.
    let sparse = clip.join("frame_9000.png");
    let f = fs::File::create(&sparse).unwrap();
    use std::io::Write;
    (&f).write_all(&common::png_header(16000, 16000)).unwrap();
    f.set_len(8 << 30).unwrap();
    let (code, _, err) = extract(&clip, &pack, &[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("frame_9000.png"), "{err}");
    fs::remove_file(&sparse).unwrap();
    // Merge has a budget like the others.
    let (code, _, err) = rainbake(&[
        os("merge"),
        shared_pack().as_os_str(),
        os("-o"),
        d.path().join("m.rainpack").as_os_str(),
        os("--memory-budget"),
        os("1K"),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("merging these 1 packs would need"), "{err}");
    // A temporary folder inside the pack it would be replaced with.
    let (code, _, err) = extract(
        &clip,
        &pack,
        &[
            "--tile",
            "64",
            "--temp-dir",
            pack.join("t").to_str().unwrap(),
        ],
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("inside the pack"), "{err}");
    assert!(!pack.exists());
}

#[test]
fn only_rainbakes_own_temporaries_and_packs_are_replaced() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    // A user's folder that happens to have a temporary's name, and no marker.
    let users = d.path().join(".p.rainpack.rainbake-tmp-2147483632-0");
    fs::create_dir(&users).unwrap();
    fs::write(users.join("notes.txt"), "mine").unwrap();
    let pack = d.path().join("p.rainpack");
    let (code, _, err) = extract(&clip, &pack, &[]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(fs::read_to_string(users.join("notes.txt")).unwrap(), "mine");
    // A pack's file names are not a pack: an atlas.png that is a folder.
    let fake = d.path().join("fake.rainpack");
    fs::create_dir(&fake).unwrap();
    fs::copy(pack.join("manifest.json"), fake.join("manifest.json")).unwrap();
    fs::create_dir(fake.join("atlas.png")).unwrap();
    fs::write(fake.join("atlas.png/painting.kra"), "mine").unwrap();
    let (code, _, err) = extract(&clip, &fake, &[]);
    assert_eq!(code, 2, "{err}");
    assert!(fake.join("atlas.png/painting.kra").exists());
    // A frame of the user's in a render's folder is not written over; an earlier render's is.
    let frames = d.path().join("frames");
    fs::create_dir(&frames).unwrap();
    fs::write(frames.join("frame_00000.png"), "mine").unwrap();
    let scene = small_scene(d.path(), 32, 24);
    let (code, _, err) = rainbake(&cpu_render(&pack, &scene, &frames, &["--frames", "0-1"]));
    assert_eq!(code, 2, "{err}");
    assert_eq!(
        fs::read_to_string(frames.join("frame_00000.png")).unwrap(),
        "mine"
    );
    let own = d.path().join("own");
    for _ in 0..2 {
        let (code, _, err) = rainbake(&cpu_render(&pack, &scene, &own, &["--frames", "0-1"]));
        assert_eq!(code, 0, "{err}");
    }
    // A folder named like a frame is skipped, and said so.
    fs::create_dir(clip.join("frame_0099.png")).unwrap();
    let (code, _, err) = rainbake(&[
        os("extract"),
        clip.as_os_str(),
        os("-o"),
        pack.as_os_str(),
        os("--table-resolution"),
        os("8"),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("frame_0099.png (a folder"), "{err}");
}

#[test]
fn particles_into_a_closed_pipe_end_quietly() {
    let d = tempfile::tempdir().unwrap();
    let scene = small_scene(d.path(), 32, 24);
    let mut child = Command::new(env!("CARGO_BIN_EXE_rainbake"))
        .args(cpu_render(
            shared_pack(),
            &scene,
            &d.path().join("frames"),
            &["--frames", "0-1", "--dump-particles", "/dev/stdout", "-q"],
        ))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A tmpfs mounted at `at` with `options`, unmounted when dropped; `None` where this
/// process may not mount (not root, or a container without the capability).
struct Mount(PathBuf);

impl Mount {
    fn tmpfs(at: &Path, options: &str) -> Option<Mount> {
        fs::create_dir_all(at).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", options, "tmpfs"])
            .arg(at)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Mount(at.to_path_buf()))
    }
}

impl Drop for Mount {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_leaves_no_lock_and_a_read_only_scratch_folder_says_so() {
    let d = tempfile::tempdir().unwrap();
    let clip = clip_in(d.path());
    let Some(_full) = Mount::tmpfs(&d.path().join("full"), "size=12k") else {
        eprintln!("SKIPPED: cannot mount a tmpfs here (needs root and CAP_SYS_ADMIN)");
        return;
    };
    // A pack does not fit in 12 KiB: the write fails for want of space, and neither the
    // half-built pack nor the lock is left behind.
    let pack = d.path().join("full/p.rainpack");
    let (code, _, err) = extract(&clip, &pack, &[]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("No space left"), "{err}");
    assert!(!pack.exists());
    assert!(leftovers(&pack).is_empty(), "{:?}", leftovers(&pack));
    // Full before the first write (the lock's pid): the lock goes too.
    {
        use std::io::Write;
        let mut filler = fs::File::create(d.path().join("full/filler")).unwrap();
        while filler.write_all(&[0u8; 4096]).is_ok() {}
    }
    let (code, _, err) = extract(&clip, &pack, &[]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("No space left"), "{err}");
    assert!(leftovers(&pack).is_empty(), "{:?}", leftovers(&pack));
    // A scratch folder on a read-only file system is called that, not short of space.
    let ro = d.path().join("ro");
    let Some(_ro) = Mount::tmpfs(&ro, "ro,size=1m") else {
        panic!("a read-write tmpfs mounted, a read-only one did not");
    };
    let (code, _, err) = extract(
        &clip,
        &d.path().join("q.rainpack"),
        &["--tile", "64", "--temp-dir", ro.to_str().unwrap()],
    );
    assert_ne!(code, 0, "{err}");
    assert!(err.contains("read-only"), "{err}");
    assert!(!err.contains("space"), "{err}");
}
