//! From drops to the draw list (docs/math.md §7, §14, §15): each particle projected to its
//! stroke quad (length, width, α by the opacity rule, depth of field's circle of
//! confusion), culled, and sorted far to near.

use super::camera::{Camera, Opacity};
use super::drops::{Particle, Rain, particle};
use super::quad::{Quad, quad_alpha};
use crate::pack::Pack;

/// What the particle system needs from one of the pack's strokes: its atlas cell, and the
/// stroke's extent there in cell pixels as [`crate::pack::Atlas::cell_extent`] measures
/// it (the half-maximum definition the manifest uses; docs/math.md §7: the matte is stretched
/// onto the streak).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StrokeShape {
    /// The atlas cell the stroke is drawn from (its manifest `cell` rectangle).
    pub cell: u32,
    /// Half-maximum length along the stroke and width across it, in cell pixels.
    pub length_px: f32,
    pub width_px: f32,
    /// The matte's integral over its half-maximum rectangle, Σα / (length × width): the
    /// stroke's ∫α on screen is `fill` × its drawn length × width (photometry, [`project`]).
    pub fill: f32,
    /// The matte's largest α (α × scale stays ≤ 1).
    pub peak: f32,
    /// Cell columns `[lo, hi]` (cell pixels, 0 ≤ lo < hi ≤ cell width) outside which the
    /// stroke's bilinear matte (`sim::sample_matte`) is exactly zero: a stroke is a few
    /// pixels wide in a wider cell, and its quad is cropped to these columns, so no
    /// fragment is spent where the matte cannot be non-zero ([`matte_support`]).
    pub support: [f32; 2],
}

impl StrokeShape {
    /// The shape of the stroke in atlas cell `cell`, measured there.
    pub fn of_cell(atlas: &crate::pack::Atlas, cell: u32) -> StrokeShape {
        let (cw, ch) = (atlas.cell_width as f32, atlas.cell_height as f32);
        let e = atlas.cell_extent(cell as usize);
        // An empty or degenerate cell (a hand-painted atlas) still gives finite numbers;
        // it draws nothing, as its matte is zero.
        let length_px = e.length_px.clamp(1.0, ch);
        let width_px = e.width_px.clamp(0.5, cw);
        StrokeShape {
            cell,
            length_px,
            width_px,
            fill: e.integral / (length_px * width_px),
            peak: e.peak,
            support: matte_support(atlas, cell),
        }
    }
}

/// Stroke shapes from a pack: stroke i is drawn from the cell its manifest entry names
/// (the loader checked it is one of the atlas's cells), measured in atlas.png itself, so
/// a repainted cell is stretched by its new extent.
pub fn stroke_shapes(pack: &Pack) -> Vec<StrokeShape> {
    pack.manifest
        .strokes
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let cell = pack.atlas.cell_index(s.cell).unwrap_or(i as u32);
            StrokeShape::of_cell(&pack.atlas, cell)
        })
        .collect()
}

/// The columns `[lo, hi]` of atlas cell `cell` (cell pixels) outside which its bilinear
/// matte is exactly zero. With c0 and c1 the first and last columns holding a non-zero
/// texel, sampling at cell column `col` reads texels ⌊col − ½⌋ and ⌊col − ½⌋ + 1, so it
/// can be non-zero only for col ∈ (c0 − ½, c1 + 3/2); clamped to the cell. An empty cell
/// (or one beyond the atlas) keeps the whole width.
pub fn matte_support(atlas: &crate::pack::Atlas, cell: u32) -> [f32; 2] {
    let (cw, ch) = (atlas.cell_width as usize, atlas.cell_height as usize);
    let full = [0.0, cw as f32];
    let cols = atlas.columns.max(1);
    let (ox, oy) = ((cell % cols) as usize * cw, (cell / cols) as usize * ch);
    let w = atlas.width() as usize;
    if cw == 0 || ox + cw > w || (oy + ch) * w > atlas.pixels.len() {
        return full;
    }
    let lit = |x: usize| (0..ch).any(|y| atlas.pixels[(oy + y) * w + ox + x] != 0);
    match ((0..cw).find(|&x| lit(x)), (0..cw).rev().find(|&x| lit(x))) {
        (Some(c0), Some(c1)) => [(c0 as f32 - 0.5).max(0.0), (c1 as f32 + 1.5).min(cw as f32)],
        _ => full,
    }
}

/// The narrowest stroke drawn, in pixels. A narrower matte profile sampled at pixel
/// centres aliases: its sum over a row swings with the sub-pixel position of the stroke
/// (by ±6 % for a Gaussian of 1 px half-maximum width, under ±0.1 % at 1.5 px), so a
/// sub-pixel drop is drawn 1.5 px wide with its α lowered to keep its coverage.
pub const MIN_WIDTH_PX: f64 = 1.5;

/// Projects a particle to its stroke quad, or `None` when it is culled: an end behind the
/// camera or at/before the near plane (no giant quads), beyond the far plane, non-finite,
/// or entirely off screen.
///
/// Geometry (docs/math.md §7, §14): the streak's length is the screen distance the drop travels
/// during the exposure plus its projected diameter d = √(fx·fy)·D/z (at least one pixel;
/// a sphere moving a distance L paints a streak L + d long), its width d (at least
/// [`MIN_WIDTH_PX`]); with a lens (depth of field) both grow by the circle of confusion b
/// ([`Lens::coc_px`]). The stroke's half-maximum length and width in its cell
/// ([`StrokeShape`]) are stretched to these, so the drawn stroke's half-maximum extent is
/// the drop's.
///
/// Opacity (`lighting.opacity`, docs/math.md §14): the matte gives the shape, and
/// * `Physical` (the default) sets its brightness: the stroke's ∫α dA over the image is the
///   drop's projected area π d²/4 (Garg & Nayar 2007: a drop covers each pixel it
///   crosses for the time it takes to cross it, so its time-integrated coverage is its
///   cross-section whatever the exposure; a fast shutter gives a short opaque dash, a slow
///   one a long faint streak). The α scale is that area over the matte's integral on the
///   quad, `fill` × length × width;
/// * `Matte` keeps the paper's rule: the matte's own α, scaled by d below one pixel.
///
/// Either way α is multiplied by `opacity_gain`, and the scale is clamped so that the
/// matte's peak stays at α ≤ 1: a stroke that would need more (a matte much fainter than
/// its half-maximum box, a large gain) is drawn opaque and falls short of its area. Depth
/// of field spreads the same ∫α over the larger stroke.
pub fn project(
    p: &Particle,
    camera: &Camera,
    shape: StrokeShape,
    cell: (u32, u32),
) -> Option<Quad> {
    project_with(p, camera, shape, cell, None)
}

/// Strokes narrower than this (pixels) get their α scale from the pixels they actually
/// cover ([`project_onto`]).
pub const EXACT_COVERAGE_WIDTH_PX: f64 = 4.0;

/// [`project`], sampling `atlas` for the narrow strokes (drawn under
/// [`EXACT_COVERAGE_WIDTH_PX`] wide, most drops of most scenes): a matte a few texels wide,
/// stretched onto one or two pixels, is interpolated bilinearly between texels less than
/// a pixel apart, a profile with kinks that pixel centres sample unevenly; its sum over a
/// stroke then swings with the stroke's sub-pixel position (by ±6 % for a vertical 1.5 px
/// wide stroke of a Gaussian matte) around the matte's integral. So for those strokes the
/// α scale is set from that sum, to the ∫α the opacity rule means (the drop's area, or
/// the matte's coverage `fill` × length × width × scale) — the twins' own arithmetic (`sim::quad_alpha` at pixel
/// centres, what the GPU draws too), over the pixels the quad covers: about as many
/// samples per frame as the CPU twin's drawing of those strokes. Wider strokes keep the
/// integral (their sampling error is about 1 %). The draw list ([`quads`]) is made with
/// it.
pub fn project_onto(
    p: &Particle,
    camera: &Camera,
    shape: StrokeShape,
    atlas: &crate::pack::Atlas,
) -> Option<Quad> {
    project_with(
        p,
        camera,
        shape,
        (atlas.cell_width, atlas.cell_height),
        Some(atlas),
    )
}

/// Σ of the quad's matte α over the pixel centres inside its drawn rectangle (not clipped
/// to any image), row by row over the pixels each row can hold.
fn sampled_alpha(q: &Quad, atlas: &crate::pack::Atlas) -> f64 {
    let (ax, ay) = (q.axis[0] as f64, q.axis[1] as f64);
    let (cx, cy) = (q.center[0] as f64, q.center[1] as f64);
    let hl = q.half[0] as f64;
    let (b0, b1) = (q.across[0] as f64, q.across[1] as f64);
    let ext = (ax * hl).abs().max((ay * hl).abs()) + b0.abs().max(b1.abs()) + 1.0;
    let (y0, y1) = ((cy - ext).floor() as i64, (cy + ext).ceil() as i64);
    let mut sum = 0.0;
    for y in y0..=y1 {
        let dy = y as f64 + 0.5 - cy;
        // a = dx·ax + dy·ay ∈ [−hl, hl] and b = dx·ay − dy·ax ∈ [b0, b1], as intervals of dx.
        let mut lo = f64::NEG_INFINITY;
        let mut hi = f64::INFINITY;
        let mut cut = |k: f64, c: f64, min: f64, max: f64| {
            if k.abs() < 1e-12 {
                if c < min - 1e-6 || c > max + 1e-6 {
                    lo = f64::INFINITY;
                }
            } else {
                let (u, v) = ((min - c) / k, (max - c) / k);
                lo = lo.max(u.min(v));
                hi = hi.min(u.max(v));
            }
        };
        cut(ax, dy * ay, -hl, hl);
        cut(ay, -dy * ax, b0, b1);
        if lo > hi {
            continue;
        }
        // Pixel centres x + ½ in [cx + lo, cx + hi], one pixel of slack each side (the
        // exact test is quad_alpha's own).
        let (x0, x1) = (
            (cx + lo - 0.5).floor() as i64 - 1,
            (cx + hi - 0.5).ceil() as i64 + 1,
        );
        for x in x0..=x1 {
            let pc = [x as f32 + 0.5, y as f32 + 0.5];
            sum += quad_alpha(atlas, q, pc) as f64;
        }
    }
    sum
}

fn project_with(
    p: &Particle,
    camera: &Camera,
    shape: StrokeShape,
    cell: (u32, u32),
    atlas: Option<&crate::pack::Atlas>,
) -> Option<Quad> {
    let (z0, z1) = (-p.start[2], -p.end[2]);
    let ok = |z: f64| z.is_finite() && z > camera.near && z <= camera.far;
    if !(ok(z0) && ok(z1)) {
        return None;
    }
    let s0 = camera.project(p.start);
    let s1 = camera.project(p.end);
    let zm = 0.5 * (z0 + z1);
    let k = &camera.intrinsics;
    let diameter_px = (k.fx * k.fy).sqrt() * p.diameter_m / zm;
    let (dx, dy) = (s1[0] - s0[0], s1[1] - s0[1]);
    let travel = (dx * dx + dy * dy).sqrt();
    let axis = if travel > 1e-9 {
        [dx / travel, dy / travel]
    } else {
        [0.0, 1.0]
    };
    let coc = camera.lens.map_or(0.0, |l| l.coc_px(zm));
    let (streak, w_eff, scale) = match camera.opacity {
        Opacity::Physical => {
            let streak = travel + (diameter_px + coc).max(1.0);
            let w_eff = (diameter_px + coc).max(MIN_WIDTH_PX);
            let area = 0.25 * std::f64::consts::PI * diameter_px * diameter_px;
            let matte = shape.fill as f64 * streak * w_eff;
            (streak, w_eff, if matte > 0.0 { area / matte } else { 0.0 })
        }
        Opacity::Matte => {
            // The paper's stroke: one pixel wide at least, α scaled by the width below it;
            // a lens spreads its ∫α over the larger stroke.
            let (l0, w0) = (travel + diameter_px.max(1.0), diameter_px.max(1.0));
            let streak = travel + (diameter_px + coc).max(1.0);
            let w_eff = (diameter_px + coc).max(1.0);
            (
                streak,
                w_eff,
                diameter_px.min(1.0) * (l0 * w0) / (streak * w_eff),
            )
        }
    };
    let max_scale = 1.0 / (shape.peak as f64).max(1e-6);
    let mut alpha_scale = (scale * camera.opacity_gain).min(max_scale);
    let half_len = 0.5 * cell.1 as f64 * streak / shape.length_px as f64;
    let half_wid = 0.5 * cell.0 as f64 * w_eff / shape.width_px as f64;
    let center = [0.5 * (s0[0] + s1[0]), 0.5 * (s0[1] + s1[1])];
    // Cell column → offset across the streak: the cell's width spans ±half_wid.
    let across = |col: f32| ((2.0 * col as f64 / cell.0 as f64 - 1.0) * half_wid) as f32;
    let vals = [center[0], center[1], half_len, half_wid, alpha_scale];
    if vals.iter().any(|v| !v.is_finite()) || alpha_scale <= 0.0 {
        return None;
    }
    // Off screen: the quad's bounding box misses the image.
    let ex = (axis[0] * half_len).abs() + (axis[1] * half_wid).abs();
    let ey = (axis[1] * half_len).abs() + (axis[0] * half_wid).abs();
    if center[0] + ex < 0.0
        || center[0] - ex > camera.width as f64
        || center[1] + ey < 0.0
        || center[1] - ey > camera.height as f64
    {
        return None;
    }
    let mut q = Quad {
        center: [center[0] as f32, center[1] as f32],
        axis: [axis[0] as f32, axis[1] as f32],
        half: [half_len as f32, half_wid as f32],
        alpha_scale: 1.0,
        depth: zm as f32,
        dir: [
            p.view_dir[0] as f32,
            p.view_dir[1] as f32,
            p.view_dir[2] as f32,
        ],
        cell: shape.cell,
        across: [across(shape.support[0]), across(shape.support[1])],
    };
    if let Some(atlas) = atlas
        && w_eff < EXACT_COVERAGE_WIDTH_PX
    {
        // The ∫α the rule means (the drop's area, or the matte's own coverage), met by
        // the pixels actually sampled.
        let coverage = scale * camera.opacity_gain * shape.fill as f64 * streak * w_eff;
        let sum = sampled_alpha(&q, atlas);
        if sum > 0.0 {
            alpha_scale = (coverage / sum).min(max_scale);
        }
    }
    q.alpha_scale = alpha_scale as f32;
    Some(q)
}

/// id), the compositing order both the CPU twin and the GPU use. Returns the quads and the
/// id of the particle each came from.
pub fn quads(
    rain: &Rain,
    camera: &Camera,
    shapes: &[StrokeShape],
    atlas: &crate::pack::Atlas,
    frame: u64,
) -> (Vec<Quad>, Vec<u64>) {
    use rayon::prelude::*;
    if rain.mattes == 0 || shapes.is_empty() {
        return (Vec::new(), Vec::new());
    }
    let mut list: Vec<(Quad, u64)> = (0..rain.count)
        .into_par_iter()
        .filter_map(|id| {
            let p = particle(rain, camera, id, frame);
            let shape = shapes[(p.matte as usize).min(shapes.len() - 1)];
            project_onto(&p, camera, shape, atlas).map(|q| (q, id))
        })
        .collect();
    list.sort_by(|a, b| b.0.depth.total_cmp(&a.0.depth).then(a.1.cmp(&b.1)));
    list.into_iter().unzip()
}
