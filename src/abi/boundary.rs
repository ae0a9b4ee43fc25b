//! The panic-catching boundary every export runs inside.
//!
//! A Rust panic must never unwind into C (that aborts the host and loses the artist's
//! session). Every status-returning export is one call to [`ffi_boundary`]; the few
//! exports that return something else (a static string, nothing at all from `_free`) use
//! [`ffi_guard`], which also catches panics but leaves the last error alone.
//!
//! The crate must not be built with `panic = "abort"`: `catch_unwind` only works with
//! unwinding panics.

use super::error::{clear_last_error, set_last_error, AbiError};
use super::status::{ShapecompStatus, SHAPECOMP_STATUS_OK, SHAPECOMP_STATUS_PANIC};
use std::any::Any;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Runs the body of a status-returning export.
///
/// Clears the calling thread's last error, runs `body`, and turns its outcome into a status:
/// `Ok` → `SHAPECOMP_STATUS_OK`; `Err(e)` → `e.status()` with `e`'s message recorded as
/// the last error; a panic → `SHAPECOMP_STATUS_PANIC` with the panic message recorded.
///
/// `body` is asserted unwind-safe: exports hold no state that a panic could leave half
/// updated (handles are immutable once built; outputs are written at the end), and an
/// output image written before a panic is documented as unspecified.
///
/// Public so that tests (and Rust code wrapping the ABI) can check the panic path.
pub fn ffi_boundary<F>(body: F) -> ShapecompStatus
where
    F: FnOnce() -> Result<(), AbiError>,
{
    clear_last_error();
    let outcome = catch_unwind(AssertUnwindSafe(body));
    let error = match outcome {
        Ok(Ok(())) => return SHAPECOMP_STATUS_OK,
        Ok(Err(e)) => e,
        Err(payload) => AbiError::Panic(panic_message(payload.as_ref())),
    };
    let status = error.status();
    // Formatting cannot realistically panic, but this runs outside the first guard.
    if catch_unwind(AssertUnwindSafe(|| set_last_error(&error.to_string()))).is_err() {
        return SHAPECOMP_STATUS_PANIC;
    }
    status
}

/// Runs the body of an export that does not report through the last error (static
/// accessors, `_free`, `shapecomp_last_error` itself); a panic returns `fallback`.
pub fn ffi_guard<T, F>(fallback: T, body: F) -> T
where
    F: FnOnce() -> T,
{
    catch_unwind(AssertUnwindSafe(body)).unwrap_or(fallback)
}

/// The text of a panic payload (`panic!` with a literal or a formatted message).
fn panic_message(payload: &(dyn Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "panic with a non-text payload".to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::abi::error::last_error_message;
    use crate::abi::status::*;

    #[test]
    fn ok_clears_and_errors_record() {
        assert_eq!(ffi_boundary(|| Err(AbiError::NullArgument { name: "frame" })), SHAPECOMP_STATUS_NULL_ARGUMENT);
        assert_eq!(last_error_message(), "argument 'frame' is NULL");
        assert_eq!(ffi_boundary(|| Ok(())), SHAPECOMP_STATUS_OK);
        assert_eq!(last_error_message(), "");
    }

    #[test]
    fn panics_become_a_status_with_their_message() {
        let s = ffi_boundary(|| {
            let v: Vec<u32> = Vec::new();
            let i = v.len() + 3;
            if v.get(i).is_none() {
                panic!("index {i} out of range");
            }
            Ok(())
        });
        assert_eq!(s, SHAPECOMP_STATUS_PANIC);
        assert!(last_error_message().contains("index 3 out of range"), "{}", last_error_message());
        assert_eq!(ffi_guard(7, || panic!("x")), 7);
    }
}
