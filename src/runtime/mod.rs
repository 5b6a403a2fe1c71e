//! The thin runtime: renders physically lit rain strokes from a pack over plate
//! frames, as a scene file describes (docs/math.md §4, §6, §7).
//!
//! Data flows one way: the scene (`scene`, leaf data) → the simulation (`sim`: camera,
//! drops, wind, rate) → the declared passes and their plan (`setup`, `passes`, over the
//! seam `pass`) → the renderer (`renderer`), on the GPU (`backend` over the device
//! context `gpu`) or in the CPU twins.
//!
//! Per frame t: [`sim::quads`] (a pure function of the seed and t) → colour per drop
//! ([`lighting::Lighting`]) → the stroke pass, on the GPU (`passes/rain/gpu.rs`,
//! `shaders/rain.wgsl`) or its CPU twin (`passes/rain/twin.rs`) → the rain layer
//! composited over the plate with C' = C + c·B (`passes/composite.rs`) → PNG or EXR.
//! Scene effects (docs/math.md §6) are passes around that: the plate passes before,
//! splatters in the layer, fog on the strokes — only those the scene asks for, in the
//! order [`passes`] documents ([`Renderer::plan`] lists them; [`plan`] makes the same
//! plan without rendering).
//!
//! ```no_run
//! use rainbake::runtime::{Device, Renderer, scene::Scene};
//! let pack = rainbake::pack::Pack::load("rain.rainpack".as_ref()).unwrap();
//! let scene = Scene::load("scene.toml".as_ref()).unwrap();
//! let mut r = Renderer::new(&pack, &scene, Device::Cpu).unwrap();
//! let frame = r.render_frame(7).unwrap(); // linear RGB and the rain's own α
//! # let _ = frame;
//! ```

pub(crate) mod backend;
pub(crate) mod error;
pub(crate) mod frames;
pub mod gpu;
pub mod lighting;
pub mod pass;
pub mod passes;
pub(crate) mod plate_chain;
pub(crate) mod preview;
pub(crate) mod renderer;
pub mod scene;
pub(crate) mod setup;
pub mod sim;
pub mod visibility;

pub use error::RuntimeError;
pub use frames::{Format, Frame, load_depth, write_frame};
pub use renderer::{Device, MAX_FRAGMENTS_PER_FRAME, RENDER_BYTES_PER_PIXEL, Renderer};
pub use setup::{environment, plan};
