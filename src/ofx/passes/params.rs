//! The parameters Reconstruct and Recomposite share: definers for each kind, the pass
//! clips, the reconstruction parameters (ids, normal space, camera, map size) and their
//! checks.

use super::*;
use crate::core::frame::NormalSpace;
use crate::core::reconstruct::{IdSelection, ReconstructOptions};
use crate::core::reflection::environment::ReflectionOptions;
use crate::ofx::dispatch::{Args, Reply};
use crate::ofx::suites::{Effect, OfxError, OfxResult, ParamSet, PropSet};

/// Parameter names shared by both nodes.
pub const P_NORMAL_SPACE: &str = "normalSpace";
pub const P_CAMERA_FILE: &str = "cameraFile";
pub const P_IDS: &str = "ids";
pub const P_MAP_SIZE: &str = "mapSize";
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

/// The clip of a node's blend weight (first channel), declared a mask clip.
pub const MASK: &str = "Mask";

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
        // The blend weight of the editing nodes: hosts show it as a mask input.
        c.set_int(kOfxImageClipPropIsMask, 0, (name == MASK) as i32)?;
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

/// Declares the effect properties every shapecomp node has.
pub fn describe_effect(effect: Effect, label: &str, description: &str) -> OfxResult<()> {
    let p = effect.props()?;
    p.set_string(kOfxPropLabel, 0, label)?;
    p.set_string(kOfxImageEffectPluginPropGrouping, 0, crate::ofx::GROUPING)?;
    p.set_string(kOfxPropPluginDescription, 0, description)?;
    p.set_strings(kOfxImageEffectPropSupportedContexts, crate::ofx::SUPPORTED_CONTEXTS)?;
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
    id_tokens(s)?.iter().map(id_of).collect::<OfxResult<Vec<f32>>>().map(IdSelection::List)
}

/// The tokens of an ids string: separated by commas or spaces, a double-quoted token keeping
/// its spaces (`"Green vase"`) and read as a name.
fn id_tokens(s: &str) -> OfxResult<Vec<(String, bool)>> {
    let (mut tokens, mut chars) = (Vec::new(), s.chars().peekable());
    while let Some(&c) = chars.peek() {
        if c == ',' || c.is_whitespace() {
            chars.next();
        } else if c == '"' {
            chars.next();
            let name: String = chars.by_ref().take_while(|&c| c != '"').collect();
            if name.is_empty() {
                return Err(OfxError::failed("ids: an empty quoted name"));
            }
            tokens.push((name, true));
        } else {
            let mut t = String::new();
            while let Some(&c) = chars.peek() {
                if c == ',' || c.is_whitespace() {
                    break;
                }
                t.push(c);
                chars.next();
            }
            tokens.push((t, false));
        }
    }
    Ok(tokens)
}

/// The id of a token: a number as it is, or a name (quoted, or not a number) as a Cryptomatte
/// id, the float of the MurmurHash3 of the name (the ID clip then holds a Cryptomatte's
/// rank-0 ids). Globs need the manifest, which a clip does not carry.
fn id_of((token, quoted): &(String, bool)) -> OfxResult<f32> {
    if !quoted {
        if let Ok(v) = token.parse::<f32>() {
            return Ok(v);
        }
    }
    if token.contains(['*', '?', '[']) {
        return Err(OfxError::failed(format!(
            "ids: '{token}' is a glob; the node gets no Cryptomatte manifest through its clips, so list the names \
             (or use the CLI's --cryptomatte, which reads the manifest from the file)"
        )));
    }
    Ok(crate::io::cryptomatte::name_id(token))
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
