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
use super::dispatch::Args;
use super::edit_node::{define_double, EditNode, SOURCE};
use super::image::write_output;
use super::passes::fetch;
use super::suites::{Effect, OfxResult};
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
    let fetched = fetch(effect, time, &[(SOURCE, false), (DEPTH, false)])?;
    let frame = fetched.frame;
    let (src, depth) = (fetched.required(SOURCE)?, fetched.required(DEPTH)?);
    let mut result = Image::filled(src.width(), src.height(), 4, 0.0);
    smooth(&src, &depth, radius, sigma_space, sigma_depth, &mut result.view_mut())?;
    write_output(effect, time, in_args, frame, &result)
}

impl EditNode for Smooth {
    const LABEL: &'static str = "Smooth";
    const DESCRIPTION: &'static str =
        "Depth-guided cross-bilateral smoothing of camera-space normals (object contours preserved); feed the result to Recomposite's ModifiedNormal.";
    const CLIPS: &'static [(&'static str, bool, bool)] = &CLIPS;

    fn define_params(effect: Effect) -> OfxResult<()> {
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

    fn render(a: &Args) -> OfxResult<()> {
        render(a)
    }
}
