//! A long shot solved as windows of N frames (`extract --window N`): each window is a
//! static-background problem of its own (its own alignment, median, α, S, C and D), so a
//! scene that changes slowly, a camera that pans or light that drifts stays within what
//! §1's model can explain. The windows' strokes are pooled into one pack ([`pool`]).

use crate::bake::baked::{Baked, ClipInfo, Solved};
use crate::bake::direction::{DirectionEstimate, clip_direction};
use crate::bake::report::{TilingReport, Timings, WindowReport};
use crate::bake::strokes::Stroke;

/// One window's bake, and where it starts in the clip.
pub(crate) struct WindowBake {
    pub first_frame: usize,
    pub baked: Baked,
    pub tiling: Option<TilingReport>,
}

/// Least distance between two kept strokes' centres, in source pixels: `rainbake merge`'s
/// default, so a windowed extraction and a farm's extract-then-merge choose alike.
pub(crate) fn min_spacing_px() -> f32 {
    crate::pack::merge::MergeSettings::default().min_spacing_px
}

/// Pools the windows into one bake: the strokes (`rainbake merge`'s rules 2 and 4: scores
/// on one scale by the windows' rain colours, then best first with at most ⌈N/windows⌉ from
/// a window and none within [`min_spacing_px`] of another, the caps dropped in turn to fill
/// free places: [`crate::pack::merge::choose_spread`]), the clean plate and
/// energy of the middle window (the one the pack's light is built from), the clip's
/// direction from the windows' directions (weighted by confidence, `clip_direction`), the
/// rain colour as the windows' mean weighted by their frame counts; every per-frame list in
/// clip order, and a report per window.
pub(crate) fn pool(windows: Vec<WindowBake>, count: usize) -> (Baked, Vec<WindowReport>) {
    let n = windows.len();
    let middle = n / 2;
    let (width, height) = windows
        .first()
        .map_or((0, 0), |w| (w.baked.info.width, w.baked.info.height));
    let total_frames: usize = windows.iter().map(|w| w.baked.info.frames.len()).sum();
    let mut color = [0.0f32; 3];
    for w in &windows {
        let share = w.baked.info.frames.len() as f32 / total_frames.max(1) as f32;
        for (c, v) in color.iter_mut().zip(w.baked.solved.color) {
            *c += share * v;
        }
    }
    // Every window's strokes, frames counted in the clip, scores on one scale, best first.
    let mut candidates: Vec<(usize, Stroke)> = Vec::new();
    for (i, w) in windows.iter().enumerate() {
        let factor = crate::pack::merge::score_factor(w.baked.solved.color, color);
        for s in &w.baked.cut {
            let mut s = s.clone();
            s.source_frame += w.first_frame;
            s.score = (f64::from(s.score) * factor) as f32;
            candidates.push((i, s));
        }
    }
    candidates.sort_by(|a, b| {
        b.1.score
            .total_cmp(&a.1.score)
            .then(a.0.cmp(&b.0))
            .then(a.1.source_frame.cmp(&b.1.source_frame))
    });
    let items: Vec<(usize, [f32; 2])> = candidates
        .iter()
        .map(|(w, s)| (*w, s.source_position))
        .collect();
    let kept = crate::pack::merge::choose_spread(&items, n, count, min_spacing_px());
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
    let per_window: Vec<DirectionEstimate> =
        windows.iter().map(|w| w.baked.solved.direction).collect();
    let mut reports = Vec::with_capacity(n);
    let mut info: Option<ClipInfo> = None;
    let (mut directions_deg, mut shifts, mut notes) = (Vec::new(), Vec::new(), Vec::new());
    let mut timings = Timings::default();
    let (mut motion_shares, mut motion_scale) = (Vec::new(), None);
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
        if let Some(m) = &solved.motion {
            motion_shares.extend_from_slice(&m.frame_shares);
            motion_scale.get_or_insert((m.threshold, m.size_px, m.too_dense));
        }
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
        sparsity: None,
        energy: Vec::new(),
        iterations: 0,
        converged: false,
        motion: None,
    });
    // Every window's moving pixels, frame by frame; τ and L are the first window's.
    let motion =
        motion_scale.map(
            |(threshold, size_px, too_dense)| crate::bake::motion::MotionReport {
                share: motion_shares.iter().sum::<f64>() / motion_shares.len().max(1) as f64,
                frame_shares: motion_shares,
                threshold,
                size_px,
                too_dense,
            },
        );
    let solved = Solved {
        color,
        direction: clip_direction(&per_window),
        directions_deg,
        camera_shift_px: shifts,
        aligned,
        reference_frame,
        iterations,
        converged,
        motion,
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
