//! Library and ABI versions.
//!
//! `SHAPECOMP_ABI_VERSION` is the version of the C interface the header describes. It
//! changes only when an existing declaration changes incompatibly (a struct's layout, a
//! function's signature, the meaning of a status); additions (new functions, new status
//! numbers, new enum values) keep it. A host that loads the library at run time compares
//! `shapecomp_abi_version()` with the header's constant.

use super::boundary::ffi_guard;
use std::ffi::c_char;

/// Version of the C interface declared by this header.
pub const SHAPECOMP_ABI_VERSION: u32 = 1;

const VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "\0");

/// The library version (for example `"0.1.0"`, the crate's version) as a static NUL-terminated
/// string. Never NULL; the string must not be freed.
#[no_mangle]
pub extern "C" fn shapecomp_version() -> *const c_char {
    ffi_guard(VERSION.as_ptr().cast(), || VERSION.as_ptr().cast())
}

/// The `SHAPECOMP_ABI_VERSION` the library was built with.
#[no_mangle]
pub extern "C" fn shapecomp_abi_version() -> u32 {
    ffi_guard(SHAPECOMP_ABI_VERSION, || SHAPECOMP_ABI_VERSION)
}
