//! The Recomposite node's cache of reconstructions against the host's labels of the pass
//! images (`kOfxImagePropUniqueIdentifier`), in the test host of `tests/ofx/host.rs`: labels
//! seen before find the environments without hashing the pixels; new labels over the same
//! pixels find them through the hash; changed pixels under a new label reconstruct; and a
//! host that does not label every pass image gets the pixel hash alone.

use crate::common::*;
use crate::host::*;
use shapecomp::ofx::bindings::*;
use std::sync::atomic::Ordering;

fn reconstructions() -> usize {
    PROGRESS_STARTS.load(Ordering::SeqCst)
}

#[test]
fn the_cache_finds_reconstructions_by_the_hosts_labels_then_by_the_pixels() {
    let _host = crate::common::one_host_at_a_time();
    let bin = Binary::load("ofx_labels");
    let p = bin.plugin("org.shapecomp.Recomposite");
    let desc = describe(&p);
    let inst = instance(&p, &desc);
    set_param(&inst, "normalSpace", Value::Int(vec![1]));
    set_str_param(&inst, "cameraFile", &format!("{DIR}/camera.json"));
    let scene = load_scene();
    let (w, h) = (scene.w, scene.h);
    connect_scene(&inst, &scene, false, &[]);
    label_images(&inst, &scene, 1, &[]);

    let starts = reconstructions();
    let (st, first) = render(&p, &inst, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_eq!(reconstructions(), starts + 1, "the first render reconstructs");
    let (st, again) = render(&p, &inst, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_same("the same labels", &again, &first);
    assert_eq!(reconstructions(), starts + 1, "the same labels hit the cache");

    // New labels over the same pixels: found through the pixels' hash, no reconstruction.
    label_images(&inst, &scene, 2, &[]);
    let (_, relabelled) = render(&p, &inst, w, h, 1.0, false);
    assert_same("new labels, same pixels", &relabelled, &first);
    assert_eq!(reconstructions(), starts + 1, "new labels over the same pixels hit the cache");

    // The Diffuse pass brighter under the same labels: the labels are trusted (what the
    // specification allows), so the environments are those of the first render; the
    // brighter pass still enters the recompositing.
    let diffuse = scene.get("Diffuse").unwrap();
    let mut brighter = diffuse.clone();
    brighter.data.iter_mut().for_each(|v| *v *= 1.5);
    connect(&inst, "Diffuse", &brighter, false);
    label_images(&inst, &scene, 2, &[]);
    let (st, trusted) = render(&p, &inst, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_eq!(reconstructions(), starts + 1, "labels seen before are not hashed");

    // The same brighter pass under a new label: its pixels are new, so it reconstructs, and
    // the environments differ from the trusted ones.
    label_images(&inst, &scene, 3, &[]);
    let (st, fresh) = render(&p, &inst, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_eq!(reconstructions(), starts + 2, "changed pixels under a new label reconstruct");
    assert!(fresh.iter().zip(&trusted).any(|(a, b)| a.to_bits() != b.to_bits()), "new environments");

    // A host that leaves one pass unlabelled: the pixels alone decide.
    label_images(&inst, &scene, 4, &["AO"]);
    let (_, unlabelled) = render(&p, &inst, w, h, 1.0, false);
    assert_same("one pass unlabelled, same pixels", &unlabelled, &fresh);
    assert_eq!(reconstructions(), starts + 2, "the same pixels hit the cache");
    connect(&inst, "Diffuse", diffuse, false);
    label_images(&inst, &scene, 4, &["AO"]);
    let (_, back) = render(&p, &inst, w, h, 1.0, false);
    assert_same("the first Diffuse again", &back, &first);
    assert_eq!(reconstructions(), starts + 2, "the first pixels are still cached");
}
