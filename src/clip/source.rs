//! What every kind of footage shares: the [`FrameSource`] seam, the options and frame
//! ranges it is opened with, and the errors it reports. The sources themselves
//! (`folder.rs`, `video.rs`) and the clip built from them (`mod.rs`) sit on top of this.

use crate::imageio::{DecodeLimits, Encoding, ImageIoError};
use crate::progress::Progress;
use ndarray::Array3;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The paper: "S and α can be solved as long as the video has more than three frames".
pub const MIN_FRAMES: usize = 4;

#[derive(Debug, thiserror::Error)]
pub enum ClipError {
    #[error("{dir}: not a folder of frames ({what})")]
    NotADirectory { dir: PathBuf, what: String },
    #[error("{path}: does not exist (a clip is a folder of frames or a video file)")]
    Missing { path: PathBuf },
    #[error(
        "{dir}: {first} and {second} are both frame {stem}: the outputs written per frame (α, derained frames, motion masks) are named by it, and one would overwrite the other; keep one of them"
    )]
    SameStem {
        dir: PathBuf,
        first: String,
        second: String,
        stem: String,
    },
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

/// A SMPTE timecode `HH:MM:SS:FF`; `;` before FF marks drop-frame counting (29.97 and
/// 59.94 fps: frame labels 00 and 01, or 00 to 03, are skipped at the start of every
/// minute not divisible by ten, so the labels keep pace with the clock).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Timecode {
    pub hours: u32,
    pub minutes: u32,
    pub seconds: u32,
    pub frames: u32,
    pub drop_frame: bool,
}

/// The timebase a timecode counts in: whole frames a second, and the labels dropped a
/// minute (0 for non-drop-frame).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TimecodeRate {
    pub nominal: u32,
    pub drop: u32,
}

impl TimecodeRate {
    /// The timebase of footage at `fps`: the nearest whole rate, with drop-frame counting
    /// when asked for and the rate is 29.97 or 59.94 (30000/1001, 60000/1001).
    pub fn new(fps: f64, drop_frame: bool) -> Result<TimecodeRate, String> {
        let nominal = fps.round();
        if !(fps.is_finite() && (1.0..=1000.0).contains(&nominal)) {
            return Err(format!(
                "its frame rate ({fps}) cannot count timecode; give frame numbers"
            ));
        }
        let nominal = nominal as u32;
        let ntsc = (fps - f64::from(nominal) * 1000.0 / 1001.0).abs() < 1e-3;
        let drop = match (drop_frame, nominal) {
            (false, _) => 0,
            (true, 30) if ntsc => 2,
            (true, 60) if ntsc => 4,
            (true, _) => {
                return Err(format!(
                    "drop-frame timecode (HH:MM:SS;FF) exists only at 29.97 and 59.94 fps, and it is {fps:.3} fps; write HH:MM:SS:FF"
                ));
            }
        };
        Ok(TimecodeRate { nominal, drop })
    }
}

impl Timecode {
    /// Frames from 00:00:00:00 to this label at `rate`; a label the rate cannot show (FF
    /// at or above the rate, or a dropped label) is an error.
    pub fn frame_number(&self, rate: TimecodeRate) -> Result<u64, String> {
        let n = rate.nominal;
        if self.frames >= n {
            return Err(format!(
                "{self}: frame {} does not exist at {n} frames a second (FF is 0 to {})",
                self.frames,
                n - 1
            ));
        }
        if rate.drop > 0
            && self.seconds == 0
            && !self.minutes.is_multiple_of(10)
            && self.frames < rate.drop
        {
            return Err(format!(
                "{self}: drop-frame timecode skips this label (frames 0 to {} of every minute not divisible by ten)",
                rate.drop - 1
            ));
        }
        let minutes = u64::from(self.hours) * 60 + u64::from(self.minutes);
        let seconds = minutes * 60 + u64::from(self.seconds);
        let dropped = u64::from(rate.drop) * (minutes - minutes / 10);
        Ok(seconds * u64::from(n) + u64::from(self.frames) - dropped)
    }

    /// The label of the frame `count` frames after 00:00:00:00 at `rate` (the inverse of
    /// [`Timecode::frame_number`]).
    pub fn from_frame_number(count: u64, rate: TimecodeRate) -> Timecode {
        let (n, d) = (u64::from(rate.nominal), u64::from(rate.drop));
        let mut label = count;
        if d > 0 {
            let per_ten = n * 600 - d * 9;
            let per_minute = n * 60 - d;
            let (tens, rest) = (count / per_ten, count % per_ten);
            label += d * 9 * tens;
            if rest >= d {
                label += d * ((rest - d) / per_minute);
            }
        }
        Timecode {
            hours: (label / (n * 3600)) as u32,
            minutes: (label / (n * 60) % 60) as u32,
            seconds: (label / n % 60) as u32,
            frames: (label % n) as u32,
            drop_frame: d > 0,
        }
    }
}

impl std::str::FromStr for Timecode {
    type Err = String;
    /// `HH:MM:SS:FF`, or `HH:MM:SS;FF` for drop-frame (`.` and `,` are read as `;`, as some
    /// tools write them).
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("'{s}' is not a timecode: expected HH:MM:SS:FF, e.g. 01:00:00:00");
        let t = s.trim();
        let drop_frame = t.contains([';', '.', ',']);
        let parts: Vec<u32> = t
            .split([':', ';', '.', ','])
            .map(|p| p.parse::<u32>().map_err(|_| bad()))
            .collect::<Result<_, _>>()?;
        let [hours, minutes, seconds, frames] = parts[..] else {
            return Err(bad());
        };
        if minutes > 59 || seconds > 59 {
            return Err(format!("'{s}': minutes and seconds run from 00 to 59"));
        }
        Ok(Timecode {
            hours,
            minutes,
            seconds,
            frames,
            drop_frame,
        })
    }
}

impl std::fmt::Display for Timecode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let sep = if self.drop_frame { ';' } else { ':' };
        write!(
            f,
            "{:02}:{:02}:{:02}{sep}{:02}",
            self.hours, self.minutes, self.seconds, self.frames
        )
    }
}

/// The frames a command was asked for: frame numbers, or a timecode range that the
/// footage's frame rate and start timecode turn into frame numbers (a video only:
/// `crate::clip::resolve_span`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameSpan {
    Numbers(FrameRange),
    Timecodes { first: Timecode, last: Timecode },
}

impl From<FrameRange> for FrameSpan {
    fn from(r: FrameRange) -> FrameSpan {
        FrameSpan::Numbers(r)
    }
}

impl std::str::FromStr for FrameSpan {
    type Err = String;
    /// `A-B` or `A` in frame numbers, or `T1-T2` or `T` in timecode (`HH:MM:SS:FF`).
    fn from_str(s: &str) -> Result<Self, String> {
        if !s.contains(':') {
            return s.parse().map(FrameSpan::Numbers);
        }
        let (a, b) = s.split_once('-').unwrap_or((s, s));
        Ok(FrameSpan::Timecodes {
            first: a.parse()?,
            last: b.parse()?,
        })
    }
}

impl std::fmt::Display for FrameSpan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FrameSpan::Numbers(r) => r.fmt(f),
            FrameSpan::Timecodes { first, last } => write!(f, "{first}-{last}"),
        }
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
    fn video(&self) -> Option<VideoOrigin> {
        None
    }
}

/// Largest magnitude of a frame's sample the solver accepts. Linear HDR footage stays far
/// below it (a 16-stop scene over a mid-grey of 0.18 peaks near 12,000); values such as
/// 3e38 are not footage, and their squares overflow the energy to NaN (docs/math.md §1).
pub const MAX_SAMPLE: f32 = 1e6;

/// `1 frame`, `2 frames`: a count of frames as a message prints it.
pub fn frames_count(n: u64) -> String {
    if n == 1 {
        "1 frame".to_string()
    } else {
        format!("{n} frames")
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

    #[test]
    fn timecodes_count_frames_both_ways() {
        let rate = |fps, df| TimecodeRate::new(fps, df).unwrap();
        let tc = |s: &str| s.parse::<Timecode>().unwrap();
        // 24 fps: one hour is 86,400 frames; FF counts within the second.
        assert_eq!(
            tc("01:00:00:00").frame_number(rate(24.0, false)),
            Ok(86_400)
        );
        assert_eq!(tc("00:00:01:05").frame_number(rate(24.0, false)), Ok(29));
        assert!(tc("00:00:01:24").frame_number(rate(24.0, false)).is_err());
        // 29.97 drop-frame: 00:01:00;02 is the 1,800th frame (labels ;00 and ;01 skipped),
        // and ten minutes hold 17,982 frames (SMPTE 12M).
        let df = rate(30000.0 / 1001.0, true);
        assert_eq!(tc("00:01:00;02").frame_number(df), Ok(1800));
        assert_eq!(tc("00:10:00;00").frame_number(df), Ok(17_982));
        assert!(tc("00:01:00;01").frame_number(df).is_err());
        for n in [0, 1, 1799, 1800, 17_981, 17_982, 107_892, 123_456] {
            let label = Timecode::from_frame_number(n, df);
            assert_eq!(label.frame_number(df), Ok(n), "{label}");
        }
        assert!(TimecodeRate::new(24.0, true).is_err());
        assert!("01:00:00".parse::<Timecode>().is_err());
        assert!("00:61:00:00".parse::<Timecode>().is_err());
        assert_eq!(
            "00:00:01:00-00:00:02:00".parse::<FrameSpan>(),
            Ok(FrameSpan::Timecodes {
                first: tc("00:00:01:00"),
                last: tc("00:00:02:00")
            })
        );
        assert_eq!(
            "3-7".parse::<FrameSpan>(),
            Ok(FrameSpan::Numbers(FrameRange { first: 3, last: 7 }))
        );
    }
}

/// A video source as `ffprobe` described it: recorded in the pack's manifest
/// (`pack::manifest::Source::video`).
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VideoOrigin {
    /// The container (ffmpeg's format name, e.g. `mov,mp4,m4a,3gp,3g2,mj2`).
    pub container: String,
    pub codec: String,
    pub pixel_format: String,
    pub fps: f64,
    /// The colour transfer the frames were decoded with (`bt709`, `srgb`, `linear`).
    pub transfer: String,
    /// The first and last frame number used (ffmpeg's numbering, from 0).
    pub first_frame: u64,
    pub last_frame: u64,
}
