//! Speed against error of reflection hole filling, and the cost of the seam blur and of the
//! distance to known texels, for map sizes 128–2048.
//!
//! Scenes (RGB values of a smooth environment with some texture):
//! - *sphere*: the reflections of a mirror sphere — everything with `d.z > −0.55` known
//!   (the front face and a ring of the back one) except a few small occluded patches; the
//!   back face is mostly hole;
//! - *small object*: a 37°-wide cap near the view direction known (about 5 % of the
//!   directions), the rest one hole.
//!
//! The error is the largest difference of any texel component from a solve of the same
//! problem at tolerance 1e-7, relative to the largest known value. The solver's grids are
//! built once per size (timed separately as "setup"), as [`HoleFiller::shared`] does.
//!
//! Run: `cargo bench --bench holefill` (`HOLEFILL_SIZES=256,512` for some sizes only). Prints markdown tables for docs/speed.md (and the rows of BENCHMARKS.md).

mod common;

use common::{full_run, machine, time_ms, Fingerprint, Rng};
use glam::{Vec2, Vec3};
use shapecomp::core::reflection::confidence::distance_to_known;
use shapecomp::core::reflection::holefill::{HoleFillOptions, HoleFiller};
use shapecomp::core::reflection::regularize::{regularize, RegularizeOptions};
use shapecomp::core::reflection::{MapGeometry, SphereMap};
use std::time::Instant;

fn environment(d: Vec3) -> Vec3 {
    Vec3::new(
        0.5 + 0.5 * (3.0 * d.x + 1.0).sin() + 2.0 * (d.dot(Vec3::new(0.3, 0.8, 0.5).normalize()) - 0.9).max(0.0),
        0.4 + 0.3 * (2.0 * d.y).cos() * (5.0 * d.z).sin(),
        (0.8 * d.z).exp() * 0.5,
    )
}

struct Scene {
    values: SphereMap<Vec3>,
    positions: SphereMap<Vec2>,
    known: Vec<bool>,
}

fn scene(size: usize, small: bool) -> Scene {
    let g = MapGeometry::new(size).expect("bench sizes are supported");
    let mut rng = Rng(0x1234_5678_9abc_def1);
    let holes: Vec<(Vec3, f32)> = (0..12)
        .map(|_| {
            let d = Vec3::new(rng.next_f32() * 2.0 - 1.0, rng.next_f32() * 2.0 - 1.0, rng.next_f32() * 1.5 - 0.5);
            (d.normalize(), (0.05 + 0.1 * rng.next_f32()).cos())
        })
        .collect();
    let axis = Vec3::new(0.2, 0.3, 0.93).normalize();
    let mut values = SphereMap::<Vec3>::new(g);
    let mut positions = SphereMap::<Vec2>::new(g);
    let mut known = vec![false; g.len()];
    for (p, kp) in known.iter_mut().enumerate() {
        let (f, i, j) = g.texel(p);
        if !g.is_owned(i, j) {
            continue;
        }
        let d = g.texel_direction(f, i, j);
        let k = if small { d.dot(axis) > 0.9 } else { d.z > -0.55 && holes.iter().all(|&(c, r)| d.dot(c) < r) };
        if k {
            *kp = true;
            values.texels_mut()[p] = environment(d);
            // The pixel of a 1000-pixel mirror sphere that reflects d, with one part of the
            // map fed by a remote part of the image (a jump of 200 pixels).
            let n = (d + Vec3::Z).normalize_or(Vec3::X);
            let jump = if d.x > 0.4 && d.y > 0.0 { 200.0 } else { 0.0 };
            positions.texels_mut()[p] = Vec2::new(n.x, -n.y) * 500.0 + Vec2::new(500.0 + jump, 500.0);
        }
    }
    Scene { values, positions, known }
}

fn max_error(a: &SphereMap<Vec3>, b: &SphereMap<Vec3>, scale: f32) -> f32 {
    a.texels().iter().zip(b.texels()).fold(0.0f32, |m, (x, y)| m.max((*x - *y).abs().max_element())) / scale
}

fn main() {
    let full = full_run();
    // HOLEFILL_SIZES=256,512 restricts a full run to some sizes.
    let sizes: Vec<usize> = match std::env::var("HOLEFILL_SIZES") {
        Ok(list) if full => list.split(',').filter_map(|s| s.trim().parse().ok()).collect(),
        _ if full => vec![128, 256, 512, 1024, 2048],
        _ => vec![64],
    };
    let tolerances: &[f32] = if full { &[1e-2, 3e-3, 1e-3, 3e-4, 1e-4] } else { &[1e-3] };
    println!("machine: {}", machine());
    println!();
    println!(
        "| scene | size | unknown texels | setup ms | tolerance | fill ms (median) | V-cycles | error vs 1e-7 solve |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    let mut others = Vec::new();
    let mut distance_rows = Vec::new();
    for &size in &sizes {
        let g = MapGeometry::new(size).expect("bench sizes are supported");
        let t = Instant::now();
        let filler = HoleFiller::new(&g);
        let setup = t.elapsed().as_secs_f64() * 1e3;
        let runs = if size >= 1024 { 3 } else { 7 };
        for small in [false, true] {
            let name = if small { "small object (5 %)" } else { "sphere" };
            let sc = scene(size, small);
            let scale = sc.values.texels().iter().fold(0.0f32, |m, v| m.max(v.abs().max_element()));
            let mut reference = sc.values.clone();
            let tight = HoleFillOptions { tolerance: 1e-7, max_iterations: 200 };
            filler.fill(&mut reference, &sc.known, &tight).expect("reference fill");
            for &tolerance in tolerances {
                let opts = HoleFillOptions { tolerance, ..HoleFillOptions::default() };
                let mut m = sc.values.clone();
                let mut report = None;
                let (ms, _) = time_ms(runs, || report = Some(filler.fill(&mut m, &sc.known, &opts).expect("fill")));
                let report = report.expect("fill ran");
                let err = max_error(&m, &reference, scale);
                println!(
                    "| {name} | {size} | {} | {setup:.1} | {tolerance:.0e} | {ms:.2} | {} | {err:.1e} |",
                    report.unknowns, report.iterations
                );
            }
            if !small {
                let mut filled = reference.clone();
                let ro = RegularizeOptions::default();
                let mut blurred = 0;
                let (reg_ms, _) = time_ms(runs, || {
                    filled.texels_mut().copy_from_slice(reference.texels());
                    blurred =
                        regularize(&mut filled, &sc.positions, &sc.known, &ro).expect("regularize").blurred_texels;
                });
                others.push((size, reg_ms, blurred));
            }
            let mut distances = None;
            let (ms, _) = time_ms(runs, || distances = Some(distance_to_known(&g, &sc.known)));
            let mut fingerprint = Fingerprint::new();
            fingerprint.add_f32s(distances.expect("timed").texels());
            distance_rows.push((size, name, sc.known.iter().filter(|&&k| !k).count(), ms, fingerprint.0));
        }
    }
    println!();
    println!("| size (sphere scene) | regularize ms (median) | blurred texels |");
    println!("|---:|---:|---:|");
    for (size, reg_ms, blurred) in others {
        println!("| {size} | {reg_ms:.2} | {blurred} |");
    }
    println!();
    println!("| size | scene | texels not known | distance_to_known ms (median) | fingerprint of the distances |");
    println!("|---:|---|---:|---:|---|");
    for (size, name, unknown, ms, fingerprint) in distance_rows {
        println!("| {size} | {name} | {unknown} | {ms:.2} | {fingerprint:016x} |");
    }
}
