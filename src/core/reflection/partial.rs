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

/// Blocks of a row handled together by the lane pass of [`rasterize_rows`].
const LANES: usize = 16;

/// One box row's pixels in lanes (one array per field of [`Corner`]), padded with
/// [`LANES`] + 1 unused pixels so that every group of blocks reads whole arrays.
#[derive(Default)]
struct CornerRow {
    valid: Vec<bool>,
    /// The camera-space normal and depth, for the smoothness tests.
    normal: [Vec<f32>; 3],
    depth: Vec<f32>,
    n: [Vec<f32>; 3],
    g2: Vec<f32>,
    front: [Vec<f32>; 2],
    back: [Vec<f32>; 2],
}

impl CornerRow {
    /// The corners of box row `y`, computed as [`Corner::of`] does (the values of pixels
    /// that are not corners are unused).
    #[inline(always)]
    fn fill(&mut self, px: &ObjectPixels, y: usize, grid: &Grid) {
        let w = px.width;
        let len = w + LANES + 1;
        let row = &px.rectified[y * w..(y + 1) * w];
        let normals = &px.normal[y * w..(y + 1) * w];
        // Plain loops (not iterator adapters, whose closures would not be compiled for this
        // function's instruction set).
        self.valid.clear();
        self.valid.resize(len, false);
        for v in &mut self.n {
            v.clear();
            v.resize(len, 0.0);
        }
        for v in &mut self.normal {
            v.clear();
            v.resize(w, 0.0);
        }
        // Every array cut to `w`, so that the loop runs without bounds checks.
        let valid = &mut self.valid[..w];
        let [nx, ny, nz] = &mut self.n;
        let (nx, ny, nz) = (&mut nx[..w], &mut ny[..w], &mut nz[..w]);
        let [mx, my, mz] = &mut self.normal;
        let (mx, my, mz) = (&mut mx[..w], &mut my[..w], &mut mz[..w]);
        for x in 0..w {
            let (v, r) = match row[x] {
                Some(r) => (true, r),
                None => (false, Vec3::ZERO),
            };
            valid[x] = v;
            (nx[x], ny[x], nz[x]) = (r.x, r.y, r.z);
            let m = normals[x];
            (mx[x], my[x], mz[x]) = (m.x, m.y, m.z);
        }
        self.depth.clear();
        self.depth.extend_from_slice(&px.depth[y * w..(y + 1) * w]);
        let [nx, ny, nz] = &self.n;
        let [fx, fy] = &mut self.front;
        let [bx, by] = &mut self.back;
        for v in [&mut self.g2, fx, fy, bx, by] {
            v.resize(len, 0.0);
        }
        let ([fx, fy], [bx, by]) = (&mut self.front, &mut self.back);
        // Every array cut to `len`, so that the loop runs without bounds checks, in vector
        // instructions.
        let (nx, ny, nz, g2s) = (&nx[..len], &ny[..len], &nz[..len], &mut self.g2[..len]);
        let (fx, fy, bx, by) = (&mut fx[..len], &mut fy[..len], &mut bx[..len], &mut by[..len]);
        for x in 0..len {
            let (gx, gy) = (nx[x] / nz[x], ny[x] / nz[x]);
            let g2 = gx * gx + gy * gy;
            g2s[x] = g2;
            fx[x] = gx * grid.inv_h + grid.c;
            fy[x] = grid.c - gy * grid.inv_h;
            let (ux, uy) = (gx / g2, gy / g2);
            bx[x] = ux * grid.inv_h + grid.c;
            by[x] = grid.c - uy * grid.inv_h;
        }
    }

    /// Pixel `x` as [`Corner::of`] gives it.
    #[inline]
    fn corner(&self, x: usize) -> Corner {
        if !self.valid[x] {
            return Corner::default();
        }
        Corner {
            n32: Vec3::new(self.n[0][x], self.n[1][x], self.n[2][x]),
            g2: self.g2[x],
            front: Vec2::new(self.front[0][x], self.front[1][x]),
            back: Vec2::new(self.back[0][x], self.back[1][x]),
        }
    }
}

/// The smoothness inputs of a run of consecutive pixels of a [`CornerRow`].
struct PixelRun<'a> {
    valid: &'a [bool],
    normal: [&'a [f32]; 3],
    depth: &'a [f32],
}

impl CornerRow {
    /// Pixels `x0..x0 + n`.
    #[inline(always)]
    fn run(&self, x0: usize, n: usize) -> PixelRun<'_> {
        let r = x0..x0 + n;
        PixelRun {
            valid: &self.valid[r.clone()],
            normal: [&self.normal[0][r.clone()], &self.normal[1][r.clone()], &self.normal[2][r.clone()]],
            depth: &self.depth[r],
        }
    }
}

/// [`Smoothness::connected`] for each pixel of run `a` with the same pixel of run `b`, into
/// `out` (as long as the runs), without branches.
#[inline(always)]
fn connect(a: &PixelRun, b: &PixelRun, s: &Smoothness, out: &mut [bool]) {
    let n = out.len();
    // Every slice cut to `n`, so that the loop runs without bounds checks.
    let (va, vb, za, zb) = (&a.valid[..n], &b.valid[..n], &a.depth[..n], &b.depth[..n]);
    let [ax, ay, az] = a.normal.map(|c| &c[..n]);
    let [bx, by, bz] = b.normal.map(|c| &c[..n]);
    for x in 0..n {
        let dot = ax[x] * bx[x] + ay[x] * by[x] + az[x] * bz[x];
        // As there, a NaN dot product does not split (the step is finite); NaN depths
        // (invalid samples) never connect.
        let smooth = (dot >= s.cos_step) | dot.is_nan();
        // The smaller depth as a select: where either is NaN the difference is NaN and the
        // test fails whichever it picks.
        let near = if za[x] < zb[x] { za[x] } else { zb[x] };
        out[x] = va[x] & vb[x] & smooth & ((za[x] - zb[x]).abs() <= s.depth_step * near);
    }
}

/// Fills `out` with the smooth connections of row `row` from pixel x to x + 1.
#[inline(always)]
fn connected_across(row: &CornerRow, w: usize, s: &Smoothness, out: &mut Vec<bool>) {
    out.clear();
    out.resize(w - 1 + CONNECTION_PADDING, false);
    connect(&row.run(0, w - 1), &row.run(1, w - 1), s, &mut out[..w - 1]);
}

/// Fills `out` with the smooth connections from each pixel of `top` to the one below it in
/// `bottom`.
#[inline(always)]
fn connected_down(top: &CornerRow, bottom: &CornerRow, w: usize, s: &Smoothness, out: &mut Vec<bool>) {
    out.clear();
    out.resize(w + CONNECTION_PADDING, false);
    connect(&top.run(0, w), &bottom.run(0, w), s, &mut out[..w]);
}

/// `false` connections past a row's end, so that a group of [`LANES`] blocks starting at any
/// block of the row can read its connections whole.
const CONNECTION_PADDING: usize = LANES + 1;

/// [`texel_span`] over the lanes, for boxes `lo..hi` (x and y arrays): per lane the kind, 0
/// for [`Span::Empty`], 1 for [`Span::Range`] and 2 for [`Span::Exact`], and the first and
/// last texel (i, j) of the span (they only mean something for kind 1). Without branches,
/// so that it compiles to vector instructions.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lanes are indexed alike in every array
fn lane_spans(lo: [&[f32; LANES]; 2], hi: [&[f32; LANES]; 2], max: f32, span: &mut LaneSpans) {
    // `texel_span`'s bounds `ceil(max(l, 0))` and `min(h, max) as i32`, in f32 and then
    // through `small_int` (a float-to-integer cast saturates lane by lane, which does not
    // vectorize well): where the axis is not out of the map, `0 ≤ l ≤ max` or `l < 0`, and
    // `0 ≤ h`, so both are integers in [0, max] and equal to the casts. Elsewhere the kind
    // is not 1 and the bounds mean nothing.
    #[inline(always)]
    fn axis(lo: f32, hi: f32, max: f32) -> (bool, i32, i32) {
        let (la, ha) = (lo.abs(), hi.abs());
        let m = 0.01 + (if la > ha { la } else { ha }) * 1e-5;
        let (l, h) = (lo - m, hi + m);
        let first = l.max(0.0).min(max).ceil();
        let last = h.max(0.0).min(max).floor();
        ((h < 0.0) | (l > max), small_int(first), small_int(last))
    }
    for l in 0..LANES {
        let (x0, y0, x1, y1) = (lo[0][l], lo[1][l], hi[0][l], hi[1][l]);
        let nan = x0.is_nan() | y0.is_nan() | x1.is_nan() | y1.is_nan();
        let (out_x, i0, i1) = axis(x0, x1, max);
        let (out_y, j0, j1) = axis(y0, y1, max);
        let empty = out_x | out_y | (i0 > i1) | (j0 > j1);
        span.kind[l] = if nan {
            2
        } else if empty {
            0
        } else {
            1
        };
        (span.first[0][l], span.first[1][l], span.last[0][l], span.last[1][l]) = (i0, j0, i1, j1);
    }
}

/// What [`lane_spans`] gives.
struct LaneSpans {
    kind: [i32; LANES],
    first: [[i32; LANES]; 2],
    last: [[i32; LANES]; 2],
}

impl LaneSpans {
    fn new() -> Self {
        LaneSpans { kind: [0; LANES], first: [[0; LANES]; 2], last: [[0; LANES]; 2] }
    }
}

/// The corners of a group of [`LANES`] blocks, in winding order, per lane.
struct GroupCorners {
    n: [[[f32; LANES]; 3]; 4],
    g2: [[f32; LANES]; 4],
    front: [[[f32; LANES]; 2]; 4],
    back: [[[f32; LANES]; 2]; 4],
}

impl GroupCorners {
    fn new() -> Box<GroupCorners> {
        Box::new(GroupCorners {
            n: [[[0.0; LANES]; 3]; 4],
            g2: [[0.0; LANES]; 4],
            front: [[[0.0; LANES]; 2]; 4],
            back: [[[0.0; LANES]; 2]; 4],
        })
    }

    /// Loads the blocks `x0..x0 + LANES` of the block row between `top` and `bottom`.
    #[inline(always)]
    fn load(&mut self, top: &CornerRow, bottom: &CornerRow, x0: usize) {
        let g = self;
        for (k, (dx, dy)) in CORNERS.iter().enumerate() {
            let row = if *dy == 0 { top } else { bottom };
            let s = x0 + dx;
            for a in 0..3 {
                g.n[k][a].copy_from_slice(&row.n[a][s..s + LANES]);
            }
            g.g2[k].copy_from_slice(&row.g2[s..s + LANES]);
            for a in 0..2 {
                g.front[k][a].copy_from_slice(&row.front[a][s..s + LANES]);
                g.back[k][a].copy_from_slice(&row.back[a][s..s + LANES]);
            }
        }
    }
}

/// What the lane pass found for each block of a group that is a smooth quad: whether it is
/// oversized, whether the lanes decided its texels (`done`; otherwise [`rasterize`] does),
/// and for those, per face the first texel of its span and per texel of the span (at most
/// [`LANE_SPAN`]² of them, in the order of [`rasterize`]) what [`rasterize`] does there:
/// 0 nothing, 1 take the f32 interpolation at bilinear coordinates `st`, 2 leave it to the
/// exact polygon.
struct GroupQuads {
    oversized: [bool; LANES],
    done: [bool; LANES],
    origin: [[[i32; LANES]; 2]; 2],
    code: [[[u32; LANES]; SLOTS]; 2],
    st: [[[[f32; LANES]; 2]; SLOTS]; 2],
    /// Per lane, bit `face · SLOTS + slot` set where `code` is not 0.
    texels: [u32; LANES],
}

impl GroupQuads {
    fn new() -> Box<GroupQuads> {
        Box::new(GroupQuads {
            oversized: [false; LANES],
            done: [false; LANES],
            origin: [[[0; LANES]; 2]; 2],
            code: [[[0; LANES]; SLOTS]; 2],
            st: [[[[0.0; LANES]; 2]; SLOTS]; 2],
            texels: [0; LANES],
        })
    }
}

/// Texels per axis of a span that the lanes decide (larger spans go to [`rasterize`]).
const LANE_SPAN: i32 = 4;

/// Texels of a span that the lanes decide.
const SLOTS: usize = (LANE_SPAN * LANE_SPAN) as usize;

/// `cur.max(v)` for `cur` not NaN, as one select, which vectorizes: like `f32::max`, a NaN
/// `v` leaves `cur`.
#[inline(always)]
fn lane_max(cur: f32, v: f32) -> f32 {
    if v > cur {
        v
    } else {
        cur
    }
}

/// `cur.min(v)` for `cur` not NaN, as one select (see [`lane_max`]).
#[inline(always)]
fn lane_min(cur: f32, v: f32) -> f32 {
    if v < cur {
        v
    } else {
        cur
    }
}

/// [`fast_bilinear`]'s classification of a coordinate `v` with margin `m`: 0 outside, 1
/// inside, 2 undecided (NaN included), without branches.
#[inline(always)]
fn lane_classify(v: f32, m: f32) -> u32 {
    let outside = (v < -m) | (v > 1.0 + m);
    let inside = (v >= m) & (v <= 1.0 - m);
    (!outside as u32) * (1 + !inside as u32)
}

/// One root `t` of [`fast_bilinear`]'s quadratic (plane corners `p`, point `q`): 0 to look
/// at the next root, 1 inside at `(s, t)`, 2 undecided; and `s`.
#[inline(always)]
fn lane_root(t: f32, p: [(f32, f32); 4], q: (f32, f32), m: f32) -> (u32, f32) {
    let (p0, p1, p2, p3) = (p[0], p[1], p[2], p[3]);
    let e = (p1.0 - p0.0, p1.1 - p0.1);
    let f = (p3.0 - p0.0, p3.1 - p0.1);
    let g = (p0.0 - p1.0 + p2.0 - p3.0, p0.1 - p1.1 + p2.1 - p3.1);
    let h = (q.0 - p0.0, q.1 - p0.1);
    let ct = (t.abs() <= 2.0) as u32 * lane_classify(t, m);
    let den = (e.0 + g.0 * t, e.1 + g.1 * t);
    let num = (h.0 - f.0 * t, h.1 - f.1 * t);
    let (a, b) = if den.0.abs() >= den.1.abs() { (num.0, den.0) } else { (num.1, den.1) };
    let s = a / b;
    let den_max = if den.0.abs() > den.1.abs() { den.0.abs() } else { den.1.abs() };
    let e_max = if e.0.abs() > e.1.abs() { e.0.abs() } else { e.1.abs() };
    let far_s = 2 * (den_max * 1e3 < e_max) as u32;
    let cs = if s.abs() > 2.0 { far_s } else { lane_classify(s, m) };
    (if ct == 1 { cs } else { ct }, s)
}

/// The lane form of [`rasterize`] for the smooth quads of a group (`quad`): the size
/// test, [`face_spans`], [`Hull`], [`FastPolygon`] and its per-texel test, with the same
/// operations in the same order, so that each lane gives the bits the scalar code gives.
/// Every innermost loop runs over the lanes, so that it compiles to vector instructions.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lanes are indexed alike in every array
fn quads_in_lanes(c: &GroupCorners, quad: &[bool; LANES], r: &Raster, out: &mut GroupQuads) {
    const PAIRS: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
    let grid = &r.grid;
    // Only the slots marked in `texels` are read: the rest of `code` and `st` may hold an
    // earlier group's values.
    out.texels = [0; LANES];
    // Size test (and the smallest dot product, in `FastPolygon::new`'s order).
    let mut oversized = [false; LANES];
    let mut min_dot = [1.0f32; LANES];
    for (i, j) in PAIRS {
        let (a, b) = (&c.n[i], &c.n[j]);
        for l in 0..LANES {
            let d = a[0][l] * b[0][l] + a[1][l] * b[1][l] + a[2][l] * b[2][l];
            oversized[l] |= d < r.cos_max;
            min_dot[l] = lane_min(min_dot[l], d);
        }
    }
    // Spans (`face_spans`).
    let mut lo = [[f32::INFINITY; LANES]; 4];
    let mut hi = [[f32::NEG_INFINITY; LANES]; 4];
    let mut r2_max = [0.0f32; LANES];
    let mut chord = [0.0f32; LANES];
    for k in 0..4 {
        let next = (k + 1) % 4;
        for a in 0..2 {
            for l in 0..LANES {
                let v = c.front[k][a][l];
                lo[a][l] = if lo[a][l] < v { lo[a][l] } else { v };
                hi[a][l] = if hi[a][l] > v { hi[a][l] } else { v };
                let v = c.back[k][a][l];
                lo[a + 2][l] = if lo[a + 2][l] < v { lo[a + 2][l] } else { v };
                hi[a + 2][l] = if hi[a + 2][l] > v { hi[a + 2][l] } else { v };
            }
        }
        for l in 0..LANES {
            r2_max[l] = lane_max(r2_max[l], c.g2[k][l]);
            let (dx, dy) = (c.back[next][0][l] - c.back[k][0][l], c.back[next][1][l] - c.back[k][1][l]);
            chord[l] = lane_max(chord[l], (dx * dx + dy * dy).sqrt());
        }
    }
    let mut spans = [LaneSpans::new(), LaneSpans::new()];
    lane_spans([&lo[0], &lo[1]], [&hi[0], &hi[1]], grid.max, &mut spans[0]);
    let mut bend = [0.0f32; LANES];
    let (mut back_lo, mut back_hi) = ([[0.0f32; LANES]; 2], [[0.0f32; LANES]; 2]);
    for l in 0..LANES {
        let r_max = r2_max[l].sqrt();
        bend[l] = chord[l] * grid.h * r_max;
        let pad = chord[l] * chord[l] * grid.h * r_max * 1.001;
        for a in 0..2 {
            back_lo[a][l] = lo[a + 2][l] - pad;
            back_hi[a][l] = hi[a + 2][l] + pad;
        }
    }
    lane_spans([&back_lo[0], &back_lo[1]], [&back_hi[0], &back_hi[1]], grid.max, &mut spans[1]);
    for l in 0..LANES {
        let back = spans[1].kind[l];
        spans[1].kind[l] = if r2_max[l] < 1.0 - 1e-5 {
            0
        } else if bend[l].is_nan() | (bend[l] >= 0.099) {
            2
        } else {
            back
        };
    }
    let mut fits = [true; LANES];
    for (f, s) in spans.iter().enumerate() {
        out.origin[f] = s.first;
        for l in 0..LANES {
            let small = (s.last[0][l] - s.first[0][l] < LANE_SPAN) & (s.last[1][l] - s.first[1][l] < LANE_SPAN);
            fits[l] &= (s.kind[l] == 0) | ((s.kind[l] == 1) & small);
        }
    }
    for l in 0..LANES {
        out.oversized[l] = oversized[l] & quad[l];
        out.done[l] = quad[l] & !oversized[l] & fits[l];
    }
    let mut busy = [[false; LANES]; 2];
    for f in 0..2 {
        for l in 0..LANES {
            busy[f][l] = out.done[l] & (spans[f].kind[l] == 1);
        }
    }
    if !busy.iter().flatten().any(|&b| b) {
        return;
    }
    // The hull's edges (`Hull::new`).
    let mut edge = [[[0.0f32; LANES]; 5]; 4];
    let mut scale = [0.0f32; LANES];
    for k in 0..4 {
        let (next, m0, m1) = ((k + 1) % 4, (k + 2) % 4, (k + 3) % 4);
        for l in 0..LANES {
            let p = |k: usize| (c.front[k][0][l], c.front[k][1][l]);
            let a = p(k);
            let d = (p(next).0 - a.0, p(next).1 - a.1);
            let (o0, o1) = (p(m0), p(m1));
            let e0 = d.0 * (o0.1 - a.1) - d.1 * (o0.0 - a.0);
            let e1 = d.0 * (o1.1 - a.1) - d.1 * (o1.0 - a.0);
            let (pos, neg) = (e0 >= 0.0 && e1 >= 0.0, e0 <= 0.0 && e1 <= 0.0);
            let sign = if pos {
                1.0
            } else if neg {
                -1.0
            } else {
                0.0
            };
            edge[k][0][l] = a.0;
            edge[k][1][l] = a.1;
            edge[k][2][l] = d.0;
            edge[k][3][l] = d.1;
            edge[k][4][l] = sign;
            let (ax, ay) = (a.0.abs(), a.1.abs());
            scale[l] = lane_max(scale[l], if ax > ay { ax } else { ay });
        }
    }
    // The f32 polygon (`FastPolygon::new`).
    let mut sum = [[0.0f32; LANES]; 3];
    for k in 0..4 {
        for a in 0..3 {
            for l in 0..LANES {
                sum[a][l] += c.n[k][a][l];
            }
        }
    }
    let mut basis = [[[0.0f32; LANES]; 3]; 3];
    let mut fast_ok = [false; LANES];
    // Separate loops, without short-circuits, so that each compiles to vector instructions.
    for l in 0..LANES {
        // `!(NaN | ≤)`: one comparison, false for NaN.
        fast_ok[l] = min_dot[l] > r.fast_limits.cos_max + 1e-5;
    }
    if r.fast_limits.eta > 0.0 {
        for l in 0..LANES {
            let d = min_dot[l] - 1e-5;
            let t = 0.5 * (2.0 - 2.0 * d).max(0.0).sqrt() * 1.001 + 1e-6;
            fast_ok[l] &= (t < 0.49) & (r.fast_limits.eta * t / (1.0 - t) < 690.0);
        }
    }
    for l in 0..LANES {
        let s = [sum[0][l], sum[1][l], sum[2][l]];
        let recip = 1.0 / (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
        let n0 = [s[0] * recip, s[1] * recip, s[2] * recip];
        // `Vec3::any_orthonormal_vector` and the cross product.
        let sign = n0[2].signum();
        let a = -1.0 / (sign + n0[2]);
        let b = n0[0] * n0[1] * a;
        let u = [b, sign + n0[1] * n0[1] * a, -n0[1]];
        let v = [n0[1] * u[2] - u[1] * n0[2], n0[2] * u[0] - u[2] * n0[0], n0[0] * u[1] - u[0] * n0[1]];
        for a in 0..3 {
            basis[0][a][l] = n0[a];
            basis[1][a][l] = u[a];
            basis[2][a][l] = v[a];
        }
    }
    let mut plane = [[[0.0f32; LANES]; 2]; 4];
    for k in 0..4 {
        for l in 0..LANES {
            let n = [c.n[k][0][l], c.n[k][1][l], c.n[k][2][l]];
            let dot = |b: &[[f32; LANES]; 3]| n[0] * b[0][l] + n[1] * b[1][l] + n[2] * b[2][l];
            let d = dot(&basis[0]);
            plane[k][0][l] = dot(&basis[1]) / d;
            plane[k][1][l] = dot(&basis[2]) / d;
        }
    }
    let mut longest2 = [0.0f32; LANES];
    for (a, b) in [(0, 1), (1, 2), (2, 3), (3, 0), (0, 2), (1, 3)] {
        for l in 0..LANES {
            let (dx, dy) = (plane[b][0][l] - plane[a][0][l], plane[b][1][l] - plane[a][1][l]);
            longest2[l] = lane_max(longest2[l], dx * dx + dy * dy);
        }
    }
    let mut margin = [0.0f32; LANES];
    for l in 0..LANES {
        let ca = (plane[2][0][l] - plane[0][0][l], plane[2][1][l] - plane[0][1][l]);
        let db = (plane[3][0][l] - plane[1][0][l], plane[3][1][l] - plane[1][1][l]);
        let area2 = ca.0 * db.1 - ca.1 * db.0;
        // The longest length is the root of the largest square (the root is monotonic).
        let width = area2.abs() / longest2[l].sqrt();
        let m = 4.0 * FAST_PLANE_ERROR / width;
        // `!(NaN | >)`: one comparison, false for NaN.
        fast_ok[l] &= m <= FAST_MAX_MARGIN;
        margin[l] = m;
    }
    // The texels of the spans (the loop of `rasterize`).
    for f in 0..2 {
        // Per lane, bit `slot` set for the slots its span holds (at most `LANE_SPAN` ×
        // `LANE_SPAN` where busy), and the slots some lane holds.
        const _: () = assert!(2 * SLOTS <= 32, "both faces' slots are bits of one u32");
        let mut slots = [0u32; LANES];
        let [last_i, last_j] = &spans[f].last;
        for l in 0..LANES {
            let (wi, wj) = (last_i[l] - out.origin[f][0][l], last_j[l] - out.origin[f][1][l]);
            // One row of wi + 1 columns, shifted to each of the wj + 1 rows.
            let columns = (1u32 << (wi + 1).clamp(0, LANE_SPAN)) - 1;
            let rows = (wj + 1).clamp(0, LANE_SPAN);
            let mut mask = 0;
            for row in 0..LANE_SPAN {
                mask |= if rows > row { columns << (row * LANE_SPAN) } else { 0 };
            }
            slots[l] = if busy[f][l] { mask } else { 0 };
        }
        let any = slots.iter().fold(0, |a, &s| a | s);
        for slot in 0..SLOTS {
            if any & (1 << slot) == 0 {
                continue;
            }
            let (di, dj) = (slot as i32 % LANE_SPAN, slot as i32 / LANE_SPAN);
            let mut wanted = [false; LANES];
            for l in 0..LANES {
                wanted[l] = slots[l] & (1 << slot) != 0;
            }
            let mut uv = [[0.0f32; LANES]; 3];
            let mut at = [[0.0f32; LANES]; 2];
            for l in 0..LANES {
                let (i, j) = ((out.origin[f][0][l] + di) as f32, (out.origin[f][1][l] + dj) as f32);
                let (u, v) = ((i - grid.c) * grid.h, (grid.c - j) * grid.h);
                uv[0][l] = u;
                uv[1][l] = v;
                uv[2][l] = u * u + v * v;
                at[0][l] = i;
                at[1][l] = j;
            }
            if f == 1 {
                for l in 0..LANES {
                    let (u, v, r2) = (uv[0][l], uv[1][l], uv[2][l]);
                    at[0][l] = (u / r2) * grid.inv_h + grid.c;
                    at[1][l] = grid.c - (v / r2) * grid.inv_h;
                }
            }
            let mut excluded = [false; LANES];
            for e in &edge {
                for l in 0..LANES {
                    let (a, d, sign) = ((e[0][l], e[1][l]), (e[2][l], e[3][l]), e[4][l]);
                    let rr = (at[0][l] - a.0, at[1][l] - a.1);
                    let ev = (d.0 * rr.1 - d.1 * rr.0) * sign;
                    let (ld, lr) = (d.0.abs() + d.1.abs(), rr.0.abs() + rr.1.abs());
                    let tol = 1e-5 * (scale[l] + ld + lr) * (ld + lr);
                    excluded[l] |= ev < -tol;
                }
            }
            // `FastPolygon::coordinates` and `fast_bilinear`, in short loops that compile
            // to vector instructions.
            let mut q = [[0.0f32; LANES]; 2];
            let mut undecided = [false; LANES];
            for l in 0..LANES {
                let r2 = uv[2][l];
                let dir = (uv[0][l], uv[1][l], if f == 0 { 1.0 } else { r2 });
                let dot = |b: &[[f32; LANES]; 3]| dir.0 * b[0][l] + dir.1 * b[1][l] + dir.2 * b[2][l];
                let d = dot(&basis[0]);
                let near_polygon = (d > 0.0) & (d * d > 0.25 * (dir.0 * dir.0 + dir.1 * dir.1 + dir.2 * dir.2));
                undecided[l] = !near_polygon;
                q[0][l] = dot(&basis[1]) / d;
                q[1][l] = dot(&basis[2]) / d;
            }
            let mut roots = [[0.0f32; LANES]; 2];
            for l in 0..LANES {
                let pt = |k: usize| (plane[k][0][l], plane[k][1][l]);
                let (p0, p1, p2, p3) = (pt(0), pt(1), pt(2), pt(3));
                let e = (p1.0 - p0.0, p1.1 - p0.1);
                let fv = (p3.0 - p0.0, p3.1 - p0.1);
                let g = (p0.0 - p1.0 + p2.0 - p3.0, p0.1 - p1.1 + p2.1 - p3.1);
                let h = (q[0][l] - p0.0, q[1][l] - p0.1);
                let perp = |a: (f32, f32), b: (f32, f32)| a.0 * b.1 - a.1 * b.0;
                let k2 = perp(g, fv);
                let k1 = perp(e, fv) + perp(h, g);
                let k0 = perp(h, e);
                let disc = k1 * k1 - 4.0 * k0 * k2;
                undecided[l] |= disc.is_nan() | (disc < 0.01 * k1 * k1);
                let w = disc.sqrt();
                let big = -0.5 * (k1 + w.copysign(k1));
                let (near, far) = (k0 / big, big / k2);
                let first_far = k1 >= 0.0;
                roots[0][l] = if first_far { far } else { near };
                roots[1][l] = if first_far { near } else { far };
            }
            let mut found = [[0u32; LANES]; 2];
            let mut st = [[0.0f32; LANES]; 2];
            for ((found, st), roots) in found.iter_mut().zip(&mut st).zip(&roots) {
                for l in 0..LANES {
                    let pt = |k: usize| (plane[k][0][l], plane[k][1][l]);
                    (found[l], st[l]) =
                        lane_root(roots[l], [pt(0), pt(1), pt(2), pt(3)], (q[0][l], q[1][l]), margin[l]);
                }
            }
            for l in 0..LANES {
                let (c0, c1, s0, s1) = (found[0][l], found[1][l], st[0][l], st[1][l]);
                let first = c0 != 0;
                let code = if first { c0 } else { c1 };
                // 0 outside, 1 inside, 2 undecided, as `Fast` says; 2 too without an f32
                // polygon.
                let decided = if undecided[l] | !fast_ok[l] { 2 } else { code };
                let take = wanted[l] & (uv[2][l] <= 1.0) & !excluded[l];
                let code = if take { decided } else { 0 };
                out.code[f][slot][l] = code;
                out.texels[l] |= ((code != 0) as u32) << (f * SLOTS + slot);
                out.st[f][slot][0][l] = if first { s0 } else { s1 };
                out.st[f][slot][1][l] = if first { roots[0][l] } else { roots[1][l] };
            }
        }
    }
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
    let mut values: Vec<Vec3> = rayon::iter::repeat_n(Vec3::ZERO, g.len()).collect();
    let mut positions: Vec<Vec2> = rayon::iter::repeat_n(Vec2::ZERO, g.len()).collect();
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
/// there (BENCHMARKS.md, "Ground-truth scenes").
pub fn map_size_for_footprint(pixels: usize) -> usize {
    footprint_size(pixels, 64, 1024)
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
mod tests {
    use super::*;
    use crate::core::camera::reflect_view;
    use crate::core::frame::FrameInputs;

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

    /// A 2×2 block of pixels at `origin`: rectified directions and values in box order
    /// (0,0), (1,0), (0,1), (1,1), normals facing the camera, unit depth.
    fn square(origin: (usize, usize), rectified: Vec<Option<Vec3>>, value: Vec<Vec3>) -> ObjectPixels {
        ObjectPixels {
            x0: origin.0,
            y0: origin.1,
            width: 2,
            height: 2,
            rectified,
            normal: vec![Vec3::Z; 4],
            value,
            depth: vec![1.0; 4],
            report: PartialReport::default(),
        }
    }

    #[test]
    fn triangle_coordinates_are_normalized_spherical_barycentrics() {
        let a = DVec3::new(0.1, 0.0, 1.0).normalize();
        let b = DVec3::new(0.0, 0.12, 1.0).normalize();
        let c = DVec3::new(-0.08, -0.05, 1.0).normalize();
        let px =
            square((0, 0), vec![Some(a.as_vec3()), Some(b.as_vec3()), Some(c.as_vec3()), None], vec![Vec3::ONE; 4]);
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
        assert_eq!(map_size_for_footprint(9_000), 64);
        assert_eq!(map_size_for_footprint(16_000), 128);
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
            let px = square((0, 0), rect, vec![Vec3::ONE; 4]);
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

    /// Random small polygons (quads and triangles, at all distances from the rim of
    /// rectified directions): the quick spans and hull test of the rasterizer must keep every
    /// texel the exact tests accept, on both faces.
    #[test]
    fn quick_rejection_keeps_every_covered_texel() {
        let g = MapGeometry::new(64).unwrap();
        let mut rng = crate::core::test_rng::Rng(0x2545_f491_4f6c_dd1d);
        let mut rand = || 0.5 * (rng.next() + 1.0);
        let (mut checked, mut skipped_faces) = (0, 0);
        for k in 0..3000 {
            let theta = (1.0 + 88.9 * rand()).to_radians();
            let phi = std::f64::consts::TAU * rand();
            let c = DVec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
            let e1 = c.any_orthonormal_vector();
            let e2 = c.cross(e1);
            let size = 0.003 + 0.06 * rand() * rand();
            // Corners (0,0), (1,0), (1,1), (0,1) of a jittered square.
            let base = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
            let rect = base.map(|(a, b)| {
                let (ja, jb) = (rand() - 0.5, rand() - 0.5);
                (c + e1 * (a + ja) * size + e2 * (b + jb) * size).normalize().as_vec3()
            });
            if rect.iter().any(|n| n.z <= 1e-3) {
                continue;
            }
            let px =
                square((0, 0), vec![Some(rect[0]), Some(rect[1]), Some(rect[3]), Some(rect[2])], vec![Vec3::ONE; 4]);
            let omit = if k % 3 == 0 { (k / 3 % 4) as u8 } else { 4 };
            let Some(poly) = Polygon::new(&px, PolygonRef { x: 0, y: 0, omit }, &PartialOptions::default()) else {
                continue;
            };
            let grid = Grid::new(&g);
            let all: Vec<Corner> = px.rectified.iter().map(|&r| Corner::of(r, &grid)).collect();
            let corners: Vec<&Corner> = poly.corners[..poly.count].iter().map(|&i| &all[i]).collect();
            let spans = face_spans(&corners, &grid);
            let hull = Hull::new(&corners);
            for (face, span) in Face::BOTH.into_iter().zip(spans) {
                let exact = poly.texel_bounds(&g, face);
                let in_exact = |i: usize, j: usize| {
                    exact.is_some_and(|(i0, j0, i1, j1)| (i0..=i1).contains(&i) && (j0..=j1).contains(&j))
                };
                for j in 0..g.size() {
                    for i in 0..g.size() {
                        if !g.is_owned(i, j) || !in_exact(i, j) {
                            continue;
                        }
                        let Some(q) = texel_rectified(&g, face, i, j) else { continue };
                        if poly.coordinates(q).is_none() {
                            continue;
                        }
                        checked += 1;
                        match span {
                            Span::Empty => panic!("polygon {k}: {face:?} ({i}, {j}) covered, span empty"),
                            Span::Range(i0, j0, i1, j1) => assert!(
                                (i0..=i1).contains(&i) && (j0..=j1).contains(&j),
                                "polygon {k}: {face:?} ({i}, {j}) outside {:?}",
                                (i0, j0, i1, j1)
                            ),
                            Span::Exact => {}
                        }
                        let uv = g.uv(i, j);
                        let at = match face {
                            Face::Front => Vec2::new(i as f32, j as f32),
                            Face::Back => grid.texel(uv / uv.length_squared()),
                        };
                        assert!(!hull.excludes(at), "polygon {k}: {face:?} ({i}, {j}) excluded by the hull test");
                    }
                }
                if span == Span::Empty {
                    skipped_faces += 1;
                }
            }
        }
        assert!(checked > 2000 && skipped_faces > 100, "{checked} covered texels, {skipped_faces} faces skipped");
    }

    /// Random small quads and triangles (at all distances from the rim of rectified
    /// directions) and directions in and around them: the f32 interpolation decides only
    /// where the exact test agrees, within an eighth of its margin of the exact weights.
    #[test]
    fn quick_interpolation_agrees_with_the_exact_one() {
        let mut rng = crate::core::test_rng::Rng(0x9e37_79b9_7f4a_7c15);
        let mut rand = || 0.5 * (rng.next() + 1.0);
        let limits = FastLimits { cos_max: PartialOptions::default().max_polygon_angle.cos(), eta: 200.0 };
        let grid = Grid::new(&MapGeometry::new(64).unwrap());
        let (mut decided, mut undecided, mut inside, mut worst) = (0usize, 0usize, 0usize, 0.0f64);
        for k in 0..4000 {
            let theta = (1.0 + 88.9 * rand()).to_radians();
            let phi = std::f64::consts::TAU * rand();
            let c = DVec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
            let e1 = c.any_orthonormal_vector();
            let e2 = c.cross(e1);
            let size = 0.0003 + 0.02 * rand() * rand();
            let base = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
            let jitter = if k % 5 == 0 { 1.5 } else { 0.5 };
            let rect = base.map(|(a, b)| {
                let (ja, jb) = (jitter * (rand() - 0.5), jitter * (rand() - 0.5));
                let n = (c + e1 * (a + ja) * size + e2 * (b + jb) * size).normalize().as_vec3();
                n / n.length()
            });
            if rect.iter().any(|n| n.z <= 1e-3) {
                continue;
            }
            let px = square(
                (100, 200),
                vec![Some(rect[0]), Some(rect[1]), Some(rect[3]), Some(rect[2])],
                vec![Vec3::new(0.2, 1.0, 3.0), Vec3::new(0.3, 0.8, 2.5), Vec3::ONE, Vec3::ZERO],
            );
            let omit = if k % 3 == 0 { (k / 3 % 4) as u8 } else { 4 };
            let p = PolygonRef { x: 0, y: 0, omit };
            let Some(exact) = Polygon::new(&px, p, &PartialOptions::default()) else { continue };
            let all: Vec<Corner> = px.rectified.iter().map(|&r| Corner::of(r, &grid)).collect();
            let (corners, count) = corner_indices(&px, p);
            let cs: Vec<&Corner> = corners[..count].iter().map(|&i| &all[i]).collect();
            let mut offsets = [Vec2::ZERO; 4];
            let mut m = 0;
            for (kk, (dx, dy)) in CORNERS.iter().enumerate() {
                if kk as u8 != omit {
                    offsets[m] = Vec2::new(*dx as f32, *dy as f32);
                    m += 1;
                }
            }
            let Some(quick) = FastPolygon::new(&px, p, &cs, &corners, &offsets, &limits) else { continue };
            for _ in 0..40 {
                // A direction in the polygon's neighbourhood, on the front (z = 1) or back
                // (z = |g|²) form of its texel.
                let (a, b) = (3.0 * (rand() - 0.5), 3.0 * (rand() - 0.5));
                let d = (c + e1 * a * size + e2 * b * size).normalize();
                let g = (d.x / d.z, d.y / d.z);
                let dir = if rand() < 0.5 {
                    Vec3::new(g.0 as f32, g.1 as f32, 1.0)
                } else {
                    let r2 = g.0 * g.0 + g.1 * g.1;
                    let (u, v) = ((g.0 / r2) as f32, (g.1 / r2) as f32);
                    Vec3::new(u, v, u * u + v * v)
                };
                let want = exact.coordinates(dir.as_dvec3().normalize());
                match quick.coordinates(dir) {
                    Fast::Undecided => undecided += 1,
                    Fast::Outside => {
                        decided += 1;
                        assert!(want.is_none(), "polygon {k}: {dir} rejected, exact {want:?}");
                    }
                    Fast::Inside(l) => {
                        decided += 1;
                        inside += 1;
                        let want = want.unwrap_or_else(|| panic!("polygon {k}: {dir} accepted, exact rejects"));
                        for (x, y) in l.iter().zip(want) {
                            worst = worst.max((*x as f64 - y).abs() / quick.margin as f64);
                        }
                        let (value, pos) = quick.blend(&l);
                        let (v64, p64) = exact.blend(&px, &want);
                        assert!((value.as_dvec3() - v64).abs().max_element() < 4.0 * quick.margin as f64 / 8.0 + 1e-6);
                        assert!((pos.as_dvec2() - p64).abs().max_element() < 2.0 * quick.margin as f64 / 8.0 + 1e-4);
                    }
                }
            }
        }
        assert!(worst <= 0.125, "weights off by {worst} of the margin");
        assert!(decided > 50_000 && inside > 10_000 && undecided * 10 < decided, "{decided} {inside} {undecided}");
        println!("decided {decided}, inside {inside}, undecided {undecided}, worst {worst} of the margin");
    }

    /// A bumpy object with a crease and a depth step, so that it has triangles at patch
    /// borders, folds of the reflection and texels on both faces.
    fn bumpy_object(width: usize, height: usize) -> ObjectPixels {
        let n = width * height;
        let mut px = ObjectPixels {
            x0: 3,
            y0: 5,
            width,
            height,
            rectified: vec![None; n],
            normal: vec![Vec3::ZERO; n],
            value: vec![Vec3::ZERO; n],
            depth: vec![1.0; n],
            report: PartialReport::default(),
        };
        for y in 0..height {
            for x in 0..width {
                let k = y * width + x;
                let (u, v) = (x as f32 / width as f32 * 2.0 - 1.0, y as f32 / height as f32 * 2.0 - 1.0);
                if (x * 7 + y * 13) % 97 == 0 {
                    continue;
                }
                let crease = if u > 0.2 { 0.6 } else { 0.0 };
                let nrm = Vec3::new(1.6 * u + crease + 0.3 * (9.0 * v).sin(), 1.4 * v, 0.35).normalize();
                let r = reflect_view(nrm, Vec3::Z);
                let rz = r + Vec3::Z;
                if rz.length() < SILHOUETTE_EPSILON {
                    continue;
                }
                px.rectified[k] = Some(rz / rz.length());
                px.normal[k] = nrm;
                px.value[k] = Vec3::new(0.5 + r.x, 1.0 + 0.3 * r.y, 2.0 + r.z * r.x);
                px.depth[k] = if v > 0.5 { 1.3 } else { 1.0 };
            }
        }
        px
    }

    #[test]
    fn the_map_matches_the_straightforward_reconstruction() {
        use super::super::partial_reference::reference_reconstruction;
        use crate::core::frame::ShadingInput;
        use crate::core::image::ImageView;
        let env = |r: Vec3| Vec3::new(0.5 + 0.3 * r.x, 0.4 + 0.2 * r.y * r.z, 0.3 + 0.25 * r.z);
        let size = 120;
        let (normal, refl) = sphere_frame(size, 55.0, env);
        let nv = ImageView::packed("normal", &normal, size, size, 3).unwrap();
        let rv = ImageView::packed("reflection", &refl, size, size, 3).unwrap();
        let mut frame = FrameInputs::new(rv, ShadingInput::Total { shading: rv, color: None }, nv);
        frame.reflection = Some(ShadingInput::Total { shading: rv, color: None });
        let sphere = gather_object(&frame, 0.0, &PartialOptions::default()).unwrap().unwrap();
        let bumpy = bumpy_object(90, 70);
        let opts = PartialOptions::default();
        let large = PartialOptions { eta: 3000.0, max_polygon_angle: 0.5, ..PartialOptions::default() };
        for (name, px, opts) in
            [("sphere", &sphere, &opts), ("bumpy", &bumpy, &opts), ("bumpy, η 3000", &bumpy, &large)]
        {
            for size in [16, 64] {
                let g = MapGeometry::new(size).unwrap();
                let new = partial_reconstruction(px, g, opts).unwrap();
                let reference = reference_reconstruction(px, g, opts).unwrap();
                assert_eq!(new.report, reference.report, "{name} at {size}");
                assert_eq!(new.known, reference.known, "{name} at {size}");
                assert!(new.report.triangles > 0 || name == "sphere", "{name}: {:?}", new.report);
                // Texels the f32 interpolation decides take weights off by the f32 rounding
                // of the texel's place in the polygon, at most ≈ 1.7e-7 / width
                // (`quick_interpolation_agrees_with_the_exact_one`); these objects' polygons
                // are wider than 2e-3 rad, so the weights are within 1e-4 and a value within
                // 1e-4 of the largest difference between two connected pixels' values,
                // a position within 2e-4 px (corners are at most √2 px apart), besides the
                // final f32 rounding.
                let mut spread = 0.0f32;
                for y in 0..px.height - 1 {
                    for x in 0..px.width - 1 {
                        let k = y * px.width + x;
                        for m in [k + 1, k + px.width, k + px.width + 1] {
                            if px.rectified[k].is_some() && px.rectified[m].is_some() {
                                spread = spread.max((px.value[k] - px.value[m]).abs().max_element());
                            }
                        }
                    }
                }
                let (mut worst_value, mut worst_pos) = (0.0f32, 0.0f32);
                for k in 0..g.len() {
                    let (a, b) = (new.values.texels()[k], reference.values.texels()[k]);
                    let (p, q) = (new.positions.texels()[k], reference.positions.texels()[k]);
                    let dv = (a - b).abs().max_element() - 2e-7 * b.abs().max_element().max(1.0);
                    let dp = (p - q).abs().max_element() - 2e-7 * q.abs().max_element().max(1.0);
                    worst_value = worst_value.max(dv / spread);
                    worst_pos = worst_pos.max(dp);
                    assert!(dv <= 1e-4 * spread, "{name} at {size}, {k}: {a} vs {b}");
                    assert!(dp <= 2e-4, "{name} at {size}, {k}: {p} vs {q}");
                }
                println!("{name} at {size}: value error ≤ {worst_value:e} of {spread}, position {worst_pos:e} px");
            }
        }
    }

    /// Every polygon rasterized one by one by [`rasterize`] (the scalar path), in pixel
    /// order, as [`rasterize_rows`] did before its lanes.
    fn rasterize_rows_one_by_one(r: &Raster, rows: std::ops::Range<usize>, opts: &PartialOptions) -> Chunk {
        let px = r.px;
        let s = Smoothness { px, cos_step: opts.max_normal_step.cos(), depth_step: opts.max_depth_step };
        let w = px.width;
        let mut chunk = Chunk { contributions: [Vec::new(), Vec::new()], quads: 0, triangles: 0, oversized: 0 };
        for y in rows {
            for x in 0..w - 1 {
                let idx = CORNERS.map(|(dx, dy)| (y + dy) * w + x + dx);
                let corners = idx.map(|k| Corner::of(px.rectified[k], &r.grid));
                let block = [&corners[0], &corners[1], &corners[2], &corners[3]];
                if idx.iter().filter(|&&k| px.rectified[k].is_some()).count() < 3 {
                    continue;
                }
                let side = [0, 1, 2, 3].map(|k| s.connected(idx[k], idx[(k + 1) % 4]));
                if side.iter().all(|&b| b) {
                    rasterize(r, PolygonRef { x: x as u32, y: y as u32, omit: 4 }, idx, &block, 4, &mut chunk);
                    continue;
                }
                for omit in 0..4 {
                    let (a, b, c) = ((omit + 1) % 4, (omit + 2) % 4, (omit + 3) % 4);
                    if side[a] && side[b] && s.connected(idx[a], idx[c]) {
                        let p = PolygonRef { x: x as u32, y: y as u32, omit: omit as u8 };
                        rasterize(r, p, idx, &block, omit, &mut chunk);
                    }
                }
            }
        }
        chunk
    }

    /// The lanes give, polygon by polygon and texel by texel, the bits of the scalar path:
    /// the same texels (none dropped, none added), values and positions, on objects whose
    /// polygons span from a fraction of a texel to many texels on both faces.
    #[test]
    fn the_lanes_give_the_scalar_contributions() {
        let env = |r: Vec3| Vec3::new(0.5 + 0.3 * r.x, 0.4 + 0.2 * r.y * r.z, 0.3 + 0.25 * r.z);
        let (normal, refl) = sphere_frame(150, 70.0, env);
        let sphere = {
            use crate::core::frame::ShadingInput;
            use crate::core::image::ImageView;
            let nv = ImageView::packed("normal", &normal, 150, 150, 3).unwrap();
            let rv = ImageView::packed("reflection", &refl, 150, 150, 3).unwrap();
            let mut frame = FrameInputs::new(rv, ShadingInput::Total { shading: rv, color: None }, nv);
            frame.reflection = Some(ShadingInput::Total { shading: rv, color: None });
            gather_object(&frame, 0.0, &PartialOptions::default()).unwrap().unwrap()
        };
        let bumpy = bumpy_object(120, 90);
        let opts = PartialOptions::default();
        let (mut compared, mut polygons) = (0, 0);
        for (name, px) in [("sphere", &sphere), ("bumpy", &bumpy)] {
            for size in [16, 64, 256, 1024] {
                let geometry = MapGeometry::new(size).unwrap();
                let raster = Raster {
                    px,
                    geometry,
                    grid: Grid::new(&geometry),
                    cos_max: opts.max_polygon_angle.cos(),
                    limits: SizeLimits::new(&opts),
                    fast_limits: FastLimits { cos_max: opts.max_polygon_angle.cos(), eta: opts.eta },
                };
                for start in (0..px.height - 1).step_by(CHUNK_ROWS) {
                    let rows = start..(start + CHUNK_ROWS).min(px.height - 1);
                    let lanes = rasterize_rows(&raster, rows.clone(), &opts);
                    let scalar = rasterize_rows_one_by_one(&raster, rows, &opts);
                    let counts = |c: &Chunk| (c.quads, c.triangles, c.oversized);
                    assert_eq!(counts(&lanes), counts(&scalar), "{name} at {size}, rows from {start}");
                    polygons += scalar.quads + scalar.triangles;
                    for f in 0..2 {
                        let (a, b) = (&lanes.contributions[f], &scalar.contributions[f]);
                        assert_eq!(a.len(), b.len(), "{name} at {size}, rows from {start}, face {f}");
                        for (a, b) in a.iter().zip(b) {
                            let key = |c: &Contribution| (c.texel, c.polygon.x, c.polygon.y, c.polygon.omit);
                            let bits = |c: &Contribution| {
                                (c.value.to_array().map(f32::to_bits), c.pos.to_array().map(f32::to_bits))
                            };
                            assert_eq!(key(a), key(b), "{name} at {size}");
                            assert_eq!(bits(a), bits(b), "{name} at {size}, texel {}", a.texel);
                            compared += 1;
                        }
                    }
                }
            }
        }
        assert!(compared > 50_000 && polygons > 50_000, "{compared} contributions of {polygons} polygons");
    }

    #[test]
    fn the_map_is_the_same_whatever_the_thread_count() {
        let px = bumpy_object(150, 110);
        let g = MapGeometry::new(64).unwrap();
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let m = pool.install(|| partial_reconstruction(&px, g, &PartialOptions::default()).unwrap());
            let v: Vec<u32> = m.values.texels().iter().flat_map(|v| v.to_array()).map(f32::to_bits).collect();
            let p: Vec<u32> = m.positions.texels().iter().flat_map(|v| v.to_array()).map(f32::to_bits).collect();
            (v, p, m.known, m.report)
        };
        let one = run(1);
        assert!(one.3.known_texels > 1000, "{:?}", one.3);
        assert!(one == run(2) && one == run(3));
    }
}
