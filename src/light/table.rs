//! The cube-map table of transfer vectors t_lm(v) (docs/math.md §4). Baked by
//! `bake::transfer`, stored in `light.bin`, looked up by the runtime.

use serde::{Deserialize, Serialize};

/// Transfer vectors on a cube map: 6 faces × resolution² texels × bands² f32.
/// Layout: `data[((face * res + row) * res + col) * bands² + k]`, k = l(l+1)+m.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct TransferTable {
    pub resolution: u32,
    pub bands: u32,
    pub data: Vec<f32>,
}

impl TransferTable {
    /// Number of f32 a table of this shape holds, or None on overflow.
    pub fn expected_len(resolution: u32, bands: u32) -> Option<usize> {
        6usize
            .checked_mul(resolution as usize)?
            .checked_mul(resolution as usize)?
            .checked_mul((bands as usize).checked_mul(bands as usize)?)
    }
}

/// Face order of the cube map, as in WebGPU/Vulkan/D3D cube textures: +X, −X, +Y, −Y, +Z, −Z.
///
/// Orientation (also the GPU convention): for a direction with major axis `ma`, the face
/// coordinates are `u = (sc/|ma| + 1)/2` (towards increasing column) and
/// `v = (tc/|ma| + 1)/2` (towards increasing row) with
///
/// | face | ma | sc | tc |
/// |------|----|----|----|
/// | 0 +X | x  | −z | −y |
/// | 1 −X | x  | +z | −y |
/// | 2 +Y | y  | +x | +z |
/// | 3 −Y | y  | +x | −z |
/// | 4 +Z | z  | +x | −y |
/// | 5 −Z | z  | −x | −y |
///
/// Texel (row, col) of a face covers `u ∈ [col/res, (col+1)/res)`, `v ∈ [row/res, (row+1)/res)`;
/// its centre is at `(col + ½)/res`, `(row + ½)/res`. Ties between axes of equal magnitude
/// go to x, then y, then z.
pub const FACE_NAMES: [&str; 6] = ["+X", "-X", "+Y", "-Y", "+Z", "-Z"];

/// Face and face coordinates (u, v) ∈ [0, 1]² of a direction (any length but zero; zero
/// or non-finite is taken as +Z). See [`FACE_NAMES`] for the convention.
pub fn cube_face_uv(d: [f64; 3]) -> (usize, f64, f64) {
    let [x, y, z] = d;
    let (ax, ay, az) = (x.abs(), y.abs(), z.abs());
    if !(ax.is_finite() && ay.is_finite() && az.is_finite())
        || (ax == 0.0 && ay == 0.0 && az == 0.0)
    {
        return (4, 0.5, 0.5);
    }
    let (face, sc, tc, ma) = if ax >= ay && ax >= az {
        if x > 0.0 {
            (0, -z, -y, ax)
        } else {
            (1, z, -y, ax)
        }
    } else if ay >= az {
        if y > 0.0 {
            (2, x, z, ay)
        } else {
            (3, x, -z, ay)
        }
    } else if z > 0.0 {
        (4, x, -y, az)
    } else {
        (5, -x, -y, az)
    };
    (face, 0.5 * (sc / ma + 1.0), 0.5 * (tc / ma + 1.0))
}

/// The unnormalised direction of face coordinates (sc, tc) ∈ [−1, 1]² (values outside
/// extend the face's plane beyond its edges).
fn face_point(face: usize, sc: f64, tc: f64) -> [f64; 3] {
    match face {
        0 => [1.0, -tc, -sc],
        1 => [-1.0, -tc, sc],
        2 => [sc, 1.0, tc],
        3 => [sc, -1.0, -tc],
        4 => [sc, -tc, 1.0],
        _ => [-sc, -tc, -1.0],
    }
}

/// Unit direction through face coordinates (u, v) ∈ [0, 1]².
pub fn cube_direction(face: usize, u: f64, v: f64) -> [f64; 3] {
    let d = face_point(face, 2.0 * u - 1.0, 2.0 * v - 1.0);
    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    [d[0] / len, d[1] / len, d[2] / len]
}

/// Unit direction through the centre of texel (face, row, col) of a `resolution`² face.
pub fn texel_center_direction(resolution: u32, face: usize, row: usize, col: usize) -> [f64; 3] {
    let r = resolution as f64;
    cube_direction(face, (col as f64 + 0.5) / r, (row as f64 + 0.5) / r)
}

impl TransferTable {
    /// Coefficients per texel (bands²).
    pub fn coefficients(&self) -> usize {
        (self.bands as usize) * (self.bands as usize)
    }

    /// Unit direction through the centre of texel (face, row, col).
    pub fn texel_direction(&self, face: usize, row: usize, col: usize) -> [f64; 3] {
        texel_center_direction(self.resolution, face, row, col)
    }

    /// The texel (face, row, col) whose square contains `dir`.
    pub fn direction_to_texel(&self, dir: [f64; 3]) -> (usize, usize, usize) {
        let (face, u, v) = cube_face_uv(dir);
        let res = self.resolution.max(1) as usize;
        let cell = |t: f64| ((t * res as f64).floor().max(0.0) as usize).min(res - 1);
        (face, cell(v), cell(u))
    }

    /// The coefficients stored at one texel.
    ///
    /// # Panics
    /// If the indices are out of range or the table is shorter than its shape says.
    pub fn texel(&self, face: usize, row: usize, col: usize) -> &[f32] {
        let nc = self.coefficients();
        let res = self.resolution as usize;
        let o = ((face * res + row) * res + col) * nc;
        &self.data[o..o + nc]
    }

    /// Interpolated transfer vector for direction `dir` into `out[..bands²]`: bilinear
    /// between the four nearest texel centres of the face. Near an edge, a tap that falls
    /// off the face takes the value at its centre extended onto the face's plane, read
    /// bilinearly (clamp-to-edge) from the neighbouring face that holds that direction, so
    /// interpolation runs across seams instead of clamping; the diagonal tap off a cube
    /// corner (where three faces meet) is extrapolated from its two neighbours. A zero or non-finite `dir` reads as +Z.
    ///
    /// # Panics
    /// If `out` is shorter than bands², or the table does not pass [`Self::validate`]'s
    /// length check.
    pub fn lookup(&self, dir: [f32; 3], out: &mut [f32]) {
        let nc = self.coefficients();
        let out = &mut out[..nc];
        out.fill(0.0);
        let res = self.resolution as i64;
        if res == 0 || nc == 0 {
            return;
        }
        let d = [dir[0] as f64, dir[1] as f64, dir[2] as f64];
        let (face, u, v) = cube_face_uv(d);
        let x = u * res as f64 - 0.5;
        let y = v * res as f64 - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let taps = [
            (x0, y0, (1.0 - fx) * (1.0 - fy)),
            (x0 + 1, y0, fx * (1.0 - fy)),
            (x0, y0 + 1, (1.0 - fx) * fy),
            (x0 + 1, y0 + 1, fx * fy),
        ];
        for (cx, cy, w) in taps {
            if w == 0.0 {
                continue;
            }
            let (inx, iny) = ((0..res).contains(&cx), (0..res).contains(&cy));
            if inx && iny {
                let w = w as f32;
                for (o, t) in out
                    .iter_mut()
                    .zip(self.texel(face, cy as usize, cx as usize))
                {
                    *o += w * t;
                }
            } else if inx || iny {
                self.accumulate_off_face(face, cx, cy, w as f32, out);
            } else {
                // Diagonal tap off a corner, where only three faces meet: extrapolate
                // f(c + e1 + e2) ≈ f(c + e1) + f(c + e2) − f(c), still second order.
                let (ix, iy) = (cx.clamp(0, res - 1), cy.clamp(0, res - 1));
                let w = w as f32;
                self.accumulate_off_face(face, cx, iy, w, out);
                self.accumulate_off_face(face, ix, cy, w, out);
                for (o, t) in out
                    .iter_mut()
                    .zip(self.texel(face, iy as usize, ix as usize))
                {
                    *o -= w * t;
                }
            }
        }
    }

    /// The table with a one-texel border around every face, for a branch-free lookup on
    /// the GPU (`shaders/rain.wgsl` `table_color`): each face becomes (res + 2)² texels,
    /// layout `[((face * (res + 2) + row + 1) * (res + 2) + col + 1) * bands² + k]`, and
    /// border texel (col, row) ∈ {−1, res} holds exactly what [`Self::lookup`] adds per
    /// unit weight for that tap: the off-face value on an edge, the corner extrapolation
    /// f(c + e1) + f(c + e2) − f(c) on a corner. Plain bilinear between the four nearest
    /// texel centres of the bordered face then equals `lookup` everywhere, seams and
    /// corners included, up to f32 rounding. Empty when the table is empty.
    pub fn bordered(&self) -> Vec<f32> {
        let nc = self.coefficients();
        let res = self.resolution as i64;
        if res == 0 || nc == 0 {
            return Vec::new();
        }
        let n = (res + 2) as usize;
        let mut out = vec![0.0f32; 6 * n * n * nc];
        let mut tap = vec![0.0f32; nc];
        for face in 0..6 {
            for cy in -1..=res {
                for cx in -1..=res {
                    tap.fill(0.0);
                    let (inx, iny) = ((0..res).contains(&cx), (0..res).contains(&cy));
                    if inx && iny {
                        tap.copy_from_slice(self.texel(face, cy as usize, cx as usize));
                    } else if inx || iny {
                        self.accumulate_off_face(face, cx, cy, 1.0, &mut tap);
                    } else {
                        let (ix, iy) = (cx.clamp(0, res - 1), cy.clamp(0, res - 1));
                        self.accumulate_off_face(face, cx, iy, 1.0, &mut tap);
                        self.accumulate_off_face(face, ix, cy, 1.0, &mut tap);
                        for (o, t) in tap
                            .iter_mut()
                            .zip(self.texel(face, iy as usize, ix as usize))
                        {
                            *o -= t;
                        }
                    }
                    let o = ((face * n + (cy + 1) as usize) * n + (cx + 1) as usize) * nc;
                    out[o..o + nc].copy_from_slice(&tap);
                }
            }
        }
        out
    }

    /// Adds `weight ×` the value of the off-face tap (cx, cy) of `face`: the tap's centre
    /// extended onto the face's plane, read bilinearly (clamped) from the face that holds
    /// that direction. Second-order accurate across a seam.
    fn accumulate_off_face(&self, face: usize, cx: i64, cy: i64, weight: f32, out: &mut [f32]) {
        let res = self.resolution as f64;
        let sc = 2.0 * (cx as f64 + 0.5) / res - 1.0;
        let tc = 2.0 * (cy as f64 + 0.5) / res - 1.0;
        let (f2, u2, v2) = cube_face_uv(face_point(face, sc, tc));
        self.accumulate_clamped(f2, u2, v2, weight, out);
    }

    /// Adds `weight ×` the clamp-to-edge bilinear sample of one face at (u, v) to `out`.
    fn accumulate_clamped(&self, face: usize, u: f64, v: f64, weight: f32, out: &mut [f32]) {
        let res = self.resolution as usize;
        let hi = (res - 1) as f64;
        let x = (u * res as f64 - 0.5).clamp(0.0, hi);
        let y = (v * res as f64 - 0.5).clamp(0.0, hi);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(res - 1), (y0 + 1).min(res - 1));
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        for (c, r, w) in [
            (x0, y0, (1.0 - fx) * (1.0 - fy)),
            (x1, y0, fx * (1.0 - fy)),
            (x0, y1, (1.0 - fx) * fy),
            (x1, y1, fx * fy),
        ] {
            let w = w * weight;
            if w == 0.0 {
                continue;
            }
            for (o, t) in out.iter_mut().zip(self.texel(face, r, c)) {
                *o += w * t;
            }
        }
    }

    /// Checks the shape and values: resolution and bands non-zero, `data.len()` equal to
    /// [`Self::expected_len`], every value finite.
    pub fn validate(&self) -> Result<(), String> {
        if self.resolution == 0 || self.bands == 0 {
            return Err(format!(
                "transfer table has resolution {} and {} bands; both must be at least 1",
                self.resolution, self.bands
            ));
        }
        let want = Self::expected_len(self.resolution, self.bands).ok_or_else(|| {
            format!(
                "transfer table shape {}²×6×{}² overflows",
                self.resolution, self.bands
            )
        })?;
        if self.data.len() != want {
            return Err(format!(
                "transfer table holds {} values; a {}×{} face, {}-band table needs {}",
                self.data.len(),
                self.resolution,
                self.resolution,
                self.bands,
                want
            ));
        }
        if let Some(i) = self.data.iter().position(|v| !v.is_finite()) {
            return Err(format!(
                "transfer table value {i} is {} (not finite)",
                self.data[i]
            ));
        }
        Ok(())
    }
}
