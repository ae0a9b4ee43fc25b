//! The distant environment the objects of one frame share.
//!
//! Each object's map knows only the directions its own pixels reflect: a flat cap reflects
//! one direction, a cylinder's side a band. Where a bump tilts such a surface, the reflected
//! directions leave what the object saw, and hole filling can only spread what lies around
//! them. Every object of a frame reflects the same distant environment, though: where one
//! object did not see a direction another did, the other's reflection is a measurement of
//! it, and hole filling has none.
//!
//! [`SharedReflection`] holds, for each object of the frame that has one, a coarse map
//! ([`LENDER_MAP_SIZE`] texels a face side) of its *unoccluded* reflection: only pixels whose
//! reflection visibility αR is at least [`LENDER_MIN_VISIBILITY`] (a direction in which an
//! object reflects nearby geometry tells nothing of what another object sees there). Before
//! an object's holes are filled, [`SharedReflection::lend`] gives each of its unknown
//! texels the other objects' value in that direction, where they saw it.
//!
//! The maps hold albedo-free light when the reflection pass comes with its colour; a
//! lender's values are then taken as they are. Without the colour, each object's map holds
//! its own specular colour too: a lender's values are scaled per channel by the ratio of
//! the two objects' light over the directions both saw unoccluded, and a lender that shares
//! fewer than [`MIN_OVERLAP`] such texels with the borrower lends nothing.
//!
//! Without a reflection-visibility pass nothing is lent: every direction could be nearby
//! geometry. Lenders do not blur their values to the borrower's lobe: a coarse texel
//! (about 3°) is already wider than the sharpest lobes' detail, and a rougher lender's
//! values are smoother than the borrower's would be.

use super::despeckle::reject_fireflies;
use super::gather::gather_object_sparse;
use super::map::{MapGeometry, SphereMap};
use super::partial::{partial_reconstruction, ObjectPixels, PartialOptions};
use crate::core::error::Result;
use crate::core::frame::FrameInputs;
use glam::{DVec3, Vec3};
use rayon::prelude::*;

/// Texels a face side of a lender's coarse map: about 3° a texel.
pub const LENDER_MAP_SIZE: usize = 64;

/// A pixel lends its reflection only where its reflection visibility αR is at least this:
/// 0.5, the thesis' threshold for occluded polygons. It suits both conventions of the pass.
/// Ambient occlusion about r, the common one, stays near 0.7–0.9 for a lobe that sees only
/// sky, since its hemisphere reaches below the horizon: on the ground-truth table-top a
/// threshold of 0.9 left the gold sphere 79 texels to lend, and the teal cylinder's edit
/// measured FLIP 0.406× doing nothing with 0.7 or more, 0.395× with 0.5 or 0.3.
pub const LENDER_MIN_VISIBILITY: f32 = 0.5;

/// Coarse texels two objects must both have seen unoccluded for one to lend to the other
/// when the reflection pass has no colour (the scale between their maps is fitted there).
pub const MIN_OVERLAP: usize = 8;

/// A lender's pixels are thinned to about this many (every k-th pixel of every k-th row,
/// gathered so): some three a texel of the 64-texel map's face. On the benchmarks' strip
/// frame (four objects of 518,400 pixels) gathering, firefly rejection and the coarse map of
/// every pixel took about 70 ms a lender; on the 10-object frame of `tools/peak_memory.sh`
/// the ground's whole box (1920×594) raised the CLI's peak by 22 MB.
pub const LENDER_SAMPLES: usize = 16_384;

/// A lookup in a lender's map counts only where the known taps carry at least this share
/// of the bilinear weight.
const MIN_KNOWN_WEIGHT: f32 = 0.5;

/// Every k-th pixel of each row of `px` (rows [`gather_object_sparse`] gathered every k-th
/// of), as a box of its own: image positions in units of the sub-grid (a coarse map reads
/// only the values and the normals' connectivity).
fn every_kth_column(px: ObjectPixels, k: usize) -> ObjectPixels {
    if k <= 1 {
        return px;
    }
    let (w, h) = (px.width.div_ceil(k), px.height);
    let mut out = ObjectPixels::empty(0, 0, w, h);
    for y in 0..h {
        for x in 0..w {
            let (src, dst) = (y * px.width + x * k, y * w + x);
            out.rectified[dst] = px.rectified[src];
            out.normal[dst] = px.normal[src];
            out.value[dst] = px.value[src];
            out.depth[dst] = px.depth[src];
        }
    }
    out.report.corners = out.rectified.iter().filter(|r| r.is_some()).count();
    out.report.pixels = out.report.corners;
    out
}

/// One object's coarse map of what it reflects unoccluded.
#[derive(Debug, Clone)]
struct Lender {
    id: f32,
    values: SphereMap<Vec3>,
    known: Vec<bool>,
}

impl Lender {
    /// The value in direction `d`, from the known bilinear taps (renormalized), or `None`
    /// where they carry less than [`MIN_KNOWN_WEIGHT`].
    fn sample(&self, d: Vec3) -> Option<Vec3> {
        let g = self.values.geometry();
        let (face, uv) = MapGeometry::locate(d);
        let (mut sum, mut weight) = (Vec3::ZERO, 0.0f32);
        for (k, w) in g.bilinear(face, uv) {
            if w > 0.0 && self.known[k] {
                sum += self.values.texels()[k] * w;
                weight += w;
            }
        }
        (weight >= MIN_KNOWN_WEIGHT).then(|| sum / weight)
    }
}

/// What the objects of one frame saw of their distant environment (see the module).
#[derive(Debug, Clone, Default)]
pub struct SharedReflection {
    lenders: Vec<Lender>,
    /// Whether the maps hold albedo-free light (the reflection pass has its colour).
    albedo_free: bool,
}

/// What [`SharedReflection::lend`] did for one object.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Borrowed {
    /// Owned texels that took another object's value.
    pub texels: usize,
    /// Objects that lent at least one texel.
    pub lenders: usize,
}

impl SharedReflection {
    /// The coarse maps of `ids` (those with reflection and unoccluded pixels). Empty with
    /// fewer than two ids, without a reflection pass or without a reflection-visibility pass.
    pub fn gather(frame: &FrameInputs, ids: &[f32], partial: &PartialOptions) -> Result<SharedReflection> {
        let Some(reflection) = frame.reflection.as_ref() else { return Ok(Self::default()) };
        if ids.len() < 2 || frame.reflection_occlusion.is_none() {
            return Ok(Self::default());
        }
        let opts = PartialOptions {
            min_reflection_visibility: partial.min_reflection_visibility.max(LENDER_MIN_VISIBILITY),
            ..partial.clone()
        };
        let geometry = MapGeometry::new(LENDER_MAP_SIZE)?;
        let lenders: Vec<Option<Lender>> = ids
            .par_iter()
            .map(|&id| -> Result<Option<Lender>> {
                let Some((px, k)) = gather_object_sparse(frame, id, &opts, LENDER_SAMPLES)? else {
                    return Ok(None);
                };
                let mut px = every_kth_column(px, k);
                reject_fireflies(&mut px);
                if px.report.corners < 3 {
                    return Ok(None);
                }
                let p = partial_reconstruction(&px, geometry, &opts)?;
                Ok((p.report.known_texels > 0).then_some(Lender { id, values: p.values, known: p.known }))
            })
            .collect::<Result<_>>()?;
        Ok(SharedReflection { lenders: lenders.into_iter().flatten().collect(), albedo_free: reflection.has_color() })
    }

    /// How many objects can lend.
    pub fn lenders(&self) -> usize {
        self.lenders.len()
    }

    /// Gives the unknown owned texels of object `id`'s map (`values`, `known`) the other
    /// objects' values where they saw those directions unoccluded (the mean over the
    /// lenders that did), and marks them known. Ghosts are left as they are.
    pub fn lend(&self, id: f32, values: &mut SphereMap<Vec3>, known: &mut [bool]) -> Borrowed {
        let own = self.lenders.iter().find(|l| l.id.to_bits() == id.to_bits());
        let scales: Vec<(&Lender, Vec3)> = self
            .lenders
            .iter()
            .filter(|l| l.id.to_bits() != id.to_bits())
            .filter_map(|l| Some((l, self.scale(own, l)?)))
            .collect();
        if scales.is_empty() {
            return Borrowed::default();
        }
        let g = *values.geometry();
        // Rows of texels in parallel (each texel reads only the lenders): per row, the texels
        // lent and which lenders lent, merged in row order.
        let size = g.size();
        let (texels, used) = values
            .texels_mut()
            .par_chunks_mut(size)
            .zip(known.par_chunks_mut(size))
            .enumerate()
            .map(|(row, (vs, kns))| {
                let mut used = vec![false; scales.len()];
                let mut texels = 0usize;
                for (c, (v, kn)) in vs.iter_mut().zip(kns.iter_mut()).enumerate() {
                    let (face, i, j) = g.texel(row * size + c);
                    if *kn || !g.is_owned(i, j) {
                        continue;
                    }
                    let d = g.texel_direction(face, i, j);
                    let (mut sum, mut n) = (Vec3::ZERO, 0u32);
                    for (u, (l, s)) in used.iter_mut().zip(&scales) {
                        if let Some(x) = l.sample(d) {
                            sum += x * *s;
                            n += 1;
                            *u = true;
                        }
                    }
                    if n > 0 {
                        *v = sum / n as f32;
                        *kn = true;
                        texels += 1;
                    }
                }
                (texels, used)
            })
            .reduce(
                || (0, vec![false; scales.len()]),
                |(ta, ua), (tb, ub)| (ta + tb, ua.iter().zip(&ub).map(|(a, b)| *a || *b).collect()),
            );
        Borrowed { texels, lenders: used.iter().filter(|&&u| u).count() }
    }

    /// The per-channel factor that brings `lender`'s values to the borrower's: 1 for
    /// albedo-free maps; otherwise the ratio of the borrower's to the lender's light over the
    /// directions both saw, `None` with fewer than [`MIN_OVERLAP`] of them or a ratio that
    /// is not positive and finite.
    fn scale(&self, own: Option<&Lender>, lender: &Lender) -> Option<Vec3> {
        if self.albedo_free {
            return Some(Vec3::ONE);
        }
        let own = own?;
        let g = own.values.geometry();
        let (mut a, mut b, mut n) = (DVec3::ZERO, DVec3::ZERO, 0usize);
        for k in 0..g.len() {
            let (_, i, j) = g.texel(k);
            if own.known[k] && lender.known[k] && g.is_owned(i, j) {
                a += own.values.texels()[k].as_dvec3();
                b += lender.values.texels()[k].as_dvec3();
                n += 1;
            }
        }
        let s = (a / b).as_vec3();
        (n >= MIN_OVERLAP && s.is_finite() && s.min_element() > 0.0).then_some(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A map of `size` whose owned texels hold `f` of their direction where it is `Some`.
    fn map_of(size: usize, f: impl Fn(Vec3) -> Option<Vec3>) -> (SphereMap<Vec3>, Vec<bool>) {
        let g = MapGeometry::new(size).unwrap();
        let texels: Vec<Option<Vec3>> = (0..g.len())
            .map(|k| {
                let (face, i, j) = g.texel(k);
                if g.is_owned(i, j) {
                    f(g.texel_direction(face, i, j))
                } else {
                    None
                }
            })
            .collect();
        let known = texels.iter().map(Option::is_some).collect();
        (SphereMap::from_texels(g, texels.into_iter().map(Option::unwrap_or_default).collect()).unwrap(), known)
    }

    fn lender(id: f32, f: impl Fn(Vec3) -> Option<Vec3>) -> Lender {
        let (values, known) = map_of(LENDER_MAP_SIZE, f);
        Lender { id, values, known }
    }

    #[test]
    fn a_thinned_lender_gives_the_coarse_map_of_all_its_pixels() {
        use crate::core::frame::ShadingInput;
        use crate::core::image::ImageView;
        use crate::core::reflection::partial::tests::sphere_frame;
        // An orthographic sphere of about 280,000 pixels: thinned by 4 to about 17,500.
        let size = 600;
        let (normal, refl) = sphere_frame(size, 298.0, sky);
        let nv = ImageView::packed("normal", &normal, size, size, 3).unwrap();
        let rv = ImageView::packed("reflection", &refl, size, size, 3).unwrap();
        let mut frame = FrameInputs::new(rv, ShadingInput::Total { shading: rv, color: None }, nv);
        frame.reflection = Some(ShadingInput::Total { shading: rv, color: None });
        let opts = PartialOptions::default();
        let px = crate::core::reflection::gather::gather_object(&frame, 0.0, &opts).unwrap().unwrap();
        let g = MapGeometry::new(LENDER_MAP_SIZE).unwrap();
        let all = partial_reconstruction(&px, g, &opts).unwrap();
        let (sparse, k) = gather_object_sparse(&frame, 0.0, &opts, LENDER_SAMPLES).unwrap().unwrap();
        assert_eq!(k, 4);
        let thin = every_kth_column(sparse, k);
        assert!(thin.report.corners < px.report.corners / 10, "{} of {}", thin.report.corners, px.report.corners);
        assert!(thin.report.corners > LENDER_SAMPLES / 2, "{}", thin.report.corners);
        let thin = partial_reconstruction(&thin, g, &opts).unwrap();
        let known_all = all.known.iter().filter(|&&k| k).count();
        let both = all.known.iter().zip(&thin.known).filter(|(a, b)| **a && **b).count();
        let extra = all.known.iter().zip(&thin.known).filter(|(a, b)| !**a && **b).count();
        assert!(both as f64 > 0.98 * known_all as f64, "{both} of {known_all}");
        assert_eq!(extra, 0, "the thinned pixels saw directions the whole object did not");
        // Absolute differences (sky spans 0 to 3): the silhouette's grazing polygons, coarser
        // on the sub-grid, are where they are largest.
        let mut diffs: Vec<f32> = (0..g.len())
            .filter(|&k| all.known[k] && thin.known[k])
            .map(|k| (all.values.texels()[k] - thin.values.texels()[k]).abs().max_element())
            .collect();
        diffs.sort_by(f32::total_cmp);
        let mean = diffs.iter().sum::<f32>() / diffs.len() as f32;
        let p99 = diffs[diffs.len() * 99 / 100];
        assert!(mean < 0.01 && p99 < 0.05, "thinned values differ by {mean} on average, {p99} at the 99th percentile");
    }

    fn sky(d: Vec3) -> Vec3 {
        Vec3::new(1.0 + d.y, 2.0 + d.x, 0.5 + 0.25 * d.z)
    }

    #[test]
    fn unknown_texels_take_what_another_object_saw_and_only_there() {
        // The lender saw the upper hemisphere (+y); the borrower knows a band near +z only.
        let shared =
            SharedReflection { lenders: vec![lender(2.0, |d| (d.y > 0.0).then(|| sky(d)))], albedo_free: true };
        let (mut values, mut known) = map_of(32, |d| (d.z > 0.95).then_some(Vec3::splat(7.0)));
        let g = *values.geometry();
        let before = known.clone();
        let b = shared.lend(1.0, &mut values, &mut known);
        assert_eq!(b.lenders, 1);
        assert!(b.texels > 0);
        let mut checked = 0;
        for k in 0..g.len() {
            let (face, i, j) = g.texel(k);
            if !g.is_owned(i, j) {
                assert!(!known[k], "a ghost texel was lent");
                continue;
            }
            let d = g.texel_direction(face, i, j);
            if before[k] {
                assert_eq!(values.texels()[k], Vec3::splat(7.0), "an own texel was overwritten");
            } else if d.y > 0.1 {
                assert!(known[k], "texel {k} toward {d} was seen by the lender");
                // Bilinear over 3° texels of a linear function: exact up to the map's curvature.
                assert!(
                    (values.texels()[k] - sky(d)).abs().max_element() < 0.03,
                    "{:?} vs {:?}",
                    values.texels()[k],
                    sky(d)
                );
                checked += 1;
            } else if d.y < -0.1 {
                assert!(!known[k], "texel toward {d} was never seen");
            }
        }
        assert!(checked > 100);
        assert_eq!(b.texels, known.iter().zip(&before).filter(|(a, b)| **a && !**b).count());
    }

    #[test]
    fn an_object_lends_nothing_to_itself_and_without_colour_only_with_a_calibrated_scale() {
        let own = lender(1.0, |d| (d.x > 0.0).then(|| sky(d)));
        // The other object's map holds twice the light where both saw it (its colour).
        let other = lender(2.0, |d| (d.y > 0.0).then(|| 2.0 * sky(d)));
        let g = MapGeometry::new(16).unwrap();
        let empty = || (SphereMap::<Vec3>::new(g), vec![false; g.len()]);

        let alone = SharedReflection { lenders: vec![own.clone()], albedo_free: true };
        let (mut v, mut k) = empty();
        assert_eq!(alone.lend(1.0, &mut v, &mut k), Borrowed::default());

        let coloured = SharedReflection { lenders: vec![own.clone(), other.clone()], albedo_free: false };
        let (mut v, mut k) = empty();
        let b = coloured.lend(1.0, &mut v, &mut k);
        assert_eq!(b.lenders, 1);
        for (t, (&known, value)) in k.iter().zip(v.texels()).enumerate() {
            let (face, i, j) = g.texel(t);
            let d = g.texel_direction(face, i, j);
            if known && d.y > 0.2 {
                assert!((*value - sky(d)).abs().max_element() < 0.05, "scaled back to the borrower's light");
            }
        }
        // No overlap: nothing to calibrate on, nothing lent.
        let apart = lender(3.0, |d| (d.x < -0.5).then(|| 2.0 * sky(d)));
        let disjoint = SharedReflection { lenders: vec![own, apart], albedo_free: false };
        let (mut v, mut k) = empty();
        assert_eq!(disjoint.lend(1.0, &mut v, &mut k), Borrowed::default());
    }
}
