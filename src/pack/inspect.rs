//! `rainbake inspect`: what a pack holds, for people (Display) and pipelines (JSON).

use super::{Memory, Pack};
use serde::Serialize;
use std::fmt;

#[derive(Serialize, Debug)]
pub struct Summary {
    pub format_version: u32,
    pub rainbake_version: String,
    pub source_digest: String,
    pub source_frames: usize,
    pub source_size: [u32; 2],
    pub strokes: usize,
    pub atlas_size: [u32; 2],
    pub cell_size: [u32; 2],
    /// Stroke length and width as found in the footage (source pixels).
    pub source_length_px: MinMax,
    pub source_width_px: MinMax,
    /// Stroke length and width in their atlas cells (cell pixels), as the renderer
    /// measures atlas.png (`Atlas::cell_extent`): what is stretched onto each streak.
    pub cell_length_px: MinMax,
    pub cell_width_px: MinMax,
    pub direction_deg: f64,
    pub direction_confidence: f64,
    pub rain_color: [f32; 3],
    pub sh_bands: u32,
    pub sh_coefficients: u32,
    pub table_resolution: u32,
    pub table_directions: u64,
    pub orders: u32,
    pub ior: [f64; 3],
    pub power_kept: [f64; 3],
    pub memory: Memory,
}

#[derive(Serialize, Debug, Clone, Copy)]
pub struct MinMax {
    pub min: f32,
    pub median: f32,
    pub max: f32,
}

fn min_max(values: impl Iterator<Item = f32>) -> MinMax {
    let mut v: Vec<f32> = values.filter(|v| v.is_finite()).collect();
    if v.is_empty() {
        return MinMax {
            min: 0.0,
            median: 0.0,
            max: 0.0,
        };
    }
    v.sort_by(f32::total_cmp);
    MinMax {
        min: v[0],
        median: v[v.len() / 2],
        max: v[v.len() - 1],
    }
}

pub(crate) fn summary(pack: &Pack) -> Summary {
    let m = &pack.manifest;
    let o = &pack.light.optics;
    let cells: Vec<_> = m
        .strokes
        .iter()
        .filter_map(|s| pack.atlas.cell_index(s.cell))
        .map(|c| pack.atlas.cell_extent(c as usize))
        .collect();
    Summary {
        format_version: m.format_version,
        rainbake_version: m.rainbake_version.clone(),
        source_digest: m.source.digest.clone(),
        source_frames: m.source.frames.len(),
        source_size: [m.source.width, m.source.height],
        strokes: m.strokes.len(),
        atlas_size: [pack.atlas.width(), pack.atlas.height()],
        cell_size: [pack.atlas.cell_width, pack.atlas.cell_height],
        source_length_px: min_max(m.strokes.iter().map(|s| s.source_length_px)),
        source_width_px: min_max(m.strokes.iter().map(|s| s.source_width_px)),
        cell_length_px: min_max(cells.iter().map(|c| c.length_px)),
        cell_width_px: min_max(cells.iter().map(|c| c.width_px)),
        direction_deg: m.rain.direction_deg,
        direction_confidence: m.rain.direction_confidence,
        rain_color: m.rain.color,
        sh_bands: o.bands,
        sh_coefficients: o.bands * o.bands,
        table_resolution: o.table_resolution,
        table_directions: 6 * (o.table_resolution as u64).pow(2),
        orders: o.orders,
        ior: o.ior,
        power_kept: pack.light.power_kept,
        memory: pack.memory(),
    }
}

fn bytes(n: u64) -> String {
    if n >= 1 << 20 {
        format!("{:.2} MiB", n as f64 / (1u64 << 20) as f64)
    } else if n >= 1 << 10 {
        format!("{:.1} KiB", n as f64 / 1024.0)
    } else {
        format!("{n} B")
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "rainbake pack (format {}, written by rainbake {})",
            self.format_version, self.rainbake_version
        )?;
        writeln!(
            f,
            "  source      {} frames, {}×{}, digest {}",
            self.source_frames,
            self.source_size[0],
            self.source_size[1],
            &self.source_digest[..self.source_digest.len().min(16)]
        )?;
        writeln!(
            f,
            "  strokes     {} in a {}×{} atlas of {}×{} cells",
            self.strokes,
            self.atlas_size[0],
            self.atlas_size[1],
            self.cell_size[0],
            self.cell_size[1],
        )?;
        // Both unit systems, by the same half-maximum definition: the footage's pixels,
        // and the cell's (what the renderer stretches onto each streak).
        let range = |m: &MinMax| format!("{:.1}–{:.1} (median {:.1})", m.min, m.max, m.median);
        writeln!(
            f,
            "  in footage  length {} source px, width {} source px",
            range(&self.source_length_px),
            range(&self.source_width_px)
        )?;
        writeln!(
            f,
            "  in cells    length {} cell px, width {} cell px",
            range(&self.cell_length_px),
            range(&self.cell_width_px)
        )?;
        writeln!(
            f,
            "  direction   {:+.2}° from vertical (clockwise on screen), confidence {:.2}",
            self.direction_deg, self.direction_confidence
        )?;
        writeln!(
            f,
            "  rain colour ({:.3}, {:.3}, {:.3}) linear RGB",
            self.rain_color[0], self.rain_color[1], self.rain_color[2]
        )?;
        writeln!(
            f,
            "  light       {} SH bands ({} coefficients), {} orders, ior {:?}, power kept {:.4}",
            self.sh_bands, self.sh_coefficients, self.orders, self.ior, self.power_kept[1]
        )?;
        writeln!(
            f,
            "  table       {}² per face, {} view directions",
            self.table_resolution, self.table_directions
        )?;
        let m = &self.memory;
        writeln!(
            f,
            "  memory      strokes {} (atlas {}), transfer table {}, environment SH {}, zonal {}",
            bytes(m.stroke_bytes),
            bytes(m.atlas_bytes),
            bytes(m.table_bytes),
            bytes(m.env_sh_bytes),
            bytes(m.zonal_bytes)
        )
    }
}
