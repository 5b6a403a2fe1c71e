//! A long shot solved as windows of N frames (`extract --window N`): each window is a
//! static-background problem of its own (its own alignment, median, α, S, C and D), so a
//! scene that changes slowly, a camera that pans or light that drifts stays within what
//! §1's model can explain. The windows' strokes are pooled into one pack ([`pool`]).

use crate::bake::direction::{DirectionEstimate, clip_direction};
use crate::bake::strokes::Stroke;
use crate::bake::{Baked, ClipInfo, Solved, TilingReport, Timings, WindowReport};

/// One window's bake, and where it starts in the clip.
pub struct WindowBake {
    pub first_frame: usize,
    pub baked: Baked,
    pub tiling: Option<TilingReport>,
}

/// Strokes below this fraction of the pool's best score are taken only after every better
/// one, however the windows and the frame are spread: spreading never buys a poor stroke
/// over a good one.
pub const SPREAD_FLOOR: f32 = 0.25;

/// The frame is cut into this many regions per side for the spatial spread.
pub const SPREAD_GRID: usize = 3;

/// Pools the windows into one bake: the strokes ([`pick_spread`]), the clean plate and
/// energy of the middle window (the one the pack's light is built from), the clip's
/// direction from the windows' directions (weighted by confidence, `clip_direction`), the
/// rain colour as the windows' mean weighted by their frame counts; every per-frame list in
/// clip order, and a report per window.
pub fn pool(windows: Vec<WindowBake>, count: usize) -> (Baked, Vec<WindowReport>) {
    let n = windows.len();
    let middle = n / 2;
    let (width, height) = windows
        .first()
        .map_or((0, 0), |w| (w.baked.info.width, w.baked.info.height));
    // Every window's strokes, frames counted in the clip.
    let mut candidates: Vec<(usize, Stroke)> = Vec::new();
    for (i, w) in windows.iter().enumerate() {
        for s in &w.baked.cut {
            let mut s = s.clone();
            s.source_frame += w.first_frame;
            candidates.push((i, s));
        }
    }
    let kept = pick_spread(&candidates, count, width, height);
    let mut kept_per_window = vec![0usize; n];
    for &c in &kept {
        kept_per_window[candidates[c].0] += 1;
    }
    let mut cut: Vec<Stroke> = kept.iter().map(|&c| candidates[c].1.clone()).collect();
    cut.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then(a.source_frame.cmp(&b.source_frame))
    });

    let total_frames: usize = windows.iter().map(|w| w.baked.info.frames.len()).sum();
    let mut color = [0.0f32; 3];
    for w in &windows {
        let share = w.baked.info.frames.len() as f32 / total_frames.max(1) as f32;
        for (c, v) in color.iter_mut().zip(w.baked.solved.color) {
            *c += share * v;
        }
    }
    let per_window: Vec<DirectionEstimate> =
        windows.iter().map(|w| w.baked.solved.direction).collect();
    let mut reports = Vec::with_capacity(n);
    let mut info: Option<ClipInfo> = None;
    let (mut directions_deg, mut shifts, mut notes) = (Vec::new(), Vec::new(), Vec::new());
    let mut timings = Timings::default();
    let (mut iterations, mut converged, mut aligned) = (0, true, false);
    let mut middle_solved: Option<Solved> = None;
    let mut reference_frame = 0;
    for (i, w) in windows.into_iter().enumerate() {
        let WindowBake {
            first_frame,
            baked,
            tiling,
        } = w;
        let Baked {
            info: wi,
            solved,
            cut: found,
            notes: wn,
            timings: wt,
        } = baked;
        let last = first_frame + wi.frames.len() - 1;
        notes.extend(
            wn.iter()
                .map(|m| format!("window {} (frames {first_frame}–{last}): {m}", i + 1)),
        );
        for (t, v) in [
            (&mut timings.load, wt.load),
            (&mut timings.align, wt.align),
            (&mut timings.solve, wt.solve),
            (&mut timings.strokes, wt.strokes),
        ] {
            *t += v;
        }
        iterations = iterations.max(solved.iterations);
        converged &= solved.converged;
        aligned |= solved.aligned;
        directions_deg.extend_from_slice(&solved.directions_deg);
        shifts.extend_from_slice(&solved.camera_shift_px);
        reports.push(WindowReport {
            first_frame,
            frames: wi.frames.len(),
            direction_deg: solved.direction.angle_deg,
            direction_confidence: solved.direction.confidence,
            rain_color: solved.color,
            camera_shift_px: solved.camera_shift_px.clone(),
            aligned: solved.aligned,
            noise_model: solved.noise_model,
            energy: solved.energy.clone(),
            iterations: solved.iterations,
            converged: solved.converged,
            strokes_found: found.len(),
            strokes_kept: kept_per_window[i],
            timings_s: wt,
            notes: wn,
            tiling,
        });
        match &mut info {
            None => info = Some(wi),
            Some(all) => all.frames.extend(wi.frames),
        }
        if i == middle {
            reference_frame = first_frame + solved.reference_frame;
            middle_solved = Some(solved);
        }
    }
    let info = info.unwrap_or(ClipInfo {
        frames: Vec::new(),
        width,
        height,
        digest: String::new(),
        encoding: Default::default(),
        video: None,
    });
    let base = middle_solved.unwrap_or_else(|| Solved {
        background: ndarray::Array3::zeros((height, width, 3)),
        color,
        direction: DirectionEstimate::VERTICAL,
        directions_deg: Vec::new(),
        camera_shift_px: Vec::new(),
        aligned: false,
        reference_frame: 0,
        noise_model: Default::default(),
        noise_ratio: None,
        energy: Vec::new(),
        iterations: 0,
        converged: false,
    });
    let solved = Solved {
        color,
        direction: clip_direction(&per_window),
        directions_deg,
        camera_shift_px: shifts,
        aligned,
        reference_frame,
        iterations,
        converged,
        ..base
    };
    notes.push(format!(
        "{n} windows: the clean plate, light and energy are window {}'s (frames from {}); \
         camera shifts are each against its own window's middle frame",
        middle + 1,
        reports.get(middle).map_or(0, |r| r.first_frame)
    ));
    (
        Baked {
            info,
            solved,
            cut,
            notes,
            timings,
        },
        reports,
    )
}

/// Picks up to `count` of `candidates` ((window, stroke) pairs) best first, spread across
/// the windows and across a [`SPREAD_GRID`]² grid of the frame: the candidates are bucketed
/// by (window, region), and rounds take each bucket's best remaining stroke, the best of
/// them first, until `count` are taken. Strokes below [`SPREAD_FLOOR`] of the best score
/// wait until every better one is taken. Returns indices into `candidates`.
pub fn pick_spread(
    candidates: &[(usize, Stroke)],
    count: usize,
    width: usize,
    height: usize,
) -> Vec<usize> {
    let best = candidates
        .iter()
        .map(|(_, s)| s.score)
        .fold(f32::NEG_INFINITY, f32::max);
    let floor = SPREAD_FLOOR * best.max(0.0);
    let region = |s: &Stroke| {
        let gx = (s.source_position[0].max(0.0) as usize * SPREAD_GRID / width.max(1))
            .min(SPREAD_GRID - 1);
        let gy = (s.source_position[1].max(0.0) as usize * SPREAD_GRID / height.max(1))
            .min(SPREAD_GRID - 1);
        gy * SPREAD_GRID + gx
    };
    let mut order: Vec<usize> = (0..candidates.len()).collect();
    order.sort_by(|&a, &b| {
        candidates[b]
            .1
            .score
            .total_cmp(&candidates[a].1.score)
            .then(a.cmp(&b))
    });
    let (good, poor): (Vec<usize>, Vec<usize>) = order
        .into_iter()
        .partition(|&i| candidates[i].1.score >= floor);
    let mut taken = Vec::with_capacity(count.min(candidates.len()));
    // Round-robin over buckets, each bucket's list best first.
    let mut buckets: std::collections::BTreeMap<(usize, usize), std::collections::VecDeque<usize>> =
        Default::default();
    for &i in &good {
        let (w, s) = &candidates[i];
        buckets.entry((*w, region(s))).or_default().push_back(i);
    }
    while taken.len() < count && buckets.values().any(|b| !b.is_empty()) {
        let mut round: Vec<usize> = buckets.values_mut().filter_map(|b| b.pop_front()).collect();
        round.sort_by(|&a, &b| {
            candidates[b]
                .1
                .score
                .total_cmp(&candidates[a].1.score)
                .then(a.cmp(&b))
        });
        for i in round {
            if taken.len() == count {
                break;
            }
            taken.push(i);
        }
    }
    taken.extend(poor.into_iter().take(count - taken.len().min(count)));
    taken
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    fn stroke(score: f32, x: f32, y: f32) -> Stroke {
        Stroke {
            matte: Array2::zeros((2, 2)),
            source_frame: 0,
            source_position: [x, y],
            length_px: 10.0,
            width_px: 2.0,
            peak_alpha: 0.5,
            score,
        }
    }

    #[test]
    fn every_window_and_region_is_drawn_from_before_any_gives_a_second() {
        // Window 0 holds the four best strokes, all top-left; window 1 one stroke, and a
        // bottom-right stroke in window 0: three buckets.
        let c = vec![
            (0, stroke(10.0, 5.0, 5.0)),
            (0, stroke(9.0, 6.0, 5.0)),
            (0, stroke(8.0, 7.0, 5.0)),
            (0, stroke(7.0, 8.0, 5.0)),
            (1, stroke(4.0, 5.0, 5.0)),
            (0, stroke(3.0, 95.0, 95.0)),
        ];
        let got = pick_spread(&c, 3, 100, 100);
        assert_eq!(got, vec![0, 4, 5]);
        // With room for all, every stroke is taken once.
        let mut all = pick_spread(&c, 10, 100, 100);
        all.sort();
        assert_eq!(all, vec![0, 1, 2, 3, 4, 5]);
    }

    #[test]
    fn a_poor_stroke_never_displaces_a_good_one() {
        let c = vec![
            (0, stroke(10.0, 5.0, 5.0)),
            (0, stroke(9.0, 6.0, 5.0)),
            (1, stroke(1.0, 95.0, 95.0)),
        ];
        // 1.0 < 0.25 × 10: window 1's stroke waits.
        assert_eq!(pick_spread(&c, 2, 100, 100), vec![0, 1]);
        assert_eq!(pick_spread(&c, 3, 100, 100), vec![0, 1, 2]);
    }
}
