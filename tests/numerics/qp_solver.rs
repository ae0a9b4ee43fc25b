//! The QP solver against an independent reference, the screened envelope fit against the
//! dense solve, and the hard cases of docs/conventions.md (near-flat objects, a few pixels,
//! duplicate normals, HDR values, fireflies), through the public API only.

use glam::{DVec3, Vec3};
use shapecomp::core::diffuse::{fit_diffuse, DiffuseOptions};
use shapecomp::core::qp::{fit_upper_envelope, fit_upper_envelope_with_cells, solve_qp, EnvelopeOptions};
use shapecomp::core::sh;

use crate::caps::{cap_samples, environment, eval_env, max_abs_over_sphere, sphere_dirs, Directions, Rng};

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Hildreth's method (dual coordinate ascent), an independent slow reference.
fn hildreth(n: usize, g: &[f64], a: &[f64], c: &[f64], b: &[f64]) -> Vec<f64> {
    let m = b.len();
    // H = G⁻¹ by Gauss–Jordan.
    let mut aug = vec![0.0; n * 2 * n];
    for i in 0..n {
        for j in 0..n {
            aug[i * 2 * n + j] = g[i * n + j];
        }
        aug[i * 2 * n + n + i] = 1.0;
    }
    for col in 0..n {
        let p = aug[col * 2 * n + col];
        for j in 0..2 * n {
            aug[col * 2 * n + j] /= p;
        }
        for i in 0..n {
            if i != col {
                let f = aug[i * 2 * n + col];
                for j in 0..2 * n {
                    aug[i * 2 * n + j] -= f * aug[col * 2 * n + j];
                }
            }
        }
    }
    let h = |i: usize, j: usize| aug[i * 2 * n + n + j];
    let hc: Vec<Vec<f64>> =
        (0..m).map(|r| (0..n).map(|i| (0..n).map(|j| h(i, j) * c[r * n + j]).sum()).collect()).collect();
    let diag: Vec<f64> = (0..m).map(|r| dot(&c[r * n..(r + 1) * n], &hc[r])).collect();
    let mut x: Vec<f64> = (0..n).map(|i| (0..n).map(|j| h(i, j) * a[j]).sum()).collect();
    let mut lambda = vec![0.0; m];
    for _ in 0..200_000 {
        let mut change: f64 = 0.0;
        for r in 0..m {
            let s = dot(&c[r * n..(r + 1) * n], &x) - b[r];
            let new = (lambda[r] - s / diag[r]).max(0.0);
            let d = new - lambda[r];
            if d != 0.0 {
                for (xi, hi) in x.iter_mut().zip(&hc[r]) {
                    *xi += d * hi;
                }
                lambda[r] = new;
                change = change.max(d.abs());
            }
        }
        if change < 1e-15 {
            break;
        }
    }
    x
}

#[test]
fn goldfarb_idnani_matches_hildreth_reference() {
    for &n in &[4usize, 9, 16, 25] {
        for seed in 0..5u64 {
            let mut rng = Rng(seed * 977 + n as u64);
            let mm: Vec<f64> = (0..n * n).map(|_| rng.next()).collect();
            let mut g = vec![0.0; n * n];
            for i in 0..n {
                for j in 0..n {
                    g[i * n + j] = (0..n).map(|k| mm[k * n + i] * mm[k * n + j]).sum::<f64>();
                }
                g[i * n + i] += 0.5;
            }
            let a: Vec<f64> = (0..n).map(|_| 5.0 * rng.next()).collect();
            let m = 2 * n;
            let c: Vec<f64> = (0..m * n).map(|_| rng.next()).collect();
            let b: Vec<f64> = (0..m).map(|_| -0.5 * rng.next().abs()).collect(); // x = 0 is feasible
            let gi = solve_qp(&g, &a, &c, &b, 0.0).unwrap();
            let reference = hildreth(n, &g, &a, &c, &b);
            let scale = 1.0 + reference.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for (j, (x, r)) in gi.x.iter().zip(&reference).enumerate() {
                assert!((x - r).abs() < 1e-7 * scale, "n={n} seed={seed} j={j}: GI {x} vs Hildreth {r}");
            }
        }
    }
}

/// Rows: SH basis of random normals; targets: the environment, darkened at random.
fn envelope_problem(n_rows: usize, seed: u64) -> (Vec<f32>, Vec<Vec<f32>>, Vec<u32>) {
    let env = environment();
    let mut rng = Rng(seed);
    let mut design = Vec::with_capacity(n_rows * 9);
    let mut targets: Vec<Vec<f32>> = (0..3).map(|_| Vec::with_capacity(n_rows)).collect();
    let mut cells = Vec::with_capacity(n_rows);
    let mut y = [0.0; 9];
    for _ in 0..n_rows {
        let d = rng.dir();
        sh::eval_basis(2, d, &mut y);
        design.extend(y.iter().map(|v| *v as f32));
        let occ = if rng.next() > 0.3 { 1.0 } else { 0.4 + 0.3 * rng.next().abs() };
        let v = eval_env(&env, d);
        for c in 0..3 {
            targets[c].push((occ * v[c]) as f32);
        }
        cells.push(((d.x + 1.0) * 4.0) as u32 * 8 + ((d.y + 1.0) * 4.0) as u32 + if d.z < 0.0 { 64 } else { 0 });
    }
    (design, targets, cells)
}

#[test]
fn screened_envelope_equals_dense_solve_with_all_constraints() {
    let n_rows = 3000;
    let (design, targets, cells) = envelope_problem(n_rows, 7);
    let reg = [0.0, 1e-3, 1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2, 1e-2];
    let opts = EnvelopeOptions { tolerance: 1e-12, ..EnvelopeOptions::default() };
    let t: Vec<&[f32]> = targets.iter().map(|v| v.as_slice()).collect();
    let screened = fit_upper_envelope(&design, 9, &t, &reg, &opts).unwrap();
    let with_cells = fit_upper_envelope_with_cells(&design, 9, &t, &cells, &reg, &opts).unwrap();
    // Dense reference: f64 normal equations, all 3000 constraints at once.
    let a64: Vec<f64> = design.iter().map(|v| f64::from(*v)).collect();
    let mut g = vec![0.0; 81];
    for r in 0..n_rows {
        for i in 0..9 {
            for j in 0..9 {
                g[i * 9 + j] += a64[r * 9 + i] * a64[r * 9 + j];
            }
        }
    }
    for j in 0..9 {
        g[j * 9 + j] += reg[j];
    }
    for ch in 0..3 {
        let b: Vec<f64> = targets[ch].iter().map(|v| f64::from(*v)).collect();
        let atb: Vec<f64> = (0..9).map(|j| (0..n_rows).map(|r| a64[r * 9 + j] * b[r]).sum()).collect();
        let dense = solve_qp(&g, &atb, &a64, &b, 0.0).unwrap();
        let norm = dense.x.iter().map(|v| v * v).sum::<f64>().sqrt();
        for fit in [&screened[ch], &with_cells[ch]] {
            let diff = fit.coeffs.iter().zip(&dense.x).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
            // The screened Gram sums products in f32 within 64-row blocks: ~1e-7 relative.
            assert!(diff < 1e-6 * norm, "channel {ch}: max coefficient difference {diff:e} (|c| = {norm})");
            assert!(fit.max_violation <= fit.tolerance_abs, "{} > {}", fit.max_violation, fit.tolerance_abs);
            assert_eq!(fit.active_constraints, dense.active.len(), "channel {ch}");
        }
        assert!(dense.active.len() >= 3, "weak test: {} active", dense.active.len());
    }
}

#[test]
fn envelope_fit_is_bit_identical_whatever_the_thread_count() {
    let (design, targets, cells) = envelope_problem(40_000, 11);
    let t: Vec<&[f32]> = targets.iter().map(|v| v.as_slice()).collect();
    let reg = [0.0, 1e-2, 1e-2, 1e-2, 0.1, 0.1, 0.1, 0.1, 0.1];
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| fit_upper_envelope_with_cells(&design, 9, &t, &cells, &reg, &EnvelopeOptions::default()))
            .unwrap()
    };
    let one = run(1);
    for threads in [2, 3, 5] {
        assert_eq!(one, run(threads), "{threads} threads");
    }
}

#[test]
fn near_flat_object_needs_the_smoothness_regularizer() {
    // A near-flat object: every normal within 5° of one direction. Without regularization
    // the 9 order-2 harmonics are nearly dependent on the cap (the constant, z and 3z²−1
    // differ by O(θ⁴) terms), so the render noise decides the extrapolation.
    let (normals, shading) = cap_samples(2.0, DVec3::new(0.2, 0.3, 1.0).normalize(), 20_000, 1e-3);
    let data_max = shading.iter().map(|s| s[0].max(s[1]).max(s[2])).fold(0.0, f32::max);
    let free = DiffuseOptions { regularization: 0.0, ..DiffuseOptions::default() };
    let unregularized = match fit_diffuse(&normals, &shading, &free) {
        Ok(f) => max_abs_over_sphere(&f.sh) / data_max,
        Err(e) => {
            eprintln!("unregularized fit failed: {e}");
            f32::INFINITY
        }
    };
    let fit = fit_diffuse(&normals, &shading, &DiffuseOptions::default()).unwrap();
    let regularized = max_abs_over_sphere(&fit.sh) / data_max;
    eprintln!("near-flat 2°: max |D| over the sphere / data max: λ=0 → {unregularized:e}, default → {regularized}");
    assert!(unregularized > 20.0, "λ = 0 should explode or fail; got ratio {unregularized}");
    assert!(regularized < 2.0, "default regularization should stay bounded; got ratio {regularized}");
    assert!(fit.max_violation <= 1e-5 * data_max * 1.0001, "violation {}", fit.max_violation);
    // On the covered cap the regularized fit still follows the data (noise is ±0.1 %).
    for (n, s) in normals.iter().zip(&shading).step_by(97) {
        let d = fit.sh.eval(*n);
        for c in 0..3 {
            assert!((d[c] - s[c]).abs() < 0.01 * data_max, "cap residual {} at {n}", d[c] - s[c]);
        }
    }
}

#[test]
fn one_to_ten_pixels_stay_finite_and_bounded() {
    let env = environment();
    let mut rng = Rng(99);
    for n in 1..=10 {
        let normals: Vec<Vec3> = (0..n).map(|_| rng.dir().as_vec3()).collect();
        let shading: Vec<[f32; 3]> = normals.iter().map(|d| eval_env(&env, d.as_dvec3()).map(|x| x as f32)).collect();
        let data_max = shading.iter().map(|s| s[0].max(s[1]).max(s[2])).fold(0.0, f32::max);
        let fit = fit_diffuse(&normals, &shading, &DiffuseOptions::default()).unwrap();
        let ratio = max_abs_over_sphere(&fit.sh) / data_max;
        assert!(ratio.is_finite() && ratio < 5.0, "{n} pixels: max |D| / data max = {ratio}");
        for (d, s) in normals.iter().zip(&shading) {
            let v = fit.sh.eval(*d);
            for c in 0..3 {
                assert!(s[c] - v[c] <= 2e-5 * data_max, "{n} pixels: violation {}", s[c] - v[c]);
            }
        }
    }
    // One pixel: the smoothest environment through it is the constant.
    let fit = fit_diffuse(&[Vec3::Z], &[[0.5, 0.25, 1.0]], &DiffuseOptions::default()).unwrap();
    for d in sphere_dirs(50) {
        let v = fit.sh.eval(d.as_vec3());
        assert!((v - Vec3::new(0.5, 0.25, 1.0)).abs().max_element() < 1e-3, "{v} at {d}");
    }
}

#[test]
fn duplicate_normals_with_different_values_take_the_maximum() {
    // Every normal twice: once lit (the environment), once occluded (×0.5). The envelope is
    // the lit value: D_true is feasible and any lift above it raises both squared terms.
    let env = environment();
    let mut rng = Rng(3);
    let mut normals = Vec::new();
    let mut shading = Vec::new();
    for k in 0..5000 {
        let d = rng.dir();
        let d = DVec3::new(d.x, d.y, d.z.abs());
        let s = eval_env(&env, d).map(|x| x as f32);
        let dark = s.map(|x| 0.5 * x);
        normals.push(d.as_vec3());
        normals.push(d.as_vec3());
        // Alternate the order so "first" or "last" wins would both be wrong half the time.
        if k % 2 == 0 {
            shading.push(s);
            shading.push(dark);
        } else {
            shading.push(dark);
            shading.push(s);
        }
    }
    let fit = fit_diffuse(&normals, &shading, &DiffuseOptions { regularization: 0.0, ..Default::default() }).unwrap();
    let data_max = shading.iter().map(|s| s[0].max(s[1]).max(s[2])).fold(0.0, f32::max);
    for d in sphere_dirs(2000).into_iter().filter(|d| d.z > 0.0) {
        let want = eval_env(&env, d);
        let got = fit.sh.eval(d.as_vec3());
        for c in 0..3 {
            assert!(
                (f64::from(got[c]) - want[c]).abs() < 2e-5 * f64::from(data_max),
                "at {d}: {} vs {}",
                got[c],
                want[c]
            );
        }
    }
}

#[test]
fn hdr_values_up_to_1e4_scale_exactly() {
    let (normals, shading) = cap_samples(60.0, DVec3::Z, 20_000, 1e-3);
    let hdr: Vec<[f32; 3]> = shading.iter().map(|s| s.map(|x| x * 1e4)).collect();
    let a = fit_diffuse(&normals, &shading, &DiffuseOptions::default()).unwrap();
    let b = fit_diffuse(&normals, &hdr, &DiffuseOptions::default()).unwrap();
    let scale = a.sh.coeffs().iter().flatten().fold(0.0f32, |m, v| m.max(v.abs()));
    for (ca, cb) in a.sh.coeffs().iter().zip(b.sh.coeffs()) {
        for c in 0..3 {
            assert!(cb[c].is_finite());
            assert!((cb[c] / 1e4 - ca[c]).abs() < 1e-5 * scale, "{} vs {}", cb[c] / 1e4, ca[c]);
        }
    }
    assert!(b.max_violation <= 1e-5 * 1e4 * 4.0, "{}", b.max_violation);
}

#[test]
fn fireflies_among_noise_lift_the_envelope_only_around_them() {
    const FIREFLY: f32 = 3.0;
    // Hemisphere of normals, ±1 % noise, and 5 fireflies (3x their lit value) clustered
    // around one direction. The hard constraints force D ≥ each firefly, and order-2 SH
    // cannot make a narrow spike: the envelope rises by the firefly excess h around them
    // and the lift decays over ~60°. Asserted, against the fit of the same pixels without
    // fireflies: (1) the fireflies are covered; (2) over the covered hemisphere the lift
    // never exceeds 1.05 h; (3) 70–100° away it is below 0.3 h (measured: 1.006 h and 0.12 h).
    // Fireflies therefore must be removed upstream if the lift is unwanted.
    let env = environment();
    let mut rng = Rng(17);
    let mut normals = Vec::new();
    let mut shading = Vec::new();
    for _ in 0..50_000 {
        let d = rng.dir();
        let d = DVec3::new(d.x, d.y, d.z.abs());
        let noise = 1.0 + 0.01 * rng.next();
        normals.push(d.as_vec3());
        shading.push(eval_env(&env, d).map(|x| (x * noise) as f32));
    }
    let axis = DVec3::new(0.6, -0.3, 0.74).normalize();
    let mut clean_shading = shading.clone();
    let mut flies = Vec::new();
    for k in 0..5 {
        let i = 1000 + k * 7919;
        let d = (axis + 0.05 * DVec3::new(rng.next(), rng.next(), rng.next())).normalize();
        normals[i] = d.as_vec3();
        clean_shading[i] = eval_env(&env, d).map(|x| x as f32);
        shading[i] = clean_shading[i].map(|x| FIREFLY * x);
        flies.push((d, shading[i]));
    }
    let clean = fit_diffuse(&normals, &clean_shading, &DiffuseOptions::default()).unwrap();
    let fit = fit_diffuse(&normals, &shading, &DiffuseOptions::default()).unwrap();
    let data_max = shading.iter().map(|s| s[0].max(s[1]).max(s[2])).fold(0.0, f32::max);
    for (d, s) in &flies {
        let v = fit.sh.eval(d.as_vec3());
        for c in 0..3 {
            assert!(s[c] - v[c] <= 1e-5 * data_max * 1.01, "firefly not covered: {} vs {}", v[c], s[c]);
        }
    }
    let excess = flies.iter().map(|(d, s)| s[0] - clean.sh.eval(d.as_vec3())[0]).fold(0.0, f32::max);
    let (mut overall, mut band): (f32, f32) = (0.0, 0.0);
    for d in sphere_dirs(4000).into_iter().filter(|d| d.z > 0.0) {
        let dev = (fit.sh.eval(d.as_vec3()) - clean.sh.eval(d.as_vec3())).abs().max_element();
        assert!(dev.is_finite());
        overall = overall.max(dev);
        let angle = d.dot(axis).clamp(-1.0, 1.0).acos().to_degrees();
        if (70.0..=100.0).contains(&angle) {
            band = band.max(dev);
        }
    }
    eprintln!(
        "fireflies x{FIREFLY}: excess {excess}, max lift over the covered hemisphere {overall}, 70–100° away {band}"
    );
    assert!(overall <= 1.05 * excess, "the lift {overall} exceeds the firefly excess {excess}");
    assert!(band <= 0.3 * excess, "70–100° away the lift is {band} (excess {excess})");
}

#[test]
fn invalid_inputs_are_reported_not_panicked() {
    let mut normals = vec![Vec3::Z; 100];
    let shading = vec![[0.5f32; 3]; 100];
    normals[42] = Vec3::new(f32::NAN, 0.0, 1.0);
    let e = fit_diffuse(&normals, &shading, &DiffuseOptions::default()).unwrap_err();
    assert!(e.to_string().contains("row 42"), "{e}");
    let mut shading2 = vec![[0.5f32; 3]; 100];
    shading2[77][1] = f32::INFINITY;
    let e = fit_diffuse(&vec![Vec3::Z; 100], &shading2, &DiffuseOptions::default()).unwrap_err();
    assert!(e.to_string().contains("row 77"), "{e}");
    assert!(fit_diffuse(&[], &[], &DiffuseOptions::default()).is_err());
    assert!(fit_diffuse(&[Vec3::Z], &[], &DiffuseOptions::default()).is_err());
    assert!(fit_diffuse(&[Vec3::Z], &[[1.0; 3]], &DiffuseOptions { order: 5, ..Default::default() }).is_err());
    let t = [0.0f32; 4];
    assert!(fit_upper_envelope(&[0.0; 7], 2, &[&t], &[0.0; 2], &EnvelopeOptions::default()).is_err());
    assert!(fit_upper_envelope(&[0.0; 104], 26, &[&t], &[0.0; 26], &EnvelopeOptions::default()).is_err());
    assert!(fit_upper_envelope(&[0.0; 8], 2, &[&t, &t, &t, &t], &[0.0; 2], &EnvelopeOptions::default()).is_err());
    assert!(fit_upper_envelope(&[1.0; 8], 2, &[&t], &[-1.0, 0.0], &EnvelopeOptions::default()).is_err());
}
