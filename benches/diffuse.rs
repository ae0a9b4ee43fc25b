//! Diffuse fit on a 1080p-sized object: `cargo bench --bench diffuse` (harness = false).
//!
//! The object fills a 1920×1080 frame (2,073,600 pixels): a bumpy blob whose normals cover
//! most of the front hemisphere, shaded by an order-2 irradiance environment (three
//! directional lights convolved with the clamped cosine) and darkened by synthetic
//! occlusion (discs ×0.3–0.7) so that constraints are active. Beside each fit the table
//! gives the time of one plain parallel pass that reads the same normals and shading — the
//! memory floor of one pass over the inputs.
//!
//! The last row is the same QP through the generic row interface (SH basis rows filled per
//! block, f64 basis-product Gram and f64 scan): the kernels `fit_diffuse` used before the
//! quadratic (moment) kernels, as a baseline measured in the same run.
//!
//! Prints markdown table rows.

use glam::{DVec3, Vec3};
use rayon::prelude::*;
use shapecomp::core::diffuse::{fit_diffuse, fit_least_squares, regularizer, DiffuseOptions};
use shapecomp::core::qp::{self, Block, EnvelopeOptions, EnvelopeRows};
use shapecomp::core::sh;
use std::time::Instant;

const W: usize = 1920;
const H: usize = 1080;
const RUNS: usize = 15;

fn scene() -> (Vec<Vec3>, Vec<[f32; 3]>) {
    let env = sh::directional_lights_diffuse(&[
        (DVec3::new(0.5, 0.7, 0.6), [3.0, 2.8, 2.5]),
        (DVec3::new(-0.8, 0.1, 0.3), [0.4, 0.6, 1.0]),
        (DVec3::new(0.0, -0.6, -0.8), [0.5, 0.3, 0.2]),
    ]);
    let discs = [(400.0, 300.0, 150.0, 0.3), (1300.0, 700.0, 220.0, 0.5), (1600.0, 200.0, 120.0, 0.7)];
    let (normals, shading): (Vec<Vec3>, Vec<[f32; 3]>) = (0..W * H)
        .into_par_iter()
        .map(|p| {
            let (px, py) = ((p % W) as f64 + 0.5, (p / W) as f64 + 0.5);
            let u = (px / W as f64 * 2.0 - 1.0) * 0.95;
            let v = (1.0 - py / H as f64 * 2.0) * 0.95 * H as f64 / W as f64 * 1.6;
            let bump = 0.15 * (u * 9.0).sin() * (v * 7.0).cos();
            let n = DVec3::new(u + bump, v - bump, (1.0 - (u * u + v * v).min(0.99)).sqrt()).normalize();
            let mut yy = [0.0; 9];
            sh::eval_basis(2, n, &mut yy);
            let mut occ = 1.0;
            for (cx, cy, r, k) in discs {
                if (px - cx).powi(2) + (py - cy).powi(2) < r * r {
                    occ *= k;
                }
            }
            let s = [0, 1, 2].map(|c| (occ * (0..9).map(|i| env[i][c] * yy[i]).sum::<f64>()) as f32);
            (n.as_vec3(), s)
        })
        .unzip();
    (normals, shading)
}

/// CPU time of the whole process (all threads) in ms, from /proc/self/stat (utime + stime,
/// clock ticks of 10 ms: Linux's USER_HZ). `None` where /proc is unavailable. On a shared
/// machine this is the contention-proof figure: wall time includes waiting for the CPU.
fn cpu_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks * 10.0)
}

fn stats(mut t: Vec<f64>) -> (f64, f64) {
    t.sort_by(f64::total_cmp);
    (t[t.len() / 2], t[0])
}

/// (median ms, min ms, mean CPU ms per run over all threads, last result), after 2 warm-ups.
fn time<T>(mut f: impl FnMut() -> T) -> (f64, f64, f64, T) {
    // Under `cargo test` (no `--bench` argument) one run checks that the bench works.
    let runs = if std::env::args().any(|a| a == "--bench") { RUNS } else { 1 };
    for _ in 0..2 * usize::from(runs > 1) {
        std::hint::black_box(f());
    }
    let cpu0 = cpu_ms();
    let mut times = Vec::with_capacity(runs);
    let mut run = || {
        let t0 = Instant::now();
        let r = std::hint::black_box(f());
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        r
    };
    let mut r = run();
    for _ in 1..runs {
        r = run();
    }
    let cpu = match (cpu0, cpu_ms()) {
        (Some(a), Some(b)) => (b - a) / runs as f64,
        _ => f64::NAN,
    };
    let (med, min) = stats(times);
    (med, min, cpu, r)
}

/// Order-2 SH rows through the generic interface: basis values filled per block (`f32`
/// basis, as `f64`), cells from a 16×16 grid over the normals' (x, y) per hemisphere.
struct BasisRows<'a> {
    normals: &'a [Vec3],
    shading: &'a [[f32; 3]],
}

impl EnvelopeRows for BasisRows<'_> {
    fn rows(&self) -> usize {
        self.normals.len()
    }
    fn cols(&self) -> usize {
        9
    }
    fn targets(&self) -> usize {
        3
    }
    fn fill_block(&self, start: usize, len: usize, block: &mut Block) {
        for r in 0..len {
            let y = sh::basis2_f32(self.normals[start + r]);
            for (col, v) in block.basis.iter_mut().zip(y) {
                col[r] = f64::from(v);
            }
            for c in 0..3 {
                block.targets[c][r] = f64::from(self.shading[start + r][c]);
            }
        }
    }
    fn cell(&self, row: usize) -> u32 {
        let n = self.normals[row];
        let ix = (((n.x * 0.5 + 0.5) * 16.0) as u32).min(15);
        let iy = (((n.y * 0.5 + 0.5) * 16.0) as u32).min(15);
        (u32::from(n.z < 0.0) * 16 + iy) * 16 + ix
    }
}

/// One parallel pass reading every normal and shading sample (fixed chunks like the fit).
fn floor_pass(normals: &[Vec3], shading: &[[f32; 3]]) -> f32 {
    normals
        .par_chunks(8192)
        .zip(shading.par_chunks(8192))
        .map(|(n, s)| n.iter().zip(s).map(|(n, s)| n.x + n.y + n.z + s[0] + s[1] + s[2]).sum::<f32>())
        .sum()
}

fn main() {
    let (normals, shading) = scene();
    let opts = DiffuseOptions::default();
    println!("threads: {}, pixels: {}", rayon::current_num_threads(), normals.len());
    println!();
    println!(
        "| fit | pixels | ms median | ms min | CPU ms/run | outer iterations | active constraints (r,g,b) \
         | max violation | floor pass ms median | floor ms min |"
    );
    println!("| --- | ---: | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: |");
    let basis_rows = BasisRows { normals: &normals, shading: &shading };
    let reg = regularizer(opts.order, normals.len(), opts.regularization);
    let eopts = EnvelopeOptions { tolerance: opts.tolerance, ..EnvelopeOptions::default() };
    for (name, which) in [("QP (fit_diffuse)", 0), ("least squares", 1), ("QP, generic basis-row kernels (before)", 2)]
    {
        let (med, min, cpu, fit) = time(|| match which {
            0 => fit_diffuse(&normals, &shading, &opts)
                .map(|f| (f.outer_iterations, f.active_constraints, f.max_violation)),
            1 => fit_least_squares(&normals, &shading, &opts)
                .map(|f| (f.outer_iterations, f.active_constraints, f.max_violation)),
            _ => qp::fit_upper_envelope_rows(&basis_rows, &reg, &eopts).map(|f| {
                (
                    f.iter().map(|c| c.outer_iterations).max().unwrap_or(0),
                    [0, 1, 2].map(|c| f[c].active_constraints),
                    f.iter().map(|c| c.max_violation).fold(f64::NEG_INFINITY, f64::max) as f32,
                )
            }),
        });
        let (fmed, fmin, _, _) = time(|| floor_pass(&normals, &shading));
        match fit {
            Ok((outer, active, maxv)) => println!(
                "| {name} | {} | {med:.2} | {min:.2} | {cpu:.1} | {outer} | {active:?} | {maxv:.2e} | {fmed:.2} | {fmin:.2} |",
                normals.len()
            ),
            Err(e) => println!("| {name} | {} | failed: {e} | | | | | | {fmed:.2} | {fmin:.2} |", normals.len()),
        }
    }
}
