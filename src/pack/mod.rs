//! The asset pack: what an artist receives from `rainbake extract`.
//!
//! A pack is a directory `<name>.rainpack/` holding `manifest.json` (human-readable),
//! `atlas.png` (the stroke mattes, editable in any paint program) and `light.bin` (the
//! numeric light data, see [`codec`]). Loading validates every file and every cross-file
//! agreement; writing is atomic (see [`crate::atomic::replace_dir`]).

pub mod atlas;
pub mod codec;
pub(crate) mod contact;
pub(crate) mod inspect;
pub mod manifest;
pub mod merge;

pub use atlas::Atlas;
pub use codec::LightError;
pub use manifest::{Manifest, StrokeEntry};

use crate::light::LightData;
use crate::light::table::TransferTable;
use std::path::{Path, PathBuf};

pub const MANIFEST_FILE: &str = "manifest.json";
pub const ATLAS_FILE: &str = "atlas.png";
pub const LIGHT_FILE: &str = "light.bin";

/// The file names a pack folder holds .
const PACK_FILES: [&str; 3] = [MANIFEST_FILE, ATLAS_FILE, LIGHT_FILE];

/// Whether `dir` holds a pack rainbake wrote: only a pack's files, and a manifest that
/// says `"format": "rainbake-pack"` (any version). `Err` names what else is there.
pub fn identify(dir: &Path) -> Result<(), String> {
    let entries =
        std::fs::read_dir(dir).map_err(|e| format!("a folder that cannot be listed ({e})"))?;
    let mut names = Vec::new();
    for e in entries {
        let e = e.map_err(|e| format!("a folder that cannot be listed ({e})"))?;
        let name = e.file_name().to_string_lossy().into_owned();
        let ft = e.file_type().ok();
        let what = ft.map(crate::files::describe).unwrap_or("an entry");
        if !PACK_FILES.contains(&name.as_str()) {
            return Err(format!("{what} \"{name}\" that is not part of a pack"));
        }
        // A pack holds regular files: a folder or link under a pack's file name is not one.
        if !ft.is_some_and(|t| t.is_file()) {
            return Err(format!(
                "{what} named \"{name}\", where a pack holds a regular file"
            ));
        }
        names.push(name);
    }
    if names.is_empty() {
        return Ok(()); // an empty folder: replacing it loses nothing
    }
    let manifest = dir.join(MANIFEST_FILE);
    let bytes = crate::files::read_input(&manifest, manifest::MAX_MANIFEST_BYTES as u64)
        .map_err(|_| "a folder without a readable pack manifest".to_string())?;
    let v: serde_json::Value = serde_json::from_slice(&bytes)
        .map_err(|_| "a folder whose manifest.json is not a rainbake manifest".to_string())?;
    if v.get("format").and_then(|f| f.as_str()) == Some(manifest::PACK_FORMAT) {
        Ok(())
    } else {
        Err("a folder whose manifest.json is not a rainbake manifest".into())
    }
}

/// How `extract -o` checks its target: a pack folder, replaced as a whole, and only when it
/// is absent, empty or a pack ([`identify`]).
pub const PACK_OUTPUT: crate::files::OutputKind = crate::files::OutputKind::Owned(identify);

/// Largest atlas side accepted (a 64-stroke atlas is 128 × 512).
pub const MAX_ATLAS_SIDE: u32 = 16_384;
/// Largest atlas file read: a 16,384² PNG of 16-bit RGBA, stored uncompressed.
pub const MAX_ATLAS_BYTES: u64 = 2 << 30;

/// An asset pack in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Pack {
    pub manifest: Manifest,
    pub atlas: Atlas,
    pub light: LightData,
}

#[derive(Debug, thiserror::Error)]
pub enum PackError {
    #[error("{path}: missing (a pack holds {MANIFEST_FILE}, {ATLAS_FILE} and {LIGHT_FILE})")]
    Missing { path: PathBuf },
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Manifest { path: PathBuf, message: String },
    #[error("{path}: {source}")]
    Light {
        path: PathBuf,
        #[source]
        source: LightError,
    },
    #[error("{path}: {message}")]
    Atlas { path: PathBuf, message: String },
    #[error("{path}: disagrees with {MANIFEST_FILE}: {message}")]
    Mismatch { path: PathBuf, message: String },
    #[error("{path}: cannot write the pack: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot encode the pack: {0}")]
    Encode(String),
    /// The target holds something that is not a pack rainbake wrote.
    #[error(transparent)]
    Target(#[from] crate::files::PathError),
    /// The pack was replaced while it was read (retried by [`Pack::load`]).
    #[error("{path}: replaced while it was read")]
    Replaced { path: PathBuf },
    /// The pack just built does not load back; nothing was replaced.
    #[error("the new pack does not load back, so the old one was kept: {0}")]
    Unreadable(String),
}

/// A missing file is `Missing`; a folder or FIFO where a file should be, or a file that
/// cannot be read, is `Io` with what is there.
fn io_error(path: &Path, e: std::io::Error) -> PackError {
    if e.kind() == std::io::ErrorKind::NotFound {
        PackError::Missing {
            path: path.to_path_buf(),
        }
    } else {
        PackError::Io {
            path: path.to_path_buf(),
            source: e,
        }
    }
}

impl Pack {
    /// Loads and validates a pack directory: every file, every cross-file agreement, and
    /// the light data's physical bounds; `light.bin` is decoded within a byte limit.
    ///
    /// ```no_run
    /// use rainbake::pack::Pack;
    /// use std::path::Path;
    ///
    /// let mut pack = Pack::load(Path::new("rain.rainpack"))?;
    /// println!("{} strokes, {} SH bands", pack.manifest.strokes.len(), pack.light.optics.bands);
    /// // Repaint or re-light it, then write it back: the old pack is replaced only once the
    /// // new one is complete and loads.
    /// pack.save(Path::new("rain.rainpack"))?;
    /// # Ok::<(), rainbake::pack::PackError>(())
    /// ```
    pub fn load(dir: &Path) -> Result<Pack, PackError> {
        // Every file is read through one open handle on the folder, so a pack replaced while
        // it is read (the swap exchanges whole folders) gives one pack's files, never a mix;
        // a file the replacing run removed under the handle is read again from the new pack.
        let mut tries = 0;
        loop {
            match Pack::load_once(dir) {
                Err(PackError::Replaced { .. }) if tries < 8 => tries += 1,
                Err(PackError::Replaced { path }) => {
                    return Err(PackError::Io {
                        path,
                        source: std::io::Error::other(
                            "the pack kept being replaced while it was read; try again once \
                             the run writing it has finished",
                        ),
                    });
                }
                other => return other,
            }
        }
    }

    fn load_once(dir: &Path) -> Result<Pack, PackError> {
        match std::fs::metadata(dir) {
            Ok(m) if m.is_dir() => {}
            Ok(m) => {
                return Err(PackError::Io {
                    path: dir.to_path_buf(),
                    source: std::io::Error::new(
                        std::io::ErrorKind::InvalidInput,
                        format!(
                            "{}, not a pack folder",
                            crate::files::describe(m.file_type())
                        ),
                    ),
                });
            }
            Err(e) => return Err(io_error(dir, e)),
        }
        let folder = crate::files::Dir::open(dir).map_err(|e| io_error(dir, e))?;
        let unlinked = || {
            // The folder this handle holds is no longer at `dir`: it was swapped out.
            let now = std::fs::metadata(dir).ok();
            let held = std::fs::metadata(format!(
                "/proc/self/fd/{}",
                std::os::fd::AsRawFd::as_raw_fd(&folder)
            ))
            .ok();
            use std::os::unix::fs::MetadataExt;
            match (now, held) {
                (Some(a), Some(b)) => a.ino() != b.ino() || a.dev() != b.dev(),
                _ => true,
            }
        };
        let read_in = |name: &str, limit: u64| -> Result<Vec<u8>, PackError> {
            let path = dir.join(name);
            folder.read(name, limit).map_err(|e| {
                if e.kind() == std::io::ErrorKind::NotFound && unlinked() {
                    PackError::Replaced { path: path.clone() }
                } else {
                    io_error(&path, e)
                }
            })
        };
        let mpath = dir.join(MANIFEST_FILE);
        let mbytes = read_in(MANIFEST_FILE, manifest::MAX_MANIFEST_BYTES as u64)?;
        let manifest = manifest::parse(&mbytes).map_err(|message| PackError::Manifest {
            path: mpath.clone(),
            message,
        })?;

        let lpath = dir.join(&manifest.light.file);
        check_inside(dir, &manifest.light.file, &mpath)?;
        let lbytes = read_in(
            &manifest.light.file,
            codec::MAX_PAYLOAD + codec::HEADER_LEN as u64,
        )?;
        let light = codec::decode_light(&lbytes).map_err(|source| PackError::Light {
            path: lpath.clone(),
            source,
        })?;
        validate_light(&light, &manifest, lbytes.len() as u64, &lpath)?;

        let apath = dir.join(&manifest.atlas.file);
        check_inside(dir, &manifest.atlas.file, &mpath)?;
        let abytes = read_in(&manifest.atlas.file, MAX_ATLAS_BYTES)?;
        let atlas = load_atlas(&apath, &abytes, &manifest)?;
        Ok(Pack {
            manifest,
            atlas,
            light,
        })
    }

    /// Writes the pack to `dir` atomically: built in a temporary sibling directory, loaded
    /// back by [`Pack::load`] (a pack that would not load is an error and the old one
    /// stays), then swapped in ([`crate::atomic::replace_dir`]). Also refreshes the
    /// manifest's file sizes. `dir` must be absent, empty, or a pack rainbake wrote
    /// ([`crate::files::check_output`]); anything else is [`PackError::Target`].
    pub fn save(&mut self, dir: &Path) -> Result<(), PackError> {
        crate::files::check_output(dir, PACK_OUTPUT, false)?;
        self.save_over(dir)
    }

    /// [`Pack::save`] without the ownership check: replaces whatever file or folder is at
    /// `dir` (the CLI's `--force`; never a special file, which the caller has refused).
    pub fn save_over(&mut self, dir: &Path) -> Result<(), PackError> {
        let lbytes =
            codec::encode_light(&self.light).map_err(|e| PackError::Encode(e.to_string()))?;
        self.manifest.light.bytes = lbytes.len() as u64;
        self.manifest.light.file = LIGHT_FILE.into();
        self.manifest.atlas.file = ATLAS_FILE.into();
        self.manifest.atlas.cell_width = self.atlas.cell_width;
        self.manifest.atlas.cell_height = self.atlas.cell_height;
        self.manifest.atlas.columns = self.atlas.columns;
        self.manifest.atlas.rows = self.atlas.rows;
        let mbytes = serde_json::to_vec_pretty(&self.manifest)
            .map_err(|e| PackError::Encode(e.to_string()))?;
        let mut abytes = Vec::new();
        self.atlas
            .to_image()
            .write_to(
                &mut std::io::Cursor::new(&mut abytes),
                image::ImageFormat::Png,
            )
            .map_err(|e| PackError::Encode(e.to_string()))?;
        let write = |source| PackError::Write {
            path: dir.to_path_buf(),
            source,
        };
        crate::atomic::replace_dir(
            dir,
            |tmp| {
                let w = |name: &str, bytes: &[u8]| {
                    crate::atomic::write_file(&tmp.join(name), bytes).map_err(write)
                };
                w(LIGHT_FILE, &lbytes)?;
                w(ATLAS_FILE, &abytes)?;
                w(MANIFEST_FILE, &mbytes)
            },
            |tmp| match Pack::load(tmp) {
                Ok(_) => Ok(()),
                Err(e) => Err(PackError::Unreadable(e.to_string())),
            },
            write,
        )
    }

    /// Bytes each part occupies once loaded for rendering (the paper's Table 2 figures).
    pub fn memory(&self) -> Memory {
        Memory {
            atlas_bytes: self.atlas.pixels.len() as u64,
            stroke_bytes: (self.manifest.strokes.len() as u64)
                * (self.atlas.cell_width as u64 * self.atlas.cell_height as u64),
            table_bytes: (self.light.table.data.len() * 4) as u64,
            env_sh_bytes: (self.light.env_sh.len() * 3 * 4) as u64,
            zonal_bytes: (self.light.zonal.len() * 3 * 8) as u64,
        }
    }
}

#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Memory {
    pub atlas_bytes: u64,
    pub stroke_bytes: u64,
    pub table_bytes: u64,
    pub env_sh_bytes: u64,
    pub zonal_bytes: u64,
}

/// A manifest must not point outside its pack (`../../etc/passwd`).
fn check_inside(dir: &Path, name: &str, mpath: &Path) -> Result<(), PackError> {
    let p = Path::new(name);
    let ok = p.components().count() == 1
        && matches!(p.components().next(), Some(std::path::Component::Normal(_)));
    if ok {
        Ok(())
    } else {
        Err(PackError::Manifest {
            path: mpath.to_path_buf(),
            message: format!(
                "file name \"{name}\" must be a plain file name inside {}",
                dir.display()
            ),
        })
    }
}

fn validate_light(
    light: &LightData,
    m: &manifest::Manifest,
    file_len: u64,
    path: &Path,
) -> Result<(), PackError> {
    let mismatch = |message: String| PackError::Mismatch {
        path: path.to_path_buf(),
        message,
    };
    if file_len != m.light.bytes {
        return Err(mismatch(format!(
            "file is {file_len} bytes, manifest says {}",
            m.light.bytes
        )));
    }
    let o = &light.optics;
    if o.bands != m.light.bands
        || o.table_resolution != m.light.table_resolution
        || o.orders != m.light.orders
    {
        return Err(mismatch(format!(
            "bands/table resolution/orders are {}/{}/{}, manifest says {}/{}/{}",
            o.bands,
            o.table_resolution,
            o.orders,
            m.light.bands,
            m.light.table_resolution,
            m.light.orders
        )));
    }
    if o.ior != m.light.ior {
        return Err(mismatch(format!(
            "ior is {:?}, manifest says {:?}",
            o.ior, m.light.ior
        )));
    }
    let bad = |message: String| PackError::Light {
        path: path.to_path_buf(),
        source: LightError::Decode(message),
    };
    if o.bands == 0 || o.bands > 16 {
        return Err(bad(format!("{} SH bands is outside 1..=16", o.bands)));
    }
    let t = &light.table;
    if t.bands != o.bands || t.resolution != o.table_resolution {
        return Err(bad(format!(
            "table is {} bands at {}², optics settings say {} at {}²",
            t.bands, t.resolution, o.bands, o.table_resolution
        )));
    }
    match TransferTable::expected_len(t.resolution, t.bands) {
        Some(n) if n == t.data.len() => {}
        Some(n) => {
            return Err(bad(format!(
                "table holds {} values, its shape needs {n}",
                t.data.len()
            )));
        }
        None => return Err(bad("table shape overflows".into())),
    }
    let coeffs = (o.bands * o.bands) as usize;
    if light.env_sh.len() != coeffs {
        return Err(bad(format!(
            "{} environment coefficients, {} bands need {coeffs}",
            light.env_sh.len(),
            o.bands
        )));
    }
    if light.zonal.len() != o.bands as usize {
        return Err(bad(format!(
            "{} zonal coefficients, {} bands need as many",
            light.zonal.len(),
            o.bands
        )));
    }
    if o.orders == 0 || o.orders > crate::light::MAX_ORDERS {
        return Err(bad(format!(
            "{} scattering orders is outside 1..={}",
            o.orders,
            crate::light::MAX_ORDERS
        )));
    }
    if let Some(p) = o
        .ior
        .iter()
        .find(|p| !(p.is_finite() && **p > 1.0 && **p <= 4.0))
    {
        return Err(bad(format!(
            "index of refraction {p} is outside (1, 4], which optics refuses"
        )));
    }
    // Physical bounds (docs/math.md §13): D is a distribution of the scattered power, Σ P_n ≤ 1,
    // so |z_l| = |2π ∫ D P_l √((2l+1)/4π)| ≤ √((2l+1)/4π), and a transfer coefficient
    // |t_lm(v)| = |∫ D Y_lm| ≤ max |Y_lm| ≤ √((2l+1)/4π). 1% covers quadrature error.
    let bound = |l: usize| 1.01 * ((2 * l + 1) as f64 / (4.0 * std::f64::consts::PI)).sqrt();
    if let Some(p) = light
        .power_kept
        .iter()
        .find(|p| !(p.is_finite() && (0.0..=1.01).contains(*p)))
    {
        return Err(bad(format!(
            "power_kept {p} is not a fraction of the power (0 to 1)"
        )));
    }
    for (l, z) in light.zonal.iter().enumerate() {
        if let Some(v) = z.iter().find(|v| !(v.is_finite() && v.abs() <= bound(l))) {
            return Err(bad(format!(
                "zonal coefficient z_{l} = {v} is beyond the physical bound {:.4}",
                bound(l)
            )));
        }
    }
    let nc = coeffs.max(1);
    if let Some((i, v)) = t.data.iter().enumerate().find(|(i, v)| {
        let l = ((i % nc) as f64).sqrt().floor() as usize;
        !(v.is_finite() && (v.abs() as f64) <= bound(l))
    }) {
        return Err(bad(format!(
            "transfer table value {v} (entry {i}) is beyond the physical bound {:.4}",
            bound(((i % nc) as f64).sqrt().floor() as usize)
        )));
    }
    if let Some(v) = light
        .env_sh
        .iter()
        .flatten()
        .find(|v| !(v.is_finite() && v.abs() <= MAX_ENV_COEFFICIENT))
    {
        return Err(bad(format!(
            "environment coefficient {v} is not finite or beyond {MAX_ENV_COEFFICIENT:e} (no sky is that bright)"
        )));
    }
    Ok(())
}

/// Largest environment SH coefficient accepted: linear radiance far above the sun's disc
/// in any exposure a plate is shot at.
pub const MAX_ENV_COEFFICIENT: f32 = 1e9;

fn load_atlas(path: &Path, bytes: &[u8], m: &manifest::Manifest) -> Result<Atlas, PackError> {
    let err = |message: String| PackError::Atlas {
        path: path.to_path_buf(),
        message,
    };
    let a = &m.atlas;
    if a.cell_width == 0 || a.cell_height == 0 || a.columns == 0 || a.rows == 0 {
        return Err(err("the manifest gives a zero cell size or grid".into()));
    }
    let expected_w = a.columns.checked_mul(a.cell_width);
    let expected_h = a.rows.checked_mul(a.cell_height);
    let (Some(ew), Some(eh)) = (expected_w, expected_h) else {
        return Err(err("the manifest's grid size overflows".into()));
    };
    let limits = crate::imageio::DecodeLimits {
        max_side: MAX_ATLAS_SIDE,
        max_alloc: 1 << 30,
    };
    // Any greyscale or colour PNG an artist saves is accepted: it is read as luma.
    let g = crate::imageio::decode_gray(path, bytes, limits)
        .map_err(|e| err(crate::files::strip_path(path, &e.to_string())))?;
    let (h, w) = g.dim();
    if w as u32 != ew || h as u32 != eh {
        return Err(err(format!(
            "image is {w}×{h}, but the manifest's grid of {}×{} cells of {}×{} px needs {ew}×{eh}",
            a.columns, a.rows, a.cell_width, a.cell_height
        )));
    }
    let atlas = Atlas {
        cell_width: a.cell_width,
        cell_height: a.cell_height,
        columns: a.columns,
        rows: a.rows,
        pixels: g
            .iter()
            .map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8)
            .collect(),
    };
    if m.strokes.len() > atlas.cells() {
        return Err(PackError::Mismatch {
            path: path.to_path_buf(),
            message: format!(
                "{} strokes listed but the atlas has {} cells",
                m.strokes.len(),
                atlas.cells()
            ),
        });
    }
    for (i, s) in m.strokes.iter().enumerate() {
        let [x, y, w, h] = s.cell;
        let fits = x % a.cell_width == 0
            && y % a.cell_height == 0
            && w == a.cell_width
            && h == a.cell_height
            && x.checked_add(w).is_some_and(|r| r <= ew)
            && y.checked_add(h).is_some_and(|b| b <= eh);
        if !fits {
            return Err(PackError::Mismatch {
                path: path.to_path_buf(),
                message: format!(
                    "stroke {i}'s cell {:?} is not one of the atlas's {}×{} cells",
                    s.cell, a.cell_width, a.cell_height
                ),
            });
        }
    }
    Ok(atlas)
}
