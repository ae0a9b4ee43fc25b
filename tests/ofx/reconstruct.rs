//! The Reconstruct node and Recomposite's Environments input, views and progress, driven
//! by the test host (`tests/ofx/host.rs`) on the committed sample scene:
//!
//! - Reconstruct declares no tiles (effect and clips) and an opaque RGBA output, its region
//!   of definition is the atlas size of its two layout parameters (divided by the render
//!   scale), its output decodes (`ofx::atlas::decode`) to exactly the environments
//!   `core::reconstruct` gives on the same inputs, at render scale 1 and 0.5, and 8 threads
//!   rendering one instance from an empty cache reconstruct once and agree bit for bit;
//! - Recomposite fed that atlas through its Environments clip gives, bit for bit, what it
//!   gives when it reconstructs itself (same map size, same ids): the atlas stores every
//!   float as is, and one-id-at-a-time reconstruction equals one call over all ids; it does
//!   not reconstruct (no progress bar); a damaged atlas fails with a message naming the
//!   clip and what is wrong; a render window inside the frame gets the library's pixels
//!   and nothing outside; unconnected optional clips (AO, Depth, Albedo, SpecColor) are
//!   the library without those passes;
//! - each output view equals what `core::recomposite` / `core::preview` give, and the terms
//!   add up to the result;
//! - reconstruction reports progress (start, one update per object up to 1, end), and an
//!   abort asked through the progress suite or the effect suite stops it after an object
//!   (objects are reconstructed one per thread at a time): nothing written, nothing cached.

use crate::common::*;
use crate::host::*;
use glam::DVec3;
use shapecomp::core::environments::Environments;
use shapecomp::core::frame::FrameInputs;
use shapecomp::core::image::Image;
use shapecomp::core::preview::{lit_sphere, PreviewKind};
use shapecomp::core::recomposite::{recomposite, recomposite_term, RecompositeParams, Term};
use shapecomp::core::reconstruct::{reconstruct, IdSelection, ReconstructOptions};
use shapecomp::core::reflection::environment::ReflectionOptions;
use shapecomp::ofx::atlas;
use shapecomp::ofx::bindings::*;
use shapecomp::ofx::recomposite::{DIFFUSE_SCALES, REFLECTION_FORMS};
use std::sync::atomic::Ordering;

const MAP: usize = 128;
const SLOTS: usize = 6;

fn library_envs(scene: &Scene) -> Environments {
    library(scene).0
}

/// The library's environments and how many ids the frame has (reconstructed or skipped).
fn library(scene: &Scene) -> (Environments, usize) {
    let alpha = scene.alpha();
    let opts = ReconstructOptions {
        ids: IdSelection::All,
        reflection: Some(ReflectionOptions { map_size: Some(MAP), ..ReflectionOptions::default() }),
        ..ReconstructOptions::default()
    };
    let (envs, report) = reconstruct(&scene.sample_frame(&alpha, &[]), None, &opts, &mut |_, _| {}).unwrap();
    let ids = report.objects.len() + report.skipped_ids.len();
    (envs, ids)
}

fn params() -> RecompositeParams {
    RecompositeParams { epsilon: node_default_epsilon(), ..RecompositeParams::default() }
}

fn world_camera(inst: &Effect) {
    set_param(inst, "normalSpace", Value::Int(vec![1]));
    set_str_param(inst, "cameraFile", &format!("{DIR}/camera.json"));
}

fn progress_since(n: usize) -> Vec<(&'static str, String)> {
    PROGRESS.lock().unwrap()[n..].to_vec()
}

#[test]
fn reconstruct_node_feeds_recomposite_through_an_atlas() {
    let _host = crate::common::one_host_at_a_time();
    let bin = Binary::load("ofx_reconstruct");
    let rp = bin.plugin("org.shapecomp.Reconstruct");
    let desc = describe(&rp);
    assert_eq!(desc.props.str(kOfxImageEffectPluginPropGrouping, 0).as_deref(), Some("Shapecomp"));
    assert_eq!(desc.props.int(kOfxImageEffectPropSupportsTiles, 0), Some(0));
    assert_eq!(
        desc.props.str(kOfxImageEffectPluginRenderThreadSafety, 0).as_deref(),
        Some(kOfxImageEffectRenderInstanceSafe)
    );
    let names: Vec<String> = desc.clips.lock().unwrap().iter().map(|c| c.name.clone()).collect();
    for n in
        ["Output", "Source", "Diffuse", "Reflection", "Normal", "ID", "AO", "ReflOcc", "Albedo", "SpecColor", "Depth"]
    {
        assert!(names.iter().any(|c| c == n), "clip {n} not defined: {names:?}");
    }
    assert!(!names.iter().any(|c| c == "ModifiedNormal"), "{names:?}");
    for c in desc.clips.lock().unwrap().iter() {
        assert_eq!(c.props.int(kOfxImageEffectPropSupportsTilesClip, 0), Some(0), "clip {} supports tiles", c.name);
    }
    for n in ["normalSpace", "cameraFile", "ids", "mapSize", "maxObjects"] {
        assert!(desc.param(n).is_some(), "parameter {n} not defined");
    }

    let scene = load_scene();
    let (w, h) = (scene.w, scene.h);
    let rec = instance(&rp, &desc);
    let t0 = Props::default();
    t0.set(kOfxPropTime, Value::Dbl(vec![0.0]));
    let roi0 = Props::default();
    assert_eq!(
        rp.call(kOfxImageEffectActionGetRegionsOfInterest, rec.handle(), Some(&t0), Some(&roi0)),
        kOfxStatReplyDefault,
        "regions of interest with nothing connected: the host's default"
    );
    world_camera(&rec);
    set_param(&rec, "mapSize", Value::Int(vec![1])); // 128
    set_param(&rec, "maxObjects", Value::Int(vec![SLOTS as i32]));
    connect_scene(&rec, &scene, true, &[]);

    // Region of definition: the atlas, whatever the frame; divided by the render scale.
    let (aw, ah) = atlas::atlas_size(MAP, SLOTS);
    assert_eq!(rod(&rp, &rec, 1.0), vec![0.0, 0.0, aw as f64, ah as f64]);
    assert_eq!(rod(&rp, &rec, 0.5), vec![0.0, 0.0, 2.0 * aw as f64, 2.0 * ah as f64]);

    // Render: progress start, an update per object up to 1, end; the atlas decodes to the
    // library's environments.
    let (want, frame_ids) = library(&scene);
    assert!(want.len() >= 2, "the sample has {} ids", want.len());
    let n = PROGRESS.lock().unwrap().len();
    let (st, data) = render(&rp, &rec, aw, ah, 1.0, true);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    let calls = progress_since(n);
    assert_eq!(calls.first().map(|c| c.0), Some("start"), "{calls:?}");
    assert_eq!(calls.last().map(|c| c.0), Some("end"), "{calls:?}");
    let updates: Vec<f64> = calls.iter().filter(|c| c.0 == "update").map(|c| c.1.parse().unwrap()).collect();
    assert_eq!(updates.len(), frame_ids + 1, "one update per id: {calls:?}");
    assert!(updates.windows(2).all(|u| u[0] < u[1]) && updates.last() == Some(&1.0), "{updates:?}");
    let atlas_img = image_of(&data, aw, ah);
    let got = atlas::decode(&atlas_img.view()).unwrap();
    assert_eq!(got, want, "the atlas holds the library's environments");
    // A second render is served from the cache.
    let starts = PROGRESS_STARTS.load(Ordering::SeqCst);
    let (_, again) = render(&rp, &rec, aw, ah, 1.0, false);
    assert_same("cached atlas", &again, &data);
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts);

    // Clip preferences: RGBA, the atlas is data (opaque, not premultiplied).
    let prefs = Props::default();
    assert_eq!(rp.call(kOfxImageEffectActionGetClipPreferences, rec.handle(), None, Some(&prefs)), kOfxStatOK);
    assert_eq!(prefs.str("OfxImageClipPropComponents_Output", 0).as_deref(), Some(kOfxImageComponentRGBA));
    assert_eq!(prefs.str(kOfxImageEffectPropPreMultiplication, 0).as_deref(), Some(kOfxImageOpaque));

    // 8 threads render the instance at once, from an empty cache: one reconstruction, the
    // same bytes everywhere.
    assert_eq!(rp.call(kOfxActionPurgeCaches, rec.handle(), None, None), kOfxStatOK);
    let starts = PROGRESS_STARTS.load(Ordering::SeqCst);
    let outs: Vec<(OfxStatus, Vec<f32>)> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..8).map(|_| s.spawn(|| render(&rp, &rec, aw, ah, 1.0, false))).collect();
        hs.into_iter().map(|t| t.join().unwrap()).collect()
    });
    for (i, (st, o)) in outs.iter().enumerate() {
        assert_eq!(*st, kOfxStatOK, "thread {i}");
        assert_same(&format!("atlas, thread {i}"), o, &data);
    }
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts + 1, "reconstructed once");

    // Recomposite reconstructing itself (all ids, map size 128) and from the atlas.
    let cp = bin.plugin("org.shapecomp.Recomposite");
    let cdesc = describe(&cp);
    for n in ["view", "viewId", "mapSize"] {
        assert!(cdesc.param(n).is_some(), "Recomposite parameter {n} not defined");
    }
    assert_eq!(cdesc.clip("Environments").unwrap().props.int(kOfxImageClipPropOptional, 0), Some(1));
    let comp = instance(&cp, &cdesc);
    world_camera(&comp);
    set_str_param(&comp, "ids", "all");
    set_param(&comp, "mapSize", Value::Int(vec![2])); // Auto, 64, 128: 128
    connect_scene(&comp, &scene, false, &[]);
    let starts = PROGRESS_STARTS.load(Ordering::SeqCst);
    let (st, internal) = render(&cp, &comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts + 1);
    let alpha = scene.alpha();
    let f = scene.sample_frame(&alpha, &[]);
    let modified = scene.get("ModifiedNormal").unwrap().view();
    let mut lib = Image::filled(w, h, 4, 0.0);
    recomposite(&f, &modified, &want, &params(), &mut lib.view_mut()).unwrap();
    assert_same("internal reconstruction vs library", &internal, &samples(&lib));
    // The reflection transport's reach: 0 turns it off, as in the library.
    set_param(&comp, "transportDistance", Value::Dbl(vec![0.0]));
    let (st, no_transport) = render(&cp, &comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    let mut lib_nt = Image::filled(w, h, 4, 0.0);
    let p_nt = RecompositeParams { transport_distance: 0.0, ..params() };
    let rep = recomposite(&f, &modified, &want, &p_nt, &mut lib_nt.view_mut()).unwrap();
    assert_eq!(rep.transported, 0);
    assert_same("transportDistance 0 vs library", &no_transport, &samples(&lib_nt));
    assert_ne!(samples(&lib_nt), samples(&lib), "the transport changes the sample's edit");
    set_param(&comp, "transportDistance", Value::Dbl(vec![f64::from(RecompositeParams::default().transport_distance)]));
    // A choice turned off (index 1) renders what the library renders with `off`, and differs
    // from the defaults.
    let off_is_the_library = |param: &str, off: RecompositeParams, what: &str, changes: &str| {
        set_param(&comp, param, Value::Int(vec![1]));
        let (st, rendered) = render(&cp, &comp, w, h, 1.0, false);
        assert_eq!(st, kOfxStatOK, "{}", last_error());
        let mut lib_off = Image::filled(w, h, 4, 0.0);
        recomposite(&f, &modified, &want, &off, &mut lib_off.view_mut()).unwrap();
        assert_same(what, &rendered, &samples(&lib_off));
        assert_ne!(samples(&lib_off), samples(&lib), "{changes}");
        set_param(&comp, param, Value::Int(vec![0]));
    };
    // Fresnel off: the colours as rendered, as in the library.
    off_is_the_library(
        "fresnel",
        RecompositeParams { fresnel: false, ..params() },
        "fresnel off vs library",
        "the colour curves change the sample's edit",
    );
    // Bump shadowing off: the edited normal's own light, as in the library.
    off_is_the_library(
        "bumpShadowing",
        RecompositeParams { bump_shadowing: false, ..params() },
        "bump shadowing off vs library",
        "bump shadowing changes the sample's edit",
    );

    // Environments reported connected with nothing behind it (no region of definition):
    // the regions of interest of the passes are still given.
    let env_clip = comp.clip("Environments").unwrap();
    env_clip.props.set(kOfxImageClipPropConnected, Value::Int(vec![1]));
    let roi = Props::default();
    let t = Props::default();
    t.set(kOfxPropTime, Value::Dbl(vec![0.0]));
    assert_eq!(cp.call(kOfxImageEffectActionGetRegionsOfInterest, comp.handle(), Some(&t), Some(&roi)), kOfxStatOK);
    assert_eq!(roi.dbls("OfxImageClipPropRoI_Normal"), vec![0.0, 0.0, w as f64, h as f64]);
    assert!(roi.dbls("OfxImageClipPropRoI_Environments").is_empty());
    connect(&comp, "Environments", &atlas_img, true);
    let roi = Props::default();
    let t = Props::default();
    t.set(kOfxPropTime, Value::Dbl(vec![0.0]));
    t.set(kOfxImageEffectPropRegionOfInterest, Value::Dbl(vec![0.0, 0.0, w as f64, h as f64]));
    assert_eq!(cp.call(kOfxImageEffectActionGetRegionsOfInterest, comp.handle(), Some(&t), Some(&roi)), kOfxStatOK);
    assert_eq!(roi.dbls("OfxImageClipPropRoI_Environments"), vec![0.0, 0.0, aw as f64, ah as f64]);
    assert_eq!(roi.dbls("OfxImageClipPropRoI_Normal"), vec![0.0, 0.0, w as f64, h as f64]);
    let starts = PROGRESS_STARTS.load(Ordering::SeqCst);
    let (st, from_atlas) = render(&cp, &comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_same("Recomposite from the atlas vs reconstructing itself", &from_atlas, &internal);
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts, "the atlas is not reconstructed again");

    // Only the ids asked for are edited: with ids = the first id, the others come back as
    // rendered.
    let first = want.ids()[0];
    set_str_param(&comp, "ids", &first.to_string());
    let (st, one) = render(&cp, &comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    let only_first = Environments::new(want.objects().iter().filter(|o| o.id == first).cloned().collect());
    let mut lib1 = Image::filled(w, h, 4, 0.0);
    recomposite(&f, &modified, &only_first, &params(), &mut lib1.view_mut()).unwrap();
    assert_same("ids = first id, from the atlas", &one, &samples(&lib1));
    set_str_param(&comp, "ids", "all");

    // A render window inside the frame: the library's pixels there, nothing outside.
    let win = [w as i32 / 5, h as i32 / 4, w as i32 - 9, h as i32 / 2 + 3];
    let (st, part) = render_window(&cp, &comp, w, h, win, 1.0, true);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    for r in 0..h {
        let y = (h - 1 - r) as i32;
        for x in 0..w {
            let px = &part[(r * w + x) * 4..][..4];
            if (win[0]..win[2]).contains(&(x as i32)) && (win[1]..win[3]).contains(&y) {
                assert_same(&format!("window ({x},{r})"), px, lib.pixel(x, r));
            } else {
                assert!(px.iter().all(|v| *v == -7.0), "({x},{r}) outside the render window was written");
            }
        }
    }

    // Optional clips left unconnected: as if the library had no such pass.
    let bare = Scene {
        w,
        h,
        clips: scene
            .clips
            .iter()
            .filter(|(n, _)| !["AO", "Depth", "Albedo", "SpecColor"].contains(n))
            .cloned()
            .collect(),
        camera_json: scene.camera_json.clone(),
    };
    for n in ["AO", "Depth", "Albedo", "SpecColor", "Environments"] {
        disconnect(&comp, n);
    }
    let (st, got) = render(&cp, &comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    let bare_alpha = bare.alpha();
    let bf = bare.sample_frame(&bare_alpha, &[]);
    let mut lib_bare = Image::filled(w, h, 4, 0.0);
    recomposite(&bf, &modified, &library_envs(&bare), &params(), &mut lib_bare.view_mut()).unwrap();
    assert_same("optional clips unconnected", &got, &samples(&lib_bare));
    assert_ne!(samples(&lib_bare), samples(&lib), "the optional passes matter");
    connect_scene(&comp, &scene, false, &[]);
    connect(&comp, "Environments", &atlas_img, true);

    // Views: each equals what the library gives.
    views_match_the_library(&cp, &comp, &scene, &f, &want);

    // The reflection form and the diffuse scale reach the library.
    set_param(&comp, "view", Value::Int(vec![0]));
    for (form, scale) in [(3usize, 0usize), (1, 1)] {
        set_param(&comp, "reflectionForm", Value::Int(vec![form as i32]));
        set_param(&comp, "diffuseScale", Value::Int(vec![scale as i32]));
        let (st, got) = render(&cp, &comp, w, h, 1.0, false);
        assert_eq!(st, kOfxStatOK, "{}", last_error());
        let p = RecompositeParams {
            reflection_occlusion: REFLECTION_FORMS[form].1,
            diffuse_occlusion: DIFFUSE_SCALES[scale].1,
            ..params()
        };
        let mut lib_form = Image::filled(w, h, 4, 0.0);
        recomposite(&f, &modified, &want, &p, &mut lib_form.view_mut()).unwrap();
        assert_same(&format!("reflection form {form}, diffuse scale {scale}"), &got, &samples(&lib_form));
        assert_ne!(samples(&lib_form), samples(&lib), "reflection form {form}, diffuse scale {scale} change nothing");
    }
    set_param(&comp, "reflectionForm", Value::Int(vec![REFLECTION_FORMS.len() as i32]));
    let (st, _) = render(&cp, &comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatFailed);
    assert!(last_error().contains("reflectionForm"), "{}", last_error());
    set_param(&comp, "reflectionForm", Value::Int(vec![0]));
    set_param(&comp, "diffuseScale", Value::Int(vec![0]));

    // A damaged atlas: failed, with a message naming the clip and the fault.
    let mut bad = atlas_img.clone();
    bad.pixel_mut(0, 0)[0] = 1.0;
    connect(&comp, "Environments", &bad, false);
    let (st, _) = render(&cp, &comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatFailed);
    assert!(last_error().contains("Environments") && last_error().contains("magic"), "{}", last_error());
    let mut bad = atlas_img.clone();
    let row = 1 + SLOTS; // the first object's SH row
    bad.pixel_mut(2, row)[1] = f32::NAN;
    connect(&comp, "Environments", &bad, false);
    let (st, _) = render(&cp, &comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatFailed);
    assert!(last_error().contains("coefficient 2") && last_error().contains("not finite"), "{}", last_error());
    disconnect(&comp, "Environments");

    // Too few slots: failed, naming the parameter.
    set_param(&rec, "maxObjects", Value::Int(vec![1]));
    let (w1, h1) = atlas::atlas_size(MAP, 1);
    let (st, _) = render(&rp, &rec, w1, h1, 1.0, false);
    assert_eq!(st, kOfxStatFailed);
    assert!(last_error().contains("max objects"), "{}", last_error());
    set_param(&rec, "maxObjects", Value::Int(vec![SLOTS as i32]));

    // Render scale 0.5: Reconstruct on the half-size passes writes a full-size atlas that
    // Recomposite at scale 0.5 reads like its own reconstruction at that scale.
    let half = scene.half();
    connect_scene(&rec, &half, false, &[]);
    let (st, half_atlas) = render(&rp, &rec, aw, ah, 0.5, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_eq!(atlas::decode(&image_of(&half_atlas, aw, ah).view()).unwrap(), library_envs(&half));
    connect_scene(&comp, &half, false, &[]);
    disconnect(&comp, "Environments");
    let (st, half_internal) = render(&cp, &comp, half.w, half.h, 0.5, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    connect(&comp, "Environments", &image_of(&half_atlas, aw, ah), false);
    let (st, half_from_atlas) = render(&cp, &comp, half.w, half.h, 0.5, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_same("scale 0.5 from the atlas", &half_from_atlas, &half_internal);
    // The transport distance is set in full-resolution pixels: half as many at scale 0.5.
    let half_alpha = half.alpha();
    let hf = half.sample_frame(&half_alpha, &[]);
    let half_modified = half.get("ModifiedNormal").unwrap().view();
    let half_params =
        RecompositeParams { transport_distance: 0.5 * RecompositeParams::default().transport_distance, ..params() };
    let mut lib_half = Image::filled(half.w, half.h, 4, 0.0);
    recomposite(&hf, &half_modified, &library_envs(&half), &half_params, &mut lib_half.view_mut()).unwrap();
    assert_same("scale 0.5 vs the library with half the transport distance", &half_from_atlas, &samples(&lib_half));

    abort_is_honoured(&rp, &rec, &scene, frame_ids);

    for (p, i) in [(&rp, &rec), (&cp, &comp)] {
        assert_eq!(p.call(kOfxActionDestroyInstance, i.handle(), None, None), kOfxStatOK);
    }
    assert_eq!(IMAGES_OUT.load(Ordering::SeqCst), 0, "every fetched image was released");
    assert_eq!(rp.call(kOfxActionUnload, std::ptr::null(), None, None), kOfxStatOK);
    assert_eq!(cp.call(kOfxActionUnload, std::ptr::null(), None, None), kOfxStatOK);
}

/// Each view of the Recomposite node against the library.
fn views_match_the_library(cp: &Plugin, comp: &Effect, scene: &Scene, f: &FrameInputs, envs: &Environments) {
    let (w, h) = (scene.w, scene.h);
    let modified = scene.get("ModifiedNormal").unwrap().view();
    let render_view = |v: i32| {
        set_param(comp, "view", Value::Int(vec![v]));
        let (st, out) = render(cp, comp, w, h, 1.0, false);
        assert_eq!(st, kOfxStatOK, "view {v}: {}", last_error());
        image_of(&out, w, h)
    };
    // D~ and R~: core::recomposite_term (what the Result holds, checked below).
    let term = |diffuse: bool| {
        let term = if diffuse { Term::Diffuse } else { Term::Reflection };
        let mut out = Image::filled(w, h, 4, 0.0);
        recomposite_term(f, &modified, envs, &params(), term, &mut out.view_mut()).unwrap();
        out
    };
    let (d_view, r_view) = (render_view(1), render_view(2));
    assert_same("D~ view", &samples(&d_view), &samples(&term(true)));
    assert_same("R~ view", &samples(&r_view), &samples(&term(false)));
    // The terms add up to the result: out = I + α(D~ + R~ − D0 − R0) (kD = kR = 1).
    let result = render_view(0);
    let mut changed = 0;
    for y in 0..h {
        for x in 0..w {
            let (i, a) = (f.beauty.pixel(x, y), f.beauty.pixel(x, y)[3]);
            let (d0, r0) = (f.diffuse.total_at(x, y), f.reflection.as_ref().unwrap().total_at(x, y));
            for c in 0..3 {
                let want = i[c] + a * (d_view.pixel(x, y)[c] + r_view.pixel(x, y)[c] - d0[c] - r0[c]);
                let got = result.pixel(x, y)[c];
                assert!((got - want).abs() <= 1e-4 * (1.0 + want.abs()), "({x},{y})[{c}]: {got} vs {want}");
                changed += usize::from(got != i[c]);
            }
        }
    }
    assert!(changed > 100, "the edit changes the image ({changed} samples)");
    // Residual D0 − ρ·D(n); on fitted pixels the least-squares fit's light residual
    // L0 − D(n) is zero on average (the constant term is not regularised).
    let res = render_view(3);
    let decoder = f.normal_decoder();
    let mut nonzero = 0;
    let (mut light_residual, mut light_sum, mut fitted) = (DVec3::ZERO, 0.0, 0usize);
    for y in 0..h {
        for x in 0..w {
            let want = match (f.id_at(x, y).and_then(|id| envs.get(id)), decoder.decode(f.normal.pixel(x, y))) {
                (Some(env), Ok((n, len))) => {
                    let r = f.diffuse.total_at(x, y) - f.diffuse.color_at(x, y) * env.diffuse.eval(n);
                    if let (true, Some(light)) = (len >= 0.9, f.diffuse.light_at(x, y)) {
                        light_residual += (light - env.diffuse.eval(n)).as_dvec3();
                        light_sum += f64::from(light.abs().element_sum());
                        fitted += 1;
                    }
                    if r.is_finite() {
                        r.to_array()
                    } else {
                        [0.0; 3]
                    }
                }
                _ => [0.0; 3],
            };
            assert_same(&format!("residual ({x},{y})"), &res.pixel(x, y)[..3], &want);
            nonzero += usize::from(want != [0.0; 3]);
        }
    }
    assert!(nonzero > 100);
    assert!(fitted > 100, "{fitted} fitted pixels");
    let mean_residual = light_residual.abs().max_element() / fitted as f64;
    assert!(mean_residual <= 1e-3 * light_sum / fitted as f64, "mean light residual {light_residual} / {fitted}");
    // LitSpheres of each id and kind: core::preview, centred.
    let side = w.min(h);
    for id in envs.ids() {
        set_param(comp, "viewId", Value::Int(vec![id as i32]));
        for (v, kind) in [(4, PreviewKind::Diffuse), (5, PreviewKind::Reflection), (6, PreviewKind::Combined)] {
            let env = envs.get(id).unwrap();
            if !kind.is_available(env) {
                set_param(comp, "view", Value::Int(vec![v]));
                let (st, _) = render(cp, comp, w, h, 1.0, false);
                assert_eq!(st, kOfxStatFailed, "a reflection LitSphere without a map");
                assert!(last_error().contains("reflection"), "{}", last_error());
                continue;
            }
            let got = render_view(v);
            let sphere = lit_sphere(env, kind, side).unwrap();
            let mut want = Image::filled(w, h, 4, 0.0);
            for y in 0..side {
                for x in 0..side {
                    want.pixel_mut((w - side) / 2 + x, (h - side) / 2 + y).copy_from_slice(sphere.pixel(x, y));
                }
            }
            assert_same(&format!("LitSphere {kind:?} of id {id}"), &samples(&got), &samples(&want));
        }
    }
    // An id that was not reconstructed: failed, naming it.
    set_param(comp, "viewId", Value::Int(vec![9999]));
    set_param(comp, "view", Value::Int(vec![4]));
    let (st, _) = render(cp, comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatFailed);
    assert!(last_error().contains("9999"), "{}", last_error());
    set_param(comp, "view", Value::Int(vec![0]));
}

/// The host asks to stop after the first object (progress suite), then through abort():
/// the render stops, writes nothing and caches nothing.
fn abort_is_honoured(rp: &Plugin, rec: &Effect, scene: &Scene, objects: usize) {
    connect_scene(rec, scene, false, &[]);
    assert_eq!(rp.call(kOfxActionPurgeCaches, rec.handle(), None, None), kOfxStatOK);
    let (aw, ah) = atlas::atlas_size(MAP, SLOTS);
    PROGRESS_ABORT_AFTER.store(2, Ordering::SeqCst); // 0 %, then after the first object
    let n = PROGRESS.lock().unwrap().len();
    let (st, out) = render(rp, rec, aw, ah, 1.0, false);
    PROGRESS_ABORT_AFTER.store(usize::MAX, Ordering::SeqCst);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    let calls = progress_since(n);
    let updates = calls.iter().filter(|c| c.0 == "update").count();
    assert_eq!(updates, 2, "stopped after the first of {objects} objects: {calls:?}");
    assert_eq!(calls.last().map(|c| c.0), Some("end"), "{calls:?}");
    assert!(out.iter().all(|v| *v == -7.0), "an aborted render writes nothing");

    ABORT.store(true, Ordering::SeqCst);
    let n = PROGRESS.lock().unwrap().len();
    let (st, out) = render(rp, rec, aw, ah, 1.0, false);
    ABORT.store(false, Ordering::SeqCst);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert!(progress_since(n).iter().filter(|c| c.0 == "update").count() <= 1);
    assert!(out.iter().all(|v| *v == -7.0), "an aborted render writes nothing");

    // Nothing was cached: the next render reconstructs every object.
    let n = PROGRESS.lock().unwrap().len();
    let (st, out) = render(rp, rec, aw, ah, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_eq!(progress_since(n).iter().filter(|c| c.0 == "update").count(), objects + 1);
    assert_eq!(atlas::decode(&image_of(&out, aw, ah).view()).unwrap(), library_envs(scene));
}
