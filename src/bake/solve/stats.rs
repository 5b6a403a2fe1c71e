//! General statistics the solver needs: the normal quantile function and a weighted median.

/// Φ⁻¹(p) for 0 < p < 1, Acklam's rational approximation (relative error below 1.2e-9).
pub fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// The weighted median of (value, weight) pairs: the smallest value at which the
/// cumulative weight reaches half the total, or, when it reaches exactly half there (an
/// even split, e.g. an even number of equal weights), the midpoint of that value and the
/// next. Every value between the two minimises Σ w·|S − x|; the lower one would bias a
/// background drawn from an even number of clean frames downward by half the gap between
/// its middle samples (about 0.1 σ of the noise at 16 frames, far more at scene edges
/// where the samples spread), and the midpoint is `numpy.median` for equal weights.
/// None when the total weight is not positive.
pub fn weighted_median(votes: &mut [(f32, f32)]) -> Option<f32> {
    let total: f64 = votes.iter().map(|v| v.1 as f64).sum();
    if total.is_nan() || total <= 0.0 {
        return None;
    }
    votes.sort_unstable_by(|p, q| p.0.total_cmp(&q.0));
    let half = 0.5 * total;
    let mut acc = 0.0f64;
    for (n, &(v, wt)) in votes.iter().enumerate() {
        acc += wt as f64;
        if acc >= half {
            // An exact split, up to the round-off of summing the weights.
            let tie = acc - half <= 1e-9 * total;
            return Some(match votes[n + 1..].iter().find(|p| p.1 > 0.0) {
                Some(next) if tie => 0.5 * (v + next.0),
                _ => v,
            });
        }
    }
    votes.last().map(|v| v.0)
}
