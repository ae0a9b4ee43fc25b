//! An interactive edit through the OpenFX Recomposite node: the plugin binary loaded by the
//! test host of `tests/ofx/host.rs`, rendering a 1920 × 1080 frame of four objects (each
//! with a reflection map, every pixel edited) whose environments it has already
//! reconstructed and cached, as a host renders again after an edit parameter moved. Measured
//! in turn with the memory-streaming floor of the clips it reads and with the library's
//! recompositing of the same frame, so that the figures show what the node adds to the
//! kernel (fetching the clips, the cache key, the edited ids, writing the output). The node
//! renders twice a round: once where the host does not label its images, so that the cache
//! is keyed by a hash of the passes, and once where it labels them
//! (`kOfxImagePropUniqueIdentifier`), so that the labels find the environments unhashed.
//!
//! Run: `cargo bench --bench ofx`. Under `cargo test` it checks, with one run each, that the
//! node's output equals the library's.

mod common;
#[path = "../tests/ofx/host.rs"]
mod host;
#[path = "../tests/ofx/common.rs"]
#[allow(unused_imports)]
mod host_common;
#[path = "common/scenes.rs"]
mod scenes;
#[path = "common/strips.rs"]
mod strips;

use common::{
    full_run, machine, reflection_footprints, streaming_floor, texel_floor, texel_maps, time_once, Quartiles,
    TexelBytes,
};
use host::{HostImage, Value, OUTPUT, PROGRESS_STARTS};
use host_common::{
    assert_same, connect_scene, describe, instance, label_images, last_error, node_default_epsilon, render, rgba,
    set_param, Binary, Plugin,
};
use shapecomp::core::camera::Camera;
use shapecomp::core::image::Image;
use shapecomp::core::recomposite::{recomposite, RecompositeParams};
use shapecomp::core::reconstruct::{reconstruct, ReconstructOptions};
use shapecomp::ofx::bindings::*;
use std::ffi::CString;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Instant;
use strips::{strip_frame, H, W};

/// The strip frame's camera: orthographic, looking down −z (the library's camera space).
fn camera_json() -> String {
    let identity: Vec<String> = (0..16).map(|k| if k % 5 == 0 { "1" } else { "0" }.to_string()).collect();
    format!(
        r#"{{"type": "orthographic", "width": {W}, "height": {H}, "ortho_scale": {}, "camera_to_world": [{}]}}"#,
        2.0 * W as f64 / H as f64,
        identity.join(", ")
    )
}

/// The frame's passes as the float clips a Nuke-like host hands over.
fn clips() -> host_common::Scene {
    let f = strip_frame();
    let s = &f.scene;
    let mut diffuse = rgba(&s.diffuse_light, 1.0);
    for (d, a) in diffuse.data.chunks_exact_mut(4).zip(s.albedo.data.chunks_exact(3)) {
        d.iter_mut().zip(a).for_each(|(d, a)| *d *= a);
    }
    let clips = vec![
        ("Source", s.beauty.clone()),
        ("Diffuse", diffuse),
        ("Albedo", rgba(&s.albedo, 1.0)),
        ("Reflection", rgba(&s.reflection, 1.0)),
        ("Normal", rgba(&s.normal, 0.0)),
        ("ModifiedNormal", rgba(&f.modified, 0.0)),
        ("ID", s.id.clone()),
        ("AO", rgba(&f.ao, 1.0)),
        ("ReflOcc", f.refl_occ.clone()),
        ("Depth", s.depth.clone()),
    ];
    host_common::Scene { w: W, h: H, clips, camera_json: camera_json() }
}

/// Renders the whole frame into `out` (the host's output image, reused).
fn render_into(p: &Plugin, inst: &host::Effect, out: &Arc<Mutex<HostImage>>) -> OfxStatus {
    OUTPUT.with(|o| *o.borrow_mut() = Some(out.clone()));
    let args = host_common::render_args([0, 0, W as i32, H as i32], 1.0);
    let st = p.call(kOfxImageEffectActionRender, inst.handle(), Some(&args), None);
    OUTPUT.with(|o| *o.borrow_mut() = None);
    st
}

fn main() {
    let scene = clips();
    let camera_file = std::env::temp_dir().join(format!("shapecomp-bench-camera-{}.json", std::process::id()));
    std::fs::write(&camera_file, &scene.camera_json).expect("camera file");

    // The library on the same float clips (world-space normals, the same camera).
    let alpha = scene.alpha();
    let frame = scene.frame(&alpha, Camera::from_json(&scene.camera_json).expect("camera"), &[]);
    let modified = scene.get("ModifiedNormal").expect("ModifiedNormal").view();
    let t = Instant::now();
    let (envs, _) =
        reconstruct(&frame, Some(&modified), &ReconstructOptions::default(), &mut |_, _| {}).expect("reconstruct");
    let t_reconstruct = t.elapsed().as_secs_f64() * 1e3;
    let maps: Vec<String> =
        envs.objects().iter().map(|o| o.reflection.as_ref().map_or(0, |r| r.size()).to_string()).collect();
    let params = RecompositeParams { epsilon: node_default_epsilon(), ..RecompositeParams::default() };
    let mut library_out = Image::filled(W, H, 4, 0.0);
    recomposite(&frame, &modified, &envs, &params, &mut library_out.view_mut()).expect("recomposite");
    let want = host_common::samples(&library_out);
    let mut run_library = || {
        recomposite(&frame, &modified, &envs, &params, &mut library_out.view_mut()).expect("recomposite");
    };

    // The node: load, describe, instance, the clips connected, one render that
    // reconstructs.
    let binary = Binary::load("ofx_bench");
    let p = binary.plugin("org.shapecomp.Recomposite");
    let desc = describe(&p);
    // Two instances: the host labels the pass images of the second
    // (kOfxImagePropUniqueIdentifier), not those of the first.
    let [inst, labelled] = [false, true].map(|with_labels| {
        let inst = instance(&p, &desc);
        set_param(&inst, "normalSpace", Value::Int(vec![1]));
        let file = CString::new(camera_file.to_str().expect("path")).expect("path");
        set_param(&inst, "cameraFile", Value::Str(vec![file]));
        connect_scene(&inst, &scene, false, &[]);
        if with_labels {
            label_images(&inst, &scene, 1, &[]);
        }
        inst
    });
    let starts = PROGRESS_STARTS.load(Ordering::SeqCst);
    let t = Instant::now();
    let (st, got) = render(&p, &inst, W, H, 1.0, false);
    let t_first = t.elapsed().as_secs_f64() * 1e3;
    assert_eq!(st, kOfxStatOK, "render failed: {}", last_error());
    assert_same("the node against the library", &got, &want);
    let (st, got) = render(&p, &labelled, W, H, 1.0, false);
    assert_eq!(st, kOfxStatOK, "render failed: {}", last_error());
    assert_same("the node with labelled passes against the library", &got, &want);
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts + 2, "one reconstruction per instance");

    let out = Arc::new(Mutex::new(HostImage::blank([0, 0, W as i32, H as i32], false)));
    let inputs: Vec<&Image> = scene.clips.iter().map(|(_, img)| img).collect();
    let floats_in: usize = inputs.iter().map(|i| i.channels).sum();
    let mut floor_out = Image::filled(W, H, 4, 0.0);
    let rounds = if full_run() { 31 } else { 1 };
    let (texel_maps, footprints) = (texel_maps(&envs), reflection_footprints(&frame, &modified, &envs));
    let (mut floor, mut node, mut node_labelled, mut library) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut texels = Vec::new();
    for _ in 0..rounds {
        floor.push(time_once(&mut || streaming_floor(&inputs, &mut floor_out)));
        texels.push(time_once(&mut || {
            texel_floor(&inputs, &mut floor_out, &texel_maps, &footprints, TexelBytes::Sixteen)
        }));
        node.push(time_once(&mut || assert_eq!(render_into(&p, &inst, &out), kOfxStatOK, "{}", last_error())));
        assert_same("a cached render", &out.lock().unwrap().to_top_down(), &want);
        node_labelled
            .push(time_once(&mut || assert_eq!(render_into(&p, &labelled, &out), kOfxStatOK, "{}", last_error())));
        assert_same("a cached render of labelled passes", &out.lock().unwrap().to_top_down(), &want);
        library.push(time_once(&mut run_library));
    }
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts + 2, "the renders after the first hit the cache");
    std::fs::remove_file(&camera_file).ok();

    let ratios = |k: &[f64]| -> Vec<f64> { k.iter().zip(&floor).map(|(k, f)| k / f).collect() };
    let (r_node, r_labelled) = (Quartiles::of(ratios(&node)), Quartiles::of(ratios(&node_labelled)));
    let r_library = Quartiles::of(ratios(&library));
    let r_texels = Quartiles::of(ratios(&texels));
    let tx = Quartiles::of(texels).median;
    let (fl, n, l) = (Quartiles::of(floor).median, Quartiles::of(node).median, Quartiles::of(library).median);
    let nl = Quartiles::of(node_labelled).median;
    let mb = (W * H * (floats_in + 4) * 4) as f64 / 1e6;
    println!("machine: {}", machine());
    println!(
        "\n### An interactive edit through the Recomposite node, 1920×1080, 4 objects with reflection maps \
         ({} texels per face), every pixel edited\n",
        maps.join(", ")
    );
    println!(
        "First render (reconstruct + recomposite) {t_first:.0} ms (the library's reconstruction {t_reconstruct:.0} ms); \
         {rounds} rounds of one run of each kernel in turn, cached; ratios are the medians (quartiles) of each round's.\n"
    );
    println!("| kernel | median ms | GB/s | ratio to floor | quartiles of the ratio |");
    println!("|---|---:|---:|---:|---:|");
    println!("| streaming floor (read {floats_in} + write 4 floats/pixel) | {fl:.2} | {:.1} | 1.00 | |", mb / fl);
    let row = |what: &str, t: f64, q: &Quartiles| {
        println!("| {what} | {t:.2} | {:.1} | {:.2} | {:.2}–{:.2} |", mb / t, q.median, q.lower, q.upper)
    };
    row("floor + the texels of each pixel's reflection lookup (`texel_floor`)", tx, &r_texels);
    row("Recomposite node render, environments cached, the passes hashed (host without image labels)", n, &r_node);
    row("Recomposite node render, environments cached, found by the host's image labels", nl, &r_labelled);
    row("the library's recompositing of the same frame", l, &r_library);
}
