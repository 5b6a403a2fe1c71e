//! A folder of image files as footage: frames in natural order (`frame2` before
//! `frame10`), a frame range in the numbers the names carry, every header read before any
//! pixel is decoded.

use super::source::{ClipError, FrameRange, FrameSource, LoadOptions, hex};
use crate::imageio::{self, DecodeLimits, Encoding, ImageIoError};
use ndarray::Array3;
use sha2::{Digest, Sha256};
use std::cmp::Ordering;
use std::path::{Path, PathBuf};

/// File extensions read as frames (lower case).
pub const FRAME_EXTENSIONS: &[&str] = &["png", "jpg", "jpeg", "tif", "tiff", "exr"];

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
        Ok(m) if m.is_file() => Some(format!(
            "it is a regular file; footage is a folder of frames or a video file ({})",
            super::video::VIDEO_EXTENSIONS
                .iter()
                .take(6)
                .map(|e| format!(".{e}"))
                .collect::<Vec<_>>()
                .join(", ")
                + ", …"
        )),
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
        if hidden {
            continue;
        }
        if path.is_dir() {
            // A folder named like a frame is not one, and the user is told so.
            if is_frame_file(&path) {
                skipped.push(path);
            }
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
    // Per-frame outputs are named by the frame's stem: two frames with one stem
    // (`frame_0001.png` and `frame_0001.jpg`) would write one α file twice.
    let mut stems: Vec<(String, &PathBuf)> = frames
        .iter()
        .map(|p| {
            let stem = p.file_stem().unwrap_or_default().to_string_lossy();
            (stem.into_owned(), p)
        })
        .collect();
    stems.sort_by(|a, b| a.0.cmp(&b.0));
    if let Some(w) = stems.windows(2).find(|w| w[0].0 == w[1].0) {
        return Err(ClipError::SameStem {
            dir: dir.to_path_buf(),
            first: name(w[0].1),
            second: name(w[1].1),
            stem: w[0].0.clone(),
        });
    }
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

/// A folder of frames, listed and its headers read, nothing decoded.
#[derive(Clone, Debug)]
pub struct FolderSource {
    pub dir: PathBuf,
    /// The frames to use, in natural order.
    pub paths: Vec<PathBuf>,
    /// Files that are not image frames.
    pub skipped: Vec<PathBuf>,
    pub width: usize,
    pub height: usize,
}

impl FolderSource {
    /// Lists `dir`, applies the range, checks there are at least `min_frames` frames and
    /// reads every header: a mismatched or oversized frame is reported at once, not after
    /// minutes of decoding.
    pub fn open(
        dir: &Path,
        options: &LoadOptions,
        min_frames: usize,
    ) -> Result<FolderSource, ClipError> {
        let (mut frames, skipped) = list_frames(dir)?;
        if let Some(range) = options.range {
            frames = select_range(dir, frames, range)?;
        }
        if frames.is_empty() && min_frames <= 1 {
            return Err(ClipError::Empty {
                dir: dir.to_path_buf(),
            });
        }
        if frames.len() < min_frames.max(1) {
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
        let (width, height) = size.expect("at least one frame");
        Ok(FolderSource {
            dir: dir.to_path_buf(),
            paths: frames,
            skipped,
            width,
            height,
        })
    }
}

impl FrameSource for FolderSource {
    fn origin(&self) -> &Path {
        &self.dir
    }

    fn len(&self) -> usize {
        self.paths.len()
    }

    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    fn frame_path(&self, k: usize) -> PathBuf {
        self.paths[k].clone()
    }

    fn skipped(&self) -> &[PathBuf] {
        &self.skipped
    }

    fn read(
        &self,
        k: usize,
        encoding: Encoding,
        limits: DecodeLimits,
    ) -> Result<Array3<f32>, ClipError> {
        Ok(imageio::read_rgb(&self.paths[k], encoding, limits)?)
    }

    /// Every frame file's name, length and bytes, in order.
    fn digest(&self) -> Result<String, ClipError> {
        let mut hasher = Sha256::new();
        for path in &self.paths {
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
        Ok(hex(&hasher.finalize()))
    }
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
}
