//! Counter-based random numbers (docs/math.md §7): every particle id draws its numbers
//! from a hash of (seed, id, draw index), so no generator state is carried between
//! particles or frames and frame t is a pure function of (seed, t).

/// The SplitMix64 finaliser (Steele, Lea & Flood 2014): a bijective 64-bit mix.
#[inline]
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The `k`-th random 64-bit word of particle `id` under `seed`.
#[inline]
pub fn draw(seed: u64, id: u64, k: u64) -> u64 {
    splitmix64(splitmix64(seed ^ splitmix64(id)).wrapping_add(k))
}

/// The `k`-th uniform number in [0, 1) of particle `id`.
#[inline]
pub fn uniform(seed: u64, id: u64, k: u64) -> f64 {
    (draw(seed, id, k) >> 11) as f64 / (1u64 << 53) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_draws_are_spread() {
        // Mean of U[0,1) over 10k ids: 0.5 ± 4σ, σ = 1/sqrt(12·10⁴) = 0.0029.
        let m: f64 = (0..10_000).map(|i| uniform(7, i, 0)).sum::<f64>() / 1e4;
        assert!((m - 0.5).abs() < 0.012, "{m}");
    }
}
