//! Partial reconstruction of a reflection environment (thesis 5.1.2, Eq. 5.2).
//!
//! # Polygons
//!
//! Every pixel of the object gets its reflected view vector `r = 2(n·v)n − v` and its
//! *rectified normal* `n' = (r + z)/|r + z|` (so `r = reflect(z, n')`, docs/conventions.md). Two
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
//! on the back face, the box of the image of that polygon's annular sector. A polygon whose
//! corners all have `|g| < 1` lies inside the front face's unit disk, so no owned back-face
//! texel (those have `|g| ≥ 1`) can be in it.
//!
//! Most polygons are about a texel in size and hold zero, one or two texel centres. Each
//! pixel's texel coordinates on both faces (of `g` and `g/|g|²`) are therefore computed
//! once, in f32, and a polygon whose f32 box (widened to cover the rounding) holds no texel
//! centre on a face is dropped for that face without further work. The texels of the box
//! are tested against the polygon's edges in f32 (with a margin). Those that may be inside
//! are interpolated in f32 by the same method (`FastPolygon`), which also bounds its
//! rounding: a texel whose coordinates are within that bound of the polygon's boundary
//! (about 1 % of those of `quick_interpolation_agrees_with_the_exact_one`) is left to the
//! exact f64 polygon, containment test and interpolation, so the set of texels each
//! polygon covers is exactly the f64 one, and the values differ from the f64 ones by f32
//! rounding of the texel's place in the polygon. The exact f64 bounds are only computed where the f32 box does not apply (large
//! back-face polygons, which need the annular sector).
//!
//! The smooth quads (nearly all polygons) go through these f32 steps 16 blocks at a time,
//! in vector lanes (`quads_in_lanes`, compiled for the CPU's widest vector unit): the size
//! test, the boxes, the edge test and the f32 interpolation of the up to 4 × 4 texels of
//! a box, with the scalar code's operations in the same order, so that each lane gives the
//! bits the scalar code (`rasterize`) gives; larger boxes, the exact fallback and the
//! triangles at patch borders stay scalar. The smoothness tests run by rows in lanes too.
//! The polygons are visited in pixel order by fixed chunks of block rows, in parallel, and
//! each chunk lists its texels' interpolated values in that order. A texel covered once
//! takes its polygon's value (Eq. 5.2 with one term: the weight cancels); texels covered more
//! than once are blended afterwards, in polygon order: Σ w_k R_k / Σ w_k in f64 over the
//! listed values, with each polygon's weight (1 − θmax/π)^η computed in f64 once. The map is
//! the same whatever the thread count.

pub use super::gather::gather_object;
use super::map::{Face, MapGeometry, SphereMap};
pub use super::pixels::{ObjectPixels, PartialOptions, PartialReport, SILHOUETTE_EPSILON};
use crate::core::error::Result;
use crate::core::lane_math::small_int;
use glam::{DVec2, DVec3, Vec2, Vec3};
use rayon::prelude::*;

mod lanes;
use lanes::*;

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

/// Corner offsets of a 2×2 block in winding order: (0,0), (1,0), (1,1), (0,1).
pub(super) const CORNERS: [(usize, usize); 4] = [(0, 0), (1, 0), (1, 1), (0, 1)];

/// A polygon of the pixel grid: block origin (in the object's box) and which corners it
/// uses (`omit` = 4 for a quad, else the corner left out of a triangle).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct PolygonRef {
    pub(super) x: u32,
    pub(super) y: u32,
    pub(super) omit: u8,
}

pub(super) struct Smoothness<'a> {
    pub(super) px: &'a ObjectPixels,
    pub(super) cos_step: f32,
    pub(super) depth_step: f32,
}

impl Smoothness<'_> {
    /// Whether pixels `a` and `b` (indices in the box) are smoothly connected.
    #[inline]
    pub(super) fn connected(&self, a: usize, b: usize) -> bool {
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

/// Corner pixel indices (in the object's box) of a polygon and their count (3 or 4).
#[inline]
pub(super) fn corner_indices(px: &ObjectPixels, p: PolygonRef) -> ([usize; 4], usize) {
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

/// A polygon ready for containment tests, in the gnomonic projection about its centre.
pub(super) struct Polygon {
    /// Corner pixel indices (in the object's box) and their count (3 or 4).
    pub(super) corners: [usize; 4],
    pub(super) count: usize,
    /// Corner pixel centres, frame coordinates.
    pixel: [DVec2; 4],
    centre: DVec3,
    e1: DVec3,
    e2: DVec3,
    /// Corners in the tangent plane.
    plane: [DVec2; 4],
    /// Corner rectified normals · centre (for spherical barycentric coordinates).
    corner_dot: [f64; 4],
    /// Smallest dot product between two corners (the cosine of the polygon's largest
    /// angle θ, before clamping). Only the tests' reference reads it: the reconstruction
    /// takes the weight from [`Polygon::weight_of`].
    #[cfg_attr(not(test), allow(dead_code))]
    min_dot: f64,
    /// Front-face coordinates of the corners (gnomonic about z).
    pub(super) g: [DVec2; 4],
}

/// Half-width, in cosine, of the band around `cos(max_polygon_angle)` where the size test
/// falls back to comparing angles (`acos`) as the definition does: outside it the cosine
/// comparison gives the same answer.
const COS_BAND: f64 = 1e-9;

impl Polygon {
    /// The polygon `p` of `px`, or `None` if it is larger than the size limit, a corner is
    /// not usable or its weight vanishes.
    #[cfg(test)]
    pub(super) fn new(px: &ObjectPixels, p: PolygonRef, opts: &PartialOptions) -> Option<Polygon> {
        let (corners, count) = corner_indices(px, p);
        let mut n = [DVec3::ZERO; 4];
        let mut g = [DVec2::ZERO; 4];
        for k in 0..count {
            n[k] = px.rectified[corners[k]]?.as_dvec3().normalize();
            g[k] = DVec2::new(n[k].x, n[k].y) / n[k].z;
        }
        let limits = SizeLimits::new(opts);
        Polygon::from_normals(px, p, corners, count, &n, &g, &limits)
    }

    /// The weight (1 − θmax/π)^η of polygon `p`, and `None` where the polygon is too large,
    /// has an unusable corner or a vanishing weight (where the tests' `Polygon::new` gives
    /// none), without building the polygon.
    fn weight_of(px: &ObjectPixels, p: PolygonRef, limits: &SizeLimits, eta: f32) -> Option<f64> {
        let (corners, count) = corner_indices(px, p);
        let mut n = [DVec3::ZERO; 4];
        for k in 0..count {
            n[k] = px.rectified[corners[k]]?.as_dvec3().normalize();
        }
        let min_dot = smallest_dot(&n[..count]);
        if !limits.within(min_dot) || !limits.weight_is_positive(min_dot) {
            return None;
        }
        Some(polygon_weight(min_dot, eta))
    }

    /// The polygon with corner indices `corners[..count]`, unit rectified normals `n` and
    /// their gnomonic points `g` (both as [`Polygon::new`] computes them).
    #[inline]
    fn from_normals(
        px: &ObjectPixels,
        p: PolygonRef,
        corners: [usize; 4],
        count: usize,
        n: &[DVec3; 4],
        g: &[DVec2; 4],
        limits: &SizeLimits,
    ) -> Option<Polygon> {
        let min_dot = smallest_dot(&n[..count]);
        if !limits.within(min_dot) {
            return None;
        }
        if !limits.weight_is_positive(min_dot) {
            return None;
        }
        let centre = n[..count].iter().copied().sum::<DVec3>().normalize();
        let e1 = centre.any_orthonormal_vector();
        let e2 = centre.cross(e1);
        let mut plane = [DVec2::ZERO; 4];
        let mut corner_dot = [1.0; 4];
        let mut pixel = [DVec2::ZERO; 4];
        let mut k = 0;
        for (c, (dx, dy)) in CORNERS.iter().enumerate() {
            if c as u8 == p.omit {
                continue;
            }
            let d = n[k].dot(centre);
            corner_dot[k] = d;
            plane[k] = DVec2::new(n[k].dot(e1), n[k].dot(e2)) / d;
            let (cx, cy) = (px.x0 + p.x as usize + dx, px.y0 + p.y as usize + dy);
            pixel[k] = DVec2::new(cx as f64 + 0.5, cy as f64 + 0.5);
            k += 1;
        }
        Some(Polygon { corners, count, pixel, centre, e1, e2, plane, corner_dot, min_dot, g: *g })
    }

    /// The weight `(1 − θ/π)^η` of Eq. 5.2.
    #[cfg(test)]
    pub(super) fn weight(&self, eta: f32) -> f64 {
        polygon_weight(self.min_dot, eta)
    }

    /// The value and image position blended with the interpolation weights `lambda`.
    #[inline]
    pub(super) fn blend(&self, px: &ObjectPixels, lambda: &[f64; 4]) -> (DVec3, DVec2) {
        let mut value = DVec3::ZERO;
        let mut pos = DVec2::ZERO;
        for ((&c, &pixel), &l) in self.corners[..self.count].iter().zip(&self.pixel).zip(lambda) {
            value += px.value[c].as_dvec3() * l;
            pos += pixel * l;
        }
        (value, pos)
    }

    /// Interpolation weights of the corners at rectified direction `p`, or `None` if `p` is
    /// outside the polygon.
    #[inline]
    pub(super) fn coordinates(&self, p: DVec3) -> Option<[f64; 4]> {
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
    pub(super) fn texel_bounds(&self, g: &MapGeometry, face: Face) -> Option<(usize, usize, usize, usize)> {
        texel_bounds(&self.g[..self.count], g, face)
    }
}

/// Bounds `(i0, j0, i1, j1)` (inclusive) of the texels of `face` whose centres can lie in
/// the polygon with front-face corners `pts`, or `None` if there is none. The polygon lies
/// in the convex hull of its corners on the front face (its edges are straight there) and in
/// the image of their annular sector on the back face.
pub(super) fn texel_bounds(pts: &[DVec2], g: &MapGeometry, face: Face) -> Option<(usize, usize, usize, usize)> {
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
pub(super) fn texel_rectified(g: &MapGeometry, face: Face, i: usize, j: usize) -> Option<DVec3> {
    let uv = g.uv(i, j).as_dvec2();
    let v = match face {
        Face::Front => DVec3::new(uv.x, uv.y, 1.0),
        Face::Back => DVec3::new(uv.x, uv.y, uv.length_squared()),
    };
    let len = v.length();
    (len > 1e-12).then(|| v / len)
}

/// The size limit and the weight's exponent, for the per-polygon tests of
/// [`Polygon::from_normals`].
struct SizeLimits {
    max_angle: f64,
    cos_max: f64,
    eta: f32,
}

impl SizeLimits {
    fn new(opts: &PartialOptions) -> SizeLimits {
        let max_angle = opts.max_polygon_angle as f64;
        SizeLimits { max_angle, cos_max: max_angle.cos(), eta: opts.eta }
    }

    /// Whether the largest angle `θ = acos(min_dot)` is within the limit. The cosines are
    /// compared except within [`COS_BAND`] of the limit, where the angles are (`acos` is
    /// accurate to far less than the band, so both give the same answer).
    #[inline]
    fn within(&self, min_dot: f64) -> bool {
        let d = min_dot.clamp(-1.0, 1.0);
        if d > self.cos_max + COS_BAND {
            true
        } else if d < self.cos_max - COS_BAND {
            false
        } else {
            d.acos() <= self.max_angle
        }
    }

    /// Whether the weight `(1 − θ/π)^η` is positive (it underflows to 0 only for large
    /// polygons and large η). With the chord `c = √(2 − 2·min_dot)`, `θ/π = (2/π)·asin(c/2)
    /// ≤ c/2 =: t`, and `ln(1 − x) ≥ −x/(1 − x)`: the weight is at least `exp(−η·t/(1 − t))`,
    /// positive when that exponent is above −700. Otherwise the weight is computed.
    #[inline]
    fn weight_is_positive(&self, min_dot: f64) -> bool {
        if self.eta == 0.0 {
            return true;
        }
        let d = min_dot.clamp(-1.0, 1.0);
        let t = 0.5 * (2.0 - 2.0 * d).max(0.0).sqrt() * (1.0 + 1e-6) + 1e-12;
        if t < 0.5 && self.eta as f64 * t / (1.0 - t) < 700.0 {
            return true;
        }
        (1.0 - d.acos() / std::f64::consts::PI).powf(self.eta as f64) > 0.0
    }
}

/// The weight (1 − θmax/π)^η of a polygon whose corners' smallest dot product is `min_dot`
/// (Eq. 5.2).
fn polygon_weight(min_dot: f64, eta: f32) -> f64 {
    (1.0 - min_dot.clamp(-1.0, 1.0).acos() / std::f64::consts::PI).powf(eta as f64)
}

/// Smallest dot product between two of the unit vectors (1 for fewer than two), in the
/// order the largest angle is defined by.
#[inline]
fn smallest_dot(v: &[DVec3]) -> f64 {
    let mut min_dot = 1.0f64;
    for i in 0..v.len() {
        for j in i + 1..v.len() {
            min_dot = min_dot.min(v[i].dot(v[j]));
        }
    }
    min_dot
}

/// The texel grid of a face in f32: texel centres exactly as [`MapGeometry::uv`] computes
/// them, continuous texel coordinates as [`MapGeometry::texel_coords`] up to rounding (for
/// the quick tests, whose margins cover it).
#[derive(Debug, Clone, Copy)]
struct Grid {
    /// Texel spacing in face coordinates and its inverse, the centre's texel coordinate,
    /// the last texel.
    h: f32,
    inv_h: f32,
    c: f32,
    max: f32,
}

impl Grid {
    fn new(g: &MapGeometry) -> Grid {
        let h = g.spacing();
        Grid { h, inv_h: 1.0 / h, c: g.size() as f32 * 0.5 - 0.5, max: (g.size() - 1) as f32 }
    }

    /// Continuous texel coordinates of face point `uv`.
    #[inline]
    fn texel(&self, uv: Vec2) -> Vec2 {
        Vec2::new(uv.x * self.inv_h + self.c, self.c - uv.y * self.inv_h)
    }

    /// Face coordinates of the centre of texel `(i, j)`.
    #[inline]
    fn uv(&self, i: usize, j: usize) -> Vec2 {
        Vec2::new((i as f32 - self.c) * self.h, (self.c - j as f32) * self.h)
    }
}

/// One pixel of a box row as the rasterizer reads it, computed once per pixel.
#[derive(Debug, Clone, Copy, Default)]
struct Corner {
    /// The stored rectified normal.
    n32: Vec3,
    /// For the quick rejection of polygons that hold no texel centre, in f32: `|g|²`, and
    /// the texel coordinates of `g` on the front face and of `g/|g|²` on the back face.
    g2: f32,
    front: Vec2,
    back: Vec2,
}

impl Corner {
    /// The corner of a pixel with rectified normal `rectified` (the rasterizer computes
    /// them by rows, in [`CornerRow`]).
    #[cfg(test)]
    fn of(rectified: Option<Vec3>, grid: &Grid) -> Corner {
        let Some(r) = rectified else { return Corner::default() };
        let g32 = Vec2::new(r.x, r.y) / r.z;
        let g2 = g32.length_squared();
        Corner { n32: r, g2, front: grid.texel(g32), back: grid.texel(g32 / g2) }
    }
}

/// Texels of one face a polygon may cover.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Span {
    /// None.
    Empty,
    /// Those of the inclusive range `(i0, j0, i1, j1)`: a superset of the exact bounds.
    Range(usize, usize, usize, usize),
    /// The exact bounds ([`texel_bounds`]) decide.
    Exact,
}

/// The texels whose centres lie in the box `[lo, hi]` (continuous texel coordinates) widened
/// by a margin that covers the f32 rounding of its corners and the 1e-3-texel margin of
/// [`texel_range`], within `[0, max]²`. NaN bounds give [`Span::Exact`].
#[inline]
fn texel_span(lo: Vec2, hi: Vec2, max: f32) -> Span {
    if lo.is_nan() || hi.is_nan() {
        return Span::Exact;
    }
    let m = Vec2::splat(0.01) + lo.abs().max(hi.abs()) * 1e-5;
    let (lo, hi) = (lo - m, hi + m);
    if hi.x < 0.0 || hi.y < 0.0 || lo.x > max || lo.y > max {
        return Span::Empty;
    }
    // Ceiling of lo and floor of hi, clamped to the face, by casts of non-negative values.
    let ceil = |v: f32| {
        let v = v.max(0.0);
        let t = v as u32;
        if (t as f32) < v {
            t + 1
        } else {
            t
        }
    };
    let floor = |v: f32| v.min(max) as u32;
    let (i0, j0, i1, j1) = (ceil(lo.x), ceil(lo.y), floor(hi.x), floor(hi.y));
    if i0 > i1 || j0 > j1 {
        return Span::Empty;
    }
    Span::Range(i0 as usize, j0 as usize, i1 as usize, j1 as usize)
}

/// The texels of each face the polygon with corners `c` may cover: an f32 form of
/// [`texel_bounds`], widened so that it holds every texel of the exact bounds.
#[inline]
fn face_spans(c: &[&Corner], grid: &Grid) -> [Span; 2] {
    let mut lo = Vec2::splat(f32::INFINITY);
    let mut hi = Vec2::splat(f32::NEG_INFINITY);
    let mut r2_max = 0.0f32;
    for k in c {
        lo = lo.min(k.front);
        hi = hi.max(k.front);
        r2_max = r2_max.max(k.g2);
    }
    let front = texel_span(lo, hi, grid.max);
    // The back face's bounds are empty when every corner has |g| < 1 (see `texel_bounds`);
    // the f32 |g|² is within a few ulps of the exact one.
    if r2_max < 1.0 - 1e-5 {
        return [front, Span::Empty];
    }
    let r_max = r2_max.sqrt();
    // The longest edge of the inverted corners, in texels.
    let mut chord = 0.0f32;
    let mut lo = Vec2::splat(f32::INFINITY);
    let mut hi = Vec2::splat(f32::NEG_INFINITY);
    for (i, k) in c.iter().enumerate() {
        let next = if i + 1 == c.len() { 0 } else { i + 1 };
        chord = chord.max((c[next].back - k.back).length());
        lo = lo.min(k.back);
        hi = hi.max(k.back);
    }
    // Beyond (or near) the chord limit of the exact bounds' padded box, they use the annular
    // sector instead.
    let bend = chord * grid.h * r_max;
    if bend.is_nan() || bend >= 0.099 {
        return [front, Span::Exact];
    }
    // The sagitta pad c²·r_max in face coordinates, in texels.
    let pad = Vec2::splat(chord * chord * grid.h * r_max * 1.001);
    [front, texel_span(lo - pad, hi + pad, grid.max)]
}

/// The polygon's edges in f32 front-face texel coordinates (an affine image of the
/// gnomonic plane about z), for a quick test that a texel's direction is outside it.
///
/// The exact tests ([`Polygon::coordinates`]) accept only points of the convex hull of the
/// corners in the gnomonic plane about the polygon's centre (bilinear and barycentric
/// coordinates are convex weights), and the map from that plane to the gnomonic plane
/// about z (and on to texel coordinates) sends lines to lines and the hull to the hull. So a
/// point on the far side of an
/// edge line that has every corner on its near side is rejected by the exact tests too.
/// The margin covers the f32 rounding with two orders of magnitude to spare.
struct Hull {
    /// Per edge: its start, its direction, and the sign of the corners' side (0 when the
    /// corners lie on both sides: not a hull edge).
    edges: [(Vec2, Vec2, f32); 4],
    count: usize,
    /// Largest coordinate of the corners.
    scale: f32,
}

impl Hull {
    #[inline]
    fn new(c: &[&Corner]) -> Hull {
        let n = c.len();
        let mut edges = [(Vec2::ZERO, Vec2::ZERO, 0.0); 4];
        let mut scale = 0.0f32;
        for k in 0..n {
            let next = if k + 1 == n { 0 } else { k + 1 };
            let a = c[k].front;
            let d = c[next].front - a;
            let (mut pos, mut neg) = (true, true);
            for (m, other) in c.iter().enumerate() {
                if m == k || m == next {
                    continue;
                }
                let e = d.perp_dot(other.front - a);
                pos &= e >= 0.0;
                neg &= e <= 0.0;
            }
            let sign = if pos {
                1.0
            } else if neg {
                -1.0
            } else {
                0.0
            };
            edges[k] = (a, d, sign);
            scale = scale.max(a.abs().max_element());
        }
        Hull { edges, count: n, scale }
    }

    /// Whether `p` (f32 front-face texel coordinates) is certainly outside the polygon.
    #[inline]
    fn excludes(&self, p: Vec2) -> bool {
        for &(a, d, sign) in &self.edges[..self.count] {
            let r = p - a;
            let e = d.perp_dot(r) * sign;
            let (ld, lr) = (d.abs().element_sum(), r.abs().element_sum());
            let tol = 1e-5 * (self.scale + ld + lr) * (ld + lr);
            // Written so that NaN never excludes.
            if e < -tol {
                return true;
            }
        }
        false
    }
}

/// Absolute error bound of the f32 gnomonic coordinates of [`FastPolygon`] (corners and
/// texel directions, about the polygon's centre): each is a quotient of dot products of
/// vectors of length ≤ √2 whose f32 terms and sums err by a few ulps of 1 (≈ 1.2e-7 each).
/// `quick_interpolation_agrees_with_the_exact_one` measures weights off by at most
/// ≈ 1.7e-7 / width, so the margin `4·FAST_PLANE_ERROR / width` has a factor 20 to spare
/// (the test asserts 8).
const FAST_PLANE_ERROR: f32 = 1e-6;

/// Largest decision margin (in bilinear or barycentric coordinates) for which
/// [`FastPolygon`] is used; polygons with a larger one (tiny or slivers, so thin that f32
/// cannot place a texel in them reliably) take the exact path for every texel.
const FAST_MAX_MARGIN: f32 = 0.02;

/// What the f32 interpolation found at a texel.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Fast {
    /// Certainly inside (the exact test accepts), with the interpolation weights.
    Inside([f32; 4]),
    /// Certainly outside (the exact test rejects).
    Outside,
    /// Too close to the polygon's boundary (or a degenerate case) to tell in f32: the exact
    /// test decides.
    Undecided,
}

/// [`Polygon`] in f32, for the texels clearly inside or outside: the same method (the
/// gnomonic projection about the polygon's centre, bilinear coordinates for a quad,
/// normalized spherical barycentrics for a triangle), from the stored f32 rectified normals.
///
/// Both projections are invariant to the scale of the projected vector, so a texel's
/// direction enters unnormalized: `(u, v, 1)` on the front face and `(u, v, u² + v²)` on the
/// back face (see [`texel_rectified`]), and the frame `e1, e2` only needs to be orthonormal
/// (bilinear and barycentric coordinates are invariant to rotations of the plane).
///
/// Error bound: corners and texel are placed in the plane within [`FAST_PLANE_ERROR`], so a
/// coordinate errs by at most about that over the polygon's width `2·area / longest side`
/// (times a small factor for the bilinear solve); `margin` is 4 times that. A coordinate
/// within `margin` of the inside test's bounds leaves the decision to the exact test, so the
/// fast path accepts and rejects exactly the texels the exact test does, and the values it
/// gives differ from the exact ones by the f32 rounding of the texel's place in the polygon
/// (relative `FAST_PLANE_ERROR / width` of the corners' spread in value, ~1e-3 of a texel
/// at map size 512).
struct FastPolygon {
    count: usize,
    centre: Vec3,
    e1: Vec3,
    e2: Vec3,
    /// Corners in the tangent plane, and their rectified normals · centre.
    plane: [Vec2; 4],
    corner_dot: [f32; 4],
    /// Twice the signed area of a triangle (unused for quads).
    area2: f32,
    margin: f32,
    /// Corner values, and corner pixel centres relative to `base` (the block's first pixel
    /// centre, frame coordinates).
    value: [Vec3; 4],
    offset: [Vec2; 4],
    base: Vec2,
}

impl FastPolygon {
    /// The polygon of corners `c` (box indices `corners`, block offsets `offsets`), or
    /// `None` when the exact path must decide: when the f32 size and weight tests are within
    /// their rounding of the limits of [`SizeLimits`], or when the polygon is too small or
    /// thin for f32 (its margin exceeds [`FAST_MAX_MARGIN`]). `Some` implies that
    /// [`Polygon::from_normals`] gives a polygon.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn new(
        px: &ObjectPixels,
        p: PolygonRef,
        c: &[&Corner],
        corners: &[usize; 4],
        offsets: &[Vec2; 4],
        limits: &FastLimits,
    ) -> Option<FastPolygon> {
        let count = c.len();
        let mut min_dot = 1.0f32;
        for i in 0..count {
            for j in i + 1..count {
                min_dot = min_dot.min(c[i].n32.dot(c[j].n32));
            }
        }
        // The f32 dot of the stored unit normals is within 1e-6 of the f64 one of their
        // normalized forms; the margins of 1e-5 keep both tests of `SizeLimits` certain.
        if min_dot.is_nan() || min_dot <= limits.cos_max + 1e-5 {
            return None;
        }
        if limits.eta > 0.0 {
            let d = min_dot - 1e-5;
            let t = 0.5 * (2.0 - 2.0 * d).max(0.0).sqrt() * 1.001 + 1e-6;
            if !(t < 0.49 && limits.eta * t / (1.0 - t) < 690.0) {
                return None;
            }
        }
        let centre = c.iter().map(|k| k.n32).sum::<Vec3>().normalize();
        let e1 = centre.any_orthonormal_vector();
        let e2 = centre.cross(e1);
        let mut plane = [Vec2::ZERO; 4];
        let mut corner_dot = [1.0f32; 4];
        let mut value = [Vec3::ZERO; 4];
        for k in 0..count {
            let n = c[k].n32;
            let d = n.dot(centre);
            corner_dot[k] = d;
            plane[k] = Vec2::new(n.dot(e1), n.dot(e2)) / d;
            value[k] = px.value[corners[k]];
        }
        let (area2, longest) = if count == 3 {
            let [a, b, c, _] = plane;
            let longest = (b - a).length().max((c - b).length()).max((a - c).length());
            ((b - a).perp_dot(c - a), longest)
        } else {
            let [a, b, c, d] = plane;
            let longest = [b - a, c - b, d - c, a - d, c - a, d - b].iter().map(|v| v.length()).fold(0.0, f32::max);
            ((c - a).perp_dot(d - b), longest)
        };
        let width = area2.abs() / longest;
        let margin = 4.0 * FAST_PLANE_ERROR / width;
        if margin.is_nan() || margin > FAST_MAX_MARGIN {
            return None;
        }
        let base = Vec2::new((px.x0 + p.x as usize) as f32 + 0.5, (px.y0 + p.y as usize) as f32 + 0.5);
        Some(FastPolygon { count, centre, e1, e2, plane, corner_dot, area2, margin, value, offset: *offsets, base })
    }

    /// The interpolation weights at the (unnormalized) direction `p`, as far as f32 can
    /// tell.
    #[inline]
    fn coordinates(&self, p: Vec3) -> Fast {
        let d = p.dot(self.centre);
        // Texels that reach this are next to the polygon, so d ≈ |p|; anything else is left
        // to the exact test (which rejects d ≤ 0).
        if !(d > 0.0 && d * d > 0.25 * p.length_squared()) {
            return Fast::Undecided;
        }
        let q = Vec2::new(p.dot(self.e1), p.dot(self.e2)) / d;
        let m = self.margin;
        if self.count == 3 {
            let [a, b, c, _] = self.plane;
            let mu = [
                (b - q).perp_dot(c - q) / self.area2,
                (c - q).perp_dot(a - q) / self.area2,
                (a - q).perp_dot(b - q) / self.area2,
            ];
            if mu.iter().any(|&v| v < -m) {
                return Fast::Outside;
            }
            // Written so that NaN is undecided.
            if !mu.iter().all(|&v| v >= m) {
                return Fast::Undecided;
            }
            let l = [mu[0] / self.corner_dot[0], mu[1] / self.corner_dot[1], mu[2] / self.corner_dot[2]];
            let s = l[0] + l[1] + l[2];
            Fast::Inside([l[0] / s, l[1] / s, l[2] / s, 0.0])
        } else {
            fast_bilinear(self.plane, q, m)
        }
    }

    /// The value and image position blended with the weights `lambda`.
    #[inline]
    fn blend(&self, lambda: &[f32; 4]) -> (Vec3, Vec2) {
        let mut value = Vec3::ZERO;
        let mut pos = Vec2::ZERO;
        for ((&v, &o), &l) in self.value.iter().zip(&self.offset).zip(lambda).take(self.count) {
            value += v * l;
            pos += o * l;
        }
        (value, self.base + pos)
    }
}

/// [`inverse_bilinear`] in f32 with decision margin `m` on `s` and `t`: the same roots in
/// the same order (the quadratic's roots by the cancellation-free formula), each classified
/// as inside, outside or undecided; the first root not outside decides.
#[inline]
fn fast_bilinear(p: [Vec2; 4], q: Vec2, m: f32) -> Fast {
    let e = p[1] - p[0];
    let f = p[3] - p[0];
    let g = p[0] - p[1] + p[2] - p[3];
    let h = q - p[0];
    let k2 = g.perp_dot(f);
    let k1 = e.perp_dot(f) + h.perp_dot(g);
    let k0 = h.perp_dot(e);
    let disc = k1 * k1 - 4.0 * k0 * k2;
    // No real root or a near double one (folded quads, whose roots f32 places poorly), or
    // NaN: the exact test decides.
    if disc.is_nan() || disc < 0.01 * k1 * k1 {
        return Fast::Undecided;
    }
    let w = disc.sqrt();
    // The reference's roots (−k1 ∓ w)/(2·k2), in that order; where k2 ≈ 0 (near
    // parallelograms) the second form's root is −k0/k1 and the other one is far outside.
    let big = -0.5 * (k1 + w.copysign(k1));
    let (near, far) = (k0 / big, big / k2);
    let roots = if k1 >= 0.0 { [far, near] } else { [near, far] };
    let classify = |v: f32| {
        if v < -m || v > 1.0 + m {
            Some(false)
        } else if v >= m && v <= 1.0 - m {
            Some(true)
        } else {
            None
        }
    };
    for t in roots {
        // A root beyond the face (or infinite) is outside; NaN is undecided.
        if t.abs() > 2.0 {
            continue;
        }
        match classify(t) {
            None => return Fast::Undecided,
            Some(false) => continue,
            Some(true) => {}
        }
        let den = e + g * t;
        let num = h - f * t;
        let s = if den.x.abs() >= den.y.abs() { num.x / den.x } else { num.y / den.y };
        if s.abs() > 2.0 {
            // Outside, whatever t; a tiny denominator there is undecided.
            if den.abs().max_element() * 1e3 < e.abs().max_element() {
                return Fast::Undecided;
            }
            continue;
        }
        match classify(s) {
            None => return Fast::Undecided,
            Some(false) => continue,
            Some(true) => return Fast::Inside([(1.0 - s) * (1.0 - t), s * (1.0 - t), s * t, (1.0 - s) * t]),
        }
    }
    Fast::Outside
}

/// The limits of [`SizeLimits`] in f32.
struct FastLimits {
    cos_max: f32,
    eta: f32,
}

/// One texel's share of one polygon, in polygon order: the interpolated value and image
/// position (rounded to f32), and the polygon, so that texels covered more than once can be
/// blended with the polygons' weights (Eq. 5.2) afterwards.
#[derive(Debug, Clone, Copy)]
struct Contribution {
    texel: u32,
    polygon: PolygonRef,
    value: Vec3,
    pos: Vec2,
}

/// Polygons (block rows) per chunk of the rasterization: fixed, so that the work and its
/// order do not depend on the thread count.
const CHUNK_ROWS: usize = 8;

/// The contributions of the polygons of a chunk of block rows, per face in pixel order, and
/// the chunk's quad, triangle and oversized-polygon counts.
struct Chunk {
    contributions: [Vec<Contribution>; 2],
    quads: usize,
    triangles: usize,
    oversized: usize,
}

/// What the rasterization of every polygon reads.
struct Raster<'a> {
    px: &'a ObjectPixels,
    geometry: MapGeometry,
    grid: Grid,
    /// The size limit as the polygon count has it (f32 cosine, on the stored normals).
    cos_max: f32,
    limits: SizeLimits,
    fast_limits: FastLimits,
}

/// Rasterizes the polygons of block rows `rows` (see the module documentation), compiled
/// for the widest vector unit of the CPU (found at run time). No operation is fused or
/// reordered, so every instruction set gives the same bytes.
fn rasterize_rows(r: &Raster, rows: std::ops::Range<usize>, opts: &PartialOptions) -> Chunk {
    struct Rows<'r, 'a, 'o> {
        r: &'r Raster<'a>,
        rows: std::ops::Range<usize>,
        opts: &'o PartialOptions,
    }
    impl pulp::WithSimd for Rows<'_, '_, '_> {
        type Output = Chunk;
        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, _: S) -> Chunk {
            rasterize_rows_in_lanes(self.r, self.rows, self.opts)
        }
    }
    pulp::Arch::new().dispatch(Rows { r, rows, opts })
}

/// [`rasterize_rows`]' body. Per block row, the blocks go by groups of [`LANES`]: the
/// smooth quads of a group are tested and, where their spans are small, rasterized in
/// lanes ([`quads_in_lanes`]); then every block of the group is finished in pixel order
/// (the texels the lanes decided, the exact polygon where they could not, [`rasterize`] for
/// the other quads and the triangles at patch borders).
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lanes are indexed alike in every array
fn rasterize_rows_in_lanes(r: &Raster, rows: std::ops::Range<usize>, opts: &PartialOptions) -> Chunk {
    let px = r.px;
    let s = Smoothness { px, cos_step: opts.max_normal_step.cos(), depth_step: opts.max_depth_step };
    let w = px.width;
    let blocks = w - 1;
    // About one contribution per face for every four blocks (a mirror sphere gives 0.26 and
    // 0.25): reserved once, the vectors seldom grow, where doubling from empty copied them
    // ~7 times per chunk.
    let expected = rows.len() * blocks / 4;
    let mut chunk = Chunk {
        contributions: [Vec::with_capacity(expected), Vec::with_capacity(expected)],
        quads: 0,
        triangles: 0,
        oversized: 0,
    };
    let (mut top, mut bottom) = (CornerRow::default(), CornerRow::default());
    // Smooth connections along the top and bottom rows (pixel x to x + 1) and down (row y to
    // y + 1), each tested once.
    let (mut top_across, mut bottom_across, mut down) = (Vec::new(), Vec::new(), Vec::new());
    // Reused by every group of blocks: every field the group reads is written first.
    let (mut corners, mut group) = (GroupCorners::new(), GroupQuads::new());
    top.fill(px, rows.start, &r.grid);
    connected_across(&top, w, &s, &mut top_across);
    for y in rows {
        bottom.fill(px, y + 1, &r.grid);
        connected_across(&bottom, w, &s, &mut bottom_across);
        connected_down(&top, &bottom, w, &s, &mut down);
        for x0 in (0..blocks).step_by(LANES) {
            // Every lane, the ones past the row's end too: the connections and the valid
            // flags are padded with `false` there, so that these loops run a fixed count
            // without short-circuits, in vector instructions.
            let mut quad = [false; LANES];
            {
                let (top_across, bottom_across) = (&top_across[x0..x0 + LANES], &bottom_across[x0..x0 + LANES]);
                let (left, right) = (&down[x0..x0 + LANES], &down[x0 + 1..x0 + LANES + 1]);
                for l in 0..LANES {
                    // Sides in winding order: corner k to corner k + 1.
                    quad[l] = top_across[l] & right[l] & bottom_across[l] & left[l];
                }
            }
            // Not a closure: the lanes must be compiled with this function's instruction set.
            let lanes = if quad.iter().any(|&q| q) {
                corners.load(&top, &bottom, x0);
                quads_in_lanes(&corners, &quad, r, &mut group);
                Some(&*group)
            } else {
                None
            };
            // The blocks left to visit one by one: the quads the lanes did not finish or
            // that cover texels, and the other blocks with three valid corners or more
            // (a quad's four corners are valid: only valid pixels connect).
            let mut visit = [false; LANES];
            {
                let (tl, tr) = (&top.valid[x0..x0 + LANES], &top.valid[x0 + 1..x0 + LANES + 1]);
                let (bl, br) = (&bottom.valid[x0..x0 + LANES], &bottom.valid[x0 + 1..x0 + LANES + 1]);
                for l in 0..LANES {
                    let valid = tl[l] as u8 + tr[l] as u8 + br[l] as u8 + bl[l] as u8;
                    visit[l] = !quad[l] & (valid >= 3);
                }
            }
            if let Some(g) = lanes {
                for l in 0..LANES {
                    chunk.oversized += g.oversized[l] as usize;
                    chunk.quads += g.done[l] as usize;
                    visit[l] |= quad[l] & !g.oversized[l] & (!g.done[l] | (g.texels[l] != 0));
                }
            }
            // The lanes to visit as bits, visited in order.
            let mut pending = visit.iter().enumerate().fold(0u32, |m, (l, &v)| m | ((v as u32) << l));
            while pending != 0 {
                let l = pending.trailing_zeros() as usize;
                pending &= pending - 1;
                let x = x0 + l;
                // `CORNERS` in box indices.
                let k = y * w + x;
                let idx = [k, k + 1, k + w + 1, k + w];
                let block = || [top.corner(x), top.corner(x + 1), bottom.corner(x + 1), bottom.corner(x)];
                if let Some(g) = lanes.filter(|_| quad[l]) {
                    let p = PolygonRef { x: x as u32, y: y as u32, omit: 4 };
                    if g.done[l] {
                        finish_quad(r, g, l, p, idx, block, &mut chunk);
                    } else {
                        let block = block();
                        rasterize(r, p, idx, &[&block[0], &block[1], &block[2], &block[3]], 4, &mut chunk);
                    }
                    continue;
                }
                let block = block();
                let block = [&block[0], &block[1], &block[2], &block[3]];
                let side = [top_across[x], down[x + 1], bottom_across[x], down[x]];
                for omit in 0..4 {
                    // The triangle of the three other corners: the two sides that do not
                    // touch `omit` and the diagonal opposite it.
                    let (a, b, c) = ((omit + 1) % 4, (omit + 2) % 4, (omit + 3) % 4);
                    if side[a] && side[b] && s.connected(idx[a], idx[c]) {
                        let p = PolygonRef { x: x as u32, y: y as u32, omit: omit as u8 };
                        rasterize(r, p, idx, &block, omit, &mut chunk);
                    }
                }
            }
        }
        std::mem::swap(&mut top, &mut bottom);
        std::mem::swap(&mut top_across, &mut bottom_across);
    }
    chunk
}

/// Corner offsets of a quad in its block, as [`FastPolygon`] holds them.
const QUAD_OFFSETS: [Vec2; 4] = [Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(1.0, 1.0), Vec2::new(0.0, 1.0)];

/// Writes the texels of quad `p` (lane `l` of `g`, block corners `idx`, `block`) as
/// [`rasterize`] would: the f32 interpolation where the lanes decided, the exact polygon
/// where they left it undecided.
#[inline(always)]
fn finish_quad(
    r: &Raster,
    g: &GroupQuads,
    l: usize,
    p: PolygonRef,
    idx: [usize; 4],
    block: impl Fn() -> [Corner; 4],
    chunk: &mut Chunk,
) {
    let (px, geometry) = (r.px, &r.geometry);
    let values = [px.value[idx[0]], px.value[idx[1]], px.value[idx[2]], px.value[idx[3]]];
    let base = Vec2::new((px.x0 + p.x as usize) as f32 + 0.5, (px.y0 + p.y as usize) as f32 + 0.5);
    let mut poly: Option<Option<Polygon>> = None;
    let mut texels = g.texels[l];
    while texels != 0 {
        let bit = texels.trailing_zeros() as usize;
        texels &= texels - 1;
        let (f, slot) = (bit / SLOTS, bit % SLOTS);
        let face = Face::BOTH[f];
        {
            let code = g.code[f][slot][l];
            let i = (g.origin[f][0][l] + slot as i32 % LANE_SPAN) as usize;
            let j = (g.origin[f][1][l] + slot as i32 / LANE_SPAN) as usize;
            let texel = geometry.index(face, i, j) as u32;
            if code == 1 {
                let (s, t) = (g.st[f][slot][0][l], g.st[f][slot][1][l]);
                let lambda = [(1.0 - s) * (1.0 - t), s * (1.0 - t), s * t, (1.0 - s) * t];
                // `FastPolygon::blend`.
                let mut value = Vec3::ZERO;
                let mut pos = Vec2::ZERO;
                for k in 0..4 {
                    value += values[k] * lambda[k];
                    pos += QUAD_OFFSETS[k] * lambda[k];
                }
                chunk.contributions[f].push(Contribution { texel, polygon: p, value, pos: base + pos });
                continue;
            }
            // The exact polygon, built once.
            let Some(poly) = poly.get_or_insert_with(|| {
                let c = block();
                exact_polygon(r, p, &[&c[0], &c[1], &c[2], &c[3]], idx, 4)
            }) else {
                return;
            };
            let Some(q) = texel_rectified(geometry, face, i, j) else { continue };
            let Some(lambda) = poly.coordinates(q) else { continue };
            let (value, pos) = poly.blend(px, &lambda);
            chunk.contributions[f].push(Contribution { texel, polygon: p, value: value.as_vec3(), pos: pos.as_vec2() });
        }
    }
}

/// The exact polygon of the corners `c[..count]` (box indices `corners`), from their stored
/// rectified normals as [`Polygon::new`] computes it.
#[inline]
fn exact_polygon(r: &Raster, p: PolygonRef, c: &[&Corner], corners: [usize; 4], count: usize) -> Option<Polygon> {
    let mut n = [DVec3::ZERO; 4];
    let mut g = [DVec2::ZERO; 4];
    for k in 0..count {
        n[k] = c[k].n32.as_dvec3().normalize();
        g[k] = DVec2::new(n[k].x, n[k].y) / n[k].z;
    }
    Polygon::from_normals(r.px, p, corners, count, &n, &g, &r.limits)
}

/// Rasterizes polygon `p` (block corners `idx`, `block`, leaving out corner `omit`, 4 for
/// none) into `chunk`.
#[inline]
fn rasterize(r: &Raster, p: PolygonRef, idx: [usize; 4], block: &[&Corner; 4], omit: usize, chunk: &mut Chunk) {
    let (px, geometry, grid) = (r.px, &r.geometry, &r.grid);
    let mut corners = [0usize; 4];
    let mut c: [&Corner; 4] = [block[0]; 4];
    let mut offsets = [Vec2::ZERO; 4];
    let mut count = 0;
    for k in 0..4 {
        if k != omit {
            corners[count] = idx[k];
            c[count] = block[k];
            offsets[count] = Vec2::new(CORNERS[k].0 as f32, CORNERS[k].1 as f32);
            count += 1;
        }
    }
    let c = &c[..count];
    for i in 0..count {
        for j in i + 1..count {
            if c[i].n32.dot(c[j].n32) < r.cos_max {
                chunk.oversized += 1;
                return;
            }
        }
    }
    if count == 4 {
        chunk.quads += 1;
    } else {
        chunk.triangles += 1;
    }
    let spans = face_spans(c, grid);
    if spans == [Span::Empty, Span::Empty] {
        return;
    }
    let hull = Hull::new(c);
    // The f32 polygon, built at the first texel that passes the quick test (`None` inside:
    // the exact path decides every texel), and the exact one, built at the first texel the
    // f32 one leaves undecided.
    let mut fast: Option<Option<FastPolygon>> = None;
    let mut poly: Option<Polygon> = None;
    let build = || exact_polygon(r, p, c, corners, count);
    for (face, span) in Face::BOTH.into_iter().zip(spans) {
        let (i0, j0, i1, j1) = match span {
            Span::Empty => continue,
            Span::Range(i0, j0, i1, j1) => (i0, j0, i1, j1),
            Span::Exact => {
                if poly.is_none() {
                    poly = build();
                }
                let Some(bounds) = poly.as_ref().and_then(|q| q.texel_bounds(geometry, face)) else { continue };
                bounds
            }
        };
        for j in j0..=j1 {
            for i in i0..=i1 {
                let uv = grid.uv(i, j);
                let r2 = uv.length_squared();
                // Owned texels only (`MapGeometry::is_owned`).
                if r2 > 1.0 {
                    continue;
                }
                let at = match face {
                    Face::Front => Vec2::new(i as f32, j as f32),
                    Face::Back => grid.texel(uv / r2),
                };
                if hull.excludes(at) {
                    continue;
                }
                let quick = fast.get_or_insert_with(|| FastPolygon::new(px, p, c, &corners, &offsets, &r.fast_limits));
                if let Some(quick) = quick {
                    let dir = match face {
                        Face::Front => Vec3::new(uv.x, uv.y, 1.0),
                        Face::Back => Vec3::new(uv.x, uv.y, r2),
                    };
                    match quick.coordinates(dir) {
                        Fast::Outside => continue,
                        Fast::Inside(lambda) => {
                            let (value, pos) = quick.blend(&lambda);
                            chunk.contributions[face as usize].push(Contribution {
                                texel: geometry.index(face, i, j) as u32,
                                polygon: p,
                                value,
                                pos,
                            });
                            continue;
                        }
                        Fast::Undecided => {}
                    }
                }
                if poly.is_none() {
                    poly = build();
                    if poly.is_none() {
                        return;
                    }
                }
                let Some(poly) = poly.as_ref() else { return };
                let Some(q) = texel_rectified(geometry, face, i, j) else { continue };
                let Some(lambda) = poly.coordinates(q) else { continue };
                let (value, pos) = poly.blend(px, &lambda);
                chunk.contributions[face as usize].push(Contribution {
                    texel: geometry.index(face, i, j) as u32,
                    polygon: p,
                    value: value.as_vec3(),
                    pos: pos.as_vec2(),
                });
            }
        }
    }
}

/// Fills the map texels covered by the object's polygons (Eq. 5.2). `geometry` sets the
/// map size.
pub fn partial_reconstruction(px: &ObjectPixels, geometry: MapGeometry, opts: &PartialOptions) -> Result<PartialMap> {
    opts.validate()?;
    let g = geometry;
    let raster = Raster {
        px,
        geometry,
        grid: Grid::new(&geometry),
        cos_max: opts.max_polygon_angle.cos(),
        limits: SizeLimits::new(opts),
        fast_limits: FastLimits { cos_max: opts.max_polygon_angle.cos(), eta: opts.eta },
    };
    let mut report = px.report;
    let blocks = if px.width < 2 || px.height < 2 { 0 } else { px.height - 1 };
    let chunks: Vec<Chunk> = (0..blocks.div_ceil(CHUNK_ROWS))
        .into_par_iter()
        .map(|k| rasterize_rows(&raster, k * CHUNK_ROWS..((k + 1) * CHUNK_ROWS).min(blocks), opts))
        .collect();
    for c in &chunks {
        report.quads += c.quads;
        report.triangles += c.triangles;
        report.oversized_polygons += c.oversized;
    }

    let n = g.face_len();
    // Zeroed allocations: the pages of texels no polygon covers are not touched (resident)
    // until hole filling writes them, and not at all for an object that covers none.
    let mut values: Vec<Vec3> = bytemuck::zeroed_vec(g.len());
    let mut positions: Vec<Vec2> = bytemuck::zeroed_vec(g.len());
    let mut known = vec![false; g.len()];
    let (front_values, back_values) = values.split_at_mut(n);
    let (front_positions, back_positions) = positions.split_at_mut(n);
    let (front_known, back_known) = known.split_at_mut(n);
    let (a, b) = rayon::join(
        || merge_face(&raster, opts, &chunks, Face::Front, front_values, front_positions, front_known),
        || merge_face(&raster, opts, &chunks, Face::Back, back_values, back_positions, back_known),
    );
    report.known_texels = a + b;
    report.owned_texels = 2 * owned_per_face(&g);
    let values = SphereMap::from_texels(g, values)?;
    let positions = SphereMap::from_texels(g, positions)?;
    Ok(PartialMap { values, positions, known, report })
}

/// Writes one face's texels from the chunks' contributions, in polygon order: the first
/// contribution is the texel's value; texels covered again are blended with the weights
/// ([`blend_repeated`]). Returns the face's known texels.
fn merge_face(
    r: &Raster,
    opts: &PartialOptions,
    chunks: &[Chunk],
    face: Face,
    values: &mut [Vec3],
    positions: &mut [Vec2],
    known: &mut [bool],
) -> usize {
    let base = face as usize * r.geometry.face_len();
    // Per face texel: 0 unknown, 1 known once, 2 covered again.
    let mut covered = vec![0u8; r.geometry.face_len()];
    let mut count = 0;
    for c in chunks {
        for t in &c.contributions[face as usize] {
            let k = t.texel as usize - base;
            if covered[k] == 0 {
                covered[k] = 1;
                values[k] = t.value;
                positions[k] = t.pos;
                count += 1;
            } else {
                covered[k] = 2;
            }
        }
    }
    let repeated: Vec<usize> = (0..covered.len()).filter(|&k| covered[k] == 2).collect();
    for (k, known) in known.iter_mut().enumerate() {
        *known = covered[k] != 0;
    }
    if !repeated.is_empty() {
        blend_repeated(r, opts, chunks, face, repeated, values, positions);
    }
    count
}

/// Eq. 5.2 at the texels of `face` that more than one polygon covers (`repeated`, indices
/// in the face, ascending): Σ w_k·R_k / Σ w_k over the contributions (their interpolated
/// value and position), summed in polygon order in f64. The weights are computed in
/// parallel, once per polygon: each chunk's contributions to repeated texels come as runs of
/// one polygon, and a chunk's runs and their weights depend on that chunk alone. The sums
/// are then made in polygon order on one thread, so that they are those of a single pass.
fn blend_repeated(
    r: &Raster,
    opts: &PartialOptions,
    chunks: &[Chunk],
    face: Face,
    repeated: Vec<usize>,
    values: &mut [Vec3],
    positions: &mut [Vec2],
) {
    let (px, g) = (r.px, &r.geometry);
    let base = face as usize * g.face_len();
    // Per face texel: its slot among the repeated texels, or none.
    let mut slot_of = vec![u32::MAX; g.face_len()];
    for (slot, &k) in repeated.iter().enumerate() {
        slot_of[k] = slot as u32;
    }
    let slot_of = &slot_of;
    let mine = |c| repeated_contributions(c, face, slot_of, base);
    // Per chunk, its runs of contributions of one polygon: their length and the polygon's
    // weight, or none where the polygon has none.
    let runs: Vec<Vec<(usize, Option<f64>)>> = chunks
        .par_iter()
        .map(|c| {
            let mut runs: Vec<(usize, Option<f64>)> = Vec::new();
            let mut last = None;
            for (_, t) in mine(c) {
                match runs.last_mut() {
                    Some((n, _)) if last == Some(t.polygon) => *n += 1,
                    _ => {
                        runs.push((1, Polygon::weight_of(px, t.polygon, &r.limits, opts.eta)));
                        last = Some(t.polygon);
                    }
                }
            }
            runs
        })
        .collect();
    // Per repeated texel: Σw, Σw·R, Σw·x.
    let mut acc = vec![(0.0f64, DVec3::ZERO, DVec2::ZERO); repeated.len()];
    for (c, runs) in chunks.iter().zip(&runs) {
        let mut contributions = mine(c);
        for &(n, w) in runs {
            for (slot, t) in contributions.by_ref().take(n) {
                let Some(w) = w else { continue };
                let a = &mut acc[slot as usize];
                a.0 += w;
                a.1 += t.value.as_dvec3() * w;
                a.2 += t.pos.as_dvec2() * w;
            }
        }
    }
    for (&k, a) in repeated.iter().zip(&acc) {
        if a.0 > 0.0 {
            values[k] = (a.1 / a.0).as_vec3();
            positions[k] = (a.2 / a.0).as_vec2();
        }
    }
}

/// The contributions of chunk `c` to the repeated texels of `face`, in polygon order, with
/// their slots (`slot_of`, indexed by texel − `base`: `u32::MAX` where not repeated).
fn repeated_contributions<'c>(
    c: &'c Chunk,
    face: Face,
    slot_of: &'c [u32],
    base: usize,
) -> impl Iterator<Item = (u32, &'c Contribution)> + 'c {
    let slot = move |t: &Contribution| slot_of[t.texel as usize - base];
    c.contributions[face as usize].iter().filter(move |t| slot(t) != u32::MAX).map(move |t| (slot(t), t))
}

/// Owned texels of one face (both faces own the same `(i, j)`).
fn owned_per_face(g: &MapGeometry) -> usize {
    (0..g.size()).map(|j| (0..g.size()).filter(|&i| g.is_owned(i, j)).count()).sum()
}

/// Map size for an object covering `pixels` pixels: the power of two nearest to
/// `0.8·√pixels` (nearest in ratio: below √2 times it), in [64, 1024]. A sphere of diameter
/// D pixels maps the reflections of its central disk of diameter ≈ 0.7·D onto the front
/// face's unit disk, so this keeps about one texel per pixel where the object is least
/// curved (where Eq. 5.2 draws its values). The power of two below it, as before, left
/// objects of 10–25 thousand pixels at half a texel per pixel: on the ground-truth scenes
/// the near-mirror torus and the table-top's metals lost most of their reflections' detail
/// there (docs/accuracy.md, "Ground-truth scenes").
pub fn map_size_for_footprint(pixels: usize) -> usize {
    footprint_size(pixels, 64, 1024)
}

/// Share of an object's corner pixels, at least, that must crowd into less than a quarter
/// of a texel of [`map_size_for_footprint`]'s map for [`map_size_for_pixels`] to make it
/// finer (see there).
pub const CROWDED_SHARE: f64 = 0.05;

/// How much finer [`map_size_for_pixels`] makes a map whose pixels crowd.
pub const CROWDED_REFINEMENT: usize = 4;

/// The map size of an object: [`map_size_for_footprint`], unless at least [`CROWDED_SHARE`]
/// of its corner pixels (and 64 of them) reflect within a quarter of that map's texel of
/// their right or lower neighbour — a flat face, such as a cylinder's cap, whose pixels the
/// footprint rule (made for curved surfaces) would crowd a hundred to a texel. Those get a
/// map [`CROWDED_REFINEMENT`] times finer (at most 1,024): a bump on a flat glossy face
/// tilts its reflections across what its lobe resolves, which the coarser map has blurred
/// away. On the ground-truth table-top, the teal cylinder's cap (13 % of its pixels)
/// measured FLIP 1.00× doing nothing with the 64-texel map and 0.66× with a 256-texel one;
/// no object of the other scenes has more than 2 % such pixels.
pub fn map_size_for_pixels(px: &ObjectPixels) -> usize {
    let base = map_size_for_footprint(px.report.pixels);
    // A texel spans 2·h in reflected direction at the face's centre (h in (u, v)); two
    // rectified normals a angle apart reflect 2·a apart: crowded below h/4 between normals.
    let h = 2.0 / (base - 2 * super::map::MARGIN) as f32;
    let cos_limit = (h / 4.0).cos();
    let (w, rows) = (px.width, px.height);
    let crowded: usize = (0..rows)
        .into_par_iter()
        .map(|y| {
            let row = &px.rectified[y * w..(y + 1) * w];
            let below = (y + 1 < rows).then(|| &px.rectified[(y + 1) * w..(y + 2) * w]);
            (0..w)
                .filter(|&x| {
                    let Some(a) = row[x] else { return false };
                    let close = |b: Option<Vec3>| b.is_some_and(|b| a.dot(b) > cos_limit);
                    close(row.get(x + 1).copied().flatten()) || below.is_some_and(|r| close(r[x]))
                })
                .count()
        })
        .sum();
    let corners = px.report.corners;
    if corners > 0 && crowded >= 64 && crowded as f64 >= CROWDED_SHARE * corners as f64 {
        (base * CROWDED_REFINEMENT).min(1024)
    } else {
        base
    }
}

/// The power of two nearest to `0.8·√pixels` (nearest in ratio: below √2 times it), in
/// `[min, max]` (powers of two): about a texel per pixel of an object of `pixels` pixels.
pub fn footprint_size(pixels: usize, min: usize, max: usize) -> usize {
    let target = 0.8 * (pixels as f64).sqrt();
    let mut size = min;
    while size * 2 <= max && (size * 2) as f64 <= target * std::f64::consts::SQRT_2 {
        size *= 2;
    }
    size
}

#[cfg(test)]
pub(crate) mod tests;
