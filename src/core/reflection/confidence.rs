//! Confidence of a filled reflection environment: per texel, the angle (radians) from its
//! direction to the nearest known texel, so that lookups far from any observed direction can
//! fall back gracefully.
//!
//! # Method
//!
//! Vector propagation (Danielsson's Euclidean distance transform, on the sphere): every
//! texel keeps the direction of the nearest known texel found so far, and raster passes hand
//! those directions to neighbours, each texel keeping the candidate with the largest cosine
//! to its own direction. The distance is then the exact angle to the kept direction, so the
//! error is not the 8 % of a chamfer metric but only the occasional wrong seed (a fraction
//! of a texel angle on convex known sets, a few texel angles behind concave ones).
//!
//! One round is a forward and a backward 8-neighbour pass on each face (the faces in
//! parallel), then a seam exchange: every ghost texel takes, among the four texels of the
//! other face that its bilinear lookup reads, the candidate closest to its own direction, so
//! that propagation continues across the seam. Rounds repeat until nothing changes (two or
//! three on usual masks; at most [`MAX_ROUNDS`]). Each pass is sequential within its face,
//! so the result does not depend on the thread count.
//!
//! With few known texels (at most [`EXACT_SEEDS`], as a small object's normals give) every
//! texel's nearest is found by trying them all instead: exact, and cheaper than the passes.
//! The texel directions and the seam lookups of a geometry are built once and shared.

use super::map::{shared_by_geometry, Face, MapGeometry, SphereMap};
use glam::Vec3;
use rayon::prelude::*;
use std::sync::{Arc, Mutex};

/// Known texels up to which [`distance_to_known`] compares every texel with every known one
/// (exact) rather than propagating: below about this many, one comparison per pair costs
/// less than the rounds of passes (`cargo bench --bench ids`).
pub const EXACT_SEEDS: usize = 64;

/// Upper bound on propagation rounds (each a forward and a backward pass plus a seam
/// exchange); the loop stops as soon as a round changes nothing.
pub const MAX_ROUNDS: usize = 8;

/// A texel's seed before any known texel has reached it.
const NO_SEED: u32 = u32::MAX;

/// Angle in radians from each texel's direction to the nearest known texel: 0 at known
/// texels, at most π. With no known texel, π everywhere. `known` has one entry per texel
/// (missing entries count as unknown); only owned texels can be known. Ghost texels hold the
/// distance of their own direction, consistent with the other face.
pub fn distance_to_known(geometry: &MapGeometry, known: &[bool]) -> SphereMap<f32> {
    let g = *geometry;
    let n = g.face_len();
    let grid = DistanceGrid::shared(&g);
    // The known texels' directions, in texel order; seed[p]: the index there of the nearest
    // known texel found so far (NO_SEED: none); best[p]: the cosine between p's direction
    // and its seed's. An index, not the direction, so that the passes move a third of the
    // bytes and compare seeds as integers.
    let mut seeds = Vec::new();
    let mut seed = vec![NO_SEED; g.len()];
    let mut best = vec![-2.0f32; g.len()];
    for (p, k) in known.iter().enumerate().take(g.len()) {
        if *k && grid.owned[p] {
            seed[p] = seeds.len() as u32;
            seeds.push(grid.directions[p]);
            best[p] = 1.0;
        }
    }
    if seeds.is_empty() {
        return SphereMap::from_texels(g, vec![std::f32::consts::PI; g.len()]).expect("one value per texel");
    }
    let texels = if seeds.len() <= EXACT_SEEDS {
        // A known texel is its own nearest, at 0 (its cosine to itself may round below 1).
        (grid.directions.iter().zip(&best))
            .map(|(d, &b)| {
                if b >= 1.0 {
                    0.0
                } else {
                    seeds.iter().fold(-1.0f32, |c, s| c.max(d.dot(*s))).clamp(-1.0, 1.0).acos()
                }
            })
            .collect()
    } else {
        for _ in 0..MAX_ROUNDS {
            let (sf, sb) = seed.split_at_mut(n);
            let (bf, bb) = best.split_at_mut(n);
            let (df, db) = grid.directions.split_at(n);
            let (cf, cb) = rayon::join(|| propagate(&g, df, &seeds, sf, bf), || propagate(&g, db, &seeds, sb, bb));
            let exchanged = exchange(&grid.ghosts, &seeds, &mut seed, &mut best);
            if !(cf || cb || exchanged) {
                break;
            }
        }
        best.par_iter().map(|&c| c.clamp(-1.0, 1.0).acos()).collect()
    };
    SphereMap::from_texels(g, texels).expect("one value per texel")
}

/// What [`distance_to_known`] needs of a geometry besides the mask, built once per size.
struct DistanceGrid {
    geometry: MapGeometry,
    /// Every texel's direction (ghosts included), in texel order.
    directions: Vec<Vec3>,
    /// Whether each texel is owned (only owned texels can be known).
    owned: Vec<bool>,
    ghosts: Vec<GhostLookup>,
}

impl DistanceGrid {
    fn shared(g: &MapGeometry) -> Arc<DistanceGrid> {
        static CACHE: Mutex<Vec<Arc<DistanceGrid>>> = Mutex::new(Vec::new());
        shared_by_geometry(
            &CACHE,
            4,
            g,
            |d| d.geometry,
            || {
                let texels: Vec<(Face, usize, usize)> = (0..g.len()).map(|p| g.texel(p)).collect();
                DistanceGrid {
                    geometry: *g,
                    directions: texels.par_iter().map(|&(f, i, j)| g.texel_direction(f, i, j)).collect(),
                    owned: texels.iter().map(|&(_, i, j)| g.is_owned(i, j)).collect(),
                    ghosts: ghost_lookups(g),
                }
            },
        )
    }
}

/// A forward and a backward raster pass over one face (`seed` and `best` are the face's);
/// whether any texel improved.
/// `directions` are the face's texel directions.
fn propagate(g: &MapGeometry, directions: &[Vec3], seeds: &[Vec3], seed: &mut [u32], best: &mut [f32]) -> bool {
    let s = g.size() as isize;
    let mut changed = false;
    let mut visit = |i: isize, j: isize, offsets: &[(isize, isize)]| {
        let p = (j * s + i) as usize;
        // A known texel is its own nearest (cosine 1): no other texel's direction, at least
        // a texel angle away, can come closer.
        if best[p] >= 1.0 {
            return;
        }
        for &(di, dj) in offsets {
            let (ni, nj) = (i + di, j + dj);
            if ni < 0 || nj < 0 || ni >= s || nj >= s {
                continue;
            }
            let q = (nj * s + ni) as usize;
            let candidate = seed[q];
            if candidate == NO_SEED || candidate == seed[p] {
                continue;
            }
            let c = directions[p].dot(seeds[candidate as usize]);
            if c > best[p] {
                best[p] = c;
                seed[p] = candidate;
                changed = true;
            }
        }
    };
    const FORWARD: [(isize, isize); 4] = [(-1, 0), (-1, -1), (0, -1), (1, -1)];
    const BACKWARD: [(isize, isize); 4] = [(1, 0), (1, 1), (0, 1), (-1, 1)];
    for j in 0..s {
        for i in 0..s {
            visit(i, j, &FORWARD);
        }
        for i in (0..s).rev() {
            visit(i, j, &[(1, 0)]);
        }
    }
    for j in (0..s).rev() {
        for i in (0..s).rev() {
            visit(i, j, &BACKWARD);
        }
        for i in 0..s {
            visit(i, j, &[(-1, 0)]);
        }
    }
    changed
}

/// A ghost texel of the seam exchange: its index, the four texels of the other face that
/// its bilinear lookup reads, and its direction.
struct GhostLookup {
    texel: u32,
    reads: [u32; 4],
    direction: Vec3,
}

/// Every ghost texel's [`GhostLookup`], face by face in texel order (the exchange's order),
/// found once for all the rounds.
fn ghost_lookups(g: &MapGeometry) -> Vec<GhostLookup> {
    let rows: Vec<(Face, usize)> = Face::BOTH.into_iter().flat_map(|f| (0..g.size()).map(move |j| (f, j))).collect();
    rows.into_par_iter()
        .flat_map_iter(|(face, j)| {
            (0..g.size()).filter_map(move |i| {
                let (src, uv) = g.ghost_source(face, i, j)?;
                Some(GhostLookup {
                    texel: g.index(face, i, j) as u32,
                    reads: g.bilinear(src, uv).map(|(q, _)| q as u32),
                    direction: g.texel_direction(face, i, j),
                })
            })
        })
        .collect()
}

/// Seam exchange: each ghost texel considers the seeds of the texels its bilinear lookup on
/// the other face reads (`ghosts`, in order). Whether any ghost improved.
fn exchange(ghosts: &[GhostLookup], seeds: &[Vec3], seed: &mut [u32], best: &mut [f32]) -> bool {
    let mut changed = false;
    for ghost in ghosts {
        let p = ghost.texel as usize;
        for q in ghost.reads {
            let candidate = seed[q as usize];
            if candidate == NO_SEED || candidate == seed[p] {
                continue;
            }
            let c = ghost.direction.dot(seeds[candidate as usize]);
            if c > best[p] {
                best[p] = c;
                seed[p] = candidate;
                changed = true;
            }
        }
    }
    changed
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // index loops mirror the math of the reference solves
mod tests {
    use super::*;

    fn cap(g: &MapGeometry, axis: Vec3, cos_cap: f32) -> Vec<bool> {
        (0..g.len())
            .map(|p| {
                let (f, i, j) = g.texel(p);
                g.is_owned(i, j) && g.texel_direction(f, i, j).dot(axis) >= cos_cap
            })
            .collect()
    }

    #[test]
    fn few_known_texels_give_the_exact_angle_and_many_come_close() {
        // Known texels on a ring of directions; the truth is the angle to the nearest.
        let g = MapGeometry::new(64).unwrap();
        for count in [1usize, 5, EXACT_SEEDS, 4 * EXACT_SEEDS] {
            let mut known = vec![false; g.len()];
            let mut seeds = Vec::new();
            for k in 0..count {
                let a = k as f32 * 2.399; // golden angle: spread, not aligned with texels
                let d = Vec3::new(a.cos() * 0.8, a.sin() * 0.8, 0.6 * (k as f32 * 0.7).cos()).normalize();
                let (face, uv) = MapGeometry::locate(d);
                let t = g.texel_coords(uv);
                let (i, j) = (t.x.round() as usize, t.y.round() as usize);
                if g.is_owned(i, j) && !known[g.index(face, i, j)] {
                    known[g.index(face, i, j)] = true;
                    seeds.push(g.texel_direction(face, i, j));
                }
            }
            let d = distance_to_known(&g, &known);
            let mut worst = 0.0f32;
            for p in 0..g.len() {
                let (f, i, j) = g.texel(p);
                let dir = g.texel_direction(f, i, j);
                let truth = if known[p] { 0.0 } else { seeds.iter().fold(-1.0f32, |c, s| c.max(dir.dot(*s))).acos() };
                let err = (d.texels()[p] - truth).abs() / g.texel_angle(i.min(g.size() - 1), j.min(g.size() - 1));
                worst = worst.max(err);
            }
            if seeds.len() <= EXACT_SEEDS {
                assert!(worst < 1e-3, "{} seeds: worst {worst} texel angles", seeds.len());
            } else {
                assert!(worst < 3.0, "{} seeds: worst {worst} texel angles", seeds.len());
            }
        }
    }

    #[test]
    fn distances_to_a_cap_match_the_angle_to_its_boundary() {
        let g = MapGeometry::new(96).unwrap();
        for (axis, radius) in [
            (Vec3::Z, 0.4f32),
            (Vec3::new(0.6, 0.0, 0.8), 0.2),
            (Vec3::new(0.0, 1.0, 0.0), 0.5), // on the seam
            (Vec3::new(0.3, -0.4, -0.866).normalize(), 0.05),
        ] {
            let known = cap(&g, axis, radius.cos());
            let d = distance_to_known(&g, &known);
            let mut worst = 0.0f32;
            let mut worst_rel = 0.0f32;
            for p in 0..g.len() {
                let (f, i, j) = g.texel(p);
                if !g.is_owned(i, j) {
                    continue;
                }
                let dir = g.texel_direction(f, i, j);
                let truth = (dir.dot(axis).clamp(-1.0, 1.0).acos() - radius).max(0.0);
                let v = d.texels()[p];
                assert!(v.is_finite() && (0.0..=std::f32::consts::PI).contains(&v));
                if known[p] {
                    assert_eq!(v, 0.0);
                }
                let err = (v - truth).abs();
                worst = worst.max(err);
                worst_rel = worst_rel.max(err / g.texel_angle(i, j));
            }
            // The known cap is made of texels: its boundary is ragged by about one texel.
            assert!(worst_rel < 2.0, "axis {axis}: worst {worst} rad = {worst_rel} texel angles");
        }
    }

    #[test]
    fn distances_are_symmetric_across_the_seam() {
        // A cap centred on the seam: mirrored directions (z → −z) are equally far from it.
        let g = MapGeometry::new(64).unwrap();
        let axis = Vec3::new(0.8, 0.6, 0.0);
        let d = distance_to_known(&g, &cap(&g, axis, 0.3f32.cos()));
        let mut worst = 0.0f32;
        for j in 0..g.size() {
            for i in 0..g.size() {
                if g.is_owned(i, j) {
                    let (a, b) = (d.get(Face::Front, i, j), d.get(Face::Back, i, j));
                    worst = worst.max((a - b).abs() / g.texel_angle(i, j));
                }
            }
        }
        assert!(worst < 1.5, "worst asymmetry {worst} texel angles");
    }

    #[test]
    fn nothing_known_is_pi_everywhere_and_one_texel_reaches_the_antipode() {
        let g = MapGeometry::new(32).unwrap();
        let d = distance_to_known(&g, &vec![false; g.len()]);
        assert!(d.texels().iter().all(|&v| v == std::f32::consts::PI));
        let mut known = vec![false; g.len()];
        let c = g.size() / 2;
        known[g.index(Face::Front, c, c)] = true;
        let d = distance_to_known(&g, &known);
        // The back texel (c, c) mirrors the known one through the plane z = 0.
        let far = d.get(Face::Back, c, c);
        let truth = g.texel_direction(Face::Front, c, c).dot(g.texel_direction(Face::Back, c, c)).acos();
        assert!((far - truth).abs() < 1e-3 && far > 2.5, "{far} {truth}");
        assert!(d.texels().iter().all(|v| v.is_finite()));
    }
}
