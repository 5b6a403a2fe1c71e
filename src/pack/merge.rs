//! Pooling packs into one (`rainbake merge`): the packs of the windows of a long clip, each
//! solved as its own static-background clip, become one pack whose strokes are the best of
//! all of them, spread across the windows and across the frame.
//!
//! The rules, in order:
//! 1. **One light.** Every pack must have been baked with the same optics (index, orders,
//!    bands, window, table resolution) and so hold the same transfer table and zonal
//!    coefficients; a pack that differs is refused by name. Their environments (e_lm, the
//!    clean plate of each window projected on SH) are averaged, weighted by the frames each
//!    window solved: the SH projection is linear, so this is the projection of the mean
//!    clean plate. A pack lit by a panorama has the same e_lm in every window.
//! 2. **One scale.** A stroke's score (docs/math.md §11) is the contrast of its α times
//!    dimensionless shape factors. α is how much of the rain colour C a pixel shows, and each
//!    window's solve finds its own C, so a window whose C came out brighter has fainter α
//!    for the same streak. Each window's scores are therefore rescaled by the luminance of
//!    its C over that of the pooled C (frame-weighted): the score of the brightness the
//!    footage shows, expressed in α of the pooled colour. Merging a pack with itself leaves
//!    every score as it was.
//! 3. **No duplicates.** Strokes with the same source digest, source frame and position
//!    (the same streak of the same footage) are kept once, from the first pack listed.
//! 4. **Spread.** Candidates are taken in score order (ties: pack, frame, then top row and
//!    left column) under two caps: no window gives more than ⌈N / windows⌉ strokes, and no
//!    stroke is centred within `min_spacing_px` of one already taken (anywhere in the
//!    frame: the camera is static, so one bright spot would otherwise fill the atlas from
//!    every window). Places left free are filled in score order, first dropping the window
//!    cap and then the spacing.
//!
//! The atlas is rebuilt from the chosen cells' bytes (no resampling), and the manifest's
//! free-form `settings` records the merge: each pack (its name, source digest, the range of
//! its frames in `source.frames`, its settings) and the pack of every stroke.

use super::manifest::{self, Manifest, RainInfo, Source, StrokeEntry, VideoOrigin};
use super::{Atlas, Pack};
use crate::light::LightData;
use sha2::{Digest, Sha256};

/// How to merge: how many strokes to keep and how far apart they must be.
#[derive(Clone, Debug)]
pub struct MergeSettings {
    /// Strokes in the merged pack; `None`: as many as the largest pack holds.
    pub strokes: Option<usize>,
    /// Least distance in source pixels between two chosen strokes' centres (rule 4).
    pub min_spacing_px: f32,
}

impl Default for MergeSettings {
    fn default() -> Self {
        MergeSettings {
            strokes: None,
            min_spacing_px: 16.0,
        }
    }
}

/// Why packs cannot be merged: the message names the pack.
#[derive(Debug, thiserror::Error)]
#[error("{pack}: {message}")]
pub struct MergeError {
    pub pack: String,
    pub message: String,
}

/// The merged pack, and what came of each input.
pub struct Merged {
    pub pack: Pack,
    /// Strokes kept from each input pack, in the order given.
    pub kept: Vec<usize>,
    /// Strokes dropped as duplicates of an earlier pack's.
    pub duplicates: usize,
    /// What the user should know about the merge (rain that falls in different directions).
    pub notes: Vec<String>,
}

/// Packs whose rain directions lie further than this from the pooled one are named in a
/// note: windows of one shot agree to a few degrees (the direction's own scatter), so a gap
/// this wide means other rain, or another clip.
pub const DIRECTION_NOTE_DEG: f64 = 10.0;

/// The angle between two axes, in degrees (0 to 90): −89° and 89° are 2° apart.
fn axis_gap(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(180.0);
    d.min(180.0 - d)
}

/// The note for packs whose directions lie more than [`DIRECTION_NOTE_DEG`] from the
/// pooled one, if any.
fn direction_note(packs: &[(String, Pack)], pooled: f64) -> Option<String> {
    let far: Vec<String> = packs
        .iter()
        .filter(|(_, p)| axis_gap(p.manifest.rain.direction_deg, pooled) > DIRECTION_NOTE_DEG)
        .map(|(n, p)| format!("{n} {:+.2}°", p.manifest.rain.direction_deg))
        .collect();
    if far.is_empty() {
        return None;
    }
    let all: Vec<String> = packs
        .iter()
        .map(|(n, p)| format!("{n} {:+.2}°", p.manifest.rain.direction_deg))
        .collect();
    Some(format!(
        "the packs' rain falls in different directions ({}): the merged pack records their frame-weighted mean axis, {pooled:+.2}°, more than {DIRECTION_NOTE_DEG}° from {}'s; windows of one shot agree to a few degrees",
        all.join(", "),
        far.join(" and ")
    ))
}

/// One stroke of the pool.
struct Candidate {
    window: usize,
    entry: StrokeEntry,
    score: f32,
}

/// Relative luminance (Rec. 709 weights) of a linear RGB colour.
fn luminance(c: [f64; 3]) -> f64 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

/// Frame-weighted mean of `value` over the packs.
fn weighted<const N: usize>(
    packs: &[(String, Pack)],
    value: impl Fn(&Pack) -> [f64; N],
) -> [f64; N] {
    let mut sum = [0.0; N];
    let mut total = 0.0;
    for (_, p) in packs {
        let w = p.manifest.source.frames.len().max(1) as f64;
        for (s, v) in sum.iter_mut().zip(value(p)) {
            *s += w * v;
        }
        total += w;
    }
    sum.map(|s| s / total)
}

/// The packs' light, which rule 1 requires them to share, with the mean environment.
fn shared_light(packs: &[(String, Pack)]) -> Result<LightData, MergeError> {
    let (_, first) = &packs[0];
    let l0 = &first.light;
    for (name, p) in &packs[1..] {
        let l = &p.light;
        let differs = if l.optics != l0.optics {
            let (a, b) = (&l.optics, &l0.optics);
            Some(format!(
                "baked with other optics than {}: ior {:?} / {:?}, orders {} / {}, bands {} / {}, table {}² / {}², window {:?} / {:?}; merge packs of one light",
                packs[0].0,
                a.ior,
                b.ior,
                a.orders,
                b.orders,
                a.bands,
                b.bands,
                a.table_resolution,
                b.table_resolution,
                a.window,
                b.window
            ))
        } else if l.table != l0.table || l.zonal != l0.zonal || l.power_kept != l0.power_kept {
            Some(format!(
                "its transfer table differs from {}'s for the same optics (another rainbake baked it); re-bake the windows with one rainbake",
                packs[0].0
            ))
        } else {
            None
        };
        if let Some(message) = differs {
            return Err(MergeError {
                pack: name.clone(),
                message,
            });
        }
    }
    let mut light = l0.clone();
    for (i, e) in light.env_sh.iter_mut().enumerate() {
        let mean = weighted(packs, |p| p.light.env_sh[i].map(f64::from));
        *e = mean.map(|v| v as f32);
    }
    Ok(light)
}

/// The pooled rain: the frame-weighted mean colour and confidence, and the mean direction
/// (of the doubled angle, as a direction is an axis: −89° and 89° are 2° apart).
fn pooled_rain(packs: &[(String, Pack)]) -> RainInfo {
    let [c, s, conf] = weighted(packs, |p| {
        let t = p.manifest.rain.direction_deg.to_radians() * 2.0;
        [t.cos(), t.sin(), p.manifest.rain.direction_confidence]
    });
    let color = weighted(packs, |p| p.manifest.rain.color.map(f64::from));
    RainInfo {
        direction_deg: if c == 0.0 && s == 0.0 {
            packs[0].1.manifest.rain.direction_deg
        } else {
            s.atan2(c).to_degrees() / 2.0
        },
        direction_confidence: conf,
        color: color.map(|v| v as f32),
    }
}

/// Every stroke of every pack, rescored (rule 2), duplicates removed (rule 3), in score
/// order; `source_frame` indexes the merged `source.frames`.
fn pool(
    packs: &[(String, Pack)],
    offsets: &[u32],
    pooled_color: [f32; 3],
) -> (Vec<Candidate>, usize) {
    let mut seen = std::collections::HashSet::new();
    let mut out = Vec::new();
    let mut duplicates = 0;
    for (window, (_, p)) in packs.iter().enumerate() {
        let offset = offsets[window];
        let m = &p.manifest;
        let factor = score_factor(m.rain.color, pooled_color);
        for e in &m.strokes {
            let frame = m
                .source
                .frames
                .get(e.source_frame as usize)
                .cloned()
                .unwrap_or_default();
            let key = (
                m.source.digest.clone(),
                frame,
                e.source_position.map(f32::to_bits),
            );
            if !seen.insert(key) {
                duplicates += 1;
                continue;
            }
            let mut entry = e.clone();
            entry.source_frame += offset;
            let score = (f64::from(e.score) * factor) as f32;
            entry.score = score;
            out.push(Candidate {
                window,
                entry,
                score,
            });
        }
    }
    out.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then(a.window.cmp(&b.window))
            .then(a.entry.source_frame.cmp(&b.entry.source_frame))
            .then(a.entry.source_position[1].total_cmp(&b.entry.source_position[1]))
            .then(a.entry.source_position[0].total_cmp(&b.entry.source_position[0]))
    });
    (out, duplicates)
}

/// Rule 4: the indices (into `pool`, which is in score order) of the strokes kept.
fn choose(pool: &[Candidate], windows: usize, n: usize, spacing: f32) -> Vec<usize> {
    let items: Vec<(usize, [f32; 2])> = pool
        .iter()
        .map(|c| (c.window, c.entry.source_position))
        .collect();
    choose_spread(&items, windows, n, spacing)
}

/// Rule 4 over candidates given as (window, centre in source pixels), best first: the
/// indices of the `n` kept. Also `extract --window`'s choice, so one binary's windowed
/// extraction and a farm's extract-then-merge pick alike.
pub fn choose_spread(
    items: &[(usize, [f32; 2])],
    windows: usize,
    n: usize,
    spacing: f32,
) -> Vec<usize> {
    let with_strokes = {
        let mut w: Vec<usize> = items.iter().map(|c| c.0).collect();
        w.sort_unstable();
        w.dedup();
        w.len().max(1)
    };
    let cap = n.div_ceil(with_strokes);
    let mut taken = vec![false; items.len()];
    let mut per_window =
        vec![0usize; windows.max(items.iter().map(|c| c.0 + 1).max().unwrap_or(0))];
    let mut chosen: Vec<usize> = Vec::new();
    let near = |chosen: &[usize], c: &(usize, [f32; 2])| {
        chosen.iter().any(|&j| {
            let [x, y] = items[j].1;
            let [cx, cy] = c.1;
            (x - cx).hypot(y - cy) < spacing
        })
    };
    for (window_cap, spaced) in [(true, true), (false, true), (false, false)] {
        for (i, c) in items.iter().enumerate() {
            if chosen.len() == n {
                return chosen;
            }
            if taken[i] || (window_cap && per_window[c.0] >= cap) || (spaced && near(&chosen, c)) {
                continue;
            }
            taken[i] = true;
            per_window[c.0] += 1;
            chosen.push(i);
        }
    }
    chosen
}

/// Rule 2's factor for a window whose rain colour is `own`, against the pooled colour: the
/// luminance ratio (1 where either is black).
pub fn score_factor(own: [f32; 3], pooled: [f32; 3]) -> f64 {
    let (own, pooled) = (
        luminance(own.map(f64::from)),
        luminance(pooled.map(f64::from)),
    );
    if pooled > 0.0 && own > 0.0 {
        own / pooled
    } else {
        1.0
    }
}

/// The packs' common source (frames and sizes, and the video they came from), and where
/// each pack's frames start in it: a source met again (the same digest) is not repeated.
fn pooled_source(packs: &[(String, Pack)]) -> Result<(Source, Vec<u32>), MergeError> {
    let s0 = &packs[0].1.manifest.source;
    let mut hasher = Sha256::new();
    let mut frames = Vec::new();
    let mut offsets = Vec::with_capacity(packs.len());
    let mut first_of = std::collections::HashMap::new();
    for (name, p) in packs {
        let s = &p.manifest.source;
        if (s.width, s.height) != (s0.width, s0.height) {
            return Err(MergeError {
                pack: name.clone(),
                message: format!(
                    "its source is {}×{}, {}'s is {}×{}: merge windows of one clip",
                    s.width, s.height, packs[0].0, s0.width, s0.height
                ),
            });
        }
        let at = *first_of.entry(s.digest.clone()).or_insert_with(|| {
            hasher.update(s.digest.as_bytes());
            frames.extend(s.frames.iter().cloned());
            (frames.len() - s.frames.len()) as u32
        });
        offsets.push(at);
    }
    let videos: Option<Vec<&VideoOrigin>> = packs
        .iter()
        .map(|(_, p)| p.manifest.source.video.as_ref())
        .collect();
    let video = videos.map(|v| VideoOrigin {
        first_frame: v.iter().map(|o| o.first_frame).min().unwrap_or(0),
        last_frame: v.iter().map(|o| o.last_frame).max().unwrap_or(0),
        ..v[0].clone()
    });
    let source = Source {
        digest: hasher
            .finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect(),
        frames,
        width: s0.width,
        height: s0.height,
        video,
    };
    Ok((source, offsets))
}

/// Merges `packs` (each with the name messages call it by) into one pack by the rules of
/// this module.
pub fn merge(packs: &[(String, Pack)], settings: &MergeSettings) -> Result<Merged, MergeError> {
    let Some((first_name, first)) = packs.first() else {
        return Err(MergeError {
            pack: "merge".into(),
            message: "no packs given".into(),
        });
    };
    let a0 = &first.atlas;
    for (name, p) in packs {
        if (p.atlas.cell_width, p.atlas.cell_height) != (a0.cell_width, a0.cell_height) {
            return Err(MergeError {
                pack: name.clone(),
                message: format!(
                    "its atlas cells are {}×{}, {first_name}'s are {}×{}",
                    p.atlas.cell_width, p.atlas.cell_height, a0.cell_width, a0.cell_height
                ),
            });
        }
    }
    let light = shared_light(packs)?;
    let (source, offsets) = pooled_source(packs)?;
    let rain = pooled_rain(packs);
    let notes: Vec<String> = direction_note(packs, rain.direction_deg)
        .into_iter()
        .collect();
    let n = settings.strokes.unwrap_or_else(|| {
        packs
            .iter()
            .map(|(_, p)| p.manifest.strokes.len())
            .max()
            .unwrap_or(0)
    });
    if n > manifest::MAX_STROKES {
        return Err(MergeError {
            pack: "merge".into(),
            message: format!(
                "--strokes {n} is above the limit of {}",
                manifest::MAX_STROKES
            ),
        });
    }
    let (pool, duplicates) = pool(packs, &offsets, rain.color);
    let mut chosen = choose(&pool, packs.len(), n, settings.min_spacing_px);
    // The atlas in score order, as extract writes it.
    chosen.sort_unstable();

    let columns = a0.columns.max(1);
    let rows = (chosen.len() as u32).div_ceil(columns).max(1);
    let mut atlas = Atlas {
        cell_width: a0.cell_width,
        cell_height: a0.cell_height,
        columns,
        rows,
        pixels: vec![0; (columns * a0.cell_width * rows * a0.cell_height) as usize],
    };
    let mut strokes = Vec::with_capacity(chosen.len());
    let mut windows = Vec::with_capacity(chosen.len());
    let mut kept = vec![0usize; packs.len()];
    for (i, &c) in chosen.iter().enumerate() {
        let cand = &pool[c];
        let from = &packs[cand.window].1.atlas;
        let to = atlas.cell_rect(i);
        copy_cell(from, cand.entry.cell, &mut atlas, to);
        strokes.push(StrokeEntry {
            cell: to,
            ..cand.entry.clone()
        });
        windows.push(cand.window);
        kept[cand.window] += 1;
    }
    let record: Vec<serde_json::Value> = packs
        .iter()
        .zip(&kept)
        .zip(&offsets)
        .map(|(((name, p), k), at)| {
            let m = &p.manifest;
            serde_json::json!({
                "pack": name,
                "source_digest": m.source.digest,
                "frames": [at, m.source.frames.len()],
                "strokes_kept": k,
                "settings": m.settings,
            })
        })
        .collect();
    let manifest = Manifest {
        format: manifest::PACK_FORMAT.into(),
        format_version: manifest::PACK_FORMAT_VERSION,
        rainbake_version: env!("CARGO_PKG_VERSION").into(),
        source,
        settings: serde_json::json!({
            "merge": {
                "packs": record,
                "stroke_pack": windows,
                "strokes": n,
                "min_spacing_px": settings.min_spacing_px,
                "duplicates_dropped": duplicates,
            }
        }),
        rain,
        atlas: first.manifest.atlas.clone(),
        light: first.manifest.light.clone(),
        strokes,
    };
    Ok(Merged {
        pack: Pack {
            manifest,
            atlas,
            light,
        },
        kept,
        duplicates,
        notes,
    })
}

/// Copies the bytes of the cell at `from_rect` in `from` to `to_rect` in `to` (same size).
fn copy_cell(from: &Atlas, from_rect: [u32; 4], to: &mut Atlas, to_rect: [u32; 4]) {
    let (fw, tw) = (from.width() as usize, to.width() as usize);
    let [fx, fy, w, h] = from_rect.map(|v| v as usize);
    let [tx, ty, ..] = to_rect.map(|v| v as usize);
    for y in 0..h {
        let src = (fy + y) * fw + fx;
        let dst = (ty + y) * tw + tx;
        to.pixels[dst..dst + w].copy_from_slice(&from.pixels[src..src + w]);
    }
}

#[cfg(test)]
mod tests {
    use super::axis_gap;

    #[test]
    fn axes_are_compared_modulo_a_half_turn() {
        // Hand values: an axis at −89° is 2° from one at 89°, and 90° is as far as axes get.
        assert!((axis_gap(-89.0, 89.0) - 2.0).abs() < 1e-12);
        assert!((axis_gap(12.11, -10.20) - 22.31).abs() < 1e-9);
        assert!((axis_gap(0.0, 90.0) - 90.0).abs() < 1e-12);
        assert!((axis_gap(170.0, -10.0)).abs() < 1e-12);
        assert!((axis_gap(5.0, 185.0)).abs() < 1e-12);
    }
}
