//! One object's reflection environment, from its pixels to a complete map: partial
//! reconstruction ([`super::partial`]), hole filling ([`super::holefill`]), seam blur
//! ([`super::regularize`]) and the per-direction confidence used for graceful degradation
//! ([`super::confidence`]).

use super::confidence::distance_to_known;
use super::despeckle::reject_fireflies;
use super::holefill::{fill_holes, HoleFillOptions, HoleFillReport};
use super::map::{MapGeometry, SphereMap};
use super::partial::{gather_object, map_size_for_pixels, partial_reconstruction, PartialOptions, PartialReport};
use super::regularize::{regularize, RegularizeOptions};
use super::shared::{Borrowed, SharedReflection};
use crate::core::error::{Error, Result};
use crate::core::frame::FrameInputs;
use glam::{Vec3, Vec4};

/// Options of reflection reconstruction.
#[derive(Debug, Clone, PartialEq)]
pub struct ReflectionOptions {
    pub partial: PartialOptions,
    pub hole_fill: HoleFillOptions,
    pub regularize: RegularizeOptions,
    /// Texels per face side; `None` chooses it from the object's pixels
    /// ([`map_size_for_pixels`]).
    pub map_size: Option<usize>,
    /// An object whose reflection pass carries less than this share of its shading
    /// (Σ R0 / Σ (D0 + R0), luminance, over its pixels) gets no reflection map: its R~ is R0.
    /// Default 0.002 (see [`NEGLIGIBLE_REFLECTION_SHARE`]).
    pub negligible_share: Option<f32>,
    /// An object with fewer pixels of valid normal than this gets no reflection map from
    /// [`crate::core::reconstruct::reconstruct`]: its R~ is R0. `None`: the default
    /// [`MIN_REFLECTION_PIXELS`].
    pub min_pixels: Option<usize>,
    /// Whether the directions an object did not see take, before hole filling, what the
    /// frame's other reconstructed objects saw of them unoccluded (see [`super::shared`]).
    /// Default on; off, each object's map is built from its own pixels only (the thesis).
    pub lend_between_objects: bool,
}

/// Default of [`ReflectionOptions::min_pixels`]: 256 pixels. A smaller object's normals
/// cover too few directions for a map to tell its environment apart from the hole filling.
/// On the ground-truth scene of a ~500-pixel Suzanne rendered at 256 samples a pixel, the
/// reshaded edit with its map measures FLIP 0.606× doing nothing against 0.646× with the
/// reflection left as rendered (at 32 samples a ~700-pixel one had measured the other way,
/// 0.794× against 0.780×: the map then fitted the passes' noise). Skipping the maps of
/// smaller objects is also what lets a frame of thousands of small ids reconstruct in
/// seconds.
pub const MIN_REFLECTION_PIXELS: usize = 256;

/// Default share of an object's shading below which its reflection is not modelled: 0.2 %,
/// under the 8-bit quantization step of a mid-grey pixel.
pub const NEGLIGIBLE_REFLECTION_SHARE: f32 = 0.002;

impl Default for ReflectionOptions {
    fn default() -> Self {
        ReflectionOptions {
            partial: PartialOptions::default(),
            hole_fill: HoleFillOptions::default(),
            regularize: RegularizeOptions::default(),
            map_size: None,
            negligible_share: None,
            min_pixels: None,
            lend_between_objects: true,
        }
    }
}

impl ReflectionOptions {
    pub fn validate(&self) -> Result<()> {
        self.partial.validate()?;
        let t = self.hole_fill.tolerance;
        if !(t.is_finite() && t > 0.0) {
            return Err(Error::invalid_parameter("hole_fill_tolerance", format!("{t} must be finite and > 0")));
        }
        if let Some(s) = self.map_size {
            MapGeometry::new(s)?;
        }
        if let Some(s) = self.negligible_share {
            if !(s.is_finite() && (0.0..=1.0).contains(&s)) {
                return Err(Error::invalid_parameter("negligible_share", format!("{s} must be in [0, 1]")));
            }
        }
        Ok(())
    }

    pub fn min_pixels(&self) -> usize {
        self.min_pixels.unwrap_or(MIN_REFLECTION_PIXELS)
    }

    pub fn negligible_share(&self) -> f32 {
        self.negligible_share.unwrap_or(NEGLIGIBLE_REFLECTION_SHARE)
    }
}

/// What reflection reconstruction did for one object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReflectionStats {
    pub partial: PartialReport,
    pub hole_fill: HoleFillReport,
    /// Texels changed by the seam blur.
    pub blurred_texels: usize,
    /// Share of the object's owned texels that the pixels covered (known texels).
    pub coverage: f32,
}

/// A reconstructed prefiltered reflection environment (albedo-free: the specular colour is
/// multiplied back per pixel), with the angular distance of every direction to the nearest
/// direction the object's pixels covered.
///
/// The two live in one map of 16-byte texels — R in `xyz`, the distance in `w` — so that a
/// bilinear lookup of both (recompositing needs both at every reshaded pixel) reads one
/// array: two cache lines per footprint row at most instead of three or four. Files store
/// the same four numbers per texel (see `io::envfile`).
#[derive(Debug, Clone, PartialEq)]
pub struct ReflectionEnvironment {
    /// R (`xyz`) over the sphere of reflected directions and the angular distance (`w`,
    /// radians) from each texel to the nearest covered texel; ghosts are up to date.
    texels: SphereMap<Vec4>,
    pub stats: ReflectionStats,
}

impl ReflectionEnvironment {
    /// An environment from its map R and its distance map, which must share one geometry.
    pub fn new(map: &SphereMap<Vec3>, distance: &SphereMap<f32>, stats: ReflectionStats) -> Result<Self> {
        if map.geometry() != distance.geometry() {
            return Err(Error::Format(format!(
                "a {s}×{s} reflection map needs a distance map of the same size, found {d}×{d}",
                s = map.size(),
                d = distance.size()
            )));
        }
        let texels = map.texels().iter().zip(distance.texels()).map(|(v, &d)| v.extend(d)).collect();
        Ok(ReflectionEnvironment { texels: SphereMap::from_texels(*map.geometry(), texels)?, stats })
    }

    /// An environment from packed texels (R in `xyz`, distance in `w`).
    pub fn from_packed(texels: SphereMap<Vec4>, stats: ReflectionStats) -> Self {
        ReflectionEnvironment { texels, stats }
    }

    /// The packed texels: R in `xyz`, the distance in `w`.
    #[inline]
    pub fn packed(&self) -> &SphereMap<Vec4> {
        &self.texels
    }

    #[inline]
    pub fn geometry(&self) -> &MapGeometry {
        self.texels.geometry()
    }

    /// Texels per face side.
    #[inline]
    pub fn size(&self) -> usize {
        self.texels.size()
    }

    /// R at texel index `k` (layout of [`super::map`]).
    #[inline]
    pub fn value(&self, k: usize) -> Vec3 {
        self.texels.texels()[k].truncate()
    }

    /// The distance at texel index `k`.
    #[inline]
    pub fn texel_distance(&self, k: usize) -> f32 {
        self.texels.texels()[k].w
    }

    /// R at every texel, in index order.
    pub fn values(&self) -> impl ExactSizeIterator<Item = Vec3> + '_ {
        self.texels.texels().iter().map(|t| t.truncate())
    }

    /// The distance at every texel, in index order.
    pub fn distances(&self) -> impl ExactSizeIterator<Item = f32> + '_ {
        self.texels.texels().iter().map(|t| t.w)
    }

    /// R in reflected direction `r` (unit, camera space).
    #[inline]
    pub fn sample(&self, r: Vec3) -> Vec3 {
        self.texels.sample(r).truncate()
    }

    /// Angular distance from `r` to the nearest covered direction.
    #[inline]
    pub fn distance(&self, r: Vec3) -> f32 {
        self.texels.sample(r).w
    }

    /// [`Self::sample`] and [`Self::distance`] at once (one bilinear lookup).
    #[inline]
    pub fn sample_with_distance(&self, r: Vec3) -> (Vec3, f32) {
        let t = self.texels.sample(r);
        (t.truncate(), t.w)
    }
}

/// Why an object got no reflection environment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NoReflection {
    /// The frame has no reflection pass.
    NoPass,
    /// The reflection carries less than the negligible share of the object's shading.
    Negligible { share: f32 },
    /// No polygon survived (every corner occluded, silhouette or edge, or fewer than 2×2
    /// usable pixels).
    NoCoverage,
    /// The object has fewer pixels than [`ReflectionOptions::min_pixels`].
    TooFewPixels { pixels: usize },
}

/// Reconstructs the reflection environment of the pixels of `id`. `Ok(Err(reason))` when
/// the object gets none (its reflection is then left as rendered).
pub fn reconstruct_reflection(
    frame: &FrameInputs,
    id: f32,
    opts: &ReflectionOptions,
) -> Result<std::result::Result<ReflectionEnvironment, NoReflection>> {
    Ok(reconstruct_reflection_in_frame(frame, id, opts, &SharedReflection::default())?.map(|(env, _)| env))
}

/// [`reconstruct_reflection`], with the directions the object did not see taken, before
/// hole filling, from what the frame's other objects saw of them (`shared`, see
/// [`super::shared`]); also says what was borrowed.
pub fn reconstruct_reflection_in_frame(
    frame: &FrameInputs,
    id: f32,
    opts: &ReflectionOptions,
    shared: &SharedReflection,
) -> Result<std::result::Result<(ReflectionEnvironment, Borrowed), NoReflection>> {
    opts.validate()?;
    let Some(reflection) = frame.reflection.as_ref() else { return Ok(Err(NoReflection::NoPass)) };
    let share = reflection_share(frame, reflection, id);
    if share < opts.negligible_share() {
        return Ok(Err(NoReflection::Negligible { share }));
    }
    let Some(mut px) = gather_object(frame, id, &opts.partial)? else { return Ok(Err(NoReflection::NoCoverage)) };
    reject_fireflies(&mut px);
    // A polygon needs three corners: with fewer, no texel can be known. Said before the
    // map's buffers are allocated (an object of a million pixels, every one a silhouette,
    // would get a 1024² map of nothing).
    if px.report.corners < 3 {
        return Ok(Err(NoReflection::NoCoverage));
    }
    let size = opts.map_size.unwrap_or_else(|| map_size_for_pixels(&px));
    let geometry = MapGeometry::new(size)?;
    let mut partial = partial_reconstruction(&px, geometry, &opts.partial)?;
    // The object's pixels are not needed past this point: free them before hole filling.
    drop(px);
    if partial.report.known_texels == 0 {
        return Ok(Err(NoReflection::NoCoverage));
    }
    // Borrowed texels count as known for hole filling and the confidence; the seam blur
    // reads the image positions of the object's own texels only.
    let mut known = partial.known.clone();
    let borrowed = shared.lend(id, &mut partial.values, &mut known);
    let hole_fill = fill_holes(&mut partial.values, &known, &opts.hole_fill)
        .map_err(|e| Error::Solver(format!("id {id}: reflection hole filling: {e}")))?;
    // The seam blur leaves the ghosts up to date.
    let blur = regularize(&mut partial.values, &partial.positions, &partial.known, &opts.regularize)?;
    // Ghost texels hold the distance of their own direction.
    let distance = distance_to_known(&geometry, &known);
    let coverage = partial.report.known_texels as f32 / partial.report.owned_texels.max(1) as f32;
    let stats = ReflectionStats { partial: partial.report, hole_fill, blurred_texels: blur.blurred_texels, coverage };
    Ok(Ok((ReflectionEnvironment::new(&partial.values, &distance, stats)?, borrowed)))
}

/// Share of the object's shading (luminance) that its reflection pass carries.
fn reflection_share(frame: &FrameInputs, reflection: &crate::core::frame::ShadingInput, id: f32) -> f32 {
    use rayon::prelude::*;
    let lum = |c: Vec3| 0.2126 * c.x.abs() + 0.7152 * c.y.abs() + 0.0722 * c.z.abs();
    let (r, t) = (0..frame.height())
        .into_par_iter()
        .map(|y| {
            let ids = frame.id_row(y);
            let (d_row, r_row) = (frame.diffuse.row(y), reflection.row(y));
            let (mut r, mut t) = (0.0f64, 0.0f64);
            for x in 0..frame.width() {
                if ids.at(x).is_some_and(|v| v.to_bits() == id.to_bits()) {
                    let (d, rr) = (d_row.total(x), r_row.total(x));
                    if d.is_finite() && rr.is_finite() {
                        r += lum(rr) as f64;
                        t += (lum(d) + lum(rr)) as f64;
                    }
                }
            }
            (r, t)
        })
        .collect::<Vec<_>>()
        .into_iter()
        .fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
    if t > 0.0 {
        (r / t) as f32
    } else {
        0.0
    }
}
