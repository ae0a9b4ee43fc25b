//! Validation of the reflection reconstruction in the spirit of thesis figure 5.6 (right):
//! a procedural HDR environment E with sharp features (bright windows, a checker band, a
//! horizon gradient) is reflected as a perfect mirror, R0(x) = E(r(x)), by known shapes
//! rendered analytically (distant lighting, no occlusion); the reconstructed map must
//! return E over the directions the shape covers, and reshading an edit must approach the
//! analytic reshading E(r~). Then the hard cases: an object covering a few percent of the
//! directions, a tiny object and a near-flat one (recompositing never worse than leaving
//! the edit out), the identity, and thread-count determinism.
//!
//! Errors are absolute differences (largest over channels) relative to the range of E
//! (max − min over directions and channels, ≈ 50). Figures:
//! `cargo test --release --test numerics reflection_validation -- --nocapture`.

use crate::scenes::{environment, environment_range, map_error, reshade_error, MapError, ReshadeError, Scene};
use crate::scenes::{heightfield, rot_x, sphere, sphere_cap, torus, Lens, Shape};
use glam::{DVec3, Vec3};
use shapecomp::core::environments::Environments;
use shapecomp::core::image::Image;
use shapecomp::core::recomposite::{recomposite, RecompositeParams, RecompositeReport, ReflectionOcclusion};
use shapecomp::core::reconstruct::{reconstruct, IdSelection, ReconstructOptions};
use shapecomp::core::reflection::environment::{reconstruct_reflection, ReflectionEnvironment, ReflectionOptions};

const ID: f32 = 1.0;

fn all_ids() -> ReconstructOptions {
    ReconstructOptions { ids: IdSelection::All, ..Default::default() }
}

fn render(size: usize, lens: Lens, shape: Shape, albedo: f64) -> Scene {
    Scene::render(size, size, lens, &[(ID, shape)], DVec3::splat(albedo))
}

/// The map validated through the plain lookup: R~ = R0 + ν·cR·(S·R(r~) − R0).
fn lookup_form() -> RecompositeParams {
    RecompositeParams { reflection_occlusion: ReflectionOcclusion::Ignore, ..Default::default() }
}

fn recomposited(s: &Scene, split: bool, modified: &Image, envs: &Environments) -> (Image, RecompositeReport) {
    recomposited_with(s, split, modified, envs, &lookup_form())
}

fn recomposited_with(
    s: &Scene,
    split: bool,
    modified: &Image,
    envs: &Environments,
    params: &RecompositeParams,
) -> (Image, RecompositeReport) {
    let mut out = Image::filled(s.width, s.height, 4, -1.0);
    let report = recomposite(&s.frame(split), &modified.view(), envs, params, &mut out.view_mut()).unwrap();
    (out, report)
}

/// Reconstructs every id of `s` (through `core::reconstruct`), recomposites `modified` and
/// measures the map and the reshaded image (through the plain lookup, which shows the map's
/// error alone); prints one line. Also checks the default, residual-fit form,
/// R0 + V·S·(R(r~) − R(r)): where R0 = S·E(r) exactly (no noise, no occlusion) its error is
/// the map's at r~ less the map's at r, and V < 1 wherever the map at r is brighter than
/// the pixel. Measured on these four scenes: mean 1.7–2.2×, p95 2.3–2.5× the lookup's (the
/// price of keeping what the map does not hold, which the ground-truth scenes measure as a
/// gain; docs/occlusion.md).
fn validate(name: &str, s: &Scene, split: bool, modified: &Image) -> (ReflectionEnvironment, MapError, ReshadeError) {
    let (envs, _) = reconstruct(&s.frame(split), None, &all_ids(), &mut |_, _| {}).unwrap();
    let env = envs.get(ID).and_then(|o| o.reflection.clone()).expect("a reflection environment");
    let m = map_error(&env);
    let (out, _) = recomposited(s, split, modified, &envs);
    assert!(out.data.iter().all(|v| v.is_finite()), "{name}: non-finite output");
    let r = reshade_error(s, modified, &out, ID, Some(&env));
    let (out_default, _) = recomposited_with(s, split, modified, &envs, &RecompositeParams::default());
    let d = reshade_error(s, modified, &out_default, ID, Some(&env));
    assert!(out_default.data.iter().all(|v| v.is_finite()), "{name}: non-finite output (residual form)");
    assert!(
        d.covered.mean <= 2.5 * r.covered.mean && d.covered.p95 <= 2.7 * r.covered.p95,
        "{name}: residual form mean {:e} p95 {:e} against the lookup's {:e} {:e}",
        d.covered.mean,
        d.covered.p95,
        r.covered.mean,
        r.covered.p95
    );
    assert!(d.covered.mean < 0.5 * d.covered_unedited.mean, "{name}: residual form {:e}", d.covered.mean);
    eprintln!(
        "{name}: {} px, map {s}²×2; map vs E over covered texels: mean {:.2e}, p95 {:.2e} ({:.1} % of directions \
         covered); reshaded vs E(r~) over {} edited px with covered r~: mean {:.2e}, p95 {:.2e} (unedited: mean \
         {:.2e}, p95 {:.2e}); residual form: mean {:.2e}, p95 {:.2e}",
        s.pixels_of(ID),
        m.error.mean,
        m.error.p95,
        100.0 * m.covered,
        r.covered.count,
        r.covered.mean,
        r.covered.p95,
        r.covered_unedited.mean,
        r.covered_unedited.p95,
        d.covered.mean,
        d.covered.p95,
        s = env.size(),
    );
    (env, m, r)
}

/// Asserts the measured figures against bounds (map mean, map p95, minimum coverage,
/// reshaded mean, reshaded p95), and that reshading beats leaving the edit out.
fn check(name: &str, m: &MapError, r: &ReshadeError, bounds: [f64; 5]) {
    let [map_mean, map_p95, covered, shade_mean, shade_p95] = bounds;
    assert!(m.error.mean < map_mean, "{name}: map mean {:e} ≥ {map_mean}", m.error.mean);
    assert!(m.error.p95 < map_p95, "{name}: map p95 {:e} ≥ {map_p95}", m.error.p95);
    assert!(m.covered > covered, "{name}: covered {} ≤ {covered}", m.covered);
    assert!(r.covered.count > 1000, "{name}: only {} edited pixels with covered r~", r.covered.count);
    assert!(r.covered.mean < shade_mean, "{name}: reshaded mean {:e} ≥ {shade_mean}", r.covered.mean);
    assert!(r.covered.p95 < shade_p95, "{name}: reshaded p95 {:e} ≥ {shade_p95}", r.covered.p95);
    assert!(
        r.covered.mean < 0.5 * r.covered_unedited.mean,
        "{name}: reshaded {:e} not well below unedited {:e}",
        r.covered.mean,
        r.covered_unedited.mean
    );
}

/// The orthographic sphere: 320² frame, radius 133 px.
fn orthographic_sphere() -> Scene {
    render(320, Lens::Orthographic { pixel: 2.4 / 320.0 }, sphere(DVec3::new(0.0, 0.0, -3.0), 1.0), 0.1)
}

#[test]
fn sphere_orthographic() {
    let s = orthographic_sphere();
    let modified = s.embossed(0.7);
    let (env, m, r) = validate("sphere, orthographic", &s, true, &modified);
    // The same map as reconstruct_reflection gives directly.
    let direct = reconstruct_reflection(&s.frame(true), ID, &ReflectionOptions::default()).unwrap().unwrap();
    assert_eq!(direct, env);
    // Measured: map mean 2.0e-3, p95 3.3e-6 (away from the sharp edges the mirror sphere's
    // polygons interpolate E to f32 rounding; the mean is the edges' one-texel bands), 99.6 %
    // covered; reshaded mean 4.8e-3, p95 1.0e-2 (unedited 4.6e-2, 0.49).
    check("sphere, orthographic", &m, &r, [4e-3, 1e-4, 0.95, 1e-2, 2e-2]);
}

#[test]
fn sphere_perspective() {
    let s = render(320, Lens::Perspective { fov_x: 50f64.to_radians() }, sphere(DVec3::new(0.2, -0.1, -3.0), 1.0), 0.1);
    let modified = s.embossed(0.7);
    let (_, m, r) = validate("sphere, perspective", &s, false, &modified);
    // Measured: map mean 2.2e-3, p95 6.2e-6, 94.1 % covered (perspective views reach fewer
    // directions behind the sphere); reshaded mean 3.9e-3, p95 5.8e-3 (unedited 3.9e-2, 0.49).
    check("sphere, perspective", &m, &r, [4e-3, 1e-4, 0.9, 8e-3, 1.2e-2]);
}

fn torus_scene() -> Scene {
    let shape = torus(DVec3::new(0.0, 0.0, -1.6), rot_x(60f64.to_radians()), 0.75, 0.3);
    render(320, Lens::Orthographic { pixel: 2.4 / 320.0 }, shape, 0.1)
}

#[test]
fn torus_orthographic() {
    let s = torus_scene();
    let modified = s.embossed(0.7);
    let (_, m, r) = validate("torus, orthographic", &s, false, &modified);
    // Measured: map mean 6.0e-3, p95 1.3e-2, 98.7 % covered; reshaded mean 1.0e-2, p95 3.8e-2
    // (unedited 5.6e-2, 0.50). Several sheets cover each direction and the seam blur acts
    // where they meet (without it: mean 4.9e-3, p95 9.5e-3).
    check("torus, orthographic", &m, &r, [1.2e-2, 2.5e-2, 0.95, 2e-2, 6e-2]);
}

#[test]
fn bumpy_heightfield() {
    let s = render(320, Lens::Orthographic { pixel: 2.2 / 320.0 }, heightfield(-2.0, 1.0), 0.1);
    let modified = s.embossed(0.7);
    let (_, m, r) = validate("bumpy heightfield", &s, true, &modified);
    // Measured: map mean 6.2e-3, p95 1.5e-2, 55.4 % covered; reshaded mean 6.1e-3, p95
    // 1.6e-2 (unedited 4.9e-2, 0.49). Without the seam blur: mean 5.2e-3, p95 1.3e-2.
    check("bumpy heightfield", &m, &r, [1.2e-2, 3e-2, 0.5, 1.2e-2, 3e-2]);
}

/// Largest |R − R'| between 4-neighbour owned texels of the same face, over texels at
/// least `min_distance` radians from every covered direction, relative to range(E).
fn roughness_far_from_data(env: &ReflectionEnvironment, min_distance: f32) -> f64 {
    let g = *env.geometry();
    let t: Vec<Vec3> = env.values().collect();
    let d: Vec<f32> = env.distances().collect();
    let mut worst = 0.0f64;
    for (k, _, i, j) in crate::scenes::owned_texels(env) {
        if d[k] < min_distance {
            continue;
        }
        for (di, dj) in [(1, 0), (0, 1)] {
            let (i2, j2) = (i + di, j + dj);
            if i2 < g.size() && j2 < g.size() && g.is_owned(i2, j2) {
                let k2 = k + dj * g.size() + di;
                worst = worst.max((t[k] - t[k2]).abs().max_element() as f64);
            }
        }
    }
    worst / environment_range()
}

#[test]
fn a_small_patch_leaves_most_of_the_map_a_hole_yet_finite_and_smooth() {
    // A sphere cap whose normals stay within 12° of one direction: its reflections cover
    // a 24° cap, a few percent of the sphere, and the cap holds window 1's edge.
    let axis = DVec3::new(0.15, 0.2, 1.0);
    let shape = sphere_cap(DVec3::new(0.0, 0.0, -3.0), 1.0, axis, 12f64.to_radians());
    let s = render(256, Lens::Orthographic { pixel: 0.5 / 256.0 }, shape, 0.1);
    let env = reconstruct_reflection(&s.frame(true), ID, &ReflectionOptions::default()).unwrap().unwrap();
    let m = map_error(&env);
    let known: Vec<Vec3> = crate::scenes::owned_texels(&env)
        .iter()
        .filter(|t| env.texel_distance(t.0) == 0.0)
        .map(|t| env.value(t.0))
        .collect();
    let (lo, hi) = known
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |a, v| (a.0.min(v.min_element()), a.1.max(v.max_element())));
    let all = crate::scenes::owned_texels(&env);
    let finite = env.packed().texels().iter().all(|v| v.is_finite());
    // Maximum principle: harmonic filling and a convex blur stay within the known values.
    let outside = all
        .iter()
        .filter(|t| {
            let v = env.value(t.0);
            v.min_element() < lo - 1e-3 * (hi - lo) || v.max_element() > hi + 1e-3 * (hi - lo)
        })
        .count();
    let rough = roughness_far_from_data(&env, 10f32.to_radians());
    eprintln!(
        "small patch: {} px, map {}²×2, {:.2} % of directions covered ({:.2} % of texels), map vs E over covered: \
         mean {:.2e}, p95 {:.2e}; {} texels outside the known range; largest neighbour step ≥ 10° from the data {:.2e}",
        s.pixels_of(ID),
        env.size(),
        100.0 * m.covered,
        100.0 * env.stats.coverage,
        m.error.mean,
        m.error.p95,
        outside,
        rough
    );
    assert!(finite, "non-finite texels");
    assert!(env.stats.coverage < 0.1 && m.covered < 0.1, "the map is not > 90 % hole: {}", env.stats.coverage);
    assert!(m.covered > 0.01, "covered {}", m.covered);
    assert_eq!(outside, 0, "filled values outside [{lo}, {hi}]");
    // Measured 7.9e-2 of the range per texel step, 10° or more from the data (the fill
    // decays smoothly from the window's 40 to the sky's ~1 over the empty sphere).
    assert!(rough < 0.15, "rough hole filling: {rough:e}");
    // Measured 3.8e-3 at the default map size (64), where ~24 image pixels fall on each
    // texel: the seam blur's threshold follows the object's median position gradient, so
    // this smooth patch is not mistaken for a seam (with a fixed 8 px/texel threshold the
    // whole patch was blurred across the window's edge: 0.12).
    assert!(m.error.mean < 1e-2, "map mean {:e}", m.error.mean);
}

/// Error of recompositing an edit against its analytic image, next to leaving it out
/// (mean and 95th percentile over every edited pixel), and the fallback counts.
fn no_worse_than_unedited(name: &str, s: &Scene, modified: &Image) -> (ReshadeError, RecompositeReport) {
    // Maps for objects of any size: these cases test the map's confidence falloff.
    let mut opts = ReconstructOptions::default();
    opts.reflection.as_mut().unwrap().min_pixels = Some(0);
    let (envs, _) = reconstruct(&s.frame(true), Some(&modified.view()), &opts, &mut |_, _| {}).unwrap();
    let env = envs.get(ID).expect("the edited id is reconstructed");
    let (out, report) = recomposited(s, true, modified, &envs);
    assert!(out.data.iter().all(|v| v.is_finite()), "{name}: non-finite output");
    let r = reshade_error(s, modified, &out, ID, env.reflection.as_ref());
    let f = report.per_id.iter().find(|p| p.id == ID).copied().unwrap_or_default();
    eprintln!(
        "{name}: {} px, {}; {} edited px: recomposited vs analytic mean {:.3e}, p95 {:.3e}; unedited mean {:.3e}, \
         p95 {:.3e}; fallbacks: reflection {} of {}, diffuse {}",
        s.pixels_of(ID),
        env.reflection_status(),
        r.all.count,
        r.all.mean,
        r.all.p95,
        r.all_unedited.mean,
        r.all_unedited.p95,
        f.reflection_fallback,
        f.reflection_reshaded,
        f.diffuse_fallback,
    );
    assert!(r.all.count > 0, "{name}: nothing edited");
    assert!(f.reflection_reshaded > 0, "{name}: no reflection map used");
    assert!(f.reflection_fallback > 0, "{name}: the confidence falloff never acted");
    assert!(r.all.mean <= r.all_unedited.mean, "{name}: mean {:e} > unedited {:e}", r.all.mean, r.all_unedited.mean);
    assert!(r.all.p95 <= r.all_unedited.p95, "{name}: p95 {:e} > unedited {:e}", r.all.p95, r.all_unedited.p95);
    (r, report)
}

#[test]
fn a_tiny_object_is_never_made_worse() {
    // A sphere of radius 7 px (≈ 150 px): its polygons are 10–40° wide.
    let s = render(48, Lens::Orthographic { pixel: 1.0 / 7.0 }, sphere(DVec3::new(0.3, -0.2, -3.0), 1.0), 0.1);
    assert!(s.pixels_of(ID) < 200, "{} px", s.pixels_of(ID));
    let modified = s.embossed(0.7);
    // Measured: mean 4.4e-2 against 4.7e-2 unedited, p95 0.4902 against 0.4903; 106 of the
    // 155 pixels fall back (partly) to R0.
    no_worse_than_unedited("tiny sphere", &s, &modified);
}

#[test]
fn a_near_flat_object_is_never_made_worse() {
    // A sphere of radius 8 seen through a 4° cap of normals: a slightly curved plane
    // (its reflections span 8°), tilted; bumps of up to ~6° push r~ out of what it saw.
    let axis = DVec3::new(0.25, 0.15, 1.0).normalize();
    let shape = sphere_cap(DVec3::new(0.0, 0.0, -4.0) - 8.0 * axis, 8.0, axis, 4f64.to_radians());
    let s = render(160, Lens::Orthographic { pixel: 1.3 / 160.0 }, shape, 0.1);
    let modified = s.bumped(6f64.to_radians(), 40.0);
    // Measured: mean 0.22 against 0.28 unedited, p95 0.59 against 0.78; 10928 of 14227
    // pixels fall back (partly) to R0.
    no_worse_than_unedited("near-flat cap", &s, &modified);
}

#[test]
fn unedited_normals_give_the_beauty_bit_for_bit() {
    let s = orthographic_sphere();
    let (envs, _) = reconstruct(&s.frame(true), None, &all_ids(), &mut |_, _| {}).unwrap();
    assert!(envs.get(ID).is_some_and(|o| o.reflection.is_some()), "no reflection map");
    let (out, report) = recomposited(&s, true, &s.normal.clone(), &envs);
    assert!(report.recomposited > 50_000);
    assert_eq!(report.reshaded, 0);
    let bits = |img: &Image| img.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&out), bits(&s.beauty));
}

#[test]
fn the_map_is_the_same_whatever_the_thread_count() {
    let s = torus_scene();
    let go = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| reconstruct_reflection(&s.frame(false), ID, &ReflectionOptions::default()).unwrap().unwrap())
    };
    let (a, b) = (go(1), go(3));
    let bits = |e: &ReflectionEnvironment| {
        e.packed().texels().iter().flat_map(|v| v.to_array()).map(f32::to_bits).collect::<Vec<u32>>()
    };
    assert!(a.stats.partial.known_texels > 1000);
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a.stats, b.stats);
    // E itself is what the map approximates: a spot check that it is not trivially flat.
    assert!(environment(DVec3::new(0.35, 0.45, 0.82)).x > 20.0);
}

#[test]
fn an_object_borrows_the_directions_another_object_of_the_frame_saw() {
    // A cap whose normals stay within 15° of one direction (it reflects a 30° cap of the
    // environment) beside a whole sphere, both mirrors of one environment, nothing occluded.
    let axis = DVec3::new(0.15, 0.2, 1.0);
    let objects: [(f32, Shape); 2] = [
        (ID, sphere_cap(DVec3::new(-0.6, 0.0, -3.0), 0.5, axis, 15f64.to_radians())),
        (2.0, sphere(DVec3::new(0.6, 0.0, -3.0), 0.5)),
    ];
    let s = Scene::render(320, 160, Lens::Orthographic { pixel: 2.4 / 320.0 }, &objects, DVec3::splat(0.1));
    let visible = Image::filled(s.width, s.height, 1, 1.0);
    let frame = || {
        let mut f = s.frame(true);
        f.reflection_occlusion = Some(visible.view());
        f
    };
    let opts = |lend| ReconstructOptions {
        reflection: Some(ReflectionOptions { lend_between_objects: lend, ..Default::default() }),
        ..all_ids()
    };
    let (shared, report) = reconstruct(&frame(), None, &opts(true), &mut |_, _| {}).unwrap();
    let (alone, alone_report) = reconstruct(&frame(), None, &opts(false), &mut |_, _| {}).unwrap();
    let lent = report.objects.iter().find(|o| o.id == ID).unwrap().borrowed;
    assert_eq!(lent.lenders, 1, "{lent:?}");
    assert!(alone_report.objects.iter().all(|o| o.borrowed.texels == 0));
    let (a, b) =
        (alone.get(ID).unwrap().reflection.clone().unwrap(), shared.get(ID).unwrap().reflection.clone().unwrap());
    assert_eq!(a.geometry(), b.geometry());
    // The same maps with one thread.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let (one_thread, _) = pool.install(|| reconstruct(&frame(), None, &opts(true), &mut |_, _| {})).unwrap();
    for o in shared.objects() {
        let bits = |e: &Environments| {
            let r = e.get(o.id).unwrap().reflection.clone().unwrap();
            r.packed().texels().iter().flat_map(|t| t.to_array()).map(f32::to_bits).collect::<Vec<_>>()
        };
        assert!(bits(&one_thread) == bits(&shared), "id {}: the map depends on the thread count", o.id);
    }

    // Over the directions the cap did not see, 10° or more from its own, that it borrowed:
    // the map against E, borrowed and hole-filled.
    let g = *b.geometry();
    let range = environment_range();
    let (mut borrowed, mut filled, mut n) = (0.0, 0.0, 0usize);
    for k in 0..g.len() {
        let (face, i, j) = g.texel(k);
        if !g.is_owned(i, j) || a.texel_distance(k) < 10f32.to_radians() || b.texel_distance(k) != 0.0 {
            continue;
        }
        let e = environment(g.texel_direction(face, i, j).as_dvec3());
        borrowed += (b.value(k).as_dvec3() - e).abs().max_element() / range;
        filled += (a.value(k).as_dvec3() - e).abs().max_element() / range;
        n += 1;
    }
    let (borrowed, filled) = (borrowed / n.max(1) as f64, filled / n.max(1) as f64);
    eprintln!(
        "borrowed directions: {} texels lent, {n} of them 10° or more from the cap's own; map vs E there: borrowed \
         mean {borrowed:.2e}, hole-filled {filled:.2e}",
        lent.texels
    );
    assert!(n > 500, "only {n} borrowed texels far from the cap's own directions");
    assert!(lent.texels >= n);
    assert!(borrowed < 0.02, "borrowed texels: mean error {borrowed:e}");
    assert!(borrowed < 0.2 * filled, "borrowed {borrowed:e} against hole-filled {filled:e}");
    // The directions the cap saw keep its own values (but where the seam blur, which reads
    // the neighbours, reached borrowed ones).
    let own: Vec<usize> =
        crate::scenes::owned_texels(&a).iter().map(|t| t.0).filter(|&k| a.texel_distance(k) == 0.0).collect();
    let same = own.iter().filter(|&&k| a.value(k) == b.value(k)).count();
    assert!(same as f64 >= 0.99 * own.len() as f64, "{same} of the cap's {} own texels kept", own.len());

    // Reshading a strong emboss of the cap: the borrowed map against E(r~), where the
    // hole-filled one fell back to the rendered reflection. Measured: map error where
    // borrowed 3.5e-3 of E's range against 3.1e-2 hole-filled; the emboss 6.3e-3 against
    // 8.9e-3 (most of its r~ stay within the cap's own directions).
    let modified = s.embossed(0.7);
    let edited_cap = |envs: &Environments| {
        let (out, _) = recomposited(&s, true, &modified, envs);
        reshade_error(&s, &modified, &out, ID, None).all
    };
    let (with, without) = (edited_cap(&shared), edited_cap(&alone));
    eprintln!("embossed cap vs E(r~): mean {:.2e} borrowing, {:.2e} without", with.mean, without.mean);
    assert!(with.mean < 0.8 * without.mean, "borrowing {:e} against {:e}", with.mean, without.mean);
}
