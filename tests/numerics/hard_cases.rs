//! Hard cases of the whole pipeline (frame → `reconstruct` → `recomposite`) on synthetic
//! frames rendered in this file: a tiny object, a near-flat object, grazing views, an HDR sun
//! in the reflection, noisy passes, antialiased id edges and an object occluded by another.
//!
//! The renderer ray casts spheres (optionally cut to a cap or a band of normals) along −z
//! (orthographic camera, view vector z), with `SS × SS` samples per pixel averaged the way a
//! path tracer fills its passes: shading, colour, normal, AO, reflection occlusion and alpha
//! are averaged over the samples (so silhouette pixels hold short normals and mixed shading),
//! id and depth come from the centre sample (mixed ids on edge pixels: the id is one object's,
//! the shading several objects'). Lighting is known exactly:
//!
//! - diffuse: two directional lights band-limited to order 2 (the fit can represent them);
//!   the light pass is `AO · L(n)`, colour the object's albedo;
//! - reflection: a mirror-like lobe `S · E(r)`, E a sky gradient with one bright window
//!   (radiance 8, sharp edge) and optionally a sun (radiance 2e4, 3° radius); reflected rays
//!   that hit another sphere see a constant grey instead and count as reflection-occluded.
//!
//! An edit is a function of the sub-pixel position and the true normal; the modified normal
//! pass is its sample average, and the truth is the sample average of the shading with the
//! edited normals (same AO, same occluders). Errors are `max_c |out − truth|` over the edited
//! pixels of the edited object, relative to the 99th percentile of the beauty over covered
//! pixels, next to the same error of the beauty ("doing nothing").
//!
//! Figures: `cargo test --release --test numerics hard_cases -- --nocapture`.

use glam::{DVec3, Vec3};
use shapecomp::core::diffuse::{DiffuseFitForm, DiffuseOptions};
use shapecomp::core::environments::Environments;
use shapecomp::core::frame::{FrameInputs, ShadingInput};
use shapecomp::core::image::Image;
use shapecomp::core::recomposite::{
    recomposite, IdFallback, RecompositeParams, RecompositeReport, ReflectionOcclusion,
};
use shapecomp::core::reconstruct::{reconstruct, ObjectReport, ReconstructOptions, ReconstructReport};
use shapecomp::core::reflection::environment::NoReflection;
use shapecomp::core::sh;

// ------------------------------------------------------------------------------------------
// lighting
// ------------------------------------------------------------------------------------------

/// A small sun: unit direction, cosine of its angular radius, radiance.
#[derive(Clone, Copy)]
struct Sun {
    dir: DVec3,
    cos_radius: f64,
    radiance: f64,
}

/// The reflection environment E(d) (camera space): a sky/ground gradient, one window of
/// radiance 8 (15° radius) and optionally a sun.
fn environment(d: DVec3, sun: Option<Sun>) -> DVec3 {
    let d = d.normalize();
    let y = d.y.clamp(-1.0, 1.0);
    let mut c = if y >= 0.0 {
        DVec3::new(1.0, 0.95, 0.9).lerp(DVec3::new(0.3, 0.45, 1.0), y)
    } else {
        DVec3::new(0.5, 0.45, 0.35).lerp(DVec3::new(0.1, 0.08, 0.06), -y)
    };
    if d.dot(DVec3::new(0.45, 0.35, 0.82).normalize()) >= 15f64.to_radians().cos() {
        c = DVec3::new(8.0, 7.5, 6.5);
    }
    if let Some(s) = sun {
        if d.dot(s.dir) >= s.cos_radius {
            c = DVec3::splat(s.radiance);
        }
    }
    c
}

/// Radiance seen in a reflected ray that hits another object.
const OCCLUDER_RADIANCE: f64 = 0.4;

fn diffuse_lighting() -> Vec<[f64; 3]> {
    sh::directional_lights_diffuse(&[
        (DVec3::new(0.4, 0.8, 0.45), [1.5, 1.4, 1.2]),
        (DVec3::new(-0.7, -0.2, 0.5), [0.3, 0.35, 0.5]),
    ])
}

fn eval_sh(c: &[[f64; 3]], n: DVec3) -> DVec3 {
    let mut y = [0.0; 9];
    sh::eval_basis(2, n, &mut y);
    let ch = |k: usize| (0..9).map(|i| c[i][k] * y[i]).sum::<f64>();
    DVec3::new(ch(0), ch(1), ch(2))
}

/// r = reflect(v, n) with v = z (orthographic).
fn reflect(n: DVec3) -> DVec3 {
    2.0 * n.z * n - DVec3::Z
}

// ------------------------------------------------------------------------------------------
// scenes
// ------------------------------------------------------------------------------------------

/// A sphere, optionally keeping only the points whose normal satisfies `keep`.
struct Sphere {
    id: f32,
    centre: DVec3,
    radius: f64,
    keep: Option<fn(DVec3) -> bool>,
    albedo: f64,
    specular: f64,
    /// Whether the edit applies to it.
    edited: bool,
}

impl Sphere {
    fn new(id: f32, centre: DVec3, radius: f64) -> Sphere {
        Sphere { id, centre, radius, keep: None, albedo: 0.5, specular: 0.25, edited: true }
    }

    /// First hit `(t, normal)` of the ray `o + t d` (unit d), t > 1e-9.
    fn hit(&self, o: DVec3, d: DVec3) -> Option<(f64, DVec3)> {
        let oc = o - self.centre;
        let b = oc.dot(d);
        let disc = b * b - (oc.length_squared() - self.radius * self.radius);
        if disc < 0.0 {
            return None;
        }
        let t = -b - disc.sqrt();
        if t <= 1e-9 {
            return None;
        }
        let n = (o + d * t - self.centre) / self.radius;
        self.keep.is_none_or(|k| k(n)).then_some((t, n))
    }
}

/// Per-pixel noise on the light passes: `light · (1 + sigma·g)` per channel (g roughly
/// normal, clamped at −0.9), and a firefly (×`firefly_gain` on the reflection) on a share of
/// the pixels.
#[derive(Clone, Copy)]
struct Noise {
    sigma: f64,
    firefly_share: f64,
    firefly_gain: f64,
}

struct SceneSpec {
    width: usize,
    height: usize,
    /// World units per pixel.
    pixel: f64,
    /// Samples per pixel side (odd: the centre sample gives id and depth).
    ss: usize,
    spheres: Vec<Sphere>,
    sun: Option<Sun>,
    /// Ambient occlusion of a surface point of sphere `k`.
    ao: Option<fn(usize, DVec3) -> f64>,
    noise: Option<Noise>,
}

/// The rendered passes, the modified normals and the truth of the edit.
struct Rendered {
    width: usize,
    height: usize,
    beauty: Image,
    diffuse_light: Image,
    diffuse_color: Image,
    reflection_light: Image,
    reflection_color: Image,
    normal: Image,
    modified: Image,
    id: Image,
    ao: Image,
    reflection_occlusion: Image,
    alpha: Image,
    depth: Image,
    truth: Image,
    /// The beauty before noise was added (the beauty itself when there is no noise).
    clean_beauty: Image,
}

/// A normal edit: sub-pixel position (pixels), true unit normal → edited normal.
type Edit = dyn Fn(f64, f64, DVec3) -> DVec3 + Sync;

/// Embossing (n_z ← β·n_z).
fn emboss(beta: f64) -> impl Fn(f64, f64, DVec3) -> DVec3 + Sync {
    move |_, _, n| DVec3::new(n.x, n.y, beta * n.z)
}

/// A smooth bump field: n tilted by up to about `amp_deg` with the given period (pixels).
fn bump(amp_deg: f64, period: f64) -> impl Fn(f64, f64, DVec3) -> DVec3 + Sync {
    move |x, y, n| {
        let w = std::f64::consts::TAU / period;
        let t = DVec3::new((w * x).sin(), (w * y + 0.7).cos(), 0.0);
        n + (t - n * n.dot(t)) * amp_deg.to_radians().tan()
    }
}

/// A small deterministic generator (xorshift64*).
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Roughly standard normal (sum of four uniforms).
    fn normal(&mut self) -> f64 {
        ((0..4).map(|_| self.uniform()).sum::<f64>() - 2.0) * 3f64.sqrt()
    }
}

/// What one sample sees.
struct Sample {
    id: f32,
    depth: f64,
    normal: DVec3,
    modified: DVec3,
    ao: f64,
    diffuse_light: DVec3,
    albedo: f64,
    reflection_light: DVec3,
    specular: f64,
    visibility: f64,
    beauty: DVec3,
    truth: DVec3,
}

impl SceneSpec {
    fn nearest(&self, o: DVec3, d: DVec3, skip: Option<usize>) -> Option<(usize, f64, DVec3)> {
        let mut best: Option<(usize, f64, DVec3)> = None;
        for (k, s) in self.spheres.iter().enumerate() {
            if Some(k) == skip {
                continue;
            }
            if let Some((t, n)) = s.hit(o, d) {
                if best.is_none_or(|b| t < b.1) {
                    best = Some((k, t, n));
                }
            }
        }
        best
    }

    /// The reflected radiance along `r` from point `p` of sphere `k` and its visibility.
    fn reflected(&self, k: usize, p: DVec3, r: DVec3) -> (DVec3, f64) {
        match self.nearest(p, r.normalize(), Some(k)) {
            Some(_) => (DVec3::splat(OCCLUDER_RADIANCE), 0.0),
            None => (environment(r, self.sun), 1.0),
        }
    }

    fn sample(&self, lighting: &[[f64; 3]], sx: f64, sy: f64, edit: &Edit) -> Option<Sample> {
        let o =
            DVec3::new((sx - self.width as f64 * 0.5) * self.pixel, (self.height as f64 * 0.5 - sy) * self.pixel, 0.0);
        let (k, t, n) = self.nearest(o, -DVec3::Z, None)?;
        let s = &self.spheres[k];
        let p = o - DVec3::Z * t;
        let ao = self.ao.map_or(1.0, |f| f(k, p));
        let m = if s.edited { edit(sx, sy, n).normalize() } else { n };
        let (refl, vis) = self.reflected(k, p, reflect(n));
        let light = eval_sh(lighting, n) * ao;
        let beauty = light * s.albedo + refl * s.specular;
        let (refl_m, _) = self.reflected(k, p, reflect(m));
        let truth = eval_sh(lighting, m) * ao * s.albedo + refl_m * s.specular;
        Some(Sample {
            id: s.id,
            depth: t,
            normal: n,
            modified: m,
            ao,
            diffuse_light: light,
            albedo: s.albedo,
            reflection_light: refl,
            specular: s.specular,
            visibility: vis,
            beauty,
            truth,
        })
    }

    fn render(&self, edit: &Edit) -> Rendered {
        let (w, h) = (self.width, self.height);
        let lighting = diffuse_lighting();
        let img = |c: usize, v: f32| Image::filled(w, h, c, v);
        let mut r = Rendered {
            width: w,
            height: h,
            beauty: img(4, 0.0),
            diffuse_light: img(3, 0.0),
            diffuse_color: img(3, 0.0),
            reflection_light: img(3, 0.0),
            reflection_color: img(3, 0.0),
            normal: img(3, 0.0),
            modified: img(3, 0.0),
            // Background: id 0, as renderers write it.
            id: img(1, 0.0),
            ao: img(1, 1.0),
            reflection_occlusion: img(1, 1.0),
            alpha: img(1, 0.0),
            depth: img(1, 1e10),
            truth: img(3, 0.0),
            clean_beauty: img(4, 0.0),
        };
        let ss = self.ss;
        let inv = 1.0 / (ss * ss) as f64;
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let put = |img: &mut Image, x: usize, y: usize, v: DVec3| {
            img.pixel_mut(x, y)[..3].copy_from_slice(&v.as_vec3().to_array());
        };
        for y in 0..h {
            for x in 0..w {
                let mut acc = [DVec3::ZERO; 7]; // normal, modified, dlight, dcol, rlight, rcol, beauty
                let mut truth = DVec3::ZERO;
                let (mut ao, mut vis, mut cover) = (0.0, 0.0, 0.0);
                for j in 0..ss {
                    for i in 0..ss {
                        let (sx, sy) =
                            (x as f64 + (i as f64 + 0.5) / ss as f64, y as f64 + (j as f64 + 0.5) / ss as f64);
                        let Some(s) = self.sample(&lighting, sx, sy, edit) else {
                            // Background: no shading, unoccluded.
                            ao += 1.0;
                            vis += 1.0;
                            continue;
                        };
                        acc[0] += s.normal;
                        acc[1] += s.modified;
                        acc[2] += s.diffuse_light;
                        acc[3] += DVec3::splat(s.albedo);
                        acc[4] += s.reflection_light;
                        acc[5] += DVec3::splat(s.specular);
                        acc[6] += s.beauty;
                        truth += s.truth;
                        ao += s.ao;
                        vis += s.visibility;
                        cover += 1.0;
                        if i == ss / 2 && j == ss / 2 {
                            r.id.pixel_mut(x, y)[0] = s.id;
                            r.depth.pixel_mut(x, y)[0] = s.depth as f32;
                        }
                    }
                }
                let [n, m, mut dl, dc, mut rl, rc, mut b] = acc.map(|v| v * inv);
                put(&mut r.clean_beauty, x, y, b);
                if let Some(noise) = self.noise {
                    if cover > 0.0 {
                        let jitter = |v: DVec3, rng: &mut Rng| {
                            DVec3::new(
                                v.x * (1.0 + noise.sigma * rng.normal()).max(0.1),
                                v.y * (1.0 + noise.sigma * rng.normal()).max(0.1),
                                v.z * (1.0 + noise.sigma * rng.normal()).max(0.1),
                            )
                        };
                        dl = jitter(dl, &mut rng);
                        rl = jitter(rl, &mut rng);
                        if rng.uniform() < noise.firefly_share {
                            rl *= noise.firefly_gain;
                        }
                        // The beauty of a noisy render is the sum of its noisy passes.
                        b = dl * dc + rl * rc;
                    }
                }
                put(&mut r.normal, x, y, n);
                put(&mut r.modified, x, y, m);
                put(&mut r.diffuse_light, x, y, dl);
                put(&mut r.diffuse_color, x, y, dc);
                put(&mut r.reflection_light, x, y, rl);
                put(&mut r.reflection_color, x, y, rc);
                put(&mut r.beauty, x, y, b);
                put(&mut r.truth, x, y, truth * inv);
                r.beauty.pixel_mut(x, y)[3] = (cover * inv) as f32;
                r.alpha.pixel_mut(x, y)[0] = (cover * inv) as f32;
                r.ao.pixel_mut(x, y)[0] = (ao * inv) as f32;
                r.reflection_occlusion.pixel_mut(x, y)[0] = (vis * inv) as f32;
            }
        }
        r
    }
}

impl Rendered {
    fn frame(&self) -> FrameInputs<'_> {
        let mut f = FrameInputs::new(
            self.beauty.view(),
            ShadingInput::Split { light: self.diffuse_light.view(), color: self.diffuse_color.view() },
            self.normal.view(),
        );
        f.reflection =
            Some(ShadingInput::Split { light: self.reflection_light.view(), color: self.reflection_color.view() });
        f.id = Some(self.id.view());
        f.ao = Some(self.ao.view());
        f.reflection_occlusion = Some(self.reflection_occlusion.view());
        f.alpha = Some(self.alpha.view());
        f.depth = Some(self.depth.view());
        f
    }

    fn pixels_of(&self, id: f32) -> usize {
        self.id.data.iter().filter(|&&v| v == id).count()
    }

    fn edited(&self, x: usize, y: usize) -> bool {
        self.normal.pixel(x, y) != self.modified.pixel(x, y)
    }
}

// ------------------------------------------------------------------------------------------
// running and measuring
// ------------------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy, Default)]
struct Stats {
    mean: f64,
    p95: f64,
    count: usize,
}

impl Stats {
    fn of(mut e: Vec<f64>) -> Stats {
        if e.is_empty() {
            return Stats::default();
        }
        e.sort_by(f64::total_cmp);
        let p95 = e[((e.len() as f64 * 0.95) as usize).min(e.len() - 1)];
        Stats { mean: e.iter().sum::<f64>() / e.len() as f64, p95, count: e.len() }
    }
}

/// One case's results.
struct Outcome {
    envs: Environments,
    reconstruction: ReconstructReport,
    recomposition: RecompositeReport,
    /// Recomposited and beauty against the truth, over the edited pixels of `ID`.
    ours: Stats,
    nothing: Stats,
    /// The same against the truth carrying the render's noise (see [`Rendered::clean_beauty`]).
    ours_with_noise: Stats,
    nothing_with_noise: Stats,
    /// Recomposited and beauty against the truth over the edited pixels of other ids (edge
    /// pixels whose id is another object's but whose samples include the edited one).
    others_ours: Stats,
    others_nothing: Stats,
    /// Largest |out| over the frame, and largest |beauty|.
    out_max: f32,
    beauty_max: f32,
}

impl Outcome {
    fn object(&self, id: f32) -> &ObjectReport {
        self.reconstruction.objects.iter().find(|o| o.id == id).expect("the object was reconstructed")
    }
    fn fallback(&self, id: f32) -> IdFallback {
        self.recomposition.per_id.iter().find(|p| p.id == id).copied().unwrap_or_default()
    }
    fn ratio(&self) -> f64 {
        self.ours.mean / self.nothing.mean
    }
}

/// The id every case edits.
const ID: f32 = 1.0;

/// Reconstructs the edited ids with the default options, recomposites, and checks what must
/// hold in every case: a finite output, the beauty bit for bit on every unedited pixel (and
/// on every pixel of an id that was not reconstructed), and something edited to measure.
fn run(name: &str, r: &Rendered) -> Outcome {
    run_with(name, r, &RecompositeParams::default())
}

/// [`run`] with these recompositing parameters.
fn run_with(name: &str, r: &Rendered, params: &RecompositeParams) -> Outcome {
    run_fitted(name, r, &ReconstructOptions::default(), params)
}

/// [`run`] with these reconstruction options and recompositing parameters.
fn run_fitted(name: &str, r: &Rendered, opts: &ReconstructOptions, params: &RecompositeParams) -> Outcome {
    let frame = r.frame();
    let (envs, reconstruction) = reconstruct(&frame, Some(&r.modified.view()), opts, &mut |_, _| {}).unwrap();
    let mut out = Image::filled(r.width, r.height, 4, -1.0);
    let recomposition = recomposite(&frame, &r.modified.view(), &envs, params, &mut out.view_mut()).unwrap();
    let bad = out.data.iter().position(|v| !v.is_finite());
    assert!(bad.is_none(), "{name}: non-finite output at pixel {:?}", bad.map(|i| (i / 4 % r.width, i / 4 / r.width)));
    let reconstructed: Vec<f32> = envs.ids();
    let scale = {
        let mut v: Vec<f32> = (0..r.width * r.height)
            .filter(|&k| r.alpha.data[k] > 0.0)
            .map(|k| r.beauty.data[4 * k..4 * k + 3].iter().fold(0f32, |a, &b| a.max(b)))
            .collect();
        v.sort_by(f32::total_cmp);
        v[(v.len() * 99 / 100).min(v.len() - 1)] as f64
    };
    // Per edited pixel: (id, ours, nothing) against the truth, and against the truth with
    // the render's own noise (truth + beauty − clean beauty).
    let mut errors: Vec<(f32, [f64; 4])> = Vec::new();
    for y in 0..r.height {
        for x in 0..r.width {
            let (o, b) = (out.pixel(x, y), r.beauty.pixel(x, y));
            let id = r.id.pixel(x, y)[0];
            if !r.edited(x, y) || !reconstructed.contains(&id) {
                let same = o.iter().zip(b).all(|(p, q)| p.to_bits() == q.to_bits());
                assert!(same, "{name}: pixel ({x}, {y}) unedited or not reconstructed but {o:?} ≠ beauty {b:?}");
                if !r.edited(x, y) {
                    continue;
                }
            }
            let rgb = |img: &Image| Vec3::from_slice(&img.pixel(x, y)[..3]).as_dvec3();
            let t = rgb(&r.truth);
            let t_noisy = t + rgb(&r.beauty) - rgb(&r.clean_beauty);
            let err = |p: &[f32], t: DVec3| (Vec3::from_slice(&p[..3]).as_dvec3() - t).abs().max_element() / scale;
            errors.push((id, [err(o, t), err(b, t), err(o, t_noisy), err(b, t_noisy)]));
        }
    }
    let pick =
        |want: &dyn Fn(f32) -> bool, k: usize| Stats::of(errors.iter().filter(|e| want(e.0)).map(|e| e.1[k]).collect());
    let max_abs = |img: &Image| img.data.iter().fold(0f32, |a, v| a.max(v.abs()));
    let o = Outcome {
        out_max: max_abs(&out),
        beauty_max: max_abs(&r.beauty),
        envs,
        reconstruction,
        recomposition,
        ours: pick(&|id| id == ID, 0),
        nothing: pick(&|id| id == ID, 1),
        ours_with_noise: pick(&|id| id == ID, 2),
        nothing_with_noise: pick(&|id| id == ID, 3),
        others_ours: pick(&|id| id != ID, 0),
        others_nothing: pick(&|id| id != ID, 1),
    };
    assert!(o.ours.count > 0, "{name}: no edited pixel of id {ID}");
    let obj = o.object(ID);
    let f = o.fallback(ID);
    eprintln!(
        "{name}: {} px of id {ID} ({} fitted, coverage {:.4}, λ {:.2e}), {}; {} edited px: ours mean {:.3e} p95 \
         {:.3e}, nothing mean {:.3e} p95 {:.3e} (ratio {:.3}); fallbacks diffuse {} reflection {} of {} reshaded; \
         edges kept {}, edge pixels not fitted {}, skipped ids {:?}; max |out| {:.3e}, max |beauty| {:.3e}; \
         with the render's noise: ours {:.3e} / {:.3e}, nothing {:.3e} / {:.3e}; {} edited px of other ids: ours \
         {:.3e} / {:.3e}, nothing {:.3e} / {:.3e}",
        r.pixels_of(ID),
        obj.stats.pixels,
        obj.coverage,
        obj.regularization,
        o.envs.get(ID).map(|e| e.reflection_status()).unwrap_or_default(),
        o.ours.count,
        o.ours.mean,
        o.ours.p95,
        o.nothing.mean,
        o.nothing.p95,
        o.ratio(),
        f.diffuse_fallback,
        f.reflection_fallback,
        f.reshaded,
        o.recomposition.edge_pixels_kept,
        o.reconstruction.masks.edge_pixels_not_fitted,
        o.reconstruction.skipped_ids,
        o.out_max,
        o.beauty_max,
        o.ours_with_noise.mean,
        o.ours_with_noise.p95,
        o.nothing_with_noise.mean,
        o.nothing_with_noise.p95,
        o.others_ours.count,
        o.others_ours.mean,
        o.others_ours.p95,
        o.others_nothing.mean,
        o.others_nothing.p95,
    );
    o
}

/// Mean and p95 of ours at most `factor` × doing nothing's.
fn assert_error(name: &str, o: &Outcome, mean_factor: f64, p95_factor: f64) {
    assert!(
        o.ours.mean <= mean_factor * o.nothing.mean,
        "{name}: mean {:.3e} > {mean_factor} × nothing {:.3e}",
        o.ours.mean,
        o.nothing.mean
    );
    assert!(
        o.ours.p95 <= p95_factor * o.nothing.p95,
        "{name}: p95 {:.3e} > {p95_factor} × nothing {:.3e}",
        o.ours.p95,
        o.nothing.p95
    );
}

fn one_sphere(size: usize, pixel: f64, sphere: Sphere) -> SceneSpec {
    SceneSpec { width: size, height: size, pixel, ss: 3, spheres: vec![sphere], sun: None, ao: None, noise: None }
}

// ------------------------------------------------------------------------------------------
// the cases
// ------------------------------------------------------------------------------------------

#[test]
fn tiny_object() {
    // A sphere of radius 7 px: ~150 pixels, a third of them antialiased edges.
    let spec = one_sphere(40, 1.0 / 7.0, Sphere::new(ID, DVec3::new(0.3, -0.2, -3.0), 1.0));
    let r = spec.render(&emboss(0.7));
    assert!(r.pixels_of(ID) < 200, "{} px", r.pixels_of(ID));
    // By default an object this small gets no reflection map (MIN_REFLECTION_PIXELS): its
    // reflection stays as rendered and only the diffuse term is reshaded. Measured: mean
    // 0.93×, p95 0.89× doing nothing.
    let o = run("tiny object", &r);
    let obj = o.object(ID);
    assert!(obj.stats.pixels < obj.pixels, "edge pixels were fitted");
    assert!(obj.stats.max_violation.is_finite() && obj.stats.max_violation < 1e-3);
    assert!(matches!(obj.reflection, Err(NoReflection::TooFewPixels { pixels }) if pixels == obj.stats.pixels));
    assert_eq!(o.fallback(ID).reflection_reshaded, 0);
    assert_error("tiny object", &o, 1.0, 1.0);
    // With the threshold off, the smallest map (64) is built and some reflected directions
    // fall back. Measured: mean 0.51×, p95 0.91× doing nothing; 86 of 135 reshaded pixels
    // fall back (partly) to R0. Ill-constrained (polygons 10–40° wide): asserted no worse
    // at p95, better by a quarter on the mean. This analytic mirror is the best case for a
    // map; see MIN_REFLECTION_PIXELS for real renders of ~500- and ~700-pixel objects.
    let mut opts = ReconstructOptions::default();
    opts.reflection.as_mut().unwrap().min_pixels = Some(0);
    let o = run_fitted("tiny object, maps for any size", &r, &opts, &RecompositeParams::default());
    assert!(o.fallback(ID).reflection_fallback > 0);
    assert_error("tiny object, maps for any size", &o, 0.75, 1.0);
}

fn near_flat_scene(specular: f64) -> SceneSpec {
    // A 4° cap of normals on a sphere of radius 8: a gently curved, tilted plane.
    let axis = DVec3::new(0.25, 0.15, 1.0).normalize();
    let mut s = Sphere::new(ID, DVec3::new(0.0, 0.0, -4.0) - 8.0 * axis, 8.0);
    s.keep = Some(|n| n.dot(DVec3::new(0.25, 0.15, 1.0).normalize()) >= 4f64.to_radians().cos());
    s.specular = specular;
    one_sphere(128, 1.3 / 128.0, s)
}

#[test]
fn near_flat_object() {
    // Bumps of ~6° push ñ and r~ outside the 4° of normals (8° of reflections) it showed.
    let r = near_flat_scene(0.25).render(&bump(6.0, 40.0));
    let o = run("near-flat object", &r);
    let obj = o.object(ID);
    // The coverage gain strengthens the regularization of a one-cell object.
    assert!(obj.coverage < 0.01, "coverage {}", obj.coverage);
    assert!(obj.regularization > 100.0 * ReconstructOptions::default().diffuse.regularization);
    // Most reflected directions of the edit were never seen: the reflection falls back.
    let f = o.fallback(ID);
    assert!(f.reflection_fallback * 2 > f.reshaded, "{} of {}", f.reflection_fallback, f.reshaded);
    // Measured: mean 0.984×, p95 1.005× doing nothing. The top 5 % are pixels whose r~
    // reaches the window (radiance 8) that the cap never reflected: unknowable, so both
    // errors there are the window itself, and the diffuse change (right on average) moves
    // them by ±0.5 %. Mean no worse; p95 within 1 %.
    assert_error("near-flat object", &o, 1.0, 1.01);

    // Without a reflection term the diffuse extrapolation alone is measured.
    let r = near_flat_scene(0.0).render(&bump(6.0, 40.0));
    let o = run("near-flat object, diffuse only", &r);
    assert!(o.envs.get(ID).is_some_and(|e| e.reflection.is_none()));
    assert_error("near-flat object, diffuse only", &o, 1.0, 1.0);
}

#[test]
fn grazing_views() {
    // Only the band of a sphere whose normals are 65°–89° from the view: every pixel sees
    // the surface at a grazing angle and reflects rays toward the back of the sphere.
    let mut s = Sphere::new(ID, DVec3::new(0.0, 0.0, -3.0), 1.0);
    s.keep = Some(|n| n.z <= 65f64.to_radians().cos() && n.z >= 89f64.to_radians().cos());
    let spec = one_sphere(128, 2.4 / 128.0, s);
    let r = spec.render(&bump(5.0, 16.0));
    let o = run("grazing views", &r);
    let refl = o.object(ID).reflection.expect("a reflection map");
    assert!(refl.partial.known_texels > 0);
    // A third of the band's pixels are antialiased limb samples (not fitted, kept as
    // rendered when edited). Measured: mean 0.55×, p95 0.89× doing nothing; the map covers
    // 6.6 % of the directions. Asserted better by a quarter on the mean, no worse at p95.
    assert_error("grazing views", &o, 0.75, 1.0);
}

#[test]
fn hdr_sun_reflection() {
    // A sun of radiance 2e4 (×0.25 specular: 5e3 in R0) reflected by a glossy sphere.
    let mut spec = one_sphere(128, 2.4 / 128.0, Sphere::new(ID, DVec3::new(0.0, 0.0, -3.0), 1.0));
    let sun_dir = DVec3::new(-0.5, 0.6, 0.62).normalize();
    spec.sun = Some(Sun { dir: sun_dir, cos_radius: 3f64.to_radians().cos(), radiance: 2e4 });
    let r = spec.render(&bump(4.0, 16.0));
    let r0_max = r.reflection_light.data.iter().fold(0f32, |a, &v| a.max(v)) * 0.25;
    assert!((1e3..=1e4).contains(&r0_max), "R0 max {r0_max}");
    let o = run("HDR sun", &r);
    // No overshoot: harmonic filling and the blur are convex combinations of known values.
    let env = o.envs.get(ID).and_then(|e| e.reflection.as_ref()).expect("a reflection map");
    let map_max = env.values().fold(0f32, |a, v| a.max(v.max_element()));
    let map_min = env.values().fold(f32::INFINITY, |a, v| a.min(v.min_element()));
    assert!(map_max <= 2e4 * 1.001 && map_min >= 0.0, "map range [{map_min}, {map_max}]");
    assert!(o.out_max <= 1.001 * o.beauty_max.max(2e4 * 0.25), "max out {} vs beauty {}", o.out_max, o.beauty_max);
    // The default reads the edited reflection off the image where the sphere shows r~ within
    // 8 px (`transport`): the sharp disc moves whole. Measured: mean 0.14×, p95 0.077× doing
    // nothing.
    assert_error("HDR sun", &o, 0.2, 0.15);
    // Without it, the residual-fit form adds the map's change, R(r~) − R(r), scaled by
    // min(1, R0 / R(r)): the 64² map holds the 3° sun disc blurred, so the sharp disc of the
    // beauty stays where it was rendered, less the blurred one, and where the blurred disc
    // reaches pixels the sharp one did not light, their change is scaled down, the arriving
    // disc's too. Measured: mean 0.39×, p95 1.16× doing nothing.
    let without = RecompositeParams { transport_distance: 0.0, ..Default::default() };
    let o = run_with("HDR sun, no transport", &r, &without);
    assert_error("HDR sun, no transport", &o, 0.45, 1.25);
    // The unscaled residual form, without the transport: measured mean 0.30×, p95 1.00×.
    let residual = RecompositeParams {
        reflection_occlusion: ReflectionOcclusion::Residual,
        transport_distance: 0.0,
        ..Default::default()
    };
    let o = run_with("HDR sun, residual", &r, &residual);
    assert_error("HDR sun, residual", &o, 0.4, 1.05);
    // The thesis' and the αR-free lookup forms replace R0 by R(r~): the disc moves whole.
    // Measured without the transport: mean 0.066×, p95 0.27× doing nothing.
    let o = run_with("HDR sun, lookup", &r, &RecompositeParams { transport_distance: 0.0, ..lookup_form() });
    assert_error("HDR sun, lookup", &o, 0.2, 0.5);
}

/// Recompositing with R~ = R0 + ν·cR·(S·R(r~) − R0): the rendered reflection replaced by the
/// lookup (what the thesis' Eq. 5.4 does where αR = 1).
fn lookup_form() -> RecompositeParams {
    RecompositeParams { reflection_occlusion: ReflectionOcclusion::Ignore, ..RecompositeParams::default() }
}

fn noisy_sphere(noise: Noise) -> Rendered {
    let mut spec = one_sphere(128, 2.4 / 128.0, Sphere::new(ID, DVec3::new(0.0, 0.0, -3.0), 1.0));
    spec.noise = Some(noise);
    spec.render(&bump(6.0, 20.0))
}

#[test]
fn noisy_passes() {
    // Low-sample noise: ±30 % (one sigma) per channel and pixel on both light passes.
    let sigma = 0.3;
    let r = noisy_sphere(Noise { sigma, firefly_share: 0.0, firefly_gain: 1.0 });
    let o = run("noisy passes", &r);
    // The default least-squares fit averages the noise out: measured 0.9996–1.007× the true
    // lighting at three normals.
    let lighting = diffuse_lighting();
    let normals = [DVec3::Z, DVec3::new(0.5, 0.5, 0.7), DVec3::new(-0.6, -0.3, 0.74)].map(DVec3::normalize);
    let env = o.envs.get(ID).expect("reconstructed");
    for n in normals {
        let ratio = env.diffuse.eval(n.as_vec3()).as_dvec3() / eval_sh(&lighting, n);
        assert!(ratio.min_element() >= 0.97 && ratio.max_element() <= 1.03, "least squares: {ratio}");
    }
    // The thesis' envelope, D(n) ≥ D0 on every pixel, rides on the noise peaks (measured
    // 1.8–1.95× the true lighting), but never above the largest noise factor, 1 + 2√3·σ.
    let envelope = ReconstructOptions {
        diffuse: DiffuseOptions { form: DiffuseFitForm::UpperEnvelope, ..Default::default() },
        ..Default::default()
    };
    let e = run_fitted("noisy passes, envelope", &r, &envelope, &RecompositeParams::default());
    let env = e.envs.get(ID).expect("reconstructed");
    for n in normals {
        let ratio = env.diffuse.eval(n.as_vec3()).as_dvec3() / eval_sh(&lighting, n);
        assert!(ratio.min_element() >= 1.0 && ratio.max_element() <= 1.0 + 2.0 * 3f64.sqrt() * sigma, "{ratio}");
    }
    // The default, residual form keeps R0's noise (only the map's change is added), as a
    // beauty carrying the passes' noise has it. Against the noise-free truth, measured mean
    // 0.73×, p95 0.94× doing nothing; against the truth carrying the render's own noise,
    // 0.98× (2.04e-2 against 2.09e-2).
    assert_error("noisy passes", &o, 0.8, 0.97);
    // Where the beauty carries the passes' noise (not denoised), the transport moves that
    // noise with the reflection: against the truth carrying the render's own noise, measured
    // 1.59× doing nothing (3.33e-2 against 2.09e-2); without it, 0.98×.
    assert!(o.ours_with_noise.mean <= 1.7 * o.nothing_with_noise.mean, "{:?}", o.ours_with_noise);
    let no_transport = RecompositeParams { transport_distance: 0.0, ..Default::default() };
    let o = run_with("noisy passes, no transport", &r, &no_transport);
    assert!(o.ours_with_noise.mean <= 1.02 * o.nothing_with_noise.mean, "{:?}", o.ours_with_noise);
    // The lookup form replaces the noisy R0 by the map: against the noise-free truth,
    // measured mean 0.55×, p95 0.72× doing nothing (the envelope's gain, ~1.9×, overshoots
    // every diffuse change by about as much); against the noisy truth further off than the
    // beauty, 3.2e-2 against 2.1e-2.
    let o = run_with("noisy passes, lookup", &r, &lookup_form());
    assert_error("noisy passes, lookup", &o, 0.7, 0.85);
}

/// Fireflies: ×30 on 0.5 % of the reflection pixels.
const FIREFLIES: Noise = Noise { sigma: 0.0, firefly_share: 0.005, firefly_gain: 30.0 };

#[test]
fn fireflies_in_the_reflection_pass() {
    let r = noisy_sphere(FIREFLIES);
    let o = run("fireflies", &r);
    // Finite, unedited pixels exact (checked by `run`), fallbacks rare on a sphere.
    assert!(o.fallback(ID).reflection_fallback * 20 < o.fallback(ID).reshaded);
    // Outlier rejection before partial reconstruction (`reflection::despeckle`) keeps the
    // fireflies out of the map. Measured: mean 0.13×, p95 0.80× doing nothing. Without it
    // a firefly corner spread over its polygons to every edited pixel whose r~ landed
    // there: mean 1.11×, p95 3.5× doing nothing, 163 of 8920 edited pixels with an error
    // above 0.5 that the beauty does not have (pixel (76, 55): out (31.6, 29.6, 25.7),
    // truth (2.17, 2.04, 1.78)). The default, residual form keeps the fireflies of R0 where
    // the beauty has them: against the noise-free truth measured mean 0.58×, p95 0.97×
    // doing nothing; against the truth with the fireflies 0.30×.
    assert_error("fireflies", &o, 0.7, 1.0);
    assert!(o.ours_with_noise.mean <= 0.4 * o.nothing_with_noise.mean, "{:?}", o.ours_with_noise);
    // The lookup form replaces them by the despeckled map: mean 0.13×, p95 0.80×.
    let o = run_with("fireflies, lookup", &r, &lookup_form());
    assert_error("fireflies, lookup", &o, 0.25, 1.0);
}

#[test]
fn antialiased_id_edges() {
    // Two overlapping spheres (1 in front of 2) and the background: edge pixels mix
    // the two objects' shading under one id. Only sphere 1 is edited.
    let mut back = Sphere::new(2.0, DVec3::new(0.55, 0.1, -3.6), 0.8);
    back.edited = false;
    back.albedo = 0.2;
    back.specular = 0.6;
    let spec = SceneSpec {
        width: 128,
        height: 96,
        pixel: 2.6 / 128.0,
        ss: 3,
        spheres: vec![Sphere::new(ID, DVec3::new(-0.35, 0.0, -3.0), 0.75), back],
        sun: None,
        ao: None,
        noise: None,
    };
    let r = spec.render(&bump(6.0, 20.0));
    let mixed = (0..r.width * r.height)
        .filter(|&k| {
            r.id.data[k] == 2.0 && {
                let (x, y) = (k % r.width, k / r.width);
                r.edited(x, y)
            }
        })
        .count();
    assert!(mixed > 10, "only {mixed} edited pixels under id 2");
    let o = run("antialiased id edges", &r);
    assert!(o.reconstruction.masks.edge_pixels_not_fitted > 0);
    assert!(o.recomposition.edge_pixels_kept > 0);
    // Id 2 gets edited (mixed) edge pixels: it is reconstructed like any edited id, and the
    // background (id 0) holds only edge pixels: skipped, nothing to fit.
    assert!(o.reconstruction.skipped_ids.contains(&0.0), "{:?}", o.reconstruction.skipped_ids);
    // Measured: mean 0.085×, p95 0.085× doing nothing on sphere 1's edited pixels.
    assert_error("antialiased id edges", &o, 0.25, 0.25);
    // Known weakness: an edge pixel under id 2 whose samples are partly sphere 1 is
    // reshaded as a whole with id 2's environments (the mixture is not known per pixel):
    // measured mean 1.45× doing nothing on those 91 pixels, 6.4e-4 of the scale.
    assert!(o.others_ours.count > 10);
    assert!(o.others_ours.mean <= 2.0 * o.others_nothing.mean && o.others_ours.mean < 2e-3);
}

/// The occluder of [`occluded_object`]: centre and radius.
const FRONT: (DVec3, f64) = (DVec3::new(0.4, -0.3, -1.75), 0.35);

#[test]
fn occluded_object() {
    // A small sphere (id 2, not edited) just in front of a large one (id 1): it hides a
    // part of it, darkens its AO nearby and is seen in its reflections.
    let mut front = Sphere::new(2.0, FRONT.0, FRONT.1);
    front.edited = false;
    let spec = SceneSpec {
        width: 128,
        height: 128,
        pixel: 2.4 / 128.0,
        ss: 3,
        spheres: vec![Sphere::new(ID, DVec3::new(0.0, 0.0, -3.0), 1.0), front],
        sun: None,
        ao: Some(|k, p| {
            let gap = (p.distance(FRONT.0) - FRONT.1).max(0.0);
            if k == 0 {
                1.0 - 0.6 * (-gap * gap / 0.08).exp()
            } else {
                1.0
            }
        }),
        noise: None,
    };
    let r = spec.render(&bump(6.0, 20.0));
    let o = run("occluded object", &r);
    let obj = o.object(ID);
    let refl = obj.reflection.expect("a reflection map");
    // By default no polygon is dropped for its reflection occlusion (the map holds the front
    // sphere's reflection as if it were distant), and the diffuse fit is least squares (no
    // constraint).
    assert_eq!(refl.partial.occluded_pixels, 0);
    assert!(obj.stats.active_constraints.iter().all(|&a| a == 0));
    // With the thesis' envelope the AO-darkened pixels lie below it (negative residuals) and
    // it touches the unoccluded ones.
    let envelope = ReconstructOptions {
        diffuse: DiffuseOptions { form: DiffuseFitForm::UpperEnvelope, ..Default::default() },
        ..Default::default()
    };
    let e = run_fitted("occluded object, envelope", &r, &envelope, &RecompositeParams::default());
    let stats = &e.object(ID).stats;
    assert!(stats.active_constraints.iter().all(|&a| a > 0));
    assert!(stats.max_violation < 1e-3);
    // Measured: mean 0.20×, p95 0.79× doing nothing (the p95 pixels are the window's edge
    // and the bump's steepest tilts).
    assert_error("occluded object", &o, 0.4, 1.0);
    // Id 2's edited pixels all lie along its silhouette with the edited sphere (its normals
    // hold samples of the sphere): it is not reconstructed, and left as rendered (when it
    // was, measured mean 1.33× doing nothing there).
    assert!(o.reconstruction.skipped_ids.contains(&2.0), "{:?}", o.reconstruction.skipped_ids);
    assert_eq!(o.others_ours.mean, o.others_nothing.mean);
}
