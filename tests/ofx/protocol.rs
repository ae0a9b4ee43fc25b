//! The OpenFX bundle's binary driven by a test host (`tests/ofx/host.rs`): load →
//! describe → describe in context → create instance → clip preferences → region of
//! definition → render → instance changed → destroy → unload, on the committed sample scene.
//!
//! The Recomposite node's output must equal, bit for bit, what the library gives on the
//! same float RGBA inputs (`core::reconstruct` + `core::recomposite`): whole frame, render
//! scale 0.5 (on the same downsampled passes), negative row bytes, 8 host threads rendering
//! one instance at once. Bad inputs (mismatched clip sizes, a missing Normal, a bad ids
//! value) return kOfxStatFailed with a message through the message suite, and an optional
//! clip reported connected but returning no image counts as absent.
//!
//! The library and the host shim are found or built by `tests/ofx/common.rs`.

use crate::common::{
    assert_same, build_shim, connect_scene, dlopen, last_error, lib_path, load_scene, node_default_epsilon, render,
    sym, Plugin, Scene, DIR,
};
use crate::host::*;
use glam::{Quat, Vec3};
use shapecomp::core::image::Image;
use shapecomp::core::recomposite::{recomposite, RecompositeParams};
use shapecomp::core::reconstruct::{reconstruct, ReconstructOptions};
use shapecomp::core::relight::{relight, EditedLighting, LightingEdit};
use shapecomp::ofx::bindings::*;
use std::ffi::{c_int, CStr, CString};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};

impl Scene {
    /// What the library's relighting gives on these inputs with `edit` (other parameters at
    /// the node's defaults).
    fn relit(&self, edit: &LightingEdit) -> Vec<f32> {
        let alpha = self.alpha();
        let f = self.sample_frame(&alpha, &[]);
        let modified = self.get("ModifiedNormal").unwrap().view();
        let (envs, _) = reconstruct(&f, Some(&modified), &ReconstructOptions::default(), &mut |_, _| {}).unwrap();
        let params = RecompositeParams { epsilon: node_default_epsilon(), ..RecompositeParams::default() };
        let lighting = EditedLighting::new(&envs, edit).unwrap();
        let mut out = Image::filled(self.w, self.h, 4, 0.0);
        relight(&f, &modified, &envs, &lighting, &params, &mut out.view_mut()).unwrap();
        let v = out.view();
        (0..self.h).flat_map(|y| v.row(y).to_vec()).collect()
    }

    /// What the library gives on these inputs (kD as given, other parameters default).
    fn library(&self, k_diffuse: f32, without: &[&str]) -> Vec<f32> {
        self.library_at_scale(k_diffuse, without, 1.0)
    }

    /// [`Self::library`] for passes rendered at `render_scale`: the node's transport
    /// distance is in full-resolution pixels.
    fn library_at_scale(&self, k_diffuse: f32, without: &[&str], render_scale: f32) -> Vec<f32> {
        let alpha = self.alpha();
        let f = self.sample_frame(&alpha, without);
        let modified = self.get("ModifiedNormal").unwrap().view();
        let (envs, _) = reconstruct(&f, Some(&modified), &ReconstructOptions::default(), &mut |_, _| {}).unwrap();
        let defaults = RecompositeParams::default();
        let params = RecompositeParams {
            k_diffuse,
            epsilon: node_default_epsilon(),
            transport_distance: defaults.transport_distance * render_scale,
            ..defaults
        };
        let mut out = Image::filled(self.w, self.h, 4, 0.0);
        recomposite(&f, &modified, &envs, &params, &mut out.view_mut()).unwrap();
        let v = out.view();
        (0..self.h).flat_map(|y| v.row(y).to_vec()).collect()
    }
}

#[test]
fn recomposite_node_in_a_test_host_matches_the_library() {
    let _host = crate::common::one_host_at_a_time();
    let lib = dlopen(&lib_path());
    let shim = dlopen(&build_shim("ofx_host"));
    let suites = crate::host::init(shim);
    let host = OfxHost { host: suites.host_props.handle(), fetchSuite: Some(fetch_suite) };

    // OfxSetHost (1.5), then the plugin table.
    let set_host: unsafe extern "C" fn(*const OfxHost) -> OfxStatus = unsafe { sym(lib, "OfxSetHost") };
    assert_eq!(unsafe { set_host(&host) }, kOfxStatOK);
    let count: extern "C" fn() -> c_int = unsafe { sym(lib, "OfxGetNumberOfPlugins") };
    let get: extern "C" fn(c_int) -> *mut OfxPlugin = unsafe { sym(lib, "OfxGetPlugin") };
    assert!(count() >= 1);
    assert!(get(count()).is_null() && get(-1).is_null());
    let plugin = (0..count())
        .map(|i| unsafe { &*get(i) })
        .find(|p| unsafe { CStr::from_ptr(p.pluginIdentifier) }.to_str() == Ok("org.shapecomp.Recomposite"))
        .expect("Recomposite in the plugin table");
    assert_eq!(unsafe { CStr::from_ptr(plugin.pluginApi) }.to_str(), Ok(kOfxImageEffectPluginApi));
    assert_eq!(plugin.apiVersion, 1);
    unsafe { (plugin.setHost.unwrap())(&host as *const OfxHost as *mut OfxHost) };
    let p = Plugin { main: plugin.mainEntry.unwrap() };

    // Load, describe, describe in context.
    assert_eq!(p.call(kOfxActionLoad, std::ptr::null(), None, None), kOfxStatOK);
    let desc = Box::new(Effect::default());
    assert_eq!(p.call(kOfxActionDescribe, desc.handle(), None, None), kOfxStatOK);
    assert_eq!(desc.props.str(kOfxImageEffectPluginPropGrouping, 0).as_deref(), Some("Shapecomp"));
    assert_eq!(desc.props.strs(kOfxImageEffectPropSupportedContexts), vec![kOfxImageEffectContextGeneral]);
    assert_eq!(desc.props.strs(kOfxImageEffectPropSupportedPixelDepths), vec![kOfxBitDepthFloat]);
    assert_eq!(desc.props.int(kOfxImageEffectPropSupportsTiles, 0), Some(0));
    assert_eq!(
        desc.props.str(kOfxImageEffectPluginRenderThreadSafety, 0).as_deref(),
        Some(kOfxImageEffectRenderInstanceSafe)
    );
    let ctx = Props::default();
    ctx.set_str(kOfxImageEffectPropContext, &[kOfxImageEffectContextGeneral]);
    assert_eq!(p.call(kOfxImageEffectActionDescribeInContext, desc.handle(), Some(&ctx), None), kOfxStatOK);
    let names: Vec<String> = desc.clips.lock().unwrap().iter().map(|c| c.name.clone()).collect();
    for n in [
        "Output",
        "Source",
        "Diffuse",
        "Reflection",
        "Normal",
        "ModifiedNormal",
        "ID",
        "AO",
        "ReflOcc",
        "Albedo",
        "SpecColor",
        "Depth",
    ] {
        assert!(names.iter().any(|c| c == n), "clip {n} not defined: {names:?}");
    }
    assert_eq!(desc.clip("Normal").unwrap().props.int(kOfxImageClipPropOptional, 0), Some(0));
    assert_eq!(desc.clip("ReflOcc").unwrap().props.int(kOfxImageClipPropOptional, 0), Some(1));
    for n in [
        "kD",
        "kR",
        "epsilon",
        "transportDistance",
        "fresnel",
        "bumpShadowing",
        "composition",
        "gamma",
        "normalSpace",
        "cameraFile",
        "ids",
    ] {
        assert!(desc.param(n).is_some(), "parameter {n} not defined");
    }

    // Instance on the sample scene: world-space normals with the sample's camera.
    let inst = Box::new(desc.instantiate(kOfxImageEffectContextGeneral));
    assert_eq!(p.call(kOfxActionCreateInstance, inst.handle(), None, None), kOfxStatOK);
    *inst.param("normalSpace").unwrap().value.lock().unwrap() = Value::Int(vec![1]);
    *inst.param("cameraFile").unwrap().value.lock().unwrap() =
        Value::Str(vec![CString::new(format!("{DIR}/camera.json")).unwrap()]);
    let scene = load_scene();
    let (w, h) = (scene.w, scene.h);
    connect_scene(&inst, &scene, false, &[]);

    let prefs = Props::default();
    assert_eq!(p.call(kOfxImageEffectActionGetClipPreferences, inst.handle(), None, Some(&prefs)), kOfxStatOK);
    assert_eq!(prefs.str("OfxImageClipPropComponents_Output", 0).as_deref(), Some(kOfxImageComponentRGBA));
    assert_eq!(prefs.str(kOfxImageEffectPropPreMultiplication, 0).as_deref(), Some(kOfxImagePreMultiplied));
    let t = Props::default();
    t.set(kOfxPropTime, Value::Dbl(vec![0.0]));
    t.set(kOfxImageEffectPropRenderScale, Value::Dbl(vec![1.0, 1.0]));
    let rod = Props::default();
    assert_eq!(p.call(kOfxImageEffectActionGetRegionOfDefinition, inst.handle(), Some(&t), Some(&rod)), kOfxStatOK);
    assert_eq!(rod.dbls(kOfxImageEffectPropRegionOfDefinition), vec![0.0, 0.0, w as f64, h as f64]);

    // Whole frame.
    let want = scene.library(1.0, &[]);
    let starts = PROGRESS_STARTS.load(Ordering::SeqCst);
    let t0 = std::time::Instant::now();
    let (st, got) = render(&p, &inst, w, h, 1.0, false);
    let first = t0.elapsed();
    assert_eq!(st, kOfxStatOK, "render failed: {}", last_error());
    assert_same("whole frame", &got, &want);
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts + 1, "one reconstruction");
    let t1 = std::time::Instant::now();
    let (_, again) = render(&p, &inst, w, h, 1.0, false);
    eprintln!(
        "{w}x{h} render through the host: first {first:?} (reconstruct + recomposite), cached {:?}",
        t1.elapsed()
    );
    assert_same("cached render", &again, &want);

    // Negative row bytes everywhere (inputs and output): same result, from the cache.
    connect_scene(&inst, &scene, true, &[]);
    let (st, got) = render(&p, &inst, w, h, 1.0, true);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_same("negative row bytes", &got, &want);
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts + 1, "the same passes hit the cache");

    // 8 threads render the instance at once.
    let outs: Vec<(OfxStatus, Vec<f32>)> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..8).map(|_| s.spawn(|| render(&p, &inst, w, h, 1.0, false))).collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (i, (st, o)) in outs.iter().enumerate() {
        assert_eq!(*st, kOfxStatOK);
        assert_same(&format!("thread {i}"), o, &want);
    }

    // kD changed: recomposited from the cached environments.
    *inst.param("kD").unwrap().value.lock().unwrap() = Value::Dbl(vec![0.5]);
    let ch = Props::default();
    ch.set_str(kOfxPropType, &[kOfxTypeParameter]);
    ch.set_str(kOfxPropName, &["kD"]);
    ch.set_str(kOfxPropChangeReason, &["OfxChangeUserEdited"]);
    ch.set(kOfxPropTime, Value::Dbl(vec![0.0]));
    ch.set(kOfxImageEffectPropRenderScale, Value::Dbl(vec![1.0, 1.0]));
    let s = p.call(kOfxActionInstanceChanged, inst.handle(), Some(&ch), None);
    assert!(s == kOfxStatOK || s == kOfxStatReplyDefault, "{s}");
    let (st, got) = render(&p, &inst, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_same("kD = 0.5", &got, &scene.library(0.5, &[]));
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts + 1, "kD does not reconstruct");
    *inst.param("kD").unwrap().value.lock().unwrap() = Value::Dbl(vec![1.0]);

    // The lighting turned and tinted: relit from the cached environments, as the library
    // relights.
    for n in ["lightingYaw", "lightingPitch", "lightingRoll", "rougher", "diffuseTint", "reflectionTint"] {
        assert!(desc.param(n).is_some(), "parameter {n} not defined");
    }
    *inst.param("lightingYaw").unwrap().value.lock().unwrap() = Value::Dbl(vec![25.0]);
    *inst.param("diffuseTint").unwrap().value.lock().unwrap() = Value::Dbl(vec![1.2, 1.0, 0.8]);
    let (st, got) = render(&p, &inst, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    let edit = LightingEdit {
        rotation: Quat::from_rotation_y(25f32.to_radians()),
        diffuse_tint: Vec3::new(1.2, 1.0, 0.8),
        ..LightingEdit::default()
    };
    let relit = scene.relit(&edit);
    assert_same("relit", &got, &relit);
    assert!(relit.iter().zip(&want).any(|(a, b)| a != b), "the relight changed nothing");
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts + 1, "relighting does not reconstruct");
    *inst.param("lightingYaw").unwrap().value.lock().unwrap() = Value::Dbl(vec![0.0]);
    *inst.param("diffuseTint").unwrap().value.lock().unwrap() = Value::Dbl(vec![1.0, 1.0, 1.0]);
    *inst.param("rougher").unwrap().value.lock().unwrap() = Value::Dbl(vec![-1.0]);
    let (st, _) = render(&p, &inst, w, h, 1.0, false);
    assert_eq!(st, kOfxStatFailed);
    assert!(last_error().contains("rougher"), "{}", last_error());
    *inst.param("rougher").unwrap().value.lock().unwrap() = Value::Dbl(vec![0.0]);

    // Render scale 0.5: the host gives half-size passes; reconstructed at that scale.
    let half = scene.half();
    connect_scene(&inst, &half, false, &[]);
    let (st, got) = render(&p, &inst, half.w, half.h, 0.5, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_same("render scale 0.5", &got, &half.library_at_scale(1.0, &[], 0.5));
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts + 2);

    // An optional clip connected but without an image (Resolve) counts as absent.
    connect_scene(&inst, &scene, false, &[]);
    *inst.clip("ReflOcc").unwrap().image.lock().unwrap() = None;
    let (st, got) = render(&p, &inst, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_same("ReflOcc without image", &got, &scene.library(1.0, &["ReflOcc"]));

    // Mismatched clip sizes: failed, with a message naming the clip.
    connect_scene(&inst, &scene, false, &[]);
    let small = &half.clips.iter().find(|c| c.0 == "Normal").unwrap().1;
    let data: Vec<f32> = small.view().row(0).iter().copied().cycle().take(half.w * half.h * 4).collect();
    *inst.clip("Normal").unwrap().image.lock().unwrap() =
        Some(Arc::new(Mutex::new(HostImage::from_top_down(&data, half.w, half.h, 4, (0, 0), false, 0))));
    let n = MESSAGES.lock().unwrap().len();
    let (st, _) = render(&p, &inst, w, h, 1.0, false);
    assert_eq!(st, kOfxStatFailed);
    assert!(MESSAGES.lock().unwrap().len() > n && last_error().contains("Normal"), "{}", last_error());

    // Missing Normal.
    let normal = inst.clip("Normal").unwrap();
    normal.props.set(kOfxImageClipPropConnected, Value::Int(vec![0]));
    *normal.image.lock().unwrap() = None;
    let (st, _) = render(&p, &inst, w, h, 1.0, false);
    assert_eq!(st, kOfxStatFailed);
    assert!(last_error().contains("Normal") && last_error().contains("required"), "{}", last_error());

    // A bad ids value (a glob, which needs a Cryptomatte manifest) is reported when changed.
    *inst.param("ids").unwrap().value.lock().unwrap() = Value::Str(vec![CString::new("1 x*").unwrap()]);
    ch.set_str(kOfxPropName, &["ids"]);
    assert_eq!(p.call(kOfxActionInstanceChanged, inst.handle(), Some(&ch), None), kOfxStatFailed);
    assert!(last_error().contains("'x*' is a glob"), "{}", last_error());
    assert!(MESSAGES.lock().unwrap().iter().all(|m| m.0 == kOfxMessageError));

    // An unknown action is not trapped; a NULL handle is an error, not a crash.
    assert_eq!(p.call("OfxActionNoSuchThing", inst.handle(), None, None), kOfxStatReplyDefault);
    assert_eq!(p.call(kOfxImageEffectActionRender, std::ptr::null(), None, None), kOfxStatErrBadHandle);

    assert_eq!(p.call(kOfxActionPurgeCaches, inst.handle(), None, None), kOfxStatOK);
    assert_eq!(p.call(kOfxActionDestroyInstance, inst.handle(), None, None), kOfxStatOK);
    assert_eq!(IMAGES_OUT.load(Ordering::SeqCst), 0, "every fetched image was released");
    assert_eq!(p.call(kOfxActionUnload, std::ptr::null(), None, None), kOfxStatOK);
}
