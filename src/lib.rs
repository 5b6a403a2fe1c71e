//! rainbake: turn footage of real rain into rain assets, and render physically lit rain
//! over film plates (Wang et al., "Real-time rendering of realistic rain", 2006).
//!
//! The library is the product; the `rainbake` binary is a thin CLI over it, and
//! [`commands`] holds what each of its commands does, as calls a pipeline can make too.
//! Data flows one way (see ARCHITECTURE.md): [`clip`] → [`bake`] → [`pack`] → [`runtime`],
//! with [`light`] holding the physics that both the baker and the runtime share.
//!
//! What the binary, the benches and the tests do not use is `pub(crate)`, and
//! `unreachable_pub` keeps an item of a crate-private module from claiming to be public.

#![warn(unreachable_pub)]

pub mod atomic;
pub mod bake;
pub mod budget;
pub(crate) mod child;
pub mod clip;
pub mod commands;
pub(crate) mod files;
pub mod imageio;
pub mod imageops;
pub mod light;
pub mod pack;
pub mod progress;
pub mod runtime;
