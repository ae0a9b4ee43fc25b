//! The Smooth node (`org.shapecomp.Smooth`, General context): cross-bilateral smoothing
//! of the normals guided by depth, thesis 5.3 ([`crate::core::edit::smooth`]).
//!
//! | clip | role | components |
//! | --- | --- | --- |
//! | Source | camera-space normals, xyz (alpha passes through) | RGBA |
//! | Depth | camera depth, first channel | RGBA, Alpha |
//!
//! The filter reads a window of `radius` pixels around each pixel, so the node declares
//! no tiles and every region of interest is the whole Source frame. Radius and spatial
//! sigma are in full-resolution pixels: at render scale s both are multiplied by s.
//! Output: RGBA float.

use super::bindings::*;
use super::dispatch::{Args, Plugin, Reply};
use super::emboss::{
    define_clips, define_double, describe_edit_node, fetch_clips, rgba_preferences, source_rod, views,
    whole_frame_rois, write_output, SOURCE,
};
use super::suites::{Effect, OfxError, OfxResult, PropSet};
use crate::core::edit::smooth;
use crate::core::image::Image;
use std::ffi::CStr;

/// The plugin identifier.
pub const IDENTIFIER: &CStr = c"org.shapecomp.Smooth";

pub const DEPTH: &str = "Depth";

/// Parameter names.
pub const P_RADIUS: &str = "radius";
pub const P_SIGMA_SPACE: &str = "sigmaSpace";
pub const P_SIGMA_DEPTH: &str = "sigmaDepth";

const CLIPS: [(&str, bool, bool); 2] = [(SOURCE, false, false), (DEPTH, false, true)];

pub struct Smooth;

fn render(a: &Args) -> OfxResult<()> {
    let effect = a.effect;
    let in_args = a.input()?;
    let time = in_args.get_double(kOfxPropTime, 0)?;
    let scale = in_args.get_doubles::<2>(kOfxImageEffectPropRenderScale).unwrap_or([1.0, 1.0])[0];
    let ps = effect.params()?;
    let radius = (ps.param(P_RADIUS)?.double(time)?.max(0.0) * scale).round() as usize;
    let sigma_space = (ps.param(P_SIGMA_SPACE)?.double(time)? * scale) as f32;
    let sigma_depth = ps.param(P_SIGMA_DEPTH)?.double(time)? as f32;
    let fetched = fetch_clips(effect, time, &[(SOURCE, false), (DEPTH, false)])?;
    let frame = fetched[0].as_ref().map(|(_, l)| l.bounds).unwrap_or_default();
    let v = views(&fetched)?;
    let missing = |n: &str| OfxError::failed(format!("clip {n} has no image"));
    let src = v[0].ok_or_else(|| missing(SOURCE))?;
    let depth = v[1].ok_or_else(|| missing(DEPTH))?;
    let mut result = Image::filled(src.width(), src.height(), 4, 0.0);
    smooth(&src, &depth, radius, sigma_space, sigma_depth, &mut result.view_mut())?;
    write_output(effect, time, in_args, frame, &result)
}

impl Plugin for Smooth {
    type Instance = ();

    fn describe(effect: Effect) -> OfxResult<()> {
        describe_edit_node(
            effect,
            "Smooth",
            "Depth-guided cross-bilateral smoothing of camera-space normals (object contours preserved); feed the result to Recomposite's ModifiedNormal.",
        )
    }

    fn describe_in_context(effect: Effect, _in_args: PropSet) -> OfxResult<()> {
        define_clips(effect, &CLIPS)?;
        define_double(effect, P_RADIUS, "radius", "Window radius in pixels", 4.0, (0.0, 64.0))?;
        define_double(effect, P_SIGMA_SPACE, "σ space", "Spatial sigma in pixels", 2.0, (0.01, 64.0))?;
        define_double(
            effect,
            P_SIGMA_DEPTH,
            "σ depth",
            "Sigma of the relative depth difference (z_q - z_p)/z_p; smaller keeps contours sharper",
            0.02,
            (1e-4, 10.0),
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
