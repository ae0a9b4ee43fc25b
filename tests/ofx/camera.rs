//! The camera parameters of Recomposite and Reconstruct, driven by the test host
//! (`tests/ofx/host.rs`) on the committed sample scene with world-space normals and no
//! camera file:
//!
//! - the sample camera given as parameters (its camera-to-world matrix and horizontal field
//!   of view) gives, bit for bit, what the library gives with the camera read from the
//!   committed `camera.json`: Recomposite's output and Reconstruct's atlas (decoded);
//! - focal length + horizontal aperture (40 mm, 36 mm, the sample's lens) equal the
//!   library with a camera JSON giving `focal_mm` and `sensor_width_mm`;
//! - rotate angles in Nuke's default order ZXY (camera-to-world = Ry·Rx·Rz), taken from the
//!   sample's matrix, reproduce that matrix and equal the library with the camera of that
//!   rotation;
//! - the camera parameters are part of the reconstruction cache key (a change
//!   reconstructs, the same values again are served from the cache), a camera file wins
//!   over them, and bad values fail with a message naming the parameter.

use crate::common::*;
use crate::host::*;
use glam::{DMat3, DVec3};
use shapecomp::core::camera::Camera;
use shapecomp::core::environments::Environments;
use shapecomp::core::image::Image;
use shapecomp::core::recomposite::{recomposite, RecompositeParams};
use shapecomp::core::reconstruct::{reconstruct, IdSelection, ReconstructOptions};
use shapecomp::core::reflection::environment::ReflectionOptions;
use shapecomp::ofx::atlas;
use shapecomp::ofx::bindings::*;
use std::sync::atomic::Ordering;

const MAP: usize = 128;
const SLOTS: usize = 6;

/// The library's environments (all ids, map size 128) and recomposited image with the
/// camera read from `camera_json`.
fn library(scene: &Scene, camera_json: &str) -> (Environments, Vec<f32>) {
    let alpha = scene.alpha();
    let f = scene.frame(&alpha, Camera::from_json(camera_json).unwrap(), &[]);
    let opts = ReconstructOptions {
        ids: IdSelection::All,
        reflection: Some(ReflectionOptions { map_size: Some(MAP), ..ReflectionOptions::default() }),
        ..ReconstructOptions::default()
    };
    let (envs, _) = reconstruct(&f, None, &opts, &mut |_, _| {}).unwrap();
    let params = RecompositeParams { epsilon: node_default_epsilon(), ..RecompositeParams::default() };
    let modified = scene.get("ModifiedNormal").unwrap().view();
    let mut out = Image::filled(scene.w, scene.h, 4, 0.0);
    recomposite(&f, &modified, &envs, &params, &mut out.view_mut()).unwrap();
    (envs, samples(&out))
}

/// The committed camera JSON with `edit` applied to its object.
fn edited_json(json: &str, edit: impl FnOnce(&mut serde_json::Map<String, serde_json::Value>)) -> String {
    let mut v: serde_json::Value = serde_json::from_str(json).unwrap();
    edit(v.as_object_mut().unwrap());
    v.to_string()
}

fn sample_matrix(json: &str) -> Vec<f64> {
    let v: serde_json::Value = serde_json::from_str(json).unwrap();
    v["camera_to_world"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn sample_fov(json: &str) -> f64 {
    let v: serde_json::Value = serde_json::from_str(json).unwrap();
    v["fov_x_deg"].as_f64().unwrap()
}

/// World normals, no camera file, the camera parameters as given.
fn camera_params(inst: &Effect, matrix: &str, rotate: [f64; 3], lens: i32) {
    set_param(inst, "normalSpace", Value::Int(vec![1]));
    set_str_param(inst, "cameraFile", "");
    set_param(inst, "projection", Value::Int(vec![0]));
    set_str_param(inst, "cameraMatrix", matrix);
    set_param(inst, "rotate", Value::Dbl(rotate.to_vec()));
    set_param(inst, "lens", Value::Int(vec![lens]));
}

fn instance_changed(p: &Plugin, inst: &Effect, name: &str) -> OfxStatus {
    let a = Props::default();
    a.set_str(kOfxPropType, &[kOfxTypeParameter]);
    a.set_str(kOfxPropName, &[name]);
    a.set(kOfxPropTime, Value::Dbl(vec![0.0]));
    a.set_str(kOfxPropChangeReason, &["OfxChangeUserEdited"]);
    a.set(kOfxImageEffectPropRenderScale, Value::Dbl(vec![1.0, 1.0]));
    p.call(kOfxActionInstanceChanged, inst.handle(), Some(&a), None)
}

#[test]
fn camera_parameters_give_the_library_camera() {
    let _host = crate::common::one_host_at_a_time();
    let bin = Binary::load("ofx_camera");
    let scene = load_scene();
    let (w, h) = (scene.w, scene.h);
    let json = scene.camera_json.clone();
    let matrix = sample_matrix(&json);
    let matrix_text = matrix.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(" ");

    let cp = bin.plugin("org.shapecomp.Recomposite");
    let cdesc = describe(&cp);
    for n in ["projection", "rotate", "rotOrder", "cameraMatrix", "lens", "fov", "focal", "haperture", "orthoScale"] {
        assert!(cdesc.param(n).is_some(), "Recomposite parameter {n} not defined");
    }
    let rot = cdesc.param("rotate").unwrap();
    assert_eq!(rot.kind, kOfxParamTypeDouble3D);
    let order = cdesc.param("rotOrder").unwrap();
    assert_eq!(order.props.strs(kOfxParamPropChoiceOption), ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]);
    assert_eq!(order.props.int(kOfxParamPropDefault, 0), Some(4), "default rotation order ZXY");
    assert!(cdesc.param("cameraFile").unwrap().props.str(kOfxParamPropHint, 0).unwrap().contains("wins"));

    let comp = instance(&cp, &cdesc);
    set_str_param(&comp, "ids", "all");
    set_param(&comp, "mapSize", Value::Int(vec![2])); // Auto, 64, 128: 128
    connect_scene(&comp, &scene, false, &[]);

    // Matrix and field of view of the committed camera: the library with camera.json.
    camera_params(&comp, &matrix_text, [0.0; 3], 1);
    set_param(&comp, "fov", Value::Dbl(vec![sample_fov(&json)]));
    let (want_envs, want) = library(&scene, &json);
    let starts = PROGRESS_STARTS.load(Ordering::SeqCst);
    let (st, got) = render(&cp, &comp, w, h, 1.0, true);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_same("matrix + fov vs camera.json", &got, &want);
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts + 1);

    // Reconstruct with the same parameters: its atlas holds the library's environments.
    let rp = bin.plugin("org.shapecomp.Reconstruct");
    let rdesc = describe(&rp);
    let rec = instance(&rp, &rdesc);
    set_param(&rec, "mapSize", Value::Int(vec![1])); // 128
    set_param(&rec, "maxObjects", Value::Int(vec![SLOTS as i32]));
    connect_scene(&rec, &scene, true, &[]);
    camera_params(&rec, &matrix_text, [0.0; 3], 1);
    set_param(&rec, "fov", Value::Dbl(vec![sample_fov(&json)]));
    let (aw, ah) = atlas::atlas_size(MAP, SLOTS);
    let (st, data) = render(&rp, &rec, aw, ah, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_eq!(atlas::decode(&image_of(&data, aw, ah).view()).unwrap(), want_envs);

    // Focal length + horizontal aperture: the library with focal_mm and sensor_width_mm.
    set_param(&comp, "lens", Value::Int(vec![0]));
    set_param(&comp, "focal", Value::Dbl(vec![40.0]));
    set_param(&comp, "haperture", Value::Dbl(vec![36.0]));
    let focal_json = edited_json(&json, |o| {
        o.remove("fov_x_deg");
        o.insert("focal_mm".into(), 40.0.into());
        o.insert("sensor_width_mm".into(), 36.0.into());
    });
    let starts = PROGRESS_STARTS.load(Ordering::SeqCst);
    let (st, got_focal) = render(&cp, &comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts + 1, "a new lens reconstructs");
    assert_same("focal + aperture vs focal_mm + sensor_width_mm", &got_focal, &library(&scene, &focal_json).1);

    // Rotate in order ZXY, the angles of the sample's matrix: M = Ry·Rx·Rz.
    let m = |r: usize, c: usize| matrix[r * 4 + c];
    let ax = (-m(1, 2)).asin();
    let ay = m(0, 2).atan2(m(2, 2));
    let az = m(1, 0).atan2(m(1, 1));
    let degrees = [ax.to_degrees(), ay.to_degrees(), az.to_degrees()];
    let r = DMat3::from_rotation_y(degrees[1].to_radians())
        * (DMat3::from_rotation_x(degrees[0].to_radians()) * DMat3::from_rotation_z(degrees[2].to_radians()));
    for row in 0..3 {
        for col in 0..3 {
            assert!(
                (r.col(col)[row] - m(row, col)).abs() < 1e-6,
                "({row},{col}): {} vs {}",
                r.col(col)[row],
                m(row, col)
            );
        }
    }
    // The camera's view direction (−Z) is the sample's.
    let look = r * DVec3::NEG_Z;
    assert!((look - DVec3::new(-m(0, 2), -m(1, 2), -m(2, 2))).length() < 1e-6);
    let rotated: Vec<f64> = (0..16)
        .map(|i| {
            let (row, col) = (i / 4, i % 4);
            match (row, col) {
                (3, 3) => 1.0,
                (3, _) | (_, 3) => 0.0,
                _ => r.col(col)[row],
            }
        })
        .collect();
    let rotated_json = edited_json(&json, |o| {
        o.insert("camera_to_world".into(), rotated.clone().into());
    });
    camera_params(&comp, "", degrees, 1);
    let (st, got_rot) = render(&cp, &comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_same("rotate ZXY vs the camera of Ry·Rx·Rz", &got_rot, &library(&scene, &rotated_json).1);
    // Another order turns the camera elsewhere: a new reconstruction, another image.
    set_param(&comp, "rotOrder", Value::Int(vec![0])); // XYZ
    let starts = PROGRESS_STARTS.load(Ordering::SeqCst);
    let (st, got_xyz) = render(&cp, &comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts + 1);
    assert_ne!(got_xyz, got_rot, "the rotation order matters");
    // Back to ZXY: served from the cache, the same bytes.
    set_param(&comp, "rotOrder", Value::Int(vec![4]));
    let starts = PROGRESS_STARTS.load(Ordering::SeqCst);
    let (st, again) = render(&cp, &comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_eq!(PROGRESS_STARTS.load(Ordering::SeqCst), starts, "cached");
    assert_same("cached rotate ZXY", &again, &got_rot);

    // A camera file wins over the parameters (still the rotated ones): camera.json.
    set_str_param(&comp, "cameraFile", &format!("{DIR}/camera.json"));
    let (st, from_file) = render(&cp, &comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatOK, "{}", last_error());
    assert_same("camera file over the parameters", &from_file, &want);
    set_str_param(&comp, "cameraFile", "");

    // Bad values: failed, with a message naming the parameter; nothing panics.
    set_param(&comp, "lens", Value::Int(vec![1]));
    set_param(&comp, "fov", Value::Dbl(vec![180.0]));
    let (st, out) = render(&cp, &comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatFailed);
    assert!(last_error().contains("camera parameters") && last_error().contains("field of view"), "{}", last_error());
    assert!(out.iter().all(|v| *v == -7.0));
    assert_eq!(instance_changed(&cp, &comp, "fov"), kOfxStatFailed);
    set_param(&comp, "fov", Value::Dbl(vec![sample_fov(&json)]));
    assert_eq!(instance_changed(&cp, &comp, "fov"), kOfxStatOK);
    set_str_param(&comp, "cameraMatrix", "1 0 0 0 0 1 0 0 0 0 1 0");
    let (st, _) = render(&cp, &comp, w, h, 1.0, false);
    assert_eq!(st, kOfxStatFailed);
    assert!(last_error().contains("camera matrix") && last_error().contains("16"), "{}", last_error());
    assert_eq!(instance_changed(&rp, &rec, "cameraMatrix"), kOfxStatOK, "Reconstruct's own matrix is fine");
    set_str_param(&rec, "cameraMatrix", "-1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1");
    assert_eq!(instance_changed(&rp, &rec, "cameraMatrix"), kOfxStatFailed);
    assert!(last_error().contains("mirrored"), "{}", last_error());
    // Camera-space normals do not read the camera parameters.
    set_param(&comp, "normalSpace", Value::Int(vec![0]));
    assert_eq!(instance_changed(&cp, &comp, "cameraMatrix"), kOfxStatOK);

    for (p, i) in [(&rp, &rec), (&cp, &comp)] {
        assert_eq!(p.call(kOfxActionDestroyInstance, i.handle(), None, None), kOfxStatOK);
    }
    assert_eq!(IMAGES_OUT.load(Ordering::SeqCst), 0, "every fetched image was released");
    assert_eq!(rp.call(kOfxActionUnload, std::ptr::null(), None, None), kOfxStatOK);
    assert_eq!(cp.call(kOfxActionUnload, std::ptr::null(), None, None), kOfxStatOK);
}
