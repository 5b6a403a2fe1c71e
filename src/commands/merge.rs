//! `rainbake merge`: packs pooled into one (the windows of a long clip, each extracted on
//! its own): re-scored on one scale, de-duplicated, and spread across the windows and the
//! frame ([`crate::pack::merge`] holds the rules). The output follows extract's `-o`: it
//! replaces only an absent path, an empty folder or a pack (unless `force`), never lies
//! inside an input, and is swapped in atomically once the merged pack loads back.

use super::Failure;
use crate::files::{check_output, check_overlap};
use crate::pack::Pack;
use crate::pack::merge::{MergeSettings, merge};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Everything one merge needs.
#[derive(Clone, Debug)]
pub struct MergeJob {
    pub packs: Vec<PathBuf>,
    pub output: PathBuf,
    pub settings: MergeSettings,
    /// Replace whatever is at `output`, even what is not a pack (never a special file).
    pub force: bool,
    /// Refuse a merge whose packs need more memory than this (default: half the machine's).
    pub memory_budget: Option<crate::budget::Bytes>,
}

/// What holding every pack in memory at once costs, from the files' sizes on disk and the
/// atlas's size in its manifest, read before any pack is loaded: the light table is held as
/// stored, and an atlas as bytes plus the floats it is decoded through.
fn estimate(packs: &[PathBuf]) -> crate::budget::Estimate {
    use crate::pack::{ATLAS_FILE, LIGHT_FILE, MANIFEST_FILE};
    let size = |p: &Path| std::fs::metadata(p).map(|m| m.len() as f64).unwrap_or(0.0);
    let (mut light, mut atlas, mut manifest) = (0.0, 0.0, 0.0);
    for p in packs {
        light += size(&p.join(LIGHT_FILE));
        let m = size(&p.join(MANIFEST_FILE));
        manifest += 4.0 * m;
        // The atlas's decoded size is its pixel count; a PNG's header gives it cheaply.
        let pixels = crate::imageio::read_dimensions(&p.join(ATLAS_FILE))
            .map(|(w, h)| w as f64 * h as f64)
            .unwrap_or(0.0);
        atlas += 5.0 * pixels;
    }
    let mut e = crate::budget::Estimate::default();
    e.add("the light tables", light)
        .add("the atlases", atlas)
        .add("the manifests", manifest);
    e
}

/// What a finished merge reports.
pub struct MergeDone {
    pub output: PathBuf,
    pub strokes: usize,
    /// Strokes kept from each input, in the order given.
    pub kept: Vec<usize>,
    pub duplicates: usize,
    /// What the user should know about the merge ([`crate::pack::merge::Merged::notes`]).
    pub notes: Vec<String>,
    pub seconds: f64,
}

/// The name messages and the merged manifest call a pack by: its folder's name.
fn pack_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

/// Loads every pack, checks the output, merges and writes the merged pack.
pub fn run(job: &MergeJob) -> Result<MergeDone, Failure> {
    let t0 = Instant::now();
    if job.packs.is_empty() {
        return Err(Failure::Input("merge: give at least one pack".into()));
    }
    if job.settings.strokes == Some(0) {
        return Err(Failure::Input(
            "--strokes 0: a pack holds at least one stroke".into(),
        ));
    }
    if !(job.settings.min_spacing_px.is_finite() && job.settings.min_spacing_px >= 0.0) {
        return Err(Failure::Input(format!(
            "--min-spacing {}: a distance in pixels, 0 or more",
            crate::budget::Number(job.settings.min_spacing_px as f64)
        )));
    }
    let target = check_output(&job.output, crate::pack::PACK_OUTPUT, job.force)?;
    let budget = job
        .memory_budget
        .unwrap_or_else(crate::budget::default_budget);
    estimate(&job.packs)
        .check(budget, &format!("merging these {} packs", job.packs.len()))
        .map_err(Failure::Input)?;
    let inputs: Vec<(&str, &Path)> = job.packs.iter().map(|p| ("pack", p.as_path())).collect();
    check_overlap(&[("merged pack", job.output.as_path())], &inputs)?;
    let _lock = crate::atomic::TargetLock::acquire(&target)
        .map_err(|e| Failure::Other(format!("{}: {e}", job.output.display())))?;
    let packs = job
        .packs
        .iter()
        .map(|p| Ok((pack_name(p), Pack::load(p)?)))
        .collect::<Result<Vec<_>, Failure>>()?;
    let merged = merge(&packs, &job.settings).map_err(Failure::input)?;
    let mut pack = merged.pack;
    if job.force {
        pack.save_over(&target)
    } else {
        pack.save(&target)
    }?;
    Ok(MergeDone {
        output: job.output.clone(),
        strokes: pack.manifest.strokes.len(),
        kept: merged.kept,
        duplicates: merged.duplicates,
        notes: merged.notes,
        seconds: t0.elapsed().as_secs_f64(),
    })
}
