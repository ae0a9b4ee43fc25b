//! Speed against error of the diffuse fit's tunables, in one run: SH order (1–4) and the
//! smoothness regularization λ, on two objects lit by a known environment.
//!
//! The environment is band-limited to order 2 (three directional lights convolved with the
//! clamped cosine), so order 2 can represent it exactly; the error is the largest absolute
//! difference between the fitted D and the true one, relative to the true maximum, over the
//! directions the object covers and over the whole sphere (extrapolation). Objects: a
//! 512×512 orthographic sphere with three occluding discs (a well-covered object) and a
//! 40°-wide cap of normals (a near-flat one).
//!
//! A second table calibrates λ where it matters most: caps of normals 2°–80° in half-angle
//! with 0, ±0.1 % and ±1 % render noise, the largest |D| over the whole sphere relative to
//! the data maximum (how far the fit extrapolates) and the largest error over the sphere
//! against the true environment, per λ, with the fit time.
//!
//! Run: `cargo bench --bench tunables`. Prints markdown tables for docs/accuracy.md.

#[path = "../tests/numerics/caps.rs"]
mod caps;
mod common;

use common::{machine, time_ms};
use glam::{DVec3, Vec3};
use shapecomp::core::diffuse::{fit_diffuse, DiffuseOptions};
use shapecomp::core::sh::{self, ShRgb};

fn environment() -> ShRgb {
    let lights = [
        (DVec3::new(0.5, 0.7, 0.6).normalize(), [3.0, 2.8, 2.5]),
        (DVec3::new(-0.8, 0.1, 0.3).normalize(), [0.4, 0.6, 1.0]),
        (DVec3::new(0.0, -0.6, -0.8).normalize(), [0.5, 0.3, 0.2]),
    ];
    let env = sh::directional_lights_diffuse(&lights);
    let channel = |c: usize| env.iter().map(|v| v[c]).collect::<Vec<f64>>();
    ShRgb::from_channels(2, [&channel(0), &channel(1), &channel(2)]).expect("order-2 coefficients")
}

/// Normals and occluded shading of an orthographic view of the unit sphere, restricted to
/// normals within `cap_deg` of the view direction.
fn object(env: &ShRgb, size: usize, cap_deg: f32) -> (Vec<Vec3>, Vec<[f32; 3]>) {
    let cos_cap = cap_deg.to_radians().cos();
    let discs = [(0.3, 0.25, 0.15, 0.3), (0.7, 0.65, 0.2, 0.5)];
    let mut normals = Vec::new();
    let mut shading = Vec::new();
    for j in 0..size {
        for i in 0..size {
            let (fx, fy) = ((i as f32 + 0.5) / size as f32, (j as f32 + 0.5) / size as f32);
            let (u, v) = (fx * 2.0 - 1.0, 1.0 - fy * 2.0);
            let d = 1.0 - u * u - v * v;
            if d <= 0.0 {
                continue;
            }
            let n = Vec3::new(u, v, d.sqrt());
            if n.z < cos_cap {
                continue;
            }
            let mut occ = 1.0;
            for (cx, cy, r, k) in discs {
                if (fx - cx).powi(2) + (fy - cy).powi(2) < r * r {
                    occ = k;
                }
            }
            normals.push(n);
            shading.push((env.eval(n) * occ).to_array());
        }
    }
    (normals, shading)
}

/// Largest |D_fit − D_true| relative to the true maximum, over `dirs`.
fn max_error(fit: &ShRgb, truth: &ShRgb, dirs: &[Vec3]) -> f64 {
    let (mut err, mut peak) = (0.0f64, 0.0f64);
    for &d in dirs {
        let (f, t) = (fit.eval(d), truth.eval(d));
        err = err.max(f64::from((f - t).abs().max_element()));
        peak = peak.max(f64::from(t.abs().max_element()));
    }
    err / peak.max(1e-30)
}

fn sphere_directions(n: usize) -> Vec<Vec3> {
    // A Fibonacci lattice: near-uniform directions over the whole sphere.
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - z * z).sqrt();
            let phi = golden * i as f32;
            Vec3::new(r * phi.cos(), r * phi.sin(), z)
        })
        .collect()
}

/// The calibration behind the default λ (see the module documentation).
fn calibrate_regularization() {
    let env = caps::environment();
    let lambdas = [0.0, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2];
    println!("\n### Extrapolation and error on caps of normals, per λ (max |D| / data max, error / data max)\n");
    println!("| cap | noise | fit ms (median over λ) | {} |", lambdas.map(|l| format!("λ = {l:.0e}")).join(" | "));
    println!("|---:|---:|---:|{}", "---:|".repeat(lambdas.len()));
    for deg in [2.0, 5.0, 10.0, 20.0, 45.0, 80.0] {
        for noise in [0.0, 1e-3, 1e-2] {
            let (normals, shading) = caps::cap_samples(deg, DVec3::new(0.2, 0.3, 1.0).normalize(), 20_000, noise);
            let data_max = shading.iter().map(|s| s[0].max(s[1]).max(s[2])).fold(0.0, f32::max);
            let mut times = Vec::new();
            let cells: Vec<String> = lambdas
                .iter()
                .map(|&l| {
                    let opts = DiffuseOptions { regularization: l, ..Default::default() };
                    let mut fit = None;
                    times.push(time_ms(5, || fit = Some(fit_diffuse(&normals, &shading, &opts))).0);
                    match fit.expect("fit ran") {
                        Ok(f) => {
                            let err = caps::sphere_dirs(2000)
                                .iter()
                                .map(|d| {
                                    let t = caps::eval_env(&env, *d);
                                    let v = f.sh.eval(d.as_vec3());
                                    (0..3).map(|c| (f64::from(v[c]) - t[c]).abs()).fold(0.0, f64::max)
                                })
                                .fold(0.0, f64::max);
                            let extrapolation = caps::max_abs_over_sphere(&f.sh) / data_max;
                            format!("{extrapolation:.3} / {:.1e}", err / f64::from(data_max))
                        }
                        Err(e) => format!("fails: {e}"),
                    }
                })
                .collect();
            times.sort_by(f64::total_cmp);
            println!("| {deg}° | {noise:.0e} | {:.2} | {} |", times[times.len() / 2], cells.join(" | "));
        }
    }
}

fn main() {
    let env = environment();
    let all = sphere_directions(20_000);
    println!("machine: {}", machine());
    println!("| object | pixels | SH order | λ | fit ms (median) | error, covered directions | error, whole sphere |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for (name, cap) in [("sphere with occluders", 90.0), ("40° cap (near-flat)", 20.0)] {
        let (normals, shading) = object(&env, 512, cap);
        for order in 1..=4 {
            for lambda in [1e-7, 1e-6, 1e-5, 1e-4] {
                let opts = DiffuseOptions { order, regularization: lambda, ..DiffuseOptions::default() };
                let mut fit = None;
                let (ms, _) = time_ms(5, || fit = Some(fit_diffuse(&normals, &shading, &opts).expect("fit")));
                let sh = fit.expect("fit ran").sh;
                let covered = max_error(&sh, &env, &normals);
                let whole = max_error(&sh, &env, &all);
                println!(
                    "| {name} | {} | {order} | {lambda:.0e} | {ms:.2} | {covered:.2e} | {whole:.2e} |",
                    normals.len()
                );
            }
        }
    }
    calibrate_regularization();
}
