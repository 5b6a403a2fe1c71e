//! Rain removed from the frames themselves (docs/math.md §18): the clean plate a moving scene
//! needs, where the static background S is not the frame.

use ndarray::{Array2, Array3, Zip};

/// Above this α a pixel shows too little of what is behind the rain to recover it (the
/// inversion divides the frame's noise by 1 − α: tenfold at 0.9), so it takes the clean
/// plate S there.
pub const MAX_ALPHA: f32 = 0.9;

/// Frame k with its rain removed: `I' = (I − α C) / (1 − α)` (inverting §1's model
/// `I = (1 − α) S' + α C` for what is behind the rain), and S where α > [`MAX_ALPHA`].
/// All three in the values the solver worked on.
///
/// ```
/// use ndarray::{Array2, Array3};
/// let s = Array3::from_elem((1, 1, 3), 0.2f32);
/// let c = [0.9f32; 3];
/// // α = 0.5 over a pixel whose true background is 0.4: I = 0.5·0.4 + 0.5·0.9 = 0.65.
/// let frame = Array3::from_elem((1, 1, 3), 0.65f32);
/// let alpha = Array2::from_elem((1, 1), 0.5f32);
/// let out = rainbake::bake::derain::derain(&frame, &alpha, &s, c);
/// assert!((out[[0, 0, 0]] - 0.4).abs() < 1e-6);
/// ```
pub fn derain(
    frame: &Array3<f32>,
    alpha: &Array2<f32>,
    background: &Array3<f32>,
    color: [f32; 3],
) -> Array3<f32> {
    let mut out = frame.clone();
    Zip::indexed(&mut out).for_each(|(y, x, j), v| {
        let a = alpha[[y, x]];
        *v = if !a.is_finite() || a <= 0.0 {
            frame[[y, x, j]]
        } else if a > MAX_ALPHA {
            background[[y, x, j]]
        } else {
            (frame[[y, x, j]] - a * color[j]) / (1.0 - a)
        };
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dense_rain_takes_the_plate_and_no_rain_keeps_the_frame() {
        let s = Array3::from_elem((1, 3, 3), 0.2f32);
        let f = Array3::from_elem((1, 3, 3), 0.7f32);
        let a = Array2::from_shape_vec((1, 3), vec![0.0, 0.95, f32::NAN]).unwrap();
        let out = derain(&f, &a, &s, [1.0; 3]);
        assert_eq!(out[[0, 0, 1]], 0.7);
        assert_eq!(out[[0, 1, 1]], 0.2);
        assert_eq!(out[[0, 2, 1]], 0.7);
    }
}
