//! The plugin table and the symbols the binary exports (ofxCore.h): `OfxGetNumberOfPlugins`,
//! `OfxGetPlugin` and (OFX 1.5, optional for hosts) `OfxSetHost`.

use super::bindings::*;
use super::{bump, dispatch, emboss, matcap, recomposite, reconstruct, smooth, suites};
use std::ffi::{c_char, c_int, c_void, CStr};

unsafe extern "C" fn set_host(host: *mut OfxHost) {
    suites::set_host(host);
}

unsafe extern "C" fn recomposite_main(
    action: *const c_char,
    handle: *const c_void,
    in_args: OfxPropertySetHandle,
    out_args: OfxPropertySetHandle,
) -> OfxStatus {
    // SAFETY: forwarded as the host passed them.
    unsafe { dispatch::main_entry::<recomposite::Recomposite>(action, handle, in_args, out_args) }
}

unsafe extern "C" fn reconstruct_main(
    action: *const c_char,
    handle: *const c_void,
    in_args: OfxPropertySetHandle,
    out_args: OfxPropertySetHandle,
) -> OfxStatus {
    // SAFETY: forwarded as the host passed them.
    unsafe { dispatch::main_entry::<reconstruct::Reconstruct>(action, handle, in_args, out_args) }
}

unsafe extern "C" fn emboss_main(
    action: *const c_char,
    handle: *const c_void,
    in_args: OfxPropertySetHandle,
    out_args: OfxPropertySetHandle,
) -> OfxStatus {
    // SAFETY: forwarded as the host passed them.
    unsafe { dispatch::main_entry::<emboss::Emboss>(action, handle, in_args, out_args) }
}

unsafe extern "C" fn bump_main(
    action: *const c_char,
    handle: *const c_void,
    in_args: OfxPropertySetHandle,
    out_args: OfxPropertySetHandle,
) -> OfxStatus {
    // SAFETY: forwarded as the host passed them.
    unsafe { dispatch::main_entry::<bump::Bump>(action, handle, in_args, out_args) }
}

unsafe extern "C" fn smooth_main(
    action: *const c_char,
    handle: *const c_void,
    in_args: OfxPropertySetHandle,
    out_args: OfxPropertySetHandle,
) -> OfxStatus {
    // SAFETY: forwarded as the host passed them.
    unsafe { dispatch::main_entry::<smooth::Smooth>(action, handle, in_args, out_args) }
}

unsafe extern "C" fn matcap_main(
    action: *const c_char,
    handle: *const c_void,
    in_args: OfxPropertySetHandle,
    out_args: OfxPropertySetHandle,
) -> OfxStatus {
    // SAFETY: forwarded as the host passed them.
    unsafe { dispatch::main_entry::<matcap::MatCapNode>(action, handle, in_args, out_args) }
}

/// The plugin table; `OfxPlugin` holds raw pointers (to static strings), hence the wrapper.
struct Plugins([OfxPlugin; 6]);

// SAFETY: the table is immutable and points only at static data and functions.
unsafe impl Sync for Plugins {}

/// One entry of the plugin table.
const fn plugin(identifier: &'static CStr, main: OfxPluginEntryPoint) -> OfxPlugin {
    OfxPlugin {
        pluginApi: c"OfxImageEffectPluginAPI".as_ptr(),
        apiVersion: kOfxImageEffectPluginApiVersion,
        pluginIdentifier: identifier.as_ptr(),
        pluginVersionMajor: 1,
        pluginVersionMinor: 0,
        setHost: Some(set_host),
        mainEntry: Some(main),
    }
}

static PLUGINS: Plugins = Plugins([
    plugin(recomposite::IDENTIFIER, recomposite_main),
    plugin(reconstruct::IDENTIFIER, reconstruct_main),
    plugin(emboss::IDENTIFIER, emboss_main),
    plugin(bump::IDENTIFIER, bump_main),
    plugin(smooth::IDENTIFIER, smooth_main),
    plugin(matcap::IDENTIFIER, matcap_main),
]);

/// Number of plugins in this binary (ofxCore.h).
#[no_mangle]
pub extern "C" fn OfxGetNumberOfPlugins() -> c_int {
    PLUGINS.0.len() as c_int
}

/// The `nth` plugin, or NULL when out of range (ofxCore.h). The host must not write
/// through the pointer.
#[no_mangle]
pub extern "C" fn OfxGetPlugin(nth: c_int) -> *mut OfxPlugin {
    usize::try_from(nth)
        .ok()
        .and_then(|i| PLUGINS.0.get(i))
        .map_or(std::ptr::null_mut(), |p| p as *const OfxPlugin as *mut OfxPlugin)
}

/// OFX 1.5: the host pointer, given before `OfxGetNumberOfPlugins` (ofxCore.h). Always
/// accepted.
///
/// # Safety
/// `host` is NULL or an `OfxHost` valid while the binary is loaded.
#[no_mangle]
pub unsafe extern "C" fn OfxSetHost(host: *const OfxHost) -> OfxStatus {
    if host.is_null() {
        return kOfxStatFailed;
    }
    suites::set_host(host);
    kOfxStatOK
}
