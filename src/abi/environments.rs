//! Reconstruction and the `ShapecompEnvironments` handle.
//!
//! `shapecomp_reconstruct` fits, per selected surface id, a diffuse environment (real
//! spherical harmonics in camera space) to the frame's passes and returns them as one
//! immutable, thread-safe handle. The handle is read by `shapecomp_recomposite` any number
//! of times, from any thread, and released with `shapecomp_environments_free`.
//!
//! Objects in a handle are sorted by id; index `i` in `0..count` addresses them.
//!
//! SH convention of the coefficients (fixed, see `core::sh`): real, orthonormal over the
//! sphere (∫ Y_i Y_j dω = δ_ij), no Condon–Shortley phase, index `i = l(l+1) + m`;
//! directions are unit camera-space vectors (x right, y up, z toward the viewer); values are
//! the albedo-free diffuse light, linear.

use super::boundary::ffi_boundary;
use super::error::{AbiError, AbiResult};
use super::frame::{check_view, Frame, ShapecompFrame};
use super::handle::{read_versioned_or_older, try_opt_ref, ArcHandle, OlderVersion, Out, Registry, Versioned};
use super::image::{Region, ShapecompImage};
use super::status::ShapecompStatus;
use crate::core::diffuse::{DiffuseFitForm, DiffuseOptions};
use crate::core::environments::{Environments, ObjectEnvironment};
use crate::core::image::ImageView;
use crate::core::reconstruct::{reconstruct, IdSelection, ReconstructOptions};
use crate::core::reflection::environment::ReflectionOptions;
use std::sync::Arc;

/// Which surface ids to reconstruct (one of the `SHAPECOMP_IDS_*` values).
pub type ShapecompIdSelection = u32;

/// Ids with at least one pixel whose modified normal differs from the original (needs the
/// modified normal buffer). The default: unedited objects come back as rendered anyway.
pub const SHAPECOMP_IDS_EDITED: ShapecompIdSelection = 0;
/// Every id present in the frame.
pub const SHAPECOMP_IDS_ALL: ShapecompIdSelection = 1;
/// The `id_count` ids at `ids` (ids absent from the frame are skipped, not an error).
pub const SHAPECOMP_IDS_LIST: ShapecompIdSelection = 2;

/// Which fit of the diffuse environment (one of the `SHAPECOMP_DIFFUSE_FIT_*` values).
pub type ShapecompDiffuseFit = u32;

/// The regularised least-squares fit: the average lighting the object's pixels receive for
/// each normal. The default.
pub const SHAPECOMP_DIFFUSE_FIT_LEAST_SQUARES: ShapecompDiffuseFit = 0;
/// The thesis' QP: the closest environment lying above every pixel (`tolerance` applies).
pub const SHAPECOMP_DIFFUSE_FIT_UPPER_ENVELOPE: ShapecompDiffuseFit = 1;

/// Options of `shapecomp_reconstruct`. Initialize with
/// `shapecomp_reconstruct_options_default`, then change fields.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct ShapecompReconstructOptions {
    /// `sizeof(ShapecompReconstructOptions)`, set by the `_default` function.
    pub struct_size: u32,
    /// SH order of the diffuse environments, 0 to 4 (default 2: 9 coefficients per channel).
    pub sh_order: u32,
    /// Smoothness regularization λ, ≥ 0 (0 disables it); it keeps fits to objects whose
    /// normals cover a small part of the sphere bounded.
    pub regularization: f64,
    /// Relative feasibility tolerance of the envelope fit, ≥ 0.
    pub tolerance: f64,
    /// Pixels whose stored normal is shorter than this (antialiased edges) are
    /// recomposited but not fitted; in [0, 1].
    pub min_fit_normal_length: f32,
    /// A `SHAPECOMP_IDS_*` value.
    pub id_selection: ShapecompIdSelection,
    /// The ids for `SHAPECOMP_IDS_LIST` (ignored otherwise); may be NULL if `id_count` is 0.
    pub ids: *const f32,
    /// Number of floats at `ids`.
    pub id_count: usize,
    /// Non-zero (the default): also reconstruct reflection environments where the frame has
    /// a reflection pass. Zero: the reflection term stays as rendered.
    pub reflection: u32,
    /// Texels per face side of the reflection maps, 8 to 4096; 0 (the default) chooses it
    /// from each object's footprint (64 to 1024).
    pub map_size: u32,
    /// Relative tolerance at which reflection hole filling stops, > 0 (default 1e-3).
    pub hole_fill_tolerance: f32,
    /// Exponent η of the weight `(1 − θmax/π)^η` with which partial reconstruction blends
    /// the polygons covering a reflection texel, ≥ 0 (default 200, the thesis' value).
    /// Added after `hole_fill_tolerance`: a caller whose `struct_size` ends there gets the
    /// default.
    pub eta: f32,
    /// Largest Gaussian sigma, in texels, of the seam blur of the reflection maps, 0 to 8
    /// (default 1.5); 0 turns the blur off. Added with `eta`.
    pub seam_blur_sigma: f32,
    /// Partial reconstruction drops the polygons with a corner whose reflection occlusion is
    /// below this, in [0, 1] (default 0: every polygon is kept, so the map also holds the
    /// nearby geometry the object reflects; 0.5 is the thesis' choice). Added after
    /// `seam_blur_sigma`.
    pub min_reflection_visibility: f32,
    /// A `SHAPECOMP_DIFFUSE_FIT_*` value (default least squares, 0). Added with
    /// `min_reflection_visibility`, where that version held a reserved field that had to be 0.
    pub diffuse_fit: ShapecompDiffuseFit,
    /// Non-zero (the default): fit the passes balanced to the beauty, `b = I / (D0 + R0)`
    /// per pixel and channel, on the ids whose passes add up to their beauty (a denoised
    /// beauty's correction shared out over noisy passes); recompositing reads the passes as
    /// given. Zero: fit the passes as given. Added after `diffuse_fit`.
    pub beauty_balance: u32,
    /// Most ids one reconstruction takes on; a frame with more selected ids fails with
    /// `SHAPECOMP_STATUS_INVALID_PARAMETER` before any fit (a damaged id pass, every pixel
    /// its own id, fails at once instead of fitting for minutes). 0 (the default): 10,000.
    /// Added in place of the reserved field of the fourth version, which had to be 0.
    pub max_ids: u32,
    /// Objects with fewer pixels of valid normal than this get no reflection map (their
    /// reflection stays as rendered): default 256, 0 gives every object a map. Added after
    /// `max_ids`: a caller whose `struct_size` ends at `max_ids` gets the default.
    pub min_reflection_pixels: u32,
    /// A `SHAPECOMP_DIRECTIONAL_LIGHT_*` value: whether the diffuse fit separates a
    /// directional light (a sun) from the SH where it pays (default
    /// `SHAPECOMP_DIRECTIONAL_LIGHT_FIT`, 0). Added in place of the reserved field of the
    /// fifth version, which had to be 0.
    pub directional_light: u32,
    /// A `SHAPECOMP_SHARED_REFLECTION_*` value: whether the directions an object's pixels
    /// did not reflect take, before hole filling, what the frame's other reconstructed
    /// objects reflected there unoccluded (default `SHAPECOMP_SHARED_REFLECTION_LEND`, 0;
    /// needs a `reflection_occlusion` pass). Added after `directional_light`: a caller whose
    /// `struct_size` ends there gets the default.
    pub shared_reflection: u32,
    /// Must be 0.
    pub reserved: u32,
}

/// [`ShapecompReconstructOptions::shared_reflection`]: objects lend each other the
/// directions they saw unoccluded (the default).
pub const SHAPECOMP_SHARED_REFLECTION_LEND: u32 = 0;
/// [`ShapecompReconstructOptions::shared_reflection`]: each object's map from its own
/// pixels only (the thesis).
pub const SHAPECOMP_SHARED_REFLECTION_NONE: u32 = 1;

/// [`ShapecompReconstructOptions::directional_light`]: fit a directional light beside the SH
/// where it lowers the fit's truncated loss by a tenth or more (the default).
pub const SHAPECOMP_DIRECTIONAL_LIGHT_FIT: u32 = 0;
/// [`ShapecompReconstructOptions::directional_light`]: SH only (the thesis).
pub const SHAPECOMP_DIRECTIONAL_LIGHT_NONE: u32 = 1;

/// `struct_size` of the first version of [`ShapecompReconstructOptions`], which ended at
/// `hole_fill_tolerance` (64 on 64-bit targets): still accepted, with the later fields at
/// their defaults.
pub const RECONSTRUCT_OPTIONS_V1_SIZE: usize = std::mem::offset_of!(ShapecompReconstructOptions, eta)
    .next_multiple_of(std::mem::align_of::<ShapecompReconstructOptions>());

/// `struct_size` of the second version, which ended at `seam_blur_sigma` (72 on 64-bit
/// targets).
pub const RECONSTRUCT_OPTIONS_V2_SIZE: usize =
    std::mem::offset_of!(ShapecompReconstructOptions, min_reflection_visibility)
        .next_multiple_of(std::mem::align_of::<ShapecompReconstructOptions>());

/// `struct_size` of the third version, which ended at `diffuse_fit` (80 on 64-bit targets).
pub const RECONSTRUCT_OPTIONS_V3_SIZE: usize = std::mem::offset_of!(ShapecompReconstructOptions, beauty_balance)
    .next_multiple_of(std::mem::align_of::<ShapecompReconstructOptions>());

/// `struct_size` of the fourth version, which ended at `max_ids`, then a reserved field
/// that had to be 0 (88 on 64-bit targets).
pub const RECONSTRUCT_OPTIONS_V4_SIZE: usize = std::mem::offset_of!(ShapecompReconstructOptions, min_reflection_pixels)
    .next_multiple_of(std::mem::align_of::<ShapecompReconstructOptions>());

/// `struct_size` of the sixth version, which ended at `directional_light` (96 on 64-bit
/// targets).
pub const RECONSTRUCT_OPTIONS_V6_SIZE: usize = std::mem::offset_of!(ShapecompReconstructOptions, shared_reflection)
    .next_multiple_of(std::mem::align_of::<ShapecompReconstructOptions>());

/// The older versions of [`ShapecompReconstructOptions`] still accepted.
const RECONSTRUCT_OPTIONS_OLDER: [OlderVersion; 5] = [
    OlderVersion { size: RECONSTRUCT_OPTIONS_V1_SIZE, fields: std::mem::offset_of!(ShapecompReconstructOptions, eta) },
    OlderVersion {
        size: RECONSTRUCT_OPTIONS_V2_SIZE,
        fields: std::mem::offset_of!(ShapecompReconstructOptions, min_reflection_visibility),
    },
    OlderVersion {
        size: RECONSTRUCT_OPTIONS_V3_SIZE,
        fields: std::mem::offset_of!(ShapecompReconstructOptions, beauty_balance),
    },
    OlderVersion {
        size: RECONSTRUCT_OPTIONS_V4_SIZE,
        fields: std::mem::offset_of!(ShapecompReconstructOptions, min_reflection_pixels),
    },
    OlderVersion {
        size: RECONSTRUCT_OPTIONS_V6_SIZE,
        fields: std::mem::offset_of!(ShapecompReconstructOptions, shared_reflection),
    },
];

// SAFETY: repr(C), first field `u32 struct_size`, numbers and raw pointers only.
unsafe impl Versioned for ShapecompReconstructOptions {
    const NAME: &'static str = "ShapecompReconstructOptions";
    const DEFAULT_FN: &'static str = "shapecomp_reconstruct_options_default";
}

impl Default for ShapecompReconstructOptions {
    /// The library's defaults ([`ReconstructOptions::default`]).
    fn default() -> Self {
        let d = ReconstructOptions::default();
        ShapecompReconstructOptions {
            struct_size: std::mem::size_of::<ShapecompReconstructOptions>() as u32,
            sh_order: d.diffuse.order as u32,
            regularization: d.diffuse.regularization,
            tolerance: d.diffuse.tolerance,
            min_fit_normal_length: d.min_fit_normal_length,
            id_selection: SHAPECOMP_IDS_EDITED,
            ids: std::ptr::null(),
            id_count: 0,
            reflection: 1,
            map_size: 0,
            hole_fill_tolerance: d.reflection.as_ref().map_or(1e-3, |r| r.hole_fill.tolerance),
            eta: d.reflection.as_ref().map_or(200.0, |r| r.partial.eta),
            seam_blur_sigma: d.reflection.as_ref().map_or(1.5, |r| r.regularize.max_sigma),
            min_reflection_visibility: d.reflection.as_ref().map_or(0.0, |r| r.partial.min_reflection_visibility),
            diffuse_fit: match d.diffuse.form {
                DiffuseFitForm::LeastSquares => SHAPECOMP_DIFFUSE_FIT_LEAST_SQUARES,
                DiffuseFitForm::UpperEnvelope => SHAPECOMP_DIFFUSE_FIT_UPPER_ENVELOPE,
            },
            beauty_balance: u32::from(d.beauty_balance),
            max_ids: 0,
            min_reflection_pixels: u32::try_from(crate::core::reflection::environment::MIN_REFLECTION_PIXELS)
                .unwrap_or(u32::MAX),
            directional_light: if d.diffuse.directional_light {
                SHAPECOMP_DIRECTIONAL_LIGHT_FIT
            } else {
                SHAPECOMP_DIRECTIONAL_LIGHT_NONE
            },
            shared_reflection: if d.reflection.as_ref().is_none_or(|r| r.lend_between_objects) {
                SHAPECOMP_SHARED_REFLECTION_LEND
            } else {
                SHAPECOMP_SHARED_REFLECTION_NONE
            },
            reserved: 0,
        }
    }
}

impl ShapecompReconstructOptions {
    /// The library options.
    ///
    /// # Safety
    /// For `SHAPECOMP_IDS_LIST`, `ids` must point to `id_count` readable floats.
    pub unsafe fn to_options(&self) -> AbiResult<ReconstructOptions> {
        let ids = match self.id_selection {
            SHAPECOMP_IDS_EDITED => IdSelection::Edited,
            SHAPECOMP_IDS_ALL => IdSelection::All,
            SHAPECOMP_IDS_LIST if self.id_count == 0 => IdSelection::List(Vec::new()),
            SHAPECOMP_IDS_LIST => {
                if self.ids.is_null() {
                    return Err(AbiError::NullArgument { name: "options.ids" });
                }
                if !self.ids.is_aligned() {
                    return Err(AbiError::invalid_parameter("options.ids", "pointer is misaligned"));
                }
                if self.id_count > isize::MAX as usize / std::mem::size_of::<f32>() {
                    return Err(AbiError::invalid_parameter(
                        "options.id_count",
                        format!("{} floats overflow the address space", self.id_count),
                    ));
                }
                // SAFETY: non-NULL, aligned, extent fits; readability is the contract.
                IdSelection::List(unsafe { std::slice::from_raw_parts(self.ids, self.id_count) }.to_vec())
            }
            other => {
                return Err(AbiError::UnknownEnum {
                    name: "options.id_selection".into(),
                    value: other,
                    expected: "SHAPECOMP_IDS_EDITED = 0, SHAPECOMP_IDS_ALL = 1 or SHAPECOMP_IDS_LIST = 2",
                })
            }
        };
        let form = match self.diffuse_fit {
            SHAPECOMP_DIFFUSE_FIT_LEAST_SQUARES => DiffuseFitForm::LeastSquares,
            SHAPECOMP_DIFFUSE_FIT_UPPER_ENVELOPE => DiffuseFitForm::UpperEnvelope,
            other => {
                return Err(AbiError::UnknownEnum {
                    name: "options.diffuse_fit".into(),
                    value: other,
                    expected: "SHAPECOMP_DIFFUSE_FIT_LEAST_SQUARES = 0 or SHAPECOMP_DIFFUSE_FIT_UPPER_ENVELOPE = 1",
                })
            }
        };
        let directional_light = match self.directional_light {
            SHAPECOMP_DIRECTIONAL_LIGHT_FIT => true,
            SHAPECOMP_DIRECTIONAL_LIGHT_NONE => false,
            other => {
                return Err(AbiError::invalid_parameter(
                    "options.directional_light",
                    format!(
                    "is {other}: expected SHAPECOMP_DIRECTIONAL_LIGHT_FIT = 0 or SHAPECOMP_DIRECTIONAL_LIGHT_NONE = 1"
                ),
                ))
            }
        };
        let lend_between_objects = match self.shared_reflection {
            SHAPECOMP_SHARED_REFLECTION_LEND => true,
            SHAPECOMP_SHARED_REFLECTION_NONE => false,
            other => {
                return Err(AbiError::invalid_parameter(
                    "options.shared_reflection",
                    format!(
                    "is {other}: expected SHAPECOMP_SHARED_REFLECTION_LEND = 0 or SHAPECOMP_SHARED_REFLECTION_NONE = 1"
                ),
                ))
            }
        };
        if self.reserved != 0 {
            return Err(AbiError::invalid_parameter("options.reserved", format!("is {}: must be 0", self.reserved)));
        }
        Ok(ReconstructOptions {
            diffuse: DiffuseOptions {
                order: self.sh_order as usize,
                regularization: self.regularization,
                tolerance: self.tolerance,
                form,
                directional_light,
            },
            ids,
            min_fit_normal_length: self.min_fit_normal_length,
            reflection: (self.reflection != 0).then(|| {
                let mut r = ReflectionOptions {
                    map_size: (self.map_size != 0).then_some(self.map_size as usize),
                    ..Default::default()
                };
                r.hole_fill.tolerance = self.hole_fill_tolerance;
                r.partial.eta = self.eta;
                r.regularize.max_sigma = self.seam_blur_sigma;
                r.partial.min_reflection_visibility = self.min_reflection_visibility;
                r.min_pixels = Some(self.min_reflection_pixels as usize);
                r.lend_between_objects = lend_between_objects;
                r
            }),
            beauty_balance: self.beauty_balance != 0,
            max_objects: match self.max_ids {
                0 => crate::core::reconstruct::DEFAULT_MAX_OBJECTS,
                n => n as usize,
            },
        })
    }
}

/// The reconstructed environments of one frame (opaque; immutable and thread-safe).
pub struct ShapecompEnvironments {
    _private: [u8; 0],
}

/// The live `ShapecompEnvironments` handles.
static ENVIRONMENTS: Registry<Environments> = Registry::new();

impl ArcHandle for ShapecompEnvironments {
    type Rust = Environments;

    fn registry() -> &'static Registry<Environments> {
        &ENVIRONMENTS
    }
}

/// Number of live `ShapecompEnvironments` handles (for leak checks in tests).
pub fn live_environments() -> usize {
    ENVIRONMENTS.live()
}

/// Fit statistics of one reconstructed object.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ShapecompObjectInfo {
    /// The id value, as found in the id buffer (0 when the frame has no id buffer).
    pub id: f32,
    /// SH order of its diffuse environment; it has `3 * (sh_order + 1)^2` coefficients.
    pub sh_order: u32,
    /// Pixels used in the fit.
    pub pixels: u64,
    /// Per channel (RGB): constraints D(n) = D0 active at the solution.
    pub active_constraints: [u64; 3],
    /// Largest D0 − D(n) over the object's pixels.
    pub max_violation: f32,
    /// Per channel: root mean square of D0 − D(n).
    pub rms_residual: [f32; 3],
}

/// The directional light (a sun) the diffuse fit separated from an object's SH, if any:
/// albedo-free light `colour·max(0, n·direction)` beside the SH, whose coefficients
/// (`shapecomp_environments_diffuse_sh`) hold the whole light, this lobe band-limited.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ShapecompDirectionalLight {
    /// 1 when the object has a directional light, 0 when not (the rest is then 0).
    pub present: u32,
    /// Unit vector toward the light, camera space (x right, y up, z toward the viewer).
    pub direction: [f32; 3],
    /// Linear RGB, ≥ 0: the light a normal facing it receives.
    pub colour: [f32; 3],
}

/// Writes the default reconstruction options to `out`.
///
/// # Safety
/// `out` must be NULL (→ `SHAPECOMP_STATUS_NULL_ARGUMENT`) or point to a writable
/// `ShapecompReconstructOptions`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_reconstruct_options_default(
    out: *mut ShapecompReconstructOptions,
) -> ShapecompStatus {
    ffi_boundary(|| {
        let out = Out::required(out, "out")?;
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(ShapecompReconstructOptions::default()) };
        Ok(())
    })
}

/// Reconstructs the environments of the selected ids of `frame` and writes a new handle
/// to `*out` (only on success; free it with `shapecomp_environments_free`).
///
/// `modified_normal` (same space, size and ≥ 3 channels as `normal`) is needed with
/// `SHAPECOMP_IDS_EDITED` to find the edited ids, and validated if given otherwise; NULL or
/// an all-zero descriptor means absent. `options` NULL means the defaults. Ids with no
/// usable pixel are left out of the handle (their pixels recomposite as rendered). A frame
/// with more than 10,000 selected ids is refused before any fit
/// (`SHAPECOMP_STATUS_INVALID_PARAMETER`, the message naming the count); select fewer with
/// `SHAPECOMP_IDS_LIST`.
///
/// # Safety
/// `frame` must point to a readable `ShapecompFrame` whose image descriptors describe
/// readable memory; `modified_normal` and `options` must be NULL or readable (with
/// `options->ids` readable for `options->id_count` floats); `out` must be NULL or point to
/// a writable pointer. No buffer may be written by another thread during the call.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_reconstruct(
    frame: *const ShapecompFrame,
    modified_normal: *const ShapecompImage,
    options: *const ShapecompReconstructOptions,
    out: *mut *mut ShapecompEnvironments,
) -> ShapecompStatus {
    ffi_boundary(|| {
        let out = Out::required(out, "out")?;
        // SAFETY: `frame` is null or a valid descriptor whose images the caller guarantees (this function's contract).
        let frame = unsafe { Frame::from_ptr(frame) }?;
        // SAFETY: `modified_normal` is null or a valid image descriptor (this function's contract).
        let modified = unsafe { modified_view(modified_normal, &frame) }?;
        // SAFETY: `options` is null or a valid, versioned options struct (this function's contract).
        let opts = match unsafe { read_options(options) }? {
            // SAFETY: the pointers inside `options` are covered by the same contract.
            Some(o) => unsafe { o.to_options() }?,
            None => ReconstructOptions::default(),
        };
        let modified = modified.map(|(view, _)| view);
        let (envs, _report) = reconstruct(&frame.inputs, modified.as_ref(), &opts, &mut |_, _| {})?;
        let handle = ShapecompEnvironments::into_handle(Arc::new(envs));
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(handle) };
        Ok(())
    })
}

/// Reads the options argument: the current struct or an older version (see
/// [`read_versioned_or_older`]), whose missing fields take their defaults.
///
/// # Safety
/// `ptr` must be NULL or point to a readable struct of the `struct_size` it declares (at
/// least 4 bytes).
unsafe fn read_options(ptr: *const ShapecompReconstructOptions) -> AbiResult<Option<ShapecompReconstructOptions>> {
    // SAFETY: forwarded contract; the sizes are those of prefixes of the struct.
    unsafe { read_versioned_or_older(ptr, "options", &RECONSTRUCT_OPTIONS_OLDER) }
}

/// Views an optional modified-normal descriptor, checked against the frame.
///
/// # Safety
/// `ptr` must be NULL or point to a readable descriptor of readable memory.
pub unsafe fn modified_view<'a>(
    ptr: *const ShapecompImage,
    frame: &Frame,
) -> AbiResult<Option<(ImageView<'a>, Region)>> {
    // SAFETY: forwarded contract.
    let Some(desc) = (unsafe { try_opt_ref(ptr, "modified_normal") })? else { return Ok(None) };
    // SAFETY: forwarded contract.
    let Some((view, region)) = (unsafe { desc.view("modified_normal") })? else { return Ok(None) };
    check_view("modified_normal", &view, frame.size(), 3)?;
    Ok(Some((view, region)))
}

/// Borrows an object of a handle by index.
fn object(envs: &Environments, index: usize) -> AbiResult<&ObjectEnvironment> {
    envs.objects().get(index).ok_or_else(|| {
        AbiError::invalid_parameter(
            "index",
            format!("{index} is out of range (the handle holds {} object(s))", envs.len()),
        )
    })
}

/// Writes the number of reconstructed objects to `*out`.
///
/// # Safety
/// `envs` is any pointer (NULL, freed and foreign handles are detected); `out` must be NULL or point to a writable `size_t`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_environments_count(
    envs: *const ShapecompEnvironments,
    out: *mut usize,
) -> ShapecompStatus {
    ffi_boundary(|| {
        // SAFETY: the caller's contract.
        // The call holds its own reference: a free elsewhere cannot pull it away.
        let held = unsafe { ShapecompEnvironments::try_borrow(envs, "envs") }?;
        let envs: &Environments = &held;
        let out = Out::required(out, "out")?;
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(envs.len()) };
        Ok(())
    })
}

/// Writes the id of object `index` (0-based, in increasing id order) to `*out`.
///
/// # Safety
/// `envs` is any pointer (NULL, freed and foreign handles are detected); `out` must be NULL or point to a writable `float`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_environments_id(
    envs: *const ShapecompEnvironments,
    index: usize,
    out: *mut f32,
) -> ShapecompStatus {
    ffi_boundary(|| {
        // SAFETY: the caller's contract.
        // The call holds its own reference: a free elsewhere cannot pull it away.
        let held = unsafe { ShapecompEnvironments::try_borrow(envs, "envs") }?;
        let envs: &Environments = &held;
        let out = Out::required(out, "out")?;
        let id = object(envs, index)?.id;
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(id) };
        Ok(())
    })
}

/// Writes the fit statistics of object `index` to `*out`.
///
/// # Safety
/// `envs` is any pointer (NULL, freed and foreign handles are detected); `out` must be NULL or point to a writable
/// `ShapecompObjectInfo`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_environments_object_info(
    envs: *const ShapecompEnvironments,
    index: usize,
    out: *mut ShapecompObjectInfo,
) -> ShapecompStatus {
    ffi_boundary(|| {
        // SAFETY: the caller's contract.
        // The call holds its own reference: a free elsewhere cannot pull it away.
        let held = unsafe { ShapecompEnvironments::try_borrow(envs, "envs") }?;
        let envs: &Environments = &held;
        let out = Out::required(out, "out")?;
        let o = object(envs, index)?;
        let info = ShapecompObjectInfo {
            id: o.id,
            sh_order: o.diffuse.order() as u32,
            pixels: o.stats.pixels as u64,
            active_constraints: o.stats.active_constraints.map(|n| n as u64),
            max_violation: o.stats.max_violation,
            rms_residual: o.stats.rms_residual,
        };
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(info) };
        Ok(())
    })
}

/// Writes the directional light of object `index` to `*out` (`present` 0 where it has none).
///
/// # Safety
/// `envs` is any pointer (NULL, freed and foreign handles are detected); `out` must be NULL or point to a writable
/// `ShapecompDirectionalLight`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_environments_directional_light(
    envs: *const ShapecompEnvironments,
    index: usize,
    out: *mut ShapecompDirectionalLight,
) -> ShapecompStatus {
    ffi_boundary(|| {
        // SAFETY: the caller's contract.
        // The call holds its own reference: a free elsewhere cannot pull it away.
        let held = unsafe { ShapecompEnvironments::try_borrow(envs, "envs") }?;
        let envs: &Environments = &held;
        let out = Out::required(out, "out")?;
        let o = object(envs, index)?;
        let light = o.sun.map_or(ShapecompDirectionalLight::default(), |l| ShapecompDirectionalLight {
            present: 1,
            direction: l.direction.to_array(),
            colour: l.colour,
        });
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(light) };
        Ok(())
    })
}

/// Copies the diffuse SH coefficients of object `index` into `coeffs`: `needed` floats,
/// `coeffs[3 * i + c]` for SH index `i = l(l+1) + m` and channel `c` (R, G, B).
///
/// `needed`, if not NULL, receives the number of floats (`3 * (sh_order + 1)^2`) both on
/// success and on `SHAPECOMP_STATUS_BUFFER_TOO_SMALL` (when `len` is smaller; `coeffs` is
/// then untouched). `coeffs` may be NULL when `len` is 0, to query the size.
///
/// # Safety
/// `envs` is any pointer (NULL, freed and foreign handles are detected); `coeffs` must be NULL or valid for writes of `len`
/// floats; `needed` must be NULL or point to a writable `size_t`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_environments_diffuse_sh(
    envs: *const ShapecompEnvironments,
    index: usize,
    coeffs: *mut f32,
    len: usize,
    needed: *mut usize,
) -> ShapecompStatus {
    ffi_boundary(|| {
        // SAFETY: the caller's contract.
        // The call holds its own reference: a free elsewhere cannot pull it away.
        let held = unsafe { ShapecompEnvironments::try_borrow(envs, "envs") }?;
        let envs: &Environments = &held;
        let needed = Out::optional(needed, "needed")?;
        let o = object(envs, index)?;
        let flat: Vec<f32> = o.diffuse.coeffs().iter().flatten().copied().collect();
        if let Some(n) = needed {
            // SAFETY: checked non-NULL and aligned; writable per the contract.
            unsafe { n.write(flat.len()) };
        }
        if len < flat.len() {
            return Err(AbiError::BufferTooSmall { name: "coeffs", needed: flat.len(), given: len, unit: "float(s)" });
        }
        if coeffs.is_null() {
            return Err(AbiError::NullArgument { name: "coeffs" });
        }
        if !coeffs.is_aligned() {
            return Err(AbiError::invalid_parameter("coeffs", "pointer is misaligned"));
        }
        // SAFETY: `coeffs` is non-NULL, aligned and valid for `len >= flat.len()` floats;
        // `flat` is a separate Rust allocation.
        unsafe { std::ptr::copy_nonoverlapping(flat.as_ptr(), coeffs, flat.len()) };
        Ok(())
    })
}

/// Releases a handle. NULL is a no-op. Calls running on other threads with the same handle
/// keep their own reference until they return.
///
/// A pointer that is not a live handle — freed already, or never returned by
/// `shapecomp_reconstruct` — is detected and changes nothing; the message is left for
/// `shapecomp_last_error` (a successful free clears it). Every call taking a handle detects
/// the same and returns `SHAPECOMP_STATUS_INVALID_PARAMETER`: handles are tokens, never
/// reused, not addresses.
///
/// # Safety
/// None beyond the function's own: `envs` is never dereferenced.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_environments_free(envs: *mut ShapecompEnvironments) {
    // The status is not returned (the function is void); the message is recorded.
    // SAFETY: `envs` is never dereferenced: handles are tokens, looked up in the registry.
    let _ = ffi_boundary(|| unsafe { ShapecompEnvironments::free(envs, "envs") });
}
