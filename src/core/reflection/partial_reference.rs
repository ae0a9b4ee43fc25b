//! A straightforward form of partial reconstruction (thesis 5.1.2, Eq. 5.2), for tests:
//! every polygon is listed, binned by its exact texel bounds into tiles of [`TILE`]² texels,
//! and each tile visits its polygons in pixel order, accumulating `Σ w_k`, `Σ w_k R_k` and
//! `Σ w_k x_k` per texel. [`super::partial::partial_reconstruction`] must give the same map.

use super::map::{Face, MapGeometry, SphereMap};
use super::partial::{
    corner_indices, texel_bounds, texel_rectified, ObjectPixels, PartialMap, PartialOptions, Polygon, PolygonRef,
    Smoothness, CORNERS,
};
use crate::core::error::Result;
use glam::{DVec2, DVec3, Vec2, Vec3};
use rayon::prelude::*;

/// Texels per side of the tiles filled in parallel.
const TILE: usize = 32;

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

/// Fills the map texels covered by the object's polygons (Eq. 5.2), the straightforward way.
pub(super) fn reference_reconstruction(
    px: &ObjectPixels,
    geometry: MapGeometry,
    opts: &PartialOptions,
) -> Result<PartialMap> {
    opts.validate()?;
    let refs = polygons(px, opts);
    let g = geometry;
    let tiles = Tiles::of(&g);
    let (per_tile, counts) = bin_polygons(px, &refs, &g, &tiles, opts.max_polygon_angle.cos());
    let mut report = px.report;
    (report.quads, report.triangles, report.oversized_polygons) = counts;

    // Fill tiles in parallel; each returns its texels' (index, value, position).
    let filled: Vec<Texels> = per_tile
        .par_iter()
        .enumerate()
        .map(|(tile, list)| fill_tile(px, &refs, opts, &g, &tiles, tile, list))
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

/// The tiles of [`TILE`]² texels the reference bins polygons into, both faces.
struct Tiles {
    per_side: usize,
    per_face: usize,
}

impl Tiles {
    fn of(g: &MapGeometry) -> Tiles {
        let per_side = g.size().div_ceil(TILE);
        Tiles { per_side, per_face: per_side * per_side }
    }
}

/// A tile's filled texels: (index, value, position).
type Texels = Vec<(usize, Vec3, Vec2)>;

/// The polygons (indices into `refs`, in polygon order) whose texel bounds meet each tile,
/// and the (quad, triangle, oversized) counts.
fn bin_polygons(
    px: &ObjectPixels,
    refs: &[PolygonRef],
    g: &MapGeometry,
    tiles: &Tiles,
    cos_max: f32,
) -> (Vec<Vec<u32>>, (usize, usize, usize)) {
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
                    if let Some((i0, j0, i1, j1)) = texel_bounds(&pts[..count], g, face) {
                        for tj in j0 / TILE..=j1 / TILE {
                            for ti in i0 / TILE..=i1 / TILE {
                                let tile = face as usize * tiles.per_face + tj * tiles.per_side + ti;
                                pairs.push((tile as u32, index));
                            }
                        }
                    }
                }
            }
            (pairs, quads, tris, oversized)
        })
        .collect();
    let mut counts = (0, 0, 0);
    let mut per_tile: Vec<Vec<u32>> = vec![Vec::new(); 2 * tiles.per_face];
    for (pairs, q, t, o) in binned {
        counts.0 += q;
        counts.1 += t;
        counts.2 += o;
        for (tile, index) in pairs {
            per_tile[tile as usize].push(index);
        }
    }
    (per_tile, counts)
}

/// The owned texels of tile `tile` that its polygons `list` cover, each the weighted mean of
/// the polygons' interpolated values and pixel positions.
fn fill_tile(
    px: &ObjectPixels,
    refs: &[PolygonRef],
    opts: &PartialOptions,
    g: &MapGeometry,
    tiles: &Tiles,
    tile: usize,
    list: &[u32],
) -> Texels {
    if list.is_empty() {
        return Vec::new();
    }
    let face = if tile < tiles.per_face { Face::Front } else { Face::Back };
    let t = tile % tiles.per_face;
    let (ti, tj) = (t % tiles.per_side, t / tiles.per_side);
    let (ti0, tj0) = (ti * TILE, tj * TILE);
    let (ti1, tj1) = ((ti0 + TILE).min(g.size()), (tj0 + TILE).min(g.size()));
    let tw = ti1 - ti0;
    // Per texel of the tile: Σw, Σw·R, Σw·x.
    let mut acc = vec![(0.0f64, DVec3::ZERO, DVec2::ZERO); tw * (tj1 - tj0)];
    for &index in list {
        let Some(poly) = Polygon::new(px, refs[index as usize], opts) else { continue };
        let Some((i0, j0, i1, j1)) = poly.texel_bounds(g, face) else { continue };
        for j in j0.max(tj0)..=j1.min(tj1 - 1) {
            for i in i0.max(ti0)..=i1.min(ti1 - 1) {
                if !g.is_owned(i, j) {
                    continue;
                }
                let Some(p) = texel_rectified(g, face, i, j) else { continue };
                let Some(lambda) = poly.coordinates(p) else { continue };
                let mut value = DVec3::ZERO;
                let mut pos = DVec2::ZERO;
                for (&c, &l) in poly.corners[..poly.count].iter().zip(&lambda) {
                    value += px.value[c].as_dvec3() * l;
                    let (cx, cy) = (c % px.width + px.x0, c / px.width + px.y0);
                    pos += DVec2::new(cx as f64 + 0.5, cy as f64 + 0.5) * l;
                }
                let a = &mut acc[(j - tj0) * tw + (i - ti0)];
                let weight = poly.weight(opts.eta);
                a.0 += weight;
                a.1 += value * weight;
                a.2 += pos * weight;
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
}
