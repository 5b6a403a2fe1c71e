//! Footage in: a clip of frames from a static camera, decoded to linear f32 (docs/math.md
//! notation: frame k, pixel i, channel j).
//!
//! Footage reaches the rest of rainbake through one seam, [`FrameSource`]: what it is
//! called, how many frames of what size, and frame k decoded. [`open`] picks the source for
//! a path; today that is a folder of image files ([`FolderSource`], natural order), and a
//! video reader plugs in beside it. Clips for `extract` and plates for `render` are read
//! through the same sources.

mod folder;
mod video;

pub use folder::{
    FRAME_EXTENSIONS, FolderSource, frame_number, list_frames, natural_cmp, select_range,
};
pub use video::{Transfer, VIDEO_EXTENSIONS, VideoInfo, VideoSource, is_video};

use crate::imageio::{DecodeLimits, Encoding, ImageIoError};
use crate::progress::Progress;
use ndarray::Array3;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// The paper: "S and α can be solved as long as the video has more than three frames".
pub const MIN_FRAMES: usize = 4;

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
    pub video: Option<crate::pack::manifest::VideoOrigin>,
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

#[derive(Debug, thiserror::Error)]
pub enum ClipError {
    #[error("{dir}: not a folder of frames ({what})")]
    NotADirectory { dir: PathBuf, what: String },
    #[error("{dir}: cannot list the folder: {source}")]
    List {
        dir: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "{dir}: {count} frame(s) found; at least {MIN_FRAMES} are needed (\"S and α can be solved as long as the video has more than three frames\")"
    )]
    TooFewFrames { dir: PathBuf, count: usize },
    #[error("{path}: frame is {}×{}, but the clip's first frame is {}×{}", got.0, got.1, expected.0, expected.1)]
    SizeMismatch {
        path: PathBuf,
        expected: (usize, usize),
        got: (usize, usize),
    },
    #[error("{dir}: frame range {range}: {message}")]
    BadRange {
        dir: PathBuf,
        range: String,
        message: String,
    },
    #[error(
        "{path}: pixel ({x}, {y}) channel {channel} is {value:e}, beyond ±{MAX_SAMPLE:e}: not footage a camera records"
    )]
    SampleRange {
        path: PathBuf,
        value: f32,
        x: usize,
        y: usize,
        channel: usize,
    },
    #[error("{path}: {what}")]
    Video { path: PathBuf, what: String },
    #[error(transparent)]
    Image(#[from] ImageIoError),
}

/// Options for [`load`].
#[derive(Clone, Debug, Default)]
pub struct LoadOptions {
    /// Inclusive range of frame numbers to keep (see [`select_range`]).
    pub range: Option<FrameRange>,
    pub encoding: Encoding,
    pub limits: DecodeLimits,
}

/// An inclusive range `A-B` of frame numbers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameRange {
    pub first: u64,
    pub last: u64,
}

impl std::str::FromStr for FrameRange {
    type Err = String;
    /// Parses `A-B` (inclusive) or a single frame `A`.
    fn from_str(s: &str) -> Result<Self, String> {
        let parse = |t: &str| {
            t.trim().parse::<u64>().map_err(|_| {
                format!("'{s}' is not a frame range: expected A-B with whole numbers, e.g. 1-20")
            })
        };
        let (a, b) = match s.split_once('-') {
            Some((a, b)) => (parse(a)?, parse(b)?),
            None => {
                let a = parse(s)?;
                (a, a)
            }
        };
        if a > b {
            return Err(format!("'{s}': the first frame is after the last"));
        }
        Ok(FrameRange { first: a, last: b })
    }
}

impl std::fmt::Display for FrameRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}-{}", self.first, self.last)
    }
}

/// A source of frames: everything the extractor and the renderer ask of footage. Frames
/// are numbered 0..len in playback order; every frame has the size [`FrameSource::size`]
/// says, known before any is decoded, so a job can be sized first.
///
/// To add a kind of footage (a video container, an image sequence on a server), implement
/// this trait in a module of `src/clip/` and return it from [`open`] for the paths it
/// recognises.
pub trait FrameSource: Send + Sync {
    /// The footage as the user named it (a folder, a file), for messages.
    fn origin(&self) -> &Path;
    /// Number of frames (after any range was applied).
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// (width, height) of every frame.
    fn size(&self) -> (usize, usize);
    /// Where frame k comes from, for messages and for naming per-frame outputs (a file; a
    /// container source names the file and the frame).
    fn frame_path(&self, k: usize) -> PathBuf;
    /// Entries of the footage that are not frames, skipped with a note.
    fn skipped(&self) -> &[PathBuf] {
        &[]
    }
    /// Frame k, `(height, width, 3)`, decoded as `encoding` asks, within `limits`.
    fn read(
        &self,
        k: usize,
        encoding: Encoding,
        limits: DecodeLimits,
    ) -> Result<Array3<f32>, ClipError>;
    /// Every frame, in order, advancing `progress` by one a frame. By default each is
    /// [`FrameSource::read`] in parallel; a stream (a video) reads them in one pass.
    fn read_all(
        &self,
        encoding: Encoding,
        limits: DecodeLimits,
        progress: &dyn Progress,
    ) -> Result<Vec<Array3<f32>>, ClipError> {
        use rayon::prelude::*;
        (0..self.len())
            .into_par_iter()
            .map(|k| {
                let img = self.read(k, encoding, limits);
                progress.advance(1);
                img
            })
            .collect()
    }
    /// SHA-256 (lower-case hex) of what identifies the source's frames, for the pack's
    /// `source_digest`.
    fn digest(&self) -> Result<String, ClipError>;
    /// What a container source is, for the pack's manifest (`None`: a folder of files).
    fn video(&self) -> Option<crate::pack::manifest::VideoOrigin> {
        None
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

/// Decodes every frame of a source into a [`Clip`] (in parallel), checking each frame's
/// size and sample range.
pub fn load_source(
    source: &dyn FrameSource,
    options: &LoadOptions,
    progress: &dyn Progress,
) -> Result<Clip, ClipError> {
    for s in source.skipped() {
        progress.note(&format!("skipping {} (not an image frame)", s.display()));
    }
    let (width, height) = source.size();
    progress.stage("decode", source.len() as u64);
    let images = source.read_all(options.encoding, options.limits, progress)?;
    for (k, img) in images.iter().enumerate() {
        let path = source.frame_path(k);
        check_sample_range(&path, img)?;
        if img.dim() != (height, width, 3) {
            return Err(ClipError::SizeMismatch {
                path,
                expected: (width, height),
                got: (img.dim().1, img.dim().0),
            });
        }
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

/// Largest magnitude of a frame's sample the solver accepts. Linear HDR footage stays far
/// below it (a 16-stop scene over a mid-grey of 0.18 peaks near 12,000); values such as
/// 3e38 are not footage, and their squares overflow the energy to NaN (docs/math.md §1).
pub const MAX_SAMPLE: f32 = 1e6;

fn check_sample_range(path: &Path, img: &Array3<f32>) -> Result<(), ClipError> {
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

/// Lower-case hex of a byte string.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_parse_and_reject_nonsense() {
        assert_eq!(
            "3-7".parse::<FrameRange>().unwrap(),
            FrameRange { first: 3, last: 7 }
        );
        assert_eq!(
            "5".parse::<FrameRange>().unwrap(),
            FrameRange { first: 5, last: 5 }
        );
        assert!("7-3".parse::<FrameRange>().is_err());
        assert!("a-b".parse::<FrameRange>().is_err());
    }
}
