//! The Emboss node (`org.shapecomp.Emboss`, General context): normal embossing
//! of thesis 5.3, `n_z ← β·n_z` renormalized ([`crate::core::edit::emboss`]). Its output
//! feeds Recomposite's ModifiedNormal clip.
//!
//! | clip | role | components |
//! | --- | --- | --- |
//! | Source | camera-space normals, xyz (alpha passes through) | RGBA |
//! | Mask | blend weight, first channel (optional: 1 everywhere) | RGBA, Alpha |
//!
//! The edit is per pixel, but the node is written like Recomposite: no tiles, the whole
//! Source frame is edited and the render window copied out (pixels outside the frame:
//! zero). Mask must cover the same pixel bounds as Source.
//!
//! Output: RGBA float.

use super::bindings::*;
use super::dispatch::Args;
use super::edit_node::{define_double, EditNode, SOURCE};
use super::image::write_output;
use super::passes::fetch;
use super::suites::{Effect, OfxResult};
use crate::core::edit::emboss;
use crate::core::image::Image;
use std::ffi::CStr;

/// The plugin identifier.
pub const IDENTIFIER: &CStr = c"org.shapecomp.Emboss";

pub use super::passes::MASK;

/// Parameter names.
pub const P_BETA: &str = "beta";

pub struct Emboss;

const CLIPS: [(&str, bool, bool); 2] = [(SOURCE, false, false), (MASK, true, true)];

fn render(a: &Args) -> OfxResult<()> {
    let effect = a.effect;
    let in_args = a.input()?;
    let time = in_args.get_double(kOfxPropTime, 0)?;
    let beta = effect.params()?.param(P_BETA)?.double(time)? as f32;
    let fetched = fetch(effect, time, &[(SOURCE, false), (MASK, true)])?;
    let frame = fetched.frame;
    let src = fetched.required(SOURCE)?;
    let mut result = Image::filled(src.width(), src.height(), 4, 0.0);
    emboss(&src, beta, fetched.view(MASK)?.as_ref(), &mut result.view_mut())?;
    write_output(effect, time, in_args, frame, &result)
}

impl EditNode for Emboss {
    const LABEL: &'static str = "Emboss";
    const DESCRIPTION: &'static str =
        "Normal embossing: n_z <- beta*n_z, renormalized (camera-space normals); feed the result to Recomposite's ModifiedNormal.";
    const CLIPS: &'static [(&'static str, bool, bool)] = &CLIPS;

    fn define_params(effect: Effect) -> OfxResult<()> {
        define_double(
            effect,
            P_BETA,
            "β",
            "Factor on n_z, in (0, 1]: smaller values tilt the normals away from the view axis, deepening the relief",
            0.5,
            (1e-3, 1.0),
        )
    }

    fn render(a: &Args) -> OfxResult<()> {
        render(a)
    }
}
