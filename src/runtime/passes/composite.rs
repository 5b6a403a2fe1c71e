//! The composite (always the last pass, on the host): the rain layer over the effected
//! plate.
//!
//! # The compositing model (docs/math.md §16)
//!
//! Strokes are drawn far to near (the order [`crate::runtime::sim::quads`] returns),
//! each with the premultiplied "over" operator. Per stroke, docs/math.md §4 asks for
//!
//! ```text
//! C' = C + c·B,   out = α C' + (1 − α)·out_before      (B = the plate pixel)
//! ```
//!
//! Unrolled over strokes i (far to near) with A = 1 − Π(1 − α_i) this is
//!
//! ```text
//! out = Σ_i α_i (C_i + c B) Π_{j>i} (1 − α_j) + (1 − A) B  =  L + (1 − A + c A)·B,
//! L   = Σ_i α_i C_i Π_{j>i} (1 − α_j)
//! ```
//!
//! because Σ_i α_i Π_{j>i}(1 − α_j) = A. So both twins draw only the rain layer (L, A) —
//! `layer = (α C, α) + (1 − α)·layer` from transparent — and the plate enters once, in
//! [`composite`]. The stroke pass never reads the plate; the rain's own α (A) comes for
//! free; pixels without rain keep the plate bit for bit. (scripts/ref/ref_composite.py applies
//! C' = C + c·B stroke by stroke, as written, and agrees.)

use crate::runtime::pass::{PassId, PassPlan};
use ndarray::{Array2, Array3};

/// The composite's plan entry: no resource (it runs on the host).
pub(crate) fn plan(compensation: f64) -> PassPlan {
    PassPlan {
        id: PassId::Composite,
        detail: format!("out = L + (1 − A + c·A)·B, c = {compensation} (host)"),
        effects: vec![],
        resources: vec![],
    }
}

/// `out = L + (1 − A + c·A)·B` and the rain's α A (module doc; docs/math.md §4, C' = C + c·B).
pub(crate) fn composite(
    layer: &[[f32; 4]],
    plate: &Array3<f32>,
    compensation: f32,
) -> (Array3<f32>, Array2<f32>) {
    let (h, w, _) = plate.dim();
    let mut rgb = plate.clone();
    let mut alpha = Array2::<f32>::zeros((h, w));
    for y in 0..h {
        for x in 0..w {
            let l = layer[y * w + x];
            if l == [0.0; 4] {
                continue;
            }
            let keep = 1.0 - l[3] + compensation * l[3];
            for j in 0..3 {
                rgb[[y, x, j]] = l[j] + keep * plate[[y, x, j]];
            }
            alpha[[y, x]] = l[3];
        }
    }
    (rgb, alpha)
}
