//! OpenFX behaviour of the editing nodes (Emboss, Bump, Smooth) in the test host
//! (`tests/ofx/host.rs`), beyond their numerics (`tests/ofx/edit.rs`):
//!
//! - regions of interest asked before any clip is connected get the host's default;
//! - tiles are declared unsupported on the effect and on every clip; a render window
//!   smaller than the frame gets exactly the library's pixels inside it and nothing
//!   outside (the host harness checks both);
//! - render scale 0.5: on the half-size inputs a host gives, the output is the library's
//!   with the pixel-sized parameters scaled (Bump's strength, Smooth's radius and sigma);
//! - negative row bytes on inputs and output;
//! - 8 threads rendering one instance at once give the same bytes;
//! - Bump's procedural noise equals `core::edit::value_noise` + `bump` at scale 1 and 0.5
//!   (cell size and strength times the scale), another seed gives other bumps and a zero
//!   cell size fails with a message;
//! - Bump's procedural ripple (no Height clip) equals `core::edit::ripple` + `bump`, with
//!   its lengths scaled at render scale 0.5;
//! - bad inputs (a clip of another size, a missing required clip) give kOfxStatFailed and
//!   a host message naming the clip; an image of another depth than float is refused
//!   (kOfxStatErrUnsupported), naming the clip.

use crate::common::*;
use crate::host::*;
use shapecomp::core::edit::{bump, emboss, ripple, smooth, value_noise};
use shapecomp::core::image::Image;
use shapecomp::io::passes::{MappingOptions, PassSet};
use shapecomp::ofx::bindings::*;
use std::sync::atomic::Ordering;

fn half(img: &Image) -> Image {
    let v = img.view();
    let (w, h) = (v.width() / 2, v.height() / 2);
    let mut o = Image::filled(w, h, v.channels(), 0.0);
    for y in 0..h {
        for x in 0..w {
            o.pixel_mut(x, y).copy_from_slice(img.pixel(2 * x, 2 * y));
        }
    }
    o
}

/// A node, its clips at full and half size, parameters, and the library at both scales.
struct Case {
    id: &'static str,
    clips: Vec<(&'static str, Image)>,
    params: Vec<(&'static str, f64)>,
    full: Image,
    half: Image,
    required: &'static str,
}

fn cases() -> Vec<Case> {
    let passes = PassSet::read(format!("{DIR}/passes.exr"), &MappingOptions::default()).unwrap();
    let (w, h) = (passes.width, passes.height);
    let mut normals = Image::filled(w, h, 4, 0.0);
    for y in 0..h {
        for x in 0..w {
            normals.pixel_mut(x, y)[..3].copy_from_slice(passes.normal.pixel(x, y));
        }
    }
    let mut mask = Image::filled(w, h, 1, 0.0);
    for y in 0..h {
        for x in 0..w / 2 {
            mask.pixel_mut(x, y)[0] = 1.0;
        }
    }
    let depth = passes.depth.clone().unwrap();
    let height = ripple(w, h, (w as f32 * 0.4, h as f32 * 0.6), 10.0, 60.0).unwrap();
    let (hn, hm, hd, hh) = (half(&normals), half(&mask), half(&depth), half(&height));
    let out = |w: usize, h: usize| Image::filled(w, h, 4, 0.0);
    let (mut e1, mut e2) = (out(w, h), out(w / 2, h / 2));
    emboss(&normals.view(), 0.6, Some(&mask.view()), &mut e1.view_mut()).unwrap();
    emboss(&hn.view(), 0.6, Some(&hm.view()), &mut e2.view_mut()).unwrap();
    let (mut b1, mut b2) = (out(w, h), out(w / 2, h / 2));
    bump(&normals.view(), &height.view(), 2.5, Some(&mask.view()), &mut b1.view_mut()).unwrap();
    bump(&hn.view(), &hh.view(), 2.5 * 0.5, Some(&hm.view()), &mut b2.view_mut()).unwrap();
    let (mut s1, mut s2) = (out(w, h), out(w / 2, h / 2));
    smooth(&normals.view(), &depth.view(), 3, 1.5, 0.03, &mut s1.view_mut()).unwrap();
    // radius 3 × 0.5 = 1.5 rounds to 2; σ space 1.5 × 0.5.
    smooth(&hn.view(), &hd.view(), 2, 0.75, 0.03, &mut s2.view_mut()).unwrap();
    vec![
        Case {
            id: "org.shapecomp.Emboss",
            clips: vec![("Source", normals.clone()), ("Mask", mask.clone())],
            params: vec![("beta", 0.6)],
            full: e1,
            half: e2,
            required: "Source",
        },
        Case {
            id: "org.shapecomp.Bump",
            clips: vec![("Source", normals.clone()), ("Height", height), ("Mask", mask)],
            params: vec![("strength", 2.5)],
            full: b1,
            half: b2,
            required: "Height",
        },
        Case {
            id: "org.shapecomp.Smooth",
            clips: vec![("Source", normals), ("Depth", depth)],
            params: vec![("radius", 3.0), ("sigmaSpace", 1.5), ("sigmaDepth", 0.03)],
            full: s1,
            half: s2,
            required: "Depth",
        },
    ]
}

/// The regions of interest action on an instance with nothing connected.
fn rois_unconnected(p: &Plugin, inst: &Effect) -> OfxStatus {
    let t = Props::default();
    t.set(kOfxPropTime, Value::Dbl(vec![0.0]));
    t.set(kOfxImageEffectPropRegionOfInterest, Value::Dbl(vec![0.0, 0.0, 16.0, 16.0]));
    p.call(kOfxImageEffectActionGetRegionsOfInterest, inst.handle(), Some(&t), Some(&Props::default()))
}

#[test]
fn editing_nodes_behave_like_ofx_nodes() {
    let _host = crate::common::one_host_at_a_time();
    let bin = Binary::load("ofx_edit_behaviour");
    for case in cases() {
        let id = case.id;
        let p = bin.plugin(id);
        let desc = describe(&p);
        assert_eq!(desc.props.int(kOfxImageEffectPropSupportsTiles, 0), Some(0), "{id}");
        assert_eq!(desc.props.int(kOfxImageEffectPropSupportsMultiResolution, 0), Some(1), "{id}");
        assert_eq!(
            desc.props.str(kOfxImageEffectPluginRenderThreadSafety, 0).as_deref(),
            Some(kOfxImageEffectRenderInstanceSafe),
            "{id}"
        );
        for c in desc.clips.lock().unwrap().iter() {
            assert_eq!(
                c.props.int(kOfxImageEffectPropSupportsTilesClip, 0),
                Some(0),
                "{id}: clip {} supports tiles",
                c.name
            );
        }
        let inst = instance(&p, &desc);
        // Regions of interest asked before anything is connected: the host's default.
        assert_eq!(rois_unconnected(&p, &inst), kOfxStatReplyDefault, "{id}");
        for (name, v) in &case.params {
            set_param(&inst, name, Value::Dbl(vec![*v]));
        }
        let (w, h) = (case.full.view().width(), case.full.view().height());

        // Negative row bytes everywhere, whole frame.
        for (name, img) in &case.clips {
            connect(&inst, name, img, true);
        }
        let (st, got) = render(&p, &inst, w, h, 1.0, true);
        assert_eq!(st, kOfxStatOK, "{id}: {}", last_error());
        assert_same(&format!("{id}: negative row bytes"), &got, &samples(&case.full));

        // A render window inside the frame: the library's pixels there, nothing outside.
        let win = [w as i32 / 4, h as i32 / 3, w as i32 / 2 + 7, h as i32 - 5];
        let (st, got) = render_window(&p, &inst, w, h, win, 1.0, false);
        assert_eq!(st, kOfxStatOK, "{id}: {}", last_error());
        for r in 0..h {
            let y = (h - 1 - r) as i32; // host row of top-down row r
            for x in 0..w {
                let px = &got[(r * w + x) * 4..][..4];
                if (win[0]..win[2]).contains(&(x as i32)) && (win[1]..win[3]).contains(&y) {
                    assert_same(&format!("{id}: window ({x},{r})"), px, case.full.pixel(x, r));
                } else {
                    assert!(px.iter().all(|v| *v == -7.0), "{id}: ({x},{r}) outside the window was written");
                }
            }
        }

        // 8 threads at once.
        let outs: Vec<(OfxStatus, Vec<f32>)> = std::thread::scope(|s| {
            let hs: Vec<_> = (0..8).map(|_| s.spawn(|| render(&p, &inst, w, h, 1.0, false))).collect();
            hs.into_iter().map(|t| t.join().unwrap()).collect()
        });
        for (i, (st, o)) in outs.iter().enumerate() {
            assert_eq!(*st, kOfxStatOK, "{id}: thread {i}");
            assert_same(&format!("{id}: thread {i}"), o, &samples(&case.full));
        }

        // Render scale 0.5 on half-size inputs.
        for (name, img) in &case.clips {
            connect(&inst, name, &half(img), false);
        }
        let (hw, hh) = (w / 2, h / 2);
        let (st, got) = render(&p, &inst, hw, hh, 0.5, false);
        assert_eq!(st, kOfxStatOK, "{id}: {}", last_error());
        assert_same(&format!("{id}: render scale 0.5"), &got, &samples(&case.half));

        // A clip of another size: failed, naming it.
        for (name, img) in &case.clips {
            connect(&inst, name, img, false);
        }
        let (odd, _) = &case.clips[case.clips.len() - 1];
        connect(&inst, odd, &half(&case.clips[case.clips.len() - 1].1), false);
        let n = MESSAGES.lock().unwrap().len();
        let (st, _) = render(&p, &inst, w, h, 1.0, false);
        assert_eq!(st, kOfxStatFailed, "{id}");
        assert!(MESSAGES.lock().unwrap().len() > n, "{id}: no host message");
        assert!(last_error().contains(odd) && last_error().contains("same size"), "{id}: {}", last_error());

        // An image of another depth than the float the node declared: refused, naming the
        // clip.
        connect(&inst, odd, &case.clips[case.clips.len() - 1].1, false);
        inst.clip(odd).unwrap().image.lock().unwrap().as_ref().unwrap().lock().unwrap().depth = "OfxBitDepthShort";
        let (st, _) = render(&p, &inst, w, h, 1.0, false);
        assert_eq!(st, kOfxStatErrUnsupported, "{id}");
        assert!(last_error().contains(odd) && last_error().contains("only float"), "{id}: {}", last_error());

        // A missing required clip: failed, naming it.
        connect(&inst, odd, &case.clips[case.clips.len() - 1].1, false);
        disconnect(&inst, case.required);
        let (st, _) = render(&p, &inst, w, h, 1.0, false);
        assert_eq!(st, kOfxStatFailed, "{id}");
        assert!(last_error().contains(case.required) && last_error().contains("required"), "{id}: {}", last_error());
        assert!(MESSAGES.lock().unwrap().iter().all(|m| m.0 == kOfxMessageError));

        assert_eq!(p.call(kOfxActionDestroyInstance, inst.handle(), None, None), kOfxStatOK);
        assert_eq!(IMAGES_OUT.load(Ordering::SeqCst), 0, "{id}: every fetched image was released");
        assert_eq!(p.call(kOfxActionUnload, std::ptr::null(), None, None), kOfxStatOK);
    }

    // Bump's procedural ripple: no Height clip needed; the library's ripple at the centre
    // given as fractions of the frame (y from the bottom), at scale 1 and 0.5.
    let passes = PassSet::read(format!("{DIR}/passes.exr"), &MappingOptions::default()).unwrap();
    let (w, h) = (passes.width, passes.height);
    let mut normals = Image::filled(w, h, 4, 0.0);
    for y in 0..h {
        for x in 0..w {
            normals.pixel_mut(x, y)[..3].copy_from_slice(passes.normal.pixel(x, y));
        }
    }
    let p = bin.plugin("org.shapecomp.Bump");
    let desc = describe(&p);
    assert_eq!(desc.clip("Height").unwrap().props.int(kOfxImageClipPropOptional, 0), Some(1));
    let inst = instance(&p, &desc);
    set_param(&inst, "pattern", Value::Int(vec![1]));
    for (name, v) in [
        ("strength", 2.5),
        ("rippleCenterX", 0.4),
        ("rippleCenterY", 0.3),
        ("rippleWavelength", 10.0),
        ("rippleFade", 60.0),
    ] {
        set_param(&inst, name, Value::Dbl(vec![v]));
    }
    for (scale, img) in [(1.0, normals.clone()), (0.5, half(&normals))] {
        let (sw, sh) = (img.view().width(), img.view().height());
        connect(&inst, "Source", &img, false);
        let centre = ((0.4f64 * sw as f64) as f32, ((1.0 - 0.3f64) * sh as f64) as f32);
        let height = ripple(sw, sh, centre, (10.0 * scale) as f32, (60.0 * scale) as f32).unwrap();
        let mut want = Image::filled(sw, sh, 4, 0.0);
        bump(&img.view(), &height.view(), (2.5 * scale) as f32, None, &mut want.view_mut()).unwrap();
        let (st, got) = render(&p, &inst, sw, sh, scale, false);
        assert_eq!(st, kOfxStatOK, "ripple at scale {scale}: {}", last_error());
        assert_same(&format!("ripple at scale {scale}"), &got, &samples(&want));
        assert_ne!(samples(&want), samples(&img), "the ripple changes the normals");
    }
    // Bump's procedural noise: the library's value noise, its cell size scaled with the
    // render scale like the strength, at scale 1 and 0.5.
    set_param(&inst, "pattern", Value::Int(vec![2]));
    set_param(&inst, "noiseScale", Value::Dbl(vec![9.0]));
    set_param(&inst, "noiseSeed", Value::Int(vec![3]));
    let mut at_full = Vec::new();
    for (scale, img) in [(1.0, normals.clone()), (0.5, half(&normals))] {
        let (sw, sh) = (img.view().width(), img.view().height());
        connect(&inst, "Source", &img, false);
        let height = value_noise(sw, sh, (9.0 * scale) as f32, 3).unwrap();
        let mut want = Image::filled(sw, sh, 4, 0.0);
        bump(&img.view(), &height.view(), (2.5 * scale) as f32, None, &mut want.view_mut()).unwrap();
        let (st, got) = render(&p, &inst, sw, sh, scale, false);
        assert_eq!(st, kOfxStatOK, "noise at scale {scale}: {}", last_error());
        assert_same(&format!("noise at scale {scale}"), &got, &samples(&want));
        assert_ne!(samples(&want), samples(&img), "the noise changes the normals");
        if scale == 1.0 {
            at_full = got;
        }
    }
    // Another seed, another field.
    set_param(&inst, "noiseSeed", Value::Int(vec![4]));
    connect(&inst, "Source", &normals, false);
    let (st, other) = render(&p, &inst, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_ne!(other, at_full, "the seed changes the bumps");
    // A cell size of zero: failed, with a message naming it.
    set_param(&inst, "noiseScale", Value::Dbl(vec![0.0]));
    let (st, _) = render(&p, &inst, w, h, 1.0, false);
    assert_eq!(st, kOfxStatFailed);
    assert!(last_error().contains("noise scale"), "{}", last_error());
    assert_eq!(p.call(kOfxActionDestroyInstance, inst.handle(), None, None), kOfxStatOK);
    assert_eq!(p.call(kOfxActionUnload, std::ptr::null(), None, None), kOfxStatOK);
}
