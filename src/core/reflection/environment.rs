//! One object's reflection environment, from its pixels to a complete map: partial
//! reconstruction ([`super::partial`]), hole filling ([`super::holefill`]), seam blur
//! ([`super::regularize`]) and the per-direction confidence used for graceful degradation
//! ([`super::confidence`]).

use super::confidence::distance_to_known;
use super::holefill::{fill_holes, HoleFillOptions, HoleFillReport};
use super::map::{MapGeometry, SphereMap};
use super::partial::{gather_object, map_size_for_footprint, partial_reconstruction, PartialOptions, PartialReport};
use super::regularize::{regularize, RegularizeOptions};
use crate::core::error::{Error, Result};
use crate::core::frame::FrameInputs;
use glam::Vec3;

/// Options of reflection reconstruction.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReflectionOptions {
    pub partial: PartialOptions,
    pub hole_fill: HoleFillOptions,
    pub regularize: RegularizeOptions,
    /// Texels per face side; `None` chooses it from the object's footprint
    /// ([`map_size_for_footprint`]).
    pub map_size: Option<usize>,
    /// An object whose reflection pass carries less than this share of its shading
    /// (Σ R0 / Σ (D0 + R0), luminance, over its pixels) gets no reflection map: its R~ is R0.
    /// Default 0.002 (see [`NEGLIGIBLE_REFLECTION_SHARE`]).
    pub negligible_share: Option<f32>,
}

/// Default share of an object's shading below which its reflection is not modelled: 0.2 %,
/// under the 8-bit quantization step of a mid-grey pixel.
pub const NEGLIGIBLE_REFLECTION_SHARE: f32 = 0.002;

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
#[derive(Debug, Clone, PartialEq)]
pub struct ReflectionEnvironment {
    /// R over the sphere of reflected directions; ghosts are up to date.
    pub map: SphereMap<Vec3>,
    /// Angular distance (radians) from each texel to the nearest covered texel.
    pub distance: SphereMap<f32>,
    pub stats: ReflectionStats,
}

impl ReflectionEnvironment {
    /// R in reflected direction `r` (unit, camera space).
    #[inline]
    pub fn sample(&self, r: Vec3) -> Vec3 {
        self.map.sample(r)
    }

    /// Angular distance from `r` to the nearest covered direction.
    #[inline]
    pub fn distance(&self, r: Vec3) -> f32 {
        self.distance.sample(r)
    }

    /// [`Self::sample`] and [`Self::distance`] at once (both maps share one grid, so one
    /// bilinear footprint serves both).
    #[inline]
    pub fn sample_with_distance(&self, r: Vec3) -> (Vec3, f32) {
        let (face, uv) = MapGeometry::locate(r);
        let taps = self.map.geometry().bilinear(face, uv);
        let (m, d) = (self.map.texels(), self.distance.texels());
        taps.iter().fold((Vec3::ZERO, 0.0), |(v, dist), &(k, w)| (v + m[k] * w, dist + d[k] * w))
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
}

/// Reconstructs the reflection environment of the pixels of `id`. `Ok(Err(reason))` when
/// the object gets none (its reflection is then left as rendered).
pub fn reconstruct_reflection(
    frame: &FrameInputs,
    id: f32,
    opts: &ReflectionOptions,
) -> Result<std::result::Result<ReflectionEnvironment, NoReflection>> {
    opts.validate()?;
    let Some(reflection) = frame.reflection.as_ref() else { return Ok(Err(NoReflection::NoPass)) };
    let share = reflection_share(frame, reflection, id);
    if share < opts.negligible_share() {
        return Ok(Err(NoReflection::Negligible { share }));
    }
    let Some(px) = gather_object(frame, id, &opts.partial)? else { return Ok(Err(NoReflection::NoCoverage)) };
    let size = opts.map_size.unwrap_or_else(|| map_size_for_footprint(px.report.pixels));
    let geometry = MapGeometry::new(size)?;
    let mut partial = partial_reconstruction(&px, geometry, &opts.partial)?;
    if partial.report.known_texels == 0 {
        return Ok(Err(NoReflection::NoCoverage));
    }
    let hole_fill = fill_holes(&mut partial.values, &partial.known, &opts.hole_fill)
        .map_err(|e| Error::Solver(format!("id {id}: reflection hole filling: {e}")))?;
    // The seam blur leaves the ghosts up to date.
    let blur = regularize(&mut partial.values, &partial.positions, &partial.known, &opts.regularize)?;
    // Ghost texels hold the distance of their own direction.
    let distance = distance_to_known(&geometry, &partial.known);
    let coverage = partial.report.known_texels as f32 / partial.report.owned_texels.max(1) as f32;
    Ok(Ok(ReflectionEnvironment {
        map: partial.values,
        distance,
        stats: ReflectionStats { partial: partial.report, hole_fill, blurred_texels: blur.blurred_texels, coverage },
    }))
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
