//! Rain strokes from converged α mattes (docs/math.md §1, "After convergence ..."): rotate each
//! α_k so its rain direction is vertical, erode then dilate, blur vertically, then pick the
//! best individual strokes automatically and cut them into atlas cells.
//!
//! Conventions (shared with the rest of the crate, see ARCHITECTURE.md "Invariants"):
//! - α per frame is an `Array2<f32>` shaped (height, width), values in [0, 1].
//! - A direction angle θ is in degrees from vertical, positive clockwise on screen, in
//!   (−90°, 90°]. In pixel coordinates (x right, y down) the direction of fall is
//!   D = (−sin θ, cos θ): positive θ means the streak's top leans right.
//! - Radii given as `[usize; 2]` are `[x, y]` (horizontal, vertical).
//!
//! The image operations it composes live in `crate::imageops` (each with its one named
//! border rule) and are compared with OpenCV / scikit-image in tests/strokes.rs
//! (scripts/ref/ref_morph.py) and tests/e2e. Here: `frame.rs` (one frame made ready: rotate, open, blur, threshold,
//! label), `score.rs` (measure, judge and rank components), `cut.rs` (a component into an
//! atlas cell), `settings.rs`; this file picks strokes over a clip.
//!
//! Why the score does not pick scene edges (static edges leak into α weakly):
//! 1. With `remove_static` (default) and three or more equally sized frames, the per-pixel
//!    temporal median of α is subtracted first. Rain is transient, so its median is ≈ 0;
//!    an edge that leaks into α in every frame is removed whatever its orientation.
//! 2. The opening uses a tall, narrow rectangle (default 1 × 5 px): a thin line that is not
//!    close to the rain direction has a vertical thickness below 5 px after rotation and
//!    disappears.
//! 3. A surviving component must be aligned with the rain (its centre line may tilt by at
//!    most `max_tilt_deg` from vertical), thin for its length (`min_elongation`), of one
//!    width along its length, and fully inside the frame.
//! 4. The score is proportional to the contrast of the component's peak α against its
//!    surroundings, so a weak leak ranks below real rain.

use ndarray::Array2;
use rayon::prelude::*;

use crate::imageops::gaussian;
use crate::progress::Progress;

mod cut;
mod frame;
mod score;
mod settings;

use cut::cut;
use frame::{prepare, remove_static, sanitize};
use score::{measure, rank};

pub use frame::BLUR_BORDER;
pub use score::{Candidate, Verdict};
pub use settings::{StrokeSettings, StrokeSettingsError};

/// The extractor's blur along the rain ([`extract_strokes`], after the opening): a vertical
/// Gaussian of σ px ([`gaussian::vertical_blur`]), border rule [`BLUR_BORDER`].
///
/// ```
/// use ndarray::Array2;
/// use rainbake::bake::strokes::vertical_blur;
/// let a = Array2::<f32>::from_elem((9, 3), 0.5);
/// assert!(vertical_blur(&a, 1.0).iter().all(|v| (v - 0.5).abs() < 1e-6));
/// ```
pub fn vertical_blur(alpha: &Array2<f32>, sigma: f32) -> Array2<f32> {
    gaussian::vertical_blur(alpha, sigma, BLUR_BORDER)
}

/// One stroke cut out of a frame's α, ready for the atlas.
#[derive(Clone, Debug)]
pub struct Stroke {
    /// The matte, `cell_height × cell_width`, from the smoothed α (not the binary mask).
    pub matte: Array2<f32>,
    /// Index of the frame it came from.
    pub source_frame: usize,
    /// Its α-weighted centre (x, y) in the original frame's pixels.
    pub source_position: [f32; 2],
    /// Length along the rain: the span over which its line density (α summed across the
    /// stroke) is at least half of its typical (90th percentile) value, in pixels.
    pub length_px: f32,
    /// Width across the rain: the span over which the column sums (α summed along the
    /// stroke) are at least half of their maximum, in pixels.
    pub width_px: f32,
    /// Largest smoothed α in the stroke.
    pub peak_alpha: f32,
    /// The ranking score (see [`Candidate::score`]); higher is better.
    pub score: f32,
}

/// Measures every connected component of one frame (rotation, opening, blur, threshold and
/// labelling as in [`extract_strokes`]), accepted or not, so a caller (an artist's override,
/// a report) can see why each was kept or rejected. `alpha` is used as given (no static
/// removal, which needs the whole clip).
///
/// ```
/// use ndarray::Array2;
/// use rainbake::bake::strokes::{frame_candidates, StrokeSettings};
/// let a = Array2::<f32>::zeros((32, 32));
/// assert!(frame_candidates(&a, 0.0, 0, &StrokeSettings::default()).is_empty());
/// ```
pub fn frame_candidates(
    alpha: &Array2<f32>,
    angle_deg: f64,
    frame: usize,
    settings: &StrokeSettings,
) -> Vec<Candidate> {
    let p = prepare(&sanitize(alpha), angle_deg, settings);
    (0..p.components.len())
        .map(|l| measure(&p, l, frame, settings))
        .collect()
}

/// Sanitised α with its per-pixel temporal median subtracted (clamped at 0), as
/// [`extract_strokes`] does with `remove_static`; `None` when there are fewer than three
/// frames or their sizes differ. Use it before [`frame_candidates`] / [`stroke_at`] to see
/// a frame the way the automatic choice saw it.
pub fn remove_static_alpha(frames: &[Array2<f32>]) -> Option<Vec<Array2<f32>>> {
    if frames.len() < 3 || frames.iter().any(|a| a.dim() != frames[0].dim()) {
        return None;
    }
    let clean: Vec<Array2<f32>> = frames.par_iter().map(sanitize).collect();
    Some(remove_static(&clean))
}

/// An artist's override: cuts the component under (or nearest, within `settings.margin_px +
/// 2` pixels, to) `position` (x, y in the original frame's pixels), whatever its verdict.
/// `None` when no component is there. Its `score` is the automatic one (0 if it was
/// rejected).
///
/// ```
/// use ndarray::Array2;
/// use rainbake::bake::strokes::{stroke_at, StrokeSettings};
/// let a = Array2::<f32>::zeros((32, 32));
/// assert!(stroke_at(&a, 0.0, 0, [16.0, 16.0], &StrokeSettings::default()).is_none());
/// ```
pub fn stroke_at(
    alpha: &Array2<f32>,
    angle_deg: f64,
    frame: usize,
    position: [f32; 2],
    settings: &StrokeSettings,
) -> Option<Stroke> {
    if settings.validate().is_err() || !position.iter().all(|v| v.is_finite()) {
        return None;
    }
    let p = prepare(&sanitize(alpha), angle_deg, settings);
    let (rx, ry) = p.rot.to_rotated(position[0] as f64, position[1] as f64);
    let reach = (settings.margin_px + 2) as f64;
    let mut best: Option<(f64, usize)> = None;
    for (l, pixels) in p.components.iter().enumerate() {
        let d = pixels
            .iter()
            .map(|&(y, x)| ((x as f64 - rx).powi(2) + (y as f64 - ry).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min);
        if d <= reach && best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, l));
        }
    }
    let (_, l) = best?;
    let c = measure(&p, l, frame, settings);
    let matte = cut(&p, l, &c, settings);
    Some(to_stroke(c, matte))
}

fn to_stroke(c: Candidate, matte: Array2<f32>) -> Stroke {
    Stroke {
        matte,
        source_frame: c.frame,
        source_position: c.source_position,
        length_px: c.length_px,
        width_px: c.width_px,
        peak_alpha: c.peak_alpha,
        score: c.score,
    }
}

/// Picks the best `settings.count` rain strokes of a clip's α mattes and cuts them into
/// atlas cells, sorted by score (descending; ties by frame, then top row, then left column).
///
/// Per frame (in parallel): rotate so that its rain (`angles_deg[k]`) is vertical
/// ([`rotate`]), [`erode`] then [`dilate`], [`vertical_blur`], threshold,
/// [`label_components`], measure and judge each component (see [`Verdict`] and
/// [`Candidate::score`]) and cut the accepted ones ([`Stroke`]). α is sanitised first
/// (non-finite → 0, clamped to [0, 1]); with `remove_static` its temporal median is
/// subtracted. A missing or non-finite angle is taken as 0° (vertical) with a note; invalid
/// settings give no strokes and a note.
///
/// ```
/// use ndarray::Array2;
/// use rainbake::bake::strokes::{extract_strokes, StrokeSettings};
/// use rainbake::progress::NoProgress;
/// let mut a = Array2::<f32>::zeros((64, 32));
/// for y in 12..52 {
///     for x in 15..18 {
///         a[[y, x]] = 0.6;
///     }
/// }
/// let strokes = extract_strokes(&[a], &[0.0], &StrokeSettings::default(), &NoProgress);
/// assert_eq!(strokes.len(), 1);
/// assert!((strokes[0].length_px - 40.0).abs() < 2.0);
/// ```
pub fn extract_strokes(
    alpha: &[Array2<f32>],
    angles_deg: &[f64],
    settings: &StrokeSettings,
    progress: &dyn Progress,
) -> Vec<Stroke> {
    if let Err(e) = settings.validate() {
        progress.note(&format!("no strokes extracted: {e}"));
        return Vec::new();
    }
    if alpha.is_empty() || settings.count == 0 {
        return Vec::new();
    }
    if angles_deg.len() < alpha.len() {
        progress.note(&format!(
            "{} rain angles for {} α frames: frames without an angle are taken as vertical",
            angles_deg.len(),
            alpha.len()
        ));
    }
    let angles: Vec<f64> = (0..alpha.len())
        .map(|k| match angles_deg.get(k) {
            Some(&a) if a.is_finite() => a,
            Some(&a) => {
                progress.note(&format!(
                    "frame {k}: rain angle {a} is not finite; taken as vertical"
                ));
                0.0
            }
            None => 0.0,
        })
        .collect();
    let clean: Vec<Array2<f32>> = alpha.par_iter().map(sanitize).collect();
    let same_size = clean.iter().all(|a| a.dim() == clean[0].dim());
    let clean = if settings.remove_static && clean.len() >= 3 && same_size {
        remove_static(&clean)
    } else {
        if settings.remove_static && clean.len() > 1 {
            progress.note(&format!(
                "static α not removed: needs three or more frames of one size ({}{})",
                crate::clip::frames_count(clean.len() as u64),
                if same_size { "" } else { ", sizes differ" }
            ));
        }
        clean
    };

    progress.stage("strokes", clean.len() as u64);
    let per_frame: Vec<Vec<(Candidate, Array2<f32>)>> = clean
        .par_iter()
        .enumerate()
        .map(|(k, a)| {
            let cut_frame = best_in_frame(a, angles[k], k, settings);
            progress.advance(1);
            cut_frame
        })
        .collect();
    best_overall(per_frame.into_iter().flatten().collect(), settings.count)
}

/// A frame's accepted components, best first, at most `settings.count`, each with its cut
/// matte: [`extract_strokes`]'s work on one frame whose α is already sanitised (and, with
/// `remove_static`, has the clip's static α removed: [`static_alpha`], [`without_static`]).
/// Frames can so be taken one at a time (the tiled extraction reads them from disk) and
/// their strokes pooled by [`best_overall`], with the same result.
pub fn best_in_frame(
    clean: &Array2<f32>,
    angle_deg: f64,
    frame: usize,
    settings: &StrokeSettings,
) -> Vec<(Candidate, Array2<f32>)> {
    let p = prepare(clean, angle_deg, settings);
    let mut accepted: Vec<(usize, Candidate)> = (0..p.components.len())
        .map(|l| (l, measure(&p, l, frame, settings)))
        .filter(|(_, c)| c.verdict == Verdict::Accepted)
        .collect();
    accepted.sort_by(|a, b| rank(&a.1, &b.1));
    accepted.truncate(settings.count);
    accepted
        .into_iter()
        .map(|(l, c)| {
            let matte = cut(&p, l, &c, settings);
            (c, matte)
        })
        .collect()
}

/// The `count` best of the frames' strokes ([`best_in_frame`]), ranked as
/// [`extract_strokes`] ranks them.
pub fn best_overall(mut all: Vec<(Candidate, Array2<f32>)>, count: usize) -> Vec<Stroke> {
    all.sort_by(|a, b| rank(&a.0, &b.0));
    all.truncate(count);
    all.into_iter()
        .map(|(c, matte)| to_stroke(c, matte))
        .collect()
}

/// α as the stroke finder reads it: non-finite values 0, clamped to [0, 1].
pub fn sanitized(alpha: &Array2<f32>) -> Array2<f32> {
    sanitize(alpha)
}

/// The clip's static α, the per-pixel temporal median of sanitised α ([`sanitized`]), that
/// `remove_static` subtracts from every frame ([`without_static`]).
pub fn static_alpha(frames: &[Array2<f32>]) -> Array2<f32> {
    frame::static_alpha(frames)
}

/// A sanitised frame less the clip's static α, clamped at 0.
pub fn without_static(frame: &Array2<f32>, median: &Array2<f32>) -> Array2<f32> {
    frame::without_static(frame, median)
}
