//! `manifest.json`: the human-readable part of a pack. An artist or a pipeline script can
//! read it without rainbake; rainbake checks it strictly when loading.

use serde::{Deserialize, Serialize};

pub const PACK_FORMAT: &str = "rainbake-pack";
/// 2: strokes give their extent in source pixels and in cell pixels
/// (`source_length_px`, `cell_length_px`, …); version 1's `length_px` / `width_px` were in
/// source pixels, and renderers read them as cell pixels (streaks several times too long),
/// so a version-1 pack is refused with a request to re-bake it.
pub const PACK_FORMAT_VERSION: u32 = 2;
/// A manifest larger than this is refused before parsing (a real one is a few tens of KiB).
pub const MAX_MANIFEST_BYTES: usize = 16 << 20;
/// Most strokes a pack may list.
pub const MAX_STROKES: usize = 65_536;
/// Longest side of a source frame a manifest may record (16K footage is 15,360).
pub const MAX_SOURCE_SIDE: u32 = 65_536;
/// Largest rain colour component a manifest may record: the frames' own sample bound
/// (`clip::MAX_SAMPLE`, which reads this manifest module, so the value is written here),
/// under which C is clamped.
pub const MAX_COLOR: f32 = 1e6;

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always "rainbake-pack".
    pub format: String,
    pub format_version: u32,
    /// The rainbake that wrote the pack.
    pub rainbake_version: String,
    pub source: Source,
    /// The settings used, as the baker recorded them (free-form, for people and scripts).
    pub settings: serde_json::Value,
    pub rain: RainInfo,
    pub atlas: AtlasInfo,
    pub light: LightInfo,
    pub strokes: Vec<StrokeEntry>,
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Source {
    /// SHA-256 over the source frames' names and bytes, in order.
    pub digest: String,
    /// The source frames' file names, in the order they were used (index = source_frame).
    pub frames: Vec<String>,
    pub width: u32,
    pub height: u32,
    /// Set when the source was a video file: what it was and which of its frames were used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub video: Option<VideoOrigin>,
}

/// A video source as `ffprobe` described it (the clip's own type, kept in the manifest).
pub use crate::clip::VideoOrigin;

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RainInfo {
    /// Clip-level rain direction: degrees from vertical, positive clockwise on screen.
    pub direction_deg: f64,
    /// Confidence of the direction in [0, 1]; low means "no clear rain, vertical assumed".
    pub direction_confidence: f64,
    /// The rain colour C (linear RGB) the solver found (docs/math.md §1).
    pub color: [f32; 3],
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AtlasInfo {
    pub file: String,
    pub cell_width: u32,
    pub cell_height: u32,
    pub columns: u32,
    pub rows: u32,
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LightInfo {
    pub file: String,
    /// Size of light.bin in bytes: a quick check that the file is the one written.
    pub bytes: u64,
    pub bands: u32,
    pub table_resolution: u32,
    pub orders: u32,
    pub ior: [f64; 3],
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StrokeEntry {
    /// The stroke's rectangle in atlas.png: [x, y, width, height] in pixels; one of the
    /// atlas's cells. The renderer draws the stroke from this cell (several strokes may
    /// share one).
    pub cell: [u32; 4],
    /// Index into `source.frames`.
    pub source_frame: u32,
    /// Centre of the stroke in the source frame, [x, y] pixels.
    pub source_position: [f32; 2],
    /// The stroke as found in the footage, in source pixels: the half-maximum span of its α
    /// line density along the rain (the maximum taken as the 90th percentile, so one
    /// bright row does not shorten it) and across it (`pack::atlas::half_max_span`).
    pub source_length_px: f32,
    pub source_width_px: f32,
    /// The stroke in its atlas cell, in cell pixels, by the same definition (the maximum
    /// as reference): what the renderer stretches onto the drop's streak. The renderer
    /// measures atlas.png itself (`Atlas::cell_extent`), so a repainted cell is drawn
    /// right; these record what the baker wrote.
    pub cell_length_px: f32,
    pub cell_width_px: f32,
    pub peak_alpha: f32,
    pub score: f32,
}

/// Parses manifest bytes, with a size limit checked first. Structure only; the pack
/// loader checks that the manifest agrees with the other files.
pub fn parse(bytes: &[u8]) -> Result<Manifest, String> {
    if bytes.len() > MAX_MANIFEST_BYTES {
        return Err(format!(
            "{} bytes is above the {MAX_MANIFEST_BYTES}-byte limit for a manifest",
            bytes.len()
        ));
    }
    // Read the version first, so an old or new pack gets "unsupported version" rather than
    // a confusing complaint about a field that moved.
    let value: serde_json::Value =
        serde_json::from_slice(bytes).map_err(|e| format!("not valid JSON: {e}"))?;
    match value.get("format").and_then(|v| v.as_str()) {
        Some(PACK_FORMAT) => {}
        Some(other) => return Err(format!("format is \"{other}\", expected \"{PACK_FORMAT}\"")),
        None => {
            return Err(format!(
                "no \"format\": \"{PACK_FORMAT}\" key (not a rainbake manifest)"
            ));
        }
    }
    match value.get("format_version").and_then(|v| v.as_u64()) {
        Some(v) if v == PACK_FORMAT_VERSION as u64 => {}
        Some(1) => {
            return Err(format!(
                "format_version 1 is no longer read: its stroke lengths are in source pixels \
                 where a renderer needs cell pixels, so its rain would be drawn several times \
                 too long; re-bake the pack with `rainbake extract` (this rainbake reads \
                 version {PACK_FORMAT_VERSION})"
            ));
        }
        Some(v) => {
            return Err(format!(
                "format_version {v} is not supported (this rainbake reads version {PACK_FORMAT_VERSION})"
            ));
        }
        None => return Err("no numeric \"format_version\"".into()),
    }
    // The error names the key it is about (`strokes[3].length_px: invalid type: ...`).
    let m: Manifest = serde_path_to_error::deserialize(value).map_err(|e| {
        let key = e.path().to_string();
        let inner = e.into_inner();
        if key == "." {
            format!("invalid manifest: {inner}")
        } else {
            format!("{key}: {inner}")
        }
    })?;
    if m.strokes.len() > MAX_STROKES {
        return Err(format!(
            "{} strokes is above the limit of {MAX_STROKES}",
            m.strokes.len()
        ));
    }
    // What a solve can give (docs/math.md §1: α in [0, 1], C within the samples' bounds; a
    // direction is an axis in [−90°, 90°]); a range check also refuses what is not finite.
    // A pack edited by hand, or damaged, is refused here by name instead of rendering
    // nonsense.
    let (w, h) = (m.source.width, m.source.height);
    if !(1..=MAX_SOURCE_SIDE).contains(&w) || !(1..=MAX_SOURCE_SIDE).contains(&h) {
        return Err(format!(
            "source.width {w}, source.height {h}: a frame is 1 to {MAX_SOURCE_SIDE} pixels on a side"
        ));
    }
    if m.source.frames.is_empty() {
        return Err("source.frames: empty (a pack is baked from at least one frame)".into());
    }
    if !(-90.0..=90.0).contains(&m.rain.direction_deg) {
        return Err(format!(
            "rain.direction_deg {}: a direction is an angle from vertical, −90° to 90°",
            crate::budget::Number(m.rain.direction_deg)
        ));
    }
    if !(0.0..=1.0).contains(&m.rain.direction_confidence) {
        return Err(format!(
            "rain.direction_confidence {}: a confidence is between 0 and 1",
            crate::budget::Number(m.rain.direction_confidence)
        ));
    }
    if let Some(c) = m
        .rain
        .color
        .iter()
        .find(|&&c| !(0.0..=MAX_COLOR).contains(&c))
    {
        return Err(format!(
            "rain.color {:?}: {} is not a colour a clip can give (0 to {MAX_COLOR:e})",
            m.rain.color,
            crate::budget::Number(f64::from(*c))
        ));
    }
    for (i, s) in m.strokes.iter().enumerate() {
        let vals = [
            ("source_position[0]", s.source_position[0]),
            ("source_position[1]", s.source_position[1]),
            ("source_length_px", s.source_length_px),
            ("source_width_px", s.source_width_px),
            ("cell_length_px", s.cell_length_px),
            ("cell_width_px", s.cell_width_px),
            ("peak_alpha", s.peak_alpha),
            ("score", s.score),
        ];
        if let Some((name, v)) = vals.iter().find(|(_, v)| !v.is_finite()) {
            return Err(format!("strokes[{i}].{name}: {v} is not a finite number"));
        }
        // A centre lies in the frame; a frame's size of slack keeps this about damage, not
        // about where an edge stroke's half-maximum centre may land.
        let (fw, fh) = (w as f32, h as f32);
        let [x, y] = s.source_position;
        if !(-fw..=2.0 * fw).contains(&x) || !(-fh..=2.0 * fh).contains(&y) {
            return Err(format!(
                "strokes[{i}].source_position [{}, {}]: not in or near the {w}×{h} source frame",
                crate::budget::Number(f64::from(x)),
                crate::budget::Number(f64::from(y))
            ));
        }
        if !(0.0..=1.0).contains(&s.peak_alpha) {
            return Err(format!(
                "strokes[{i}].peak_alpha {}: α is between 0 and 1",
                crate::budget::Number(f64::from(s.peak_alpha))
            ));
        }
        let extents = [
            ("source_length_px", s.source_length_px),
            ("source_width_px", s.source_width_px),
            ("cell_length_px", s.cell_length_px),
            ("cell_width_px", s.cell_width_px),
        ];
        if let Some((name, v)) = extents
            .iter()
            .find(|(_, v)| !(0.0..=MAX_SOURCE_SIDE as f32 * 2.0).contains(v))
        {
            return Err(format!(
                "strokes[{i}].{name} {}: an extent in pixels, 0 to {}",
                crate::budget::Number(f64::from(*v)),
                MAX_SOURCE_SIDE * 2
            ));
        }
        if s.source_frame as usize >= m.source.frames.len() {
            return Err(format!(
                "strokes[{i}].source_frame: {} but the source has {} frames",
                s.source_frame,
                m.source.frames.len()
            ));
        }
    }
    Ok(m)
}
