//! What rainbake may open and what it may replace.
//!
//! Inputs: only regular files are read ([`open_input`]). A FIFO named `frame.png` would
//! block a read for ever and a device never ends, so both are refused before a byte is
//! read; the open itself is non-blocking, so even a FIFO swapped in after a check cannot
//! hang the run.
//!
//! Outputs: a path may be replaced only when it is absent or holds what rainbake itself
//! wrote ([`check_output`]): for a file output, a regular file (the user named it as that
//! output); for a pack, a folder holding exactly a pack's files, identified by its
//! manifest. Anything else is refused, unless the user passes `--force`; special files are
//! refused even then. Symlinks are followed, so an output written through a link lands
//! in the file the link points to and the link stays. No output may lie inside an input
//! or hold one ([`check_overlap`]): replacing it would destroy what the run reads.

use std::fs;
use std::io::{self, Read};
use std::path::{Component, Path, PathBuf};

/// A path that is not something rainbake may read or write.
#[derive(Debug, thiserror::Error)]
pub enum PathError {
    #[error("{path}: {what}, not a regular file")]
    NotRegular { path: PathBuf, what: &'static str },
    #[error(
        "{path}: holds {what}, which rainbake did not write; choose another output or pass --force to replace it"
    )]
    NotOurs { path: PathBuf, what: String },
    #[error("{path}: {what}; rainbake never writes over it, even with --force")]
    Special { path: PathBuf, what: &'static str },
    #[error("{output}: the {role} would be written {relation} the {input_role} {input}")]
    Overlap {
        role: String,
        output: PathBuf,
        relation: &'static str,
        input_role: String,
        input: PathBuf,
    },
    #[error(
        "{path}: a regular file is there, where a folder of outputs would go; choose another folder"
    )]
    NotFolder { path: PathBuf },
    #[error("{path}: cannot create its folder {folder}: {source}")]
    NoFolder {
        path: PathBuf,
        folder: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("{path}: cannot inspect: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}

/// What a file-system entry is, in words for a message.
pub fn describe(ft: fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if ft.is_dir() {
        "a folder"
    } else if ft.is_file() {
        "a regular file"
    } else if ft.is_symlink() {
        "a symbolic link"
    } else if ft.is_fifo() {
        "a FIFO (named pipe)"
    } else if ft.is_socket() {
        "a socket"
    } else if ft.is_block_device() {
        "a block device"
    } else if ft.is_char_device() {
        "a character device"
    } else {
        "a special file"
    }
}

/// Opens `path` for reading if, and only if, it is a regular file (symlinks followed).
/// The error's kind is `InvalidInput` for a folder or special file, with the message
/// saying which; otherwise the open's own error.
pub fn open_input(path: &Path) -> io::Result<fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    // O_NONBLOCK: opening a FIFO with no writer returns at once instead of waiting; for a
    // regular file the flag has no effect on reads.
    let f = fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)?;
    let ft = f.metadata()?.file_type();
    if !ft.is_file() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{}, not a regular file", describe(ft)),
        ));
    }
    Ok(f)
}

/// Reads a whole regular file, refusing one larger than `limit` bytes without reading
/// past the limit.
pub fn read_input(path: &Path, limit: u64) -> io::Result<Vec<u8>> {
    let f = open_input(path)?;
    let mut bytes = Vec::new();
    f.take(limit.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!("larger than the {limit}-byte limit"),
        ));
    }
    Ok(bytes)
}

/// Reads a UTF-8 text file (a scene), with a size limit.
pub fn read_input_text(path: &Path, limit: u64) -> io::Result<String> {
    String::from_utf8(read_input(path, limit)?)
        .map_err(|_| io::Error::new(io::ErrorKind::InvalidData, "not UTF-8 text"))
}

/// `message` without a leading "`path`: ", for wrapping an error that already names the
/// file in one that names it too (so a message gives the path once).
pub fn strip_path(path: &Path, message: &str) -> String {
    let prefix = format!("{}: ", path.display());
    message.strip_prefix(&prefix).unwrap_or(message).to_string()
}

/// `path` made absolute and free of `.`/`..`, with symlinks resolved as far as the path
/// exists (the missing tail is appended as written). Two spellings of one place compare
/// equal, which [`check_overlap`] relies on.
pub fn absolute(path: &Path) -> PathBuf {
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .unwrap_or_else(|_| PathBuf::from("/"))
            .join(path)
    };
    // Lexically first, so a missing component followed by `..` does not stop the walk.
    let mut lex = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::ParentDir => {
                lex.pop();
            }
            Component::CurDir => {}
            other => lex.push(other),
        }
    }
    let mut head = lex.clone();
    let mut tail = Vec::new();
    loop {
        if let Ok(real) = fs::canonicalize(&head) {
            let mut out = real;
            for part in tail.iter().rev() {
                out.push(part);
            }
            return out;
        }
        match (head.file_name().map(|n| n.to_os_string()), head.parent()) {
            (Some(name), Some(parent)) => {
                tail.push(name);
                head = parent.to_path_buf();
            }
            _ => return lex,
        }
    }
}

/// How an output is written.
#[derive(Clone, Copy, Debug)]
pub enum OutputKind {
    /// One file, replaced atomically.
    File,
    /// One file written from bytes in memory (a JSON report, a PNG sheet): replaced
    /// atomically like [`OutputKind::File`], or, where the path is a pipe or a character
    /// device (`/dev/stdout`, a FIFO, `/dev/null`), written into as a stream ([`is_stream`]).
    Bytes,
    /// A folder rainbake adds files to (rendered frames, α mattes), created if missing.
    Folder,
    /// A folder replaced as a whole, which may be replaced only when it is empty or the
    /// function says it is one rainbake wrote (`Err` names what else is there). The kind
    /// that knows its files supplies it, so this module knows nothing of packs
    /// (`crate::pack::PACK_OUTPUT`).
    Owned(Identify),
}

/// Whether a folder holds only what one kind of rainbake output writes; `Err` names what
/// else is there.
pub type Identify = fn(&Path) -> Result<(), String>;

/// Checks that `path` may be written as an output of `kind` and returns the path to write
/// (symlinks resolved). `force` lets a regular file or a folder rainbake did not write be
/// replaced; special files are refused regardless.
pub fn check_output(path: &Path, kind: OutputKind, force: bool) -> Result<PathBuf, PathError> {
    if matches!(kind, OutputKind::Bytes) && is_stream(path) {
        return Ok(path.to_path_buf());
    }
    let real = resolve_links(path).map_err(|source| PathError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let meta = match fs::metadata(&real) {
        Ok(m) => m,
        // A file's missing folder is made when the file is written (as folders and packs
        // make theirs), so `--report out/r.json` works on a fresh checkout; nothing is made
        // now, while the other checks may still refuse the job. A folder that could not be
        // made (a file in its way) is reported now, not after the work.
        Err(e)
            if e.kind() == io::ErrorKind::NotFound
                && matches!(kind, OutputKind::File | OutputKind::Bytes) =>
        {
            let mut folder = real.parent();
            while let Some(f) = folder.filter(|f| !f.as_os_str().is_empty()) {
                match fs::metadata(f) {
                    Ok(m) if m.is_dir() => break,
                    Ok(_) => {
                        return Err(PathError::NoFolder {
                            path: path.to_path_buf(),
                            folder: f.to_path_buf(),
                            source: io::Error::from(io::ErrorKind::NotADirectory),
                        });
                    }
                    Err(_) => folder = f.parent(),
                }
            }
            return Ok(real);
        }
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(real),
        Err(source) => {
            return Err(PathError::Io {
                path: path.to_path_buf(),
                source,
            });
        }
    };
    let ft = meta.file_type();
    let special = !ft.is_file() && !ft.is_dir();
    if special {
        return Err(PathError::Special {
            path: path.to_path_buf(),
            what: describe(ft),
        });
    }
    let not_ours = |what: String| {
        if force {
            Ok(real.clone())
        } else {
            Err(PathError::NotOurs {
                path: path.to_path_buf(),
                what,
            })
        }
    };
    match kind {
        OutputKind::File | OutputKind::Bytes if ft.is_dir() => Err(PathError::NotRegular {
            path: path.to_path_buf(),
            what: "a folder",
        }),
        OutputKind::File | OutputKind::Bytes => Ok(real),
        OutputKind::Folder if ft.is_file() => Err(PathError::NotFolder {
            path: path.to_path_buf(),
        }),
        OutputKind::Folder => Ok(real),
        OutputKind::Owned(_) if ft.is_file() => not_ours("a regular file".into()),
        OutputKind::Owned(identify) => match identify(&real) {
            Ok(()) => Ok(real),
            Err(what) => not_ours(what),
        },
    }
}

/// Whether `path` names a pipe, a terminal or `/dev/null` (the kernel's own lookup, which
/// follows `/dev/stdout`'s link to the process's standard output): such an output is
/// written into as it is, since it cannot be replaced by a rename and holds nothing a
/// failed write could damage. Other character devices (`/dev/mem`, a serial port, a disk's
/// control node) are not streams, nor are sockets (they cannot be opened) and block
/// devices (disks): those stay refused.
pub fn is_stream(path: &Path) -> bool {
    use std::os::unix::fs::{FileTypeExt, MetadataExt};
    let Ok(m) = fs::metadata(path) else {
        return false;
    };
    if m.file_type().is_fifo() {
        return true;
    }
    if !m.file_type().is_char_device() {
        return false;
    }
    // Linux's fixed device numbers: 1:3 is /dev/null;
    // 4 the virtual consoles, 5:0 /dev/tty, 136–143 the pseudo-terminals.
    let dev = m.rdev();
    let major = ((dev >> 8) & 0xfff) | ((dev >> 32) & !0xfff);
    let minor = (dev & 0xff) | ((dev >> 12) & !0xff);
    matches!((major, minor), (1, 3) | (4, _) | (5, 0) | (136..=143, _))
}

/// Follows `path` through symlinks (at most 40, as the kernel does) to the entry an open
/// would reach, which may not exist yet (a dangling link names the file to create).
pub fn resolve_links(path: &Path) -> io::Result<PathBuf> {
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        match fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => {
                let target = fs::read_link(&p)?;
                p = match p.parent() {
                    Some(parent) if target.is_relative() => parent.join(target),
                    _ => target,
                };
            }
            _ => return Ok(p),
        }
    }
    Err(io::Error::other("too many levels of symbolic links"))
}

/// Refuses any output that is an input, lies inside an input folder, or holds an input.
/// `outputs` and `inputs` are (role, path) pairs; the message names both. Outputs are also
/// held apart from each other (a report inside the pack folder would be swept away when
/// the pack is replaced).
pub fn check_overlap(outputs: &[(&str, &Path)], inputs: &[(&str, &Path)]) -> Result<(), PathError> {
    let outs: Vec<(&str, &Path, PathBuf)> =
        outputs.iter().map(|(r, p)| (*r, *p, absolute(p))).collect();
    let overlap =
        |role: &str, output: &Path, relation, input_role: &str, input: &Path| PathError::Overlap {
            role: role.to_string(),
            output: output.to_path_buf(),
            relation,
            input_role: input_role.to_string(),
            input: input.to_path_buf(),
        };
    for (role, out, out_abs) in &outs {
        for (in_role, input) in inputs {
            let in_abs = absolute(input);
            let relation = if *out_abs == in_abs {
                "over"
            } else if out_abs.starts_with(&in_abs) {
                "inside"
            } else if in_abs.starts_with(out_abs) {
                "around"
            } else {
                continue;
            };
            return Err(overlap(role, out, relation, in_role, input));
        }
    }
    for (i, (role, out, a)) in outs.iter().enumerate() {
        for (other_role, other, b) in &outs[i + 1..] {
            if a == b || a.starts_with(b) || b.starts_with(a) {
                return Err(overlap(
                    role,
                    out,
                    "in the same place as",
                    other_role,
                    other,
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absolute_removes_dots_and_keeps_a_missing_tail() {
        let d = tempfile::tempdir().unwrap();
        let real = fs::canonicalize(d.path()).unwrap();
        let p = d.path().join("a/../b/./c");
        assert_eq!(absolute(&p), real.join("b/c"));
    }

    #[test]
    fn overlap_catches_inside_around_and_equal() {
        let d = tempfile::tempdir().unwrap();
        let clip = d.path().join("clip");
        fs::create_dir(&clip).unwrap();
        let inside = clip.join("out.rainpack");
        assert!(check_overlap(&[("pack", &inside)], &[("clip", &clip)]).is_err());
        assert!(check_overlap(&[("pack", d.path())], &[("clip", &clip)]).is_err());
        assert!(check_overlap(&[("pack", &clip)], &[("clip", &clip)]).is_err());
        let beside = d.path().join("clip.rainpack");
        assert!(check_overlap(&[("pack", &beside)], &[("clip", &clip)]).is_ok());
        // "clip2" starts with the string "clip" but is not inside it.
        let sibling = d.path().join("clip2");
        assert!(check_overlap(&[("pack", &sibling)], &[("clip", &clip)]).is_ok());
    }
}
