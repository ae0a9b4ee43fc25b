//! One object's environments as a block of RGBA rows: the layout the environments file
//! ([`super::envfile`]) and the OpenFX atlas (`ofx::atlas`) share, with the checks both
//! make when they read a block back.
//!
//! A block starts at its first row `row` of a row-major grid of RGBA float pixels (row 0 at
//! the top, as a viewer shows it):
//!
//! | rows | pixels | R G B | A |
//! | --- | --- | --- | --- |
//! | `row` | `i < (order+1)²` | SH coefficient `i = l(l+1)+m` of the diffuse environment | 0 |
//! | `row + 1` … `row + d` | `x < 2d` | 0 | normal-distance map: angle (rad) to the nearest fitted normal |
//! | `row + 1 + d` … `row + d + s` | `x < 2s` | reflection map (albedo-free, ghost texels included) | angle (rad) to the nearest covered texel |
//!
//! `d` and `s` are the maps' texels per face side (0 where the object has no such map).
//! Texel `(i, j)` of face `f` (0 front, 1 back, rows as in `core::reflection::map`) is pixel
//! `(f·size + i, first row of the map + j)`.
//!
//! Also shared: a colour curve (`core::reflection::view_angle`) as its two ends, both 0
//! where the object has none, and the reflection statistics as one table of named fields
//! ([`REFLECTION_STATS`]) in the order the atlas stores them.

use crate::core::diffuse::sun::DirectionalLight;
use crate::core::environments::ObjectEnvironment;
use crate::core::reflection::environment::ReflectionStats;
use crate::core::reflection::holefill::HoleFillReport;
use crate::core::reflection::map::Texel;
use crate::core::reflection::partial::PartialReport;
use crate::core::reflection::view_angle::AngleCurve;
use crate::core::reflection::{MapGeometry, SphereMap};
use crate::core::sh::{num_coeffs, ShRgb};
use glam::Vec4;

/// A grid of RGBA pixels a block is read from: pixel `(x, row)`, row 0 at the top.
pub trait Grid {
    fn rgba(&self, x: usize, row: usize) -> [f32; 4];
}

/// A grid of RGBA pixels a block is written into (every pixel starts at 0).
pub trait GridMut {
    fn set_rgba(&mut self, x: usize, row: usize, rgba: [f32; 4]);
}

/// The sizes of an object's maps (texels per face side; 0 = no such map).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MapSizes {
    pub normal_distance: usize,
    pub reflection: usize,
}

impl MapSizes {
    pub fn of(o: &ObjectEnvironment) -> Self {
        MapSizes {
            normal_distance: o.normal_distance.as_ref().map_or(0, |m| m.size()),
            reflection: o.reflection.as_ref().map_or(0, |r| r.size()),
        }
    }

    /// Rows of the block: the SH row and the maps.
    pub fn rows(&self) -> usize {
        1 + self.normal_distance + self.reflection
    }

    /// Pixels the maps' rows need (0 without a map).
    pub fn map_width(&self) -> usize {
        2 * self.normal_distance.max(self.reflection)
    }
}

/// What a block holds, read back and checked.
pub struct Block {
    pub diffuse: ShRgb,
    pub normal_distance: Option<SphereMap<f32>>,
    /// The reflection map packed as [`crate::core::reflection::environment::ReflectionEnvironment::from_packed`] takes it.
    pub reflection: Option<SphereMap<Vec4>>,
}

fn put_map<T: Texel>(grid: &mut impl GridMut, row: usize, map: &SphereMap<T>, rgba: impl Fn(T) -> [f32; 4]) {
    let g = *map.geometry();
    for (k, &t) in map.texels().iter().enumerate() {
        let (face, i, j) = g.texel(k);
        grid.set_rgba(face as usize * g.size() + i, row + j, rgba(t));
    }
}

fn get_map(grid: &impl Grid, row: usize, g: MapGeometry) -> Vec<[f32; 4]> {
    (0..g.len())
        .map(|k| {
            let (face, i, j) = g.texel(k);
            grid.rgba(face as usize * g.size() + i, row + j)
        })
        .collect()
}

/// Writes `o`'s block at `row`; returns its map sizes.
pub fn write(grid: &mut impl GridMut, row: usize, o: &ObjectEnvironment) -> MapSizes {
    for (i, c) in o.diffuse.coeffs().iter().enumerate() {
        grid.set_rgba(i, row, [c[0], c[1], c[2], 0.0]);
    }
    let sizes = MapSizes::of(o);
    if let Some(m) = &o.normal_distance {
        put_map(grid, row + 1, m, |d| [0.0, 0.0, 0.0, d]);
    }
    if let Some(r) = &o.reflection {
        put_map(grid, row + 1 + sizes.normal_distance, r.packed(), |v| v.to_array());
    }
    sizes
}

/// The index of the first non-finite value, if any.
fn first_non_finite(values: impl IntoIterator<Item = f32>) -> Option<usize> {
    values.into_iter().position(|v| !v.is_finite())
}

/// Reads and checks the block of id `id` at `row` (coefficients and map texels finite, map
/// sizes valid). The message of an error names the id and what is wrong.
pub fn read(grid: &impl Grid, row: usize, sizes: MapSizes, order: usize, id: f32) -> Result<Block, String> {
    let coeffs: Vec<[f32; 3]> = (0..num_coeffs(order))
        .map(|i| {
            let p = grid.rgba(i, row);
            [p[0], p[1], p[2]]
        })
        .collect();
    if let Some(i) = first_non_finite(coeffs.iter().flatten().copied()) {
        return Err(format!("SH coefficient {} of id {id} (row {row}) is not finite", i / 3));
    }
    let diffuse = ShRgb::from_coeffs(order, coeffs).map_err(|e| e.to_string())?;
    let geometry = |size: usize| MapGeometry::new(size).map_err(|e| format!("id {id}: {e}"));
    let non_finite = |what: &str, t: usize| format!("{what} of id {id} holds a non-finite value (texel {t})");
    let mut normal_distance = None;
    if sizes.normal_distance > 0 {
        let g = geometry(sizes.normal_distance)?;
        let d: Vec<f32> = get_map(grid, row + 1, g).iter().map(|p| p[3]).collect();
        if let Some(t) = first_non_finite(d.iter().copied()) {
            return Err(non_finite("the normal-distance map", t));
        }
        normal_distance = Some(SphereMap::from_texels(g, d).map_err(|e| e.to_string())?);
    }
    let mut reflection = None;
    if sizes.reflection > 0 {
        let g = geometry(sizes.reflection)?;
        let texels: Vec<Vec4> = get_map(grid, row + 1 + sizes.normal_distance, g).into_iter().map(Vec4::from).collect();
        if let Some(t) = first_non_finite(texels.iter().flat_map(|c| c.truncate().to_array())) {
            return Err(non_finite("the reflection map", t / 3));
        }
        if let Some(t) = first_non_finite(texels.iter().map(|c| c.w)) {
            return Err(non_finite("the reflection distance map", t));
        }
        reflection = Some(SphereMap::from_texels(g, texels).map_err(|e| e.to_string())?);
    }
    Ok(Block { diffuse, normal_distance, reflection })
}

/// A colour curve as its two ends `[f0, f90]`; `[0, 0]` where there is none.
pub fn curve_ends(c: Option<AngleCurve>) -> [f32; 2] {
    c.map_or([0.0; 2], |c| [c.f0, c.f90])
}

/// The curve of two stored ends: `[0, 0]` is none; anything else must be a usable curve
/// (`what` names it in the error, "specular" or "diffuse").
pub fn curve_from_ends([f0, f90]: [f32; 2], what: &str, id: f32) -> Result<Option<AngleCurve>, String> {
    if (f0, f90) == (0.0, 0.0) {
        return Ok(None);
    }
    let c = AngleCurve { f0, f90 };
    if c.is_usable() {
        Ok(Some(c))
    } else {
        Err(format!("id {id}: the {what} colour curve ({f0}, {f90}) is not usable"))
    }
}

/// A directional light as six stored numbers, direction then colour; none is six zeros.
pub fn light_values(l: Option<&DirectionalLight>) -> [f32; 6] {
    l.map_or([0.0; 6], |l| {
        let (d, c) = (l.direction, l.colour);
        [d.x, d.y, d.z, c[0], c[1], c[2]]
    })
}

/// The directional light of six stored numbers ([`light_values`]): six zeros are none;
/// otherwise the direction must be a unit vector (to 1e-3) and the colour finite and ≥ 0.
pub fn light_from_values(v: [f32; 6], id: f32) -> Result<Option<DirectionalLight>, String> {
    if v == [0.0; 6] {
        return Ok(None);
    }
    let direction = glam::Vec3::new(v[0], v[1], v[2]);
    let colour = [v[3], v[4], v[5]];
    if !(direction.is_finite() && (direction.length() - 1.0).abs() <= 1e-3) {
        return Err(format!("id {id}: the directional light's direction {direction} is not a unit vector"));
    }
    if !colour.iter().all(|c| c.is_finite() && *c >= 0.0) {
        return Err(format!("id {id}: the directional light's colour {colour:?} is not finite and ≥ 0"));
    }
    Ok(Some(DirectionalLight { direction, colour }))
}

/// How a reflection statistic is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StatKind {
    /// A whole number ≥ 0.
    Count,
    /// Any float (non-finite allowed).
    Value,
    /// 0 or 1.
    Flag,
}

/// The reflection statistics, in the order the atlas stores them: (key, kind). The file
/// writes them as JSON under these keys, a key `hole_fill/x` as `x` of a `hole_fill` object.
pub const REFLECTION_STATS: [(&str, StatKind); 17] = [
    ("pixels", StatKind::Count),
    ("corners", StatKind::Count),
    ("occluded_pixels", StatKind::Count),
    ("silhouette_pixels", StatKind::Count),
    ("edge_pixels", StatKind::Count),
    ("quads", StatKind::Count),
    ("triangles", StatKind::Count),
    ("oversized_polygons", StatKind::Count),
    ("known_texels", StatKind::Count),
    ("owned_texels", StatKind::Count),
    ("blurred_texels", StatKind::Count),
    ("coverage", StatKind::Value),
    ("hole_fill/unknowns", StatKind::Count),
    ("hole_fill/iterations", StatKind::Count),
    ("hole_fill/change", StatKind::Value),
    ("hole_fill/residual", StatKind::Value),
    ("hole_fill/converged", StatKind::Flag),
];

/// The values of [`REFLECTION_STATS`] (counts as exact whole numbers, flags as 0 or 1).
pub fn reflection_stats_values(s: &ReflectionStats) -> [f64; 17] {
    let (p, h) = (&s.partial, &s.hole_fill);
    let n = |v: usize| v as f64;
    [
        n(p.pixels),
        n(p.corners),
        n(p.occluded_pixels),
        n(p.silhouette_pixels),
        n(p.edge_pixels),
        n(p.quads),
        n(p.triangles),
        n(p.oversized_polygons),
        n(p.known_texels),
        n(p.owned_texels),
        n(s.blurred_texels),
        f64::from(s.coverage),
        n(h.unknowns),
        n(h.iterations),
        f64::from(h.change),
        f64::from(h.residual),
        f64::from(u8::from(h.converged)),
    ]
}

/// The statistics of their [`REFLECTION_STATS`] values; a count that is not a whole number
/// ≥ 0, or a flag that is not 0 or 1, is an error naming the field.
pub fn reflection_stats_from(v: [f64; 17]) -> Result<ReflectionStats, String> {
    for (&x, (key, kind)) in v.iter().zip(REFLECTION_STATS) {
        let ok = match kind {
            StatKind::Count => x.is_finite() && x >= 0.0 && x.fract() == 0.0,
            StatKind::Value => true,
            StatKind::Flag => x == 0.0 || x == 1.0,
        };
        if !ok {
            return Err(format!("reflection statistic '{key}' is {x}"));
        }
    }
    let n = |i: usize| v[i] as usize;
    Ok(ReflectionStats {
        partial: PartialReport {
            pixels: n(0),
            corners: n(1),
            occluded_pixels: n(2),
            silhouette_pixels: n(3),
            edge_pixels: n(4),
            quads: n(5),
            triangles: n(6),
            oversized_polygons: n(7),
            known_texels: n(8),
            owned_texels: n(9),
        },
        blurred_texels: n(10),
        coverage: v[11] as f32,
        hole_fill: HoleFillReport {
            unknowns: n(12),
            iterations: n(13),
            change: v[14] as f32,
            residual: v[15] as f32,
            converged: v[16] == 1.0,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_round_trip_through_their_values_and_bad_values_are_named() {
        let s = ReflectionStats {
            partial: PartialReport {
                pixels: 1,
                corners: 2,
                occluded_pixels: 3,
                silhouette_pixels: 4,
                edge_pixels: 5,
                quads: 6,
                triangles: 7,
                oversized_polygons: 8,
                known_texels: 9,
                owned_texels: 10,
            },
            hole_fill: HoleFillReport {
                unknowns: 11,
                iterations: 12,
                change: 0.5,
                residual: f32::NAN,
                converged: true,
            },
            blurred_texels: 13,
            coverage: 0.75,
        };
        let v = reflection_stats_values(&s);
        let back = reflection_stats_from(v).unwrap();
        assert_eq!(reflection_stats_values(&back).map(f64::to_bits), v.map(f64::to_bits));
        let mut bad = v;
        bad[3] = 2.5;
        assert!(reflection_stats_from(bad).unwrap_err().contains("silhouette_pixels"));
        let mut bad = v;
        bad[16] = 2.0;
        assert!(reflection_stats_from(bad).unwrap_err().contains("hole_fill/converged"));
    }

    #[test]
    fn curves_of_zero_ends_are_none_and_unusable_ones_are_refused() {
        assert_eq!(curve_from_ends([0.0, 0.0], "diffuse", 1.0), Ok(None));
        let c = AngleCurve { f0: 0.04, f90: 1.0 };
        assert_eq!(curve_from_ends(curve_ends(Some(c)), "specular", 1.0), Ok(Some(c)));
        assert!(curve_from_ends([f32::NAN, 1.0], "specular", 2.0).unwrap_err().contains("specular"));
    }
}
