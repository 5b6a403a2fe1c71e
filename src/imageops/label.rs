//! Connected-component labelling of a binary mask.

use ndarray::Array2;

use super::border::Border;

/// The border rule of [`label_components`]: outside the image is background (it joins
/// nothing).
pub const BORDER: Border = Border::Zero;

/// Connected components of `mask` with 8-connectivity. Returns the label image (0 =
/// background, components 1..=n numbered in raster order of their first pixel) and n.
/// The partition equals `skimage.measure.label(mask, connectivity=2)`.
///
/// ```
/// use ndarray::array;
/// use rainbake::imageops::label::label_components;
/// let m = array![[true, false, false], [false, true, false], [false, false, false], [true, true, false]];
/// let (labels, n) = label_components(&m);
/// assert_eq!(n, 2);
/// assert_eq!(labels[[1, 1]], 1);
/// assert_eq!(labels[[3, 0]], 2);
/// ```
pub fn label_components(mask: &Array2<bool>) -> (Array2<u32>, u32) {
    let (h, w) = mask.dim();
    let mut labels = Array2::<u32>::zeros((h, w));
    let mut next = 0u32;
    let mut stack: Vec<(usize, usize)> = Vec::new();
    for y in 0..h {
        for x in 0..w {
            if !mask[[y, x]] || labels[[y, x]] != 0 {
                continue;
            }
            next += 1;
            labels[[y, x]] = next;
            stack.push((y, x));
            while let Some((cy, cx)) = stack.pop() {
                for ny in cy.saturating_sub(1)..=(cy + 1).min(h - 1) {
                    for nx in cx.saturating_sub(1)..=(cx + 1).min(w - 1) {
                        if mask[[ny, nx]] && labels[[ny, nx]] == 0 {
                            labels[[ny, nx]] = next;
                            stack.push((ny, nx));
                        }
                    }
                }
            }
        }
    }
    (labels, next)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn diagonal_neighbours_join_and_labels_follow_raster_order() {
        // Two blobs; the second starts further left but lower, so it is numbered second.
        // The diagonal step at (1, 3) → (2, 4) joins under 8-connectivity.
        let m = array![
            [false, false, false, true, false],
            [false, false, false, true, false],
            [true, false, false, false, true],
            [true, true, false, false, false],
        ];
        let (l, n) = label_components(&m);
        assert_eq!(n, 2);
        assert_eq!(
            l,
            array![
                [0u32, 0, 0, 1, 0],
                [0, 0, 0, 1, 0],
                [2, 0, 0, 0, 1],
                [2, 2, 0, 0, 0]
            ]
        );
    }

    #[test]
    fn components_touching_opposite_edges_stay_apart() {
        // Outside is background: the left and right columns do not wrap into one component.
        let m = array![[true, false, true], [true, false, true]];
        let (l, n) = label_components(&m);
        assert_eq!(n, 2);
        assert_eq!(l, array![[1u32, 0, 2], [1, 0, 2]]);
    }

    #[test]
    fn a_u_shape_is_one_component_numbered_by_its_first_pixel() {
        // The arms meet only in the bottom row, after both have started: still one label.
        let m = array![[true, false, true], [true, false, true], [true, true, true]];
        let (l, n) = label_components(&m);
        assert_eq!(n, 1);
        assert!(l.iter().zip(m.iter()).all(|(&l, &m)| (l == 1) == m));
    }
}
