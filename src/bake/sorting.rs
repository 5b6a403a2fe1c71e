//! Sorting a few samples per pixel (the temporal median's, the noise model's and the robust
//! background's ≤ 32 frames): `f32::total_cmp`'s order as unsigned integers
//! ([`order_key`]), and a sorting network that sorts eight pixels' samples side by side
//! ([`Network`]), branch-free. Any exact sort by `total_cmp` gives the same sequence of
//! values, so callers get the bits a `sort_unstable_by(total_cmp)` or
//! `select_nth_unstable_by(total_cmp)` would give them.

/// The pixels a [`Network`] sorts at once (one AVX2 register of u32).
pub(crate) const LANES: usize = 8;

/// `f32::total_cmp`'s order as an unsigned integer: `order_key(a) < order_key(b)` exactly
/// when `a.total_cmp(&b)` is `Less`. [`from_order_key`] inverts it.
#[inline]
pub(crate) fn order_key(v: f32) -> u32 {
    let b = v.to_bits();
    (b ^ ((((b as i32) >> 31) as u32) >> 1)) ^ 0x8000_0000
}

/// The f32 whose [`order_key`] is `k`.
#[inline]
pub(crate) fn from_order_key(k: u32) -> f32 {
    let t = k ^ 0x8000_0000;
    f32::from_bits(t ^ ((((t as i32) >> 31) as u32) >> 1))
}

/// Batcher's odd–even merge sort for n ≤ 32 keys (built for the next power of two, with
/// the comparators that only touch the absent keys, which would sort as +∞, left out).
pub(crate) struct Network {
    pairs: Vec<(u8, u8)>,
    n: usize,
}

impl Network {
    /// The network for `n` keys; None when n is 0 or above 32.
    pub(crate) fn new(n: usize) -> Option<Network> {
        if n == 0 || n > 32 {
            return None;
        }
        let size = n.next_power_of_two();
        let mut pairs = Vec::new();
        let mut p = 1;
        while p < size {
            let mut k = p;
            while k >= 1 {
                let mut j = k % p;
                while j + k < size {
                    for i in 0..k.min(size - j - k) {
                        let (a, b) = (i + j, i + j + k);
                        if a / (2 * p) == b / (2 * p) && b < n {
                            pairs.push((a as u8, b as u8));
                        }
                    }
                    j += 2 * k;
                }
                k /= 2;
            }
            p *= 2;
        }
        Some(Network { pairs, n })
    }

    /// Sorts each lane of `keys[..n]` (key r of lane l is `keys[r][l]`) ascending.
    pub(crate) fn sort(&self, keys: &mut [[u32; LANES]]) {
        let keys = &mut keys[..self.n];
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 was detected on this processor.
            unsafe { sort_avx2(&self.pairs, keys) };
            return;
        }
        sort_lanes(&self.pairs, keys);
    }

    /// [`Network::sort`] for u64 keys (a sort key in the high half and a payload the order
    /// breaks ties by in the low half: the robust background's votes). Every exact sort of
    /// u64 gives the same sequence, so this is `sort_unstable`'s.
    pub(crate) fn sort_u64(&self, keys: &mut [[u64; LANES]]) {
        let keys = &mut keys[..self.n];
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 was detected on this processor.
            unsafe { sort_avx2_u64(&self.pairs, keys) };
            return;
        }
        sort_lanes(&self.pairs, keys);
    }
}

/// [`sort_lanes`] built for AVX2 (each comparator one vpminud and one vpmaxud).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sort_avx2(pairs: &[(u8, u8)], keys: &mut [[u32; LANES]]) {
    sort_lanes(pairs, keys)
}

/// [`sort_lanes`] on u64 keys, built for AVX2 (compares and blends; AVX2 has no u64 min).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sort_avx2_u64(pairs: &[(u8, u8)], keys: &mut [[u64; LANES]]) {
    sort_lanes(pairs, keys)
}

#[inline(always)]
fn sort_lanes<T: Copy + Ord + Default>(pairs: &[(u8, u8)], keys: &mut [[T; LANES]]) {
    for &(a, b) in pairs {
        let (x, y) = (keys[a as usize], keys[b as usize]);
        let mut lo = [T::default(); LANES];
        let mut hi = [T::default(); LANES];
        for l in 0..LANES {
            lo[l] = x[l].min(y[l]);
            hi[l] = x[l].max(y[l]);
        }
        keys[a as usize] = lo;
        keys[b as usize] = hi;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every lane comes out as `sort_unstable_by(total_cmp)` sorts it, for every n ≤ 32,
    /// on values with repeats, both zeros, negatives and infinities.
    #[test]
    fn network_sorts_like_total_cmp() {
        let mut state = 99u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as u32
        };
        let pool = [
            -0.0f32,
            0.0,
            1.5,
            -2.25,
            f32::INFINITY,
            f32::NEG_INFINITY,
            0.125,
            7.0,
        ];
        for n in 1..=32 {
            let net = Network::new(n).unwrap();
            for _ in 0..50 {
                let vals: Vec<[f32; LANES]> = (0..n)
                    .map(|_| {
                        std::array::from_fn(|_| match next() % 3 {
                            0 => pool[(next() % 8) as usize],
                            _ => (next() % 2000) as f32 / 7.0 - 140.0,
                        })
                    })
                    .collect();
                let mut keys: Vec<[u32; LANES]> = vals.iter().map(|r| r.map(order_key)).collect();
                net.sort(&mut keys);
                for l in 0..LANES {
                    let mut want: Vec<f32> = vals.iter().map(|r| r[l]).collect();
                    want.sort_unstable_by(|a, b| a.total_cmp(b));
                    let got: Vec<u32> = keys
                        .iter()
                        .map(|r| from_order_key(r[l]).to_bits())
                        .collect();
                    let want: Vec<u32> = want.iter().map(|v| v.to_bits()).collect();
                    assert_eq!(got, want, "n = {n}");
                }
            }
        }
        assert!(Network::new(0).is_none() && Network::new(33).is_none());
    }
}
