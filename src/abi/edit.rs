//! The normal-editing tools of thesis 5.3 on the caller's buffers: embossing, bump mapping
//! and depth-guided smoothing ([`crate::core::edit`]). Each writes a new normal buffer that
//! `shapecomp_recomposite` reshades; the bytes equal those of the Rust API for the same
//! inputs, whatever the row strides and the thread count.
//!
//! Normals are camera-space (x right, y up, z toward the viewer), read from the first three
//! channels; the output has the input's size and at least three channels, further channels
//! copied from the input where it has them, else 0. Background (zero-length) and non-finite
//! normals are written as they are; an edited normal keeps the stored length (the coverage
//! of an antialiased edge pixel). A mask (first channel, clamped to [0, 1], optional: NULL
//! or an all-zero descriptor) blends the edit in: 0 keeps the pixel bit for bit.

use super::boundary::ffi_boundary;
use super::error::AbiResult;
use super::frame::Regions;
use super::handle::{try_opt_ref, try_ref};
use super::image::{ShapecompImage, ShapecompMutImage};
use super::status::ShapecompStatus;
use crate::core::edit::{bump, emboss, smooth};
use crate::core::image::ImageView;

/// What a missing normal buffer is, in messages.
const NORMALS: &str = "the camera-space normals to edit";

/// An optional input image: a NULL pointer or an all-zero descriptor is none.
///
/// # Safety
/// `ptr` is NULL or points to a readable descriptor whose memory is readable for the call.
unsafe fn optional<'a>(
    inputs: &mut Regions,
    ptr: *const ShapecompImage,
    name: &'static str,
) -> AbiResult<Option<ImageView<'a>>> {
    // SAFETY: forwarded contract.
    match unsafe { try_opt_ref(ptr, name) }? {
        // SAFETY: forwarded contract.
        Some(desc) => unsafe { inputs.opt(desc, name) },
        None => Ok(None),
    }
}

/// Embosses `normal` into `out`: `n_z ← beta·n_z`, renormalized, with `beta` in (0, 1]
/// (smaller deepens the relief; 1 copies the input bit for bit).
///
/// Failures: NULL `normal` or `out` (`SHAPECOMP_STATUS_NULL_ARGUMENT`), `beta` outside
/// (0, 1] (`SHAPECOMP_STATUS_INVALID_PARAMETER`), fewer than 3 channels in `normal` or
/// `out` (`SHAPECOMP_STATUS_TOO_FEW_CHANNELS`), a `mask` or `out` of another size
/// (`SHAPECOMP_STATUS_SIZE_MISMATCH`), `out` overlapping an input
/// (`SHAPECOMP_STATUS_ALIASED_BUFFER`), and the descriptor errors of every image. On any
/// failure except `SHAPECOMP_STATUS_PANIC` the output is untouched.
///
/// # Safety
/// `normal` and `out` must be NULL or point to readable descriptors, `mask` NULL or a
/// readable descriptor; input memory readable and `out`'s writable for their whole extent,
/// `out`'s not accessed by another thread during the call.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_edit_emboss(
    normal: *const ShapecompImage,
    beta: f32,
    mask: *const ShapecompImage,
    out: *const ShapecompMutImage,
) -> ShapecompStatus {
    ffi_boundary(|| {
        let mut inputs = Regions::new();
        // SAFETY: the caller's contract.
        let normal = unsafe { inputs.req(try_ref(normal, "normal")?, "normal", NORMALS) }?;
        // SAFETY: the caller's contract.
        let mask = unsafe { optional(&mut inputs, mask, "mask") }?;
        // SAFETY: the caller's contract.
        let mut view = unsafe { try_ref(out, "out")?.view_mut("out", &inputs.0) }?;
        emboss(&normal, beta, mask.as_ref(), &mut view)?;
        Ok(())
    })
}

/// Bump-maps `normal` into `out` by the gradient of `height` (its first channel, in pixels
/// times `strength`): `n' = normalize(n − strength·(∂h/∂x, −∂h/∂y, 0))`, central
/// differences clamped at the borders (pixel y grows downward, camera y upward). For the
/// plane facing the camera this is exactly the normal of `z = strength·h(x, y)`.
///
/// Failures: those of `shapecomp_edit_emboss`, with a NULL or absent `height`
/// (`SHAPECOMP_STATUS_NULL_ARGUMENT` / `SHAPECOMP_STATUS_MISSING_BUFFER`), a `height` of
/// another size (`SHAPECOMP_STATUS_SIZE_MISMATCH`) and a non-finite `strength`
/// (`SHAPECOMP_STATUS_INVALID_PARAMETER`).
///
/// # Safety
/// As `shapecomp_edit_emboss`, `height` as `normal`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_edit_bump(
    normal: *const ShapecompImage,
    height: *const ShapecompImage,
    strength: f32,
    mask: *const ShapecompImage,
    out: *const ShapecompMutImage,
) -> ShapecompStatus {
    ffi_boundary(|| {
        let mut inputs = Regions::new();
        // SAFETY: the caller's contract.
        let normal = unsafe { inputs.req(try_ref(normal, "normal")?, "normal", NORMALS) }?;
        // SAFETY: the caller's contract.
        let height = unsafe { inputs.req(try_ref(height, "height")?, "height", "the height field") }?;
        // SAFETY: the caller's contract.
        let mask = unsafe { optional(&mut inputs, mask, "mask") }?;
        // SAFETY: the caller's contract.
        let mut view = unsafe { try_ref(out, "out")?.view_mut("out", &inputs.0) }?;
        bump(&normal, &height, strength, mask.as_ref(), &mut view)?;
        Ok(())
    })
}

/// Smooths `normal` into `out` by a cross-bilateral filter guided by `depth` (its first
/// channel): the projected normals of the surface pixels within a square window of radius
/// `radius_px` are averaged with weights `exp(−d²/(2·sigma_space²)) ·
/// exp(−((z_q − z_p)/z_p)²/(2·sigma_depth²))`, so that pixels across a contour (a relative
/// depth step) do not mix; `n_z` is recovered with the sign of the centre pixel's.
///
/// Failures: those of `shapecomp_edit_emboss` (no mask here), with a NULL or absent
/// `depth`, a `depth` of another size, and `sigma_space` or `sigma_depth` not positive
/// and finite (`SHAPECOMP_STATUS_INVALID_PARAMETER`).
///
/// # Safety
/// As `shapecomp_edit_emboss`, `depth` as `normal`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_edit_smooth(
    normal: *const ShapecompImage,
    depth: *const ShapecompImage,
    radius_px: u32,
    sigma_space: f32,
    sigma_depth: f32,
    out: *const ShapecompMutImage,
) -> ShapecompStatus {
    ffi_boundary(|| {
        let mut inputs = Regions::new();
        // SAFETY: the caller's contract.
        let normal = unsafe { inputs.req(try_ref(normal, "normal")?, "normal", NORMALS) }?;
        // SAFETY: the caller's contract.
        let depth = unsafe { inputs.req(try_ref(depth, "depth")?, "depth", "the depth guiding the filter") }?;
        // SAFETY: the caller's contract.
        let mut view = unsafe { try_ref(out, "out")?.view_mut("out", &inputs.0) }?;
        smooth(&normal, &depth, radius_px as usize, sigma_space, sigma_depth, &mut view)?;
        Ok(())
    })
}
