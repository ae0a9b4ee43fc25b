//! Reflection environments (thesis 5.1.2): per surface id, a prefiltered reflection
//! environment R over the sphere of reflected view directions, stored in a dual-paraboloid
//! map ([`map`]) and filled in three steps — partial reconstruction from the reflection
//! pass, hole filling by harmonic interpolation, and a blur along seams between polygons
//! that are far apart in the image.

pub mod confidence;
pub mod despeckle;
pub mod environment;
pub mod gather;
pub mod holefill;
pub mod map;
pub mod partial;
#[cfg(test)]
mod partial_reference;
pub mod pixels;
pub mod regularize;
pub mod shared;
pub mod view_angle;

pub use map::{Face, MapGeometry, SphereMap};
