//! OpenFX: the image effect plugins of `shapecomp.ofx.bundle`.
//!
//! - [`bindings`]: the C API transcribed from the official headers;
//! - [`suites`]: safe wrappers over the host's suites;
//! - [`dispatch`]: the one `mainEntry` body mapping actions to handlers, errors and panics
//!   to a status plus a host message;
//! - [`image`]: host images (signed row bytes, bottom-up) as the library's views;
//! - [`passes`]: the pass clips, frame, cache and reconstruction Reconstruct and Recomposite
//!   share; [`atlas`]: the environments as an image; [`views`]: what Recomposite shows;
//! - one file per node: [`reconstruct`], [`recomposite`], [`emboss`], [`bump`], [`smooth`],
//!   [`matcap`];
//! - `entry`: the plugin table and the exported symbols.
//!
//! `unsafe` is allowed only in the modules that meet the C API: bindings, suites,
//! dispatch, image and entry.
//!
//! The exported symbols are those ofxCore.h names: `OfxGetNumberOfPlugins`,
//! `OfxGetPlugin` and (OFX 1.5, optional for hosts) `OfxSetHost`.
// The C names of the headers are kept (kOfxStatOK, kOfxActionLoad...), also in patterns.
#![allow(non_upper_case_globals)]

pub mod atlas;
#[allow(unsafe_code)]
pub mod bindings;
pub mod bump;
#[allow(unsafe_code)]
pub mod dispatch;
pub mod edit_node;
pub mod emboss;
#[allow(unsafe_code)]
mod entry;
#[allow(unsafe_code)]
pub mod image;
pub mod matcap;
pub mod passes;
pub mod recomposite;
pub mod reconstruct;
pub mod smooth;
#[allow(unsafe_code)]
pub mod suites;
pub mod views;

pub use entry::{OfxGetNumberOfPlugins, OfxGetPlugin, OfxSetHost};

/// The grouping every node appears under in the host's menus.
pub const GROUPING: &str = "Shapecomp";

/// The contexts every node supports: the General context (any number of named input
/// clips). Describing a node in another context answers kOfxStatErrMissingHostFeature.
pub const SUPPORTED_CONTEXTS: &[&str] = &[bindings::kOfxImageEffectContextGeneral];
