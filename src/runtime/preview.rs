//! An H.264 preview of a render, encoded by the `ffmpeg` program as the frames are made:
//! each frame goes down ffmpeg's standard input as 8-bit sRGB (the same values as the PNG
//! frames), at the scene's frame rate, 4:2:0 at CRF 18 (visually lossless, playable
//! everywhere). The file is written to a temporary sibling and renamed into place only once
//! ffmpeg has finished, so a failed or killed render never leaves a truncated preview.

use crate::atomic::PendingFile;
use crate::child::Watched;
use crate::runtime::error::RuntimeError;
use crate::runtime::frames::Frame;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Containers a preview may be written in (by the file's extension).
pub(crate) const PREVIEW_EXTENSIONS: &[&str] = &["mp4", "mov", "mkv"];

/// A preview being encoded.
pub(crate) struct Preview {
    target: PathBuf,
    /// Dropped (killed and reaped) before the pending file, so it cannot write the file
    /// again once removed.
    child: Watched,
    /// Taken by `finish`, which puts it in place.
    file: Option<PendingFile>,
    width: usize,
    height: usize,
    bytes: Vec<u8>,
    /// ffmpeg's standard error, read to its end on a thread.
    errors: Option<std::thread::JoinHandle<String>>,
}

fn failed(path: &Path, message: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Write {
        path: path.to_path_buf(),
        message: message.to_string(),
    }
}

/// Whether the ffmpeg program can be started: a preview needs it, and a render that would
/// find out only after its last frame is refused before its first.
pub(crate) fn check_ffmpeg(path: &Path) -> Result<(), RuntimeError> {
    let mut cmd = Command::new("ffmpeg");
    cmd.arg("-version").stdin(Stdio::null());
    match crate::child::output(&mut cmd, "ffmpeg") {
        Ok(out) if out.status.success() => Ok(()),
        _ => Err(RuntimeError::Input {
            path: path.to_path_buf(),
            message: "a preview is encoded by the ffmpeg program, which is not installed \
                      (Debian/Ubuntu: apt install ffmpeg; macOS: brew install ffmpeg)"
                .into(),
        }),
    }
}

impl Preview {
    /// Starts ffmpeg encoding `width` × `height` frames at `fps` into a temporary sibling of
    /// `target`.
    pub(crate) fn start(
        target: &Path,
        width: usize,
        height: usize,
        fps: f64,
    ) -> Result<Preview, RuntimeError> {
        let file = PendingFile::new(target).map_err(|e| failed(target, e))?;
        // The container is the target's, not the temporary name's.
        let format = match target
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("mov") => "mov",
            Some("mkv") => "matroska",
            _ => "mp4",
        };
        let mut cmd = Command::new("ffmpeg");
        cmd.args([
            "-v", "error", "-nostdin", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
        ])
        .args(["-s", &format!("{width}x{height}"), "-r", &format!("{fps}")])
        .args([
            "-i", "pipe:0", "-c:v", "libx264", "-crf", "18", "-pix_fmt", "yuv420p",
        ])
        // Tagged as sRGB-encoded BT.709 primaries, which is what the frames hold.
        .args([
            "-color_primaries",
            "bt709",
            "-color_trc",
            "iec61966-2-1",
            "-colorspace",
            "bt709",
        ])
        // Only rainbake's own pending file, by its absolute path, as a local file.
        .args(["-f", format])
        .args(crate::child::LOCAL_ONLY)
        .arg(crate::child::media_arg(file.path()))
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
        let mut child = Watched::spawn(&mut cmd, "ffmpeg")
            .map_err(|e| failed(target, format!("cannot start ffmpeg: {e}")))?;
        // Its words, drained beside the frames (a full stderr pipe would stall it); every
        // frame it takes is a sign of life for the watch.
        let mut err = child.child.stderr.take().expect("piped");
        let errors = std::thread::spawn(move || {
            use std::io::Read;
            let mut s = String::new();
            let _ = err.read_to_string(&mut s);
            s
        });
        Ok(Preview {
            target: target.to_path_buf(),
            file: Some(file),
            child,
            errors: Some(errors),
            width,
            height,
            bytes: Vec::with_capacity(width * height * 3),
        })
    }

    /// Sends one frame (linear RGB, sRGB-encoded as the PNG frames are).
    pub(crate) fn push(&mut self, frame: &Frame) -> Result<(), RuntimeError> {
        let (h, w, _) = frame.rgb.dim();
        if (w, h) != (self.width, self.height) {
            return Err(failed(
                &self.target,
                format!(
                    "a {w}×{h} frame in a {}×{} preview",
                    self.width, self.height
                ),
            ));
        }
        self.bytes.clear();
        self.bytes.extend(
            frame
                .rgb
                .iter()
                .map(|v| (crate::imageio::linear_to_srgb(*v) * 255.0).round() as u8),
        );
        let stdin = self.child.child.stdin.as_mut().expect("piped");
        let written = stdin.write_all(&self.bytes);
        self.child.touch();
        written.map_err(|e| self.ffmpeg_error(e))
    }

    /// Ends the stream, waits for ffmpeg and puts the preview in place.
    pub(crate) fn finish(mut self) -> Result<(), RuntimeError> {
        drop(self.child.child.stdin.take());
        self.child.touch();
        let log = self.log();
        let status = self
            .child
            .wait()
            .map_err(|e| failed(&self.target, format!("ffmpeg: {e}")))?;
        if self.child.timed_out() {
            return Err(failed(&self.target, self.child.silence_message()));
        }
        if !status.success() {
            return Err(failed(
                &self.target,
                format!("ffmpeg failed ({status}): {}", log.trim()),
            ));
        }
        let file = self.file.take().expect("finished once");
        file.commit().map_err(|e| failed(&self.target, e))
    }

    /// A write into ffmpeg failed: it has died; say why, from its own words.
    fn ffmpeg_error(&mut self, e: std::io::Error) -> RuntimeError {
        let timed_out = self.child.timed_out();
        self.child.kill();
        let log = self.log();
        if timed_out {
            return failed(&self.target, self.child.silence_message());
        }
        failed(
            &self.target,
            format!("ffmpeg stopped ({e}): {}", log.trim()),
        )
    }
}

impl Preview {
    /// What ffmpeg wrote on its standard error (once it has closed it).
    fn log(&mut self) -> String {
        self.errors
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default()
    }
}

// An unfinished preview (an error elsewhere) is dropped with its encoder, which `Watched`
// kills and reaps, and its pending file, which removes what it wrote.
