//! Material variance `ν` and base colour `α0` of a MatCap component (thesis 4.1.2–4.1.3).
//!
//! The material is modelled as a spherical Gaussian filter of constant variance `ν` blurring
//! an unknown lighting (Eq. 4.4: `Var[L_o] = Var[L_i] + ν`). Where the lighting holds a sharp
//! feature, `Var[L_i] ≈ 0` and `ν` is the *image* variance there; `ν` is therefore the
//! smallest image variance over a region of interest around the sharpest feature.
//!
//! # Image variance at a pixel (Eq. 4.5–4.6)
//!
//! At a disk pixel of angles `(θ, φ)` the component's signal `f` is read along the θ
//! dimension, `f(θ + t, φ)` for `t ∈ [−ε, ε]` (the normal `from_angles(θ + t, φ)`, then the
//! MatCap's bilinear lookup; a negative `θ + t` is across the view axis, and samples past the
//! silhouette, `θ + t > π/2`, are dropped: the window is cut there). `f` is the luminance `L`
//! ([`Signal::Intensity`], for point or line lights) or `|∂L/∂θ|` ([`Signal::Derivative`],
//! for edge lights: Eq. 4.1 holds for derivatives too). It is weighted by `W_ε`, a Gaussian of
//! std `σ = ε/3` truncated to `[−ε, ε]`, and `f·W_ε` is read as a distribution over `t`
//! (normalized by its sum). With `V_ε` its variance and `V_W` that of `W_ε` over the same
//! samples (same truncation):
//!
//! ```text
//! Var[L] ≈ V_ε·V_W / (V_W − V_ε),   i.e.   1/Var[L] = 1/V_ε − 1/V_W      (Eq. 4.6)
//! ```
//!
//! The precision of a product of Gaussians is the sum of their precisions, so this is exact
//! for a Gaussian feature of variance `s²` under an untruncated Gaussian window, whatever the
//! window's size or the feature's offset (variance is a centred statistic). The thesis prints
//! the denominator as `V_ε − V_W`, which gives `−s²` in that case: the sign is fixed here.
//!
//! # The signature and ε* (Figure 4.4)
//!
//! The estimate as a function of the window, the *signature*, is sampled at
//! [`VarianceOptions::windows`] values of ε log-spaced from
//! [`VarianceOptions::min_window_pixels`] pixels (at the MatCap's centre, `2/size` rad each)
//! to π/2. It rises while the window is small (`f·W ≈ W`: the estimate follows the local
//! log-curvature of `f` at the pixel scale), settles, possibly dips, and rises again once the
//! window takes in the background or other features. [`analyze`] applies the thesis' rule:
//!
//! - the *second inflection* (concave → convex) ends the initial increase; it is found as a
//!   local minimum of the signature's slope in `ln ε`–`ln Var` (see below);
//! - (a) [`SignatureCase::Minimum`]: ε* is the first local minimum after it, when the
//!   signature is decreasing there;
//! - (b) [`SignatureCase::Inflection`]: otherwise ε* is the inflection itself (the
//!   signature's flattest point);
//! - (c) [`SignatureCase::Widest`]: with no second inflection, ε* = π/2;
//! - (d) [`SignatureCase::Degenerate`]: no usable stretch of signature.
//!
//! Interpretations of the rule (the thesis gives it in words only):
//!
//! - A window is *usable* when its estimate is finite, positive and resolved: the contrast
//!   `1 − V_ε/V_W = 1/(1 + Var/V_W)` is at least 1 %. Below that `f·W` is `W` up to pixel noise
//!   (8-bit quantization alone moves it by ~10⁻³) and the estimate is noise; a window 10× (in
//!   std) narrower than the feature is too small to see it. The signature analysed is the
//!   first stretch of at least 5 usable windows; it ends where the estimate runs toward a pole
//!   (`V_ε → V_W`: the window took in more than the feature) and turns negative.
//! - The slope minimum must be followed by a rise of the slope of 0.25, and either preceded
//!   by a fall of as much (it ends an increase) or have a slope of at most 0.1 (the analysed
//!   stretch starts on its plateau or decreasing, the increase having happened below the
//!   smallest usable window). Wiggles of the increase smaller than that are not inflections.
//! - Case (c) needs the stretch to reach π/2; one that never settles and stops being usable
//!   before (the pixel is on a convex tail, its estimate soon negative) is degenerate.
//! - A pixel holding less than [`MIN_PEAK_RATIO`] of the signal's maximum within its window
//!   ε* is degenerate: the window is not centred on a feature. This is the thesis' "regions of
//!   very low intensity": on the dark side of a terminator, or in black whose window just
//!   reaches light, `f·W` piles up at one end of the window and its variance is small for the
//!   wrong reason.
//!
//! # Discretization
//!
//! - The θ line is sampled once per pixel (the angle of a pixel at the MatCap's centre, the
//!   smallest anywhere) over `t ∈ [−π/2, π/2 − θ]`, and every window reuses it. The derivative
//!   is a central difference over one such step, from luminance sampled twice as finely.
//! - Sample `j` stands for the cell `[j − ½, j + ½]` steps; the outermost cell of a window
//!   counts by its share inside `[−ε, ε]`, so the moments, hence the signature, are continuous
//!   in ε (whole cells made it jump each time ε crossed a sample). Moments are accumulated in
//!   `f64`, the Gaussian by a two-term recurrence.
//! - The analysed signature is `ln Var` smoothed by a Gaussian of std 0.12 in `ln ε`
//!   (about one window at the default 48 windows over 200× in ε on a 512² MatCap), slopes are
//!   taken between consecutive windows, and the reported variance is the smoothed value at ε*.
//!   Slopes, thresholds and smoothing are all in log–log units, so they do not depend on the
//!   number of windows or on the variances' scale.
//!
//! # Accuracy
//!
//! Two biases are the method's, and the tests (thesis Figure 4.5's validation, analytic blobs
//! at 128², 256² and 512²) measure both:
//!
//! - The window's truncation at 3σ removes relatively more of `W` than of the narrower
//!   `f·W`: for a feature much wider than the window Eq. 4.6 then over-estimates by ≈ 9 %
//!   (`f(3)²/(f(3) − 1.5·f′(3)) ≈ 1.093`, with `f(k)` the variance factor of a Gaussian
//!   truncated at `±kσ`), ≈ 3 % at `σ = s`, 0 for `σ ≫ s`.
//! - An additive background `b` under a feature of amplitude `a` is no Gaussian: at the
//!   feature's centre the estimate is `−1/(ln L)″ = s²(1 + b/a)` (+5 % for the tests' 0.05
//!   under 1).
//!
//! Measured: Gaussian blobs of s = 3°–15° (near the view axis to θ = 60°) come out +14 % at
//! 256² and 512² (+16–20 % for 3° blobs at 128², 3.4 pixels wide; 8-bit quantization changes
//! this by a few percent); smoothed edges through [`Signal::Derivative`], which has no
//! background term, +0.4 % to +7.5 %.
//!
//! # Material variance and regions of interest
//!
//! [`material_variance`] takes the minimum estimate over the disk pixels of a region (pixels
//! outside the disk are skipped), reporting the pixel and how many signatures were used or
//! discarded. The thesis leaves the region to the user; [`find_roi`] also finds one: from a
//! 32×32 grid of candidates over the MatCap, each climbs along its θ line to the local maximum
//! of the signal (a ridge of the feature across θ), and the ridge pixel of smallest image
//! variance is the centre of the region. Climbing first keeps the search off the flanks and
//! off the dark side of gradients.
//!
//! Per-pixel work runs in parallel (rayon) and is reduced in row order, ties going to the
//! smallest `(y, x)`: results do not depend on the thread count. Region functions read the
//! luminance from a plane computed once (a 16×16 region of a 512² MatCap takes a few ms);
//! [`signature`] and [`image_variance`] read the MatCap directly.
//!
//! # Base colour (4.1.2)
//!
//! [`base_colour`]: assuming the brightest light is white, `α0` is the component's colour at
//! its disk pixel of maximum luminance (white balance), returned with that pixel.

use super::{angles, from_angles, luminance, pixel_normal, MatCap};
use crate::core::error::{Error, Result};
use glam::{Vec2, Vec3};
use rayon::prelude::*;
use std::f64::consts::FRAC_PI_2;

/// Which 1D signal along θ the variance is measured on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Signal {
    /// The luminance `L` itself: features are sharp point or line lights.
    Intensity,
    /// Its θ-derivative `|∂L/∂θ|`: features are sharp edge lights.
    Derivative,
}

/// How signatures are sampled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VarianceOptions {
    pub signal: Signal,
    /// Number of window sizes ε, log-spaced from the smallest window to π/2 (at least 4).
    pub windows: usize,
    /// The smallest half-width ε, in pixels of the MatCap at its centre (at least 1).
    pub min_window_pixels: f32,
}

impl Default for VarianceOptions {
    fn default() -> Self {
        VarianceOptions { signal: Signal::Intensity, windows: 48, min_window_pixels: 2.0 }
    }
}

/// Largest accepted `windows` (each costs one pass over the pixel's θ line).
pub const MAX_WINDOWS: usize = 1024;

impl VarianceOptions {
    /// Checks the ranges; the error names the option.
    pub fn validate(&self) -> Result<()> {
        if !(4..=MAX_WINDOWS).contains(&self.windows) {
            return Err(Error::invalid_parameter(
                "windows",
                format!("{} window sizes given; a signature needs 4 to {MAX_WINDOWS}", self.windows),
            ));
        }
        if !(self.min_window_pixels.is_finite() && self.min_window_pixels >= 1.0) {
            return Err(Error::invalid_parameter(
                "min_window_pixels",
                format!("{} is not a half-width of at least one pixel", self.min_window_pixels),
            ));
        }
        Ok(())
    }

    /// The log-spaced half-widths ε (rad) on a `size × size` MatCap, `None` when the
    /// smallest is not below π/2.
    fn epsilons(&self, size: usize) -> Option<Vec<f64>> {
        let first = self.min_window_pixels as f64 * pixel_angle(size);
        let n = self.windows.max(2);
        (first < FRAC_PI_2)
            .then(|| (0..n).map(|i| first * (FRAC_PI_2 / first).powf(i as f64 / (n - 1) as f64)).collect())
    }
}

/// Which rule of Figure 4.4 chose the window.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SignatureCase {
    /// (a) the first local minimum after the second inflection.
    Minimum,
    /// (b) the second inflection itself, no minimum following it.
    Inflection,
    /// (c) no second inflection: the widest window.
    Widest,
    /// (d) negative or non-finite: discarded.
    Degenerate,
}

/// The image variance at one pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VarianceEstimate {
    /// rad²; NaN when degenerate.
    pub variance: f32,
    /// ε*, rad; NaN when degenerate.
    pub window: f32,
    pub case: SignatureCase,
}

impl VarianceEstimate {
    const DEGENERATE: VarianceEstimate =
        VarianceEstimate { variance: f32::NAN, window: f32::NAN, case: SignatureCase::Degenerate };
}

/// A half-open pixel rectangle `[x0, x1) × [y0, y1)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Roi {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
}

impl Roi {
    /// The square of half-width `half` around `(x, y)`, clipped to a `size × size` image.
    pub fn around(x: usize, y: usize, half: usize, size: usize) -> Roi {
        Roi {
            x0: x.saturating_sub(half),
            y0: y.saturating_sub(half),
            x1: (x + half + 1).min(size),
            y1: (y + half + 1).min(size),
        }
    }

    fn describe(&self) -> String {
        format!("region x {}..{}, y {}..{}", self.x0, self.x1, self.y0, self.y1)
    }
}

/// The material variance of a region: its smallest non-degenerate image variance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaterialVariance {
    /// rad².
    pub nu: f32,
    /// The pixel whose estimate is `nu`.
    pub pixel: (usize, usize),
    /// Its window ε*, rad.
    pub window: f32,
    /// Its signature case.
    pub case: SignatureCase,
    /// Disk pixels of the region with a usable signature.
    pub used: usize,
    /// Disk pixels whose signature was degenerate.
    pub discarded: usize,
    pub roi: Roi,
}

/// Samples per pixel (at the MatCap's centre) along a θ line. The lookups are bilinear, so
/// finer sampling adds no data: two per pixel gave the same estimates within ~1 % (and no
/// better on the tests' blobs) at twice the cost.
const SAMPLES_PER_PIXEL: f64 = 1.0;

/// Angle (rad) spanned by one pixel at the MatCap's centre.
fn pixel_angle(size: usize) -> f64 {
    2.0 / size as f64
}

/// Luminance by screen-space normal.
trait Luminance: Sync {
    fn size(&self) -> usize;
    fn at(&self, n: Vec3) -> f32;
}

impl Luminance for MatCap {
    fn size(&self) -> usize {
        MatCap::size(self)
    }
    fn at(&self, n: Vec3) -> f32 {
        luminance(self.sample(n))
    }
}

/// A MatCap's luminance, looked up like [`MatCap::sample`] (same geometry, bilinear on the
/// luminance instead of the colour: equal up to rounding, luminance being linear). Reading one
/// float instead of three halves the cost of sampling a line; built once per region.
struct Plane {
    lum: Vec<f32>,
    size: usize,
}

impl Plane {
    fn new(m: &MatCap) -> Plane {
        let size = m.size();
        Plane { lum: m.image().data.chunks_exact(3).map(|c| luminance(Vec3::from_slice(c))).collect(), size }
    }
}

impl Luminance for Plane {
    fn size(&self) -> usize {
        self.size
    }
    fn at(&self, n: Vec3) -> f32 {
        let mut uv = Vec2::new(n.x, n.y);
        let r2 = uv.length_squared();
        if n.z < 0.0 || r2 > 1.0 {
            uv /= r2.sqrt().max(1e-12);
        }
        let s = self.size as f32;
        let fx = ((uv.x + 1.0) * 0.5 * s - 0.5).clamp(0.0, s - 1.0);
        let fy = ((1.0 - uv.y) * 0.5 * s - 0.5).clamp(0.0, s - 1.0);
        let (x0, y0) = (fx as usize, fy as usize);
        let (x1, y1) = ((x0 + 1).min(self.size - 1), (y0 + 1).min(self.size - 1));
        let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
        let l = |x: usize, y: usize| self.lum[y * self.size + x];
        let top = l(x0, y0) * (1.0 - tx) + l(x1, y0) * tx;
        let bottom = l(x0, y1) * (1.0 - tx) + l(x1, y1) * tx;
        top * (1.0 - ty) + bottom * ty
    }
}

/// The signal along the θ line through a pixel, folded about the pixel: with `f±j` the
/// sample at `t = ±j·step`, `even[j] = f+j + f−j` and `odd[j] = f+j − f−j` while both exist
/// (`j < even.len()`), then `tail[i] = f−j` for `j = even.len() + i` (the silhouette cuts
/// the `+t` side first: θ ≥ 0).
struct Line {
    even: Vec<f64>,
    odd: Vec<f64>,
    tail: Vec<f64>,
    step: f64,
    theta: f32,
    phi: f32,
}

impl Line {
    /// The sample at `t = j·step`, `None` off the line.
    fn at(&self, j: isize) -> Option<f64> {
        let k = j.unsigned_abs();
        if k < self.even.len() {
            let sign = if j >= 0 { 1.0 } else { -1.0 };
            Some(0.5 * (self.even[k] + sign * self.odd[k]))
        } else {
            (j < 0).then(|| self.tail.get(k - self.even.len()).copied()).flatten()
        }
    }

    /// The signal at the pixel over its maximum within `|t| ≤ eps`.
    fn peak_ratio(&self, eps: f64) -> f64 {
        let reach = (eps / self.step).round() as isize;
        let max = (-reach..=reach).filter_map(|j| self.at(j)).fold(f64::MIN, f64::max);
        self.at(0).unwrap_or(0.0) / max
    }

    /// Uphill along the line from the pixel to a local maximum of the signal (`j`).
    fn climb(&self) -> isize {
        let mut j = 0isize;
        let mut here = self.at(0).unwrap_or(0.0);
        loop {
            let (l, r) = (self.at(j - 1).unwrap_or(f64::MIN), self.at(j + 1).unwrap_or(f64::MIN));
            let (next, v) = if r >= l { (j + 1, r) } else { (j - 1, l) };
            if v <= here {
                return j;
            }
            (j, here) = (next, v);
        }
    }
}

fn sample_line(lum: &impl Luminance, x: usize, y: usize, signal: Signal) -> Option<Line> {
    let (theta, phi) = angles(pixel_normal(lum.size(), x, y)?);
    let step = pixel_angle(lum.size()) / SAMPLES_PER_PIXEL;
    let centre = (FRAC_PI_2 / step).ceil() as usize;
    // Beyond the silhouette (θ + t > π/2) there is no data: the line stops there.
    let last = (centre + ((FRAC_PI_2 - theta as f64) / step).floor() as usize).min(2 * centre);
    // The derivative is a central difference over one step, from luminance sampled twice as
    // finely (a difference over two steps would add the variance of a 2-step box).
    let sub = match signal {
        Signal::Intensity => 1,
        Signal::Derivative => 2,
    };
    let fine = step / sub as f64;
    // from_angles(θ + t, φ), with sin/cos of θ + t by rotating from sample to sample (f64:
    // no drift over a line; a sin_cos per sample was half the cost of a signature).
    let (sp, cp) = phi.sin_cos();
    let (sd, cd) = fine.sin_cos();
    let (mut s, mut c) = (theta as f64 - centre as f64 * step).sin_cos();
    let l: Vec<f64> = (0..=sub * last)
        .map(|_| {
            let n = Vec3::new(s as f32 * cp, s as f32 * sp, c as f32);
            (s, c) = (s * cd + c * sd, c * cd - s * sd);
            lum.at(n) as f64
        })
        .collect();
    let f: Vec<f64> = match signal {
        Signal::Intensity => l,
        Signal::Derivative => (0..=last)
            .map(|k| {
                let (a, b) = ((2 * k).saturating_sub(1), (2 * k + 1).min(2 * last));
                ((l[b] - l[a]) / ((b - a) as f64 * fine)).abs()
            })
            .collect(),
    };
    let both = last - centre + 1;
    let even = (0..both).map(|j| f[centre + j] + f[centre - j]).collect();
    let odd = (0..both).map(|j| f[centre + j] - f[centre - j]).collect();
    let tail = (both..=centre).map(|j| f[centre - j]).collect();
    Some(Line { even, odd, tail, step, theta, phi })
}

/// `(V_ε, V_W)`: the variances of `f·W_ε` and of `W_ε` as distributions over `t`.
fn window_variances(line: &Line, eps: f64) -> (f64, f64) {
    let sigma = eps / 3.0;
    // Sample j stands for the cell [j − ½, j + ½]·step; the outermost cell counts by its
    // share inside [−ε, ε], so that the moments are continuous in ε (whole cells made the
    // signature jump each time ε crossed a sample).
    let reach_f = eps / line.step + 0.5;
    let reach = reach_f.floor() as usize;
    let edge = reach_f - reach as f64;
    // The Gaussian by recurrence: w_{j+1} = w_j·r_j, r_{j+1} = r_j·exp(−h²/σ²). Moments
    // are in units of the step (t = j), scaled at the end; W's odd moment over the folded
    // part is zero. m = [Σfw, Σfwj, Σfwj², Σw, Σwj, Σwj²].
    let h2 = line.step * line.step / (sigma * sigma);
    let (mut w, mut ratio, ratio_step) = (0.5, (-0.5 * h2).exp(), (-h2).exp());
    let mut m = [0.0f64; 6];
    let both = line.even.len().min(reach + 1);
    for j in 0..both {
        let wj = if j == reach { w * edge } else { w };
        let jf = j as f64;
        m[0] += wj * line.even[j];
        m[1] += wj * jf * line.odd[j];
        m[2] += wj * jf * jf * line.even[j];
        m[3] += 2.0 * wj;
        m[5] += 2.0 * wj * jf * jf;
        if j == 0 {
            w = 1.0; // the centre sample was counted once through even[0] = 2f₀ with w = ½
        }
        w *= ratio;
        ratio *= ratio_step;
    }
    for j in both..=reach.min(line.even.len() + line.tail.len() - 1) {
        let wj = if j == reach { w * edge } else { w };
        let (jf, f) = (j as f64, line.tail[j - line.even.len()]);
        m[0] += wj * f;
        m[1] -= wj * jf * f;
        m[2] += wj * jf * jf * f;
        m[3] += wj;
        m[4] -= wj * jf;
        m[5] += wj * jf * jf;
        w *= ratio;
        ratio *= ratio_step;
    }
    let var = |s0: f64, s1: f64, s2: f64| {
        let mean = s1 / s0;
        (s2 / s0 - mean * mean) * line.step * line.step
    };
    (var(m[0], m[1], m[2]), var(m[3], m[4], m[5]))
}

/// Eq. 4.6 with the sign that makes it exact for a Gaussian feature.
fn deconvolved(v_eps: f64, v_w: f64) -> f64 {
    v_eps * v_w / (v_w - v_eps)
}

/// The signature along `line`: `(ε, Var[L] estimate)` for each half-width of `eps`.
fn line_signature(line: &Line, eps: &[f64]) -> Vec<(f32, f32)> {
    eps.iter()
        .map(|&e| {
            let (ve, vw) = window_variances(line, e);
            (e as f32, deconvolved(ve, vw) as f32)
        })
        .collect()
}

/// The signature at pixel `(x, y)`: `(ε, Var[L] estimate)` for each window, raw (not
/// smoothed; may be negative or non-finite). Empty outside the disk or when `opts` do not
/// validate.
pub fn signature(m: &MatCap, x: usize, y: usize, opts: &VarianceOptions) -> Vec<(f32, f32)> {
    signature_of(m, x, y, opts)
}

fn signature_of(lum: &impl Luminance, x: usize, y: usize, opts: &VarianceOptions) -> Vec<(f32, f32)> {
    let eps = opts.validate().ok().and_then(|_| opts.epsilons(lum.size()));
    match (eps, sample_line(lum, x, y, opts.signal)) {
        (Some(eps), Some(line)) => line_signature(&line, &eps),
        _ => Vec::new(),
    }
}

/// Gaussian smoothing std of the log-signature, in units of ln ε.
const SMOOTH_LN_EPS: f64 = 0.12;
/// A slope minimum (log-log) counts as the second inflection once the slope has risen
/// this much after it...
const PROMINENCE: f64 = 0.25;
/// ...and if the slope fell this much before it, or is at most [`SETTLED`] (the signature
/// starts on its plateau or decreasing).
const SETTLED: f64 = 0.1;
/// Fewest consecutive usable windows a signature needs.
const MIN_RUN: usize = 5;
/// Smallest contrast `1 − V_ε/V_W` a window must have to resolve a feature: below it `L·W`
/// is `W` up to pixel noise (8-bit quantization alone moves it by ~10⁻³).
const MIN_CONTRAST: f64 = 0.01;
/// `Var[W_ε]/ε²` for the continuous Gaussian of std ε/3 truncated to [−ε, ε].
const TRUNCATED_VAR: f64 = 0.973_3 / 9.0;

/// The image variance at pixel `(x, y)` by the rule of Figure 4.4.
/// Degenerate outside the disk or when `opts` do not validate. This is
/// [`analyze`]`(signature)` except that a pixel holding less than [`MIN_PEAK_RATIO`] of the
/// signal's maximum within its window ε* is degenerate too.
pub fn image_variance(m: &MatCap, x: usize, y: usize, opts: &VarianceOptions) -> VarianceEstimate {
    match (opts.validate().ok().and_then(|_| opts.epsilons(m.size())), sample_line(m, x, y, opts.signal)) {
        (Some(eps), Some(line)) => line_estimate(&line, &eps),
        _ => VarianceEstimate::DEGENERATE,
    }
}

/// Smallest share of its window's peak signal a pixel must hold: the window must be centred
/// on a feature. Off a peak — on the dark side of a terminator, in a black region whose
/// window just reaches light — `L·W` piles up on one side of the window and its variance is
/// small for the wrong reason (a ramp `c + g·t` gives `c²/g² − σ²`, vanishing toward its dark
/// end): the thesis' degenerate "regions of very low intensity".
pub const MIN_PEAK_RATIO: f64 = 0.5;

fn line_estimate(line: &Line, eps: &[f64]) -> VarianceEstimate {
    let e = analyze(&line_signature(line, eps));
    if e.case == SignatureCase::Degenerate {
        return e;
    }
    let ratio = line.peak_ratio(e.window as f64);
    if ratio.is_nan() || ratio < MIN_PEAK_RATIO {
        return VarianceEstimate::DEGENERATE;
    }
    e
}

/// Applies the rule of Figure 4.4 to a signature (`(ε, estimate)`, ε increasing).
pub fn analyze(sig: &[(f32, f32)]) -> VarianceEstimate {
    let increasing = sig.windows(2).all(|p| p[1].0 > p[0].0);
    if sig.is_empty() || !increasing || !sig.iter().all(|&(e, _)| e.is_finite() && e > 0.0) {
        return VarianceEstimate::DEGENERATE;
    }
    let Some((start, end)) = usable_run(sig) else { return VarianceEstimate::DEGENERATE };
    let run = &sig[start..end];
    let dx = ((run[run.len() - 1].0 / run[0].0) as f64).ln() / (run.len() - 1) as f64;
    let ys = smooth_log(run, dx);
    let d: Vec<f64> = ys.windows(2).map(|p| (p[1] - p[0]) / dx).collect();
    let pick = |j: usize, case| VarianceEstimate { variance: ys[j].exp() as f32, window: run[j].0, case };
    let Some(i) = second_inflection(&d) else {
        // (c) takes the widest window, π/2: a signature that never settled and stopped being
        // usable before it (low contrast toward a pole, then negative) has no estimate.
        if end < sig.len() {
            return VarianceEstimate::DEGENERATE;
        }
        return pick(run.len() - 1, SignatureCase::Widest);
    };
    if d[i] < 0.0 {
        if let Some(j) = (i + 1..d.len()).find(|&j| d[j] >= 0.0) {
            return pick(j, SignatureCase::Minimum);
        }
    }
    let j = if ys[i] <= ys[i + 1] { i } else { i + 1 };
    pick(j, SignatureCase::Inflection)
}

/// Whether a window's estimate is usable: positive, finite, and with contrast at least
/// [`MIN_CONTRAST`] — as `c = 1/(1 + Var/V_W)`, at most `(1/c − 1)·V_W`.
fn usable(eps: f32, v: f32) -> bool {
    let v_w = TRUNCATED_VAR * (eps as f64).powi(2);
    v.is_finite() && v > 0.0 && (v as f64) <= (1.0 / MIN_CONTRAST - 1.0) * v_w
}

/// The first stretch of at least [`MIN_RUN`] usable windows.
fn usable_run(sig: &[(f32, f32)]) -> Option<(usize, usize)> {
    let mut start = 0;
    while start < sig.len() {
        if !usable(sig[start].0, sig[start].1) {
            start += 1;
            continue;
        }
        let end = (start..sig.len()).find(|&k| !usable(sig[k].0, sig[k].1)).unwrap_or(sig.len());
        if end - start >= MIN_RUN {
            return Some((start, end));
        }
        start = end;
    }
    None
}

/// `ln` of the estimates smoothed by a Gaussian of std [`SMOOTH_LN_EPS`] in `ln ε`
/// (renormalized where it overhangs the ends).
fn smooth_log(run: &[(f32, f32)], dx: f64) -> Vec<f64> {
    let y: Vec<f64> = run.iter().map(|&(_, v)| (v as f64).ln()).collect();
    let s = (SMOOTH_LN_EPS / dx).max(1e-6);
    let kernel: Vec<f64> = (0..=(3.0 * s).ceil() as usize).map(|k| (-((k * k) as f64) / (2.0 * s * s)).exp()).collect();
    (0..y.len())
        .map(|j| {
            let (mut acc, mut wsum) = (kernel[0] * y[j], kernel[0]);
            for (k, &w) in kernel.iter().enumerate().skip(1) {
                for i in [j.wrapping_sub(k), j + k] {
                    if let Some(&v) = y.get(i) {
                        acc += w * v;
                        wsum += w;
                    }
                }
            }
            acc / wsum
        })
        .collect()
}

/// The second inflection — concave to convex, a local minimum of the log-log slope `d` —
/// as an index into `d`: the first slope minimum that the slope then rises from by
/// [`PROMINENCE`], and that ends an increase (the slope fell by as much before it) or lies
/// on a plateau (slope at most [`SETTLED`]).
fn second_inflection(d: &[f64]) -> Option<usize> {
    let (mut best, mut peak_before) = (0, d[0]);
    let mut peak = d[0];
    for k in 1..d.len() {
        if d[k] < d[best] {
            best = k;
            peak_before = peak;
        } else if d[k] >= d[best] + PROMINENCE && (peak_before >= d[best] + PROMINENCE || d[best] <= SETTLED) {
            return Some(best);
        }
        peak = peak.max(d[k]);
    }
    None
}

/// Checks a region against a `size × size` MatCap.
fn check_roi(roi: Roi, size: usize) -> Result<()> {
    if roi.x0 >= roi.x1 || roi.y0 >= roi.y1 {
        return Err(Error::invalid_parameter("roi", format!("{} is empty", roi.describe())));
    }
    if roi.x1 > size || roi.y1 > size {
        return Err(Error::invalid_parameter(
            "roi",
            format!("{} extends beyond the {size}x{size} MatCap", roi.describe()),
        ));
    }
    Ok(())
}

/// The validated window half-widths for `m`.
fn windows_for(m: &MatCap, opts: &VarianceOptions) -> Result<Vec<f64>> {
    opts.validate()?;
    opts.epsilons(m.size()).ok_or_else(|| {
        Error::invalid_parameter(
            "min_window_pixels",
            format!(
                "{} pixels of a {}x{} MatCap reach π/2, the widest window",
                opts.min_window_pixels,
                m.size(),
                m.size()
            ),
        )
    })
}

type Found = ((usize, usize), VarianceEstimate);

/// The estimates at `pixels` (disk pixels), in their order, in parallel.
fn estimates(lum: &Plane, pixels: &[(usize, usize)], opts: &VarianceOptions, eps: &[f64]) -> Vec<Found> {
    pixels
        .par_iter()
        .map(|&(x, y)| {
            let e =
                sample_line(lum, x, y, opts.signal).map_or(VarianceEstimate::DEGENERATE, |l| line_estimate(&l, eps));
            ((x, y), e)
        })
        .collect()
}

/// The smallest non-degenerate estimate; ties keep the first (pixels come in row order).
fn smallest(found: &[Found]) -> Option<Found> {
    let mut best: Option<Found> = None;
    for &(p, e) in found.iter().filter(|(_, e)| e.case != SignatureCase::Degenerate) {
        if best.is_none_or(|(_, b)| e.variance < b.variance) {
            best = Some((p, e));
        }
    }
    best
}

/// The material variance `ν` of a region of interest: the minimum image variance over its
/// disk pixels (pixels outside the disk are skipped). Errors name the region when it is
/// empty, leaves the image, holds no disk pixel or only degenerate signatures.
pub fn material_variance(m: &MatCap, roi: Roi, opts: &VarianceOptions) -> Result<MaterialVariance> {
    let eps = windows_for(m, opts)?;
    check_roi(roi, m.size())?;
    let pixels: Vec<(usize, usize)> = (roi.y0..roi.y1)
        .flat_map(|y| (roi.x0..roi.x1).map(move |x| (x, y)))
        .filter(|&(x, y)| m.normal_at(x, y).is_some())
        .collect();
    if pixels.is_empty() {
        return Err(Error::invalid_parameter("roi", format!("{} holds no pixel of the sphere", roi.describe())));
    }
    let found = estimates(&Plane::new(m), &pixels, opts, &eps);
    let used = found.iter().filter(|(_, e)| e.case != SignatureCase::Degenerate).count();
    let Some((pixel, e)) = smallest(&found) else {
        return Err(Error::invalid_parameter(
            "roi",
            format!(
                "every signature in {} is degenerate ({} disk pixels): too dark or too flat for Eq. 4.6",
                roi.describe(),
                pixels.len()
            ),
        ));
    };
    let discarded = pixels.len() - used;
    Ok(MaterialVariance { nu: e.variance, pixel, window: e.window, case: e.case, used, discarded, roi })
}

/// Share of the brightest pixel's luminance below which a ridge is not a candidate feature
/// of [`find_roi`] (intensity signal).
pub const FEATURE_SHARE: f32 = 0.25;

/// Candidates per MatCap diameter of the search of [`find_roi`].
const ROI_GRID: usize = 32;

/// An automatic region of interest: the square of half-width `half_size` (clipped to the
/// image) around the sharpest feature — of the signal's ridges along θ reached from a
/// coarse grid of candidates, the one of smallest image variance among those at least
/// [`FEATURE_SHARE`] as bright as the brightest pixel (intensity signal). Errors when `opts` do not
/// validate or when no candidate has a usable signature.
pub fn find_roi(m: &MatCap, half_size: usize, opts: &VarianceOptions) -> Result<Roi> {
    let eps = windows_for(m, opts)?;
    let (size, lum) = (m.size(), Plane::new(m));
    let g = (size / ROI_GRID).max(1);
    let grid: Vec<(usize, usize)> = (g / 2..size)
        .step_by(g)
        .flat_map(|y| (g / 2..size).step_by(g).map(move |x| (x, y)))
        .filter(|&(x, y)| m.normal_at(x, y).is_some())
        .collect();
    let mut ridges: Vec<(usize, usize)> =
        grid.par_iter().filter_map(|&(x, y)| ridge_pixel(&lum, x, y, opts.signal)).collect();
    ridges.sort_unstable_by_key(|&(x, y)| (y, x));
    ridges.dedup();
    // A feature is a light, not the unevenness of a dark region: the sharpest of the
    // ridges at least FEATURE_SHARE as bright as the brightest pixel (painted MatCaps'
    // brush noise and 8-bit steps in a high component's dark part are sharper than any
    // highlight and would otherwise win).
    if opts.signal == Signal::Intensity {
        let peak = lum
            .lum
            .iter()
            .enumerate()
            .filter(|(i, _)| m.normal_at(i % size, i / size).is_some())
            .map(|(_, v)| *v)
            .fold(0.0f32, f32::max);
        ridges.retain(|&(x, y)| lum.lum[y * size + x] >= FEATURE_SHARE * peak);
    }
    let Some(((x, y), _)) = smallest(&estimates(&lum, &ridges, opts, &eps)) else {
        return Err(Error::invalid_buffer(
            "matcap",
            format!("no feature found: the signatures of all {} candidate pixels are degenerate", ridges.len()),
        ));
    };
    Ok(Roi::around(x, y, half_size, size))
}

/// The disk pixel at the local maximum of the signal reached uphill along the θ line of
/// `(x, y)`. Starting on a ridge keeps the search off the flanks of features and the dark
/// side of gradients, whose estimates are small for the wrong reason (a ramp `c + g·t` has
/// `Var ≈ c²/g² − σ²`, which vanishes toward its dark end).
fn ridge_pixel(lum: &Plane, x: usize, y: usize, signal: Signal) -> Option<(usize, usize)> {
    let line = sample_line(lum, x, y, signal)?;
    let n = from_angles(line.theta + line.climb() as f32 * line.step as f32, line.phi);
    let s = lum.size as f32;
    let px = (((n.x + 1.0) * 0.5 * s) as usize).min(lum.size - 1);
    let py = (((1.0 - n.y) * 0.5 * s) as usize).min(lum.size - 1);
    pixel_normal(lum.size, px, py).map(|_| (px, py))
}

/// The base colour `α0` (4.1.2): the colour at the disk pixel of maximum luminance (the first
/// in row order on ties), and that pixel — white balance under a grey-world assumption.
pub fn base_colour(m: &MatCap) -> (Vec3, (usize, usize)) {
    let size = m.size();
    let mut best = (Vec3::ZERO, (size / 2, size / 2), f32::NEG_INFINITY);
    for y in 0..size {
        for x in (0..size).filter(|&x| m.normal_at(x, y).is_some()) {
            let c = m.pixel(x, y);
            if luminance(c) > best.2 {
                best = (c, (x, y), luminance(c));
            }
        }
    }
    (best.0, best.1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::image::Image;

    /// `exp(−γ²/2s²)`, γ the angle to `centre`: along θ through its centre, a Gaussian of
    /// variance s² (the meridian through the view axis is a great circle).
    struct Blob {
        centre: Vec3,
        s: f32,
    }

    fn blob(theta_deg: f32, phi_deg: f32, s_deg: f32) -> Blob {
        Blob { centre: from_angles(theta_deg.to_radians(), phi_deg.to_radians()), s: s_deg.to_radians() }
    }

    impl Blob {
        fn at(&self, n: Vec3) -> f32 {
            let g = n.dot(self.centre).clamp(-1.0, 1.0).acos();
            (-g * g / (2.0 * self.s * self.s)).exp()
        }
    }

    /// A grey MatCap of `value(n)` on the disk.
    fn matcap(size: usize, value: impl Fn(Vec3) -> f32) -> MatCap {
        let mut img = Image::filled(size, size, 3, 0.0);
        for y in 0..size {
            for x in 0..size {
                if let Some(n) = pixel_normal(size, x, y) {
                    img.data[(y * size + x) * 3..][..3].fill(value(n));
                }
            }
        }
        MatCap::new("matcap", &img).unwrap()
    }

    const BACKGROUND: f32 = 0.05;

    fn blobs(size: usize, bs: &[Blob]) -> MatCap {
        matcap(size, |n| BACKGROUND + bs.iter().map(|b| b.at(n)).sum::<f32>())
    }

    /// Rounded to 8 bits, as an LDR MatCap file would be.
    fn quantized(m: &MatCap) -> MatCap {
        let mut img = m.image().clone();
        img.data.iter_mut().for_each(|v| *v = (*v * 255.0).round() / 255.0);
        MatCap::new("matcap", &img).unwrap()
    }

    /// The pixel whose square holds the normal `n`.
    fn pixel_of(size: usize, n: Vec3) -> (usize, usize) {
        let s = size as f32;
        (((n.x + 1.0) * 0.5 * s) as usize, ((1.0 - n.y) * 0.5 * s) as usize)
    }

    /// The standard normal CDF (erf by Abramowitz–Stegun 7.1.26, |error| < 1.5·10⁻⁷).
    fn normal_cdf(x: f32) -> f32 {
        let z = x.abs() as f64 / std::f64::consts::SQRT_2;
        let t = 1.0 / (1.0 + 0.327_591_1 * z);
        let poly =
            t * (0.254_829_592 + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
        let erf = 1.0 - poly * (-z * z).exp();
        (0.5 * (1.0 + erf.copysign(x as f64))) as f32
    }

    /// Figure 4.5's validation, Intensity signal: Gaussian blobs on a 0.05 background, at the
    /// blob's centre pixel and as the minimum over the 7×7 ROI around it, relative error to
    /// s². Measured, centre / ROI minimum, float image (8-bit quantized in brackets):
    ///
    /// | size | 3° at θ 60°            | 6° at θ 5°             | 10° at θ 50°           |
    /// |------|------------------------|------------------------|------------------------|
    /// | 128  | +19.1/+18.8 (+20.1/+19.3) | +13.9/+13.5 (+13.9/+10.8) | +14.1/+14.0 (+14.0/+14.0) |
    /// | 256  | +15.4/+15.2 (+15.6/+14.8) | +13.8/+13.8 (+13.7/+13.0) | +13.9/+13.9 (+13.9/+12.8) |
    /// | 512  | +14.2/+14.2 (+14.3/+12.6) | +13.8/+13.8 (+13.9/+13.8) | +13.8/+13.8 (+12.5/+12.5) |
    ///
    /// | size | 15° at θ 35°           | 3° at θ 40°            |
    /// |------|------------------------|------------------------|
    /// | 128  | +13.9/+13.9 (+13.9/+12.9) | +15.9/+15.9 (+15.8/+15.4) |
    /// | 256  | +13.8/+13.8 (+13.9/+13.1) | +14.5/+14.5 (+14.5/+14.1) |
    /// | 512  | +13.8/+13.8 (+13.8/+13.8) | +14.0/+14.0 (+13.8/+13.4) |
    ///
    /// (percent). The common +14 % is the method's, not noise: +5 % is the background (the
    /// estimate is `s²(1 + b/a)`, see the module doc) and +8–9 % the window's truncation; the
    /// 3° blobs at 128² are 3.4 pixels wide (1.7 along θ at 60°). Bounds asserted:
    /// [−10 %, +30 %] at 128², [−10 %, +25 %] at 256² and 512².
    #[test]
    fn blobs_recover_their_variance_at_three_resolutions() {
        let opts = VarianceOptions::default();
        let sets = [
            vec![blob(60.0, 300.0, 3.0), blob(5.0, 200.0, 6.0), blob(50.0, 90.0, 10.0)],
            vec![blob(35.0, 250.0, 15.0), blob(40.0, 20.0, 3.0)],
        ];
        for size in [128usize, 256, 512] {
            let bound = if size == 128 { 0.30 } else { 0.25 };
            for set in &sets {
                let plain = blobs(size, set);
                for (m, q) in [(quantized(&plain), "8-bit"), (plain, "float")] {
                    for b in set {
                        let (x, y) = pixel_of(size, b.centre);
                        let s2 = b.s * b.s;
                        let at = image_variance(&m, x, y, &opts);
                        let roi = material_variance(&m, Roi::around(x, y, 3, size), &opts).unwrap();
                        let (e1, e2) = (at.variance / s2 - 1.0, roi.nu / s2 - 1.0);
                        println!(
                            "{size} {q} s {:.0}°: centre {e1:+.3} ({:?}), ROI min {e2:+.3}",
                            b.s.to_degrees(),
                            at.case
                        );
                        for e in [e1, e2] {
                            assert!(
                                (-0.10..=bound).contains(&e),
                                "{size}² {q}, s = {:.0}°: error {e:+.3}",
                                b.s.to_degrees()
                            );
                        }
                        assert!(
                            roi.nu <= at.variance * 1.0001,
                            "the ROI holds the centre: its minimum is at most the centre's"
                        );
                        assert!(roi.used > 0 && roi.used + roi.discarded == 49);
                    }
                }
            }
        }
    }

    /// The Derivative signal on smoothed edges `Φ((θ − θe)/s)` (rings about the view axis),
    /// whose θ-derivative is a Gaussian of variance s²: measured errors at the edge pixel
    /// (φ = 0° and 135°) and over the 7×7 ROI, +0.4 % to +7.5 % (largest for s = 2.5° at
    /// 128², i.e. 2.8 pixels); asserted within [−10 %, +15 %].
    #[test]
    fn the_derivative_recovers_the_blur_of_an_edge() {
        let opts = VarianceOptions { signal: Signal::Derivative, ..VarianceOptions::default() };
        for size in [128usize, 256, 512] {
            for (theta_e, s_deg) in [(45.0f32, 4.0f32), (30.0, 8.0), (50.0, 2.5)] {
                let s = s_deg.to_radians();
                let m =
                    matcap(size, |n| BACKGROUND + normal_cdf((n.z.clamp(-1.0, 1.0).acos() - theta_e.to_radians()) / s));
                for phi in [0.0f32, 135.0] {
                    let (x, y) = pixel_of(size, from_angles(theta_e.to_radians(), phi.to_radians()));
                    let at = image_variance(&m, x, y, &opts);
                    let roi = material_variance(&m, Roi::around(x, y, 3, size), &opts).unwrap();
                    for e in [at.variance / (s * s) - 1.0, roi.nu / (s * s) - 1.0] {
                        println!("{size} edge s {s_deg}° φ {phi}°: {e:+.3}");
                        assert!((-0.10..=0.15).contains(&e), "{size}², s = {s_deg}°, φ = {phi}°: error {e:+.3}");
                    }
                }
            }
        }
    }

    #[test]
    fn each_signature_case_is_reached() {
        let opts = VarianceOptions::default();
        let case_at = |m: &MatCap, b: &Blob| {
            let (x, y) = pixel_of(m.size(), b.centre);
            image_variance(m, x, y, &opts)
        };
        // (a) a 3° blob at 512²: the signature dips after settling (the window's truncation
        // bias shrinks as the window passes the blob's width, before the background lifts it).
        let b = blob(40.0, 20.0, 3.0);
        let e = case_at(&blobs(512, &[blob(40.0, 20.0, 3.0)]), &b);
        assert_eq!(e.case, SignatureCase::Minimum, "{e:?}");
        // (b) a 3° blob at θ 60° on a 128² MatCap (1.7 pixels along θ): the signature rises
        // again right after settling, without a dip.
        let b = blob(60.0, 300.0, 3.0);
        let e = case_at(&blobs(128, &[blob(60.0, 300.0, 3.0)]), &b);
        assert_eq!(e.case, SignatureCase::Inflection, "{e:?}");
        // (c) a blob wider than the widest window never settles: ε* = π/2.
        let b = blob(20.0, 30.0, 40.0);
        let e = case_at(&blobs(256, &[blob(20.0, 30.0, 40.0)]), &b);
        assert_eq!((e.case, e.window), (SignatureCase::Widest, std::f32::consts::FRAC_PI_2), "{e:?}");
        assert!((e.variance / (b.s * b.s) - 1.0).abs() < 0.3, "{e:?}");
        // (d) near-black regions: flat (V_ε = V_W), convex (V_ε > V_W, negative estimates),
        // and the black side of a terminator whose windows reach the light.
        let flat = matcap(128, |_| 0.002);
        let convex = matcap(128, |n| 0.002 + 0.01 * (1.0 - n.z));
        let light = from_angles(0.6, 2.5);
        let lambert = matcap(128, |n| 0.8 * n.dot(light).max(0.0));
        let dark = pixel_of(128, from_angles(1.1, 2.5 + std::f32::consts::PI));
        for (m, (x, y)) in [(&flat, (64, 64)), (&convex, (40, 70)), (&lambert, dark)] {
            assert!(m.pixel(x, y).x < 0.01, "({x}, {y}) is dark");
            assert_eq!(image_variance(m, x, y, &opts).case, SignatureCase::Degenerate, "({x}, {y})");
        }
        let e = material_variance(&flat, Roi { x0: 50, y0: 50, x1: 70, y1: 70 }, &opts).unwrap_err().to_string();
        assert!(e.contains("roi") && e.contains("x 50..70, y 50..70") && e.contains("degenerate"), "{e}");
    }

    /// Synthetic signatures: `(ε, v)` with `ln v` a sum of logistic steps in `ln ε`.
    fn synthetic(shape: impl Fn(f64) -> f64) -> Vec<(f32, f32)> {
        let (lo, hi) = (0.01f64, FRAC_PI_2);
        (0..48)
            .map(|i| {
                let e = lo * (hi / lo).powf(i as f64 / 47.0);
                (e as f32, (0.05 * shape((e / 0.1).ln())).exp() as f32 * 1e-3)
            })
            .collect()
    }

    #[test]
    fn the_rule_follows_figure_4_4_on_synthetic_signatures() {
        let step = |x: f64, at: f64, width: f64| 1.0 / (1.0 + (-(x - at) / width).exp());
        // (a) rise, dip to a minimum at ln(ε/0.1) = 0.5, rise: ε* at the minimum.
        let a = analyze(&synthetic(|x| 10.0 * step(x, -2.0, 0.3) + 2.0 * (x - 0.5).powi(2) * step(x, -0.5, 0.3)));
        assert_eq!(a.case, SignatureCase::Minimum, "{a:?}");
        assert!(((a.window as f64 / 0.1).ln() - 0.5).abs() < 0.3, "{a:?}");
        // (b) rise, plateau, rise, monotone: ε* at the flattest point, between the two.
        let b = analyze(&synthetic(|x| 10.0 * step(x, -2.0, 0.3) + 20.0 * step(x, 1.5, 0.3)));
        assert_eq!(b.case, SignatureCase::Inflection, "{b:?}");
        assert!((-1.2..=0.9).contains(&(b.window as f64 / 0.1).ln()), "{b:?}");
        assert!((b.variance / 1e-3 / (0.5f32).exp() - 1.0).abs() < 0.05, "on the plateau: {b:?}");
        // (c) a rise that settles only at the end: the widest window.
        let c = analyze(&synthetic(|x| 10.0 * step(x, 2.0, 0.5)));
        assert_eq!((c.case, c.window), (SignatureCase::Widest, std::f32::consts::FRAC_PI_2), "{c:?}");
        // (d) negative, or cut by a pole before settling.
        let mut d = synthetic(|x| x);
        d.iter_mut().for_each(|p| p.1 = -p.1);
        assert_eq!(analyze(&d).case, SignatureCase::Degenerate);
        let mut pole = synthetic(|x| 10.0 * step(x, 2.0, 0.5));
        pole[30..].iter_mut().for_each(|p| p.1 = -1.0);
        assert_eq!(analyze(&pole).case, SignatureCase::Degenerate);
        assert_eq!(analyze(&[]).case, SignatureCase::Degenerate);
    }

    #[test]
    fn find_roi_lands_on_the_sharp_feature() {
        let opts = VarianceOptions::default();
        for size in [128usize, 256, 512] {
            let (sharp, wide) = (blob(50.0, 40.0, 4.0), blob(30.0, 220.0, 15.0));
            let target = pixel_of(size, sharp.centre);
            let light = from_angles(0.6, 2.5);
            let two = matcap(size, |n| BACKGROUND + sharp.at(n) + wide.at(n));
            // A Lambertian gradient with a terminator: its dark side has small estimates for
            // the wrong reason, which the search must not take.
            let lambert = matcap(size, |n| 0.7 * n.dot(light).max(0.0) + sharp.at(n));
            for (name, m) in [
                ("two blobs", two.clone()),
                ("Lambert + blob", lambert.clone()),
                ("two blobs, 8-bit", quantized(&two)),
                ("Lambert + blob, 8-bit", quantized(&lambert)),
            ] {
                let roi = find_roi(&m, 4, &opts).unwrap();
                assert!(roi.x1 - roi.x0 == 9 && roi.y1 - roi.y0 == 9, "{roi:?}");
                let auto = material_variance(&m, roi, &opts).unwrap();
                let manual = material_variance(&m, Roi::around(target.0, target.1, 4, size), &opts).unwrap();
                let (dx, dy) = (auto.pixel.0.abs_diff(target.0), auto.pixel.1.abs_diff(target.1));
                println!("{size} {name}: {roi:?}, ν auto/manual {:.4}", auto.nu / manual.nu);
                assert!(
                    dx.max(dy) <= 1 + size / 64,
                    "{size}² {name}: ν at {:?}, the sharp blob at {target:?}",
                    auto.pixel
                );
                assert!((auto.nu / manual.nu - 1.0).abs() < 0.01, "{size}² {name}: {} vs {}", auto.nu, manual.nu);
            }
        }
    }

    #[test]
    fn the_base_colour_is_the_brightest_pixel() {
        let size = 64;
        let mut img = Image::filled(size, size, 3, 0.0);
        for y in 0..size {
            for x in 0..size {
                if let Some(n) = pixel_normal(size, x, y) {
                    let c = Vec3::new(0.3, 0.25, 0.2) * n.z + Vec3::new(0.1, 0.5, 0.9) * blob(40.0, 60.0, 8.0).at(n);
                    img.data[(y * size + x) * 3..][..3].copy_from_slice(&c.to_array());
                }
            }
        }
        let m = MatCap::new("matcap", &img).unwrap();
        let (colour, (x, y)) = base_colour(&m);
        let brightest = (0..size * size)
            .map(|i| (i % size, i / size))
            .filter(|&(x, y)| pixel_normal(size, x, y).is_some())
            .max_by(|a, b| luminance(m.pixel(a.0, a.1)).total_cmp(&luminance(m.pixel(b.0, b.1))))
            .unwrap();
        assert_eq!((x, y), brightest);
        assert_eq!(colour, m.pixel(x, y));
        assert!(colour.z > colour.x, "the bluish highlight, not the warm diffuse: {colour}");
    }

    #[test]
    fn bad_input_is_refused_with_what_is_wrong() {
        let m = blobs(64, &[blob(30.0, 0.0, 6.0)]);
        let opts = VarianceOptions::default();
        let err = |r: Result<MaterialVariance>| r.unwrap_err().to_string();
        let e = err(material_variance(&m, Roi { x0: 10, y0: 10, x1: 10, y1: 20 }, &opts));
        assert!(e.contains("roi") && e.contains("x 10..10, y 10..20") && e.contains("empty"), "{e}");
        let e = err(material_variance(&m, Roi { x0: 60, y0: 10, x1: 70, y1: 20 }, &opts));
        assert!(e.contains("roi") && e.contains("x 60..70") && e.contains("beyond the 64x64"), "{e}");
        let e = err(material_variance(&m, Roi { x0: 0, y0: 0, x1: 3, y1: 3 }, &opts));
        assert!(e.contains("roi") && e.contains("no pixel of the sphere"), "{e}");
        let few = VarianceOptions { windows: 3, ..opts };
        for e in [few.validate().unwrap_err().to_string(), err(material_variance(&m, Roi::around(40, 32, 2, 64), &few))]
        {
            assert!(e.contains("windows") && e.contains('3'), "{e}");
        }
        assert!(find_roi(&m, 4, &few).unwrap_err().to_string().contains("windows"));
        for bad in [0.5, f32::NAN] {
            let e = VarianceOptions { min_window_pixels: bad, ..opts }.validate().unwrap_err().to_string();
            assert!(e.contains("min_window_pixels"), "{e}");
        }
        let wide = VarianceOptions { min_window_pixels: 60.0, ..opts };
        let e = err(material_variance(&m, Roi::around(40, 32, 2, 64), &wide));
        assert!(e.contains("min_window_pixels") && e.contains("64x64"), "{e}");
        assert!(signature(&m, 40, 32, &few).is_empty() && signature(&m, 0, 0, &opts).is_empty());
        assert_eq!(image_variance(&m, 0, 0, &opts).case, SignatureCase::Degenerate, "outside the disk");
        let black = matcap(64, |_| 0.0);
        assert!(find_roi(&black, 4, &opts).unwrap_err().to_string().contains("matcap"));
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let m = quantized(&blobs(256, &[blob(50.0, 40.0, 4.0), blob(30.0, 220.0, 15.0)]));
        let opts = VarianceOptions::default();
        let runs: Vec<(MaterialVariance, Roi)> = [1, 2, 3]
            .iter()
            .map(|&t| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap();
                pool.install(|| {
                    let roi = find_roi(&m, 6, &opts).unwrap();
                    (material_variance(&m, Roi { x0: 180, y0: 40, x1: 230, y1: 90 }, &opts).unwrap(), roi)
                })
            })
            .collect();
        for r in &runs[1..] {
            assert_eq!(r.0.nu.to_bits(), runs[0].0.nu.to_bits());
            assert_eq!((r.0.pixel, r.0.used, r.1), (runs[0].0.pixel, runs[0].0.used, runs[0].1));
        }
    }

    #[test]
    fn the_luminance_plane_reads_like_matcap_sample() {
        let m = blobs(64, &[blob(30.0, 0.0, 6.0), blob(70.0, 200.0, 10.0)]);
        let plane = Plane::new(&m);
        let mut rng = crate::core::test_rng::Rng(7);
        for _ in 0..2000 {
            let n = Vec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)).normalize_or(Vec3::Z);
            let (a, b) = (plane.at(n), luminance(m.sample(n)));
            assert!((a - b).abs() <= 1e-6 * b.abs().max(1.0), "{n}: {a} vs {b}");
        }
    }

    #[test]
    fn signatures_span_the_windows() {
        let m = blobs(128, &[blob(30.0, 0.0, 6.0)]);
        let opts = VarianceOptions { windows: 20, ..VarianceOptions::default() };
        let sig = signature(&m, 90, 64, &opts);
        assert_eq!(sig.len(), 20);
        assert!((sig[0].0 - 2.0 * 2.0 / 128.0).abs() < 1e-6 && sig[19].0 == std::f32::consts::FRAC_PI_2);
        assert!(sig.windows(2).all(|p| p[1].0 > p[0].0));
        let (x, y) = pixel_of(128, blob(30.0, 0.0, 6.0).centre);
        assert_eq!(analyze(&signature(&m, x, y, &opts)), image_variance(&m, x, y, &opts), "at the peak");
    }

    /// Prints the time of a 16×16 ROI on a 512² MatCap (run with `--nocapture`); the target is
    /// ≤ 10 ms on 2 cores. Not asserted: timings depend on the machine.
    #[test]
    fn time_of_a_16x16_roi_at_512() {
        let b = blob(40.0, 20.0, 3.0);
        let m = blobs(512, &[blob(40.0, 20.0, 3.0)]);
        let (x, y) = pixel_of(512, b.centre);
        let roi = Roi { x0: x - 8, y0: y - 8, x1: x + 8, y1: y + 8 };
        let opts = VarianceOptions::default();
        let best = (0..5)
            .map(|_| {
                let t = std::time::Instant::now();
                std::hint::black_box(material_variance(&m, roi, &opts).unwrap());
                t.elapsed().as_secs_f64() * 1e3
            })
            .fold(f64::INFINITY, f64::min);
        println!("16x16 ROI on 512²: {best:.2} ms (best of 5, {} threads)", rayon::current_num_threads());
    }
}
