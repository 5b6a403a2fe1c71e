//! The rain pass's CPU twin: the executable specification of `shaders/rain.wgsl`'s stroke
//! stage (and the fallback renderer, `--device cpu`). Strokes are drawn far to near into
//! the premultiplied rain layer (L, A), `layer = (α C, α) + (1 − α)·layer` from
//! transparent, with the same arithmetic as the fragment stage and the blend state
//! (`sim::quad` holds the shared sampling; `passes/composite.rs` why only the layer is
//! drawn). Tests compare the two pixel by pixel.

use crate::pack::Atlas;
use crate::runtime::sim::{Quad, quad_alpha, quad_bounds};
use ndarray::Array2;
use rayon::prelude::*;

/// Draws the quads in order over the premultiplied RGBA rain layer (L, A) (row-major,
/// `width` pixels a row), as the fragment stage and the blend state do on the GPU: the
/// quads are laid over what is there, as a second draw into the same render target
/// (splatters, then rain). `colors[i]` is quad i's C; `depth` holds the plate's camera
/// depth per pixel (metres; `f32::MAX` where there is no surface), and a fragment whose
/// drop is deeper is discarded (docs/math.md §6).
pub(crate) fn rasterize_into(
    layer: &mut [[f32; 4]],
    quads: &[Quad],
    colors: &[[f32; 3]],
    atlas: &Atlas,
    width: usize,
    depth: Option<&Array2<f32>>,
) {
    let w = width;
    if w == 0 || layer.is_empty() {
        return;
    }
    let h = layer.len() / w;
    const BAND: usize = 8;
    let bounds: Vec<_> = quads
        .iter()
        .map(|q| quad_bounds(q, w as u32, h as u32))
        .collect();
    layer
        .par_chunks_mut(w * BAND)
        .enumerate()
        .for_each(|(band, rows)| {
            let r0 = band * BAND;
            let r1 = r0 + rows.len() / w;
            for (i, q) in quads.iter().enumerate() {
                let (x0, x1, y0, y1) = bounds[i];
                if y1 <= r0 || y0 >= r1 || x0 >= x1 {
                    continue;
                }
                let c = colors[i];
                for y in y0.max(r0)..y1.min(r1) {
                    for x in x0..x1 {
                        if let Some(dm) = depth
                            && q.depth > dm[[y, x]]
                        {
                            continue;
                        }
                        let alpha = quad_alpha(atlas, q, [x as f32 + 0.5, y as f32 + 0.5]);
                        if alpha <= 0.0 {
                            continue;
                        }
                        let dst = &mut rows[(y - r0) * w + x];
                        let keep = 1.0 - alpha;
                        for j in 0..3 {
                            dst[j] = alpha * c[j] + keep * dst[j];
                        }
                        dst[3] = alpha + keep * dst[3];
                    }
                }
            }
        });
}
