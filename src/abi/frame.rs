//! The frame descriptor: one rendered frame's passes, as image descriptors.
//!
//! Required: `beauty` (RGB or RGBA), `diffuse`, `normal` (xyz in the first three channels).
//! Optional (all-zero descriptor = absent, with the defaults of docs/conventions.md): `diffuse_color`
//! (required when `diffuse_form` is SPLIT), `reflection` and `reflection_color` (no
//! reflection pass = no reflection term), `id` (absent = one object, id 0), `ao` and
//! `reflection_occlusion` (absent = 1, unoccluded), `alpha` (absent = 1 on every pixel with
//! a valid normal), `depth` (camera depth, splits reflection patches at occluding contours;
//! absent = split at normal creases only). Every present buffer must be the beauty's size; shading and normal
//! buffers need 3 channels, the scalar ones 1 (the first channel is read).
//!
//! Buffers are named in error messages by their field names (`diffuse_color`, …).

use super::camera::{read_camera, ShapecompCamera};
use super::error::{AbiError, AbiResult};
use super::handle::{Out, Versioned};
use super::image::{Region, ShapecompImage};
use super::status::ShapecompStatus;
use super::{boundary::ffi_boundary, handle::read_versioned};
use crate::core::frame::{FrameInputs, NormalSpace, ShadingInput};
use crate::core::image::ImageView;
use crate::Error;

/// How a shading term is given (one of the `SHAPECOMP_SHADING_FORM_*` values).
pub type ShapecompShadingForm = u32;

/// The buffer is the term's full contribution to the beauty (for example D0); the colour
/// buffer is optional and, when given, lighting is reconstructed on `shading / colour`.
pub const SHAPECOMP_SHADING_FORM_TOTAL: ShapecompShadingForm = 0;
/// The buffer is the light pass (Cycles: DiffDir + DiffInd) and the colour buffer, which is
/// then required, the colour pass (DiffCol): the term is `light · colour`.
pub const SHAPECOMP_SHADING_FORM_SPLIT: ShapecompShadingForm = 1;

/// Space the normal buffers are in (one of the `SHAPECOMP_NORMAL_SPACE_*` values).
pub type ShapecompNormalSpace = u32;

/// Camera space: x right, y up, z toward the viewer.
pub const SHAPECOMP_NORMAL_SPACE_CAMERA: ShapecompNormalSpace = 0;
/// World space: the frame's camera (required) rotates normals into camera space.
pub const SHAPECOMP_NORMAL_SPACE_WORLD: ShapecompNormalSpace = 1;

/// One frame's passes. Initialize with `shapecomp_frame_default` (every buffer absent),
/// then fill in the buffers.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct ShapecompFrame {
    /// `sizeof(ShapecompFrame)`, set by `shapecomp_frame_default`.
    pub struct_size: u32,
    /// Form of `diffuse` / `diffuse_color`: a `SHAPECOMP_SHADING_FORM_*` value.
    pub diffuse_form: ShapecompShadingForm,
    /// Form of `reflection` / `reflection_color`: a `SHAPECOMP_SHADING_FORM_*` value.
    pub reflection_form: ShapecompShadingForm,
    /// Space of `normal` and of the modified normals: a `SHAPECOMP_NORMAL_SPACE_*` value.
    pub normal_space: ShapecompNormalSpace,
    /// The image to edit, RGB(A); channels past RGB are passed through.
    pub beauty: ShapecompImage,
    /// Diffuse shading D0 (TOTAL) or diffuse light (SPLIT), RGB.
    pub diffuse: ShapecompImage,
    /// Diffuse colour (albedo), RGB; optional for TOTAL, required for SPLIT.
    pub diffuse_color: ShapecompImage,
    /// Reflection shading R0 (TOTAL) or reflection light (SPLIT), RGB; optional.
    pub reflection: ShapecompImage,
    /// Reflection colour, RGB; optional for TOTAL, required for SPLIT.
    pub reflection_color: ShapecompImage,
    /// Normals n, xyz in [-1, 1] (renormalized when read; zero = no surface).
    pub normal: ShapecompImage,
    /// Surface ids, first channel; optional.
    pub id: ShapecompImage,
    /// Ambient occlusion αD, first channel, 1 = unoccluded; optional.
    pub ao: ShapecompImage,
    /// Reflection occlusion αR, first channel; optional.
    pub reflection_occlusion: ShapecompImage,
    /// Coverage α, first channel; optional.
    pub alpha: ShapecompImage,
    /// Camera depth, first channel; optional.
    pub depth: ShapecompImage,
    /// The camera, or NULL: orthographic, normals taken as camera space (then
    /// `normal_space` must be CAMERA).
    pub camera: *const ShapecompCamera,
}

// SAFETY: repr(C), first field `u32 struct_size`, integers and raw pointers only.
unsafe impl Versioned for ShapecompFrame {
    const NAME: &'static str = "ShapecompFrame";
    const DEFAULT_FN: &'static str = "shapecomp_frame_default";
}

impl Default for ShapecompFrame {
    fn default() -> Self {
        let a = ShapecompImage::ABSENT;
        ShapecompFrame {
            struct_size: std::mem::size_of::<ShapecompFrame>() as u32,
            diffuse_form: SHAPECOMP_SHADING_FORM_TOTAL,
            reflection_form: SHAPECOMP_SHADING_FORM_TOTAL,
            normal_space: SHAPECOMP_NORMAL_SPACE_CAMERA,
            beauty: a,
            diffuse: a,
            diffuse_color: a,
            reflection: a,
            reflection_color: a,
            normal: a,
            id: a,
            ao: a,
            reflection_occlusion: a,
            alpha: a,
            depth: a,
            camera: std::ptr::null(),
        }
    }
}

/// Writes a frame with every buffer absent, TOTAL shading forms, camera-space normals and
/// no camera to `out`.
///
/// # Safety
/// `out` must be NULL (→ `SHAPECOMP_STATUS_NULL_ARGUMENT`) or point to a writable
/// `ShapecompFrame`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_frame_default(out: *mut ShapecompFrame) -> ShapecompStatus {
    ffi_boundary(|| {
        let out = Out::required(out, "out")?;
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(ShapecompFrame::default()) };
        Ok(())
    })
}

/// A frame turned into the library's inputs, with the memory each buffer covers (so the
/// caller can reject an output that overlaps an input).
pub struct Frame<'a> {
    pub inputs: FrameInputs<'a>,
    pub regions: Vec<(&'static str, Region)>,
}

impl<'a> Frame<'a> {
    /// Reads and validates a frame descriptor argument.
    ///
    /// # Safety
    /// `ptr` must be NULL or point to a readable `ShapecompFrame` whose image descriptors
    /// and camera pointer satisfy their own contracts for `'a`.
    pub unsafe fn from_ptr(ptr: *const ShapecompFrame) -> AbiResult<Frame<'a>> {
        // SAFETY: forwarded contract.
        let desc = unsafe { read_versioned(ptr, "frame") }?.ok_or(AbiError::NullArgument { name: "frame" })?;
        // SAFETY: forwarded contract.
        unsafe { Frame::from_desc(&desc) }
    }

    /// # Safety
    /// As [`Frame::from_ptr`], for a descriptor already read.
    pub unsafe fn from_desc(d: &ShapecompFrame) -> AbiResult<Frame<'a>> {
        let mut regions = Regions::new();
        // SAFETY: the caller guarantees the memory `d.beauty` describes (this function's contract).
        let beauty = unsafe { regions.req(&d.beauty, "beauty", "the image to edit") }?;
        let size = (beauty.width(), beauty.height());
        // SAFETY: the caller guarantees the memory `d.diffuse` describes (this function's contract).
        let diffuse = unsafe { regions.req(&d.diffuse, "diffuse", "the diffuse shading pass") }?;
        // SAFETY: the caller guarantees the memory `d.diffuse_color` describes (this function's contract).
        let diffuse_color = unsafe { regions.opt(&d.diffuse_color, "diffuse_color") }?;
        // SAFETY: the caller guarantees the memory `d.reflection` describes (this function's contract).
        let reflection = unsafe { regions.opt(&d.reflection, "reflection") }?;
        // SAFETY: the caller guarantees the memory `d.reflection_color` describes (this function's contract).
        let reflection_color = unsafe { regions.opt(&d.reflection_color, "reflection_color") }?;
        // SAFETY: the caller guarantees the memory `d.normal` describes (this function's contract).
        let normal = unsafe { regions.req(&d.normal, "normal", "the normal pass") }?;
        // SAFETY: the caller guarantees the memory `d.id` describes (this function's contract).
        let id = unsafe { regions.opt(&d.id, "id") }?;
        // SAFETY: the caller guarantees the memory `d.ao` describes (this function's contract).
        let ao = unsafe { regions.opt(&d.ao, "ao") }?;
        // SAFETY: the caller guarantees the memory `d.reflection_occlusion` describes (this function's contract).
        let reflection_occlusion = unsafe { regions.opt(&d.reflection_occlusion, "reflection_occlusion") }?;
        // SAFETY: the caller guarantees the memory `d.alpha` describes (this function's contract).
        let alpha = unsafe { regions.opt(&d.alpha, "alpha") }?;
        // SAFETY: the caller guarantees the memory `d.depth` describes (this function's contract).
        let depth = unsafe { regions.opt(&d.depth, "depth") }?;

        // Sizes and channels, named by field (the core check names its own roles).
        check_view("beauty", &beauty, size, 3)?;
        for (name, view) in
            [("diffuse", Some(&diffuse)), ("diffuse_color", diffuse_color.as_ref()), ("normal", Some(&normal))]
                .into_iter()
                .chain([("reflection", reflection.as_ref()), ("reflection_color", reflection_color.as_ref())])
        {
            if let Some(v) = view {
                check_view(name, v, size, 3)?;
            }
        }
        for (name, view) in [
            ("id", &id),
            ("ao", &ao),
            ("reflection_occlusion", &reflection_occlusion),
            ("alpha", &alpha),
            ("depth", &depth),
        ] {
            if let Some(v) = view {
                check_view(name, v, size, 1)?;
            }
        }

        let diffuse = shading("diffuse", d.diffuse_form, diffuse, diffuse_color)?;
        let reflection = match (reflection, reflection_color) {
            (Some(r), c) => Some(shading("reflection", d.reflection_form, r, c)?),
            (None, Some(_)) => {
                return Err(Error::missing("reflection", "reflection_color is given without the reflection pass").into())
            }
            (None, None) => None,
        };
        let normal_space = match d.normal_space {
            SHAPECOMP_NORMAL_SPACE_CAMERA => NormalSpace::Camera,
            SHAPECOMP_NORMAL_SPACE_WORLD => NormalSpace::World,
            other => {
                return Err(AbiError::UnknownEnum {
                    name: "frame.normal_space".into(),
                    value: other,
                    expected: "SHAPECOMP_NORMAL_SPACE_CAMERA = 0 or SHAPECOMP_NORMAL_SPACE_WORLD = 1",
                })
            }
        };
        // SAFETY: forwarded contract.
        let camera = unsafe { read_camera(d.camera, size) }?;
        let mut inputs = FrameInputs::new(beauty, diffuse, normal);
        inputs.reflection = reflection;
        inputs.normal_space = normal_space;
        inputs.id = id;
        inputs.ao = ao;
        inputs.reflection_occlusion = reflection_occlusion;
        inputs.alpha = alpha;
        inputs.depth = depth;
        inputs.camera = camera;
        inputs.validate()?;
        Ok(Frame { inputs, regions: regions.0 })
    }

    /// Size of the frame (the beauty's).
    pub fn size(&self) -> (usize, usize) {
        (self.inputs.width(), self.inputs.height())
    }
}

/// Views of a call's input buffers, remembering the memory each covers (for the output's
/// overlap check).
pub(super) struct Regions(pub(super) Vec<(&'static str, Region)>);

impl Regions {
    pub(super) fn new() -> Regions {
        Regions(Vec::new())
    }

    /// # Safety
    /// As [`ShapecompImage::view`].
    pub(super) unsafe fn opt<'a>(
        &mut self,
        d: &ShapecompImage,
        name: &'static str,
    ) -> AbiResult<Option<ImageView<'a>>> {
        // SAFETY: forwarded contract.
        Ok(unsafe { d.view(name) }?.map(|(view, region)| {
            self.0.push((name, region));
            view
        }))
    }

    /// # Safety
    /// As [`ShapecompImage::view`].
    pub(super) unsafe fn req<'a>(
        &mut self,
        d: &ShapecompImage,
        name: &'static str,
        hint: &str,
    ) -> AbiResult<ImageView<'a>> {
        // SAFETY: forwarded contract.
        unsafe { self.opt(d, name) }?.ok_or_else(|| Error::missing(name, hint).into())
    }
}

/// Checks that `view` covers a `size` frame with at least `needed` channels.
pub fn check_view(name: &str, view: &ImageView, size: (usize, usize), needed: usize) -> AbiResult<()> {
    check_geometry(name, (view.width(), view.height()), view.channels(), size, needed)
}

/// As [`check_view`], from the numbers.
pub fn check_geometry(
    name: &str,
    found: (usize, usize),
    channels: usize,
    size: (usize, usize),
    needed: usize,
) -> AbiResult<()> {
    if found != size {
        return Err(Error::SizeMismatch { buffer: name.to_string(), expected: size, found }.into());
    }
    if channels < needed {
        return Err(Error::TooFewChannels { buffer: name.to_string(), needed, found: channels }.into());
    }
    Ok(())
}

fn shading<'a>(
    name: &str,
    form: ShapecompShadingForm,
    main: ImageView<'a>,
    color: Option<ImageView<'a>>,
) -> AbiResult<ShadingInput<'a>> {
    match form {
        SHAPECOMP_SHADING_FORM_TOTAL => Ok(ShadingInput::Total { shading: main, color }),
        SHAPECOMP_SHADING_FORM_SPLIT => match color {
            Some(color) => Ok(ShadingInput::Split { light: main, color }),
            None => Err(Error::missing(
                &format!("{name}_color"),
                format!("{name}_form is SHAPECOMP_SHADING_FORM_SPLIT, which multiplies the light pass by its colour"),
            )
            .into()),
        },
        other => Err(AbiError::UnknownEnum {
            name: format!("frame.{name}_form"),
            value: other,
            expected: "SHAPECOMP_SHADING_FORM_TOTAL = 0 or SHAPECOMP_SHADING_FORM_SPLIT = 1",
        }),
    }
}
