use super::*;
use crate::core::camera::{Camera, Projection};
use crate::core::diffuse::sun::DirectionalLight;
use crate::core::environments::FitStats;
use crate::core::frame::{NormalSpace, ShadingInput};
use crate::core::image::Image;
use crate::core::reflection::environment::{ReflectionEnvironment, ReflectionStats};
use crate::core::reflection::holefill::HoleFillReport;
use glam::{DMat4, DVec3};

use crate::core::test_rng::Rng;

/// A direction drawn uniformly in the cube, normalized.
fn unit_vector(rng: &mut Rng) -> Vec3 {
    Vec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)).normalize_or(Vec3::Z)
}

/// The per-pixel formulas of the module documentation, one pixel at a time through the
/// public lookups ([`NormalDecoder::decode`], [`ViewVectors::at`],
/// [`ReflectionEnvironment::sample_with_distance`], [`SphereMap::sample`]): what the
/// chunked row kernel must reproduce bit for bit.
fn reference(
    frame: &FrameInputs,
    modified: &ImageView,
    envs: &Environments,
    params: &RecompositeParams,
    out: &mut Image,
) -> RowCounts {
    let mut local = RowCounts::default();
    let decoder = frame.normal_decoder();
    let views = frame.view_vectors();
    let options =
        TransportOptions { max_distance: params.transport_distance, min_normal_length: params.min_normal_length };
    let transported = transport(frame, modified, envs, &options, &decoder, &views);
    let (oc, bc) = (out.channels, frame.beauty.channels());
    for y in 0..frame.height() {
        let beauty = Channels::of(&frame.beauty, y);
        let normal = Channels::of(&frame.normal, y);
        let modified = Channels::of(modified, y);
        let ids = frame.id_row(y);
        let diffuse = frame.diffuse.row(y);
        let reflection = frame.reflection.as_ref().map(|r| r.row(y));
        let (ao, refl_occ) = (WeightRow::of(&frame.ao, y), WeightRow::of(&frame.reflection_occlusion, y));
        let alpha = WeightRow::of_channel(&frame.alpha, y, frame.alpha_channel);
        for x in 0..frame.width() {
            let i = beauty.pixel(x);
            let o = out.pixel_mut(x, y);
            o[..3].copy_from_slice(&i[..3]);
            for c in 3..oc {
                o[c] = if c < bc { i[c] } else { 1.0 };
            }
            let Some(id) = ids.at(x) else { continue };
            let (n_raw, m_raw) = (normal.xyz(x), modified.xyz(x));
            let edited = n_raw != m_raw;
            let Some(env) = envs.get(id) else {
                if edited && decoder.decode(n_raw).is_ok() {
                    local.edited_without_environment += 1;
                }
                continue;
            };
            let Ok((n, n_len)) = decoder.decode(n_raw) else { continue };
            let d0 = diffuse.total(x);
            if !d0.is_finite() {
                local.masked += 1;
                continue;
            }
            local.recomposited += 1;
            let mut d_tilde = d0;
            let mut r_pair = None;
            if edited && n_len < params.min_normal_length {
                local.edge_pixels_kept += 1;
            } else if edited {
                match decoder.decode(m_raw) {
                    Ok((m, _)) => {
                        local.reshaded += 1;
                        d_tilde = reference_diffuse(env, params, n, m, d0, diffuse.color(x), ao.at(x));
                        if let (Some(renv), Some(rrow)) = (&env.reflection, &reflection) {
                            let rendered = Rendered {
                                r0: rrow.total(x),
                                colour: rrow.color(x),
                                occlusion: refl_occ.at(x),
                                view: views.at(x, y),
                            };
                            r_pair = reference_reflection(renv, params, n, m, &rendered);
                        }
                        let change = transported.as_ref().and_then(|t| t.at(x, y));
                        if let (Some(change), Some(rrow)) = (change, &reflection) {
                            let r0 = rrow.total(x);
                            r_pair = Some((r0, (r0 + rrow.color(x) * Vec3::from_array(change)).max(Vec3::ZERO)));
                        }
                        if let (true, Some(_), Some(rrow)) = (params.bump_shadowing, &env.reflection, &reflection) {
                            let v = views.at(x, y);
                            let (r, r_new) = (reflect_view(n, v), reflect_view(m, v));
                            let gain = super::formulas::horizon_gain(n.dot(r), n.dot(r_new));
                            if gain != 1.0 {
                                let r0 = rrow.total(x);
                                r_pair = Some((r0, gain * r_pair.map_or(r0, |p| p.1)));
                            }
                        }
                        if params.fresnel {
                            let v = views.at(x, y);
                            let (mu_n, mu_m) = (n.dot(v), m.dot(v));
                            if let (Some(curve), Some(rrow)) = (env.specular_curve, &reflection) {
                                let gain = curve.gain(mu_n, mu_m);
                                if gain != 1.0 {
                                    let r0 = rrow.total(x);
                                    r_pair = Some((r0, gain * r_pair.map_or(r0, |p| p.1)));
                                }
                            }
                            if let Some(curve) = env.diffuse_curve {
                                d_tilde *= curve.gain(mu_n, mu_m);
                            }
                        }
                    }
                    Err(_) => local.invalid_modified_normal += 1,
                }
            }
            let r0 = || reflection.as_ref().map_or(Vec3::ZERO, |r| r.total(x));
            let result = compose(params, Vec3::from_slice(&i[..3]), alpha.at(x), d0, d_tilde, r_pair, r0);
            if result.is_finite() {
                o[..3].copy_from_slice(&result.to_array());
            } else {
                local.recomposited -= 1;
                local.masked += 1;
            }
        }
    }
    local
}

/// D~ of [`reference`] at an edited pixel of rendered normal `n` and edited normal `m`.
fn reference_diffuse(
    env: &ObjectEnvironment,
    params: &RecompositeParams,
    n: Vec3,
    m: Vec3,
    d0: Vec3,
    rho: Vec3,
    ao: f32,
) -> Vec3 {
    let c_d = env.normal_distance.as_ref().map_or(1.0, |nd| params.confidence.diffuse.at(nd.sample(m)));
    if c_d <= 0.0 {
        return d0;
    }
    if let (Some(light), DiffuseOcclusion::FitVisibility) = (&env.sun, params.diffuse_occlusion) {
        let light = LightLanes::of(light, env.diffuse.order());
        let lobes = light.lobes(n.to_array(), m.to_array(), params.bump_shadowing);
        let (lit_m, lit_n) = (env.diffuse.eval(m), env.diffuse.eval(n));
        let keep = if params.bump_shadowing { 1.0 - super::formulas::bump_loss(m, n) } else { 1.0 };
        let delta = directional_change_rgb(&light, d0, rho, lit_m, lit_n, lobes, keep);
        return d0 + c_d * ((d0 + delta).max(Vec3::ZERO) - d0);
    }
    let (weight, scale) = match params.diffuse_occlusion {
        DiffuseOcclusion::AmbientOcclusion => (c_d * ao, rho),
        DiffuseOcclusion::FitVisibility => {
            let lit = env.diffuse.eval(n);
            let v = |c: usize| visible_colour(d0[c], rho[c], lit[c]);
            (c_d, Vec3::new(v(0), v(1), v(2)))
        }
    };
    let mut change = env.diffuse.eval_difference(m, n);
    if params.bump_shadowing {
        change -= super::formulas::bump_loss(m, n) * env.diffuse.eval(m);
    }
    let delta = change * scale;
    d0 + weight * ((d0 + delta).max(Vec3::ZERO) - d0)
}

/// What [`reference_reflection`] reads of the rendered pixel.
struct Rendered {
    r0: Vec3,
    colour: Vec3,
    occlusion: f32,
    view: Vec3,
}

/// (R0, R~) of [`reference`] from the map at an edited pixel, or `None` where the map's
/// weight is zero (R~ = R0).
fn reference_reflection(
    renv: &ReflectionEnvironment,
    params: &RecompositeParams,
    n: Vec3,
    m: Vec3,
    px: &Rendered,
) -> Option<(Vec3, Vec3)> {
    let cos_epsilon = params.epsilon.min(std::f32::consts::PI).cos();
    let (r, r_new) = (reflect_view(n, px.view), reflect_view(m, px.view));
    let nu = misalignment(r, r_new, params.epsilon, cos_epsilon);
    let (r_env, dist) = renv.sample_with_distance(r_new);
    let c_r = params.confidence.reflection.at(dist);
    let r0 = px.r0;
    let (blend, r_tilde) = match params.reflection_occlusion {
        ReflectionOcclusion::Blend => {
            let blend = nu * c_r * px.occlusion;
            (blend, r0 + blend * (px.colour * r_env - r0))
        }
        ReflectionOcclusion::Ignore => {
            let blend = nu * c_r;
            (blend, r0 + blend * (px.colour * r_env - r0))
        }
        ReflectionOcclusion::Residual | ReflectionOcclusion::ResidualFit | ReflectionOcclusion::ResidualVisible => {
            let blend = c_r;
            let rendered = renv.sample_with_distance(r).0;
            let looked_up = px.colour * rendered;
            let visible = match params.reflection_occlusion {
                ReflectionOcclusion::ResidualVisible => Vec3::splat(px.occlusion),
                ReflectionOcclusion::ResidualFit => Vec3::new(
                    reflection_fit_visibility(r0.x, looked_up.x),
                    reflection_fit_visibility(r0.y, looked_up.y),
                    reflection_fit_visibility(r0.z, looked_up.z),
                ),
                _ => Vec3::ONE,
            };
            let change = visible * (px.colour * (r_env - rendered));
            let dropped = (1.0 - params.residual_share) * (r0 - looked_up);
            (blend, (r0 + blend * (change - dropped)).max(Vec3::ZERO))
        }
    };
    (blend > 0.0).then_some((r0, r_tilde))
}

fn reflection_env(rng: &mut Rng, size: usize) -> ReflectionEnvironment {
    let g = MapGeometry::new(size).unwrap();
    let map = SphereMap::from_texels(g, (0..g.len()).map(|_| Vec3::new(rng.unit(), rng.unit(), rng.unit())).collect());
    let distance = SphereMap::from_texels(g, (0..g.len()).map(|_| rng.range(0.0, 0.4)).collect());
    let stats = ReflectionStats {
        partial: Default::default(),
        hole_fill: HoleFillReport { unknowns: 0, iterations: 0, change: 0.0, residual: 0.0, converged: true },
        blurred_texels: 0,
        coverage: 0.5,
    };
    ReflectionEnvironment::new(&map.unwrap(), &distance.unwrap(), stats).unwrap()
}

/// Ids 1–4 reconstructed (1: diffuse only; 2: with a normal-distance map; 3: with a
/// reflection map; 4: with both, of another size, and colour curves; the diffuse harmonics
/// of order 2, but 3 on id 2 and 4 on id 3; ids 3 and 4 with a directional light); ids 5
/// and 0 are not.
fn environments(rng: &mut Rng) -> Environments {
    let objects = (1..=4)
        .map(|id| {
            let order = match id {
                2 => 3,
                3 => 4,
                _ => 2,
            };
            let coeffs = (0..(order + 1) * (order + 1))
                .map(|_| [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)])
                .collect();
            let mut o = ObjectEnvironment::diffuse_only(
                id as f32,
                ShRgb::from_coeffs(order, coeffs).unwrap(),
                FitStats::default(),
            );
            // Ids 2 and 4: the diffuse colour varies with the angle to the view; ids 2 (no
            // map) and 4 (a map): the specular colour too.
            if id % 2 == 0 {
                o.diffuse_curve = Some(AngleCurve { f0: 0.8, f90: 0.1 * id as f32 });
                o.specular_curve = Some(AngleCurve { f0: 0.05, f90: 0.3 * id as f32 });
                let g = MapGeometry::new(16).unwrap();
                o.normal_distance =
                    Some(SphereMap::from_texels(g, (0..g.len()).map(|_| rng.range(0.0, 1.0)).collect()).unwrap());
            }
            if id >= 3 {
                // Ids 3 (order 4) and 4 (order 2): a directional light beside the SH.
                o.sun = Some(DirectionalLight {
                    direction: Vec3::new(0.3, 0.8 - 0.2 * id as f32, 0.5).normalize(),
                    colour: [0.7, 0.5, 0.9],
                });
                // Id 4's specular colour varies with the angle to the view.
                o.reflection = Some(reflection_env(rng, if id == 3 { 32 } else { 20 }));
            }
            o
        })
        .collect();
    Environments::new(objects)
}

/// A frame of random passes with every kind of pixel: unedited, edited, NaN, infinite,
/// zero and short normals, ids without environment, non-finite ids and shading.
struct Passes {
    beauty: Image,
    light: Image,
    color: Image,
    r_light: Image,
    r_color: Image,
    normal: Image,
    modified: Image,
    id: Image,
    ao: Image,
    refl_occ: Image,
    alpha: Image,
}

/// Random passes with every kind of defect in about one pixel in `defect_rate` (about
/// one in two when 2): ids in runs as objects make them, with stray pixels.
fn passes(rng: &mut Rng, w: usize, h: usize, defect_rate: f32) -> Passes {
    let img = |c: usize, lo: f32, hi: f32, rng: &mut Rng| {
        let mut i = Image::filled(w, h, c, 0.0);
        i.data.iter_mut().for_each(|v| *v = rng.range(lo, hi));
        i
    };
    let mut p = Passes {
        beauty: img(4, 0.0, 2.0, rng),
        light: img(3, 0.0, 2.0, rng),
        color: img(3, 0.1, 0.9, rng),
        r_light: img(3, 0.0, 2.0, rng),
        r_color: img(3, 0.0, 0.5, rng),
        normal: Image::filled(w, h, 3, 0.0),
        modified: Image::filled(w, h, 3, 0.0),
        id: Image::filled(w, h, 1, 0.0),
        ao: img(1, -0.2, 1.2, rng),
        refl_occ: img(1, -0.2, 1.2, rng),
        alpha: img(1, 0.0, 1.0, rng),
    };
    for y in 0..h {
        for x in 0..w {
            let defect = rng.unit() * defect_rate < 1.0;
            let id = match (defect, defect_rate > 2.0) {
                (true, _) if rng.unit() < 0.1 => (rng.unit() * 7.0).floor(),
                // Whole rows of one object: every chunk may be reshaded as a whole.
                (_, true) => ((y / 3) % 6) as f32,
                _ => ((x / 23 + y / 5) % 6) as f32,
            };
            p.id.pixel_mut(x, y)[0] = match (defect, (rng.unit() * 100.0) as u32) {
                (true, 0) => f32::NAN,
                (true, 1) => f32::INFINITY,
                (_, 2) => -0.0,
                _ => id,
            };
            let n = unit_vector(rng) * if defect && rng.unit() < 0.2 { rng.range(0.5, 1.0) } else { 1.0 };
            let edit = (n + 0.3 * unit_vector(rng)).normalize_or(Vec3::X) * rng.range(0.9, 1.0);
            let m = match (defect, (rng.unit() * 10.0) as u32) {
                (true, 0..=5) => n,
                (true, 6) => Vec3::ZERO,
                (true, 7) => Vec3::new(f32::NAN, 0.0, 1.0),
                (true, 8) => Vec3::new(0.0, f32::INFINITY, 0.0),
                (true, 9) => n * 3.0,
                _ => edit,
            };
            let n = match (defect, (rng.unit() * 25.0) as u32) {
                (true, 0) => Vec3::ZERO,
                (true, 1) => Vec3::new(0.0, f32::NAN, 0.0),
                (true, 2) => Vec3::splat(1e-5),
                _ => n,
            };
            p.normal.pixel_mut(x, y).copy_from_slice(&n.to_array());
            p.modified.pixel_mut(x, y).copy_from_slice(&m.to_array());
            let rare = |rng: &mut Rng| defect && rng.unit() < 0.02;
            if rare(rng) {
                p.light.pixel_mut(x, y)[1] = f32::NAN;
            }
            if rare(rng) {
                p.r_light.pixel_mut(x, y)[2] = f32::INFINITY;
            }
            if rare(rng) {
                p.beauty.pixel_mut(x, y)[0] = f32::NAN;
            }
            if rare(rng) {
                p.beauty.pixel_mut(x, y)[1] = -0.0;
            }
        }
    }
    p
}

/// The frame of `p`; its reflection pass split into light and colour
/// (`Some(true)`), total (`Some(false)`) or absent (`None`).
fn frame<'a>(p: &'a Passes, camera: Option<Camera>, split: Option<bool>) -> FrameInputs<'a> {
    let mut f = FrameInputs::new(
        p.beauty.view(),
        ShadingInput::Split { light: p.light.view(), color: p.color.view() },
        p.normal.view(),
    );
    f.reflection = split.map(|split| {
        if split {
            ShadingInput::Split { light: p.r_light.view(), color: p.r_color.view() }
        } else {
            ShadingInput::Total { shading: p.r_light.view(), color: None }
        }
    });
    f.id = Some(p.id.view());
    f.ao = Some(p.ao.view());
    f.reflection_occlusion = Some(p.refl_occ.view());
    f.alpha = Some(p.alpha.view());
    if let Some(c) = camera {
        f.camera = Some(c);
        f.normal_space = NormalSpace::World;
    }
    f
}

fn bits(i: &Image) -> Vec<u32> {
    i.data.iter().map(|v| v.to_bits()).collect()
}

#[test]
fn the_chunked_row_kernel_equals_the_per_pixel_formulas_bit_for_bit() {
    let mut rng = Rng(0x1234_5678_9abc);
    let envs = environments(&mut rng);
    // A width that is not a multiple of the chunk, so chunks end mid-object.
    let (w, h) = (CHUNK * 3 + 37, 19);
    let pose = DMat4::from_rotation_translation(
        glam::DQuat::from_axis_angle(DVec3::new(0.3, 1.0, -0.2).normalize(), 0.7),
        DVec3::new(0.5, -1.0, 4.0),
    );
    let cameras = [
        None,
        Some(Camera::new(Projection::Perspective { fov_x: 0.9 }, pose, w, h).unwrap()),
        Some(Camera::new(Projection::Orthographic { scale: 2.0 }, pose, w, h).unwrap()),
    ];
    let variants = [
        RecompositeParams::default(),
        RecompositeParams { k_diffuse: 0.7, k_reflection: 1.3, min_normal_length: 0.0, ..Default::default() },
        RecompositeParams { epsilon: 0.5, composition: Composition::Gamma(2.2), ..Default::default() },
        RecompositeParams { k_reflection: 0.0, epsilon: 1e-4, ..Default::default() },
        RecompositeParams { reflection_occlusion: ReflectionOcclusion::Ignore, ..Default::default() },
        RecompositeParams {
            reflection_occlusion: ReflectionOcclusion::Residual,
            k_reflection: 1.3,
            ..Default::default()
        },
        RecompositeParams { residual_share: 0.4, ..Default::default() },
        RecompositeParams {
            reflection_occlusion: ReflectionOcclusion::ResidualVisible,
            residual_share: 0.7,
            ..Default::default()
        },
        RecompositeParams {
            reflection_occlusion: ReflectionOcclusion::ResidualFit,
            residual_share: 0.6,
            k_reflection: 0.8,
            ..Default::default()
        },
        RecompositeParams {
            reflection_occlusion: ReflectionOcclusion::Residual,
            composition: Composition::Gamma(2.2),
            ..Default::default()
        },
        RecompositeParams { diffuse_occlusion: DiffuseOcclusion::FitVisibility, ..Default::default() },
    ];
    let mut reshaded = 0;
    // Defects everywhere, then rare enough that most chunks are reshaded whole.
    for p in [passes(&mut rng, w, h, 2.0), passes(&mut rng, w, h, 500.0)] {
        for camera in cameras {
            for split in [Some(true), Some(false), None] {
                let mut f = frame(&p, camera, split);
                if split == Some(false) {
                    // Absent occlusion and coverage read as 1.
                    (f.ao, f.alpha) = (None, None);
                }
                for params in &variants {
                    for oc in [3, 4, 5] {
                        let mut want = Image::filled(w, h, oc, 0.0);
                        let counts = reference(&f, &p.modified.view(), &envs, params, &mut want);
                        let mut got = Image::filled(w, h, oc, 0.0);
                        let report = recomposite(&f, &p.modified.view(), &envs, params, &mut got.view_mut()).unwrap();
                        assert!(
                            bits(&got) == bits(&want),
                            "{camera:?} reflection split {split:?} {params:?} {oc} channels"
                        );
                        // Never NaN where the beauty is finite.
                        for (o, b) in got.data.chunks_exact(oc).zip(p.beauty.data.chunks_exact(4)) {
                            assert!(o[..3].iter().all(|v| v.is_finite()) || !b[..3].iter().all(|v| v.is_finite()));
                        }
                        let r = &report;
                        assert_eq!(
                            [
                                r.recomposited,
                                r.reshaded,
                                r.edited_without_environment,
                                r.invalid_modified_normal,
                                r.masked,
                                r.edge_pixels_kept
                            ],
                            counts.fields()
                        );
                        let per_id: usize = r.per_id.iter().map(|c| c.reshaded).sum();
                        assert_eq!(per_id, r.reshaded);
                        reshaded += r.reshaded;
                    }
                }
            }
        }
    }
    assert!(reshaded > 0);
}

#[test]
fn output_bytes_do_not_depend_on_the_thread_count() {
    let mut rng = Rng(99);
    let envs = environments(&mut rng);
    let (w, h) = (CHUNK * 2 + 5, 33);
    let p = passes(&mut rng, w, h, 2.0);
    let f = frame(&p, None, Some(true));
    let params = RecompositeParams::default();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut out = Image::filled(w, h, 4, 0.0);
            let r = recomposite(&f, &p.modified.view(), &envs, &params, &mut out.view_mut()).unwrap();
            (bits(&out), r)
        })
    };
    let (a, b) = (run(1), run(3));
    assert!(a.0 == b.0);
    assert_eq!(a.1, b.1);
}

#[test]
fn the_coverage_read_in_place_from_the_beauty_gives_the_bytes_of_a_separate_buffer() {
    let mut rng = Rng(0xa1fa);
    let envs = environments(&mut rng);
    let (w, h) = (CHUNK * 2 + 21, 11);
    for defect_rate in [0.05, 3.0] {
        let mut p = passes(&mut rng, w, h, defect_rate);
        // The beauty's alpha holds the coverage, a value out of [0, 1] and a NaN among them.
        for (k, a) in p.alpha.data.iter_mut().enumerate() {
            *a = match k % 97 {
                0 => f32::NAN,
                1 => 1.5,
                _ => *a,
            };
            p.beauty.data[4 * k + 3] = *a;
        }
        let params = RecompositeParams::default();
        let run = |f: &FrameInputs| {
            let mut out = Image::filled(w, h, 4, 0.0);
            let r = recomposite(f, &p.modified.view(), &envs, &params, &mut out.view_mut()).unwrap();
            (bits(&out), r)
        };
        let separate = frame(&p, None, Some(true));
        let mut in_place = separate;
        (in_place.alpha, in_place.alpha_channel) = (Some(p.beauty.view()), 3);
        let (a, b) = (run(&separate), run(&in_place));
        assert!(a.0 == b.0, "defect rate {defect_rate}");
        assert_eq!(a.1, b.1);
        // A channel the buffer does not have is refused, naming it.
        in_place.alpha_channel = 4;
        let mut out = Image::filled(w, h, 4, 0.0);
        let err = recomposite(&in_place, &p.modified.view(), &envs, &params, &mut out.view_mut()).unwrap_err();
        assert!(err.to_string().contains("alpha"), "{err}");
    }
}

#[test]
fn unedited_pixels_with_unit_gains_are_the_beauty_bit_for_bit() {
    let mut rng = Rng(5);
    let envs = environments(&mut rng);
    let (w, h) = (CHUNK + 9, 7);
    let p = passes(&mut rng, w, h, 2.0);
    let f = frame(&p, None, Some(true));
    let mut out = Image::filled(w, h, 4, 0.0);
    recomposite(&f, &p.normal.view(), &envs, &RecompositeParams::default(), &mut out.view_mut()).unwrap();
    assert!(bits(&out) == bits(&p.beauty));
}

#[test]
fn reshaded_light_is_never_below_zero_or_the_beauty_where_that_is_negative() {
    let mut rng = Rng(11);
    let envs = environments(&mut rng);
    let (w, h) = (CHUNK * 2 + 5, 9);
    let mut p = passes(&mut rng, w, h, 4.0);
    // A denoised-looking beauty: below its passes' sum (so that removing R0 overshoots),
    // and negative on some channels (a denoiser's ringing, a grade).
    for (k, v) in p.beauty.data.iter_mut().enumerate() {
        if k % 4 != 3 {
            *v = if k % 7 == 0 { -0.25 * *v } else { 0.2 * *v };
        }
    }
    let f = frame(&p, None, Some(true));
    let mut floored = 0;
    for params in
        [RecompositeParams::default(), RecompositeParams { k_diffuse: 0.0, k_reflection: 0.0, ..Default::default() }]
    {
        let mut out = Image::filled(w, h, 4, 0.0);
        recomposite(&f, &p.modified.view(), &envs, &params, &mut out.view_mut()).unwrap();
        for (k, (&o, &i)) in out.data.iter().zip(&p.beauty.data).enumerate() {
            if k % 4 == 3 || !o.is_finite() || o.to_bits() == i.to_bits() {
                continue;
            }
            assert!(o >= i.min(0.0), "sample {k}: {o} from a beauty of {i}");
            floored += (o == 0.0 || o == i) as usize;
        }
    }
    // The floor is reached, so the test sees the case it is about.
    assert!(floored > 10, "{floored}");
}

/// The transport reshades the reflection of objects with a map or too small for one, and
/// leaves alone those whose reflection reconstruction left out (here: turned off).
#[test]
fn the_transport_runs_only_for_objects_whose_reflection_is_reshaded() {
    use crate::core::reflection::environment::NoReflection;
    use crate::core::transport::{transport, TransportOptions};
    let mut rng = Rng(23);
    let (w, h) = (CHUNK + 3, 11);
    let p = passes(&mut rng, w, h, 8.0);
    let f = frame(&p, None, Some(true));
    let diffuse_only: Vec<ObjectEnvironment> = environments(&mut rng)
        .objects()
        .iter()
        .map(|o| ObjectEnvironment { reflection: None, no_reflection: None, ..o.clone() })
        .collect();
    let options = TransportOptions { max_distance: 8.0, min_normal_length: 0.0 };
    let run =
        |envs: &Environments| transport(&f, &p.modified.view(), envs, &options, &f.normal_decoder(), &f.view_vectors());
    let off = Environments::new(diffuse_only.clone());
    assert!(run(&off).is_none(), "reflection reconstruction turned off: nothing to transport");
    let mut out = Image::filled(w, h, 4, 0.0);
    let mut out0 = Image::filled(w, h, 4, 0.0);
    let params = RecompositeParams::default();
    recomposite(&f, &p.modified.view(), &off, &params, &mut out.view_mut()).unwrap();
    let no_transport = RecompositeParams { transport_distance: 0.0, ..params };
    recomposite(&f, &p.modified.view(), &off, &no_transport, &mut out0.view_mut()).unwrap();
    assert!(bits(&out) == bits(&out0));
    let small: Vec<ObjectEnvironment> = diffuse_only
        .into_iter()
        .map(|o| ObjectEnvironment { no_reflection: Some(NoReflection::TooFewPixels { pixels: 100 }), ..o })
        .collect();
    assert!(run(&Environments::new(small)).is_some(), "objects too small for a map are transported");
}

/// The bump shadowing's factor is the share of a uniform environment's light on ñ that comes
/// from above the surface of normal n: `∫ max(0, ñ·l)·[n·l > 0] dl / ∫ max(0, ñ·l) dl`, by
/// quadrature over the sphere, against `1 − bump_loss(ñ, n)` for tilts from 0° to 180°.
#[test]
fn bump_shadowing_keeps_the_light_from_above_the_surface() {
    let n = Vec3::Z;
    let (rows, cols) = (400, 800);
    for tilt_deg in [0.0f32, 5.0, 20.0, 45.0, 70.0, 90.0, 120.0, 180.0] {
        let t = tilt_deg.to_radians();
        let m = Vec3::new(t.sin(), 0.0, t.cos());
        let (mut above, mut all) = (0.0f64, 0.0f64);
        for i in 0..rows {
            let theta = (i as f64 + 0.5) / rows as f64 * std::f64::consts::PI;
            for j in 0..cols {
                let phi = (j as f64 + 0.5) / cols as f64 * std::f64::consts::TAU;
                let l = glam::DVec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
                let lit = m.as_dvec3().dot(l).max(0.0) * theta.sin();
                all += lit;
                if n.as_dvec3().dot(l) > 0.0 {
                    above += lit;
                }
            }
        }
        let kept = 1.0 - super::formulas::bump_loss(m, n);
        assert!((kept as f64 - above / all).abs() < 2e-3, "tilt {tilt_deg}°: {kept} against {}", above / all);
    }
    // Exactly 1 where the normal is not edited.
    let u = Vec3::new(0.36, -0.48, 0.8);
    assert_eq!(super::formulas::bump_loss(u, u), 0.0);
}

/// The horizon gain: 1 where the edited reflected direction is the rendered one or rises,
/// the lobe share above the tangent plane relative to the rendered one where it sinks, 0
/// once the lobe is wholly below, and 1 where the rendered lobe was itself mostly below.
#[test]
fn the_horizon_gain_follows_the_lobe_above_the_surface() {
    use super::formulas::{horizon_gain, HORIZON_WIDTH};
    for c in [-0.5f32, 0.0, 0.01, 0.3, 1.0] {
        assert_eq!(horizon_gain(c, c), 1.0, "unchanged at {c}");
    }
    assert_eq!(horizon_gain(0.3, 0.6), 1.0, "rising");
    assert_eq!(horizon_gain(0.3, 0.0), 0.5, "half the lobe below");
    assert_eq!(horizon_gain(0.3, -HORIZON_WIDTH), 0.0, "wholly below");
    assert_eq!(horizon_gain(-0.3, -0.6), 1.0, "the rendered lobe was below already");
    // f(0) = 1/2 and f(−0.01) = 0.3: the gain is their ratio.
    let g = horizon_gain(0.0, -0.01);
    assert!((g - 0.6).abs() < 1e-6, "{g}");
}
