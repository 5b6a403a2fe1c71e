//! What an image operation reads outside the image.

/// The border rule of an operation: what a tap outside the image reads. Every operation in
/// [`crate::imageops`] has exactly one, named in its documentation (a `BORDER` constant of
/// its module) or, for the Gaussian, given by the caller at the call site.
///
/// ```
/// use rainbake::imageops::Border;
/// // Positions −2, −1 | 0 1 2 3 | 4, 5 of a signal of length 4.
/// let at = |b: Border| (-2..6).map(|p| b.index(p, 4)).collect::<Vec<_>>();
/// let some = |v: &[usize]| v.iter().map(|&i| Some(i)).collect::<Vec<_>>();
/// assert_eq!(at(Border::Replicate), some(&[0, 0, 0, 1, 2, 3, 3, 3]));
/// assert_eq!(at(Border::Reflect101), some(&[2, 1, 0, 1, 2, 3, 2, 1]));
/// assert_eq!(at(Border::Zero)[..2], [None, None]);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Border {
    /// `aaa|abcd|ddd`: the edge sample repeated (OpenCV `BORDER_REPLICATE`, SciPy
    /// `mode="nearest"`).
    Replicate,
    /// `cb|abcd|cb`: mirrored about the edge sample, which is not repeated (OpenCV
    /// `BORDER_REFLECT_101`, its default; SciPy `mode="mirror"`), folded again for windows
    /// wider than the signal.
    Reflect101,
    /// `00|abcd|00`: every tap outside reads 0 (OpenCV `BORDER_CONSTANT` with value 0,
    /// scikit-image `mode="constant"`).
    Zero,
}

impl Border {
    /// The sample that position `p` of a signal of `len` samples reads; `None` where it
    /// reads 0 (only [`Border::Zero`] outside, or an empty signal).
    pub fn index(self, p: i64, len: usize) -> Option<usize> {
        if len == 0 {
            return None;
        }
        let n = len as i64;
        if (0..n).contains(&p) {
            return Some(p as usize);
        }
        match self {
            Border::Replicate => Some(p.clamp(0, n - 1) as usize),
            Border::Reflect101 => Some(reflect_101(p, n)),
            Border::Zero => None,
        }
    }
}

/// `gfedcb|abcdefgh|gfedcba`, repeated for positions more than a signal's length outside.
fn reflect_101(mut p: i64, len: i64) -> usize {
    if len == 1 {
        return 0;
    }
    while p < 0 || p >= len {
        if p < 0 {
            p = -p;
        } else {
            p = 2 * len - 2 - p;
        }
    }
    p as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflect_101_folds_again_past_a_whole_signal() {
        // Length 3 (a b c): period 4 = 2·(3 − 1), position p ≡ 0, 1, 2, 3 (mod 4) reads
        // a, b, c, b; so positions −5..9 read b a b c b a b c b a b c b a.
        let got: Vec<usize> = (-5..9)
            .map(|p| Border::Reflect101.index(p, 3).unwrap())
            .collect();
        assert_eq!(got, [1, 0, 1, 2, 1, 0, 1, 2, 1, 0, 1, 2, 1, 0]);
        // A single sample reads itself everywhere.
        assert_eq!(Border::Reflect101.index(-7, 1), Some(0));
        assert_eq!(Border::Reflect101.index(9, 1), Some(0));
    }

    #[test]
    fn empty_signal_reads_nothing_under_every_rule() {
        for b in [Border::Replicate, Border::Reflect101, Border::Zero] {
            assert_eq!(b.index(0, 0), None);
        }
    }

    #[test]
    fn zero_reads_inside_and_nothing_outside() {
        assert_eq!(Border::Zero.index(0, 5), Some(0));
        assert_eq!(Border::Zero.index(4, 5), Some(4));
        assert_eq!(Border::Zero.index(5, 5), None);
        assert_eq!(Border::Zero.index(-1, 5), None);
    }
}
