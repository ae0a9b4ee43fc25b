//! The Bump node (`org.shapecomp.Bump`, General context): bump mapping of thesis 5.3,
//! the normals perturbed by the gradient of a height image ([`crate::core::edit::bump`]).
//!
//! | clip | role | components |
//! | --- | --- | --- |
//! | Source | camera-space normals, xyz (alpha passes through) | RGBA |
//! | Height | the height field, first channel | RGBA, Alpha |
//! | Mask | blend weight, first channel (optional: 1 everywhere) | RGBA, Alpha |
//!
//! The gradient reads each pixel's neighbours, so the node declares no tiles and every
//! region of interest is the whole Source frame. The strength is in height units per
//! full-resolution pixel: at render scale s it is multiplied by s, so the proxy shows the
//! same tilt. Output: RGBA float.

use super::bindings::*;
use super::dispatch::{Args, Plugin, Reply};
use super::emboss::{
    define_clips, define_double, describe_edit_node, fetch_clips, rgba_preferences, source_rod, views,
    whole_frame_rois, write_output, SOURCE,
};
use super::suites::{Effect, OfxError, OfxResult, PropSet};
use crate::core::edit::bump;
use crate::core::image::Image;
use std::ffi::CStr;

/// The plugin identifier.
pub const IDENTIFIER: &CStr = c"org.shapecomp.Bump";

pub const HEIGHT: &str = "Height";
pub const MASK: &str = "Mask";

/// Parameter names.
pub const P_STRENGTH: &str = "strength";

const CLIPS: [(&str, bool, bool); 3] = [(SOURCE, false, false), (HEIGHT, false, true), (MASK, true, true)];

pub struct Bump;

fn render(a: &Args) -> OfxResult<()> {
    let effect = a.effect;
    let in_args = a.input()?;
    let time = in_args.get_double(kOfxPropTime, 0)?;
    let scale = in_args.get_doubles::<2>(kOfxImageEffectPropRenderScale).unwrap_or([1.0, 1.0]);
    let strength = (effect.params()?.param(P_STRENGTH)?.double(time)? * scale[0]) as f32;
    let fetched = fetch_clips(effect, time, &[(SOURCE, false), (HEIGHT, false), (MASK, true)])?;
    let frame = fetched[0].as_ref().map(|(_, l)| l.bounds).unwrap_or_default();
    let v = views(&fetched)?;
    let missing = |n: &str| OfxError::failed(format!("clip {n} has no image"));
    let src = v[0].ok_or_else(|| missing(SOURCE))?;
    let height = v[1].ok_or_else(|| missing(HEIGHT))?;
    let mut result = Image::filled(src.width(), src.height(), 4, 0.0);
    bump(&src, &height, strength, v[2].as_ref(), &mut result.view_mut())?;
    write_output(effect, time, in_args, frame, &result)
}

impl Plugin for Bump {
    type Instance = ();

    fn describe(effect: Effect) -> OfxResult<()> {
        describe_edit_node(
            effect,
            "Bump",
            "Bump mapping: perturbs camera-space normals by the gradient of the Height clip; feed the result to Recomposite's ModifiedNormal.",
        )
    }

    fn describe_in_context(effect: Effect, _in_args: PropSet) -> OfxResult<()> {
        define_clips(effect, &CLIPS)?;
        define_double(
            effect,
            P_STRENGTH,
            "strength",
            "Height units per pixel: n' = normalize(n - strength*(dh/dx, -dh/dy, 0))",
            1.0,
            (-100.0, 100.0),
        )
    }

    fn create_instance(_effect: Effect) -> OfxResult<()> {
        Ok(())
    }

    fn clip_preferences(_i: &(), a: &Args) -> OfxResult<Reply> {
        rgba_preferences(a)
    }

    fn region_of_definition(_i: &(), a: &Args) -> OfxResult<Reply> {
        source_rod(a)
    }

    fn regions_of_interest(_i: &(), a: &Args) -> OfxResult<Reply> {
        whole_frame_rois(a, &CLIPS)
    }

    fn render(_i: &(), a: &Args) -> OfxResult<()> {
        render(a)
    }
}
