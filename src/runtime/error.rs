//! The runtime's error, and the helpers that name the input at fault.

use crate::runtime::gpu::GpuError;
use crate::runtime::scene::SceneError;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    /// A plate, depth or panorama file that is missing or wrong.
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    /// A frame outside the plate.
    #[error("frame {index}: {message}")]
    Frame { index: u64, message: String },
    #[error("{path}: cannot write: {message}")]
    Write { path: PathBuf, message: String },
    /// The scene would need more memory or drawing than the budget allows.
    #[error("{0}")]
    Budget(String),
}

impl RuntimeError {
    /// True when the user's input is at fault (the CLI's exit code 2).
    pub fn is_input(&self) -> bool {
        matches!(
            self,
            RuntimeError::Scene(_)
                | RuntimeError::Input { .. }
                | RuntimeError::Frame { .. }
                | RuntimeError::Budget(_)
        )
    }
}

/// An input error about `path`. Errors of the image and clip readers already start with
/// the path; it is not repeated.
pub(crate) fn input(path: &Path, message: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Input {
        path: path.to_path_buf(),
        message: crate::files::strip_path(path, &message.to_string()),
    }
}

pub(crate) fn list_folder(dir: &Path) -> Result<Vec<PathBuf>, RuntimeError> {
    let (files, _) = crate::clip::list_frames(dir).map_err(|e| input(dir, e))?;
    if files.is_empty() {
        return Err(input(dir, "holds no image files (PNG, JPEG, TIFF, EXR)"));
    }
    Ok(files)
}
