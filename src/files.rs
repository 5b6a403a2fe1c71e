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
//! or hold one ([`check_overlap`]): replacing it would destroy what the run reads; a
//! folder input's linked entries count where they really live.
//!
//! Paths: every check and every write uses one resolution, [`place`], which follows
//! symlinks component by component as the kernel does (so `link/..` is the parent of the
//! link's target), and which sees `/dev/stdout`, `/dev/fd/N` and `/proc/self/fd/N` as this
//! process's open descriptors: a stream output is written into its descriptor, never
//! renamed over the file behind it ([`write_stream`]).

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
    #[error("{path}: too long: {what}")]
    TooLong { path: PathBuf, what: String },
    #[error("{path}: cannot inspect: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}

/// What a file-system entry is, in words for a message.
pub(crate) fn describe(ft: fs::FileType) -> &'static str {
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
pub(crate) fn open_input(path: &Path) -> io::Result<fs::File> {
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
pub(crate) fn read_input(path: &Path, limit: u64) -> io::Result<Vec<u8>> {
    read_limited(open_input(path)?, limit, 0)
}

/// Reads all of `f` (into a buffer of `capacity` to begin with), refusing more than `limit`
/// bytes without reading past the limit.
fn read_limited(f: impl Read, limit: u64, capacity: usize) -> io::Result<Vec<u8>> {
    let mut bytes = Vec::with_capacity(capacity);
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
pub(crate) fn read_input_text(path: &Path, limit: u64) -> io::Result<String> {
    String::from_utf8(read_input(path, limit)?)
        .map_err(|_| io::Error::new(io::ErrorKind::InvalidData, "not UTF-8 text"))
}

/// `message` without a leading "`path`: ", for wrapping an error that already names the
/// file in one that names it too (so a message gives the path once).
pub(crate) fn strip_path(path: &Path, message: &str) -> String {
    let prefix = format!("{}: ", path.display());
    message.strip_prefix(&prefix).unwrap_or(message).to_string()
}

/// Where a path leads once the kernel's own rules are applied to it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum Place {
    /// A physical path: absolute, no `.`, `..` or symlink in it (as far as it exists; a
    /// missing tail is appended as written, with its own `..` taken lexically, which is
    /// right for names that do not exist and so cannot be links).
    Path(PathBuf),
    /// One of this process's open file descriptors (`/dev/stdout`, `/dev/fd/N`,
    /// `/proc/self/fd/N`): whatever it is open on (a file `>>` appends to, a pipe) is
    /// written into through the descriptor, never reopened or replaced by name.
    Fd(i32),
}

/// Resolves `path` the way the kernel does, one component at a time: a symlink is replaced
/// by its target before the next component is looked at, so `link/..` is the parent of the
/// link's target, not the folder holding the link. At most 40 links are followed, as the
/// kernel does. This is the one resolution every check and every write uses.
pub(crate) fn place(path: &Path) -> io::Result<Place> {
    use std::collections::VecDeque;
    use std::ffi::OsString;
    let mut pending: VecDeque<OsString> = VecDeque::new();
    let mut out = if path.is_absolute() {
        PathBuf::from("/")
    } else {
        std::env::current_dir()?
    };
    let push_front = |pending: &mut VecDeque<OsString>, p: &Path| {
        for c in p.components().rev() {
            match c {
                Component::Normal(n) => pending.push_front(n.to_os_string()),
                Component::ParentDir => pending.push_front("..".into()),
                Component::CurDir | Component::RootDir | Component::Prefix(_) => {}
            }
        }
    };
    push_front(&mut pending, path);
    let pid = std::process::id().to_string();
    let mut links = 0;
    let mut exists = true;
    while let Some(name) = pending.pop_front() {
        if name == ".." {
            out.pop();
            continue;
        }
        // This process's descriptors: `/proc/<pid>/fd/N` (which `/dev/stdout`, `/dev/fd`
        // and `/proc/self` lead to) names an open file, not a path to reopen.
        if exists
            && pending.is_empty()
            && is_own_fd_dir(&out, &pid)
            && let Some(fd) = name.to_str().and_then(|n| n.parse::<i32>().ok())
        {
            return Ok(Place::Fd(fd));
        }
        let next = out.join(&name);
        if !exists {
            out = next;
            continue;
        }
        match fs::symlink_metadata(&next) {
            Ok(m) if m.file_type().is_symlink() => {
                links += 1;
                if links > 40 {
                    return Err(io::Error::other("too many levels of symbolic links"));
                }
                let target = fs::read_link(&next)?;
                if target.is_absolute() {
                    out = PathBuf::from("/");
                }
                push_front(&mut pending, &target);
            }
            Ok(_) => out = next,
            Err(_) => {
                exists = false;
                out = next;
            }
        }
    }
    Ok(Place::Path(out))
}

/// Whether `dir` is `/proc/<this pid>/fd` or `/proc/<this pid>/task/<tid>/fd`.
fn is_own_fd_dir(dir: &Path, pid: &str) -> bool {
    let parts: Vec<_> = dir.components().collect();
    let normal = |i: usize| match parts.get(i) {
        Some(Component::Normal(n)) => n.to_str(),
        _ => None,
    };
    match parts.len() {
        4 => normal(1) == Some("proc") && normal(2) == Some(pid) && normal(3) == Some("fd"),
        6 => {
            normal(1) == Some("proc")
                && normal(2) == Some(pid)
                && normal(3) == Some("task")
                && normal(5) == Some("fd")
        }
        _ => false,
    }
}

/// The descriptor `path` names (`/dev/stdout`, `/dev/fd/N`, `/proc/self/fd/N`), if it
/// names one.
pub(crate) fn stream_fd(path: &Path) -> Option<i32> {
    match place(path) {
        Ok(Place::Fd(fd)) => Some(fd),
        _ => None,
    }
}

/// `path` as a physical path ([`place`]): absolute, with every symlink and `..` resolved
/// the way the kernel resolves them, and the missing tail appended. Two spellings of one
/// place compare equal, which [`check_overlap`] relies on. A descriptor path resolves to
/// what the descriptor is open on (for comparison only: it is never written by name).
pub(crate) fn absolute(path: &Path) -> PathBuf {
    match place(path) {
        Ok(Place::Path(p)) => p,
        Ok(Place::Fd(fd)) => fs::read_link(format!("/proc/self/fd/{fd}"))
            .ok()
            .filter(|p| p.is_absolute())
            .unwrap_or_else(|| PathBuf::from(format!("/proc/self/fd/{fd}"))),
        // Too many links: compare the spelling, made absolute; the write itself fails.
        Err(_) => std::env::current_dir()
            .unwrap_or_else(|_| PathBuf::from("/"))
            .join(path),
    }
}

/// The longest file name a rainbake output may have: the temporary and lock names add
/// `.` + `.rainbake-tmp-` (or `-lock`) + a pid + a token to it, and a name is at most 255
/// bytes on Linux's file systems.
pub(crate) const MAX_NAME: usize = 255 - NAME_OVERHEAD;
/// What the temporary names add to an output's name (see `atomic::sibling`).
pub(crate) const NAME_OVERHEAD: usize = 1 + ".rainbake-tmp-".len() + 10 + 1 + 16;

/// Refuses a path whose last name is too long for its temporary and lock names, or whose
/// whole spelling exceeds the kernel's 4096 bytes, before any work.
pub(crate) fn check_name_length(path: &Path) -> Result<(), PathError> {
    use std::os::unix::ffi::OsStrExt;
    let too_long = |what: String| PathError::TooLong {
        path: path.to_path_buf(),
        what,
    };
    let real = absolute(path);
    if real.as_os_str().as_bytes().len() + NAME_OVERHEAD >= 4096 {
        return Err(too_long(format!(
            "the path is {} bytes long; the kernel takes at most 4096, and rainbake's temporary names need {NAME_OVERHEAD} more",
            real.as_os_str().as_bytes().len()
        )));
    }
    for c in real.components() {
        if let Component::Normal(n) = c
            && n.as_bytes().len() > 255
        {
            return Err(too_long(format!(
                "a name in it is {} bytes long; a file system takes at most 255",
                n.as_bytes().len()
            )));
        }
    }
    if let Some(n) = real.file_name()
        && n.as_bytes().len() > MAX_NAME
    {
        return Err(too_long(format!(
            "its name is {} bytes long; rainbake's temporary and lock names add {NAME_OVERHEAD} bytes to it, so it may be at most {MAX_NAME}",
            n.as_bytes().len()
        )));
    }
    Ok(())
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
pub(crate) type Identify = fn(&Path) -> Result<(), String>;

/// Checks that `path` may be written as an output of `kind` and returns the path to write
/// (symlinks resolved). `force` lets a regular file or a folder rainbake did not write be
/// replaced; special files are refused regardless.
pub(crate) fn check_output(
    path: &Path,
    kind: OutputKind,
    force: bool,
) -> Result<PathBuf, PathError> {
    if matches!(kind, OutputKind::Bytes) && is_stream(path) {
        return Ok(path.to_path_buf());
    }
    if let Some(fd) = stream_fd(path) {
        return Err(PathError::Special {
            path: path.to_path_buf(),
            what: match fd {
                1 => "standard output, an open stream: this output needs a file name",
                2 => "standard error, an open stream: this output needs a file name",
                _ => "an open file descriptor: this output needs a file name",
            },
        });
    }
    check_name_length(path)?;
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

/// Whether `path` names one of this process's descriptors ([`stream_fd`]: `/dev/stdout`,
/// whatever it is open on, so `--report /dev/stdout >> log` appends to the log), a pipe, a
/// terminal or `/dev/null`: such an output is written into as it is, since it cannot be
/// replaced by a rename, and a descriptor's file is the user's. Other character devices (`/dev/mem`, a serial port, a disk's
/// control node) are not streams, nor are sockets (they cannot be opened) and block
/// devices (disks): those stay refused.
pub(crate) fn is_stream(path: &Path) -> bool {
    use std::os::unix::fs::{FileTypeExt, MetadataExt};
    if stream_fd(path).is_some() {
        return true;
    }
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

/// Writes `bytes` into `path` when it is a stream ([`is_stream`]): through the descriptor
/// itself for `/dev/stdout` and its kin (so a file behind it is written at its offset, and
/// `>>` appends), by opening it otherwise. `None` when `path` is not a stream.
pub(crate) fn write_stream(path: &Path, bytes: &[u8]) -> Option<io::Result<()>> {
    use std::io::Write;
    use std::os::fd::{FromRawFd, OwnedFd};
    if !is_stream(path) {
        return None;
    }
    let written = match stream_fd(path) {
        Some(fd) => {
            // Duplicated, so that closing the file leaves the process's descriptor open.
            let dup = unsafe { libc::fcntl(fd, libc::F_DUPFD_CLOEXEC, 0) };
            let owned = if dup < 0 {
                Err(io::Error::last_os_error())
            } else {
                // SAFETY: `dup` is a descriptor this call just made and nothing else owns.
                Ok(unsafe { OwnedFd::from_raw_fd(dup) })
            };
            owned.and_then(|owned| {
                let mut f = fs::File::from(owned);
                f.write_all(bytes)?;
                f.flush()
            })
        }
        // Opening a FIFO waits for its reader, as any writer of one does.
        None => fs::OpenOptions::new()
            .write(true)
            .open(path)
            .and_then(|mut f| {
                f.write_all(bytes)?;
                f.flush()
            }),
    };
    Some(written)
}

/// The physical path a write to `path` reaches ([`place`]); a descriptor path is an error
/// here, since it is written into, never replaced (callers check [`stream_fd`] first).
pub(crate) fn resolve_links(path: &Path) -> io::Result<PathBuf> {
    match place(path)? {
        Place::Path(p) => Ok(p),
        Place::Fd(fd) => Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("it is the open file descriptor {fd}, which is written into, not replaced"),
        )),
    }
}

/// The physical places the symlinks directly inside the folder `dir` lead to (nothing when
/// `dir` is not a folder).
fn linked_entries(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter(|e| e.file_type().is_ok_and(|t| t.is_symlink()))
        .map(|e| absolute(&e.path()))
        .collect()
}

/// Refuses any output that is an input, lies inside an input folder, or holds an input.
/// `outputs` and `inputs` are (role, path) pairs; the message names both. Outputs are also
/// held apart from each other (a report inside the pack folder would be swept away when
/// the pack is replaced).
pub(crate) fn check_overlap(
    outputs: &[(&str, &Path)],
    inputs: &[(&str, &Path)],
) -> Result<(), PathError> {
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
    // A folder input is read where its entries really live: a clip of links into a frame
    // store is the store's frames, and writing over one of them destroys an input too.
    let mut ins: Vec<(&str, &Path, PathBuf)> = Vec::new();
    for (in_role, input) in inputs {
        ins.push((*in_role, *input, absolute(input)));
        for target in linked_entries(input) {
            ins.push((*in_role, *input, target));
        }
    }
    // How `a` lies against `b`, in words (`same` when it is `b`), if it overlaps it.
    let relation = |a: &Path, b: &Path, same: &'static str| {
        if a == b {
            Some(same)
        } else if a.starts_with(b) {
            Some("inside")
        } else if b.starts_with(a) {
            Some("around")
        } else {
            None
        }
    };
    for (role, out, out_abs) in &outs {
        for (in_role, input, in_abs) in &ins {
            if let Some(r) = relation(out_abs, in_abs, "over") {
                return Err(overlap(role, out, r, in_role, input));
            }
        }
    }
    for (i, (role, out, a)) in outs.iter().enumerate() {
        for (other_role, other, b) in &outs[i + 1..] {
            if let Some(r) = relation(a, b, "in the same place as") {
                return Err(overlap(role, out, r, other_role, other));
            }
        }
    }
    Ok(())
}

/// An open folder: files are opened, made and renamed relative to it (`openat`,
/// `renameat`), so a path cannot change between the check that resolved it and the use,
/// and several files read through one handle come from one folder even while its path is
/// swapped for another folder (a pack replaced by a concurrent extract).
pub(crate) struct Dir {
    fd: std::os::fd::OwnedFd,
    path: PathBuf,
}

fn c_name(name: &std::ffi::OsStr) -> io::Result<std::ffi::CString> {
    use std::os::unix::ffi::OsStrExt;
    std::ffi::CString::new(name.as_bytes())
        .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "a name holds a NUL byte"))
}

/// `Ok(r)` for a non-negative result of a libc call, the OS error otherwise.
fn os_result(r: libc::c_int) -> io::Result<libc::c_int> {
    if r < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(r)
    }
}

impl std::os::fd::AsRawFd for Dir {
    fn as_raw_fd(&self) -> std::os::fd::RawFd {
        self.raw()
    }
}

impl Dir {
    /// Opens the folder `path` (symlinks followed: the caller has resolved it).
    pub(crate) fn open(path: &Path) -> io::Result<Dir> {
        use std::os::fd::FromRawFd;
        let c = c_name(path.as_os_str())?;
        let fd = os_result(unsafe {
            libc::open(
                c.as_ptr(),
                libc::O_RDONLY | libc::O_DIRECTORY | libc::O_CLOEXEC,
            )
        })?;
        Ok(Dir {
            // SAFETY: a descriptor `open` just returned, owned by nothing else.
            fd: unsafe { std::os::fd::OwnedFd::from_raw_fd(fd) },
            path: path.to_path_buf(),
        })
    }

    /// The path it was opened by (for messages and for programs that take a name).
    pub(crate) fn path(&self) -> &Path {
        &self.path
    }

    fn raw(&self) -> libc::c_int {
        use std::os::fd::AsRawFd;
        self.fd.as_raw_fd()
    }

    /// Opens `name` (a name or a relative path below this folder) with `flags`, never
    /// following a symlink at its last component.
    pub(crate) fn open_at(
        &self,
        name: &Path,
        flags: libc::c_int,
        mode: u32,
    ) -> io::Result<fs::File> {
        use std::os::fd::FromRawFd;
        let c = c_name(name.as_os_str())?;
        let fd = os_result(unsafe {
            libc::openat(
                self.raw(),
                c.as_ptr(),
                flags | libc::O_NOFOLLOW | libc::O_CLOEXEC,
                mode as libc::c_uint,
            )
        })?;
        // SAFETY: a descriptor `openat` just returned, owned by nothing else.
        Ok(unsafe { fs::File::from_raw_fd(fd) })
    }

    /// Reads the regular file `name` in this folder whole, refusing one larger than `limit`
    /// (checked by its size before a byte is read, and again while reading).
    pub(crate) fn read(&self, name: &str, limit: u64) -> io::Result<Vec<u8>> {
        let f = self.open_at(Path::new(name), libc::O_RDONLY | libc::O_NONBLOCK, 0)?;
        let meta = f.metadata()?;
        if !meta.file_type().is_file() {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("{}, not a regular file", describe(meta.file_type())),
            ));
        }
        if meta.len() > limit {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                format!("{} bytes, larger than the {limit}-byte limit", meta.len()),
            ));
        }
        read_limited(f, limit, meta.len() as usize)
    }

    /// Makes the folder `name` here.
    pub(crate) fn mkdir(&self, name: &Path) -> io::Result<()> {
        let c = c_name(name.as_os_str())?;
        os_result(unsafe { libc::mkdirat(self.raw(), c.as_ptr(), 0o777) }).map(|_| ())
    }

    /// Renames `from` to `to`, both relative to this folder (`to` is replaced; a symlink
    /// there is replaced itself, never followed).
    pub(crate) fn rename(&self, from: &Path, to: &Path) -> io::Result<()> {
        let (a, b) = (c_name(from.as_os_str())?, c_name(to.as_os_str())?);
        os_result(unsafe { libc::renameat(self.raw(), a.as_ptr(), self.raw(), b.as_ptr()) })
            .map(|_| ())
    }

    /// `renameat2(from, to, flags)` within this folder.
    pub(crate) fn rename2(&self, from: &Path, to: &Path, flags: libc::c_uint) -> io::Result<()> {
        let (a, b) = (c_name(from.as_os_str())?, c_name(to.as_os_str())?);
        os_result(unsafe { libc::renameat2(self.raw(), a.as_ptr(), self.raw(), b.as_ptr(), flags) })
            .map(|_| ())
    }

    /// Removes the file `name` here (not a folder).
    pub(crate) fn unlink(&self, name: &Path) -> io::Result<()> {
        let c = c_name(name.as_os_str())?;
        os_result(unsafe { libc::unlinkat(self.raw(), c.as_ptr(), 0) }).map(|_| ())
    }

    /// Metadata of `name` here, without following a symlink there.
    pub(crate) fn stat(&self, name: &Path) -> io::Result<libc::stat> {
        let c = c_name(name.as_os_str())?;
        let mut st: libc::stat = unsafe { std::mem::zeroed() };
        os_result(unsafe {
            libc::fstatat(self.raw(), c.as_ptr(), &mut st, libc::AT_SYMLINK_NOFOLLOW)
        })?;
        Ok(st)
    }

    /// Syncs the folder itself (best effort: not every file system allows it).
    pub(crate) fn sync(&self) {
        unsafe {
            libc::fsync(self.raw());
        }
    }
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
