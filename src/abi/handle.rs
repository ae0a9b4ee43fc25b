//! Typed pointer casts: opaque handles, borrowed arguments, out-parameters and
//! versioned structs.
//!
//! Every raw pointer the ABI receives goes through one of these functions, so each cast
//! names the Rust type it produces and each NULL or misaligned pointer becomes an error
//! that names the argument — never a dereference.
//!
//! Opaque handles follow rustls-ffi: the C type is an empty Rust struct (emitted by
//! cbindgen as an incomplete `typedef struct X X;`), and [`ArcHandle`] ties it to the Rust
//! value it stands for. The pointer handed to C is `Arc::into_raw` of that value, so the
//! handle is immutable, thread-safe and can later be shared (`_clone`) without a copy.

use super::error::{AbiError, AbiResult};
use std::mem::size_of;
use std::sync::Arc;

/// An opaque C type whose pointers are `Arc<Self::Rust>` turned into raw pointers.
pub trait ArcHandle: Sized {
    /// The Rust value behind the handle.
    type Rust: Send + Sync;

    /// Gives up ownership of `value` to C.
    fn into_handle(value: Arc<Self::Rust>) -> *mut Self {
        Arc::into_raw(value).cast_mut().cast::<Self>()
    }

    /// Borrows the value behind a handle; NULL or misaligned pointers are errors naming
    /// the argument `name`.
    ///
    /// # Safety
    /// `ptr` must be NULL or a live handle returned by [`ArcHandle::into_handle`] for this
    /// type, not freed while the returned reference is used.
    unsafe fn try_borrow<'a>(ptr: *const Self, name: &'static str) -> AbiResult<&'a Self::Rust> {
        let p = ptr.cast::<Self::Rust>();
        if p.is_null() {
            return Err(AbiError::NullArgument { name });
        }
        if !p.is_aligned() {
            return Err(AbiError::invalid_parameter(name, "is not a handle (misaligned pointer)"));
        }
        // SAFETY: per the contract, `p` came from `Arc::into_raw` and is still live.
        Ok(unsafe { &*p })
    }

    /// Releases the reference C held; NULL is a no-op.
    ///
    /// # Safety
    /// `ptr` must be NULL or a live handle returned by [`ArcHandle::into_handle`] for this
    /// type; it must not be used afterwards.
    unsafe fn free(ptr: *mut Self) {
        if !ptr.is_null() {
            // SAFETY: per the contract, this gives back the count `into_handle` gave away.
            drop(unsafe { Arc::from_raw(ptr.cast_const().cast::<Self::Rust>()) });
        }
    }
}

/// Borrows a pointer argument that must not be NULL.
///
/// # Safety
/// `ptr` must be NULL or point to a valid, initialized `T` that outlives `'a`.
pub unsafe fn try_ref<'a, T>(ptr: *const T, name: &'static str) -> AbiResult<&'a T> {
    if ptr.is_null() {
        return Err(AbiError::NullArgument { name });
    }
    if !ptr.is_aligned() {
        return Err(AbiError::invalid_parameter(name, "pointer is misaligned"));
    }
    // SAFETY: non-NULL and aligned; validity is the caller's contract.
    Ok(unsafe { &*ptr })
}

/// Borrows a pointer argument that may be NULL (`None`).
///
/// # Safety
/// As [`try_ref`].
pub unsafe fn try_opt_ref<'a, T>(ptr: *const T, name: &'static str) -> AbiResult<Option<&'a T>> {
    if ptr.is_null() {
        Ok(None)
    } else {
        // SAFETY: forwarded contract.
        unsafe { try_ref(ptr, name) }.map(Some)
    }
}

/// An out-parameter, checked when the call starts and written only when it succeeds.
pub struct Out<T> {
    ptr: *mut T,
}

impl<T> Out<T> {
    /// Checks a required out-parameter (NULL and misalignment are errors).
    pub fn required(ptr: *mut T, name: &'static str) -> AbiResult<Out<T>> {
        if ptr.is_null() {
            return Err(AbiError::NullArgument { name });
        }
        if !ptr.is_aligned() {
            return Err(AbiError::invalid_parameter(name, "pointer is misaligned"));
        }
        Ok(Out { ptr })
    }

    /// Checks an optional out-parameter (NULL = the caller does not want it).
    pub fn optional(ptr: *mut T, name: &'static str) -> AbiResult<Option<Out<T>>> {
        if ptr.is_null() {
            Ok(None)
        } else {
            Out::required(ptr, name).map(Some)
        }
    }

    /// Writes the value (without reading or dropping what the caller's memory held).
    ///
    /// # Safety
    /// The pointer given at construction must be valid for writes of a `T`.
    pub unsafe fn write(self, value: T) {
        // SAFETY: non-NULL and aligned (checked); writable per the contract.
        unsafe { self.ptr.write(value) }
    }
}

/// A `#[repr(C)]` struct whose first field is `uint32_t struct_size`.
///
/// The caller sets `struct_size = sizeof(T)` (the `_default` functions do it). This ABI
/// version knows one size per struct and rejects others with
/// `SHAPECOMP_STATUS_INVALID_PARAMETER`, naming the struct; a later version that appends
/// fields will accept every older size, reading the fields the caller knows and defaulting
/// the rest.
///
/// # Safety
/// Implement only for `#[repr(C)]` structs whose first field is a `u32` holding the size,
/// and for which every bit pattern is a valid value (integers, floats, raw pointers).
pub unsafe trait Versioned: Copy {
    /// The C name of the struct, for messages.
    const NAME: &'static str;
    /// The C function that initializes it.
    const DEFAULT_FN: &'static str;
}

/// An older version of a [`Versioned`] struct: its `struct_size`, and the bytes its fields
/// take (the offset of the first field it lacks; past it, the older struct has only padding).
#[derive(Debug, Clone, Copy)]
pub struct OlderVersion {
    pub size: usize,
    pub fields: usize,
}

/// Reads a versioned struct argument that may come from a caller built against an older
/// version of it: a `struct_size` of one of `older` reads that version's fields, the fields
/// past them taking their `Default` values; any other size goes through [`read_versioned`].
///
/// # Safety
/// As [`read_versioned`]; `older` must describe prefixes of `T` (same fields, same order),
/// each of a size other than `T`'s.
pub unsafe fn read_versioned_or_older<T: Versioned + Default>(
    ptr: *const T,
    name: &'static str,
    older: &[OlderVersion],
) -> AbiResult<Option<T>> {
    if !ptr.is_null() && ptr.is_aligned() {
        // SAFETY: non-NULL and aligned; the first field is a `u32`, readable per the contract.
        let found = unsafe { ptr.cast::<u32>().read() } as usize;
        if let Some(v) = older.iter().find(|v| v.size == found && v.size != size_of::<T>()) {
            let mut value = T::default();
            let fields = v.fields.min(v.size).min(size_of::<T>());
            // SAFETY: the caller's struct has `found ≥ fields` readable bytes laid out as the
            // first fields of ours; `value` is a separate local of at least `fields` bytes, and
            // every bit pattern is valid.
            unsafe { std::ptr::copy_nonoverlapping(ptr.cast::<u8>(), (&mut value as *mut T).cast::<u8>(), fields) };
            // SAFETY: `struct_size` is the first field, a `u32`.
            unsafe { (&mut value as *mut T).cast::<u32>().write(size_of::<T>() as u32) };
            return Ok(Some(value));
        }
    }
    // SAFETY: forwarded contract.
    unsafe { read_versioned(ptr, name) }
}

/// Reads a versioned struct argument after checking its `struct_size`.
///
/// # Safety
/// `ptr` must be NULL or point to at least 4 readable bytes, and to `struct_size` readable
/// bytes when that size is the one this library knows.
pub unsafe fn read_versioned<T: Versioned>(ptr: *const T, name: &'static str) -> AbiResult<Option<T>> {
    if ptr.is_null() {
        return Ok(None);
    }
    if !ptr.is_aligned() {
        return Err(AbiError::invalid_parameter(name, "pointer is misaligned"));
    }
    // SAFETY: non-NULL and aligned; `struct_size` is the first field, a `u32`, and the
    // caller guarantees at least those 4 bytes are readable. Nothing else is read (and no
    // `&T` is formed) until the size is known to be ours.
    let found = unsafe { ptr.cast::<u32>().read() };
    let expected = size_of::<T>();
    if found as usize != expected {
        return Err(AbiError::invalid_parameter(
            &format!("{name}.struct_size"),
            format!(
                "is {found} but this library's {} is {expected} bytes; initialize it with {}()",
                T::NAME,
                T::DEFAULT_FN
            ),
        ));
    }
    // SAFETY: the caller's struct has our size, so all of `T` is readable.
    Ok(Some(unsafe { ptr.read() }))
}
