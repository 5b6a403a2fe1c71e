//! The cube-map table of transfer vectors t_lm(v) (math.md §4). Baked by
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
