//! Analytic reflection scenes (thesis figure 5.6, right): a procedural HDR environment E(d)
//! with sharp features, reflected by known shapes as a perfect mirror (R0(x) = E(r(x)):
//! distant lighting, no occlusion, no prefiltering), rendered by ray casting; plus the
//! normal edits, the analytic reshading of an edit and the error measures.
//!
//! Shared by `tests/numerics/reflection_validation.rs` and `benches/reflection.rs`, so that the bench
//! reports the validation's error figures on the same scenes.
#![allow(dead_code)]

use glam::{DMat3, DMat4, DVec3, Vec3};
use rayon::prelude::*;
use shapecomp::core::camera::{reflect_view, Camera, Projection, ViewVectors};
use shapecomp::core::frame::{FrameInputs, ShadingInput};
use shapecomp::core::image::Image;
use shapecomp::core::reflection::environment::ReflectionEnvironment;
use shapecomp::core::reflection::Face;
use shapecomp::core::sh;
use std::sync::OnceLock;

/// Bright "windows" of the environment: unit centre, angular radius (degrees), radiance.
/// Their edges are sharp (a step from the sky's ~1 to 20–50).
const WINDOWS: [([f64; 3], f64, [f64; 3]); 4] = [
    ([0.35, 0.45, 0.82], 12.0, [40.0, 36.0, 30.0]),
    ([-0.8, 0.3, 0.2], 9.0, [20.0, 24.0, 30.0]),
    ([0.45, -0.05, -0.75], 10.0, [50.0, 44.0, 38.0]),
    ([0.0, 0.9, -0.3], 15.0, [25.0, 25.0, 22.0]),
];

/// The environment E(d), camera-space direction `d` (need not be unit): a horizon
/// gradient (sky above y = 0, ground below, with a kink at the horizon), a checker band
/// below the horizon (16 azimuth × 2 elevation cells, ×4 on half of them, sharp edges) and
/// the [`WINDOWS`].
pub fn environment(d: DVec3) -> DVec3 {
    let d = d.normalize();
    let y = d.y.clamp(-1.0, 1.0);
    let mut c = if y >= 0.0 {
        DVec3::new(1.2, 1.1, 1.0).lerp(DVec3::new(0.3, 0.5, 1.2), y)
    } else {
        DVec3::new(0.7, 0.6, 0.45).lerp(DVec3::new(0.15, 0.12, 0.1), -y)
    };
    let elevation = y.asin().to_degrees();
    if (-25.0..-5.0).contains(&elevation) {
        let azimuth = d.x.atan2(d.z);
        let i = (azimuth / (std::f64::consts::TAU / 16.0)).floor() as i64;
        let j = ((elevation + 25.0) / 10.0).floor() as i64;
        if (i + j).rem_euclid(2) == 0 {
            c *= 4.0;
        }
    }
    for (centre, radius, radiance) in WINDOWS {
        if d.dot(DVec3::from_array(centre).normalize()) >= radius.to_radians().cos() {
            c = DVec3::from_array(radiance);
        }
    }
    c
}

/// max − min of E over all directions and channels (sampled on 200 000 directions): the
/// scale errors are reported relative to.
pub fn environment_range() -> f64 {
    static RANGE: OnceLock<f64> = OnceLock::new();
    *RANGE.get_or_init(|| {
        let n = 200_000;
        let (lo, hi) = (0..n)
            .into_par_iter()
            .map(|k| {
                let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
                let r = (1.0 - z * z).sqrt();
                let phi = k as f64 * 2.399_963_229_728_653;
                let e = environment(DVec3::new(r * phi.cos(), r * phi.sin(), z));
                (e.min_element(), e.max_element())
            })
            .reduce(|| (f64::INFINITY, f64::NEG_INFINITY), |a, b| (a.0.min(b.0), a.1.max(b.1)));
        hi - lo
    })
}

/// The diffuse lighting of the scenes (albedo-free irradiance / π, order 2): two
/// directional lights, band-limited, so the diffuse fit can recover it exactly.
pub fn diffuse_lighting() -> Vec<[f64; 3]> {
    sh::directional_lights_diffuse(&[
        (DVec3::new(0.4, 0.8, 0.45), [1.5, 1.4, 1.2]),
        (DVec3::new(-0.7, -0.2, 0.5), [0.3, 0.35, 0.5]),
    ])
}

fn eval_lighting(c: &[[f64; 3]], n: DVec3) -> DVec3 {
    let mut y = [0.0; 9];
    sh::eval_basis(2, n, &mut y);
    DVec3::new(
        (0..9).map(|i| c[i][0] * y[i]).sum(),
        (0..9).map(|i| c[i][1] * y[i]).sum(),
        (0..9).map(|i| c[i][2] * y[i]).sum(),
    )
}

/// A camera: orthographic (rays along −z from the plane z = 0, `pixel` world units per
/// pixel, centred on the frame) or perspective (pinhole at the origin, as
/// [`ViewVectors`] defines it).
#[derive(Debug, Clone, Copy)]
pub enum Lens {
    Orthographic { pixel: f64 },
    Perspective { fov_x: f64 },
}

/// A ray-cast hit: unit camera-space normal and the ray parameter (rays have unit
/// direction, so the parameter is the distance).
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    pub normal: DVec3,
    pub t: f64,
}

/// A shape: first hit of the ray `origin + t·dir`, t > 0.
pub type Shape = Box<dyn Fn(DVec3, DVec3) -> Option<Hit> + Sync>;

/// Sphere of `radius` about `centre`.
pub fn sphere(centre: DVec3, radius: f64) -> Shape {
    Box::new(move |o, d| {
        let oc = o - centre;
        let b = oc.dot(d);
        let c = oc.length_squared() - radius * radius;
        let disc = b * b - c;
        if disc < 0.0 {
            return None;
        }
        let t = -b - disc.sqrt();
        (t > 0.0).then(|| Hit { normal: (o + d * t - centre).normalize(), t })
    })
}

/// The part of a sphere whose normals lie within `half_angle` of `axis` (a cap: a
/// curved patch covering a few percent of the directions when the cap is small).
pub fn sphere_cap(centre: DVec3, radius: f64, axis: DVec3, half_angle: f64) -> Shape {
    let s = sphere(centre, radius);
    let (axis, cos) = (axis.normalize(), half_angle.cos());
    Box::new(move |o, d| s(o, d).filter(|h| h.normal.dot(axis) >= cos))
}

/// Torus about `centre`, axis `rotation·y`, major radius `big`, minor `small`, by sphere
/// tracing its exact distance function (converged to 1e-9).
pub fn torus(centre: DVec3, rotation: DMat3, big: f64, small: f64) -> Shape {
    let to_local = rotation.transpose();
    let bound = sphere(centre, big + small + 1e-3);
    Box::new(move |o, d| {
        let entry = bound(o, d)?.t;
        let (lo, ld) = (to_local * (o - centre), to_local * d);
        let sdf = |p: DVec3| {
            let q = (p.x * p.x + p.z * p.z).sqrt() - big;
            (q * q + p.y * p.y).sqrt() - small
        };
        let exit = entry + 2.0 * (big + small) + 1e-3;
        let mut t = entry;
        for _ in 0..600 {
            let p = lo + ld * t;
            let f = sdf(p);
            if f < 1e-9 {
                let ring = DVec3::new(p.x, 0.0, p.z).normalize() * big;
                let n = (p - ring).normalize();
                return Some(Hit { normal: rotation * n, t });
            }
            t += f;
            if t > exit {
                return None;
            }
        }
        None
    })
}

/// A bumpy heightfield `z = z0 + h(x, y)` over |x|, |y| ≤ `extent`, seen along −z (an
/// orthographic camera; its rays are vertical, so every ray hits at (x, y, h) with no
/// self-occlusion): bumps and dips `a·sin(f x)·cos(f y)` on a slope tilted toward +x (as
/// if seen from above at an angle). Non-convex: every reflected direction is seen by many
/// bumps. Slopes reach ~60°.
pub fn heightfield(z0: f64, extent: f64) -> Shape {
    heightfield_rect(z0, DVec3::ZERO, extent, extent)
}

/// [`heightfield`] centred on `(centre.x, centre.y)`, over half sizes `hw × hh`.
pub fn heightfield_rect(z0: f64, centre: DVec3, hw: f64, hh: f64) -> Shape {
    let (a, f) = (0.2, 6.0);
    Box::new(move |o, d| {
        let (x, y) = (o.x - centre.x, o.y - centre.y);
        if d.z > -0.999_999 || x.abs() > hw || y.abs() > hh {
            return None;
        }
        let h = a * (f * x).sin() * (f * y).cos() + 0.3 * x + 0.2 * x * y;
        let hx = a * f * (f * x).cos() * (f * y).cos() + 0.3 + 0.2 * y;
        let hy = -a * f * (f * x).sin() * (f * y).sin() + 0.2 * x;
        Some(Hit { normal: DVec3::new(-hx, -hy, 1.0).normalize(), t: o.z - (z0 + h) })
    })
}

/// A rendered scene: the passes of a mirror-like object (R0 = E(r)) with an order-2
/// diffuse term, and what is needed to shade edits analytically.
pub struct Scene {
    pub width: usize,
    pub height: usize,
    pub lens: Lens,
    pub beauty: Image,
    pub diffuse_light: Image,
    pub albedo: Image,
    pub reflection: Image,
    pub white: Image,
    pub normal: Image,
    pub id: Image,
    pub depth: Image,
    /// Diffuse albedo of every object.
    pub albedo_value: DVec3,
    pub lighting: Vec<[f64; 3]>,
}

impl Scene {
    /// Renders `objects` (id, shape), nearest hit first, through `lens` on a `width ×
    /// height` frame; background pixels have a zero normal and no id (NaN).
    pub fn render(width: usize, height: usize, lens: Lens, objects: &[(f32, Shape)], albedo: DVec3) -> Scene {
        let lighting = diffuse_lighting();
        let mut s = Scene {
            width,
            height,
            lens,
            beauty: Image::filled(width, height, 4, 0.0),
            diffuse_light: Image::filled(width, height, 3, 0.0),
            albedo: Image::filled(width, height, 3, 0.0),
            reflection: Image::filled(width, height, 3, 0.0),
            white: Image::filled(width, height, 3, 1.0),
            normal: Image::filled(width, height, 3, 0.0),
            id: Image::filled(width, height, 1, f32::NAN),
            depth: Image::filled(width, height, 1, 0.0),
            albedo_value: albedo,
            lighting,
        };
        type Px = Option<(f32, DVec3, f64)>;
        let hits: Vec<Px> = (0..width * height)
            .into_par_iter()
            .map(|k| {
                let (x, y) = (k % width, k / width);
                let (o, d) = s.ray(x, y);
                let mut best: Option<(f32, Hit)> = None;
                for (id, shape) in objects {
                    if let Some(h) = shape(o, d) {
                        if best.as_ref().is_none_or(|b| h.t < b.1.t) {
                            best = Some((*id, h));
                        }
                    }
                }
                // Depth: distance along the view axis.
                best.map(|(id, h)| (id, h.normal, -(o + d * h.t).z))
            })
            .collect();
        for (k, hit) in hits.into_iter().enumerate() {
            let Some((id, n, depth)) = hit else { continue };
            let (x, y) = (k % width, k / width);
            let light = eval_lighting(&s.lighting, n).as_vec3();
            let refl = environment(s.reflect(x, y, n)).as_vec3();
            let alb = albedo.as_vec3();
            let beauty = light * alb + refl;
            s.beauty.pixel_mut(x, y).copy_from_slice(&[beauty.x, beauty.y, beauty.z, 1.0]);
            s.diffuse_light.pixel_mut(x, y).copy_from_slice(&light.to_array());
            s.albedo.pixel_mut(x, y).copy_from_slice(&alb.to_array());
            s.reflection.pixel_mut(x, y).copy_from_slice(&refl.to_array());
            s.normal.pixel_mut(x, y).copy_from_slice(&n.as_vec3().to_array());
            s.id.pixel_mut(x, y)[0] = id;
            s.depth.pixel_mut(x, y)[0] = depth as f32;
        }
        s
    }

    /// The camera ray of pixel `(x, y)` (unit direction).
    pub fn ray(&self, x: usize, y: usize) -> (DVec3, DVec3) {
        let (px, py) = (x as f64 + 0.5 - self.width as f64 * 0.5, self.height as f64 * 0.5 - y as f64 - 0.5);
        match self.lens {
            Lens::Orthographic { pixel } => (DVec3::new(px * pixel, py * pixel, 0.0), -DVec3::Z),
            Lens::Perspective { fov_x } => {
                let scale = (0.5 * fov_x).tan() / (self.width as f64 * 0.5);
                (DVec3::ZERO, DVec3::new(px * scale, py * scale, -1.0).normalize())
            }
        }
    }

    /// Reflected view direction at pixel `(x, y)` for normal `n`: r = 2(n·v)n − v.
    pub fn reflect(&self, x: usize, y: usize, n: DVec3) -> DVec3 {
        let v = -self.ray(x, y).1;
        2.0 * n.dot(v) * n - v
    }

    /// The library's camera for this lens (`None`: orthographic).
    pub fn camera(&self) -> Option<Camera> {
        match self.lens {
            Lens::Orthographic { .. } => None,
            Lens::Perspective { fov_x } => {
                Some(Camera::new(Projection::Perspective { fov_x }, DMat4::IDENTITY, self.width, self.height).unwrap())
            }
        }
    }

    /// The library's view vectors (f32), as recompositing uses them.
    pub fn views(&self) -> ViewVectors {
        self.camera().map_or(ViewVectors::Constant, |c| c.view_vectors(self.width, self.height))
    }

    /// The frame: diffuse as light × albedo, reflection as light × white (`split`) or as
    /// its total, ids, depth, the camera.
    pub fn frame(&self, split: bool) -> FrameInputs<'_> {
        let mut f = FrameInputs::new(
            self.beauty.view(),
            ShadingInput::Split { light: self.diffuse_light.view(), color: self.albedo.view() },
            self.normal.view(),
        );
        f.reflection = Some(if split {
            ShadingInput::Split { light: self.reflection.view(), color: self.white.view() }
        } else {
            ShadingInput::Total { shading: self.reflection.view(), color: None }
        });
        f.id = Some(self.id.view());
        f.depth = Some(self.depth.view());
        f.camera = self.camera();
        f
    }

    /// Pixels of `id`.
    pub fn pixels_of(&self, id: f32) -> usize {
        self.id.data.iter().filter(|&&v| v == id).count()
    }

    /// Modified normals: `edit(x, y, n)` on every pixel with a normal, renormalized.
    pub fn edited(&self, edit: impl Fn(usize, usize, DVec3) -> DVec3 + Sync) -> Image {
        let mut m = self.normal.clone();
        m.data.par_chunks_mut(self.width * 3).enumerate().for_each(|(y, row)| {
            for (x, p) in row.chunks_exact_mut(3).enumerate() {
                let n = Vec3::from_slice(p);
                if n == Vec3::ZERO {
                    continue;
                }
                let e = edit(x, y, n.as_dvec3().normalize()).normalize().as_vec3();
                p.copy_from_slice(&e.to_array());
            }
        });
        m
    }

    /// Embossing (thesis 5.3): n_z ← β·n_z, renormalized.
    pub fn embossed(&self, beta: f64) -> Image {
        self.edited(|_, _, n| DVec3::new(n.x, n.y, beta * n.z))
    }

    /// A smooth bump field: n tilted by a tangential field of magnitude up to `amp`
    /// (radians, about), `period` pixels.
    pub fn bumped(&self, amp: f64, period: f64) -> Image {
        self.edited(move |x, y, n| {
            let w = std::f64::consts::TAU / period;
            let t = DVec3::new((w * x as f64).sin(), (w * y as f64 + 0.7).cos(), 0.0);
            let t = t - n * n.dot(t);
            n + t * amp.tan()
        })
    }

    /// The analytic image of an edit: albedo·L(ñ) + E(r~), at pixel `(x, y)`.
    pub fn truth(&self, x: usize, y: usize, m: DVec3) -> DVec3 {
        eval_lighting(&self.lighting, m) * self.albedo_value + environment(self.reflect(x, y, m))
    }
}

/// Mean and 95th percentile of absolute errors (already relative).
#[derive(Debug, Clone, Copy, Default)]
pub struct ErrorStats {
    pub mean: f64,
    pub p95: f64,
    pub count: usize,
}

impl ErrorStats {
    pub fn of(mut e: Vec<f64>) -> ErrorStats {
        if e.is_empty() {
            return ErrorStats::default();
        }
        e.sort_by(f64::total_cmp);
        let mean = e.iter().sum::<f64>() / e.len() as f64;
        let p95 = e[((e.len() as f64 * 0.95) as usize).min(e.len() - 1)];
        ErrorStats { mean, p95, count: e.len() }
    }
}

/// Error of a reconstructed map against E over the covered directions.
#[derive(Debug, Clone, Copy, Default)]
pub struct MapError {
    /// Per covered texel: max over channels of |R − E| / range(E).
    pub error: ErrorStats,
    /// Covered solid angle / 4π.
    pub covered: f64,
}

/// Compares `env`'s map with E over the owned texels whose distance to the covered set is
/// 0 (the texels the object's polygons covered).
pub fn map_error(env: &ReflectionEnvironment) -> MapError {
    let g = *env.geometry();
    let range = environment_range();
    let (errors, solid): (Vec<f64>, Vec<f64>) = (0..g.len())
        .into_par_iter()
        .filter_map(|k| {
            let (face, i, j) = g.texel(k);
            if !g.is_owned(i, j) || env.texel_distance(k) != 0.0 {
                return None;
            }
            let d = g.texel_direction(face, i, j).as_dvec3();
            let e = (env.value(k).as_dvec3() - environment(d)).abs().max_element() / range;
            Some((e, g.texel_solid_angle(i, j) as f64))
        })
        .unzip();
    let covered = solid.iter().sum::<f64>() / (4.0 * std::f64::consts::PI);
    MapError { error: ErrorStats::of(errors), covered }
}

/// The directions of one face's texels that are owned (for map checks).
pub fn owned_texels(env: &ReflectionEnvironment) -> Vec<(usize, Face, usize, usize)> {
    let g = *env.geometry();
    (0..g.len())
        .filter_map(|k| {
            let (f, i, j) = g.texel(k);
            g.is_owned(i, j).then_some((k, f, i, j))
        })
        .collect()
}

/// Errors of a recomposited image against the analytic image of the edit.
#[derive(Debug, Clone, Copy, Default)]
pub struct ReshadeError {
    /// Recomposited vs analytic, over the edited pixels of the id whose r~ lies in the
    /// covered directions; max over channels of |·| / range(E).
    pub covered: ErrorStats,
    /// The unedited beauty vs analytic, same pixels.
    pub covered_unedited: ErrorStats,
    /// The same two over every edited pixel of the id.
    pub all: ErrorStats,
    pub all_unedited: ErrorStats,
}

/// Measures `out` (the recomposite of `modified`) against the analytic reshading, over the
/// edited pixels of `id`; `env` tells which r~ are covered (`None`: none are).
pub fn reshade_error(
    s: &Scene,
    modified: &Image,
    out: &Image,
    id: f32,
    env: Option<&ReflectionEnvironment>,
) -> ReshadeError {
    let range = environment_range();
    let views = s.views();
    type Px = (bool, f64, f64);
    let px: Vec<Px> = (0..s.width * s.height)
        .into_par_iter()
        .filter_map(|k| {
            let (x, y) = (k % s.width, k / s.width);
            if s.id.data[k] != id {
                return None;
            }
            let (n, m) = (s.normal.pixel(x, y), modified.pixel(x, y));
            if n == m {
                return None;
            }
            let m = Vec3::from_slice(m);
            let covered = env.is_some_and(|e| e.distance(reflect_view(m, views.at(x, y))) == 0.0);
            let truth = s.truth(x, y, m.as_dvec3());
            let rgb = |img: &Image| Vec3::from_slice(&img.pixel(x, y)[..3]).as_dvec3();
            let ours = (rgb(out) - truth).abs().max_element() / range;
            let nothing = (rgb(&s.beauty) - truth).abs().max_element() / range;
            Some((covered, ours, nothing))
        })
        .collect();
    let pick = |covered_only: bool, ours: bool| {
        ErrorStats::of(px.iter().filter(|p| !covered_only || p.0).map(|p| if ours { p.1 } else { p.2 }).collect())
    };
    ReshadeError {
        covered: pick(true, true),
        covered_unedited: pick(true, false),
        all: pick(false, true),
        all_unedited: pick(false, false),
    }
}

/// Rotation about x by `a` radians.
pub fn rot_x(a: f64) -> DMat3 {
    DMat3::from_rotation_x(a)
}
