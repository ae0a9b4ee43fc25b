//! Recompositing (thesis 5.2): reshade an edited normal buffer and recombine it with the
//! rendered passes, per pixel, in parallel.
//!
//! With D and R the reconstructed diffuse and reflection environments of the pixel's id,
//! ρ the diffuse colour and S the specular colour (1 when the renderer gave none), αD the
//! ambient and αR the reflection occlusion, α the coverage, r = reflect(v, n) and
//! r~ = reflect(v, ñ):
//!
//! ```text
//! D~ = D0 + cD·αD · (max(0, D0 + ρ·(c·D(ñ) − D(n))) − D0)    Eq. 5.3, rearranged
//! R~ = R0 + cR·ν·αR · (S·R(r~) − R0),  ν = min(1, ∠(r, r~)/ε)  Eq. 5.4, rearranged
//!    or R0 + cR·ν · (S·R(r~) − R0)                             αR ignored
//!    or max(0, R0 + cR·(S·(R(r~) − R(r)) − (1 − κ)·(R0 − S·R(r))))  residual form
//!       (its change S·(R(r~) − R(r)) weighted per channel by V = min(1, R0 / (S·R(r)))
//!       in the residual-fit form, the default, or by αR in the residual-visible form)
//! out = max(min(I, 0), I + α · ((kD·D~ − D0) + (kR·R~ − R0)))  linear (delta) form
//! out = α · max(0, kD·D~ + kR·R~)^(1/γ) + (1 − α) · I         the thesis' Eq. 5.5
//! ```
//!
//! c = 1 − |ñ − n|²/4 = (1 + n·ñ)/2 is the bump shadowing ([`RecompositeParams::bump_shadowing`],
//! the default; 1 in the thesis): ñ shades the rendered surface, whose tangent plane still
//! blocks the light from below it, and c is the share of a uniform environment's light on ñ
//! that comes from above that plane. On objects with a reflection map, R~ is then scaled by
//! the horizon gain `min(1, f(n·r~)/f(n·r))` (`formulas::horizon_gain`): the share of a
//! narrow lobe about r~ above that plane, relative to the rendered one.
//!
//! With [`RecompositeParams::fresnel`] (the default), D~ and R~ are then multiplied by
//! gD = Cρ(ñ·v) / Cρ(n·v) and gS = CS(ñ·v) / CS(n·v), the ratios of the object's curves of
//! its diffuse and specular colour over the angle to the view
//! ([`super::reflection::view_angle`]), where it has them: the reflectance change the
//! rendered colour passes cannot show.
//!
//! cD and cR ∈ [0, 1] are the confidences of the looked-up directions (graceful
//! degradation, see [`Confidence`]): 1 where the object's pixels saw that direction or one
//! close to it, falling to 0 — the original shading — far from every direction they saw, so
//! a tiny or near-flat object is never reshaded with an environment it cannot know. With
//! cD = cR = 1 the two lines are Eqs. 5.3 and 5.4 exactly. Which of the three forms of R~
//! runs is [`ReflectionOcclusion`]'s choice.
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
use super::frame::{
    rotate_lanes, usable_length_squared, Channels, FrameInputs, IdRow, NormalDecoder, ShadingRow, WeightRow,
};
use super::image::{ImageView, ImageViewMut};
use super::lane_math::{clamp, floor_in, small_int};
use super::reflection::map::{Footprint, MapGeometry, SphereMap, Texel};
use super::reflection::view_angle::AngleCurve;
use super::sh::ShRgb;
use super::transport::{transport, Transport, TransportOptions, DEFAULT_MAX_DISTANCE, MAX_DISTANCE_LIMIT};
use glam::{Mat3, Vec3, Vec4};
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};

mod formulas;
mod kernel;
mod lanes;
mod prefetch;
#[cfg(test)]
mod tests;

use formulas::*;
// The per-pixel formulas, also for relighting (`super::relight`) and the coverage blend
// (`super::coverage`).
pub(crate) use formulas::{
    bump_loss, compose, directional_change, directional_change_rgb, horizon_gain, light_floor,
    reflection_fit_visibility, visible_colour, LightLanes,
};
use kernel::*;
use lanes::*;
use prefetch::*;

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

/// How the reflection occlusion αR enters the reflection term R~.
///
/// The passes hold, where reflected rays hit the scene, the reflection of nearby geometry
/// beside that of the distant environment the map reconstructs. Under the model
/// `R0 = S·(αR·E(r) + (1 − αR)·N)` (E the environment, N what the blocked rays see) the
/// choices differ in what they keep of R0 at an edited pixel (docs/occlusion.md):
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ReflectionOcclusion {
    /// The thesis' Eq. 5.4: `R~ = R0 + ν·cR·αR·(S·R(r~) − R0)`. Where 0 < αR < 1 the
    /// rendered reflection stays beside the new one, at the old place: a ghost of weight
    /// αR·(1 − αR).
    Blend,
    /// αR is not read: `R~ = R0 + ν·cR·(S·R(r~) − R0)`. The map holds what every pixel
    /// reflected, nearby geometry included, as if it were distant.
    Ignore,
    /// Only the change of the looked-up environment moves, and αR is not read:
    /// `R~ = max(0, R0 + cR·(S·(R(r~) − R(r)) − (1 − κ)·(R0 − S·R(r))))` with κ
    /// [`RecompositeParams::residual_share`] (a second lookup, at the rendered direction r).
    /// What the passes hold that the map does not (nearby geometry, detail finer than the
    /// map, noise) stays where it was rendered; ν is not needed, the change vanishes with
    /// r~ − r. On the ground-truth scenes it beat the thesis' blend on all but one scene (a
    /// tie) and ignoring αR on most (docs/accuracy.md, "Ground-truth scenes").
    Residual,
    /// The residual form with the environment's change scaled, per channel, by what the
    /// pixel shows of the looked-up environment, `V = min(1, R0 / (S·R(r)))` (1 where
    /// S·R(r) ≤ 0), as the diffuse default scales its change by the light the pixel received:
    /// `R~ = max(0, R0 + cR·(V·S·(R(r~) − R(r)) − (1 − κ)·(R0 − S·R(r))))`. Where the pixel
    /// is darker than the map at r (blocked, shadowed, or the map's peak wider than the
    /// rendered one) its change shrinks in proportion, so that moving a highlight off a pixel
    /// cannot carve a black hole below what the pixel rendered; elsewhere it is the residual
    /// form. αR is not read. The default: it beat [`ReflectionOcclusion::Residual`] on every
    /// ground-truth scene (docs/accuracy.md, "Ground-truth scenes").
    #[default]
    ResidualFit,
    /// The residual form with the environment's change weighted by αR, as the model above
    /// asks where αR is the visible share of the lobe (the "lobe visibility" convention):
    /// `R~ = max(0, R0 + cR·(αR·S·(R(r~) − R(r)) − (1 − κ)·(R0 − S·R(r))))`.
    ResidualVisible,
}

impl ReflectionOcclusion {
    /// Whether this form reads the reflection occlusion pass αR.
    pub fn reads_occlusion(self) -> bool {
        matches!(self, ReflectionOcclusion::Blend | ReflectionOcclusion::ResidualVisible)
    }

    /// Whether this form looks the map up at the rendered direction r too (the residual
    /// forms).
    pub fn reads_rendered_direction(self) -> bool {
        matches!(
            self,
            ReflectionOcclusion::Residual | ReflectionOcclusion::ResidualFit | ReflectionOcclusion::ResidualVisible
        )
    }
}

/// What scales the diffuse change ρ·(D(ñ) − D(n)) at a pixel, besides the confidence cD.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DiffuseOcclusion {
    /// The thesis' Eq. 5.3: the ambient occlusion pass αD.
    AmbientOcclusion,
    /// The pixel's own visibility of the fitted lighting, `V = min(1, L0 / D(n))` with L0
    /// the rendered diffuse light (`D0 / ρ`): the fit is an upper envelope of the light, so
    /// a pixel in shadow (L0 below D(n)) changes in proportion to the light it receives,
    /// `D~ = D0 + ρ·V·(D(ñ) − D(n))`. αD is not read. The default (docs/accuracy.md).
    #[default]
    FitVisibility,
}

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
    /// How the reflection occlusion enters R~ (see [`ReflectionOcclusion`]).
    pub reflection_occlusion: ReflectionOcclusion,
    /// What scales the diffuse change (see [`DiffuseOcclusion`]).
    pub diffuse_occlusion: DiffuseOcclusion,
    /// κ ∈ [0, 1] of the residual forms: the share of what the map does not hold at r,
    /// `R0 − S·R(r)`, kept where it was rendered; the rest is replaced by the lookup, so
    /// `R~ = max(0, R0 + cR·(S·(R(r~) − R(r)) − (1 − κ)·(R0 − S·R(r))))`. 1 (the default)
    /// keeps all of it; 0 is the plain lookup S·R(r~). Read only by the residual forms.
    pub residual_share: f32,
    /// Farthest pixel, in pixels, from which the edited reflection is read off the rendered
    /// image (see [`super::transport`]): where the object shows the edited direction r~ that
    /// close, `R~ = max(0, R0 + S·(T(q) − T(p)))` replaces the map's change, whatever the
    /// form. 0 turns it off. Default [`DEFAULT_MAX_DISTANCE`] (docs/accuracy.md, "Ground-truth
    /// scenes").
    pub transport_distance: f32,
    /// Fresnel: scale the specular colour S and the diffuse colour ρ by the object's fitted
    /// curves of each over the angle to the view, from the rendered normal's angle to the
    /// edited one's, `S~ = S·S(ñ·v)/S(n·v)` (see [`super::reflection::view_angle`]): the
    /// change of reflectance the rendered colour passes cannot show. The factors multiply
    /// the whole R~ and D~ of the pixel, what the maps and the transport reshade and what
    /// they keep. Objects without curves keep their colours. Default on.
    pub fresnel: bool,
    /// Bump shadowing: the edited normal ñ is a shading normal on the rendered surface, whose
    /// own tangent plane (normal n) still blocks the light from below it. Of a uniform
    /// environment's light on ñ, the part from above that plane is `(1 + n·ñ)/2`; the
    /// diffuse change uses `c·D(ñ)` with `c = 1 − |ñ − n|²/4` (the same for unit vectors, and
    /// exactly 1 where ñ = n), so `D~ = D0 + ρ·V·(c·D(ñ) − D(n))` (docs/occlusion.md). On
    /// objects with a reflection map, R~ is scaled by the horizon gain (a reflected ray below
    /// the plane meets the surface, `formulas::horizon_gain`). Off, the thesis' `D(ñ)` and
    /// R~. Default on.
    pub bump_shadowing: bool,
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
            reflection_occlusion: ReflectionOcclusion::default(),
            diffuse_occlusion: DiffuseOcclusion::default(),
            residual_share: 1.0,
            transport_distance: DEFAULT_MAX_DISTANCE,
            fresnel: true,
            bump_shadowing: true,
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
        if !(0.0..=1.0).contains(&self.residual_share) {
            return Err(Error::invalid_parameter(
                "residual_share",
                format!("{} must be in [0, 1]", self.residual_share),
            ));
        }
        if !(self.transport_distance.is_finite() && (0.0..=MAX_DISTANCE_LIMIT).contains(&self.transport_distance)) {
            return Err(Error::invalid_parameter(
                "transport_distance",
                format!("{} must be in [0, {MAX_DISTANCE_LIMIT}] pixels", self.transport_distance),
            ));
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
    /// Edited pixels whose reflection change was read off the rendered image (see
    /// [`RecompositeParams::transport_distance`]).
    pub transported: usize,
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
    recomposite_reading_transport_from(frame, frame, modified, envs, params, out)
}

/// One reshaded shading term on its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Term {
    /// `max(0, D~)`, before the gain kD.
    Diffuse,
    /// `max(0, R~)`, before the gain kR.
    Reflection,
}

/// Writes one reshaded term, `max(0, D~)` or `max(0, R~)`, exactly as [`recomposite`]
/// computes it for its result, into `out`'s RGB (the beauty's fourth channel, or 1, after
/// them): D0 (R0, 0 without a reflection pass) on every pixel it leaves as rendered.
///
/// The frame is recomposited with the beauty replaced by D0 (or R0), unit coverage and the
/// gamma composition with γ = 1, the other gain 0; the reflection transport still reads
/// the frame as rendered (its beauty guides the denoiser, its coverage picks the sources),
/// so the term is the one the result holds.
pub fn recomposite_term(
    frame: &FrameInputs,
    modified: &ImageView,
    envs: &Environments,
    params: &RecompositeParams,
    term: Term,
    out: &mut ImageViewMut,
) -> Result<RecompositeReport> {
    frame.validate()?;
    let (w, h) = (frame.width(), frame.height());
    let mut base = super::image::Image::filled(w, h, 4, 0.0);
    let src = frame.beauty;
    base.view_mut().par_rows_mut(|y, row| {
        for x in 0..w {
            let v = match term {
                Term::Diffuse => frame.diffuse.total_at(x, y),
                Term::Reflection => frame.reflection.as_ref().map_or(Vec3::ZERO, |r| r.total_at(x, y)),
            };
            let a = if src.channels() >= 4 { src.pixel(x, y)[3] } else { 1.0 };
            row[x * 4..x * 4 + 4].copy_from_slice(&[v.x, v.y, v.z, a]);
        }
    });
    let mut f = *frame;
    f.beauty = base.view();
    f.alpha = None;
    let diffuse = term == Term::Diffuse;
    let p = RecompositeParams {
        k_diffuse: if diffuse { 1.0 } else { 0.0 },
        k_reflection: if diffuse { 0.0 } else { 1.0 },
        composition: Composition::Gamma(1.0),
        ..*params
    };
    recomposite_reading_transport_from(&f, frame, modified, envs, &p, out)
}

/// [`recomposite`], with the reflection transport reading `transport_frame` (the same
/// passes as `frame`, with the rendered beauty and coverage).
fn recomposite_reading_transport_from(
    frame: &FrameInputs,
    transport_frame: &FrameInputs,
    modified: &ImageView,
    envs: &Environments,
    params: &RecompositeParams,
    out: &mut ImageViewMut,
) -> Result<RecompositeReport> {
    frame.validate()?;
    params.validate()?;
    frame.check_modified(modified)?;
    frame.check_covers("output", (out.width(), out.height()), out.channels(), 3)?;
    let counters: [AtomicUsize; RowCounts::FIELDS] = Default::default();
    let per_id: Vec<[AtomicUsize; 4]> = envs.objects().iter().map(|_| Default::default()).collect();
    let decoder = frame.normal_decoder();
    let views = frame.view_vectors();
    let objects: Vec<ObjectTables> = envs.objects().iter().map(|o| ObjectTables::of(o, params)).collect();
    let oc = out.channels();
    let reshades_reflection = objects.iter().any(|t| t.reflection.is_some());
    let alpha_apart = !frame.alpha.is_some_and(|a| a.shares_samples_with(&frame.beauty));
    let transport_options =
        TransportOptions { max_distance: params.transport_distance, min_normal_length: params.min_normal_length };
    let transported = transport(transport_frame, modified, envs, &transport_options, &decoder, &views);
    out.par_rows_mut_with(Scratch::new, |scratch, y, out_row| {
        let ctx = RowContext {
            frame,
            modified,
            envs,
            objects: &objects,
            params,
            decoder: &decoder,
            views: &views,
            reshades_reflection,
            alpha_apart,
            transport: transported.as_ref(),
        };
        let (local, local_ids) = recomposite_row(&ctx, scratch, y, out_row, oc);
        for (c, v) in counters.iter().zip(local.fields()) {
            c.fetch_add(v, Relaxed);
        }
        for (k, counts) in local_ids {
            for (c, v) in per_id[k].iter().zip(counts.fields()) {
                c.fetch_add(v, Relaxed);
            }
        }
    });
    let rows = RowCounts::from_fields(counters.map(|c| c.into_inner()));
    let per_id = envs
        .objects()
        .iter()
        .zip(per_id)
        .map(|(o, c)| {
            let IdShading { reshaded, diffuse_fallback, reflection_fallback, reflection_reshaded } =
                IdShading::from_fields(c.map(|c| c.into_inner()));
            IdFallback { id: o.id, reshaded, diffuse_fallback, reflection_fallback, reflection_reshaded }
        })
        .collect();
    Ok(RecompositeReport {
        recomposited: rows.recomposited,
        transported: transported.map_or(0, |t| t.transported),
        reshaded: rows.reshaded,
        edited_without_environment: rows.edited_without_environment,
        invalid_modified_normal: rows.invalid_modified_normal,
        masked: rows.masked,
        edge_pixels_kept: rows.edge_pixels_kept,
        per_id,
    })
}
