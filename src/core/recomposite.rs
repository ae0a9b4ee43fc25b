//! Recompositing (thesis 5.2): reshade an edited normal buffer and recombine it with the
//! rendered passes, per pixel, in parallel.
//!
//! With D and R the reconstructed diffuse and reflection environments of the pixel's id,
//! ρ the diffuse colour and S the specular colour (1 when the renderer gave none), αD the
//! ambient and αR the reflection occlusion, α the coverage, r = reflect(v, n) and
//! r~ = reflect(v, ñ):
//!
//! ```text
//! D~ = D0 + cD·αD · (max(0, D0 + ρ·(D(ñ) − D(n))) − D0)      Eq. 5.3, rearranged
//! R~ = R0 + cR·ν·αR · (S·R(r~) − R0),  ν = min(1, ∠(r, r~)/ε)  Eq. 5.4, rearranged
//! out = I + α · ((kD·D~ − D0) + (kR·R~ − R0))                linear (delta) form
//! out = α · max(0, kD·D~ + kR·R~)^(1/γ) + (1 − α) · I         the thesis' Eq. 5.5
//! ```
//!
//! cD and cR ∈ [0, 1] are the confidences of the looked-up directions (graceful
//! degradation, see [`Confidence`]): 1 where the object's pixels saw that direction or one
//! close to it, falling to 0 — the original shading — far from every direction they saw, so
//! a tiny or near-flat object is never reshaded with an environment it cannot know. With
//! cD = cR = 1 the two lines are Eqs. 5.3 and 5.4 exactly.
//!
//! Eq. 5.3 is written `αD·max(0, D0 − D(n) + D(ñ)) + (1 − αD)·D0`; the form above is the
//! same function evaluated so that ñ = n gives D~ = D0 *exactly* in floating point, and
//! with kD = kR = 1 the delta form then returns I bit for bit. The delta form keeps every
//! component the passes do not carry (emission, transmission, a denoised beauty).
//!
//! Only pixels of reconstructed ids are touched; every other pixel (background, masked
//! pixels, ids not asked for) is copied from the beauty unchanged.

use super::camera::{reflect_view, ViewVectors};
use super::environments::{Environments, ObjectEnvironment};
use super::error::{Error, Result};
use super::frame::{Channels, FrameInputs, NormalDecoder, WeightRow};
use super::image::{ImageView, ImageViewMut};
use super::reconstruct::check_modified;
use glam::Vec3;
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};

/// How the reshaded terms are combined with the beauty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Composition {
    /// `out = I + α·(ΔD + ΔR)`: linear, scene-referred beauty (the default).
    Linear,
    /// `out = α·(kD·D~ + kR·R~)^(1/γ) + (1 − α)·I`: the thesis' form for a display-encoded
    /// beauty; γ > 0 (2.2 in the thesis).
    Gamma(f32),
}

/// How much a looked-up direction is trusted, from its angular distance `d` (radians) to
/// the nearest direction the object's pixels covered: 1 up to `full`, 0 from `none` on,
/// linear between.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Falloff {
    pub full: f32,
    pub none: f32,
}

impl Falloff {
    /// The confidence at distance `d`.
    #[inline(always)]
    pub fn at(&self, d: f32) -> f32 {
        if d <= self.full {
            1.0
        } else {
            ((self.none - d) / (self.none - self.full)).clamp(0.0, 1.0)
        }
    }

    fn validate(&self, name: &str) -> Result<()> {
        if !(self.full.is_finite() && self.none.is_finite() && 0.0 <= self.full && self.full < self.none) {
            return Err(Error::invalid_parameter(
                name,
                format!("need 0 ≤ full ({}) < none ({})", self.full, self.none),
            ));
        }
        Ok(())
    }
}

/// Confidence falloffs of the two environments (graceful degradation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Confidence {
    /// Over the distance from ñ to the nearest normal the diffuse fit saw. Default: full to
    /// 15°, none from 45° (SH extrapolate smoothly, but not far).
    pub diffuse: Falloff,
    /// Over the distance from r~ to the nearest reflected direction the pixels covered.
    /// Default: full to 3°, none from 15° (beyond, the map holds hole-filled values only).
    pub reflection: Falloff,
}

impl Default for Confidence {
    fn default() -> Self {
        Confidence {
            diffuse: Falloff { full: 15f32.to_radians(), none: 45f32.to_radians() },
            reflection: Falloff { full: 3f32.to_radians(), none: 15f32.to_radians() },
        }
    }
}

/// Up to this ε (radians) the angle ∠(r, r~) < ε is taken as |r × r~| (relative error below
/// ε²/6 ≈ 2e-3); larger ε use the exact angle.
const SMALL_EPSILON: f32 = 0.1;

/// Default misalignment angle ε of Eq. 5.4 (radians): 0.005π, as in the thesis.
pub const DEFAULT_EPSILON: f32 = 0.005 * std::f32::consts::PI;

/// Parameters of [`recomposite`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecompositeParams {
    /// Gain kD on the diffuse term (1 = as rendered).
    pub k_diffuse: f32,
    /// Gain kR on the reflection term (1 = as rendered).
    pub k_reflection: f32,
    pub composition: Composition,
    /// ε of Eq. 5.4 (radians): the angle between r and r~ at which the reconstructed
    /// reflection fully replaces the rendered one.
    pub epsilon: f32,
    pub confidence: Confidence,
    /// Pixels whose stored original normal is shorter than this are antialiased edges: the
    /// normal pass averages over the pixel, so their normal (and their change) mixes the
    /// object with its neighbours, whose shading the pixel's id cannot reproduce. They are
    /// left as rendered. 0 reshades every pixel. Default 0.9.
    pub min_normal_length: f32,
}

impl Default for RecompositeParams {
    fn default() -> Self {
        RecompositeParams {
            k_diffuse: 1.0,
            k_reflection: 1.0,
            composition: Composition::Linear,
            epsilon: DEFAULT_EPSILON,
            confidence: Confidence::default(),
            min_normal_length: 0.9,
        }
    }
}

impl RecompositeParams {
    pub fn validate(&self) -> Result<()> {
        for (name, k) in [("k_diffuse", self.k_diffuse), ("k_reflection", self.k_reflection)] {
            if !k.is_finite() || k < 0.0 {
                return Err(Error::invalid_parameter(name, format!("{k} must be finite and ≥ 0")));
            }
        }
        if !(self.epsilon.is_finite() && self.epsilon > 0.0) {
            return Err(Error::invalid_parameter("epsilon", format!("{} must be finite and > 0", self.epsilon)));
        }
        if !(self.min_normal_length.is_finite() && (0.0..=1.0).contains(&self.min_normal_length)) {
            return Err(Error::invalid_parameter(
                "min_normal_length",
                format!("{} must be in [0, 1]", self.min_normal_length),
            ));
        }
        self.confidence.diffuse.validate("diffuse confidence")?;
        self.confidence.reflection.validate("reflection confidence")?;
        if let Composition::Gamma(g) = self.composition {
            if !(g.is_finite() && g > 0.0) {
                return Err(Error::invalid_parameter("gamma", format!("{g} must be finite and > 0")));
            }
        }
        Ok(())
    }
}

/// What recompositing did for one id.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct IdFallback {
    pub id: f32,
    /// Reshaded pixels of the id.
    pub reshaded: usize,
    /// Of those, pixels whose diffuse (reflection) confidence was below 1: partly or fully
    /// kept as rendered.
    pub diffuse_fallback: usize,
    pub reflection_fallback: usize,
    /// Of the reshaded pixels, those whose reflection was reconstructed (the id has a map).
    pub reflection_reshaded: usize,
}

/// What recompositing did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RecompositeReport {
    /// Pixels of reconstructed ids (the ones recomposited).
    pub recomposited: usize,
    /// Of those, pixels whose modified normal differs from the original.
    pub reshaded: usize,
    /// Pixels whose modified normal differs but whose id has no environment: left as rendered.
    pub edited_without_environment: usize,
    /// Pixels of reconstructed ids with a zero or non-finite modified normal: treated as
    /// unedited.
    pub invalid_modified_normal: usize,
    /// Pixels of reconstructed ids whose original normal or diffuse shading is not finite:
    /// left as rendered.
    pub masked: usize,
    /// Edited pixels of reconstructed ids left as rendered because their original normal is
    /// an antialiased edge sample (see [`RecompositeParams::min_normal_length`]).
    pub edge_pixels_kept: usize,
    /// Per reconstructed id, in id order: how often it fell back to the original shading.
    pub per_id: Vec<IdFallback>,
}

/// Recomposites `frame` with the modified normals `modified` into `out` (same size as the
/// frame, ≥ 3 channels; channels past RGB are copied from the beauty, or set to 1 if the
/// beauty has none).
pub fn recomposite(
    frame: &FrameInputs,
    modified: &ImageView,
    envs: &Environments,
    params: &RecompositeParams,
    out: &mut ImageViewMut,
) -> Result<RecompositeReport> {
    frame.validate()?;
    params.validate()?;
    check_modified(frame, modified)?;
    if (out.width(), out.height()) != (frame.width(), frame.height()) {
        return Err(Error::SizeMismatch {
            buffer: "output".into(),
            expected: (frame.width(), frame.height()),
            found: (out.width(), out.height()),
        });
    }
    if out.channels() < 3 {
        return Err(Error::TooFewChannels { buffer: "output".into(), needed: 3, found: out.channels() });
    }
    let counters: [AtomicUsize; 6] = Default::default();
    let per_id: Vec<[AtomicUsize; 4]> = envs.objects().iter().map(|_| Default::default()).collect();
    let decoder = frame.normal_decoder();
    let views = frame.view_vectors();
    let oc = out.channels();
    out.par_rows_mut(|y, out_row| {
        let ctx = RowContext { frame, modified, envs, params, decoder: &decoder, views: &views };
        let (local, local_ids) = recomposite_row(&ctx, y, out_row, oc);
        for (c, v) in counters.iter().zip(local) {
            c.fetch_add(v, Relaxed);
        }
        for (k, counts) in local_ids {
            for (c, v) in per_id[k].iter().zip(counts) {
                c.fetch_add(v, Relaxed);
            }
        }
    });
    let [a, b, c, d, e, edge] = counters.map(|c| c.into_inner());
    let per_id = envs
        .objects()
        .iter()
        .zip(per_id)
        .map(|(o, c)| {
            let [reshaded, diffuse_fallback, reflection_fallback, reflection_reshaded] = c.map(|c| c.into_inner());
            IdFallback { id: o.id, reshaded, diffuse_fallback, reflection_fallback, reflection_reshaded }
        })
        .collect();
    Ok(RecompositeReport {
        recomposited: a,
        reshaded: b,
        edited_without_environment: c,
        invalid_modified_normal: d,
        masked: e,
        edge_pixels_kept: edge,
        per_id,
    })
}

/// What every row of one recomposite call shares.
struct RowContext<'a, 'f> {
    frame: &'a FrameInputs<'f>,
    modified: &'a ImageView<'f>,
    envs: &'a Environments,
    params: &'a RecompositeParams,
    decoder: &'a NormalDecoder,
    views: &'a ViewVectors,
}

/// Per-id counters of one row: (object index, [reshaded, diffuse fallback, reflection
/// fallback, reflection reshaded]).
type IdCounts = Vec<(usize, [usize; 4])>;

/// Recomposites row `y` into `out_row` (`oc` channels per pixel); returns the report's
/// counters in field order and the per-id counters.
#[inline]
fn recomposite_row(ctx: &RowContext, y: usize, out_row: &mut [f32], oc: usize) -> ([usize; 6], IdCounts) {
    let RowContext { frame, modified, envs, params, decoder, views } = *ctx;
    let mut local = [0usize; 6];
    let mut local_ids: IdCounts = Vec::new();
    let beauty = Channels::of(&frame.beauty, y);
    let bc = frame.beauty.channels();
    let normal = Channels::of(&frame.normal, y);
    let modified = Channels::of(modified, y);
    let ids = frame.id_row(y);
    let diffuse = frame.diffuse.row(y);
    let reflection = frame.reflection.as_ref().map(|r| r.row(y));
    let ao = WeightRow::of(&frame.ao, y);
    let refl_occ = WeightRow::of(&frame.reflection_occlusion, y);
    let alpha = WeightRow::of(&frame.alpha, y);
    let conf = params.confidence;
    let cos_epsilon = params.epsilon.min(std::f32::consts::PI).cos();
    let mut cached: Option<(u32, Option<usize>)> = None;
    for x in 0..frame.width() {
        let i = beauty.pixel(x);
        let o = &mut out_row[x * oc..x * oc + oc];
        o[..3].copy_from_slice(&i[..3]);
        for c in 3..oc {
            o[c] = if c < bc { i[c] } else { 1.0 };
        }
        let Some(id) = ids.at(x) else { continue };
        let env_index = match cached {
            Some((k, e)) if k == id.to_bits() => e,
            _ => {
                let e = envs.index_of(id);
                cached = Some((id.to_bits(), e));
                e
            }
        };
        let (n_raw, m_raw) = (normal.xyz(x), modified.xyz(x));
        let edited = n_raw != m_raw;
        let Some(env_index) = env_index else {
            if edited && decoder.decode(n_raw).is_ok() {
                local[2] += 1;
            }
            continue;
        };
        let env: &ObjectEnvironment = &envs.objects()[env_index];
        let Ok((n, n_len)) = decoder.decode(n_raw) else { continue };
        let d0 = diffuse.total(x);
        if !d0.is_finite() {
            local[4] += 1;
            continue;
        }
        local[0] += 1;
        let r0_at = || reflection.as_ref().map_or(Vec3::ZERO, |r| r.total(x));
        let mut d_tilde = d0;
        // (R0, R~) where the reflection is reshaded; `None` means R~ = R0, and the
        // reflection passes are then only read when a gain or the gamma form needs them.
        let mut r_pair: Option<(Vec3, Vec3)> = None;
        if edited && n_len < params.min_normal_length {
            local[5] += 1;
        } else if edited {
            match decoder.decode(m_raw) {
                Ok((m, _)) => {
                    local[1] += 1;
                    let mut counts = [1usize, 0, 0, 0];
                    let c_d = env.normal_distance.as_ref().map_or(1.0, |nd| conf.diffuse.at(nd.sample(m)));
                    if c_d < 1.0 {
                        counts[1] = 1;
                    }
                    if c_d > 0.0 {
                        let delta = env.diffuse.eval_difference(m, n) * diffuse.color(x);
                        d_tilde = d0 + (c_d * ao.at(x)) * ((d0 + delta).max(Vec3::ZERO) - d0);
                    }
                    if let (Some(renv), Some(rrow)) = (&env.reflection, &reflection) {
                        counts[3] = 1;
                        let v = views.at(x, y);
                        let (r, r_new) = (reflect_view(n, v), reflect_view(m, v));
                        // ν = min(1, ∠(r, r~)/ε): 1 from cos ε down; below ε the angle is
                        // |r × r~| to within θ²/6 relative (< 5e-5 for ε = 0.005π).
                        let nu = if r.dot(r_new) <= cos_epsilon {
                            1.0
                        } else if params.epsilon <= SMALL_EPSILON {
                            (r.cross(r_new).length() / params.epsilon).min(1.0)
                        } else {
                            (r.cross(r_new).length().atan2(r.dot(r_new)) / params.epsilon).min(1.0)
                        };
                        let (r_env, dist) = renv.sample_with_distance(r_new);
                        let c_r = conf.reflection.at(dist);
                        if c_r < 1.0 {
                            counts[2] = 1;
                        }
                        let blend = nu * c_r * refl_occ.at(x);
                        if blend > 0.0 {
                            let r0 = rrow.total(x);
                            r_pair = Some((r0, r0 + blend * (rrow.color(x) * r_env - r0)));
                        }
                    }
                    match local_ids.last_mut() {
                        Some((k, c)) if *k == env_index => {
                            for (a, b) in c.iter_mut().zip(counts) {
                                *a += b;
                            }
                        }
                        _ => local_ids.push((env_index, counts)),
                    }
                }
                Err(_) => local[3] += 1,
            }
        }
        let a = alpha.at(x);
        let iv = Vec3::new(i[0], i[1], i[2]);
        let result = match params.composition {
            Composition::Linear => {
                // With an unedited pixel and kR = 1, kR·R~ − R0 is exactly 0: the reflection
                // passes only matter where the pixel is reshaded or the gain changes.
                let r_delta = match r_pair {
                    Some((r0, r_tilde)) => params.k_reflection * r_tilde - r0,
                    None if params.k_reflection != 1.0 => (params.k_reflection - 1.0) * r0_at(),
                    None => Vec3::ZERO,
                };
                let delta = a * ((params.k_diffuse * d_tilde - d0) + r_delta);
                // `I + 0` would turn a −0 sample into +0: keep I itself where nothing changes.
                Vec3::select(delta.cmpeq(Vec3::ZERO), iv, iv + delta)
            }
            Composition::Gamma(g) => {
                let r_tilde = r_pair.map_or_else(r0_at, |p| p.1);
                let lin = (params.k_diffuse * d_tilde + params.k_reflection * r_tilde).max(Vec3::ZERO);
                a * lin.powf(1.0 / g) + (1.0 - a) * iv
            }
        };
        if result.is_finite() {
            o[..3].copy_from_slice(&result.to_array());
        } else {
            // Only reachable with a non-finite beauty or reflection pass: keep the pixel.
            local[0] -= 1;
            local[4] += 1;
        }
    }
    (local, local_ids)
}
