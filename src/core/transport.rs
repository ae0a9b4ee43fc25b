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
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};

/// Half-width, in pixels, of the guided filter's window.
pub const FILTER_RADIUS: usize = 2;
/// The guided filter's regularization, relative to the square of the object's mean beauty
/// per channel: ε = FILTER_EPSILON·mean(I)².
pub const FILTER_EPSILON: f64 = 1e-3;
/// Largest angle (radians) between r(q) and r~ at which q is used: 0.25°.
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
    /// Per pixel of the box, the change (RGB), where there is one.
    change: Change,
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
        self.change.get(dy * self.w + dx)
    }
}

/// Changes of a few pixels among many: the values (zero pages until written) and a bit per
/// pixel saying which hold one.
#[derive(Debug, Clone, Default)]
struct Change {
    values: Vec<[f32; 3]>,
    has: Vec<u64>,
}

impl Change {
    fn new(n: usize) -> Self {
        Change { values: vec![[0.0; 3]; n], has: vec![0; n.div_ceil(64)] }
    }

    fn set(&mut self, i: usize, v: [f32; 3]) {
        self.values[i] = v;
        self.has[i / 64] |= 1 << (i % 64);
    }

    #[inline]
    fn get(&self, i: usize) -> Option<[f32; 3]> {
        (self.has[i / 64] >> (i % 64) & 1 == 1).then(|| self.values[i])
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

/// The transport of every edited pixel of the objects of `envs` whose reflection is reshaded
/// ([`ObjectEnvironment::reshades_reflection`]), or `None` when there is nothing to
/// transport (transport off, no reflection pass, no such object). Objects without a
/// reflection map because they were too small for one are transported too: the image is
/// what they have.
///
/// [`ObjectEnvironment::reshades_reflection`]: super::environments::ObjectEnvironment::reshades_reflection
///
/// The search runs first, on the rendered directions alone; the denoised light T is then
/// computed only where a found q or its pixel p reads it (and the filter's coefficients only
/// within a window of those pixels), so the cost follows the pixels transported.
pub fn transport(
    frame: &FrameInputs,
    modified: &ImageView,
    envs: &Environments,
    options: &TransportOptions,
    decoder: &NormalDecoder,
    views: &ViewVectors,
) -> Option<Transport> {
    let reflection = frame.reflection.as_ref()?;
    let reshaded: Vec<bool> = envs.objects().iter().map(|o| o.reshades_reflection()).collect();
    if options.max_distance <= 0.0 || !reshaded.contains(&true) {
        return None;
    }
    let index_of = |id: f32| envs.index_of(id).filter(|&k| reshaded[k]);
    let (width, height) = (frame.width(), frame.height());
    let object_at = |x: usize, y: usize| -> Option<usize> { index_of(frame.id_at(x, y)?) };
    let grow = options.max_distance.ceil() as usize + FILTER_RADIUS + 2;
    let (x0, y0, w, h) = window(width, height, grow, &object_at)?;
    let n = w * h;

    // The samples: the object and rendered direction of every whole-surface pixel.
    let coverage = |x: usize, y: usize| frame.alpha.as_ref().map_or(1.0, |a| a.pixel(x, y)[frame.alpha_channel]);
    let light_at = |i: usize| -> Light {
        let (x, y) = (x0 + i % w, y0 + i / w);
        Light {
            guide: Vec3::from_slice(&frame.beauty.pixel(x, y)[..3]),
            p: reflection.total_at(x, y),
            colour: reflection.color_at(x, y),
        }
    };
    let mut samples = vec![Sample { object: NONE, r: Vec3::ZERO }; n];
    // Objects whose beauty is not the passes' sum (denoised): their R0 is filtered. A
    // denoiser changes most pixels, so one pixel in 4×4 is enough to tell.
    let denoised: Vec<AtomicBool> = (0..envs.len()).map(|_| AtomicBool::new(false)).collect();
    samples.par_chunks_mut(w).enumerate().for_each(|(by, row)| {
        let y = y0 + by;
        let ids = frame.id_row(y);
        let mut last: Option<(u32, Option<usize>)> = None;
        for (bx, sample) in row.iter_mut().enumerate() {
            let x = x0 + bx;
            let Some(id) = ids.at(x) else { continue };
            let k = match last {
                Some((bits, k)) if bits == id.to_bits() => k,
                _ => index_of(id),
            };
            last = Some((id.to_bits(), k));
            let Some(k) = k else { continue };
            let Ok((nrm, len)) = decoder.decode(frame.normal.pixel(x, y)) else { continue };
            if !(len >= INNER_NORMAL_LENGTH && coverage(x, y) >= INNER_COVERAGE) {
                continue;
            }
            *sample = Sample { object: k as u32, r: reflect_view(nrm, views.at(x, y)) };
            if x % 4 == 0 && y % 4 == 0 && !denoised[k].load(Relaxed) {
                let guide = Vec3::from_slice(&frame.beauty.pixel(x, y)[..3]);
                let sum = reflection.total_at(x, y) + frame.diffuse.total_at(x, y);
                let off = (guide - sum).abs().max_element();
                if off.is_finite() && off > DENOISED_BEAUTY * guide.abs().max_element().max(1e-6) {
                    denoised[k].store(true, Relaxed);
                }
            }
        }
    });
    let denoised: Vec<bool> = denoised.into_iter().map(AtomicBool::into_inner).collect();

    // The search: q of every edited pixel that has one, in pixel order.
    let max_distance = options.max_distance;
    // Whole-surface samples are long enough to be reshaded unless the threshold is higher.
    let check_length = options.min_normal_length > INNER_NORMAL_LENGTH;
    let grid = Grid { samples: &samples, w, h };
    let found: Vec<(usize, f32, f32)> = (0..h)
        .into_par_iter()
        .flat_map_iter(|by| {
            let (grid, samples) = (&grid, &samples);
            let y = y0 + by;
            (0..w).filter_map(move |bx| {
                let i = by * w + bx;
                let here = samples[i];
                if here.object == NONE {
                    return None;
                }
                let x = x0 + bx;
                let (n_raw, m_raw) = (frame.normal.pixel(x, y), modified.pixel(x, y));
                if n_raw[..3] == m_raw[..3] {
                    return None;
                }
                if check_length && decoder.decode(n_raw).map_or(true, |(_, len)| len < options.min_normal_length) {
                    return None;
                }
                let (m, _) = decoder.decode(m_raw).ok()?;
                let target = reflect_view(m, views.at(x, y));
                grid.find(here.object, (bx, by), target, max_distance).map(|(qx, qy)| (i, qx, qy))
            })
        })
        .collect();

    let needed = light_needed(&found, &grid, n);
    let t = denoised_light(&samples, &light_at, &needed, &denoised, w, h, envs.len());

    let changes = transported_changes(&found, &samples, &grid, &t);
    let mut change = Change::new(n);
    for (i, c) in &changes {
        change.set(*i, *c);
    }
    Some(Transport { x0, y0, w, h, change, transported: changes.len() })
}

/// The box of the pixels `object_at` finds an object at, grown by `grow` and cut to the
/// frame: `(x0, y0, w, h)`; `None` when no pixel has one.
fn window(
    width: usize,
    height: usize,
    grow: usize,
    object_at: &(impl Fn(usize, usize) -> Option<usize> + Sync),
) -> Option<(usize, usize, usize, usize)> {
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
    let (x0, y0) = (xa.saturating_sub(grow), ya.saturating_sub(grow));
    let (x1, y1) = ((xb + grow + 1).min(width), (yb + grow + 1).min(height));
    Some((x0, y0, x1 - x0, y1 - y0))
}

/// Where the denoised light T is read: at each found pixel p and around its q's footprint
/// (the 3×3 neighbours of each pixel the bilinear lookup or the outlier test reads).
fn light_needed(found: &[(usize, f32, f32)], grid: &Grid, n: usize) -> Vec<bool> {
    let (w, h) = (grid.w, grid.h);
    let needed: Vec<AtomicBool> = (0..n).map(|_| AtomicBool::new(false)).collect();
    found.par_iter().for_each(|&(i, qx, qy)| {
        let (px, py) = (i % w, i / w);
        let (cx, cy) = grid.corner(qx, qy);
        for (x, y, reach) in [(px, py, 1), (cx, cy, 2)] {
            for yy in y.saturating_sub(1)..(y + reach + 1).min(h) {
                for xx in x.saturating_sub(1)..(x + reach + 1).min(w) {
                    needed[yy * w + xx].store(true, Relaxed);
                }
            }
        }
    });
    needed.into_iter().map(AtomicBool::into_inner).collect()
}

/// The change T(q) − T(p) of every found pixel whose p and q's four corners are no
/// outliers and whose change is finite, in the order of `found`.
fn transported_changes(
    found: &[(usize, f32, f32)],
    samples: &[Sample],
    grid: &Grid,
    t: &[[f32; 3]],
) -> Vec<(usize, [f32; 3])> {
    let (w, h) = (grid.w, grid.h);
    found
        .par_iter()
        .filter_map(|&(i, qx, qy)| {
            if outlier(samples, t, w, h, i) {
                return None;
            }
            let (cx, cy) = grid.corner(qx, qy);
            for j in [cy * w + cx, cy * w + cx + 1, (cy + 1) * w + cx, (cy + 1) * w + cx + 1] {
                if outlier(samples, t, w, h, j) {
                    return None;
                }
            }
            let tq = grid.bilinear(samples[i].object, t, qx, qy)?;
            let tp = t[i];
            let change: [f32; 3] = std::array::from_fn(|c| tq[c] - tp[c]);
            change.iter().all(|v| v.is_finite()).then_some((i, change))
        })
        .collect()
}

/// What the denoiser reads of a pixel: the beauty (its guide), R0 and the specular colour.
#[derive(Debug, Clone, Copy, Default)]
struct Light {
    guide: Vec3,
    p: Vec3,
    colour: Vec3,
}

/// The box's samples.
struct Grid<'a> {
    samples: &'a [Sample],
    w: usize,
    h: usize,
}

impl Grid<'_> {
    #[inline]
    fn is(&self, object: u32, x: usize, y: usize) -> bool {
        x < self.w && y < self.h && self.samples[y * self.w + x].object == object
    }

    /// The top-left pixel of the bilinear footprint of (qx, qy) (qx, qy ≥ 0).
    #[inline]
    fn corner(&self, qx: f32, qy: f32) -> (usize, usize) {
        let (x, y) = (qx.floor() as usize, qy.floor() as usize);
        (x.min(self.w.saturating_sub(2)), y.min(self.h.saturating_sub(2)))
    }

    /// The top-left corner and weights of the bilinear footprint of (qx, qy), if its four
    /// pixels are `object`'s.
    #[inline]
    fn footprint(&self, object: u32, qx: f32, qy: f32) -> Option<(usize, usize, f32, f32)> {
        if !(qx >= 0.0 && qy >= 0.0) {
            return None;
        }
        let (x, y) = self.corner(qx, qy);
        let ok = self.is(object, x, y)
            && self.is(object, x + 1, y)
            && self.is(object, x, y + 1)
            && self.is(object, x + 1, y + 1);
        ok.then(|| (x, y, (qx - x as f32).clamp(0.0, 1.0), (qy - y as f32).clamp(0.0, 1.0)))
    }

    fn bilinear(&self, object: u32, field: &[[f32; 3]], qx: f32, qy: f32) -> Option<[f32; 3]> {
        let (x, y, fx, fy) = self.footprint(object, qx, qy)?;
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

    fn direction(&self, object: u32, qx: f32, qy: f32) -> Option<Vec3> {
        let (x, y, fx, fy) = self.footprint(object, qx, qy)?;
        let at = |x: usize, y: usize| self.samples[y * self.w + x].r;
        let top = at(x, y).lerp(at(x + 1, y), fx);
        let bottom = at(x, y + 1).lerp(at(x + 1, y + 1), fx);
        Some(top.lerp(bottom, fy))
    }

    /// ∂r/∂x and ∂r/∂y at the pixel nearest (qx, qy), by central differences over the
    /// object's pixels.
    fn jacobian(&self, object: u32, qx: f32, qy: f32) -> Option<(Vec3, Vec3)> {
        self.jacobian_at(object, qx.round() as usize, qy.round() as usize)
    }

    /// [`Self::jacobian`] at pixel (x, y).
    #[inline]
    fn jacobian_at(&self, object: u32, x: usize, y: usize) -> Option<(Vec3, Vec3)> {
        if x == 0 || y == 0 {
            return None;
        }
        let ok = self.is(object, x, y)
            && self.is(object, x - 1, y)
            && self.is(object, x + 1, y)
            && self.is(object, x, y - 1)
            && self.is(object, x, y + 1);
        if !ok {
            return None;
        }
        let at = |x: usize, y: usize| self.samples[y * self.w + x].r;
        Some(((at(x + 1, y) - at(x - 1, y)) * 0.5, (at(x, y + 1) - at(x, y - 1)) * 0.5))
    }

    /// Newton's method on r(q) = `target` from pixel (px, py) of `object`; the point found,
    /// if it is within [`TOLERANCE`] of the target and `max_distance` of the start.
    ///
    /// The iterations stop once r(q) is within half the tolerance of the target. The search
    /// gives up as soon as the steps left, each at most [`MAX_STEP`], could no longer bring q
    /// within reach (which changes no result), and at once when its first step, uncapped,
    /// would leave the reach by more than one capped step: a first step that long almost
    /// never ends within reach (on the ground-truth scenes, 1–3 % of the transported pixels
    /// of the concave objects and none elsewhere; FLIP moves by at most 0.001), and such
    /// searches were most of the transport's time where a strong edit tilts every pixel.
    fn find(&self, object: u32, (x, y): (usize, usize), target: Vec3, max_distance: f32) -> Option<(f32, f32)> {
        let (px, py) = (x as f32, y as f32);
        let (mut qx, mut qy) = (px, py);
        let (wmax, hmax) = ((self.w - 1) as f32, (self.h - 1) as f32);
        // |r − target| below this chord: within half the tolerance.
        let converged = (0.5 * TOLERANCE) * (0.5 * TOLERANCE);
        for iteration in 0..ITERATIONS {
            // At the start, q is p's centre: r is p's own sample, the Jacobian p's own.
            let r = if iteration == 0 { self.samples[y * self.w + x].r } else { self.direction(object, qx, qy)? };
            let e = target - r;
            if e.length_squared() < converged {
                break;
            }
            let (jx, jy) =
                if iteration == 0 { self.jacobian_at(object, x, y)? } else { self.jacobian(object, qx, qy)? };
            // The normal equations of the 3×2 system J·Δ = e.
            let (a, b, c) = (jx.dot(jx) + 1e-9, jx.dot(jy), jy.dot(jy) + 1e-9);
            let (gx, gy) = (jx.dot(e), jy.dot(e));
            let det = a * c - b * b;
            if det.is_nan() || det <= 0.0 {
                return None;
            }
            let (mut dx, mut dy) = ((c * gx - b * gy) / det, (a * gy - b * gx) / det);
            let step = (dx * dx + dy * dy).sqrt();
            if iteration == 0 && step > max_distance + MAX_STEP {
                return None;
            }
            if step > MAX_STEP {
                (dx, dy) = (dx * MAX_STEP / step, dy * MAX_STEP / step);
            }
            qx = (qx + dx).clamp(0.0, wmax);
            qy = (qy + dy).clamp(0.0, hmax);
            // The steps left, each at most MAX_STEP, cannot bring q back within reach.
            let left = (ITERATIONS - 1 - iteration) as f32;
            if (qx - px).hypot(qy - py) > max_distance + MAX_STEP * left {
                return None;
            }
        }
        let r = self.direction(object, qx, qy)?.normalize_or_zero();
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

/// Whether pixel `i`'s T is an outlier (see [`OUTLIER_FACTOR`]); T must be known on its 3×3
/// neighbourhood.
fn outlier(samples: &[Sample], t: &[[f32; 3]], w: usize, h: usize, i: usize) -> bool {
    let luminance = |t: &[f32; 3]| t[0] + t[1] + t[2];
    let object = samples[i].object;
    let own = luminance(&t[i]);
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
        let l = luminance(&t[j]);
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
}

/// Calls `f` with the index of every pixel of the (2·[`FILTER_RADIUS`] + 1)² window around
/// (x, y) that belongs to `object`.
#[inline]
fn for_window(samples: &[Sample], w: usize, h: usize, x: usize, y: usize, object: u32, mut f: impl FnMut(usize)) {
    let r = FILTER_RADIUS;
    for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
        for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
            let j = yy * w + xx;
            if samples[j].object == object {
                f(j);
            }
        }
    }
}

/// `mask` grown by `r` pixels in x and y (a (2r + 1)² square around every set pixel).
fn dilate(mask: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
    let mut rows = vec![false; w * h];
    rows.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let src = &mask[y * w..(y + 1) * w];
        for (x, out) in row.iter_mut().enumerate() {
            *out = src[x.saturating_sub(r)..(x + r + 1).min(w)].iter().any(|&m| m);
        }
    });
    let mut out = vec![false; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
            for (o, &m) in row.iter_mut().zip(&rows[yy * w..(yy + 1) * w]) {
                *o |= m;
            }
        }
    });
    out
}

/// T = F(R0) / S at the `needed` pixels (NaN where it is not known; other pixels are left
/// 0 and must not be read): F the guided filter of R0 with the beauty as guide, per channel,
/// over the window's pixels of the centre's object, on `denoised` objects; the identity on
/// the others. `light_at` reads a pixel's inputs; the filter's are read once, into a cache
/// of the pixels its windows reach.
fn denoised_light(
    samples: &[Sample],
    light_at: &(impl Fn(usize) -> Light + Sync),
    needed: &[bool],
    denoised: &[bool],
    w: usize,
    h: usize,
    objects: usize,
) -> Vec<[f32; 3]> {
    let n = w * h;
    let filtered = |i: usize| samples[i].object != NONE && denoised[samples[i].object as usize];
    let r = FILTER_RADIUS;
    let mut t = vec![[0f32; 3]; n];
    let coefficient_needed = if denoised.iter().any(|&d| d) {
        let needed_filtered: Vec<bool> = (0..n).into_par_iter().map(|i| needed[i] && filtered(i)).collect();
        dilate(&needed_filtered, w, h, r)
    } else {
        Vec::new()
    };
    if coefficient_needed.is_empty() || !coefficient_needed.iter().any(|&c| c) {
        t.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            for (x, out) in row.iter_mut().enumerate() {
                let i = y * w + x;
                if needed[i] {
                    *out = plain_light(samples[i], light_at(i));
                }
            }
        });
        return t;
    }
    // The inputs of every pixel a needed coefficient's window reads.
    let light_needed = dilate(&coefficient_needed, w, h, r);
    let mut light = vec![[0f32; 9]; n];
    light.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            let i = y * w + x;
            if light_needed[i] && samples[i].object != NONE {
                let l = light_at(i);
                *out = [l.guide.x, l.guide.y, l.guide.z, l.p.x, l.p.y, l.p.z, l.colour.x, l.colour.y, l.colour.z];
            }
        }
    });
    drop(light_needed);
    let guide = |j: usize| DVec3::new(light[j][0] as f64, light[j][1] as f64, light[j][2] as f64);
    let reflected = |j: usize| DVec3::new(light[j][3] as f64, light[j][4] as f64, light[j][5] as f64);
    let eps = filter_epsilons(samples, &filtered, light_at, w, h, objects);
    // The linear coefficients (a, b) of each needed window, P ≈ a·I + b.
    let mut coefficients = vec![[0f32; 6]; n];
    coefficients.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, ab) in row.iter_mut().enumerate() {
            let i = y * w + x;
            let object = samples[i].object;
            if object == NONE || !coefficient_needed[i] {
                continue;
            }
            let (mut count, mut si, mut sp, mut sip, mut sii) =
                (0.0, DVec3::ZERO, DVec3::ZERO, DVec3::ZERO, DVec3::ZERO);
            for_window(samples, w, h, x, y, object, |j| {
                let (gi, gp) = (guide(j), reflected(j));
                count += 1.0;
                si += gi;
                sp += gp;
                sip += gi * gp;
                sii += gi * gi;
            });
            let (mi, mp) = (si / count, sp / count);
            let cov = sip / count - mi * mp;
            let var = sii / count - mi * mi;
            let a = cov / (var + eps[object as usize]);
            let b = mp - a * mi;
            *ab = [a.x as f32, a.y as f32, a.z as f32, b.x as f32, b.y as f32, b.z as f32];
        }
    });
    t.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            let i = y * w + x;
            if !needed[i] {
                continue;
            }
            let sample = samples[i];
            if !filtered(i) {
                *out = plain_light(sample, light_at(i));
                continue;
            }
            *out = [f32::NAN; 3];
            let (mut count, mut sa, mut sb) = (0.0, DVec3::ZERO, DVec3::ZERO);
            let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
            for_window(samples, w, h, x, y, sample.object, |j| {
                let ab = coefficients[j];
                count += 1.0;
                sa += DVec3::new(ab[0] as f64, ab[1] as f64, ab[2] as f64);
                sb += DVec3::new(ab[3] as f64, ab[4] as f64, ab[5] as f64);
                let pj = reflected(j);
                (lo, hi) = (lo.min(pj), hi.max(pj));
            });
            // Within the window's own range: no halo at a strong edge of the guide.
            let f = ((sa / count) * guide(i) + sb / count).clamp(lo, hi);
            let mut v = [f32::NAN; 3];
            for c in 0..3 {
                let s = light[i][6 + c] as f64;
                if s > 1e-6 {
                    v[c] = (f[c] / s) as f32;
                }
            }
            if v.iter().all(|v| v.is_finite()) {
                *out = v;
            }
        }
    });
    t
}

/// The guided filter's ε per object and channel, from the object's mean beauty over its
/// filtered pixels; summed per row, then over the rows in order (the same sums whatever the
/// thread count).
fn filter_epsilons(
    samples: &[Sample],
    filtered: &(impl Fn(usize) -> bool + Sync),
    light_at: &(impl Fn(usize) -> Light + Sync),
    w: usize,
    h: usize,
    objects: usize,
) -> Vec<DVec3> {
    let row_sums: Vec<Vec<(u32, DVec3, usize)>> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut sums: Vec<(u32, DVec3, usize)> = Vec::new();
            for (x, sample) in samples[y * w..(y + 1) * w].iter().enumerate() {
                let i = y * w + x;
                if !filtered(i) {
                    continue;
                }
                let g = light_at(i).guide.as_dvec3();
                if !g.is_finite() {
                    continue;
                }
                // Pixels of one object come in runs: the last entry first.
                let entry = match sums.last() {
                    Some(last) if last.0 == sample.object => sums.len() - 1,
                    _ => match sums.iter().position(|s| s.0 == sample.object) {
                        Some(k) => k,
                        None => {
                            sums.push((sample.object, DVec3::ZERO, 0));
                            sums.len() - 1
                        }
                    },
                };
                sums[entry].1 += g;
                sums[entry].2 += 1;
            }
            sums
        })
        .collect();
    let mut sums = vec![(DVec3::ZERO, 0usize); objects];
    for (object, sum, count) in row_sums.into_iter().flatten() {
        let e = &mut sums[object as usize];
        e.0 += sum;
        e.1 += count;
    }
    sums.iter()
        .map(|(sum, n)| {
            let mean = *sum / (*n).max(1) as f64;
            FILTER_EPSILON * mean * mean + DVec3::splat(1e-12)
        })
        .collect()
}

/// T = R0 / S of one pixel (NaN outside every object or where S is too dark to divide by).
#[inline]
fn plain_light(sample: Sample, l: Light) -> [f32; 3] {
    if sample.object == NONE {
        return [f32::NAN; 3];
    }
    let t: [f32; 3] = std::array::from_fn(|c| if l.colour[c] > 1e-6 { l.p[c] / l.colour[c] } else { f32::NAN });
    if t.iter().all(|v| v.is_finite()) {
        t
    } else {
        [f32::NAN; 3]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::core::test_rng::Rng;

    /// `n` values in [0, 1), the same for the same seed.
    fn values(n: usize, seed: u64) -> Vec<f32> {
        let mut rng = Rng(seed);
        (0..n).map(|_| rng.unit()).collect()
    }

    #[test]
    fn dilation_is_the_square_around_every_set_pixel() {
        let (w, h, r) = (23, 17, 2);
        let mask: Vec<bool> = values(w * h, 1).iter().map(|&v| v < 0.05).collect();
        let got = dilate(&mask, w, h, r);
        for y in 0..h {
            for x in 0..w {
                let want = (y.saturating_sub(r)..(y + r + 1).min(h))
                    .any(|yy| (x.saturating_sub(r)..(x + r + 1).min(w)).any(|xx| mask[yy * w + xx]));
                assert_eq!(got[y * w + x], want, "({x}, {y})");
            }
        }
    }

    /// The guided filter computed where it is needed equals the filter computed everywhere
    /// the plain way, on two objects (one denoised, one not), edges and a hole included.
    #[test]
    fn sparse_filter_matches_the_dense_definition() {
        let (w, h) = (31, 19);
        let v: Vec<Vec<f32>> = (2..=10).map(|seed| values(w * h, seed)).collect();
        let value = |i: usize, seed: usize| v[seed - 2][i];
        let object_of = |i: usize| -> u32 {
            let (x, y) = (i % w, i / w);
            if (x == 9 && y > 3) || value(i, 2) < 0.03 {
                NONE
            } else if x < 14 {
                0
            } else {
                1
            }
        };
        let samples: Vec<Sample> = (0..w * h).map(|i| Sample { object: object_of(i), r: Vec3::Z }).collect();
        let light_at = |i: usize| Light {
            guide: Vec3::new(value(i, 3), value(i, 4), value(i, 5)) * 4.0 + Vec3::splat((i % w) as f32 * 0.1),
            p: Vec3::new(value(i, 6), value(i, 7), value(i, 8)) + Vec3::splat((i % w) as f32 * 0.05),
            colour: Vec3::new(0.5 + value(i, 9) * 0.5, 0.8, if i % 7 == 0 { 0.0 } else { 0.9 }),
        };
        let needed: Vec<bool> = (0..w * h).map(|i| value(i, 10) < 0.2).collect();
        let denoised = [true, false];
        let got = denoised_light(&samples, &light_at, &needed, &denoised, w, h, 2);

        // The definition: every window over the object's own pixels, in f64.
        let r = FILTER_RADIUS as isize;
        let window = |i: usize| -> Vec<usize> {
            let (x, y, o) = ((i % w) as isize, (i / w) as isize, samples[i].object);
            let mut out = Vec::new();
            for yy in (y - r).max(0)..(y + r + 1).min(h as isize) {
                for xx in (x - r).max(0)..(x + r + 1).min(w as isize) {
                    let j = yy as usize * w + xx as usize;
                    if samples[j].object == o {
                        out.push(j);
                    }
                }
            }
            out
        };
        let mean_guide: Vec<DVec3> = (0..2u32)
            .map(|o| {
                let px: Vec<usize> = (0..w * h).filter(|&i| samples[i].object == o).collect();
                px.iter().map(|&i| light_at(i).guide.as_dvec3()).sum::<DVec3>() / px.len() as f64
            })
            .collect();
        let coefficient = |i: usize| -> (DVec3, DVec3) {
            let win = window(i);
            let k = win.len() as f64;
            let mi = win.iter().map(|&j| light_at(j).guide.as_dvec3()).sum::<DVec3>() / k;
            let mp = win.iter().map(|&j| light_at(j).p.as_dvec3()).sum::<DVec3>() / k;
            let cov = win.iter().map(|&j| light_at(j).guide.as_dvec3() * light_at(j).p.as_dvec3()).sum::<DVec3>() / k
                - mi * mp;
            let var = win.iter().map(|&j| light_at(j).guide.as_dvec3().powf(2.0)).sum::<DVec3>() / k - mi * mi;
            let m = mean_guide[samples[i].object as usize];
            let a = cov / (var + FILTER_EPSILON * m * m + DVec3::splat(1e-12));
            (a, mp - a * mi)
        };
        let mut compared = [0usize; 2];
        for i in (0..w * h).filter(|&i| needed[i]) {
            let o = samples[i].object;
            let want: [f32; 3] = if o == NONE {
                [f32::NAN; 3]
            } else if o == 1 {
                plain_light(samples[i], light_at(i))
            } else {
                let win = window(i);
                let k = win.len() as f64;
                let (sa, sb) = win.iter().fold((DVec3::ZERO, DVec3::ZERO), |(sa, sb), &j| {
                    let (a, b) = coefficient(j);
                    (sa + a, sb + b)
                });
                let lo = win.iter().map(|&j| light_at(j).p.as_dvec3()).fold(DVec3::INFINITY, DVec3::min);
                let hi = win.iter().map(|&j| light_at(j).p.as_dvec3()).fold(DVec3::NEG_INFINITY, DVec3::max);
                let f = ((sa / k) * light_at(i).guide.as_dvec3() + sb / k).clamp(lo, hi);
                let s = light_at(i).colour;
                let v: [f32; 3] =
                    std::array::from_fn(|c| if s[c] > 1e-6 { (f[c] / s[c] as f64) as f32 } else { f32::NAN });
                if v.iter().all(|v| v.is_finite()) {
                    v
                } else {
                    [f32::NAN; 3]
                }
            };
            for c in 0..3 {
                let (g, e) = (got[i][c], want[c]);
                assert!(
                    (g.is_nan() && e.is_nan()) || (g - e).abs() <= 2e-5 * (1.0 + e.abs()),
                    "pixel {i} object {o} channel {c}: {g} vs {e}"
                );
            }
            if o != NONE {
                compared[o as usize] += 1;
            }
        }
        assert!(compared[0] > 20 && compared[1] > 20, "{compared:?}");
    }
}
