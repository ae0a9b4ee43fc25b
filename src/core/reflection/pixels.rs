//! What gathering hands to partial reconstruction: one object's reflection samples on the
//! pixel grid ([`ObjectPixels`]), the counts of what became of its pixels
//! ([`PartialReport`]), and the options both steps read ([`PartialOptions`]). Kept apart
//! from both so that `gather`, `despeckle` and `partial` depend on it and not on each other.

use crate::core::error::{Error, Result};
use glam::Vec3;
use rayon::prelude::*;

/// Below this |r + z| the rectified normal of a pixel is undefined (r ≈ −z, a grazing
/// silhouette sample): the pixel forms no polygon.
pub const SILHOUETTE_EPSILON: f32 = 1e-3;

/// Options of [`partial_reconstruction`](super::partial::partial_reconstruction) (and of gathering its pixels).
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
    /// Corners with reflection occlusion αR below this drop their polygons. Default 0: every
    /// polygon is kept, so the map holds the nearby geometry the object reflects as if it
    /// were distant (the thesis drops them, at 0.5; that measured worse on the ground-truth
    /// scenes with the residual form of recompositing, docs/accuracy.md).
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
            min_reflection_visibility: 0.0,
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

impl ObjectPixels {
    /// A box of `width` × `height` pixels at `(x0, y0)` in the frame, none of them a corner.
    pub fn empty(x0: usize, y0: usize, width: usize, height: usize) -> ObjectPixels {
        let n = width * height;
        ObjectPixels {
            x0,
            y0,
            width,
            height,
            rectified: rayon::iter::repeat_n(None, n).collect(),
            // Zeroed allocations: pages of the box no pixel of the object falls in are
            // never touched (resident).
            normal: bytemuck::zeroed_vec(n),
            value: bytemuck::zeroed_vec(n),
            depth: rayon::iter::repeat_n(1.0f32, n).collect(),
            report: PartialReport::default(),
        }
    }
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

impl PartialReport {
    /// Adds the pixel counts of `other` (those gathering sets: pixels, corners and the
    /// reasons pixels are not corners).
    pub fn add_pixel_counts(&mut self, other: &PartialReport) {
        self.pixels += other.pixels;
        self.corners += other.corners;
        self.occluded_pixels += other.occluded_pixels;
        self.silhouette_pixels += other.silhouette_pixels;
        self.edge_pixels += other.edge_pixels;
    }
}
