//! Partial reconstruction of a reflection environment (thesis 5.1.2, Eq. 5.2).
//!
//! # Polygons
//!
//! Every pixel of the object gets its reflected view vector `r = 2(n·v)n − v` and its
//! *rectified normal* `n' = (r + z)/|r + z|` (so `r = reflect(z, n')`, DESIGN.md). Two
//! neighbouring pixels (sides and diagonals of a 2×2 block) are *smoothly connected* when
//! their normals differ by at most [`PartialOptions::max_normal_step`] and, with a depth
//! pass, their depths by at most [`PartialOptions::max_depth_step`] relative. A smooth
//! patch is a region of smoothly connected pixels; within it:
//!
//! - a 2×2 block whose four sides are smooth is a spherical quad through the rectified
//!   normals of its corners;
//! - otherwise (at a patch border) each three-corner block whose two sides and diagonal are
//!   smooth is a spherical triangle.
//!
//! A corner makes its polygons unusable when it is reflection-occluded (αR below
//! [`PartialOptions::min_reflection_visibility`]: its shading comes from the scene, not the
//! environment), when its normal is an antialiased edge sample (shorter than
//! `min_normal_length`), when its reflection shading is unknown, or when `r ≈ −z`
//! (|r + z| < [`SILHOUETTE_EPSILON`]): there the rectified normal is undefined — a grazing
//! silhouette sample — and the pixel is counted in [`PartialReport::silhouette_pixels`]
//! instead of producing a NaN.
//!
//! # The map
//!
//! A texel in direction `r` takes, over the unoccluded polygons `k` containing its rectified
//! direction `n'(r)`,
//!
//! ```text
//! R(r) = Σ_k w_k Σ_j λ_j^k R0(x_j) / Σ_k w_k,     w_k = (1 − θ_k/π)^η          (Eq. 5.2)
//! ```
//!
//! with `θ_k` the largest angle between two corners of polygon `k` (in rectified space) and
//! `η` = [`PartialOptions::eta`] (200). The interpolation weights `λ` are, for a triangle,
//! the normalized spherical barycentric coordinates of `n'` (`n' = Σ λ_j n'_j` scaled to
//! `Σ λ_j = 1`; Langer et al. 2006, Eq. 2), and for a quad the bilinear coordinates of `n'`
//! in the gnomonic projection about the quad's centre — the spherical counterpart of the
//! bilinear interpolation inside the image of the thesis' Figure 5.3. A second map holds the
//! image position `Σ λ_j x_j` blended the same way (it drives the seam blur of
//! `regularize`).
//!
//! Polygons larger than [`PartialOptions::max_polygon_angle`] are dropped: their weight is
//! below 1e-19 of a pixel-sized polygon's and the gnomonic projection they need degrades.
//!
//! # Rasterization
//!
//! The front-face coordinates of a reflection direction are exactly the gnomonic
//! coordinates `g = (n'_x, n'_y)/n'_z` of its rectified normal, and the back-face ones are
//! their inversion `g/|g|²` (see `map`). A spherical polygon is therefore a straight-edged
//! polygon in front-face coordinates: its texel bounds are the box of its corners there;
//! on the back face, the box of the image of that polygon's annular sector. Polygons are
//! binned into tiles of [`TILE`]² texels and the tiles are filled in parallel, each visiting
//! its polygons in pixel order, so the map is the same whatever the thread count.

use super::map::{Face, MapGeometry, SphereMap};
use crate::core::camera::reflect_view;
use crate::core::error::{Error, Result};
use crate::core::frame::{FrameInputs, WeightRow};
use glam::{DVec2, DVec3, Vec2, Vec3};
use rayon::prelude::*;

/// Below this |r + z| the rectified normal of a pixel is undefined (r ≈ −z, a grazing
/// silhouette sample): the pixel forms no polygon.
pub const SILHOUETTE_EPSILON: f32 = 1e-3;

/// Texels per side of the tiles filled in parallel.
pub const TILE: usize = 32;

/// Options of [`partial_reconstruction`].
#[derive(Debug, Clone, PartialEq)]
pub struct PartialOptions {
    /// Largest angle (radians) between the normals of two connected pixels; a larger step
    /// is a crease and splits patches. Default 30°.
    pub max_normal_step: f32,
    /// Largest relative depth difference `|z_a − z_b| / min(z_a, z_b)` between connected
    /// pixels; a larger jump is an occluding contour. Default 0.05. Only used with a depth
    /// pass.
    pub max_depth_step: f32,
    /// Exponent η of the polygon weight `(1 − θ/π)^η`. Default 200 (the thesis).
    pub eta: f32,
    /// Corners with reflection occlusion αR below this drop their polygons. Default 0.5.
    pub min_reflection_visibility: f32,
    /// Normals shorter than this (antialiased edge samples) drop their polygons. Default 0.9.
    pub min_normal_length: f32,
    /// Polygons whose largest corner-to-corner angle exceeds this (radians) are dropped.
    /// Default 0.2π.
    pub max_polygon_angle: f32,
}

impl Default for PartialOptions {
    fn default() -> Self {
        PartialOptions {
            max_normal_step: 30f32.to_radians(),
            max_depth_step: 0.05,
            eta: 200.0,
            min_reflection_visibility: 0.5,
            min_normal_length: 0.9,
            max_polygon_angle: 0.2 * std::f32::consts::PI,
        }
    }
}

impl PartialOptions {
    pub fn validate(&self) -> Result<()> {
        let angle = |name: &str, a: f32| -> Result<()> {
            if !(a.is_finite() && a > 0.0 && a <= std::f32::consts::PI) {
                return Err(Error::invalid_parameter(name, format!("{a} must be an angle in (0, π] radians")));
            }
            Ok(())
        };
        angle("max_normal_step", self.max_normal_step)?;
        angle("max_polygon_angle", self.max_polygon_angle)?;
        if !(self.max_depth_step.is_finite() && self.max_depth_step > 0.0) {
            return Err(Error::invalid_parameter("max_depth_step", "must be finite and > 0"));
        }
        if !(self.eta.is_finite() && self.eta >= 0.0) {
            return Err(Error::invalid_parameter("eta", "must be finite and ≥ 0"));
        }
        for (name, v) in [
            ("min_reflection_visibility", self.min_reflection_visibility),
            ("min_normal_length", self.min_normal_length),
        ] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return Err(Error::invalid_parameter(name, format!("{v} must be in [0, 1]")));
            }
        }
        Ok(())
    }
}

/// One object's reflection samples on the pixel grid, inside its bounding box.
#[derive(Debug, Clone)]
pub struct ObjectPixels {
    /// Bounding box origin in the frame and size.
    pub x0: usize,
    pub y0: usize,
    pub width: usize,
    pub height: usize,
    /// Per pixel of the box, row-major: the rectified normal, or `None` where the pixel
    /// cannot be a polygon corner.
    pub rectified: Vec<Option<Vec3>>,
    /// Camera-space unit normal (zero where not a corner).
    pub normal: Vec<Vec3>,
    /// Albedo-free reflection shading R0 (or R0 / specular colour).
    pub value: Vec<Vec3>,
    /// Depth (1 where there is no depth pass).
    pub depth: Vec<f32>,
    pub report: PartialReport,
}

/// What partial reconstruction found.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PartialReport {
    /// Pixels of the object (valid normal and id).
    pub pixels: usize,
    /// Pixels usable as polygon corners.
    pub corners: usize,
    /// Pixels dropped because αR < the visibility threshold.
    pub occluded_pixels: usize,
    /// Pixels dropped because r ≈ −z.
    pub silhouette_pixels: usize,
    /// Pixels dropped as antialiased edges or for unknown shading.
    pub edge_pixels: usize,
    /// Polygons rasterized (quads + triangles).
    pub quads: usize,
    pub triangles: usize,
    /// Polygons dropped as larger than the size limit.
    pub oversized_polygons: usize,
    /// Owned texels that received a value.
    pub known_texels: usize,
    /// Owned texels of the map.
    pub owned_texels: usize,
}

/// The result of partial reconstruction: values and image positions at known texels.
#[derive(Debug, Clone)]
pub struct PartialMap {
    /// R at known texels (zero elsewhere; ghosts not updated).
    pub values: SphereMap<Vec3>,
    /// Image position (pixels, frame coordinates of pixel centres) at known texels.
    pub positions: SphereMap<Vec2>,
    /// Per texel: whether a polygon covered it.
    pub known: Vec<bool>,
    pub report: PartialReport,
}

/// Gathers the reflection samples of the pixels with id `id` (as
/// [`crate::core::frame::canonical_id`] gives it). Returns `None` when the frame has no
/// reflection pass or the id has no pixel.
pub fn gather_object(frame: &FrameInputs, id: f32, opts: &PartialOptions) -> Result<Option<ObjectPixels>> {
    frame.validate()?;
    opts.validate()?;
    let Some(reflection) = frame.reflection.as_ref() else { return Ok(None) };
    let decoder = frame.normal_decoder();
    let (w, h) = (frame.width(), frame.height());
    // Bounding box of the id.
    let boxes: Vec<Option<(usize, usize)>> = (0..h)
        .into_par_iter()
        .map(|y| {
            let ids = frame.id_row(y);
            let mut span: Option<(usize, usize)> = None;
            for x in 0..w {
                if ids.at(x).is_some_and(|v| v.to_bits() == id.to_bits())
                    && decoder.decode(frame.normal.pixel(x, y)).is_ok()
                {
                    span = Some(span.map_or((x, x), |(a, _)| (a, x)));
                }
            }
            span
        })
        .collect();
    let rows: Vec<usize> = (0..h).filter(|&y| boxes[y].is_some()).collect();
    let (Some(&y0), Some(&y1)) = (rows.first(), rows.last()) else { return Ok(None) };
    let x0 = rows.iter().map(|&y| boxes[y].unwrap().0).min().unwrap();
    let x1 = rows.iter().map(|&y| boxes[y].unwrap().1).max().unwrap();
    let (bw, bh) = (x1 - x0 + 1, y1 - y0 + 1);
    let views = frame.view_vectors();
    let min_vis = opts.min_reflection_visibility;
    let min_len = opts.min_normal_length;

    type Row = (Vec<Option<Vec3>>, Vec<Vec3>, Vec<Vec3>, Vec<f32>, PartialReport);
    let rows: Vec<Row> = (y0..=y1)
        .into_par_iter()
        .map(|y| {
            let mut rect = vec![None; bw];
            let mut normal = vec![Vec3::ZERO; bw];
            let mut value = vec![Vec3::ZERO; bw];
            let mut depth = vec![1.0f32; bw];
            let mut rep = PartialReport::default();
            let ids = frame.id_row(y);
            let occ = WeightRow::of(&frame.reflection_occlusion, y);
            let shading = reflection.row(y);
            let depth_row = frame.depth.as_ref().map(|d| crate::core::frame::Channels::of(d, y));
            for k in 0..bw {
                let x = x0 + k;
                if ids.at(x).is_none_or(|v| v.to_bits() != id.to_bits()) {
                    continue;
                }
                let Ok((n, len)) = decoder.decode(frame.normal.pixel(x, y)) else { continue };
                rep.pixels += 1;
                if let Some(d) = &depth_row {
                    let z = d.first(x);
                    depth[k] = if z.is_finite() && z > 0.0 { z } else { f32::NAN };
                }
                if len < min_len {
                    rep.edge_pixels += 1;
                    continue;
                }
                if occ.at(x) < min_vis {
                    rep.occluded_pixels += 1;
                    continue;
                }
                let Some(l) = shading.light(x) else {
                    rep.edge_pixels += 1;
                    continue;
                };
                let r = reflect_view(n, views.at(x, y));
                let rz = r + Vec3::Z;
                let len_rz = rz.length();
                if len_rz.is_nan() || len_rz < SILHOUETTE_EPSILON {
                    rep.silhouette_pixels += 1;
                    continue;
                }
                rep.corners += 1;
                rect[k] = Some(rz / len_rz);
                normal[k] = n;
                value[k] = l;
            }
            (rect, normal, value, depth, rep)
        })
        .collect();
    let mut out = ObjectPixels {
        x0,
        y0,
        width: bw,
        height: bh,
        rectified: Vec::with_capacity(bw * bh),
        normal: Vec::with_capacity(bw * bh),
        value: Vec::with_capacity(bw * bh),
        depth: Vec::with_capacity(bw * bh),
        report: PartialReport::default(),
    };
    for (r, n, v, d, rep) in rows {
        out.rectified.extend(r);
        out.normal.extend(n);
        out.value.extend(v);
        out.depth.extend(d);
        out.report.pixels += rep.pixels;
        out.report.corners += rep.corners;
        out.report.occluded_pixels += rep.occluded_pixels;
        out.report.silhouette_pixels += rep.silhouette_pixels;
        out.report.edge_pixels += rep.edge_pixels;
    }
    Ok(Some(out))
}

/// Corner offsets of a 2×2 block in winding order: (0,0), (1,0), (1,1), (0,1).
const CORNERS: [(usize, usize); 4] = [(0, 0), (1, 0), (1, 1), (0, 1)];

/// A polygon of the pixel grid: block origin (in the object's box) and which corners it
/// uses (`omit` = 4 for a quad, else the corner left out of a triangle).
#[derive(Debug, Clone, Copy)]
struct PolygonRef {
    x: u32,
    y: u32,
    omit: u8,
}

/// A polygon ready for containment tests, in the gnomonic projection about its centre.
struct Polygon {
    /// Corner pixel indices (in the object's box) and their count (3 or 4).
    corners: [usize; 4],
    count: usize,
    centre: DVec3,
    e1: DVec3,
    e2: DVec3,
    /// Corners in the tangent plane.
    plane: [DVec2; 4],
    /// Corner rectified normals · centre (for spherical barycentric coordinates).
    corner_dot: [f64; 4],
    weight: f64,
    /// Front-face coordinates of the corners (gnomonic about z).
    g: [DVec2; 4],
}

struct Smoothness<'a> {
    px: &'a ObjectPixels,
    cos_step: f32,
    depth_step: f32,
}

impl Smoothness<'_> {
    #[inline]
    fn connected(&self, a: usize, b: usize) -> bool {
        let p = self.px;
        if p.rectified[a].is_none() || p.rectified[b].is_none() {
            return false;
        }
        if p.normal[a].dot(p.normal[b]) < self.cos_step {
            return false;
        }
        let (za, zb) = (p.depth[a], p.depth[b]);
        // NaN depths (invalid samples) never connect.
        (za - zb).abs() <= self.depth_step * za.min(zb)
    }
}

/// Lists the polygons of the object, in pixel order.
fn polygons(px: &ObjectPixels, opts: &PartialOptions) -> Vec<PolygonRef> {
    let s = Smoothness { px, cos_step: opts.max_normal_step.cos(), depth_step: opts.max_depth_step };
    let w = px.width;
    if px.width < 2 || px.height < 2 {
        return Vec::new();
    }
    (0..px.height - 1)
        .into_par_iter()
        .flat_map_iter(|y| {
            let s = &s;
            (0..w - 1).flat_map(move |x| {
                let idx = CORNERS.map(|(dx, dy)| (y + dy) * w + x + dx);
                let side = [0, 1, 2, 3].map(|k| s.connected(idx[k], idx[(k + 1) % 4]));
                let mut out: Vec<PolygonRef> = Vec::new();
                if side.iter().all(|&b| b) {
                    out.push(PolygonRef { x: x as u32, y: y as u32, omit: 4 });
                } else {
                    for omit in 0..4 {
                        // The triangle of the three other corners: the two sides that do not
                        // touch `omit` and the diagonal opposite it.
                        let (a, b, c) = ((omit + 1) % 4, (omit + 2) % 4, (omit + 3) % 4);
                        if side[a] && side[b] && s.connected(idx[a], idx[c]) {
                            out.push(PolygonRef { x: x as u32, y: y as u32, omit: omit as u8 });
                        }
                    }
                }
                out
            })
        })
        .collect()
}

/// Largest angle between two unit vectors of the set.
fn largest_angle(v: &[DVec3]) -> f64 {
    let mut min_dot = 1.0f64;
    for i in 0..v.len() {
        for j in i + 1..v.len() {
            min_dot = min_dot.min(v[i].dot(v[j]));
        }
    }
    min_dot.clamp(-1.0, 1.0).acos()
}

/// Corner pixel indices (in the object's box) of a polygon and their count (3 or 4).
#[inline]
fn corner_indices(px: &ObjectPixels, p: PolygonRef) -> ([usize; 4], usize) {
    let w = px.width;
    let mut corners = [0usize; 4];
    let mut count = 0;
    for (k, (dx, dy)) in CORNERS.iter().enumerate() {
        if k as u8 != p.omit {
            corners[count] = (p.y as usize + dy) * w + p.x as usize + dx;
            count += 1;
        }
    }
    (corners, count)
}

/// The front-face (gnomonic) coordinates of a polygon's corners, or `None` when the polygon
/// is larger than `cos_max` allows (the smallest dot product between two corners' rectified
/// normals is below it).
#[inline]
fn corner_points(px: &ObjectPixels, corners: &[usize], cos_max: f32) -> Option<[DVec2; 4]> {
    let mut n = [Vec3::ZERO; 4];
    for (k, &c) in corners.iter().enumerate() {
        n[k] = px.rectified[c]?;
    }
    let n = &n[..corners.len()];
    for i in 0..n.len() {
        for j in i + 1..n.len() {
            if n[i].dot(n[j]) < cos_max {
                return None;
            }
        }
    }
    let mut g = [DVec2::ZERO; 4];
    for (k, v) in n.iter().enumerate() {
        g[k] = DVec2::new(v.x as f64, v.y as f64) / v.z as f64;
    }
    Some(g)
}

impl Polygon {
    fn new(px: &ObjectPixels, p: PolygonRef, opts: &PartialOptions) -> Option<Polygon> {
        let (corners, count) = corner_indices(px, p);
        let mut n = [DVec3::ZERO; 4];
        for k in 0..count {
            n[k] = px.rectified[corners[k]]?.as_dvec3().normalize();
        }
        let theta = largest_angle(&n[..count]);
        if theta > opts.max_polygon_angle as f64 {
            return None;
        }
        let centre = n[..count].iter().copied().sum::<DVec3>().normalize();
        let e1 = centre.any_orthonormal_vector();
        let e2 = centre.cross(e1);
        let mut plane = [DVec2::ZERO; 4];
        let mut corner_dot = [1.0; 4];
        let mut g = [DVec2::ZERO; 4];
        for k in 0..count {
            let d = n[k].dot(centre);
            corner_dot[k] = d;
            plane[k] = DVec2::new(n[k].dot(e1), n[k].dot(e2)) / d;
            g[k] = DVec2::new(n[k].x, n[k].y) / n[k].z;
        }
        let weight = (1.0 - theta / std::f64::consts::PI).powf(opts.eta as f64);
        Some(Polygon { corners, count, centre, e1, e2, plane, corner_dot, weight, g })
    }

    /// Interpolation weights of the corners at rectified direction `p`, or `None` if `p` is
    /// outside the polygon.
    #[inline]
    fn coordinates(&self, p: DVec3) -> Option<[f64; 4]> {
        let d = p.dot(self.centre);
        if d <= 0.0 {
            return None;
        }
        let q = DVec2::new(p.dot(self.e1), p.dot(self.e2)) / d;
        if self.count == 3 {
            let [a, b, c, _] = self.plane;
            let area = (b - a).perp_dot(c - a);
            if area.abs() < 1e-18 {
                return None;
            }
            let mu = [(b - q).perp_dot(c - q) / area, (c - q).perp_dot(a - q) / area, (a - q).perp_dot(b - q) / area];
            if mu.iter().any(|&m| m < 0.0) {
                return None;
            }
            // Planar barycentrics in the gnomonic plane → normalized spherical ones.
            let l = [mu[0] / self.corner_dot[0], mu[1] / self.corner_dot[1], mu[2] / self.corner_dot[2]];
            let s = l[0] + l[1] + l[2];
            Some([l[0] / s, l[1] / s, l[2] / s, 0.0])
        } else {
            let (s, t) = inverse_bilinear(self.plane, q)?;
            Some([(1.0 - s) * (1.0 - t), s * (1.0 - t), s * t, (1.0 - s) * t])
        }
    }

    /// Texel bounds of the polygon on `face` (see [`texel_bounds`]).
    #[inline]
    fn texel_bounds(&self, g: &MapGeometry, face: Face) -> Option<(usize, usize, usize, usize)> {
        texel_bounds(&self.g[..self.count], g, face)
    }
}

/// Bounds `(i0, j0, i1, j1)` (inclusive) of the texels of `face` whose centres can lie in
/// the polygon with front-face corners `pts`, or `None` if there is none. The polygon lies
/// in the convex hull of its corners on the front face (its edges are straight there) and in
/// the image of their annular sector on the back face.
fn texel_bounds(pts: &[DVec2], g: &MapGeometry, face: Face) -> Option<(usize, usize, usize, usize)> {
    {
        let (lo, hi) = match face {
            Face::Front => {
                let lo = pts.iter().fold(DVec2::splat(f64::INFINITY), |a, &b| a.min(b));
                let hi = pts.iter().fold(DVec2::splat(f64::NEG_INFINITY), |a, &b| a.max(b));
                if lo.x > 1.0 || lo.y > 1.0 || hi.x < -1.0 || hi.y < -1.0 {
                    return None;
                }
                (lo, hi)
            }
            Face::Back => {
                let r_max = pts.iter().map(|p| p.length()).fold(0.0, f64::max);
                if r_max < 1.0 {
                    return None;
                }
                // Inversion w = g/|g|² maps each straight edge to a circle arc through the
                // origin, of radius 1/(2δ) with δ ≤ r_max the edge line's distance to the
                // origin; an arc shorter than a half circle leaves its chord c by at most
                // the sagitta c²/(2R) = c²·δ ≤ c²·r_max. For small polygons (all of them
                // but a few at grazing angles) the box of the inverted corners padded by
                // that is tight and cheap.
                let mut w = [DVec2::ZERO; 4];
                for (k, p) in pts.iter().enumerate() {
                    w[k] = *p / p.length_squared();
                }
                let w = &w[..pts.len()];
                let chord = (0..w.len()).map(|k| (w[(k + 1) % w.len()] - w[k]).length()).fold(0.0, f64::max);
                if chord.is_finite() && chord * r_max < 0.1 {
                    let pad = chord * chord * r_max;
                    let lo = w.iter().fold(DVec2::splat(f64::INFINITY), |a, &b| a.min(b)) - DVec2::splat(pad);
                    let hi = w.iter().fold(DVec2::splat(f64::NEG_INFINITY), |a, &b| a.max(b)) + DVec2::splat(pad);
                    return texel_range(g, lo, hi);
                }
                let r_min = distance_to_polygon(pts);
                if r_min <= 1e-12 {
                    // The polygon contains r = z: it covers the whole back face's
                    // neighbourhood of the seam only if huge, which the size limit excludes.
                    return None;
                }
                // The inverted polygon lies in the annular sector of radii
                // [1/r_max, 1/r_min] and the corners' angular span (the polygon does not
                // contain the origin, so it subtends less than π).
                let a0 = pts[0].y.atan2(pts[0].x);
                let (mut lo_a, mut hi_a) = (0.0f64, 0.0f64);
                for p in &pts[1..] {
                    let mut a = p.y.atan2(p.x) - a0;
                    if a > std::f64::consts::PI {
                        a -= std::f64::consts::TAU;
                    } else if a < -std::f64::consts::PI {
                        a += std::f64::consts::TAU;
                    }
                    lo_a = lo_a.min(a);
                    hi_a = hi_a.max(a);
                }
                let (lo_a, hi_a) = (a0 + lo_a, a0 + hi_a);
                let (r0, r1) = (1.0 / r_max, (1.0 / r_min).min(2.0));
                let mut lo = DVec2::splat(f64::INFINITY);
                let mut hi = DVec2::splat(f64::NEG_INFINITY);
                let mut add = |a: f64, r: f64| {
                    let p = DVec2::new(a.cos(), a.sin()) * r;
                    lo = lo.min(p);
                    hi = hi.max(p);
                };
                for a in [lo_a, hi_a] {
                    add(a, r0);
                    add(a, r1);
                }
                let quarter = std::f64::consts::FRAC_PI_2;
                let mut k = (lo_a / quarter).ceil();
                while k * quarter <= hi_a {
                    add(k * quarter, r1);
                    k += 1.0;
                }
                (lo, hi)
            }
        };
        texel_range(g, lo, hi)
    }
}

/// Texels of a face whose centres lie in the face-coordinate box `[lo, hi]`, as inclusive
/// bounds `(i0, j0, i1, j1)`, or `None` if there is none.
#[inline]
fn texel_range(g: &MapGeometry, lo: DVec2, hi: DVec2) -> Option<(usize, usize, usize, usize)> {
    {
        // uv → texel coordinates (v points up, rows down); texel (i, j)'s centre is at
        // (i, j). A margin of 1e-3 texel keeps centres on the boundary.
        let h = g.spacing() as f64;
        let c = g.size() as f64 * 0.5 - 0.5;
        let max = (g.size() - 1) as f64;
        const EDGE: f64 = 1e-3;
        let x0 = (lo.x / h + c - EDGE).ceil().max(0.0);
        let x1 = (hi.x / h + c + EDGE).floor().min(max);
        let y0 = (c - hi.y / h - EDGE).ceil().max(0.0);
        let y1 = (c - lo.y / h + EDGE).floor().min(max);
        // Written so that NaN bounds give no texel.
        if !(x0 <= x1 && y0 <= y1) {
            return None;
        }
        Some((x0 as usize, y0 as usize, x1 as usize, y1 as usize))
    }
}

/// Distance from the origin to a polygon given by its corners (0 if it contains the
/// origin); the polygon is taken as the convex hull of the corners for the inside test,
/// which is conservative.
fn distance_to_polygon(pts: &[DVec2]) -> f64 {
    let n = pts.len();
    let mut inside_pos = true;
    let mut inside_neg = true;
    let mut best = f64::INFINITY;
    for k in 0..n {
        let (a, b) = (pts[k], pts[(k + 1) % n]);
        let c = a.perp_dot(b);
        inside_pos &= c >= 0.0;
        inside_neg &= c <= 0.0;
        let ab = b - a;
        let t = if ab.length_squared() > 0.0 { (-a.dot(ab) / ab.length_squared()).clamp(0.0, 1.0) } else { 0.0 };
        best = best.min((a + ab * t).length());
    }
    // Diagonals too, so that a non-convex (folded) quad is bounded by its hull.
    if n == 4 {
        for (a, b) in [(pts[0], pts[2]), (pts[1], pts[3])] {
            let ab = b - a;
            let t = if ab.length_squared() > 0.0 { (-a.dot(ab) / ab.length_squared()).clamp(0.0, 1.0) } else { 0.0 };
            best = best.min((a + ab * t).length());
        }
    }
    if inside_pos || inside_neg {
        0.0
    } else {
        best
    }
}

/// Bilinear coordinates `(s, t) ∈ [0,1]²` of `q` in the quad `p[0] (0,0), p[1] (1,0),
/// p[2] (1,1), p[3] (0,1)`, or `None` if `q` is outside it or the quad is degenerate.
pub(crate) fn inverse_bilinear(p: [DVec2; 4], q: DVec2) -> Option<(f64, f64)> {
    let e = p[1] - p[0];
    let f = p[3] - p[0];
    let g = p[0] - p[1] + p[2] - p[3];
    let h = q - p[0];
    let k2 = g.perp_dot(f);
    let k1 = e.perp_dot(f) + h.perp_dot(g);
    let k0 = h.perp_dot(e);
    let scale = e.length_squared().max(f.length_squared());
    if scale.is_nan() || scale <= 1e-30 {
        return None;
    }
    const TOL: f64 = 1e-9;
    let solve_s = |t: f64| -> Option<f64> {
        let den = e + g * t;
        let num = h - f * t;
        let s = if den.x.abs() >= den.y.abs() { num.x / den.x } else { num.y / den.y };
        s.is_finite().then_some(s)
    };
    let inside = |s: f64, t: f64| (-TOL..=1.0 + TOL).contains(&s) && (-TOL..=1.0 + TOL).contains(&t);
    let mut candidates = [None, None];
    if k2.abs() <= 1e-12 * scale {
        if k1.abs() <= 1e-15 * scale {
            return None;
        }
        candidates[0] = Some(-k0 / k1);
    } else {
        let disc = k1 * k1 - 4.0 * k0 * k2;
        if disc < 0.0 {
            return None;
        }
        let w = disc.sqrt();
        candidates[0] = Some((-k1 - w) / (2.0 * k2));
        candidates[1] = Some((-k1 + w) / (2.0 * k2));
    }
    for t in candidates.into_iter().flatten() {
        if let Some(s) = solve_s(t) {
            if inside(s, t) {
                return Some((s.clamp(0.0, 1.0), t.clamp(0.0, 1.0)));
            }
        }
    }
    None
}

/// Rectified direction of texel `(i, j)` of `face`: `normalize(g, 1)` with `g` the
/// gnomonic point of its reflection direction; `None` at the back pole (r = −z).
#[inline]
fn texel_rectified(g: &MapGeometry, face: Face, i: usize, j: usize) -> Option<DVec3> {
    let uv = g.uv(i, j).as_dvec2();
    let v = match face {
        Face::Front => DVec3::new(uv.x, uv.y, 1.0),
        Face::Back => DVec3::new(uv.x, uv.y, uv.length_squared()),
    };
    let len = v.length();
    (len > 1e-12).then(|| v / len)
}

/// Fills the map texels covered by the object's polygons (Eq. 5.2). `geometry` sets the
/// map size.
pub fn partial_reconstruction(px: &ObjectPixels, geometry: MapGeometry, opts: &PartialOptions) -> Result<PartialMap> {
    opts.validate()?;
    let refs = polygons(px, opts);
    let g = geometry;
    let tiles_per_side = g.size().div_ceil(TILE);
    let tiles_per_face = tiles_per_side * tiles_per_side;
    let cos_max = opts.max_polygon_angle.cos();
    // Bin polygons into tiles: (tile, polygon) pairs in polygon order.
    /// (tile, polygon) pairs of a chunk of polygons, and its quad, triangle and oversized
    /// counts.
    type Binned = (Vec<(u32, u32)>, usize, usize, usize);
    let binned: Vec<Binned> = refs
        .par_chunks(4096)
        .enumerate()
        .map(|(chunk, rs)| {
            let mut pairs = Vec::new();
            let (mut quads, mut tris, mut oversized) = (0, 0, 0);
            for (k, r) in rs.iter().enumerate() {
                let index = (chunk * 4096 + k) as u32;
                let (corners, count) = corner_indices(px, *r);
                let Some(pts) = corner_points(px, &corners[..count], cos_max) else {
                    oversized += 1;
                    continue;
                };
                if count == 4 {
                    quads += 1;
                } else {
                    tris += 1;
                }
                for face in Face::BOTH {
                    if let Some((i0, j0, i1, j1)) = texel_bounds(&pts[..count], &g, face) {
                        for tj in j0 / TILE..=j1 / TILE {
                            for ti in i0 / TILE..=i1 / TILE {
                                let tile = face as usize * tiles_per_face + tj * tiles_per_side + ti;
                                pairs.push((tile as u32, index));
                            }
                        }
                    }
                }
            }
            (pairs, quads, tris, oversized)
        })
        .collect();
    let mut report = px.report;
    let mut per_tile: Vec<Vec<u32>> = vec![Vec::new(); 2 * tiles_per_face];
    for (pairs, q, t, o) in binned {
        report.quads += q;
        report.triangles += t;
        report.oversized_polygons += o;
        for (tile, index) in pairs {
            per_tile[tile as usize].push(index);
        }
    }

    // Fill tiles in parallel; each returns its texels' (index, value, position).
    type Texels = Vec<(usize, Vec3, Vec2)>;
    let filled: Vec<Texels> = per_tile
        .par_iter()
        .enumerate()
        .map(|(tile, list)| {
            if list.is_empty() {
                return Vec::new();
            }
            let face = if tile < tiles_per_face { Face::Front } else { Face::Back };
            let t = tile % tiles_per_face;
            let (ti, tj) = (t % tiles_per_side, t / tiles_per_side);
            let (ti0, tj0) = (ti * TILE, tj * TILE);
            let (ti1, tj1) = ((ti0 + TILE).min(g.size()), (tj0 + TILE).min(g.size()));
            let tw = ti1 - ti0;
            // Per texel of the tile: Σw, Σw·R, Σw·x.
            let mut acc = vec![(0.0f64, DVec3::ZERO, DVec2::ZERO); tw * (tj1 - tj0)];
            for &index in list {
                let Some(poly) = Polygon::new(px, refs[index as usize], opts) else { continue };
                let Some((i0, j0, i1, j1)) = poly.texel_bounds(&g, face) else { continue };
                for j in j0.max(tj0)..=j1.min(tj1 - 1) {
                    for i in i0.max(ti0)..=i1.min(ti1 - 1) {
                        if !g.is_owned(i, j) {
                            continue;
                        }
                        let Some(p) = texel_rectified(&g, face, i, j) else { continue };
                        let Some(lambda) = poly.coordinates(p) else { continue };
                        let mut value = DVec3::ZERO;
                        let mut pos = DVec2::ZERO;
                        for (&c, &l) in poly.corners[..poly.count].iter().zip(&lambda) {
                            value += px.value[c].as_dvec3() * l;
                            let (cx, cy) = (c % px.width + px.x0, c / px.width + px.y0);
                            pos += DVec2::new(cx as f64 + 0.5, cy as f64 + 0.5) * l;
                        }
                        let a = &mut acc[(j - tj0) * tw + (i - ti0)];
                        a.0 += poly.weight;
                        a.1 += value * poly.weight;
                        a.2 += pos * poly.weight;
                    }
                }
            }
            let mut out = Vec::new();
            for (k, a) in acc.iter().enumerate() {
                if a.0 > 0.0 {
                    let (i, j) = (ti0 + k % tw, tj0 + k / tw);
                    out.push((g.index(face, i, j), (a.1 / a.0).as_vec3(), (a.2 / a.0).as_vec2()));
                }
            }
            out
        })
        .collect();

    let mut values = SphereMap::<Vec3>::new(g);
    let mut positions = SphereMap::<Vec2>::new(g);
    let mut known = vec![false; g.len()];
    for tile in filled {
        for (idx, v, p) in tile {
            values.texels_mut()[idx] = v;
            positions.texels_mut()[idx] = p;
            known[idx] = true;
            report.known_texels += 1;
        }
    }
    report.owned_texels = (0..g.len())
        .filter(|&k| {
            let (_, i, j) = g.texel(k);
            g.is_owned(i, j)
        })
        .count();
    Ok(PartialMap { values, positions, known, report })
}

/// Map size for an object covering `pixels` pixels: the power of two nearest below
/// `0.8·√pixels`, in [64, 1024]. A sphere of diameter D pixels maps the reflections of its
/// central disk of diameter ≈ 0.7·D onto the front face's unit disk, so this keeps about
/// one texel per pixel where the object is least curved (where Eq. 5.2 draws its values).
pub fn map_size_for_footprint(pixels: usize) -> usize {
    let target = 0.8 * (pixels as f64).sqrt();
    let mut size = 64;
    while size * 2 <= 1024 && (size * 2) as f64 <= target {
        size *= 2;
    }
    size
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_bilinear_round_trips() {
        let quads = [
            [DVec2::new(0.0, 0.0), DVec2::new(1.0, 0.0), DVec2::new(1.0, 1.0), DVec2::new(0.0, 1.0)],
            [DVec2::new(0.1, -0.2), DVec2::new(1.3, 0.1), DVec2::new(1.1, 0.9), DVec2::new(-0.2, 1.2)],
            [DVec2::new(0.0, 0.0), DVec2::new(2.0, 0.0), DVec2::new(1.2, 0.5), DVec2::new(0.8, 0.5)],
        ];
        for p in quads {
            for (s, t) in [(0.0, 0.0), (0.25, 0.5), (0.9, 0.1), (1.0, 1.0), (0.5, 0.5)] {
                let q = p[0] * (1.0 - s) * (1.0 - t) + p[1] * s * (1.0 - t) + p[2] * s * t + p[3] * (1.0 - s) * t;
                let (s2, t2) = inverse_bilinear(p, q).expect("inside");
                assert!((s2 - s).abs() < 1e-9 && (t2 - t).abs() < 1e-9, "{p:?} {s} {t} -> {s2} {t2}");
            }
            assert!(inverse_bilinear(p, DVec2::new(5.0, 5.0)).is_none());
        }
        // Degenerate quad: a segment.
        let seg = [DVec2::ZERO, DVec2::X, DVec2::X, DVec2::ZERO];
        assert!(inverse_bilinear(seg, DVec2::new(0.5, 0.1)).is_none());
    }

    #[test]
    fn triangle_coordinates_are_normalized_spherical_barycentrics() {
        let a = DVec3::new(0.1, 0.0, 1.0).normalize();
        let b = DVec3::new(0.0, 0.12, 1.0).normalize();
        let c = DVec3::new(-0.08, -0.05, 1.0).normalize();
        let px = ObjectPixels {
            x0: 0,
            y0: 0,
            width: 2,
            height: 2,
            rectified: vec![Some(a.as_vec3()), Some(b.as_vec3()), Some(c.as_vec3()), None],
            normal: vec![Vec3::Z; 4],
            value: vec![Vec3::ONE; 4],
            depth: vec![1.0; 4],
            report: PartialReport::default(),
        };
        // Leaving out corner 2, pixel (1, 1), leaves pixels (0,0), (1,0), (0,1): box indices
        // 0, 1, 2, that is a, b, c.
        let poly = Polygon::new(&px, PolygonRef { x: 0, y: 0, omit: 2 }, &PartialOptions::default()).unwrap();
        let l = [0.2, 0.5, 0.3];
        let p = (a * l[0] + b * l[1] + c * l[2]).normalize();
        let got = poly.coordinates(p).unwrap();
        // Normalized spherical barycentrics: solve p = Σ λ n_j, then scale to sum 1.
        let m = glam::DMat3::from_cols(a, b, c);
        let lam = m.inverse() * p;
        let lam = lam / (lam.x + lam.y + lam.z);
        for (g, e) in got.iter().zip([lam.x, lam.y, lam.z]) {
            assert!((g - e).abs() < 1e-6, "{got:?} vs {lam}");
        }
        assert!(poly.coordinates((a * 2.0 - b - c).normalize()).is_none());
    }

    #[test]
    fn footprint_sizes_are_powers_of_two_in_range() {
        assert_eq!(map_size_for_footprint(0), 64);
        assert_eq!(map_size_for_footprint(300), 64);
        assert_eq!(map_size_for_footprint(800_000), 512);
        assert_eq!(map_size_for_footprint(100_000_000), 1024);
    }

    /// An orthographic sphere of radius `radius` px reflecting `env`: its frame buffers.
    pub(crate) fn sphere_frame(size: usize, radius: f32, env: impl Fn(Vec3) -> Vec3) -> (Vec<f32>, Vec<f32>) {
        let mut normal = vec![0.0f32; size * size * 3];
        let mut refl = vec![0.0f32; size * size * 3];
        let c = size as f32 * 0.5;
        for y in 0..size {
            for x in 0..size {
                let (u, v) = ((x as f32 + 0.5 - c) / radius, (c - y as f32 - 0.5) / radius);
                let d = 1.0 - u * u - v * v;
                if d <= 0.0 {
                    continue;
                }
                let n = Vec3::new(u, v, d.sqrt());
                let r = reflect_view(n, Vec3::Z);
                let k = (y * size + x) * 3;
                normal[k..k + 3].copy_from_slice(&n.to_array());
                refl[k..k + 3].copy_from_slice(&env(r).to_array());
            }
        }
        (normal, refl)
    }

    #[test]
    fn a_sphere_reconstructs_its_environment_where_it_reflects_it() {
        use crate::core::frame::ShadingInput;
        use crate::core::image::ImageView;
        let env = |r: Vec3| Vec3::new(0.5 + 0.3 * r.x, 0.4 + 0.2 * r.y * r.z, 0.3 + 0.25 * r.z);
        let size = 160;
        let (normal, refl) = sphere_frame(size, 70.0, env);
        let white = vec![1.0f32; size * size * 3];
        let nv = ImageView::packed("normal", &normal, size, size, 3).unwrap();
        let rv = ImageView::packed("reflection", &refl, size, size, 3).unwrap();
        let wv = ImageView::packed("colour", &white, size, size, 3).unwrap();
        let mut frame = FrameInputs::new(rv, ShadingInput::Total { shading: rv, color: None }, nv);
        frame.reflection = Some(ShadingInput::Split { light: rv, color: wv });
        let opts = PartialOptions::default();
        let px = gather_object(&frame, 0.0, &opts).unwrap().unwrap();
        let g = MapGeometry::new(64).unwrap();
        let m = partial_reconstruction(&px, g, &opts).unwrap();
        let rep = m.report;
        assert!(rep.quads > 10_000 && rep.known_texels > 0, "{rep:?}");
        let mut worst = 0.0f32;
        let mut front_known = 0;
        for k in 0..g.len() {
            if !m.known[k] {
                continue;
            }
            let (f, i, j) = g.texel(k);
            if f == Face::Front {
                front_known += 1;
            }
            let d = g.texel_direction(f, i, j);
            worst = worst.max((m.values.texels()[k] - env(d)).abs().max_element());
        }
        // The front face (reflections within 90° of z: normals within 45°) is fully covered.
        let front_owned = rep.owned_texels / 2;
        assert!(front_known as f64 > 0.99 * front_owned as f64, "{front_known} of {front_owned}");
        assert!(worst < 0.01, "worst {worst}");
    }

    #[test]
    fn texel_bounds_hold_every_covered_texel_centre_on_both_faces() {
        // Small polygons at all distances from the rim of rectified directions (where the
        // back face's arcs bend the most): brute force over every owned texel of both faces
        // must find no covered centre outside the bounds.
        let g = MapGeometry::new(64).unwrap();
        let opts = PartialOptions::default();
        let mut checked = 0;
        for k in 0..400 {
            let (t, phi) = (k as f64 / 400.0, k as f64 * 2.399_963);
            // Polar angle of the rectified centre from 5° to 89.5°.
            let theta = (5.0 + 84.5 * t).to_radians();
            let c = DVec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
            let e1 = c.any_orthonormal_vector();
            let e2 = c.cross(e1);
            let size = 0.01 + 0.04 * ((k * 7 % 13) as f64 / 13.0);
            let corner = |a: f64, b: f64| (c + e1 * a * size + e2 * b * size).normalize().as_vec3();
            let rect = vec![
                Some(corner(-1.0, -0.8)),
                Some(corner(1.1, -1.0)),
                Some(corner(-0.9, 1.0)),
                Some(corner(1.0, 1.2)),
            ];
            let px = ObjectPixels {
                x0: 0,
                y0: 0,
                width: 2,
                height: 2,
                rectified: rect,
                normal: vec![Vec3::Z; 4],
                value: vec![Vec3::ONE; 4],
                depth: vec![1.0; 4],
                report: PartialReport::default(),
            };
            // Rectified normals lie in the front hemisphere (n'_z = (r_z + 1)/|r + z| ≥ 0).
            if px.rectified.iter().any(|n| n.unwrap().z <= 1e-3) {
                continue;
            }
            let Some(poly) = Polygon::new(&px, PolygonRef { x: 0, y: 0, omit: 4 }, &opts) else { continue };
            for face in Face::BOTH {
                let bounds = poly.texel_bounds(&g, face);
                for j in 0..g.size() {
                    for i in 0..g.size() {
                        if !g.is_owned(i, j) {
                            continue;
                        }
                        let Some(p) = texel_rectified(&g, face, i, j) else { continue };
                        if poly.coordinates(p).is_some() {
                            checked += 1;
                            let (i0, j0, i1, j1) = bounds
                                .unwrap_or_else(|| panic!("polygon {k} covers {face:?} ({i}, {j}) but has no bounds"));
                            assert!(
                                (i0..=i1).contains(&i) && (j0..=j1).contains(&j),
                                "polygon {k}: {face:?} ({i}, {j}) outside {:?}",
                                (i0, j0, i1, j1)
                            );
                        }
                    }
                }
            }
        }
        assert!(checked > 1000, "only {checked} covered texels checked");
    }
}
