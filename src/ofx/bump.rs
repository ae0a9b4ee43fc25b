//! The Bump node (`org.shapecomp.Bump`, General context): bump mapping of thesis 5.3,
//! the normals perturbed by the gradient of a height image ([`crate::core::edit::bump`]).
//!
//! | clip | role | components |
//! | --- | --- | --- |
//! | Source | camera-space normals, xyz (alpha passes through) | RGBA |
//! | Height | the height field, first channel (needed with the Height clip pattern) | RGBA, Alpha |
//! | Mask | blend weight, first channel (optional: 1 everywhere) | RGBA, Alpha |
//!
//! The height comes from the Height clip or, with the Ripple pattern, from a procedural
//! fading ripple ([`crate::core::edit::ripple`]) centred at a point given as fractions of
//! the frame (x from the left, y from the bottom, as OFX coordinates go), with its
//! wavelength and fade length in full-resolution pixels, or, with the Noise pattern, from
//! deterministic value noise ([`crate::core::edit::value_noise`]) of a cell size in
//! full-resolution pixels and a seed.
//!
//! The gradient reads each pixel's neighbours, so the node declares no tiles and every
//! region of interest is the whole Source frame. The strength is in height units per
//! full-resolution pixel: at render scale s it is multiplied by s, and so are the ripple's
//! lengths and the noise cell size, so the proxy shows the same tilt. Output: RGBA float.

use super::bindings::*;
use super::dispatch::Args;
use super::edit_node::{define_double, EditNode, SOURCE};
use super::image::write_output;
use super::passes::fetch;
use super::suites::{Effect, OfxResult};
use crate::core::edit::{bump, ripple, value_noise};
use crate::core::image::Image;
use std::ffi::CStr;

/// The plugin identifier.
pub const IDENTIFIER: &CStr = c"org.shapecomp.Bump";

pub const HEIGHT: &str = "Height";
pub use super::passes::MASK;

/// Parameter names.
pub const P_STRENGTH: &str = "strength";
pub const P_PATTERN: &str = "pattern";
pub const P_CENTER_X: &str = "rippleCenterX";
pub const P_CENTER_Y: &str = "rippleCenterY";
pub const P_WAVELENGTH: &str = "rippleWavelength";
pub const P_FADE: &str = "rippleFade";
pub const P_NOISE_SCALE: &str = "noiseScale";
pub const P_NOISE_SEED: &str = "noiseSeed";

const CLIPS: [(&str, bool, bool); 3] = [(SOURCE, false, false), (HEIGHT, true, true), (MASK, true, true)];

pub struct Bump;

fn render(a: &Args) -> OfxResult<()> {
    let effect = a.effect;
    let in_args = a.input()?;
    let time = in_args.get_double(kOfxPropTime, 0)?;
    let scale = in_args.get_doubles::<2>(kOfxImageEffectPropRenderScale).unwrap_or([1.0, 1.0]);
    let ps = effect.params()?;
    let strength = (ps.param(P_STRENGTH)?.double(time)? * scale[0]) as f32;
    let pattern = ps.param(P_PATTERN)?.int(time)?;
    let from_clip = pattern == 0;
    let fetched = fetch(effect, time, &[(SOURCE, false), (HEIGHT, !from_clip), (MASK, true)])?;
    let frame = fetched.frame;
    let src = fetched.required(SOURCE)?;
    let (w, h) = (src.width(), src.height());
    let procedural;
    let height = if from_clip {
        fetched.required(HEIGHT)?
    } else if pattern == 2 {
        let cell = (ps.param(P_NOISE_SCALE)?.double(time)? * scale[0]) as f32;
        let seed = ps.param(P_NOISE_SEED)?.int(time)?;
        procedural = value_noise(w, h, cell, seed as u32)?;
        procedural.view()
    } else {
        let (fx, fy) = (ps.param(P_CENTER_X)?.double(time)?, ps.param(P_CENTER_Y)?.double(time)?);
        let centre = ((fx * w as f64) as f32, ((1.0 - fy) * h as f64) as f32);
        let wavelength = (ps.param(P_WAVELENGTH)?.double(time)? * scale[0]) as f32;
        let fade = (ps.param(P_FADE)?.double(time)? * scale[0]) as f32;
        procedural = ripple(w, h, centre, wavelength, fade)?;
        procedural.view()
    };
    let mut result = Image::filled(w, h, 4, 0.0);
    bump(&src, &height, strength, fetched.view(MASK)?.as_ref(), &mut result.view_mut())?;
    write_output(effect, time, in_args, frame, &result)
}

impl EditNode for Bump {
    const LABEL: &'static str = "Bump";
    const DESCRIPTION: &'static str =
        "Bump mapping: perturbs camera-space normals by the gradient of the Height clip; feed the result to Recomposite's ModifiedNormal.";
    const CLIPS: &'static [(&'static str, bool, bool)] = &CLIPS;

    fn define_params(effect: Effect) -> OfxResult<()> {
        define_double(
            effect,
            P_STRENGTH,
            "strength",
            "Height units per pixel: n' = normalize(n - strength*(dh/dx, -dh/dy, 0))",
            1.0,
            (-100.0, 100.0),
        )?;
        super::passes::define_choice(
            effect.params()?,
            P_PATTERN,
            "pattern",
            "Where the height comes from: the Height clip, a procedural fading ripple, or procedural value noise",
            &["Height clip", "Ripple", "Noise"],
            0,
        )?;
        define_double(
            effect,
            P_CENTER_X,
            "ripple centre x",
            "Fraction of the frame width, from the left",
            0.5,
            (-1.0, 2.0),
        )?;
        define_double(
            effect,
            P_CENTER_Y,
            "ripple centre y",
            "Fraction of the frame height, from the bottom",
            0.5,
            (-1.0, 2.0),
        )?;
        define_double(
            effect,
            P_WAVELENGTH,
            "ripple wavelength",
            "Pixels between crests (full resolution)",
            12.0,
            (0.5, 1000.0),
        )?;
        define_double(
            effect,
            P_FADE,
            "ripple fade",
            "Pixels over which the ripple fades by 1/e (full resolution)",
            80.0,
            (0.5, 10000.0),
        )?;
        define_double(
            effect,
            P_NOISE_SCALE,
            "noise scale",
            "Noise cell size in pixels (full resolution): the distance between the random lattice values",
            16.0,
            (0.5, 10000.0),
        )?;
        super::passes::define_int(
            effect.params()?,
            P_NOISE_SEED,
            "noise seed",
            "Picks another noise field of the same scale",
            0,
            (0, 1_000_000),
        )
    }

    fn render(a: &Args) -> OfxResult<()> {
        render(a)
    }
}
