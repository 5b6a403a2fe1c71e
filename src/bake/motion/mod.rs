//! Moving objects are not rain (docs/math.md §19): which pixels of which frames a moving
//! object (a car, a person, a flashing light) covers, so that the static-background solve
//! does not take them for rain.
//!
//! Rain and moving objects both differ from the temporal median, but in shape and in time:
//! a streak is thin across its length and gone the next frame (one frame per drop), while
//! an object is a blob, wide in every direction, that covers much the same place in the
//! frames around. So a pixel of frame k is *moving* when:
//!
//! 1. it differs from the median S⁰ by more than τ in some channel ([`MotionScale`]: τ is
//!    5 σ of the clip's noise, so noise alone does not pass);
//! 2. it survives a binary opening by an L × L square (L from the clip's granulometry: the
//!    smallest square past which the number of changed pieces stops falling, and at least
//!    [`WIDTH_MARGIN`] times the rain's width measured across D ([`width`]), so every rain
//!    streak, whatever its width, is gone from it);
//! 3. its opened component is covered, on at least [`MIN_OVERLAP`] of its area, by the
//!    opened changes of one of the frames within [`PERSIST_FRAMES`] of k (grown by L/2 for
//!    the object's motion): a chance cluster of dense rain does not persist;
//! 4. and fewer than [`RAIN_LIKE`] of its pixels are explained as rain by §1's model over
//!    S⁰ with the rain colour C⁰: a sheet of overlapping streaks is;
//!
//! and the mask is the kept components grown by a margin of L/2 + 1 px for the object's
//! soft or blurred edges. What the solve does with the mask is in `solve/mod.rs`.

use crate::imageops::label::label_components;
use crate::imageops::morphology::{dilate, erode};

mod fill;
pub(crate) mod width;
pub(crate) use fill::{fill_static, static_frames};
use ndarray::{Array2, Array3, Zip};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// τ is this many noise σ ([`scale`] reads σ from the clip).
pub(crate) const THRESHOLD_SIGMAS: f32 = 5.0;
/// τ is at least this (linear light): about three 8-bit code values at mid-grey, the
/// flicker that compression leaves in still footage.
pub(crate) const MIN_THRESHOLD: f32 = 0.01;
/// The opening sizes the granulometry tries, px (odd).
pub(crate) const SIZES: [usize; 7] = [5, 7, 9, 11, 13, 15, 17];
/// The changed area is "flat" past size s when opening by s + 2 keeps this share of it.
pub(crate) const FLAT: f64 = 0.8;
/// A component most of whose pixels (this share) §1's model explains as rain over S⁰ is
/// rain, not an object ([`detect`]).
pub(crate) const RAIN_LIKE: f64 = 0.9;
/// ... allowing α down to −this (heavy rain biases S⁰ up along the rain colour's line).
pub(crate) const RAIN_BELOW: f32 = 0.25;
/// Under a moving object, a pixel neither background candidate explains to within this
/// many τ is not rain ([`local_background`]).
pub(crate) const UNEXPLAINED: f32 = 3.0;
/// L exceeds the rain's width across D ([`width`]) by this factor at least.
pub(crate) const WIDTH_MARGIN: f32 = 1.25;
/// At most this many frames (evenly spread) measure the granulometry.
pub(crate) const GRANULOMETRY_FRAMES: usize = 6;
/// A component persists when the opened changes of one of the frames this near it ...
pub(crate) const PERSIST_FRAMES: usize = 2;
/// ... cover at least this share of its area.
pub(crate) const MIN_OVERLAP: f64 = 0.5;

/// The clip-wide scale of the detector: τ (on the frames it worked on, see [`find`]) and the
/// opening's side L in the footage's pixels. A tile of a large frame takes them from the
/// solve it follows (docs/math.md §17).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotionScale {
    pub threshold: f32,
    pub size_px: usize,
    /// The granulometry never went flat: the rain is so dense that its sheets survive every
    /// opening, and objects cannot be told from it. Nothing is then marked.
    #[serde(default)]
    pub too_dense: bool,
}

/// Frames with both sides at least this are searched at half size ([`find`]).
pub(crate) const HALVE_MIN: usize = 96;

/// The moving pixels of every frame (docs/math.md §19), at `fixed` scale or at the clip's
/// own ([`scale`]). Frames of [`HALVE_MIN`] px or more on both sides are searched as 2 × 2
/// means, a quarter of the work: objects stay wide, streaks stay thin, and the noise σ
/// halves with τ. The masks are then brought back to full size, each half-size pixel
/// marking its four.
pub(crate) fn find(
    frames: &[Array3<f32>],
    median: &Array3<f32>,
    color: [f32; 3],
    fixed: Option<MotionScale>,
) -> Motion {
    let (h, w, _) = median.dim();
    if h < HALVE_MIN || w < HALVE_MIN {
        let s = fixed.unwrap_or_else(|| scale(frames, median));
        return detect(frames, median, color, s);
    }
    let small: Vec<Array3<f32>> = frames.par_iter().map(halve).collect();
    let small_median = halve(median);
    let s = match fixed {
        Some(s) => MotionScale {
            size_px: (s.size_px / 2).max(1),
            ..s
        },
        None => scale(&small, &small_median),
    };
    let found = detect(&small, &small_median, color, s);
    let masks = found
        .masks
        .par_iter()
        .map(|m| Array2::from_shape_fn((h, w), |(y, x)| m[[y / 2, x / 2]]))
        .collect();
    Motion {
        masks,
        scale: MotionScale {
            size_px: 2 * s.size_px,
            ..s
        },
    }
}

/// 2 × 2 means (the last row or column alone where a side is odd).
fn halve(img: &Array3<f32>) -> Array3<f32> {
    let (h, w, c) = img.dim();
    let (hs, ws) = (h.div_ceil(2), w.div_ceil(2));
    let img = img.as_standard_layout();
    let src = img.as_slice().expect("standard layout");
    let mut out = Array3::zeros((hs, ws, c));
    // Row pairs of the source into rows of the result: 0.25 · (I(2y, 2x) + I(2y, x₁) +
    // I(y₁, 2x) + I(y₁, x₁)), x₁ and y₁ the next column and row or the last one.
    for (y, dst) in out
        .as_slice_mut()
        .expect("standard layout")
        .chunks_exact_mut(ws * c)
        .enumerate()
    {
        let (y0, y1) = (2 * y, (2 * y + 1).min(h - 1));
        let r0 = &src[y0 * w * c..(y0 + 1) * w * c];
        let r1 = &src[y1 * w * c..(y1 + 1) * w * c];
        for (x, px) in dst.chunks_exact_mut(c).enumerate() {
            let (x0, x1) = (2 * x * c, (2 * x + 1).min(w - 1) * c);
            for (ch, v) in px.iter_mut().enumerate() {
                *v = 0.25 * (r0[x0 + ch] + r0[x1 + ch] + r1[x0 + ch] + r1[x1 + ch]);
            }
        }
    }
    out
}

/// The moving pixels of every frame.
#[derive(Clone, Debug)]
pub struct Motion {
    /// Per frame, (height, width): true where a moving object is.
    pub masks: Vec<Array2<bool>>,
    pub scale: MotionScale,
}

impl Motion {
    /// Whether any pixel of any frame moves.
    pub fn any(&self) -> bool {
        self.masks.iter().any(|m| m.iter().any(|&v| v))
    }

    /// The share of pixel-frames that move.
    pub fn share(&self) -> f64 {
        let n: usize = self.masks.iter().map(|m| m.len()).sum();
        let moving: usize = self
            .masks
            .iter()
            .map(|m| m.iter().filter(|&&v| v).count())
            .sum();
        moving as f64 / n.max(1) as f64
    }

    /// The share of each frame's pixels that move.
    pub fn frame_shares(&self) -> Vec<f64> {
        self.masks
            .iter()
            .map(|m| m.iter().filter(|&&v| v).count() as f64 / m.len().max(1) as f64)
            .collect()
    }
}

/// What the report says of the moving pixels.
#[derive(Clone, Debug, Serialize)]
pub struct MotionReport {
    /// The share of all pixel-frames that move, and of each frame's pixels.
    pub share: f64,
    pub frame_shares: Vec<f64>,
    /// τ (in the values the solver worked on) and the opening's side L, px.
    pub threshold: f32,
    pub size_px: usize,
    /// The rain was too dense to tell objects from it, and nothing was marked.
    pub too_dense: bool,
}

impl Motion {
    pub fn report(&self) -> MotionReport {
        MotionReport {
            share: self.share(),
            frame_shares: self.frame_shares(),
            threshold: self.scale.threshold,
            size_px: self.scale.size_px,
            too_dense: self.scale.too_dense,
        }
    }

    /// α with every pixel within L px of a moving object set to 0: what the strokes are cut
    /// from, so no stroke comes from a moving object or its edges.
    pub fn clear_of(&self, alpha: &[Array2<f32>]) -> Vec<Array2<f32>> {
        alpha
            .par_iter()
            .enumerate()
            .map(|(k, a)| {
                let mut out = a.clone();
                clear(&mut out, &self.masks[k], self.scale.size_px);
                out
            })
            .collect()
    }
}

/// Sets α to 0 within `radius` px of `mask`'s moving pixels (what the strokes are cut from).
pub(crate) fn clear(alpha: &mut Array2<f32>, mask: &Array2<bool>, radius: usize) {
    if !mask.iter().any(|&v| v) {
        return;
    }
    let near = dilate(&to_f32(mask), radius, radius);
    Zip::from(alpha).and(&near).for_each(|o, &n| {
        if n > 0.5 {
            *o = 0.0;
        }
    });
}

/// d = max over channels of |I − S⁰|, per pixel.
fn difference(frame: &Array3<f32>, median: &Array3<f32>) -> Array2<f32> {
    let (h, w, _) = frame.dim();
    let mut d = Array2::<f32>::zeros((h, w));
    Zip::indexed(&mut d).for_each(|(y, x), v| {
        let mut m = 0.0f32;
        for c in 0..3 {
            m = m.max((frame[[y, x, c]] - median[[y, x, c]]).abs());
        }
        *v = m;
    });
    d
}

fn to_f32(mask: &Array2<bool>) -> Array2<f32> {
    mask.mapv(|v| if v { 1.0 } else { 0.0 })
}

/// The binary opening by a `size` × `size` square (odd), on a 0/1 image.
fn open(mask: &Array2<f32>, size: usize) -> Array2<f32> {
    let r = size / 2;
    dilate(&erode(mask, r, r), r, r)
}

fn changed(frame: &Array3<f32>, median: &Array3<f32>, threshold: f32) -> Array2<f32> {
    difference(frame, median).mapv(|d| if d > threshold { 1.0 } else { 0.0 })
}

/// The pieces of a 0/1 image, counted by their top-left corners: set pixels whose left,
/// upper-left, upper and upper-right neighbours are all clear. A convex piece (a streak, a
/// blob) has exactly one; a ragged one a few.
fn corners(mask: &Array2<f32>) -> usize {
    let (h, w) = mask.dim();
    let on = |y: isize, x: isize| {
        y >= 0
            && x >= 0
            && (y as usize) < h
            && (x as usize) < w
            && mask[[y as usize, x as usize]] > 0.5
    };
    let mut n = 0;
    for y in 0..h as isize {
        for x in 0..w as isize {
            if on(y, x) && !on(y, x - 1) && !on(y - 1, x - 1) && !on(y - 1, x) && !on(y - 1, x + 1)
            {
                n += 1;
            }
        }
    }
    n
}

/// The `q` quantile of `v` (reordered; the element at ⌊q·n⌋), None when empty.
fn quantile(v: &mut [f32], q: f64) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    let i = ((q * v.len() as f64) as usize).min(v.len() - 1);
    Some(*v.select_nth_unstable_by(i, f32::total_cmp).1)
}

/// τ and L for this clip (see the module's steps 1 and 2).
pub(crate) fn scale(frames: &[Array3<f32>], median: &Array3<f32>) -> MotionScale {
    // τ = 5 σ, σ the noise read two ways, the lower taken: from the clip's time, the lower
    // quartile of d (moving and wet pixels are the upper part of d, so its lower quarter is
    // the static pixels' noise while they are at least a quarter of the pixel-frames), and
    // from the frames' space, neighbouring pixels' steps (too high on texture; 0, and so
    // not used, where compression has flattened the footage).
    let (h, w, _) = median.dim();
    let mut sample: Vec<f32> = frames
        .par_iter()
        .flat_map_iter(|f| {
            (0..h * w).step_by(7).map(move |i| {
                let (y, x) = (i / w, i % w);
                (0..3)
                    .map(|c| (f[[y, x, c]] - median[[y, x, c]]).abs())
                    .fold(0.0f32, f32::max)
            })
        })
        .collect();
    let mut steps: Vec<f32> = frames
        .par_iter()
        .flat_map_iter(|f| {
            let (h, w, _) = f.dim();
            (0..h)
                .step_by(3)
                .flat_map(move |y| (0..w.saturating_sub(1)).step_by(2).map(move |x| (y, x)))
                .map(|(y, x)| (f[[y, x + 1, 1]] - f[[y, x, 1]]).abs())
                .collect::<Vec<_>>()
        })
        .collect();
    // For σ per channel: d's lower quartile is 0.90 σ ((2Φ(x) − 1)³ = 1/4), and the median
    // of |a − b| is 0.954 σ.
    let from_time = quantile(&mut sample, 0.25).map(|q| q / 0.90);
    let from_space = quantile(&mut steps, 0.5)
        .filter(|&m| m > 0.0)
        .map(|m| m / 0.954);
    let sigma = match (from_time, from_space) {
        (Some(t), Some(s)) => t.min(s),
        (Some(t), None) => t,
        (None, s) => s.unwrap_or(0.0),
    };
    let threshold = (THRESHOLD_SIGMAS * sigma).max(MIN_THRESHOLD);
    // L: the granulometry of the changed pixels over a few frames, counted in pieces (rain
    // makes many small pieces, objects few large ones, so the count falls steeply until s
    // passes the widest streak, and is flat after, however large the objects are).
    // Sizes in turn, stopping once the count is flat; each frame's erosion by s + 2 is its
    // erosion by s eroded by a 3 × 3 square.
    let n = frames.len().clamp(1, GRANULOMETRY_FRAMES);
    let (mut eroded, widths): (Vec<Array2<f32>>, Vec<Vec<f32>>) = (0..n)
        .into_par_iter()
        .map(|i| {
            let c = changed(&frames[i * frames.len() / n], median, threshold);
            let widths = width::streak_widths(&c);
            (erode(&c, SIZES[0] / 2, SIZES[0] / 2), widths)
        })
        .unzip();
    // L also exceeds the rain's width measured across D by a margin: wide streaks flatten
    // the count early, before the opening has removed them (docs/math.md §19).
    let across = width::rain_width(widths.concat()).map_or(0, |w| {
        let l = (WIDTH_MARGIN * w).floor() as usize + 1;
        l | 1
    });
    let mut pieces = Vec::with_capacity(SIZES.len());
    let mut size_px = *SIZES.last().expect("sizes");
    let mut too_dense = true;
    for (i, &s) in SIZES.iter().enumerate() {
        if i > 0 {
            let step = (s - SIZES[i - 1]) / 2;
            eroded
                .par_iter_mut()
                .for_each(|e| *e = erode(e, step, step));
        }
        let count: f64 = eroded
            .par_iter()
            .map(|e| corners(&dilate(e, s / 2, s / 2)) as f64)
            .sum();
        pieces.push(count);
        if i > 0 && (pieces[i - 1] == 0.0 || count >= FLAT * pieces[i - 1]) {
            size_px = SIZES[i - 1];
            too_dense = false;
            break;
        }
    }
    MotionScale {
        threshold,
        size_px: if too_dense {
            size_px
        } else {
            size_px.max(across)
        },
        too_dense,
    }
}

/// The moving pixels of every frame at `scale` (the module's steps 1–3 and the margin).
pub(crate) fn detect(
    frames: &[Array3<f32>],
    median: &Array3<f32>,
    color: [f32; 3],
    scale: MotionScale,
) -> Motion {
    let l = scale.size_px;
    if scale.too_dense {
        let (h, w, _) = median.dim();
        return Motion {
            masks: vec![Array2::from_elem((h, w), false); frames.len()],
            scale,
        };
    }
    let opened: Vec<Array2<f32>> = frames
        .par_iter()
        .map(|f| open(&changed(f, median, scale.threshold), l))
        .collect();
    let k = frames.len();
    if opened.iter().all(|o| o.iter().all(|&v| v == 0.0)) {
        let (h, w, _) = median.dim();
        return Motion {
            masks: vec![Array2::from_elem((h, w), false); k],
            scale,
        };
    }
    // Each frame's wide pixels grown by L/2, for its neighbours' persistence test.
    let grown: Vec<Option<Array2<f32>>> = opened
        .par_iter()
        .map(|o| o.iter().any(|&v| v > 0.0).then(|| dilate(o, l / 2, l / 2)))
        .collect();
    let masks = (0..k)
        .into_par_iter()
        .map(|i| {
            let (h, w) = opened[i].dim();
            if opened[i].iter().all(|&v| v == 0.0) {
                return Array2::from_elem((h, w), false);
            }
            let (labels, count) = label_components(&opened[i].mapv(|v| v > 0.5));
            let mut area = vec![0usize; count as usize + 1];
            for &c in labels.iter() {
                area[c as usize] += 1;
            }
            // A component lasts when one frame near it covers enough of it.
            let mut best = vec![0usize; count as usize + 1];
            let lo = i.saturating_sub(PERSIST_FRAMES);
            let hi = (i + PERSIST_FRAMES).min(k - 1);
            for (j, near) in grown.iter().enumerate().take(hi + 1).skip(lo) {
                let Some(near) = near.as_ref().filter(|_| j != i) else {
                    continue;
                };
                let mut overlap = vec![0usize; count as usize + 1];
                Zip::from(&labels).and(near).for_each(|&c, &n| {
                    if n > 0.5 {
                        overlap[c as usize] += 1;
                    }
                });
                for (b, o) in best.iter_mut().zip(&overlap) {
                    *b = (*b).max(*o);
                }
            }
            // ... and is not rain: a sheet of overlapping streaks changes every pixel along
            // the rain colour's line through S⁰ (§1's model; a little below S⁰ too, where
            // heavy rain has biased the median), an object does not.
            let mut rainlike = vec![0usize; count as usize + 1];
            Zip::indexed(&labels).for_each(|(y, x), &c| {
                if c > 0 {
                    let f = &frames[i];
                    let pixel = [f[[y, x, 0]], f[[y, x, 1]], f[[y, x, 2]]];
                    let s0 = [median[[y, x, 0]], median[[y, x, 1]], median[[y, x, 2]]];
                    if explain_from(pixel, s0, color, RAIN_BELOW).0 <= scale.threshold {
                        rainlike[c as usize] += 1;
                    }
                }
            });
            let keep: Vec<bool> = (0..=count as usize)
                .map(|c| {
                    c > 0
                        && best[c] as f64 >= MIN_OVERLAP * area[c] as f64
                        && (rainlike[c] as f64) < RAIN_LIKE * area[c] as f64
                })
                .collect();
            let kept = labels.mapv(|c| if keep[c as usize] { 1.0 } else { 0.0 });
            let margin = l / 2 + 1;
            dilate(&kept, margin, margin).mapv(|v| v > 0.5)
        })
        .collect();
    Motion { masks, scale }
}

/// The background of frame `frame` under its moving pixels (docs/math.md §19). Two
/// candidates: the clean plate S (`background`), and the object's surface, the per-channel
/// median of the 2r + 1 pixels on the line across the rain (angle `angle_deg`) through the
/// pixel, taken from the mask's pixels (all of them where fewer than 3 are on it). A streak
/// no wider than r covers fewer than half of them, so that median is the object behind it.
/// Each pixel takes the candidate B by which §1's model, I = (1 − α) B + α C with α in
/// [0, 1], explains it better, or, where both explain it to within `tolerance`, the one
/// that needs less rain: so the scene beside an object, inside the mask's margin, keeps S.
/// Where neither explains it to within [`UNEXPLAINED`] × `tolerance`, no rain can make that
/// colour there, and the pixel is its own background (α 0). Elsewhere the result is S.
#[allow(clippy::too_many_arguments)]
pub(crate) fn local_background(
    frame: &Array3<f32>,
    mask: &Array2<bool>,
    background: &Array3<f32>,
    color: [f32; 3],
    angle_deg: f64,
    r: usize,
    tolerance: f32,
) -> Array3<f32> {
    let (h, w, _) = frame.dim();
    // D = (−sin θ, cos θ); across it n = (cos θ, sin θ).
    let (s, c) = angle_deg.to_radians().sin_cos();
    let taps: Vec<(isize, isize)> = (-(r as isize)..=r as isize)
        .map(|t| {
            (
                (t as f64 * c).round() as isize,
                (t as f64 * s).round() as isize,
            )
        })
        .collect();
    let mut out = background.clone();
    out.axis_iter_mut(ndarray::Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut row)| {
            let mut values = Vec::with_capacity(taps.len());
            for x in 0..w {
                if !mask[[y, x]] {
                    continue;
                }
                let at = |&(dx, dy): &(isize, isize)| {
                    let xx = (x as isize + dx).clamp(0, w as isize - 1) as usize;
                    let yy = (y as isize + dy).clamp(0, h as isize - 1) as usize;
                    (yy, xx)
                };
                let inside = taps.iter().map(at).filter(|&p| mask[p]).count();
                let mut surface = [0.0f32; 3];
                for (ch, v) in surface.iter_mut().enumerate() {
                    values.clear();
                    values.extend(
                        taps.iter()
                            .map(at)
                            .filter(|&p| inside < 3 || mask[p])
                            .map(|(yy, xx)| frame[[yy, xx, ch]]),
                    );
                    *v = crate::bake::median::median_in_place(&mut values);
                }
                let pixel = [frame[[y, x, 0]], frame[[y, x, 1]], frame[[y, x, 2]]];
                let plate = [row[[x, 0]], row[[x, 1]], row[[x, 2]]];
                let (ra, aa) = explain(pixel, plate, color);
                let (rb, ab) = explain(pixel, surface, color);
                let chosen = if ra.min(rb) > UNEXPLAINED * tolerance {
                    // Neither explains it: no rain makes this colour here (a lamp, an edge
                    // of the object), so the pixel is its own background and α is 0.
                    pixel
                } else if ra <= tolerance && rb <= tolerance {
                    if ab < aa { surface } else { plate }
                } else if rb < ra {
                    surface
                } else {
                    plate
                };
                for ch in 0..3 {
                    row[[x, ch]] = chosen[ch];
                }
            }
        });
    out
}

/// How well I = (1 − α) B + α C, α in [0, 1], explains `pixel`: the largest channel's
/// residual at the best α, and that α.
fn explain(pixel: [f32; 3], b: [f32; 3], c: [f32; 3]) -> (f32, f32) {
    explain_from(pixel, b, c, 0.0)
}

/// [`explain`] with α allowed down to −`below`.
fn explain_from(pixel: [f32; 3], b: [f32; 3], c: [f32; 3], below: f32) -> (f32, f32) {
    let (mut num, mut den) = (0.0f32, 0.0f32);
    for ch in 0..3 {
        num += (pixel[ch] - b[ch]) * (c[ch] - b[ch]);
        den += (c[ch] - b[ch]) * (c[ch] - b[ch]);
    }
    let a = if den > 0.0 {
        (num / den).clamp(-below, 1.0)
    } else {
        0.0
    };
    let res = (0..3)
        .map(|ch| (pixel[ch] - ((1.0 - a) * b[ch] + a * c[ch])).abs())
        .fold(0.0f32, f32::max);
    (res, a)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 2 × 2 means by hand on a 3 × 3 frame: the last row and column are halved alone
    /// (each taken twice), and the corner is the sample itself.
    #[test]
    fn halve_takes_two_by_two_means_and_the_odd_edges_alone() {
        let img =
            Array3::from_shape_fn((3, 3, 2), |(y, x, c)| (y * 3 + x) as f32 + 10.0 * c as f32);
        let out = halve(&img);
        assert_eq!(out.dim(), (2, 2, 2));
        // Samples 0 1 2 / 3 4 5 / 6 7 8 in channel 0.
        assert_eq!(out[[0, 0, 0]], (0.0 + 1.0 + 3.0 + 4.0) / 4.0);
        assert_eq!(out[[0, 1, 0]], (2.0 + 2.0 + 5.0 + 5.0) / 4.0);
        assert_eq!(out[[1, 0, 0]], (6.0 + 7.0 + 6.0 + 7.0) / 4.0);
        assert_eq!(out[[1, 1, 0]], 8.0);
        assert_eq!(out[[1, 1, 1]], 18.0);
    }

    /// A grey clip with thin one-frame streaks and a 30 × 20 box sliding 8 px a frame, so it
    /// covers any pixel in at most 4 of the 10 frames and the median is the grey scene.
    fn clip(with_box: bool) -> (Vec<Array3<f32>>, Vec<Array2<bool>>) {
        let (h, w, k) = (80, 120, 10);
        let mut frames = Vec::new();
        let mut truth = Vec::new();
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 33) as f64 / (1u64 << 31) as f64
        };
        for f in 0..k {
            let mut img = Array3::from_elem((h, w, 3), 0.3f32);
            let mut t = Array2::from_elem((h, w), false);
            for _ in 0..40 {
                let (x0, y0) = ((rnd() * w as f64) as usize, (rnd() * h as f64) as usize);
                for dy in 0..12 {
                    let (x, y) = (x0, y0 + dy);
                    if y < h && x < w {
                        for c in 0..3 {
                            img[[y, x, c]] = 0.6;
                        }
                    }
                }
            }
            if with_box {
                let x0 = 5 + 8 * f;
                for y in 30..50 {
                    for x in x0..x0 + 30 {
                        for c in 0..3 {
                            img[[y, x, c]] = 0.05;
                        }
                        t[[y, x]] = true;
                    }
                }
            }
            frames.push(img);
            truth.push(t);
        }
        (frames, truth)
    }

    #[test]
    fn streaks_alone_never_move() {
        let (frames, _) = clip(false);
        let median = crate::bake::median::temporal_median(&frames);
        let s = scale(&frames, &median);
        let m = detect(&frames, &median, [0.6; 3], s);
        assert!(
            !m.any(),
            "one-frame streaks 1 px wide were marked as moving"
        );
    }

    #[test]
    fn a_sliding_box_moves_and_its_streaks_do_not() {
        let (frames, truth) = clip(true);
        let median = crate::bake::median::temporal_median(&frames);
        let s = scale(&frames, &median);
        let m = detect(&frames, &median, [0.6; 3], s);
        for (k, (mask, t)) in m.masks.iter().zip(&truth).enumerate() {
            let covered = Zip::from(mask)
                .and(t)
                .fold(0usize, |n, &a, &b| n + (a && b) as usize);
            let inside = t.iter().filter(|&&v| v).count();
            assert!(
                covered as f64 >= 0.95 * inside as f64,
                "frame {k}: {covered} of the box's {inside} pixels marked"
            );
            // Nothing farther than the margin from the box is marked.
            let near = dilate(&to_f32(t), s.size_px, s.size_px);
            let stray = Zip::from(mask)
                .and(&near)
                .fold(0usize, |n, &a, &b| n + (a && b < 0.5) as usize);
            assert_eq!(
                stray, 0,
                "frame {k}: {stray} pixels marked away from the box"
            );
        }
    }

    #[test]
    fn the_line_median_sees_through_a_thin_streak() {
        let mut f = Array3::from_elem((20, 20, 3), 0.2f32);
        for y in 0..20 {
            for c in 0..3 {
                f[[y, 10, c]] = 0.9; // a vertical streak 1 px wide
            }
        }
        let mask = Array2::from_elem((20, 20), true);
        let bg = Array3::zeros((20, 20, 3));
        // The plate (0) explains nothing of the frame; the line's median does.
        let b = local_background(&f, &mask, &bg, [1.0; 3], 0.0, 3, 0.01);
        assert!(b.iter().all(|&v| (v - 0.2).abs() < 1e-6));
    }
}
