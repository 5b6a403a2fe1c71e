//! Reading a clip: a folder of frames from a static camera, in natural order, decoded to
//! linear f32 (docs/math.md notation: frame k, pixel i, channel j).

use crate::imageio::{self, DecodeLimits, Encoding, ImageIoError};
use crate::progress::Progress;
use ndarray::Array3;
use sha2::{Digest, Sha256};
use std::cmp::Ordering;
use std::path::{Path, PathBuf};

/// The paper: "S and α can be solved as long as the video has more than three frames".
pub const MIN_FRAMES: usize = 4;

/// File extensions read as frames (lower case).
pub const FRAME_EXTENSIONS: &[&str] = &["png", "jpg", "jpeg", "tif", "tiff", "exr"];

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

/// Compares file names the way people count: `frame2` before `frame10`. Runs of digits
/// compare by value (then by length, so `07` and `7` have a stable order); the rest by
/// case-insensitive text, then exact text as a tie-break.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    fn chunks(s: &str) -> Vec<(bool, &str)> {
        let mut out = Vec::new();
        let bytes = s.as_bytes();
        let mut start = 0;
        while start < bytes.len() {
            let digit = bytes[start].is_ascii_digit();
            let mut end = start;
            while end < bytes.len() && bytes[end].is_ascii_digit() == digit {
                end += 1;
            }
            out.push((digit, &s[start..end]));
            start = end;
        }
        out
    }
    let (ca, cb) = (chunks(a), chunks(b));
    for (x, y) in ca.iter().zip(cb.iter()) {
        let ord = match (x.0, y.0) {
            (true, true) => {
                let tx = x.1.trim_start_matches('0');
                let ty = y.1.trim_start_matches('0');
                tx.len()
                    .cmp(&ty.len())
                    .then_with(|| tx.cmp(ty))
                    .then_with(|| x.1.len().cmp(&y.1.len()))
            }
            _ => x.1.to_lowercase().cmp(&y.1.to_lowercase()),
        };
        if ord != Ordering::Equal {
            return ord;
        }
    }
    ca.len().cmp(&cb.len()).then_with(|| a.cmp(b))
}

/// The last run of digits in a file stem, as a frame number (`shot_0042.png` → 42).
pub fn frame_number(path: &Path) -> Option<u64> {
    let stem = path.file_stem()?.to_str()?;
    let end = stem.rfind(|c: char| c.is_ascii_digit())? + 1;
    let start = stem[..end]
        .rfind(|c: char| !c.is_ascii_digit())
        .map_or(0, |i| i + 1);
    stem[start..end].parse().ok()
}

fn is_frame_file(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| FRAME_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        .unwrap_or(false)
}

/// Lists a clip folder: frame files in natural order, and the names of files skipped.
pub fn list_frames(dir: &Path) -> Result<(Vec<PathBuf>, Vec<PathBuf>), ClipError> {
    let what = match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => None,
        Ok(m) => Some(format!("it is {}", crate::files::describe(m.file_type()))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Some("it does not exist".into()),
        Err(e) => Some(format!("cannot be read: {e}")),
    };
    if let Some(what) = what {
        return Err(ClipError::NotADirectory {
            dir: dir.to_path_buf(),
            what,
        });
    }
    let entries = std::fs::read_dir(dir).map_err(|e| ClipError::List {
        dir: dir.to_path_buf(),
        source: e,
    })?;
    let mut frames = Vec::new();
    let mut skipped = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| ClipError::List {
            dir: dir.to_path_buf(),
            source: e,
        })?;
        let path = entry.path();
        let hidden = path
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.starts_with('.'));
        if hidden || path.is_dir() {
            continue;
        }
        if is_frame_file(&path) {
            frames.push(path);
        } else {
            skipped.push(path);
        }
    }
    let name = |p: &PathBuf| {
        p.file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned()
    };
    frames.sort_by(|a, b| natural_cmp(&name(a), &name(b)));
    skipped.sort();
    Ok((frames, skipped))
}

/// Keeps the frames of `range`. When every file name carries a number (`00017.png`), the
/// range is in those numbers, as an artist reads them; otherwise it is the 1-based position
/// in natural order.
pub fn select_range(
    dir: &Path,
    frames: Vec<PathBuf>,
    range: FrameRange,
) -> Result<Vec<PathBuf>, ClipError> {
    let numbers: Option<Vec<u64>> = frames.iter().map(|p| frame_number(p)).collect();
    let keep: Vec<PathBuf> = match numbers {
        Some(nums) => frames
            .into_iter()
            .zip(nums)
            .filter(|(_, n)| (range.first..=range.last).contains(n))
            .map(|(p, _)| p)
            .collect(),
        None => frames
            .into_iter()
            .enumerate()
            .filter(|(i, _)| (range.first..=range.last).contains(&(*i as u64 + 1)))
            .map(|(_, p)| p)
            .collect(),
    };
    if keep.is_empty() {
        return Err(ClipError::BadRange {
            dir: dir.to_path_buf(),
            range: range.to_string(),
            message: "no frame of the clip falls in it".into(),
        });
    }
    Ok(keep)
}

/// A clip folder listed and its headers read, nothing decoded: enough to size the job
/// ([`crate::bake::memory_estimate`]) before any pixel is allocated.
#[derive(Clone, Debug)]
pub struct Scan {
    pub dir: PathBuf,
    /// The frames to use, in natural order.
    pub paths: Vec<PathBuf>,
    /// Files that are not image frames.
    pub skipped: Vec<PathBuf>,
    pub width: usize,
    pub height: usize,
}

/// Lists a clip folder, applies the range and reads every header: a mismatched or
/// oversized frame is reported at once, not after minutes of decoding.
pub fn scan(dir: &Path, options: &LoadOptions) -> Result<Scan, ClipError> {
    let (mut frames, skipped) = list_frames(dir)?;
    if let Some(range) = options.range {
        frames = select_range(dir, frames, range)?;
    }
    if frames.len() < MIN_FRAMES {
        return Err(ClipError::TooFewFrames {
            dir: dir.to_path_buf(),
            count: frames.len(),
        });
    }
    let mut size = None;
    for path in &frames {
        let (w, h) = imageio::read_dimensions(path)?;
        if w > options.limits.max_side || h > options.limits.max_side {
            return Err(ImageIoError::TooLarge {
                path: path.clone(),
                width: w,
                height: h,
                limit: options.limits.max_side,
            }
            .into());
        }
        let got = (w as usize, h as usize);
        match size {
            None => size = Some(got),
            Some(expected) if expected != got => {
                return Err(ClipError::SizeMismatch {
                    path: path.clone(),
                    expected,
                    got,
                });
            }
            _ => {}
        }
    }
    let (width, height) = size.expect("at least MIN_FRAMES frames");
    Ok(Scan {
        dir: dir.to_path_buf(),
        paths: frames,
        skipped,
        width,
        height,
    })
}

/// Loads a clip folder. Non-image files are skipped with a note to `progress`.
pub fn load(dir: &Path, options: &LoadOptions, progress: &dyn Progress) -> Result<Clip, ClipError> {
    load_scan(scan(dir, options)?, options, progress)
}

/// Decodes the frames of a [`scan`].
pub fn load_scan(
    scan: Scan,
    options: &LoadOptions,
    progress: &dyn Progress,
) -> Result<Clip, ClipError> {
    for s in &scan.skipped {
        progress.note(&format!("skipping {} (not an image frame)", s.display()));
    }
    let (frames, width, height) = (scan.paths, scan.width, scan.height);
    progress.stage("decode", frames.len() as u64);
    use rayon::prelude::*;
    let decoded: Vec<Result<Array3<f32>, ClipError>> = frames
        .par_iter()
        .map(|path| {
            let img = imageio::read_rgb(path, options.encoding, options.limits)?;
            check_sample_range(path, &img)?;
            progress.advance(1);
            if img.dim() != (height, width, 3) {
                return Err(ClipError::SizeMismatch {
                    path: path.clone(),
                    expected: (width, height),
                    got: (img.dim().1, img.dim().0),
                });
            }
            Ok(img)
        })
        .collect();
    let images = decoded.into_iter().collect::<Result<Vec<_>, _>>()?;
    let mut hasher = Sha256::new();
    for path in &frames {
        let bytes = crate::files::read_input(path, u64::MAX).map_err(|e| ImageIoError::Io {
            path: path.clone(),
            source: e,
        })?;
        hasher.update(
            path.file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .as_bytes(),
        );
        hasher.update((bytes.len() as u64).to_le_bytes());
        hasher.update(&bytes);
    }
    Ok(Clip {
        frames: images,
        paths: frames,
        width,
        height,
        digest: hex(&hasher.finalize()),
        encoding: options.encoding,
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
    fn natural_order_counts_digits_by_value() {
        let mut v = vec![
            "frame10.png",
            "frame2.png",
            "Frame1.png",
            "frame02.png",
            "a.png",
        ];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            v,
            [
                "a.png",
                "Frame1.png",
                "frame2.png",
                "frame02.png",
                "frame10.png"
            ]
        );
    }

    #[test]
    fn frame_numbers_come_from_the_last_digit_run() {
        assert_eq!(frame_number(Path::new("shot3_0042.png")), Some(42));
        assert_eq!(frame_number(Path::new("plate.png")), None);
        assert_eq!(frame_number(Path::new("00001.jpg")), Some(1));
    }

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
