//! General statistics the solver needs: the normal quantile function and a weighted median.

use crate::bake::sorting::{from_order_key, order_key};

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

/// A vote of [`weighted_median`] packed for sorting: the value's total order
/// (`f32::total_cmp`) in the high 32 bits, the weight's bits in the low ones, so that
/// sorting the integers sorts the votes by value.
#[inline]
pub(super) fn pack_vote(value: f32, weight: f32) -> u64 {
    ((order_key(value) as u64) << 32) | weight.to_bits() as u64
}

/// [`weighted_median`] of votes packed by [`pack_vote`], with `total` their weights' sum in
/// f64: the same value, since every order of the votes by value gives it (ties in value
/// return that value whichever of them crosses half the weight, and the f64 running sums of
/// up to a few thousand f32 weights are exact). When `equal` (every weight 1) it is the
/// plain median, found by selection instead of a sort.
pub(super) fn weighted_median_packed(votes: &mut [u64], total: f64, equal: bool) -> Option<f32> {
    if total.is_nan() || total <= 0.0 {
        return None;
    }
    let value = |v: u64| from_order_key((v >> 32) as u32);
    if equal {
        // Weights 1: the running sum reaches half at the middle vote, exactly at the lower
        // middle one when the count is even (a tie: the midpoint of the middle two).
        let n = votes.len();
        let mid = n / 2;
        let (lower, upper, _) = votes.select_nth_unstable(mid);
        let upper = value(*upper);
        if n % 2 == 1 {
            return Some(upper);
        }
        let below = lower.iter().copied().max().map(value)?;
        return Some(0.5 * (below + upper));
    }
    votes.sort_unstable();
    weighted_median_sorted(votes, total, false)
}

/// [`weighted_median_packed`] of votes already sorted ascending (as integers).
pub(super) fn weighted_median_sorted(votes: &[u64], total: f64, equal: bool) -> Option<f32> {
    if total.is_nan() || total <= 0.0 {
        return None;
    }
    let value = |v: u64| from_order_key((v >> 32) as u32);
    let weight = |v: u64| f32::from_bits(v as u32);
    if equal {
        // As the selection above: the middle vote, or the midpoint of the middle two.
        let n = votes.len();
        let mid = n / 2;
        let upper = value(*votes.get(mid)?);
        if n % 2 == 1 {
            return Some(upper);
        }
        return Some(0.5 * (value(votes[mid - 1]) + upper));
    }
    let half = 0.5 * total;
    let mut acc = 0.0f64;
    for (n, &v) in votes.iter().enumerate() {
        acc += weight(v) as f64;
        if acc >= half {
            let tie = acc - half <= 1e-9 * total;
            return Some(match votes[n + 1..].iter().find(|&&p| weight(p) > 0.0) {
                Some(&next) if tie => 0.5 * (value(v) + value(next)),
                _ => value(v),
            });
        }
    }
    votes.last().map(|&v| value(v))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The packed form gives weighted_median's bits: random votes with repeated values,
    /// equal and unequal weights, odd and even counts, negative values.
    #[test]
    fn packed_median_matches_weighted_median() {
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as u32
        };
        for case in 0..2000 {
            let n = 1 + (next() % 24) as usize;
            let equal = case % 3 == 0;
            let votes: Vec<(f32, f32)> = (0..n)
                .map(|_| {
                    let v = (next() % 9) as f32 * 0.25 - 0.5;
                    let w = if equal {
                        1.0
                    } else {
                        0.1 + (next() % 90) as f32 / 100.0
                    };
                    (v, w)
                })
                .collect();
            let want = weighted_median(&mut votes.clone());
            let mut packed: Vec<u64> = votes.iter().map(|&(v, w)| pack_vote(v, w)).collect();
            let total: f64 = votes.iter().map(|v| v.1 as f64).sum();
            let got = weighted_median_packed(&mut packed, total, equal);
            assert_eq!(
                got.map(f32::to_bits),
                want.map(f32::to_bits),
                "case {case}: {votes:?}"
            );
        }
        assert_eq!(
            from_order_key(order_key(-0.0)).to_bits(),
            (-0.0f32).to_bits()
        );
        assert!(order_key(-1.0) < order_key(-0.0) && order_key(-0.0) < order_key(0.0));
    }
}
