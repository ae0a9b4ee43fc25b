//! shapecomp: change the apparent shape of rendered objects at the compositing stage.
//!
//! From the shading passes (diffuse, reflection) and auxiliary passes (normals, object ids,
//! occlusion) of a rendered frame, shapecomp reconstructs per object the lighting baked into
//! the passes — a prefiltered diffuse environment in spherical harmonics — and reshades an
//! edited normal buffer, recombining the result with the original passes so that untouched
//! pixels come back bit for bit.
//!
//! Layout: [`core`] holds all numerics (safe Rust); [`io`] reads and writes EXR/PNG files
//! and maps renderer channel names onto the inputs; [`abi`] is the C ABI; [`ofx`] the
//! OpenFX plug-in; [`host_memory`] views the images of either host.
#![deny(unsafe_code)]
#![warn(clippy::undocumented_unsafe_blocks)]

pub mod abi;
pub mod core;
#[allow(unsafe_code)]
pub mod host_memory;
pub mod io;
pub mod ofx;

pub use crate::core::error::{Error, Result};
