//! What a frame is made of: images and views of host or file memory ([`image`]), the
//! camera that gives each pixel its view vector ([`camera`]), and the passes validated and
//! converted into one frame ([`frame`]), the input of every later stage.

pub mod camera;
pub mod frame;
pub mod image;
