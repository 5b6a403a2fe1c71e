//! The simulation: what the scene's numbers mean in motion. It reads the scene (never the
//! other way round) and knows nothing of passes or devices; the renderer and the passes
//! read it.
//!
//! - `camera.rs`: the virtual camera (intrinsics, pose, shutter, the thin lens of depth of
//!   field);
//! - `rate.rs`: terminal velocity, Marshall–Palmer, the particle volume and the drop count;
//! - `random.rs`: the counter-based random numbers every draw comes from;
//! - `wind.rs`: `[effects.wind]`, the gusting wind (its table in `wind/table.rs`);
//! - `drops.rs`: the rain and its particles, a pure function of (seed, frame);
//! - `strokes.rs`: particles projected to stroke quads (length, width, α, depth of field)
//!   and the far-to-near draw list;
//! - `quad.rs`: a stroke on screen and how a pixel samples it.
//!
//! The names below are re-exported here for the renderer, tests and benchmarks.

pub(crate) mod camera;
pub(crate) mod drops;
pub(crate) mod quad;
pub(crate) mod random;
pub(crate) mod rate;
pub(crate) mod strokes;
pub(crate) mod wind;

pub use camera::{Camera, Lens, Opacity, apply};
pub use drops::{Particle, Rain, particle, particles};
pub use quad::{Quad, quad_alpha, quad_bounds, sample_matte};
pub use random::{draw, splitmix64, uniform};
pub use rate::{
    MP_N0, Volume, check_drop_count, mp_density, mp_lambda, terminal_velocity,
    truncated_exp_quantile,
};
pub use strokes::{
    EXACT_COVERAGE_WIDTH_PX, MIN_WIDTH_PX, StrokeShape, matte_support, project, project_onto,
    quads, stroke_shapes,
};
pub use wind::Wind;
