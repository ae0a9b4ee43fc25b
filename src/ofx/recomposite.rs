//! The Recomposite node (`org.shapecomp.Recomposite`, General context): reshades the
//! ModifiedNormal clip with lighting reconstructed from the passes (thesis 5.1–5.2).
//!
//! Clips, one per pass (Nuke carries no arbitrary EXR layers through OFX), all float:
//!
//! | clip | role | components |
//! | --- | --- | --- |
//! | Source | beauty I; its alpha is the coverage α | RGBA |
//! | Diffuse | the diffuse contribution D0 | RGBA |
//! | Reflection | the reflection contribution R0 (optional: no reflection term) | RGBA |
//! | Normal, ModifiedNormal | n and ñ, xyz | RGBA |
//! | ID | object ids, first channel (optional: one object) | RGBA, Alpha |
//! | AO, ReflOcc | αD, αR, first channel (optional: 1) | RGBA, Alpha |
//! | Albedo, SpecColor | colours included in D0, R0 (optional) | RGBA |
//! | Depth | camera depth, first channel (optional) | RGBA, Alpha |
//!
//! Every connected clip must cover the same pixel bounds as Source (else the render fails
//! with a message naming the clips). An optional clip that is connected but returns no
//! image (Resolve) counts as absent.
//!
//! Reconstruction needs the whole frame: the node declares no tiles, so the host renders
//! full frames and every region of interest is the Source frame. At render scale s ≠ 1 the
//! node reconstructs from the downscaled passes it is given. The environments are cached
//! per instance (a few frames, behind a mutex) under a hash of what reconstruction reads:
//! the passes except the beauty, the ids edited (not ñ itself), the render scale and the
//! parameters that change reconstruction (ids, normal space, camera) — so changing kD, kR,
//! ε or the composition only recomposites.
//!
//! Output: RGBA float, premultiplied (α passes through from Source).

use super::bindings::*;
use super::dispatch::{Args, Plugin, Reply};
use super::image::{layout, view, view_mut, HostLayout};
use super::suites::{Effect, OfxError, OfxResult, ParamSet, Progress, PropSet};
use super::GROUPING;
use crate::core::camera::Camera;
use crate::core::environments::Environments;
use crate::core::frame::{FrameInputs, NormalSpace, ShadingInput};
use crate::core::image::{Image, ImageView};
use crate::core::recomposite::{recomposite, Composition, RecompositeParams, DEFAULT_EPSILON};
use crate::core::reconstruct::{edited_ids, reconstruct, IdSelection, ReconstructOptions};
use rayon::prelude::*;
use std::ffi::CStr;
use std::sync::{Arc, Mutex};

/// The plugin identifier.
pub const IDENTIFIER: &CStr = c"org.shapecomp.Recomposite";

/// Clip names; the first four are required.
pub const SOURCE: &str = kOfxImageEffectSimpleSourceClipName;
pub const DIFFUSE: &str = "Diffuse";
pub const NORMAL: &str = "Normal";
pub const MODIFIED_NORMAL: &str = "ModifiedNormal";
pub const REFLECTION: &str = "Reflection";
pub const ID: &str = "ID";
pub const AO: &str = "AO";
pub const REFL_OCC: &str = "ReflOcc";
pub const ALBEDO: &str = "Albedo";
pub const SPEC_COLOR: &str = "SpecColor";
pub const DEPTH: &str = "Depth";

/// (name, optional, accepts single-channel Alpha images)
const CLIPS: [(&str, bool, bool); 11] = [
    (SOURCE, false, false),
    (DIFFUSE, false, false),
    (NORMAL, false, false),
    (MODIFIED_NORMAL, false, false),
    (REFLECTION, true, false),
    (ID, true, true),
    (AO, true, true),
    (REFL_OCC, true, true),
    (ALBEDO, true, false),
    (SPEC_COLOR, true, false),
    (DEPTH, true, true),
];

/// Parameter names.
pub const P_KD: &str = "kD";
pub const P_KR: &str = "kR";
pub const P_EPSILON: &str = "epsilon";
pub const P_COMPOSITION: &str = "composition";
pub const P_GAMMA: &str = "gamma";
pub const P_NORMAL_SPACE: &str = "normalSpace";
pub const P_CAMERA_FILE: &str = "cameraFile";
pub const P_IDS: &str = "ids";

/// Environments kept per instance (frames × render scales).
const CACHE_ENTRIES: usize = 4;

pub struct Recomposite;

/// One instance: its cache of reconstructed environments.
#[derive(Default)]
pub struct Instance {
    cache: Mutex<Vec<(u64, Arc<Environments>)>>,
}

impl Instance {
    /// The environments under `key`, reconstructed by `make` on a miss. The lock is held
    /// while reconstructing, so concurrent renders of one frame reconstruct it once.
    fn environments(&self, key: u64, make: impl FnOnce() -> OfxResult<Environments>) -> OfxResult<Arc<Environments>> {
        let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(i) = cache.iter().position(|(k, _)| *k == key) {
            let hit = cache.remove(i);
            let envs = hit.1.clone();
            cache.push(hit);
            return Ok(envs);
        }
        let envs = Arc::new(make()?);
        if cache.len() >= CACHE_ENTRIES {
            cache.remove(0);
        }
        cache.push((key, envs.clone()));
        Ok(envs)
    }
}

fn define_double(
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

fn define_choice(params: ParamSet, name: &str, label: &str, hint: &str, options: &[&str]) -> OfxResult<()> {
    let p = params.define(kOfxParamTypeChoice, name)?;
    p.set_string(kOfxPropLabel, 0, label)?;
    p.set_string(kOfxParamPropHint, 0, hint)?;
    p.set_strings(kOfxParamPropChoiceOption, options)?;
    p.set_int(kOfxParamPropDefault, 0, 0)?;
    p.set_int(kOfxParamPropAnimates, 0, 0)?;
    Ok(())
}

fn define_string(params: ParamSet, name: &str, label: &str, hint: &str, file: bool) -> OfxResult<()> {
    let p = params.define(kOfxParamTypeString, name)?;
    p.set_string(kOfxPropLabel, 0, label)?;
    p.set_string(kOfxParamPropHint, 0, hint)?;
    p.set_string(kOfxParamPropDefault, 0, "")?;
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

/// The parameters that change reconstruction (part of the cache key).
#[derive(Debug, Clone, PartialEq)]
struct ReconstructParams {
    ids: IdSelection,
    normal_space: NormalSpace,
    camera_file: String,
    camera_json: Option<String>,
}

/// Parses the ids parameter: empty = the edited ids, `all`, or numbers separated by
/// spaces or commas.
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

struct Params {
    recomposite: RecompositeParams,
    reconstruct: ReconstructParams,
}

fn read_params(effect: Effect, time: f64) -> OfxResult<Params> {
    let ps = effect.params()?;
    let composition = match ps.param(P_COMPOSITION)?.int(time)? {
        0 => Composition::Linear,
        _ => Composition::Gamma(ps.param(P_GAMMA)?.double(time)? as f32),
    };
    let recomposite = RecompositeParams {
        k_diffuse: ps.param(P_KD)?.double(time)? as f32,
        k_reflection: ps.param(P_KR)?.double(time)? as f32,
        epsilon: (ps.param(P_EPSILON)?.double(time)? as f32).to_radians(),
        composition,
        ..RecompositeParams::default()
    };
    let normal_space = if ps.param(P_NORMAL_SPACE)?.int(time)? == 0 { NormalSpace::Camera } else { NormalSpace::World };
    let camera_file = ps.param(P_CAMERA_FILE)?.string(time)?;
    let camera_json = if camera_file.trim().is_empty() {
        None
    } else {
        Some(
            std::fs::read_to_string(camera_file.trim())
                .map_err(|e| OfxError::failed(format!("camera file {camera_file}: {e}")))?,
        )
    };
    let ids = parse_ids(&ps.param(P_IDS)?.string(time)?)?;
    Ok(Params { recomposite, reconstruct: ReconstructParams { ids, normal_space, camera_file, camera_json } })
}

/// A 64-bit hash of sample bits: rows hashed in parallel, combined in row order (the same
/// value whatever the thread count). Not cryptographic: it tells frames apart.
fn hash_view(v: &ImageView) -> u64 {
    const K: u64 = 0x9E37_79B9_7F4A_7C15;
    let rows: Vec<u64> = (0..v.height())
        .into_par_iter()
        .map(|y| {
            let mut h = (y as u64).wrapping_mul(K) ^ 0x51_7CC1_B727_220A;
            for s in v.row(y) {
                h = (h ^ u64::from(s.to_bits())).wrapping_mul(K).rotate_left(29);
            }
            h
        })
        .collect();
    rows.iter().fold(v.width() as u64 ^ ((v.channels() as u64) << 32), |h, r| (h ^ r).wrapping_mul(K).rotate_left(31))
}

struct Key(u64);

impl Key {
    fn add(&mut self, x: u64) {
        self.0 = (self.0 ^ x).wrapping_mul(0x1000_0000_01B3).rotate_left(27);
    }
    fn add_str(&mut self, s: &str) {
        self.add(s.len() as u64);
        s.bytes().for_each(|b| self.add(u64::from(b)));
    }
}

/// The clips' images fetched for one render, with their layouts.
struct Fetched {
    images: Vec<(&'static str, super::suites::Image, HostLayout)>,
}

impl Fetched {
    fn get(&self, name: &str) -> Option<(&super::suites::Image, &HostLayout)> {
        self.images.iter().find(|(n, _, _)| *n == name).map(|(_, i, l)| (i, l))
    }
    fn view(&self, name: &str) -> OfxResult<Option<ImageView<'_>>> {
        self.get(name).map(|(i, l)| view(i, l)).transpose()
    }
}

fn fetch(effect: Effect, time: f64) -> OfxResult<Fetched> {
    let mut images = Vec::new();
    let mut frame: Option<OfxRectI> = None;
    for (name, optional, _) in CLIPS {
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
                    "clip {name} covers pixels ({},{})-({},{}) but Source covers ({},{})-({},{}): every pass must have the same size",
                    l.bounds.x1, l.bounds.y1, l.bounds.x2, l.bounds.y2, f.x1, f.y1, f.x2, f.y2
                )))
            }
            _ => {}
        }
        images.push((name, img, l));
    }
    Ok(Fetched { images })
}

/// The coverage α: Source's fourth channel, when it has one.
fn source_alpha(src: &ImageView) -> Option<Image> {
    if src.channels() < 4 {
        return None;
    }
    let (w, h) = (src.width(), src.height());
    let mut a = Image::filled(w, h, 1, 0.0);
    let mut v = a.view_mut();
    for y in 0..h {
        let row = src.row(y);
        v.row_mut(y).iter_mut().enumerate().for_each(|(x, o)| *o = row[x * 4 + 3]);
    }
    Some(a)
}

fn render(inst: &Instance, a: &Args) -> OfxResult<()> {
    let effect = a.effect;
    let in_args = a.input()?;
    let time = in_args.get_double(kOfxPropTime, 0)?;
    let scale = in_args.get_doubles::<2>(kOfxImageEffectPropRenderScale).unwrap_or([1.0, 1.0]);
    let [wx1, wy1, wx2, wy2] = in_args.get_ints::<4>(kOfxImageEffectPropRenderWindow)?;
    let params = read_params(effect, time)?;
    let fetched = fetch(effect, time)?;
    let req = |name: &str| -> OfxResult<ImageView<'_>> {
        fetched.view(name)?.ok_or_else(|| OfxError::failed(format!("clip {name} has no image")))
    };
    let beauty = req(SOURCE)?;
    let alpha = source_alpha(&beauty);
    let diffuse = ShadingInput::Total { shading: req(DIFFUSE)?, color: fetched.view(ALBEDO)? };
    let mut frame = FrameInputs::new(beauty, diffuse, req(NORMAL)?);
    frame.reflection = fetched
        .view(REFLECTION)?
        .map(|r| -> OfxResult<_> { Ok(ShadingInput::Total { shading: r, color: fetched.view(SPEC_COLOR)? }) })
        .transpose()?;
    frame.normal_space = params.reconstruct.normal_space;
    frame.id = fetched.view(ID)?;
    frame.ao = fetched.view(AO)?;
    frame.reflection_occlusion = fetched.view(REFL_OCC)?;
    frame.depth = fetched.view(DEPTH)?;
    frame.alpha = alpha.as_ref().map(Image::view);
    frame.camera = params.reconstruct.camera_json.as_deref().map(Camera::from_json).transpose()?;
    let modified = req(MODIFIED_NORMAL)?;
    frame.validate()?;

    // The cache key: everything reconstruction reads.
    let mut key = Key(0xCBF2_9CE4_8422_2325);
    key.add(scale[0].to_bits());
    key.add(scale[1].to_bits());
    key.add_str(&format!(
        "{:?}|{:?}|{}",
        params.reconstruct.ids, params.reconstruct.normal_space, params.reconstruct.camera_file
    ));
    key.add_str(params.reconstruct.camera_json.as_deref().unwrap_or(""));
    if params.reconstruct.ids == IdSelection::Edited {
        edited_ids(&frame, &modified)?.iter().for_each(|id| key.add(u64::from(id.to_bits())));
    }
    for (name, _, _) in CLIPS {
        if name == SOURCE || name == MODIFIED_NORMAL {
            continue;
        }
        key.add_str(name);
        if let Some(v) = fetched.view(name)? {
            key.add(hash_view(&v));
        }
    }
    if let Some(a) = &alpha {
        key.add(hash_view(&a.view()));
    }

    let envs = inst.environments(key.0, || {
        let progress = Progress::start(effect, "Shapecomp: reconstructing lighting");
        let opts = ReconstructOptions { ids: params.reconstruct.ids.clone(), ..ReconstructOptions::default() };
        let (envs, _report) = reconstruct(&frame, Some(&modified), &opts, &mut |done, total| {
            progress.update(done as f64 / total.max(1) as f64);
        })?;
        Ok(envs)
    })?;
    if effect.aborted() {
        return Ok(());
    }

    let (w, h) = (frame.width(), frame.height());
    let mut result = Image::filled(w, h, 4, 0.0);
    recomposite(&frame, &modified, &envs, &params.recomposite, &mut result.view_mut())?;

    // Copy the render window into the output image (pixels outside the frame: zero).
    let fb = fetched.get(SOURCE).map(|(_, l)| l.bounds).unwrap_or_default();
    let out_clip = effect.clip(kOfxImageEffectOutputClipName)?;
    let mut out = out_clip.image(time)?.ok_or_else(|| OfxError::failed("the host gave no output image"))?;
    let ol = layout(&out)?;
    if ol.channels != 4 {
        return Err(OfxError::failed(format!("the output image has {} channels, RGBA is needed", ol.channels)));
    }
    let ob = ol.bounds;
    let mut ov = view_mut(&mut out, &ol)?;
    let (x1, x2) = (wx1.max(ob.x1), wx2.min(ob.x2));
    for y in wy1.max(ob.y1)..wy2.min(ob.y2) {
        let orow = ov.row_mut((ob.y2 - 1 - y) as usize);
        for x in x1..x2 {
            let o = &mut orow[(x - ob.x1) as usize * 4..][..4];
            if (fb.x1..fb.x2).contains(&x) && (fb.y1..fb.y2).contains(&y) {
                o.copy_from_slice(result.pixel((x - fb.x1) as usize, (fb.y2 - 1 - y) as usize));
            } else {
                o.fill(0.0);
            }
        }
    }
    Ok(())
}

impl Plugin for Recomposite {
    type Instance = Instance;

    fn describe(effect: Effect) -> OfxResult<()> {
        let p = effect.props()?;
        p.set_string(kOfxPropLabel, 0, "Recomposite")?;
        p.set_string(kOfxImageEffectPluginPropGrouping, 0, GROUPING)?;
        p.set_string(
            kOfxPropPluginDescription,
            0,
            "Reshades edited normals (ModifiedNormal) with per-object lighting reconstructed from the render passes.",
        )?;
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

    fn describe_in_context(effect: Effect, _in_args: PropSet) -> OfxResult<()> {
        let out = effect.define_clip(kOfxImageEffectOutputClipName)?;
        out.set_strings(kOfxImageEffectPropSupportedComponents, &[kOfxImageComponentRGBA])?;
        out.set_int(kOfxImageEffectPropSupportsTilesClip, 0, 0)?;
        for (name, optional, alpha) in CLIPS {
            let c = effect.define_clip(name)?;
            if alpha {
                c.set_strings(
                    kOfxImageEffectPropSupportedComponents,
                    &[kOfxImageComponentRGBA, kOfxImageComponentAlpha],
                )?;
            } else {
                c.set_strings(kOfxImageEffectPropSupportedComponents, &[kOfxImageComponentRGBA])?;
            }
            c.set_int(kOfxImageClipPropOptional, 0, optional as i32)?;
            c.set_int(kOfxImageEffectPropSupportsTilesClip, 0, 0)?;
            c.set_int(kOfxImageEffectPropTemporalClipAccess, 0, 0)?;
        }
        let ps = effect.params()?;
        define_double(ps, P_KD, "kD", "Gain on the reshaded diffuse term (1 = as rendered)", 1.0, (0.0, 100.0))
            .map(|_| ())?;
        define_double(ps, P_KR, "kR", "Gain on the reshaded reflection term (1 = as rendered)", 1.0, (0.0, 100.0))
            .map(|_| ())?;
        let eps = define_double(
            ps,
            P_EPSILON,
            "ε (degrees)",
            "Angle between the original and edited reflection directions at which the reconstructed reflection fully replaces the rendered one (Eq. 5.4)",
            f64::from(DEFAULT_EPSILON.to_degrees()),
            (1e-3, 90.0),
        )?;
        eps.set_double(kOfxParamPropDisplayMax, 0, 10.0)?;
        define_choice(
            ps,
            P_COMPOSITION,
            "composition",
            "Linear: out = I + α(ΔD + ΔR) on a linear beauty; Gamma: the thesis' Eq. 5.5 for a display-encoded beauty",
            &["Linear", "Gamma"],
        )?;
        define_double(ps, P_GAMMA, "γ", "Gamma of the Gamma composition", 2.2, (0.1, 10.0)).map(|_| ())?;
        define_choice(
            ps,
            P_NORMAL_SPACE,
            "normal space",
            "Space of the Normal and ModifiedNormal clips; World needs a camera file",
            &["Camera", "World"],
        )?;
        define_string(
            ps,
            P_CAMERA_FILE,
            "camera file",
            "Camera JSON (type, width, height, fov_x_deg, camera_to_world); empty = orthographic, camera-space normals",
            true,
        )?;
        define_string(
            ps,
            P_IDS,
            "ids to edit",
            "Empty: the ids whose normals were edited; 'all'; or a list like '1 3'",
            false,
        )?;
        Ok(())
    }

    fn create_instance(_effect: Effect) -> OfxResult<Instance> {
        Ok(Instance::default())
    }

    fn clip_preferences(_i: &Instance, a: &Args) -> OfxResult<Reply> {
        let out = a.output()?;
        for name in
            [kOfxImageEffectOutputClipName, SOURCE, DIFFUSE, NORMAL, MODIFIED_NORMAL, REFLECTION, ALBEDO, SPEC_COLOR]
        {
            out.set_string(&format!("{kOfxImageClipPropComponentsPrefix}{name}"), 0, kOfxImageComponentRGBA)?;
        }
        out.set_string(kOfxImageEffectPropPreMultiplication, 0, kOfxImagePreMultiplied)?;
        Ok(Reply::Ok)
    }

    fn region_of_definition(_i: &Instance, a: &Args) -> OfxResult<Reply> {
        let time = a.input()?.get_double(kOfxPropTime, 0)?;
        let rod = a.effect.clip(SOURCE)?.region_of_definition(time)?;
        a.output()?.set_doubles(kOfxImageEffectPropRegionOfDefinition, &[rod.x1, rod.y1, rod.x2, rod.y2])?;
        Ok(Reply::Ok)
    }

    fn regions_of_interest(_i: &Instance, a: &Args) -> OfxResult<Reply> {
        let time = a.input()?.get_double(kOfxPropTime, 0)?;
        let rod = a.effect.clip(SOURCE)?.region_of_definition(time)?;
        let out = a.output()?;
        for (name, _, _) in CLIPS {
            out.set_doubles(&format!("{kOfxImageClipPropRoIPrefix}{name}"), &[rod.x1, rod.y1, rod.x2, rod.y2])?;
        }
        Ok(Reply::Ok)
    }

    fn render(i: &Instance, a: &Args) -> OfxResult<()> {
        render(i, a)
    }

    fn instance_changed(_i: &Instance, a: &Args) -> OfxResult<Reply> {
        let in_args = a.input()?;
        if in_args.get_string(kOfxPropType, 0)? != kOfxTypeParameter {
            return Ok(Reply::Default);
        }
        let name = in_args.get_string(kOfxPropName, 0)?;
        let time = in_args.get_double(kOfxPropTime, 0)?;
        match name.as_str() {
            // Checked here so that the artist hears about a bad value at once.
            P_IDS => parse_ids(&a.effect.params()?.param(P_IDS)?.string(time)?).map(|_| Reply::Ok),
            P_CAMERA_FILE => {
                let f = a.effect.params()?.param(P_CAMERA_FILE)?.string(time)?;
                if !f.trim().is_empty() {
                    let text = std::fs::read_to_string(f.trim())
                        .map_err(|e| OfxError::failed(format!("camera file {f}: {e}")))?;
                    Camera::from_json(&text)?;
                }
                Ok(Reply::Ok)
            }
            _ => Ok(Reply::Default),
        }
    }

    fn purge_caches(i: &Instance) {
        i.cache.lock().unwrap_or_else(|e| e.into_inner()).clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_parse() {
        assert_eq!(parse_ids(" ").unwrap(), IdSelection::Edited);
        assert_eq!(parse_ids("ALL").unwrap(), IdSelection::All);
        assert_eq!(parse_ids("1, 3 4").unwrap(), IdSelection::List(vec![1.0, 3.0, 4.0]));
        assert!(parse_ids("1 x").is_err());
    }

    #[test]
    fn hashes_tell_frames_apart_and_ignore_threads() {
        let a = Image::filled(7, 5, 4, 0.5);
        let mut b = a.clone();
        b.pixel_mut(3, 2)[1] = 0.25;
        assert_ne!(hash_view(&a.view()), hash_view(&b.view()));
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        assert_eq!(pool.install(|| hash_view(&a.view())), hash_view(&a.view()));
    }
}
