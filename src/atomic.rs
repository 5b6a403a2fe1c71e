//! Atomic writes: nothing a user already has is damaged by a crash or a full disk.
//! Files are written beside the target under a temporary name, synced, then renamed.

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// A sibling path of `target` that no other writer uses: `.<name>.tmp-<pid>-<n>`.
pub fn temp_sibling(target: &Path) -> PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let name = target
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let parent = target.parent().unwrap_or_else(|| Path::new("."));
    parent.join(format!(".{name}.tmp-{}-{n}", std::process::id()))
}

/// Writes `bytes` to `target` atomically (temporary file, fsync, rename).
pub fn write_file(target: &Path, bytes: &[u8]) -> io::Result<()> {
    write_file_with(target, |f| f.write_all(bytes))
}

/// Creates `target` atomically from whatever `fill` writes into the temporary file.
pub fn write_file_with(
    target: &Path,
    fill: impl FnOnce(&mut fs::File) -> io::Result<()>,
) -> io::Result<()> {
    let tmp = temp_sibling(target);
    let result = (|| {
        let mut f = fs::File::create(&tmp)?;
        fill(&mut f)?;
        f.sync_all()?;
        drop(f);
        fs::rename(&tmp, target)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// Replaces the directory `target` with one built by `fill` in a temporary sibling
/// directory. The old directory (if any) is moved aside first and removed only once the
/// new one is in place, so at every instant either the old or the new one is complete.
pub fn replace_dir(target: &Path, fill: impl FnOnce(&Path) -> io::Result<()>) -> io::Result<()> {
    if let Some(parent) = target.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent)?;
    }
    let tmp = temp_sibling(target);
    fs::create_dir(&tmp)?;
    if let Err(e) = fill(&tmp) {
        let _ = fs::remove_dir_all(&tmp);
        return Err(e);
    }
    // Sync what was written (best effort on directories; not every filesystem allows it).
    if let Ok(d) = fs::File::open(&tmp) {
        let _ = d.sync_all();
    }
    let old = if target.exists() {
        let aside = temp_sibling(target);
        fs::rename(target, &aside)?;
        Some(aside)
    } else {
        None
    };
    if let Err(e) = fs::rename(&tmp, target) {
        // Put the old one back so the user keeps what they had.
        if let Some(aside) = &old {
            let _ = fs::rename(aside, target);
        }
        let _ = fs::remove_dir_all(&tmp);
        return Err(e);
    }
    if let Some(aside) = old {
        let _ = fs::remove_dir_all(aside);
    }
    Ok(())
}
