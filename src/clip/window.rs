//! A run of consecutive frames of another source: one window of a long shot
//! (`extract --window N`).

use super::source::{ClipError, FrameSource};
use crate::imageio::{DecodeLimits, Encoding};
use ndarray::Array3;
use std::path::{Path, PathBuf};

/// Frames `first .. first + len` of `inner`, numbered from 0.
pub struct FrameWindow<'a> {
    pub inner: &'a dyn FrameSource,
    pub first: usize,
    pub len: usize,
}

impl FrameSource for FrameWindow<'_> {
    fn origin(&self) -> &Path {
        self.inner.origin()
    }
    fn len(&self) -> usize {
        self.len
    }
    fn size(&self) -> (usize, usize) {
        self.inner.size()
    }
    fn frame_path(&self, k: usize) -> PathBuf {
        self.inner.frame_path(self.first + k)
    }
    fn read(
        &self,
        k: usize,
        encoding: Encoding,
        limits: DecodeLimits,
    ) -> Result<Array3<f32>, ClipError> {
        self.inner.read(self.first + k, encoding, limits)
    }
    fn sequential(&self) -> bool {
        self.inner.sequential()
    }
    /// The whole source's: a window's pack is a part of it, and pooled packs share it.
    fn digest(&self) -> Result<String, ClipError> {
        self.inner.digest()
    }
    fn video(&self) -> Option<super::source::VideoOrigin> {
        self.inner.video()
    }
}

/// The windows of `frames` frames taken `n` at a time, as (first, len): a remainder shorter
/// than `min` joins the window before it, so every window can be solved.
pub fn windows(frames: usize, n: usize, min: usize) -> Vec<(usize, usize)> {
    let n = n.max(min).max(1);
    let mut out: Vec<(usize, usize)> = (0..frames)
        .step_by(n)
        .map(|f| (f, n.min(frames - f)))
        .collect();
    if out.len() > 1 && out.last().is_some_and(|w| w.1 < min) {
        let (_, extra) = out.pop().unwrap_or_default();
        if let Some(last) = out.last_mut() {
            last.1 += extra;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::windows;

    #[test]
    fn windows_cover_every_frame_once_and_none_is_too_short() {
        assert_eq!(windows(20, 10, 4), vec![(0, 10), (10, 10)]);
        assert_eq!(windows(23, 10, 4), vec![(0, 10), (10, 13)]);
        assert_eq!(windows(25, 10, 4), vec![(0, 10), (10, 10), (20, 5)]);
        assert_eq!(windows(7, 10, 4), vec![(0, 7)]);
        // A window shorter than the minimum is widened to it.
        assert_eq!(windows(12, 2, 4), vec![(0, 4), (4, 4), (8, 4)]);
    }
}
