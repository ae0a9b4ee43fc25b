//! Reflection transport: the edited reflection read from the rendered image nearby.
//!
//! A bump turns the reflected direction r of pixel p into r~. Where the same object shows r~
//! at a pixel q close to p (the rendered direction r(q) equals r~), the image already holds
//! what p should now reflect, at the image's full resolution and with whatever the scene put
//! in that direction (nearby geometry, occlusion, detail finer than the map). The reflection
//! change at p is then taken from there:
//!
//! ```text
//! R~(p) = max(0, R0(p) + S(p)·(T(q) − T(p))),   T = F(R0) / S
//! ```
//!
//! with S the specular colour and F an edge-preserving denoiser of the reflection pass: the
//! guided filter of He, Sun and Tang (ECCV 2010) with the beauty as guide, per channel, over a
//! (2·[`FILTER_RADIUS`] + 1)² window of the object's own pixels, clamped to the window's
//! range of R0 (no halo at a strong edge). The beauty is what a production render denoises;
//! the light passes keep their Monte Carlo noise, which moving by a few pixels would
//! otherwise double. Where the beauty is the passes' sum (not denoised, see
//! [`DENOISED_BEAUTY`]) F is the identity. Pixels brighter than their neighbours by
//! [`OUTLIER_FACTOR`] (fireflies) are no source.
//!
//! q is found by Newton's method on r(q) = r~ from q = p, with r(q) interpolated bilinearly
//! between pixel centres and its Jacobian by central differences. The transport is used only
//! where the search converges to within [`TOLERANCE`] of r~, at most
//! [`TransportOptions::max_distance`] pixels from p, among pixels of p's object whose normal
//! is a whole-surface sample (stored length ≥ [`INNER_NORMAL_LENGTH`], coverage ≥
//! [`INNER_COVERAGE`]). Elsewhere (a direction the object does not show nearby, a flat
//! region where r does not change from pixel to pixel, silhouettes) the map's change stands.
//!
//! Every pixel's transport reads the inputs only, so the result depends on neither the
//! order nor the thread count.

use super::camera::{reflect_view, ViewVectors};
use super::environments::Environments;
use super::frame::{FrameInputs, NormalDecoder};
use super::image::ImageView;
use glam::{DVec3, Vec3};
use rayon::prelude::*;

/// Half-width, in pixels, of the guided filter's window.
pub const FILTER_RADIUS: usize = 2;
/// The guided filter's regularization, relative to the square of the object's mean beauty
/// per channel: ε = FILTER_EPSILON·mean(I)².
pub const FILTER_EPSILON: f64 = 1e-3;
/// Largest angle (radians) between r(q) and r~ at which q is used: 1°.
pub const TOLERANCE: f32 = 0.25 * std::f32::consts::PI / 180.0;
/// Newton steps of the search for q.
pub const ITERATIONS: usize = 6;
/// Longest Newton step, in pixels.
pub const MAX_STEP: f32 = 3.0;
/// Stored normal length from which a pixel is a whole-surface sample.
pub const INNER_NORMAL_LENGTH: f32 = 0.99;
/// Coverage from which a pixel is a whole-surface sample.
pub const INNER_COVERAGE: f32 = 0.999;
/// Default [`TransportOptions::max_distance`], in pixels.
pub const DEFAULT_MAX_DISTANCE: f32 = 8.0;
/// Largest accepted [`TransportOptions::max_distance`], in pixels.
pub const MAX_DISTANCE_LIMIT: f32 = 64.0;

/// Where the transport is looked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransportOptions {
    /// Farthest q from p, in pixels; 0 turns the transport off.
    pub max_distance: f32,
    /// Edited pixels whose stored normal is shorter than this are not reshaded (see
    /// `RecompositeParams::min_normal_length`); their transport is not searched.
    pub min_normal_length: f32,
}

/// The transported reflection changes `T(q) − T(p)` of one frame's edited pixels.
#[derive(Debug, Clone, Default)]
pub struct Transport {
    /// The box the changes cover: columns `x0..x0 + w`, rows `y0..y0 + h`.
    x0: usize,
    y0: usize,
    w: usize,
    h: usize,
    /// Per pixel of the box, the change (RGB), NaN where there is none.
    change: Vec<[f32; 3]>,
    /// Pixels with a change.
    pub transported: usize,
}

impl Transport {
    /// The transported change `T(q) − T(p)` of pixel (x, y), if it has one.
    #[inline]
    pub fn at(&self, x: usize, y: usize) -> Option<[f32; 3]> {
        let (dx, dy) = (x.wrapping_sub(self.x0), y.wrapping_sub(self.y0));
        if dx >= self.w || dy >= self.h {
            return None;
        }
        let c = self.change[dy * self.w + dx];
        (!c[0].is_nan()).then_some(c)
    }
}

/// A pixel of the box, as the search reads it.
#[derive(Debug, Clone, Copy)]
struct Sample {
    /// Index of the object in the environments; `NONE` outside every object, or where the
    /// pixel is not a whole-surface sample.
    object: u32,
    /// The rendered reflected direction (camera space, unit).
    r: Vec3,
}

const NONE: u32 = u32::MAX;

/// The transport of every edited pixel of the objects of `envs`, or `None` when there is
/// nothing to transport (transport off, no reflection pass, no object). Objects without a
/// reflection map (too few pixels for one) are transported too: the image is what they have.
pub fn transport(
    frame: &FrameInputs,
    modified: &ImageView,
    envs: &Environments,
    options: &TransportOptions,
    decoder: &NormalDecoder,
    views: &ViewVectors,
) -> Option<Transport> {
    let reflection = frame.reflection.as_ref()?;
    if options.max_distance <= 0.0 || envs.is_empty() {
        return None;
    }
    let (width, height) = (frame.width(), frame.height());
    let object_at = |x: usize, y: usize| -> Option<usize> {
        let id = frame.id_at(x, y)?;
        envs.index_of(id)
    };
    // The box of the objects' pixels, grown by the search distance.
    let rows: Vec<Option<(usize, usize)>> = (0..height)
        .into_par_iter()
        .map(|y| {
            let mut span: Option<(usize, usize)> = None;
            for x in 0..width {
                if object_at(x, y).is_some() {
                    span = Some(span.map_or((x, x), |(a, _)| (a, x)));
                }
            }
            span
        })
        .collect();
    let ys: Vec<usize> = (0..height).filter(|&y| rows[y].is_some()).collect();
    let (&ya, &yb) = (ys.first()?, ys.last()?);
    let xa = rows.iter().flatten().map(|s| s.0).min()?;
    let xb = rows.iter().flatten().map(|s| s.1).max()?;
    let grow = options.max_distance.ceil() as usize + FILTER_RADIUS + 2;
    let (x0, y0) = (xa.saturating_sub(grow), ya.saturating_sub(grow));
    let (x1, y1) = ((xb + grow + 1).min(width), (yb + grow + 1).min(height));
    let (w, h) = (x1 - x0, y1 - y0);

    let coverage = |x: usize, y: usize| frame.alpha.as_ref().map_or(1.0, |a| a.pixel(x, y)[frame.alpha_channel]);
    // The samples, the beauty I, the reflection term P = R0 and its colour S.
    let pixels: Vec<(Sample, [Vec3; 4])> = (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (x, y) = (x0 + i % w, y0 + i / w);
            let none = (Sample { object: NONE, r: Vec3::ZERO }, [Vec3::ZERO; 4]);
            let Some(k) = object_at(x, y) else { return none };
            let Ok((n, len)) = decoder.decode(frame.normal.pixel(x, y)) else { return none };
            let i_rgb = Vec3::from_slice(&frame.beauty.pixel(x, y)[..3]);
            let p = reflection.total_at(x, y);
            let s = reflection.color_at(x, y);
            let d0 = frame.diffuse.total_at(x, y);
            let whole = len >= INNER_NORMAL_LENGTH && coverage(x, y) >= INNER_COVERAGE;
            if !(whole && i_rgb.is_finite() && p.is_finite() && s.is_finite() && d0.is_finite()) {
                return none;
            }
            (Sample { object: k as u32, r: reflect_view(n, views.at(x, y)) }, [i_rgb, p, s, d0])
        })
        .collect();
    let mut samples: Vec<Sample> = pixels.iter().map(|p| p.0).collect();
    let source = denoised_light(&pixels, w, h, envs.len());
    drop(pixels);
    reject_outliers(&mut samples, &source, w, h);

    let max_distance = options.max_distance;
    let change: Vec<[f32; 3]> = (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (bx, by) = (i % w, i / w);
            let (x, y) = (x0 + bx, y0 + by);
            let nan = [f32::NAN; 3];
            let here = samples[i];
            if here.object == NONE || source[i][0].is_nan() {
                return nan;
            }
            let (n_raw, m_raw) = (frame.normal.pixel(x, y), modified.pixel(x, y));
            if n_raw[..3] == m_raw[..3] {
                return nan;
            }
            let Ok((_, len)) = decoder.decode(n_raw) else { return nan };
            let Ok((m, _)) = decoder.decode(m_raw) else { return nan };
            if len < options.min_normal_length {
                return nan;
            }
            let target = reflect_view(m, views.at(x, y));
            let grid = Grid { samples: &samples, w, h, object: here.object };
            match grid.find(bx as f32, by as f32, target, max_distance) {
                Some((qx, qy)) => match grid.bilinear(&source, qx, qy) {
                    Some(t) => [t[0] - source[i][0], t[1] - source[i][1], t[2] - source[i][2]],
                    None => nan,
                },
                None => nan,
            }
        })
        .collect();
    let transported = change.iter().filter(|c| !c[0].is_nan()).count();
    Some(Transport { x0, y0, w, h, change, transported })
}

/// The box's samples, as seen from one object.
struct Grid<'a> {
    samples: &'a [Sample],
    w: usize,
    h: usize,
    object: u32,
}

impl Grid<'_> {
    #[inline]
    fn ours(&self, x: usize, y: usize) -> bool {
        x < self.w && y < self.h && self.samples[y * self.w + x].object == self.object
    }

    /// The top-left corner and weights of the bilinear footprint of (qx, qy), if its four
    /// pixels are the object's.
    #[inline]
    fn footprint(&self, qx: f32, qy: f32) -> Option<(usize, usize, f32, f32)> {
        if !(qx >= 0.0 && qy >= 0.0) {
            return None;
        }
        let (x, y) = (qx.floor() as usize, qy.floor() as usize);
        let (x, y) = (x.min(self.w.saturating_sub(2)), y.min(self.h.saturating_sub(2)));
        let ok = self.ours(x, y) && self.ours(x + 1, y) && self.ours(x, y + 1) && self.ours(x + 1, y + 1);
        ok.then(|| (x, y, (qx - x as f32).clamp(0.0, 1.0), (qy - y as f32).clamp(0.0, 1.0)))
    }

    fn bilinear(&self, field: &[[f32; 3]], qx: f32, qy: f32) -> Option<[f32; 3]> {
        let (x, y, fx, fy) = self.footprint(qx, qy)?;
        let at = |x: usize, y: usize| field[y * self.w + x];
        let (a, b, c, d) = (at(x, y), at(x + 1, y), at(x, y + 1), at(x + 1, y + 1));
        let mut out = [0.0; 3];
        for k in 0..3 {
            let top = a[k] * (1.0 - fx) + b[k] * fx;
            let bottom = c[k] * (1.0 - fx) + d[k] * fx;
            out[k] = top * (1.0 - fy) + bottom * fy;
        }
        (!out[0].is_nan()).then_some(out)
    }

    fn direction(&self, qx: f32, qy: f32) -> Option<Vec3> {
        let (x, y, fx, fy) = self.footprint(qx, qy)?;
        let at = |x: usize, y: usize| self.samples[y * self.w + x].r;
        let top = at(x, y).lerp(at(x + 1, y), fx);
        let bottom = at(x, y + 1).lerp(at(x + 1, y + 1), fx);
        Some(top.lerp(bottom, fy))
    }

    /// ∂r/∂x and ∂r/∂y at the pixel nearest (qx, qy), by central differences over the
    /// object's pixels.
    fn jacobian(&self, qx: f32, qy: f32) -> Option<(Vec3, Vec3)> {
        let (x, y) = (qx.round() as usize, qy.round() as usize);
        if x == 0 || y == 0 {
            return None;
        }
        let ok =
            self.ours(x, y) && self.ours(x - 1, y) && self.ours(x + 1, y) && self.ours(x, y - 1) && self.ours(x, y + 1);
        if !ok {
            return None;
        }
        let at = |x: usize, y: usize| self.samples[y * self.w + x].r;
        Some(((at(x + 1, y) - at(x - 1, y)) * 0.5, (at(x, y + 1) - at(x, y - 1)) * 0.5))
    }

    /// Newton's method on r(q) = `target` from (px, py); the point found, if it is within
    /// [`TOLERANCE`] of the target and `max_distance` of the start.
    fn find(&self, px: f32, py: f32, target: Vec3, max_distance: f32) -> Option<(f32, f32)> {
        let (mut qx, mut qy) = (px, py);
        let (wmax, hmax) = ((self.w - 1) as f32, (self.h - 1) as f32);
        for _ in 0..ITERATIONS {
            let r = self.direction(qx, qy)?;
            let (jx, jy) = self.jacobian(qx, qy)?;
            let e = target - r;
            // The normal equations of the 3×2 system J·Δ = e.
            let (a, b, c) = (jx.dot(jx) + 1e-9, jx.dot(jy), jy.dot(jy) + 1e-9);
            let (gx, gy) = (jx.dot(e), jy.dot(e));
            let det = a * c - b * b;
            if det.is_nan() || det <= 0.0 {
                return None;
            }
            let (mut dx, mut dy) = ((c * gx - b * gy) / det, (a * gy - b * gx) / det);
            let step = (dx * dx + dy * dy).sqrt();
            if step > MAX_STEP {
                (dx, dy) = (dx * MAX_STEP / step, dy * MAX_STEP / step);
            }
            qx = (qx + dx).clamp(0.0, wmax);
            qy = (qy + dy).clamp(0.0, hmax);
        }
        let r = self.direction(qx, qy)?.normalize_or_zero();
        let close = r.dot(target).clamp(-1.0, 1.0).acos() < TOLERANCE;
        let near = (qx - px).hypot(qy - py) <= max_distance;
        (close && near).then_some((qx, qy))
    }
}

/// Relative difference between the beauty and the passes' sum from which the beauty counts
/// as denoised (and the reflection pass is filtered with it as guide).
pub const DENOISED_BEAUTY: f32 = 1.0 / 256.0;

/// A pixel whose T is brighter than [`OUTLIER_FACTOR`] times the median of its 3×3
/// neighbours of the same object (a firefly the guide kept) is no source of the transport.
pub const OUTLIER_FACTOR: f32 = 4.0;

/// Takes the outliers of T (see [`OUTLIER_FACTOR`]) out of the samples.
fn reject_outliers(samples: &mut [Sample], source: &[[f32; 3]], w: usize, h: usize) {
    let luminance = |t: &[f32; 3]| t[0] + t[1] + t[2];
    let outlier: Vec<bool> = (0..w * h)
        .into_par_iter()
        .map(|i| {
            let object = samples[i].object;
            let own = luminance(&source[i]);
            if object == NONE || own.is_nan() || own <= 0.0 {
                return false;
            }
            let (x, y) = ((i % w) as isize, (i / w) as isize);
            let mut around = [0f32; 8];
            let mut n = 0;
            for (dx, dy) in [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)] {
                let (xx, yy) = (x + dx, y + dy);
                if xx < 0 || yy < 0 || xx >= w as isize || yy >= h as isize {
                    continue;
                }
                let j = yy as usize * w + xx as usize;
                let l = luminance(&source[j]);
                if samples[j].object == object && l.is_finite() {
                    around[n] = l;
                    n += 1;
                }
            }
            if n < 3 {
                return false;
            }
            let around = &mut around[..n];
            around.sort_unstable_by(f32::total_cmp);
            own > OUTLIER_FACTOR * around[n / 2]
        })
        .collect();
    for (s, o) in samples.iter_mut().zip(outlier) {
        if o {
            s.object = NONE;
        }
    }
}

/// T = F(R0) / S over the box (NaN where it is not known): F the guided filter of R0 with
/// the beauty as guide, per channel, over the window's pixels of the centre's object.
fn denoised_light(pixels: &[(Sample, [Vec3; 4])], w: usize, h: usize, objects: usize) -> Vec<[f32; 3]> {
    // ε per object and channel, from the object's mean beauty.
    let mut sums = vec![(DVec3::ZERO, 0usize); objects];
    for (s, [i, ..]) in pixels {
        if s.object != NONE {
            let e = &mut sums[s.object as usize];
            e.0 += i.as_dvec3();
            e.1 += 1;
        }
    }
    // Objects whose beauty is the passes' sum (not denoised) have nothing to gain from the
    // filter: T is R0 / S there.
    let mut filters = vec![false; objects];
    for (s, [i, p, _, d0]) in pixels {
        if s.object != NONE {
            let sum = *p + *d0;
            let off = (*i - sum).abs().max_element();
            if off > DENOISED_BEAUTY * i.abs().max_element().max(1e-6) {
                filters[s.object as usize] = true;
            }
        }
    }
    let eps: Vec<DVec3> = sums
        .iter()
        .map(|(sum, n)| {
            let mean = *sum / (*n).max(1) as f64;
            FILTER_EPSILON * mean * mean + DVec3::splat(1e-12)
        })
        .collect();
    let r = FILTER_RADIUS as isize;
    let window = |x: usize, y: usize, object: u32, f: &mut dyn FnMut(usize)| {
        for dy in -r..=r {
            let yy = y as isize + dy;
            if yy < 0 || yy >= h as isize {
                continue;
            }
            for dx in -r..=r {
                let xx = x as isize + dx;
                if xx < 0 || xx >= w as isize {
                    continue;
                }
                let j = yy as usize * w + xx as usize;
                if pixels[j].0.object == object {
                    f(j);
                }
            }
        }
    };
    // The linear coefficients (a, b) of each window, P ≈ a·I + b.
    let coefficients: Vec<(DVec3, DVec3)> = (0..w * h)
        .into_par_iter()
        .map(|i| {
            let object = pixels[i].0.object;
            if object == NONE {
                return (DVec3::ZERO, DVec3::ZERO);
            }
            let (mut n, mut si, mut sp, mut sip, mut sii) = (0.0, DVec3::ZERO, DVec3::ZERO, DVec3::ZERO, DVec3::ZERO);
            window(i % w, i / w, object, &mut |j| {
                let (gi, gp) = (pixels[j].1[0].as_dvec3(), pixels[j].1[1].as_dvec3());
                n += 1.0;
                si += gi;
                sp += gp;
                sip += gi * gp;
                sii += gi * gi;
            });
            let (mi, mp) = (si / n, sp / n);
            let cov = sip / n - mi * mp;
            let var = sii / n - mi * mi;
            let a = cov / (var + eps[object as usize]);
            (a, mp - a * mi)
        })
        .collect();
    (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (sample, [guide, _, colour, _]) = pixels[i];
            if sample.object == NONE {
                return [f32::NAN; 3];
            }
            if !filters[sample.object as usize] {
                let p = pixels[i].1[1];
                return std::array::from_fn(|c| if colour[c] > 1e-6 { p[c] / colour[c] } else { f32::NAN });
            }
            let (mut n, mut sa, mut sb) = (0.0, DVec3::ZERO, DVec3::ZERO);
            let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
            window(i % w, i / w, sample.object, &mut |j| {
                n += 1.0;
                sa += coefficients[j].0;
                sb += coefficients[j].1;
                let p = pixels[j].1[1].as_dvec3();
                (lo, hi) = (lo.min(p), hi.max(p));
            });
            // Within the window's own range: no halo at a strong edge of the guide.
            let filtered = ((sa / n) * guide.as_dvec3() + sb / n).clamp(lo, hi);
            let mut t = [f32::NAN; 3];
            for c in 0..3 {
                let s = colour[c] as f64;
                if s > 1e-6 {
                    t[c] = (filtered[c] / s) as f32;
                }
            }
            if t.iter().any(|v| !v.is_finite()) {
                return [f32::NAN; 3];
            }
            t
        })
        .collect()
}
