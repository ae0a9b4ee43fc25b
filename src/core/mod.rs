//! Numerics and image logic: safe Rust, no raw pointers, no host types.
//!
//! Data flows one way, in the order of the folders: [`inputs`] ([`frame`] validates and
//! converts the passes, with their [`image`]s and [`camera`]), [`reconstruct`] fits
//! per-id [`environments`] from them ([`diffuse`] on [`qp`] and [`sh`], [`reflection`] maps),
//! and [`recomposite`] (with [`transport`]) turns environments plus an edited normal buffer
//! back into an image. [`edit`] makes edited normal buffers; [`preview`] draws environments.
//! [`matcap`] (thesis chapter 4) decomposes an artist's lit sphere into two environments
//! of the same kind and renders normal buffers from them.

pub mod balance;
pub mod coverage;
pub mod diffuse;
pub mod edit;
pub mod environments;
pub mod error;
pub mod inputs;
pub(crate) mod lane_math;
pub mod matcap;
pub mod preview;
pub mod recomposite;
pub mod reconstruct;
pub mod reflection;
pub mod relight;
#[cfg(test)]
pub(crate) mod test_rng;
pub mod transport;

// The inputs and the diffuse fit's parts, also at their short paths.
pub use diffuse::{qp, sh};
pub use inputs::{camera, frame, image};

pub use error::{Error, Result};
