//! What each `rainbake` command does, as library calls: [`extract`], [`render`],
//! [`merge`], [`inspect`] and [`optics`]. The CLI (`src/main.rs`) only parses its arguments into these
//! jobs, prints what they return and turns a [`Failure`] into an exit code; a pipeline can
//! run the same jobs without the binary.
//!
//! Every job checks all its outputs before any work (nothing rainbake did not write is
//! replaced, no output lies inside an input: [`crate::files`]), writes each file atomically
//! ([`crate::atomic`]) and reports through [`crate::progress::Progress`]; none prints.

pub mod extract;
pub mod inspect;
pub mod merge;
pub mod optics;
pub mod render;

use std::path::{Path, PathBuf};

/// Why a job failed: the user's input (a bad file, a bad value, a refused output path, a job
/// above the memory budget; the CLI's exit code 2) or anything else (an output that cannot
/// be written, a full disk; exit code 1). The message names the file and the problem.
#[derive(Debug, thiserror::Error)]
pub enum Failure {
    #[error("{0}")]
    Input(String),
    #[error("{0}")]
    Other(String),
}

impl Failure {
    /// The process exit code for this failure: 2 for bad input, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            Failure::Input(_) => 2,
            Failure::Other(_) => 1,
        }
    }

    pub(crate) fn input(e: impl std::fmt::Display) -> Failure {
        Failure::Input(e.to_string())
    }

    pub(crate) fn other(e: impl std::fmt::Display) -> Failure {
        Failure::Other(e.to_string())
    }
}

impl From<crate::files::PathError> for Failure {
    fn from(e: crate::files::PathError) -> Self {
        Failure::input(e)
    }
}

impl From<crate::pack::PackError> for Failure {
    fn from(e: crate::pack::PackError) -> Self {
        use crate::pack::PackError;
        match e {
            PackError::Write { .. } | PackError::Encode(_) | PackError::Unreadable(_) => {
                Failure::other(e)
            }
            other => Failure::input(other),
        }
    }
}

impl From<crate::runtime::RuntimeError> for Failure {
    fn from(e: crate::runtime::RuntimeError) -> Self {
        if e.is_input() {
            Failure::input(e)
        } else {
            Failure::other(e)
        }
    }
}

/// Refuses an output name whose extension promises a format rainbake would not write.
pub fn check_extension(path: &Path, allowed: &[&str], option: &str) -> Result<(), Failure> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext {
        Some(e) if allowed.contains(&e.as_str()) => Ok(()),
        _ => Err(Failure::Input(format!(
            "{}: {option} writes {}; give the file that extension",
            path.display(),
            allowed
                .iter()
                .map(|e| format!(".{e}"))
                .collect::<Vec<_>>()
                .join(" or ")
        ))),
    }
}

/// Removes what killed runs left beside these file outputs and inside these output folders
/// (their temporary files; see [`crate::atomic::clean_leftovers_in`]).
pub(crate) fn tidy<'a>(
    files: impl IntoIterator<Item = &'a PathBuf>,
    folders: impl IntoIterator<Item = &'a PathBuf>,
) {
    for f in files.into_iter().filter(|f| !crate::files::is_stream(f)) {
        let parent = f
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        crate::atomic::clean_leftovers_in(parent);
    }
    for d in folders {
        crate::atomic::clean_leftovers_in(d);
    }
}

/// An output folder of frames: [`crate::files::check_output`]'s folder rules, and never a
/// pack, which frames written into would leave unloadable.
pub(crate) fn check_frames_folder(p: &Path) -> Result<(), Failure> {
    let real = crate::files::check_output(p, crate::files::OutputKind::Folder, false)?;
    let holds_any = std::fs::read_dir(&real).is_ok_and(|mut d| d.next().is_some());
    if holds_any && crate::pack::identify(&real).is_ok() {
        return Err(Failure::Input(format!(
            "{}: a rainbake pack is there; frames written into it would leave a pack that no longer loads (choose another folder)",
            p.display()
        )));
    }
    Ok(())
}

/// The file that marks a folder of frames as one rainbake writes into: frames already there
/// are an earlier run's, and may be written over.
pub const FRAMES_MARKER: &str = ".rainbake-frames";

/// Refuses, before any work, to write over a file in `dir` that no earlier rainbake run
/// wrote: when `dir` lacks the [`FRAMES_MARKER`], none of `names` may already be there
/// (unless `force`).
pub(crate) fn check_frame_names(
    dir: &Path,
    names: impl Iterator<Item = String>,
    force: bool,
) -> Result<(), Failure> {
    if force || !dir.is_dir() || dir.join(FRAMES_MARKER).is_file() {
        return Ok(());
    }
    for name in names {
        let p = dir.join(&name);
        if std::fs::symlink_metadata(&p).is_ok() {
            return Err(Failure::Input(format!(
                "{}: already there, and {} holds no {FRAMES_MARKER} marker, so no rainbake render wrote it; choose another folder, or pass --force to write over it",
                p.display(),
                dir.display()
            )));
        }
    }
    Ok(())
}

/// Marks `dir` as a folder rainbake writes frames into ([`check_frame_names`]).
pub(crate) fn mark_frames_folder(dir: &Path) -> Result<(), Failure> {
    let marker = dir.join(FRAMES_MARKER);
    if marker.is_file() {
        return Ok(());
    }
    crate::atomic::write_file(
        &marker,
        b"rainbake writes frames into this folder; frames here may be written over by the next run\n",
    )
    .map_err(|e| Failure::Other(format!("{}: cannot write: {e}", marker.display())))
}

/// Writes `bytes` to `path` as an output the user asked for (checked as
/// [`crate::files::OutputKind::Bytes`]): atomically, or into a pipe, a terminal or
/// `/dev/null` as a stream ([`crate::files::is_stream`]).
pub(crate) fn write_output(path: &Path, bytes: &[u8]) -> Result<(), Failure> {
    let written = crate::files::write_stream(path, bytes)
        .unwrap_or_else(|| crate::atomic::write_file(path, bytes));
    match written {
        Ok(()) => Ok(()),
        // The reader went away (`--report /dev/stdout | head -c 100`): it had what it wanted.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        Err(e) => Err(Failure::Other(format!(
            "{}: cannot write: {e}",
            path.display()
        ))),
    }
}

/// The output folders a command made (with the parents it made for them). Dropped before
/// [`MadeFolders::keep`] (the command failed), it removes those still empty, innermost
/// first: a failed run leaves no empty folder behind, and never a frame it finished.
#[derive(Default)]
pub(crate) struct MadeFolders {
    made: Vec<std::path::PathBuf>,
    keep: bool,
}

impl MadeFolders {
    /// Creates an output folder (and its parents), remembering the ones that were missing.
    /// A run stopped by a signal removes them too ([`crate::atomic::abandon`]).
    pub(crate) fn create(&mut self, dir: &Path) -> Result<(), Failure> {
        let missing = crate::atomic::create_folder(dir)
            .map_err(|e| Failure::Other(format!("{}: cannot create: {e}", dir.display())))?;
        self.made.extend(missing);
        Ok(())
    }

    /// The command succeeded: its folders stay.
    pub(crate) fn keep(mut self) {
        self.keep = true;
    }
}

impl Drop for MadeFolders {
    fn drop(&mut self) {
        if !self.keep {
            for d in self.made.iter().rev() {
                // Only an empty folder goes; one holding finished frames is output.
                let _ = std::fs::remove_dir(d);
            }
        }
        crate::atomic::forget_folders(&self.made);
    }
}
