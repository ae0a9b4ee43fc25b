//! The OpenFX bundle's binary driven by a test host (`tests/ofx_host/host.rs`): load →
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
//! The library is `libshapecomp.so` from this build (next to the test executable, else in
//! `<target>/<profile>/`, else built with `cargo build --lib`); the C shim providing the
//! host's variadic functions (`tests/ofx_host/varargs.c`) is compiled with `$CC` (default
//! `cc`).

#[path = "ofx_host/host.rs"]
mod host;

use host::*;
use shapecomp::core::camera::Camera;
use shapecomp::core::frame::{FrameInputs, NormalSpace, ShadingInput};
use shapecomp::core::image::Image;
use shapecomp::core::recomposite::{recomposite, RecompositeParams, DEFAULT_EPSILON};
use shapecomp::core::reconstruct::{reconstruct, ReconstructOptions};
use shapecomp::io::exr::ChannelSet;
use shapecomp::io::passes::{modified_normals, MappingOptions, PassSet};
use shapecomp::ofx::bindings::*;
use std::ffi::{c_int, c_void, CStr, CString};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sample");

fn lib_path() -> PathBuf {
    let name = format!("{}shapecomp{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX);
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap().to_path_buf();
    let profile_dir = deps.parent().unwrap().to_path_buf();
    for dir in [&deps, &profile_dir] {
        if dir.join(&name).is_file() {
            return dir.join(&name);
        }
    }
    let profile = profile_dir.file_name().and_then(|p| p.to_str()).unwrap_or("debug");
    let profile = if profile == "debug" { "dev" } else { profile };
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let ok = Command::new(&cargo)
        .args(["build", "--lib", "--profile", profile])
        .env("CARGO_TARGET_DIR", profile_dir.parent().unwrap())
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .is_ok_and(|s| s.success());
    assert!(ok, "cargo build --lib failed");
    [deps, profile_dir].into_iter().map(|d| d.join(&name)).find(|p| p.is_file()).expect("libshapecomp not found")
}

fn build_shim() -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("ofx_host");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("libofxshim.so");
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ofx_host/varargs.c");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let st = Command::new(&cc)
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-shared", "-fPIC", "-o"])
        .arg(&out)
        .arg(&src)
        .status()
        .unwrap_or_else(|e| panic!("cannot run {cc}: {e}"));
    assert!(st.success(), "compiling the host shim failed");
    out
}

fn dlopen(p: &Path) -> *mut c_void {
    let c = CString::new(p.to_str().unwrap()).unwrap();
    let h = unsafe { libc::dlopen(c.as_ptr(), libc::RTLD_NOW | libc::RTLD_LOCAL) };
    assert!(!h.is_null(), "dlopen {} failed: {:?}", p.display(), unsafe { CStr::from_ptr(libc::dlerror()) });
    h
}

unsafe fn sym<T: Copy>(lib: *mut c_void, s: &str) -> T {
    let c = CString::new(s).unwrap();
    let p = unsafe { libc::dlsym(lib, c.as_ptr()) };
    assert!(!p.is_null(), "symbol {s} missing");
    unsafe { std::mem::transmute_copy(&p) }
}

/// The sample's passes as the float images a Nuke-like host hands over (one per clip).
struct Scene {
    w: usize,
    h: usize,
    /// (clip, top-down data, channels)
    clips: Vec<(&'static str, Image)>,
    camera_json: String,
}

fn rgba(img: &Image, fill: f32) -> Image {
    let v = img.view();
    let mut out = Image::filled(v.width(), v.height(), 4, fill);
    for y in 0..v.height() {
        for x in 0..v.width() {
            let p = v.pixel(x, y);
            out.pixel_mut(x, y)[..p.len().min(4)].copy_from_slice(&p[..p.len().min(4)]);
        }
    }
    out
}

fn first_channel(img: &Image) -> Image {
    let v = img.view();
    let mut out = Image::filled(v.width(), v.height(), 1, 0.0);
    for y in 0..v.height() {
        for x in 0..v.width() {
            out.pixel_mut(x, y)[0] = v.pixel(x, y)[0];
        }
    }
    out
}

/// The total of a shading term as RGBA, and its colour as RGBA.
fn total(s: &ShadingInput, w: usize, h: usize) -> (Image, Image) {
    let (mut t, mut c) = (Image::filled(w, h, 4, 1.0), Image::filled(w, h, 4, 1.0));
    for y in 0..h {
        for x in 0..w {
            t.pixel_mut(x, y)[..3].copy_from_slice(&s.total_at(x, y).to_array());
            c.pixel_mut(x, y)[..3].copy_from_slice(&s.color_at(x, y).to_array());
        }
    }
    (t, c)
}

fn load_scene() -> Scene {
    let passes = PassSet::read(format!("{DIR}/passes.exr"), &MappingOptions::default()).unwrap();
    let bumped = ChannelSet::read(format!("{DIR}/bumped.exr")).unwrap();
    let modified = modified_normals(&bumped, None, None).unwrap();
    let (w, h) = (passes.width, passes.height);
    let (d, albedo) = total(&passes.diffuse.input(), w, h);
    let refl = passes.reflection.as_ref().unwrap();
    let (r, spec) = total(&refl.input(), w, h);
    let clips = vec![
        ("Source", rgba(&passes.beauty, 1.0)),
        ("Diffuse", d),
        ("Albedo", albedo),
        ("Reflection", r),
        ("SpecColor", spec),
        ("Normal", rgba(&passes.normal, 0.0)),
        ("ModifiedNormal", rgba(&modified, 0.0)),
        ("ID", first_channel(passes.id.as_ref().unwrap())),
        ("AO", rgba(passes.ao.as_ref().unwrap(), 1.0)),
        ("ReflOcc", first_channel(passes.reflection_occlusion.as_ref().unwrap())),
        ("Depth", first_channel(passes.depth.as_ref().unwrap())),
    ];
    Scene { w, h, clips, camera_json: std::fs::read_to_string(format!("{DIR}/camera.json")).unwrap() }
}

impl Scene {
    fn get(&self, n: &str) -> Option<&Image> {
        self.clips.iter().find(|(c, _)| *c == n).map(|(_, i)| i)
    }
    /// Every second pixel (nearest), as a host would give at render scale 0.5.
    fn half(&self) -> Scene {
        let (w, h) = (self.w / 2, self.h / 2);
        let clips = self
            .clips
            .iter()
            .map(|(n, img)| {
                let c = img.view().channels();
                let mut o = Image::filled(w, h, c, 0.0);
                for y in 0..h {
                    for x in 0..w {
                        o.pixel_mut(x, y).copy_from_slice(img.pixel(2 * x, 2 * y));
                    }
                }
                (*n, o)
            })
            .collect();
        Scene { w, h, clips, camera_json: self.camera_json.clone() }
    }

    /// What the library gives on these inputs (kD as given, other parameters default).
    fn library(&self, k_diffuse: f32, without: &[&str]) -> Vec<f32> {
        let g = |n: &str| if without.contains(&n) { None } else { self.get(n).map(Image::view) };
        let beauty = g("Source").unwrap();
        let mut alpha = Image::filled(self.w, self.h, 1, 0.0);
        for y in 0..self.h {
            for x in 0..self.w {
                alpha.pixel_mut(x, y)[0] = beauty.pixel(x, y)[3];
            }
        }
        let mut f = FrameInputs::new(
            beauty,
            ShadingInput::Total { shading: g("Diffuse").unwrap(), color: g("Albedo") },
            g("Normal").unwrap(),
        );
        f.reflection = g("Reflection").map(|r| ShadingInput::Total { shading: r, color: g("SpecColor") });
        f.normal_space = NormalSpace::World;
        f.id = g("ID");
        f.ao = g("AO");
        f.reflection_occlusion = g("ReflOcc");
        f.depth = g("Depth");
        f.alpha = Some(alpha.view());
        f.camera = Some(Camera::from_json(&self.camera_json).unwrap());
        let modified = g("ModifiedNormal").unwrap();
        let (envs, _) = reconstruct(&f, Some(&modified), &ReconstructOptions::default(), &mut |_, _| {}).unwrap();
        let params = RecompositeParams {
            k_diffuse,
            epsilon: ((f64::from(DEFAULT_EPSILON.to_degrees())) as f32).to_radians(),
            ..RecompositeParams::default()
        };
        let mut out = Image::filled(self.w, self.h, 4, 0.0);
        recomposite(&f, &modified, &envs, &params, &mut out.view_mut()).unwrap();
        let v = out.view();
        (0..self.h).flat_map(|y| v.row(y).to_vec()).collect()
    }
}

struct Plugin {
    main: OfxPluginEntryPoint,
}

impl Plugin {
    fn call(
        &self,
        action: &str,
        handle: *const c_void,
        in_args: Option<&Props>,
        out_args: Option<&Props>,
    ) -> OfxStatus {
        let a = CString::new(action).unwrap();
        let h = |p: Option<&Props>| p.map_or(std::ptr::null_mut(), Props::handle);
        unsafe { (self.main)(a.as_ptr(), handle, h(in_args), h(out_args)) }
    }
}

fn connect(inst: &Effect, scene: &Scene, negative: bool) {
    for (name, img) in &scene.clips {
        let v = img.view();
        let data: Vec<f32> = (0..v.height()).flat_map(|y| v.row(y).to_vec()).collect();
        let hi = HostImage::from_top_down(&data, v.width(), v.height(), v.channels(), (0, 0), negative, 2);
        let clip = inst.clip(name).unwrap_or_else(|| panic!("clip {name} not defined"));
        clip.props.set(kOfxImageClipPropConnected, Value::Int(vec![1]));
        *clip.image.lock().unwrap() = Some(Arc::new(Mutex::new(hi)));
    }
}

fn render_args(w: usize, h: usize, scale: f64) -> Props {
    let a = Props::default();
    a.set(kOfxPropTime, Value::Dbl(vec![0.0]));
    a.set_str(kOfxImageEffectPropFieldToRender, &[kOfxImageFieldNone]);
    a.set(kOfxImageEffectPropRenderWindow, Value::Int(vec![0, 0, w as i32, h as i32]));
    a.set(kOfxImageEffectPropRenderScale, Value::Dbl(vec![scale, scale]));
    a.set(kOfxImageEffectPropSequentialRenderStatus, Value::Int(vec![0]));
    a.set(kOfxImageEffectPropInteractiveRenderStatus, Value::Int(vec![1]));
    a
}

/// Renders on this thread into a fresh output image; returns the status and the output
/// top-down.
fn render(p: &Plugin, inst: &Effect, w: usize, h: usize, scale: f64, negative: bool) -> (OfxStatus, Vec<f32>) {
    let out = Arc::new(Mutex::new(HostImage::blank([0, 0, w as i32, h as i32], negative)));
    OUTPUT.with(|o| *o.borrow_mut() = Some(out.clone()));
    let st = p.call(kOfxImageEffectActionRender, inst.handle(), Some(&render_args(w, h, scale)), None);
    OUTPUT.with(|o| *o.borrow_mut() = None);
    let data = out.lock().unwrap().to_top_down();
    (st, data)
}

fn assert_same(what: &str, got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len(), "{what}: sizes differ");
    let diff = got.iter().zip(want).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
    assert_eq!(diff, 0, "{what}: {diff} of {} samples differ from the library", got.len());
}

fn last_error() -> String {
    MESSAGES.lock().unwrap().last().map(|m| m.1.clone()).unwrap_or_default()
}

#[test]
fn recomposite_node_in_a_test_host_matches_the_library() {
    let lib = dlopen(&lib_path());
    let shim = dlopen(&build_shim());
    let suites = host::init(shim);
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
    for n in ["kD", "kR", "epsilon", "composition", "gamma", "normalSpace", "cameraFile", "ids"] {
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
    connect(&inst, &scene, false);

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
    connect(&inst, &scene, true);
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

    // Render scale 0.5: the host gives half-size passes; reconstructed at that scale.
    let half = scene.half();
    connect(&inst, &half, false);
    let (st, got) = render(&p, &inst, half.w, half.h, 0.5, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_same("render scale 0.5", &got, &half.library(1.0, &[]));
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts + 2);

    // An optional clip connected but without an image (Resolve) counts as absent.
    connect(&inst, &scene, false);
    *inst.clip("ReflOcc").unwrap().image.lock().unwrap() = None;
    let (st, got) = render(&p, &inst, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_same("ReflOcc without image", &got, &scene.library(1.0, &["ReflOcc"]));

    // Mismatched clip sizes: failed, with a message naming the clip.
    connect(&inst, &scene, false);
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

    // A bad ids value is reported when changed.
    *inst.param("ids").unwrap().value.lock().unwrap() = Value::Str(vec![CString::new("1 x").unwrap()]);
    ch.set_str(kOfxPropName, &["ids"]);
    assert_eq!(p.call(kOfxActionInstanceChanged, inst.handle(), Some(&ch), None), kOfxStatFailed);
    assert!(last_error().contains("'x' is not a number"), "{}", last_error());
    assert!(MESSAGES.lock().unwrap().iter().all(|m| m.0 == kOfxMessageError));

    // An unknown action is not trapped; a NULL handle is an error, not a crash.
    assert_eq!(p.call("OfxActionNoSuchThing", inst.handle(), None, None), kOfxStatReplyDefault);
    assert_eq!(p.call(kOfxImageEffectActionRender, std::ptr::null(), None, None), kOfxStatErrBadHandle);

    assert_eq!(p.call(kOfxActionPurgeCaches, inst.handle(), None, None), kOfxStatOK);
    assert_eq!(p.call(kOfxActionDestroyInstance, inst.handle(), None, None), kOfxStatOK);
    assert_eq!(IMAGES_OUT.load(Ordering::SeqCst), 0, "every fetched image was released");
    assert_eq!(p.call(kOfxActionUnload, std::ptr::null(), None, None), kOfxStatOK);
}
