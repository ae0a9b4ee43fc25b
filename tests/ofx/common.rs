//! What the host-harness tests share: finding and loading the plugin binary, the host shim,
//! one plugin's entry point, the sample scene as float clips, connecting clips and
//! rendering into a fresh output image.
#![allow(dead_code)]

use super::host::*;
use shapecomp::core::camera::Camera;
use shapecomp::core::frame::{FrameInputs, NormalSpace, ShadingInput};
use shapecomp::core::image::Image;
use shapecomp::core::recomposite::DEFAULT_EPSILON;
use shapecomp::io::exr::ChannelSet;
use shapecomp::io::passes::{modified_normals, MappingOptions, PassSet};
use shapecomp::ofx::bindings::*;
use std::ffi::{c_int, c_void, CStr, CString};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, Mutex};

/// Serialises the tests of this crate: the host's suites, messages and counters are
/// process-wide, so one test drives the host at a time. A test that failed while holding
/// the guard does not stop the others.
pub fn one_host_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static HOST: Mutex<()> = Mutex::new(());
    HOST.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

pub const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sample");

/// The library's ε as the nodes use it by default: their parameter holds it in degrees, as
/// an f64, and converts it back.
pub fn node_default_epsilon() -> f32 {
    ((f64::from(DEFAULT_EPSILON.to_degrees())) as f32).to_radians()
}

/// `libshapecomp.so` of this build (built with `cargo build --lib` when absent).
pub fn lib_path() -> PathBuf {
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

/// Compiles the C shim of the host's variadic functions into `<tmp>/<dir>/`.
pub fn build_shim(dir: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("libofxshim.so");
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ofx/varargs.c");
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

pub fn dlopen(p: &Path) -> *mut c_void {
    let c = CString::new(p.to_str().unwrap()).unwrap();
    let h = unsafe { libc::dlopen(c.as_ptr(), libc::RTLD_NOW | libc::RTLD_LOCAL) };
    assert!(!h.is_null(), "dlopen {} failed: {:?}", p.display(), unsafe { CStr::from_ptr(libc::dlerror()) });
    h
}

pub unsafe fn sym<T: Copy>(lib: *mut c_void, s: &str) -> T {
    let c = CString::new(s).unwrap();
    let p = unsafe { libc::dlsym(lib, c.as_ptr()) };
    assert!(!p.is_null(), "symbol {s} missing");
    unsafe { std::mem::transmute_copy(&p) }
}

pub struct Plugin {
    pub main: OfxPluginEntryPoint,
}

impl Plugin {
    pub fn call(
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

/// The loaded binary with the test host set.
pub struct Binary {
    pub lib: *mut c_void,
    pub host: Box<OfxHost>,
}

impl Binary {
    pub fn load(shim_dir: &str) -> Binary {
        let lib = dlopen(&lib_path());
        let shim = dlopen(&build_shim(shim_dir));
        let suites = init(shim);
        let host = Box::new(OfxHost { host: suites.host_props.handle(), fetchSuite: Some(fetch_suite) });
        let set_host: unsafe extern "C" fn(*const OfxHost) -> OfxStatus = unsafe { sym(lib, "OfxSetHost") };
        assert_eq!(unsafe { set_host(&*host) }, kOfxStatOK);
        Binary { lib, host }
    }

    /// The plugin `id`, host set, loaded (kOfxActionLoad).
    pub fn plugin(&self, id: &str) -> Plugin {
        let count: extern "C" fn() -> c_int = unsafe { sym(self.lib, "OfxGetNumberOfPlugins") };
        let get: extern "C" fn(c_int) -> *mut OfxPlugin = unsafe { sym(self.lib, "OfxGetPlugin") };
        let plugin = (0..count())
            .map(|i| unsafe { &*get(i) })
            .find(|p| unsafe { CStr::from_ptr(p.pluginIdentifier) }.to_str() == Ok(id))
            .unwrap_or_else(|| panic!("{id} in the plugin table"));
        unsafe { (plugin.setHost.unwrap())(&*self.host as *const OfxHost as *mut OfxHost) };
        let p = Plugin { main: plugin.mainEntry.unwrap() };
        assert_eq!(p.call(kOfxActionLoad, std::ptr::null(), None, None), kOfxStatOK);
        p
    }
}

/// Describes the plugin (and in the General context) into a descriptor.
pub fn describe(p: &Plugin) -> Box<Effect> {
    let desc = Box::new(Effect::default());
    assert_eq!(p.call(kOfxActionDescribe, desc.handle(), None, None), kOfxStatOK);
    let ctx = Props::default();
    ctx.set_str(kOfxImageEffectPropContext, &[kOfxImageEffectContextGeneral]);
    assert_eq!(p.call(kOfxImageEffectActionDescribeInContext, desc.handle(), Some(&ctx), None), kOfxStatOK);
    desc
}

/// An instance of a described plugin (kOfxActionCreateInstance).
pub fn instance(p: &Plugin, desc: &Effect) -> Box<Effect> {
    let inst = Box::new(desc.instantiate(kOfxImageEffectContextGeneral));
    assert_eq!(p.call(kOfxActionCreateInstance, inst.handle(), None, None), kOfxStatOK);
    inst
}

pub fn set_param(inst: &Effect, name: &str, v: Value) {
    *inst.param(name).unwrap_or_else(|| panic!("no parameter {name}")).value.lock().unwrap() = v;
}

pub fn set_str_param(inst: &Effect, name: &str, v: &str) {
    set_param(inst, name, Value::Str(vec![CString::new(v).unwrap()]));
}

/// The sample's passes as the float images a Nuke-like host hands over (one per clip).
pub struct Scene {
    pub w: usize,
    pub h: usize,
    pub clips: Vec<(&'static str, Image)>,
    pub camera_json: String,
}

pub fn rgba(img: &Image, fill: f32) -> Image {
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

pub fn first_channel(img: &Image) -> Image {
    let v = img.view();
    let mut out = Image::filled(v.width(), v.height(), 1, 0.0);
    for y in 0..v.height() {
        for x in 0..v.width() {
            out.pixel_mut(x, y)[0] = v.pixel(x, y)[0];
        }
    }
    out
}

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

pub fn load_scene() -> Scene {
    load_scene_from(DIR)
}

/// The scene of another directory holding `passes.exr`, `bumped.exr` and `camera.json`.
pub fn load_scene_from(dir: &str) -> Scene {
    let passes = PassSet::read(format!("{dir}/passes.exr"), &MappingOptions::default()).unwrap();
    let bumped = ChannelSet::read(format!("{dir}/bumped.exr")).unwrap();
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
    Scene { w, h, clips, camera_json: std::fs::read_to_string(format!("{dir}/camera.json")).unwrap() }
}

impl Scene {
    pub fn get(&self, n: &str) -> Option<&Image> {
        self.clips.iter().find(|(c, _)| *c == n).map(|(_, i)| i)
    }

    /// The Source clip's alpha, the library's coverage input.
    pub fn alpha(&self) -> Image {
        let b = self.get("Source").unwrap();
        let mut a = Image::filled(self.w, self.h, 1, 0.0);
        for y in 0..self.h {
            for x in 0..self.w {
                a.pixel_mut(x, y)[0] = b.pixel(x, y)[3];
            }
        }
        a
    }

    /// The scene's frame as the library sees it: world-space normals, `camera`, coverage
    /// `alpha` (see [`Self::alpha`]), and the clips in `without` left out.
    pub fn frame<'a>(&'a self, alpha: &'a Image, camera: Camera, without: &[&str]) -> FrameInputs<'a> {
        let g = |n: &str| if without.contains(&n) { None } else { self.get(n).map(Image::view) };
        let mut f = FrameInputs::new(
            g("Source").unwrap(),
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
        f.camera = Some(camera);
        f
    }

    /// [`Self::frame`] with the sample's camera.
    pub fn sample_frame<'a>(&'a self, alpha: &'a Image, without: &[&str]) -> FrameInputs<'a> {
        self.frame(alpha, Camera::from_json(&self.camera_json).unwrap(), without)
    }
    /// Every second pixel (nearest), as a host would give at render scale 0.5.
    pub fn half(&self) -> Scene {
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
}

/// Hands `img` to clip `name` (connected), bottom-up with padded rows; `negative` lays the
/// rows out with negative row bytes.
pub fn connect(inst: &Effect, name: &str, img: &Image, negative: bool) {
    let v = img.view();
    let data: Vec<f32> = (0..v.height()).flat_map(|y| v.row(y).to_vec()).collect();
    let hi = HostImage::from_top_down(&data, v.width(), v.height(), v.channels(), (0, 0), negative, 2);
    let clip = inst.clip(name).unwrap_or_else(|| panic!("clip {name} not defined"));
    clip.props.set(kOfxImageClipPropConnected, Value::Int(vec![1]));
    *clip.image.lock().unwrap() = Some(Arc::new(Mutex::new(hi)));
}

pub fn disconnect(inst: &Effect, name: &str) {
    let clip = inst.clip(name).unwrap_or_else(|| panic!("clip {name} not defined"));
    clip.props.set(kOfxImageClipPropConnected, Value::Int(vec![0]));
    *clip.image.lock().unwrap() = None;
}

/// Labels every connected pass clip's image `{clip}@{generation}`, except the clips in
/// `unlabelled`, whose labels are removed.
pub fn label_images(inst: &Effect, scene: &Scene, generation: u32, unlabelled: &[&str]) {
    for (name, _) in &scene.clips {
        let Some(clip) = inst.clip(name) else { continue };
        if let Some(img) = clip.image.lock().unwrap().as_ref() {
            img.lock().unwrap().label = (!unlabelled.contains(name)).then(|| format!("{name}@{generation}"));
        }
    }
}

/// Connects every clip of the scene the instance has, except those in `without`.
pub fn connect_scene(inst: &Effect, scene: &Scene, negative: bool, without: &[&str]) {
    for (name, img) in &scene.clips {
        if !without.contains(name) && inst.clip(name).is_some() {
            connect(inst, name, img, negative);
        }
    }
}

pub fn render_args(window: [i32; 4], scale: f64) -> Props {
    let a = Props::default();
    a.set(kOfxPropTime, Value::Dbl(vec![0.0]));
    a.set_str(kOfxImageEffectPropFieldToRender, &[kOfxImageFieldNone]);
    a.set(kOfxImageEffectPropRenderWindow, Value::Int(window.to_vec()));
    a.set(kOfxImageEffectPropRenderScale, Value::Dbl(vec![scale, scale]));
    a.set(kOfxImageEffectPropSequentialRenderStatus, Value::Int(vec![0]));
    a.set(kOfxImageEffectPropInteractiveRenderStatus, Value::Int(vec![1]));
    a
}

/// Renders the window of a `w × h` output on this thread into a fresh output image
/// (filled with −7 first); returns the status and the output, top-down.
pub fn render_window(
    p: &Plugin,
    inst: &Effect,
    w: usize,
    h: usize,
    window: [i32; 4],
    scale: f64,
    negative: bool,
) -> (OfxStatus, Vec<f32>) {
    let out = Arc::new(Mutex::new(HostImage::blank([0, 0, w as i32, h as i32], negative)));
    OUTPUT.with(|o| *o.borrow_mut() = Some(out.clone()));
    let st = p.call(kOfxImageEffectActionRender, inst.handle(), Some(&render_args(window, scale)), None);
    OUTPUT.with(|o| *o.borrow_mut() = None);
    let data = out.lock().unwrap().to_top_down();
    (st, data)
}

pub fn render(p: &Plugin, inst: &Effect, w: usize, h: usize, scale: f64, negative: bool) -> (OfxStatus, Vec<f32>) {
    render_window(p, inst, w, h, [0, 0, w as i32, h as i32], scale, negative)
}

/// Top-down RGBA samples as an image.
pub fn image_of(data: &[f32], w: usize, h: usize) -> Image {
    let mut img = Image::filled(w, h, 4, 0.0);
    for y in 0..h {
        for x in 0..w {
            img.pixel_mut(x, y).copy_from_slice(&data[(y * w + x) * 4..][..4]);
        }
    }
    img
}

pub fn assert_same(what: &str, got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len(), "{what}: sizes differ");
    let diff = got.iter().zip(want).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
    assert_eq!(diff, 0, "{what}: {diff} of {} samples differ", got.len());
}

pub fn samples(img: &Image) -> Vec<f32> {
    let v = img.view();
    (0..v.height()).flat_map(|y| v.row(y).to_vec()).collect()
}

pub fn last_error() -> String {
    MESSAGES.lock().unwrap().last().map(|m| m.1.clone()).unwrap_or_default()
}

/// The region of definition the instance declares at `scale`.
pub fn rod(p: &Plugin, inst: &Effect, scale: f64) -> Vec<f64> {
    let t = Props::default();
    t.set(kOfxPropTime, Value::Dbl(vec![0.0]));
    t.set(kOfxImageEffectPropRenderScale, Value::Dbl(vec![scale, scale]));
    let out = Props::default();
    assert_eq!(
        p.call(kOfxImageEffectActionGetRegionOfDefinition, inst.handle(), Some(&t), Some(&out)),
        kOfxStatOK,
        "{}",
        last_error()
    );
    out.dbls(kOfxImageEffectPropRegionOfDefinition)
}
