//! MatCaps (thesis chapter 4): decomposing an 800×800 MatCap stage by stage, estimating a
//! region's material variance, and rendering a 1920×1080 normal buffer against a
//! memory-streaming floor (read the normals, write RGB) measured in the same run.
//!
//! Run: `cargo bench --bench matcap -- --bench`. Prints markdown rows for docs/matcap.md and
//! BENCHMARKS.md.

mod common;

use common::{machine, streaming_floor, time_ms, Rng};
use glam::{Quat, Vec3};
use shapecomp::core::image::Image;
use shapecomp::core::matcap::render::{
    decompose, prepare, render_tables, render_with, unedited, ComponentEdit, DecomposeOptions, Material, Modulation,
};
use shapecomp::core::matcap::separate::{exact_opening, separate, SeparateOptions};
use shapecomp::core::matcap::table::{Lookup, ShadingTable};
use shapecomp::core::matcap::unwarp::{matched_map_size, unwarp};
use shapecomp::core::matcap::variance::{find_roi, material_variance, Roi, VarianceOptions};
use shapecomp::core::matcap::{pixel_normal, MatCap};

const SIZE: usize = 800;
const W: usize = 1920;
const H: usize = 1080;

/// A painted-looking MatCap: a wrapped key light, a rim, a highlight, brush unevenness.
fn matcap(size: usize) -> MatCap {
    let key = Vec3::new(-0.5, 0.6, 0.65).normalize();
    let mut rng = Rng(3);
    let bumps: Vec<(Vec3, f32)> = (0..6)
        .map(|_| (Vec3::new(rng.next_f32() - 0.5, rng.next_f32() - 0.5, 1.0).normalize(), 0.05 * rng.next_f32()))
        .collect();
    let mut img = Image::filled(size, size, 3, 0.0);
    for y in 0..size {
        for x in 0..size {
            let Some(n) = pixel_normal(size, x, y) else { continue };
            let wrap = ((n.dot(key) + 0.3) / 1.3).clamp(0.0, 1.0).powf(1.4);
            let rim = (1.0 - n.z).powi(3);
            let r = 2.0 * n.z * n - Vec3::Z;
            let spot = (-(1.0 - r.dot(key)) / 0.012).exp();
            let brush: f32 = 1.0 + bumps.iter().map(|(c, a)| a * (-(1.0 - n.dot(*c)) / 0.05).exp()).sum::<f32>();
            let c = (Vec3::new(0.72, 0.38, 0.28) * (0.12 + 0.95 * wrap) + Vec3::new(0.1, 0.13, 0.18) * rim) * brush
                + Vec3::splat(0.45 * spot);
            img.data[(y * size + x) * 3..][..3].copy_from_slice(&c.min(Vec3::ONE).to_array());
        }
    }
    MatCap::new("matcap", &img).expect("a valid MatCap")
}

/// Camera-space normals of a frame: a grid of bumpy spheres over a tilted floor.
fn normals() -> Image {
    let mut img = Image::filled(W, H, 3, 0.0);
    for y in 0..H {
        for x in 0..W {
            let (u, v) = ((x % 240) as f32 / 120.0 - 1.0, (y % 240) as f32 / 120.0 - 1.0);
            let r2 = u * u + v * v;
            let n = if r2 < 1.0 {
                Vec3::new(u + 0.05 * (x as f32 * 0.3).sin(), -v, (1.0 - r2).sqrt()).normalize()
            } else {
                Vec3::new(0.0, 0.6, 0.8)
            };
            img.data[(y * W + x) * 3..][..3].copy_from_slice(&n.to_array());
        }
    }
    img
}

fn main() {
    println!("machine: {}", machine());
    let m = matcap(SIZE);
    let opts = DecomposeOptions::default();
    // `-- --bench render` times the renders alone.
    if !std::env::args().any(|a| a == "render") {
        decomposition(&m, &opts);
    }
    let d = decompose(&m, &opts).expect("decompose");
    let runs = 7;
    let normals = normals();
    let material = unedited(&d).expect("material");
    let rough = Material {
        low: material.low.clone(),
        high: prepare(&d.high, &ComponentEdit { variance_change: 0.02, ..Default::default() }, "high").expect("rough"),
    };
    let (t_prep, _) = time_ms(runs, || {
        prepare(&d.high, &ComponentEdit { variance_change: 0.02, ..Default::default() }, "high").expect("prepare");
    });
    let rotation = Quat::from_rotation_y(0.5);
    let none = Modulation::default();
    let exact = |m: &Material, r: Quat| render_with(normals.view(), None, &[(0.0, m)], r, &none, Lookup::Exact);
    let (exact_plain, _) = exact(&material, Quat::IDENTITY).expect("render");
    let (exact_edit, _) = exact(&rough, rotation).expect("render");
    let peak = exact_plain.data.iter().chain(&exact_edit.data).cloned().fold(0.0f32, f32::max);
    let sides = [256usize, 512, 1024, 2048];
    let tables: Vec<ShadingTable> =
        sides.iter().map(|&s| ShadingTable::build(&rough, rotation.inverse(), s, false)).collect();
    let mut floor_out = Image::filled(W, H, 3, 0.0);
    let (mut floor, mut ours, mut rotated) = (Vec::new(), Vec::new(), Vec::new());
    let mut looked: Vec<Vec<f64>> = vec![Vec::new(); sides.len()];
    let mut built: Vec<Vec<f64>> = vec![Vec::new(); sides.len()];
    for _ in 0..if common::full_run() { 5 } else { 1 } {
        floor.push(time_ms(3, || streaming_floor(&[&normals], &mut floor_out)).0);
        ours.push(time_ms(3, || drop(exact(&material, Quat::IDENTITY).expect("render"))).0);
        rotated.push(time_ms(3, || drop(exact(&rough, rotation).expect("render"))).0);
        for (k, t) in tables.iter().enumerate() {
            looked[k].push(time_ms(3, || drop(render_tables(normals.view(), None, &[(0.0, t)], &none))).0);
            built[k].push(time_ms(3, || drop(ShadingTable::build(&rough, rotation.inverse(), sides[k], false))).0);
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (f, o, r) = (median(&mut floor), median(&mut ours), median(&mut rotated));
    let mb = (W * H * 6 * 4) as f64 / 1e6;
    println!("| rougher high component: prepare (blur by 0.02 rad^2) | {t_prep:.1} |");
    println!();
    println!("| MatCap render ({W}x{H}) | median ms | GB/s | ratio to floor |");
    println!("|---|---:|---:|---:|");
    println!("| streaming floor (read 3 + write 3 floats/pixel) | {f:.2} | {:.1} | 1.00 |", mb / f);
    println!("| exact, no edit | {o:.2} | {:.1} | {:.2} |", mb / o, o / f);
    println!("| exact, lighting rotated, rougher | {r:.2} | {:.1} | {:.2} |", mb / r, r / f);
    println!();
    println!(
        "| shading table (lighting rotated, rougher) | build ms | render ms | ratio to floor | build + render / exact | \
         largest / mean error, % of the peak |"
    );
    println!("|---|---:|---:|---:|---:|---:|");
    for (k, t) in tables.iter().enumerate() {
        let (img, _) = render_tables(normals.view(), None, &[(0.0, t)], &none).expect("render");
        let diff = img.data.iter().zip(&exact_edit.data).map(|(a, b)| (a - b).abs());
        let (worst, sum) = diff.fold((0.0f32, 0.0f64), |(w, s), d| (w.max(d), s + f64::from(d)));
        let mean = sum / img.data.len() as f64;
        let (b, l) = (median(&mut built[k]), median(&mut looked[k]));
        println!(
            "| {side}² texels ({mb_t:.1} MB) | {b:.2} | {l:.2} | {:.2} | {:.2} | {:.3} / {:.4} |",
            l / f,
            (b + l) / r,
            100.0 * worst / peak,
            100.0 * mean / f64::from(peak),
            side = sides[k],
            mb_t = (sides[k] * sides[k] * 12) as f64 / 1e6,
        );
    }
}

/// The decomposition's steps, timed, and the separation grid's speed against error.
fn decomposition(m: &MatCap, opts: &DecomposeOptions) {
    let runs = 7;
    let (t_sep, _) = time_ms(runs, || {
        separate(m, &SeparateOptions::default()).expect("separate");
    });
    let parts = separate(m, &SeparateOptions::default()).expect("separate");
    let high = MatCap::new("high", &parts.high).expect("high");
    let vopts = VarianceOptions::default();
    let (t_roi, _) = time_ms(runs, || {
        find_roi(&high, 12, &vopts).expect("roi");
    });
    let roi = find_roi(&high, 12, &vopts).expect("roi");
    let manual = Roi { x0: roi.x0, y0: roi.y0, x1: (roi.x0 + 16).min(SIZE), y1: (roi.y0 + 16).min(SIZE) };
    let (t_est, _) = time_ms(runs, || {
        material_variance(&high, manual, &vopts).expect("estimate");
    });
    let (t_unwarp, _) = time_ms(runs, || {
        unwarp(&high, 1.0, matched_map_size(SIZE, 1.0)).expect("unwarp");
    });
    let (t_all, _) = time_ms(runs, || {
        decompose(m, opts).expect("decompose");
    });
    let d = decompose(m, opts).expect("decompose");
    println!("| MatCap step ({SIZE}x{SIZE}) | median ms |");
    println!("|---|---:|");
    println!("| low/high separation (opening on a {}-pixel grid) | {t_sep:.1} |", SeparateOptions::default().grid);
    println!("| automatic region of interest (high component) | {t_roi:.1} |");
    println!("| material variance of a 16x16 region | {t_est:.2} |");
    println!(
        "| unwarp of the high component at the MatCap's full resolution ({} texels/face) | {t_unwarp:.1} |",
        matched_map_size(SIZE, 1.0)
    );
    println!(
        "| whole decomposition (maps {} and {}, {} blind texels filled) | {t_all:.1} |",
        d.low.map.map.size(),
        d.high.map.map.size(),
        d.low.map.blind_texels + d.high.map.blind_texels
    );

    grid_sweep(m);
}

fn grid_sweep(big: &MatCap) {
    let small = matcap(160);
    let exact = exact_opening(&small);
    let peak = small.image().data.iter().cloned().fold(0.0f32, f32::max);
    println!();
    println!(
        "| separation grid | ms, 800² | largest error of low against the exact opening (160², share of the peak) |"
    );
    println!("|---:|---:|---:|");
    for grid in [32, 48, 64, 96, 128] {
        let opts = SeparateOptions { grid };
        let (t, _) = time_ms(5, || {
            separate(big, &opts).expect("separate");
        });
        let s = separate(&small, &opts).expect("separate");
        let mut worst = 0.0f32;
        for (i, (l, e)) in s.low.data.iter().zip(&exact.data).enumerate() {
            let (x, y) = ((i / 3) % 160, (i / 3) / 160);
            if pixel_normal(160, x, y).is_some() {
                worst = worst.max((l - e.min(small.image().data[i])).abs());
            }
        }
        println!("| {grid} | {t:.1} | {:.4} |", worst / peak);
    }
    println!();
}
