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
//! | Environments | a Reconstruct node's atlas ([`super::atlas`]; optional) | RGBA |
//!
//! Every connected pass clip must cover the same pixel bounds as Source (else the render
//! fails with a message naming the clips). An optional clip that is connected but returns
//! no image (Resolve) counts as absent.
//!
//! With the Environments clip connected the node decodes the atlas (a malformed one fails
//! with a message saying what is wrong) and reshades the ids it is asked to edit among
//! those the atlas holds; the atlas is read whole, whatever its size. Without it the node
//! reconstructs itself.
//!
//! Reconstruction needs the whole frame: the node declares no tiles, so the host renders
//! full frames and every region of interest of a pass is the Source frame. At render scale
//! s ≠ 1 the node reconstructs from the downscaled passes it is given. The environments are
//! cached per instance (a few frames, behind a mutex) under a hash of what reconstruction
//! reads: the passes except the beauty, the ids edited (not ñ itself), the render scale and
//! the parameters that change reconstruction (ids, normal space, camera, map size) — so
//! changing kD, kR, ε, the composition or the view only recomposites. Reconstruction
//! reports progress and stops between objects when the host asks ([`super::passes`]).
//!
//! Camera: with World normals the camera file, when set, or else the camera parameters
//! of [`super::passes`] (projection, rotate in degrees with Nuke's rotation orders —
//! default ZXY, camera-to-world = Ry·Rx·Rz — or a camera matrix, focal length + horizontal
//! aperture or field of view, ortho scale) rotate the normals into camera space and give
//! the view vectors; with Camera normals the camera file, or an orthographic camera.
//!
//! Output: RGBA float, premultiplied (α passes through from Source), showing the `view`
//! parameter's choice ([`super::views`]): the result, D~, R~, the diffuse residual, or a
//! LitSphere of the id `viewId`.
//!
//! Relighting ([`crate::core::relight`]): the lighting parameters — turn (yaw, pitch, roll
//! about the camera axes), rougher (a variance added to the reflection's lobe) and the
//! diffuse and reflection tints — edit the reconstructed lighting; any of them away from
//! its default reshades every pixel of the ids edited (set `ids` to `all` or a list to
//! relight objects whose normals are not edited). The reflection transport is not used
//! then, and the thesis' blend and replace forms are refused. The term views (D~, R~, the
//! residual) and the LitSpheres show the normal edit under the reconstructed lighting, not
//! the lighting edit; the result shows both.

use super::atlas;
use super::bindings::*;
use super::dispatch::{Args, Plugin, Reply};
use super::image::{fill_output_frame, layout, view, write_output};
use super::passes::{
    self, check_changed_reconstruction_param, define_choice, define_double, define_int, define_pass_clips,
    define_reconstruct_params, describe_effect, fetch, reconstruct_ids, selected_ids, Cache, ReconstructParams,
    ReconstructionKey, MAP_SIZES, PASS_CLIPS, P_MAP_SIZE,
};
use super::suites::{Effect, OfxError, OfxResult, ParamSet, PropSet};
use super::views::{render_view, View, VIEW_OPTIONS};
use crate::core::camera::screen_turn;
use crate::core::environments::Environments;
use crate::core::recomposite::{
    recomposite, Composition, DiffuseOcclusion, RecompositeParams, ReflectionOcclusion, DEFAULT_EPSILON,
};
use crate::core::reconstruct::{edited_ids, IdSelection};
use crate::core::relight::{relight, EditedLighting, LightingEdit};
use crate::core::transport::{
    DEFAULT_MAX_DISTANCE as DEFAULT_TRANSPORT_DISTANCE, MAX_DISTANCE_LIMIT as MAX_TRANSPORT_DISTANCE,
};
use glam::{DVec3, Vec3};
use std::ffi::CStr;
use std::sync::Arc;

pub use super::passes::{ALBEDO, AO, DEPTH, DIFFUSE, ID, NORMAL, REFLECTION, REFL_OCC, SOURCE, SPEC_COLOR};

/// The plugin identifier.
pub const IDENTIFIER: &CStr = c"org.shapecomp.Recomposite";

pub const MODIFIED_NORMAL: &str = "ModifiedNormal";
/// The optional atlas of a Reconstruct node (see [`super::atlas`]).
pub const ENVIRONMENTS: &str = "Environments";

/// Parameter names.
pub const P_KD: &str = "kD";
pub const P_KR: &str = "kR";
pub const P_EPSILON: &str = "epsilon";
pub const P_COMPOSITION: &str = "composition";
pub const P_GAMMA: &str = "gamma";
pub const P_VIEW: &str = "view";
pub const P_VIEW_ID: &str = "viewId";
pub const P_REFLECTION_FORM: &str = "reflectionForm";
pub const P_DIFFUSE_SCALE: &str = "diffuseScale";
pub const P_TRANSPORT_DISTANCE: &str = "transportDistance";
pub const P_FRESNEL: &str = "fresnel";
pub const P_BUMP_SHADOWING: &str = "bumpShadowing";
pub const P_LIGHTING_YAW: &str = "lightingYaw";
pub const P_LIGHTING_PITCH: &str = "lightingPitch";
pub const P_LIGHTING_ROLL: &str = "lightingRoll";
pub const P_ROUGHER: &str = "rougher";
pub const P_DIFFUSE_TINT: &str = "diffuseTint";
pub const P_REFLECTION_TINT: &str = "reflectionTint";

/// The choices of the Fresnel parameter, in order: whether the colours follow the fitted
/// curves over the angle to the view ([`RecompositeParams::fresnel`]).
pub const FRESNEL_CHOICES: [(&str, bool); 2] =
    [("Fitted to the colour passes (default)", true), ("Off: colours as rendered (thesis)", false)];

/// The choices of the bump-shadowing parameter, in order
/// ([`RecompositeParams::bump_shadowing`]).
pub const BUMP_SHADOWING_CHOICES: [(&str, bool); 2] =
    [("Light from above the surface only (default)", true), ("Off: the edited normal alone (thesis)", false)];

/// The choices of the reflection-form parameter, in order, and the forms they select.
pub const REFLECTION_FORMS: [(&str, ReflectionOcclusion); 5] = [
    ("Residual, fit-scaled (default)", ReflectionOcclusion::ResidualFit),
    ("Residual", ReflectionOcclusion::Residual),
    ("Residual, weighted by ReflOcc", ReflectionOcclusion::ResidualVisible),
    ("Blend by ReflOcc (thesis Eq. 5.4)", ReflectionOcclusion::Blend),
    ("Replace, ReflOcc ignored", ReflectionOcclusion::Ignore),
];

/// The choices of the diffuse-scale parameter, in order, and the forms they select.
pub const DIFFUSE_SCALES: [(&str, DiffuseOcclusion); 2] = [
    ("Fit visibility (default)", DiffuseOcclusion::FitVisibility),
    ("AO (thesis Eq. 5.3)", DiffuseOcclusion::AmbientOcclusion),
];

/// The entry of `choices` that a choice parameter's index selects.
fn chosen<T: Copy>(name: &str, choices: &[(&str, T)], index: i32) -> OfxResult<T> {
    usize::try_from(index)
        .ok()
        .and_then(|i| choices.get(i))
        .map(|c| c.1)
        .ok_or_else(|| OfxError::failed(format!("{name}: choice {index} is out of range")))
}
pub use super::passes::P_NORMAL_SPACE;

pub struct Recomposite;

/// One instance: its cache of reconstructed environments.
#[derive(Default)]
pub struct Instance {
    cache: Cache,
}

struct Params {
    recomposite: RecompositeParams,
    lighting: LightingEdit,
    reconstruct: ReconstructParams,
    view: View,
    view_id: f32,
}

/// `scale`: the render scale (x), by which the transport distance, set in full-resolution
/// pixels, is multiplied.
fn read_params(effect: Effect, time: f64, scale: f64) -> OfxResult<Params> {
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
        reflection_occlusion: chosen(P_REFLECTION_FORM, &REFLECTION_FORMS, ps.param(P_REFLECTION_FORM)?.int(time)?)?,
        diffuse_occlusion: chosen(P_DIFFUSE_SCALE, &DIFFUSE_SCALES, ps.param(P_DIFFUSE_SCALE)?.int(time)?)?,
        transport_distance: ((ps.param(P_TRANSPORT_DISTANCE)?.double(time)? * scale) as f32)
            .clamp(0.0, MAX_TRANSPORT_DISTANCE),
        fresnel: chosen(P_FRESNEL, &FRESNEL_CHOICES, ps.param(P_FRESNEL)?.int(time)?)?,
        bump_shadowing: chosen(P_BUMP_SHADOWING, &BUMP_SHADOWING_CHOICES, ps.param(P_BUMP_SHADOWING)?.int(time)?)?,
        ..RecompositeParams::default()
    };
    let map_size = match ps.param(P_MAP_SIZE)?.int(time)? {
        0 => None,
        i => Some(
            *MAP_SIZES
                .get(i as usize - 1)
                .ok_or_else(|| OfxError::failed(format!("mapSize: choice {i} is out of range")))?,
        ),
    };
    let reconstruct = ReconstructParams::read(ps, time, map_size)?;
    let view = View::from_index(ps.param(P_VIEW)?.int(time)?)?;
    let view_id = ps.param(P_VIEW_ID)?.int(time)? as f32;
    let deg = |name: &str| -> OfxResult<f32> { Ok((ps.param(name)?.double(time)? as f32).to_radians()) };
    let (yaw, pitch, roll) = (deg(P_LIGHTING_YAW)?, deg(P_LIGHTING_PITCH)?, deg(P_LIGHTING_ROLL)?);
    let rgb = |name: &str| -> OfxResult<Vec3> { Ok(DVec3::from_array(ps.param(name)?.double3(time)?).as_vec3()) };
    let lighting = LightingEdit {
        rotation: screen_turn(yaw, pitch, roll),
        rougher: ps.param(P_ROUGHER)?.double(time)? as f32,
        diffuse_tint: rgb(P_DIFFUSE_TINT)?,
        reflection_tint: rgb(P_REFLECTION_TINT)?,
    };
    lighting.validate().map_err(|e| OfxError::failed(e.to_string()))?;
    Ok(Params { recomposite, lighting, reconstruct, view, view_id })
}

/// The environments of the Environments clip, when it is connected and gives an image.
fn connected_atlas(effect: Effect, time: f64) -> OfxResult<Option<Environments>> {
    let clip = effect.clip(ENVIRONMENTS)?;
    if !clip.connected()? {
        return Ok(None);
    }
    let Some(img) = clip.image(time)? else { return Ok(None) };
    let l = layout(&img)?;
    let v = view(&img, &l)?;
    atlas::decode(&v).map(Some).map_err(|e| OfxError::failed(format!("clip {ENVIRONMENTS}: {e}")))
}

/// Keeps the objects of `envs` whose ids are in `ids`.
fn only(envs: &Environments, ids: &[f32]) -> Environments {
    Environments::new(
        envs.objects().iter().filter(|o| ids.iter().any(|i| i.to_bits() == o.id.to_bits())).cloned().collect(),
    )
}

fn render(inst: &Instance, a: &Args) -> OfxResult<()> {
    let effect = a.effect;
    let in_args = a.input()?;
    let time = in_args.get_double(kOfxPropTime, 0)?;
    let scale = in_args.get_doubles::<2>(kOfxImageEffectPropRenderScale).unwrap_or([1.0, 1.0]);
    let params = read_params(effect, time, scale[0])?;
    let mut clips = passes::pass_clip_list();
    clips.push((MODIFIED_NORMAL, false));
    let fetched = fetch(effect, time, &clips)?;
    let frame = passes::frame(&fetched, &params.reconstruct)?;
    let modified = fetched.required(MODIFIED_NORMAL)?;

    let envs: Arc<Environments> = match connected_atlas(effect, time)? {
        Some(all) => {
            let ids = selected_ids(&frame, Some(&modified), &params.reconstruct.ids)?;
            Arc::new(only(&all, &ids))
        }
        None => {
            let edited = match params.reconstruct.ids {
                IdSelection::Edited => Some(edited_ids(&frame, &modified)?),
                _ => None,
            };
            let key = ReconstructionKey::new(&fetched, &params.reconstruct, edited.as_deref(), scale);
            let made = inst.cache.get_or_make(&key, || {
                let ids = match &edited {
                    Some(ids) => ids.clone(),
                    None => selected_ids(&frame, Some(&modified), &params.reconstruct.ids)?,
                };
                reconstruct_ids(effect, &frame, &ids, &params.reconstruct)
            })?;
            match made {
                Some(envs) => envs,
                // The host asked to stop: nothing to write.
                None => return Ok(()),
            }
        }
    };
    if effect.aborted() {
        return Ok(());
    }
    if params.view == View::Result {
        let lighting =
            if params.lighting.is_identity() { None } else { Some(EditedLighting::new(&envs, &params.lighting)?) };
        let filled = fill_output_frame(effect, time, in_args, fetched.frame, |out| {
            match &lighting {
                None => recomposite(&frame, &modified, &envs, &params.recomposite, out)?,
                Some(l) => relight(&frame, &modified, &envs, l, &params.recomposite, out)?,
            };
            Ok(())
        })?;
        if filled {
            return Ok(());
        }
    }
    let result = render_view(params.view, &frame, &modified, &envs, &params.recomposite, params.view_id)?;
    write_output(effect, time, in_args, fetched.frame, &result)
}

/// The relighting parameters (see the module documentation).
fn define_lighting_params(ps: ParamSet) -> OfxResult<()> {
    let turn = "Degrees: turns the reconstructed lighting by R = Rz(roll)·Rx(pitch)·Ry(yaw) about the camera axes (x right, y up, z toward the viewer); every pixel of the ids edited is relit";
    for (name, label) in
        [(P_LIGHTING_YAW, "lighting yaw"), (P_LIGHTING_PITCH, "lighting pitch"), (P_LIGHTING_ROLL, "lighting roll")]
    {
        let p = define_double(ps, name, label, turn, 0.0, (-360.0, 360.0))?;
        p.set_double(kOfxParamPropDisplayMin, 0, -180.0)?;
        p.set_double(kOfxParamPropDisplayMax, 0, 180.0)?;
        p.set_string(kOfxParamPropDoubleType, 0, kOfxParamDoubleTypeAngle)?;
    }
    let r = define_double(
        ps,
        P_ROUGHER,
        "rougher (rad²)",
        "Variance added to every reflection's lobe: the reflection maps blurred by a spherical Gaussian of it (about 2(r'^4 - r^4) from a Principled roughness r to r'); 0 keeps them",
        0.0,
        (0.0, 1.0),
    )?;
    r.set_double(kOfxParamPropDisplayMax, 0, 0.1)?;
    for (name, label, hint) in [
        (P_DIFFUSE_TINT, "diffuse tint", "Colour multiplying the diffuse term of the ids edited"),
        (P_REFLECTION_TINT, "reflection tint", "Colour multiplying the reflection term of the ids edited"),
    ] {
        let p = ps.define(kOfxParamTypeRGB, name)?;
        p.set_string(kOfxPropLabel, 0, label)?;
        p.set_string(kOfxParamPropHint, 0, hint)?;
        p.set_doubles(kOfxParamPropDefault, &[1.0, 1.0, 1.0])?;
    }
    Ok(())
}

impl Plugin for Recomposite {
    type Instance = Instance;

    fn describe(effect: Effect) -> OfxResult<()> {
        describe_effect(
            effect,
            "Recomposite",
            "Reshades edited normals (ModifiedNormal) with per-object lighting reconstructed from the render passes, or read from a Reconstruct node's atlas (Environments).",
        )
    }

    fn describe_in_context(effect: Effect, _in_args: PropSet) -> OfxResult<()> {
        let out = effect.define_clip(kOfxImageEffectOutputClipName)?;
        out.set_strings(kOfxImageEffectPropSupportedComponents, &[kOfxImageComponentRGBA])?;
        out.set_int(kOfxImageEffectPropSupportsTilesClip, 0, 0)?;
        define_pass_clips(effect)?;
        for (name, optional) in [(MODIFIED_NORMAL, false), (ENVIRONMENTS, true)] {
            let c = effect.define_clip(name)?;
            c.set_strings(kOfxImageEffectPropSupportedComponents, &[kOfxImageComponentRGBA])?;
            c.set_int(kOfxImageClipPropOptional, 0, optional as i32)?;
            c.set_int(kOfxImageEffectPropSupportsTilesClip, 0, 0)?;
            c.set_int(kOfxImageEffectPropTemporalClipAccess, 0, 0)?;
        }
        let ps = effect.params()?;
        define_double(ps, P_KD, "kD", "Gain on the reshaded diffuse term (1 = as rendered)", 1.0, (0.0, 100.0))?;
        define_double(ps, P_KR, "kR", "Gain on the reshaded reflection term (1 = as rendered)", 1.0, (0.0, 100.0))?;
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
            0,
        )?;
        define_double(ps, P_GAMMA, "γ", "Gamma of the Gamma composition", 2.2, (0.1, 10.0))?;
        let forms: Vec<&str> = REFLECTION_FORMS.iter().map(|c| c.0).collect();
        define_choice(
            ps,
            P_REFLECTION_FORM,
            "reflection form",
            "What stays of the rendered reflection at an edited pixel: only the environment's change is added (residual forms; fit-scaled shrinks it where the pixel shows less than the map), or the reflection is replaced by the map (blended by ReflOcc as in the thesis, or not)",
            &forms,
            0,
        )?;
        define_double(
            ps,
            P_TRANSPORT_DISTANCE,
            "transport distance",
            "Farthest pixel (at full resolution) from which an edited pixel's reflection is read off the rendered image, where its object shows the edited direction nearby; 0 turns this off (faster: the reflection map alone)",
            f64::from(DEFAULT_TRANSPORT_DISTANCE),
            (0.0, f64::from(MAX_TRANSPORT_DISTANCE)),
        )?;
        let fresnel: Vec<&str> = FRESNEL_CHOICES.iter().map(|c| c.0).collect();
        define_choice(
            ps,
            P_FRESNEL,
            "fresnel",
            "Whether an edited pixel's specular and diffuse colours follow each object's curve of the colour passes over the angle to the view (a dielectric reflects more towards grazing), or stay as rendered",
            &fresnel,
            0,
        )?;
        let shadowing: Vec<&str> = BUMP_SHADOWING_CHOICES.iter().map(|c| c.0).collect();
        define_choice(
            ps,
            P_BUMP_SHADOWING,
            "bump shadowing",
            "Whether an edited normal takes the diffuse light from above the rendered surface only (the surface still blocks what comes from below it), or all the light its own direction faces",
            &shadowing,
            0,
        )?;
        let scales: Vec<&str> = DIFFUSE_SCALES.iter().map(|c| c.0).collect();
        define_choice(
            ps,
            P_DIFFUSE_SCALE,
            "diffuse scale",
            "What scales the diffuse change: the pixel's own share of the fitted lighting, or the AO clip (the thesis' Eq. 5.3)",
            &scales,
            0,
        )?;
        define_reconstruct_params(
            ps,
            "ids to edit",
            "Empty: the ids whose normals were edited; 'all'; or a list like '1 3', or Cryptomatte names \
             ('Sphere, \"Green vase\"') when the ID clip holds a Cryptomatte's rank-0 ids",
            "",
        )?;
        define_choice(
            ps,
            P_MAP_SIZE,
            "map size",
            "Reflection map texels per face side when reconstructing here (Auto: from each object's size); unused with an Environments input",
            &["Auto", "64", "128", "256", "512", "1024"],
            0,
        )?;
        define_lighting_params(ps)?;
        define_choice(ps, P_VIEW, "view", "What the output shows", &VIEW_OPTIONS, 0)?;
        define_int(
            ps,
            P_VIEW_ID,
            "view id",
            "The id whose LitSphere the LitSphere views show",
            1,
            (-1_000_000, 1_000_000),
        )?;
        Ok(())
    }

    fn create_instance(_effect: Effect) -> OfxResult<Instance> {
        Ok(Instance::default())
    }

    fn clip_preferences(_i: &Instance, a: &Args) -> OfxResult<Reply> {
        let out = a.output()?;
        for name in [
            kOfxImageEffectOutputClipName,
            SOURCE,
            DIFFUSE,
            NORMAL,
            MODIFIED_NORMAL,
            REFLECTION,
            ALBEDO,
            SPEC_COLOR,
            ENVIRONMENTS,
        ] {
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
        // A host that cannot tell Source's region of definition (nothing connected yet)
        // gets its default answer.
        let Ok(rod) = a.effect.clip(SOURCE)?.region_of_definition(time) else { return Ok(Reply::Default) };
        let out = a.output()?;
        for name in PASS_CLIPS.iter().map(|c| c.0).chain([MODIFIED_NORMAL]) {
            out.set_doubles(&format!("{kOfxImageClipPropRoIPrefix}{name}"), &[rod.x1, rod.y1, rod.x2, rod.y2])?;
        }
        // The atlas is read whole, whatever the frame. Some hosts report an optional clip
        // connected that has nothing behind it (no region of definition): left to the host.
        let env = a.effect.clip(ENVIRONMENTS)?;
        if env.connected()? {
            if let Ok(r) = env.region_of_definition(time) {
                out.set_doubles(&format!("{kOfxImageClipPropRoIPrefix}{ENVIRONMENTS}"), &[r.x1, r.y1, r.x2, r.y2])?;
            }
        }
        Ok(Reply::Ok)
    }

    fn render(i: &Instance, a: &Args) -> OfxResult<()> {
        render(i, a)
    }

    fn instance_changed(_i: &Instance, a: &Args) -> OfxResult<Reply> {
        check_changed_reconstruction_param(a)
    }

    fn purge_caches(i: &Instance) {
        i.cache.clear();
    }
}
