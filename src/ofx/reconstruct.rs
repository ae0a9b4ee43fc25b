//! The Reconstruct node (`org.shapecomp.Reconstruct`, General context): reconstructs the
//! lighting of every object of the frame (thesis 5.1) and outputs it as an image, the atlas
//! of [`super::atlas`], for Recomposite's Environments clip. A host caches that image per
//! frame like any other; the artist can look at it (or paint it).
//!
//! Clips: the pass clips of Recomposite without ModifiedNormal (Source, Diffuse, Normal,
//! optional Reflection, ID, AO, ReflOcc, Albedo, SpecColor, Depth), with the same roles and
//! checks. Parameters: normal space, camera file and camera parameters (as Recomposite),
//! ids to reconstruct (empty or `all`: every id of the frame; or a list), map size `S`
//! (reflection map texels per face side, 64–1024) and max objects `N` (atlas slots).
//!
//! Region of definition: the atlas, `(0, 0)–(W, H)` with `W × H` = [`atlas::atlas_size`]
//! `(S, N)` — it depends on the two parameters only, not on the passes, so a host knows it
//! before rendering. At render scale s it is divided by s, so that the image keeps its
//! pixel layout: the atlas is data, not a picture to downscale (at s ≠ 1 the environments
//! are those of the downscaled passes). Every pass's region of interest is the whole Source
//! frame; no tiles. Output: RGBA float, opaque (the alpha channel holds distances).
//! More ids than slots fail with a message naming max objects.

use super::atlas;
use super::bindings::*;
use super::dispatch::{Args, Plugin, Reply};
use super::image::write_output;
use super::passes::{
    self, check_changed_reconstruction_param, define_choice, define_int, define_pass_clips, define_reconstruct_params,
    describe_effect, fetch, reconstruct_ids, selected_ids, Cache, ReconstructParams, ReconstructionKey, MAP_SIZES,
    PASS_CLIPS, P_MAP_SIZE, SOURCE,
};
use super::suites::{Effect, OfxError, OfxResult, PropSet};
use crate::core::reconstruct::IdSelection;
use std::ffi::CStr;

/// The plugin identifier.
pub const IDENTIFIER: &CStr = c"org.shapecomp.Reconstruct";

/// Parameter names (besides those of [`super::passes`]).
pub const P_MAX_OBJECTS: &str = "maxObjects";

/// Default map size choice (256 texels per face side) and slot count.
const DEFAULT_MAP_SIZE_CHOICE: i32 = 2;
const DEFAULT_MAX_OBJECTS: i32 = 8;

pub struct Reconstruct;

/// One instance: its cache of reconstructed environments.
#[derive(Default)]
pub struct Instance {
    cache: Cache,
}

/// Map size and slot count at `time`.
fn layout_params(effect: Effect, time: f64) -> OfxResult<(usize, usize)> {
    let ps = effect.params()?;
    let choice = ps.param(P_MAP_SIZE)?.int(time)?;
    let size = usize::try_from(choice)
        .ok()
        .and_then(|i| MAP_SIZES.get(i).copied())
        .ok_or_else(|| OfxError::failed(format!("mapSize: choice {choice} is out of range")))?;
    let slots = ps.param(P_MAX_OBJECTS)?.int(time)?;
    let slots = usize::try_from(slots)
        .ok()
        .filter(|s| (1..=256).contains(s))
        .ok_or_else(|| OfxError::failed(format!("maxObjects: {slots} is not in 1..=256")))?;
    Ok((size, slots))
}

fn render(inst: &Instance, a: &Args) -> OfxResult<()> {
    let effect = a.effect;
    let in_args = a.input()?;
    let time = in_args.get_double(kOfxPropTime, 0)?;
    let scale = in_args.get_doubles::<2>(kOfxImageEffectPropRenderScale).unwrap_or([1.0, 1.0]);
    let (map_size, slots) = layout_params(effect, time)?;
    let mut params = ReconstructParams::read(effect.params()?, time, Some(map_size))?;
    if params.ids == IdSelection::Edited {
        params.ids = IdSelection::All;
    }
    let fetched = fetch(effect, time, &passes::pass_clip_list())?;
    let frame = passes::frame(&fetched, &params)?;
    let key = ReconstructionKey::new(&fetched, &params, None, scale);
    let made = inst.cache.get_or_make(&key, || {
        let ids = selected_ids(&frame, None, &params.ids)?;
        if ids.len() > slots {
            return Err(OfxError::failed(format!(
                "the frame has {} ids to reconstruct but the atlas has {slots} slots: raise max objects or list the ids",
                ids.len()
            )));
        }
        reconstruct_ids(effect, &frame, &ids, &params)
    })?;
    // The host asked to stop: nothing to write.
    let Some(envs) = made else { return Ok(()) };
    if effect.aborted() {
        return Ok(());
    }
    let img = atlas::encode(&envs, map_size, slots)?;
    let (w, h) = atlas::atlas_size(map_size, slots);
    write_output(effect, time, in_args, OfxRectI { x1: 0, y1: 0, x2: w as i32, y2: h as i32 }, &img)
}

impl Plugin for Reconstruct {
    type Instance = Instance;

    fn describe(effect: Effect) -> OfxResult<()> {
        describe_effect(
            effect,
            "Reconstruct",
            "Reconstructs each object's diffuse and reflection environments from the render passes and outputs them as an atlas for Recomposite's Environments input.",
        )
    }

    fn describe_in_context(effect: Effect, _in_args: PropSet) -> OfxResult<()> {
        let out = effect.define_clip(kOfxImageEffectOutputClipName)?;
        out.set_strings(kOfxImageEffectPropSupportedComponents, &[kOfxImageComponentRGBA])?;
        out.set_int(kOfxImageEffectPropSupportsTilesClip, 0, 0)?;
        define_pass_clips(effect)?;
        let ps = effect.params()?;
        define_reconstruct_params(
            ps,
            "ids",
            "Empty or 'all': every id of the frame; or a list like '1 3', or Cryptomatte names ('Sphere, \"Green \
             vase\"') when the ID clip holds a Cryptomatte's rank-0 ids",
            "all",
        )?;
        define_choice(
            ps,
            P_MAP_SIZE,
            "map size",
            "Reflection map texels per face side (sets the atlas width, 2 × map size)",
            &["64", "128", "256", "512", "1024"],
            DEFAULT_MAP_SIZE_CHOICE,
        )?;
        define_int(
            ps,
            P_MAX_OBJECTS,
            "max objects",
            "Atlas slots: the most ids one frame may have (sets the atlas height)",
            DEFAULT_MAX_OBJECTS,
            (1, 256),
        )?;
        Ok(())
    }

    fn create_instance(_effect: Effect) -> OfxResult<Instance> {
        Ok(Instance::default())
    }

    fn clip_preferences(_i: &Instance, a: &Args) -> OfxResult<Reply> {
        let out = a.output()?;
        for name in [kOfxImageEffectOutputClipName, SOURCE, passes::DIFFUSE, passes::NORMAL, passes::REFLECTION] {
            out.set_string(&format!("{kOfxImageClipPropComponentsPrefix}{name}"), 0, kOfxImageComponentRGBA)?;
        }
        for name in [passes::ALBEDO, passes::SPEC_COLOR] {
            out.set_string(&format!("{kOfxImageClipPropComponentsPrefix}{name}"), 0, kOfxImageComponentRGBA)?;
        }
        out.set_string(kOfxImageEffectPropPreMultiplication, 0, kOfxImageOpaque)?;
        Ok(Reply::Ok)
    }

    fn region_of_definition(_i: &Instance, a: &Args) -> OfxResult<Reply> {
        let in_args = a.input()?;
        let time = in_args.get_double(kOfxPropTime, 0)?;
        let scale = in_args.get_doubles::<2>(kOfxImageEffectPropRenderScale).unwrap_or([1.0, 1.0]);
        let (map_size, slots) = layout_params(a.effect, time)?;
        let (w, h) = atlas::atlas_size(map_size, slots);
        let s = |v: f64| if v > 0.0 && v.is_finite() { v } else { 1.0 };
        a.output()?.set_doubles(
            kOfxImageEffectPropRegionOfDefinition,
            &[0.0, 0.0, w as f64 / s(scale[0]), h as f64 / s(scale[1])],
        )?;
        Ok(Reply::Ok)
    }

    fn regions_of_interest(_i: &Instance, a: &Args) -> OfxResult<Reply> {
        let time = a.input()?.get_double(kOfxPropTime, 0)?;
        // A host that cannot tell Source's region of definition (nothing connected yet)
        // gets its default answer.
        let Ok(rod) = a.effect.clip(SOURCE)?.region_of_definition(time) else { return Ok(Reply::Default) };
        let out = a.output()?;
        for (name, _, _) in PASS_CLIPS {
            out.set_doubles(&format!("{kOfxImageClipPropRoIPrefix}{name}"), &[rod.x1, rod.y1, rod.x2, rod.y2])?;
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
