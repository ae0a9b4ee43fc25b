//! Recompositing on analytic frames: the identity property (ñ = n gives the beauty bit for
//! bit), reshading against the analytic answer, gains, the gamma form, masking, and
//! determinism across thread counts.

use glam::Vec3;
use shapecomp::core::diffuse::DiffuseOptions;
use shapecomp::core::environments::Environments;
use shapecomp::core::frame::{FrameInputs, ShadingInput};
use shapecomp::core::image::{Image, ImageViewMut};
use shapecomp::core::recomposite::{recomposite, Composition, DiffuseOcclusion, RecompositeParams};
use shapecomp::core::reconstruct::{reconstruct, IdSelection, ReconstructOptions};
use shapecomp::core::sh::ShRgb;

const W: usize = 96;
const H: usize = 72;

/// A known, positive order-2 lighting environment (albedo-free irradiance).
fn lighting() -> ShRgb {
    let mut coeffs = vec![[0.0f32; 3]; 9];
    coeffs[0] = [2.0, 1.8, 1.6];
    coeffs[1] = [0.3, 0.2, 0.1];
    coeffs[2] = [0.5, 0.6, 0.4];
    coeffs[3] = [-0.2, 0.1, 0.3];
    coeffs[4] = [0.05, -0.04, 0.02];
    coeffs[6] = [0.1, 0.08, 0.12];
    coeffs[8] = [-0.06, 0.03, 0.0];
    ShRgb::from_coeffs(2, coeffs).unwrap()
}

/// Two spheres side by side (ids 1 and 2) on a background without normals, orthographic.
struct Scene {
    beauty: Image,
    light: Image,
    color: Image,
    reflection: Image,
    normal: Image,
    id: Image,
    ao: Image,
    alpha: Image,
}

fn sphere_normal(x: usize, y: usize) -> Option<(usize, Vec3)> {
    let half = W / 2;
    let (cx, obj) = if x < half { (half as f32 * 0.5, 1) } else { (half as f32 * 1.5, 2) };
    let r = H as f32 * 0.45;
    let u = (x as f32 + 0.5 - cx) / r;
    let v = (H as f32 * 0.5 - (y as f32 + 0.5)) / r;
    let d = 1.0 - u * u - v * v;
    (d > 0.0).then(|| (obj, Vec3::new(u, v, d.sqrt())))
}

fn scene() -> Scene {
    let env = lighting();
    scene_lit(&|n| env.eval(n))
}

/// The spheres lit by `light(n)` (albedo-free).
fn scene_lit(light: &dyn Fn(Vec3) -> Vec3) -> Scene {
    let mut s = Scene {
        beauty: Image::filled(W, H, 4, 0.0),
        light: Image::filled(W, H, 3, 0.0),
        color: Image::filled(W, H, 3, 0.0),
        reflection: Image::filled(W, H, 3, 0.0),
        normal: Image::filled(W, H, 3, 0.0),
        id: Image::filled(W, H, 1, 0.0),
        ao: Image::filled(W, H, 1, 1.0),
        alpha: Image::filled(W, H, 1, 0.0),
    };
    for y in 0..H {
        for x in 0..W {
            let b = s.beauty.pixel_mut(x, y);
            // Background: an environment colour the passes do not carry.
            b.copy_from_slice(&[0.2, 0.3, 0.5, 1.0]);
            let Some((obj, n)) = sphere_normal(x, y) else { continue };
            let albedo = if obj == 1 { Vec3::new(0.8, 0.5, 0.3) } else { Vec3::new(0.3, 0.6, 0.9) };
            let light = light(n);
            let refl = Vec3::splat(0.05 + 0.02 * ((x + 2 * y) % 5) as f32);
            let emission = Vec3::new(0.01, 0.0, 0.02);
            let beauty = light * albedo + refl + emission;
            // A negative zero in the beauty must survive the identity too.
            let g = if x >= W / 2 && (x + y) % 13 == 0 { -0.0 } else { beauty.y };
            s.beauty.pixel_mut(x, y).copy_from_slice(&[beauty.x, g, beauty.z, 1.0]);
            s.light.pixel_mut(x, y).copy_from_slice(&light.to_array());
            s.color.pixel_mut(x, y).copy_from_slice(&albedo.to_array());
            s.reflection.pixel_mut(x, y).copy_from_slice(&refl.to_array());
            s.normal.pixel_mut(x, y).copy_from_slice(&n.to_array());
            s.id.pixel_mut(x, y)[0] = obj as f32;
            s.ao.pixel_mut(x, y)[0] = 0.6 + 0.4 * ((x * 7 + y * 3) % 11) as f32 / 10.0;
            s.alpha.pixel_mut(x, y)[0] = 1.0;
        }
    }
    s
}

fn frame(s: &Scene) -> FrameInputs<'_> {
    let mut f = FrameInputs::new(
        s.beauty.view(),
        ShadingInput::Split { light: s.light.view(), color: s.color.view() },
        s.normal.view(),
    );
    f.reflection = Some(ShadingInput::Total { shading: s.reflection.view(), color: None });
    f.id = Some(s.id.view());
    f.ao = Some(s.ao.view());
    f.alpha = Some(s.alpha.view());
    f
}

/// Tilts the normals of sphere 1 inside a square: the edited region.
fn bumped(s: &Scene) -> Image {
    let mut m = s.normal.clone();
    for y in H / 4..H / 2 {
        for x in W / 8..W / 3 {
            if sphere_normal(x, y).is_some_and(|(o, _)| o == 1) {
                let n = Vec3::from_slice(m.pixel(x, y));
                let t = (n + Vec3::new(0.3 * (x as f32 * 0.7).sin(), 0.2, 0.0)).normalize();
                m.pixel_mut(x, y).copy_from_slice(&t.to_array());
            }
        }
    }
    m
}

fn all_ids() -> ReconstructOptions {
    ReconstructOptions { ids: IdSelection::All, ..Default::default() }
}

fn run(f: &FrameInputs, m: &Image, envs: &Environments, p: &RecompositeParams) -> Image {
    let mut out = Image::filled(W, H, 4, -1.0);
    recomposite(f, &m.view(), envs, p, &mut out.view_mut()).unwrap();
    out
}

fn bits(img: &Image) -> Vec<u32> {
    img.data.iter().map(|v| v.to_bits()).collect()
}

#[test]
fn identity_gives_the_beauty_bit_for_bit() {
    let s = scene();
    let f = frame(&s);
    let (envs, _) = reconstruct(&f, None, &all_ids(), &mut |_, _| {}).unwrap();
    assert_eq!(envs.ids(), vec![1.0, 2.0]);
    let out = run(&f, &s.normal, &envs, &RecompositeParams::default());
    assert_eq!(bits(&out), bits(&s.beauty));

    // Into a bottom-up (negative stride), padded output buffer.
    let stride = W * 4 + 3;
    let mut buf = vec![7.0f32; stride * H];
    let mut view = ImageViewMut::new("output", &mut buf, W, H, 4, -(stride as isize)).unwrap();
    recomposite(&f, &s.normal.view(), &envs, &RecompositeParams::default(), &mut view).unwrap();
    for y in 0..H {
        let mem_row = H - 1 - y;
        let row = &buf[mem_row * stride..mem_row * stride + W * 4];
        assert_eq!(row.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), bits(&s.beauty)[y * W * 4..(y + 1) * W * 4]);
        assert_eq!(buf[mem_row * stride + W * 4], 7.0, "padding must stay untouched");
    }
}

#[test]
fn reshading_matches_the_analytic_answer() {
    let s = scene();
    let f = frame(&s);
    let m = bumped(&s);
    // The diffuse term only (the reflection term has its own validation), fitted on the
    // passes as given: this beauty holds an emission the passes do not, and balancing the
    // passes to it (the default) moves the fit by up to 0.45 % here.
    let opts = ReconstructOptions { reflection: None, beauty_balance: false, ..Default::default() };
    let (envs, report) = reconstruct(&f, Some(&m.view()), &opts, &mut |_, _| {}).unwrap();
    // Only sphere 1 was edited, so only it is reconstructed.
    assert_eq!(envs.ids(), vec![1.0]);
    assert!(report.skipped_ids.contains(&2.0));
    // The default scales the change by the pixel's visibility of the fit, min(1, L0 / D(n)):
    // 1 here, where the fit reproduces the light; the thesis' form by the AO pass.
    // The reflection transport (on by default) would move this scene's reflection pass
    // where a neighbour shows the edited direction; it has its own validation, so it is off.
    let diffuse_only = RecompositeParams { transport_distance: 0.0, ..Default::default() };
    let ao_form = RecompositeParams { diffuse_occlusion: DiffuseOcclusion::AmbientOcclusion, ..diffuse_only };
    for (params, with_ao) in [(diffuse_only, false), (ao_form, true)] {
        let mut out = Image::filled(W, H, 4, 0.0);
        let rep = recomposite(&f, &m.view(), &envs, &params, &mut out.view_mut()).unwrap();
        assert!(rep.reshaded > 100, "{rep:?}");
        let env = lighting();
        let mut worst = 0.0f32;
        for y in 0..H {
            for x in 0..W {
                let (n, nt) = (Vec3::from_slice(s.normal.pixel(x, y)), Vec3::from_slice(m.pixel(x, y)));
                if n == nt {
                    assert_eq!(out.pixel(x, y), s.beauty.pixel(x, y), "unedited pixel ({x}, {y}) changed");
                    continue;
                }
                // No occlusion residual in this scene, so D~ = c·D(ñ)·albedo up to the AO
                // blend, c = 1 − |ñ − n|²/4 the bump shadowing (the light from above the
                // rendered surface).
                let albedo = Vec3::from_slice(s.color.pixel(x, y));
                let d0 = env.eval(n) * albedo;
                let a_d = if with_ao { s.ao.pixel(x, y)[0] } else { 1.0 };
                let c = 1.0 - 0.25 * (nt - n).length_squared();
                let d_tilde = d0 + a_d * (c * env.eval(nt) * albedo - d0);
                let expected = Vec3::from_slice(&s.beauty.pixel(x, y)[..3]) - d0 + d_tilde;
                let got = Vec3::from_slice(&out.pixel(x, y)[..3]);
                worst = worst.max(((got - expected) / expected).abs().max_element());
            }
        }
        assert!(worst < 1e-4, "AO form {with_ao}: worst relative error {worst}");
    }
}

/// The sun of [`a_sun_changes_the_light_where_it_reaches_the_surface`]: toward the light
/// (camera space) and its colour.
fn sun() -> (Vec3, Vec3) {
    (Vec3::new(-0.5, 0.45, 0.6).normalize(), Vec3::new(1.6, 1.4, 1.1))
}

#[test]
fn a_sun_changes_the_light_where_it_reaches_the_surface() {
    // The sky of `lighting()` plus a sun's clamped cosine: the fit separates the sun, and an
    // edit changes the light by the sun's lobe where the rendered surface faces it and by the
    // sky alone on its unlit side, as a re-render would (the SH alone spreads the sun's
    // change over both sides).
    let (dir, colour) = sun();
    let sky = lighting();
    let s = scene_lit(&|n| sky.eval(n) + colour * n.dot(dir).max(0.0));
    let f = frame(&s);
    let m = bumped(&s);
    let opts = ReconstructOptions { reflection: None, beauty_balance: false, ..Default::default() };
    let (envs, _) = reconstruct(&f, Some(&m.view()), &opts, &mut |_, _| {}).unwrap();
    let light = envs.objects()[0].sun.expect("the fit found no directional light");
    let angle = light.direction.angle_between(dir).to_degrees();
    assert!(angle < 0.5, "direction off by {angle}°");
    let err = (Vec3::from_array(light.colour) - colour).abs().max_element() / colour.max_element();
    assert!(err < 0.01, "colour {:?} against {colour}", light.colour);
    let without = ReconstructOptions {
        diffuse: DiffuseOptions { directional_light: false, ..Default::default() },
        ..opts.clone()
    };
    let (sh_only, _) = reconstruct(&f, Some(&m.view()), &without, &mut |_, _| {}).unwrap();
    assert!(sh_only.objects()[0].sun.is_none());
    let params = RecompositeParams { transport_distance: 0.0, ..Default::default() };
    let worst = |envs: &Environments| {
        let out = run(&f, &m, envs, &params);
        let mut worst = 0.0f32;
        let mut edited = 0;
        for y in 0..H {
            for x in 0..W {
                let (n, nt) = (Vec3::from_slice(s.normal.pixel(x, y)), Vec3::from_slice(m.pixel(x, y)));
                if n == nt {
                    continue;
                }
                edited += 1;
                let albedo = Vec3::from_slice(s.color.pixel(x, y));
                let c = 1.0 - 0.25 * (nt - n).length_squared();
                let lobe = |v: Vec3| v.dot(dir).max(0.0);
                let sun_after = if n.dot(dir) > 0.0 { lobe(nt) } else { 0.0 };
                let change = c * sky.eval(nt) - sky.eval(n) + colour * (sun_after - lobe(n));
                let expected = Vec3::from_slice(&s.beauty.pixel(x, y)[..3]) + change * albedo;
                let got = Vec3::from_slice(&out.pixel(x, y)[..3]);
                worst = worst.max(((got - expected) / expected).abs().max_element());
            }
        }
        assert!(edited > 100);
        worst
    };
    let (with_sun, sh_alone) = (worst(&envs), worst(&sh_only));
    assert!(with_sun < 1e-4, "worst relative error {with_sun} with the directional light");
    assert!(sh_alone > 100.0 * with_sun, "the SH alone ({sh_alone}) is not worse than with the light ({with_sun})");
}

#[test]
fn gains_and_gamma_form_follow_their_equations() {
    let s = scene();
    let f = frame(&s);
    let (envs, _) = reconstruct(&f, None, &all_ids(), &mut |_, _| {}).unwrap();
    let half = RecompositeParams { k_diffuse: 0.5, k_reflection: 2.0, ..Default::default() };
    let out = run(&f, &s.normal, &envs, &half);
    let gamma = RecompositeParams { composition: Composition::Gamma(2.2), ..Default::default() };
    let out_g = run(&f, &s.normal, &envs, &gamma);
    let (x, y) = (W / 4, H / 2);
    let d0 = Vec3::from_slice(s.light.pixel(x, y)) * Vec3::from_slice(s.color.pixel(x, y));
    let r0 = Vec3::from_slice(s.reflection.pixel(x, y));
    let i = Vec3::from_slice(&s.beauty.pixel(x, y)[..3]);
    let expected = i - 0.5 * d0 + r0;
    assert!((Vec3::from_slice(&out.pixel(x, y)[..3]) - expected).abs().max_element() < 1e-6);
    let expected_g = (d0 + r0).powf(1.0 / 2.2);
    assert!((Vec3::from_slice(&out_g.pixel(x, y)[..3]) - expected_g).abs().max_element() < 1e-6);
    // Background pixels are never touched.
    assert_eq!(out.pixel(0, 0), s.beauty.pixel(0, 0));
    assert_eq!(out_g.pixel(0, 0), s.beauty.pixel(0, 0));
    let bad = RecompositeParams { composition: Composition::Gamma(f32::NAN), ..Default::default() };
    let mut o = Image::filled(W, H, 4, 0.0);
    let e = recomposite(&f, &s.normal.view(), &envs, &bad, &mut o.view_mut()).unwrap_err();
    assert!(e.to_string().contains("gamma"), "{e}");
}

#[test]
fn bad_values_are_masked_and_counted_never_propagated() {
    let mut s = scene();
    let (x, y) = (W / 4, H / 2);
    s.normal.pixel_mut(x, y)[1] = f32::NAN;
    s.light.pixel_mut(x + 1, y)[0] = f32::INFINITY;
    let f = frame(&s);
    let mut m = bumped(&s);
    m.pixel_mut(x + 2, y).copy_from_slice(&[0.0, 0.0, 0.0]);
    m.pixel_mut(x + 3, y)[2] = f32::NAN;
    let (envs, report) = reconstruct(&f, None, &all_ids(), &mut |_, _| {}).unwrap();
    assert_eq!(report.masks.nonfinite_normal, 1);
    assert_eq!(report.masks.unusable_shading, 1);
    let mut out = Image::filled(W, H, 4, 0.0);
    let rep = recomposite(&f, &m.view(), &envs, &RecompositeParams::default(), &mut out.view_mut()).unwrap();
    assert_eq!(rep.invalid_modified_normal, 2);
    assert_eq!(rep.masked, 1);
    assert!(out.data.iter().all(|v| v.is_finite()));
    assert_eq!(out.pixel(x, y), s.beauty.pixel(x, y));
    assert_eq!(out.pixel(x + 1, y), s.beauty.pixel(x + 1, y));
}

#[test]
fn same_bytes_whatever_the_thread_count() {
    let s = scene();
    let f = frame(&s);
    let m = bumped(&s);
    let go = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            // Objects are reconstructed one per thread at a time: the progress calls still
            // come once per object, in order.
            let mut calls = Vec::new();
            let (envs, _) = reconstruct(&f, Some(&m.view()), &all_ids(), &mut |d, t| calls.push((d, t))).unwrap();
            assert_eq!(calls, [(1, 2), (2, 2)], "{threads} threads");
            (envs.clone(), run(&f, &m, &envs, &RecompositeParams::default()))
        })
    };
    let (e1, o1) = go(1);
    for threads in [2, 4] {
        let (e, o) = go(threads);
        assert_eq!(e1, e, "{threads} threads");
        assert!(bits(&o1) == bits(&o), "{threads} threads");
    }
}

/// Schlick's curve of a dielectric's specular colour over μ = n·v.
fn schlick(mu: f32) -> f32 {
    0.04 + 0.96 * (1.0 - mu.clamp(0.0, 1.0)).powi(5)
}

#[test]
fn colours_follow_their_fresnel_curves_to_the_analytic_answer() {
    // Uniform lighting and a uniform reflected environment: moving a normal changes nothing
    // but the colours, S(μ) (Schlick) and ρ(μ) = 0.8·(1 − S(μ)) (what a layered material's
    // specular layer lets through), as a renderer writes them at each pixel's own normal.
    let (diffuse_light, reflected) = (0.3f32, 2.0f32);
    let base = scene();
    let n_px = W * H;
    let mut light = Image::filled(W, H, 3, 0.0);
    let mut rho = Image::filled(W, H, 3, 0.0);
    let mut r_light = Image::filled(W, H, 3, 0.0);
    let mut spec = Image::filled(W, H, 3, 0.0);
    let mut beauty = Image::filled(W, H, 4, 0.0);
    let truth_at = |n: Vec3| 0.8 * (1.0 - schlick(n.z)) * diffuse_light + schlick(n.z) * reflected;
    for y in 0..H {
        for x in 0..W {
            let Some((_, n)) = sphere_normal(x, y) else { continue };
            light.pixel_mut(x, y).fill(diffuse_light);
            rho.pixel_mut(x, y).fill(0.8 * (1.0 - schlick(n.z)));
            r_light.pixel_mut(x, y).fill(reflected);
            spec.pixel_mut(x, y).fill(schlick(n.z));
            let b = truth_at(n);
            beauty.pixel_mut(x, y).copy_from_slice(&[b, b, b, 1.0]);
        }
    }
    let mut f = FrameInputs::new(
        beauty.view(),
        ShadingInput::Split { light: light.view(), color: rho.view() },
        base.normal.view(),
    );
    f.reflection = Some(ShadingInput::Split { light: r_light.view(), color: spec.view() });
    f.id = Some(base.id.view());
    f.alpha = Some(base.alpha.view());
    let modified = bumped(&base);
    let (envs, _) = reconstruct(&f, Some(&modified.view()), &all_ids(), &mut |_, _| {}).unwrap();
    let sphere = envs.get(1.0).unwrap();
    assert!(sphere.reflection.is_some(), "the sphere gets a reflection map");
    let (s_curve, d_curve) = (sphere.specular_curve.unwrap(), sphere.diffuse_curve.unwrap());
    assert!((s_curve.f0 - 0.04).abs() < 1e-3 && (s_curve.f90 - 1.0).abs() < 1e-2, "{s_curve:?}");
    assert!((d_curve.f0 - 0.768).abs() < 1e-3 && d_curve.f90.abs() < 1e-2, "{d_curve:?}");
    // The truth is the shading of the edited normal as if the surface had that normal, so
    // the bump shadowing (the light from below the rendered surface kept out) is off.
    let unshadowed = RecompositeParams { bump_shadowing: false, ..Default::default() };
    let with = run(&f, &modified, &envs, &unshadowed);
    let without = run(&f, &modified, &envs, &RecompositeParams { fresnel: false, ..unshadowed });
    let (mut err_with, mut err_without, mut count) = (0.0f32, 0.0f32, 0);
    for k in 0..n_px {
        let (x, y) = (k % W, k / W);
        let n = Vec3::from_slice(base.normal.pixel(x, y));
        let m = Vec3::from_slice(modified.pixel(x, y));
        // Edited pixels away from grazing, where the colours' ratio stays within the gain's
        // bounds.
        if n == m || n.z < 0.3 || m.z < 0.3 {
            continue;
        }
        let truth = truth_at(m);
        err_with = err_with.max((with.pixel(x, y)[0] - truth).abs());
        err_without = err_without.max((without.pixel(x, y)[0] - truth).abs());
        count += 1;
    }
    assert!(count > 100, "{count} edited pixels");
    // The fitted curves give the edited colours; the colours as rendered are off by the
    // change of reflectance.
    assert!(err_with < 1e-4, "max error with the curves {err_with}");
    assert!(err_without > 100.0 * err_with, "max error with the colours as rendered {err_without} vs {err_with}");
}
