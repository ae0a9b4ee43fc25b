//! Tests of the shared node plumbing.

use super::*;
use crate::core::camera::Projection;

#[test]
fn ids_parse() {
    assert_eq!(parse_ids(" ").unwrap(), IdSelection::Edited);
    assert_eq!(parse_ids("ALL").unwrap(), IdSelection::All);
    assert_eq!(parse_ids("1, 3 4").unwrap(), IdSelection::List(vec![1.0, 3.0, 4.0]));
    // Names are Cryptomatte ids (the specification's examples), quoted ones keep spaces.
    let ids = |s| match parse_ids(s).unwrap() {
        IdSelection::List(v) => v.iter().map(|f| f.to_bits()).collect::<Vec<_>>(),
        other => panic!("{other:?}"),
    };
    assert_eq!(ids("bunny, 2"), vec![0x13851a76, 2f32.to_bits()]);
    assert_eq!(ids("\"bunny\" default"), vec![0x13851a76, 0x42c9679f]);
    assert_eq!(ids("\"a b\""), vec![crate::io::cryptomatte::name_id("a b").to_bits()]);
    assert!(parse_ids("kettle*").unwrap_err().message.contains("manifest"));
    assert!(parse_ids("\"\"").is_err());
}

#[test]
fn rotation_orders_apply_the_first_letter_first() {
    let m = |d: [f64; 3], o: usize| {
        let r = rotation_matrix(d, o).unwrap();
        glam::DMat3::from_cols_array(&[r[0], r[4], r[8], r[1], r[5], r[9], r[2], r[6], r[10]])
    };
    let (rx, ry, rz) = (
        glam::DMat3::from_rotation_x(20f64.to_radians()),
        glam::DMat3::from_rotation_y((-35f64).to_radians()),
        glam::DMat3::from_rotation_z(50f64.to_radians()),
    );
    let d = [20.0, -35.0, 50.0];
    let zxy = ROT_ORDERS.iter().position(|o| *o == "ZXY").unwrap();
    assert_eq!(zxy, DEFAULT_ROT_ORDER as usize);
    assert!((m(d, zxy) - ry * rx * rz).to_cols_array().iter().all(|e| e.abs() < 1e-15));
    let xyz = ROT_ORDERS.iter().position(|o| *o == "XYZ").unwrap();
    assert!((m(d, xyz) - rz * ry * rx).to_cols_array().iter().all(|e| e.abs() < 1e-15));
    // Turning 90° about Y: the camera's −Z axis (its view direction) is world −X.
    let look = m([0.0, 90.0, 0.0], zxy) * glam::DVec3::NEG_Z;
    assert!((look - glam::DVec3::NEG_X).length() < 1e-12, "{look}");
    // Homogeneous row and no translation.
    let r = rotation_matrix(d, zxy).unwrap();
    assert_eq!([r[3], r[7], r[11], r[12], r[13], r[14], r[15]], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    assert!(rotation_matrix(d, 6).is_err());
}

#[test]
fn camera_matrix_parses_16_numbers() {
    assert_eq!(parse_matrix("  ").unwrap(), None);
    let m = parse_matrix("[1,0,0,0.5, 0 1 0 0, 0,0,1,0, 0,0,0,1]").unwrap().unwrap();
    assert_eq!(m[3], 0.5);
    assert_eq!(m[15], 1.0);
    assert!(parse_matrix("1 0 0").unwrap_err().to_string().contains("16 are needed"));
    assert!(parse_matrix("1 0 0 x").unwrap_err().to_string().contains("'x'"));
    assert!(parse_matrix(&["nan"; 16].join(" ")).is_err());
}

#[test]
fn camera_params_build_the_camera_of_the_equivalent_json() {
    let pose = [1.0, 0.0, 0.0, 2.0, 0.0, 0.0, -1.0, -5.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let focal = CameraParams {
        orthographic: false,
        camera_to_world: pose,
        lens: Lens::Focal { focal_mm: 18.0, aperture_mm: 36.0 },
        ortho_scale: 1.0,
    };
    let json = r#"{"type":"perspective","width":320,"height":240,"focal_mm":18,"sensor_width_mm":36,
        "camera_to_world":[1,0,0,2, 0,0,-1,-5, 0,1,0,1, 0,0,0,1]}"#;
    assert_eq!(focal.camera(320, 240).unwrap(), Camera::from_json(json).unwrap());
    let fov = CameraParams { lens: Lens::FieldOfView { degrees: 48.45549063590834 }, ..focal };
    let cam = fov.camera(64, 48).unwrap();
    assert_eq!(cam.projection, Projection::Perspective { fov_x: 48.45549063590834f64.to_radians() });
    assert_eq!((cam.width, cam.height), (64, 48));
    let ortho = CameraParams { orthographic: true, ortho_scale: 3.5, ..focal };
    assert_eq!(ortho.camera(4, 4).unwrap().projection, Projection::Orthographic { scale: 3.5 });
    // Bad values: a message, no camera.
    let bad = CameraParams { lens: Lens::FieldOfView { degrees: 180.0 }, ..focal };
    assert!(bad.camera(4, 4).unwrap_err().to_string().contains("field of view"));
    let bad = CameraParams { lens: Lens::Focal { focal_mm: 0.0, aperture_mm: 36.0 }, ..focal };
    assert!(bad.camera(4, 4).unwrap_err().to_string().contains("focal_mm"));
    let mut mirrored = focal;
    mirrored.camera_to_world[0] = -1.0;
    assert!(mirrored.camera(4, 4).unwrap_err().to_string().contains("mirrored"));
}

#[test]
fn hashes_tell_frames_apart_and_ignore_threads() {
    // Rows of 7 × 4 samples: one step of every state, then the remainder of 12 samples.
    let a = Image::filled(7, 5, 4, 0.5);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    assert_eq!(pool.install(|| hash_view(&a.view())), hash_view(&a.view()));
    // One sample changed anywhere (any state, either half of a pair, the remainder, any
    // row) changes the hash; so does moving a value to another sample.
    let h = hash_view(&a.view());
    for y in 0..5 {
        for k in 0..28 {
            let mut b = a.clone();
            b.pixel_mut(k / 4, y)[k % 4] = 0.25;
            assert_ne!(hash_view(&b.view()), h, "sample {k} of row {y}");
        }
    }
    let (mut b, mut c) = (a.clone(), a.clone());
    b.pixel_mut(0, 0)[0] = 0.25;
    c.pixel_mut(0, 0)[1] = 0.25;
    assert_ne!(hash_view(&b.view()), hash_view(&c.view()));
    // The same samples in another shape.
    assert_ne!(hash_view(&Image::filled(5, 7, 4, 0.5).view()), h);
    assert_ne!(hash_view(&Image::filled(14, 5, 2, 0.5).view()), h);
}

#[test]
fn a_filtered_id_clip_is_refused_with_where_and_what_to_do() {
    // Two objects side by side, ids 1 and 2, on an 8 × 4 frame.
    let (w, h) = (8, 4);
    let beauty = Image::filled(w, h, 4, 0.5);
    let normal = Image::filled(w, h, 4, 0.0);
    let mut ids = Image::filled(w, h, 1, 1.0);
    for y in 0..h {
        for x in w / 2..w {
            ids.pixel_mut(x, y)[0] = 2.0;
        }
    }
    let check = |ids: &Image| {
        let mut frame =
            FrameInputs::new(beauty.view(), ShadingInput::Total { shading: beauty.view(), color: None }, normal.view());
        frame.id = Some(ids.view());
        check_unfiltered_ids(&frame)
    };
    assert!(check(&ids).is_ok(), "integer ids");
    // A box filter averaged the column between them: ids 1.5, new objects that do not exist.
    let mut filtered = ids.clone();
    for y in 1..h {
        filtered.pixel_mut(w / 2, y)[0] = 1.5;
    }
    let e = check(&filtered).unwrap_err();
    for words in ["ID clip", "3 non-integer ids among 32", "1.5", "column 4, row 1", "nearest"] {
        assert!(e.message.contains(words), "{words:?} in {}", e.message);
    }
    // Ids that are not integers by design (hashes): read as they are.
    let mut hashes = ids.clone();
    for (k, v) in hashes.data.iter_mut().enumerate() {
        *v = 0.123 + (k % 3) as f32 * 0.5;
    }
    assert!(check(&hashes).is_ok(), "hash ids");
    // A Cryptomatte's rank-0 ids over a wide background of id 0: read as they are.
    let mut matte = Image::filled(w, h, 1, 0.0);
    for x in 0..2 {
        matte.pixel_mut(x, 0)[0] = crate::io::cryptomatte::name_id("bunny");
    }
    assert!(check(&matte).is_ok(), "Cryptomatte ids on a background");
}
