//! Shading from a decomposed MatCap (thesis 4.2–4.3): the decomposition itself, the edits
//! of a component (colour, intensity, roughness, silhouette), lighting rotation, painted
//! lights, and rendering any screen-space normal buffer.
//!
//! # Rendering
//!
//! For a unit screen-space normal `n` at angle `θ` from the view and azimuth `φ`, each
//! component `k` (low, high) looks its map up at the warped direction
//! `ω_k = (θ·(1 + μ_k), φ)` (the inverse of the unwarp, [`super::unwarp`]), the lighting
//! rotation `R` applied to it (`R⁻¹ω`: the environment turns by `R`), and scales it by its
//! colour:
//!
//! ```text
//! out(n) = Σ_k (α_k + h_k(θ)) · M_k(R⁻¹ ω_k(n)) · m_k
//! ```
//!
//! `α_k` is the component's base colour after the colour edits, `h_k` its silhouette term
//! (zero unless asked for) and `m_k` the per-pixel modulation (ambient occlusion on both,
//! a colour texture on the component it is given for). Without edits and on the MatCap's
//! own sphere, `out` gives back the MatCap up to the lookups' interpolation.
//!
//! # Material edits (4.3.2)
//!
//! A *rougher* look adds variance `Δν > 0`: the map is blurred by it ([`super::unwarp::blur`])
//! and the slope follows `μ(ν + Δν)`. A *shinier* look (`Δν < 0`) raises the slope to
//! `μ(ν + Δν)` but cannot sharpen the map (the thesis adds sharper reflections by hand
//! instead: [`paint_light`]). Colour edits act on `α` in HSV; `gain` scales the component.
//! The silhouette term is the Hermite curve of Figure 4.2: 0 with zero slope at `θ0`,
//! reaching `α1` at 90° with slope `m1` (per radian), added to every channel.

use super::separate::{separate, SeparateOptions, Separation};
use super::table::{Lookup, ShadingTable};
use super::unwarp::{blur, map_size_for, unwarp, ComponentMap};
use super::variance::{base_colour, find_roi, material_variance, MaterialVariance, Roi, VarianceOptions};
use super::{from_angles, luminance, slope_of_variance, MatCap};
use crate::core::error::{Error, Result};
use crate::core::image::{Image, ImageView};
use glam::{Quat, Vec3};
use rayon::prelude::*;

/// What [`decompose`] is told; every field has a default.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DecomposeOptions {
    pub separate: SeparateOptions,
    pub variance: VarianceOptions,
    /// Region of interest for the high component's material variance; found automatically
    /// (the sharpest feature) when `None`.
    pub roi: Option<Roi>,
    /// Material variances (rad²) given instead of estimated: `[low, high]`.
    pub variances: [Option<f32>; 2],
    /// Texels per face of both maps; when `None`, each component's [`map_size_for`] its
    /// resolution and variance.
    pub map_size: Option<usize>,
}

/// One component of a decomposition.
#[derive(Debug, Clone, PartialEq)]
pub struct Component {
    /// The white-balanced environment and its slope `μ`.
    pub map: ComponentMap,
    /// `α0`: the component's colour at its brightest pixel (the map is divided by it).
    pub base_colour: Vec3,
    /// Where `α0` was read.
    pub base_pixel: (usize, usize),
    /// `ν`, rad².
    pub variance: f32,
    /// How `ν` was found: `None` when it was given.
    pub estimate: Option<MaterialVariance>,
}

/// A MatCap decomposed into its low- (diffuse-like) and high-frequency (specular-like)
/// components.
#[derive(Debug, Clone, PartialEq)]
pub struct Decomposition {
    pub low: Component,
    pub high: Component,
    /// Side of the decomposed MatCap, pixels.
    pub matcap_size: usize,
}

/// Separates, estimates and unwarps `matcap` (thesis 4.1–4.2).
pub fn decompose(matcap: &MatCap, opts: &DecomposeOptions) -> Result<Decomposition> {
    let Separation { low, high } = separate(matcap, &opts.separate)?;
    let low = component(&MatCap::new("low component", &low)?, opts, 0, None)?;
    let high = component(&MatCap::new("high component", &high)?, opts, 1, opts.roi)?;
    Ok(Decomposition { low, high, matcap_size: matcap.size() })
}

/// The half side of the automatic region of interest, pixels of a `size` MatCap.
fn auto_roi_half_size(size: usize) -> usize {
    (size / 64).max(2)
}

/// One component: white balance, `ν` (given, from `roi`, or from the automatic region),
/// `μ(ν)`, unwarp.
fn component(c: &MatCap, opts: &DecomposeOptions, which: usize, roi: Option<Roi>) -> Result<Component> {
    let (alpha, base_pixel) = base_colour(c);
    let (variance, estimate) = match opts.variances[which] {
        Some(nu) if nu >= 0.0 && nu.is_finite() => (nu, None),
        Some(nu) => {
            let name = ["low_variance", "high_variance"][which];
            return Err(Error::invalid_parameter(name, format!("must be a finite ν ≥ 0 rad², got {nu}")));
        }
        None => {
            let roi = match roi {
                Some(r) => Ok(r),
                None => find_roi(c, auto_roi_half_size(c.size()), &opts.variance),
            };
            match roi.and_then(|roi| material_variance(c, roi, &opts.variance)) {
                Ok(e) => (e.nu, Some(e)),
                // Nothing sharp to measure (a flat or black component): treat it as
                // Lambertian, which warps nothing.
                Err(_) if which == 0 || luminance(alpha) <= 1e-6 => (LAMBERTIAN_VARIANCE, None),
                Err(e) => return Err(e),
            }
        }
    };
    let slope = slope_of_variance(variance);
    let alpha = alpha.max(Vec3::splat(1e-6 * alpha.max_element().max(1e-6)));
    let mut balanced = c.image().clone();
    for px in balanced.data.chunks_exact_mut(3) {
        for ch in 0..3 {
            px[ch] /= alpha[ch];
        }
    }
    let balanced = MatCap::new("white-balanced component", &balanced)?;
    let size = opts.map_size.unwrap_or_else(|| map_size_for(c.size(), slope, variance));
    let map = unwarp(&balanced, slope, size)?;
    Ok(Component { map, base_colour: alpha, base_pixel, variance, estimate })
}

/// Variance of a Lambertian in the thesis' angular parametrization: `π²/12` rad².
pub const LAMBERTIAN_VARIANCE: f32 = std::f32::consts::PI * std::f32::consts::PI / 12.0;

/// The silhouette term of Figure 4.2 (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Silhouette {
    /// Where the boost starts, rad from the view (below 90°).
    pub theta0: f32,
    /// The boost at the silhouette (added to every channel of `α`).
    pub alpha1: f32,
    /// The slope at the silhouette, per radian.
    pub m1: f32,
}

impl Silhouette {
    /// `h(θ)`: 0 up to `θ0`, the cubic Hermite from `(θ0, 0, slope 0)` to `(90°, α1, m1)`.
    #[inline]
    pub fn at(&self, theta: f32) -> f32 {
        let span = std::f32::consts::FRAC_PI_2 - self.theta0;
        if theta <= self.theta0 || span <= 0.0 {
            return 0.0;
        }
        let s = ((theta - self.theta0) / span).min(1.0);
        let (s2, s3) = (s * s, s * s * s);
        (3.0 * s2 - 2.0 * s3) * self.alpha1 + (s3 - s2) * self.m1 * span
    }
}

/// The edits of one component; the default changes nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComponentEdit {
    /// Intensity relative to the MatCap's.
    pub gain: f32,
    /// Hue rotation of `α`, degrees.
    pub hue: f32,
    /// Saturation of `α`, a factor.
    pub saturation: f32,
    /// Value of `α`, a factor.
    pub value: f32,
    /// `Δν`, rad²: > 0 rougher, < 0 shinier.
    pub variance_change: f32,
    pub silhouette: Option<Silhouette>,
}

impl Default for ComponentEdit {
    fn default() -> Self {
        ComponentEdit { gain: 1.0, hue: 0.0, saturation: 1.0, value: 1.0, variance_change: 0.0, silhouette: None }
    }
}

impl ComponentEdit {
    fn validate(&self, which: &str) -> Result<()> {
        let finite =
            [self.gain, self.hue, self.saturation, self.value, self.variance_change].iter().all(|v| v.is_finite());
        if !finite || self.gain < 0.0 || self.saturation < 0.0 || self.value < 0.0 {
            return Err(Error::invalid_parameter(
                which,
                format!("gain, saturation and value must be finite and ≥ 0, hue and variance change finite: {self:?}"),
            ));
        }
        if let Some(s) = self.silhouette {
            let finite = s.theta0.is_finite() && s.alpha1.is_finite() && s.m1.is_finite();
            if !finite || !(0.0..std::f32::consts::FRAC_PI_2).contains(&s.theta0) {
                return Err(Error::invalid_parameter(
                    which,
                    format!("silhouette θ0 must be in [0, 90°) and every term finite: {s:?}"),
                ));
            }
        }
        Ok(())
    }
}

/// A component ready to render: its (possibly blurred) map, slope and edited colour.
#[derive(Debug, Clone, PartialEq)]
pub struct PreparedComponent {
    pub map: ComponentMap,
    pub colour: Vec3,
    pub silhouette: Option<Silhouette>,
    /// [`warp`] at `map.slope` tabulated over `n_z` (see [`WarpTable`]).
    warp: WarpTable,
}

impl PreparedComponent {
    /// The environment direction this component shows at unit normal `n`.
    #[inline]
    pub fn direction(&self, n: Vec3) -> Vec3 {
        self.warp.at(n, self.map.slope)
    }
}

/// [`warp`] as a function of `n_z` alone: `ω = (n_xy · a(n_z), b(n_z))` with
/// `a = sin(kθ)/sin θ`, `b = cos(kθ)`, `k = 1 + μ`, `θ = acos n_z`. Both are smooth in `n_z`
/// (`a` is even in `θ`, so a function of `θ²`, which is analytic in `n_z` at 1), so a table of
/// [`WARP_ENTRIES`] linearly interpolated stays within 2·10⁻⁵ of the exact warp for
/// `n_z ≥ −0.9` (asserted); below, where `a` grows like `1/sin θ`, the exact form is used.
#[derive(Debug, Clone, PartialEq)]
struct WarpTable {
    slope: f32,
    ab: Vec<[f32; 2]>,
}

/// Entries of a [`WarpTable`] over `n_z ∈ [−1, 1]`.
pub const WARP_ENTRIES: usize = 2048;

impl WarpTable {
    fn new(slope: f32) -> WarpTable {
        let ab = (0..WARP_ENTRIES)
            .map(|i| {
                let c = -1.0 + 2.0 * i as f64 / (WARP_ENTRIES - 1) as f64;
                let theta = c.clamp(-1.0, 1.0).acos();
                let k = 1.0 + f64::from(slope);
                let a = if theta < 1e-6 { k } else { (k * theta).sin() / theta.sin().max(1e-12) };
                [a as f32, (k * theta).cos() as f32]
            })
            .collect();
        WarpTable { slope, ab }
    }

    #[inline]
    fn at(&self, n: Vec3, slope: f32) -> Vec3 {
        if n.z < -0.9 || slope != self.slope {
            return warp(n, slope);
        }
        let t = (n.z.min(1.0) + 1.0) * 0.5 * (WARP_ENTRIES - 1) as f32;
        let i = (t as usize).min(WARP_ENTRIES - 2);
        let f = t - i as f32;
        let (p, q) = (self.ab[i], self.ab[i + 1]);
        let a = p[0] + (q[0] - p[0]) * f;
        let b = p[1] + (q[1] - p[1]) * f;
        Vec3::new(n.x * a, n.y * a, b)
    }
}

/// Applies `edit` to `c`.
pub fn prepare(c: &Component, edit: &ComponentEdit, which: &str) -> Result<PreparedComponent> {
    edit.validate(which)?;
    let nu = (c.variance + edit.variance_change).max(0.0);
    let mut map = c.map.clone();
    if edit.variance_change > 0.0 {
        map.map = blur(&c.map.map, edit.variance_change)?;
    }
    map.slope = if edit.variance_change == 0.0 { c.map.slope } else { slope_of_variance(nu) };
    let colour = hsv_edit(c.base_colour, edit.hue, edit.saturation, edit.value) * edit.gain;
    let warp = WarpTable::new(map.slope);
    Ok(PreparedComponent { map, colour, silhouette: edit.silhouette, warp })
}

/// The environment direction component `c` shows at normal `n` (unit), before rotation.
#[inline]
pub fn warp(n: Vec3, slope: f32) -> Vec3 {
    // ω keeps n's azimuth (the unit vector n_xy / |n_xy|) at angle (1 + μ)θ: one atan2 and
    // one sin_cos instead of the angles' acos, atan2 and two sin_cos.
    let s = (n.x * n.x + n.y * n.y).sqrt();
    if s <= 1e-12 {
        return if n.z >= 0.0 { Vec3::Z } else { from_angles(std::f32::consts::PI * (1.0 + slope), 0.0) };
    }
    let theta = s.atan2(n.z);
    let (sk, ck) = (theta * (1.0 + slope)).sin_cos();
    Vec3::new(n.x / s * sk, n.y / s * sk, ck)
}

/// A material: two prepared components rendered together.
#[derive(Debug, Clone, PartialEq)]
pub struct Material {
    pub low: PreparedComponent,
    pub high: PreparedComponent,
}

/// Per-pixel inputs besides the normals, each optional.
#[derive(Debug, Clone, Copy, Default)]
pub struct Modulation<'a> {
    /// Ambient occlusion (first channel), multiplies both components.
    pub ao: Option<ImageView<'a>>,
    /// Colour texture (3 channels) multiplying the low component.
    pub low_texture: Option<ImageView<'a>>,
    /// Colour texture (3 channels) multiplying the high component.
    pub high_texture: Option<ImageView<'a>>,
}

/// What [`render`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RenderReport {
    /// Pixels shaded.
    pub shaded: usize,
    /// Pixels with a zero, non-finite or missing normal, or an id without a material: 0.
    pub skipped: usize,
}

/// Shades `normals` (screen space, 3+ channels) into a 3-channel image: each pixel with the
/// material of its id (`ids` first channel, matched exactly against `materials`), or the
/// first material when `ids` is `None`. `rotation` turns the lighting. Large buffers are
/// read from a [`ShadingTable`] of each material ([`Lookup::Auto`]; [`render_with`] chooses).
pub fn render(
    normals: ImageView,
    ids: Option<ImageView>,
    materials: &[(f32, &Material)],
    rotation: Quat,
    modulation: &Modulation,
) -> Result<(Image, RenderReport)> {
    render_with(normals, ids, materials, rotation, modulation, Lookup::Auto)
}

/// [`render`] with the evaluation chosen: every pixel from the maps ([`Lookup::Exact`]) or
/// from a table of each material built for the call ([`Lookup::Table`]; the module
/// documentation of [`super::table`] has its error).
pub fn render_with(
    normals: ImageView,
    ids: Option<ImageView>,
    materials: &[(f32, &Material)],
    rotation: Quat,
    modulation: &Modulation,
    lookup: Lookup,
) -> Result<(Image, RenderReport)> {
    check_render_inputs(&normals, ids.as_ref(), materials.len(), modulation)?;
    let inverse = rotation.normalize().inverse();
    let split = modulation.low_texture.is_some() || modulation.high_texture.is_some();
    let keys: Vec<f32> = materials.iter().map(|(id, _)| *id).collect();
    match lookup.table_side(normals.width() * normals.height(), materials.len()) {
        Some(side) => {
            let tables: Vec<ShadingTable> =
                materials.iter().map(|(_, m)| ShadingTable::build(m, inverse, side, split)).collect();
            let with_ids: Vec<(f32, &ShadingTable)> = keys.iter().copied().zip(&tables).collect();
            render_tables(normals, ids, &with_ids, modulation)
        }
        None => Ok(shade_rows(normals, ids, &keys, |k, n, x, y| {
            shade(materials[k].1, n.normalize(), inverse, modulation, x, y)
        })),
    }
}

/// [`render`] from tables built beforehand ([`ShadingTable::build`], each with the lighting
/// rotation it was built for): what a host that renders many buffers with one edit calls,
/// building the tables once. A table built without `split` ignores the textures.
pub fn render_tables(
    normals: ImageView,
    ids: Option<ImageView>,
    tables: &[(f32, &ShadingTable)],
    modulation: &Modulation,
) -> Result<(Image, RenderReport)> {
    check_render_inputs(&normals, ids.as_ref(), tables.len(), modulation)?;
    let plain = ids.is_none()
        && modulation.ao.is_none()
        && modulation.low_texture.is_none()
        && modulation.high_texture.is_none();
    if plain {
        return Ok(table_rows(normals, tables[0].1));
    }
    let keys: Vec<f32> = tables.iter().map(|(id, _)| *id).collect();
    Ok(shade_rows(normals, ids, &keys, |k, n, x, y| shade_from_table(tables[k].1, n, modulation, x, y)))
}

/// The rows of a render from one table, without ids or modulation.
fn table_rows(normals: ImageView, table: &ShadingTable) -> (Image, RenderReport) {
    let (w, h) = (normals.width(), normals.height());
    let mut out = Image::filled(w, h, 3, 0.0);
    let counts: Vec<(usize, usize)> = out
        .data
        .par_chunks_mut(w * 3)
        .enumerate()
        .map(|(y, row)| table.shade_row(&normals.row(y)[..w * normals.channels()], normals.channels(), row))
        .collect();
    let report = counts
        .iter()
        .fold(RenderReport::default(), |r, c| RenderReport { shaded: r.shaded + c.0, skipped: r.skipped + c.1 });
    (out, report)
}

/// The row loop of the renders: each pixel's material (the index in `keys` of its id, the
/// first without ids) and normal, shaded by `shade(material, normal, x, y)` where the
/// normal is finite and non-zero and the id has a material.
fn shade_rows<F>(normals: ImageView, ids: Option<ImageView>, keys: &[f32], shade: F) -> (Image, RenderReport)
where
    F: Fn(usize, Vec3, usize, usize) -> Option<Vec3> + Sync,
{
    let (w, h) = (normals.width(), normals.height());
    let c = normals.channels();
    let mut out = Image::filled(w, h, 3, 0.0);
    let counts: Vec<(usize, usize)> = out
        .data
        .par_chunks_mut(w * 3)
        .enumerate()
        .map(|(y, row)| {
            let mut count = (0, 0);
            let normal_row = normals.row(y);
            let id_row = ids.as_ref().map(|v| (v.row(y), v.channels()));
            for x in 0..w {
                let material = match id_row {
                    None => Some(0),
                    Some((r, ic)) => keys.iter().position(|m| *m == r[x * ic]),
                };
                let p = &normal_row[x * c..x * c + 3];
                let n = Vec3::new(p[0], p[1], p[2]);
                let shaded = match material {
                    Some(k) if n.is_finite() && n.length_squared() > 1e-12 => shade(k, n, x, y),
                    _ => None,
                };
                match shaded {
                    Some(v) => {
                        row[x * 3..x * 3 + 3].copy_from_slice(&v.to_array());
                        count.0 += 1;
                    }
                    None => count.1 += 1,
                }
            }
            count
        })
        .collect();
    let report = counts
        .iter()
        .fold(RenderReport::default(), |r, c| RenderReport { shaded: r.shaded + c.0, skipped: r.skipped + c.1 });
    (out, report)
}

/// Component `c`'s term at unit normal `n` before modulation: `(α + h(θ)) · M(R⁻¹ ω(n))`.
#[inline]
pub(super) fn component_value(c: &PreparedComponent, n: Vec3, inverse: Quat) -> Vec3 {
    let w = inverse * c.direction(n);
    let colour = c.colour + Vec3::splat(c.silhouette.map_or(0.0, |s| s.at(n.z.clamp(-1.0, 1.0).acos())));
    colour * c.map.map.sample(w)
}

/// One pixel's colour (see the module documentation).
#[inline]
fn shade(m: &Material, n: Vec3, inverse: Quat, modulation: &Modulation, x: usize, y: usize) -> Option<Vec3> {
    let ao = modulation.ao.map_or(1.0, |v| v.pixel(x, y)[0]);
    let texture = |t: &Option<ImageView>| t.map_or(Vec3::ONE, |v| Vec3::from_slice(&v.pixel(x, y)[..3]));
    let v = (component_value(&m.low, n, inverse) * texture(&modulation.low_texture)
        + component_value(&m.high, n, inverse) * texture(&modulation.high_texture))
        * ao;
    v.is_finite().then_some(v)
}

/// One pixel's colour read from its material's table.
#[inline(always)]
fn shade_from_table(t: &ShadingTable, n: Vec3, modulation: &Modulation, x: usize, y: usize) -> Option<Vec3> {
    let ao = modulation.ao.map_or(1.0, |v| v.pixel(x, y)[0]);
    let texture = |t: &Option<ImageView>| t.map_or(Vec3::ONE, |v| Vec3::from_slice(&v.pixel(x, y)[..3]));
    let v = t.shade(n, texture(&modulation.low_texture), texture(&modulation.high_texture)) * ao;
    v.is_finite().then_some(v)
}

fn check_render_inputs(normals: &ImageView, ids: Option<&ImageView>, materials: usize, m: &Modulation) -> Result<()> {
    if normals.channels() < 3 {
        return Err(Error::TooFewChannels { buffer: "normals".into(), needed: 3, found: normals.channels() });
    }
    if materials == 0 {
        return Err(Error::invalid_parameter("materials", "at least one material is needed"));
    }
    let size = (normals.width(), normals.height());
    let extra = [
        ("ids", ids.copied(), 1),
        ("ao", m.ao, 1),
        ("low_texture", m.low_texture, 3),
        ("high_texture", m.high_texture, 3),
    ];
    for (name, view, channels) in extra {
        let Some(v) = view else { continue };
        if (v.width(), v.height()) != size {
            return Err(Error::SizeMismatch { buffer: name.into(), expected: size, found: (v.width(), v.height()) });
        }
        if v.channels() < channels {
            return Err(Error::TooFewChannels { buffer: name.into(), needed: channels, found: v.channels() });
        }
    }
    Ok(())
}

/// Adds a light to `c`'s map (thesis 4.3.1): a Gaussian footprint of angular variance
/// `size² + ν` (the brush blurred by the material, `nu` rad²) centred on the direction the
/// sphere point of normal `at` (screen space, unit) shows, of peak `colour` relative to the
/// component's base colour.
pub fn paint_light(c: &mut Component, at: Vec3, size: f32, colour: Vec3) -> Result<()> {
    if !(at.is_finite() && at.length_squared() > 1e-12 && size.is_finite() && size >= 0.0 && colour.is_finite()) {
        return Err(Error::invalid_parameter(
            "light",
            format!("needs a finite normal, size ≥ 0 and colour: {at}, {size}, {colour}"),
        ));
    }
    let centre = warp(at.normalize(), c.map.slope);
    let var = size * size + c.variance;
    let var = var.max(1e-8);
    let relative = colour / c.base_colour;
    let g = *c.map.map.geometry();
    for t in 0..g.len() {
        let (face, i, j) = g.texel(t);
        if g.is_owned(i, j) {
            let gamma = g.texel_direction(face, i, j).dot(centre).clamp(-1.0, 1.0).acos();
            c.map.map.texels_mut()[t] += relative * (-gamma * gamma / (2.0 * var)).exp();
        }
    }
    c.map.map.update_ghosts();
    Ok(())
}

/// `rgb` with its hue turned by `hue` degrees and saturation and value scaled.
pub fn hsv_edit(rgb: Vec3, hue: f32, saturation: f32, value: f32) -> Vec3 {
    let (h, s, v) = rgb_to_hsv(rgb);
    hsv_to_rgb((h + hue).rem_euclid(360.0), (s * saturation).min(1.0), v * value)
}

fn rgb_to_hsv(c: Vec3) -> (f32, f32, f32) {
    let (max, min) = (c.max_element(), c.min_element());
    let d = max - min;
    let h = if d <= 0.0 {
        0.0
    } else if max == c.x {
        60.0 * ((c.y - c.z) / d).rem_euclid(6.0)
    } else if max == c.y {
        60.0 * ((c.z - c.x) / d + 2.0)
    } else {
        60.0 * ((c.x - c.y) / d + 4.0)
    };
    (h, if max > 0.0 { d / max } else { 0.0 }, max)
}

fn hsv_to_rgb(h: f32, s: f32, v: f32) -> Vec3 {
    let c = v * s;
    let hp = h / 60.0;
    let x = c * (1.0 - (hp.rem_euclid(2.0) - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    Vec3::new(r, g, b) + Vec3::splat(v - c)
}

/// The screen-space normals of a `size × size` sphere (the MatCap's own), 3 channels;
/// background pixels 0.
pub fn sphere_normals(size: usize) -> Image {
    let mut img = Image::filled(size, size, 3, 0.0);
    for y in 0..size {
        for x in 0..size {
            if let Some(n) = super::pixel_normal(size, x, y) {
                img.data[(y * size + x) * 3..][..3].copy_from_slice(&n.to_array());
            }
        }
    }
    img
}

/// A component's map laid out as stored (front face left, back face right, `2s × s`, ghost
/// texels included), times `colour`: what the component shows in each direction.
pub fn map_image(map: &ComponentMap, colour: Vec3) -> Image {
    let s = map.map.size();
    let mut img = Image::filled(2 * s, s, 3, 0.0);
    for (t, v) in map.map.texels().iter().enumerate() {
        let (face, i, j) = map.map.geometry().texel(t);
        let x = face as usize * s + i;
        img.data[(j * 2 * s + x) * 3..][..3].copy_from_slice(&(*v * colour).to_array());
    }
    img
}

/// [`prepare`] both components of `d` with no edit.
pub fn unedited(d: &Decomposition) -> Result<Material> {
    Ok(Material {
        low: prepare(&d.low, &ComponentEdit::default(), "low")?,
        high: prepare(&d.high, &ComponentEdit::default(), "high")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::matcap::pixel_normal;
    use crate::core::matcap::test_support::{light, matcap_of};

    fn plastic(n: Vec3) -> Vec3 {
        let diffuse = Vec3::new(0.7, 0.25, 0.2) * n.dot(light()).max(0.0) + Vec3::splat(0.04);
        let r = 2.0 * n.z * n - Vec3::Z;
        let g = r.dot(light()).clamp(-1.0, 1.0).acos();
        diffuse + Vec3::splat(0.8 * (-g * g / (2.0 * 0.08f32.powi(2))).exp())
    }

    /// Largest |render − matcap| over sphere pixels within `max_theta` of the view.
    fn worst_on_sphere(size: usize, out: &Image, truth: &MatCap, max_theta: f32) -> f32 {
        let mut worst = 0.0f32;
        for y in 0..size {
            for x in 0..size {
                match pixel_normal(size, x, y) {
                    Some(n) if n.z.acos() < max_theta => {
                        let o = Vec3::from_slice(&out.data[(y * size + x) * 3..][..3]);
                        worst = worst.max((o - truth.pixel(x, y)).abs().max_element());
                    }
                    _ => {}
                }
            }
        }
        worst
    }

    #[test]
    fn rendering_the_matcaps_own_sphere_gives_it_back() {
        let size = 128;
        let m = matcap_of(size, plastic);
        let d = decompose(&m, &DecomposeOptions::default()).unwrap();
        let material = unedited(&d).unwrap();
        let normals = sphere_normals(size);
        let (out, report) =
            render(normals.view(), None, &[(0.0, &material)], Quat::IDENTITY, &Modulation::default()).unwrap();
        assert!(report.shaded > size * size / 2);
        let worst = worst_on_sphere(size, &out, &m, 80f32.to_radians());
        let peak = m.image().data.iter().cloned().fold(0.0f32, f32::max);
        // Measured 0.050 of a 1.48 peak, at the highlight (σ 2.5 map texels): two bilinear
        // resamplings, MatCap to map and map to image, soften it by 3.4 %.
        assert!(worst < 0.05 * peak, "round trip through the maps: {worst} of {peak}");
    }

    /// Normals of every direction (the back hemisphere too), the AO, a colour texture and
    /// two ids of a `w × h` buffer.
    fn busy_buffers(w: usize, h: usize) -> (Image, Image, Image, Image) {
        let (mut n, mut ao, mut tex, mut ids) = (
            Image::filled(w, h, 3, 0.0),
            Image::filled(w, h, 1, 0.0),
            Image::filled(w, h, 3, 0.0),
            Image::filled(w, h, 1, 0.0),
        );
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let theta = (y as f32 + 0.5) / h as f32 * std::f32::consts::PI;
                let phi = (x as f32 + 0.5) / w as f32 * std::f32::consts::TAU;
                let d = Vec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
                n.data[i * 3..i * 3 + 3].copy_from_slice(&(d * 0.8).to_array());
                ao.data[i] = 0.5 + 0.5 * (x as f32 * 0.1).sin().abs();
                tex.data[i * 3..i * 3 + 3].copy_from_slice(&[0.9, 0.5 + 0.4 * (y as f32 * 0.07).cos(), 0.3]);
                ids.data[i] = if x < w / 2 { 1.0 } else { 2.0 };
            }
        }
        (n, ao, tex, ids)
    }

    #[test]
    fn a_table_render_matches_the_exact_render() {
        let m = matcap_of(128, plastic);
        let d = decompose(&m, &DecomposeOptions::default()).unwrap();
        let plain = unedited(&d).unwrap();
        let edited = Material {
            low: prepare(&d.low, &ComponentEdit { hue: 40.0, ..Default::default() }, "low").unwrap(),
            high: prepare(&d.high, &ComponentEdit { variance_change: 0.01, ..Default::default() }, "high").unwrap(),
        };
        let materials = [(1.0, &plain), (2.0, &edited)];
        let (n, ao, tex, ids) = busy_buffers(360, 180);
        let rotation = Quat::from_rotation_y(0.4) * Quat::from_rotation_x(-0.2);
        let peak = m.image().data.iter().cloned().fold(0.0f32, f32::max);
        let plain_mod = Modulation::default();
        let textured = Modulation { ao: Some(ao.view()), high_texture: Some(tex.view()), ..Default::default() };
        for modulation in [plain_mod, textured] {
            let run =
                |lookup| render_with(n.view(), Some(ids.view()), &materials, rotation, &modulation, lookup).unwrap();
            let (exact, re) = run(Lookup::Exact);
            let (table, rt) = run(Lookup::Table(512));
            assert_eq!(re, rt);
            assert_eq!(re.shaded, 360 * 180);
            // Behind the sphere (n_z < −0.9, 2 % of these normals) the warp turns a small cap
            // about −z into a circle: the exact shading jumps there and a table cannot follow.
            let diff: Vec<f32> = (0..exact.data.len())
                .filter(|i| n.data[i / 3 * 3 + 2] >= -0.9 * 0.8)
                .map(|i| (exact.data[i] - table.data[i]).abs())
                .collect();
            let worst = diff.iter().cloned().fold(0.0f32, f32::max);
            let mean = diff.iter().sum::<f32>() / diff.len() as f32;
            // Measured on this buffer at 512² texels: worst 0.54 % of the peak, mean 0.001 %.
            assert!(worst < 0.015 * peak && mean < 1e-4 * peak, "table against exact: worst {worst}, mean {mean}");
        }
    }

    #[test]
    fn tables_built_once_render_what_a_table_lookup_renders() {
        let m = matcap_of(64, plastic);
        let d = decompose(&m, &DecomposeOptions::default()).unwrap();
        let material = unedited(&d).unwrap();
        let (n, ao, _, _) = busy_buffers(90, 45);
        let rotation = Quat::from_rotation_z(0.3);
        let modulation = Modulation { ao: Some(ao.view()), ..Default::default() };
        let (direct, _) =
            render_with(n.view(), None, &[(0.0, &material)], rotation, &modulation, Lookup::Table(128)).unwrap();
        let table = ShadingTable::build(&material, rotation.inverse(), 128, false);
        let (cached, _) = render_tables(n.view(), None, &[(0.0, &table)], &modulation).unwrap();
        assert_eq!(direct.data, cached.data);
        assert!(!table.is_split() && table.side() == 128);
    }

    #[test]
    fn rotating_a_mirror_matcaps_lighting_matches_the_rotated_mirror() {
        // A mirror sphere of a smooth environment; both components as mirrors (ν = 0, μ = 1),
        // so rotating the maps is rotating the environment.
        let env = |w: Vec3| Vec3::new(0.5 + 0.4 * w.x, 0.5 + 0.4 * w.y * w.y, 0.3 + 0.3 * w.z);
        let size = 160;
        let m = matcap_of(size, |n| env(2.0 * n.z * n - Vec3::Z));
        let opts = DecomposeOptions { variances: [Some(0.0), Some(0.0)], ..Default::default() };
        let d = decompose(&m, &opts).unwrap();
        let material = unedited(&d).unwrap();
        let rotation = Quat::from_rotation_y(30f32.to_radians());
        let normals = sphere_normals(size);
        let (out, _) = render(normals.view(), None, &[(0.0, &material)], rotation, &Modulation::default()).unwrap();
        let truth = matcap_of(size, |n| env(rotation.inverse() * (2.0 * n.z * n - Vec3::Z)));
        // Directions within 30° of straight behind the sphere are seen only by its last
        // pixels before the rim (the mirror squeezes them there): compare the rest.
        let mut worst = 0.0f32;
        for y in 0..size {
            for x in 0..size {
                let Some(n) = pixel_normal(size, x, y) else { continue };
                let w = rotation.inverse() * (2.0 * n.z * n - Vec3::Z);
                if n.z.acos() < 75f32.to_radians() && w.z > -(150f32.to_radians().cos().abs()) {
                    let o = Vec3::from_slice(&out.data[(y * size + x) * 3..][..3]);
                    worst = worst.max((o - truth.pixel(x, y)).abs().max_element());
                }
            }
        }
        assert!(worst < 0.01, "rotated lighting against the rotated mirror: {worst}");
        let unrotated = worst_on_sphere(size, &out, &m, 75f32.to_radians());
        assert!(unrotated > 0.1, "the rotation changed the image: {unrotated}");
    }

    #[test]
    fn rougher_lowers_and_widens_the_highlight_and_shinier_only_warps() {
        let size = 128;
        let m = matcap_of(size, plastic);
        let d = decompose(&m, &DecomposeOptions::default()).unwrap();
        let base = prepare(&d.high, &ComponentEdit::default(), "high").unwrap();
        let rough = prepare(&d.high, &ComponentEdit { variance_change: 0.05, ..Default::default() }, "high").unwrap();
        assert!(
            rough.map.slope < base.map.slope,
            "rougher flattens the warp: {} vs {}",
            rough.map.slope,
            base.map.slope
        );
        let peak = |c: &PreparedComponent| c.map.map.texels().iter().map(|t| t.max_element()).fold(0.0f32, f32::max);
        assert!(peak(&rough) < 0.8 * peak(&base), "blurred peak {} against {}", peak(&rough), peak(&base));
        let shiny = prepare(&d.high, &ComponentEdit { variance_change: -1.0, ..Default::default() }, "high").unwrap();
        assert_eq!(shiny.map.slope, 1.0, "ν clamps at 0: a mirror's slope");
        assert_eq!(shiny.map.map, base.map.map, "a shinier look cannot sharpen the map");
    }

    #[test]
    fn the_tabulated_warp_matches_the_exact_one() {
        for slope in [0.0f32, 0.3, 0.7, 1.0] {
            let t = WarpTable::new(slope);
            let mut worst = 0.0f32;
            for k in 0..4000 {
                let z = -0.9 + 1.9 * k as f32 / 3999.0;
                let phi = k as f32 * 0.37;
                let s = (1.0 - z * z).max(0.0).sqrt();
                let n = Vec3::new(s * phi.cos(), s * phi.sin(), z);
                worst = worst.max((t.at(n, slope) - warp(n, slope)).abs().max_element());
            }
            let bound = if slope == 0.0 || slope == 1.0 { 2e-6 } else { 2e-5 };
            assert!(worst < bound, "slope {slope}: {worst}");
        }
    }

    #[test]
    fn colour_edits_follow_hsv() {
        let red = Vec3::new(0.8, 0.1, 0.1);
        let green = hsv_edit(red, 120.0, 1.0, 1.0);
        assert!((green - Vec3::new(0.1, 0.8, 0.1)).abs().max_element() < 1e-5, "{green}");
        let grey = hsv_edit(red, 0.0, 0.0, 0.5);
        assert!((grey - Vec3::splat(0.4)).abs().max_element() < 1e-6, "{grey}");
        assert!((hsv_edit(red, 360.0, 1.0, 1.0) - red).abs().max_element() < 1e-6);
    }

    #[test]
    fn the_silhouette_term_is_the_hermite_of_figure_4_2() {
        let s = Silhouette { theta0: 40f32.to_radians(), alpha1: 0.5, m1: 0.0 };
        assert_eq!(s.at(0.3), 0.0);
        assert!((s.at(std::f32::consts::FRAC_PI_2) - 0.5).abs() < 1e-6);
        let mid = s.at((40f32.to_radians() + std::f32::consts::FRAC_PI_2) / 2.0);
        assert!((mid - 0.25).abs() < 1e-5, "smoothstep midpoint: {mid}");
        let e = prepare_check(Silhouette { theta0: 2.0, alpha1: 0.1, m1: 0.0 });
        assert!(e.contains("θ0"), "{e}");
    }

    fn prepare_check(s: Silhouette) -> String {
        let m = matcap_of(32, plastic);
        let d = decompose(&m, &DecomposeOptions::default()).unwrap();
        prepare(&d.low, &ComponentEdit { silhouette: Some(s), ..Default::default() }, "low").unwrap_err().to_string()
    }

    #[test]
    fn each_id_gets_its_material_and_unknown_ids_are_left_black() {
        let size = 64;
        let a = unedited(&decompose(&matcap_of(size, plastic), &DecomposeOptions::default()).unwrap()).unwrap();
        let b =
            unedited(&decompose(&matcap_of(size, |n| Vec3::splat(0.5) * n.z), &DecomposeOptions::default()).unwrap())
                .unwrap();
        let normals = Image::from_vec("normals", [0.0, 0.0, 1.0].repeat(3), 3, 1, 3).unwrap();
        let ids = Image::from_vec("ids", vec![1.0, 2.0, 7.0], 3, 1, 1).unwrap();
        let (out, report) =
            render(normals.view(), Some(ids.view()), &[(1.0, &a), (2.0, &b)], Quat::IDENTITY, &Modulation::default())
                .unwrap();
        assert_eq!(report, RenderReport { shaded: 2, skipped: 1 });
        assert_ne!(&out.data[0..3], &out.data[3..6]);
        assert_eq!(&out.data[6..9], &[0.0; 3]);
        let e = render(
            normals.view(),
            Some(Image::filled(2, 1, 1, 1.0).view()),
            &[(1.0, &a)],
            Quat::IDENTITY,
            &Modulation::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("ids"), "{e}");
    }

    #[test]
    fn a_painted_light_appears_where_it_was_painted() {
        let size = 96;
        let m = matcap_of(size, |n| Vec3::splat(0.3) * n.dot(light()).max(0.0) + Vec3::splat(0.05));
        let mut d = decompose(&m, &DecomposeOptions { variances: [None, Some(0.002)], ..Default::default() }).unwrap();
        let at = Vec3::new(0.5, -0.3, 0.81).normalize();
        paint_light(&mut d.high, at, 0.05, Vec3::ONE).unwrap();
        let material = unedited(&d).unwrap();
        let normals = Image::from_vec("normals", [at.to_array(), (-at).to_array()].concat(), 2, 1, 3).unwrap();
        let (out, _) =
            render(normals.view(), None, &[(0.0, &material)], Quat::IDENTITY, &Modulation::default()).unwrap();
        assert!(out.data[0] > 0.9, "the light's peak at the painted normal: {}", out.data[0]);
        assert!(paint_light(&mut d.high, Vec3::ZERO, 0.05, Vec3::ONE).is_err());
    }
}
