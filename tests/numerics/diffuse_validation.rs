//! Validation of the diffuse reconstruction in the spirit of thesis figure 5.6: a known
//! order-2 environment (three directional lights convolved with the clamped cosine) shades
//! known shapes with distant lighting and no occlusion; the reconstruction must return the
//! environment. Then synthetic occlusion: the QP residuals stay ≤ tolerance where plain
//! least squares has clearly positive ones. Public API only.

use glam::{DVec3, Vec3};
use shapecomp::core::diffuse::{fit_diffuse, fit_least_squares, DiffuseFit, DiffuseOptions};
use shapecomp::core::sh;

const RES: usize = 256;

/// Diffuse environment of a white Lambertian surface (E/π) lit by three directional lights.
fn environment() -> Vec<[f64; 3]> {
    let lights = [
        (DVec3::new(0.5, 0.7, 0.6), [3.0, 2.8, 2.5]),
        (DVec3::new(-0.8, 0.1, 0.3), [0.4, 0.6, 1.0]),
        (DVec3::new(0.0, -0.6, -0.8), [0.5, 0.3, 0.2]),
    ];
    sh::directional_lights_diffuse(&lights)
}

fn eval_env(env: &[[f64; 3]], n: DVec3) -> [f64; 3] {
    let mut y = [0.0; 9];
    sh::eval_basis(2, n, &mut y);
    [0, 1, 2].map(|c| (0..9).map(|i| env[i][c] * y[i]).sum())
}

/// A sphere of radius 1 seen by an orthographic camera along −z on a RES² grid over
/// [-1, 1]²: one ray per pixel centre, the visible hemisphere's normals.
/// Returns (pixel index, normal) for the pixels the sphere covers.
fn sphere() -> Vec<(usize, DVec3)> {
    let mut out = Vec::new();
    for py in 0..RES {
        for px in 0..RES {
            let x = (px as f64 + 0.5) / RES as f64 * 2.0 - 1.0;
            let y = 1.0 - (py as f64 + 0.5) / RES as f64 * 2.0;
            let r2 = x * x + y * y;
            if r2 < 1.0 {
                out.push((py * RES + px, DVec3::new(x, y, (1.0 - r2).sqrt())));
            }
        }
    }
    out
}

/// A bumpy heightfield z = h(x, y) (non-convex: bumps and dips) seen from above by an
/// orthographic camera: every pixel's ray hits the surface at (x, y, h(x, y)) — a
/// heightfield has no self-occlusion along its own axis — and the normal is the analytic
/// (−h_x, −h_y, 1)/‖·‖. The surface is tilted toward +x by a linear term so that its normals
/// are off-centre. Slopes reach ~60°.
fn heightfield() -> Vec<(usize, DVec3)> {
    let (a, f) = (0.35, 5.0);
    let mut out = Vec::new();
    for py in 0..RES {
        for px in 0..RES {
            let x = (px as f64 + 0.5) / RES as f64 * 2.0 - 1.0;
            let y = 1.0 - (py as f64 + 0.5) / RES as f64 * 2.0;
            // h = a sin(f x) cos(f y) + 0.3 x + 0.2 x y
            let hx = a * f * (f * x).cos() * (f * y).cos() + 0.3 + 0.2 * y;
            let hy = -a * f * (f * x).sin() * (f * y).sin() + 0.2 * x;
            out.push((py * RES + px, DVec3::new(-hx, -hy, 1.0).normalize()));
        }
    }
    out
}

fn shade(env: &[[f64; 3]], pixels: &[(usize, DVec3)], occlusion: impl Fn(usize) -> f64) -> (Vec<Vec3>, Vec<[f32; 3]>) {
    pixels.iter().map(|&(p, n)| (n.as_vec3(), eval_env(env, n).map(|v| (occlusion(p) * v) as f32))).unzip()
}

/// Largest |coefficient error| relative to the largest true coefficient.
fn coeff_error(env: &[[f64; 3]], fit: &DiffuseFit) -> f64 {
    let scale = env.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    fit.sh
        .coeffs()
        .iter()
        .zip(env)
        .flat_map(|(g, t)| (0..3).map(move |c| (f64::from(g[c]) - t[c]).abs()))
        .fold(0.0, f64::max)
        / scale
}

/// Largest |D_fit(n) − D_true(n)| over the given normals, relative to the largest true value.
fn value_error(env: &[[f64; 3]], fit: &DiffuseFit, normals: &[Vec3]) -> f64 {
    let scale = normals.iter().map(|n| eval_env(env, n.as_dvec3())[0].abs()).fold(0.0, f64::max);
    normals
        .iter()
        .map(|n| {
            let t = eval_env(env, n.as_dvec3());
            let g = fit.sh.eval(*n);
            (0..3).map(|c| (f64::from(g[c]) - t[c]).abs()).fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
        / scale
}

/// Largest residual D0 − D(n) (f32 evaluation of the fitted environment, as recompositing does).
fn max_residual(fit: &DiffuseFit, normals: &[Vec3], shading: &[[f32; 3]]) -> f32 {
    normals
        .iter()
        .zip(shading)
        .map(|(n, s)| {
            let d = fit.sh.eval(*n);
            (s[0] - d[0]).max(s[1] - d[1]).max(s[2] - d[2])
        })
        .fold(f32::NEG_INFINITY, f32::max)
}

/// Pure QP (no regularization): the exactness of the method itself.
fn exact() -> DiffuseOptions {
    DiffuseOptions { regularization: 0.0, ..DiffuseOptions::default() }
}

#[test]
fn sphere_without_occlusion_recovers_the_environment() {
    let env = environment();
    let (normals, shading) = shade(&env, &sphere(), |_| 1.0);
    assert!(normals.len() > 50_000);
    let fit = fit_diffuse(&normals, &shading, &exact()).unwrap();
    let (ce, ve) = (coeff_error(&env, &fit), value_error(&env, &fit, &normals));
    eprintln!("sphere, λ=0: coefficients {ce:.2e}, values {ve:.2e}");
    assert!(ce < 1e-4 && ve < 1e-4, "coefficients {ce:e}, values {ve:e}");
    // The default (regularized) fit stays within its measured bias.
    let fit = fit_diffuse(&normals, &shading, &DiffuseOptions::default()).unwrap();
    let (ce, ve) = (coeff_error(&env, &fit), value_error(&env, &fit, &normals));
    eprintln!("sphere, default λ: coefficients {ce:.2e}, values {ve:.2e}");
    // Measured: 1.0e-5 and 2.0e-6 (the regularization bias at λ = 1e-6).
    assert!(ce < 1e-4 && ve < 1e-4, "coefficients {ce:e}, values {ve:e}");
}

#[test]
fn bumpy_heightfield_without_occlusion_recovers_the_environment() {
    let env = environment();
    let (normals, shading) = shade(&env, &heightfield(), |_| 1.0);
    let fit = fit_diffuse(&normals, &shading, &exact()).unwrap();
    let (ce, ve) = (coeff_error(&env, &fit), value_error(&env, &fit, &normals));
    eprintln!("heightfield, λ=0: coefficients {ce:.2e}, values {ve:.2e}");
    assert!(ce < 1e-4 && ve < 1e-4, "coefficients {ce:e}, values {ve:e}");
    let fit = fit_diffuse(&normals, &shading, &DiffuseOptions::default()).unwrap();
    let (ce, ve) = (coeff_error(&env, &fit), value_error(&env, &fit, &normals));
    eprintln!("heightfield, default λ: coefficients {ce:.2e}, values {ve:.2e}");
    // Measured: 1.7e-4 and 3.9e-6 — its normals cover a ~60° cap, so the regularizer moves
    // the coefficients (mostly the extrapolated part) more than on the sphere.
    assert!(ce < 5e-4 && ve < 1e-4, "coefficients {ce:e}, values {ve:e}");
}

/// Occlusion factor of a pixel: three discs of the image darkened by 0.3, 0.5 and 0.7.
fn occlusion(p: usize) -> f64 {
    let (x, y) = ((p % RES) as f64, (p / RES) as f64);
    let discs = [(70.0, 90.0, 40.0, 0.3), (170.0, 160.0, 50.0, 0.5), (120.0, 60.0, 25.0, 0.7)];
    discs.iter().filter(|(cx, cy, r, _)| (x - cx).powi(2) + (y - cy).powi(2) < r * r).map(|d| d.3).product()
}

fn occluded_case(name: &str, pixels: &[(usize, DVec3)], recovery_bound: f64) {
    let env = environment();
    let (normals, shading) = shade(&env, pixels, occlusion);
    let darkened = pixels.iter().filter(|(p, _)| occlusion(*p) < 1.0).count();
    assert!(darkened > normals.len() / 10, "weak test: {darkened} darkened pixels");
    let opts = DiffuseOptions::default();
    let qp = fit_diffuse(&normals, &shading, &opts).unwrap();
    let ls = fit_least_squares(&normals, &shading, &opts).unwrap();
    let data_max = shading.iter().map(|s| s[0].max(s[1]).max(s[2])).fold(0.0, f32::max);
    let (qp_res, ls_res) = (max_residual(&qp, &normals, &shading), max_residual(&ls, &normals, &shading));
    let (ce, ve) = (coeff_error(&env, &qp), value_error(&env, &qp, &normals));
    eprintln!(
        "{name} occluded: max residual QP {:.2e}, LS {:.2e} (data max {data_max}); QP vs unoccluded environment: \
         coefficients {ce:.2e}, values {ve:.2e}; active {:?}, scans {}",
        qp_res / data_max,
        ls_res / data_max,
        qp.active_constraints,
        qp.outer_iterations
    );
    // QP: residuals ≤ tolerance (relative 1e-5 of the channel maximum, plus the f32
    // rounding of evaluating the stored f32 coefficients).
    assert!(qp_res <= (opts.tolerance as f32 + 1e-6) * data_max, "QP residual {qp_res}");
    assert!(qp.max_violation <= opts.tolerance as f32 * data_max);
    // LS: clearly positive residuals (it averages lit and occluded pixels).
    assert!(ls_res > 0.02 * data_max, "LS residual {ls_res} should be clearly positive");
    // The QP still recovers the unoccluded environment on the covered directions.
    assert!(ve < recovery_bound, "{name}: value error {ve:e} ≥ {recovery_bound}");
}

#[test]
fn sphere_with_occlusion_qp_residuals_are_non_positive_and_ls_are_not() {
    // Measured 2.0e-2: sphere normals are seen once each, so where a disc darkens them the
    // envelope is free to sag toward the occluded values, within what order 2 allows.
    occluded_case("sphere", &sphere(), 0.05);
}

#[test]
fn heightfield_with_occlusion_qp_residuals_are_non_positive_and_ls_are_not() {
    // Measured 2.7e-7: the periodic bumps show every normal again outside the discs.
    occluded_case("heightfield", &heightfield(), 1e-5);
}
