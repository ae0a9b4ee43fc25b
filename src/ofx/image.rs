//! Host images as the library's strided views.
//!
//! An OFX image (ofxImageEffect.h) is described by `kOfxImagePropData` — the address of
//! pixel `(x1, y1)`, the *bottom-left* of `kOfxImagePropBounds` — and
//! `kOfxImagePropRowBytes`, the signed byte offset from row `y` to row `y + 1` (negative
//! when rows go down in memory). The library's views are top-down: row 0 is the top row
//! `y2 − 1`, at `data + (h − 1)·rowBytes`, and the view's stride is `−rowBytes`. The
//! image then goes through the validation every host's images go through
//! ([`crate::host_memory`]: alignment, overflow, extent).

use super::bindings::*;
use super::suites::{Effect, Image, OfxError, OfxResult, PropSet};
use crate::core::image::{Image as Pixels, ImageView, ImageViewMut};
use crate::host_memory;

/// Where an image lies in pixel coordinates and how its memory is laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HostLayout {
    pub bounds: OfxRectI,
    pub row_bytes: i64,
    pub channels: u32,
    pub data: *mut f32,
}

impl HostLayout {
    pub fn width(&self) -> usize {
        (self.bounds.x2 - self.bounds.x1).max(0) as usize
    }
    pub fn height(&self) -> usize {
        (self.bounds.y2 - self.bounds.y1).max(0) as usize
    }

    /// The address of the top row (row 0 of a top-down view) and the top-down stride.
    fn top_down(&self) -> (*mut f32, i64) {
        let h = self.height() as i64;
        ((self.data as *mut u8).wrapping_offset(((h - 1) * self.row_bytes) as isize) as *mut f32, -self.row_bytes)
    }
}

/// Channels of a component string we accept.
pub fn channels_of(components: &str) -> Option<u32> {
    match components {
        kOfxImageComponentRGBA => Some(4),
        "OfxImageComponentRGB" => Some(3),
        kOfxImageComponentAlpha => Some(1),
        _ => None,
    }
}

/// Reads an image's layout; only float images are accepted.
pub fn layout(img: &Image) -> OfxResult<HostLayout> {
    let p = img.props;
    let depth = p.get_string(kOfxImageEffectPropPixelDepth, 0)?;
    if depth != kOfxBitDepthFloat {
        return Err(OfxError::status(
            kOfxStatErrUnsupported,
            format!("clip {}: {depth} images are not supported, only float (32-bit)", img.clip),
        ));
    }
    let comps = p.get_string(kOfxImageEffectPropComponents, 0)?;
    let channels = channels_of(&comps)
        .ok_or_else(|| OfxError::failed(format!("clip {}: components {comps} are not supported", img.clip)))?;
    let [x1, y1, x2, y2] = p.get_ints::<4>(kOfxImagePropBounds)?;
    let row_bytes = p.get_int(kOfxImagePropRowBytes, 0)? as i64;
    let data = p.get_pointer(kOfxImagePropData, 0)? as *mut f32;
    if data.is_null() || x2 <= x1 || y2 <= y1 {
        return Err(OfxError::failed(format!("clip {}: empty image (bounds {x1},{y1}-{x2},{y2})", img.clip)));
    }
    Ok(HostLayout { bounds: OfxRectI { x1, y1, x2, y2 }, row_bytes, channels, data })
}

/// The geometry of a fetched image, checked as every host's images are
/// ([`host_memory::geometry`]), the error naming the clip.
fn geometry(clip: &str, l: &HostLayout, top: usize, stride: i64) -> OfxResult<host_memory::Geometry> {
    host_memory::geometry(top, l.width() as u32, l.height() as u32, stride, l.channels)
        .map_err(|reason| OfxError::failed(format!("clip {clip}: {reason}")))
}

/// A read-only top-down view of a fetched image.
pub fn view<'a>(img: &'a Image, l: &HostLayout) -> OfxResult<ImageView<'a>> {
    let (top, stride) = l.top_down();
    let g = geometry(&img.clip, l, top as usize, stride)?;
    // SAFETY: `g` is the geometry of `top`; the host guarantees the image memory (bounds ×
    // rowBytes from data) is readable until the image is released, which `'a` (a borrow of
    // `img`) outlives.
    unsafe { host_memory::view(&img.clip, top, &g) }.map_err(|e| OfxError::failed(e.to_string()))
}

/// A writable top-down view of the output image.
pub fn view_mut<'a>(img: &'a mut Image, l: &HostLayout) -> OfxResult<ImageViewMut<'a>> {
    let (top, stride) = l.top_down();
    let g = geometry(&img.clip, l, top as usize, stride)?;
    // SAFETY: `g` is the geometry of `top`; the output image is writable and ours alone until
    // released (the host never hands the same output image to two renders); `'a` borrows
    // `img` mutably.
    unsafe { host_memory::view_mut(&img.clip, top, &g) }.map_err(|e| OfxError::failed(e.to_string()))
}

/// The host's output image at `time` and its layout, which must be RGBA.
fn output_image(effect: Effect, time: f64) -> OfxResult<(Image, HostLayout)> {
    let out_clip = effect.clip(kOfxImageEffectOutputClipName)?;
    let out = out_clip.image(time)?.ok_or_else(|| OfxError::failed("the host gave no output image"))?;
    let ol = layout(&out)?;
    if ol.channels != 4 {
        return Err(OfxError::failed(format!("the output image has {} channels, RGBA is needed", ol.channels)));
    }
    Ok((out, ol))
}

/// Runs `fill` on the (RGBA) output image itself when the render window and the output
/// image are both exactly `frame`, so that a full-frame render writes its pixels once
/// instead of into a buffer copied out afterwards. Returns `false`, having written nothing,
/// when they are not; the caller then renders into a buffer for [`write_output`].
pub fn fill_output_frame(
    effect: Effect,
    time: f64,
    in_args: PropSet,
    frame: OfxRectI,
    fill: impl FnOnce(&mut ImageViewMut) -> OfxResult<()>,
) -> OfxResult<bool> {
    let [x1, y1, x2, y2] = in_args.get_ints::<4>(kOfxImageEffectPropRenderWindow)?;
    if (OfxRectI { x1, y1, x2, y2 }) != frame {
        return Ok(false);
    }
    let (mut out, ol) = output_image(effect, time)?;
    if ol.bounds != frame {
        return Ok(false);
    }
    let mut ov = view_mut(&mut out, &ol)?;
    fill(&mut ov)?;
    Ok(true)
}

/// Writes the render window of `result` (covering `frame`) into the output image.
pub fn write_output(effect: Effect, time: f64, in_args: PropSet, frame: OfxRectI, result: &Pixels) -> OfxResult<()> {
    let [wx1, wy1, wx2, wy2] = in_args.get_ints::<4>(kOfxImageEffectPropRenderWindow)?;
    if result.channels != 4 {
        return Err(OfxError::failed(format!("the result has {} channels, RGBA is needed", result.channels)));
    }
    let (mut out, ol) = output_image(effect, time)?;
    let ob = ol.bounds;
    let fb = frame;
    let mut ov = view_mut(&mut out, &ol)?;
    // The window's columns and rows in the output, the part of them `result` covers, and
    // zeros elsewhere; rows in parallel.
    let (x1, x2) = (wx1.max(ob.x1), wx2.min(ob.x2));
    let (y1, y2) = (wy1.max(ob.y1), wy2.min(ob.y2));
    let cx1 = x1.max(fb.x1);
    let cx2 = x2.min(fb.x2).max(cx1);
    let at = |x: i32| (x - ob.x1) as usize * 4;
    ov.par_rows_mut(|row, orow| {
        let y = ob.y2 - 1 - row as i32;
        if !(y1..y2).contains(&y) || x1 >= x2 {
            return;
        }
        if !(fb.y1..fb.y2).contains(&y) || cx1 >= cx2 {
            orow[at(x1)..at(x2)].fill(0.0);
            return;
        }
        orow[at(x1)..at(cx1)].fill(0.0);
        let r0 = ((fb.y2 - 1 - y) as usize * result.width + (cx1 - fb.x1) as usize) * 4;
        orow[at(cx1)..at(cx2)].copy_from_slice(&result.data[r0..r0 + (cx2 - cx1) as usize * 4]);
        orow[at(cx2)..at(x2)].fill(0.0);
    });
    Ok(())
}
