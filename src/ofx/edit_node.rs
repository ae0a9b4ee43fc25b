//! What the normal-editing nodes (Emboss, Bump, Smooth) share: an RGBA Source of
//! camera-space normals and further optional clips of the same size, a few parameters, no
//! tiles (the whole Source frame is edited and the render window copied out), RGBA float
//! output. A node states its clips, parameters and render as an [`EditNode`]; the OFX
//! actions follow from that.

use super::bindings::*;
use super::dispatch::{Args, Plugin, Reply};
use super::passes::{self, define_input_clips, describe_effect};
use super::suites::{Effect, OfxResult, PropSet};

/// The Source clip: for the editing nodes, the normals to edit.
pub use super::passes::SOURCE;

/// A normal-editing node.
pub trait EditNode: 'static {
    /// The node's name and description in the host.
    const LABEL: &'static str;
    const DESCRIPTION: &'static str;
    /// The input clips `(name, optional, accepts Alpha)`, [`SOURCE`] first.
    const CLIPS: &'static [(&'static str, bool, bool)];

    /// Defines the node's parameters.
    fn define_params(effect: Effect) -> OfxResult<()>;

    /// Renders the render window of `a`.
    fn render(a: &Args) -> OfxResult<()>;
}

impl<N: EditNode> Plugin for N {
    type Instance = ();

    fn describe(effect: Effect) -> OfxResult<()> {
        describe_effect(effect, N::LABEL, N::DESCRIPTION)
    }

    fn describe_in_context(effect: Effect, _in_args: PropSet) -> OfxResult<()> {
        define_clips(effect, N::CLIPS)?;
        N::define_params(effect)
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
        whole_frame_rois(a, N::CLIPS)
    }

    fn render(_i: &(), a: &Args) -> OfxResult<()> {
        <N as EditNode>::render(a)
    }
}

/// Defines the output clip and the input clips `(name, optional, accepts Alpha)`.
fn define_clips(effect: Effect, clips: &[(&str, bool, bool)]) -> OfxResult<()> {
    let out = effect.define_clip(kOfxImageEffectOutputClipName)?;
    out.set_strings(kOfxImageEffectPropSupportedComponents, &[kOfxImageComponentRGBA])?;
    out.set_int(kOfxImageEffectPropSupportsTilesClip, 0, 0)?;
    define_input_clips(effect, clips)
}

/// Defines a double parameter, as the other nodes do, with its whole range shown.
pub fn define_double(
    effect: Effect,
    name: &str,
    label: &str,
    hint: &str,
    default: f64,
    range: (f64, f64),
) -> OfxResult<()> {
    passes::define_double(effect.params()?, name, label, hint, default, range)?.set_double(
        kOfxParamPropDisplayMax,
        0,
        range.1,
    )?;
    Ok(())
}

/// The region of definition of Source, as the output's.
fn source_rod(a: &Args) -> OfxResult<Reply> {
    let time = a.input()?.get_double(kOfxPropTime, 0)?;
    let rod = a.effect.clip(SOURCE)?.region_of_definition(time)?;
    a.output()?.set_doubles(kOfxImageEffectPropRegionOfDefinition, &[rod.x1, rod.y1, rod.x2, rod.y2])?;
    Ok(Reply::Ok)
}

/// Every clip's region of interest is the whole Source frame. A host that cannot tell
/// Source's region of definition (nothing connected yet) gets its default answer.
fn whole_frame_rois(a: &Args, clips: &[(&str, bool, bool)]) -> OfxResult<Reply> {
    let time = a.input()?.get_double(kOfxPropTime, 0)?;
    let Ok(rod) = a.effect.clip(SOURCE)?.region_of_definition(time) else { return Ok(Reply::Default) };
    let out = a.output()?;
    for (name, _, _) in clips {
        out.set_doubles(&format!("{kOfxImageClipPropRoIPrefix}{name}"), &[rod.x1, rod.y1, rod.x2, rod.y2])?;
    }
    Ok(Reply::Ok)
}

/// Output and Source are RGBA.
fn rgba_preferences(a: &Args) -> OfxResult<Reply> {
    let out = a.output()?;
    for name in [kOfxImageEffectOutputClipName, SOURCE] {
        out.set_string(&format!("{kOfxImageClipPropComponentsPrefix}{name}"), 0, kOfxImageComponentRGBA)?;
    }
    Ok(Reply::Ok)
}
