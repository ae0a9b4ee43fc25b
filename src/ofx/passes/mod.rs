//! What Reconstruct and Recomposite share: the pass clips, their fetching and checks, the
//! frame built from them, the parameters that change reconstruction, the per-instance
//! cache of environments and reconstruction with progress and abort.
//!
//! Reconstruction runs one id at a time (each id's environments depend on its own pixels
//! only, so the result is the same as one call over every id): the progress bar advances
//! after each object, and when the host asks to stop (the progress suite answers
//! `kOfxStatReplyNo`, or the image effect suite's `abort`) the render stops before the next
//! object and nothing is cached.
//!
//! The camera: with World normals the camera file when it is set, or else the camera
//! parameters ([`CameraParams`]: the pose, a field of view or a focal length and aperture,
//! an orthographic scale), built and checked by [`Camera::new`] as a camera file is.
//! The rotate angles are degrees about the world X, Y, Z axes applied in the rotation
//! order, the first letter first, as Nuke's rot order: ZXY (the default) gives
//! camera-to-world = Ry·Rx·Rz.

use super::bindings::*;
use super::image::{layout, view, HostLayout};
use super::suites::{self, Effect, OfxError, OfxResult};
use crate::core::camera::Camera;
use crate::core::frame::{FrameInputs, ShadingInput};
use crate::core::image::{Image, ImageView};
use crate::core::reconstruct::{edited_ids, IdSelection};
use rayon::prelude::*;
use std::collections::BTreeSet;

mod cache;
mod camera;
mod params;
#[cfg(test)]
mod tests;

pub use cache::*;
pub use camera::*;
pub use params::*;

/// Clip names shared by Reconstruct and Recomposite.
pub const SOURCE: &str = kOfxImageEffectSimpleSourceClipName;
pub const DIFFUSE: &str = "Diffuse";
pub const NORMAL: &str = "Normal";
pub const REFLECTION: &str = "Reflection";
pub const ID: &str = "ID";
pub const AO: &str = "AO";
pub const REFL_OCC: &str = "ReflOcc";
pub const ALBEDO: &str = "Albedo";
pub const SPEC_COLOR: &str = "SpecColor";
pub const DEPTH: &str = "Depth";

/// The pass clips: (name, optional, accepts single-channel Alpha images).
pub const PASS_CLIPS: [(&str, bool, bool); 10] = [
    (SOURCE, false, false),
    (DIFFUSE, false, false),
    (NORMAL, false, false),
    (REFLECTION, true, false),
    (ID, true, true),
    (AO, true, true),
    (REFL_OCC, true, true),
    (ALBEDO, true, false),
    (SPEC_COLOR, true, false),
    (DEPTH, true, true),
];

// ---- clips and frame -------------------------------------------------------------------

/// Images fetched for one render, with their layouts.
pub struct Fetched {
    pub images: Vec<(&'static str, suites::Image, HostLayout)>,
    /// The pixel bounds of Source (every pass covers them).
    pub frame: OfxRectI,
}

impl Fetched {
    pub fn get(&self, name: &str) -> Option<(&suites::Image, &HostLayout)> {
        self.images.iter().find(|(n, _, _)| *n == name).map(|(_, i, l)| (i, l))
    }
    pub fn view(&self, name: &str) -> OfxResult<Option<ImageView<'_>>> {
        self.get(name).map(|(i, l)| view(i, l)).transpose()
    }
    pub fn required(&self, name: &str) -> OfxResult<ImageView<'_>> {
        self.view(name)?.ok_or_else(|| OfxError::failed(format!("clip {name} has no image")))
    }
}

/// Fetches `clips` (name, optional); every one must cover the pixels of the first. An
/// optional clip that is connected but gives no image counts as absent.
pub fn fetch(effect: Effect, time: f64, clips: &[(&'static str, bool)]) -> OfxResult<Fetched> {
    let mut images = Vec::new();
    let mut frame: Option<OfxRectI> = None;
    for &(name, optional) in clips {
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
                    "clip {name} covers pixels ({},{})-({},{}) but {} covers ({},{})-({},{}): the clips must have the same size",
                    l.bounds.x1, l.bounds.y1, l.bounds.x2, l.bounds.y2, clips[0].0, f.x1, f.y1, f.x2, f.y2
                )))
            }
            _ => {}
        }
        images.push((name, img, l));
    }
    Ok(Fetched { images, frame: frame.unwrap_or_default() })
}

/// The pass clips as (name, optional), for [`fetch`].
pub fn pass_clip_list() -> Vec<(&'static str, bool)> {
    PASS_CLIPS.iter().map(|&(n, o, _)| (n, o)).collect()
}

/// The coverage α copied out of Source's fourth channel, when it has one (for the cache
/// key's hash).
fn source_alpha(src: &ImageView) -> Option<Image> {
    if src.channels() < 4 {
        return None;
    }
    let (w, h) = (src.width(), src.height());
    let mut a = Image::filled(w, h, 1, 0.0);
    let c = src.channels();
    a.data.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, out)| {
        out.iter_mut().zip(src.row(y).chunks_exact(c)).for_each(|(o, px)| *o = px[3]);
    });
    Some(a)
}

/// The frame of the fetched passes, validated. The coverage α is Source's fourth channel,
/// read in place, when it has one.
pub fn frame<'a>(fetched: &'a Fetched, params: &ReconstructParams) -> OfxResult<FrameInputs<'a>> {
    let diffuse = ShadingInput::Total { shading: fetched.required(DIFFUSE)?, color: fetched.view(ALBEDO)? };
    let mut frame = FrameInputs::new(fetched.required(SOURCE)?, diffuse, fetched.required(NORMAL)?);
    frame.reflection = fetched
        .view(REFLECTION)?
        .map(|r| -> OfxResult<_> { Ok(ShadingInput::Total { shading: r, color: fetched.view(SPEC_COLOR)? }) })
        .transpose()?;
    frame.normal_space = params.normal_space;
    frame.id = fetched.view(ID)?;
    frame.ao = fetched.view(AO)?;
    frame.reflection_occlusion = fetched.view(REFL_OCC)?;
    frame.depth = fetched.view(DEPTH)?;
    if frame.beauty.channels() >= 4 {
        (frame.alpha, frame.alpha_channel) = (Some(frame.beauty), 3);
    }
    frame.camera = match (&params.camera_json, &params.camera_params) {
        (Some(json), _) => Some(Camera::from_json(json)?),
        (None, Some(c)) => Some(c.camera(frame.width(), frame.height())?),
        (None, None) => None,
    };
    frame.validate()?;
    check_unfiltered_ids(&frame)?;
    Ok(frame)
}

/// Refuses an ID clip that the host has filtered. A host that box-filters the ID pass (a
/// render scale below 1, a proxy, a transform upstream) writes the average of two objects'
/// ids on the pixels between them: new ids, each reconstructed as an object of its own (on
/// the sample at render scale 0.5, 13 objects instead of 4). Such a clip is told by its ids:
/// mostly integers, as renderers write them, with some that are not. Ids that are not
/// integers by design (hashes, a Cryptomatte's rank-0 ids) are nearly all non-integer, and
/// are read as they are. Id 0 (the background of an Object Index pass, and what a
/// Cryptomatte writes where nothing covers a pixel) is not counted, so that a wide
/// background does not make hash ids look like integers.
pub fn check_unfiltered_ids(frame: &FrameInputs) -> OfxResult<()> {
    if frame.id.is_none() {
        return Ok(());
    }
    /// A row's pixels with an id, of them those not integers, and the first of those
    /// (column, id).
    type RowIds = (usize, usize, Option<(usize, f32)>);
    let rows: Vec<RowIds> = (0..frame.height())
        .into_par_iter()
        .map(|y| {
            let ids = frame.id_row(y);
            let (mut with_id, mut fractional, mut first) = (0, 0, None);
            for x in 0..frame.width() {
                let Some(id) = ids.at(x) else { continue };
                if id == 0.0 {
                    continue;
                }
                with_id += 1;
                if id.fract() != 0.0 {
                    fractional += 1;
                    first = first.or(Some((x, id)));
                }
            }
            (with_id, fractional, first)
        })
        .collect();
    let with_id: usize = rows.iter().map(|r| r.0).sum();
    let fractional: usize = rows.iter().map(|r| r.1).sum();
    if fractional == 0 || 2 * fractional > with_id {
        return Ok(());
    }
    let (y, (x, id)) = rows.iter().enumerate().find_map(|(y, r)| r.2.map(|f| (y, f))).unwrap_or((0, (0, 0.0)));
    Err(OfxError::failed(format!(
        "the {ID} clip holds {fractional} non-integer ids among {with_id} pixels of integer ones (the first, {id}, \
         at column {x}, row {y} from the top): the host has filtered it, which makes new ids between neighbouring \
         objects. Read the {ID} clip unfiltered: nearest (impulse) filtering, no proxy or render scale below 1 \
         on it, no transform upstream"
    )))
}

// ---- reconstruction --------------------------------------------------------------------

/// Ids present in the frame: those of pixels with a usable normal.
pub fn present_ids(frame: &FrameInputs) -> Vec<f32> {
    let decoder = frame.normal_decoder();
    let sets: Vec<BTreeSet<u32>> = (0..frame.height())
        .into_par_iter()
        .map(|y| {
            let ids = frame.id_row(y);
            (0..frame.width())
                .filter(|&x| decoder.decode(frame.normal.pixel(x, y)).is_ok())
                .filter_map(|x| ids.at(x))
                .map(f32::to_bits)
                .collect()
        })
        .collect();
    let all: BTreeSet<u32> = sets.into_iter().flatten().collect();
    let mut ids: Vec<f32> = all.into_iter().map(f32::from_bits).collect();
    ids.sort_by(f32::total_cmp);
    ids
}

/// The ids a selection names in this frame (`modified` is needed for the edited ids).
pub fn selected_ids(frame: &FrameInputs, modified: Option<&ImageView>, sel: &IdSelection) -> OfxResult<Vec<f32>> {
    let present = present_ids(frame);
    Ok(match sel {
        IdSelection::All => present,
        IdSelection::Edited => match modified {
            Some(m) => edited_ids(frame, m)?,
            None => present,
        },
        IdSelection::List(list) => {
            let want: BTreeSet<u32> =
                list.iter().filter_map(|&v| crate::core::frame::canonical_id(v)).map(f32::to_bits).collect();
            present.into_iter().filter(|id| want.contains(&id.to_bits())).collect()
        }
    })
}
