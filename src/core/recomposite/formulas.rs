//! The per-pixel formulas of recompositing that the lanes and the reference both follow.

use super::*;
use crate::core::diffuse::sun::DirectionalLight;

/// V of [`ReflectionOcclusion::ResidualFit`] for one channel: `min(1, R0 / (S·R(r)))` with
/// `looked_up` = S·R(r), not below 0; 1 where the lookup is not positive.
#[inline(always)]
pub(crate) fn reflection_fit_visibility(r0: f32, looked_up: f32) -> f32 {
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

/// `1 − c` of [`RecompositeParams::bump_shadowing`] for unit normals `m` (edited) and `n`
/// (rendered): `|m − n|²/4`, which is `(1 − m·n)/2` and exactly 0 where `m = n`.
///
/// [`RecompositeParams::bump_shadowing`]: super::RecompositeParams::bump_shadowing
#[inline(always)]
pub(crate) fn bump_loss(m: Vec3, n: Vec3) -> f32 {
    0.25 * (m - n).length_squared()
}

/// Half-width, in cosine to the rendered surface's tangent plane, of the reflection lobe
/// [`horizon_gain`] assumes (about 3°).
pub const HORIZON_WIDTH: f32 = 0.05;

/// The share of a reflection lobe about a direction at cosine `c` to the rendered surface's
/// normal that lies above the surface's tangent plane: `clamp(c / HORIZON_WIDTH + 1/2, 0, 1)`.
#[inline(always)]
fn above_horizon(c: f32) -> f32 {
    (c / HORIZON_WIDTH + 0.5).clamp(0.0, 1.0)
}

/// The reflection's side of [`RecompositeParams::bump_shadowing`]: a reflected ray below the
/// rendered surface's tangent plane meets the surface, not the environment. `n_dot_r` and
/// `n_dot_r_new` are the cosines of the rendered and edited reflected directions to the
/// rendered normal; R~ is scaled by `min(1, f(n·r~) / f(n·r))` with f [`above_horizon`] (the
/// rendered R0 already lost `f(n·r)`), and left alone where the rendered lobe was itself
/// mostly below (`f(n·r) ≤ 0.05`). Exactly 1 where r~ = r.
#[inline(always)]
pub(crate) fn horizon_gain(n_dot_r: f32, n_dot_r_new: f32) -> f32 {
    let (before, after) = (above_horizon(n_dot_r), above_horizon(n_dot_r_new));
    if before > 0.05 && after < before {
        after / before
    } else {
        1.0
    }
}

/// A directional light as recompositing reads it: direction, colour and the weights of its
/// band limit ([`DirectionalLight::band_limit_weights`] of the object's SH order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LightLanes {
    pub direction: Vec3,
    pub colour: [f32; 3],
    pub weights: [f32; crate::core::sh::MAX_ORDER + 1],
}

impl LightLanes {
    pub(crate) fn of(light: &DirectionalLight, order: usize) -> Self {
        LightLanes {
            direction: light.direction,
            colour: light.colour,
            weights: DirectionalLight::band_limit_weights(order),
        }
    }

    /// `(max(0, n·s), lobe at m, Z(n·s), Z(m·s))` for unit normals `n` (rendered) and `m`
    /// (edited): with `bump_shadowing` the edited normal gets no direct light where the
    /// rendered surface faces away from it (`n·s ≤ 0`: the surface's own plane blocks it).
    #[inline(always)]
    pub(crate) fn lobes(&self, n: [f32; 3], m: [f32; 3], bump_shadowing: bool) -> [f32; 4] {
        let t_n = self.dot(n);
        self.lobes_of(t_n, t_n, self.dot(m), bump_shadowing)
    }

    /// `n·s` for a unit `n`.
    #[inline(always)]
    pub(crate) fn dot(&self, n: [f32; 3]) -> f32 {
        let s = self.direction;
        n[0] * s.x + n[1] * s.y + n[2] * s.z
    }

    /// [`Self::lobes`] from the cosines: `t_n` of the rendered normal, `t_plane` of the rendered
    /// surface's normal with the light that reaches the edited one (the same light unless it
    /// was turned), `t_m` of the edited normal.
    #[inline(always)]
    pub(crate) fn lobes_of(&self, t_n: f32, t_plane: f32, t_m: f32, bump_shadowing: bool) -> [f32; 4] {
        let lobe_n = if t_n > 0.0 { t_n } else { 0.0 };
        let lobe_m = if t_m > 0.0 && (t_plane > 0.0 || !bump_shadowing) { t_m } else { 0.0 };
        [
            lobe_n,
            lobe_m,
            DirectionalLight::band_limit(&self.weights, t_n),
            DirectionalLight::band_limit(&self.weights, t_m),
        ]
    }
}

/// `v` clamped to [0, 1], NaN to 0.
#[inline(always)]
fn unit_interval(v: f32) -> f32 {
    if v > 0.0 {
        if v < 1.0 {
            v
        } else {
            1.0
        }
    } else {
        0.0
    }
}

/// `D~ − D0` of one channel of an object with a directional light, before the confidence
/// blend (docs/occlusion.md, "Directional light"). The model splits the SH `lit_*` of the whole
/// light into sky `lit − a·Z(·)` and the light's sharp lobe `a·max(0, ·)`; the pixel's own
/// light `L0 = D0/ρ` says how much of each reaches it: the directional light's visibility
/// `v = (L0 − sky(n)) / lobe(n)` (0 in its cast shadow; 1 where the rendered normal faces
/// away from the light, which says nothing of it), the sky's `V = (L0 − v·lobe(n)) /
/// sky(n)`, both in [0, 1] (computed premultiplied by ρ: no division by it). Then
/// `D~ − D0 = ρ·(V·(keep·sky(m) − sky(n)) + v·a·(lobe(m) − lobe(n)))` with `keep` the bump
/// shadowing's `c` (1 without it).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn directional_change(
    d0: f32,
    rho: f32,
    lit_m: f32,
    lit_n: f32,
    colour: f32,
    lobes: [f32; 4],
    keep: f32,
) -> f32 {
    let [lobe_n, lobe_m, z_n, z_m] = lobes;
    let sky_n = rho * (lit_n - colour * z_n);
    let sky_m = rho * (lit_m - colour * z_m);
    let direct_n = rho * colour * lobe_n;
    let v = if direct_n > 0.0 { unit_interval((d0 - sky_n) / direct_n) } else { 1.0 };
    let v_sky = if sky_n > 0.0 { unit_interval((d0 - v * direct_n) / sky_n) } else { 1.0 };
    v_sky * (keep * sky_m - sky_n) + v * (rho * colour * lobe_m - direct_n)
}

/// [`directional_change`] of the three channels: `lit_m`, `lit_n` the SH of the whole light at
/// the edited and the rendered normal.
#[inline(always)]
pub(crate) fn directional_change_rgb(
    light: &LightLanes,
    d0: Vec3,
    rho: Vec3,
    lit_m: Vec3,
    lit_n: Vec3,
    lobes: [f32; 4],
    keep: f32,
) -> Vec3 {
    Vec3::from_array(std::array::from_fn(|c| {
        directional_change(d0[c], rho[c], lit_m[c], lit_n[c], light.colour[c], lobes, keep)
    }))
}

/// ρ·V of [`DiffuseOcclusion::FitVisibility`] for one channel: `min(ρ, D0 / D(n))` (D0 = ρ·L0,
/// so `D0 / D(n) = ρ·L0 / D(n)`), not below 0; ρ where the fit is not positive.
#[inline(always)]
pub(crate) fn visible_colour(d0: f32, rho: f32, lit: f32) -> f32 {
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
pub(crate) fn misalignment(r: Vec3, r_new: Vec3, epsilon: f32, cos_epsilon: f32) -> f32 {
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
pub(crate) fn light_floor(beauty: f32, changed: f32) -> f32 {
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
pub(crate) fn compose(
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
