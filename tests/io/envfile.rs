//! Environments files: bit-exact round trip over a grid of ids and orders, the documented
//! header layout, and validation of foreign or damaged files.

use shapecomp::core::diffuse::sun::DirectionalLight;
use shapecomp::core::environments::{Environments, FitStats, ObjectEnvironment};
use shapecomp::core::sh::{num_coeffs, ShRgb};
use shapecomp::io::envfile::{decode, encode, load, save, FORMAT, SH_CONVENTION, VERSION};
use shapecomp::io::exr::{encode_channels, ChannelSet, Precision};

fn envs(order: usize, ids: &[f32]) -> Environments {
    let n = num_coeffs(order);
    Environments::new(
        ids.iter()
            .enumerate()
            .map(|(k, &id)| {
                ObjectEnvironment::diffuse_only(
                    id,
                    ShRgb::from_coeffs(
                        order,
                        (0..n)
                            .map(|i| {
                                let t = (k * 31 + i * 7) as f32;
                                [t.sin() * 1e3, f32::from_bits(0x0000_0001 + i as u32), -t.cos() / 7.0]
                            })
                            .collect(),
                    )
                    .unwrap(),
                    FitStats {
                        pixels: k * 1000 + 1,
                        active_constraints: [k, k + 1, 9],
                        max_violation: 1e-6,
                        rms_residual: [0.25, 0.5, 0.75],
                    },
                )
            })
            .collect(),
    )
}

#[test]
fn round_trip_is_bit_exact_over_ids_and_orders() {
    let dir = std::env::temp_dir().join(format!("shapecomp-io-env-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ids = [0.0f32, 1.0, 2.0, 0.1, -7.5, 16_777_217.0, f32::MIN_POSITIVE, 1e-40, 3.402_823e38];
    for order in 0..=4 {
        let e = envs(order, &ids);
        let p = dir.join(format!("env{order}.exr"));
        save(&p, &e).unwrap();
        let back = load(&p).unwrap();
        assert_eq!(back.len(), ids.len());
        for (a, b) in e.objects().iter().zip(back.objects()) {
            assert_eq!(a.id.to_bits(), b.id.to_bits());
            assert_eq!(a.stats, b.stats);
            let bits = |s: &ShRgb| s.coeffs().iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a.diffuse), bits(&b.diffuse), "order {order} id {}", a.id);
        }
        // Lookup by id works on the loaded set.
        assert!(back.get(16_777_217.0).is_some() && back.get(0.1).is_some());
    }
}

#[test]
fn header_holds_the_documented_attributes() {
    let e = envs(2, &[3.0, 1.5]);
    let bytes = encode(&e, "mem.exr").unwrap();
    let set = ChannelSet::from_bytes(&bytes, "mem.exr").unwrap();
    assert_eq!((set.width, set.height), (9, 2));
    let text = |k: &str| match set.attributes.get(k) {
        Some(exr::prelude::AttributeValue::Text(t)) => t.to_string(),
        other => panic!("{k}: {other:?}"),
    };
    let int = |k: &str| match set.attributes.get(k) {
        Some(exr::prelude::AttributeValue::I32(v)) => *v,
        other => panic!("{k}: {other:?}"),
    };
    assert_eq!(text("shapecomp.format"), FORMAT);
    assert_eq!(int("shapecomp.version"), VERSION);
    assert_eq!(int("shapecomp.shOrder"), 2);
    assert_eq!(int("shapecomp.objectCount"), 2);
    assert_eq!(text("shapecomp.shConvention"), SH_CONVENTION);
    // Rows sorted by id: 1.5 then 3.
    assert_eq!(text("shapecomp.ids"), "3fc00000 40400000");
    assert_eq!(text("shapecomp.idValues"), "1.5 3");
    assert!(text("shapecomp.fitStats").starts_with("[{"));
    // Pixel (i, k) = coefficient i of row k.
    let row1 = &e.objects()[1].diffuse.coeffs()[4];
    assert_eq!(set.get("G").unwrap()[9 + 4].to_bits(), row1[1].to_bits());
}

#[test]
fn damaged_files_are_refused_with_the_reason() {
    let good = ChannelSet::from_bytes(&encode(&envs(2, &[1.0, 2.0]), "g.exr").unwrap(), "g.exr").unwrap();
    let check = |edit: &dyn Fn(&mut ChannelSet), want: &str| {
        let mut s = good.clone();
        edit(&mut s);
        let bytes = encode_channels("bad.exr", &s, Precision::Float).unwrap();
        let e = decode(&bytes, "bad.exr").unwrap_err().to_string();
        assert!(e.contains("bad.exr") && e.contains(want), "want '{want}' in: {e}");
    };
    let text = |s: &str| exr::prelude::AttributeValue::Text(exr::prelude::Text::from(s));
    check(
        &|s| {
            s.attributes.insert("shapecomp.version".into(), exr::prelude::AttributeValue::I32(99));
        },
        "version 99",
    );
    check(
        &|s| {
            s.attributes.insert("shapecomp.shOrder".into(), exr::prelude::AttributeValue::I32(3));
        },
        "16 coefficients",
    );
    check(
        &|s| {
            s.attributes.insert("shapecomp.ids".into(), text("3f800000 zz"));
        },
        "'zz'",
    );
    check(
        &|s| {
            s.attributes.insert("shapecomp.ids".into(), text("3f800000 3f800000"));
        },
        "twice",
    );
    check(
        &|s| {
            s.attributes.insert("shapecomp.shConvention".into(), text("complex SH"));
        },
        "convention",
    );
    check(
        &|s| {
            s.attributes.remove("shapecomp.fitStats");
        },
        "shapecomp.fitStats",
    );
    check(
        &|s| {
            s.attributes.insert("shapecomp.fitStats".into(), text("[1,2]"));
        },
        "malformed",
    );
    check(
        &|s| {
            let mut r = s.get("R").unwrap().to_vec();
            r[3] = f32::NAN;
            s.insert("R", r, shapecomp::io::exr::SampleKind::Float).unwrap();
        },
        "not finite",
    );
}

#[test]
fn maps_round_trip_bit_for_bit_in_the_atlas() {
    use glam::Vec3;
    use shapecomp::core::reflection::environment::{NoReflection, ReflectionEnvironment, ReflectionStats};
    use shapecomp::core::reflection::holefill::HoleFillReport;
    use shapecomp::core::reflection::partial::PartialReport;
    use shapecomp::core::reflection::view_angle::AngleCurve;
    use shapecomp::core::reflection::{MapGeometry, SphereMap};
    let mut e = envs(2, &[1.0, 2.0, 5.0]).objects().to_vec();
    let g16 = MapGeometry::new(16).unwrap();
    let g32 = MapGeometry::new(32).unwrap();
    let nd: Vec<f32> = (0..g16.len()).map(|k| (k as f32 * 0.37).sin().abs()).collect();
    e[0].normal_distance = Some(SphereMap::from_texels(g16, nd).unwrap());
    let values: Vec<Vec3> =
        (0..g32.len()).map(|k| Vec3::new(k as f32, -(k as f32) * 1e-3, 1e4 / (1.0 + k as f32))).collect();
    let dist: Vec<f32> = (0..g32.len()).map(|k| (k % 7) as f32 * 0.01).collect();
    let stats = ReflectionStats {
        partial: PartialReport {
            pixels: 10,
            corners: 9,
            quads: 4,
            known_texels: 100,
            owned_texels: 1600,
            ..Default::default()
        },
        hole_fill: HoleFillReport { unknowns: 1500, iterations: 3, change: 1e-4, residual: 2e-4, converged: true },
        blurred_texels: 12,
        coverage: 0.0625,
    };
    e[1].reflection = Some(
        ReflectionEnvironment::new(
            &SphereMap::from_texels(g32, values).unwrap(),
            &SphereMap::from_texels(g32, dist).unwrap(),
            stats,
        )
        .unwrap(),
    );
    e[1].specular_curve = Some(AngleCurve { f0: 0.04, f90: 1.0 / 3.0 });
    e[1].diffuse_curve = Some(AngleCurve { f0: 0.8, f90: -0.1 });
    e[1].sun =
        Some(DirectionalLight { direction: Vec3::new(-0.44, -0.62, 0.65).normalize(), colour: [0.7, 0.68, 0.66] });
    // A curve without a map (an object too small for one).
    e[2].specular_curve = Some(AngleCurve { f0: 0.05, f90: 0.5 });
    e[2].no_reflection = Some(NoReflection::Negligible { share: 0.001 });
    let envs = Environments::new(e);
    let bytes = encode(&envs, "atlas.exr").unwrap();
    let set = ChannelSet::from_bytes(&bytes, "atlas.exr").unwrap();
    // Widest row: the 32-texel map's two faces; rows: 3 SH rows + 16 + 32 map rows.
    assert_eq!((set.width, set.height), (64, 3 + 16 + 32));
    let back = decode(&bytes, "atlas.exr").unwrap();
    assert_eq!(back.len(), 3);
    for (a, b) in envs.objects().iter().zip(back.objects()) {
        assert_eq!(a.id.to_bits(), b.id.to_bits());
        let bits =
            |m: &Option<SphereMap<f32>>| m.as_ref().map(|m| m.texels().iter().map(|v| v.to_bits()).collect::<Vec<_>>());
        assert_eq!(bits(&a.normal_distance), bits(&b.normal_distance));
        assert_eq!(a.reflection.is_some(), b.reflection.is_some());
        if let (Some(ra), Some(rb)) = (&a.reflection, &b.reflection) {
            let vb = |r: &ReflectionEnvironment| {
                r.packed().texels().iter().flat_map(|v| v.to_array().map(f32::to_bits)).collect::<Vec<_>>()
            };
            assert_eq!(vb(ra), vb(rb));
            assert_eq!(ra.stats, rb.stats);
        }
        assert_eq!(a.no_reflection, b.no_reflection);
        assert_eq!((a.diffuse_curve, a.specular_curve), (b.diffuse_curve, b.specular_curve));
        assert_eq!(a.sun, b.sun);
    }
    let o = back.objects();
    assert!(o[1].diffuse_curve.is_some() && o[1].specular_curve.is_some() && o[2].specular_curve.is_some());
    assert!(o[1].sun.is_some() && o[0].sun.is_none());
    // A file written before the curves (no curve keys) reads without them.
    let mut old = set.clone();
    let blocks = match old.attributes.get("shapecomp.blocks") {
        Some(exr::prelude::AttributeValue::Text(t)) => t.to_string(),
        other => panic!("{other:?}"),
    };
    let mut parsed: serde_json::Value = serde_json::from_str(&blocks).unwrap();
    for b in parsed.as_array_mut().unwrap() {
        let b = b.as_object_mut().unwrap();
        b.remove("specular_curve");
        b.remove("diffuse_curve");
        b.remove("directional_light");
    }
    old.attributes.insert(
        "shapecomp.blocks".into(),
        exr::prelude::AttributeValue::Text(exr::prelude::Text::from(parsed.to_string().as_str())),
    );
    let back = decode(&encode_channels("old.exr", &old, Precision::Float).unwrap(), "old.exr").unwrap();
    assert!(back.objects().iter().all(|o| o.diffuse_curve.is_none() && o.specular_curve.is_none() && o.sun.is_none()));
    // A block that does not fit is refused with the reason.
    let mut bad = set.clone();
    let blocks = match bad.attributes.get("shapecomp.blocks") {
        Some(exr::prelude::AttributeValue::Text(t)) => t.to_string(),
        other => panic!("{other:?}"),
    };
    bad.attributes.insert(
        "shapecomp.blocks".into(),
        exr::prelude::AttributeValue::Text(exr::prelude::Text::from(
            blocks.replacen("\"reflection_size\":32", "\"reflection_size\":64", 1).as_str(),
        )),
    );
    let e = decode(&encode_channels("bad.exr", &bad, Precision::Float).unwrap(), "bad.exr").unwrap_err().to_string();
    assert!(e.contains("does not fit"), "{e}");
}
