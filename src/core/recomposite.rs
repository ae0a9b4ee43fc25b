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
//!    or R0 + cR·ν · (S·R(r~) − R0)                             αR ignored
//!    or max(0, R0 + cR·(S·(R(r~) − R(r)) − (1 − κ)·(R0 − S·R(r))))  residual form
//!       (its change S·(R(r~) − R(r)) weighted per channel by V = min(1, R0 / (S·R(r)))
//!       in the residual-fit form, the default, or by αR in the residual-visible form)
//! out = max(min(I, 0), I + α · ((kD·D~ − D0) + (kR·R~ − R0)))  linear (delta) form
//! out = α · max(0, kD·D~ + kR·R~)^(1/γ) + (1 − α) · I         the thesis' Eq. 5.5
//! ```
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
    /// tie) and ignoring αR on most (BENCHMARKS.md, "Ground-truth scenes").
    Residual,
    /// The residual form with the environment's change scaled, per channel, by what the
    /// pixel shows of the looked-up environment, `V = min(1, R0 / (S·R(r)))` (1 where
    /// S·R(r) ≤ 0), as the diffuse default scales its change by the light the pixel received:
    /// `R~ = max(0, R0 + cR·(V·S·(R(r~) − R(r)) − (1 − κ)·(R0 − S·R(r))))`. Where the pixel
    /// is darker than the map at r (blocked, shadowed, or the map's peak wider than the
    /// rendered one) its change shrinks in proportion, so that moving a highlight off a pixel
    /// cannot carve a black hole below what the pixel rendered; elsewhere it is the residual
    /// form. αR is not read. The default: it beat [`ReflectionOcclusion::Residual`] on every
    /// ground-truth scene (BENCHMARKS.md, "Ground-truth scenes").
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

/// V of [`ReflectionOcclusion::ResidualFit`] for one channel: `min(1, R0 / (S·R(r)))` with
/// `looked_up` = S·R(r), not below 0; 1 where the lookup is not positive.
#[inline(always)]
fn reflection_fit_visibility(r0: f32, looked_up: f32) -> f32 {
    if looked_up > 0.0 {
        let v = r0 / looked_up;
        if v < 1.0 {
            if v > 0.0 {
                v
            } else {
                0.0
            }
        } else {
            1.0
        }
    } else {
        1.0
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
    /// `D~ = D0 + ρ·V·(D(ñ) − D(n))`. αD is not read. The default (BENCHMARKS.md).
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
    /// form. 0 turns it off. Default [`DEFAULT_MAX_DISTANCE`] (BENCHMARKS.md, "Ground-truth
    /// scenes").
    pub transport_distance: f32,
    /// Fresnel: scale the specular colour S and the diffuse colour ρ by the object's fitted
    /// curves of each over the angle to the view, from the rendered normal's angle to the
    /// edited one's, `S~ = S·S(ñ·v)/S(n·v)` (see [`super::reflection::view_angle`]): the
    /// change of reflectance the rendered colour passes cannot show. The factors multiply
    /// the whole R~ and D~ of the pixel, what the maps and the transport reshade and what
    /// they keep. Objects without curves keep their colours. Default on.
    pub fresnel: bool,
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
            for (c, v) in per_id[k].iter().zip(counts) {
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
            let [reshaded, diffuse_fallback, reflection_fallback, reflection_reshaded] = c.map(|c| c.into_inner());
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

/// What happened to one row's pixels: the [`RecompositeReport`] fields the row kernel counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct RowCounts {
    recomposited: usize,
    reshaded: usize,
    edited_without_environment: usize,
    invalid_modified_normal: usize,
    masked: usize,
    edge_pixels_kept: usize,
}

impl RowCounts {
    const FIELDS: usize = 6;

    /// The counts in field order (to sum them over rows).
    fn fields(self) -> [usize; Self::FIELDS] {
        [
            self.recomposited,
            self.reshaded,
            self.edited_without_environment,
            self.invalid_modified_normal,
            self.masked,
            self.edge_pixels_kept,
        ]
    }

    fn from_fields(f: [usize; Self::FIELDS]) -> Self {
        let [recomposited, reshaded, edited_without_environment, invalid_modified_normal, masked, edge_pixels_kept] = f;
        RowCounts {
            recomposited,
            reshaded,
            edited_without_environment,
            invalid_modified_normal,
            masked,
            edge_pixels_kept,
        }
    }
}

/// What the pixel loop needs of one object, hoisted out of it.
struct ObjectTables<'a> {
    diffuse: &'a ShRgb,
    normal_distance: Option<&'a SphereMap<f32>>,
    /// R in `xyz`, the distance to covered directions in `w`.
    reflection: Option<&'a SphereMap<Vec4>>,
    /// The specular and diffuse colours' curves over the angle to the view, where they
    /// are applied.
    specular_curve: Option<AngleCurve>,
    diffuse_curve: Option<AngleCurve>,
    /// The maps' footprint constants (those of the smallest grid where there is no map).
    normal_distance_grid: GridConstants,
    reflection_grid: GridConstants,
}

impl<'a> ObjectTables<'a> {
    fn of(o: &'a ObjectEnvironment, params: &RecompositeParams) -> Self {
        let normal_distance = o.normal_distance.as_ref();
        let reflection = o.reflection.as_ref().map(|r| r.packed());
        // Without a map the footprints are computed but never read.
        let grid =
            |g: Option<&MapGeometry>| g.map_or(GridConstants { h: 1.0, c: 0.0, max: 0.0, size: 0 }, GridConstants::of);
        ObjectTables {
            diffuse: &o.diffuse,
            normal_distance,
            reflection,
            specular_curve: o.specular_curve.filter(|_| params.fresnel),
            diffuse_curve: o.diffuse_curve.filter(|_| params.fresnel),
            normal_distance_grid: grid(normal_distance.map(|m| m.geometry())),
            reflection_grid: grid(reflection.map(|m| m.geometry())),
        }
    }
}

/// What every row of one recomposite call shares.
struct RowContext<'a, 'f> {
    frame: &'a FrameInputs<'f>,
    modified: &'a ImageView<'f>,
    envs: &'a Environments,
    objects: &'a [ObjectTables<'a>],
    params: &'a RecompositeParams,
    decoder: &'a NormalDecoder,
    views: &'a ViewVectors,
    /// Whether some object has a reflection map (the reflection passes are then read, and
    /// requested ahead with the other streams, see [`StreamPrefetch`]).
    reshades_reflection: bool,
    /// Whether the coverage is a buffer of its own, not the beauty's alpha read in place
    /// (whose lines are the beauty's).
    alpha_apart: bool,
    /// The reflection changes read off the rendered image, where there are any.
    transport: Option<&'a Transport>,
}

/// Per-id counters of one row: (object index, [reshaded, diffuse fallback, reflection
/// fallback, reflection reshaded]).
type IdCounts = Vec<(usize, [usize; 4])>;

/// Pixels per chunk of a row. A chunk's reshaded pixels are collected first; their
/// arithmetic then runs over structure-of-arrays lanes (which vectorizes), and their map
/// reads in a short loop of their own, so the reads of many pixels are in flight at once.
const CHUNK: usize = 64;

/// A reshaded pixel of the current chunk.
#[derive(Debug, Clone, Copy, Default)]
struct Pending {
    x: usize,
    object: usize,
}

/// The constants of a map's bilinear footprints (see [`MapGeometry::footprint`]).
#[derive(Debug, Clone, Copy)]
struct GridConstants {
    /// Texel spacing in (u, v).
    h: f32,
    /// Texel coordinate of (u, v) = 0.
    c: f32,
    /// Largest top-left texel coordinate, `size − 2`.
    max: f32,
    size: i32,
}

impl GridConstants {
    fn of(g: &MapGeometry) -> Self {
        GridConstants {
            h: g.spacing(),
            c: g.size() as f32 * 0.5 - 0.5,
            max: (g.size() - 2) as f32,
            size: g.size() as i32,
        }
    }
}

/// Footprints of one lookup per lane.
struct FootprintLanes {
    base: [i32; CHUNK],
    fx: [f32; CHUNK],
    fy: [f32; CHUNK],
}

impl FootprintLanes {
    fn new() -> Self {
        FootprintLanes { base: [0; CHUNK], fx: [0.0; CHUNK], fy: [0.0; CHUNK] }
    }

    /// The footprints of unit directions `d` in lanes `k0..k1`, all in a map of grid `g`:
    /// [`MapGeometry::locate`] then [`MapGeometry::footprint`], operation for operation.
    // Lanes are indexed together across arrays: index loops are the form that vectorizes.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn locate(&mut self, d: &[[f32; CHUNK]; 3], k0: usize, k1: usize, g: GridConstants) {
        let k1 = k1.min(CHUNK);
        let GridConstants { h, c, max, size } = g;
        for k in k0.min(k1)..k1 {
            let (x, y, z) = (d[0][k], d[1][k], d[2][k]);
            let front = z >= 0.0;
            let sign = if front { 1.0 } else { -1.0 };
            let s = 1.0 + sign * z;
            let (u, v) = (x / s, y / s);
            let (tx, ty) = (u / h + c, c - v / h);
            let (fi, fj) = (floor_in(tx, max), floor_in(ty, max));
            self.fx[k] = clamp(tx - fi, 0.0, 1.0);
            self.fy[k] = clamp(ty - fj, 0.0, 1.0);
            self.base[k] = if front { 0 } else { size * size } + small_int(fj) * size + small_int(fi);
        }
    }

    #[inline(always)]
    fn get(&self, k: usize) -> Footprint {
        Footprint { base: self.base[k] as usize, fx: self.fx[k], fy: self.fy[k] }
    }
}

/// Structure-of-arrays lanes of a chunk's reshaded pixels.
struct Lanes {
    /// Stored, then unit camera-space, normals and modified normals.
    n: [[f32; CHUNK]; 3],
    m: [[f32; CHUNK]; 3],
    /// Stored length of n; squared stored length of m.
    n_len: [f32; CHUNK],
    m_len2: [f32; CHUNK],
    /// Pixel column.
    px: [f32; CHUNK],
    /// View vectors, then reflected directions r~.
    v: [[f32; CHUNK]; 3],
    /// n·v and ñ·v (unit n, ñ, v), where the reflection is reshaded.
    mu_n: [f32; CHUNK],
    mu_m: [f32; CHUNK],
    nu: [f32; CHUNK],
    /// D0, the diffuse colour ρ and the ambient occlusion αD.
    d0: [[f32; CHUNK]; 3],
    rho: [[f32; CHUNK]; 3],
    ao: [f32; CHUNK],
    /// The diffuse confidence cD, then D~; D(n) where the fit's visibility is read.
    c_d: [f32; CHUNK],
    d_tilde: [[f32; CHUNK]; 3],
    d_lit: [[f32; CHUNK]; 3],
    /// The beauty I and the coverage α.
    beauty: [[f32; CHUNK]; 3],
    alpha: [f32; CHUNK],
    /// R0 (0 without a reflection pass), the specular colour S and the reflection
    /// occlusion αR.
    r0: [[f32; CHUNK]; 3],
    spec: [[f32; CHUNK]; 3],
    refl_occ: [f32; CHUNK],
    /// The looked-up reflection texel: R in 0..3, the distance to covered directions in 3.
    r_env: [[f32; CHUNK]; 4],
    /// The rendered reflected directions r, and R(r) where the residual form reads it.
    r_dir: [[f32; CHUNK]; 3],
    r_env_rendered: [[f32; CHUNK]; 3],
    /// Whether the pixel's object has a reflection map (and the frame a reflection pass).
    has_map: [bool; CHUNK],
    /// Where the reflection is reshaded (blend > 0), and R~ there.
    blend_r: [bool; CHUNK],
    r_tilde: [[f32; CHUNK]; 3],
    /// The composited result.
    out: [[f32; CHUNK]; 3],
    normal_distance: FootprintLanes,
    reflection: FootprintLanes,
    rendered_reflection: FootprintLanes,
}

impl Lanes {
    fn new() -> Box<Lanes> {
        Box::new(Lanes {
            n: [[0.0; CHUNK]; 3],
            m: [[0.0; CHUNK]; 3],
            n_len: [1.0; CHUNK],
            m_len2: [1.0; CHUNK],
            px: [0.0; CHUNK],
            v: [[0.0; CHUNK]; 3],
            mu_n: [0.0; CHUNK],
            mu_m: [0.0; CHUNK],
            nu: [0.0; CHUNK],
            d0: [[0.0; CHUNK]; 3],
            rho: [[0.0; CHUNK]; 3],
            ao: [0.0; CHUNK],
            c_d: [0.0; CHUNK],
            d_tilde: [[0.0; CHUNK]; 3],
            d_lit: [[0.0; CHUNK]; 3],
            beauty: [[0.0; CHUNK]; 3],
            alpha: [0.0; CHUNK],
            r0: [[0.0; CHUNK]; 3],
            spec: [[0.0; CHUNK]; 3],
            refl_occ: [0.0; CHUNK],
            r_env: [[0.0; CHUNK]; 4],
            r_dir: [[0.0; CHUNK]; 3],
            r_env_rendered: [[0.0; CHUNK]; 3],
            has_map: [false; CHUNK],
            blend_r: [false; CHUNK],
            r_tilde: [[0.0; CHUNK]; 3],
            out: [[0.0; CHUNK]; 3],
            normal_distance: FootprintLanes::new(),
            reflection: FootprintLanes::new(),
            rendered_reflection: FootprintLanes::new(),
        })
    }

    #[inline(always)]
    fn n(&self, k: usize) -> Vec3 {
        Vec3::new(self.n[0][k], self.n[1][k], self.n[2][k])
    }

    #[inline(always)]
    fn m(&self, k: usize) -> Vec3 {
        Vec3::new(self.m[0][k], self.m[1][k], self.m[2][k])
    }

    /// [`NormalDecoder::decode`] of n and m in lanes `..np`, operation for operation.
    #[inline(always)]
    fn decode(&mut self, np: usize, rotation: Option<Mat3>) {
        let np = np.min(CHUNK);
        match rotation {
            Some(r) => {
                rotate_lanes(&mut self.n, r, np);
                rotate_lanes(&mut self.m, r, np);
            }
            None => {
                for k in 0..np {
                    let (rn, rm) = (1.0 / self.n_len[k], 1.0 / self.m_len2[k].sqrt());
                    for c in 0..3 {
                        self.n[c][k] *= rn;
                        self.m[c][k] *= rm;
                    }
                }
            }
        }
    }

    /// cD and D~ of lanes `k0..k1`, all of one object with diffuse environment `sh`; `nd` is
    /// the normal-distance texel of each lane, `None` where the object has no such map.
    /// Operation for operation the per-pixel `D(ñ) − D(n)` ([`ShRgb::eval_difference`]),
    /// `ρ·` and the Eq. 5.3 blend, channel by channel.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn diffuse(
        &mut self,
        k0: usize,
        k1: usize,
        sh: &ShRgb,
        nd: Option<&[f32; CHUNK]>,
        falloff: Falloff,
        occlusion: DiffuseOcclusion,
    ) {
        let k1 = k1.min(CHUNK);
        let k0 = k0.min(k1);
        match nd {
            Some(nd) => {
                for k in k0..k1 {
                    self.c_d[k] = falloff.at(nd[k]);
                }
            }
            None => self.c_d[k0..k1].fill(1.0),
        }
        let visibility = occlusion == DiffuseOcclusion::FitVisibility;
        match sh.order2_premultiplied() {
            Some(p) => {
                let (a, b) = (&self.m, &self.n);
                for c in 0..3 {
                    let q: [f32; 9] = std::array::from_fn(|i| p[i][c]);
                    let out = &mut self.d_tilde[c];
                    for k in k0..k1 {
                        let (ax, ay, az) = (a[0][k], a[1][k], a[2][k]);
                        let (bx, by, bz) = (b[0][k], b[1][k], b[2][k]);
                        out[k] = q[1] * (ay - by)
                            + q[2] * (az - bz)
                            + q[3] * (ax - bx)
                            + q[4] * (ax * ay - bx * by)
                            + q[5] * (ay * az - by * bz)
                            + q[6] * (3.0 * (az * az - bz * bz))
                            + q[7] * (ax * az - bx * bz)
                            + q[8] * ((ax * ax - ay * ay) - (bx * bx - by * by));
                    }
                    if visibility {
                        let lit = &mut self.d_lit[c];
                        for k in k0..k1 {
                            let (x, y, z) = (b[0][k], b[1][k], b[2][k]);
                            lit[k] = q[0]
                                + q[1] * y
                                + q[2] * z
                                + q[3] * x
                                + q[4] * (x * y)
                                + q[5] * (y * z)
                                + q[6] * (3.0 * z * z - 1.0)
                                + q[7] * (x * z)
                                + q[8] * (x * x - y * y);
                        }
                    }
                }
            }
            None => {
                for k in k0..k1 {
                    let d = sh.eval_difference(self.m(k), self.n(k));
                    (self.d_tilde[0][k], self.d_tilde[1][k], self.d_tilde[2][k]) = (d.x, d.y, d.z);
                    if visibility {
                        let l = sh.eval(self.n(k));
                        (self.d_lit[0][k], self.d_lit[1][k], self.d_lit[2][k]) = (l.x, l.y, l.z);
                    }
                }
            }
        }
        for c in 0..3 {
            for k in k0..k1 {
                let d0 = self.d0[c][k];
                let (weight, scale) = if visibility {
                    (self.c_d[k], visible_colour(d0, self.rho[c][k], self.d_lit[c][k]))
                } else {
                    (self.c_d[k] * self.ao[k], self.rho[c][k])
                };
                let delta = self.d_tilde[c][k] * scale;
                // `Vec3::max`'s select: NaN and −0 give +0.
                let sum = d0 + delta;
                let clamped = if sum > 0.0 { sum } else { 0.0 };
                let blended = d0 + weight * (clamped - d0);
                self.d_tilde[c][k] = if self.c_d[k] > 0.0 { blended } else { d0 };
            }
        }
    }

    /// R~ of lanes `k0..k1`, all of one object (Eq. 5.4 with the reflection confidence cR
    /// from the looked-up distance, αR as `occlusion` says); returns their per-id counters
    /// [reshaded, diffuse fallback, reflection fallback, reflection reshaded]. Operation for
    /// operation the per-pixel formulas of the module documentation.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn shade_reflection(
        &mut self,
        k0: usize,
        k1: usize,
        falloff: Falloff,
        occlusion: ReflectionOcclusion,
        drop_share: f32,
    ) -> [usize; 4] {
        let k1 = k1.min(CHUNK);
        let k0 = k0.min(k1);
        let n = k1 - k0;
        let diffuse_fallback = self.c_d[k0..k1].iter().filter(|&&c| c < 1.0).count();
        if !self.has_map[k0] {
            self.blend_r[k0..k1].fill(false);
            return [n, diffuse_fallback, 0, 0];
        }
        let mut reflection_fallback = 0;
        for k in k0..k1 {
            let c_r = falloff.at(self.r_env[3][k]);
            reflection_fallback += (c_r < 1.0) as usize;
            match occlusion {
                ReflectionOcclusion::Blend | ReflectionOcclusion::Ignore => {
                    let visible = if occlusion == ReflectionOcclusion::Blend { self.refl_occ[k] } else { 1.0 };
                    let blend = self.nu[k] * c_r * visible;
                    self.blend_r[k] = blend > 0.0;
                    for c in 0..3 {
                        let r0 = self.r0[c][k];
                        self.r_tilde[c][k] = r0 + blend * (self.spec[c][k] * self.r_env[c][k] - r0);
                    }
                }
                ReflectionOcclusion::Residual
                | ReflectionOcclusion::ResidualFit
                | ReflectionOcclusion::ResidualVisible => {
                    let blend = c_r;
                    self.blend_r[k] = blend > 0.0;
                    for c in 0..3 {
                        let (r0, spec) = (self.r0[c][k], self.spec[c][k]);
                        let looked_up = spec * self.r_env_rendered[c][k];
                        let visible = match occlusion {
                            ReflectionOcclusion::ResidualFit => reflection_fit_visibility(r0, looked_up),
                            ReflectionOcclusion::ResidualVisible => self.refl_occ[k],
                            _ => 1.0,
                        };
                        let change = visible * (spec * (self.r_env[c][k] - self.r_env_rendered[c][k]));
                        let dropped = drop_share * (r0 - looked_up);
                        let sum = r0 + blend * (change - dropped);
                        // `Vec3::max`'s select: NaN and −0 give +0.
                        self.r_tilde[c][k] = if sum > 0.0 { sum } else { 0.0 };
                    }
                }
            }
        }
        [n, diffuse_fallback, reflection_fallback, n]
    }

    /// R~ = max(0, R0 + S·(T(q) − T(p))) in lanes `..np` whose pixel (of row `y`) has a
    /// transported change (see [`super::transport`]); R0 and S are read there.
    #[inline(always)]
    fn transport(&mut self, np: usize, pending: &[Pending], y: usize, t: &Transport) {
        for (k, p) in pending.iter().enumerate().take(np.min(CHUNK)) {
            if let Some(change) = t.at(p.x, y) {
                self.blend_r[k] = true;
                for (c, &d) in change.iter().enumerate() {
                    let sum = self.r0[c][k] + self.spec[c][k] * d;
                    // `Vec3::max`'s select: NaN and −0 give +0.
                    self.r_tilde[c][k] = if sum > 0.0 { sum } else { 0.0 };
                }
            }
        }
    }

    /// R~ and D~ of lanes `k0..k1`, all of one object, scaled by its curves' gains
    /// `curve.gain(n·v, ñ·v)` ([`RecompositeParams::fresnel`]); R~ = R0 where it was not
    /// reshaded. `specular` only where the frame has a reflection pass (R0 and S are then
    /// in the lanes).
    #[inline(always)]
    fn scale_colours(&mut self, k0: usize, k1: usize, specular: Option<AngleCurve>, diffuse: Option<AngleCurve>) {
        let k1 = k1.min(CHUNK);
        for k in k0.min(k1)..k1 {
            if let Some(curve) = specular {
                let gain = curve.gain(self.mu_n[k], self.mu_m[k]);
                if gain != 1.0 {
                    for c in 0..3 {
                        let r = if self.blend_r[k] { self.r_tilde[c][k] } else { self.r0[c][k] };
                        self.r_tilde[c][k] = gain * r;
                    }
                    self.blend_r[k] = true;
                }
            }
            if let Some(curve) = diffuse {
                let gain = curve.gain(self.mu_n[k], self.mu_m[k]);
                for c in 0..3 {
                    self.d_tilde[c][k] *= gain;
                }
            }
        }
    }

    /// The linear (delta) composition of lanes `..np` ([`compose`]'s linear form, operation
    /// for operation).
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn compose_linear(&mut self, np: usize, k_diffuse: f32, k_reflection: f32) {
        let np = np.min(CHUNK);
        for c in 0..3 {
            for k in 0..np {
                let r0 = self.r0[c][k];
                let r_delta = if self.blend_r[k] {
                    k_reflection * self.r_tilde[c][k] - r0
                } else if k_reflection != 1.0 {
                    (k_reflection - 1.0) * r0
                } else {
                    0.0
                };
                let delta = self.alpha[k] * ((k_diffuse * self.d_tilde[c][k] - self.d0[c][k]) + r_delta);
                let i = self.beauty[c][k];
                self.out[c][k] = if delta == 0.0 { i } else { light_floor(i, i + delta) };
            }
        }
    }

    /// n·v and ñ·v of lanes `..np`, before [`Self::reflect`] overwrites v.
    #[inline(always)]
    fn view_cosines(&mut self, np: usize) {
        let np = np.min(CHUNK);
        for k in 0..np {
            let (vx, vy, vz) = (self.v[0][k], self.v[1][k], self.v[2][k]);
            self.mu_n[k] = (self.n[0][k] * vx + self.n[1][k] * vy) + self.n[2][k] * vz;
            self.mu_m[k] = (self.m[0][k] * vx + self.m[1][k] * vy) + self.m[2][k] * vz;
        }
    }

    /// r = reflect(n, v), r~ = reflect(m, v) ([`reflect_view`]); ν of Eq. 5.4 from them
    /// (see [`misalignment`]); r~ replaces v, r goes to `r_dir`.
    #[inline(always)]
    fn reflect(&mut self, np: usize, epsilon: f32, cos_epsilon: f32) {
        let np = np.min(CHUNK);
        let reflect = |n: [f32; 3], v: [f32; 3]| {
            let s = 2.0 * ((n[0] * v[0] + n[1] * v[1]) + n[2] * v[2]);
            [s * n[0] - v[0], s * n[1] - v[1], s * n[2] - v[2]]
        };
        if epsilon <= SMALL_EPSILON {
            for k in 0..np {
                let v = [self.v[0][k], self.v[1][k], self.v[2][k]];
                let r = reflect([self.n[0][k], self.n[1][k], self.n[2][k]], v);
                let s = reflect([self.m[0][k], self.m[1][k], self.m[2][k]], v);
                let c = (r[0] * s[0] + r[1] * s[1]) + r[2] * s[2];
                let x = [r[1] * s[2] - s[1] * r[2], r[2] * s[0] - s[2] * r[0], r[0] * s[1] - s[0] * r[1]];
                let len = ((x[0] * x[0] + x[1] * x[1]) + x[2] * x[2]).sqrt();
                self.nu[k] = if c <= cos_epsilon { 1.0 } else { (len / epsilon).min(1.0) };
                (self.v[0][k], self.v[1][k], self.v[2][k]) = (s[0], s[1], s[2]);
                (self.r_dir[0][k], self.r_dir[1][k], self.r_dir[2][k]) = (r[0], r[1], r[2]);
            }
        } else {
            for k in 0..np {
                let v = Vec3::new(self.v[0][k], self.v[1][k], self.v[2][k]);
                let (r, s) = (reflect_view(self.n(k), v), reflect_view(self.m(k), v));
                self.nu[k] = misalignment(r, s, epsilon, cos_epsilon);
                (self.v[0][k], self.v[1][k], self.v[2][k]) = (s.x, s.y, s.z);
                (self.r_dir[0][k], self.r_dir[1][k], self.r_dir[2][k]) = (r.x, r.y, r.z);
            }
        }
    }
}

/// ρ·V of [`DiffuseOcclusion::FitVisibility`] for one channel: `min(ρ, D0 / D(n))` (D0 = ρ·L0,
/// so `D0 / D(n) = ρ·L0 / D(n)`), not below 0; ρ where the fit is not positive.
#[inline(always)]
fn visible_colour(d0: f32, rho: f32, lit: f32) -> f32 {
    if lit > 0.0 {
        let v = d0 / lit;
        let v = if v < rho { v } else { rho };
        if v > 0.0 {
            v
        } else {
            0.0
        }
    } else {
        rho
    }
}

/// ν = min(1, ∠(r, r~)/ε) for unit r, r~: 1 from cos ε down; below ε the angle is |r × r~|
/// to within θ²/6 relative (< 5e-5 for ε = 0.005π) when ε ≤ [`SMALL_EPSILON`].
#[inline(always)]
fn misalignment(r: Vec3, r_new: Vec3, epsilon: f32, cos_epsilon: f32) -> f32 {
    let c = r.dot(r_new);
    if c <= cos_epsilon {
        1.0
    } else if epsilon <= SMALL_EPSILON {
        (r.cross(r_new).length() / epsilon).min(1.0)
    } else {
        (r.cross(r_new).length().atan2(c) / epsilon).min(1.0)
    }
}

/// The linear form's output `I + Δ` of a changed channel, never below `min(I, 0)`.
///
/// `I + α·(D~ + R~ − D0 − R0)` with D~, R~ ≥ 0 is at least α·(D~ + R~) ≥ 0 when the beauty
/// is the sum of its passes; a denoised beauty is not (the denoiser takes a noisy
/// highlight's excess away, so I < α·(D0 + R0) there), and removing the rendered R0 of a
/// moved highlight could then leave negative light (−14 on a sun glint of the mirror
/// scene), which every later blur or grade spreads as a dark halo. A channel the beauty
/// already holds negative is left no lower than it was.
#[inline(always)]
fn light_floor(beauty: f32, changed: f32) -> f32 {
    // A comparison, not `f32::max`: a NaN stays NaN, for the callers' finiteness checks.
    let floor = if beauty < 0.0 { beauty } else { 0.0 };
    if changed < floor {
        floor
    } else {
        changed
    }
}

/// Combines the reshaded terms with the beauty `iv` at coverage `a` (see the module
/// documentation). `r_pair` is (R0, R~) where the reflection is reshaded, `None` where
/// R~ = R0; `r0` reads R0, only called when a gain or the gamma form needs it.
#[inline(always)]
fn compose(
    params: &RecompositeParams,
    iv: Vec3,
    a: f32,
    d0: Vec3,
    d_tilde: Vec3,
    r_pair: Option<(Vec3, Vec3)>,
    r0: impl Fn() -> Vec3,
) -> Vec3 {
    match params.composition {
        Composition::Linear => {
            // With an unedited pixel and kR = 1, kR·R~ − R0 is exactly 0: the reflection
            // passes only matter where the pixel is reshaded or the gain changes.
            let r_delta = match r_pair {
                Some((r0, r_tilde)) => params.k_reflection * r_tilde - r0,
                None if params.k_reflection != 1.0 => (params.k_reflection - 1.0) * r0(),
                None => Vec3::ZERO,
            };
            let delta = a * ((params.k_diffuse * d_tilde - d0) + r_delta);
            // `I + 0` would turn a −0 sample into +0: keep I itself where nothing changes.
            let floored = Vec3::new(
                light_floor(iv.x, iv.x + delta.x),
                light_floor(iv.y, iv.y + delta.y),
                light_floor(iv.z, iv.z + delta.z),
            );
            Vec3::select(delta.cmpeq(Vec3::ZERO), iv, floored)
        }
        Composition::Gamma(g) => {
            let r_tilde = r_pair.map_or_else(r0, |p| p.1);
            let lin = (params.k_diffuse * d_tilde + params.k_reflection * r_tilde).max(Vec3::ZERO);
            a * lin.powf(1.0 / g) + (1.0 - a) * iv
        }
    }
}

/// One chunk's reshaded pixels: their lanes and where they are.
struct Batch {
    lanes: Box<Lanes>,
    pending: [Pending; CHUNK],
    np: usize,
    /// Whether any of them has a reflection map (and the frame a reflection pass).
    any_reflection: bool,
    /// The runs of consecutive pending pixels of one object ([`find_runs`]), found once per
    /// chunk: `runs[..n_runs]`.
    runs: [(usize, usize, usize); CHUNK],
    n_runs: usize,
}

impl Batch {
    fn new() -> Self {
        Batch {
            lanes: Lanes::new(),
            pending: [Pending::default(); CHUNK],
            np: 0,
            any_reflection: false,
            runs: [(0, 0, 0); CHUNK],
            n_runs: 0,
        }
    }
}

/// What a thread's rows reuse: two chunks' lanes (one being located while the other is
/// shaded) and the normal-distance texels. Every lane a row reads is written by that row
/// first.
struct Scratch {
    batches: [Batch; 2],
    nd_values: Box<[f32; CHUNK]>,
}

impl Scratch {
    fn new() -> Self {
        Scratch { batches: [Batch::new(), Batch::new()], nd_values: Box::new([0.0; CHUNK]) }
    }
}

/// One row of every input recompositing reads.
struct RowInputs<'f> {
    beauty: Channels<'f>,
    normal: Channels<'f>,
    modified: Channels<'f>,
    ids: IdRow<'f>,
    diffuse: ShadingRow<'f>,
    reflection: Option<ShadingRow<'f>>,
    ao: WeightRow<'f>,
    refl_occ: WeightRow<'f>,
    alpha: WeightRow<'f>,
}

/// The environments of id `id`, through a one-entry cache (ids come in runs).
#[inline(always)]
fn env_of(envs: &Environments, cached: &mut Option<(u32, Option<usize>)>, id: f32) -> Option<usize> {
    match *cached {
        Some((k, e)) if k == id.to_bits() => e,
        _ => {
            let e = envs.index_of(id);
            *cached = Some((id.to_bits(), e));
            e
        }
    }
}

impl Batch {
    /// Pass 1 of the chunk of pixels `x0..x0 + n` when every one of them is reshaded with the
    /// environments `tables` (index `object`), as inside an edited object: the lanes are filled
    /// straight from the rows, channel by channel, with the values the per-pixel
    /// classification would give them. Returns false, with the lanes' contents unspecified,
    /// when some pixel is not such a pixel (unedited, without a usable normal, an edge pixel,
    /// a non-finite D0): the chunk then goes pixel by pixel.
    // Lanes are indexed together across arrays: index loops are the form that vectorizes.
    #[allow(clippy::needless_range_loop, clippy::too_many_arguments)]
    #[inline(always)]
    fn fill_uniform(
        &mut self,
        row: &RowInputs,
        x0: usize,
        n: usize,
        object: usize,
        tables: &ObjectTables,
        min_normal_length: f32,
        needs_r0: bool,
    ) -> bool {
        let n = n.min(CHUNK);
        let lanes = &mut *self.lanes;
        row.normal.rgb_into(x0, n, &mut lanes.n);
        row.modified.rgb_into(x0, n, &mut lanes.m);
        let mut reshaded = true;
        for k in 0..n {
            let (nx, ny, nz) = (lanes.n[0][k], lanes.n[1][k], lanes.n[2][k]);
            let (mx, my, mz) = (lanes.m[0][k], lanes.m[1][k], lanes.m[2][k]);
            let (n_len2, n_usable) = usable_length_squared(nx, ny, nz);
            let (m_len2, m_usable) = usable_length_squared(mx, my, mz);
            let edited = (nx != mx) | (ny != my) | (nz != mz);
            let n_len = n_len2.sqrt();
            (lanes.n_len[k], lanes.m_len2[k]) = (n_len, m_len2);
            // Where n is usable its length is a number: `>=` is `!(<)`, the edge-pixel test.
            reshaded &= n_usable & m_usable & edited & (n_len >= min_normal_length);
        }
        if !reshaded {
            return false;
        }
        row.diffuse.lanes_into(x0, n, &mut lanes.d0, &mut lanes.rho);
        for c in 0..3 {
            for k in 0..n {
                reshaded &= lanes.d0[c][k].is_finite();
            }
        }
        if !reshaded {
            return false;
        }
        row.ao.lanes_into(x0, &mut lanes.ao[..n]);
        row.alpha.lanes_into(x0, &mut lanes.alpha[..n]);
        row.beauty.rgb_into(x0, n, &mut lanes.beauty);
        for k in 0..n {
            // Through u32, whose conversion vectorizes (a row is far shorter than 2³² pixels).
            lanes.px[k] = (x0 + k) as u32 as f32;
            self.pending[k] = Pending { x: x0 + k, object };
        }
        let has_map = tables.reflection.is_some() && row.reflection.is_some();
        lanes.has_map[..n].fill(has_map);
        match &row.reflection {
            Some(r) if has_map || needs_r0 || tables.specular_curve.is_some() => {
                r.lanes_into(x0, n, &mut lanes.r0, &mut lanes.spec);
                if has_map {
                    row.refl_occ.lanes_into(x0, &mut lanes.refl_occ[..n]);
                }
            }
            None if needs_r0 => lanes.r0.iter_mut().for_each(|c| c[..n].fill(0.0)),
            _ => {}
        }
        self.np = n;
        self.any_reflection = has_map;
        true
    }
}

/// Cache-line requests ahead of texel reads, where the CPU has them (every x86-64 CPU).
#[derive(Clone, Copy)]
struct Prefetch {
    #[cfg(target_arch = "x86_64")]
    sse: Option<pulp::core_arch::x86::Sse>,
}

impl Prefetch {
    fn new() -> Self {
        Prefetch {
            #[cfg(target_arch = "x86_64")]
            sse: pulp::core_arch::x86::Sse::try_new(),
        }
    }

    /// Requests the lines of the bilinear footprint whose top-left texel is `base` in `map`
    /// (a hint only: never a fault, whatever the index).
    #[inline(always)]
    fn footprint<T: Texel>(&self, map: &SphereMap<T>, base: i32) {
        let t = map.texels().as_ptr();
        let base = base as usize;
        let below = base + map.size();
        for i in [base, base + 1, below, below + 1] {
            self.line(t.wrapping_add(i));
        }
    }

    /// Requests the cache line holding `p` (a hint only: never a fault, whatever the address).
    #[inline(always)]
    fn line<T>(&self, p: *const T) {
        #[cfg(target_arch = "x86_64")]
        if let Some(sse) = self.sse {
            sse._mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p.cast());
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = p;
    }
}

/// The cache lines of the input streams' and the output's pixels of a chunk ahead,
/// requested a quarter at a time between the passes over the current chunk.
///
/// The passes over a chunk run mostly on data already in cache, and the CPU's own stream
/// prefetchers follow demand reads: left alone, the memory would idle during the passes and
/// the next chunk's reads would wait for it. Requested all at once, the lines stall the
/// passes instead (that measured no faster); a quarter between each pass measured ~6 %
/// faster for both terms, and the output's lines ~4 % more. With the diffuse term alone the
/// same requests measured ~5 % slower on one machine (AVX2) and 18–27 % faster on another
/// (AVX-512, slower memory for its speed), so they are always made; the reflection passes'
/// lines only where the pixels' reflection is read (BENCHMARKS.md).
struct StreamPrefetch {
    /// (start, floats) of each stream's pixels: at most one per input buffer, and the output.
    spans: [(*const f32, usize); 12],
    count: usize,
    /// The next line: its span and its offset there, in floats.
    span: usize,
    offset: usize,
    /// Lines per quarter.
    quarter: usize,
}

impl StreamPrefetch {
    /// Nothing to request.
    fn none() -> Self {
        StreamPrefetch { spans: [(std::ptr::null(), 0); 12], count: 0, span: 0, offset: 0, quarter: 0 }
    }

    /// The lines of pixels `x..x + n` of every stream of `row` (the reflection passes only
    /// if `reflection_read`, the coverage only if `alpha_apart`) and of the output row (`out_row`, `oc` channels a pixel), which
    /// the beauty copy writes first; past the row's end, the next row's, where rows are
    /// stored one after another.
    #[inline(always)]
    fn of(
        row: &RowInputs,
        (reflection_read, alpha_apart): (bool, bool),
        (out_row, oc): (&[f32], usize),
        x: usize,
        n: usize,
    ) -> Self {
        let [diffuse, diffuse_color] = row.diffuse.buffers();
        let reflection = row.reflection.filter(|_| reflection_read);
        let [reflection, reflection_color] = reflection.map_or([None, None], |r| r.buffers());
        let refl_occ = row.refl_occ.buffer().filter(|_| reflection_read);
        // A coverage read in place from the beauty's alpha has its lines requested with it.
        let alpha = row.alpha.buffer().filter(|_| alpha_apart);
        let streams = [
            Some(row.beauty),
            Some(row.normal),
            Some(row.modified),
            row.ids.buffer(),
            diffuse,
            diffuse_color,
            reflection,
            reflection_color,
            row.ao.buffer(),
            refl_occ,
            alpha,
        ];
        let output = (out_row.as_ptr().wrapping_add(x * oc), n * oc);
        let mut p = Self::none();
        let mut lines = 0;
        let spans = streams.iter().flatten().map(|c| c.span_hint(x, n)).chain([output]);
        for span in spans.filter(|&(_, floats)| worth_requesting(floats, n)) {
            lines += span.1.div_ceil(FLOATS_PER_LINE);
            p.spans[p.count] = span;
            p.count += 1;
        }
        p.quarter = lines.div_ceil(4);
        p
    }

    /// Requests the next quarter of the lines.
    #[inline(always)]
    fn issue_quarter(&mut self, prefetch: &Prefetch) {
        for _ in 0..self.quarter {
            let Some(&(start, len)) = self.spans[..self.count].get(self.span) else { return };
            prefetch.line(start.wrapping_add(self.offset));
            self.offset += FLOATS_PER_LINE;
            if self.offset >= len {
                (self.span, self.offset) = (self.span + 1, 0);
            }
        }
    }
}

/// f32 values per 64-byte cache line.
const FLOATS_PER_LINE: usize = 16;

/// Streams with more channels a pixel than this are left to the demand reads: the kernel
/// reads a few of a pixel's channels, and requesting every line of the pixels would cost in
/// proportion to the channels a buffer claims, not to the work (an id buffer of 2^30
/// channels on a 4×1 frame took 20 s to recomposite).
const PREFETCH_MAX_CHANNELS: usize = 8;

/// Whether a stream span of `floats` over `n` pixels is requested ahead.
#[inline(always)]
fn worth_requesting(floats: usize, n: usize) -> bool {
    floats <= n.saturating_mul(PREFETCH_MAX_CHANNELS)
}

/// How far ahead of the chunk being shaded the input streams are requested, in pixels.
const STREAM_AHEAD: usize = 2 * CHUNK;

/// Adds one reshaded pixel's counters to the row's per-id list.
#[inline(always)]
fn count_id(local_ids: &mut IdCounts, object: usize, counts: [usize; 4]) {
    match local_ids.last_mut() {
        Some((k, c)) if *k == object => {
            for (a, b) in c.iter_mut().zip(counts) {
                *a += b;
            }
        }
        _ => local_ids.push((object, counts)),
    }
}

/// Writes the runs of consecutive pixels of one object among `pending` into `runs`, as
/// (first lane, end lane, object); returns how many there are.
#[inline(always)]
fn find_runs(pending: &[Pending], runs: &mut [(usize, usize, usize); CHUNK]) -> usize {
    let mut n = 0;
    for (k, p) in pending.iter().enumerate().take(CHUNK) {
        if n > 0 && runs[n - 1].2 == p.object {
            runs[n - 1].1 = k + 1;
        } else {
            runs[n] = (k, k + 1, p.object);
            n += 1;
        }
    }
    n
}

/// Copies the beauty of pixels `x0..x1` of a row (`bc` channels) into `out_row` (`oc`
/// channels): RGB, then the beauty's further channels or 1.
#[inline(always)]
fn copy_beauty(beauty: &Channels, bc: usize, x0: usize, x1: usize, out_row: &mut [f32], oc: usize) {
    if oc == bc {
        out_row[x0 * oc..x1 * oc].copy_from_slice(beauty.pixels(x0, x1));
    } else {
        for x in x0..x1 {
            let i = beauty.pixel(x);
            let o = &mut out_row[x * oc..x * oc + oc];
            o[..3].copy_from_slice(&i[..3]);
            for c in 3..oc {
                o[c] = if c < bc { i[c] } else { 1.0 };
            }
        }
    }
}

/// Recomposites row `y` into `out_row` (`oc` channels per pixel); returns the row's
/// counters and the per-id counters.
///
/// The row is compiled for the widest vector unit of the CPU (found at run time); no
/// operation is fused or reordered, so every instruction set gives the same bytes.
fn recomposite_row(
    ctx: &RowContext,
    scratch: &mut Scratch,
    y: usize,
    out_row: &mut [f32],
    oc: usize,
) -> (RowCounts, IdCounts) {
    struct Row<'c, 'a, 'f, 'o, 's> {
        ctx: &'c RowContext<'a, 'f>,
        scratch: &'s mut Scratch,
        y: usize,
        out_row: &'o mut [f32],
        oc: usize,
    }
    impl pulp::WithSimd for Row<'_, '_, '_, '_, '_> {
        type Output = (RowCounts, IdCounts);
        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, _: S) -> Self::Output {
            row_kernel(self.ctx, self.scratch, self.y, self.out_row, self.oc)
        }
    }
    pulp::Arch::new().dispatch(Row { ctx, scratch, y, out_row, oc })
}

/// [`recomposite_row`]'s body. Per chunk of [`CHUNK`] pixels: the beauty is copied out; one
/// pass classifies every pixel and finishes those that are not reshaded (a chunk whose
/// pixels are all reshaded with one object's environments skips it and fills its lanes
/// straight from the rows, see [`Batch::fill_uniform`]); the reshaded ones then go through
/// normal decoding, reflected directions and map footprints in lanes, the texel reads, and
/// the shading. Every pixel's arithmetic is that of the per-pixel
/// formulas whatever the chunking, so the output depends on neither the chunking nor the
/// thread count (rows are independent).
#[inline(always)]
fn row_kernel(
    ctx: &RowContext,
    scratch: &mut Scratch,
    y: usize,
    out_row: &mut [f32],
    oc: usize,
) -> (RowCounts, IdCounts) {
    let RowContext {
        frame,
        modified,
        envs,
        objects,
        params,
        decoder,
        views,
        reshades_reflection,
        alpha_apart,
        transport,
    } = *ctx;
    let mut local = RowCounts::default();
    let mut local_ids: IdCounts = Vec::new();
    let row = RowInputs {
        beauty: Channels::of(&frame.beauty, y),
        normal: Channels::of(&frame.normal, y),
        modified: Channels::of(modified, y),
        ids: frame.id_row(y),
        diffuse: frame.diffuse.row(y),
        reflection: frame.reflection.as_ref().map(|r| r.row(y)),
        ao: WeightRow::of(&frame.ao, y),
        // The occlusion pass is read (and its lines requested ahead) only by the forms that use it.
        refl_occ: WeightRow::of(
            &frame.reflection_occlusion.filter(|_| params.reflection_occlusion.reads_occlusion()),
            y,
        ),
        alpha: WeightRow::of_channel(&frame.alpha, y, frame.alpha_channel),
    };
    let RowInputs { beauty, normal, modified, ids, diffuse, reflection, ao, refl_occ, alpha } = &row;
    let bc = frame.beauty.channels();
    let conf = params.confidence;
    let cos_epsilon = params.epsilon.min(std::f32::consts::PI).cos();
    let width = frame.width();
    let rotation = decoder.rotation();
    let r0_at = |x: usize| reflection.as_ref().map_or(Vec3::ZERO, |r| r.total(x));
    // Whether R0 enters a pixel's result when its reflection is not reshaded.
    let needs_r0 = params.k_reflection != 1.0 || matches!(params.composition, Composition::Gamma(_));
    // Whether R0 and S are read at every reshaded pixel (the transport reads them).
    let reads_r0 = needs_r0 || transport.is_some();
    // Whether R(r), at the rendered direction, is looked up too.
    let reads_rendered_direction = params.reflection_occlusion.reads_rendered_direction();

    let mut cached: Option<(u32, Option<usize>)> = None;
    let Scratch { batches, nd_values } = scratch;
    let prefetch = Prefetch::new();
    let chunks = width.div_ceil(CHUNK);
    // The reflection passes are read where some pixel's reflection is reshaded, or where R0
    // enters every result.
    let reflection_read = reshades_reflection || needs_r0;
    let mut ahead = StreamPrefetch::none();
    // Chunk c is classified and located while chunk c − 1 is shaded: the cache lines of a
    // chunk's texels are requested a whole chunk of work before they are read.
    for c in 0..=chunks {
        if c < chunks {
            let (x0, x1) = (c * CHUNK, ((c + 1) * CHUNK).min(width));
            // The beauty goes out first, a chunk at a time so that its lines are still in
            // cache when the chunk's recomposited pixels overwrite it.
            copy_beauty(beauty, bc, x0, x1, out_row, oc);
            let read = (reflection_read, alpha_apart);
            ahead = StreamPrefetch::of(&row, read, (out_row, oc), x0 + STREAM_AHEAD, CHUNK);
            ahead.issue_quarter(&prefetch);
            let batch = &mut batches[c % 2];
            // Pass 1, inside an edited object: every pixel of the chunk is reshaded.
            let uniform = ids.uniform(x0, x1 - x0).and_then(|id| env_of(envs, &mut cached, id));
            let filled = uniform.is_some_and(|object| {
                batch.fill_uniform(&row, x0, x1 - x0, object, &objects[object], params.min_normal_length, reads_r0)
            });
            let Batch { lanes, pending, np, any_reflection, runs, n_runs } = batch;
            let lanes = &mut **lanes;
            if filled {
                local.recomposited += *np;
                local.reshaded += *np;
            } else {
                *np = 0;
                *any_reflection = false;
            }
            // Pass 1 otherwise: classify; finish every recomposited pixel that is not reshaded.
            if !filled {
                for x in x0..x1 {
                    let Some(id) = ids.at(x) else { continue };
                    let env_index = env_of(envs, &mut cached, id);
                    let (n_raw, m_raw) = (normal.xyz(x), modified.xyz(x));
                    let edited = n_raw != m_raw;
                    let Some(env_index) = env_index else {
                        if edited && decoder.length_squared(n_raw).is_ok() {
                            local.edited_without_environment += 1;
                        }
                        continue;
                    };
                    let Ok(n_len2) = decoder.length_squared(n_raw) else { continue };
                    let d0 = diffuse.total(x);
                    if !d0.is_finite() {
                        local.masked += 1;
                        continue;
                    }
                    local.recomposited += 1;
                    if edited {
                        let n_len = n_len2.sqrt();
                        if n_len < params.min_normal_length {
                            local.edge_pixels_kept += 1;
                        } else if let Ok(m_len2) = decoder.length_squared(m_raw) {
                            local.reshaded += 1;
                            let k = *np;
                            pending[k] = Pending { x, object: env_index };
                            let rho = diffuse.color(x);
                            for c in 0..3 {
                                (lanes.d0[c][k], lanes.rho[c][k]) = (d0[c], rho[c]);
                            }
                            lanes.ao[k] = ao.at(x);
                            for c in 0..3 {
                                (lanes.n[c][k], lanes.m[c][k]) = (n_raw[c], m_raw[c]);
                            }
                            (lanes.n_len[k], lanes.m_len2[k], lanes.px[k]) = (n_len, m_len2, x as f32);
                            let t = &objects[env_index];
                            for (lane, &i) in lanes.beauty.iter_mut().zip(beauty.xyz(x)) {
                                lane[k] = i;
                            }
                            lanes.alpha[k] = alpha.at(x);
                            // The reflection passes are read only where the result needs them.
                            let has_map = t.reflection.is_some() && reflection.is_some();
                            lanes.has_map[k] = has_map;
                            match &reflection {
                                Some(r) if has_map || transport.is_some() || t.specular_curve.is_some() => {
                                    let (r0, spec) = (r.total(x), r.color(x));
                                    for c in 0..3 {
                                        (lanes.r0[c][k], lanes.spec[c][k]) = (r0[c], spec[c]);
                                    }
                                    lanes.refl_occ[k] = refl_occ.at(x);
                                }
                                _ if needs_r0 => {
                                    let r0 = r0_at(x);
                                    for c in 0..3 {
                                        lanes.r0[c][k] = r0[c];
                                    }
                                }
                                _ => {}
                            }
                            *any_reflection |= has_map;
                            *np += 1;
                            continue;
                        } else {
                            local.invalid_modified_normal += 1;
                        }
                    }
                    let i = beauty.xyz(x);
                    let result = compose(params, Vec3::from_slice(i), alpha.at(x), d0, d0, None, || r0_at(x));
                    if result.is_finite() {
                        out_row[x * oc..x * oc + 3].copy_from_slice(&result.to_array());
                    } else {
                        // Only reachable with a non-finite beauty or reflection pass: keep the pixel.
                        local.recomposited -= 1;
                        local.masked += 1;
                    }
                }
            }
            ahead.issue_quarter(&prefetch);
            // A chunk filled whole from one object is one run, without a scan.
            *n_runs = match uniform.filter(|_| filled) {
                Some(object) => {
                    runs[0] = (0, *np, object);
                    1
                }
                None => find_runs(&pending[..*np], runs),
            };
            if *np > 0 {
                // Pass 2: decoding, reflected directions, ν and footprints, in lanes.
                lanes.decode(*np, rotation);
                let curves = runs[..*n_runs]
                    .iter()
                    .any(|r| objects[r.2].diffuse_curve.is_some() || objects[r.2].specular_curve.is_some());
                if *any_reflection || curves {
                    views.lanes_into(y, &lanes.px, *np, &mut lanes.v);
                    lanes.view_cosines(*np);
                }
                if *any_reflection {
                    lanes.reflect(*np, params.epsilon, cos_epsilon);
                }
                // The footprints, one run of pixels of one object at a time; the cache lines
                // of the reflection footprints are asked for at once. The normal-distance
                // maps (NORMAL_DISTANCE_MAP_SIZE² texels a face) stay in cache.
                for &(k0, k1, o) in &runs[..*n_runs] {
                    let t = &objects[o];
                    lanes.normal_distance.locate(&lanes.m, k0, k1, t.normal_distance_grid);
                    if let (Some(map), true) = (t.reflection, *any_reflection) {
                        lanes.reflection.locate(&lanes.v, k0, k1, t.reflection_grid);
                        for &base in &lanes.reflection.base[k0..k1] {
                            prefetch.footprint(map, base);
                        }
                        if reads_rendered_direction {
                            lanes.rendered_reflection.locate(&lanes.r_dir, k0, k1, t.reflection_grid);
                            for &base in &lanes.rendered_reflection.base[k0..k1] {
                                prefetch.footprint(map, base);
                            }
                        }
                    }
                }
            }
        }
        if c >= 1 {
            let Batch { lanes, pending, np, any_reflection, runs, n_runs } = &mut batches[(c - 1) % 2];
            let runs = &runs[..*n_runs];
            let (lanes, np, any_reflection) = (&mut **lanes, *np, *any_reflection);
            // Passes 3 and 4, one run of pixels of one object at a time: the normal-distance
            // texels, the diffuse term in lanes, the reflection texels.
            for &(k0, k1, o) in runs {
                let t = &objects[o];
                if let Some(nd) = t.normal_distance {
                    for k in k0..k1 {
                        nd_values[k] = nd.sample_footprint(lanes.normal_distance.get(k));
                    }
                }
                let nd = t.normal_distance.map(|_| &**nd_values);
                lanes.diffuse(k0, k1, t.diffuse, nd, conf.diffuse, params.diffuse_occlusion);
                if let (Some(map), true) = (t.reflection, any_reflection) {
                    for k in k0..k1 {
                        let v = map.sample_footprint(lanes.reflection.get(k));
                        for c in 0..4 {
                            lanes.r_env[c][k] = v[c];
                        }
                    }
                    if reads_rendered_direction {
                        for k in k0..k1 {
                            let v = map.sample_footprint(lanes.rendered_reflection.get(k));
                            for c in 0..3 {
                                lanes.r_env_rendered[c][k] = v[c];
                            }
                        }
                    }
                }
            }
            ahead.issue_quarter(&prefetch);
            // Pass 5: the reflection term and composition, in lanes where the composition
            // is linear.
            for &(k0, k1, object) in runs {
                let counts = lanes.shade_reflection(
                    k0,
                    k1,
                    conf.reflection,
                    params.reflection_occlusion,
                    1.0 - params.residual_share,
                );
                count_id(&mut local_ids, object, counts);
            }
            if let Some(t) = transport {
                lanes.transport(np, &pending[..np], y, t);
            }
            for &(k0, k1, object) in runs {
                let t = &objects[object];
                let specular = t.specular_curve.filter(|_| frame.reflection.is_some());
                if t.diffuse_curve.is_some() || specular.is_some() {
                    lanes.scale_colours(k0, k1, specular, t.diffuse_curve);
                }
            }
            match params.composition {
                Composition::Linear => lanes.compose_linear(np, params.k_diffuse, params.k_reflection),
                Composition::Gamma(_) => {
                    for k in 0..np {
                        let lane = |a: &[[f32; CHUNK]; 3]| Vec3::new(a[0][k], a[1][k], a[2][k]);
                        let r_pair = lanes.blend_r[k].then(|| (lane(&lanes.r0), lane(&lanes.r_tilde)));
                        let result = compose(
                            params,
                            lane(&lanes.beauty),
                            lanes.alpha[k],
                            lane(&lanes.d0),
                            lane(&lanes.d_tilde),
                            r_pair,
                            || lane(&lanes.r0),
                        );
                        for c in 0..3 {
                            lanes.out[c][k] = result[c];
                        }
                    }
                }
            }
            ahead.issue_quarter(&prefetch);
            for (k, p) in pending[..np].iter().enumerate() {
                let result = [lanes.out[0][k], lanes.out[1][k], lanes.out[2][k]];
                if result.iter().all(|v| v.is_finite()) {
                    out_row[p.x * oc..p.x * oc + 3].copy_from_slice(&result);
                } else {
                    local.recomposited -= 1;
                    local.masked += 1;
                }
            }
        }
    }
    (local, local_ids)
}

#[cfg(test)]
mod prefetch_tests {
    use super::*;

    #[test]
    fn many_channel_streams_are_not_requested_ahead() {
        assert!(worth_requesting(64 * 4, 64));
        assert!(worth_requesting(64 * PREFETCH_MAX_CHANNELS, 64));
        assert!(!worth_requesting(64 * (PREFETCH_MAX_CHANNELS + 1), 64));
        assert!(!worth_requesting(4 << 30, 4));
        assert!(worth_requesting(0, 0));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::camera::{Camera, Projection};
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
        let conf = params.confidence;
        let cos_epsilon = params.epsilon.min(std::f32::consts::PI).cos();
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
                            let c_d = env.normal_distance.as_ref().map_or(1.0, |nd| conf.diffuse.at(nd.sample(m)));
                            if c_d > 0.0 {
                                let rho = diffuse.color(x);
                                let (weight, scale) = match params.diffuse_occlusion {
                                    DiffuseOcclusion::AmbientOcclusion => (c_d * ao.at(x), rho),
                                    DiffuseOcclusion::FitVisibility => {
                                        let lit = env.diffuse.eval(n);
                                        let v = |c: usize| visible_colour(d0[c], rho[c], lit[c]);
                                        (c_d, Vec3::new(v(0), v(1), v(2)))
                                    }
                                };
                                let delta = env.diffuse.eval_difference(m, n) * scale;
                                d_tilde = d0 + weight * ((d0 + delta).max(Vec3::ZERO) - d0);
                            }
                            if let (Some(renv), Some(rrow)) = (&env.reflection, &reflection) {
                                let v = views.at(x, y);
                                let (r, r_new) = (reflect_view(n, v), reflect_view(m, v));
                                let nu = misalignment(r, r_new, params.epsilon, cos_epsilon);
                                let (r_env, dist) = renv.sample_with_distance(r_new);
                                let c_r = conf.reflection.at(dist);
                                let r0 = rrow.total(x);
                                let (blend, r_tilde) = match params.reflection_occlusion {
                                    ReflectionOcclusion::Blend => {
                                        let blend = nu * c_r * refl_occ.at(x);
                                        (blend, r0 + blend * (rrow.color(x) * r_env - r0))
                                    }
                                    ReflectionOcclusion::Ignore => {
                                        let blend = nu * c_r;
                                        (blend, r0 + blend * (rrow.color(x) * r_env - r0))
                                    }
                                    ReflectionOcclusion::Residual
                                    | ReflectionOcclusion::ResidualFit
                                    | ReflectionOcclusion::ResidualVisible => {
                                        let blend = c_r;
                                        let rendered = renv.sample_with_distance(r).0;
                                        let looked_up = rrow.color(x) * rendered;
                                        let visible = match params.reflection_occlusion {
                                            ReflectionOcclusion::ResidualVisible => Vec3::splat(refl_occ.at(x)),
                                            ReflectionOcclusion::ResidualFit => Vec3::new(
                                                reflection_fit_visibility(r0.x, looked_up.x),
                                                reflection_fit_visibility(r0.y, looked_up.y),
                                                reflection_fit_visibility(r0.z, looked_up.z),
                                            ),
                                            _ => Vec3::ONE,
                                        };
                                        let change = visible * (rrow.color(x) * (r_env - rendered));
                                        let dropped = (1.0 - params.residual_share) * (r0 - looked_up);
                                        (blend, (r0 + blend * (change - dropped)).max(Vec3::ZERO))
                                    }
                                };
                                if blend > 0.0 {
                                    r_pair = Some((r0, r_tilde));
                                }
                            }
                            let change = transported.as_ref().and_then(|t| t.at(x, y));
                            if let (Some(change), Some(rrow)) = (change, &reflection) {
                                let r0 = rrow.total(x);
                                r_pair = Some((r0, (r0 + rrow.color(x) * Vec3::from_array(change)).max(Vec3::ZERO)));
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

    fn reflection_env(rng: &mut Rng, size: usize) -> ReflectionEnvironment {
        let g = MapGeometry::new(size).unwrap();
        let map =
            SphereMap::from_texels(g, (0..g.len()).map(|_| Vec3::new(rng.unit(), rng.unit(), rng.unit())).collect());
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
    /// reflection map; 4: with both, of another size, and colour curves); ids 5
    /// and 0 are not.
    fn environments(rng: &mut Rng) -> Environments {
        let objects = (1..=4)
            .map(|id| {
                let coeffs =
                    (0..9).map(|_| [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)]).collect();
                let mut o = ObjectEnvironment::diffuse_only(
                    id as f32,
                    ShRgb::from_coeffs(2, coeffs).unwrap(),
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
                            let report =
                                recomposite(&f, &p.modified.view(), &envs, params, &mut got.view_mut()).unwrap();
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
        for params in [
            RecompositeParams::default(),
            RecompositeParams { k_diffuse: 0.0, k_reflection: 0.0, ..Default::default() },
        ] {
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
        let run = |envs: &Environments| {
            transport(&f, &p.modified.view(), envs, &options, &f.normal_decoder(), &f.view_vectors())
        };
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
}
