//! A minimal OpenFX host: property sets as hash maps behind opaque handles, effects with
//! clips and parameters, host-owned images (bottom-up, signed row bytes, padded rows), and
//! the property, image effect, parameter, memory, multithread, message and progress suites.
//! Variadic suite functions come from `varargs.c` (compiled by the test) and call back here.
// Clips and parameters are boxed so that their addresses (the handles) never move.
#![allow(non_snake_case, non_upper_case_globals, dead_code, clippy::missing_safety_doc, clippy::vec_box)]

use shapecomp::ofx::bindings::*;
use std::cell::RefCell;
use std::collections::HashMap;
use std::ffi::{c_char, c_double, c_int, c_uint, c_void, CStr, CString};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, OnceLock};

#[derive(Debug, Clone)]
pub enum Value {
    Ptr(Vec<usize>),
    Str(Vec<CString>),
    Dbl(Vec<f64>),
    Int(Vec<i32>),
}

/// A property set; its address is the `OfxPropertySetHandle`.
#[derive(Default)]
pub struct Props(pub Mutex<HashMap<String, Value>>);

impl Props {
    pub fn handle(&self) -> OfxPropertySetHandle {
        self as *const Props as OfxPropertySetHandle
    }
    pub fn set(&self, name: &str, v: Value) {
        self.0.lock().unwrap().insert(name.to_string(), v);
    }
    pub fn set_str(&self, name: &str, v: &[&str]) {
        self.set(name, Value::Str(v.iter().map(|s| CString::new(*s).unwrap()).collect()));
    }
    pub fn get(&self, name: &str) -> Option<Value> {
        self.0.lock().unwrap().get(name).cloned()
    }
    pub fn str(&self, name: &str, i: usize) -> Option<String> {
        match self.get(name)? {
            Value::Str(v) => v.get(i).map(|s| s.to_string_lossy().into_owned()),
            _ => None,
        }
    }
    pub fn strs(&self, name: &str) -> Vec<String> {
        match self.get(name) {
            Some(Value::Str(v)) => v.iter().map(|s| s.to_string_lossy().into_owned()).collect(),
            _ => vec![],
        }
    }
    pub fn int(&self, name: &str, i: usize) -> Option<i32> {
        match self.get(name)? {
            Value::Int(v) => v.get(i).copied(),
            _ => None,
        }
    }
    pub fn dbls(&self, name: &str) -> Vec<f64> {
        match self.get(name) {
            Some(Value::Dbl(v)) => v,
            _ => vec![],
        }
    }
    fn cloned(&self) -> Props {
        Props(Mutex::new(self.0.lock().unwrap().clone()))
    }
}

/// A host-owned float image: `ptr` is pixel (x1, y1), the bottom-left.
pub struct HostImage {
    pub alloc: Vec<f32>,
    pub bounds: [i32; 4],
    pub row_bytes: i32,
    pub channels: usize,
    pub offset: usize,
    /// kOfxImageEffectPropPixelDepth of the image (the samples are always f32 here).
    pub depth: &'static str,
    /// kOfxImagePropUniqueIdentifier of the image, when the host labels it.
    pub label: Option<String>,
}

impl HostImage {
    /// From a top-down library image, bottom-up in memory with `pad` floats after each
    /// row; `negative` puts row y1 at the highest address (negative row bytes).
    pub fn from_top_down(
        data: &[f32],
        w: usize,
        h: usize,
        c: usize,
        origin: (i32, i32),
        negative: bool,
        pad: usize,
    ) -> HostImage {
        let stride = w * c + pad;
        let mut alloc = vec![f32::NAN; stride * h];
        for y in 0..h {
            // Host row y (from the bottom) is library row h - 1 - y.
            let mem_row = if negative { h - 1 - y } else { y };
            alloc[mem_row * stride..mem_row * stride + w * c]
                .copy_from_slice(&data[(h - 1 - y) * w * c..(h - y) * w * c]);
        }
        let row_bytes = (stride * 4) as i32;
        HostImage {
            alloc,
            bounds: [origin.0, origin.1, origin.0 + w as i32, origin.1 + h as i32],
            row_bytes: if negative { -row_bytes } else { row_bytes },
            channels: c,
            offset: if negative { (h - 1) * stride } else { 0 },
            depth: kOfxBitDepthFloat,
            label: None,
        }
    }
    pub fn blank(bounds: [i32; 4], negative: bool) -> HostImage {
        let (w, h) = ((bounds[2] - bounds[0]) as usize, (bounds[3] - bounds[1]) as usize);
        let mut i = HostImage::from_top_down(&vec![0.0; w * h * 4], w, h, 4, (bounds[0], bounds[1]), negative, 3);
        i.alloc.iter_mut().for_each(|v| *v = -7.0);
        i
    }
    pub fn width(&self) -> usize {
        (self.bounds[2] - self.bounds[0]) as usize
    }
    pub fn height(&self) -> usize {
        (self.bounds[3] - self.bounds[1]) as usize
    }
    /// Pixel (x, y) in host coordinates.
    pub fn pixel(&self, x: i32, y: i32) -> &[f32] {
        let row = self.offset as isize + (y - self.bounds[1]) as isize * (self.row_bytes / 4) as isize;
        let i = row as usize + (x - self.bounds[0]) as usize * self.channels;
        &self.alloc[i..i + self.channels]
    }
    /// Back to a top-down packed buffer.
    pub fn to_top_down(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.width() * self.height() * self.channels);
        for r in 0..self.height() as i32 {
            for x in self.bounds[0]..self.bounds[2] {
                out.extend_from_slice(self.pixel(x, self.bounds[3] - 1 - r));
            }
        }
        out
    }
}

pub struct Clip {
    pub name: String,
    pub props: Props,
    /// Served to clipGetImage; `None` with `connected` set = the Resolve quirk.
    pub image: Mutex<Option<Arc<Mutex<HostImage>>>>,
}

pub struct Param {
    pub name: String,
    pub kind: String,
    pub props: Props,
    pub value: Mutex<Value>,
}

#[derive(Default)]
pub struct ParamSet {
    pub props: Props,
    pub params: Mutex<Vec<Box<Param>>>,
}

#[derive(Default)]
pub struct Effect {
    pub props: Props,
    pub params: ParamSet,
    pub clips: Mutex<Vec<Box<Clip>>>,
}

impl Effect {
    pub fn handle(&self) -> *const c_void {
        self as *const Effect as *const c_void
    }
    pub fn clip(&self, name: &str) -> Option<&Clip> {
        let clips = self.clips.lock().unwrap();
        // The boxes are never removed while the effect lives.
        clips.iter().find(|c| c.name == name).map(|c| unsafe { &*(c.as_ref() as *const Clip) })
    }
    pub fn param(&self, name: &str) -> Option<&Param> {
        let ps = self.params.params.lock().unwrap();
        ps.iter().find(|c| c.name == name).map(|c| unsafe { &*(c.as_ref() as *const Param) })
    }
    /// An instance of a described effect: clips and parameters copied, values at defaults.
    pub fn instantiate(&self, context: &str) -> Effect {
        let e = Effect { props: self.props.cloned(), ..Default::default() };
        e.props.set_str(kOfxImageEffectPropContext, &[context]);
        e.props.set(kOfxPropInstanceData, Value::Ptr(vec![0]));
        for c in self.clips.lock().unwrap().iter() {
            let props = c.props.cloned();
            props.set(kOfxImageClipPropConnected, Value::Int(vec![0]));
            e.clips.lock().unwrap().push(Box::new(Clip { name: c.name.clone(), props, image: Mutex::new(None) }));
        }
        for p in self.params.params.lock().unwrap().iter() {
            let default = p.props.get(kOfxParamPropDefault).unwrap_or(Value::Dbl(vec![0.0]));
            e.params.params.lock().unwrap().push(Box::new(Param {
                name: p.name.clone(),
                kind: p.kind.clone(),
                props: p.props.cloned(),
                value: Mutex::new(default),
            }));
        }
        e
    }
}

/// Messages posted by the plugin: (type, text, persistent).
pub static MESSAGES: Mutex<Vec<(String, String, bool)>> = Mutex::new(Vec::new());
pub static PROGRESS_STARTS: AtomicUsize = AtomicUsize::new(0);
/// Progress calls in order: ("start", label), ("update", fraction), ("end", "").
pub static PROGRESS: Mutex<Vec<(&'static str, String)>> = Mutex::new(Vec::new());
/// progressUpdate answers kOfxStatReplyNo (the user asks to stop) from this many updates
/// after a start on (`usize::MAX`: never).
pub static PROGRESS_ABORT_AFTER: AtomicUsize = AtomicUsize::new(usize::MAX);
static UPDATES_SINCE_START: AtomicUsize = AtomicUsize::new(0);
/// What the image effect suite's abort() answers.
pub static ABORT: AtomicBool = AtomicBool::new(false);
pub static IMAGES_OUT: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// The output image of the render running on this thread.
    pub static OUTPUT: RefCell<Option<Arc<Mutex<HostImage>>>> = const { RefCell::new(None) };
    static THREAD_INDEX: RefCell<Option<u32>> = const { RefCell::new(None) };
}

unsafe fn name<'a>(p: *const c_char) -> &'a str {
    unsafe { CStr::from_ptr(p) }.to_str().unwrap_or("")
}
unsafe fn props<'a>(h: OfxPropertySetHandle) -> &'a Props {
    unsafe { &*(h as *const Props) }
}

macro_rules! setter {
    ($fn:ident, $t:ty, $variant:ident, $conv:expr) => {
        unsafe extern "C" fn $fn(h: OfxPropertySetHandle, p: *const c_char, i: c_int, v: $t) -> OfxStatus {
            let (ps, n) = unsafe { (props(h), name(p)) };
            let mut m = ps.0.lock().unwrap();
            let e = m.entry(n.to_string()).or_insert(Value::$variant(vec![]));
            if !matches!(e, Value::$variant(_)) {
                *e = Value::$variant(vec![]);
            }
            let Value::$variant(vec) = e else { unreachable!() };
            let i = i as usize;
            if vec.len() <= i {
                vec.resize(i + 1, Default::default());
            }
            vec[i] = $conv(v);
            kOfxStatOK
        }
    };
}
setter!(prop_set_pointer, *mut c_void, Ptr, |v: *mut c_void| v as usize);
setter!(prop_set_string, *const c_char, Str, |v: *const c_char| unsafe { CStr::from_ptr(v) }.to_owned());
setter!(prop_set_double, c_double, Dbl, |v| v);
setter!(prop_set_int, c_int, Int, |v| v);

macro_rules! getter {
    ($fn:ident, $t:ty, $variant:ident, $conv:expr) => {
        unsafe extern "C" fn $fn(h: OfxPropertySetHandle, p: *const c_char, i: c_int, out: *mut $t) -> OfxStatus {
            let (ps, n) = unsafe { (props(h), name(p)) };
            let m = ps.0.lock().unwrap();
            match m.get(n) {
                Some(Value::$variant(v)) => match v.get(i as usize) {
                    Some(x) => {
                        unsafe { *out = $conv(x) };
                        kOfxStatOK
                    }
                    None => kOfxStatErrBadIndex,
                },
                Some(_) => kOfxStatErrValue,
                None => kOfxStatErrUnknown,
            }
        }
    };
}
getter!(prop_get_pointer, *mut c_void, Ptr, |v: &usize| *v as *mut c_void);
getter!(prop_get_string, *mut c_char, Str, |v: &CString| v.as_ptr() as *mut c_char);
getter!(prop_get_double, c_double, Dbl, |v: &f64| *v);
getter!(prop_get_int, c_int, Int, |v: &i32| *v);

macro_rules! nstub {
    ($fn:ident, $t:ty) => {
        unsafe extern "C" fn $fn(_: OfxPropertySetHandle, _: *const c_char, _: c_int, _: $t) -> OfxStatus {
            kOfxStatErrUnsupported
        }
    };
}
nstub!(set_ptr_n, *const *mut c_void);
nstub!(set_str_n, *const *const c_char);
nstub!(set_dbl_n, *const c_double);
nstub!(set_int_n, *const c_int);
nstub!(get_ptr_n, *mut *mut c_void);
nstub!(get_str_n, *mut *mut c_char);
nstub!(get_dbl_n, *mut c_double);
nstub!(get_int_n, *mut c_int);
unsafe extern "C" fn prop_reset(_: OfxPropertySetHandle, _: *const c_char) -> OfxStatus {
    kOfxStatErrUnsupported
}
unsafe extern "C" fn prop_dimension(h: OfxPropertySetHandle, p: *const c_char, out: *mut c_int) -> OfxStatus {
    let (ps, n) = unsafe { (props(h), name(p)) };
    let d = match ps.get(n) {
        Some(Value::Ptr(v)) => v.len(),
        Some(Value::Str(v)) => v.len(),
        Some(Value::Dbl(v)) => v.len(),
        Some(Value::Int(v)) => v.len(),
        None => return kOfxStatErrUnknown,
    };
    unsafe { *out = d as c_int };
    kOfxStatOK
}

// ---- image effect suite ----

unsafe fn effect<'a>(h: OfxImageEffectHandle) -> &'a Effect {
    unsafe { &*(h as *const Effect) }
}

unsafe extern "C" fn get_property_set(h: OfxImageEffectHandle, out: *mut OfxPropertySetHandle) -> OfxStatus {
    unsafe { *out = effect(h).props.handle() };
    kOfxStatOK
}
unsafe extern "C" fn get_param_set(h: OfxImageEffectHandle, out: *mut OfxParamSetHandle) -> OfxStatus {
    unsafe { *out = &effect(h).params as *const ParamSet as OfxParamSetHandle };
    kOfxStatOK
}
unsafe extern "C" fn clip_define(
    h: OfxImageEffectHandle,
    n: *const c_char,
    out: *mut OfxPropertySetHandle,
) -> OfxStatus {
    let (e, n) = unsafe { (effect(h), name(n)) };
    let clip = Box::new(Clip { name: n.to_string(), props: Props::default(), image: Mutex::new(None) });
    clip.props.set_str(kOfxPropName, &[n]);
    clip.props.set(kOfxImageClipPropOptional, Value::Int(vec![0]));
    unsafe { *out = clip.props.handle() };
    e.clips.lock().unwrap().push(clip);
    kOfxStatOK
}
unsafe extern "C" fn clip_get_handle(
    h: OfxImageEffectHandle,
    n: *const c_char,
    clip: *mut OfxImageClipHandle,
    p: *mut OfxPropertySetHandle,
) -> OfxStatus {
    let (e, n) = unsafe { (effect(h), name(n)) };
    match e.clip(n) {
        Some(c) => {
            unsafe {
                *clip = c as *const Clip as OfxImageClipHandle;
                if !p.is_null() {
                    *p = c.props.handle();
                }
            }
            kOfxStatOK
        }
        None => kOfxStatErrBadHandle,
    }
}
unsafe extern "C" fn clip_get_property_set(c: OfxImageClipHandle, out: *mut OfxPropertySetHandle) -> OfxStatus {
    unsafe { *out = (*(c as *const Clip)).props.handle() };
    kOfxStatOK
}

/// An image handle: its properties first (the handle is read as a property set).
#[repr(C)]
struct ImageHandle {
    props: Props,
    _keep: Arc<Mutex<HostImage>>,
}

unsafe extern "C" fn clip_get_image(
    c: OfxImageClipHandle,
    _t: OfxTime,
    _region: *const OfxRectD,
    out: *mut OfxPropertySetHandle,
) -> OfxStatus {
    let clip = unsafe { &*(c as *const Clip) };
    let img = if clip.name == kOfxImageEffectOutputClipName {
        OUTPUT.with(|o| o.borrow().clone())
    } else {
        clip.image.lock().unwrap().clone()
    };
    let Some(img) = img else { return kOfxStatFailed };
    let props = Props::default();
    {
        let mut i = img.lock().unwrap();
        let data = unsafe { i.alloc.as_mut_ptr().add(i.offset) };
        props.set(kOfxImagePropData, Value::Ptr(vec![data as usize]));
        props.set(kOfxImagePropBounds, Value::Int(i.bounds.to_vec()));
        props.set(kOfxImagePropRegionOfDefinition, Value::Int(i.bounds.to_vec()));
        props.set(kOfxImagePropRowBytes, Value::Int(vec![i.row_bytes]));
        let comps = if i.channels == 4 { kOfxImageComponentRGBA } else { kOfxImageComponentAlpha };
        props.set_str(kOfxImageEffectPropComponents, &[comps]);
        props.set_str(kOfxImageEffectPropPixelDepth, &[i.depth]);
        props.set_str(kOfxImageEffectPropPreMultiplication, &[kOfxImagePreMultiplied]);
        props.set(kOfxImagePropPixelAspectRatio, Value::Dbl(vec![1.0]));
        props.set_str(kOfxImagePropField, &[kOfxImageFieldNone]);
        if let Some(label) = &i.label {
            props.set_str(kOfxImagePropUniqueIdentifier, &[label]);
        }
    }
    let h = Box::into_raw(Box::new(ImageHandle { props, _keep: img }));
    IMAGES_OUT.fetch_add(1, Ordering::SeqCst);
    unsafe { *out = h as OfxPropertySetHandle };
    kOfxStatOK
}
unsafe extern "C" fn clip_release_image(h: OfxPropertySetHandle) -> OfxStatus {
    drop(unsafe { Box::from_raw(h as *mut ImageHandle) });
    IMAGES_OUT.fetch_sub(1, Ordering::SeqCst);
    kOfxStatOK
}
unsafe extern "C" fn clip_get_rod(c: OfxImageClipHandle, _t: OfxTime, out: *mut OfxRectD) -> OfxStatus {
    let clip = unsafe { &*(c as *const Clip) };
    // Like openfx-runner: a clip without an image has no region of definition.
    let Some(img) = clip.image.lock().unwrap().clone() else {
        unsafe { *out = OfxRectD::default() };
        return kOfxStatFailed;
    };
    let b = img.lock().unwrap().bounds;
    unsafe { *out = OfxRectD { x1: b[0] as f64, y1: b[1] as f64, x2: b[2] as f64, y2: b[3] as f64 } };
    kOfxStatOK
}
unsafe extern "C" fn abort(_: OfxImageEffectHandle) -> c_int {
    ABORT.load(Ordering::SeqCst) as c_int
}
unsafe extern "C" fn image_memory_alloc(_: OfxImageEffectHandle, _: usize, _: *mut OfxImageMemoryHandle) -> OfxStatus {
    kOfxStatErrUnsupported
}
unsafe extern "C" fn image_memory_handle(_: OfxImageMemoryHandle) -> OfxStatus {
    kOfxStatErrUnsupported
}
unsafe extern "C" fn image_memory_lock(_: OfxImageMemoryHandle, _: *mut *mut c_void) -> OfxStatus {
    kOfxStatErrUnsupported
}

// ---- parameter suite ----

unsafe extern "C" fn param_define(
    ps: OfxParamSetHandle,
    kind: *const c_char,
    n: *const c_char,
    out: *mut OfxPropertySetHandle,
) -> OfxStatus {
    let set = unsafe { &*(ps as *const ParamSet) };
    let (kind, n) = unsafe { (name(kind), name(n)) };
    let p = Box::new(Param {
        name: n.into(),
        kind: kind.into(),
        props: Props::default(),
        value: Mutex::new(Value::Int(vec![0])),
    });
    p.props.set_str(kOfxPropName, &[n]);
    p.props.set_str(kOfxPropType, &[kind]);
    unsafe { *out = p.props.handle() };
    set.params.lock().unwrap().push(p);
    kOfxStatOK
}
unsafe extern "C" fn param_get_handle(
    ps: OfxParamSetHandle,
    n: *const c_char,
    out: *mut OfxParamHandle,
    p: *mut OfxPropertySetHandle,
) -> OfxStatus {
    let set = unsafe { &*(ps as *const ParamSet) };
    let n = unsafe { name(n) };
    let params = set.params.lock().unwrap();
    let Some(param) = params.iter().find(|q| q.name == n) else { return kOfxStatErrUnknown };
    unsafe {
        *out = param.as_ref() as *const Param as OfxParamHandle;
        if !p.is_null() {
            *p = param.props.handle();
        }
    }
    kOfxStatOK
}
unsafe extern "C" fn param_set_get_property_set(ps: OfxParamSetHandle, out: *mut OfxPropertySetHandle) -> OfxStatus {
    unsafe { *out = (*(ps as *const ParamSet)).props.handle() };
    kOfxStatOK
}
unsafe extern "C" fn param_get_property_set(p: OfxParamHandle, out: *mut OfxPropertySetHandle) -> OfxStatus {
    unsafe { *out = (*(p as *const Param)).props.handle() };
    kOfxStatOK
}
unsafe extern "C" fn param_num_keys(_: OfxParamHandle, n: *mut c_uint) -> OfxStatus {
    unsafe { *n = 0 };
    kOfxStatOK
}
unsafe extern "C" fn param_key_time(_: OfxParamHandle, _: c_uint, _: *mut OfxTime) -> OfxStatus {
    kOfxStatErrBadIndex
}
unsafe extern "C" fn param_key_index(_: OfxParamHandle, _: OfxTime, _: c_int, _: *mut c_int) -> OfxStatus {
    kOfxStatFailed
}
unsafe extern "C" fn param_delete_key(_: OfxParamHandle, _: OfxTime) -> OfxStatus {
    kOfxStatErrUnsupported
}
unsafe extern "C" fn param_delete_all(_: OfxParamHandle) -> OfxStatus {
    kOfxStatErrUnsupported
}
unsafe extern "C" fn param_copy(_: OfxParamHandle, _: OfxParamHandle, _: OfxTime, _: *const c_void) -> OfxStatus {
    kOfxStatErrUnsupported
}
unsafe extern "C" fn param_edit_begin(_: OfxParamSetHandle, _: *const c_char) -> OfxStatus {
    kOfxStatOK
}
unsafe extern "C" fn param_edit_end(_: OfxParamSetHandle) -> OfxStatus {
    kOfxStatOK
}

/// Called by the C shim: how many out pointers a parameter's getValue takes.
extern "C" fn param_components(p: *mut c_void, kind: *mut c_int) -> c_int {
    let param = unsafe { &*(p as *const Param) };
    let (k, n) = match &*param.value.lock().unwrap() {
        Value::Dbl(v) => (0, v.len()),
        Value::Int(v) => (1, v.len()),
        Value::Str(v) => (2, v.len()),
        Value::Ptr(_) => (3, 0),
    };
    unsafe { *kind = k };
    n as c_int
}
/// Called by the C shim: writes a parameter's value through the out pointers.
extern "C" fn param_get(p: *mut c_void, ptrs: *mut *mut c_void, n: c_int) -> c_int {
    let param = unsafe { &*(p as *const Param) };
    let ptrs = unsafe { std::slice::from_raw_parts(ptrs, n as usize) };
    match &*param.value.lock().unwrap() {
        Value::Dbl(v) => v.iter().zip(ptrs).for_each(|(x, o)| unsafe { *(*o as *mut f64) = *x }),
        Value::Int(v) => v.iter().zip(ptrs).for_each(|(x, o)| unsafe { *(*o as *mut c_int) = *x }),
        Value::Str(v) => v.iter().zip(ptrs).for_each(|(x, o)| unsafe { *(*o as *mut *const c_char) = x.as_ptr() }),
        Value::Ptr(_) => return kOfxStatErrUnknown,
    }
    kOfxStatOK
}
extern "C" fn message_cb(
    _h: *mut c_void,
    kind: *const c_char,
    _id: *const c_char,
    text: *const c_char,
    persistent: c_int,
) -> c_int {
    let (k, t) = unsafe { (name(kind).to_string(), CStr::from_ptr(text).to_string_lossy().into_owned()) };
    MESSAGES.lock().unwrap().push((k, t, persistent != 0));
    kOfxStatOK
}
unsafe extern "C" fn clear_persistent(_: *mut c_void) -> OfxStatus {
    kOfxStatOK
}

// ---- memory, threads, progress ----

unsafe extern "C" fn memory_alloc(_: *mut c_void, n: usize, out: *mut *mut c_void) -> OfxStatus {
    let p = unsafe { libc::malloc(n.max(1)) };
    if p.is_null() {
        return kOfxStatErrMemory;
    }
    unsafe { *out = p };
    kOfxStatOK
}
unsafe extern "C" fn memory_free(p: *mut c_void) -> OfxStatus {
    unsafe { libc::free(p) };
    kOfxStatOK
}
unsafe extern "C" fn multi_thread(f: OfxThreadFunctionV1, n: c_uint, arg: *mut c_void) -> OfxStatus {
    let arg = arg as usize;
    std::thread::scope(|s| {
        for i in 0..n {
            s.spawn(move || {
                THREAD_INDEX.with(|t| *t.borrow_mut() = Some(i));
                unsafe { f(i, n, arg as *mut c_void) };
            });
        }
    });
    kOfxStatOK
}
unsafe extern "C" fn num_cpus(n: *mut c_uint) -> OfxStatus {
    unsafe { *n = std::thread::available_parallelism().map_or(1, |n| n.get()) as c_uint };
    kOfxStatOK
}
unsafe extern "C" fn thread_index(n: *mut c_uint) -> OfxStatus {
    unsafe { *n = THREAD_INDEX.with(|t| t.borrow().unwrap_or(0)) };
    kOfxStatOK
}
unsafe extern "C" fn is_spawned() -> c_int {
    THREAD_INDEX.with(|t| t.borrow().is_some()) as c_int
}
type HostMutex = (Mutex<bool>, Condvar);
unsafe extern "C" fn mutex_create(m: *mut OfxMutexHandle, _: c_int) -> OfxStatus {
    unsafe { *m = Box::into_raw(Box::new((Mutex::new(false), Condvar::new()) as HostMutex)) as OfxMutexHandle };
    kOfxStatOK
}
unsafe extern "C" fn mutex_destroy(m: OfxMutexHandle) -> OfxStatus {
    drop(unsafe { Box::from_raw(m as *mut HostMutex) });
    kOfxStatOK
}
unsafe extern "C" fn mutex_lock(m: OfxMutexHandle) -> OfxStatus {
    let (l, c) = unsafe { &*(m as *const HostMutex) };
    let mut g = l.lock().unwrap();
    while *g {
        g = c.wait(g).unwrap();
    }
    *g = true;
    kOfxStatOK
}
unsafe extern "C" fn mutex_unlock(m: OfxMutexHandle) -> OfxStatus {
    let (l, c) = unsafe { &*(m as *const HostMutex) };
    *l.lock().unwrap() = false;
    c.notify_one();
    kOfxStatOK
}
unsafe extern "C" fn mutex_try_lock(m: OfxMutexHandle) -> OfxStatus {
    let (l, _) = unsafe { &*(m as *const HostMutex) };
    let mut g = l.lock().unwrap();
    if *g {
        return kOfxStatFailed;
    }
    *g = true;
    kOfxStatOK
}
unsafe extern "C" fn progress_start(_: *mut c_void, label: *const c_char) -> OfxStatus {
    PROGRESS_STARTS.fetch_add(1, Ordering::SeqCst);
    UPDATES_SINCE_START.store(0, Ordering::SeqCst);
    PROGRESS.lock().unwrap().push(("start", unsafe { name(label) }.to_string()));
    kOfxStatOK
}
unsafe extern "C" fn progress_update(_: *mut c_void, fraction: c_double) -> OfxStatus {
    PROGRESS.lock().unwrap().push(("update", fraction.to_string()));
    let n = UPDATES_SINCE_START.fetch_add(1, Ordering::SeqCst) + 1;
    if n >= PROGRESS_ABORT_AFTER.load(Ordering::SeqCst) {
        kOfxStatReplyNo
    } else {
        kOfxStatOK
    }
}
unsafe extern "C" fn progress_end(_: *mut c_void) -> OfxStatus {
    PROGRESS.lock().unwrap().push(("end", String::new()));
    kOfxStatOK
}

/// The suites, built once from the C shim's variadic functions.
pub struct Suites {
    pub property: OfxPropertySuiteV1,
    pub effect: OfxImageEffectSuiteV1,
    pub param: OfxParameterSuiteV1,
    pub memory: OfxMemorySuiteV1,
    pub thread: OfxMultiThreadSuiteV1,
    pub message: OfxMessageSuiteV2,
    pub progress: OfxProgressSuiteV1,
    pub host_props: Props,
}
unsafe impl Send for Suites {}
unsafe impl Sync for Suites {}

pub static SUITES: OnceLock<Suites> = OnceLock::new();

/// Resolves a symbol of the shim library.
unsafe fn sym<T: Copy>(lib: *mut c_void, s: &str) -> T {
    let c = CString::new(s).unwrap();
    let p = unsafe { libc::dlsym(lib, c.as_ptr()) };
    assert!(!p.is_null(), "shim symbol {s} missing");
    unsafe { std::mem::transmute_copy(&p) }
}

pub fn init(shim: *mut c_void) -> &'static Suites {
    SUITES.get_or_init(|| unsafe {
        let register: extern "C" fn(
            extern "C" fn(*mut c_void, *mut c_int) -> c_int,
            extern "C" fn(*mut c_void, *mut *mut c_void, c_int) -> c_int,
            extern "C" fn(*mut c_void, *const c_char, *const c_char, *const c_char, c_int) -> c_int,
        ) = sym(shim, "shim_register");
        register(param_components, param_get, message_cb);
        let host_props = Props::default();
        host_props.set_str(kOfxPropName, &["org.shapecomp.testhost"]);
        host_props.set_str(kOfxPropLabel, &["shapecomp test host"]);
        Suites {
            property: OfxPropertySuiteV1 {
                propSetPointer: prop_set_pointer,
                propSetString: prop_set_string,
                propSetDouble: prop_set_double,
                propSetInt: prop_set_int,
                propSetPointerN: set_ptr_n,
                propSetStringN: set_str_n,
                propSetDoubleN: set_dbl_n,
                propSetIntN: set_int_n,
                propGetPointer: prop_get_pointer,
                propGetString: prop_get_string,
                propGetDouble: prop_get_double,
                propGetInt: prop_get_int,
                propGetPointerN: get_ptr_n,
                propGetStringN: get_str_n,
                propGetDoubleN: get_dbl_n,
                propGetIntN: get_int_n,
                propReset: prop_reset,
                propGetDimension: prop_dimension,
            },
            effect: OfxImageEffectSuiteV1 {
                getPropertySet: get_property_set,
                getParamSet: get_param_set,
                clipDefine: clip_define,
                clipGetHandle: clip_get_handle,
                clipGetPropertySet: clip_get_property_set,
                clipGetImage: clip_get_image,
                clipReleaseImage: clip_release_image,
                clipGetRegionOfDefinition: clip_get_rod,
                abort,
                imageMemoryAlloc: image_memory_alloc,
                imageMemoryFree: image_memory_handle,
                imageMemoryLock: image_memory_lock,
                imageMemoryUnlock: image_memory_handle,
            },
            param: OfxParameterSuiteV1 {
                paramDefine: param_define,
                paramGetHandle: param_get_handle,
                paramSetGetPropertySet: param_set_get_property_set,
                paramGetPropertySet: param_get_property_set,
                paramGetValue: sym(shim, "shim_param_get_value"),
                paramGetValueAtTime: sym(shim, "shim_param_get_value_at_time"),
                paramGetDerivative: sym(shim, "shim_unsupported_t"),
                paramGetIntegral: sym(shim, "shim_unsupported_tt"),
                paramSetValue: sym(shim, "shim_unsupported_1"),
                paramSetValueAtTime: sym(shim, "shim_unsupported_t"),
                paramGetNumKeys: param_num_keys,
                paramGetKeyTime: param_key_time,
                paramGetKeyIndex: param_key_index,
                paramDeleteKey: param_delete_key,
                paramDeleteAllKeys: param_delete_all,
                paramCopy: param_copy,
                paramEditBegin: param_edit_begin,
                paramEditEnd: param_edit_end,
            },
            memory: OfxMemorySuiteV1 { memoryAlloc: memory_alloc, memoryFree: memory_free },
            thread: OfxMultiThreadSuiteV1 {
                multiThread: multi_thread,
                multiThreadNumCPUs: num_cpus,
                multiThreadIndex: thread_index,
                multiThreadIsSpawnedThread: is_spawned,
                mutexCreate: mutex_create,
                mutexDestroy: mutex_destroy,
                mutexLock: mutex_lock,
                mutexUnLock: mutex_unlock,
                mutexTryLock: mutex_try_lock,
            },
            message: OfxMessageSuiteV2 {
                message: sym(shim, "shim_message"),
                setPersistentMessage: sym(shim, "shim_persistent_message"),
                clearPersistentMessage: clear_persistent,
            },
            progress: OfxProgressSuiteV1 {
                progressStart: progress_start,
                progressUpdate: progress_update,
                progressEnd: progress_end,
            },
            host_props,
        }
    })
}

pub unsafe extern "C" fn fetch_suite(_host: OfxPropertySetHandle, n: *const c_char, version: c_int) -> *const c_void {
    let s = SUITES.get().expect("suites initialised");
    let n = unsafe { name(n) };
    match (n, version) {
        (kOfxPropertySuite, 1) => &s.property as *const _ as *const c_void,
        (kOfxImageEffectSuite, 1) => &s.effect as *const _ as *const c_void,
        (kOfxParameterSuite, 1) => &s.param as *const _ as *const c_void,
        (kOfxMemorySuite, 1) => &s.memory as *const _ as *const c_void,
        (kOfxMultiThreadSuite, 1) => &s.thread as *const _ as *const c_void,
        (kOfxMessageSuite, 1 | 2) => &s.message as *const _ as *const c_void,
        (kOfxProgressSuite, 1) => &s.progress as *const _ as *const c_void,
        _ => std::ptr::null(),
    }
}
