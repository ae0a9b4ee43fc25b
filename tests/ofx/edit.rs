//! The editing nodes of the OpenFX bundle driven by the test host (`tests/ofx/host.rs`):
//! the Emboss node rendered on the sample's normal pass must equal, bit for bit,
//! `core::edit::emboss` on the same float RGBA input, with and without a mask, with
//! positive and negative row bytes; a bad β fails with a message. The Bump (ripple height
//! field) and Smooth (sample depth) nodes likewise match `core::edit::bump` and
//! `core::edit::smooth`, and declare the whole frame as every clip's region of interest.
//!
//! The library and the host shim are found or built by `tests/ofx/common.rs`.

use crate::common::{assert_same, build_shim, connect, dlopen, lib_path, render, sym, Plugin, DIR};

use crate::host::*;
use shapecomp::core::edit::{bump, emboss, ripple, smooth};
use shapecomp::core::image::Image;
use shapecomp::io::passes::{MappingOptions, PassSet};
use shapecomp::ofx::bindings::*;
use std::ffi::{c_int, CStr};
use std::sync::atomic::Ordering;

/// A node to render: identifier, clips, parameters, expected output.
type Case<'a> = (&'a str, Vec<(&'a str, &'a Image)>, Vec<(&'a str, f64)>, &'a Image);

#[test]
fn emboss_node_in_a_test_host_matches_the_library() {
    let _host = crate::common::one_host_at_a_time();
    let lib = dlopen(&lib_path());
    let shim = dlopen(&build_shim("ofx_edit"));
    let suites = crate::host::init(shim);
    let host = OfxHost { host: suites.host_props.handle(), fetchSuite: Some(fetch_suite) };
    let set_host: unsafe extern "C" fn(*const OfxHost) -> OfxStatus = unsafe { sym(lib, "OfxSetHost") };
    assert_eq!(unsafe { set_host(&host) }, kOfxStatOK);
    let count: extern "C" fn() -> c_int = unsafe { sym(lib, "OfxGetNumberOfPlugins") };
    let get: extern "C" fn(c_int) -> *mut OfxPlugin = unsafe { sym(lib, "OfxGetPlugin") };
    let ids: Vec<String> =
        (0..count()).map(|i| unsafe { CStr::from_ptr((*get(i)).pluginIdentifier) }.to_string_lossy().into()).collect();
    assert!(ids.iter().any(|i| i == "org.shapecomp.Recomposite"), "{ids:?}");
    let plugin = (0..count())
        .map(|i| unsafe { &*get(i) })
        .find(|p| unsafe { CStr::from_ptr(p.pluginIdentifier) }.to_str() == Ok("org.shapecomp.Emboss"))
        .expect("Emboss in the plugin table");
    unsafe { (plugin.setHost.unwrap())(&host as *const OfxHost as *mut OfxHost) };
    let p = Plugin { main: plugin.mainEntry.unwrap() };

    assert_eq!(p.call(kOfxActionLoad, std::ptr::null(), None, None), kOfxStatOK);
    let desc = Box::new(Effect::default());
    assert_eq!(p.call(kOfxActionDescribe, desc.handle(), None, None), kOfxStatOK);
    assert_eq!(desc.props.str(kOfxImageEffectPluginPropGrouping, 0).as_deref(), Some("Shapecomp"));
    assert_eq!(desc.props.strs(kOfxImageEffectPropSupportedContexts), vec![kOfxImageEffectContextGeneral]);
    let ctx = Props::default();
    ctx.set_str(kOfxImageEffectPropContext, &[kOfxImageEffectContextGeneral]);
    assert_eq!(p.call(kOfxImageEffectActionDescribeInContext, desc.handle(), Some(&ctx), None), kOfxStatOK);
    assert_eq!(desc.clip("Source").unwrap().props.int(kOfxImageClipPropOptional, 0), Some(0));
    assert_eq!(desc.clip("Mask").unwrap().props.int(kOfxImageClipPropOptional, 0), Some(1));
    // The blend weight is a mask clip, so that hosts show it as one; the normals are not.
    assert_eq!(desc.clip("Mask").unwrap().props.int(kOfxImageClipPropIsMask, 0), Some(1));
    assert_eq!(desc.clip("Source").unwrap().props.int(kOfxImageClipPropIsMask, 0), Some(0));
    assert!(desc.param("beta").is_some());
    // Another context than General: the host is told the node does not exist there
    // (kOfxStatErrMissingHostFeature), nothing is defined and the artist sees no message.
    let messages = MESSAGES.lock().unwrap().len();
    for context in ["OfxImageEffectContextFilter", "OfxImageEffectContextGenerator"] {
        let other = Box::new(Effect::default());
        assert_eq!(p.call(kOfxActionDescribe, other.handle(), None, None), kOfxStatOK);
        let ctx = Props::default();
        ctx.set_str(kOfxImageEffectPropContext, &[context]);
        let st = p.call(kOfxImageEffectActionDescribeInContext, other.handle(), Some(&ctx), None);
        assert_eq!(st, kOfxStatErrMissingHostFeature, "{context}");
        assert!(other.clip("Source").is_none() && other.param("beta").is_none(), "{context}");
    }
    assert_eq!(MESSAGES.lock().unwrap().len(), messages);

    let inst = Box::new(desc.instantiate(kOfxImageEffectContextGeneral));
    assert_eq!(p.call(kOfxActionCreateInstance, inst.handle(), None, None), kOfxStatOK);
    *inst.param("beta").unwrap().value.lock().unwrap() = Value::Dbl(vec![0.7]);

    // The sample's normal pass as RGBA (alpha 0), as a host hands it over.
    let passes = PassSet::read(format!("{DIR}/passes.exr"), &MappingOptions::default()).unwrap();
    let (w, h) = (passes.width, passes.height);
    let mut normals = Image::filled(w, h, 4, 0.0);
    for y in 0..h {
        for x in 0..w {
            normals.pixel_mut(x, y)[..3].copy_from_slice(passes.normal.pixel(x, y));
        }
    }
    let library = |mask: Option<&Image>| {
        let mut out = Image::filled(w, h, 4, 0.0);
        emboss(&normals.view(), 0.7, mask.map(Image::view).as_ref(), &mut out.view_mut()).unwrap();
        out
    };

    let rod = Props::default();
    let t = Props::default();
    t.set(kOfxPropTime, Value::Dbl(vec![0.0]));
    for negative in [false, true] {
        connect(&inst, "Source", &normals, negative);
        assert_eq!(p.call(kOfxImageEffectActionGetRegionOfDefinition, inst.handle(), Some(&t), Some(&rod)), kOfxStatOK);
        assert_eq!(rod.dbls(kOfxImageEffectPropRegionOfDefinition), vec![0.0, 0.0, w as f64, h as f64]);
        let (st, got) = render(&p, &inst, w, h, 1.0, negative);
        assert_eq!(st, kOfxStatOK, "{:?}", MESSAGES.lock().unwrap().last());
        assert_same(&format!("no mask, negative row bytes {negative}"), &got, &library(None).data);
    }

    // A single-channel mask: left half edited, right half kept.
    let mut mask = Image::filled(w, h, 1, 0.0);
    for y in 0..h {
        for x in 0..w / 2 {
            mask.pixel_mut(x, y)[0] = 1.0;
        }
    }
    connect(&inst, "Mask", &mask, true);
    let (st, got) = render(&p, &inst, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{:?}", MESSAGES.lock().unwrap().last());
    let want = library(Some(&mask));
    assert_same("with mask", &got, &want.data);
    assert_ne!(want, library(None));

    // β out of range: failed, with a message naming the parameter.
    *inst.param("beta").unwrap().value.lock().unwrap() = Value::Dbl(vec![0.0]);
    let (st, _) = render(&p, &inst, w, h, 1.0, false);
    assert_eq!(st, kOfxStatFailed);
    let last = MESSAGES.lock().unwrap().last().map(|m| m.1.clone()).unwrap_or_default();
    assert!(last.contains("beta"), "{last}");

    assert_eq!(p.call(kOfxActionDestroyInstance, inst.handle(), None, None), kOfxStatOK);
    assert_eq!(IMAGES_OUT.load(Ordering::SeqCst), 0, "every fetched image was released");
    assert_eq!(p.call(kOfxActionUnload, std::ptr::null(), None, None), kOfxStatOK);

    // Bump on the ripple height field and Smooth guided by the sample's depth: the same
    // bit for bit as the library; both declare the whole frame as region of interest.
    let depth = passes.depth.clone().expect("the sample has a depth pass");
    let height = ripple(w, h, (w as f32 * 0.4, h as f32 * 0.6), 10.0, 60.0).unwrap();
    let mut want_bump = Image::filled(w, h, 4, 0.0);
    bump(&normals.view(), &height.view(), 2.5, None, &mut want_bump.view_mut()).unwrap();
    let mut want_smooth = Image::filled(w, h, 4, 0.0);
    smooth(&normals.view(), &depth.view(), 3, 1.5, 0.03, &mut want_smooth.view_mut()).unwrap();
    let cases: [Case; 2] = [
        ("org.shapecomp.Bump", vec![("Source", &normals), ("Height", &height)], vec![("strength", 2.5)], &want_bump),
        (
            "org.shapecomp.Smooth",
            vec![("Source", &normals), ("Depth", &depth)],
            vec![("radius", 3.0), ("sigmaSpace", 1.5), ("sigmaDepth", 0.03)],
            &want_smooth,
        ),
    ];
    for (id, clips, params, want) in cases {
        let plugin = (0..count())
            .map(|i| unsafe { &*get(i) })
            .find(|p| unsafe { CStr::from_ptr(p.pluginIdentifier) }.to_str() == Ok(id))
            .unwrap_or_else(|| panic!("{id} in the plugin table"));
        unsafe { (plugin.setHost.unwrap())(&host as *const OfxHost as *mut OfxHost) };
        let p = Plugin { main: plugin.mainEntry.unwrap() };
        assert_eq!(p.call(kOfxActionLoad, std::ptr::null(), None, None), kOfxStatOK);
        let desc = Box::new(Effect::default());
        assert_eq!(p.call(kOfxActionDescribe, desc.handle(), None, None), kOfxStatOK);
        assert_eq!(p.call(kOfxImageEffectActionDescribeInContext, desc.handle(), Some(&ctx), None), kOfxStatOK);
        let inst = Box::new(desc.instantiate(kOfxImageEffectContextGeneral));
        assert_eq!(p.call(kOfxActionCreateInstance, inst.handle(), None, None), kOfxStatOK);
        for (name, v) in params {
            *inst.param(name).unwrap_or_else(|| panic!("{id}: no {name}")).value.lock().unwrap() = Value::Dbl(vec![v]);
        }
        for (name, img) in &clips {
            connect(&inst, name, img, true);
        }
        let roi = Props::default();
        t.set(kOfxImageEffectPropRegionOfInterest, Value::Dbl(vec![0.0, 0.0, 8.0, 8.0]));
        assert_eq!(p.call(kOfxImageEffectActionGetRegionsOfInterest, inst.handle(), Some(&t), Some(&roi)), kOfxStatOK);
        for (name, _) in &clips {
            assert_eq!(roi.dbls(&format!("OfxImageClipPropRoI_{name}")), vec![0.0, 0.0, w as f64, h as f64], "{id}");
        }
        let (st, got) = render(&p, &inst, w, h, 1.0, false);
        assert_eq!(st, kOfxStatOK, "{id}: {:?}", MESSAGES.lock().unwrap().last());
        assert_same(id, &got, &want.data);
        assert_eq!(p.call(kOfxActionDestroyInstance, inst.handle(), None, None), kOfxStatOK);
        assert_eq!(IMAGES_OUT.load(Ordering::SeqCst), 0, "{id}: every fetched image was released");
        assert_eq!(p.call(kOfxActionUnload, std::ptr::null(), None, None), kOfxStatOK);
    }
}
