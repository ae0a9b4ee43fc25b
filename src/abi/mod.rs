//! The C ABI: descriptors → safe views, opaque handles, status codes, last error.
//!
//! The header `include/shapecomp.h` is generated from this module by cbindgen (config
//! `cbindgen.toml`, checked by `tests/abi/c_header.rs`; `SHAPECOMP_BLESS=1 cargo test --test abi
//! c_header` rewrites it). This layer only translates host memory into the public Rust API
//! ([`crate::core`]) and back; it holds no numerics.
//!
//! # Conventions (every export follows them)
//!
//! - Names: functions `shapecomp_thing_verb`, types `Shapecomp…`, constants `SHAPECOMP_…`.
//! - Fallible calls return a [`ShapecompStatus`] with a fixed number ([`status`]); results
//!   come back through out-parameters, written only on success. The exceptions are
//!   documented where they occur: the `needed` size of a too-small caller buffer, and the
//!   truncated text of `shapecomp_last_error`.
//! - Each status-returning call clears the calling thread's last error when it starts and
//!   records a message naming the argument, buffer or field when it fails; read it with
//!   `shapecomp_last_error`. Messages are UTF-8.
//! - Enums cross as `uint32_t` fields with `SHAPECOMP_…` constants and are checked: an
//!   unknown value is `SHAPECOMP_STATUS_UNKNOWN_ENUM`, never undefined behaviour.
//! - Images are descriptors (pointer, size, signed row stride in bytes, channels, format),
//!   validated once ([`image`]); bottom-up images use a negative stride. An output must not
//!   overlap an input.
//! - Structs that may grow (frame, camera, options, params) start with
//!   `uint32_t struct_size`; initialize them with their `_default` function, which sets it.
//!   This version accepts exactly its own sizes; a later one will accept older sizes too.
//! - Handles are opaque pointers to immutable, thread-safe values; `_free` accepts NULL.
//!   They are tokens, never reused, not addresses ([`handle`]): a handle used after its
//!   `_free`, freed twice, or never returned by the library is detected (an error naming the
//!   argument, or a recorded message from the void `_free`), never undefined behaviour.
//! - Every export runs inside a panic-catching boundary ([`boundary`]): a Rust panic
//!   becomes `SHAPECOMP_STATUS_PANIC`, never an abort of the host. Do not build this crate
//!   with `panic = "abort"`.
//! - Exports that take pointers are `unsafe extern "C"` with a `# Safety` section stating
//!   what the caller guarantees.
#![allow(unsafe_code)]

pub mod boundary;
pub mod camera;
pub mod edit;
pub mod environments;
pub mod error;
pub mod frame;
pub mod handle;
pub mod image;
pub mod matcap;
pub mod preview;
pub mod recomposite;
pub mod relight;
pub mod status;
pub mod version;

pub use camera::*;
pub use edit::*;
pub use environments::*;
pub use error::{last_error_message, shapecomp_last_error, AbiError, AbiResult};
pub use frame::{
    shapecomp_frame_default, ShapecompFrame, ShapecompNormalSpace, ShapecompShadingForm, SHAPECOMP_NORMAL_SPACE_CAMERA,
    SHAPECOMP_NORMAL_SPACE_WORLD, SHAPECOMP_SHADING_FORM_SPLIT, SHAPECOMP_SHADING_FORM_TOTAL,
};
pub use image::{ShapecompFormat, ShapecompImage, ShapecompMutImage, SHAPECOMP_FORMAT_F32};
pub use matcap::*;
pub use preview::*;
pub use recomposite::*;
pub use relight::*;
pub use status::*;
pub use version::*;
