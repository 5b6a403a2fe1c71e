//! The robust background (docs/math.md §9): S as the minimiser of the data term's L1 form,
//! a weighted median of the de-rained samples per pixel and channel.

use super::samples::{samples2, samples3};
use super::stats::{pack_vote, weighted_median_packed, weighted_median_sorted};
use crate::bake::sorting::{LANES, Network};
use ndarray::{Array2, Array3};
use rayon::prelude::*;
use std::borrow::Cow;

/// Samples whose α is at least this carry too little of the background to vote for it
/// in [`robust_background`] (their de-rained value divides the noise by 1 − α ≤ 0.1).
pub const ROBUST_ALPHA_MAX: f32 = 0.9;

/// The robust background (docs/math.md §9; `phases.rs`): per pixel and channel, the weighted median over
/// the frames of the de-rained samples `(I_ijk − α_ik C_jk) / (1 − α_ik)` with weights
/// `1 − α_ik`, which minimises `Σ_k |I_ijk − (1 − α_ik) S_ij − α_ik C_jk|` over S_ij (the
/// L1 form of docs/math.md §1's data term; each term is `(1 − α)·|S − de-rained sample|`).
/// Samples with α ≥ [`ROBUST_ALPHA_MAX`] do not vote; a pixel left with no vote keeps
/// `fallback`'s value (the least-squares S, which fills such pixels from neighbours).
pub fn robust_background(
    frames: &[Array3<f32>],
    alpha: &[Array2<f32>],
    colors: &[[f32; 3]],
    fallback: &Array3<f32>,
) -> Array3<f32> {
    let (h, w, _) = fallback.dim();
    let imgs: Vec<Cow<[f32]>> = frames.iter().map(samples3).collect();
    let alphas: Vec<Cow<[f32]>> = alpha.iter().map(samples2).collect();
    let fb = samples3(fallback);
    let mut out = vec![0.0f32; w * h * 3];
    match Network::new(frames.len()) {
        Some(net) => robust_by_network(&net, &imgs, &alphas, colors, &fb, &mut out),
        None => robust_per_pixel(&imgs, &alphas, colors, &fb, &mut out),
    }
    Array3::from_shape_vec((h, w, 3), out).expect("shape")
}

/// [`robust_background`] pixel by pixel, each pixel's votes sorted (or selected) on their
/// own: any frame count.
fn robust_per_pixel(
    imgs: &[Cow<[f32]>],
    alphas: &[Cow<[f32]>],
    colors: &[[f32; 3]],
    fb: &[f32],
    out: &mut [f32],
) {
    out.par_chunks_mut(3 * 256).enumerate().for_each_init(
        || Vec::with_capacity(imgs.len()),
        |votes: &mut Vec<u64>, (c, chunk)| {
            for (o, px) in chunk.chunks_mut(3).enumerate() {
                let i = c * 256 + o;
                for j in 0..3 {
                    // weighted_median's votes, packed for an integer sort (the same
                    // median: stats::weighted_median_packed), their weights summed in
                    // the same order.
                    votes.clear();
                    let mut total = 0.0f64;
                    let mut equal = true;
                    for (k, img) in imgs.iter().enumerate() {
                        let a = alphas[k][i];
                        if a < ROBUST_ALPHA_MAX {
                            let derained = (img[3 * i + j] - a * colors[k][j]) / (1.0 - a);
                            let wt = 1.0 - a;
                            total += wt as f64;
                            equal &= wt == 1.0;
                            votes.push(pack_vote(derained, wt));
                        }
                    }
                    px[j] = weighted_median_packed(votes, total, equal).unwrap_or(fb[3 * i + j]);
                }
            }
        },
    );
}

/// [`robust_background`] for clips of at most 32 frames: eight pixels' votes sorted side
/// by side by a sorting network ([`Network::sort_u64`]), branch-free, in place of a sort
/// per pixel. A frame that does not vote (α ≥ [`ROBUST_ALPHA_MAX`]) gives its lane a vote
/// above every real one, which sorts last and is left out, so each pixel's votes come out
/// as `sort_unstable` orders them, their weights summed in frame order as before: the same
/// medians, bit for bit (tested).
fn robust_by_network(
    net: &Network,
    imgs: &[Cow<[f32]>],
    alphas: &[Cow<[f32]>],
    colors: &[[f32; 3]],
    fb: &[f32],
    out: &mut [f32],
) {
    const PAD: u64 = u64::MAX;
    let k = imgs.len();
    out.par_chunks_mut(3 * 256).enumerate().for_each_init(
        || vec![[PAD; LANES]; k],
        |keys, (c, chunk)| {
            let pixels = chunk.len() / 3;
            for p0 in (0..pixels).step_by(LANES) {
                let lanes = LANES.min(pixels - p0);
                for j in 0..3 {
                    let mut count = [0usize; LANES];
                    let mut total = [0.0f64; LANES];
                    let mut equal = [true; LANES];
                    for (f, row) in keys.iter_mut().enumerate() {
                        for (l, key) in row.iter_mut().enumerate() {
                            *key = PAD;
                            if l >= lanes {
                                continue;
                            }
                            let i = c * 256 + p0 + l;
                            let a = alphas[f][i];
                            if a < ROBUST_ALPHA_MAX {
                                let derained = (imgs[f][3 * i + j] - a * colors[f][j]) / (1.0 - a);
                                let wt = 1.0 - a;
                                total[l] += wt as f64;
                                equal[l] &= wt == 1.0;
                                count[l] += 1;
                                *key = pack_vote(derained, wt);
                            }
                        }
                    }
                    net.sort_u64(keys);
                    let mut col = [0u64; 32];
                    for l in 0..lanes {
                        for (r, row) in keys.iter().take(count[l]).enumerate() {
                            col[r] = row[l];
                        }
                        let i = c * 256 + p0 + l;
                        chunk[3 * (p0 + l) + j] =
                            weighted_median_sorted(&col[..count[l]], total[l], equal[l])
                                .unwrap_or(fb[3 * i + j]);
                    }
                }
            }
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sorting network's robust background gives the per-pixel sorts' bits: frame
    /// counts 4 to 32, sizes that leave partial lanes and chunks, pixels where some, all or
    /// no frames vote, weights all 1 and not, ties in value.
    #[test]
    fn robust_network_matches_per_pixel_sorts() {
        let val = |seed: usize, i: usize| ((i * 7919 + seed * 104_729) % 1000) as f32 / 999.0;
        for (k, w, h) in [
            (4usize, 13usize, 7usize),
            (5, 33, 9),
            (20, 37, 8),
            (31, 17, 5),
            (32, 300, 2),
        ] {
            let n = w * h;
            let imgs: Vec<Vec<f32>> = (0..k)
                .map(|f| {
                    (0..3 * n)
                        .map(|i| (val(f + 1, i) * 8.0).round() / 8.0)
                        .collect()
                })
                .collect();
            let alphas: Vec<Vec<f32>> = (0..k)
                .map(|f| {
                    (0..n)
                        .map(|i| match (i + f) % 7 {
                            _ if i % 13 == 3 => 0.95,
                            0 | 1 => 0.0,
                            2 => 0.95,
                            _ if i % 11 == 0 => 0.93,
                            _ if i % 5 == 0 => 0.0,
                            _ => 0.85 * val(f + 50, i),
                        })
                        .collect()
                })
                .collect();
            let colors: Vec<[f32; 3]> = (0..k)
                .map(|f| [0.8, 0.85 + 0.001 * f as f32, 0.9])
                .collect();
            let fb: Vec<f32> = (0..3 * n).map(|i| -1.0 - i as f32).collect();
            let imgs: Vec<Cow<[f32]>> = imgs.iter().map(|v| Cow::Borrowed(&v[..])).collect();
            let alphas: Vec<Cow<[f32]>> = alphas.iter().map(|v| Cow::Borrowed(&v[..])).collect();
            let mut want = vec![0.0f32; 3 * n];
            robust_per_pixel(&imgs, &alphas, &colors, &fb, &mut want);
            let mut got = vec![0.0f32; 3 * n];
            let net = Network::new(k).expect("k ≤ 32");
            robust_by_network(&net, &imgs, &alphas, &colors, &fb, &mut got);
            for (i, (g, e)) in got.iter().zip(&want).enumerate() {
                assert_eq!(
                    g.to_bits(),
                    e.to_bits(),
                    "k {k}, {w}×{h}, sample {i}: {g} vs {e}"
                );
            }
            // Some pixels had no vote at all and took the fallback.
            assert!(
                want.iter().any(|&v| v < 0.0),
                "k {k}: no pixel without votes"
            );
        }
    }
}
