//! The tiled extraction's scratch files: every tile's region of every frame, written in one
//! pass over the footage and read back one tile at a time, and α, written tile by tile and
//! read back one frame at a time. Plain little-endian f32 in a private folder of the
//! temporary root, removed when the extraction is done (and, after a killed run, by the next
//! one: [`crate::atomic::scratch_dir`]).

use super::plan::{Rect, Tile};
use ndarray::{Array2, Array3};
use std::fs::File;
use std::io::{self, BufWriter, Read, Write};
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

/// A scratch folder, removed with everything in it when dropped.
pub struct Scratch {
    pub dir: PathBuf,
}

impl Scratch {
    /// A new scratch folder in `root` after checking that its file system has room for
    /// `bytes`.
    pub fn new(root: &Path, bytes: u64) -> Result<Scratch, SpillError> {
        let at = |source| SpillError::Io {
            path: root.to_path_buf(),
            source,
        };
        std::fs::create_dir_all(root).map_err(at)?;
        // A folder rainbake may not write is that, not a lack of room (a read-only file
        // system counts no free blocks).
        if let Some(why) = not_writable(root) {
            return Err(SpillError::ReadOnly {
                path: root.to_path_buf(),
                why,
            });
        }
        if let Some(free) = free_bytes(root) {
            // A twentieth spare: the file system's own blocks and the outputs.
            if free < bytes + bytes / 20 {
                return Err(SpillError::NoRoom {
                    path: root.to_path_buf(),
                    needed: bytes,
                    free,
                });
            }
        }
        let dir = crate::atomic::scratch_dir(root, "tiles").map_err(at)?;
        Ok(Scratch { dir })
    }

    fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        crate::atomic::remove_scratch(&self.dir);
    }
}

/// Why rainbake may not write in the folder `path`, if it may not.
fn not_writable(path: &Path) -> Option<&'static str> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a valid NUL-terminated path and `st` a writable statvfs.
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } == 0 && st.f_flag & libc::ST_RDONLY != 0 {
        return Some("its file system is mounted read-only");
    }
    // SAFETY: as above.
    if unsafe { libc::access(c.as_ptr(), libc::W_OK | libc::X_OK) } != 0 {
        return Some("this user may not write in it");
    }
    None
}

/// Bytes free to this user on the file system holding `path` (None where it cannot be read).
fn free_bytes(path: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a valid NUL-terminated path and `st` a writable statvfs.
    let r = unsafe { libc::statvfs(c.as_ptr(), &mut st) };
    (r == 0).then(|| st.f_bavail as u64 * st.f_frsize as u64)
}

#[derive(Debug, thiserror::Error)]
pub enum SpillError {
    #[error(
        "{path}: the tiled extraction needs {} of scratch space and the file system has {} free (--temp-dir puts it elsewhere)",
        crate::budget::Bytes(*needed),
        crate::budget::Bytes(*free)
    )]
    NoRoom {
        path: PathBuf,
        needed: u64,
        free: u64,
    },
    #[error(
        "{path}: the tiled extraction writes its scratch files here, but {why} (--temp-dir puts them elsewhere)"
    )]
    ReadOnly { path: PathBuf, why: &'static str },
    #[error("{path}: scratch file: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}

fn io_at(path: &Path) -> impl Fn(io::Error) -> SpillError + '_ {
    move |source| SpillError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Scratch bytes of a clip's tiles: every region of every frame, RGB f32, α, and the
/// moving-object masks when `motion` (docs/math.md §19).
pub(crate) fn bytes_needed(
    tiles: &[Tile],
    frames: usize,
    width: usize,
    height: usize,
    motion: bool,
) -> u64 {
    let regions: u64 = tiles.iter().map(|t| t.region.area() as u64).sum();
    let planes = if motion { 2 } else { 1 };
    (regions * 12 + (width * height) as u64 * 4 * planes) * frames as u64
}

/// Every tile's file, written frame after frame.
pub(crate) struct TileWriter {
    files: Vec<(PathBuf, BufWriter<File>)>,
    regions: Vec<Rect>,
}

impl TileWriter {
    pub(crate) fn new(scratch: &Scratch, tiles: &[Tile]) -> Result<TileWriter, SpillError> {
        let mut files = Vec::with_capacity(tiles.len());
        for i in 0..tiles.len() {
            let path = scratch.file(&format!("tile-{i}.f32"));
            let f = File::create(&path).map_err(io_at(&path))?;
            files.push((path, BufWriter::with_capacity(1 << 20, f)));
        }
        Ok(TileWriter {
            files,
            regions: tiles.iter().map(|t| t.region).collect(),
        })
    }

    /// Appends frame `img` (the whole frame, `(height, width, 3)`) to every tile's file.
    pub(crate) fn push(&mut self, img: &Array3<f32>) -> Result<(), SpillError> {
        let (_, w, _) = img.dim();
        let data = img.as_standard_layout();
        let data = data.as_slice().unwrap_or_default();
        let mut row = Vec::new();
        for ((path, f), r) in self.files.iter_mut().zip(&self.regions) {
            for y in r.y..r.y + r.height {
                let start = (y * w + r.x) * 3;
                row.clear();
                for v in &data[start..start + r.width * 3] {
                    row.extend_from_slice(&v.to_le_bytes());
                }
                f.write_all(&row).map_err(io_at(path))?;
            }
        }
        Ok(())
    }

    /// Flushes every file; the paths, for [`read_tile`].
    pub(crate) fn finish(self) -> Result<Vec<PathBuf>, SpillError> {
        let mut paths = Vec::with_capacity(self.files.len());
        for (path, f) in self.files {
            f.into_inner()
                .map_err(|e| e.into_error())
                .and_then(|f| f.sync_data())
                .map_err(io_at(&path))?;
            paths.push(path);
        }
        Ok(paths)
    }
}

/// A tile's `frames` frames of `region`, as written by [`TileWriter::push`]; the file is
/// removed once read (its space is not needed again).
pub(crate) fn read_tile(
    path: &Path,
    region: Rect,
    frames: usize,
) -> Result<Vec<Array3<f32>>, SpillError> {
    let mut f = File::open(path).map_err(io_at(path))?;
    let n = region.area() * 3;
    let mut bytes = vec![0u8; n * 4];
    let mut out = Vec::with_capacity(frames);
    for _ in 0..frames {
        f.read_exact(&mut bytes).map_err(io_at(path))?;
        let v: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let img = Array3::from_shape_vec((region.height, region.width, 3), v)
            .map_err(|e| io_at(path)(io::Error::other(e)))?;
        out.push(img);
    }
    drop(f);
    std::fs::remove_file(path).map_err(io_at(path))?;
    Ok(out)
}

/// Every frame's α (or another plane of one f32 a pixel: the motion masks) over the whole
/// frame, filled tile by tile, read frame by frame.
pub struct AlphaSpill {
    path: PathBuf,
    file: File,
    pub width: usize,
    pub height: usize,
    pub frames: usize,
    /// Keeps the scratch folder (and so this file) alive as long as α is.
    _scratch: std::sync::Arc<Scratch>,
}

impl AlphaSpill {
    /// A plane named `name` (its scratch file is `name.f32`).
    pub fn new(
        scratch: std::sync::Arc<Scratch>,
        name: &str,
        width: usize,
        height: usize,
        frames: usize,
    ) -> Result<AlphaSpill, SpillError> {
        let path = scratch.file(&format!("{name}.f32"));
        let file = File::options()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(io_at(&path))?;
        Ok(AlphaSpill {
            path,
            file,
            width,
            height,
            frames,
            _scratch: scratch,
        })
    }

    /// Writes `alpha` (one frame's α over a tile's region, whose position is `region`) for
    /// the pixels of `core`.
    pub fn put(
        &self,
        frame: usize,
        region: Rect,
        core: Rect,
        alpha: &Array2<f32>,
    ) -> Result<(), SpillError> {
        let mut row = Vec::with_capacity(core.width * 4);
        for y in core.y..core.y + core.height {
            row.clear();
            for x in core.x..core.x + core.width {
                row.extend_from_slice(&alpha[[y - region.y, x - region.x]].to_le_bytes());
            }
            let at = (((frame * self.height + y) * self.width + core.x) * 4) as u64;
            self.file
                .write_all_at(&row, at)
                .map_err(io_at(&self.path))?;
        }
        Ok(())
    }

    /// Frame k's α, `(height, width)`.
    pub fn frame(&self, k: usize) -> Result<Array2<f32>, SpillError> {
        let n = self.width * self.height;
        let mut bytes = vec![0u8; n * 4];
        self.file
            .read_exact_at(&mut bytes, (k * n * 4) as u64)
            .map_err(io_at(&self.path))?;
        let v = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        Array2::from_shape_vec((self.height, self.width), v)
            .map_err(|e| io_at(&self.path)(io::Error::other(e)))
    }
}

#[cfg(test)]
mod tests {
    use super::super::plan::grid;
    use super::*;

    #[test]
    fn tiles_and_alpha_read_back_what_was_written() {
        let root = std::env::temp_dir().join(format!("rainbake-spill-test-{}", std::process::id()));
        let (w, h, k) = (37, 23, 3);
        let tiles = grid(w, h, 16, 5);
        let scratch = std::sync::Arc::new(Scratch::new(&root, 1).unwrap());
        let frames: Vec<Array3<f32>> = (0..k)
            .map(|f| {
                Array3::from_shape_fn((h, w, 3), |(y, x, c)| {
                    (f * 10000 + y * 100 + x) as f32 + c as f32 / 4.0
                })
            })
            .collect();
        let mut writer = TileWriter::new(&scratch, &tiles).unwrap();
        for f in &frames {
            writer.push(f).unwrap();
        }
        let paths = writer.finish().unwrap();
        let alpha = AlphaSpill::new(scratch.clone(), "alpha", w, h, k).unwrap();
        for (t, p) in tiles.iter().zip(&paths) {
            let got = read_tile(p, t.region, k).unwrap();
            assert!(!p.exists());
            for (f, g) in frames.iter().zip(&got) {
                let r = t.region;
                let want = f.slice(ndarray::s![r.y..r.y + r.height, r.x..r.x + r.width, ..]);
                assert_eq!(g.view(), want);
            }
            for (f, g) in got.iter().enumerate() {
                alpha
                    .put(
                        f,
                        t.region,
                        t.core,
                        &g.index_axis(ndarray::Axis(2), 0).to_owned(),
                    )
                    .unwrap();
            }
        }
        for (f, img) in frames.iter().enumerate() {
            assert_eq!(alpha.frame(f).unwrap(), img.index_axis(ndarray::Axis(2), 0));
        }
        let dir = scratch.dir.clone();
        drop(alpha);
        drop(scratch);
        assert!(!dir.exists());
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_scratch_larger_than_the_disk_is_refused_before_anything_is_written() {
        let root = std::env::temp_dir();
        match Scratch::new(&root, u64::MAX / 4) {
            Err(SpillError::NoRoom { needed, .. }) => assert_eq!(needed, u64::MAX / 4),
            Err(e) => panic!("unexpected error {e}"),
            Ok(_) => panic!("an exabyte of scratch was accepted"),
        }
    }
}
