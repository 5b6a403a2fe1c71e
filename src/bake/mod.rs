//! The offline baker: from a clip of real rain to an asset pack (math.md §1, §2).

pub mod direction;
pub mod median;
pub mod solve;
pub mod strokes;
pub mod transfer;
