//! MatCaps (thesis chapter 4): an artist's image of a lit sphere decomposed into two
//! prefiltered environments whose lighting can then rotate and whose material can get
//! rougher, shinier or recoloured.
//!
//! # The image
//!
//! A MatCap is a square RGB image of a unit sphere seen by an orthographic camera, the
//! sphere's silhouette its inscribed disk — the LitSphere convention of [`super::preview`].
//! Pixel `(x, y)` (row 0 at the top) of a `size × size` MatCap has its centre at
//!
//! ```text
//! u = 2(x + ½)/size − 1,   v = 1 − 2(y + ½)/size,   n = (u, v, √(1 − u² − v²))
//! ```
//!
//! `n` is the *screen-space* normal (x right, y up, z toward the viewer), and the pixel
//! belongs to the sphere when `u² + v² < 1`. A normal `n` is written in angles as `θ` (from
//! the view, `acos n_z`) and `φ` (azimuth about the view, `atan2(n_y, n_x)`).
//!
//! # The pipeline
//!
//! 1. [`separate`]: low- and high-frequency components by the normal-weighted opening
//!    (Eq. 4.7–4.8); both positive, summing to the input exactly.
//! 2. [`variance`]: each component's filter — base colour `α0` (white balance at the point of
//!    maximum luminance), material variance `ν` (rad², the minimum image variance over a
//!    region of interest, Eq. 4.5–4.6) and slope `μ(ν) = 1 − 0.3ν − 1.1ν²`.
//! 3. [`unwarp`]: each white-balanced component unwarped by `μ` into a dual-paraboloid map
//!    (the maps of [`super::reflection::map`]); the back face's blind spot filled
//!    harmonically.
//! 4. [`render`]: any normal buffer shaded from the maps, with the edits of 4.3 — lighting
//!    rotation, rougher and shinier looks, colour per component, silhouette, modulation;
//!    large buffers read from a [`table`] of each material's shading over the normals.
//!
//! Values are whatever the MatCap holds (usually display-referred LDR in [0, 1]); the
//! decomposition is linear in them, so a MatCap read from an sRGB file is decoded to linear
//! first by the caller if it wants linear shading.

pub mod render;
pub mod separate;
pub mod table;
pub mod unwarp;
pub mod variance;

/// What the modules' unit tests share: MatCaps of known functions and their key light.
#[cfg(test)]
pub(crate) mod test_support {
    use super::MatCap;
    use glam::Vec3;

    /// The MatCap of `size` pixels showing `f(n)` at normal `n`.
    pub fn matcap_of(size: usize, f: impl Fn(Vec3) -> Vec3) -> MatCap {
        MatCap::from_fn(size, f).unwrap()
    }

    /// The key light of the synthetic MatCaps, up and to the left.
    pub fn light() -> Vec3 {
        Vec3::new(-0.4, 0.5, 0.77).normalize()
    }
}

use super::error::{Error, Result};
use super::image::Image;
use glam::{Vec2, Vec3};
use rayon::prelude::*;

/// Smallest MatCap side the estimators can work with.
pub const MIN_SIZE: usize = 8;

/// A validated MatCap: a square, 3-channel, finite image of a lit sphere.
///
/// The constructor extends the sphere's values radially beyond the silhouette (every pixel
/// outside the disk takes the value of the disk's pixel nearest to it along its radius), so
/// that a bilinear lookup at a normal near the rim never reads the background.
#[derive(Debug, Clone, PartialEq)]
pub struct MatCap {
    rgb: Image,
}

impl MatCap {
    /// Checks `image` (square, at least [`MIN_SIZE`] pixels, 3 or 4 channels — alpha is
    /// dropped — and finite inside the disk) and extends it beyond the silhouette. `buffer`
    /// names the image in errors.
    pub fn new(buffer: &str, image: &Image) -> Result<MatCap> {
        if image.width != image.height {
            return Err(Error::invalid_buffer(
                buffer,
                format!("a MatCap is square; this one is {}x{}", image.width, image.height),
            ));
        }
        if image.width < MIN_SIZE {
            return Err(Error::invalid_buffer(
                buffer,
                format!(
                    "a MatCap needs at least {MIN_SIZE}x{MIN_SIZE} pixels; this one is {}x{}",
                    image.width, image.height
                ),
            ));
        }
        if image.channels < 3 {
            return Err(Error::TooFewChannels { buffer: buffer.to_string(), needed: 3, found: image.channels });
        }
        let (size, ch) = (image.width, image.channels);
        let mut rgb = Image::filled(size, size, 3, 0.0);
        // Rows in parallel: the disk's span of a row is copied (and checked) as it is, the
        // pixels on either side take their rim pixel (checked when it is copied).
        let bad = rgb
            .data
            .par_chunks_mut(size * 3)
            .enumerate()
            .map(|(y, row)| {
                let (x0, x1) = disk_span(size, y);
                for x in (0..x0).chain(x1..size) {
                    let (sx, sy) = nearest_inside(size, x, y);
                    row[x * 3..x * 3 + 3].copy_from_slice(&image.data[(sy * size + sx) * ch..][..3]);
                }
                let src = &image.data[y * size * ch..(y + 1) * size * ch];
                let mut first_bad = None;
                for x in x0..x1 {
                    let p = &src[x * ch..x * ch + 3];
                    if first_bad.is_none() {
                        first_bad = p.iter().position(|v| !v.is_finite()).map(|c| (x, y, c));
                    }
                    row[x * 3..x * 3 + 3].copy_from_slice(p);
                }
                first_bad
            })
            .collect::<Vec<_>>();
        if let Some((x, y, c)) = bad.into_iter().flatten().next() {
            return Err(Error::NonFinite { buffer: buffer.to_string(), x, y, channel: c });
        }
        Ok(MatCap { rgb })
    }

    /// The MatCap of `size` pixels whose sphere pixel of normal `n` holds `shade(n)`
    /// (background 0): analytic MatCaps for tests, benches and examples.
    pub fn from_fn(size: usize, shade: impl Fn(Vec3) -> Vec3) -> Result<MatCap> {
        let mut img = Image::filled(size, size, 3, 0.0);
        for y in 0..size {
            for x in 0..size {
                if let Some(n) = pixel_normal(size, x, y) {
                    img.data[(y * size + x) * 3..][..3].copy_from_slice(&shade(n).to_array());
                }
            }
        }
        MatCap::new("matcap", &img)
    }

    /// Side of the square image, pixels.
    pub fn size(&self) -> usize {
        self.rgb.width
    }

    /// The image (3 channels), values outside the disk extended from the rim.
    pub fn image(&self) -> &Image {
        &self.rgb
    }

    /// The value of pixel `(x, y)`.
    #[inline]
    pub fn pixel(&self, x: usize, y: usize) -> Vec3 {
        let i = (y * self.size() + x) * 3;
        Vec3::new(self.rgb.data[i], self.rgb.data[i + 1], self.rgb.data[i + 2])
    }

    /// The screen-space normal at the centre of pixel `(x, y)`, `None` outside the disk.
    #[inline]
    pub fn normal_at(&self, x: usize, y: usize) -> Option<Vec3> {
        pixel_normal(self.size(), x, y)
    }

    /// Bilinear lookup at the sphere point whose screen-space normal is `n` (unit; `n.z < 0`
    /// is looked up at its silhouette point `(n_x, n_y)` normalized).
    #[inline]
    pub fn sample(&self, n: Vec3) -> Vec3 {
        let mut uv = Vec2::new(n.x, n.y);
        let r2 = uv.length_squared();
        if n.z < 0.0 || r2 > 1.0 {
            uv /= r2.sqrt().max(1e-12);
        }
        let s = self.size() as f32;
        let fx = ((uv.x + 1.0) * 0.5 * s - 0.5).clamp(0.0, s - 1.0);
        let fy = ((1.0 - uv.y) * 0.5 * s - 0.5).clamp(0.0, s - 1.0);
        let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.size() - 1), (y0 + 1).min(self.size() - 1));
        let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
        let top = self.pixel(x0, y0) * (1.0 - tx) + self.pixel(x1, y0) * tx;
        let bottom = self.pixel(x0, y1) * (1.0 - tx) + self.pixel(x1, y1) * tx;
        top * (1.0 - ty) + bottom * ty
    }
}

/// `(u, v)` of the centre of pixel `(x, y)` of a `size × size` MatCap.
#[inline]
pub fn pixel_uv(size: usize, x: usize, y: usize) -> Vec2 {
    let s = size as f32;
    Vec2::new(2.0 * (x as f32 + 0.5) / s - 1.0, 1.0 - 2.0 * (y as f32 + 0.5) / s)
}

/// The screen-space normal at the centre of pixel `(x, y)`, `None` outside the disk.
#[inline]
pub fn pixel_normal(size: usize, x: usize, y: usize) -> Option<Vec3> {
    let uv = pixel_uv(size, x, y);
    let r2 = uv.length_squared();
    (r2 < 1.0).then(|| Vec3::new(uv.x, uv.y, (1.0 - r2).sqrt()))
}

/// The pixels `[x0, x1)` of row `y` whose centres lie in the disk (empty when none do).
fn disk_span(size: usize, y: usize) -> (usize, usize) {
    let x0 = (0..size).find(|&x| pixel_normal(size, x, y).is_some());
    match x0 {
        // The disk is symmetric about the vertical axis through the image centre.
        Some(x0) => (x0, size - x0),
        None => (0, 0),
    }
}

/// The pixel of the disk nearest to `(x, y)` along its radius (itself when inside).
fn nearest_inside(size: usize, x: usize, y: usize) -> (usize, usize) {
    if pixel_normal(size, x, y).is_some() {
        return (x, y);
    }
    let uv = pixel_uv(size, x, y);
    let dir = uv / uv.length().max(1e-12);
    let s = size as f32;
    // Walk inward from the rim in half-pixel steps until a pixel centre is inside.
    let mut r = 1.0f32;
    loop {
        let p = dir * r;
        let px = (((p.x + 1.0) * 0.5 * s) as usize).min(size - 1);
        let py = (((1.0 - p.y) * 0.5 * s) as usize).min(size - 1);
        if pixel_normal(size, px, py).is_some() || r <= 0.0 {
            return (px, py);
        }
        r -= 0.5 / s;
    }
}

/// Angles `(θ, φ)` of a unit screen-space normal: `θ` from the view `+z`, `φ` about it.
#[inline]
pub fn angles(n: Vec3) -> (f32, f32) {
    (n.z.clamp(-1.0, 1.0).acos(), n.y.atan2(n.x))
}

/// The unit normal with angles `(θ, φ)` (a negative `θ` is the point across the view axis).
#[inline]
pub fn from_angles(theta: f32, phi: f32) -> Vec3 {
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    Vec3::new(st * cp, st * sp, ct)
}

/// The thesis' fitted relation between material variance `ν` (rad²) and the warping slope
/// (Section 3.3.5, used in 4.1): `μ(ν) = 1 − 0.3ν − 1.1ν²`, clamped to [0, 1] (a mirror has
/// `μ(0) = 1`; a Lambertian's `ν = π²/12` gives `μ ≈ 0`).
#[inline]
pub fn slope_of_variance(nu: f32) -> f32 {
    (1.0 - 0.3 * nu - 1.1 * nu * nu).clamp(0.0, 1.0)
}

/// Rec. 709 luminance.
#[inline]
pub fn luminance(c: Vec3) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_normals_follow_the_litsphere_convention() {
        let n = pixel_normal(64, 32, 31).unwrap();
        assert!(n.z > 0.999, "centre pixel looks at the viewer: {n}");
        let right = pixel_normal(64, 63, 31).unwrap();
        assert!(right.x > 0.9 && right.y.abs() < 0.05, "rightmost pixel of the middle row: {right}");
        let top = pixel_normal(64, 31, 0).unwrap();
        assert!(top.y > 0.9, "top row points up: {top}");
        assert!(pixel_normal(64, 0, 0).is_none(), "corners are background");
    }

    #[test]
    fn the_background_is_extended_from_the_rim_and_lookups_read_the_sphere() {
        let size = 32;
        let mut img = Image::filled(size, size, 3, f32::NAN);
        for y in 0..size {
            for x in 0..size {
                if let Some(n) = pixel_normal(size, x, y) {
                    img.data[(y * size + x) * 3..][..3].copy_from_slice(&[n.x, n.y, n.z]);
                }
            }
        }
        let m = MatCap::new("matcap", &img).unwrap();
        assert!(m.image().data.iter().all(|v| v.is_finite()), "NaN background replaced");
        for &n in &[Vec3::Z, Vec3::new(0.6, 0.0, 0.8), Vec3::new(0.0, -0.8, 0.6), Vec3::new(0.95, 0.0, 0.31)] {
            let s = m.sample(n.normalize());
            assert!((s - n.normalize()).length() < 0.08, "lookup at {n} gave {s}");
        }
    }

    #[test]
    fn bad_images_are_refused_with_what_is_wrong() {
        let e = MatCap::new("matcap", &Image::filled(16, 12, 3, 0.5)).unwrap_err().to_string();
        assert!(e.contains("matcap") && e.contains("16x12"), "{e}");
        let mut img = Image::filled(16, 16, 3, 0.5);
        img.data[(8 * 16 + 8) * 3 + 1] = f32::INFINITY;
        let e = MatCap::new("matcap", &img).unwrap_err();
        assert!(matches!(e, Error::NonFinite { x: 8, y: 8, channel: 1, .. }), "{e}");
        let e = MatCap::new("matcap", &Image::filled(4, 4, 3, 0.5)).unwrap_err().to_string();
        assert!(e.contains("8x8"), "{e}");
    }

    #[test]
    fn the_slope_runs_from_mirror_to_lambertian() {
        assert_eq!(slope_of_variance(0.0), 1.0);
        let lambert = std::f32::consts::PI.powi(2) / 12.0;
        assert!(slope_of_variance(lambert) < 0.02);
        assert!(slope_of_variance(0.1) > slope_of_variance(0.3));
    }
}
