//! Image descriptors: host memory described by pointer, size, signed row stride, channels
//! and sample format, validated once and turned into the library's strided views.
//!
//! `data` points at the first sample of row 0, the *top* row of the image. The row stride
//! is in bytes and signed: a bottom-up image (OpenFX) has row 0 at the highest address and
//! a negative stride. Channels are interleaved `float`s within a pixel. Rows may be padded
//! (`|row_stride_bytes|` larger than a row); padding is never written.
//!
//! Validation ([`geometry`], pure arithmetic on the address, unit-tested without memory)
//! rejects, with a message naming the buffer: NULL data with other fields set, an unknown
//! format, and what [`crate::host_memory::geometry`] refuses for every host (zero
//! width/height/channels, misaligned data, a stride that is not a multiple of 4 or, for
//! more than one row, smaller than a row, and byte extents that overflow or wrap the
//! address space). The view then covers the slice from the lowest row in memory to the end
//! of the highest one.
//!
//! A descriptor whose fields are all zero (data NULL) means "absent" where a buffer is
//! optional.

use super::error::{AbiError, AbiResult};
use crate::core::image::{ImageView, ImageViewMut};
use crate::host_memory;
pub use crate::host_memory::{Geometry, Region};

/// Sample format of an image descriptor (one of the `SHAPECOMP_FORMAT_*` values).
pub type ShapecompFormat = u32;

/// 32-bit IEEE float samples (`float`), the only format of this ABI version.
pub const SHAPECOMP_FORMAT_F32: ShapecompFormat = 0;

/// A read-only image in caller memory.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct ShapecompImage {
    /// First sample of row 0 (the top row). NULL (with every other field zero) = absent.
    pub data: *const f32,
    /// Pixels per row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Bytes from the start of row y to the start of row y + 1; negative for bottom-up
    /// images (then `data` is the highest row in memory). A multiple of 4.
    pub row_stride_bytes: i64,
    /// Interleaved samples per pixel, 1 to 1024 (a descriptor may point into an interleaved
    /// multilayer frame; more is refused as damaged).
    pub channels: u32,
    /// `SHAPECOMP_FORMAT_F32`; other values are rejected with
    /// `SHAPECOMP_STATUS_UNKNOWN_ENUM`.
    pub format: ShapecompFormat,
}

/// A writable image in caller memory; same fields and rules as `ShapecompImage`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct ShapecompMutImage {
    /// First sample of row 0 (the top row).
    pub data: *mut f32,
    /// Pixels per row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Bytes from row y to row y + 1; negative for bottom-up images. A multiple of 4.
    pub row_stride_bytes: i64,
    /// Interleaved samples per pixel.
    pub channels: u32,
    /// `SHAPECOMP_FORMAT_F32`.
    pub format: ShapecompFormat,
}

impl ShapecompImage {
    /// The "absent" descriptor: every field zero.
    pub const ABSENT: ShapecompImage = ShapecompImage {
        data: std::ptr::null(),
        width: 0,
        height: 0,
        row_stride_bytes: 0,
        channels: 0,
        format: SHAPECOMP_FORMAT_F32,
    };
}

/// Most channels a pixel an image descriptor may claim. A host may point several
/// descriptors into one interleaved multilayer frame (a descriptor's channels are then the
/// frame's, of which the pass reads its first 1–4), and production frames hold up to a few
/// hundred channels; a claim beyond this is a damaged descriptor, refused before any work
/// that would scale with it.
pub const SHAPECOMP_MAX_CHANNELS: usize = 1024;

/// Validates descriptor fields (with `data` as an address) for the buffer called `name`
/// ([`crate::host_memory::geometry`], plus the C ABI's own rules: the all-zero "absent"
/// descriptor, `Ok(None)`, and the sample format).
pub fn geometry(
    name: &str,
    data: usize,
    width: u32,
    height: u32,
    row_stride_bytes: i64,
    channels: u32,
    format: u32,
) -> AbiResult<Option<Geometry>> {
    if data == 0 {
        if (width, height, row_stride_bytes, channels, format) == (0, 0, 0, 0, 0) {
            return Ok(None);
        }
        return Err(AbiError::invalid_buffer(
            name,
            format!(
                "data is NULL but the descriptor is not all zero ({width}x{height}, {channels} channel(s)); an absent buffer has every field zero"
            ),
        ));
    }
    if format != SHAPECOMP_FORMAT_F32 {
        return Err(AbiError::UnknownEnum {
            name: format!("{name}.format"),
            value: format,
            expected: "SHAPECOMP_FORMAT_F32 = 0",
        });
    }
    host_memory::geometry(data, width, height, row_stride_bytes, channels)
        .map(Some)
        .map_err(|reason| AbiError::invalid_buffer(name, reason))
}

impl ShapecompImage {
    /// Validates the descriptor and views the memory; `Ok(None)` if absent.
    ///
    /// # Safety
    /// If the descriptor validates, the bytes of its extent (lowest row to the end of the
    /// highest, padding included) must be readable and not written for `'a`.
    pub unsafe fn view<'a>(&self, name: &str) -> AbiResult<Option<(ImageView<'a>, Region)>> {
        let d = self;
        let Some(g) = geometry(name, d.data as usize, d.width, d.height, d.row_stride_bytes, d.channels, d.format)?
        else {
            return Ok(None);
        };
        // SAFETY: `g` is the geometry of `d.data`; readability is the caller's contract.
        let view = unsafe { host_memory::view(name, d.data, &g) }?;
        Ok(Some((view, g.region())))
    }
}

impl ShapecompMutImage {
    /// Validates the descriptor and, if its memory overlaps none of `inputs` (regions of
    /// the input images, by name), views it mutably. An all-zero descriptor is a missing
    /// buffer here (outputs are never optional).
    ///
    /// # Safety
    /// If the descriptor validates, the bytes of its extent must be readable and writable,
    /// and not accessed by anything else than this view, for `'a` — the overlap check makes
    /// sure that holds for the given inputs.
    pub unsafe fn view_mut<'a>(&self, name: &str, inputs: &[(&'static str, Region)]) -> AbiResult<ImageViewMut<'a>> {
        let d = self;
        let g = geometry(name, d.data as usize, d.width, d.height, d.row_stride_bytes, d.channels, d.format)?
            .ok_or_else(|| crate::Error::missing(name, "the output image"))?;
        if let Some((input, _)) = inputs.iter().find(|(_, r)| r.overlaps(&g.region())) {
            return Err(AbiError::Aliased { output: name.to_string(), input });
        }
        // SAFETY: `g` is the geometry of `d.data`; exclusivity per the contract, and no
        // input view shares these bytes (checked above).
        Ok(unsafe { host_memory::view_mut(name, d.data, &g) }?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_header_states_the_channel_limit_every_host_gets() {
        assert_eq!(SHAPECOMP_MAX_CHANNELS, host_memory::MAX_CHANNELS);
    }

    fn geo(stride: i64, w: u32, h: u32, c: u32) -> AbiResult<Option<Geometry>> {
        geometry("normal", 0x1000_0000, w, h, stride, c, SHAPECOMP_FORMAT_F32)
    }

    #[test]
    fn positive_and_negative_strides_cover_the_same_bytes() {
        let up = geo(40, 2, 3, 4).unwrap().unwrap();
        assert_eq!((up.lowest, up.samples, up.layout.first_row, up.layout.row_stride), (0x1000_0000, 28, 0, 10));
        // Bottom-up: data is row 0 at the top of memory, two rows of 40 bytes below it.
        let down = geo(-40, 2, 3, 4).unwrap().unwrap();
        assert_eq!(
            (down.lowest, down.samples, down.layout.first_row, down.layout.row_stride),
            (0x1000_0000 - 80, 28, 20, -10)
        );
        assert_eq!(down.region(), Region { start: 0x1000_0000 - 80, end: 0x1000_0000 + 32 });
    }

    #[test]
    fn rejects_bad_geometry_naming_the_buffer() {
        let msg = |r: AbiResult<Option<Geometry>>| r.unwrap_err().to_string();
        assert!(msg(geo(28, 2, 3, 4)).contains("smaller than a row"));
        assert!(msg(geo(-28, 2, 3, 4)).contains("smaller than a row"));
        assert!(msg(geo(34, 2, 3, 4)).contains("multiple of 4"));
        assert!(msg(geo(32, 0, 3, 4)).contains("empty size"));
        assert!(msg(geo(32, 2, 3, 0)).contains("zero channels"));
        assert!(msg(geo(i64::MAX - 3, 2, 3, 4)).contains("overflows"));
        assert!(msg(geo(i64::MIN, 2, 3, 4)).contains("overflows"));
        assert!(msg(geo(32, u32::MAX, u32::MAX, u32::MAX)).contains("overflows"));
        assert!(msg(geometry("normal", 0x1002, 1, 1, 4, 1, 0)).contains("not aligned"));
        assert!(msg(geometry("normal", 0, 1, 1, 4, 1, 0)).contains("NULL"));
        assert!(msg(geometry("normal", 0x10, 1, 2, -16, 1, 0)).contains("overflows"));
        assert!(msg(geometry("normal", 0x10, 1, 2, -32, 1, 0)).contains("overflows"));
        assert!(msg(geo(28, 2, 3, 4)).starts_with("buffer 'normal'"));
        assert!(geo(32, 2, 3, 4).unwrap().is_some());
        let e = geometry("normal", 0x1000, 1, 1, 4, 1, 7).unwrap_err();
        assert!(matches!(e, AbiError::UnknownEnum { value: 7, .. }), "{e}");
        assert_eq!(geometry("alpha", 0, 0, 0, 0, 0, 0).unwrap(), None);
        // A single row does not need a stride as long as its row.
        assert!(geo(0, 2, 1, 4).unwrap().is_some());
        // An interleaved frame of 1,024 channels passes; a claim beyond is refused.
        let stride = |c: u32| i64::from(c) * 4;
        assert!(geometry("id", 0x1000, 4, 1, stride(1024), 1024, 0).unwrap().is_some());
        let m = msg(geometry("id", 0x1000, 4, 1, stride(1025), 1025, 0));
        assert!(m.starts_with("buffer 'id'") && m.contains("1025 channels"), "{m}");
        assert!(msg(geometry("id", 0x1000, 4, 1, stride(1 << 30), 1 << 30, 0)).contains("damaged"));
    }
}
