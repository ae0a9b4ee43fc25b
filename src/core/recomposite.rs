//! Recompositing (thesis 5.2): reshade an edited normal buffer and recombine it with the
//! rendered passes, per pixel, in parallel.
//!
//! With D the reconstructed diffuse environment of the pixel's id, ρ the diffuse colour
//! (1 when the renderer gave none), αD the ambient occlusion and α the coverage:
//!
//! ```text
//! D~ = D0 + αD · (max(0, D0 + ρ·(D(ñ) − D(n))) − D0)        Eq. 5.3, rearranged
//! R~ = R0                                                    (reflection: unchanged)
//! out = I + α · ((kD·D~ − D0) + (kR·R~ − R0))                linear (delta) form
//! out = α · max(0, kD·D~ + kR·R~)^(1/γ) + (1 − α) · I         the thesis' Eq. 5.5
//! ```
//!
//! Eq. 5.3 is written `αD·max(0, D0 − D(n) + D(ñ)) + (1 − αD)·D0`; the form above is the
//! same function evaluated so that ñ = n gives D~ = D0 *exactly* in floating point, and
//! with kD = kR = 1 the delta form then returns I bit for bit. The delta form keeps every
//! component the passes do not carry (emission, transmission, a denoised beauty).
//!
//! Only pixels of reconstructed ids are touched; every other pixel (background, masked
//! pixels, ids not asked for) is copied from the beauty unchanged.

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

/// Parameters of [`recomposite`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecompositeParams {
    /// Gain kD on the diffuse term (1 = as rendered).
    pub k_diffuse: f32,
    /// Gain kR on the reflection term (1 = as rendered).
    pub k_reflection: f32,
    pub composition: Composition,
}

impl Default for RecompositeParams {
    fn default() -> Self {
        RecompositeParams { k_diffuse: 1.0, k_reflection: 1.0, composition: Composition::Linear }
    }
}

impl RecompositeParams {
    pub fn validate(&self) -> Result<()> {
        for (name, k) in [("k_diffuse", self.k_diffuse), ("k_reflection", self.k_reflection)] {
            if !k.is_finite() || k < 0.0 {
                return Err(Error::invalid_parameter(name, format!("{k} must be finite and ≥ 0")));
            }
        }
        if let Composition::Gamma(g) = self.composition {
            if !(g.is_finite() && g > 0.0) {
                return Err(Error::invalid_parameter("gamma", format!("{g} must be finite and > 0")));
            }
        }
        Ok(())
    }
}

/// What recompositing did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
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
    let counters: [AtomicUsize; 5] = Default::default();
    let decoder = frame.normal_decoder();
    let oc = out.channels();
    out.par_rows_mut(|y, out_row| {
        let local = recomposite_row(frame, modified, envs, params, &decoder, y, out_row, oc);
        for (c, v) in counters.iter().zip(local) {
            c.fetch_add(v, Relaxed);
        }
    });
    let [a, b, c, d, e] = counters.map(|c| c.into_inner());
    Ok(RecompositeReport {
        recomposited: a,
        reshaded: b,
        edited_without_environment: c,
        invalid_modified_normal: d,
        masked: e,
    })
}

/// Recomposites row `y` into `out_row` (`oc` channels per pixel); returns the report's
/// counters in field order.
#[allow(clippy::too_many_arguments)]
#[inline]
fn recomposite_row(
    frame: &FrameInputs,
    modified: &ImageView,
    envs: &Environments,
    params: &RecompositeParams,
    decoder: &NormalDecoder,
    y: usize,
    out_row: &mut [f32],
    oc: usize,
) -> [usize; 5] {
    let mut local = [0usize; 5];
    let beauty = Channels::of(&frame.beauty, y);
    let bc = frame.beauty.channels();
    let normal = Channels::of(&frame.normal, y);
    let modified = Channels::of(modified, y);
    let ids = frame.id_row(y);
    let diffuse = frame.diffuse.row(y);
    let reflection = frame.reflection.as_ref().map(|r| r.row(y));
    let ao = WeightRow::of(&frame.ao, y);
    let alpha = WeightRow::of(&frame.alpha, y);
    let mut cached: Option<(u32, Option<&ObjectEnvironment>)> = None;
    for x in 0..frame.width() {
        let i = beauty.pixel(x);
        let o = &mut out_row[x * oc..x * oc + oc];
        o[..3].copy_from_slice(&i[..3]);
        for c in 3..oc {
            o[c] = if c < bc { i[c] } else { 1.0 };
        }
        let Some(id) = ids.at(x) else { continue };
        let env = match cached {
            Some((k, e)) if k == id.to_bits() => e,
            _ => {
                let e = envs.get(id);
                cached = Some((id.to_bits(), e));
                e
            }
        };
        let (n_raw, m_raw) = (normal.xyz(x), modified.xyz(x));
        let edited = n_raw != m_raw;
        let Some(env) = env else {
            if edited && decoder.decode(n_raw).is_ok() {
                local[2] += 1;
            }
            continue;
        };
        let Ok((n, _)) = decoder.decode(n_raw) else { continue };
        let d0 = diffuse.total(x);
        if !d0.is_finite() {
            local[4] += 1;
            continue;
        }
        local[0] += 1;
        let mut d_tilde = d0;
        if edited {
            match decoder.decode(m_raw) {
                Ok((m, _)) => {
                    local[1] += 1;
                    let delta = env.diffuse.eval_difference(m, n) * diffuse.color(x);
                    d_tilde = d0 + ao.at(x) * ((d0 + delta).max(Vec3::ZERO) - d0);
                }
                Err(_) => local[3] += 1,
            }
        }
        let a = alpha.at(x);
        let iv = Vec3::new(i[0], i[1], i[2]);
        let result = match params.composition {
            Composition::Linear => {
                // R~ = R0 (reflection unchanged), so kR·R~ − R0 = (kR − 1)·R0: the
                // reflection passes are only read when the gain changes them.
                let r_delta = match &reflection {
                    Some(r) if params.k_reflection != 1.0 => (params.k_reflection - 1.0) * r.total(x),
                    _ => Vec3::ZERO,
                };
                let delta = a * ((params.k_diffuse * d_tilde - d0) + r_delta);
                // `I + 0` would turn a −0 sample into +0: keep I itself where nothing changes.
                Vec3::select(delta.cmpeq(Vec3::ZERO), iv, iv + delta)
            }
            Composition::Gamma(g) => {
                let r_tilde = reflection.as_ref().map_or(Vec3::ZERO, |r| r.total(x));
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
    local
}
