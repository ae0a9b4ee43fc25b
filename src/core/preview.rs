//! Previews of reconstructed environments (thesis figure 5.8): LitSpheres and the raw
//! reflection map.
//!
//! # LitSpheres
//!
//! A LitSphere is a unit sphere seen by an orthographic camera and shaded with one object's
//! environments, the way an artist judges a reconstruction at a glance. The image is
//! `size × size` pixels and the sphere's silhouette is its inscribed disk. Pixel `(x, y)`
//! (row 0 at the top) covers the square of image coordinates
//!
//! ```text
//! u = 2(x + s)/size − 1,   v = 1 − 2(y + t)/size,   s, t ∈ [0, 1]
//! ```
//!
//! and the sphere point under `(u, v)` has the camera-space normal
//! `n = (u, v, √(1 − u² − v²))` (x right, y up, z toward the viewer). The view vector is
//! `z` everywhere (orthographic), so the reflected direction is `r = 2(n·z)n − z`
//! ([`reflect_view`]). The kinds ([`PreviewKind`]) show:
//!
//! - `Diffuse`: the prefiltered diffuse environment `D(n)`;
//! - `Reflection`: the prefiltered reflection environment `R(r)`. An object without a
//!   reflection map has nothing to show: this kind is an error
//!   ([`Error::MissingBuffer`] naming `reflection`) for it;
//! - `Combined`: `D(n) + R(r)`, the albedo-free shading of a white object whose specular
//!   colour is white. Without a reflection map it is `D(n)` alone (the object's reflection
//!   is left as rendered, so the environments add nothing to it).
//!
//! Output pixels are RGBA, linear, premultiplied by coverage like EXR colour: the alpha
//! channel is the share of the pixel inside the disk, measured on a fixed 4×4 grid of
//! sub-pixel samples ([`SUBSAMPLES`]), and the background is 0 in every channel. A pixel
//! whose 16 samples are all inside is shaded once, at its centre; a pixel on the edge
//! averages the shading of its inside samples (then multiplies by its alpha). The result is
//! deterministic and does not depend on the thread count (rows are independent).
//!
//! # The raw map
//!
//! [`raw_map_image`] lays a dual-paraboloid map out as stored (see
//! [`super::reflection::map`]): a `2·size × size` image, the front face (centred on +z, the
//! viewer) on the left and the back face on the right, texel `(i, j)` of a face at pixel
//! `(i, j)` of its half, ghost texels included. So that what was observed can be told from
//! what was invented:
//!
//! - *holes* — owned texels whose angular distance to the nearest texel covered by the
//!   object's pixels is positive, i.e. values produced by hole filling — are blended 50 %
//!   with a red/white checkerboard of [`CHECKER_CELLS`] cells across a face;
//! - *ghosts* — texels outside a face's unit disk, copies of the other face kept for seamless
//!   lookups — are dimmed to [`GHOST_GAIN`] of their value.
//!
//! Covered owned texels are shown as stored. Alpha is 1 everywhere. Like every image of the
//! library the values are linear; the PNG writer ([`crate::io::png`]) applies the exposure
//! and the sRGB encoding (so the checker is scaled by the exposure too).

use super::camera::reflect_view;
use super::environments::ObjectEnvironment;
use super::error::{Error, Result};
use super::image::{Image, ImageViewMut};
use super::reflection::environment::ReflectionEnvironment;
use super::reflection::map::Face;
use glam::Vec3;

/// Sub-pixel samples per side used to measure a LitSphere pixel's coverage (4×4 = 16).
pub const SUBSAMPLES: usize = 4;

/// Largest LitSphere side in pixels.
pub const MAX_LIT_SPHERE_SIZE: usize = 16384;

/// Checkerboard cells across one face in the raw map image (holes).
pub const CHECKER_CELLS: usize = 16;

/// Factor applied to ghost texels in the raw map image.
pub const GHOST_GAIN: f32 = 0.25;

/// What a LitSphere shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PreviewKind {
    /// The diffuse environment at the normal, `D(n)`.
    Diffuse,
    /// The reflection environment at the reflected view direction, `R(r)`.
    Reflection,
    /// `D(n) + R(r)` (`D(n)` for an object without a reflection map).
    Combined,
}

impl PreviewKind {
    /// Every kind, in the order of the file names the CLI writes.
    pub const ALL: [PreviewKind; 3] = [PreviewKind::Diffuse, PreviewKind::Reflection, PreviewKind::Combined];

    /// Lower-case name (`diffuse`, `reflection`, `combined`), as used in file names.
    pub fn name(self) -> &'static str {
        match self {
            PreviewKind::Diffuse => "diffuse",
            PreviewKind::Reflection => "reflection",
            PreviewKind::Combined => "combined",
        }
    }

    /// Whether `env` can be shown with this kind (only `Reflection` needs a map).
    pub fn is_available(self, env: &ObjectEnvironment) -> bool {
        self != PreviewKind::Reflection || env.reflection.is_some()
    }
}

/// The error of a `Reflection` LitSphere of an object without a reflection map.
fn no_map(env: &ObjectEnvironment) -> Error {
    Error::missing(
        "reflection",
        format!("object id {} has no reflection environment ({})", env.id, env.reflection_status()),
    )
}

/// The shading function of a kind for one object.
struct Shader<'a> {
    env: &'a ObjectEnvironment,
    kind: PreviewKind,
}

impl Shader<'_> {
    fn new(env: &ObjectEnvironment, kind: PreviewKind) -> Result<Shader<'_>> {
        if !kind.is_available(env) {
            return Err(no_map(env));
        }
        Ok(Shader { env, kind })
    }

    /// The shading at sphere normal `n` (unit, camera space).
    #[inline]
    fn shade(&self, n: Vec3) -> Vec3 {
        let reflection =
            |n: Vec3| self.env.reflection.as_ref().map_or(Vec3::ZERO, |r| r.sample(reflect_view(n, Vec3::Z)));
        match self.kind {
            PreviewKind::Diffuse => self.env.diffuse_light(n),
            PreviewKind::Reflection => reflection(n),
            PreviewKind::Combined => self.env.diffuse_light(n) + reflection(n),
        }
    }
}

/// The sphere normal under image point `(u, v)`, if it is inside the disk.
#[inline]
fn sphere_normal(u: f32, v: f32) -> Option<Vec3> {
    let r2 = u * u + v * v;
    (r2 < 1.0).then(|| Vec3::new(u, v, (1.0 - r2).sqrt()))
}

/// Premultiplied RGB and coverage of LitSphere pixel `(x, y)` of a `size`-pixel image.
fn lit_pixel(shader: &Shader, size: usize, x: usize, y: usize) -> (Vec3, f32) {
    let scale = 2.0 / size as f32;
    let at = |sx: f32, sy: f32| sphere_normal((x as f32 + sx) * scale - 1.0, 1.0 - (y as f32 + sy) * scale);
    let step = 1.0 / SUBSAMPLES as f32;
    let mut inside = 0usize;
    let mut sum = Vec3::ZERO;
    for j in 0..SUBSAMPLES {
        for i in 0..SUBSAMPLES {
            if let Some(n) = at((i as f32 + 0.5) * step, (j as f32 + 0.5) * step) {
                inside += 1;
                sum += shader.shade(n);
            }
        }
    }
    let total = SUBSAMPLES * SUBSAMPLES;
    if inside == total {
        // Interior: shade once at the pixel centre (the centre is inside the disk whenever
        // every sub-sample is, the disk being convex).
        if let Some(n) = at(0.5, 0.5) {
            return (shader.shade(n), 1.0);
        }
    }
    if inside == 0 {
        return (Vec3::ZERO, 0.0);
    }
    let alpha = inside as f32 / total as f32;
    (sum / inside as f32 * alpha, alpha)
}

/// Writes RGB, alpha (channel 3) and zeros (channels past 4) into `px`.
#[inline]
fn put(px: &mut [f32], rgb: Vec3, alpha: f32) {
    px[..3].copy_from_slice(&rgb.to_array());
    if let Some(a) = px.get_mut(3) {
        *a = alpha;
    }
    if px.len() > 4 {
        px[4..].fill(0.0);
    }
}

fn check_channels(buffer: &str, channels: usize) -> Result<()> {
    if channels < 3 {
        return Err(Error::TooFewChannels { buffer: buffer.to_string(), needed: 3, found: channels });
    }
    Ok(())
}

/// Renders the LitSphere of `env` into `out`, a square view of any side from 1 to
/// [`MAX_LIT_SPHERE_SIZE`] with at least 3 channels: RGB, then alpha in channel 3 if there
/// is one, and 0 in channels past 4. Every argument is checked before `out` is written.
///
/// Errors: `out` not square or too large (`InvalidBuffer`), fewer than 3 channels
/// (`TooFewChannels`), a `Reflection` LitSphere of an object without a reflection map
/// (`MissingBuffer` naming `reflection`).
pub fn render_lit_sphere(env: &ObjectEnvironment, kind: PreviewKind, out: &mut ImageViewMut<'_>) -> Result<()> {
    let size = out.width();
    if out.height() != size {
        return Err(Error::invalid_buffer(
            "out",
            format!("a LitSphere is square, the image is {}x{}", out.width(), out.height()),
        ));
    }
    if size > MAX_LIT_SPHERE_SIZE {
        return Err(Error::invalid_buffer(
            "out",
            format!("{size} pixels is above the largest LitSphere size {MAX_LIT_SPHERE_SIZE}"),
        ));
    }
    check_channels("out", out.channels())?;
    let shader = Shader::new(env, kind)?;
    let c = out.channels();
    out.par_rows_mut(|y, row| {
        for (x, px) in row.chunks_exact_mut(c).enumerate() {
            let (rgb, alpha) = lit_pixel(&shader, size, x, y);
            put(px, rgb, alpha);
        }
    });
    Ok(())
}

/// The LitSphere of `env`: a `size × size` RGBA image (see the module documentation).
///
/// Errors: `size` outside `1..=`[`MAX_LIT_SPHERE_SIZE`] (`InvalidParameter` naming `size`);
/// a `Reflection` LitSphere of an object without a reflection map (`MissingBuffer` naming
/// `reflection`).
pub fn lit_sphere(env: &ObjectEnvironment, kind: PreviewKind, size: usize) -> Result<Image> {
    if !(1..=MAX_LIT_SPHERE_SIZE).contains(&size) {
        return Err(Error::invalid_parameter("size", format!("{size} pixels is outside [1, {MAX_LIT_SPHERE_SIZE}]")));
    }
    Shader::new(env, kind)?;
    let mut image = Image::filled(size, size, 4, 0.0);
    render_lit_sphere(env, kind, &mut image.view_mut())?;
    Ok(image)
}

/// Width and height of the raw map image of a map with `face_size` texels per face side:
/// `(2·face_size, face_size)`.
pub fn raw_map_size(face_size: usize) -> (usize, usize) {
    (2 * face_size, face_size)
}

/// The displayed value of texel `(i, j)` of `face` (see the module documentation).
#[inline]
fn map_texel(refl: &ReflectionEnvironment, face: Face, i: usize, j: usize) -> Vec3 {
    let g = refl.geometry();
    let texel = refl.packed().get(face, i, j);
    let value = texel.truncate();
    if !g.is_owned(i, j) {
        return value * GHOST_GAIN;
    }
    if texel.w > 0.0 {
        let cell = (g.size() / CHECKER_CELLS).max(1);
        let red = (i / cell + j / cell) % 2 == 0;
        let checker = if red { Vec3::new(1.0, 0.0, 0.0) } else { Vec3::ONE };
        return value * 0.5 + checker * 0.5;
    }
    value
}

/// Renders the raw map of `refl` into `out`, which must be `2·s × s` for a map of `s`
/// texels per face side (see [`raw_map_size`]) with at least 3 channels: RGB, then 1 in
/// channel 3 if there is one, and 0 in channels past 4. Every argument is checked before
/// `out` is written.
///
/// Errors: another size (`SizeMismatch` naming `out`), fewer than 3 channels
/// (`TooFewChannels`).
pub fn render_raw_map(refl: &ReflectionEnvironment, out: &mut ImageViewMut<'_>) -> Result<()> {
    let s = refl.size();
    let expected = raw_map_size(s);
    if (out.width(), out.height()) != expected {
        return Err(Error::SizeMismatch { buffer: "out".into(), expected, found: (out.width(), out.height()) });
    }
    check_channels("out", out.channels())?;
    let c = out.channels();
    out.par_rows_mut(|j, row| {
        for (x, px) in row.chunks_exact_mut(c).enumerate() {
            let (face, i) = if x < s { (Face::Front, x) } else { (Face::Back, x - s) };
            put(px, map_texel(refl, face, i, j), 1.0);
        }
    });
    Ok(())
}

/// The raw map of `refl` as a `2·s × s` RGBA image: front face left, back face right,
/// holes checkered, ghosts dimmed (see the module documentation).
pub fn raw_map_image(refl: &ReflectionEnvironment) -> Image {
    let (w, h) = raw_map_size(refl.size());
    let mut image = Image::filled(w, h, 4, 0.0);
    render_raw_map(refl, &mut image.view_mut()).expect("the image has the raw map's size and 4 channels");
    image
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::environments::FitStats;
    use crate::core::reflection::environment::ReflectionStats;
    use crate::core::reflection::holefill::HoleFillReport;
    use crate::core::reflection::map::{MapGeometry, SphereMap};
    use crate::core::sh::ShRgb;

    /// An order-2 environment with `c00` (RGB) on Y00 and `c1m1` (RGB) on Y1,-1 (∝ n_y).
    fn sh(c00: [f32; 3], c1m1: [f32; 3]) -> ShRgb {
        let mut c = vec![[0.0; 3]; 9];
        c[0] = c00;
        c[1] = c1m1;
        ShRgb::from_coeffs(2, c).unwrap()
    }

    /// A map holding `f(d)` at every texel, covered where `known(d)`.
    fn reflection(size: usize, f: impl Fn(Vec3) -> Vec3, known: impl Fn(Vec3) -> bool) -> ReflectionEnvironment {
        let g = MapGeometry::new(size).unwrap();
        let mut map = SphereMap::<Vec3>::new(g);
        let mut distance = SphereMap::<f32>::new(g);
        for face in Face::BOTH {
            for j in 0..size {
                for i in 0..size {
                    let d = g.texel_direction(face, i, j);
                    let k = g.index(face, i, j);
                    map.texels_mut()[k] = f(d);
                    distance.texels_mut()[k] = if known(d) { 0.0 } else { 0.3 };
                }
            }
        }
        map.update_ghosts();
        let stats = ReflectionStats {
            partial: Default::default(),
            hole_fill: HoleFillReport { unknowns: 0, iterations: 0, change: 0.0, residual: 0.0, converged: true },
            blurred_texels: 0,
            coverage: 1.0,
        };
        ReflectionEnvironment::new(&map, &distance, stats).unwrap()
    }

    fn object(diffuse: ShRgb, refl: Option<ReflectionEnvironment>) -> ObjectEnvironment {
        ObjectEnvironment { reflection: refl, ..ObjectEnvironment::diffuse_only(3.0, diffuse, FitStats::default()) }
    }

    fn normal_at(size: usize, x: usize, y: usize) -> Option<Vec3> {
        let s = 2.0 / size as f32;
        sphere_normal((x as f32 + 0.5) * s - 1.0, 1.0 - (y as f32 + 0.5) * s)
    }

    #[test]
    fn a_constant_environment_gives_a_flat_antialiased_disk() {
        let env = object(sh([0.8, 0.4, 0.2], [0.0; 3]), None);
        let size = 64;
        let img = lit_sphere(&env, PreviewKind::Diffuse, size).unwrap();
        assert_eq!((img.width, img.height, img.channels), (size, size, 4));
        let k = 0.282_094_8f32; // Y00
        let mut partial = 0;
        let mut area = 0.0f64;
        for y in 0..size {
            for x in 0..size {
                let p = img.pixel(x, y);
                let a = p[3];
                area += f64::from(a);
                assert!((0.0..=1.0).contains(&a));
                // Premultiplied: colour / alpha is the constant everywhere it is defined.
                for (c, want) in [0.8f32, 0.4, 0.2].iter().enumerate() {
                    assert!((p[c] - want * k * a).abs() < 1e-5, "({x}, {y}) ch {c}: {p:?}");
                }
                if a > 0.0 && a < 1.0 {
                    partial += 1;
                }
            }
        }
        // Corners are background, the centre is covered, the edge is antialiased.
        assert_eq!(img.pixel(0, 0), &[0.0; 4]);
        assert_eq!(img.pixel(size / 2, size / 2)[3], 1.0);
        assert!(partial > 4 * size / 2, "{partial} edge pixels");
        let disk = std::f64::consts::PI * (size as f64 / 2.0).powi(2);
        assert!((area - disk).abs() / disk < 0.01, "coverage {area} vs {disk}");
    }

    #[test]
    fn a_linear_term_in_n_y_is_brighter_at_the_top() {
        let env = object(sh([1.0; 3], [0.5; 3]), None);
        let size = 32;
        let img = lit_sphere(&env, PreviewKind::Diffuse, size).unwrap();
        let top = img.pixel(size / 2, 2)[0];
        let centre = img.pixel(size / 2, size / 2)[0];
        let bottom = img.pixel(size / 2, size - 3)[0];
        assert!(top > centre && centre > bottom, "{top} {centre} {bottom}");
        // Interior pixels equal D at the pixel centre's normal.
        let x = size / 2 + 3;
        let n = normal_at(size, x, 5).unwrap();
        assert!((img.pixel(x, 5)[1] - env.diffuse.eval(n).y).abs() < 1e-6);
        // Left and right are symmetric.
        assert_eq!(img.pixel(5, 9)[0], img.pixel(size - 1 - 5, 9)[0]);
    }

    #[test]
    fn reflection_pixels_are_the_map_at_the_reflected_direction() {
        let f = |d: Vec3| Vec3::new(0.5 + 0.5 * d.x, 0.5 + 0.3 * d.y, 0.6 - 0.4 * d.z);
        let size_map = 128;
        let env = object(sh([0.1; 3], [0.0; 3]), Some(reflection(size_map, f, |_| true)));
        let size = 48;
        let img = lit_sphere(&env, PreviewKind::Reflection, size).unwrap();
        let comb = lit_sphere(&env, PreviewKind::Combined, size).unwrap();
        let h = MapGeometry::new(size_map).unwrap().spacing();
        let mut checked = 0;
        for y in 0..size {
            for x in 0..size {
                if img.pixel(x, y)[3] < 1.0 {
                    continue;
                }
                let n = normal_at(size, x, y).unwrap();
                let r = reflect_view(n, Vec3::Z);
                let want = f(r);
                let got = Vec3::from_slice(&img.pixel(x, y)[..3]);
                // Bilinear interpolation of a linear function of d: O(h²) (map tests).
                assert!((got - want).abs().max_element() < 2.0 * h * h, "({x}, {y}): {got} vs {want}");
                let d = env.diffuse.eval(n);
                let c = Vec3::from_slice(&comb.pixel(x, y)[..3]);
                assert!((c - (got + d)).abs().max_element() < 1e-6);
                checked += 1;
            }
        }
        assert!(checked > size * size / 2);
    }

    #[test]
    fn without_a_map_reflection_is_refused_and_combined_is_diffuse() {
        let env = object(sh([0.7, 0.5, 0.3], [0.2; 3]), None);
        let e = lit_sphere(&env, PreviewKind::Reflection, 16).unwrap_err();
        assert!(matches!(&e, Error::MissingBuffer { buffer, .. } if buffer == "reflection"), "{e}");
        assert!(e.to_string().contains("id 3"), "{e}");
        assert!(!PreviewKind::Reflection.is_available(&env));
        let d = lit_sphere(&env, PreviewKind::Diffuse, 16).unwrap();
        let c = lit_sphere(&env, PreviewKind::Combined, 16).unwrap();
        assert_eq!(d, c);
        assert!(lit_sphere(&env, PreviewKind::Diffuse, 0).is_err());
        assert!(lit_sphere(&env, PreviewKind::Diffuse, MAX_LIT_SPHERE_SIZE + 1).is_err());
    }

    #[test]
    fn render_into_strided_views_matches_the_owned_image() {
        let env = object(sh([0.7, 0.5, 0.3], [0.2; 3]), None);
        let want = lit_sphere(&env, PreviewKind::Diffuse, 10).unwrap();
        // 5 channels, a padded bottom-up layout.
        let (w, c, stride) = (10usize, 5usize, 53usize);
        let mut mem = vec![-1.0f32; stride * 10];
        let mut view = ImageViewMut::new("out", &mut mem, w, 10, c, -(stride as isize)).unwrap();
        render_lit_sphere(&env, PreviewKind::Diffuse, &mut view).unwrap();
        for y in 0..10 {
            let row = &mem[(9 - y) * stride..(9 - y) * stride + w * c];
            for x in 0..w {
                assert_eq!(&row[x * c..x * c + 4], want.pixel(x, y));
                assert_eq!(row[x * c + 4], 0.0);
            }
            assert!(mem[(9 - y) * stride + w * c..(10 - y) * stride].iter().all(|v| *v == -1.0), "padding kept");
        }
        // Not square, too few channels: refused, untouched.
        let mut mem = vec![-1.0f32; 10 * 9 * 3];
        let mut view = ImageViewMut::packed("out", &mut mem, 10, 9, 3).unwrap();
        assert!(render_lit_sphere(&env, PreviewKind::Diffuse, &mut view).is_err());
        let mut view = ImageViewMut::packed("out", &mut mem, 9, 15, 2).unwrap();
        assert!(render_lit_sphere(&env, PreviewKind::Diffuse, &mut view).is_err());
        assert!(mem.iter().all(|v| *v == -1.0));
    }

    #[test]
    fn the_map_image_marks_holes_and_dims_ghosts() {
        let grey = Vec3::splat(0.4);
        // Covered: the front hemisphere above the equator's y = 0 line.
        let refl = reflection(32, |_| grey, |d| d.z > 0.0 && d.y > 0.0);
        let img = raw_map_image(&refl);
        assert_eq!((img.width, img.height, img.channels), (64, 32, 4));
        let g = *refl.geometry();
        let (mut holes, mut covered, mut ghosts) = (0, 0, 0);
        let mut hole_values = std::collections::BTreeSet::new();
        for face in Face::BOTH {
            for j in 0..32 {
                for i in 0..32 {
                    let x = if face == Face::Front { i } else { 32 + i };
                    let p = img.pixel(x, j);
                    assert_eq!(p[3], 1.0);
                    let v = Vec3::from_slice(&p[..3]);
                    if !g.is_owned(i, j) {
                        ghosts += 1;
                        assert!((v - grey * GHOST_GAIN).abs().max_element() < 1e-5, "{v}");
                    } else if refl.packed().get(face, i, j).w > 0.0 {
                        holes += 1;
                        assert!(v != grey);
                        hole_values.insert(p[1].to_bits());
                    } else {
                        covered += 1;
                        assert_eq!(v, grey);
                    }
                }
            }
        }
        assert!(holes > covered && covered > 100 && ghosts > 100, "{holes} {covered} {ghosts}");
        // Both checker colours appear: green is 0.2 on red cells, 0.7 on white ones.
        assert_eq!(hole_values.len(), 2);
        // The back face is entirely a hole; the front face's top half is covered.
        assert_ne!(Vec3::from_slice(&img.pixel(48, 16)[..3]), grey);
        assert_eq!(Vec3::from_slice(&img.pixel(16, 8)[..3]), grey);
        // A wrong output size is refused.
        let mut mem = vec![0.0f32; 32 * 32 * 3];
        let mut view = ImageViewMut::packed("out", &mut mem, 32, 32, 3).unwrap();
        assert!(matches!(render_raw_map(&refl, &mut view), Err(Error::SizeMismatch { .. })));
    }

    #[test]
    fn kinds_have_file_names() {
        let names: Vec<_> = PreviewKind::ALL.iter().map(|k| k.name()).collect();
        assert_eq!(names, ["diffuse", "reflection", "combined"]);
    }
}
