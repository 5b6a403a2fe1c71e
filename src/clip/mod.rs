//! Footage in: a clip of frames from a static camera, decoded to linear f32 (docs/math.md
//! notation: frame k, pixel i, channel j).
//!
//! Footage reaches the rest of rainbake through one seam, [`FrameSource`]: what it is
//! called, how many frames of what size, and frame k decoded. [`open`] picks the source for
//! a path: a folder of image files ([`FolderSource`], natural order) or a video file
//! decoded by ffmpeg (`video.rs`). Clips for `extract` and plates for `render` are read
//! through the same sources.

mod folder;
mod source;
mod video;
mod window;

pub use folder::{
    FRAME_EXTENSIONS, FolderSource, frame_number, list_frames, natural_cmp, select_range,
};
pub use source::{
    ClipError, FrameRange, FrameSource, FrameSpan, LoadOptions, MAX_SAMPLE, MIN_FRAMES, Timecode,
    TimecodeRate, VideoOrigin, frames_count, hex,
};
pub use video::{
    ResolvedSpan, Transfer, VIDEO_EXTENSIONS, VideoInfo, VideoSource, is_video, resolve_span,
};
pub use window::{FrameWindow, windows};

use crate::imageio::Encoding;
use crate::progress::Progress;
use ndarray::Array3;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// A loaded clip: K frames of the same size, each `(height, width, 3)` f32.
#[derive(Clone, Debug)]
pub struct Clip {
    pub frames: Vec<Array3<f32>>,
    /// The file each frame came from, in the same order.
    pub paths: Vec<PathBuf>,
    pub width: usize,
    pub height: usize,
    /// SHA-256 over every frame file's name and bytes, in order: identifies the source.
    pub digest: String,
    pub encoding: Encoding,
    /// The video the frames came from, if they did.
    pub video: Option<crate::clip::VideoOrigin>,
}

impl Clip {
    /// Builds a clip from frames already in memory (tests, synthetic data). Checks sizes and
    /// the frame count like [`load`]; the digest covers the pixel values.
    pub fn from_frames(frames: Vec<Array3<f32>>) -> Result<Clip, ClipError> {
        let dir = PathBuf::from("<memory>");
        if frames.len() < MIN_FRAMES {
            return Err(ClipError::TooFewFrames {
                dir,
                count: frames.len(),
            });
        }
        let (h, w, c) = frames[0].dim();
        let mut hasher = Sha256::new();
        let mut paths = Vec::new();
        for (k, f) in frames.iter().enumerate() {
            let p = PathBuf::from(format!("<memory>/{k}"));
            if f.dim() != (h, w, c) || c != 3 {
                return Err(ClipError::SizeMismatch {
                    path: p,
                    expected: (w, h),
                    got: (f.dim().1, f.dim().0),
                });
            }
            for v in f.iter() {
                hasher.update(v.to_le_bytes());
            }
            paths.push(p);
        }
        Ok(Clip {
            frames,
            paths,
            width: w,
            height: h,
            digest: hex(&hasher.finalize()),
            encoding: Encoding::Linear,
            video: None,
        })
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
}

/// The source for `path` with the options' frame range applied: a video file (by its
/// extension, read through ffmpeg: [`VideoSource`]) or a folder of frames (a plate may be a
/// single frame; a clip needs [`MIN_FRAMES`], see [`scan`]).
pub fn open(path: &Path, options: &LoadOptions) -> Result<Box<dyn FrameSource>, ClipError> {
    open_at_least(path, options, 1)
}

fn open_at_least(
    path: &Path,
    options: &LoadOptions,
    min_frames: usize,
) -> Result<Box<dyn FrameSource>, ClipError> {
    if let Err(e) = std::fs::metadata(path)
        && e.kind() == std::io::ErrorKind::NotFound
    {
        return Err(ClipError::Missing {
            path: path.to_path_buf(),
        });
    }
    if is_video(path) && std::fs::metadata(path).is_ok_and(|m| !m.is_dir()) {
        return Ok(Box::new(VideoSource::open(path, options, min_frames)?));
    }
    Ok(Box::new(FolderSource::open(path, options, min_frames)?))
}

/// Opens a clip for extraction: [`open`], with at least [`MIN_FRAMES`] frames. Lists and
/// reads every header, nothing decoded: enough to size the job
/// ([`crate::bake::memory_estimate`]) before any pixel is allocated.
pub fn scan(path: &Path, options: &LoadOptions) -> Result<Box<dyn FrameSource>, ClipError> {
    open_at_least(path, options, MIN_FRAMES)
}

/// Loads a clip: [`scan`], then every frame decoded. Non-frame entries are skipped with a
/// note to `progress`.
pub fn load(dir: &Path, options: &LoadOptions, progress: &dyn Progress) -> Result<Clip, ClipError> {
    load_source(scan(dir, options)?.as_ref(), options, progress)
}

/// The note for an entry of a clip folder that is not read as a frame.
pub fn skip_note(path: &Path) -> String {
    if path.is_dir() {
        format!(
            "skipping {} (a folder, though named like a frame)",
            path.display()
        )
    } else {
        format!("skipping {} (not an image frame)", path.display())
    }
}

/// Decodes every frame of a source into a [`Clip`] (in parallel), checking each frame's
/// size and sample range.
pub fn load_source(
    source: &dyn FrameSource,
    options: &LoadOptions,
    progress: &dyn Progress,
) -> Result<Clip, ClipError> {
    for s in source.skipped() {
        progress.note(&skip_note(s));
    }
    let (width, height) = source.size();
    progress.stage("decode", source.len() as u64);
    let images = source.read_all(options.encoding, options.limits, progress)?;
    for (k, img) in images.iter().enumerate() {
        check_frame(&source.frame_path(k), img, width, height)?;
    }
    Ok(Clip {
        frames: images,
        paths: (0..source.len()).map(|k| source.frame_path(k)).collect(),
        width,
        height,
        digest: source.digest()?,
        encoding: options.encoding,
        video: source.video(),
    })
}

/// Refuses a decoded frame that is not `(height, width, 3)` or has a sample beyond
/// ±[`MAX_SAMPLE`], naming the file.
pub fn check_frame(
    path: &Path,
    img: &Array3<f32>,
    width: usize,
    height: usize,
) -> Result<(), ClipError> {
    check_sample_range(path, img)?;
    if img.dim() != (height, width, 3) {
        return Err(ClipError::SizeMismatch {
            path: path.to_path_buf(),
            expected: (width, height),
            got: (img.dim().1, img.dim().0),
        });
    }
    Ok(())
}

/// Refuses a frame with a sample beyond ±[`MAX_SAMPLE`] (not footage; its square would
/// overflow the energy), naming the file and the pixel.
pub fn check_sample_range(path: &Path, img: &Array3<f32>) -> Result<(), ClipError> {
    // The flat scan first (it vectorises; a NaN passes both, as it always did); the
    // indexed one only names the sample.
    let in_range = |c: &[f32]| {
        c.iter()
            .fold(true, |ok, v| ok & (v.abs() <= MAX_SAMPLE || v.is_nan()))
    };
    if img.as_slice().is_some_and(|s| s.chunks(4096).all(in_range)) {
        return Ok(());
    }
    match img.indexed_iter().find(|(_, v)| v.abs() > MAX_SAMPLE) {
        None => Ok(()),
        Some(((y, x, c), v)) => Err(ClipError::SampleRange {
            path: path.to_path_buf(),
            value: *v,
            x,
            y,
            channel: c,
        }),
    }
}
