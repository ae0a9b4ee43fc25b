//! The environments of one frame as an image: the atlas the Reconstruct node writes and
//! Recomposite's Environments clip reads.
//!
//! A clip carries pixels only, so what the environments file (`io::envfile`, format
//! version 2) keeps in its header travels here in header rows. Every object's block is laid
//! out exactly like a block of the file (`io::blocks`); blocks sit in fixed slots, so that the atlas size
//! depends on two parameters only (map size `S` and slot count `N`) and a host knows it
//! before anything is rendered.
//!
//! # Layout (atlas version 2)
//!
//! RGBA, float32, `W × H` pixels with `W = 2·S` (at least 128) and
//! `H = 1 + N + N·(1 + 64 + S)`. Atlas row `r` is the image row `y = H − 1 − r` (OFX images
//! are bottom-up), so row 0 is the top row as a viewer shows it, like the file's first row;
//! column `x` is the image column `x`. Every value is stored as a float: ids and
//! coefficients bit for bit, counts as whole numbers (exact up to 2²⁴).
//!
//! | rows | pixel | R | G | B | A |
//! | --- | --- | --- | --- | --- | --- |
//! | 0 | 0 | magic 5456705 | atlas version | SH order | objects |
//! | 0 | 1 | `W` | `H` | `S` | `N` |
//! | 1 + k | 0 | 1 if slot k is used | id | normal-distance size `d` | reflection size `s` |
//! | 1 + k | 1 | no-reflection reason | negligible share | fit pixels | max violation |
//! | 1 + k | 2 | active constraints (RGB) | | | |
//! | 1 + k | 3 | rms residual (RGB) | | | |
//! | 1 + k | 4–8 | reflection statistics: [`REFLECTION_STATS`](crate::io::blocks::REFLECTION_STATS) in order, channel by channel | | | |
//! | 1 + k | 9 | specular curve f0 | specular curve f90 | diffuse curve f0 | diffuse curve f90 |
//! | 1 + k | 10 | directional light: direction x | y | z | 0 |
//! | 1 + k | 11 | directional light: colour R | G | B | 0 |
//! | `b_k` | i | SH coefficient `i = l(l+1)+m` of the diffuse environment (RGB) | | | 0 |
//! | `b_k + 1` … `+ d` | | normal-distance map, front face `x < d`, back face `d ≤ x < 2d` | 0 | 0 | 0 | angle (rad) |
//! | `b_k + 1 + d` … `+ s` | | reflection map, front `x < s`, back `s ≤ x < 2s`, ghosts included | R | G | B | angle to the nearest covered texel (rad) |
//!
//! with `b_k = 1 + N + k·(1 + 64 + S)` the first row of slot k. Slots are used in id
//! order from slot 0; unused slots and unused pixels are 0. The no-reflection reason is 0
//! (none: the object has a map, or nothing was recorded), 1 (no reflection pass),
//! 2 (negligible: the share follows), 3 (no usable pixels) or 4 (too few pixels for a map:
//! the pixel count follows in the share's place). Map texel `(i, j)` of a face
//! is at column `face·size + i` of the map's row `j`, as in the file.
//!
//! The colour curves are those of `core::reflection::view_angle`; a curve's two values are 0
//! where the object has none. Version 1 (without them) still decodes, with no curves. The
//! directional light (`core::diffuse::sun`) is six zeros where the object has none, so an
//! atlas written before it decodes with none.
//!
//! [`decode`] checks every field (magic, version, sizes against the image, slot flags,
//! ids in increasing order, finite coefficients and maps) and says which one is wrong.

use crate::core::environments::{Environments, FitStats, ObjectEnvironment};
use crate::core::error::{Error, Result};
use crate::core::image::{Image, ImageView};
use crate::core::reconstruct::NORMAL_DISTANCE_MAP_SIZE;
use crate::core::reflection::environment::{NoReflection, ReflectionEnvironment};
use crate::core::reflection::MapGeometry;
use crate::core::sh::MAX_ORDER;
use crate::io::blocks::{self, MapSizes};

/// Pixel (0, 0).R of every atlas: "SCA" as a whole number.
pub const MAGIC: f32 = 5_456_705.0;
/// The atlas version this build writes and reads.
pub const VERSION: f32 = 2.0;
/// The oldest atlas version this build reads (1: no colour curves).
pub const OLDEST_VERSION: f32 = 1.0;
/// Descriptor pixel of the colour curves.
const CURVES_PIXEL: usize = 9;
/// Row `1 + k`'s pixels of the directional light: direction, then colour.
const LIGHT_PIXEL: usize = 10;
/// Largest count stored exactly.
const MAX_EXACT: f32 = 16_777_216.0;

/// Descriptor pixel of the first reflection statistic: [`REFLECTION_STATS`](crate::io::blocks::REFLECTION_STATS) fill pixels 4
/// to 8 channel by channel, in the table's order.
const STATS_PIXEL: usize = 4;

/// Size of an atlas of `slots` objects whose reflection maps have `map_size` texels per
/// face side: (width, height) in pixels.
pub fn atlas_size(map_size: usize, slots: usize) -> (usize, usize) {
    let w = (2 * map_size).max(2 * NORMAL_DISTANCE_MAP_SIZE);
    (w, 1 + slots + slots * slot_height(map_size))
}

fn slot_height(map_size: usize) -> usize {
    1 + NORMAL_DISTANCE_MAP_SIZE + map_size
}

fn first_row(slots: usize, map_size: usize, k: usize) -> usize {
    1 + slots + k * slot_height(map_size)
}

impl blocks::GridMut for Image {
    fn set_rgba(&mut self, x: usize, row: usize, rgba: [f32; 4]) {
        self.pixel_mut(x, row).copy_from_slice(&rgba);
    }
}

impl blocks::Grid for ImageView<'_> {
    fn rgba(&self, x: usize, row: usize) -> [f32; 4] {
        let p = self.pixel(x, row);
        [p[0], p[1], p[2], p[3]]
    }
}

/// Writes `envs` into an atlas of `slots` slots with reflection maps of `map_size` texels
/// per face side (RGBA, top-down rows).
pub fn encode(envs: &Environments, map_size: usize, slots: usize) -> Result<Image> {
    MapGeometry::new(map_size)?;
    let objects = envs.objects();
    if objects.len() > slots {
        return Err(Error::invalid_parameter(
            "maxObjects",
            format!("{} ids were reconstructed but the atlas has {slots} slots: raise max objects", objects.len()),
        ));
    }
    let order = objects.first().map_or(2, |o| o.diffuse.order());
    let (w, h) = atlas_size(map_size, slots);
    let mut img = Image::filled(w, h, 4, 0.0);
    img.pixel_mut(0, 0).copy_from_slice(&[MAGIC, VERSION, order as f32, objects.len() as f32]);
    img.pixel_mut(1, 0).copy_from_slice(&[w as f32, h as f32, map_size as f32, slots as f32]);
    for (k, o) in objects.iter().enumerate() {
        if o.diffuse.order() != order {
            return Err(Error::invalid_parameter(
                "SH order",
                format!(
                    "id {} has order {} but id {} has {order}: one order per atlas",
                    o.id,
                    o.diffuse.order(),
                    objects[0].id
                ),
            ));
        }
        let nd = o.normal_distance.as_ref().map_or(0, |m| m.size());
        let rs = o.reflection.as_ref().map_or(0, |r| r.size());
        if nd > NORMAL_DISTANCE_MAP_SIZE || rs > map_size {
            return Err(Error::invalid_parameter(
                "map size",
                format!("id {} has a {rs}-texel reflection map, the atlas holds {map_size}", o.id),
            ));
        }
        let (code, share) = match o.no_reflection {
            None => (0.0, 0.0),
            Some(NoReflection::NoPass) => (1.0, 0.0),
            Some(NoReflection::Negligible { share }) => (2.0, share),
            Some(NoReflection::NoCoverage) => (3.0, 0.0),
            // The pixel count as a float: exact up to 2^24, far beyond the threshold.
            Some(NoReflection::TooFewPixels { pixels }) => (4.0, pixels as f32),
        };
        let s = &o.stats;
        let ac = s.active_constraints.map(|a| a as f32);
        let desc = [
            [1.0, o.id, nd as f32, rs as f32],
            [code, share, s.pixels as f32, s.max_violation],
            [ac[0], ac[1], ac[2], 0.0],
            [s.rms_residual[0], s.rms_residual[1], s.rms_residual[2], 0.0],
        ];
        for (x, p) in desc.iter().enumerate() {
            img.pixel_mut(x, 1 + k).copy_from_slice(p);
        }
        if let Some(r) = &o.reflection {
            for (i, v) in blocks::reflection_stats_values(&r.stats).into_iter().enumerate() {
                img.pixel_mut(STATS_PIXEL + i / 4, 1 + k)[i % 4] = v as f32;
            }
        }
        let ([s0, s90], [d0, d90]) = (blocks::curve_ends(o.specular_curve), blocks::curve_ends(o.diffuse_curve));
        img.pixel_mut(CURVES_PIXEL, 1 + k).copy_from_slice(&[s0, s90, d0, d90]);
        let l = blocks::light_values(o.sun.as_ref());
        img.pixel_mut(LIGHT_PIXEL, 1 + k).copy_from_slice(&[l[0], l[1], l[2], 0.0]);
        img.pixel_mut(LIGHT_PIXEL + 1, 1 + k).copy_from_slice(&[l[3], l[4], l[5], 0.0]);
        blocks::write(&mut img, first_row(slots, map_size, k), o);
    }
    Ok(img)
}

fn malformed(what: impl std::fmt::Display) -> Error {
    Error::Format(format!("not a shapecomp environments atlas: {what}"))
}

/// A count stored as a float: a whole number in [0, 2²⁴].
fn count(v: f32, what: &str) -> Result<usize> {
    if v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v <= MAX_EXACT {
        Ok(v as usize)
    } else {
        Err(malformed(format!("{what} is {v}, not a count")))
    }
}

/// The no-reflection reason of descriptor pixel 1 (code, then share or pixel count).
fn no_reflection(p: &[f32], id: f32) -> Result<Option<NoReflection>> {
    Ok(match p[0] {
        0.0 => None,
        1.0 => Some(NoReflection::NoPass),
        2.0 => Some(NoReflection::Negligible { share: p[1] }),
        3.0 => Some(NoReflection::NoCoverage),
        4.0 => Some(NoReflection::TooFewPixels { pixels: p[1].max(0.0) as usize }),
        c => return Err(malformed(format!("id {id}: no-reflection reason {c} is not 0, 1, 2, 3 or 4"))),
    })
}

/// Reads the environments back from an atlas (RGBA, top-down rows, exactly the atlas
/// size).
pub fn decode(v: &ImageView) -> Result<Environments> {
    if v.channels() < 4 || v.width() < 2 || v.height() < 1 {
        return Err(malformed(format!(
            "{}×{} pixels of {} channels (an atlas is RGBA, at least 128 pixels wide)",
            v.width(),
            v.height(),
            v.channels()
        )));
    }
    let h0 = v.pixel(0, 0);
    if h0[0] != MAGIC {
        return Err(malformed(format!(
            "the top-left pixel holds {} instead of the magic number {MAGIC} (is the clip connected to a Reconstruct node, unscaled and uncropped?)",
            h0[0]
        )));
    }
    if !(h0[1] == VERSION || h0[1] == OLDEST_VERSION) {
        return Err(malformed(format!(
            "atlas version {}; this build reads versions {OLDEST_VERSION} to {VERSION}",
            h0[1]
        )));
    }
    let has_curves = h0[1] >= 2.0;
    let order = count(h0[2], "the SH order")?;
    if order > MAX_ORDER {
        return Err(malformed(format!("SH order {order} is outside 0..={MAX_ORDER}")));
    }
    let objects = count(h0[3], "the object count")?;
    let h1 = v.pixel(1, 0);
    let (w, h) = (count(h1[0], "the width")?, count(h1[1], "the height")?);
    let (map_size, slots) = (count(h1[2], "the map size")?, count(h1[3], "the slot count")?);
    MapGeometry::new(map_size).map_err(|e| malformed(format!("map size: {e}")))?;
    if (w, h) != atlas_size(map_size, slots) {
        return Err(malformed(format!(
            "the header says {w}×{h} pixels, but {slots} slots of map size {map_size} make {:?}",
            atlas_size(map_size, slots)
        )));
    }
    if (v.width(), v.height()) != (w, h) {
        return Err(malformed(format!(
            "the image is {}×{} pixels but the atlas is {w}×{h} (was it resized, cropped or rendered at another scale?)",
            v.width(),
            v.height()
        )));
    }
    if objects > slots {
        return Err(malformed(format!("{objects} objects in {slots} slots")));
    }
    let mut out: Vec<ObjectEnvironment> = Vec::with_capacity(objects);
    for k in 0..slots {
        let d = |x: usize| v.pixel(x, 1 + k);
        let used = d(0)[0];
        if k >= objects {
            if used != 0.0 {
                return Err(malformed(format!("slot {k} is marked used but the header counts {objects} objects")));
            }
            continue;
        }
        if used != 1.0 {
            return Err(malformed(format!("slot {k} of {objects} is not marked used")));
        }
        let id = d(0)[1];
        if !id.is_finite() {
            return Err(malformed(format!("slot {k} has the id {id}")));
        }
        if let Some(prev) = out.last() {
            if prev.id.total_cmp(&id) != std::cmp::Ordering::Less {
                return Err(malformed(format!("slot {k}: id {id} does not follow id {} in increasing order", prev.id)));
            }
        }
        let nd = count(d(0)[2], "a normal-distance size")?;
        let rs = count(d(0)[3], "a reflection size")?;
        if nd > NORMAL_DISTANCE_MAP_SIZE || rs > map_size {
            return Err(malformed(format!(
                "id {id}: maps of {nd} and {rs} texels do not fit a slot of map size {map_size}"
            )));
        }
        let ac = d(2);
        let stats = FitStats {
            pixels: count(d(1)[2], "fit pixels")?,
            active_constraints: [
                count(ac[0], "active constraints")?,
                count(ac[1], "active constraints")?,
                count(ac[2], "active constraints")?,
            ],
            max_violation: d(1)[3],
            rms_residual: [d(3)[0], d(3)[1], d(3)[2]],
        };
        let sizes = MapSizes { normal_distance: nd, reflection: rs };
        let block = blocks::read(v, first_row(slots, map_size, k), sizes, order, id).map_err(malformed)?;
        let mut o = ObjectEnvironment::diffuse_only(id, block.diffuse, stats);
        o.normal_distance = block.normal_distance;
        let curves = if has_curves { d(CURVES_PIXEL) } else { &[0.0; 4] };
        o.specular_curve = blocks::curve_from_ends([curves[0], curves[1]], "specular", id).map_err(malformed)?;
        o.diffuse_curve = blocks::curve_from_ends([curves[2], curves[3]], "diffuse", id).map_err(malformed)?;
        let (l0, l1) = (d(LIGHT_PIXEL), d(LIGHT_PIXEL + 1));
        o.sun = blocks::light_from_values([l0[0], l0[1], l0[2], l1[0], l1[1], l1[2]], id).map_err(malformed)?;
        o.no_reflection = no_reflection(d(1), id)?;
        if let Some(texels) = block.reflection {
            let values = std::array::from_fn(|i| f64::from(d(STATS_PIXEL + i / 4)[i % 4]));
            let stats = blocks::reflection_stats_from(values).map_err(|e| malformed(format!("id {id}: {e}")))?;
            o.reflection = Some(ReflectionEnvironment::from_packed(texels, stats));
        }
        out.push(o);
    }
    Ok(Environments::new(out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::diffuse::sun::DirectionalLight;
    use crate::core::reflection::environment::ReflectionStats;
    use crate::core::reflection::holefill::HoleFillReport;
    use crate::core::reflection::partial::PartialReport;
    use crate::core::reflection::view_angle::AngleCurve;
    use crate::core::reflection::MapGeometry;
    use crate::core::reflection::SphereMap;
    use crate::core::sh::ShRgb;
    use glam::Vec3;

    fn sample() -> Environments {
        let objects = [3.0f32, -0.0, 7.5]
            .iter()
            .enumerate()
            .map(|(k, &id)| {
                let coeffs = (0..9).map(|i| [(k * 9 + i) as f32 * 0.1 + 1e-7, -(i as f32) / 3.0, 1e-30]).collect();
                let mut o = ObjectEnvironment::diffuse_only(
                    id,
                    ShRgb::from_coeffs(2, coeffs).unwrap(),
                    FitStats {
                        pixels: 100 + k,
                        active_constraints: [k, 2, 3],
                        max_violation: 1.0 / 3.0,
                        rms_residual: [0.1, 0.2, 1e-9],
                    },
                );
                let g = MapGeometry::new(NORMAL_DISTANCE_MAP_SIZE).unwrap();
                o.normal_distance =
                    Some(SphereMap::from_texels(g, (0..g.len()).map(|t| t as f32 * 1e-4).collect()).unwrap());
                if k == 1 {
                    let g = MapGeometry::new(64).unwrap();
                    let map = SphereMap::from_texels(g, (0..g.len()).map(|t| Vec3::new(t as f32, 0.5, -1.0)).collect())
                        .unwrap();
                    let distance = SphereMap::from_texels(g, (0..g.len()).map(|t| t as f32 * 1e-5).collect()).unwrap();
                    let mut stats = ReflectionStats {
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
                            residual: 0.25,
                            converged: true,
                        },
                        blurred_texels: 13,
                        coverage: 0.75,
                    };
                    stats.partial.pixels = 1000;
                    o.reflection = Some(ReflectionEnvironment::new(&map, &distance, stats).unwrap());
                    o.specular_curve = Some(AngleCurve { f0: 0.04, f90: 1.0 / 3.0 });
                    o.diffuse_curve = Some(AngleCurve { f0: 0.8, f90: -0.1 });
                } else {
                    o.no_reflection =
                        Some(if k == 0 { NoReflection::Negligible { share: 0.001 } } else { NoReflection::NoPass });
                }
                if k != 1 {
                    o.sun = Some(DirectionalLight {
                        direction: glam::Vec3::new(-0.44, -0.62, 0.65).normalize(),
                        colour: [0.7, 0.68, 0.1 * k as f32],
                    });
                }
                o
            })
            .collect();
        Environments::new(objects)
    }

    #[test]
    fn round_trips_exactly_and_has_the_documented_size() {
        let envs = sample();
        let img = encode(&envs, 64, 4).unwrap();
        assert_eq!((img.view().width(), img.view().height()), atlas_size(64, 4));
        assert_eq!(atlas_size(64, 4), (128, 1 + 4 + 4 * 129));
        assert_eq!(decode(&img.view()).unwrap(), envs);
        let empty = encode(&Environments::default(), 128, 2).unwrap();
        assert!(decode(&empty.view()).unwrap().is_empty());
    }

    #[test]
    fn refuses_damaged_atlases_with_a_reason() {
        let envs = sample();
        let err = |img: &Image| decode(&img.view()).unwrap_err().to_string();
        assert!(encode(&envs, 64, 2).unwrap_err().to_string().contains("raise max objects"));
        let good = encode(&envs, 64, 4).unwrap();
        let mut bad = good.clone();
        bad.pixel_mut(0, 0)[0] = 0.0;
        assert!(err(&bad).contains("magic"), "{}", err(&bad));
        let mut bad = good.clone();
        bad.pixel_mut(1, 0)[3] = 5.0;
        assert!(err(&bad).contains("slots"), "{}", err(&bad));
        let mut bad = good.clone();
        bad.pixel_mut(0, 2)[1] = -1.0;
        assert!(err(&bad).contains("increasing order"), "{}", err(&bad));
        let mut bad = good.clone();
        let row = first_row(4, 64, 0);
        bad.pixel_mut(3, row)[1] = f32::NAN;
        assert!(err(&bad).contains("coefficient 3"), "{}", err(&bad));
        let mut bad = good.clone();
        bad.pixel_mut(5, row + 1 + 64 + 2)[0] = f32::INFINITY;
        assert!(err(&bad).contains("reflection map"), "{}", err(&bad));
        let mut bad = good.clone();
        bad.pixel_mut(LIGHT_PIXEL, 1)[0] = 2.0;
        assert!(err(&bad).contains("directional light"), "{}", err(&bad));
        let mut bad = good.clone();
        bad.pixel_mut(LIGHT_PIXEL + 1, 1)[2] = -1.0;
        assert!(err(&bad).contains("directional light"), "{}", err(&bad));
        let small = Image::filled(128, 10, 4, 0.0);
        assert!(err(&small).contains("magic"), "{}", err(&small));
    }
}
