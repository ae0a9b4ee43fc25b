//! What Recomposite's output shows (its `view` parameter), all RGBA float at the Source
//! frame's size:
//!
//! | view | RGB | alpha |
//! | --- | --- | --- |
//! | Result | `out`, the recomposited image (Eq. 5.5 or the delta form) | Source's |
//! | D~ | `max(0, D~)`, the reshaded diffuse term of Eq. 5.3 before the gain kD; D0 on pixels of ids not reconstructed | Source's |
//! | R~ | `max(0, R~)`, the reshaded reflection term of Eq. 5.4 before the gain kR; R0 (0 without a Reflection clip) elsewhere | Source's |
//! | Residual | `D0 − ρ·D(n)` on pixels of reconstructed ids with a usable normal (what the fitted environment does not explain: occlusion, bounce light, noise; zero on average for the default least-squares fit, ≤ 0 for the envelope fit); 0 elsewhere | Source's |
//! | Diffuse / Reflection / Combined LitSphere | the LitSphere of the chosen id (`core::preview`), a square of side min(width, height) centred in the frame; 0 around it | the sphere's coverage |
//!
//! D~ and R~ are what `core::recomposite::recomposite_term` writes: the terms the Result
//! holds (the frame recomposited with the beauty replaced by D0 or R0, unit coverage, the
//! gamma composition with γ = 1 and the other gain 0, the reflection transport reading the
//! frame as rendered).

use super::suites::{OfxError, OfxResult};
use crate::core::environments::Environments;
use crate::core::frame::FrameInputs;
use crate::core::image::{Image, ImageView};
use crate::core::preview::{lit_sphere, PreviewKind};
use crate::core::recomposite::{recomposite, recomposite_term, RecompositeParams, Term};

/// The choices of the view parameter, in order.
pub const VIEW_OPTIONS: [&str; 7] = [
    "Result",
    "D~ (diffuse term)",
    "R~ (reflection term)",
    "Residual D0 - rho*D(n)",
    "Diffuse LitSphere",
    "Reflection LitSphere",
    "Combined LitSphere",
];

/// What the output shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    Result,
    DiffuseTerm,
    ReflectionTerm,
    Residual,
    LitSphere(PreviewKind),
}

impl View {
    /// The view of a choice index.
    pub fn from_index(i: i32) -> OfxResult<View> {
        Ok(match i {
            0 => View::Result,
            1 => View::DiffuseTerm,
            2 => View::ReflectionTerm,
            3 => View::Residual,
            4 => View::LitSphere(PreviewKind::Diffuse),
            5 => View::LitSphere(PreviewKind::Reflection),
            6 => View::LitSphere(PreviewKind::Combined),
            _ => {
                return Err(OfxError::failed(format!("view: choice {i} is not one of 0..={}", VIEW_OPTIONS.len() - 1)))
            }
        })
    }
}

/// An RGBA image holding `rgb(x, y)` and Source's alpha (1 without one).
fn with_source_alpha(frame: &FrameInputs, rgb: impl Fn(usize, usize) -> [f32; 3] + Sync) -> Image {
    let (w, h) = (frame.width(), frame.height());
    let mut img = Image::filled(w, h, 4, 0.0);
    let src = frame.beauty;
    img.view_mut().par_rows_mut(|y, row| {
        for x in 0..w {
            let a = if src.channels() >= 4 { src.pixel(x, y)[3] } else { 1.0 };
            let [r, g, b] = rgb(x, y);
            row[x * 4..x * 4 + 4].copy_from_slice(&[r, g, b, a]);
        }
    });
    img
}

/// `max(0, D~)` or `max(0, R~)`, as the Result holds it.
fn term(
    frame: &FrameInputs,
    modified: &ImageView,
    envs: &Environments,
    params: &RecompositeParams,
    term: Term,
) -> OfxResult<Image> {
    let mut out = Image::filled(frame.width(), frame.height(), 4, 0.0);
    recomposite_term(frame, modified, envs, params, term, &mut out.view_mut())?;
    Ok(out)
}

/// `D0 − ρ·D(n)` on pixels of reconstructed ids with a usable normal, 0 elsewhere.
pub fn residual(frame: &FrameInputs, envs: &Environments) -> Image {
    let decoder = frame.normal_decoder();
    with_source_alpha(frame, |x, y| {
        let Some(env) = frame.id_at(x, y).and_then(|id| envs.get(id)) else { return [0.0; 3] };
        let Ok((n, _)) = decoder.decode(frame.normal.pixel(x, y)) else { return [0.0; 3] };
        let d0 = frame.diffuse.total_at(x, y);
        let r = d0 - frame.diffuse.color_at(x, y) * env.diffuse.eval(n);
        if r.is_finite() {
            r.to_array()
        } else {
            [0.0; 3]
        }
    })
}

/// The LitSphere of `id` centred in a `w × h` frame.
pub fn lit_sphere_view(envs: &Environments, kind: PreviewKind, id: f32, w: usize, h: usize) -> OfxResult<Image> {
    let env = envs.get(id).ok_or_else(|| {
        let ids: Vec<String> = envs.ids().iter().map(|i| i.to_string()).collect();
        OfxError::failed(format!(
            "view id {id} was not reconstructed (reconstructed ids: {}); set ids to include it",
            if ids.is_empty() { "none".to_string() } else { ids.join(", ") }
        ))
    })?;
    let side = w.min(h);
    let sphere = lit_sphere(env, kind, side)?;
    let (ox, oy) = ((w - side) / 2, (h - side) / 2);
    let mut out = Image::filled(w, h, 4, 0.0);
    for y in 0..side {
        for x in 0..side {
            out.pixel_mut(ox + x, oy + y).copy_from_slice(sphere.pixel(x, y));
        }
    }
    Ok(out)
}

/// Renders `view` of the frame.
pub fn render_view(
    view: View,
    frame: &FrameInputs,
    modified: &ImageView,
    envs: &Environments,
    params: &RecompositeParams,
    view_id: f32,
) -> OfxResult<Image> {
    let (w, h) = (frame.width(), frame.height());
    match view {
        View::Result => {
            let mut out = Image::filled(w, h, 4, 0.0);
            recomposite(frame, modified, envs, params, &mut out.view_mut())?;
            Ok(out)
        }
        View::DiffuseTerm => term(frame, modified, envs, params, Term::Diffuse),
        View::ReflectionTerm => term(frame, modified, envs, params, Term::Reflection),
        View::Residual => Ok(residual(frame, envs)),
        View::LitSphere(kind) => lit_sphere_view(envs, kind, view_id, w, h),
    }
}
