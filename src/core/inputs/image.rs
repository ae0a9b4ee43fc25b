//! Strided image views over `f32` samples, and an owned image.
//!
//! Pixel grids are row-major. Row 0 is the *top* row of the image (y grows downward in
//! pixel coordinates); pixel `(x, y)` has its centre at `(x + 0.5, y + 0.5)`. A view never
//! assumes tight packing: it carries a signed row stride counted in samples (`f32`s), so
//! bottom-up host images (OpenFX) are viewed with a negative stride. Channels are
//! interleaved inside a pixel (`channels` samples per pixel, contiguous).
//!
//! Views are validated once at construction: every row lies inside the slice and rows do
//! not overlap. After that, row and pixel access is plain slice indexing.

use crate::core::error::{Error, Result};
use rayon::prelude::*;

/// Geometry shared by read-only and mutable views.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    /// Samples between the start of row `y` and row `y + 1`; may be negative.
    pub row_stride: isize,
    /// Index in the slice of the first sample of row 0.
    pub first_row: usize,
}

impl Layout {
    /// Samples in one row of pixels (`width * channels`).
    pub fn row_len(&self) -> usize {
        self.width * self.channels
    }

    /// Layout of a tightly packed image (row 0 first, stride = row length).
    pub fn packed(width: usize, height: usize, channels: usize) -> Layout {
        Layout { width, height, channels, row_stride: (width * channels) as isize, first_row: 0 }
    }

    /// Checks the layout against a slice length; `buffer` names the image in errors.
    pub fn validate(&self, buffer: &str, len: usize) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            return Err(Error::invalid_buffer(buffer, format!("empty size {}x{}", self.width, self.height)));
        }
        if self.channels == 0 {
            return Err(Error::invalid_buffer(buffer, "zero channels"));
        }
        let row_len = self
            .width
            .checked_mul(self.channels)
            .filter(|&n| n <= isize::MAX as usize)
            .ok_or_else(|| Error::invalid_buffer(buffer, "row size overflows"))?;
        if self.height > 1 && self.row_stride.unsigned_abs() < row_len {
            return Err(Error::invalid_buffer(
                buffer,
                format!(
                    "row stride of {} samples is smaller than a row ({} pixels x {} channels = {} samples)",
                    self.row_stride, self.width, self.channels, row_len
                ),
            ));
        }
        let last_row_offset = (self.height as isize - 1)
            .checked_mul(self.row_stride)
            .ok_or_else(|| Error::invalid_buffer(buffer, "image extent overflows"))?;
        let last_row = (self.first_row as isize)
            .checked_add(last_row_offset)
            .ok_or_else(|| Error::invalid_buffer(buffer, "image extent overflows"))?;
        let lowest = (self.first_row as isize).min(last_row);
        let highest = (self.first_row as isize).max(last_row);
        if lowest < 0 || (highest as usize).checked_add(row_len).is_none_or(|end| end > len) {
            return Err(Error::invalid_buffer(
                buffer,
                format!(
                    "{}x{}x{} image with row stride {} does not fit in {} samples",
                    self.width, self.height, self.channels, self.row_stride, len
                ),
            ));
        }
        Ok(())
    }

    #[inline]
    fn row_start(&self, y: usize) -> usize {
        (self.first_row as isize + y as isize * self.row_stride) as usize
    }
}

/// A read-only, validated, strided view of an `f32` image.
#[derive(Debug, Clone, Copy)]
pub struct ImageView<'a> {
    data: &'a [f32],
    layout: Layout,
}

impl<'a> ImageView<'a> {
    /// A view of tightly packed data (`width * height * channels` samples, row 0 first).
    pub fn packed(buffer: &str, data: &'a [f32], width: usize, height: usize, channels: usize) -> Result<Self> {
        Self::new(buffer, data, Layout::packed(width, height, channels))
    }

    /// A view with an explicit layout, validated against `data`.
    pub fn new(buffer: &str, data: &'a [f32], layout: Layout) -> Result<Self> {
        layout.validate(buffer, data.len())?;
        Ok(ImageView { data, layout })
    }

    pub fn width(&self) -> usize {
        self.layout.width
    }
    pub fn height(&self) -> usize {
        self.layout.height
    }
    pub fn channels(&self) -> usize {
        self.layout.channels
    }

    /// Whether `other` views the same samples in the same layout (the same buffer passed
    /// twice, such as the beauty's alpha as the coverage).
    pub fn shares_samples_with(&self, other: &ImageView) -> bool {
        std::ptr::eq(self.data.as_ptr(), other.data.as_ptr()) && self.layout == other.layout
    }
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Row `y` (top = 0): `width * channels` samples.
    ///
    /// # Panics
    /// If `y >= height` (a programming error, never caused by input data).
    #[inline]
    pub fn row(&self, y: usize) -> &'a [f32] {
        assert!(y < self.layout.height, "row {y} out of range");
        let s = self.layout.row_start(y);
        &self.data[s..s + self.layout.row_len()]
    }

    /// The `channels` samples of pixel `(x, y)`.
    #[inline]
    pub fn pixel(&self, x: usize, y: usize) -> &'a [f32] {
        let c = self.layout.channels;
        &self.row(y)[x * c..x * c + c]
    }

    /// Copies the view into a tightly packed owned image.
    pub fn to_image(&self) -> Image {
        let mut data = Vec::with_capacity(self.layout.row_len() * self.layout.height);
        for y in 0..self.layout.height {
            data.extend_from_slice(self.row(y));
        }
        Image { data, width: self.layout.width, height: self.layout.height, channels: self.layout.channels }
    }
}

/// A mutable, validated, strided view of an `f32` image.
///
/// The slice must start at the lowest row in memory (row 0 for a positive stride, the last
/// row for a negative one), which is how host buffers are always described.
#[derive(Debug)]
pub struct ImageViewMut<'a> {
    data: &'a mut [f32],
    layout: Layout,
}

impl<'a> ImageViewMut<'a> {
    /// A mutable view; `row_stride` may be negative (then row 0 is the last row in memory).
    pub fn new(
        buffer: &str,
        data: &'a mut [f32],
        width: usize,
        height: usize,
        channels: usize,
        row_stride: isize,
    ) -> Result<Self> {
        let first_row = if row_stride < 0 { (height.saturating_sub(1)) * row_stride.unsigned_abs() } else { 0 };
        let layout = Layout { width, height, channels, row_stride, first_row };
        layout.validate(buffer, data.len())?;
        Ok(ImageViewMut { data, layout })
    }

    pub fn packed(buffer: &str, data: &'a mut [f32], width: usize, height: usize, channels: usize) -> Result<Self> {
        Self::new(buffer, data, width, height, channels, (width * channels) as isize)
    }

    pub fn width(&self) -> usize {
        self.layout.width
    }
    pub fn height(&self) -> usize {
        self.layout.height
    }
    pub fn channels(&self) -> usize {
        self.layout.channels
    }

    /// A read-only view of the same pixels, for as long as this one is not written.
    pub fn as_view(&self) -> ImageView<'_> {
        ImageView { data: self.data, layout: self.layout }
    }

    /// Row `y` (top = 0), mutable.
    #[inline]
    pub fn row_mut(&mut self, y: usize) -> &mut [f32] {
        assert!(y < self.layout.height, "row {y} out of range");
        let s = self.layout.row_start(y);
        let n = self.layout.row_len();
        &mut self.data[s..s + n]
    }

    /// Calls `f(y, row)` for every row, in parallel. Rows are disjoint, so the result does
    /// not depend on scheduling.
    pub fn par_rows_mut<F>(&mut self, f: F)
    where
        F: Fn(usize, &mut [f32]) + Sync + Send,
    {
        let l = self.layout;
        let n = l.row_len();
        if l.height == 1 {
            f(0, &mut self.data[l.first_row..l.first_row + n]);
            return;
        }
        let stride = l.row_stride.unsigned_abs();
        let negative = l.row_stride < 0;
        self.data.par_chunks_mut(stride).take(l.height).enumerate().for_each(|(i, chunk)| {
            let y = if negative { l.height - 1 - i } else { i };
            f(y, &mut chunk[..n]);
        });
    }

    /// [`Self::par_rows_mut`] with scratch state: `init` makes a `T` for each batch of rows
    /// a thread takes (not for every row), and `f(scratch, y, row)` may reuse it. The
    /// result must not depend on what an earlier row left in the scratch.
    pub fn par_rows_mut_with<T, I, F>(&mut self, init: I, f: F)
    where
        I: Fn() -> T + Sync + Send,
        F: Fn(&mut T, usize, &mut [f32]) + Sync + Send,
    {
        let l = self.layout;
        let n = l.row_len();
        if l.height == 1 {
            f(&mut init(), 0, &mut self.data[l.first_row..l.first_row + n]);
            return;
        }
        let stride = l.row_stride.unsigned_abs();
        let negative = l.row_stride < 0;
        self.data.par_chunks_mut(stride).take(l.height).enumerate().for_each_init(init, |scratch, (i, chunk)| {
            let y = if negative { l.height - 1 - i } else { i };
            f(scratch, y, &mut chunk[..n]);
        });
    }
}

/// An owned, tightly packed `f32` image.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub data: Vec<f32>,
    pub width: usize,
    pub height: usize,
    pub channels: usize,
}

impl Image {
    /// An image filled with `value`.
    pub fn filled(width: usize, height: usize, channels: usize, value: f32) -> Image {
        Image { data: vec![value; width * height * channels], width, height, channels }
    }

    /// Wraps packed data; fails if the length does not match.
    pub fn from_vec(buffer: &str, data: Vec<f32>, width: usize, height: usize, channels: usize) -> Result<Image> {
        if data.len() != width * height * channels {
            return Err(Error::invalid_buffer(
                buffer,
                format!("{} samples given for a {width}x{height}x{channels} image", data.len()),
            ));
        }
        Ok(Image { data, width, height, channels })
    }

    /// A read-only view; `buffer` names it in errors.
    ///
    /// # Panics
    /// Never for an image built by this type's constructors.
    pub fn view(&self) -> ImageView<'_> {
        ImageView { data: &self.data, layout: Layout::packed(self.width, self.height, self.channels) }
    }

    pub fn view_mut(&mut self) -> ImageViewMut<'_> {
        let layout = Layout::packed(self.width, self.height, self.channels);
        ImageViewMut { data: &mut self.data, layout }
    }

    #[inline]
    pub fn pixel(&self, x: usize, y: usize) -> &[f32] {
        let i = (y * self.width + x) * self.channels;
        &self.data[i..i + self.channels]
    }

    #[inline]
    pub fn pixel_mut(&mut self, x: usize, y: usize) -> &mut [f32] {
        let i = (y * self.width + x) * self.channels;
        &mut self.data[i..i + self.channels]
    }
}

/// Independent hash states per row of [`hash_view`]: the multiplications of one state wait
/// on each other, those of different states overlap, so that hashing runs at memory speed
/// (one state hashed a 1080p frame's passes at ~4 GB/s; docs/speed.md).
const HASH_LANES: usize = 8;

/// A 64-bit hash of sample bits: rows hashed in parallel, combined in row order (the same
/// value whatever the thread count). Each row is hashed in `HASH_LANES` states, two
/// samples per step; every step of a state is a bijection, so that changing one sample
/// changes its state. Not cryptographic: it tells frames apart.
pub fn hash_view(v: &ImageView) -> u64 {
    const K: u64 = 0x9E37_79B9_7F4A_7C15;
    let step = |h: u64, x: u64| (h ^ x).wrapping_mul(K).rotate_left(29);
    let rows: Vec<u64> = (0..v.height())
        .into_par_iter()
        .map(|y| {
            let mut h: [u64; HASH_LANES] =
                std::array::from_fn(|l| ((y * HASH_LANES + l) as u64).wrapping_mul(K) ^ 0x51_7CC1_B727_220A);
            let row = v.row(y);
            let mut pairs = row.chunks_exact(2 * HASH_LANES);
            for c in &mut pairs {
                for (l, h) in h.iter_mut().enumerate() {
                    *h = step(*h, u64::from(c[2 * l].to_bits()) | (u64::from(c[2 * l + 1].to_bits()) << 32));
                }
            }
            let rest = pairs.remainder().iter().fold(h[0], |h, s| step(h, u64::from(s.to_bits())));
            h[1..].iter().fold(step(rest, row.len() as u64), |a, &h| step(a, h))
        })
        .collect();
    rows.iter().fold(v.width() as u64 ^ ((v.channels() as u64) << 32), |h, r| (h ^ r).wrapping_mul(K).rotate_left(31))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn negative_stride_reads_rows_bottom_up_in_memory() {
        // Memory holds rows bottom-up: memory row 0 is image row 2.
        let data: Vec<f32> = (0..12).map(|v| v as f32).collect(); // 3 rows x 2 px x 2 ch
        let layout = Layout { width: 2, height: 3, channels: 2, row_stride: -4, first_row: 8 };
        let v = ImageView::new("test", &data, layout).unwrap();
        assert_eq!(v.row(0), &[8.0, 9.0, 10.0, 11.0]);
        assert_eq!(v.row(2), &[0.0, 1.0, 2.0, 3.0]);
        assert_eq!(v.pixel(1, 1), &[6.0, 7.0]);
    }

    #[test]
    fn rejects_stride_smaller_than_row_and_out_of_bounds() {
        let data = vec![0.0f32; 12];
        let bad = Layout { width: 2, height: 3, channels: 2, row_stride: 3, first_row: 0 };
        let e = ImageView::new("normal", &data, bad).unwrap_err();
        assert!(e.to_string().contains("normal") && e.to_string().contains("smaller than a row"), "{e}");
        let oob = Layout { width: 2, height: 4, channels: 2, row_stride: 4, first_row: 0 };
        assert!(ImageView::new("normal", &data, oob).is_err());
        let neg_oob = Layout { width: 2, height: 3, channels: 2, row_stride: -4, first_row: 4 };
        assert!(ImageView::new("normal", &data, neg_oob).is_err());
        assert!(ImageView::packed("normal", &data, 0, 3, 2).is_err());
    }

    #[test]
    fn padded_rows_and_parallel_writes() {
        let mut data = vec![-1.0f32; 3 * 5];
        let mut v = ImageViewMut::new("out", &mut data, 2, 3, 2, -5).unwrap();
        v.par_rows_mut(|y, row| row.iter_mut().for_each(|s| *s = y as f32));
        // Row 0 is the last row in memory; padding samples are untouched.
        assert_eq!(&data[10..14], &[0.0; 4]);
        assert_eq!(&data[0..4], &[2.0; 4]);
        assert_eq!(data[4], -1.0);
    }
}
