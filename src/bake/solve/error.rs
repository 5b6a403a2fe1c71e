//! What can be wrong with a solve's input ([`SolveError`]).

/// The paper's minimum: "S and α can be solved as long as the video has more than three
/// frames".
pub const MIN_FRAMES: usize = 4;

/// What can be wrong with the input of [`solve`](super::solve).
#[derive(Debug, thiserror::Error)]
pub enum SolveError {
    #[error(
        "{count} frame(s) given; at least {MIN_FRAMES} are needed (\"S and α can be solved as long as the video has more than three frames\")"
    )]
    TooFewFrames { count: usize },
    #[error("frame {frame} is {}×{}, but frame 0 is {}×{}", got.0, got.1, expected.0, expected.1)]
    SizeMismatch {
        frame: usize,
        expected: (usize, usize),
        got: (usize, usize),
    },
    #[error(
        "frame {frame} has shape (height, width, channels) = {shape:?}; expected a non-empty (h, w, 3) RGB image"
    )]
    BadShape {
        frame: usize,
        shape: (usize, usize, usize),
    },
    #[error("frame {frame}, pixel (x {x}, y {y}), channel {channel} is {value} (not finite)")]
    NonFinite {
        frame: usize,
        x: usize,
        y: usize,
        channel: usize,
        value: f32,
    },
    #[error("solve setting `{name}` = {value} is out of range")]
    BadSetting { name: &'static str, value: f64 },
}
