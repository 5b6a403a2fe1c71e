//! Judging a frame's connected components: each measured (length, width, tilt, merges,
//! contrast), given a [`Verdict`] and, if accepted, a score (docs/math.md §11); and the
//! ranking of the accepted ones.

use serde::{Deserialize, Serialize};

use super::frame::Prepared;
use super::settings::StrokeSettings;

/// Why a connected component was not accepted as a stroke.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Verdict {
    Accepted,
    /// Within `border_px` of the original frame's border: the stroke may be cut off.
    TouchesBorder,
    /// Shorter than `min_length_px`.
    TooShort,
    /// Two streaks joined: several runs per row, wide rows, or two peaks across the stroke.
    Merged,
    /// Not thin enough for its length (`min_elongation`).
    NotElongated,
    /// Its centre line leans away from the rain direction by more than `max_tilt_deg`.
    Tilted,
    /// Peak α too close to the α around it (`min_contrast`).
    LowContrast,
}

/// A measured connected component of one frame, accepted or not. Positions and sizes are in
/// the rotated frame (rain vertical) except `source_position`.
#[derive(Clone, Debug)]
pub struct Candidate {
    pub frame: usize,
    pub verdict: Verdict,
    /// α-weighted centre (x, y) in the original frame.
    pub source_position: [f32; 2],
    /// α-weighted centre (x, y) in the rotated frame.
    pub rotated_position: [f32; 2],
    /// Bounding box in the rotated frame: `[x0, y0, x1, y1]`, inclusive.
    pub bbox: [usize; 4],
    pub pixel_count: usize,
    pub length_px: f32,
    pub width_px: f32,
    pub elongation: f32,
    /// Tilt of the centre line from vertical in the rotated frame, degrees.
    pub tilt_deg: f32,
    pub peak_alpha: f32,
    /// Mean α (after static removal, before the opening) in a ring around the stroke.
    pub surround_alpha: f32,
    /// Ranking score (docs/math.md §11), 0 unless accepted:
    /// `contrast · E/(E + min_elongation) · sqrt(min(L / cell_height, 1)) · (1 − ½|tilt|/max_tilt)`
    /// with E the elongation and L the length: high contrast first, then thin, long enough
    /// to fill a cell without much stretching, and straight.
    pub score: f32,
}

pub(super) fn measure(
    p: &Prepared,
    label: usize,
    frame: usize,
    settings: &StrokeSettings,
) -> Candidate {
    let pixels = &p.components[label];
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for &(y, x) in pixels {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let rows = y1 - y0 + 1;
    let cols = x1 - x0 + 1;
    let mut line_density = vec![0.0f64; rows];
    let mut row_moment = vec![0.0f64; rows];
    let mut row_width = vec![0usize; rows];
    let mut row_runs = vec![0usize; rows];
    let mut col_sum = vec![0.0f64; cols];
    let mut last_x: Vec<Option<usize>> = vec![None; rows];
    let (mut mass, mut mx, mut my, mut peak) = (0.0f64, 0.0f64, 0.0f64, 0.0f32);
    let mut touches_border = false;
    let margin = settings.border_px as f64;
    for &(y, x) in pixels {
        let a = p.smooth[[y, x]];
        let av = a as f64;
        let r = y - y0;
        line_density[r] += av;
        row_moment[r] += av * x as f64;
        row_width[r] += 1;
        // Raster order: pixels of a row arrive left to right, so a gap starts a new run.
        if last_x[r].is_none_or(|lx| x != lx + 1) {
            row_runs[r] += 1;
        }
        last_x[r] = Some(x);
        col_sum[x - x0] += av;
        mass += av;
        mx += av * x as f64;
        my += av * y as f64;
        peak = peak.max(a);
        if !touches_border && !p.rot.is_inside(x as f64, y as f64, margin) {
            touches_border = true;
        }
    }
    let (cx, cy) = if mass > 0.0 {
        (mx / mass, my / mass)
    } else {
        ((x0 + x1) as f64 / 2.0, (y0 + y1) as f64 / 2.0)
    };

    // Length: half-maximum span of the line density, the maximum taken as its 90th
    // percentile so one bright row does not shorten the stroke.
    let mut sorted = line_density.clone();
    sorted.sort_unstable_by(f64::total_cmp);
    let reference = sorted[((rows - 1) as f64 * 0.9).round() as usize];
    // The shared definition (pack::atlas::half_max_span), so the manifest's source
    // lengths and the renderer's cell lengths are measured alike.
    let length_px = crate::pack::atlas::half_max_span(&line_density, reference);
    // Width: the half-maximum span of the column sums (α summed along the stroke).
    let col_max = col_sum.iter().cloned().fold(0.0, f64::max);
    let width_px = if col_max > 0.0 {
        crate::pack::atlas::half_max_span(&col_sum, col_max)
    } else {
        cols as f64
    };
    let elongation = if width_px > 0.0 {
        length_px / width_px
    } else {
        0.0
    };

    // Tilt: weighted least-squares slope of the row centroids x(y).
    let (mut sw, mut sy, mut sx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for r in 0..rows {
        let wgt = line_density[r];
        if wgt <= 0.0 {
            continue;
        }
        let xc = row_moment[r] / wgt;
        let yy = (y0 + r) as f64;
        sw += wgt;
        sy += wgt * yy;
        sx += wgt * xc;
        syy += wgt * yy * yy;
        sxy += wgt * yy * xc;
    }
    let var_y = syy * sw - sy * sy;
    let slope = if var_y > 1e-9 * sw * sw {
        (sxy * sw - sx * sy) / var_y
    } else {
        0.0
    };
    let tilt_deg = slope.atan().to_degrees();

    // Merges: rows with two runs, rows much wider than usual, or two peaks across.
    let mut widths = row_width.clone();
    widths.sort_unstable();
    let median_width = widths[rows / 2] as f64;
    let wide_limit = (settings.merge_width_ratio as f64 * median_width).max(median_width + 2.0);
    let wide_rows = row_width
        .iter()
        .filter(|&&w| w as f64 >= wide_limit)
        .count();
    let split_rows = row_runs.iter().filter(|&&n| n > 1).count();
    let two_peaks = has_two_peaks(&col_sum);
    let merged =
        wide_rows as f64 > 0.1 * rows as f64 || split_rows as f64 > 0.1 * rows as f64 || two_peaks;

    let surround_alpha = surround(p, [x0, y0, x1, y1], settings.margin_px + 2);
    let contrast = (peak - surround_alpha).max(0.0);

    let verdict = if touches_border {
        Verdict::TouchesBorder
    } else if (length_px as f32) < settings.min_length_px {
        Verdict::TooShort
    } else if merged {
        Verdict::Merged
    } else if (elongation as f32) < settings.min_elongation {
        Verdict::NotElongated
    } else if tilt_deg.abs() as f32 > settings.max_tilt_deg {
        Verdict::Tilted
    } else if contrast < settings.min_contrast {
        Verdict::LowContrast
    } else {
        Verdict::Accepted
    };
    let score = if verdict == Verdict::Accepted {
        let e = elongation as f32;
        let shape = e / (e + settings.min_elongation.max(1e-3));
        let fill = (length_px as f32 / settings.cell_height as f32)
            .min(1.0)
            .sqrt();
        let straight = if settings.max_tilt_deg > 0.0 {
            1.0 - 0.5 * (tilt_deg.abs() as f32 / settings.max_tilt_deg)
        } else {
            1.0
        };
        contrast * shape * fill * straight
    } else {
        0.0
    };
    let (ox, oy) = p.rot.to_original(cx, cy);
    Candidate {
        frame,
        verdict,
        source_position: [ox as f32, oy as f32],
        rotated_position: [cx as f32, cy as f32],
        bbox: [x0, y0, x1, y1],
        pixel_count: pixels.len(),
        length_px: length_px as f32,
        width_px: width_px as f32,
        elongation: elongation as f32,
        tilt_deg: tilt_deg as f32,
        peak_alpha: peak,
        surround_alpha,
        score,
    }
}

/// Whether a cross profile has two maxima with a dip below 70% of the smaller one between.
fn has_two_peaks(profile: &[f64]) -> bool {
    let n = profile.len();
    if n < 3 {
        return false;
    }
    let global = profile.iter().cloned().fold(0.0, f64::max);
    let mut peaks = Vec::new();
    for i in 0..n {
        let left = if i > 0 {
            profile[i - 1]
        } else {
            f64::NEG_INFINITY
        };
        let right = if i + 1 < n {
            profile[i + 1]
        } else {
            f64::NEG_INFINITY
        };
        if profile[i] >= left && profile[i] > right && profile[i] >= 0.3 * global {
            peaks.push(i);
        }
    }
    for pair in peaks.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let dip = profile[a..=b].iter().cloned().fold(f64::INFINITY, f64::min);
        if dip < 0.7 * profile[a].min(profile[b]) {
            return true;
        }
    }
    false
}

/// Mean pre-opening α over the pixels of a ring `grow` pixels around the bounding box that
/// belong to no component and see the original frame.
fn surround(p: &Prepared, bbox: [usize; 4], grow: usize) -> f32 {
    let (h, w) = p.raw.dim();
    let [x0, y0, x1, y1] = bbox;
    let (gx0, gy0) = (x0.saturating_sub(grow), y0.saturating_sub(grow));
    let (gx1, gy1) = ((x1 + grow).min(w - 1), (y1 + grow).min(h - 1));
    let (mut sum, mut n) = (0.0f64, 0usize);
    for y in gy0..=gy1 {
        for x in gx0..=gx1 {
            let inner = x >= x0 && x <= x1 && y >= y0 && y <= y1;
            if inner || p.labels[[y, x]] != 0 || !p.rot.is_inside(x as f64, y as f64, 0.0) {
                continue;
            }
            sum += p.raw[[y, x]] as f64;
            n += 1;
        }
    }
    if n > 0 { (sum / n as f64) as f32 } else { 0.0 }
}

pub(super) fn rank(a: &Candidate, b: &Candidate) -> std::cmp::Ordering {
    b.score
        .total_cmp(&a.score)
        .then(a.frame.cmp(&b.frame))
        .then(a.bbox[1].cmp(&b.bbox[1]))
        .then(a.bbox[0].cmp(&b.bbox[0]))
}
