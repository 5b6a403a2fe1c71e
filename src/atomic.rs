//! Atomic writes: nothing a user already has is damaged by a crash, a kill or a full disk.
//!
//! A file is written beside its target under a temporary name, synced, then renamed over
//! it; the rename is atomic, so the target always holds the old bytes or the new ones.
//!
//! A folder (a pack) is built beside its target in a temporary folder, checked by the
//! caller's `validate`, then swapped in with `renameat2(RENAME_EXCHANGE)`, which trades
//! the two names in one atomic step: at every instant the target path holds the old pack
//! or the new one. Where the file system lacks the exchange (`EINVAL`, `ENOSYS`,
//! `EOPNOTSUPP`: some network and FUSE file systems), the fallback renames the old folder
//! aside, then the new one into place. A kill between those two renames leaves no folder
//! at the target, only the aside copy; the next write to the same target finds it, sees
//! that its owner is dead, and renames it back before doing anything else.
//!
//! Every write happens in the target's folder held open ([`crate::files::Dir`]): the
//! temporary is made, and renamed over the target, relative to that handle, so the folder
//! checked is the folder written even if a component of its path is swapped for a link.
//!
//! Temporary names are `.<name>.rainbake-tmp-<pid>-<token>` (being built) and
//! `.<name>.rainbake-old-<pid>-<token>` (the fallback's aside copy), beside the target,
//! with a random token. Before a temporary is made, its marker `<temporary>.owner` is
//! written beside it, holding `rainbake <pid> <token>`; it goes once the temporary is
//! published or removed. A run removes the temporaries of dead processes for its own
//! targets ([`clean_leftovers`] for a pack, [`clean_leftovers_in`] once per output folder
//! for files), checking with `kill(pid, 0)` that the owner is gone and that the marker
//! names it: an entry of the user's that merely has such a name carries no marker and is
//! never removed. Writers of one folder target serialise on `flock` of
//! `.<name>.rainbake-lock` ([`TargetLock`]): a second writer fails at once with a message
//! naming the first one's pid.
//!
//! An interruption (SIGINT, SIGTERM, SIGHUP: the binary's `cli/interrupt.rs`) calls
//! [`abandon`], which waits for a rename in progress to finish, removes every temporary
//! file, folder and lock this process made and has not yet published ([`track`]), and keeps
//! every later rename from starting: the run ends with its targets as they were, or as
//! they became, never with a partial pack or a scratch folder beside them. It first kills
//! and reaps the programs rainbake started ([`crate::child::kill_all`]), so an encoder
//! cannot write its file again after the removal.
//!
//! Test hooks (environment): `RAINBAKE_FAULT_STEP=k` kills the process with SIGKILL right
//! after the k-th file-system step of this module (1-based), so tests can check the target
//! after a kill at every step, and with `RAINBAKE_FAULT_SIGNAL=TERM` (or `INT`, `HUP`) it
//! sends that signal instead, which the binary catches; `RAINBAKE_NO_EXCHANGE=1` forces the
//! fallback.

use crate::files::Dir;
use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

const TMP: &str = "tmp";
const OLD: &str = "old";

fn file_name(target: &Path) -> String {
    target
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into())
}

fn parent_of(target: &Path) -> PathBuf {
    match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// A random token for a temporary name and its marker (the kernel's random source; the
/// clock and a counter where that is unavailable).
fn token() -> String {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut b = [0u8; 8];
    let got = unsafe { libc::getrandom(b.as_mut_ptr().cast(), b.len(), 0) };
    if got != b.len() as isize {
        use std::hash::{BuildHasher, Hasher};
        let mut h = std::collections::hash_map::RandomState::new().build_hasher();
        h.write_u64(COUNTER.fetch_add(1, Ordering::Relaxed));
        h.write_u128(
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or(0),
        );
        b = h.finish().to_le_bytes();
    }
    b.iter().map(|v| format!("{v:02x}")).collect()
}

/// A name beside `name` that no other writer uses, `.<name>.rainbake-<tag>-<pid>-<token>`,
/// and its token.
fn temp_name(name: &str, tag: &str) -> (String, String) {
    let t = token();
    (
        format!(".{name}.rainbake-{tag}-{}-{t}", std::process::id()),
        t,
    )
}

/// A sibling path of `target` that no other writer uses (see [`temp_name`]).
fn sibling(target: &Path, tag: &str) -> PathBuf {
    parent_of(target).join(temp_name(&file_name(target), tag).0)
}

/// The suffix of a temporary's marker: `<temporary's name>.owner`, beside it.
const MARKER: &str = ".owner";

/// What a marker holds: the program, the owner's pid and the temporary's token.
fn marker_text(pid: &str, token: &str) -> String {
    format!("rainbake {pid} {token}\n")
}

/// Writes the marker of the temporary `tmp` (a name in `dir`) before the temporary itself
/// is made, and tracks it: a dead run's temporary is removed only when its marker says
/// rainbake made it, so a user's own file that happens to carry such a name is never
/// touched ([`clean_leftovers_in`]).
fn mark(dir: &Dir, tmp: &str, token: &str) -> io::Result<PathBuf> {
    let name = format!("{tmp}{MARKER}");
    let path = dir.path().join(&name);
    let mut f = dir.open_at(
        Path::new(&name),
        libc::O_WRONLY | libc::O_CREAT | libc::O_EXCL,
        0o644,
    )?;
    track(&path);
    let written = f.write_all(marker_text(&std::process::id().to_string(), token).as_bytes());
    if let Err(e) = written {
        drop(f);
        let _ = dir.unlink(Path::new(&name));
        untrack(&path);
        return Err(e);
    }
    fault_point();
    Ok(path)
}

/// Removes a marker once its temporary is gone.
fn unmark(marker: &Path) {
    let _ = fs::remove_file(marker);
    untrack(marker);
}

/// The marker beside the temporary `tmp`.
fn marker_of(tmp: &Path) -> PathBuf {
    let mut name = tmp.file_name().unwrap_or_default().to_os_string();
    name.push(MARKER);
    tmp.with_file_name(name)
}

/// What this process has made and not yet published or removed: temporary siblings being
/// built, scratch folders, the lock files it holds. Only names of this process's own
/// (`sibling`'s pid and counter) are tracked, so removing one never touches a user's file.
fn unfinished() -> &'static Mutex<Vec<PathBuf>> {
    static UNFINISHED: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
    &UNFINISHED
}

/// Held across every rename that publishes a result (and every removal that follows one)
/// and every creation of a tracked path, so that [`abandon`] never runs in the middle of
/// one, and nothing it removed is made again; [`abandon`] keeps it.
fn publishing() -> std::sync::MutexGuard<'static, ()> {
    static PUBLISHING: Mutex<()> = Mutex::new(());
    PUBLISHING.lock().unwrap_or_else(|e| e.into_inner())
}

/// The output folders this process made for a command still running (with the missing
/// parents made for them, outermost first): [`abandon`] removes those still empty,
/// innermost first. A folder that holds a finished frame is output and stays.
fn made_folders() -> &'static Mutex<Vec<PathBuf>> {
    static MADE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
    &MADE
}

/// Makes the output folder `dir` and its missing parents, and returns the ones it made
/// (outermost first), recorded for [`abandon`] until [`forget_folders`].
pub fn create_folder(dir: &Path) -> io::Result<Vec<PathBuf>> {
    let _publishing = publishing();
    let mut missing: Vec<PathBuf> = dir
        .ancestors()
        .take_while(|d| !d.as_os_str().is_empty() && fs::symlink_metadata(d).is_err())
        .map(Path::to_path_buf)
        .collect();
    missing.reverse();
    fs::create_dir_all(dir)?;
    made_folders()
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .extend(missing.iter().cloned());
    Ok(missing)
}

/// The command that made these folders ended: [`abandon`] leaves them alone.
pub fn forget_folders(dirs: &[PathBuf]) {
    let mut m = made_folders().lock().unwrap_or_else(|e| e.into_inner());
    m.retain(|d| !dirs.contains(d));
}

/// Records `path` as unfinished: [`abandon`] removes it.
pub fn track(path: &Path) {
    unfinished()
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push(path.to_path_buf());
}

/// `path` is published or removed: [`abandon`] leaves it alone.
pub fn untrack(path: &Path) {
    let mut u = unfinished().lock().unwrap_or_else(|e| e.into_inner());
    if let Some(i) = u.iter().rposition(|p| p == path) {
        u.swap_remove(i);
    }
}

static ABANDONED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Whether [`abandon`] has run: the process is ending, and a command's own error after it is
/// only the removal showing (its caller waits for the exit instead of reporting it).
pub fn abandoned() -> bool {
    ABANDONED.load(std::sync::atomic::Ordering::SeqCst)
}

/// For an interruption: waits for a rename in progress, then removes everything tracked
/// and returns what it removed. Nothing is made or published after it (it keeps the lock
/// that every rename and every tracked creation takes, so other threads block there), and
/// the caller must end the process.
pub fn abandon() -> Vec<PathBuf> {
    std::mem::forget(publishing());
    ABANDONED.store(true, std::sync::atomic::Ordering::SeqCst);
    // Before the temporaries go: an encoder still running would write its file again.
    crate::child::kill_all();
    let paths = std::mem::take(&mut *unfinished().lock().unwrap_or_else(|e| e.into_inner()));
    let mut removed = Vec::new();
    for p in paths.iter().rev() {
        if fs::symlink_metadata(p).is_err() {
            continue;
        }
        // Other threads may still be writing into a folder: moved aside first, it takes no
        // new files (their paths name the old place), and then goes whole. A name left by a
        // failure here is a dead run's leftover, which the next run removes.
        let aside = sibling(p, TMP);
        let doomed = if fs::rename(p, &aside).is_ok() {
            aside
        } else {
            p.clone()
        };
        if remove_any(&doomed).is_ok() {
            removed.push(p.clone());
        }
    }
    // After the scratch inside them has gone; only an empty folder is removed.
    let made = std::mem::take(&mut *made_folders().lock().unwrap_or_else(|e| e.into_inner()));
    for d in made.iter().rev() {
        if fs::remove_dir(d).is_ok() {
            removed.push(d.clone());
        }
    }
    removed
}

/// A fresh scratch folder `.<name>.rainbake-tmp-<pid>-<token>` in `root`, marked as rainbake's, (which must exist), after
/// removing the scratch folders and temporary files that dead runs left there: a killed
/// tiled extraction's spill is reclaimed by the next run that uses the same temporary root.
pub fn scratch_dir(root: &Path, name: &str) -> io::Result<PathBuf> {
    clean_leftovers_in(root);
    let dir = Dir::open(root)?;
    let (tmp, token) = temp_name(name, TMP);
    let path = root.join(&tmp);
    {
        let _publishing = publishing();
        mark(&dir, &tmp, &token)?;
        track(&path);
        dir.mkdir(Path::new(&tmp))?;
    }
    fault_point();
    Ok(path)
}

/// Removes a scratch folder [`scratch_dir`] made, with everything in it, and its marker.
pub fn remove_scratch(path: &Path) {
    let _ = fs::remove_dir_all(path);
    untrack(path);
    unmark(&marker_of(path));
}

/// Called after every file-system step; see the module's test hooks.
fn fault_point() {
    use std::sync::OnceLock;
    use std::sync::atomic::{AtomicU64, Ordering};
    static STEP: OnceLock<Option<u64>> = OnceLock::new();
    static DONE: AtomicU64 = AtomicU64::new(0);
    let at = *STEP.get_or_init(|| {
        std::env::var("RAINBAKE_FAULT_STEP")
            .ok()
            .and_then(|v| v.parse().ok())
    });
    if let Some(k) = at {
        let n = DONE.fetch_add(1, Ordering::SeqCst) + 1;
        if n == k {
            // SIGKILL by default, as a user's kill -9 or the OOM killer would: no destructor
            // runs. A caught signal's handler runs on its own thread while this one goes on.
            let signal = match std::env::var("RAINBAKE_FAULT_SIGNAL").as_deref() {
                Ok("TERM") => libc::SIGTERM,
                Ok("INT") => libc::SIGINT,
                Ok("HUP") => libc::SIGHUP,
                _ => libc::SIGKILL,
            };
            unsafe {
                libc::kill(libc::getpid(), signal);
            }
        }
    }
}

fn sync_dir(dir: &Path) {
    // Best effort: not every file system lets a folder be opened and synced.
    if let Ok(d) = fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

fn pid_alive(pid: i32) -> bool {
    if pid <= 0 {
        return false;
    }
    // Signal 0 checks existence only; EPERM means it exists under another user.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Removes the temporary siblings of `target` left by dead processes, and, if a dead
/// fallback swap left the old folder aside with nothing at `target`, puts it back.
/// Returns what it removed or restored, for a note.
pub fn clean_leftovers(target: &Path) -> Vec<PathBuf> {
    let prefix = format!(".{}.rainbake-", file_name(target));
    clean_matching(
        &parent_of(target),
        |name| name.strip_prefix(&prefix),
        Some(target),
    )
}

/// Removes every temporary file or folder (`.*.rainbake-tmp-PID-N`) that a dead process
/// left in `dir`: the leftovers of killed frame, report and image writes. An old pack set
/// aside by the fallback swap is left for its own target's [`clean_leftovers`] to restore.
/// A run calls this once per output folder, not once per file, so writing n frames stays
/// O(n).
pub fn clean_leftovers_in(dir: &Path) -> Vec<PathBuf> {
    clean_matching(
        dir,
        |name| {
            let i = name.rfind(".rainbake-tmp-")?;
            name.starts_with('.')
                .then(|| &name[i + ".rainbake-".len()..])
        },
        None,
    )
}

/// The shared scan: `rest` gives the `<tag>-<pid>-<token>` part of a leftover's name. A
/// temporary is removed only when its owner is dead and its marker, beside it, says
/// rainbake made it with that pid and token; a marker left alone (its owner died before
/// making the temporary, or after removing it) goes too. An aside copy (`old`) is only
/// ever renamed back to its own target, never removed.
fn clean_matching(
    dir: &Path,
    rest: impl Fn(&str) -> Option<&str>,
    target: Option<&Path>,
) -> Vec<PathBuf> {
    let Ok(entries) = fs::read_dir(dir) else {
        return Vec::new();
    };
    let names: Vec<String> = entries
        .flatten()
        .filter_map(|e| e.file_name().to_str().map(String::from))
        .collect();
    let parse = |name: &str| -> Option<(String, String, String)> {
        let mut parts = rest(name)?.splitn(3, '-');
        let (tag, pid, token) = (parts.next()?, parts.next()?, parts.next()?);
        pid.parse::<i32>().ok().filter(|p| !pid_alive(*p))?;
        Some((tag.to_string(), pid.to_string(), token.to_string()))
    };
    let marked = |name: &str, pid: &str, token: &str| {
        let marker = dir.join(format!("{name}{MARKER}"));
        fs::symlink_metadata(&marker).is_ok_and(|m| m.is_file())
            && crate::files::read_input(&marker, 256)
                .is_ok_and(|b| b == marker_text(pid, token).as_bytes())
    };
    let mut done = Vec::new();
    // Temporaries first, then the markers whose temporaries are gone.
    for name in names.iter().filter(|n| !n.ends_with(MARKER)) {
        let Some((tag, pid, token)) = parse(name) else {
            continue;
        };
        let path = dir.join(name);
        if tag == OLD {
            // Only the aside copy's own target may take it back, or remove it once the new
            // pack stands there (and only a marked copy); never another folder's scan.
            let Some(t) = target else { continue };
            if fs::symlink_metadata(t).is_err() {
                if fs::rename(&path, t).is_ok() {
                    let _ = fs::remove_file(dir.join(format!("{name}{MARKER}")));
                    done.push(path);
                }
            } else if marked(name, &pid, &token) && remove_any(&path).is_ok() {
                let _ = fs::remove_file(dir.join(format!("{name}{MARKER}")));
                done.push(path);
            }
            continue;
        }
        if tag != TMP || !marked(name, &pid, &token) {
            continue;
        }
        if remove_any(&path).is_ok() {
            done.push(path);
        }
    }
    for name in names.iter().filter(|n| n.ends_with(MARKER)) {
        let tmp = &name[..name.len() - MARKER.len()];
        let Some((tag, pid, token)) = parse(tmp) else {
            continue;
        };
        if (tag == TMP || tag == OLD)
            && fs::symlink_metadata(dir.join(tmp)).is_err()
            && marked(tmp, &pid, &token)
        {
            let _ = fs::remove_file(dir.join(name));
        }
    }
    done
}

/// The real path a write to `target` must replace: symlinks followed (the link itself is
/// kept), and only a regular file or nothing may be there. A missing folder for it is made.
fn file_target(target: &Path) -> io::Result<PathBuf> {
    let real = crate::files::resolve_links(target)?;
    fs::create_dir_all(parent_of(&real))?;
    match fs::metadata(&real) {
        Ok(m) if !m.is_file() => Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "{} is there, not a regular file",
                crate::files::describe(m.file_type())
            ),
        )),
        _ => Ok(real),
    }
}

/// Writes `bytes` to `target` atomically (temporary file, fsync, rename).
pub fn write_file(target: &Path, bytes: &[u8]) -> io::Result<()> {
    write_file_with(target, |f| f.write_all(bytes))
}

/// Creates `target` atomically from whatever `fill` writes into the temporary file. A
/// symlink at `target` is written through; a folder or special file is refused.
pub fn write_file_with(
    target: &Path,
    fill: impl FnOnce(&mut fs::File) -> io::Result<()>,
) -> io::Result<()> {
    let pending = PendingFile::new(target)?;
    let mut f = pending.create()?;
    fault_point();
    fill(&mut f)?;
    drop(f);
    pending.commit()
}

/// A file written atomically: made under a temporary name in the target's folder, which is
/// held open, so the temporary's creation and the final rename happen in the folder that
/// was checked even if a path component is swapped for a link meanwhile
/// ([`crate::files::Dir`]). [`PendingFile::create`] opens it for rainbake; another program
/// (an encoder) may write [`PendingFile::path`] by name. [`PendingFile::commit`] syncs it
/// and renames it over the target. Dropped without a commit (an error, a panic), the
/// temporary file is removed and the target is left as it was.
pub struct PendingFile {
    dir: Dir,
    name: String,
    tmp: String,
    tmp_path: PathBuf,
    marker: PathBuf,
    committed: bool,
}

impl PendingFile {
    /// Reserves a temporary sibling for `target` (a symlink is written through; a folder or
    /// special file at `target` is refused).
    pub fn new(target: &Path) -> io::Result<PendingFile> {
        // Under the lock: the folder it may make could be a pack being built that an
        // interruption has just removed.
        let _publishing = publishing();
        let real = file_target(target)?;
        let dir = Dir::open(&parent_of(&real))?;
        let name = file_name(&real);
        let (tmp, token) = temp_name(&name, TMP);
        let marker = mark(&dir, &tmp, &token)?;
        let tmp_path = dir.path().join(&tmp);
        track(&tmp_path);
        Ok(PendingFile {
            dir,
            name,
            tmp,
            tmp_path,
            marker,
            committed: false,
        })
    }

    /// Makes the temporary file and opens it for writing: under the lock every tracked
    /// creation takes, so that an interruption that has removed the (still missing)
    /// temporary is never followed by its creation.
    pub fn create(&self) -> io::Result<fs::File> {
        let _publishing = publishing();
        self.dir.open_at(
            Path::new(&self.tmp),
            libc::O_WRONLY | libc::O_CREAT | libc::O_EXCL,
            0o666,
        )
    }

    /// Where another program must write (an absolute, physical path).
    pub fn path(&self) -> &Path {
        &self.tmp_path
    }

    /// Syncs the written file and renames it over the target; a replaced file's
    /// permissions are kept.
    pub fn commit(mut self) -> io::Result<()> {
        use std::os::unix::fs::PermissionsExt;
        let f = self.dir.open_at(Path::new(&self.tmp), libc::O_RDONLY, 0)?;
        if let Ok(st) = self.dir.stat(Path::new(&self.name))
            && st.st_mode & libc::S_IFMT == libc::S_IFREG
        {
            let _ = f.set_permissions(fs::Permissions::from_mode(st.st_mode & 0o7777));
        }
        f.sync_all()?;
        drop(f);
        fault_point();
        let _publishing = publishing();
        self.dir
            .rename(Path::new(&self.tmp), Path::new(&self.name))?;
        self.committed = true;
        untrack(&self.tmp_path);
        fault_point();
        unmark(&self.marker);
        Ok(())
    }
}

impl Drop for PendingFile {
    fn drop(&mut self) {
        if !self.committed {
            let _ = self.dir.unlink(Path::new(&self.tmp));
            untrack(&self.tmp_path);
            unmark(&self.marker);
        }
    }
}

/// Exclusive right to write one folder target, for as long as it is held (the whole run).
/// Held per process: taking it again in the same process (the CLI takes it before the
/// work, [`replace_dir`] takes it again) succeeds at once.
pub struct TargetLock {
    /// The target, as [`crate::files::absolute`] spells it (the per-process registry key).
    key: PathBuf,
    lock_path: PathBuf,
    /// `None` for a nested acquisition, which releases nothing.
    file: Option<fs::File>,
}

fn held() -> &'static Mutex<Vec<PathBuf>> {
    static HELD: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
    &HELD
}

impl TargetLock {
    /// Takes the lock on `target`, or fails at once (`WouldBlock`) when another process
    /// holds it, naming that process.
    pub fn acquire(target: &Path) -> io::Result<TargetLock> {
        use std::os::unix::fs::MetadataExt;
        use std::os::unix::io::AsRawFd;
        let real = crate::files::resolve_links(target)?;
        let key = crate::files::absolute(&real);
        {
            let h = held().lock().unwrap_or_else(|e| e.into_inner());
            if h.contains(&key) {
                return Ok(TargetLock {
                    key,
                    lock_path: PathBuf::new(),
                    file: None,
                });
            }
        }
        fs::create_dir_all(parent_of(&real))?;
        let lock_path = parent_of(&real).join(format!(".{}.rainbake-lock", file_name(&real)));
        let _publishing = publishing();
        // The holder unlinks the lock file when done; a lock taken on an unlinked file is
        // worthless, so the inode is checked after locking and the open retried.
        for _ in 0..100 {
            let mut f = fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&lock_path)?;
            if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
                let err = io::Error::last_os_error();
                if err.raw_os_error() == Some(libc::EWOULDBLOCK) {
                    let owner = fs::read_to_string(&lock_path).unwrap_or_default();
                    return Err(io::Error::new(
                        io::ErrorKind::WouldBlock,
                        format!(
                            "another rainbake (pid {}) is writing it now; wait for it to finish",
                            owner.trim()
                        ),
                    ));
                }
                return Err(err);
            }
            let same = match (f.metadata(), fs::metadata(&lock_path)) {
                (Ok(a), Ok(b)) => a.ino() == b.ino() && a.dev() == b.dev(),
                _ => false,
            };
            if !same {
                continue;
            }
            track(&lock_path);
            // A full disk here must not leave the lock file behind.
            if let Err(e) = f
                .set_len(0)
                .and_then(|()| write!(f, "{}", std::process::id()))
            {
                let _ = fs::remove_file(&lock_path);
                untrack(&lock_path);
                return Err(e);
            }
            held()
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .push(key.clone());
            return Ok(TargetLock {
                key,
                lock_path,
                file: Some(f),
            });
        }
        Err(io::Error::other(format!(
            "{}: could not take the lock",
            lock_path.display()
        )))
    }
}

impl Drop for TargetLock {
    fn drop(&mut self) {
        if let Some(f) = self.file.take() {
            // Unlink while still holding the lock, then release it by closing.
            let _ = fs::remove_file(&self.lock_path);
            untrack(&self.lock_path);
            held()
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .retain(|p| *p != self.key);
            drop(f);
        }
    }
}

fn exchange_unsupported(e: &io::Error) -> bool {
    matches!(
        e.raw_os_error(),
        Some(libc::EINVAL) | Some(libc::ENOSYS) | Some(libc::EOPNOTSUPP)
    )
}

fn remove_any(path: &Path) -> io::Result<()> {
    match fs::symlink_metadata(path) {
        Ok(m) if m.is_dir() => fs::remove_dir_all(path),
        Ok(_) => fs::remove_file(path),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
    }
}

/// Replaces the folder `target` with one built by `fill` in a temporary sibling folder and
/// accepted by `validate`; see the module notes for the swap. A symlink at `target` is
/// followed (the folder it points to is replaced, the link stays). What may be replaced is
/// the caller's decision ([`crate::files::check_output`]); this only makes it atomic.
/// `io_err` turns this function's own file-system errors into the caller's error type.
pub fn replace_dir<E>(
    target: &Path,
    fill: impl FnOnce(&Path) -> Result<(), E>,
    validate: impl FnOnce(&Path) -> Result<(), E>,
    io_err: impl Fn(io::Error) -> E,
) -> Result<(), E> {
    let real = crate::files::resolve_links(target).map_err(&io_err)?;
    fs::create_dir_all(parent_of(&real)).map_err(&io_err)?;
    let _lock = TargetLock::acquire(&real).map_err(&io_err)?;
    clean_leftovers(&real);
    // The swap happens in the folder that was checked, held open.
    let dir = Dir::open(&parent_of(&real)).map_err(&io_err)?;
    let name = file_name(&real);
    let (tmp, token) = temp_name(&name, TMP);
    let tmp_path = dir.path().join(&tmp);
    let marker = {
        let _publishing = publishing();
        let marker = mark(&dir, &tmp, &token).map_err(&io_err)?;
        track(&tmp_path);
        if let Err(e) = dir.mkdir(Path::new(&tmp)) {
            untrack(&tmp_path);
            unmark(&marker);
            return Err(io_err(e));
        }
        marker
    };
    fault_point();
    let built = fill(&tmp_path).and_then(|()| {
        sync_dir(&tmp_path);
        validate(&tmp_path)
    });
    if let Err(e) = built {
        let _ = fs::remove_dir_all(&tmp_path);
        untrack(&tmp_path);
        unmark(&marker);
        return Err(e);
    }
    let swapped = {
        let _publishing = publishing();
        let swapped = swap_in(&dir, &tmp, &name);
        if swapped.is_err() {
            let _ = fs::remove_dir_all(&tmp_path);
        }
        untrack(&tmp_path);
        unmark(&marker);
        swapped
    };
    dir.sync();
    swapped.map_err(io_err)
}

/// Puts the folder `tmp` in place of `name`, both in `dir` (module notes).
fn swap_in(dir: &Dir, tmp: &str, name: &str) -> io::Result<()> {
    let no_exchange = std::env::var_os("RAINBAKE_NO_EXCHANGE").is_some_and(|v| v == "1");
    let (tmp_p, name_p) = (Path::new(tmp), Path::new(name));
    if dir.stat(name_p).is_err() {
        // Nothing there: a plain move, refusing to clobber anything that appeared since.
        match dir.rename2(tmp_p, name_p, libc::RENAME_NOREPLACE) {
            Err(e) if exchange_unsupported(&e) || no_exchange => dir.rename(tmp_p, name_p)?,
            other => other?,
        }
        fault_point();
        return Ok(());
    }
    if !no_exchange {
        match dir.rename2(tmp_p, name_p, libc::RENAME_EXCHANGE) {
            Ok(()) => {
                fault_point();
                // `tmp` now holds the old folder.
                remove_any(&dir.path().join(tmp))?;
                fault_point();
                return Ok(());
            }
            Err(e) if exchange_unsupported(&e) => {}
            Err(e) => return Err(e),
        }
    }
    // The fallback, with its one gap (module notes).
    let (aside, token) = temp_name(name, OLD);
    let aside_p = Path::new(&aside);
    // Marked like a temporary, so that a run killed before it removed the old pack lets
    // the next one remove it (only a marked aside copy, and only once the new pack is in
    // place). Not tracked: an interruption waits for this swap to end, and only a kill
    // leaves the copy, for the next run.
    let marker = mark(dir, &aside, &token)?;
    untrack(&marker);
    if let Err(e) = dir.rename(name_p, aside_p) {
        let _ = fs::remove_file(&marker);
        return Err(e);
    }
    fault_point();
    if let Err(e) = dir.rename(tmp_p, name_p) {
        let _ = dir.rename(aside_p, name_p);
        let _ = fs::remove_file(&marker);
        return Err(e);
    }
    fault_point();
    remove_any(&dir.path().join(&aside))?;
    fault_point();
    let _ = fs::remove_file(&marker);
    Ok(())
}
