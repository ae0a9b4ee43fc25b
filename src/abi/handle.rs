//! Typed pointer casts: opaque handles, borrowed arguments, out-parameters and
//! versioned structs.
//!
//! Every raw pointer the ABI receives goes through one of these functions, so each cast
//! names the Rust type it produces and each NULL or misaligned pointer becomes an error
//! that names the argument — never a dereference.
//!
//! Opaque handles: the C type is an empty Rust struct (emitted by cbindgen as an
//! incomplete `typedef struct X X;`), and [`ArcHandle`] ties it to the Rust value it stands
//! for. The pointer handed to C is not an address: it encodes a token of the type's
//! [`Registry`], which maps the live tokens to their values. Tokens count up and are never
//! reused, so a handle used after it was freed, freed twice, or never returned by the library
//! is not found — an error that names the argument, never a read of freed memory. Each call
//! holds its own reference to the value, so a handle freed by another thread during a call
//! stays valid until the call returns.

use super::error::{AbiError, AbiResult};
use std::collections::BTreeMap;
use std::mem::size_of;
use std::sync::{Arc, Mutex};

/// Low bits of a handle pointer that are always zero (the token is shifted past them), so a
/// handle looks like an aligned pointer to C.
const TOKEN_SHIFT: u32 = 4;

/// The live handles of one type: token → value.
pub struct Registry<T> {
    state: Mutex<RegistryState<T>>,
}

struct RegistryState<T> {
    next: u64,
    live: BTreeMap<u64, Arc<T>>,
}

impl<T> Registry<T> {
    pub const fn new() -> Registry<T> {
        Registry { state: Mutex::new(RegistryState { next: 1, live: BTreeMap::new() }) }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, RegistryState<T>> {
        // A panic while the lock was held left the map consistent (every operation on it is
        // one insert, lookup or removal): the poison is ignored.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Number of live handles (for tests and leak checks).
    pub fn live(&self) -> usize {
        self.lock().live.len()
    }
}

impl<T> Default for Registry<T> {
    fn default() -> Self {
        Registry::new()
    }
}

/// The token a handle pointer encodes, `None` for a pointer no handle can have.
fn token_of<H>(ptr: *const H) -> Option<u64> {
    let a = ptr as usize;
    (a != 0 && a.trailing_zeros() >= TOKEN_SHIFT).then_some((a >> TOKEN_SHIFT) as u64)
}

/// An opaque C type whose pointers are tokens of a [`Registry`] of `Self::Rust` values.
pub trait ArcHandle: Sized + 'static {
    /// The Rust value behind the handle.
    type Rust: Send + Sync + 'static;

    /// The registry of this type's live handles.
    fn registry() -> &'static Registry<Self::Rust>;

    /// Gives up ownership of `value` to C: a new handle, never equal to an earlier one.
    fn into_handle(value: Arc<Self::Rust>) -> *mut Self {
        let mut st = Self::registry().lock();
        let token = st.next;
        st.next += 1;
        st.live.insert(token, value);
        let addr = usize::try_from(token)
            .ok()
            .and_then(|t| t.checked_shl(TOKEN_SHIFT))
            .filter(|a| a >> TOKEN_SHIFT == token as usize);
        // 2^60 handles on a 64-bit target; a 32-bit one runs out after 2^28 and gets NULL.
        match addr {
            Some(a) => std::ptr::without_provenance_mut(a),
            None => {
                st.live.remove(&token);
                std::ptr::null_mut()
            }
        }
    }

    /// The value behind a handle; NULL and pointers that are not a live handle of this type
    /// (freed, freed twice, or never returned) are errors naming the argument `name`.
    ///
    /// # Safety
    /// None needed: the pointer is never dereferenced. (Kept `unsafe` as the other pointer
    /// casts of this module.)
    unsafe fn try_borrow(ptr: *const Self, name: &'static str) -> AbiResult<Arc<Self::Rust>> {
        if ptr.is_null() {
            return Err(AbiError::NullArgument { name });
        }
        let found = token_of(ptr).and_then(|t| Self::registry().lock().live.get(&t).cloned());
        found.ok_or_else(|| {
            AbiError::invalid_parameter(name, "is not a live handle (freed already, or not returned by this library)")
        })
    }

    /// Releases the handle; NULL is a no-op. Returns an error (changing nothing) for a
    /// pointer that is not a live handle of this type.
    ///
    /// # Safety
    /// None needed: the pointer is never dereferenced.
    unsafe fn free(ptr: *mut Self, name: &'static str) -> AbiResult<()> {
        if ptr.is_null() {
            return Ok(());
        }
        let removed = token_of(ptr).and_then(|t| Self::registry().lock().live.remove(&t));
        // The value is dropped here, outside the lock.
        removed.map(drop).ok_or_else(|| {
            AbiError::invalid_parameter(name, "is not a live handle (freed already, or not returned by this library)")
        })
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
