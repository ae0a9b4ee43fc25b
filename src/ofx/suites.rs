//! Safe wrappers over the host's suites: property sets, image effects and clips, images,
//! parameters, memory, threads, messages and progress.
//!
//! The host hands us `OfxHost` in `setHost`/`OfxSetHost`; the suites are fetched once, in
//! `kOfxActionLoad`, and stay valid while the binary is loaded (ofxCore.h), so they are kept
//! as `&'static` references. Handles (property sets, effects, clips, parameters) are host
//! pointers wrapped in `Copy` newtypes, made only from values the host gave us (hence the
//! `unsafe` constructors); every call through them checks the returned status and turns a
//! failure into an [`OfxError`] naming what was asked.

use super::bindings::*;
use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::ptr;
use std::sync::atomic::{AtomicPtr, Ordering};
use std::sync::RwLock;

/// A failed action: the status to return and a message for the artist.
#[derive(Debug, Clone, PartialEq)]
pub struct OfxError {
    pub status: OfxStatus,
    pub message: String,
}

impl OfxError {
    pub fn failed(message: impl Into<String>) -> Self {
        OfxError { status: kOfxStatFailed, message: message.into() }
    }
    pub fn status(status: OfxStatus, message: impl Into<String>) -> Self {
        OfxError { status, message: message.into() }
    }
}

impl From<crate::Error> for OfxError {
    fn from(e: crate::Error) -> Self {
        OfxError::failed(e.to_string())
    }
}

impl std::fmt::Display for OfxError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} (status {})", self.message, self.status)
    }
}

pub type OfxResult<T> = Result<T, OfxError>;

/// A C string for a name; interior NULs (never in our literals) become an error.
pub fn cstr(s: &str) -> OfxResult<CString> {
    CString::new(s).map_err(|_| OfxError::status(kOfxStatErrValue, format!("'{s}' holds a NUL byte")))
}

fn check(status: OfxStatus, what: impl FnOnce() -> String) -> OfxResult<()> {
    if status == kOfxStatOK {
        Ok(())
    } else {
        Err(OfxError::status(status, format!("{} failed with status {status}", what())))
    }
}

/// The message suite in whichever version the host has.
#[derive(Clone, Copy)]
pub enum MessageSuite {
    V2(&'static OfxMessageSuiteV2),
    V1(&'static OfxMessageSuiteV1),
}

/// The suites of the host we run in.
#[derive(Clone, Copy)]
pub struct Suites {
    pub property: &'static OfxPropertySuiteV1,
    pub effect: &'static OfxImageEffectSuiteV1,
    pub param: &'static OfxParameterSuiteV1,
    pub memory: Option<&'static OfxMemorySuiteV1>,
    pub thread: Option<&'static OfxMultiThreadSuiteV1>,
    pub message: Option<MessageSuite>,
    pub progress: Option<&'static OfxProgressSuiteV1>,
    /// The host's own property set (`OfxHost::host`).
    pub host_props: PropSet,
}

// SAFETY: suites are tables of function pointers that the OFX API defines as callable from
// any thread (thread-safety of individual calls is the host's contract, ofxCore.h).
unsafe impl Send for Suites {}
// SAFETY: as for Send: the tables are read-only once the host set them.
unsafe impl Sync for Suites {}

static HOST: AtomicPtr<OfxHost> = AtomicPtr::new(ptr::null_mut());
static SUITES: RwLock<Option<Suites>> = RwLock::new(None);

/// Keeps the host pointer given by `setHost`/`OfxSetHost`.
pub fn set_host(host: *const OfxHost) {
    HOST.store(host as *mut OfxHost, Ordering::SeqCst);
}

/// Fetches the suites from the host (in `kOfxActionLoad`). The property, image effect and
/// parameter suites are required; the others are optional.
pub fn load() -> OfxResult<Suites> {
    let host = HOST.load(Ordering::SeqCst);
    if host.is_null() {
        return Err(OfxError::status(kOfxStatErrMissingHostFeature, "the host did not call setHost"));
    }
    // SAFETY: the host pointer stays valid while the binary is loaded (ofxCore.h).
    let host = unsafe { &*host };
    let fetch =
        host.fetchSuite.ok_or_else(|| OfxError::status(kOfxStatErrMissingHostFeature, "the host has no fetchSuite"))?;
    let get = |name: &str, version: c_int| -> OfxResult<*const c_void> {
        let n = cstr(name)?;
        // SAFETY: fetchSuite is the host's function, called as ofxCore.h declares it.
        Ok(unsafe { fetch(host.host, n.as_ptr(), version) })
    };
    fn required<T>(p: *const c_void, name: &str) -> OfxResult<&'static T> {
        // SAFETY: a non-NULL suite pointer points at the suite struct of that version,
        // valid while the binary is loaded.
        unsafe { (p as *const T).as_ref() }
            .ok_or_else(|| OfxError::status(kOfxStatErrMissingHostFeature, format!("the host has no {name}")))
    }
    fn optional<T>(p: *const c_void) -> Option<&'static T> {
        // SAFETY: as in `required`.
        unsafe { (p as *const T).as_ref() }
    }
    let message = match optional::<OfxMessageSuiteV2>(get(kOfxMessageSuite, 2)?) {
        Some(m) => Some(MessageSuite::V2(m)),
        None => optional::<OfxMessageSuiteV1>(get(kOfxMessageSuite, 1)?).map(MessageSuite::V1),
    };
    let suites = Suites {
        property: required(get(kOfxPropertySuite, 1)?, "property suite V1")?,
        effect: required(get(kOfxImageEffectSuite, 1)?, "image effect suite V1")?,
        param: required(get(kOfxParameterSuite, 1)?, "parameter suite V1")?,
        memory: optional(get(kOfxMemorySuite, 1)?),
        thread: optional(get(kOfxMultiThreadSuite, 1)?),
        message,
        progress: optional(get(kOfxProgressSuite, 1)?),
        host_props: PropSet(host.host),
    };
    *SUITES.write().unwrap_or_else(|e| e.into_inner()) = Some(suites);
    Ok(suites)
}

/// Forgets the suites (in `kOfxActionUnload`).
pub fn unload() {
    *SUITES.write().unwrap_or_else(|e| e.into_inner()) = None;
}

/// The suites fetched at load.
pub fn suites() -> OfxResult<Suites> {
    SUITES
        .read()
        .unwrap_or_else(|e| e.into_inner())
        .ok_or_else(|| OfxError::status(kOfxStatErrFatal, "an action arrived before kOfxActionLoad"))
}

// ---- property sets -------------------------------------------------------------------

/// A host property set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PropSet(pub OfxPropertySetHandle);

impl PropSet {
    /// # Safety
    /// `h` must be a property set handle the host gave us, valid while it is used.
    pub unsafe fn from_raw(h: OfxPropertySetHandle) -> OfxResult<PropSet> {
        if h.is_null() {
            return Err(OfxError::status(kOfxStatErrBadHandle, "NULL property set"));
        }
        Ok(PropSet(h))
    }

    pub fn get_int(&self, name: &str, index: usize) -> OfxResult<i32> {
        let s = suites()?;
        let n = cstr(name)?;
        let mut v: c_int = 0;
        // SAFETY: a host handle and a valid out pointer.
        check(unsafe { (s.property.propGetInt)(self.0, n.as_ptr(), index as c_int, &mut v) }, || {
            format!("getting property {name}[{index}]")
        })?;
        Ok(v)
    }

    pub fn get_double(&self, name: &str, index: usize) -> OfxResult<f64> {
        let s = suites()?;
        let n = cstr(name)?;
        let mut v = 0.0;
        // SAFETY: as above.
        check(unsafe { (s.property.propGetDouble)(self.0, n.as_ptr(), index as c_int, &mut v) }, || {
            format!("getting property {name}[{index}]")
        })?;
        Ok(v)
    }

    pub fn get_pointer(&self, name: &str, index: usize) -> OfxResult<*mut c_void> {
        let s = suites()?;
        let n = cstr(name)?;
        let mut v: *mut c_void = ptr::null_mut();
        // SAFETY: as above.
        check(unsafe { (s.property.propGetPointer)(self.0, n.as_ptr(), index as c_int, &mut v) }, || {
            format!("getting property {name}[{index}]")
        })?;
        Ok(v)
    }

    pub fn get_string(&self, name: &str, index: usize) -> OfxResult<String> {
        let s = suites()?;
        let n = cstr(name)?;
        let mut v: *mut c_char = ptr::null_mut();
        // SAFETY: as above; the returned string is owned by the host.
        check(unsafe { (s.property.propGetString)(self.0, n.as_ptr(), index as c_int, &mut v) }, || {
            format!("getting property {name}[{index}]")
        })?;
        if v.is_null() {
            return Ok(String::new());
        }
        // SAFETY: the host returns a NUL-terminated string valid until the property changes.
        Ok(unsafe { CStr::from_ptr(v) }.to_string_lossy().into_owned())
    }

    pub fn dimension(&self, name: &str) -> OfxResult<usize> {
        let s = suites()?;
        let n = cstr(name)?;
        let mut v: c_int = 0;
        // SAFETY: as above.
        check(unsafe { (s.property.propGetDimension)(self.0, n.as_ptr(), &mut v) }, || {
            format!("getting the dimension of {name}")
        })?;
        Ok(v.max(0) as usize)
    }

    pub fn get_ints<const N: usize>(&self, name: &str) -> OfxResult<[i32; N]> {
        let mut out = [0; N];
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.get_int(name, i)?;
        }
        Ok(out)
    }

    pub fn get_doubles<const N: usize>(&self, name: &str) -> OfxResult<[f64; N]> {
        let mut out = [0.0; N];
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.get_double(name, i)?;
        }
        Ok(out)
    }

    pub fn set_int(&self, name: &str, index: usize, v: i32) -> OfxResult<()> {
        let s = suites()?;
        let n = cstr(name)?;
        // SAFETY: a host handle.
        check(unsafe { (s.property.propSetInt)(self.0, n.as_ptr(), index as c_int, v) }, || {
            format!("setting property {name}[{index}]")
        })
    }

    pub fn set_double(&self, name: &str, index: usize, v: f64) -> OfxResult<()> {
        let s = suites()?;
        let n = cstr(name)?;
        // SAFETY: a host handle.
        check(unsafe { (s.property.propSetDouble)(self.0, n.as_ptr(), index as c_int, v) }, || {
            format!("setting property {name}[{index}]")
        })
    }

    // The host stores the pointer (instance data) and never dereferences it.
    #[allow(clippy::not_unsafe_ptr_arg_deref)]
    pub fn set_pointer(&self, name: &str, index: usize, v: *mut c_void) -> OfxResult<()> {
        let s = suites()?;
        let n = cstr(name)?;
        // SAFETY: a host handle; the host stores the pointer, never dereferences it.
        check(unsafe { (s.property.propSetPointer)(self.0, n.as_ptr(), index as c_int, v) }, || {
            format!("setting property {name}[{index}]")
        })
    }

    pub fn set_string(&self, name: &str, index: usize, v: &str) -> OfxResult<()> {
        let s = suites()?;
        let n = cstr(name)?;
        let v = cstr(v)?;
        // SAFETY: a host handle; the host copies the string.
        check(unsafe { (s.property.propSetString)(self.0, n.as_ptr(), index as c_int, v.as_ptr()) }, || {
            format!("setting property {name}[{index}]")
        })
    }

    /// Sets a multi-dimensional string property, one index per value.
    pub fn set_strings(&self, name: &str, values: &[&str]) -> OfxResult<()> {
        values.iter().enumerate().try_for_each(|(i, v)| self.set_string(name, i, v))
    }

    pub fn set_doubles(&self, name: &str, values: &[f64]) -> OfxResult<()> {
        values.iter().enumerate().try_for_each(|(i, v)| self.set_double(name, i, *v))
    }
}

// ---- image effects, clips and images -------------------------------------------------

/// An image effect handle (descriptor or instance).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Effect(pub OfxImageEffectHandle);

// SAFETY: an effect handle is an opaque token; the OFX API lets any render thread use it.
unsafe impl Send for Effect {}
// SAFETY: as for Send: the handle is copied, never dereferenced here.
unsafe impl Sync for Effect {}

impl Effect {
    /// # Safety
    /// `h` must be an image effect handle the host gave us.
    pub unsafe fn from_raw(h: *const c_void) -> OfxResult<Effect> {
        if h.is_null() {
            return Err(OfxError::status(kOfxStatErrBadHandle, "NULL image effect handle"));
        }
        Ok(Effect(h as OfxImageEffectHandle))
    }

    pub fn props(&self) -> OfxResult<PropSet> {
        let s = suites()?;
        let mut p = ptr::null_mut();
        // SAFETY: a host handle and a valid out pointer.
        check(unsafe { (s.effect.getPropertySet)(self.0, &mut p) }, || "getPropertySet".into())?;
        // SAFETY: returned by the host.
        unsafe { PropSet::from_raw(p) }
    }

    pub fn params(&self) -> OfxResult<ParamSet> {
        let s = suites()?;
        let mut p = ptr::null_mut();
        // SAFETY: as above.
        check(unsafe { (s.effect.getParamSet)(self.0, &mut p) }, || "getParamSet".into())?;
        if p.is_null() {
            return Err(OfxError::status(kOfxStatErrBadHandle, "NULL parameter set"));
        }
        Ok(ParamSet(p))
    }

    /// Defines a clip (describe in context) and returns its descriptor properties.
    pub fn define_clip(&self, name: &str) -> OfxResult<PropSet> {
        let s = suites()?;
        let n = cstr(name)?;
        let mut p = ptr::null_mut();
        // SAFETY: as above.
        check(unsafe { (s.effect.clipDefine)(self.0, n.as_ptr(), &mut p) }, || format!("defining clip {name}"))?;
        // SAFETY: returned by the host.
        unsafe { PropSet::from_raw(p) }
    }

    /// An instance's clip.
    pub fn clip(&self, name: &str) -> OfxResult<Clip> {
        let s = suites()?;
        let n = cstr(name)?;
        let (mut c, mut p) = (ptr::null_mut(), ptr::null_mut());
        // SAFETY: as above.
        check(unsafe { (s.effect.clipGetHandle)(self.0, n.as_ptr(), &mut c, &mut p) }, || {
            format!("getting clip {name}")
        })?;
        if c.is_null() {
            return Err(OfxError::status(kOfxStatErrBadHandle, format!("NULL handle for clip {name}")));
        }
        // SAFETY: returned by the host.
        Ok(Clip { handle: c, props: unsafe { PropSet::from_raw(p)? }, name: name.to_string() })
    }

    /// Whether the host asks the current render to stop.
    pub fn aborted(&self) -> bool {
        // SAFETY: a host handle.
        suites().map(|s| unsafe { (s.effect.abort)(self.0) } != 0).unwrap_or(false)
    }
}

/// A clip of an instance.
#[derive(Debug, Clone)]
pub struct Clip {
    pub handle: OfxImageClipHandle,
    pub props: PropSet,
    pub name: String,
}

impl Clip {
    pub fn connected(&self) -> OfxResult<bool> {
        Ok(self.props.get_int(kOfxImageClipPropConnected, 0)? != 0)
    }

    pub fn region_of_definition(&self, time: f64) -> OfxResult<OfxRectD> {
        let s = suites()?;
        let mut r = OfxRectD::default();
        // SAFETY: a host handle and a valid out pointer.
        check(unsafe { (s.effect.clipGetRegionOfDefinition)(self.handle, time, &mut r) }, || {
            format!("getting the region of definition of clip {}", self.name)
        })?;
        Ok(r)
    }

    /// The clip's image at `time` (its whole region of definition), or `None` when the host
    /// returns no image: an unconnected clip, or a clip reported connected that has no
    /// image (a quirk of some hosts).
    pub fn image(&self, time: f64) -> OfxResult<Option<Image>> {
        let s = suites()?;
        let mut p = ptr::null_mut();
        // SAFETY: a host handle; NULL region = the region of interest we declared.
        let st = unsafe { (s.effect.clipGetImage)(self.handle, time, ptr::null(), &mut p) };
        if st != kOfxStatOK || p.is_null() {
            return Ok(None);
        }
        Ok(Some(Image { props: PropSet(p), clip: self.name.clone() }))
    }
}

/// An image fetched from a clip, released when dropped.
#[derive(Debug)]
pub struct Image {
    pub props: PropSet,
    pub clip: String,
}

// SAFETY: an image handle may be released from any thread (ofxImageEffect.h).
unsafe impl Send for Image {}

impl Drop for Image {
    fn drop(&mut self) {
        if let Ok(s) = suites() {
            // SAFETY: the handle came from clipGetImage and is released once.
            unsafe { (s.effect.clipReleaseImage)(self.props.0) };
        }
    }
}

// ---- parameters ----------------------------------------------------------------------

/// A parameter set (descriptor or instance).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ParamSet(pub OfxParamSetHandle);

impl ParamSet {
    /// Defines a parameter and returns its property set.
    pub fn define(&self, kind: &str, name: &str) -> OfxResult<PropSet> {
        let s = suites()?;
        let (k, n) = (cstr(kind)?, cstr(name)?);
        let mut p = ptr::null_mut();
        // SAFETY: a host handle and a valid out pointer.
        check(unsafe { (s.param.paramDefine)(self.0, k.as_ptr(), n.as_ptr(), &mut p) }, || {
            format!("defining parameter {name}")
        })?;
        // SAFETY: returned by the host.
        unsafe { PropSet::from_raw(p) }
    }

    pub fn param(&self, name: &str) -> OfxResult<Param> {
        let s = suites()?;
        let n = cstr(name)?;
        let mut h = ptr::null_mut();
        // SAFETY: as above; the property set out pointer may be NULL.
        check(unsafe { (s.param.paramGetHandle)(self.0, n.as_ptr(), &mut h, ptr::null_mut()) }, || {
            format!("getting parameter {name}")
        })?;
        if h.is_null() {
            return Err(OfxError::status(kOfxStatErrBadHandle, format!("NULL handle for parameter {name}")));
        }
        Ok(Param { handle: h, name: name.to_string() })
    }
}

/// A parameter of an instance. `paramGetValueAtTime` is variadic: the out pointers are
/// passed as the variadic arguments, one per component (ofxParam.h).
#[derive(Debug, Clone)]
pub struct Param {
    pub handle: OfxParamHandle,
    pub name: String,
}

impl Param {
    pub fn double(&self, time: f64) -> OfxResult<f64> {
        let s = suites()?;
        let mut v = 0.0f64;
        // SAFETY: a double parameter takes one `double*` (ofxParam.h).
        check(unsafe { (s.param.paramGetValueAtTime)(self.handle, time, &mut v as *mut f64) }, || {
            format!("reading parameter {}", self.name)
        })?;
        Ok(v)
    }

    /// A 3D double parameter (three `double*`).
    pub fn double3(&self, time: f64) -> OfxResult<[f64; 3]> {
        let s = suites()?;
        let mut v = [0.0f64; 3];
        let [a, b, c] = &mut v;
        check(
            // SAFETY: a 3D double parameter takes three `double*` (ofxParam.h); each points to one of `v`.
            unsafe { (s.param.paramGetValueAtTime)(self.handle, time, a as *mut f64, b as *mut f64, c as *mut f64) },
            || format!("reading parameter {}", self.name),
        )?;
        Ok(v)
    }

    /// Integer, boolean and choice parameters (one `int*`).
    pub fn int(&self, time: f64) -> OfxResult<i32> {
        let s = suites()?;
        let mut v: c_int = 0;
        // SAFETY: integer, boolean and choice parameters take one `int*` (ofxParam.h).
        check(unsafe { (s.param.paramGetValueAtTime)(self.handle, time, &mut v as *mut c_int) }, || {
            format!("reading parameter {}", self.name)
        })?;
        Ok(v)
    }

    pub fn string(&self, time: f64) -> OfxResult<String> {
        let s = suites()?;
        let mut v: *mut c_char = ptr::null_mut();
        // SAFETY: a string parameter takes one `char**`; the string is owned by the host.
        check(unsafe { (s.param.paramGetValueAtTime)(self.handle, time, &mut v as *mut *mut c_char) }, || {
            format!("reading parameter {}", self.name)
        })?;
        if v.is_null() {
            return Ok(String::new());
        }
        // SAFETY: NUL-terminated, valid until the parameter changes.
        Ok(unsafe { CStr::from_ptr(v) }.to_string_lossy().into_owned())
    }
}

// ---- messages, progress, memory, threads ---------------------------------------------

fn text(s: &str) -> CString {
    CString::new(s.replace('\0', " ")).unwrap_or_default()
}

/// Posts a message (`kOfxMessageError`, ...) attached to `handle` (may be NULL). The text
/// goes through a `"%s"` format so that `%` in it is never interpreted.
pub fn post_message(effect: Option<Effect>, kind: &str, message: &str) -> OfxResult<()> {
    let s = suites()?;
    let handle = effect.map_or(ptr::null_mut(), |e| e.0);
    let (k, m, fmt) = (text(kind), text(message), c"%s");
    let id = c"shapecomp";
    let st = match s.message {
        // SAFETY: the variadic argument matches the "%s" format.
        Some(MessageSuite::V2(v)) => unsafe { (v.message)(handle, k.as_ptr(), id.as_ptr(), fmt.as_ptr(), m.as_ptr()) },
        // SAFETY: as above.
        Some(MessageSuite::V1(v)) => unsafe { (v.message)(handle, k.as_ptr(), id.as_ptr(), fmt.as_ptr(), m.as_ptr()) },
        None => return Err(OfxError::status(kOfxStatErrMissingHostFeature, "no message suite")),
    };
    check(st, || "posting a message".into())
}

/// Sets (V2 hosts) the persistent error message of an instance; other hosts get a plain
/// message.
pub fn set_persistent_message(effect: Effect, kind: &str, message: &str) -> OfxResult<()> {
    let s = suites()?;
    let handle = effect.0;
    match s.message {
        Some(MessageSuite::V2(v)) => {
            let (k, m, id) = (text(kind), text(message), c"shapecomp");
            // SAFETY: the variadic argument matches the "%s" format.
            let st = unsafe { (v.setPersistentMessage)(handle, k.as_ptr(), id.as_ptr(), c"%s".as_ptr(), m.as_ptr()) };
            check(st, || "setting a persistent message".into())
        }
        _ => post_message(Some(effect), kind, message),
    }
}

/// Clears the persistent message of an instance (V2 hosts; a no-op elsewhere).
pub fn clear_persistent_message(effect: Effect) {
    let handle = effect.0;
    if let Ok(Suites { message: Some(MessageSuite::V2(v)), .. }) = suites() {
        // SAFETY: a host handle.
        unsafe { (v.clearPersistentMessage)(handle) };
    }
}

/// A progress bar on an instance, ended when dropped; silent if the host has none.
pub struct Progress {
    instance: *mut c_void,
    suite: Option<&'static OfxProgressSuiteV1>,
}

impl Progress {
    pub fn start(instance: Effect, label: &str) -> Progress {
        let suite = suites().ok().and_then(|s| s.progress);
        let l = text(label);
        // SAFETY: a host instance handle and a NUL-terminated label.
        let started = suite.is_some_and(|p| unsafe { (p.progressStart)(instance.0, l.as_ptr()) } == kOfxStatOK);
        Progress { instance: instance.0, suite: if started { suite } else { None } }
    }

    /// Reports `fraction` ∈ [0, 1] done; false if the artist asked to stop.
    pub fn update(&self, fraction: f64) -> bool {
        match self.suite {
            // SAFETY: started on this instance.
            Some(p) => (unsafe { (p.progressUpdate)(self.instance, fraction.clamp(0.0, 1.0)) }) == kOfxStatOK,
            None => true,
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if let Some(p) = self.suite {
            // SAFETY: started on this instance, ended once.
            unsafe { (p.progressEnd)(self.instance) };
        }
    }
}

/// Memory from the host's pool (memory suite), freed when dropped.
pub struct HostMemory {
    ptr: *mut c_void,
    len: usize,
    suite: &'static OfxMemorySuiteV1,
}

impl HostMemory {
    /// `bytes` bytes attached to `instance` (or to none); `None` without a memory suite.
    pub fn alloc(instance: Option<Effect>, bytes: usize) -> OfxResult<Option<HostMemory>> {
        let Some(suite) = suites()?.memory else { return Ok(None) };
        let mut p = ptr::null_mut();
        let instance = instance.map_or(ptr::null_mut(), |e| e.0);
        // SAFETY: the host's memory suite; `p` is a valid out pointer.
        check(unsafe { (suite.memoryAlloc)(instance, bytes, &mut p) }, || format!("allocating {bytes} bytes"))?;
        if p.is_null() {
            return Err(OfxError::status(kOfxStatErrMemory, format!("allocating {bytes} bytes")));
        }
        Ok(Some(HostMemory { ptr: p, len: bytes, suite }))
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn as_mut_ptr(&mut self) -> *mut u8 {
        self.ptr as *mut u8
    }
}

impl Drop for HostMemory {
    fn drop(&mut self) {
        // SAFETY: allocated by this suite, freed once.
        unsafe { (self.suite.memoryFree)(self.ptr) };
    }
}

/// CPUs the host lets an effect use (multithread suite), or `None` without the suite.
pub fn host_cpus() -> Option<usize> {
    let t = suites().ok()?.thread?;
    let mut n = 0;
    // SAFETY: a valid out pointer.
    (unsafe { (t.multiThreadNumCPUs)(&mut n) } == kOfxStatOK).then_some(n as usize)
}
