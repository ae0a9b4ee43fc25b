//! Cryptomatte ids in the Recomposite node: the ID clip holding a Cryptomatte's rank-0 ids
//! (`CryptoObject00.r` of the Cryptomatte render of the sample scene), objects chosen by
//! name in the ids parameter. The node reshades as it does with the render's Object Index
//! and the same objects chosen by number; a glob, which needs the manifest no clip carries,
//! fails with a message that says so.

use crate::common::*;
use shapecomp::core::image::Image;
use shapecomp::io::exr::ChannelSet;
use shapecomp::ofx::bindings::{kOfxStatFailed, kOfxStatOK};

const CRYPTOMATTE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/cryptomatte");

#[test]
fn cryptomatte_names_select_objects_as_their_numbers_do() {
    let _host = crate::common::one_host_at_a_time();
    let bin = Binary::load("ofx_cryptomatte");
    let by_index = load_scene_from(CRYPTOMATTE);
    let mut by_name = load_scene_from(CRYPTOMATTE);
    let set = ChannelSet::read(format!("{CRYPTOMATTE}/passes.exr")).unwrap();
    let ids = set.get("ViewLayer.CryptoObject00.r").unwrap().to_vec();
    let ids = Image::from_vec("CryptoObject00.r", ids, by_name.w, by_name.h, 1).unwrap();
    for (name, img) in by_name.clips.iter_mut() {
        if *name == "ID" {
            *img = ids.clone();
        }
    }
    let p = bin.plugin("org.shapecomp.Recomposite");
    let desc = describe(&p);
    let run = |scene: &Scene, ids: &str| {
        let inst = instance(&p, &desc);
        set_str_param(&inst, "ids", ids);
        set_str_param(&inst, "cameraFile", &format!("{CRYPTOMATTE}/camera.json"));
        connect_scene(&inst, scene, false, &[]);
        render(&p, &inst, scene.w, scene.h, 1.0, false)
    };
    let (st, numbers) = run(&by_index, "1 3");
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    let (st, names) = run(&by_name, "Sphere, \"Torus\"");
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_same("Cryptomatte names against Object Index numbers", &names, &numbers);
    let source = samples(by_index.get("Source").unwrap());
    let changed = names.iter().zip(&source).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
    assert!(changed > 1000, "only {changed} samples reshaded");

    let (st, _) = run(&by_name, "S*");
    assert_eq!(st, kOfxStatFailed);
    assert!(last_error().contains("manifest"), "{}", last_error());
}
