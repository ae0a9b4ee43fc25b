//! 8-bit sRGB PNG previews of linear images, and PNG images read as linear (MatCaps).
//!
//! Colour: the first three channels are linear Rec.709 RGB, encoded with the sRGB OETF
//! (linear segment below 0.0031308) after clamping to [0, 1]; NaN reads as 0. A one-channel
//! image is shown as grey. Alpha is ignored: EXR colour is premultiplied, so the RGB as
//! stored already is the image composited over black. Files carry the sRGB chunk.
//!
//! Normals ([`write_normals_png`]) are shown the usual way, `(n + 1) / 2` per component,
//! without the OETF; zero normals (no surface) are black.
//!
//! Reading ([`read_png`]): 8- or 16-bit grey, grey + alpha, RGB, RGBA or palette PNGs are
//! decoded to linear RGB by the sRGB EOTF (every PNG a MatCap comes as is display-referred;
//! a file tagged with a gAMA other than sRGB's is still read as sRGB), alpha dropped.

use crate::core::error::{Error, Result};
use crate::core::image::Image;
use std::io::BufWriter;
use std::path::Path;

/// The sRGB OETF of a linear value clamped to [0, 1] (NaN → 0): the display value.
#[inline]
pub fn linear_to_srgb(v: f32) -> f32 {
    let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
    if v <= 0.003_130_8 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    }
}

/// The sRGB EOTF: a display value in [0, 1] to linear.
#[inline]
pub fn srgb_to_linear(v: f32) -> f32 {
    if v <= 0.040_45 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// Reads a PNG as a linear, 3-channel image (see the module documentation).
pub fn read_png(path: impl AsRef<Path>) -> Result<Image> {
    let path = path.as_ref();
    let err = |e: &dyn std::fmt::Display| Error::io(path.display(), format!("reading PNG failed: {e}"));
    let file = std::fs::File::open(path).map_err(|e| Error::io(path.display(), e))?;
    let mut decoder = ::png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(::png::Transformations::EXPAND);
    let mut reader = decoder.read_info().map_err(|e| err(&e))?;
    let mut buf = vec![0u8; reader.output_buffer_size().ok_or_else(|| err(&"image too large"))?];
    let info = reader.next_frame(&mut buf).map_err(|e| err(&e))?;
    let (w, h) = (info.width as usize, info.height as usize);
    let channels = match info.color_type {
        ::png::ColorType::Grayscale => 1,
        ::png::ColorType::GrayscaleAlpha => 2,
        ::png::ColorType::Rgb => 3,
        ::png::ColorType::Rgba => 4,
        ::png::ColorType::Indexed => return Err(err(&"palette not expanded")),
    };
    let wide = info.bit_depth == ::png::BitDepth::Sixteen;
    let sample = |i: usize| -> f32 {
        if wide {
            f32::from(u16::from_be_bytes([buf[2 * i], buf[2 * i + 1]])) / 65535.0
        } else {
            f32::from(buf[i]) / 255.0
        }
    };
    let mut data = Vec::with_capacity(w * h * 3);
    for p in 0..w * h {
        for c in 0..3 {
            let src = if channels < 3 { 0 } else { c };
            data.push(srgb_to_linear(sample(p * channels + src)));
        }
    }
    Image::from_vec(&path.display().to_string(), data, w, h, 3)
}

/// [`linear_to_srgb`] quantized to 8 bits (round to nearest).
#[inline]
pub fn linear_to_srgb8(v: f32) -> u8 {
    (linear_to_srgb(v) * 255.0 + 0.5).clamp(0.0, 255.0) as u8
}

/// An 8-bit RGB raster: `width × height × 3` bytes, row 0 at the top.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rgb8 {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl Rgb8 {
    /// A linear image encoded to sRGB, `exposure` stops applied first.
    pub fn from_linear(image: &Image, exposure: f32) -> Rgb8 {
        let gain = exposure.exp2();
        let c = image.channels.max(1);
        let mut data = Vec::with_capacity(image.width * image.height * 3);
        for px in image.data.chunks_exact(c) {
            for k in 0..3 {
                let v = if c >= 3 { px[k] } else { px[0] };
                data.push(linear_to_srgb8(v * gain));
            }
        }
        Rgb8 { width: image.width, height: image.height, data }
    }

    /// Normals `(n + 1) / 2` (first three channels), no OETF; zero vectors black.
    pub fn from_normals(image: &Image) -> Rgb8 {
        let c = image.channels.max(1);
        let mut data = Vec::with_capacity(image.width * image.height * 3);
        for px in image.data.chunks_exact(c) {
            let n = [px[0], *px.get(1).unwrap_or(&0.0), *px.get(2).unwrap_or(&0.0)];
            let zero = n.iter().all(|v| *v == 0.0 || !v.is_finite());
            for v in n {
                let e = if zero { 0.0 } else { (v.clamp(-1.0, 1.0) + 1.0) * 0.5 };
                data.push((e * 255.0 + 0.5) as u8);
            }
        }
        Rgb8 { width: image.width, height: image.height, data }
    }

    /// Several rasters next to each other, left to right, separated by `gap` black columns;
    /// shorter ones are padded with black at the bottom.
    pub fn side_by_side(parts: &[&Rgb8], gap: usize) -> Rgb8 {
        let height = parts.iter().map(|p| p.height).max().unwrap_or(0);
        let width = parts.iter().map(|p| p.width).sum::<usize>() + gap * parts.len().saturating_sub(1);
        let mut out = Rgb8 { width, height, data: vec![0u8; width * height * 3] };
        let mut x0 = 0;
        for p in parts {
            out.paste(p, x0, 0);
            x0 += p.width + gap;
        }
        out
    }

    /// `parts` one below the other, left-aligned, `gap` black rows between them.
    pub fn stacked(parts: &[&Rgb8], gap: usize) -> Rgb8 {
        let width = parts.iter().map(|p| p.width).max().unwrap_or(0);
        let height = parts.iter().map(|p| p.height).sum::<usize>() + gap * parts.len().saturating_sub(1);
        let mut out = Rgb8 { width, height, data: vec![0u8; width * height * 3] };
        let mut y0 = 0;
        for p in parts {
            out.paste(p, 0, y0);
            y0 += p.height + gap;
        }
        out
    }

    /// Copies `p` with its top-left corner at (x0, y0); `p` must fit. A raster whose data is
    /// shorter than its size (fields are public) is drawn as far as it goes.
    fn paste(&mut self, p: &Rgb8, x0: usize, y0: usize) {
        for y in 0..p.height {
            let Some(src) = p.data.get(y * p.width * 3..(y + 1) * p.width * 3) else { break };
            let dst = ((y0 + y) * self.width + x0) * 3;
            self.data[dst..dst + src.len()].copy_from_slice(src);
        }
    }

    /// `lines` of text, white on black, in the 8×8 font of the `font8x8` crate drawn
    /// `scale` times larger, on a raster `width` pixels wide (a line longer than it is cut)
    /// with a margin of one glyph cell's quarter. Basic Latin, Latin-1 and Greek letters are
    /// drawn (α, ν, μ, ², °); any other character as `?`.
    pub fn text(lines: &[String], width: usize, scale: usize) -> Rgb8 {
        use font8x8::{UnicodeFonts, BASIC_FONTS, GREEK_FONTS, LATIN_FONTS};
        let scale = scale.max(1);
        let cell = 8 * scale;
        let margin = 2 * scale;
        let height = lines.len() * (cell + margin) + margin;
        let mut data = vec![0u8; width * height * 3];
        let glyph = |c: char| {
            BASIC_FONTS
                .get(c)
                .or_else(|| LATIN_FONTS.get(c))
                .or_else(|| GREEK_FONTS.get(c))
                .or_else(|| BASIC_FONTS.get('?'))
        };
        for (row, line) in lines.iter().enumerate() {
            let top = margin + row * (cell + margin);
            for (col, c) in line.chars().enumerate() {
                let left = margin + col * cell;
                if left + cell > width {
                    break;
                }
                let Some(bits) = glyph(c) else { continue };
                for (gy, byte) in bits.iter().enumerate() {
                    for gx in 0..8 {
                        // font8x8: bit 0 is the leftmost pixel of the row.
                        if byte >> gx & 1 == 0 {
                            continue;
                        }
                        for sy in 0..scale {
                            for sx in 0..scale {
                                let (x, y) = (left + gx * scale + sx, top + gy * scale + sy);
                                data[(y * width + x) * 3..][..3].fill(255);
                            }
                        }
                    }
                }
            }
        }
        Rgb8 { width, height, data }
    }

    /// Writes the raster as an 8-bit RGB PNG tagged sRGB.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let err = |e: &dyn std::fmt::Display| Error::io(path.display(), format!("writing PNG failed: {e}"));
        let (w, h) =
            (u32::try_from(self.width).map_err(|e| err(&e))?, u32::try_from(self.height).map_err(|e| err(&e))?);
        if w == 0 || h == 0 {
            return Err(err(&"empty image"));
        }
        if self.data.len() != self.width * self.height * 3 {
            return Err(err(&format!("{} bytes for a {}x{} RGB image", self.data.len(), self.width, self.height)));
        }
        let file = std::fs::File::create(path).map_err(|e| Error::io(path.display(), e))?;
        let mut enc = ::png::Encoder::new(BufWriter::new(file), w, h);
        enc.set_color(::png::ColorType::Rgb);
        enc.set_depth(::png::BitDepth::Eight);
        enc.set_source_srgb(::png::SrgbRenderingIntent::Perceptual);
        let mut writer = enc.write_header().map_err(|e| err(&e))?;
        writer.write_image_data(&self.data).map_err(|e| err(&e))?;
        writer.finish().map_err(|e| err(&e))
    }
}

/// Writes an sRGB preview of a linear image.
pub fn write_png(path: impl AsRef<Path>, image: &Image) -> Result<()> {
    Rgb8::from_linear(image, 0.0).write(path)
}

/// Writes a normal buffer as a `(n + 1) / 2` preview.
pub fn write_normals_png(path: impl AsRef<Path>, normals: &Image) -> Result<()> {
    Rgb8::from_normals(normals).write(path)
}

/// Writes `before | after` side by side (4 black columns between).
pub fn write_before_after(path: impl AsRef<Path>, before: &Image, after: &Image) -> Result<()> {
    let (a, b) = (Rgb8::from_linear(before, 0.0), Rgb8::from_linear(after, 0.0));
    Rgb8::side_by_side(&[&a, &b], 4).write(path)
}

#[cfg(test)]
mod text_tests {
    use super::Rgb8;

    #[test]
    fn text_draws_each_glyph_of_the_font_and_cuts_long_lines() {
        use font8x8::{UnicodeFonts, BASIC_FONTS, GREEK_FONTS};
        let t = Rgb8::text(&["A".to_string(), "ν".to_string()], 40, 2);
        assert_eq!((t.width, t.height), (40, 2 * (16 + 4) + 4));
        let lit = |x: usize, y: usize| t.data[(y * t.width + x) * 3] == 255;
        for (row, bits) in [BASIC_FONTS.get('A').unwrap(), GREEK_FONTS.get('ν').unwrap()].iter().enumerate() {
            let top = 4 + row * 20;
            for (gy, byte) in bits.iter().enumerate() {
                for gx in 0..8 {
                    let on = byte >> gx & 1 == 1;
                    assert_eq!(lit(4 + 2 * gx, top + 2 * gy), on, "row {row} glyph pixel ({gx}, {gy})");
                    assert_eq!(lit(5 + 2 * gx, top + 2 * gy + 1), on, "row {row} glyph pixel ({gx}, {gy}) scaled");
                }
            }
        }
        // A line of 10 glyphs on a 40-pixel raster keeps the glyphs that fit (two of 16 px).
        let long = Rgb8::text(&["MMMMMMMMMM".to_string()], 40, 2);
        assert!(long.data.chunks(3).any(|p| p[0] == 255));
        let stacked = Rgb8::stacked(&[&t, &long], 3);
        assert_eq!((stacked.width, stacked.height), (40, t.height + 3 + long.height));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_png_reads_back_linear() {
        let dir = std::env::temp_dir().join(format!("shapecomp-png-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("roundtrip.png");
        let img = Image::from_vec("img", vec![0.0, 0.2, 1.0, 0.5, 0.05, 0.8], 2, 1, 3).unwrap();
        write_png(&path, &img).unwrap();
        let back = read_png(&path).unwrap();
        assert_eq!((back.width, back.height, back.channels), (2, 1, 3));
        for (a, b) in img.data.iter().zip(&back.data) {
            // 8-bit sRGB steps are at most 1/255 of display value: < 0.005 linear here.
            assert!((a - b).abs() < 0.005, "{a} read back as {b}");
        }
        let e = read_png(dir.join("missing.png")).unwrap_err().to_string();
        assert!(e.contains("missing.png"), "{e}");
        std::fs::write(dir.join("bad.png"), b"not a png").unwrap();
        let e = read_png(dir.join("bad.png")).unwrap_err().to_string();
        assert!(e.contains("bad.png") && e.contains("PNG"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn srgb_oetf_known_values() {
        assert_eq!(linear_to_srgb8(0.0), 0);
        assert_eq!(linear_to_srgb8(1.0), 255);
        assert_eq!(linear_to_srgb8(7.0), 255);
        assert_eq!(linear_to_srgb8(-1.0), 0);
        assert_eq!(linear_to_srgb8(f32::NAN), 0);
        // 18% grey encodes to about 118 (0.4614).
        assert_eq!(linear_to_srgb8(0.18), 118);
        // Linear segment: 0.002 * 12.92 * 255 = 6.59.
        assert_eq!(linear_to_srgb8(0.002), 7);
        assert_eq!(linear_to_srgb8(0.5), 188);
    }

    #[test]
    fn side_by_side_places_parts_with_a_gap() {
        let a = Rgb8 { width: 1, height: 2, data: vec![10; 6] };
        let b = Rgb8 { width: 2, height: 1, data: vec![20; 6] };
        let s = Rgb8::side_by_side(&[&a, &b], 1);
        assert_eq!((s.width, s.height), (4, 2));
        assert_eq!(&s.data[0..3], &[10, 10, 10]);
        assert_eq!(&s.data[3..6], &[0, 0, 0]);
        assert_eq!(&s.data[6..12], &[20; 6]);
        assert_eq!(&s.data[12 + 6..24], &[0; 6]);
    }
}
