//! Recompositing a 1920×1080 frame with 10 objects, against a memory-streaming floor that
//! reads the same input bytes and writes the same output bytes, measured in the same run.
//!
//! Run: `cargo bench --bench recomposite`. Prints markdown table rows for docs/speed.md (and the rows of BENCHMARKS.md).

mod common;

use common::{machine, streaming_floor, time_ms, Rng};
use glam::Vec3;
use shapecomp::core::diffuse::sun::DirectionalLight;
use shapecomp::core::environments::{Environments, FitStats, ObjectEnvironment};
use shapecomp::core::frame::{FrameInputs, NormalSpace, ShadingInput};
use shapecomp::core::image::Image;
use shapecomp::core::recomposite::{recomposite, RecompositeParams};
use shapecomp::core::reflection::view_angle::AngleCurve;
use shapecomp::core::sh::ShRgb;

const W: usize = 1920;
const H: usize = 1080;
const OBJECTS: usize = 10;

struct Passes {
    beauty: Image,
    diffuse_light: Image,
    diffuse_color: Image,
    glossy_light: Image,
    glossy_color: Image,
    normal: Image,
    modified: Image,
    id: Image,
    ao: Image,
    refl_occ: Image,
    alpha: Image,
}

impl Passes {
    /// Every buffer recompositing may read, for the streaming floor.
    fn floor_inputs(&self) -> [&Image; 11] {
        [
            &self.beauty,
            &self.diffuse_light,
            &self.diffuse_color,
            &self.glossy_light,
            &self.glossy_color,
            &self.normal,
            &self.modified,
            &self.id,
            &self.ao,
            &self.refl_occ,
            &self.alpha,
        ]
    }
}

fn passes() -> Passes {
    let mut rng = Rng(0x5eed);
    let mut img = |c: usize, lo: f32, hi: f32| {
        let mut i = Image::filled(W, H, c, 0.0);
        i.data.iter_mut().for_each(|v| *v = lo + (hi - lo) * rng.next_f32());
        i
    };
    let beauty = img(4, 0.0, 2.0);
    let diffuse_light = img(3, 0.0, 2.0);
    let diffuse_color = img(3, 0.1, 0.9);
    let glossy_light = img(3, 0.0, 2.0);
    let glossy_color = img(3, 0.0, 0.5);
    let ao = img(1, 0.5, 1.0);
    let refl_occ = img(1, 0.5, 1.0);
    let alpha = Image::filled(W, H, 1, 1.0);
    let mut normal = Image::filled(W, H, 3, 0.0);
    let mut modified = Image::filled(W, H, 3, 0.0);
    let mut id = Image::filled(W, H, 1, 0.0);
    for y in 0..H {
        for x in 0..W {
            // A sphere-like normal field, bumped everywhere (the worst case: every pixel reshaded).
            let u = (x as f32 / W as f32) * 2.0 - 1.0;
            let v = 1.0 - (y as f32 / H as f32) * 2.0;
            let n = Vec3::new(u * 0.7, v * 0.7, 1.0).normalize();
            let m = (n + 0.2 * Vec3::new((x as f32 * 0.3).sin(), (y as f32 * 0.2).cos(), 0.0)).normalize();
            normal.pixel_mut(x, y).copy_from_slice(&n.to_array());
            modified.pixel_mut(x, y).copy_from_slice(&m.to_array());
            id.pixel_mut(x, y)[0] = (1 + (x * OBJECTS) / W) as f32;
        }
    }
    Passes {
        beauty,
        diffuse_light,
        diffuse_color,
        glossy_light,
        glossy_color,
        normal,
        modified,
        id,
        ao,
        refl_occ,
        alpha,
    }
}

/// Diffuse-only environments of every object, SH of `order`.
fn environments(order: usize) -> Environments {
    let mut rng = Rng(7);
    let objects = (1..=OBJECTS)
        .map(|i| {
            let coeffs: Vec<[f32; 3]> =
                (0..(order + 1) * (order + 1)).map(|_| [rng.next_f32(), rng.next_f32(), rng.next_f32()]).collect();
            ObjectEnvironment::diffuse_only(
                i as f32,
                ShRgb::from_coeffs(order, coeffs).expect("coefficients"),
                FitStats::default(),
            )
        })
        .collect();
    Environments::new(objects)
}

fn main() {
    let p = passes();
    let envs = environments(2);
    let envs4 = environments(4);
    // The same with a diffuse-colour curve over the angle to the view on every object (as a
    // Cycles render's layered materials get): the view vectors and cosines are computed too.
    let with_curves = Environments::new(
        envs.objects()
            .iter()
            .map(|o| ObjectEnvironment { diffuse_curve: Some(AngleCurve { f0: 0.8, f90: 0.05 }), ..o.clone() })
            .collect(),
    );
    // The same with a directional light beside the SH on every object (a sunlit frame).
    let with_lights = Environments::new(
        envs.objects()
            .iter()
            .map(|o| ObjectEnvironment {
                sun: Some(DirectionalLight {
                    direction: Vec3::new(-0.4, 0.6, 0.7).normalize(),
                    colour: [0.7, 0.68, 0.66],
                }),
                ..o.clone()
            })
            .collect(),
    );
    let mut frame = FrameInputs::new(
        p.beauty.view(),
        ShadingInput::Split { light: p.diffuse_light.view(), color: p.diffuse_color.view() },
        p.normal.view(),
    );
    frame.reflection = Some(ShadingInput::Split { light: p.glossy_light.view(), color: p.glossy_color.view() });
    frame.normal_space = NormalSpace::Camera;
    frame.id = Some(p.id.view());
    frame.ao = Some(p.ao.view());
    frame.reflection_occlusion = Some(p.refl_occ.view());
    frame.alpha = Some(p.alpha.view());
    let modified = p.modified.view();
    let params = RecompositeParams::default();
    let unshadowed = RecompositeParams { bump_shadowing: false, ..params };
    let mut out = Image::filled(W, H, 4, 0.0);
    let mut floor_out = Image::filled(W, H, 4, 0.0);

    let inputs = p.floor_inputs();
    let runs = 31;
    // The kernels measured, each beside the floor: the defaults, the colour curves, no bump
    // shadowing, order-4 harmonics, a directional light.
    let variants =
        [(&envs, &params), (&with_curves, &params), (&envs, &unshadowed), (&envs4, &params), (&with_lights, &params)];
    let mut floor = Vec::new();
    let mut times = vec![Vec::new(); variants.len()];
    // Interleave the measurements so that all see the same machine state.
    for _ in 0..if common::full_run() { 3 } else { 1 } {
        floor.push(time_ms(runs, || streaming_floor(&inputs, &mut floor_out)).0);
        for ((e, p), t) in variants.iter().zip(&mut times) {
            t.push(
                time_ms(runs, || {
                    recomposite(&frame, &modified, e, p, &mut out.view_mut()).expect("recomposite");
                })
                .0,
            );
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let f = median(&mut floor);
    let [o, c, u, o4, l] = [0, 1, 2, 3, 4].map(|k| median(&mut times[k]));
    let floats_in: usize = 4 + 3 + 3 + 3 + 3 + 3 + 3 + 1 + 1 + 1 + 1;
    let mb = (W * H * (floats_in + 4) * 4) as f64 / 1e6;
    println!("machine: {}", machine());
    println!("| kernel (1920x1080, {OBJECTS} objects, every pixel reshaded) | median ms | GB/s | ratio to floor |");
    println!("|---|---:|---:|---:|");
    println!("| streaming floor (read {floats_in} + write 4 floats/pixel) | {f:.2} | {:.1} | 1.00 |", mb / f);
    println!("| recomposite, linear, diffuse reshaded, reflection unchanged | {o:.2} | {:.1} | {:.2} |", mb / o, o / f);
    println!(
        "| the same with a Fresnel curve of the diffuse colour on every object | {c:.2} | {:.1} | {:.2} |",
        mb / c,
        c / f
    );
    println!(
        "| the same without bump shadowing (one SH evaluation less per pixel) | {u:.2} | {:.1} | {:.2} |",
        mb / u,
        u / f
    );
    println!("| the same with SH of order 4 (25 coefficients a channel) | {o4:.2} | {:.1} | {:.2} |", mb / o4, o4 / f);
    println!(
        "| the same with a directional light beside the SH on every object | {l:.2} | {:.1} | {:.2} |",
        mb / l,
        l / f
    );
}
