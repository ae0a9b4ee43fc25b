//! Previews of reconstructed environments into the caller's image: LitSpheres (diffuse,
//! reflection, combined) and the raw reflection map, as `crate::core::preview` renders them.
//!
//! The output is linear RGB(A) floats: RGB premultiplied by the disk's coverage, alpha in
//! channel 3 when the image has 4 or more channels, 0 in channels past 4. The bytes equal
//! those of the Rust API for the same object, kind and size, whatever the row stride.

use super::boundary::ffi_boundary;
use super::environments::ShapecompEnvironments;
use super::error::{AbiError, AbiResult};
use super::handle::{try_ref, ArcHandle, Out};
use super::image::ShapecompMutImage;
use super::status::ShapecompStatus;
use crate::core::environments::{Environments, ObjectEnvironment};
use crate::core::preview::{render_lit_sphere, render_raw_map, PreviewKind};
use crate::Error;

/// What `shapecomp_environments_preview` renders (one of the `SHAPECOMP_PREVIEW_*` values).
pub type ShapecompPreviewKind = u32;

/// LitSphere of the diffuse environment, D(n): a square image of any side.
pub const SHAPECOMP_PREVIEW_DIFFUSE: ShapecompPreviewKind = 0;
/// LitSphere of the reflection environment at the reflected view direction, R(r): a square
/// image. Objects without a reflection map fail with `SHAPECOMP_STATUS_MISSING_BUFFER`.
pub const SHAPECOMP_PREVIEW_REFLECTION: ShapecompPreviewKind = 1;
/// LitSphere of D(n) + R(r) (D(n) alone for objects without a reflection map): a square
/// image.
pub const SHAPECOMP_PREVIEW_COMBINED: ShapecompPreviewKind = 2;
/// The dual-paraboloid reflection map as stored: `2 * s` by `s` pixels for a map of `s`
/// texels per face side (`shapecomp_environments_map_size`), front face left, back face
/// right, hole-filled texels blended with a red/white checkerboard, ghost texels (outside
/// the faces' unit disks) dimmed to a quarter. Objects without a map fail with
/// `SHAPECOMP_STATUS_MISSING_BUFFER`.
pub const SHAPECOMP_PREVIEW_MAP: ShapecompPreviewKind = 3;

/// The object of `id` in a handle.
fn object_by_id(envs: &Environments, id: f32) -> AbiResult<&ObjectEnvironment> {
    envs.get(id).ok_or_else(|| {
        let ids: Vec<String> = envs.ids().iter().map(|i| i.to_string()).collect();
        AbiError::invalid_parameter(
            "id",
            format!("{id} was not reconstructed (the handle holds id(s): {})", ids.join(", ")),
        )
    })
}

/// The preview kind of a `SHAPECOMP_PREVIEW_*` value; `None` for the map.
fn kind(value: ShapecompPreviewKind) -> AbiResult<Option<PreviewKind>> {
    match value {
        SHAPECOMP_PREVIEW_DIFFUSE => Ok(Some(PreviewKind::Diffuse)),
        SHAPECOMP_PREVIEW_REFLECTION => Ok(Some(PreviewKind::Reflection)),
        SHAPECOMP_PREVIEW_COMBINED => Ok(Some(PreviewKind::Combined)),
        SHAPECOMP_PREVIEW_MAP => Ok(None),
        other => Err(AbiError::UnknownEnum {
            name: "kind".into(),
            value: other,
            expected: "SHAPECOMP_PREVIEW_DIFFUSE = 0, SHAPECOMP_PREVIEW_REFLECTION = 1, \
                       SHAPECOMP_PREVIEW_COMBINED = 2 or SHAPECOMP_PREVIEW_MAP = 3",
        }),
    }
}

/// Writes to `*out_size` the texels per face side of the reflection map of object `id`
/// (the MAP preview is `2 * size` by `size` pixels), or 0 when the object has no
/// reflection map.
///
/// Fails with `SHAPECOMP_STATUS_INVALID_PARAMETER` when `id` is not in the handle.
///
/// # Safety
/// `envs` is any pointer (NULL, freed and foreign handles are detected); `out_size` must be NULL or point to a writable
/// `uint32_t`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_environments_map_size(
    envs: *const ShapecompEnvironments,
    id: f32,
    out_size: *mut u32,
) -> ShapecompStatus {
    ffi_boundary(|| {
        // SAFETY: the caller's contract.
        // The call holds its own reference: a free elsewhere cannot pull it away.
        let held = unsafe { ShapecompEnvironments::try_borrow(envs, "envs") }?;
        let envs: &Environments = &held;
        let out = Out::required(out_size, "out_size")?;
        let o = object_by_id(envs, id)?;
        // Map sizes are at most 4096 texels (`MAX_SIZE`).
        let size = o.reflection.as_ref().map_or(0, |r| r.size() as u32);
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(size) };
        Ok(())
    })
}

/// Renders a preview of object `id` into `out` (see the `SHAPECOMP_PREVIEW_*` kinds).
///
/// `out` needs at least 3 channels and any row stride (negative for bottom-up). A
/// LitSphere is square (`width == height`, 1 to 16384 pixels; the sphere's silhouette is the
/// inscribed disk, antialiased over 4x4 sub-pixel samples, background 0); the MAP is
/// exactly `2 * s` by `s` for `s` from `shapecomp_environments_map_size`. Channels: RGB
/// (linear, premultiplied by coverage), alpha in channel 3 when there is one (1 for the
/// MAP), 0 in channels past 4; row padding is not written.
///
/// Failures: `id` not in the handle (`SHAPECOMP_STATUS_INVALID_PARAMETER`), an unknown
/// `kind` (`SHAPECOMP_STATUS_UNKNOWN_ENUM`), REFLECTION or MAP for an object without a
/// reflection map (`SHAPECOMP_STATUS_MISSING_BUFFER`), a LitSphere output that is not
/// square or too large (`SHAPECOMP_STATUS_INVALID_BUFFER`), a MAP output of another size
/// (`SHAPECOMP_STATUS_SIZE_MISMATCH`), fewer than 3 channels
/// (`SHAPECOMP_STATUS_TOO_FEW_CHANNELS`), and the descriptor errors of every image. Every
/// argument is validated before `out` is written: on any failure except
/// `SHAPECOMP_STATUS_PANIC` the output is untouched.
///
/// # Safety
/// `envs` is any pointer (NULL, freed and foreign handles are detected); `out` must be NULL or point to a readable
/// descriptor of memory that is writable for its whole extent and not accessed by another
/// thread during the call.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_environments_preview(
    envs: *const ShapecompEnvironments,
    id: f32,
    kind: ShapecompPreviewKind,
    out: *const ShapecompMutImage,
) -> ShapecompStatus {
    ffi_boundary(|| {
        // The call holds its own reference: a free elsewhere cannot pull it away.
        // SAFETY: `envs` is a token looked up in the registry, never dereferenced.
        let held = unsafe { ShapecompEnvironments::try_borrow(envs, "envs") }?;
        let envs: &Environments = &held;
        // SAFETY: `out` is null or a valid image descriptor (this function's contract).
        let out_desc = unsafe { try_ref(out, "out") }?;
        let kind = self::kind(kind)?;
        let o = object_by_id(envs, id)?;
        // SAFETY: the caller guarantees the memory `out` describes, not shared with any input (this function's contract).
        let mut view = unsafe { out_desc.view_mut("out", &[]) }?;
        match kind {
            Some(k) => render_lit_sphere(o, k, &mut view)?,
            None => {
                let refl = o.reflection.as_ref().ok_or_else(|| {
                    Error::missing(
                        "reflection",
                        format!("object id {id} has no reflection map ({})", o.reflection_status()),
                    )
                })?;
                render_raw_map(refl, &mut view)?;
            }
        }
        Ok(())
    })
}
