//! The camera descriptor.
//!
//! Conventions are the library's (see `core::camera`): camera space is right-handed, x
//! right, y up, the camera looks down −z; `camera_to_world` is a 4×4 matrix stored
//! row-major with the translation in the last column (the layout of the CLI's camera JSON);
//! the horizontal field of view spans the image width.

use super::error::{AbiError, AbiResult};
use super::handle::{read_versioned, Versioned};
use super::status::ShapecompStatus;
use super::{boundary::ffi_boundary, handle::Out};
use crate::core::camera::{Camera, Projection};
use glam::DMat4;

/// How camera rays leave the eye (one of the `SHAPECOMP_PROJECTION_*` values).
pub type ShapecompProjection = u32;

/// Parallel rays along −z; `ortho_scale` is the view width in world units.
pub const SHAPECOMP_PROJECTION_ORTHOGRAPHIC: ShapecompProjection = 0;
/// Pinhole camera with horizontal field of view `fov_x_radians`.
pub const SHAPECOMP_PROJECTION_PERSPECTIVE: ShapecompProjection = 1;

/// A camera. Initialize with `shapecomp_camera_default`, then set the fields.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct ShapecompCamera {
    /// `sizeof(ShapecompCamera)`, set by `shapecomp_camera_default`.
    pub struct_size: u32,
    /// `SHAPECOMP_PROJECTION_ORTHOGRAPHIC` or `SHAPECOMP_PROJECTION_PERSPECTIVE`.
    pub projection: ShapecompProjection,
    /// Image size the intrinsics refer to; 0 × 0 = the frame's size. Its aspect ratio must
    /// match the frame's (the frame may be a proxy of it).
    pub width: u32,
    pub height: u32,
    /// Horizontal field of view in radians, in (0, π); perspective only.
    pub fov_x_radians: f64,
    /// View width in world units, > 0; orthographic only.
    pub ortho_scale: f64,
    /// Camera-to-world pose, row-major 4×4, translation in the last column. Its rotation
    /// part must not be singular or mirrored.
    pub camera_to_world: [f64; 16],
}

// SAFETY: repr(C), first field `u32 struct_size`, plain numbers only.
unsafe impl Versioned for ShapecompCamera {
    const NAME: &'static str = "ShapecompCamera";
    const DEFAULT_FN: &'static str = "shapecomp_camera_default";
}

const IDENTITY: [f64; 16] = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];

impl Default for ShapecompCamera {
    /// Orthographic, scale 1, identity pose (world space = camera space), frame-sized.
    fn default() -> Self {
        ShapecompCamera {
            struct_size: std::mem::size_of::<ShapecompCamera>() as u32,
            projection: SHAPECOMP_PROJECTION_ORTHOGRAPHIC,
            width: 0,
            height: 0,
            fov_x_radians: 0.0,
            ortho_scale: 1.0,
            camera_to_world: IDENTITY,
        }
    }
}

impl ShapecompCamera {
    /// The library camera for a frame of `frame_size`.
    pub fn to_camera(&self, name: &str, frame_size: (usize, usize)) -> AbiResult<Camera> {
        let projection = match self.projection {
            SHAPECOMP_PROJECTION_ORTHOGRAPHIC => Projection::Orthographic { scale: self.ortho_scale },
            SHAPECOMP_PROJECTION_PERSPECTIVE => Projection::Perspective { fov_x: self.fov_x_radians },
            other => {
                return Err(AbiError::UnknownEnum {
                    name: format!("{name}.projection"),
                    value: other,
                    expected: "SHAPECOMP_PROJECTION_ORTHOGRAPHIC = 0 or SHAPECOMP_PROJECTION_PERSPECTIVE = 1",
                })
            }
        };
        let (width, height) = match (self.width, self.height) {
            (0, 0) => frame_size,
            (w, h) => (w as usize, h as usize),
        };
        // Row-major in, column-major glam.
        let mut cols = [0.0; 16];
        for r in 0..4 {
            for c in 0..4 {
                cols[c * 4 + r] = self.camera_to_world[r * 4 + c];
            }
        }
        Ok(Camera::new(projection, DMat4::from_cols_array(&cols), width, height)?)
    }
}

/// Writes the default camera (orthographic, scale 1, identity pose, frame-sized) to `out`.
///
/// # Safety
/// `out` must be NULL (→ `SHAPECOMP_STATUS_NULL_ARGUMENT`) or point to a writable
/// `ShapecompCamera`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_camera_default(out: *mut ShapecompCamera) -> ShapecompStatus {
    ffi_boundary(|| {
        let out = Out::required(out, "out")?;
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(ShapecompCamera::default()) };
        Ok(())
    })
}

/// Reads the optional camera of a frame.
///
/// # Safety
/// `ptr` must be NULL or point to a readable `ShapecompCamera` (at least its
/// `struct_size` field when the size is not this library's).
pub unsafe fn read_camera(ptr: *const ShapecompCamera, frame_size: (usize, usize)) -> AbiResult<Option<Camera>> {
    // SAFETY: forwarded contract.
    match unsafe { read_versioned(ptr, "camera") }? {
        None => Ok(None),
        Some(c) => c.to_camera("camera", frame_size).map(Some),
    }
}
