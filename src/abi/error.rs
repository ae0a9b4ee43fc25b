//! Errors at the C boundary and the per-thread last-error text.
//!
//! [`AbiError`] is the library's [`crate::Error`] plus the conditions that only exist at the
//! boundary. Each maps to one fixed status number ([`AbiError::status`]). The boundary
//! ([`super::boundary::ffi_boundary`]) clears the calling thread's last error when an
//! export starts and records the message when it fails, so after any status-returning call
//! the last error describes *that* call (empty after success).

use super::boundary::ffi_guard;
use super::status::*;
use crate::Error;
use std::cell::RefCell;
use std::ffi::c_char;
use std::fmt;

/// Why an export failed.
#[derive(Debug, Clone, PartialEq)]
pub enum AbiError {
    /// An error of the safe Rust API.
    Core(Error),
    /// A pointer argument (named as in the C prototype) was NULL.
    NullArgument { name: &'static str },
    /// A caller buffer holds `given` elements, `needed` are required.
    BufferTooSmall { name: &'static str, needed: usize, given: usize, unit: &'static str },
    /// An enum value (field or argument `name`) that this library does not know.
    UnknownEnum { name: String, value: u32, expected: &'static str },
    /// The output image overlaps an input image in memory.
    Aliased { output: String, input: &'static str },
    /// A Rust panic caught at the boundary, with its message.
    Panic(String),
}

impl AbiError {
    /// The fixed status number of this error.
    pub fn status(&self) -> ShapecompStatus {
        match self {
            AbiError::Core(e) => match e {
                Error::InvalidBuffer { .. } => SHAPECOMP_STATUS_INVALID_BUFFER,
                Error::SizeMismatch { .. } => SHAPECOMP_STATUS_SIZE_MISMATCH,
                Error::TooFewChannels { .. } => SHAPECOMP_STATUS_TOO_FEW_CHANNELS,
                Error::MissingBuffer { .. } => SHAPECOMP_STATUS_MISSING_BUFFER,
                Error::NonFinite { .. } => SHAPECOMP_STATUS_NON_FINITE,
                Error::InvalidParameter { .. } => SHAPECOMP_STATUS_INVALID_PARAMETER,
                Error::Camera(_) => SHAPECOMP_STATUS_CAMERA,
                Error::Solver(_) => SHAPECOMP_STATUS_SOLVER,
                Error::Io { .. } => SHAPECOMP_STATUS_IO,
                Error::Format(_) => SHAPECOMP_STATUS_FORMAT,
            },
            AbiError::NullArgument { .. } => SHAPECOMP_STATUS_NULL_ARGUMENT,
            AbiError::BufferTooSmall { .. } => SHAPECOMP_STATUS_BUFFER_TOO_SMALL,
            AbiError::UnknownEnum { .. } => SHAPECOMP_STATUS_UNKNOWN_ENUM,
            AbiError::Aliased { .. } => SHAPECOMP_STATUS_ALIASED_BUFFER,
            AbiError::Panic(_) => SHAPECOMP_STATUS_PANIC,
        }
    }

    /// Shorthand for an invalid-buffer error of the core type.
    pub fn invalid_buffer(buffer: &str, reason: impl Into<String>) -> Self {
        AbiError::Core(Error::invalid_buffer(buffer, reason))
    }

    /// Shorthand for an invalid-parameter error of the core type.
    pub fn invalid_parameter(name: &str, reason: impl Into<String>) -> Self {
        AbiError::Core(Error::invalid_parameter(name, reason))
    }
}

impl From<Error> for AbiError {
    fn from(e: Error) -> Self {
        AbiError::Core(e)
    }
}

impl fmt::Display for AbiError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            AbiError::Core(e) => e.fmt(f),
            AbiError::NullArgument { name } => write!(f, "argument '{name}' is NULL"),
            AbiError::BufferTooSmall { name, needed, given, unit } => {
                write!(f, "buffer '{name}' holds {given} {unit}, {needed} needed")
            }
            AbiError::UnknownEnum { name, value, expected } => {
                write!(f, "'{name}' has unknown value {value} (expected {expected})")
            }
            AbiError::Aliased { output, input } => write!(
                f,
                "buffer '{output}' overlaps input buffer '{input}' in memory (in-place processing is not supported)"
            ),
            AbiError::Panic(m) => write!(f, "internal error (Rust panic, please report): {m}"),
        }
    }
}

impl std::error::Error for AbiError {}

/// Result alias of the boundary.
pub type AbiResult<T> = Result<T, AbiError>;

thread_local! {
    /// The message of the most recent failed status-returning call on this thread; empty
    /// when that call succeeded. Never holds a NUL byte.
    static LAST_ERROR: RefCell<String> = const { RefCell::new(String::new()) };
}

/// Replaces the calling thread's last error (NUL bytes become `?` so the C copy is whole).
pub(crate) fn set_last_error(message: &str) {
    let clean = message.replace('\0', "?");
    // `try_with` fails only while the thread is being torn down; nothing can read it then.
    let _ = LAST_ERROR.try_with(|e| {
        if let Ok(mut e) = e.try_borrow_mut() {
            *e = clean;
        }
    });
}

/// Clears the calling thread's last error.
pub(crate) fn clear_last_error() {
    let _ = LAST_ERROR.try_with(|e| {
        if let Ok(mut e) = e.try_borrow_mut() {
            e.clear();
        }
    });
}

/// The calling thread's last error, as Rust sees it (for tests and Rust callers).
pub fn last_error_message() -> String {
    LAST_ERROR.try_with(|e| e.try_borrow().map(|s| s.clone()).unwrap_or_default()).unwrap_or_default()
}

/// Copies the message of the most recent failed call on the calling thread into `buf`, as
/// UTF-8 text with a terminating NUL. The message is empty when that call succeeded.
///
/// `needed`, if not NULL, always receives the size in bytes of the whole message including
/// its NUL. When `len` is at least that size the whole message is copied and the result is
/// `SHAPECOMP_STATUS_OK`. Otherwise, like `snprintf`, the longest prefix that fits (cut at a
/// UTF-8 character boundary) is copied and NUL-terminated if `len > 0`, and the result is
/// `SHAPECOMP_STATUS_BUFFER_TOO_SMALL` — the one export that writes part of an output on
/// failure, so that a fixed-size diagnostic buffer always holds readable text. `buf` may be
/// NULL only when `len` is 0 (a size query). This call does not change the last error.
///
/// # Safety
///
/// `buf` must be NULL or valid for writes of `len` bytes; `needed` must be NULL or point
/// to a writable `size_t`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_last_error(buf: *mut c_char, len: usize, needed: *mut usize) -> ShapecompStatus {
    ffi_guard(SHAPECOMP_STATUS_PANIC, || {
        if buf.is_null() && len > 0 {
            return SHAPECOMP_STATUS_NULL_ARGUMENT;
        }
        let message = last_error_message();
        let bytes = message.as_bytes();
        if !needed.is_null() {
            // SAFETY: the caller guarantees `needed` is NULL or writable; it is not NULL.
            unsafe { needed.write_unaligned(bytes.len() + 1) };
        }
        if len == 0 {
            // Not even the NUL fits.
            return SHAPECOMP_STATUS_BUFFER_TOO_SMALL;
        }
        let fits = bytes.len() < len;
        let mut n = bytes.len().min(len - 1);
        while !message.is_char_boundary(n) {
            n -= 1;
        }
        // SAFETY: `buf` is valid for `len` bytes and `n + 1 <= len`; the source is a
        // distinct Rust allocation, so the ranges do not overlap.
        unsafe {
            std::ptr::copy_nonoverlapping(bytes.as_ptr(), buf.cast::<u8>(), n);
            buf.add(n).write(0);
        }
        if fits {
            SHAPECOMP_STATUS_OK
        } else {
            SHAPECOMP_STATUS_BUFFER_TOO_SMALL
        }
    })
}
