//! An H.264 preview of a render, encoded by the `ffmpeg` program as the frames are made:
//! each frame goes down ffmpeg's standard input as 8-bit sRGB (the same values as the PNG
//! frames), at the scene's frame rate, 4:2:0 at CRF 18 (visually lossless, playable
//! everywhere). The file is written to a temporary sibling and renamed into place only once
//! ffmpeg has finished, so a failed or killed render never leaves a truncated preview.

use crate::atomic::PendingFile;
use crate::runtime::error::RuntimeError;
use crate::runtime::frames::Frame;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// Containers a preview may be written in (by the file's extension).
pub const PREVIEW_EXTENSIONS: &[&str] = &["mp4", "mov", "mkv"];

/// A preview being encoded.
pub struct Preview {
    target: PathBuf,
    /// Taken by `finish`, which puts it in place.
    file: Option<PendingFile>,
    child: Child,
    width: usize,
    height: usize,
    bytes: Vec<u8>,
}

fn failed(path: &Path, message: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Write {
        path: path.to_path_buf(),
        message: message.to_string(),
    }
}

/// Whether the ffmpeg program can be started: a preview needs it, and a render that would
/// find out only after its last frame is refused before its first.
pub fn check_ffmpeg(path: &Path) -> Result<(), RuntimeError> {
    match Command::new("ffmpeg")
        .arg("-version")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
    {
        Ok(s) if s.success() => Ok(()),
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
    pub fn start(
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
        let child = Command::new("ffmpeg")
            .args([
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
            .args(["-f", format])
            .arg(file.path())
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| failed(target, format!("cannot start ffmpeg: {e}")))?;
        Ok(Preview {
            target: target.to_path_buf(),
            file: Some(file),
            child,
            width,
            height,
            bytes: Vec::with_capacity(width * height * 3),
        })
    }

    /// Sends one frame (linear RGB, sRGB-encoded as the PNG frames are).
    pub fn push(&mut self, frame: &Frame) -> Result<(), RuntimeError> {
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
        let stdin = self.child.stdin.as_mut().expect("piped");
        stdin
            .write_all(&self.bytes)
            .map_err(|e| self.ffmpeg_error(e))
    }

    /// Ends the stream, waits for ffmpeg and puts the preview in place.
    pub fn finish(mut self) -> Result<(), RuntimeError> {
        drop(self.child.stdin.take());
        let mut log = String::new();
        if let Some(mut err) = self.child.stderr.take() {
            use std::io::Read;
            let _ = err.read_to_string(&mut log);
        }
        let status = self
            .child
            .wait()
            .map_err(|e| failed(&self.target, format!("ffmpeg: {e}")))?;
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
        let _ = self.child.kill();
        let mut log = String::new();
        if let Some(mut err) = self.child.stderr.take() {
            use std::io::Read;
            let _ = err.read_to_string(&mut log);
        }
        let _ = self.child.wait();
        failed(
            &self.target,
            format!("ffmpeg stopped ({e}): {}", log.trim()),
        )
    }
}

impl Drop for Preview {
    fn drop(&mut self) {
        // An unfinished preview (an error elsewhere): stop the encoder; the pending file
        // removes what it wrote.
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
