//! Numerics and image logic: safe Rust, no raw pointers, no host types.
//!
//! Data flows one way: [`frame`] validates and converts the passes, [`diffuse`] (and later
//! the reflection module) reconstructs per-id [`environments`], and [`recomposite`] turns
//! environments plus an edited normal buffer back into an image.

pub mod balance;
pub mod camera;
pub mod diffuse;
pub mod edit;
pub mod environments;
pub mod error;
pub mod frame;
pub mod image;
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
