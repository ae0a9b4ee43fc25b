//! Diffuse environments and caps of normals with known answers, shared by the QP hard-case
//! tests (`tests/numerics/qp_hard_cases.rs`) and the regularization calibration of
//! `benches/tunables.rs`.

// Each of the two crates that include this module uses part of it.
#![allow(dead_code)]

use glam::{DVec3, Vec3};
use shapecomp::core::sh;

/// The unit tests' generator (SplitMix64 in [-1, 1)), shared with the library's own tests.
#[path = "../../src/core/test_rng.rs"]
mod test_rng;
pub use test_rng::Rng;

/// Uniformly distributed unit directions from a generator.
pub trait Directions {
    fn dir(&mut self) -> DVec3;
}

impl Directions for Rng {
    fn dir(&mut self) -> DVec3 {
        loop {
            let v = DVec3::new(self.next(), self.next(), self.next());
            let l = v.length();
            if l > 0.1 && l <= 1.0 {
                return v / l;
            }
        }
    }
}

/// Order-2 diffuse environment (RGB SH coefficients) of a few directional lights.
pub fn environment() -> Vec<[f64; 3]> {
    let lights = [
        (DVec3::new(0.4, 0.8, 0.45), [2.0, 1.8, 1.5]),
        (DVec3::new(-0.7, 0.2, 0.4), [0.3, 0.5, 0.9]),
        (DVec3::new(0.1, -0.7, -0.7), [0.4, 0.3, 0.2]),
    ];
    sh::directional_lights_diffuse(&lights)
}

pub fn eval_env(env: &[[f64; 3]], n: DVec3) -> [f64; 3] {
    let mut y = [0.0; 9];
    sh::eval_basis(2, n, &mut y);
    [0, 1, 2].map(|c| (0..9).map(|i| env[i][c] * y[i]).sum())
}

/// Fibonacci directions over the sphere (for "values everywhere" checks).
pub fn sphere_dirs(n: usize) -> Vec<DVec3> {
    (0..n)
        .map(|k| {
            let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
            let phi = k as f64 * 2.399_963_229_728_653;
            let s = (1.0 - z * z).sqrt();
            DVec3::new(s * phi.cos(), s * phi.sin(), z)
        })
        .collect()
}

pub fn max_abs_over_sphere(fit: &shapecomp::core::sh::ShRgb) -> f32 {
    sphere_dirs(4000).iter().map(|d| fit.eval(d.as_vec3()).abs().max_element()).fold(0.0, f32::max)
}

/// Normals in a cap of half-angle `deg` (< 90°) around `axis`, values from the environment,
/// with ±`noise` relative deterministic "render noise" (what a path tracer leaves in D0).
pub fn cap_samples(deg: f64, axis: DVec3, n: usize, noise: f64) -> (Vec<Vec3>, Vec<[f32; 3]>) {
    let env = environment();
    let mut rng = Rng(5);
    let (u, v) = axis.any_orthonormal_pair();
    let t = deg.to_radians().tan();
    let mut normals = Vec::with_capacity(n);
    let mut shading = Vec::with_capacity(n);
    while normals.len() < n {
        let (a, b) = (rng.next(), rng.next());
        if a * a + b * b > 1.0 {
            continue;
        }
        let d = (axis + u * (a * t) + v * (b * t)).normalize();
        let s = eval_env(&env, d);
        let k = 1.0 + noise * rng.next();
        normals.push(d.as_vec3());
        shading.push(s.map(|x| (x * k) as f32));
    }
    (normals, shading)
}
