//! Images in memory the library does not own — a C caller's buffers, an OpenFX host's
//! images — described by an address, a size, a signed row stride in bytes and interleaved
//! `f32` channels: validated once ([`geometry`], pure arithmetic on the address) and then
//! viewed as the library's strided views ([`view`], [`view_mut`]). The C ABI
//! (`abi::image`) and the OpenFX plug-in (`ofx::image`) both go through here, each wording
//! the errors for its own callers.
//!
//! Validation rejects misaligned data, zero width, height or channels, a stride that is not
//! a multiple of 4 or (for more than one row) smaller than a row, more than
//! [`MAX_CHANNELS`] channels, and byte extents that overflow or wrap the address space. A
//! view covers the slice from the lowest row in memory to the end of the highest one.

use crate::core::image::{ImageView, ImageViewMut, Layout};
use std::mem::{align_of, size_of};

/// Bytes `[start, end)` of caller memory an image covers, to detect aliasing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Region {
    pub start: usize,
    pub end: usize,
}

impl Region {
    pub fn overlaps(&self, other: &Region) -> bool {
        self.start < other.end && other.start < self.end
    }
}

/// A validated descriptor: where the slice starts, how long it is, and the view layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Geometry {
    /// Address of the lowest sample in memory.
    pub lowest: usize,
    /// Samples from `lowest` to the end of the highest row.
    pub samples: usize,
    pub layout: Layout,
}

impl Geometry {
    pub fn region(&self) -> Region {
        Region { start: self.lowest, end: self.lowest + self.samples * size_of::<f32>() }
    }
}

/// Most channels a pixel an image in host memory may claim. A host may point several
/// images into one interleaved multilayer frame (an image's channels are then the frame's,
/// of which a pass reads its first 1–4), and production frames hold up to a few hundred
/// channels; a claim beyond this is a damaged descriptor, refused before any work that
/// would scale with it.
pub const MAX_CHANNELS: usize = 1024;

/// Validates an image at address `data` (not 0) of `width` × `height` pixels of `channels`
/// `f32` samples, rows `row_stride_bytes` apart; the error is the reason, for the caller to
/// put beside the buffer's name.
pub fn geometry(
    data: usize,
    width: u32,
    height: u32,
    row_stride_bytes: i64,
    channels: u32,
) -> Result<Geometry, String> {
    if data == 0 {
        return Err("data is NULL".into());
    }
    if width == 0 || height == 0 {
        return Err(format!("empty size {width}x{height}"));
    }
    if channels == 0 {
        return Err("zero channels".into());
    }
    const SAMPLE: usize = size_of::<f32>();
    if data % align_of::<f32>() != 0 {
        return Err(format!("data pointer {data:#x} is not aligned to {} bytes", align_of::<f32>()));
    }
    if row_stride_bytes % SAMPLE as i64 != 0 {
        return Err(format!("row stride of {row_stride_bytes} bytes is not a multiple of {SAMPLE} (sizeof(float))"));
    }
    let (w, h, c) = (width as usize, height as usize, channels as usize);
    let overflow = |what: &str| format!("{what} of a {width}x{height}x{channels} image overflows the address space");
    let row_bytes = w.checked_mul(c).and_then(|n| n.checked_mul(SAMPLE)).ok_or_else(|| overflow("row size"))?;
    let stride = isize::try_from(row_stride_bytes).map_err(|_| overflow("row stride"))?;
    let abs_stride = stride.unsigned_abs();
    if h > 1 && abs_stride < row_bytes {
        return Err(format!(
            "row stride of {row_stride_bytes} bytes is smaller than a row ({width} pixels x {channels} channels x {SAMPLE} bytes = {row_bytes} bytes)"
        ));
    }
    let back = (h - 1).checked_mul(abs_stride).ok_or_else(|| overflow("byte extent"))?;
    let span =
        back.checked_add(row_bytes).filter(|&s| s <= isize::MAX as usize).ok_or_else(|| overflow("byte extent"))?;
    let lowest = if stride < 0 {
        data.checked_sub(back).filter(|&l| l != 0).ok_or_else(|| overflow("byte extent below data"))?
    } else {
        data
    };
    lowest.checked_add(span).ok_or_else(|| overflow("byte extent"))?;
    if c > MAX_CHANNELS {
        return Err(format!(
            "{channels} channels a pixel is more than the {MAX_CHANNELS} an interleaved frame can plausibly hold \
             (the passes read at most 4 of them): the descriptor is damaged"
        ));
    }
    let layout = Layout {
        width: w,
        height: h,
        channels: c,
        row_stride: stride / SAMPLE as isize,
        first_row: if stride < 0 { back / SAMPLE } else { 0 },
    };
    Ok(Geometry { lowest, samples: span / SAMPLE, layout })
}

/// A read-only view of the image `g` validated at `data`, named `name` in errors.
///
/// # Safety
/// `g` must be [`geometry`]'s for this `data`, and the bytes of its extent (lowest row to
/// the end of the highest, padding included) must be readable and not written for `'a`.
pub unsafe fn view<'a>(name: &str, data: *const f32, g: &Geometry) -> crate::Result<ImageView<'a>> {
    // SAFETY: `g.lowest` is non-NULL, aligned, and `g.samples` floats fit in the address
    // space (checked by `geometry`); readability is the caller's contract. The pointer is
    // derived from `data` so it keeps its provenance.
    let slice = unsafe {
        let lowest = data.wrapping_byte_sub(data as usize - g.lowest);
        std::slice::from_raw_parts(lowest, g.samples)
    };
    ImageView::new(name, slice, g.layout)
}

/// A writable view of the image `g` validated at `data`, named `name` in errors.
///
/// # Safety
/// `g` must be [`geometry`]'s for this `data`, and the bytes of its extent must be readable
/// and writable, and not accessed by anything else than this view, for `'a`.
pub unsafe fn view_mut<'a>(name: &str, data: *mut f32, g: &Geometry) -> crate::Result<ImageViewMut<'a>> {
    // SAFETY: as in `view`; exclusivity is the caller's contract.
    let slice = unsafe {
        let lowest = data.wrapping_byte_sub(data as usize - g.lowest);
        std::slice::from_raw_parts_mut(lowest, g.samples)
    };
    let l = g.layout;
    ImageViewMut::new(name, slice, l.width, l.height, l.channels, l.row_stride)
}
