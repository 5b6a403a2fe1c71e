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
    // Two scans over runs (maximal horizontal stretches of mask pixels), where the flood
    // fill this replaces visited every pixel through random access to its eight
    // neighbours. The first scan finds each row's runs and joins every run to the runs of
    // the row above that touch it (overlapping or diagonal: 8-connectivity) in a
    // union–find whose root is always the smallest run index. Runs are indexed in raster
    // order, so a component's root is its raster-first run, and numbering the roots in
    // index order numbers the components in raster order of their first pixel.
    let (h, w) = mask.dim();
    let mut labels = Array2::<u32>::zeros((h, w));
    if h == 0 || w == 0 {
        return (labels, 0);
    }
    let mask = mask.as_standard_layout();
    let m = mask.as_slice().expect("standard layout");
    // Run r covers columns runs[r].1..runs[r].2 of row runs[r].0 (u32: a label image is
    // u32 already, and a checkerboard has a run for every other pixel).
    let mut runs: Vec<(u32, u32, u32)> = Vec::new();
    let mut parent: Vec<u32> = Vec::new();
    let mut above = 0..0;
    for (y, row) in m.chunks_exact(w).enumerate() {
        let first = runs.len();
        let mut k = above.start;
        let mut x = 0;
        while x < w {
            if !row[x] {
                x += 1;
                continue;
            }
            let x0 = x;
            while x < w && row[x] {
                x += 1;
            }
            let r = runs.len();
            runs.push((y as u32, x0 as u32, x as u32));
            parent.push(r as u32);
            // The runs above that touch columns x0 - 1 ..= x: those ending (exclusive) at
            // or after x0 and starting at or before x. A run above that ends before x0
            // touches none of this row's later runs either, so `k` only moves on.
            while k < above.end && (runs[k].2 as usize) < x0 {
                k += 1;
            }
            let mut j = k;
            while j < above.end && runs[j].1 as usize <= x {
                union(&mut parent, j, r);
                j += 1;
            }
        }
        above = first..runs.len();
    }
    // Second scan: the roots, numbered in index order, and every run written with its
    // root's number.
    let mut number = vec![0u32; runs.len()];
    let mut n = 0u32;
    let out = labels.as_slice_mut().expect("standard layout");
    for (r, &(y, x0, x1)) in runs.iter().enumerate() {
        let (y, x0, x1) = (y as usize, x0 as usize, x1 as usize);
        let root = find(&mut parent, r);
        if root == r {
            n += 1;
            number[r] = n;
        } else {
            number[r] = number[root];
        }
        out[y * w + x0..y * w + x1].fill(number[r]);
    }
    (labels, n)
}

/// The root of run `r`, halving the path on the way.
fn find(parent: &mut [u32], mut r: usize) -> usize {
    while parent[r] as usize != r {
        let up = parent[parent[r] as usize];
        parent[r] = up;
        r = up as usize;
    }
    r
}

/// Joins the sets of runs `a` and `b`, the smaller root becoming the root of both.
fn union(parent: &mut [u32], a: usize, b: usize) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra < rb {
        parent[rb] = ra as u32;
    } else if rb < ra {
        parent[ra] = rb as u32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    /// The independent oracle: a flood fill from each unlabelled mask pixel in raster order
    /// through its eight neighbours, which numbers components by their first pixel by
    /// construction.
    fn flood_fill(mask: &Array2<bool>) -> (Array2<u32>, u32) {
        let (h, w) = mask.dim();
        let mut labels = Array2::<u32>::zeros((h, w));
        let mut next = 0u32;
        let mut stack = Vec::new();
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

    #[test]
    fn runs_give_the_flood_fills_labels_on_random_masks() {
        // Densities from sparse specks to near-full (where long runs merge through
        // diagonals and U-turns), on shapes down to one row and one column.
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut rand = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        for &(h, w) in &[
            (1, 1),
            (1, 17),
            (23, 1),
            (5, 5),
            (31, 47),
            (64, 3),
            (80, 96),
        ] {
            for density in [5u64, 30, 50, 62, 75, 95, 100] {
                let m = Array2::from_shape_fn((h, w), |_| rand() % 100 < density);
                assert_eq!(label_components(&m), flood_fill(&m), "{h}×{w}, {density}%");
                // The transpose, held in column-major order (not the standard layout).
                let t = m.t().to_owned();
                assert!(h == 1 || w == 1 || t.as_slice().is_none());
                assert_eq!(label_components(&t), flood_fill(&t), "transposed {h}×{w}");
            }
        }
        // Structures a random mask rarely makes: a spiral-free staircase joined only
        // through diagonals, and a comb whose teeth join in the last row.
        let stairs = Array2::from_shape_fn((9, 9), |(y, x)| x == y || x == 8 - y);
        assert_eq!(label_components(&stairs), flood_fill(&stairs));
        let comb = Array2::from_shape_fn((6, 11), |(y, x)| y == 5 || x % 2 == 0);
        assert_eq!(label_components(&comb), (comb.mapv(u32::from), 1));
    }

    #[test]
    fn empty_masks_have_no_components() {
        assert_eq!(label_components(&Array2::from_elem((0, 4), true)).1, 0);
        assert_eq!(label_components(&Array2::from_elem((3, 0), true)).1, 0);
        let (l, n) = label_components(&Array2::from_elem((3, 4), false));
        assert_eq!((n, l.sum()), (0, 0));
    }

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
