//! Relighting: the reconstructed environments edited — turned, made rougher, tinted — and
//! every pixel of their objects reshaded with them (thesis 4.3's manipulations, applied to
//! the environments chapter 5 reconstructs from a render instead of to a MatCap's).
//!
//! With D, R an object's reconstructed environments, the edited ones are
//!
//! ```text
//! D'(d) = D(M⁻¹·d)        R'(d) = (R ∗ G_Δν)(M⁻¹·d)
//! ```
//!
//! M the rotation of the lighting ([`LightingEdit::rotation`]: the environment turns by M)
//! and G_Δν a spherical Gaussian of variance Δν rad² (rougher; the blur of
//! [`crate::core::matcap::unwarp::blur`]). A pixel of rendered normal n and (edited, or the
//! same) normal ñ is then recomposited as an edited pixel of [`super::recomposite`] is, the
//! change read between the rendered state and the edited one, and the terms tinted:
//!
//! ```text
//! D~ = tD · (D0 + cD · (max(min(0, D0), D0 + ρ·V·(D'(ñ) − D(n))) − D0))   V = min(1, L0 / D(n))
//! R~ = tR · max(0, R0 + cR · (V·S·(R'(r~) − R(r)) − (1 − κ)·(R0 − S·R(r))))   V = min(1, R0 / (S·R(r)))
//! ```
//!
//! The tints tD, tR multiply the whole of each term, what the environments model and what
//! they do not (shadows, indirect light, nearby geometry): recolouring a light recolours
//! everything it lit.
//!
//! (the default forms; `DiffuseOcclusion::AmbientOcclusion` and the other residual forms of
//! reflection occlusion are honoured the same way), then the Fresnel gains where ñ ≠ n, and
//! the composition of [`super::recomposite`]. cD and cR are the confidences at the looked-up
//! directions M⁻¹·ñ and M⁻¹·r~: turning the lighting brings directions the object never
//! showed toward its pixels, and there the shading stays as rendered instead of showing
//! hole-filled guesses. What the passes hold that the maps do not (nearby geometry, cast
//! shadows, detail finer than the map) stays where it was rendered: a turned sun moves the
//! object's shading and highlights, not the shadows it casts or receives.
//!
//! Every pixel of a reconstructed id is reshaded, edited or not. An object without a
//! reflection map keeps its rendered reflection (tinted). The thesis'
//! `Blend` and `Ignore` forms of reflection occlusion weigh the change by the misalignment
//! of r and r~, which is 0 at an unedited pixel, so relighting refuses them. The reflection
//! transport (reading an edited reflection off the rendered image) is not used: the image
//! does not show the turned lighting. With an identity edit, [`relight`] is
//! [`super::recomposite::recomposite`].

use super::camera::{reflect_view, ViewVectors};
use super::environments::{Environments, ObjectEnvironment};
use super::error::{Error, Result};
use super::frame::{Channels, FrameInputs, NormalDecoder, ShadingRow, WeightRow};
use super::image::{ImageView, ImageViewMut};
use super::matcap::unwarp::blur;
use super::recomposite::{
    bump_loss, compose, directional_change_rgb, horizon_gain, recomposite, reflection_fit_visibility, visible_colour,
    DiffuseOcclusion, IdFallback, LightLanes, RecompositeParams, RecompositeReport, ReflectionOcclusion,
};
use super::reflection::SphereMap;
use glam::{Quat, Vec3};
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};

/// An edit of the reconstructed lighting, the same for every object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LightingEdit {
    /// Turns the lighting, in the environments' (camera) space: the edited environment in
    /// direction d is the reconstructed one in direction `rotation⁻¹·d`.
    pub rotation: Quat,
    /// Variance (rad²) added to the reflection's lobe: the maps are blurred by a spherical
    /// Gaussian of that variance. 0 keeps them; a shinier look is not offered (sharpening
    /// a map raises its noise, as the thesis found for MatCaps).
    pub rougher: f32,
    /// Colour multiplying the diffuse term (a coloured gain on the diffuse light).
    pub diffuse_tint: Vec3,
    /// Colour multiplying the reflection term.
    pub reflection_tint: Vec3,
}

impl Default for LightingEdit {
    fn default() -> Self {
        LightingEdit { rotation: Quat::IDENTITY, rougher: 0.0, diffuse_tint: Vec3::ONE, reflection_tint: Vec3::ONE }
    }
}

impl LightingEdit {
    /// Whether the edit leaves the lighting as reconstructed.
    pub fn is_identity(&self) -> bool {
        self.rotation == Quat::IDENTITY
            && self.rougher == 0.0
            && self.diffuse_tint == Vec3::ONE
            && self.reflection_tint == Vec3::ONE
    }

    pub fn validate(&self) -> Result<()> {
        let q = self.rotation;
        if !(q.is_finite() && (q.length() - 1.0).abs() < 1e-3) {
            return Err(Error::invalid_parameter("rotation", format!("{q:?} is not a unit quaternion")));
        }
        if !(self.rougher.is_finite() && self.rougher >= 0.0) {
            return Err(Error::invalid_parameter(
                "rougher",
                format!("the added variance must be finite and ≥ 0 rad², got {}", self.rougher),
            ));
        }
        for (name, t) in [("diffuse_tint", self.diffuse_tint), ("reflection_tint", self.reflection_tint)] {
            if !(t.is_finite() && t.min_element() >= 0.0) {
                return Err(Error::invalid_parameter(name, format!("{t} must be finite and ≥ 0 per channel")));
            }
        }
        Ok(())
    }
}

/// The edited environments of one [`Environments`]: what [`relight`] looks up, prepared once
/// per edit (the blur is the costly part; a host caches this across frames of one edit).
#[derive(Debug, Clone)]
pub struct EditedLighting {
    edit: LightingEdit,
    /// `rotation⁻¹`, normalized.
    inverse: Quat,
    /// Per object, in the order of [`Environments::objects`]: its reflection map blurred by
    /// the edit's variance (`None` without a map, or when the edit adds none).
    blurred: Vec<Option<SphereMap<Vec3>>>,
    /// Per object, the same order: its directional light as recompositing reads it.
    lights: Vec<Option<LightLanes>>,
}

impl EditedLighting {
    /// Prepares `edit` for the objects of `envs`.
    pub fn new(envs: &Environments, edit: &LightingEdit) -> Result<EditedLighting> {
        edit.validate()?;
        let blurred = envs
            .objects()
            .iter()
            .map(|o| match (&o.reflection, edit.rougher > 0.0) {
                (Some(r), true) => {
                    let map = SphereMap::from_texels(*r.geometry(), r.values().collect())?;
                    blur(&map, edit.rougher).map(Some)
                }
                _ => Ok(None),
            })
            .collect::<Result<Vec<_>>>()?;
        let lights =
            envs.objects().iter().map(|o| o.sun.as_ref().map(|l| LightLanes::of(l, o.diffuse.order()))).collect();
        Ok(EditedLighting { edit: *edit, inverse: edit.rotation.normalize().inverse(), blurred, lights })
    }

    pub fn edit(&self) -> &LightingEdit {
        &self.edit
    }
}

/// Recomposites `frame` with the edited lighting `lighting` (prepared for `envs`) and the
/// modified normals `modified` (the frame's own normals for a relight alone) into `out`, as
/// [`recomposite`] does (same sizes, channels and report; `transported` is 0).
pub fn relight(
    frame: &FrameInputs,
    modified: &ImageView,
    envs: &Environments,
    lighting: &EditedLighting,
    params: &RecompositeParams,
    out: &mut ImageViewMut,
) -> Result<RecompositeReport> {
    if lighting.blurred.len() != envs.len() {
        return Err(Error::invalid_parameter(
            "lighting",
            format!("prepared for {} objects, the environments hold {}", lighting.blurred.len(), envs.len()),
        ));
    }
    if lighting.edit.is_identity() {
        return recomposite(frame, modified, envs, params, out);
    }
    if !params.reflection_occlusion.reads_rendered_direction() {
        return Err(Error::invalid_parameter(
            "reflection_occlusion",
            format!(
                "{:?} weighs the change by how far the normal turned, 0 where it did not: relighting needs a \
                 residual form (ResidualFit, the default, Residual or ResidualVisible)",
                params.reflection_occlusion
            ),
        ));
    }
    frame.validate()?;
    params.validate()?;
    frame.check_modified(modified)?;
    frame.check_covers("output", (out.width(), out.height()), out.channels(), 3)?;
    let counts: [AtomicUsize; 4] = Default::default();
    let per_id: Vec<[AtomicUsize; 3]> = envs.objects().iter().map(|_| Default::default()).collect();
    let (decoder, views) = (frame.normal_decoder(), frame.view_vectors());
    let ctx = Context { frame, modified, envs, lighting, params, decoder: &decoder, views: &views };
    out.par_rows_mut(|y, row| {
        let (row_counts, row_ids) = ctx.row(y, row);
        for (c, v) in counts.iter().zip(row_counts) {
            c.fetch_add(v, Relaxed);
        }
        for (k, v) in row_ids {
            for (c, v) in per_id[k].iter().zip(v) {
                c.fetch_add(v, Relaxed);
            }
        }
    });
    let [recomposited, masked, edge_pixels_kept, invalid_modified_normal] = counts.map(|c| c.into_inner());
    let per_id = envs
        .objects()
        .iter()
        .zip(per_id)
        .map(|(o, c)| {
            let [reshaded, diffuse_fallback, reflection_fallback] = c.map(|c| c.into_inner());
            let reflection_reshaded = if o.reflection.is_some() { reshaded } else { 0 };
            IdFallback { id: o.id, reshaded, diffuse_fallback, reflection_fallback, reflection_reshaded }
        })
        .collect::<Vec<_>>();
    Ok(RecompositeReport {
        recomposited,
        transported: 0,
        reshaded: per_id.iter().map(|p| p.reshaded).sum(),
        edited_without_environment: 0,
        invalid_modified_normal,
        masked,
        edge_pixels_kept,
        per_id,
    })
}

/// What every row of one [`relight`] call reads.
struct Context<'a, 'f> {
    frame: &'a FrameInputs<'f>,
    modified: &'a ImageView<'f>,
    envs: &'a Environments,
    lighting: &'a EditedLighting,
    params: &'a RecompositeParams,
    decoder: &'a NormalDecoder,
    views: &'a ViewVectors,
}

/// A row's counters: [recomposited, masked, edge pixels kept, invalid modified normals],
/// and per object index [reshaded, diffuse fallback, reflection fallback].
type RowCounts = ([usize; 4], Vec<(usize, [usize; 3])>);

/// What one pixel's shading reads of the rendered passes.
struct Rendered {
    d0: Vec3,
    rho: Vec3,
    ao: f32,
    /// The reflection occlusion αR (read by the residual-visible form).
    occlusion: f32,
    /// R0 and S, where the frame has reflection passes.
    reflection: Option<(Vec3, Vec3)>,
    view: Vec3,
}

impl Context<'_, '_> {
    fn row(&self, y: usize, out: &mut [f32]) -> RowCounts {
        let f = self.frame;
        let (oc, bc) = (out.len() / f.width(), f.beauty.channels());
        let beauty = Channels::of(&f.beauty, y);
        let (normal, modified) = (Channels::of(&f.normal, y), Channels::of(self.modified, y));
        let ids = f.id_row(y);
        let diffuse = f.diffuse.row(y);
        let reflection = f.reflection.as_ref().map(|r| r.row(y));
        let (ao, refl_occ) = (WeightRow::of(&f.ao, y), WeightRow::of(&f.reflection_occlusion, y));
        let alpha = WeightRow::of_channel(&f.alpha, y, f.alpha_channel);
        let (decoder, views) = (self.decoder, self.views);
        let mut counts = [0usize; 4];
        let mut per_id: Vec<(usize, [usize; 3])> = Vec::new();
        for x in 0..f.width() {
            let i = beauty.pixel(x);
            let o = &mut out[x * oc..(x + 1) * oc];
            o[..3].copy_from_slice(&i[..3]);
            for c in 3..oc {
                o[c] = if c < bc { i[c] } else { 1.0 };
            }
            let Some(k) = ids.at(x).and_then(|id| self.envs.index_of(id)) else { continue };
            let Ok((n, n_len)) = decoder.decode(normal.xyz(x)) else { continue };
            let d0 = diffuse.total(x);
            if !d0.is_finite() {
                counts[1] += 1;
                continue;
            }
            counts[0] += 1;
            if n_len < self.params.min_normal_length {
                counts[2] += 1;
                continue;
            }
            let m = match decoder.decode(modified.xyz(x)) {
                Ok((m, _)) => m,
                Err(_) => {
                    counts[3] += 1;
                    n
                }
            };
            let px = Rendered {
                d0,
                rho: diffuse.color(x),
                ao: ao.at(x),
                occlusion: refl_occ.at(x),
                reflection: reflection.as_ref().map(|r: &ShadingRow| (r.total(x), r.color(x))),
                view: views.at(x, y),
            };
            let (result, fallback) = self.shade(k, n, m, &px, Vec3::from_slice(&i[..3]), alpha.at(x));
            if result.is_finite() {
                o[..3].copy_from_slice(&result.to_array());
                match per_id.last_mut() {
                    Some((j, c)) if *j == k => add(c, fallback),
                    _ => per_id.push((k, fallback)),
                }
            } else {
                counts[0] -= 1;
                counts[1] += 1;
            }
        }
        (counts, per_id)
    }

    /// One pixel of object `k`: its output and [1, diffuse fell back, reflection fell back].
    fn shade(&self, k: usize, n: Vec3, m: Vec3, px: &Rendered, iv: Vec3, a: f32) -> (Vec3, [usize; 3]) {
        let env = &self.envs.objects()[k];
        let (edit, inverse, p) = (&self.lighting.edit, self.lighting.inverse, self.params);
        let light = self.lighting.lights[k].as_ref();
        let (mut d_tilde, c_d) = edited_diffuse(env, light, p, inverse * m, m, inverse * n, n, px);
        let mut c_r = 1.0;
        let mut r_pair = px.reflection.map(|(r0, _)| (r0, r0));
        if let (Some(renv), Some((r0, s))) = (&env.reflection, px.reflection) {
            let (r, r_new) = (reflect_view(n, px.view), reflect_view(m, px.view));
            let w = inverse * r_new;
            let dist = renv.distance(w);
            let turned = self.lighting.blurred[k].as_ref().map_or_else(|| renv.sample(w), |b| b.sample(w));
            c_r = p.confidence.reflection.at(dist);
            let rendered = renv.sample(r);
            let looked_up = s * rendered;
            let visible = match p.reflection_occlusion {
                ReflectionOcclusion::ResidualFit => Vec3::new(
                    reflection_fit_visibility(r0.x, looked_up.x),
                    reflection_fit_visibility(r0.y, looked_up.y),
                    reflection_fit_visibility(r0.z, looked_up.z),
                ),
                ReflectionOcclusion::ResidualVisible => Vec3::splat(px.occlusion),
                _ => Vec3::ONE,
            };
            let change = visible * (s * (turned - rendered));
            let dropped = (1.0 - p.residual_share) * (r0 - looked_up);
            r_pair = Some((r0, (r0 + c_r * (change - dropped)).max(Vec3::ZERO)));
            if p.bump_shadowing {
                // The edited reflected ray below the rendered surface meets the surface.
                let gain = horizon_gain(n.dot(r), n.dot(r_new));
                if gain != 1.0 {
                    r_pair = r_pair.map(|(r0, r_tilde)| (r0, gain * r_tilde));
                }
            }
        }
        if p.fresnel && m != n {
            let (mu_n, mu_m) = (n.dot(px.view), m.dot(px.view));
            if let (Some(curve), Some((r0, r_tilde))) = (env.specular_curve, r_pair) {
                r_pair = Some((r0, curve.gain(mu_n, mu_m) * r_tilde));
            }
            if let Some(curve) = env.diffuse_curve {
                d_tilde *= curve.gain(mu_n, mu_m);
            }
        }
        d_tilde *= edit.diffuse_tint;
        let r_pair = r_pair.map(|(r0, r_tilde)| (r0, edit.reflection_tint * r_tilde));
        let r0 = || px.reflection.map_or(Vec3::ZERO, |r| r.0);
        let result = compose(p, iv, a, px.d0, d_tilde, r_pair, r0);
        (result, [1, usize::from(c_d < 1.0), usize::from(env.reflection.is_some() && c_r < 1.0)])
    }
}

/// D~ and cD of a pixel of rendered normal `n` whose edited normal is `m`, and `w` turned
/// back by the lighting's rotation (the bump shadowing reads the angle between `m` and `n`,
/// which the lighting does not turn); `n_turned` is `n` turned back the same way. An object
/// with a directional light turns it with the SH ([`directional_change_rgb`], its lobe at `w` and
/// the rendered surface's plane against the turned light); its cast shadows stay.
#[allow(clippy::too_many_arguments)]
fn edited_diffuse(
    env: &ObjectEnvironment,
    light: Option<&LightLanes>,
    p: &RecompositeParams,
    w: Vec3,
    m: Vec3,
    n_turned: Vec3,
    n: Vec3,
    px: &Rendered,
) -> (Vec3, f32) {
    let c_d = env.normal_distance.as_ref().map_or(1.0, |nd| p.confidence.diffuse.at(nd.sample(w)));
    if c_d <= 0.0 {
        return (px.d0, c_d);
    }
    if let (Some(light), DiffuseOcclusion::FitVisibility) = (light, p.diffuse_occlusion) {
        let lobes = light.lobes_of(
            light.dot(n.to_array()),
            light.dot(n_turned.to_array()),
            light.dot(w.to_array()),
            p.bump_shadowing,
        );
        let (lit_w, lit_n) = (env.diffuse.eval(w), env.diffuse.eval(n));
        let keep = if p.bump_shadowing { 1.0 - bump_loss(m, n) } else { 1.0 };
        let delta = directional_change_rgb(light, px.d0, px.rho, lit_w, lit_n, lobes, keep);
        return (px.d0 + c_d * ((px.d0 + delta).max(px.d0.min(Vec3::ZERO)) - px.d0), c_d);
    }
    let lit = env.diffuse.eval(n);
    let (weight, scale) = match p.diffuse_occlusion {
        DiffuseOcclusion::AmbientOcclusion => (c_d * px.ao, px.rho),
        DiffuseOcclusion::FitVisibility => {
            let v = |c: usize| visible_colour(px.d0[c], px.rho[c], lit[c]);
            (c_d, Vec3::new(v(0), v(1), v(2)))
        }
    };
    let at_w = env.diffuse.eval(w);
    let lost = if p.bump_shadowing { bump_loss(m, n) * at_w } else { Vec3::ZERO };
    let delta = (at_w - lit - lost) * scale;
    // Not below 0, nor below D0 where the passes hold it negative: an unchanged pixel stays
    // as rendered.
    (px.d0 + weight * ((px.d0 + delta).max(px.d0.min(Vec3::ZERO)) - px.d0), c_d)
}

fn add(c: &mut [usize; 3], v: [usize; 3]) {
    for (a, b) in c.iter_mut().zip(v) {
        *a += b;
    }
}
