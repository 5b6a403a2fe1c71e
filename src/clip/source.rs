//! What every kind of footage shares: the [`FrameSource`] seam, the options and frame
//! ranges it is opened with, and the errors it reports. The sources themselves
//! (`folder.rs`, `video.rs`) and the clip built from them (`mod.rs`) sit on top of this.

use crate::imageio::{DecodeLimits, Encoding, ImageIoError};
use crate::progress::Progress;
use ndarray::Array3;
use std::path::{Path, PathBuf};

/// The paper: "S and α can be solved as long as the video has more than three frames".
pub const MIN_FRAMES: usize = 4;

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
    #[error("{dir}: holds no image files (PNG, JPEG, TIFF, EXR)")]
    Empty { dir: PathBuf },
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
    #[error("{path}: pixel ({x}, {y}) channel {channel} is {value} (not a finite number)")]
    NonFinite {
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

/// Options for opening footage ([`super::open`], [`super::load`]).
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
/// this trait in a module of `src/clip/` and return it from [`super::open`] for the paths it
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
    /// Whether frames are best read one after another, in order (a stream: a video), rather
    /// than several at once ([`FrameSource::read`] in parallel, a folder's files).
    fn sequential(&self) -> bool {
        false
    }
    /// SHA-256 (lower-case hex) of what identifies the source's frames, for the pack's
    /// `source_digest`.
    fn digest(&self) -> Result<String, ClipError>;
    /// What a container source is, for the pack's manifest (`None`: a folder of files).
    fn video(&self) -> Option<crate::pack::manifest::VideoOrigin> {
        None
    }
}

/// Largest magnitude of a frame's sample the solver accepts. Linear HDR footage stays far
/// below it (a 16-stop scene over a mid-grey of 0.18 peaks near 12,000); values such as
/// 3e38 are not footage, and their squares overflow the energy to NaN (docs/math.md §1).
pub const MAX_SAMPLE: f32 = 1e6;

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
