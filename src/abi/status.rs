//! Status codes: what every fallible export returns.
//!
//! The numbers are part of the ABI: once published a number keeps its meaning forever and
//! is never reused, even if the condition it names disappears. New conditions get new
//! numbers at the end. `SHAPECOMP_STATUS_OK` is 0 so that `if (status)` tests for failure.
//!
//! Codes 2–11 mirror the variants of [`crate::Error`] one to one; the others are conditions
//! that only exist at the C boundary (a NULL pointer, an unknown enum value, a caller
//! buffer that is too small, aliased buffers, a caught panic). The human-readable detail of
//! the most recent failure on the calling thread is available from
//! [`shapecomp_last_error`](super::error::shapecomp_last_error).

use super::boundary::ffi_guard;
use std::ffi::c_char;

/// The result of a fallible call: one of the `SHAPECOMP_STATUS_*` numbers.
pub type ShapecompStatus = u32;

/// Success. Out-parameters have been written.
pub const SHAPECOMP_STATUS_OK: ShapecompStatus = 0;
/// A pointer argument that must not be NULL was NULL.
pub const SHAPECOMP_STATUS_NULL_ARGUMENT: ShapecompStatus = 1;
/// An image descriptor cannot describe an image: NULL data with non-zero fields, zero
/// size or channels, a byte extent that overflows, a row stride that is not a multiple of
/// 4 or smaller than a row, misaligned data.
pub const SHAPECOMP_STATUS_INVALID_BUFFER: ShapecompStatus = 2;
/// Two buffers that must cover the same pixels do not.
pub const SHAPECOMP_STATUS_SIZE_MISMATCH: ShapecompStatus = 3;
/// A buffer has fewer channels than its role needs.
pub const SHAPECOMP_STATUS_TOO_FEW_CHANNELS: ShapecompStatus = 4;
/// A buffer the operation needs was absent.
pub const SHAPECOMP_STATUS_MISSING_BUFFER: ShapecompStatus = 5;
/// A value that must be finite is NaN or infinite.
pub const SHAPECOMP_STATUS_NON_FINITE: ShapecompStatus = 6;
/// An option or parameter is out of its valid range (including a wrong `struct_size`).
pub const SHAPECOMP_STATUS_INVALID_PARAMETER: ShapecompStatus = 7;
/// The camera description is incomplete or inconsistent with the frame.
pub const SHAPECOMP_STATUS_CAMERA: ShapecompStatus = 8;
/// A numerical solve failed.
pub const SHAPECOMP_STATUS_SOLVER: ShapecompStatus = 9;
/// Reading or writing a file failed.
pub const SHAPECOMP_STATUS_IO: ShapecompStatus = 10;
/// A file or channel layout does not match what was expected.
pub const SHAPECOMP_STATUS_FORMAT: ShapecompStatus = 11;
/// A caller buffer is too small; the size needed has been written to the `needed`
/// out-parameter where the function has one.
pub const SHAPECOMP_STATUS_BUFFER_TOO_SMALL: ShapecompStatus = 12;
/// An enum field or argument holds a value this library does not know.
pub const SHAPECOMP_STATUS_UNKNOWN_ENUM: ShapecompStatus = 13;
/// The output image overlaps an input image in memory (in-place processing is not
/// supported).
pub const SHAPECOMP_STATUS_ALIASED_BUFFER: ShapecompStatus = 14;
/// An internal error (a Rust panic) was caught at the boundary. The library stays usable;
/// the contents of an output image are unspecified. Please report it with the message.
pub const SHAPECOMP_STATUS_PANIC: ShapecompStatus = 15;

/// Every status, with its C name, in numeric order (used by `shapecomp_status_name` and the
/// tests that keep the numbers fixed).
pub(crate) const ALL: [(ShapecompStatus, &str); 16] = [
    (SHAPECOMP_STATUS_OK, "SHAPECOMP_STATUS_OK\0"),
    (SHAPECOMP_STATUS_NULL_ARGUMENT, "SHAPECOMP_STATUS_NULL_ARGUMENT\0"),
    (SHAPECOMP_STATUS_INVALID_BUFFER, "SHAPECOMP_STATUS_INVALID_BUFFER\0"),
    (SHAPECOMP_STATUS_SIZE_MISMATCH, "SHAPECOMP_STATUS_SIZE_MISMATCH\0"),
    (SHAPECOMP_STATUS_TOO_FEW_CHANNELS, "SHAPECOMP_STATUS_TOO_FEW_CHANNELS\0"),
    (SHAPECOMP_STATUS_MISSING_BUFFER, "SHAPECOMP_STATUS_MISSING_BUFFER\0"),
    (SHAPECOMP_STATUS_NON_FINITE, "SHAPECOMP_STATUS_NON_FINITE\0"),
    (SHAPECOMP_STATUS_INVALID_PARAMETER, "SHAPECOMP_STATUS_INVALID_PARAMETER\0"),
    (SHAPECOMP_STATUS_CAMERA, "SHAPECOMP_STATUS_CAMERA\0"),
    (SHAPECOMP_STATUS_SOLVER, "SHAPECOMP_STATUS_SOLVER\0"),
    (SHAPECOMP_STATUS_IO, "SHAPECOMP_STATUS_IO\0"),
    (SHAPECOMP_STATUS_FORMAT, "SHAPECOMP_STATUS_FORMAT\0"),
    (SHAPECOMP_STATUS_BUFFER_TOO_SMALL, "SHAPECOMP_STATUS_BUFFER_TOO_SMALL\0"),
    (SHAPECOMP_STATUS_UNKNOWN_ENUM, "SHAPECOMP_STATUS_UNKNOWN_ENUM\0"),
    (SHAPECOMP_STATUS_ALIASED_BUFFER, "SHAPECOMP_STATUS_ALIASED_BUFFER\0"),
    (SHAPECOMP_STATUS_PANIC, "SHAPECOMP_STATUS_PANIC\0"),
];

const UNKNOWN_STATUS: &str = "SHAPECOMP_STATUS_UNKNOWN\0";

/// The C name of a status (`"SHAPECOMP_STATUS_OK"`, …) as a static NUL-terminated string;
/// `"SHAPECOMP_STATUS_UNKNOWN"` for a number this library does not define. Never NULL; the
/// string must not be freed.
#[no_mangle]
pub extern "C" fn shapecomp_status_name(status: ShapecompStatus) -> *const c_char {
    ffi_guard(UNKNOWN_STATUS.as_ptr().cast(), || {
        let name = ALL.iter().find(|(s, _)| *s == status).map_or(UNKNOWN_STATUS, |(_, n)| n);
        name.as_ptr().cast()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_dense_and_names_nul_terminated() {
        for (i, (status, name)) in ALL.iter().enumerate() {
            assert_eq!(*status as usize, i);
            assert!(name.ends_with('\0') && !name[..name.len() - 1].contains('\0'));
        }
    }
}
