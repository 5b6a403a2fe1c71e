//! The two passes of a separable filter run as one: each thread takes a band of output
//! rows and keeps only the 2r + 1 rows of the first pass that the second one reads, in a
//! ring, so the intermediate image is never written out and stays in cache. Every first-
//! pass row is computed exactly as a whole first pass would compute it, and the second
//! pass reads the same rows in the same order, so the result is bit for bit the two
//! passes' (tested by each caller against its two-pass definition).

use rayon::prelude::*;

/// The first pass's rows that a band's second pass may read: row p lives in slot
/// p mod (2r + 1) while the output row y being made has |p − y| ≤ r.
pub(super) struct Ring {
    rows: Vec<f32>,
    row_len: usize,
    slots: usize,
}

impl Ring {
    /// First-pass row `p` (which must lie within r of the output row being made).
    pub(super) fn row(&self, p: usize) -> &[f32] {
        let s = p % self.slots;
        &self.rows[s * self.row_len..(s + 1) * self.row_len]
    }
}

/// Runs the fused passes over an image of `h` rows of `row_len` samples into `out`.
/// `first(state, p, dst)` writes first-pass row p; `second(state, y, ring, dst)` writes
/// output row y from first-pass rows within `r` of y (the border rule must map every row a
/// window reads into that range, as replicate, reflect-101 and zero do). `init` makes each
/// thread's scratch.
pub(super) fn fused<S>(
    h: usize,
    row_len: usize,
    r: usize,
    out: &mut [f32],
    init: impl Fn() -> S + Sync,
    first: impl Fn(&mut S, usize, &mut [f32]) + Sync,
    second: impl Fn(&mut S, usize, &Ring, &mut [f32]) + Sync,
) {
    if h == 0 || row_len == 0 {
        return;
    }
    // Four bands per thread: balance when other work shares the cores, while each band
    // recomputes only 2r rows.
    let bands = (4 * rayon::current_num_threads()).clamp(1, h);
    let band = h.div_ceil(bands);
    out.par_chunks_mut(band * row_len)
        .enumerate()
        .for_each(|(b, dst)| {
            let mut state = init();
            let slots = 2 * r + 1;
            let mut ring = Ring {
                rows: vec![0.0; slots * row_len],
                row_len,
                slots,
            };
            let y0 = b * band;
            let y1 = y0 + dst.len() / row_len;
            // First-pass rows made so far: lo..next.
            let mut next = y0.saturating_sub(r);
            for y in y0..y1 {
                let want = (y + r + 1).min(h);
                while next < want {
                    let s = next % slots;
                    first(
                        &mut state,
                        next,
                        &mut ring.rows[s * row_len..(s + 1) * row_len],
                    );
                    next += 1;
                }
                let o = (y - y0) * row_len;
                second(&mut state, y, &ring, &mut dst[o..o + row_len]);
            }
        });
}

/// [`fused`] with the output written over the image it reads (`data`, `h` rows of
/// `row_len` samples): `first(state, row, dst)` makes a first-pass row from the image row
/// `row`. A band overwrites only its own rows, each after its last read (output row y is
/// written once the first pass has read rows up to y + r, and never reads below them
/// again); the r rows beyond each end of a band, which the next band overwrites, are copied
/// before any band starts. Same rows in the same order as [`fused`], so the same bits.
pub(super) fn fused_in_place<S>(
    h: usize,
    row_len: usize,
    r: usize,
    data: &mut [f32],
    init: impl Fn() -> S + Sync,
    first: impl Fn(&mut S, &[f32], &mut [f32]) + Sync,
    second: impl Fn(&mut S, usize, &Ring, &mut [f32]) + Sync,
) {
    if h == 0 || row_len == 0 {
        return;
    }
    let bands = (4 * rayon::current_num_threads()).clamp(1, h);
    let band = h.div_ceil(bands);
    // Per band: the first row above it that it reads, those rows, and the rows below it.
    let halos: Vec<(usize, Vec<f32>, Vec<f32>)> = (0..h.div_ceil(band))
        .map(|b| {
            let y0 = b * band;
            let y1 = (y0 + band).min(h);
            let t0 = y0.saturating_sub(r);
            let b1 = (y1 + r).min(h);
            (
                t0,
                data[t0 * row_len..y0 * row_len].to_vec(),
                data[y1 * row_len..b1 * row_len].to_vec(),
            )
        })
        .collect();
    data.par_chunks_mut(band * row_len)
        .zip(halos.par_iter())
        .enumerate()
        .for_each(|(b, (mine, (t0, top, bottom)))| {
            let mut state = init();
            let slots = 2 * r + 1;
            let mut ring = Ring {
                rows: vec![0.0; slots * row_len],
                row_len,
                slots,
            };
            let y0 = b * band;
            let y1 = y0 + mine.len() / row_len;
            let mut next = y0.saturating_sub(r);
            for y in y0..y1 {
                let want = (y + r + 1).min(h);
                while next < want {
                    let s = next % slots;
                    let src = if next < y0 {
                        &top[(next - t0) * row_len..][..row_len]
                    } else if next >= y1 {
                        &bottom[(next - y1) * row_len..][..row_len]
                    } else {
                        &mine[(next - y0) * row_len..][..row_len]
                    };
                    first(
                        &mut state,
                        src,
                        &mut ring.rows[s * row_len..(s + 1) * row_len],
                    );
                    next += 1;
                }
                let o = (y - y0) * row_len;
                second(&mut state, y, &ring, &mut mine[o..o + row_len]);
            }
        });
}
