//! A drop's stroke on screen ([`Quad`], the draw list's element and the GPU's instance),
//! and how a pixel samples it: the bilinear matte, the quad's α at a pixel centre, the
//! pixels it can touch. The stroke pass's CPU twin (`passes/rain/twin.rs`) draws with
//! these, `shaders/rain.wgsl` repeats them, and the projection (`strokes.rs`) sums them to
//! set a narrow stroke's α scale.

use crate::pack::Atlas;

/// A drop's stroke on screen: an oriented rectangle in pixel coordinates, with the cell
/// stretched over it. Shared verbatim by the CPU twin and the GPU's instance buffer.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Quad {
    /// Centre in pixels.
    pub center: [f32; 2],
    /// Unit vector along the streak, pointing the way the drop moves on screen (cell rows
    /// increase along it).
    pub axis: [f32; 2],
    /// Half length along `axis` and half width across it, in pixels.
    pub half: [f32; 2],
    /// Multiplies the matte's α: the stroke's brightness ([`project`]'s opacity rules).
    pub alpha_scale: f32,
    /// Camera depth of the drop (metres), for the plate-depth test and the draw order.
    pub depth: f32,
    /// Unit world direction from the eye through the drop.
    pub dir: [f32; 3],
    /// Atlas cell.
    pub cell: u32,
    /// The offsets across the streak, in pixels from `center` (within ±`half[1]`),
    /// between which the stroke's matte can be non-zero ([`StrokeShape::support`]): the
    /// quad is drawn only there, while the matte keeps its full width `2·half[1]`.
    pub across: [f32; 2],
}

/// Bilinear sample of atlas cell `cell` at cell-pixel coordinates (x, y) measured between
/// texel centres (texel (0,0)'s centre is at (0,0)), clamped to the cell's edge so a
/// stroke never bleeds into its neighbour.
pub fn sample_matte(atlas: &Atlas, cell: u32, x: f32, y: f32) -> f32 {
    let (cw, ch) = (atlas.cell_width as i32, atlas.cell_height as i32);
    let cols = atlas.columns.max(1);
    let ox = ((cell % cols) * atlas.cell_width) as i32;
    let oy = ((cell / cols) * atlas.cell_height) as i32;
    let x = x.clamp(0.0, (cw - 1) as f32);
    let y = y.clamp(0.0, (ch - 1) as f32);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (x0, y0) = (x0 as i32, y0 as i32);
    let (x1, y1) = ((x0 + 1).min(cw - 1), (y0 + 1).min(ch - 1));
    let w = atlas.width() as usize;
    let at =
        |xx: i32, yy: i32| atlas.pixels[(oy + yy) as usize * w + (ox + xx) as usize] as f32 / 255.0;
    let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
    let bot = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
    top * (1.0 - fy) + bot * fy
}

/// Matte α of `q` at the pixel whose centre is `p` (pixel coordinates), or 0 outside the
/// quad. The stroke's cell is stretched over the quad: columns across, rows along `axis`.
///
/// With (a, b) the pixel's offsets along and across the stroke, the cell coordinate
/// between texel centres is `x = (b / half_width + 1)·cw/2 − ½`, computed as
/// `b·k_x + (cw/2 − ½)` with `k_x = (cw/2) / half_width` (and likewise y), the form the
/// shader uses: `k` is per stroke (the vertex stage), the rest per pixel.
pub fn quad_alpha(atlas: &Atlas, q: &Quad, p: [f32; 2]) -> f32 {
    let d = [p[0] - q.center[0], p[1] - q.center[1]];
    let a = d[0] * q.axis[0] + d[1] * q.axis[1];
    let b = d[0] * q.axis[1] - d[1] * q.axis[0];
    // Outside the quad, or outside the columns where the matte can be non-zero (where it
    // would read zero anyway).
    if a.abs() > q.half[0] || b < q.across[0] || b > q.across[1] {
        return 0.0;
    }
    let (cw, ch) = (atlas.cell_width as f32, atlas.cell_height as f32);
    let (kx, ky) = (0.5 * cw / q.half[1], 0.5 * ch / q.half[0]);
    let x = b * kx + (0.5 * cw - 0.5);
    let y = a * ky + (0.5 * ch - 0.5);
    sample_matte(atlas, q.cell, x, y) * q.alpha_scale
}

/// Pixel bounds [x0, x1) × [y0, y1) a quad can touch inside a `width` × `height` image.
pub fn quad_bounds(q: &Quad, width: u32, height: u32) -> (usize, usize, usize, usize) {
    // The drawn rectangle: ±half[0] along the axis, `across` across it.
    let (mid, hw) = (
        0.5 * (q.across[0] + q.across[1]),
        0.5 * (q.across[1] - q.across[0]),
    );
    let c = [q.center[0] + mid * q.axis[1], q.center[1] - mid * q.axis[0]];
    let ex = (q.axis[0] * q.half[0]).abs() + (q.axis[1] * hw).abs();
    let ey = (q.axis[1] * q.half[0]).abs() + (q.axis[0] * hw).abs();
    let clampx = |v: f32| (v.max(0.0) as usize).min(width as usize);
    let clampy = |v: f32| (v.max(0.0) as usize).min(height as usize);
    (
        clampx((c[0] - ex).floor()),
        clampx((c[0] + ex).ceil() + 1.0),
        clampy((c[1] - ey).floor()),
        clampy((c[1] + ey).ceil() + 1.0),
    )
}
