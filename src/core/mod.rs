//! Numerics and image logic: safe Rust, no raw pointers, no host types.
//!
//! Data flows one way: [`frame`] validates and converts the passes, [`reconstruct`] fits
//! per-id [`environments`] from them ([`diffuse`] on [`qp`] and [`sh`], [`reflection`] maps),
//! and [`recomposite`] (with [`transport`]) turns environments plus an edited normal buffer
//! back into an image. [`edit`] makes edited normal buffers; [`preview`] draws environments.

pub mod balance;
pub mod camera;
pub mod diffuse;
pub mod edit;
pub mod environments;
pub mod error;
pub mod frame;
pub mod image;
pub(crate) mod lane_math;
pub mod preview;
pub mod qp;
pub mod recomposite;
pub mod reconstruct;
pub mod reflection;
pub mod sh;
#[cfg(test)]
pub(crate) mod test_rng;
pub mod transport;

pub use error::{Error, Result};
