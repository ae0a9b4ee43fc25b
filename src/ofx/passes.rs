//! What Reconstruct and Recomposite share: the pass clips, their fetching and checks, the
//! frame built from them, the parameters that change reconstruction, the per-instance
//! cache of environments and reconstruction with progress and abort.
//!
//! Reconstruction runs one id at a time (each id's environments depend on its own pixels
//! only, so the result is the same as one call over every id): the progress bar advances
//! after each object, and when the host asks to stop (the progress suite answers
//! `kOfxStatReplyNo`, or the image effect suite's `abort`) the render stops before the next
//! object and nothing is cached.
//!
//! The camera: with World normals the camera file when it is set, or else the camera
//! parameters ([`CameraParams`]: the pose, a field of view or a focal length and aperture,
//! an orthographic scale), built and checked by [`Camera::new`] as a camera file is.
//! The rotate angles are degrees about the world X, Y, Z axes applied in the rotation
//! order, the first letter first, as Nuke's rot order: ZXY (the default) gives
//! camera-to-world = Ry·Rx·Rz.

use super::bindings::*;
use super::dispatch::{Args, Reply};
use super::image::{layout, view, HostLayout};
use super::suites::{self, Effect, OfxError, OfxResult, ParamSet, Progress, PropSet};
use crate::core::camera::{pose_from_row_major, Camera, Projection};
use crate::core::environments::{Environments, ObjectEnvironment};
use crate::core::frame::{FrameInputs, NormalSpace, ShadingInput};
use crate::core::image::{Image, ImageView};
use crate::core::reconstruct::{edited_ids, objects_side_by_side, reconstruct, IdSelection, ReconstructOptions};
use crate::core::reflection::environment::ReflectionOptions;
use glam::DMat3;
use rayon::prelude::*;
use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};

/// Clip names shared by Reconstruct and Recomposite.
pub const SOURCE: &str = kOfxImageEffectSimpleSourceClipName;
pub const DIFFUSE: &str = "Diffuse";
pub const NORMAL: &str = "Normal";
pub const REFLECTION: &str = "Reflection";
pub const ID: &str = "ID";
pub const AO: &str = "AO";
pub const REFL_OCC: &str = "ReflOcc";
pub const ALBEDO: &str = "Albedo";
pub const SPEC_COLOR: &str = "SpecColor";
pub const DEPTH: &str = "Depth";

/// The pass clips: (name, optional, accepts single-channel Alpha images).
pub const PASS_CLIPS: [(&str, bool, bool); 10] = [
    (SOURCE, false, false),
    (DIFFUSE, false, false),
    (NORMAL, false, false),
    (REFLECTION, true, false),
    (ID, true, true),
    (AO, true, true),
    (REFL_OCC, true, true),
    (ALBEDO, true, false),
    (SPEC_COLOR, true, false),
    (DEPTH, true, true),
];

/// Parameter names shared by both nodes.
pub const P_NORMAL_SPACE: &str = "normalSpace";
pub const P_CAMERA_FILE: &str = "cameraFile";
pub const P_IDS: &str = "ids";
pub const P_MAP_SIZE: &str = "mapSize";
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

/// Environments kept per instance (frames × render scales).
const CACHE_ENTRIES: usize = 4;

/// One cached reconstruction: the key of its passes' pixels, the key of the host's labels of
/// its pass images (when the host labels them), and the environments.
struct CacheEntry {
    pixels: u64,
    labels: Option<u64>,
    envs: Arc<Environments>,
}

/// A per-instance cache of reconstructed environments.
#[derive(Default)]
pub struct Cache {
    entries: Mutex<Vec<CacheEntry>>,
}

impl Cache {
    /// The environments of the frame `key` describes, made by `make` on a miss (`Ok(None)`:
    /// the render was aborted, nothing is cached). An entry is found by the host's labels of
    /// the pass images when they are the ones it was last found by, else by the hash of the
    /// pixels, computed only then (see [`ReconstructionKey`]). The lock is held while
    /// reconstructing, so concurrent renders of one frame reconstruct it once.
    pub fn get_or_make(
        &self,
        key: &ReconstructionKey,
        make: impl FnOnce() -> OfxResult<Option<Environments>>,
    ) -> OfxResult<Option<Arc<Environments>>> {
        let mut cache = self.entries.lock().unwrap_or_else(|e| e.into_inner());
        // Moves entry `i` to the back (the most recently used) and gives its environments.
        let take = |cache: &mut Vec<CacheEntry>, i: usize, relabel: bool| {
            let mut hit = cache.remove(i);
            if relabel {
                // The same pixels under new labels: found by these from now on.
                hit.labels = unclaimed(cache, key.labels);
            }
            let envs = hit.envs.clone();
            cache.push(hit);
            envs
        };
        if let Some(i) = key.labels.and_then(|l| cache.iter().position(|e| e.labels == Some(l))) {
            return Ok(Some(take(&mut cache, i, false)));
        }
        let pixels = key.pixels()?;
        if let Some(i) = cache.iter().position(|e| e.pixels == pixels) {
            return Ok(Some(take(&mut cache, i, true)));
        }
        let Some(envs) = make()? else { return Ok(None) };
        let envs = Arc::new(envs);
        if cache.len() >= CACHE_ENTRIES {
            cache.remove(0);
        }
        let labels = unclaimed(&mut cache, key.labels);
        cache.push(CacheEntry { pixels, labels, envs: envs.clone() });
        Ok(Some(envs))
    }

    pub fn clear(&self) {
        self.entries.lock().unwrap_or_else(|e| e.into_inner()).clear();
    }
}

/// `labels`, taken from any other entry that holds them (one entry per set of labels), for
/// the entry about to receive them.
fn unclaimed(cache: &mut [CacheEntry], labels: Option<u64>) -> Option<u64> {
    if labels.is_some() {
        cache.iter_mut().filter(|e| e.labels == labels).for_each(|e| e.labels = None);
    }
    labels
}

// ---- parameter definitions -------------------------------------------------------------

pub fn define_double(
    params: ParamSet,
    name: &str,
    label: &str,
    hint: &str,
    default: f64,
    range: (f64, f64),
) -> OfxResult<PropSet> {
    let p = params.define(kOfxParamTypeDouble, name)?;
    p.set_string(kOfxPropLabel, 0, label)?;
    p.set_string(kOfxParamPropHint, 0, hint)?;
    p.set_double(kOfxParamPropDefault, 0, default)?;
    p.set_double(kOfxParamPropMin, 0, range.0)?;
    p.set_double(kOfxParamPropMax, 0, range.1)?;
    p.set_double(kOfxParamPropDisplayMin, 0, range.0)?;
    p.set_double(kOfxParamPropDisplayMax, 0, range.1.min(10.0))?;
    Ok(p)
}

pub fn define_int(
    params: ParamSet,
    name: &str,
    label: &str,
    hint: &str,
    default: i32,
    range: (i32, i32),
) -> OfxResult<()> {
    let p = params.define(kOfxParamTypeInteger, name)?;
    p.set_string(kOfxPropLabel, 0, label)?;
    p.set_string(kOfxParamPropHint, 0, hint)?;
    p.set_int(kOfxParamPropDefault, 0, default)?;
    p.set_int(kOfxParamPropMin, 0, range.0)?;
    p.set_int(kOfxParamPropMax, 0, range.1)?;
    p.set_int(kOfxParamPropDisplayMin, 0, range.0)?;
    p.set_int(kOfxParamPropDisplayMax, 0, range.1)?;
    p.set_int(kOfxParamPropAnimates, 0, 0)?;
    Ok(())
}

pub fn define_choice(
    params: ParamSet,
    name: &str,
    label: &str,
    hint: &str,
    options: &[&str],
    default: i32,
) -> OfxResult<()> {
    let p = params.define(kOfxParamTypeChoice, name)?;
    p.set_string(kOfxPropLabel, 0, label)?;
    p.set_string(kOfxParamPropHint, 0, hint)?;
    p.set_strings(kOfxParamPropChoiceOption, options)?;
    p.set_int(kOfxParamPropDefault, 0, default)?;
    p.set_int(kOfxParamPropAnimates, 0, 0)?;
    Ok(())
}

pub fn define_string(
    params: ParamSet,
    name: &str,
    label: &str,
    hint: &str,
    default: &str,
    file: bool,
) -> OfxResult<()> {
    let p = params.define(kOfxParamTypeString, name)?;
    p.set_string(kOfxPropLabel, 0, label)?;
    p.set_string(kOfxParamPropHint, 0, hint)?;
    p.set_string(kOfxParamPropDefault, 0, default)?;
    p.set_string(
        kOfxParamPropStringMode,
        0,
        if file { kOfxParamStringIsFilePath } else { kOfxParamStringIsSingleLine },
    )?;
    if file {
        p.set_int(kOfxParamPropStringFilePathExists, 0, 1)?;
    }
    p.set_int(kOfxParamPropAnimates, 0, 0)?;
    Ok(())
}

/// Map sizes offered by the map size parameters (texels per face side).
pub const MAP_SIZES: [usize; 5] = [64, 128, 256, 512, 1024];

/// Defines the pass clips.
pub fn define_pass_clips(effect: Effect) -> OfxResult<()> {
    define_input_clips(effect, &PASS_CLIPS)
}

/// Defines input clips `(name, optional, accepts Alpha)`: RGBA (or Alpha) float, whole
/// frames, no temporal access.
pub fn define_input_clips(effect: Effect, clips: &[(&str, bool, bool)]) -> OfxResult<()> {
    for &(name, optional, alpha) in clips {
        let c = effect.define_clip(name)?;
        if alpha {
            c.set_strings(kOfxImageEffectPropSupportedComponents, &[kOfxImageComponentRGBA, kOfxImageComponentAlpha])?;
        } else {
            c.set_strings(kOfxImageEffectPropSupportedComponents, &[kOfxImageComponentRGBA])?;
        }
        c.set_int(kOfxImageClipPropOptional, 0, optional as i32)?;
        c.set_int(kOfxImageEffectPropSupportsTilesClip, 0, 0)?;
        c.set_int(kOfxImageEffectPropTemporalClipAccess, 0, 0)?;
    }
    Ok(())
}

/// Defines normal space, camera file, the camera parameters and ids (`ids_hint`,
/// `ids_default`).
pub fn define_reconstruct_params(ps: ParamSet, ids_label: &str, ids_hint: &str, ids_default: &str) -> OfxResult<()> {
    define_choice(
        ps,
        P_NORMAL_SPACE,
        "normal space",
        "Space of the normal clips. World: rotated into camera space by the camera file, or when it is empty by the camera parameters below",
        &["Camera", "World"],
        0,
    )?;
    define_string(
        ps,
        P_CAMERA_FILE,
        "camera file",
        "Camera JSON (type, width, height, fov_x_deg, camera_to_world). When set it wins over the camera parameters below. Empty: Camera normals are seen by an orthographic camera, World normals by the camera parameters",
        "",
        true,
    )?;
    define_camera_params(ps)?;
    define_string(ps, P_IDS, ids_label, ids_hint, ids_default, false)
}

/// The camera parameters: projection, rotate + rotation order or a camera matrix, field of
/// view or focal length + horizontal aperture, orthographic scale.
fn define_camera_params(ps: ParamSet) -> OfxResult<()> {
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

/// Declares the effect properties every shapecomp node has.
pub fn describe_effect(effect: Effect, label: &str, description: &str) -> OfxResult<()> {
    let p = effect.props()?;
    p.set_string(kOfxPropLabel, 0, label)?;
    p.set_string(kOfxImageEffectPluginPropGrouping, 0, super::GROUPING)?;
    p.set_string(kOfxPropPluginDescription, 0, description)?;
    p.set_strings(kOfxImageEffectPropSupportedContexts, &[kOfxImageEffectContextGeneral])?;
    p.set_strings(kOfxImageEffectPropSupportedPixelDepths, &[kOfxBitDepthFloat])?;
    p.set_int(kOfxImageEffectPluginPropSingleInstance, 0, 0)?;
    p.set_string(kOfxImageEffectPluginRenderThreadSafety, 0, kOfxImageEffectRenderInstanceSafe)?;
    p.set_int(kOfxImageEffectPluginPropHostFrameThreading, 0, 0)?;
    p.set_int(kOfxImageEffectPropSupportsMultiResolution, 0, 1)?;
    p.set_int(kOfxImageEffectPropSupportsTiles, 0, 0)?;
    p.set_int(kOfxImageEffectPropTemporalClipAccess, 0, 0)?;
    p.set_int(kOfxImageEffectPropSupportsMultipleClipDepths, 0, 0)?;
    p.set_int(kOfxImageEffectPropSupportsMultipleClipPARs, 0, 0)?;
    Ok(())
}

// ---- parameters that change reconstruction ---------------------------------------------

/// Parses an ids parameter: empty = the edited ids, `all`, or numbers separated by spaces
/// or commas.
pub fn parse_ids(s: &str) -> OfxResult<IdSelection> {
    let s = s.trim();
    if s.is_empty() {
        return Ok(IdSelection::Edited);
    }
    if s.eq_ignore_ascii_case("all") {
        return Ok(IdSelection::All);
    }
    s.split(|c: char| c == ',' || c.is_whitespace())
        .filter(|t| !t.is_empty())
        .map(|t| t.parse::<f32>().map_err(|_| OfxError::failed(format!("ids: '{t}' is not a number"))))
        .collect::<OfxResult<Vec<f32>>>()
        .map(IdSelection::List)
}

/// kOfxActionInstanceChanged of a node with the reconstruction parameters: a changed ids
/// or camera parameter is checked at once, so that the artist hears about a bad value
/// before the next render.
pub fn check_changed_reconstruction_param(a: &Args) -> OfxResult<Reply> {
    let in_args = a.input()?;
    if in_args.get_string(kOfxPropType, 0)? != kOfxTypeParameter {
        return Ok(Reply::Default);
    }
    let name = in_args.get_string(kOfxPropName, 0)?;
    let time = in_args.get_double(kOfxPropTime, 0)?;
    match name.as_str() {
        P_IDS => parse_ids(&a.effect.params()?.param(P_IDS)?.string(time)?).map(|_| Reply::Ok),
        n if CAMERA_PARAMS.contains(&n) => ReconstructParams::read(a.effect.params()?, time, None).map(|_| Reply::Ok),
        _ => Ok(Reply::Default),
    }
}

/// The parameters that change reconstruction (part of the cache key).
#[derive(Debug, Clone, PartialEq)]
pub struct ReconstructParams {
    pub ids: IdSelection,
    pub normal_space: NormalSpace,
    pub camera_file: String,
    pub camera_json: Option<String>,
    /// The camera of the camera parameters, when they are used: World normals and no
    /// camera file.
    pub camera_params: Option<CameraParams>,
    /// Reflection map texels per face side; `None`: from each object's footprint.
    pub map_size: Option<usize>,
}

impl ReconstructParams {
    /// Reads them at `time`; `map_size` is read by the caller (its choices differ).
    pub fn read(ps: ParamSet, time: f64, map_size: Option<usize>) -> OfxResult<ReconstructParams> {
        let normal_space =
            if ps.param(P_NORMAL_SPACE)?.int(time)? == 0 { NormalSpace::Camera } else { NormalSpace::World };
        let camera_file = ps.param(P_CAMERA_FILE)?.string(time)?;
        let camera_json = read_camera_file(&camera_file)?;
        let camera_params = match (normal_space, &camera_json) {
            (NormalSpace::World, None) => {
                let c = CameraParams::read(ps, time)?;
                // Checked now so that a bad value is reported even before a frame is seen.
                c.camera(1, 1)?;
                Some(c)
            }
            _ => None,
        };
        let ids = parse_ids(&ps.param(P_IDS)?.string(time)?)?;
        Ok(ReconstructParams { ids, normal_space, camera_file, camera_json, camera_params, map_size })
    }

    pub fn options(&self, ids: IdSelection) -> ReconstructOptions {
        ReconstructOptions {
            ids,
            reflection: Some(ReflectionOptions { map_size: self.map_size, ..ReflectionOptions::default() }),
            ..ReconstructOptions::default()
        }
    }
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

// ---- clips and frame -------------------------------------------------------------------

/// Images fetched for one render, with their layouts.
pub struct Fetched {
    pub images: Vec<(&'static str, suites::Image, HostLayout)>,
    /// The pixel bounds of Source (every pass covers them).
    pub frame: OfxRectI,
}

impl Fetched {
    pub fn get(&self, name: &str) -> Option<(&suites::Image, &HostLayout)> {
        self.images.iter().find(|(n, _, _)| *n == name).map(|(_, i, l)| (i, l))
    }
    pub fn view(&self, name: &str) -> OfxResult<Option<ImageView<'_>>> {
        self.get(name).map(|(i, l)| view(i, l)).transpose()
    }
    pub fn required(&self, name: &str) -> OfxResult<ImageView<'_>> {
        self.view(name)?.ok_or_else(|| OfxError::failed(format!("clip {name} has no image")))
    }
}

/// Fetches `clips` (name, optional); every one must cover the pixels of the first. An
/// optional clip that is connected but gives no image counts as absent.
pub fn fetch(effect: Effect, time: f64, clips: &[(&'static str, bool)]) -> OfxResult<Fetched> {
    let mut images = Vec::new();
    let mut frame: Option<OfxRectI> = None;
    for &(name, optional) in clips {
        let clip = effect.clip(name)?;
        let img = if clip.connected()? { clip.image(time)? } else { None };
        let Some(img) = img else {
            if optional {
                continue;
            }
            return Err(OfxError::failed(format!("clip {name} is required but has no image (is it connected?)")));
        };
        let l = layout(&img)?;
        match frame {
            None => frame = Some(l.bounds),
            Some(f) if f != l.bounds => {
                return Err(OfxError::failed(format!(
                    "clip {name} covers pixels ({},{})-({},{}) but {} covers ({},{})-({},{}): the clips must have the same size",
                    l.bounds.x1, l.bounds.y1, l.bounds.x2, l.bounds.y2, clips[0].0, f.x1, f.y1, f.x2, f.y2
                )))
            }
            _ => {}
        }
        images.push((name, img, l));
    }
    Ok(Fetched { images, frame: frame.unwrap_or_default() })
}

/// The pass clips as (name, optional), for [`fetch`].
pub fn pass_clip_list() -> Vec<(&'static str, bool)> {
    PASS_CLIPS.iter().map(|&(n, o, _)| (n, o)).collect()
}

/// The coverage α copied out of Source's fourth channel, when it has one (for the cache
/// key's hash).
fn source_alpha(src: &ImageView) -> Option<Image> {
    if src.channels() < 4 {
        return None;
    }
    let (w, h) = (src.width(), src.height());
    let mut a = Image::filled(w, h, 1, 0.0);
    let c = src.channels();
    a.data.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, out)| {
        out.iter_mut().zip(src.row(y).chunks_exact(c)).for_each(|(o, px)| *o = px[3]);
    });
    Some(a)
}

/// The frame of the fetched passes, validated. The coverage α is Source's fourth channel,
/// read in place, when it has one.
pub fn frame<'a>(fetched: &'a Fetched, params: &ReconstructParams) -> OfxResult<FrameInputs<'a>> {
    let diffuse = ShadingInput::Total { shading: fetched.required(DIFFUSE)?, color: fetched.view(ALBEDO)? };
    let mut frame = FrameInputs::new(fetched.required(SOURCE)?, diffuse, fetched.required(NORMAL)?);
    frame.reflection = fetched
        .view(REFLECTION)?
        .map(|r| -> OfxResult<_> { Ok(ShadingInput::Total { shading: r, color: fetched.view(SPEC_COLOR)? }) })
        .transpose()?;
    frame.normal_space = params.normal_space;
    frame.id = fetched.view(ID)?;
    frame.ao = fetched.view(AO)?;
    frame.reflection_occlusion = fetched.view(REFL_OCC)?;
    frame.depth = fetched.view(DEPTH)?;
    if frame.beauty.channels() >= 4 {
        (frame.alpha, frame.alpha_channel) = (Some(frame.beauty), 3);
    }
    frame.camera = match (&params.camera_json, &params.camera_params) {
        (Some(json), _) => Some(Camera::from_json(json)?),
        (None, Some(c)) => Some(c.camera(frame.width(), frame.height())?),
        (None, None) => None,
    };
    frame.validate()?;
    Ok(frame)
}

// ---- cache key -------------------------------------------------------------------------

/// Independent hash states per row of [`hash_view`]: the multiplications of one state wait
/// on each other, those of different states overlap, so that hashing runs at memory speed
/// (one state hashed a 1080p frame's passes at ~4 GB/s; BENCHMARKS.md).
const HASH_LANES: usize = 8;

/// A 64-bit hash of sample bits: rows hashed in parallel, combined in row order (the same
/// value whatever the thread count). Each row is hashed in [`HASH_LANES`] states, two
/// samples per step; every step of a state is a bijection, so that changing one sample
/// changes its state. Not cryptographic: it tells frames apart.
pub fn hash_view(v: &ImageView) -> u64 {
    const K: u64 = 0x9E37_79B9_7F4A_7C15;
    let step = |h: u64, x: u64| (h ^ x).wrapping_mul(K).rotate_left(29);
    let rows: Vec<u64> = (0..v.height())
        .into_par_iter()
        .map(|y| {
            let mut h: [u64; HASH_LANES] =
                std::array::from_fn(|l| ((y * HASH_LANES + l) as u64).wrapping_mul(K) ^ 0x51_7CC1_B727_220A);
            let row = v.row(y);
            let mut pairs = row.chunks_exact(2 * HASH_LANES);
            for c in &mut pairs {
                for (l, h) in h.iter_mut().enumerate() {
                    *h = step(*h, u64::from(c[2 * l].to_bits()) | (u64::from(c[2 * l + 1].to_bits()) << 32));
                }
            }
            let rest = pairs.remainder().iter().fold(h[0], |h, s| step(h, u64::from(s.to_bits())));
            h[1..].iter().fold(step(rest, row.len() as u64), |a, &h| step(a, h))
        })
        .collect();
    rows.iter().fold(v.width() as u64 ^ ((v.channels() as u64) << 32), |h, r| (h ^ r).wrapping_mul(K).rotate_left(31))
}

/// A cache key under construction.
pub struct Key(pub u64);

impl Key {
    pub fn new() -> Key {
        Key(0xCBF2_9CE4_8422_2325)
    }
    pub fn add(&mut self, x: u64) {
        self.0 = (self.0 ^ x).wrapping_mul(0x1000_0000_01B3).rotate_left(27);
    }
    pub fn add_str(&mut self, s: &str) {
        self.add(s.len() as u64);
        s.bytes().for_each(|b| self.add(u64::from(b)));
    }
}

impl Default for Key {
    fn default() -> Self {
        Key::new()
    }
}

/// What a frame's reconstruction is cached under: everything reconstruction reads (the
/// passes except the beauty's colour, the coverage, the render scale, the reconstruction
/// parameters and, for the edited ids, which ids were edited, not ñ itself, so that moving an
/// edit that keeps the same ids only recomposites).
///
/// The passes enter in one of two ways. Where the host labels every fetched pass image
/// (`kOfxImagePropUniqueIdentifier`, which the OpenFX specification defines for this: a
/// plug-in that caches what it analysed of an image detects a changed image by a changed
/// label), the labels give a key of their own, compared first. Otherwise, and whenever the
/// labels are new, the pixels are hashed ([`hash_view`]): a host that labels each fetch
/// afresh costs the hash, as one without labels does, and a label change over the same
/// pixels finds the same environments. A host that kept a label over changed pixels would
/// keep its environments: the specification rules that out.
pub struct ReconstructionKey<'a> {
    /// The parameters, render scale and edited ids.
    common: u64,
    labels: Option<u64>,
    fetched: &'a Fetched,
}

impl<'a> ReconstructionKey<'a> {
    pub fn new(
        fetched: &'a Fetched,
        params: &ReconstructParams,
        edited: Option<&[f32]>,
        scale: [f64; 2],
    ) -> ReconstructionKey<'a> {
        let mut key = Key::new();
        key.add(scale[0].to_bits());
        key.add(scale[1].to_bits());
        key.add_str(&format!(
            "{:?}|{:?}|{}|{:?}",
            params.ids, params.normal_space, params.camera_file, params.map_size
        ));
        key.add_str(params.camera_json.as_deref().unwrap_or(""));
        // Debug prints every f64 so that it reads back the same: equal strings, equal cameras.
        key.add_str(&format!("{:?}", params.camera_params));
        if let Some(ids) = edited {
            key.add(ids.len() as u64);
            ids.iter().for_each(|id| key.add(u64::from(id.to_bits())));
        }
        let common = key.0;
        // Every pass clip by name, with its image's label or as absent; Source's label
        // covers the coverage, which comes from it.
        let mut labels = Key(common);
        let labelled = PASS_CLIPS.iter().all(|&(name, _, _)| {
            labels.add_str(name);
            match fetched.get(name) {
                None => {
                    labels.add(0);
                    true
                }
                Some((img, _)) => match img.props.get_string(kOfxImagePropUniqueIdentifier, 0) {
                    Ok(label) if !label.is_empty() => {
                        labels.add(1);
                        labels.add_str(&label);
                        true
                    }
                    _ => false,
                },
            }
        });
        ReconstructionKey { common, labels: labelled.then_some(labels.0), fetched }
    }

    /// The key of the pixels: every pass but Source hashed, and the coverage.
    pub fn pixels(&self) -> OfxResult<u64> {
        let mut key = Key(self.common);
        for (name, _, _) in PASS_CLIPS {
            if name == SOURCE {
                continue;
            }
            key.add_str(name);
            if let Some(v) = self.fetched.view(name)? {
                key.add(hash_view(&v));
            }
        }
        if let Some(a) = source_alpha(&self.fetched.required(SOURCE)?) {
            key.add(hash_view(&a.view()));
        }
        Ok(key.0)
    }
}

// ---- reconstruction --------------------------------------------------------------------

/// Ids present in the frame: those of pixels with a usable normal.
pub fn present_ids(frame: &FrameInputs) -> Vec<f32> {
    let decoder = frame.normal_decoder();
    let sets: Vec<BTreeSet<u32>> = (0..frame.height())
        .into_par_iter()
        .map(|y| {
            let ids = frame.id_row(y);
            (0..frame.width())
                .filter(|&x| decoder.decode(frame.normal.pixel(x, y)).is_ok())
                .filter_map(|x| ids.at(x))
                .map(f32::to_bits)
                .collect()
        })
        .collect();
    let all: BTreeSet<u32> = sets.into_iter().flatten().collect();
    let mut ids: Vec<f32> = all.into_iter().map(f32::from_bits).collect();
    ids.sort_by(f32::total_cmp);
    ids
}

/// The ids a selection names in this frame (`modified` is needed for the edited ids).
pub fn selected_ids(frame: &FrameInputs, modified: Option<&ImageView>, sel: &IdSelection) -> OfxResult<Vec<f32>> {
    let present = present_ids(frame);
    Ok(match sel {
        IdSelection::All => present,
        IdSelection::Edited => match modified {
            Some(m) => edited_ids(frame, m)?,
            None => present,
        },
        IdSelection::List(list) => {
            let want: BTreeSet<u32> =
                list.iter().filter_map(|&v| crate::core::frame::canonical_id(v)).map(f32::to_bits).collect();
            present.into_iter().filter(|id| want.contains(&id.to_bits())).collect()
        }
    })
}

/// Reconstructs `ids`, a batch of one per thread at a time, with a progress bar; `Ok(None)`
/// when the host asked to stop.
pub fn reconstruct_ids(
    effect: Effect,
    frame: &FrameInputs,
    ids: &[f32],
    params: &ReconstructParams,
) -> OfxResult<Option<Environments>> {
    let progress = Progress::start(effect, "Shapecomp: reconstructing lighting");
    let mut objects: Vec<ObjectEnvironment> = Vec::with_capacity(ids.len());
    let total = ids.len().max(1) as f64;
    if !progress.update(0.0) || effect.aborted() {
        return Ok(None);
    }
    // As many ids at a time as the library reconstructs side by side, so that the host can
    // stop the render between batches; the progress bar advances once per id.
    let batch = objects_side_by_side();
    let mut done = 0;
    for group in ids.chunks(batch) {
        let opts = params.options(IdSelection::List(group.to_vec()));
        let (envs, _report) = reconstruct(frame, None, &opts, &mut |_, _| {})?;
        // In the order of `ids`.
        for id in group {
            objects.extend(envs.objects().iter().find(|o| o.id.to_bits() == id.to_bits()).cloned());
            done += 1;
            if !progress.update(done as f64 / total) {
                return Ok(None);
            }
        }
        if effect.aborted() {
            return Ok(None);
        }
    }
    Ok(Some(Environments::new(objects)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::camera::Projection;

    #[test]
    fn ids_parse() {
        assert_eq!(parse_ids(" ").unwrap(), IdSelection::Edited);
        assert_eq!(parse_ids("ALL").unwrap(), IdSelection::All);
        assert_eq!(parse_ids("1, 3 4").unwrap(), IdSelection::List(vec![1.0, 3.0, 4.0]));
        assert!(parse_ids("1 x").is_err());
    }

    #[test]
    fn rotation_orders_apply_the_first_letter_first() {
        let m = |d: [f64; 3], o: usize| {
            let r = rotation_matrix(d, o).unwrap();
            glam::DMat3::from_cols_array(&[r[0], r[4], r[8], r[1], r[5], r[9], r[2], r[6], r[10]])
        };
        let (rx, ry, rz) = (
            glam::DMat3::from_rotation_x(20f64.to_radians()),
            glam::DMat3::from_rotation_y((-35f64).to_radians()),
            glam::DMat3::from_rotation_z(50f64.to_radians()),
        );
        let d = [20.0, -35.0, 50.0];
        let zxy = ROT_ORDERS.iter().position(|o| *o == "ZXY").unwrap();
        assert_eq!(zxy, DEFAULT_ROT_ORDER as usize);
        assert!((m(d, zxy) - ry * rx * rz).to_cols_array().iter().all(|e| e.abs() < 1e-15));
        let xyz = ROT_ORDERS.iter().position(|o| *o == "XYZ").unwrap();
        assert!((m(d, xyz) - rz * ry * rx).to_cols_array().iter().all(|e| e.abs() < 1e-15));
        // Turning 90° about Y: the camera's −Z axis (its view direction) is world −X.
        let look = m([0.0, 90.0, 0.0], zxy) * glam::DVec3::NEG_Z;
        assert!((look - glam::DVec3::NEG_X).length() < 1e-12, "{look}");
        // Homogeneous row and no translation.
        let r = rotation_matrix(d, zxy).unwrap();
        assert_eq!([r[3], r[7], r[11], r[12], r[13], r[14], r[15]], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        assert!(rotation_matrix(d, 6).is_err());
    }

    #[test]
    fn camera_matrix_parses_16_numbers() {
        assert_eq!(parse_matrix("  ").unwrap(), None);
        let m = parse_matrix("[1,0,0,0.5, 0 1 0 0, 0,0,1,0, 0,0,0,1]").unwrap().unwrap();
        assert_eq!(m[3], 0.5);
        assert_eq!(m[15], 1.0);
        assert!(parse_matrix("1 0 0").unwrap_err().to_string().contains("16 are needed"));
        assert!(parse_matrix("1 0 0 x").unwrap_err().to_string().contains("'x'"));
        assert!(parse_matrix(&["nan"; 16].join(" ")).is_err());
    }

    #[test]
    fn camera_params_build_the_camera_of_the_equivalent_json() {
        let pose = [1.0, 0.0, 0.0, 2.0, 0.0, 0.0, -1.0, -5.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let focal = CameraParams {
            orthographic: false,
            camera_to_world: pose,
            lens: Lens::Focal { focal_mm: 18.0, aperture_mm: 36.0 },
            ortho_scale: 1.0,
        };
        let json = r#"{"type":"perspective","width":320,"height":240,"focal_mm":18,"sensor_width_mm":36,
            "camera_to_world":[1,0,0,2, 0,0,-1,-5, 0,1,0,1, 0,0,0,1]}"#;
        assert_eq!(focal.camera(320, 240).unwrap(), Camera::from_json(json).unwrap());
        let fov = CameraParams { lens: Lens::FieldOfView { degrees: 48.45549063590834 }, ..focal };
        let cam = fov.camera(64, 48).unwrap();
        assert_eq!(cam.projection, Projection::Perspective { fov_x: 48.45549063590834f64.to_radians() });
        assert_eq!((cam.width, cam.height), (64, 48));
        let ortho = CameraParams { orthographic: true, ortho_scale: 3.5, ..focal };
        assert_eq!(ortho.camera(4, 4).unwrap().projection, Projection::Orthographic { scale: 3.5 });
        // Bad values: a message, no camera.
        let bad = CameraParams { lens: Lens::FieldOfView { degrees: 180.0 }, ..focal };
        assert!(bad.camera(4, 4).unwrap_err().to_string().contains("field of view"));
        let bad = CameraParams { lens: Lens::Focal { focal_mm: 0.0, aperture_mm: 36.0 }, ..focal };
        assert!(bad.camera(4, 4).unwrap_err().to_string().contains("focal_mm"));
        let mut mirrored = focal;
        mirrored.camera_to_world[0] = -1.0;
        assert!(mirrored.camera(4, 4).unwrap_err().to_string().contains("mirrored"));
    }

    #[test]
    fn hashes_tell_frames_apart_and_ignore_threads() {
        // Rows of 7 × 4 samples: one step of every state, then the remainder of 12 samples.
        let a = Image::filled(7, 5, 4, 0.5);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        assert_eq!(pool.install(|| hash_view(&a.view())), hash_view(&a.view()));
        // One sample changed anywhere (any state, either half of a pair, the remainder, any
        // row) changes the hash; so does moving a value to another sample.
        let h = hash_view(&a.view());
        for y in 0..5 {
            for k in 0..28 {
                let mut b = a.clone();
                b.pixel_mut(k / 4, y)[k % 4] = 0.25;
                assert_ne!(hash_view(&b.view()), h, "sample {k} of row {y}");
            }
        }
        let (mut b, mut c) = (a.clone(), a.clone());
        b.pixel_mut(0, 0)[0] = 0.25;
        c.pixel_mut(0, 0)[1] = 0.25;
        assert_ne!(hash_view(&b.view()), hash_view(&c.view()));
        // The same samples in another shape.
        assert_ne!(hash_view(&Image::filled(5, 7, 4, 0.5).view()), h);
        assert_ne!(hash_view(&Image::filled(14, 5, 2, 0.5).view()), h);
    }
}
