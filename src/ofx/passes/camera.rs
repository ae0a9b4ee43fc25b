//! The camera parameters of both nodes (used for World normals when no camera file is set):
//! their definition, the rotation orders, and the camera they give, built and checked by
//! `Camera::new` as a camera file is; the camera file itself.

use super::*;
use crate::core::camera::{pose_from_row_major, Camera, Projection};
use crate::ofx::suites::{OfxError, OfxResult, ParamSet};
use glam::DMat3;

/// The camera parameters (used for World normals when no camera file is given).
pub const P_PROJECTION: &str = "projection";
pub const P_ROTATE: &str = "rotate";
pub const P_ROT_ORDER: &str = "rotOrder";
pub const P_CAMERA_MATRIX: &str = "cameraMatrix";
pub const P_LENS: &str = "lens";
pub const P_FOV: &str = "fov";
pub const P_FOCAL: &str = "focal";
pub const P_HAPERTURE: &str = "haperture";
pub const P_ORTHO_SCALE: &str = "orthoScale";
/// Every parameter that changes the camera (for instance-changed checks).
pub const CAMERA_PARAMS: [&str; 11] = [
    P_NORMAL_SPACE,
    P_CAMERA_FILE,
    P_PROJECTION,
    P_ROTATE,
    P_ROT_ORDER,
    P_CAMERA_MATRIX,
    P_LENS,
    P_FOV,
    P_FOCAL,
    P_HAPERTURE,
    P_ORTHO_SCALE,
];
/// Rotation orders of the rotate parameter, as Nuke's `rot_order` lists them.
pub const ROT_ORDERS: [&str; 6] = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"];
/// The default rotation order (Nuke's Camera and Axis nodes: ZXY).
pub const DEFAULT_ROT_ORDER: i32 = 4;

/// The camera parameters: projection, rotate + rotation order or a camera matrix, field of
/// view or focal length + horizontal aperture, orthographic scale.
pub(super) fn define_camera_params(ps: ParamSet) -> OfxResult<()> {
    const UNUSED: &str = "Used for World normals when the camera file is empty";
    define_choice(
        ps,
        P_PROJECTION,
        "projection",
        &format!("How the camera sees the frame (view vectors). {UNUSED}"),
        &["Perspective", "Orthographic"],
        0,
    )?;
    let p = ps.define(kOfxParamTypeDouble3D, P_ROTATE)?;
    p.set_string(kOfxPropLabel, 0, "rotate")?;
    p.set_string(
        kOfxParamPropHint,
        0,
        &format!(
            "Camera rotation in degrees about the world X, Y, Z axes (as Nuke's Camera), applied in the rotation order; the camera looks down its −Z axis with +Y up. {UNUSED} and no camera matrix is given"
        ),
    )?;
    for (i, axis) in ["x", "y", "z"].into_iter().enumerate() {
        p.set_double(kOfxParamPropDefault, i, 0.0)?;
        p.set_double(kOfxParamPropMin, i, -1e6)?;
        p.set_double(kOfxParamPropMax, i, 1e6)?;
        p.set_double(kOfxParamPropDisplayMin, i, -180.0)?;
        p.set_double(kOfxParamPropDisplayMax, i, 180.0)?;
        p.set_string(kOfxParamPropDimensionLabel, i, axis)?;
    }
    define_choice(
        ps,
        P_ROT_ORDER,
        "rotation order",
        "Order in which the rotate angles apply (as Nuke's rot order): ZXY, the default, turns about Z first, then X, then Y, i.e. camera-to-world rotation = Ry·Rx·Rz",
        &ROT_ORDERS,
        DEFAULT_ROT_ORDER,
    )?;
    define_string(
        ps,
        P_CAMERA_MATRIX,
        "camera matrix",
        &format!(
            "Optional camera-to-world 4×4 matrix, 16 numbers row-major with the translation in the last column (as Nuke's world matrix, Blender's matrix_world, the camera file). When set, rotate and rotation order are ignored. {UNUSED}"
        ),
        "",
        false,
    )?;
    define_choice(
        ps,
        P_LENS,
        "lens",
        &format!("Perspective cameras: from the focal length and horizontal aperture (as Nuke's Camera), or from the horizontal field of view. {UNUSED}"),
        &["Focal length + aperture", "Field of view"],
        0,
    )?;
    define_double(ps, P_FOCAL, "focal length (mm)", "Perspective camera focal length", 50.0, (1e-3, 1e5))?.set_double(
        kOfxParamPropDisplayMax,
        0,
        300.0,
    )?;
    define_double(
        ps,
        P_HAPERTURE,
        "horiz aperture (mm)",
        "Perspective camera horizontal aperture (film back width); it spans the frame width",
        24.576,
        (1e-3, 1e5),
    )?
    .set_double(kOfxParamPropDisplayMax, 0, 100.0)?;
    define_double(
        ps,
        P_FOV,
        "field of view (degrees)",
        "Perspective camera horizontal field of view, across the frame width",
        40.0,
        (1e-3, 179.999),
    )?
    .set_double(kOfxParamPropDisplayMax, 0, 179.999)?;
    define_double(ps, P_ORTHO_SCALE, "ortho scale", "Orthographic camera view width in world units", 1.0, (1e-9, 1e9))?;
    Ok(())
}

/// The lens of a perspective camera given by parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lens {
    /// Focal length and horizontal aperture, in mm.
    Focal { focal_mm: f64, aperture_mm: f64 },
    /// Horizontal field of view in degrees.
    FieldOfView { degrees: f64 },
}

/// A camera given by parameters, built and checked as a camera file's is
/// ([`CameraParams::camera`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraParams {
    pub orthographic: bool,
    /// Camera-to-world, row-major, translation in the last column.
    pub camera_to_world: [f64; 16],
    pub lens: Lens,
    pub ortho_scale: f64,
}

/// The camera-to-world rotation of `degrees` about the world X, Y, Z axes applied in
/// `order` (an index into [`ROT_ORDERS`]; the first letter turns first, as Nuke's rot
/// order): for ZXY, `Ry·Rx·Rz`. Row-major 4×4, no translation.
pub fn rotation_matrix(degrees: [f64; 3], order: usize) -> OfxResult<[f64; 16]> {
    let name =
        ROT_ORDERS.get(order).ok_or_else(|| OfxError::failed(format!("rotOrder: choice {order} is out of range")))?;
    let r = name.bytes().fold(DMat3::IDENTITY, |m, axis| {
        let turn = match axis {
            b'X' => DMat3::from_rotation_x(degrees[0].to_radians()),
            b'Y' => DMat3::from_rotation_y(degrees[1].to_radians()),
            _ => DMat3::from_rotation_z(degrees[2].to_radians()),
        };
        turn * m
    });
    let mut out = [0.0; 16];
    for row in 0..3 {
        for col in 0..3 {
            out[row * 4 + col] = r.col(col)[row];
        }
    }
    out[15] = 1.0;
    Ok(out)
}

/// Parses the camera matrix parameter: 16 numbers separated by spaces or commas
/// (`None` when empty).
pub fn parse_matrix(s: &str) -> OfxResult<Option<[f64; 16]>> {
    let s = s.trim();
    if s.is_empty() {
        return Ok(None);
    }
    let nums = s
        .split(|c: char| c == ',' || c.is_whitespace() || c == '[' || c == ']' || c == '{' || c == '}')
        .filter(|t| !t.is_empty())
        .map(|t| match t.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(OfxError::failed(format!("camera matrix: '{t}' is not a finite number"))),
        })
        .collect::<OfxResult<Vec<f64>>>()?;
    <[f64; 16]>::try_from(nums.as_slice()).map(Some).map_err(|_| {
        OfxError::failed(format!(
            "camera matrix: {} numbers given, 16 are needed (a row-major 4×4 camera-to-world matrix)",
            nums.len()
        ))
    })
}

impl CameraParams {
    /// Reads the camera parameters at `time`.
    pub fn read(ps: ParamSet, time: f64) -> OfxResult<CameraParams> {
        let finite = |name: &str| -> OfxResult<f64> {
            let v = ps.param(name)?.double(time)?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(OfxError::failed(format!("{name}: {v} is not a finite number")))
            }
        };
        let orthographic = ps.param(P_PROJECTION)?.int(time)? != 0;
        let camera_to_world = match parse_matrix(&ps.param(P_CAMERA_MATRIX)?.string(time)?)? {
            Some(m) => m,
            None => {
                let angles = ps.param(P_ROTATE)?.double3(time)?;
                if !angles.iter().all(|a| a.is_finite()) {
                    return Err(OfxError::failed(format!("rotate: {angles:?} holds a non-finite angle")));
                }
                let order = ps.param(P_ROT_ORDER)?.int(time)?;
                let order = usize::try_from(order)
                    .map_err(|_| OfxError::failed(format!("rotOrder: choice {order} is out of range")))?;
                rotation_matrix(angles, order)?
            }
        };
        let lens = match ps.param(P_LENS)?.int(time)? {
            0 => Lens::Focal { focal_mm: finite(P_FOCAL)?, aperture_mm: finite(P_HAPERTURE)? },
            _ => Lens::FieldOfView { degrees: finite(P_FOV)? },
        };
        Ok(CameraParams { orthographic, camera_to_world, lens, ortho_scale: finite(P_ORTHO_SCALE)? })
    }

    /// The camera for a frame of `width` × `height` pixels: built and checked by
    /// [`Camera::new`] as a camera file's is (the same projection from a focal length and
    /// aperture, [`Projection::from_focal_length`]).
    pub fn camera(&self, width: usize, height: usize) -> OfxResult<Camera> {
        let projection = if self.orthographic {
            Ok(Projection::Orthographic { scale: self.ortho_scale })
        } else {
            match self.lens {
                Lens::Focal { focal_mm, aperture_mm } => Projection::from_focal_length(focal_mm, aperture_mm),
                Lens::FieldOfView { degrees } => Ok(Projection::Perspective { fov_x: degrees.to_radians() }),
            }
        };
        projection
            .and_then(|p| Camera::new(p, pose_from_row_major(&self.camera_to_world), width, height))
            .map_err(|e| OfxError::failed(format!("camera parameters: {e}")))
    }
}

/// The camera JSON named by a camera file parameter (`None` when empty), checked.
pub fn read_camera_file(file: &str) -> OfxResult<Option<String>> {
    if file.trim().is_empty() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(file.trim()).map_err(|e| OfxError::failed(format!("camera file {file}: {e}")))?;
    Camera::from_json(&text)?;
    Ok(Some(text))
}
