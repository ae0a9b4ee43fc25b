//! Recompositing: reshade an edited normal buffer with a frame's environments, into the
//! caller's image.
//!
//! With kD = kR = 1 and the modified normals equal to the originals, the output equals the
//! beauty bit for bit (linear composition); only pixels of reconstructed ids are changed,
//! every other pixel is copied from the beauty. Objects with a reflection map get their
//! reflection reshaded too; the others keep it as rendered (R~ = R0, with the Fresnel
//! gain where they have curves).

use super::boundary::ffi_boundary;
use super::environments::{modified_view, ShapecompEnvironments};
use super::error::{AbiError, AbiResult};
use super::frame::{check_geometry, Frame, ShapecompFrame};
use super::handle::{read_versioned_or_older, try_ref, ArcHandle, OlderVersion, Out, Versioned};
use super::image::{ShapecompImage, ShapecompMutImage};
use super::status::ShapecompStatus;
use crate::core::environments::Environments;
use crate::core::frame::FrameInputs;
use crate::core::image::{ImageView, ImageViewMut};
use crate::core::recomposite::{
    recomposite, Composition, DiffuseOcclusion, RecompositeParams, RecompositeReport, ReflectionOcclusion,
};
use crate::Error;

/// How reshaded terms are combined with the beauty (one of the `SHAPECOMP_COMPOSITION_*`
/// values).
pub type ShapecompComposition = u32;

/// `out = I + α·((kD·D~ − D0) + (kR·R~ − R0))`: linear, scene-referred beauty (default).
pub const SHAPECOMP_COMPOSITION_LINEAR: ShapecompComposition = 0;
/// `out = α·(kD·D~ + kR·R~)^(1/γ) + (1 − α)·I`: the thesis' form for a display-encoded
/// beauty.
pub const SHAPECOMP_COMPOSITION_GAMMA: ShapecompComposition = 1;

/// How the reflection occlusion enters the reshaded reflection (one of the
/// `SHAPECOMP_REFLECTION_OCCLUSION_*` values).
pub type ShapecompReflectionOcclusion = u32;

/// The thesis' Eq. 5.4: `R~ = R0 + ν·cR·αR·(S·R(r~) − R0)`.
pub const SHAPECOMP_REFLECTION_OCCLUSION_BLEND: ShapecompReflectionOcclusion = 0;
/// αR is not read: `R~ = R0 + ν·cR·(S·R(r~) − R0)`.
pub const SHAPECOMP_REFLECTION_OCCLUSION_IGNORE: ShapecompReflectionOcclusion = 1;
/// Only the change of the looked-up environment moves, αR is not read:
/// `R~ = max(0, R0 + cR·S·(R(r~) − R(r)))`.
pub const SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL: ShapecompReflectionOcclusion = 2;
/// The residual form with the environment's change weighted by αR (for a reflection
/// occlusion pass that gives the visible share of the glossy lobe).
pub const SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL_VISIBLE: ShapecompReflectionOcclusion = 3;
/// The residual form with the environment's change scaled per channel by
/// `min(1, R0 / (S·R(r)))`, what the pixel shows of the looked-up environment; αR is not
/// read. The default.
pub const SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL_FIT: ShapecompReflectionOcclusion = 4;

/// What scales the reshaded diffuse change (one of the `SHAPECOMP_DIFFUSE_OCCLUSION_*`
/// values).
pub type ShapecompDiffuseOcclusion = u32;

/// The thesis' Eq. 5.3: the ambient occlusion pass αD.
pub const SHAPECOMP_DIFFUSE_OCCLUSION_AMBIENT: ShapecompDiffuseOcclusion = 0;
/// The pixel's visibility of the fitted lighting, `min(1, L0 / D(n))`; αD is not read.
pub const SHAPECOMP_DIFFUSE_OCCLUSION_FIT_VISIBILITY: ShapecompDiffuseOcclusion = 1;

/// Parameters of `shapecomp_recomposite`. Initialize with
/// `shapecomp_recomposite_params_default`, then change fields.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct ShapecompRecompositeParams {
    /// `sizeof(ShapecompRecompositeParams)`, set by the `_default` function.
    pub struct_size: u32,
    /// Gain kD on the diffuse term, finite and ≥ 0 (1 = as rendered).
    pub k_diffuse: f32,
    /// Gain kR on the reflection term, finite and ≥ 0 (1 = as rendered).
    pub k_reflection: f32,
    /// A `SHAPECOMP_COMPOSITION_*` value.
    pub composition: ShapecompComposition,
    /// γ of `SHAPECOMP_COMPOSITION_GAMMA`, finite and > 0 (default 2.2); read only for that
    /// composition.
    pub gamma: f32,
    /// ε of Eq. 5.4 in radians, finite and > 0 (default 0.005π): the angle between the
    /// original and modified reflection vectors at which the reconstructed reflection fully
    /// replaces the rendered one.
    pub epsilon: f32,
    /// A `SHAPECOMP_REFLECTION_OCCLUSION_*` value. Added after `epsilon`: a caller whose
    /// `struct_size` ends there gets the default.
    pub reflection_occlusion: ShapecompReflectionOcclusion,
    /// A `SHAPECOMP_DIFFUSE_OCCLUSION_*` value. Added with `reflection_occlusion`.
    pub diffuse_occlusion: ShapecompDiffuseOcclusion,
    /// κ in [0, 1] of `SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL` (default 1): the share of what
    /// the map does not hold at the rendered direction, `R0 − S·R(r)`, that stays where it
    /// was rendered; 0 replaces it by the lookup. Added with `reflection_occlusion`.
    pub residual_share: f32,
    /// Farthest pixel, in pixels, from which an edited pixel's reflection is read off the
    /// rendered image: where the same object shows the edited reflected direction that
    /// close, its (denoised) rendered reflection replaces the map's change. 0 turns it off;
    /// finite and at most 64 (default 8). Added after `residual_share`: a caller whose
    /// `struct_size` ends there gets the default.
    pub transport_distance: f32,
    /// Nonzero (the default): scale the specular and diffuse colours of each edited pixel by
    /// its object's fitted curves of each colour over the angle between the normal and the
    /// view (Fresnel), from the rendered normal's angle to the edited one's. 0 keeps the
    /// colours as rendered (the thesis). Added after `transport_distance`: a caller whose
    /// `struct_size` ends there gets the default.
    pub fresnel: u32,
    /// Nonzero (the default): bump shadowing. The edited normal is a shading normal on the
    /// rendered surface, whose tangent plane still blocks the light from below it: the
    /// diffuse change uses `c·D(ñ)` with `c = 1 − |ñ − n|²/4 = (1 + n·ñ)/2`, the share of a
    /// uniform environment's light on ñ that comes from above the surface; on objects with a
    /// reflection map, the reflection is scaled down where the edited reflected direction
    /// sinks below the surface (it meets the surface, not the environment). 0 uses `D(ñ)`
    /// and the reflection as reshaded (the thesis). Added after `fresnel`: a caller whose `struct_size` ends there gets the
    /// default.
    pub bump_shadowing: u32,
}

/// `struct_size` of the fourth version of [`ShapecompRecompositeParams`], which ended at
/// `fresnel` (44 bytes): still accepted, with `bump_shadowing` at its default.
pub const RECOMPOSITE_PARAMS_V4_SIZE: usize = std::mem::offset_of!(ShapecompRecompositeParams, bump_shadowing);

/// `struct_size` of the third version of [`ShapecompRecompositeParams`], which ended at
/// `transport_distance` (40 bytes): still accepted, with `fresnel` at its default.
pub const RECOMPOSITE_PARAMS_V3_SIZE: usize = std::mem::offset_of!(ShapecompRecompositeParams, fresnel);

/// `struct_size` of the second version of [`ShapecompRecompositeParams`], which ended at
/// `residual_share` (36 bytes): still accepted, with `transport_distance` at its default.
pub const RECOMPOSITE_PARAMS_V2_SIZE: usize = std::mem::offset_of!(ShapecompRecompositeParams, transport_distance);

/// `struct_size` of the first version of [`ShapecompRecompositeParams`], which ended at
/// `epsilon` (24 bytes): still accepted, with the later fields at their defaults.
pub const RECOMPOSITE_PARAMS_V1_SIZE: usize = std::mem::offset_of!(ShapecompRecompositeParams, reflection_occlusion);

// SAFETY: repr(C), first field `u32 struct_size`, numbers only.
unsafe impl Versioned for ShapecompRecompositeParams {
    const NAME: &'static str = "ShapecompRecompositeParams";
    const DEFAULT_FN: &'static str = "shapecomp_recomposite_params_default";
}

/// γ of the thesis' display-encoded form.
const DEFAULT_GAMMA: f32 = 2.2;

impl Default for ShapecompRecompositeParams {
    /// The library's defaults ([`RecompositeParams::default`]), γ = 2.2 for GAMMA.
    fn default() -> Self {
        let d = RecompositeParams::default();
        let (composition, gamma) = match d.composition {
            Composition::Linear => (SHAPECOMP_COMPOSITION_LINEAR, DEFAULT_GAMMA),
            Composition::Gamma(g) => (SHAPECOMP_COMPOSITION_GAMMA, g),
        };
        ShapecompRecompositeParams {
            struct_size: std::mem::size_of::<ShapecompRecompositeParams>() as u32,
            k_diffuse: d.k_diffuse,
            k_reflection: d.k_reflection,
            composition,
            gamma,
            epsilon: d.epsilon,
            reflection_occlusion: match d.reflection_occlusion {
                ReflectionOcclusion::Blend => SHAPECOMP_REFLECTION_OCCLUSION_BLEND,
                ReflectionOcclusion::Ignore => SHAPECOMP_REFLECTION_OCCLUSION_IGNORE,
                ReflectionOcclusion::Residual => SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL,
                ReflectionOcclusion::ResidualVisible => SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL_VISIBLE,
                ReflectionOcclusion::ResidualFit => SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL_FIT,
            },
            diffuse_occlusion: match d.diffuse_occlusion {
                DiffuseOcclusion::AmbientOcclusion => SHAPECOMP_DIFFUSE_OCCLUSION_AMBIENT,
                DiffuseOcclusion::FitVisibility => SHAPECOMP_DIFFUSE_OCCLUSION_FIT_VISIBILITY,
            },
            residual_share: d.residual_share,
            transport_distance: d.transport_distance,
            fresnel: d.fresnel as u32,
            bump_shadowing: d.bump_shadowing as u32,
        }
    }
}

impl ShapecompRecompositeParams {
    /// The library parameters (validated).
    pub fn to_params(&self) -> AbiResult<RecompositeParams> {
        let composition = match self.composition {
            SHAPECOMP_COMPOSITION_LINEAR => Composition::Linear,
            SHAPECOMP_COMPOSITION_GAMMA => Composition::Gamma(self.gamma),
            other => {
                return Err(AbiError::UnknownEnum {
                    name: "params.composition".into(),
                    value: other,
                    expected: "SHAPECOMP_COMPOSITION_LINEAR = 0 or SHAPECOMP_COMPOSITION_GAMMA = 1",
                })
            }
        };
        let reflection_occlusion = match self.reflection_occlusion {
            SHAPECOMP_REFLECTION_OCCLUSION_BLEND => ReflectionOcclusion::Blend,
            SHAPECOMP_REFLECTION_OCCLUSION_IGNORE => ReflectionOcclusion::Ignore,
            SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL => ReflectionOcclusion::Residual,
            SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL_VISIBLE => ReflectionOcclusion::ResidualVisible,
            SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL_FIT => ReflectionOcclusion::ResidualFit,
            other => {
                return Err(AbiError::UnknownEnum {
                    name: "params.reflection_occlusion".into(),
                    value: other,
                    expected: "SHAPECOMP_REFLECTION_OCCLUSION_BLEND = 0, SHAPECOMP_REFLECTION_OCCLUSION_IGNORE = 1, \
                               SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL = 2, \
                               SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL_VISIBLE = 3 or \
                               SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL_FIT = 4",
                })
            }
        };
        let diffuse_occlusion = match self.diffuse_occlusion {
            SHAPECOMP_DIFFUSE_OCCLUSION_AMBIENT => DiffuseOcclusion::AmbientOcclusion,
            SHAPECOMP_DIFFUSE_OCCLUSION_FIT_VISIBILITY => DiffuseOcclusion::FitVisibility,
            other => {
                return Err(AbiError::UnknownEnum {
                    name: "params.diffuse_occlusion".into(),
                    value: other,
                    expected:
                        "SHAPECOMP_DIFFUSE_OCCLUSION_AMBIENT = 0 or SHAPECOMP_DIFFUSE_OCCLUSION_FIT_VISIBILITY = 1",
                })
            }
        };
        let p = RecompositeParams {
            k_diffuse: self.k_diffuse,
            k_reflection: self.k_reflection,
            composition,
            epsilon: self.epsilon,
            reflection_occlusion,
            diffuse_occlusion,
            residual_share: self.residual_share,
            transport_distance: self.transport_distance,
            fresnel: self.fresnel != 0,
            bump_shadowing: self.bump_shadowing != 0,
            ..RecompositeParams::default()
        };
        p.validate()?;
        Ok(p)
    }
}

/// What `shapecomp_recomposite` did, in pixels.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ShapecompRecompositeReport {
    /// Pixels of reconstructed ids (the ones recomposited).
    pub recomposited: u64,
    /// Of those, pixels whose modified normal differs from the original.
    pub reshaded: u64,
    /// Pixels whose modified normal differs but whose id has no environment (left as
    /// rendered: reconstruct that id to reshade them).
    pub edited_without_environment: u64,
    /// Pixels of reconstructed ids with a zero or non-finite modified normal (treated as
    /// unedited).
    pub invalid_modified_normal: u64,
    /// Pixels of reconstructed ids whose original normal or shading is not finite (left as
    /// rendered).
    pub masked: u64,
    /// Reshaded pixels whose diffuse lookup direction is far from every normal the object
    /// showed: blended toward the rendered diffuse shading.
    pub diffuse_fallback: u64,
    /// Reshaded pixels whose reflection lookup direction is far from every direction the
    /// object's pixels covered: blended toward the rendered reflection.
    pub reflection_fallback: u64,
}

/// The parameters `params` points to (any accepted version; NULL: the defaults), validated.
///
/// # Safety
/// `params` must be NULL or point to a readable `ShapecompRecompositeParams` of the size its
/// `struct_size` states.
pub(super) unsafe fn read_params(params: *const ShapecompRecompositeParams) -> AbiResult<RecompositeParams> {
    let older = [
        OlderVersion { size: RECOMPOSITE_PARAMS_V1_SIZE, fields: RECOMPOSITE_PARAMS_V1_SIZE },
        OlderVersion { size: RECOMPOSITE_PARAMS_V2_SIZE, fields: RECOMPOSITE_PARAMS_V2_SIZE },
        OlderVersion { size: RECOMPOSITE_PARAMS_V3_SIZE, fields: RECOMPOSITE_PARAMS_V3_SIZE },
        OlderVersion { size: RECOMPOSITE_PARAMS_V4_SIZE, fields: RECOMPOSITE_PARAMS_V4_SIZE },
    ];
    // SAFETY: `params` is null or a valid, versioned parameter struct (this function's contract).
    match unsafe { read_versioned_or_older(params, "params", &older) }? {
        Some(p) => p.to_params(),
        None => Ok(RecompositeParams::default()),
    }
}

/// The arguments of a recompositing call, checked and viewed in turn — the environments
/// handle, the output descriptor, the report pointer, the parameters, the frame, the
/// modified normals (`None`: the frame's own; `Some(NULL)` is refused), the output's view
/// (not overlapping any input) — then `run` writes the output and its report is written
/// to `report_out`. Shared by `shapecomp_recomposite` and `shapecomp_relight`.
///
/// # Safety
/// The contract of `shapecomp_recomposite` for every pointer given.
pub(super) unsafe fn recomposite_call(
    envs: *const ShapecompEnvironments,
    frame: *const ShapecompFrame,
    modified_normal: Option<*const ShapecompImage>,
    params: *const ShapecompRecompositeParams,
    out: *const ShapecompMutImage,
    report_out: *mut ShapecompRecompositeReport,
    run: impl FnOnce(
        &FrameInputs,
        &ImageView,
        &Environments,
        &RecompositeParams,
        &mut ImageViewMut,
    ) -> crate::core::error::Result<RecompositeReport>,
) -> AbiResult<()> {
    // The call holds its own reference: a free elsewhere cannot pull it away.
    // SAFETY: `envs` is a token looked up in the registry, never dereferenced.
    let held = unsafe { ShapecompEnvironments::try_borrow(envs, "envs") }?;
    let envs: &Environments = &held;
    // SAFETY: `out` is null or a valid image descriptor (the caller's contract).
    let out_desc = unsafe { try_ref(out, "out") }?;
    let report_out = Out::optional(report_out, "report_out")?;
    // SAFETY: `params` is null or a valid, versioned parameter struct (the caller's contract).
    let params = unsafe { read_params(params) }?;
    // SAFETY: `frame` is null or a valid descriptor whose images the caller guarantees.
    let frame = unsafe { Frame::from_ptr(frame) }?;
    let mut inputs = frame.regions.clone();
    let modified = match modified_normal {
        None => frame.inputs.normal,
        Some(ptr) if ptr.is_null() => return Err(AbiError::NullArgument { name: "modified_normal" }),
        Some(ptr) => {
            // SAFETY: `ptr` is a valid image descriptor (the caller's contract).
            let (view, region) = unsafe { modified_view(ptr, &frame) }?
                .ok_or_else(|| Error::missing("modified_normal", "the edited normals to reshade"))?;
            inputs.push(("modified_normal", region));
            view
        }
    };
    // SAFETY: the caller guarantees the memory `out` describes, not shared with any input.
    let mut view = unsafe { out_desc.view_mut("out", &inputs) }?;
    check_geometry("out", (view.width(), view.height()), view.channels(), frame.size(), 3)?;
    let report = run(&frame.inputs, &modified, envs, &params, &mut view)?;
    if let Some(r) = report_out {
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { r.write(ShapecompRecompositeReport::from(&report)) };
    }
    Ok(())
}

impl From<&RecompositeReport> for ShapecompRecompositeReport {
    fn from(report: &RecompositeReport) -> Self {
        let c = |n: usize| n as u64;
        ShapecompRecompositeReport {
            recomposited: c(report.recomposited),
            reshaded: c(report.reshaded),
            edited_without_environment: c(report.edited_without_environment),
            invalid_modified_normal: c(report.invalid_modified_normal),
            masked: c(report.masked),
            diffuse_fallback: report.per_id.iter().map(|f| f.diffuse_fallback as u64).sum(),
            reflection_fallback: report.per_id.iter().map(|f| f.reflection_fallback as u64).sum(),
        }
    }
}

/// Writes the default recomposite parameters (kD = kR = 1, linear, γ = 2.2) to `out`.
///
/// # Safety
/// `out` must be NULL (→ `SHAPECOMP_STATUS_NULL_ARGUMENT`) or point to a writable
/// `ShapecompRecompositeParams`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_recomposite_params_default(out: *mut ShapecompRecompositeParams) -> ShapecompStatus {
    ffi_boundary(|| {
        let out = Out::required(out, "out")?;
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(ShapecompRecompositeParams::default()) };
        Ok(())
    })
}

/// Recomposites `frame` with the modified normals into `out`.
///
/// `out` must be the frame's size with at least 3 channels; it may have its own row stride
/// (negative for bottom-up) and must not overlap any input buffer in memory
/// (→ `SHAPECOMP_STATUS_ALIASED_BUFFER`). Channels past RGB are copied from the beauty, or
/// set to 1 where the beauty has none. `params` NULL means the defaults; `report_out` may
/// be NULL. Every argument is validated before `out` is written: on any failure except
/// `SHAPECOMP_STATUS_PANIC` the output is untouched (after a panic its content is
/// unspecified). Runs in parallel on the library's thread pool; the result does not
/// depend on the thread count.
///
/// # Safety
/// `envs` is any pointer (NULL, freed and foreign handles are detected); `frame` and `modified_normal` must point to
/// readable descriptors of readable memory; `params` and `report_out` must be NULL or
/// point to a readable (writable) struct; `out` must point to a readable descriptor of
/// memory that is writable for its whole extent. No buffer may be accessed by another
/// thread during the call except for reading the inputs.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_recomposite(
    envs: *const ShapecompEnvironments,
    frame: *const ShapecompFrame,
    modified_normal: *const ShapecompImage,
    params: *const ShapecompRecompositeParams,
    out: *const ShapecompMutImage,
    report_out: *mut ShapecompRecompositeReport,
) -> ShapecompStatus {
    // SAFETY: forwarded contract (this function's).
    ffi_boundary(|| unsafe {
        recomposite_call(envs, frame, Some(modified_normal), params, out, report_out, recomposite)
    })
}
