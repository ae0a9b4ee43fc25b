//! Accuracy on the embedded sample: a Blender Cycles render and its twin with a 3D bump on
//! the sphere (id 1) and the torus (id 3). Recompositing the unbumped passes with the
//! bumped render's normals must come closer to the bumped render than the unbumped image.
//!
//! Metric: root mean square error against the bumped render's Combined pass over the edited
//! pixels (those whose normal differs between the two renders), per object and overall, on
//! display values (linear RGB clamped to [0, 1] and sRGB-encoded: what the artist sees; in
//! linear RGB the gold sphere's HDR highlights, up to ~50, would outweigh everything else).
//! The same run without reflection environments (R~ = R0, diffuse only) is the reference
//! for the reflection term: the metallic gold sphere has no diffuse term, so all of its gain
//! comes from the reflection map, and reshading its reflection must reduce the error
//! against the bumped render compared with diffuse-only.

use shapecomp::core::camera::Camera;
use shapecomp::core::frame::NormalSpace;
use shapecomp::core::image::Image;
use shapecomp::core::recomposite::{recomposite, RecompositeParams};
use shapecomp::core::reconstruct::{reconstruct, ReconstructOptions};
use shapecomp::io::exr::ChannelSet;
use shapecomp::io::passes::{modified_normals, MappingOptions, PassSet};
use std::collections::BTreeMap;

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sample");

struct Errors {
    /// id → (sum of squared error ours, sum of squared error before, pixels)
    per_id: BTreeMap<i32, (f64, f64, usize)>,
    /// The reconstructed ids.
    reconstructed: Vec<f32>,
}

impl Errors {
    fn rmse(&self, ids: &[i32]) -> (f64, f64, usize) {
        let (mut a, mut b, mut n) = (0.0, 0.0, 0);
        for id in ids {
            if let Some(&(sa, sb, sn)) = self.per_id.get(id) {
                a += sa;
                b += sb;
                n += sn;
            }
        }
        ((a / (3 * n.max(1)) as f64).sqrt(), (b / (3 * n.max(1)) as f64).sqrt(), n)
    }
}

/// Linear value → clamped, sRGB-encoded display value.
fn display(v: f32) -> f64 {
    f64::from(shapecomp::io::png::linear_to_srgb(v))
}

/// `reflection`: reconstruct reflection maps; `transport_distance`: the reflection
/// transport's reach (0 turns it off).
fn run(reflection: bool, transport_distance: f32) -> Errors {
    let passes = PassSet::read(format!("{DIR}/passes.exr"), &MappingOptions::default()).unwrap();
    let bumped = ChannelSet::read(format!("{DIR}/bumped.exr")).unwrap();
    let modified = modified_normals(&bumped, None, None).unwrap();
    let truth_passes = PassSet::from_channels(&bumped, &MappingOptions::default().resolve(&bumped).unwrap()).unwrap();
    let truth = &truth_passes.beauty;
    let camera = Camera::from_json(&std::fs::read_to_string(format!("{DIR}/camera.json")).unwrap()).unwrap();
    let frame = passes.frame_inputs(Some(camera), NormalSpace::World);
    let mut opts = ReconstructOptions::default();
    if !reflection {
        opts.reflection = None;
    }
    let (envs, report) = reconstruct(&frame, Some(&modified.view()), &opts, &mut |_, _| {}).unwrap();
    if reflection {
        assert!(envs.get(1.0).unwrap().reflection.is_some(), "the glossy sphere needs a reflection map: {report:?}");
    }
    assert!(envs.get(1.0).is_some() && envs.get(3.0).is_some(), "bumped ids must be reconstructed: {report:?}");
    let params = RecompositeParams { transport_distance, ..Default::default() };
    let mut out = Image::filled(passes.width, passes.height, 4, 0.0);
    let rep = recomposite(&frame, &modified.view(), &envs, &params, &mut out.view_mut()).unwrap();
    assert!(rep.reshaded > 7000, "{rep:?}");
    let ids = passes.id.as_ref().unwrap();
    let mut per_id = BTreeMap::new();
    for y in 0..passes.height {
        for x in 0..passes.width {
            if passes.normal.pixel(x, y) == modified.pixel(x, y) {
                assert_eq!(out.pixel(x, y), passes.beauty.pixel(x, y), "unedited pixel ({x}, {y}) changed");
                continue;
            }
            let e = per_id.entry(ids.pixel(x, y)[0] as i32).or_insert((0.0, 0.0, 0));
            for c in 0..3 {
                let t = display(truth.pixel(x, y)[c]);
                e.0 += (display(out.pixel(x, y)[c]) - t).powi(2);
                e.1 += (display(passes.beauty.pixel(x, y)[c]) - t).powi(2);
            }
            e.2 += 1;
        }
    }
    Errors { per_id, reconstructed: envs.ids() }
}

#[test]
fn reshading_the_sample_comes_closer_to_the_bumped_render() {
    let default_transport = RecompositeParams::default().transport_distance;
    let diffuse_only = run(false, 0.0);
    let maps_only = run(true, 0.0);
    let e = run(true, default_transport);
    for (id, name) in [(1, "sphere"), (2, "suzanne"), (3, "torus"), (4, "ground")] {
        let (ours, before, n) = e.rmse(&[id]);
        let (d_only, _, _) = diffuse_only.rmse(&[id]);
        let (m_only, _, _) = maps_only.rmse(&[id]);
        eprintln!(
            "id {id} ({name}): {n} edited pixels, RMSE ours {ours:.5}, maps without transport {m_only:.5}, \
             diffuse only {d_only:.5}, unedited {before:.5}"
        );
    }
    let all = [0, 1, 2, 3, 4];
    let (ours, before, n) = e.rmse(&all);
    let (d_only, _, _) = diffuse_only.rmse(&all);
    eprintln!(
        "all edited pixels: {n}, RMSE ours {ours:.5}, diffuse only {d_only:.5}, unedited {before:.5}, ratio {:.3}",
        ours / before
    );
    // The mostly diffuse torus: the diffuse reshading must recover a clear share of the bump.
    let (torus, torus_before, _) = e.rmse(&[3]);
    assert!(torus < 0.8 * torus_before, "torus: {torus} vs {torus_before}");
    // The glossy-only sphere: the diffuse term cannot help it and must not hurt it; the
    // reflection term must bring it closer to the bumped render.
    let (sphere_d, sphere_before, _) = diffuse_only.rmse(&[1]);
    assert!(sphere_d <= sphere_before * 1.001, "sphere, diffuse only: {sphere_d} vs {sphere_before}");
    let (sphere, _, _) = e.rmse(&[1]);
    assert!(sphere < 0.9 * sphere_d, "sphere with reflection: {sphere} vs diffuse only {sphere_d}");
    // The transport reads the edited reflection off the image where a neighbour shows it:
    // it must not undo what the maps recover.
    let (sphere_m, _, _) = maps_only.rmse(&[1]);
    assert!(sphere <= sphere_m * 1.02, "sphere: with transport {sphere} vs maps alone {sphere_m}");
    // The ground and Suzanne are edited only through silhouette pixels next to the bumped
    // objects (Blender filters the normal pass over the pixel footprint, so a neighbour's
    // bump leaks into them): they are not reconstructed, and come back as rendered — no
    // worse than doing nothing (reshading them with their own environments measured 1.65×
    // and 1.91× doing nothing).
    assert_eq!(e.reconstructed, vec![1.0, 3.0]);
    for id in [2, 4] {
        let (ours, before, n) = e.rmse(&[id]);
        assert!(n > 0 && ours == before, "id {id}: {ours} vs {before}");
    }
    // Overall: better than doing nothing, and the reflection term adds to the diffuse gain.
    assert!(ours < 0.99 * before, "all: {ours} vs {before}");
    assert!(ours < d_only, "all: with reflection {ours} vs diffuse only {d_only}");
}
