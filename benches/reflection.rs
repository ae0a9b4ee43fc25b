//! Reflection environments: speed against error in one run.
//!
//! 1. A 1080p-sized object — an orthographic mirror sphere of 1000 px diameter in a
//!    1920×1080 frame reflecting the procedural environment of `common/scenes.rs` — for map
//!    sizes 128–2048 and hole-filling tolerances 1e-2–1e-4: the time of each stage (gather +
//!    partial reconstruction, hole filling, seam blur, distance map, ghost updates) and of
//!    the whole `reconstruct_reflection`, with the validation errors of the result (map vs E
//!    over the covered directions, reshaded image vs E(r~) under an embossing edit).
//! 2. Recompositing a 1920×1080 frame with both terms (four bumpy objects with reflection
//!    maps, every pixel edited) next to a memory-streaming floor that reads the same inputs
//!    and writes the same output, measured in the same run.
//!
//! Run: `cargo bench --bench reflection`. Prints markdown tables for docs/speed.md (and the rows of BENCHMARKS.md). The
//! `partial` part (`-- partial`) times gather and partial reconstruction alone; the
//! `map-sizes` part (`-- map-sizes`) recomposites both terms with maps of 64–512 texels a
//! side, each against the floor, to show what the maps' texel traffic costs.

mod common;
#[path = "common/scenes.rs"]
mod scenes;
#[path = "common/strips.rs"]
mod strips;

use common::{
    full_run, machine, per_pixel_floor, reflection_footprints, streaming_floor, texel_floor, texel_maps, time_ms,
    time_once, Fingerprint, Quartiles, TexelBytes,
};
use glam::DVec3;
use scenes::{map_error, reshade_error, sphere, Lens, Scene};
use shapecomp::core::diffuse::DiffuseOptions;
use shapecomp::core::environments::Environments;
use shapecomp::core::frame::FrameInputs;
use shapecomp::core::image::Image;
use shapecomp::core::recomposite::{recomposite, DiffuseOcclusion, RecompositeParams, ReflectionOcclusion};
use shapecomp::core::reconstruct::{reconstruct, IdSelection, ReconstructOptions};
use shapecomp::core::reflection::confidence::distance_to_known;
use shapecomp::core::reflection::environment::{reconstruct_reflection, ReflectionOptions};
use shapecomp::core::reflection::holefill::{fill_holes, HoleFillOptions};
use shapecomp::core::reflection::map::GhostTable;
use shapecomp::core::reflection::partial::{
    gather_object, map_size_for_footprint, partial_reconstruction, PartialOptions,
};
use shapecomp::core::reflection::regularize::{regularize, RegularizeOptions};
use shapecomp::core::reflection::MapGeometry;
use shapecomp::core::relight::{relight, EditedLighting, LightingEdit};
use std::time::Instant;

use strips::{strip_frame, H, W};

/// Median wall time (ms) of `runs` calls of `f` on fresh inputs from `setup` (not timed),
/// after one warm-up call; one call when not under `cargo bench`. Returns the last output.
fn median_ms<S, T>(runs: usize, mut setup: impl FnMut() -> S, mut f: impl FnMut(S) -> T) -> (f64, T) {
    let runs = if full_run() { runs } else { 1 };
    if full_run() {
        f(setup());
    }
    let mut times = Vec::with_capacity(runs);
    let mut last = None;
    for _ in 0..runs {
        let input = setup();
        let t = Instant::now();
        let out = f(input);
        times.push(t.elapsed().as_secs_f64() * 1e3);
        last = Some(out);
    }
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], last.expect("at least one run"))
}

fn all_ids() -> ReconstructOptions {
    ReconstructOptions { ids: IdSelection::All, ..Default::default() }
}

/// The 1080p object: an orthographic mirror sphere of 1000 px diameter in the frame.
fn sphere_scene() -> Scene {
    Scene::render(
        W,
        H,
        Lens::Orthographic { pixel: 2.0 / 1000.0 },
        &[(1.0, sphere(DVec3::new(0.0, 0.0, -3.0), 1.0))],
        DVec3::splat(0.1),
    )
}

fn stages() {
    let s = sphere_scene();
    let frame = s.frame(true);
    let modified = s.embossed(0.7);
    let pixels = s.pixels_of(1.0);
    let default_size = map_size_for_footprint(pixels);
    // Diffuse and the default reflection once; each variant's map replaces the default.
    let (base, _) = reconstruct(&frame, None, &all_ids(), &mut |_, _| {}).expect("reconstruct");
    let popts = PartialOptions::default();
    let ropts = RegularizeOptions::default();

    println!(
        "\n### Stages for a 1080p object ({pixels} px sphere, 1920×1080 frame; default map size {default_size})\n"
    );
    println!(
        "| map size | tolerance | gather + partial ms | hole fill ms (V-cycles) | seam blur ms | distance map ms | \
         ghosts ms | reconstruct_reflection ms | known texels | map error mean / p95 | covered | reshaded error \
         mean / p95 (unedited) |"
    );
    println!("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---|");
    let sizes: &[usize] = if full_run() { &[128, 256, 512, 1024, 2048] } else { &[128] };
    let tolerances: &[f32] = if full_run() { &[1e-2, 1e-3, 1e-4] } else { &[1e-3] };
    for &size in sizes {
        let runs = if size >= 1024 { 3 } else { 7 };
        let g = MapGeometry::new(size).expect("size");
        let (t_partial, partial) = median_ms(
            runs,
            || (),
            |_| {
                let px = gather_object(&frame, 1.0, &popts).expect("gather").expect("pixels");
                partial_reconstruction(&px, g, &popts).expect("partial")
            },
        );
        let (t_distance, _) = median_ms(runs, || (), |_| distance_to_known(&g, &partial.known));
        for &tol in tolerances {
            let fill_opts = HoleFillOptions { tolerance: tol, ..HoleFillOptions::default() };
            let (t_fill, (filled, fill_report)) = median_ms(
                runs,
                || partial.values.clone(),
                |mut v| {
                    let r = fill_holes(&mut v, &partial.known, &fill_opts).expect("fill");
                    (v, r)
                },
            );
            let (t_blur, _) = median_ms(
                runs,
                || filled.clone(),
                |mut v| {
                    regularize(&mut v, &partial.positions, &partial.known, &ropts).expect("blur");
                    v
                },
            );
            let (t_ghosts, _) = median_ms(
                runs,
                || (filled.clone(), distance_to_known(&g, &partial.known)),
                |(mut v, mut d)| {
                    let table = GhostTable::new(&g);
                    v.update_ghosts_with(&table);
                    d.update_ghosts_with(&table);
                },
            );
            let opts = ReflectionOptions { map_size: Some(size), hole_fill: fill_opts, ..ReflectionOptions::default() };
            let (t_total, env) = median_ms(
                runs,
                || (),
                |_| reconstruct_reflection(&frame, 1.0, &opts).expect("reflection").expect("a map"),
            );
            let m = map_error(&env);
            let mut objects = base.objects().to_vec();
            objects[0].reflection = Some(env.clone());
            let envs = Environments::new(objects);
            let mut out = Image::filled(W, H, 4, 0.0);
            recomposite(&frame, &modified.view(), &envs, &RecompositeParams::default(), &mut out.view_mut())
                .expect("recomposite");
            let r = reshade_error(&s, &modified, &out, 1.0, Some(&env));
            println!(
                "| {size} | {tol:.0e} | {t_partial:.1} | {t_fill:.1} ({}) | {t_blur:.1} | {t_distance:.1} | \
                 {t_ghosts:.1} | {t_total:.1} | {} | {:.2e} / {:.2e} | {:.1} % | {:.2e} / {:.2e} ({:.2e} / {:.2e}) |",
                fill_report.iterations,
                partial.report.known_texels,
                m.error.mean,
                m.error.p95,
                100.0 * m.covered,
                r.covered.mean,
                r.covered.p95,
                r.covered_unedited.mean,
                r.covered_unedited.p95,
            );
        }
    }
}

/// Gather and partial reconstruction of the 1080p object of [`stages`] at the default map
/// size, timed apart (medians of 21 runs), and a fingerprint of the map's bytes so that two
/// binaries can be checked to give the same map.
fn partial_only() {
    let s = sphere_scene();
    let frame = s.frame(true);
    let popts = PartialOptions::default();
    let g = MapGeometry::new(map_size_for_footprint(s.pixels_of(1.0))).expect("size");
    let runs = 21;
    let (t_gather, px) =
        median_ms(runs, || (), |_| gather_object(&frame, 1.0, &popts).expect("gather").expect("pixels"));
    let (t_partial, partial) = median_ms(runs, || (), |_| partial_reconstruction(&px, g, &popts).expect("partial"));
    let (t_both, _) = median_ms(
        runs,
        || (),
        |_| {
            let px = gather_object(&frame, 1.0, &popts).expect("gather").expect("pixels");
            partial_reconstruction(&px, g, &popts).expect("partial")
        },
    );
    // Over the values', positions' and known flags' bytes.
    let mut fingerprint = Fingerprint::new();
    for v in partial.values.texels() {
        fingerprint.add_f32s(&v.to_array());
    }
    for p in partial.positions.texels() {
        fingerprint.add_f32s(&p.to_array());
    }
    for &k in &partial.known {
        fingerprint.add(k as u32);
    }
    let hash = fingerprint.0;
    println!(
        "\n### Partial reconstruction at size {}: gather {t_gather:.1} ms, partial {t_partial:.1} ms, \
         both {t_both:.1} ms; {} known texels, {} quads, {} triangles; map fingerprint {hash:016x}\n",
        g.size(),
        partial.report.known_texels,
        partial.report.quads,
        partial.report.triangles,
    );
}

/// Recompositing both terms with the reflection maps forced to each size, alternated with
/// the floor: what the maps' texel traffic costs.
fn recompositing_map_sizes() {
    let f = strip_frame();
    let frame = f.inputs();
    let inputs = f.floor_inputs();
    let params = RecompositeParams::default();
    let sizes = [64, 128, 256, 512];
    let envs: Vec<Environments> = sizes
        .iter()
        .map(|&size| {
            let mut opts = all_ids();
            if let Some(r) = opts.reflection.as_mut() {
                r.map_size = Some(size);
            }
            reconstruct(&frame, Some(&f.modified.view()), &opts, &mut |_, _| {}).expect("reconstruct").0
        })
        .collect();
    let mut out = Image::filled(W, H, 4, 0.0);
    let mut floor_out = Image::filled(W, H, 4, 0.0);
    let runs = 21;
    let (mut floor, mut both) = (vec![Vec::new(); sizes.len()], vec![Vec::new(); sizes.len()]);
    for _ in 0..if full_run() { 5 } else { 1 } {
        for (i, e) in envs.iter().enumerate() {
            floor[i].push(time_ms(runs, || streaming_floor(&inputs, &mut floor_out)).0);
            both[i].push(
                time_ms(runs, || {
                    recomposite(&frame, &f.modified.view(), e, &params, &mut out.view_mut()).expect("recomposite");
                })
                .0,
            );
        }
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    println!("\n### Recompositing both terms against the map size (4 objects, 1920×1080, every pixel edited)\n");
    println!("| map size | texels of the 4 maps, MB | floor ms | both terms ms | ratio to floor |");
    println!("|---:|---:|---:|---:|---:|");
    for (i, &size) in sizes.iter().enumerate() {
        let mb = (4 * 2 * size * size * 16) as f64 / 1e6;
        let (fl, b) = (med(&mut floor[i]), med(&mut both[i]));
        println!("| {size} | {mb:.1} | {fl:.2} | {b:.2} | {:.2} |", b / fl);
    }
}

fn recompositing() {
    let f = strip_frame();
    let frame = f.inputs();
    let t = Instant::now();
    let (envs, _) = reconstruct(&frame, Some(&f.modified.view()), &all_ids(), &mut |_, _| {}).expect("reconstruct");
    let t_reconstruct = t.elapsed().as_secs_f64() * 1e3;
    // Warm, three ways in turn (three rounds, medians): the defaults, the SH alone without
    // the directional-light search, and each object's map from its own pixels only (no
    // coarse maps gathered to share).
    let sh_alone =
        ReconstructOptions { diffuse: DiffuseOptions { directional_light: false, ..Default::default() }, ..all_ids() };
    let unshared = ReconstructOptions {
        reflection: Some(ReflectionOptions { lend_between_objects: false, ..Default::default() }),
        ..all_ids()
    };
    let (mut with_search, mut without, mut own_only) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..3 {
        for (opts, times) in [(&sh_alone, &mut without), (&unshared, &mut own_only), (&all_ids(), &mut with_search)] {
            let t = Instant::now();
            let _ = reconstruct(&frame, Some(&f.modified.view()), opts, &mut |_, _| {}).expect("reconstruct");
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    let (t_warm, t_sh_alone, t_own) =
        (Quartiles::of(with_search).median, Quartiles::of(without).median, Quartiles::of(own_only).median);
    let lights = envs.objects().iter().filter(|o| o.sun.is_some()).count();
    let maps: Vec<String> =
        envs.objects().iter().map(|o| o.reflection.as_ref().map_or(0, |r| r.size()).to_string()).collect();
    let mut diffuse_only_objects = envs.objects().to_vec();
    diffuse_only_objects.iter_mut().for_each(|o| o.reflection = None);
    let diffuse_only = Environments::new(diffuse_only_objects);
    let inputs = f.floor_inputs();
    let floats_in: usize = inputs.iter().map(|i| i.channels).sum();
    let params = RecompositeParams::default();
    let mut out = Image::filled(W, H, 4, 0.0);
    let mut floor_out = Image::filled(W, H, 4, 0.0);
    let report = recomposite(&frame, &f.modified.view(), &envs, &params, &mut out.view_mut()).expect("recomposite");
    // The output's bytes, so that two binaries can be checked to give the same
    // reconstruction and recompositing.
    let mut fingerprint = Fingerprint::new();
    fingerprint.add_f32s(&out.data);
    let fingerprint = fingerprint.0;

    // One run of each kernel in turn, so that each ratio compares runs of the same moment:
    // this machine's speed drifts by up to 2× within minutes.
    let rounds = if full_run() { 63 } else { 1 };
    // The thesis' forms, with one reflection lookup a pixel (the default residual form makes two).
    let blend = RecompositeParams {
        reflection_occlusion: ReflectionOcclusion::Blend,
        diffuse_occlusion: DiffuseOcclusion::AmbientOcclusion,
        ..params
    };
    // The reflection transport (on by default) turned off: what it costs.
    let no_transport = RecompositeParams { transport_distance: 0.0, ..params };
    // The same frame with a beauty 2 % off the passes' sum, as a denoiser leaves it: the
    // transport's guided filter then runs wherever it reads the reflection.
    let mut denoised_beauty = f.scene.beauty.clone();
    for px in denoised_beauty.data.chunks_exact_mut(4) {
        px[..3].iter_mut().for_each(|v| *v *= 1.02);
    }
    let denoised_frame = FrameInputs { beauty: denoised_beauty.view(), ..frame };
    let mut denoised_out = Image::filled(W, H, 4, 0.0);
    let mut run = |e: &Environments, p: &RecompositeParams| {
        time_once(&mut || {
            recomposite(&frame, &f.modified.view(), e, p, &mut out.view_mut()).expect("recomposite");
        })
    };
    let texel_maps = texel_maps(&envs);
    let footprints = reflection_footprints(&frame, &f.modified.view(), &envs);
    let (mut floor, mut both, mut diffuse, mut both_blend) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut both_no_transport, mut both_denoised) = (Vec::new(), Vec::new());
    // Relighting (core::relight): the lighting turned 20° with the same edited normals, every
    // pixel of the objects reshaded (here they all are edited anyway); and a rougher edit's
    // preparation (the maps' blur), once.
    let turn = LightingEdit { rotation: glam::Quat::from_rotation_y(20f32.to_radians()), ..LightingEdit::default() };
    let turned = EditedLighting::new(&envs, &turn).expect("lighting");
    let t = Instant::now();
    let _rougher = EditedLighting::new(&envs, &LightingEdit { rougher: 0.01, ..LightingEdit::default() });
    let t_rougher = t.elapsed().as_secs_f64() * 1e3;
    let mut relit_out = Image::filled(W, H, 4, 0.0);
    let mut relit = Vec::new();
    let (mut per_pixel, mut texels, mut texels_half) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..rounds {
        floor.push(time_once(&mut || streaming_floor(&inputs, &mut floor_out)));
        per_pixel.push(time_once(&mut || per_pixel_floor(&inputs, &mut floor_out)));
        texels.push(time_once(&mut || {
            texel_floor(&inputs, &mut floor_out, &texel_maps, &footprints, TexelBytes::Sixteen)
        }));
        texels_half
            .push(time_once(&mut || texel_floor(&inputs, &mut floor_out, &texel_maps, &footprints, TexelBytes::Eight)));
        both.push(run(&envs, &params));
        both_blend.push(run(&envs, &blend));
        both_no_transport.push(run(&envs, &no_transport));
        both_denoised.push(time_once(&mut || {
            recomposite(&denoised_frame, &f.modified.view(), &envs, &params, &mut denoised_out.view_mut())
                .expect("recomposite");
        }));
        diffuse.push(run(&diffuse_only, &no_transport));
        relit.push(time_once(&mut || {
            relight(&frame, &f.modified.view(), &envs, &turned, &params, &mut relit_out.view_mut()).expect("relight");
        }));
    }
    let r_relit = Quartiles::of(relit.iter().zip(&floor).map(|(k, f)| k / f).collect());
    let rl = Quartiles::of(relit).median;
    let ratios = |k: &[f64]| -> Vec<f64> { k.iter().zip(&floor).map(|(k, f)| k / f).collect() };
    let r_per_pixel = Quartiles::of(ratios(&per_pixel));
    let (r_texels, r_texels_half) = (Quartiles::of(ratios(&texels)), Quartiles::of(ratios(&texels_half)));
    let (tx, txh) = (Quartiles::of(texels).median, Quartiles::of(texels_half).median);
    let (r_both, r_diffuse) = (Quartiles::of(ratios(&both)), Quartiles::of(ratios(&diffuse)));
    let r_blend = Quartiles::of(ratios(&both_blend));
    let r_no_transport = Quartiles::of(ratios(&both_no_transport));
    let bnt = Quartiles::of(both_no_transport).median;
    let r_denoised = Quartiles::of(ratios(&both_denoised));
    let bd = Quartiles::of(both_denoised).median;
    let bb = Quartiles::of(both_blend).median;
    let (fl, b, d) = (Quartiles::of(floor).median, Quartiles::of(both).median, Quartiles::of(diffuse).median);
    let pp = Quartiles::of(per_pixel).median;
    let mb = (W * H * (floats_in + 4) * 4) as f64 / 1e6;
    let refl: usize = report.per_id.iter().map(|p| p.reflection_reshaded).sum();
    let fallback: usize = report.per_id.iter().map(|p| p.reflection_fallback).sum();
    println!(
        "\n### Recompositing 1920×1080, 4 objects with reflection maps ({} texels per face; reconstructed in {t_reconstruct:.0} ms, \
         warm {t_warm:.0} ms, {t_sh_alone:.0} ms without the directional-light search, {t_own:.0} ms without the shared reflection; \
         {lights} of the objects with a light), every pixel edited\n",
        maps.join(", ")
    );
    println!(
        "{} px reshaded, {refl} with a reflection map, of which {fallback} with reflection confidence < 1; \
         {} transported (their reflection read off the image); output fingerprint {fingerprint:016x}.\n",
        report.reshaded, report.transported
    );
    println!(
        "{rounds} rounds of one run of each kernel in turn; ratios are the medians (quartiles) of each round's.\n"
    );
    println!("| kernel | median ms | GB/s | ratio to floor | quartiles of the ratio |");
    println!("|---|---:|---:|---:|---:|");
    println!("| streaming floor (read {floats_in} + write 4 floats/pixel) | {fl:.2} | {:.1} | 1.00 | |", mb / fl);
    println!(
        "| per-pixel floor of the tables before 2026-12-18 evening (see `per_pixel_floor`) | {pp:.2} | {:.1} | {:.2} | {:.2}–{:.2} |",
        mb / pp,
        r_per_pixel.median,
        r_per_pixel.lower,
        r_per_pixel.upper
    );
    for (name, ms, r) in [
        ("floor + the texels of each pixel's reflection lookup (`texel_floor`)", tx, &r_texels),
        ("the same, 8-byte texels (a half-precision map's traffic)", txh, &r_texels_half),
    ] {
        println!("| {name} | {ms:.2} | {:.1} | {:.2} | {:.2}–{:.2} |", mb / ms, r.median, r.lower, r.upper);
    }
    println!(
        "| recomposite, both terms reshaded (default: residual-fit form, two lookups a pixel) | {b:.2} | {:.1} | {:.2} | {:.2}–{:.2} |",
        mb / b,
        r_both.median,
        r_both.lower,
        r_both.upper
    );
    println!(
        "| recomposite, both terms, the thesis' blend (one lookup a pixel) | {bb:.2} | {:.1} | {:.2} | {:.2}–{:.2} |",
        mb / bb,
        r_blend.median,
        r_blend.lower,
        r_blend.upper
    );
    println!(
        "| recomposite, both terms, the reflection transport off | {bnt:.2} | {:.1} | {:.2} | {:.2}–{:.2} |",
        mb / bnt,
        r_no_transport.median,
        r_no_transport.lower,
        r_no_transport.upper
    );
    println!(
        "| recomposite, both terms, a denoised beauty (the transport's guided filter runs) | {bd:.2} | {:.1} | {:.2} | {:.2}–{:.2} |",
        mb / bd,
        r_denoised.median,
        r_denoised.lower,
        r_denoised.upper
    );
    println!(
        "| recomposite, diffuse only (no maps, the transport off) | {d:.2} | {:.1} | {:.2} | {:.2}–{:.2} |",
        mb / d,
        r_diffuse.median,
        r_diffuse.lower,
        r_diffuse.upper
    );
    println!(
        "| relight, the lighting turned 20° (per-pixel scalar pass, no transport) | {rl:.2} | {:.1} | {:.2} | {:.2}–{:.2} |",
        mb / rl,
        r_relit.median,
        r_relit.lower,
        r_relit.upper
    );
    println!("\nPreparing a rougher edit (Δν = 0.01 rad²: the four maps blurred): {t_rougher:.1} ms.");
}

/// `cargo bench --bench reflection [-- stages|partial|recompositing|map-sizes]`: the stages
/// and recompositing, or the parts named (`partial`: gather and partial reconstruction
/// alone; `map-sizes`: recompositing both terms with maps of 64–512 texels a side).
fn main() {
    println!("machine: {}", machine());
    let only: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    let wants = |part: &str| only.is_empty() || only.iter().any(|a| a == part);
    if only.iter().any(|a| a == "partial") {
        partial_only();
    }
    if wants("stages") {
        stages();
    }
    if wants("recompositing") {
        recompositing();
    }
    if only.iter().any(|a| a == "map-sizes") {
        recompositing_map_sizes();
    }
}
