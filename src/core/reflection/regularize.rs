//! Regularization (thesis 5.1.2, last step): a spatially varying Gaussian blur of the filled
//! colour map along the seams between polygons that are far apart in the image.
//!
//! # From positions to blur
//!
//! The position map holds, per known texel, the image position (pixels) of the polygons it
//! came from. Neighbouring texels fed by neighbouring pixels differ by about a pixel or less;
//! where the map passes from one smooth part of the object to a remote one, positions jump.
//!
//! 1. *Gradient* `g_p` (pixels per texel) at a known texel: the largest `|pos_q − pos_p|`
//!    over its four neighbours `q` that are known. A neighbour outside the disk is a ghost
//!    (a convex combination of owned texels of the other face), known when all of its
//!    sources are, so the gradient is seamless. Only known texels take part: holes carry
//!    no image position (their filled colour is already harmonic, hence smooth), and a
//!    known texel next to a hole is not a discontinuity.
//! 2. *Strength* `s_p = clamp((g_p − t) / t, 0, 1)`: zero up to the threshold `t`, full at
//!    twice it, with `t = max(threshold, relative_threshold · median g)` (the median over
//!    known texels). The relative part keeps a smooth object of low curvature — whose
//!    pixels spread over few directions, so that many pixels fall on each texel — from
//!    reading as one long seam: a seam is a jump well above the object's own gradient.
//! 3. *Spread* `a_p = max_q s_q · (1 − k_pq / (spread + 1))` over texels `q` within
//!    `k_pq ≤ spread` steps (8-neighbour steps, across the seam too): the blur covers both
//!    sides of the discontinuity and fades out over [`RegularizeOptions::spread`] texels.
//! 4. *Blur*: every owned texel with `a_p > 0` becomes the Gaussian average of the colour
//!    map with `σ_p = a_p · max_sigma` (texels of its face), over the `(2R+1)²` texels
//!    around it, `R = ⌈2.5 σ_p⌉`; taps outside the disk read the other face by a bilinear
//!    lookup in their direction, so the blur is seamless. Sigma is in local texels: one
//!    texel spans `2h/(1+ρ²)` radians, twice as much at a face centre as at the seam.
//!
//! Texels with `a_p = 0` are left bit for bit unchanged, so smooth regions are not blurred.
//! All blurred values are computed from the unblurred map (no order dependence), in
//! parallel, each one by a fixed sequence of operations: the result does not depend on the
//! thread count. Ghosts of `values` are up to date on return.

use super::holefill::HoleFiller;
use super::map::{GhostTable, MapGeometry, SphereMap};
use crate::core::error::{Error, Result};
use glam::{Vec2, Vec3};
use rayon::prelude::*;

/// Parameters of the seam blur (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegularizeOptions {
    /// Position gradient, in image pixels per texel, above which a texel lies on a
    /// discontinuity; the blur reaches full strength at twice this value. Default 8.
    pub threshold: f32,
    /// The threshold is at least this multiple of the median position gradient over known
    /// texels. Default 4.
    pub relative_threshold: f32,
    /// Gaussian sigma, in texels, at full strength. Default 1.5; 0 disables the blur.
    pub max_sigma: f32,
    /// Texels over which the blur fades out around a discontinuity. Default 2.
    pub spread: usize,
}

impl Default for RegularizeOptions {
    fn default() -> Self {
        RegularizeOptions { threshold: 8.0, relative_threshold: 4.0, max_sigma: 1.5, spread: 2 }
    }
}

impl RegularizeOptions {
    /// Refuses non-finite or negative values and blurs wider than [`MAX_SIGMA`].
    pub fn validate(&self) -> Result<()> {
        if !(self.threshold.is_finite() && self.threshold > 0.0) {
            return Err(Error::invalid_parameter("threshold", "must be a positive number of pixels per texel"));
        }
        if !(self.relative_threshold.is_finite() && self.relative_threshold >= 0.0) {
            return Err(Error::invalid_parameter("relative_threshold", "must be a finite number ≥ 0"));
        }
        if !(self.max_sigma.is_finite() && (0.0..=MAX_SIGMA).contains(&self.max_sigma)) {
            return Err(Error::invalid_parameter("max_sigma", format!("must be in [0, {MAX_SIGMA}] texels")));
        }
        if self.spread > MAX_SPREAD {
            return Err(Error::invalid_parameter("spread", format!("must be at most {MAX_SPREAD} texels")));
        }
        Ok(())
    }
}

/// Largest accepted [`RegularizeOptions::max_sigma`], in texels.
pub const MAX_SIGMA: f32 = 8.0;
/// Largest accepted [`RegularizeOptions::spread`], in texels.
pub const MAX_SPREAD: usize = 16;

/// What regularization did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RegularizeReport {
    /// Owned texels whose colour was blurred.
    pub blurred_texels: usize,
}

/// Blurs `values` along the discontinuities of `positions` (see the module documentation).
/// `known` has one entry per texel (only owned texels count). Non-finite positions count as
/// unknown; the blur reads only `values`, which should be filled and finite.
pub fn regularize(
    values: &mut SphereMap<Vec3>,
    positions: &SphereMap<Vec2>,
    known: &[bool],
    opts: &RegularizeOptions,
) -> Result<RegularizeReport> {
    opts.validate()?;
    let g = *values.geometry();
    if positions.geometry() != &g {
        return Err(Error::invalid_parameter("positions", "the position map's size differs from the colour map's"));
    }
    if known.len() != g.len() {
        return Err(Error::invalid_parameter(
            "known",
            format!("{} entries for a map of {} texels", known.len(), g.len()),
        ));
    }
    let filler = HoleFiller::shared(&g);
    let table = filler.ghost_table();
    values.update_ghosts_with(table);
    if opts.max_sigma == 0.0 {
        return Ok(RegularizeReport { blurred_texels: 0 });
    }
    let strength = discontinuities(&g, table, positions, known, opts);
    let amount = spread(&g, table, strength, opts.spread);
    let targets: Vec<usize> = (0..g.len())
        .filter(|&p| {
            let (_, i, j) = g.texel(p);
            amount[p] > 0.0 && g.is_owned(i, j)
        })
        .collect();
    let src = &*values;
    let blurred: Vec<Vec3> = targets.par_iter().map(|&p| blur_at(src, p, amount[p] * opts.max_sigma)).collect();
    for (&p, &v) in targets.iter().zip(&blurred) {
        values.texels_mut()[p] = v;
    }
    values.update_ghosts_with(table);
    Ok(RegularizeReport { blurred_texels: targets.len() })
}

/// Strength `s_p` of step 2 at every texel (zero at ghosts and unknown texels).
fn discontinuities(
    g: &MapGeometry,
    table: &GhostTable,
    positions: &SphereMap<Vec2>,
    known: &[bool],
    opts: &RegularizeOptions,
) -> Vec<f32> {
    let owned = |p: usize| {
        let (_, i, j) = g.texel(p);
        g.is_owned(i, j)
    };
    let mut ok: Vec<bool> = (0..g.len()).map(|p| known[p] && owned(p) && positions.texels()[p].is_finite()).collect();
    let mut pos: Vec<Vec2> =
        positions.texels().iter().zip(&ok).map(|(&v, &k)| if k { v } else { Vec2::ZERO }).collect();
    for k in 0..table.len() {
        let w = table.weights(k);
        let t = table.ghost(k);
        ok[t] = w.iter().all(|&(s, _)| ok[s as usize]);
        pos[t] = if ok[t] { w.iter().fold(Vec2::ZERO, |acc, &(s, w)| acc + pos[s as usize] * w) } else { Vec2::ZERO };
    }
    let s = g.size();
    // Step 1: the gradient at every known owned texel (NaN elsewhere).
    let mut grad = vec![f32::NAN; g.len()];
    grad.par_chunks_mut(s).enumerate().for_each(|(k, row)| {
        let j = k % s;
        if j == 0 || j + 1 == s {
            return;
        }
        for (i, out) in row.iter_mut().enumerate().take(s - 1).skip(1) {
            let p = k * s + i;
            if !ok[p] || !owned(p) {
                continue;
            }
            *out = [p - 1, p + 1, p - s, p + s]
                .iter()
                .filter(|&&q| ok[q])
                .map(|&q| (pos[q] - pos[p]).length())
                .fold(0.0f32, f32::max);
        }
    });
    let mut known_grads: Vec<f32> = grad.iter().copied().filter(|v| !v.is_nan()).collect();
    let median = if known_grads.is_empty() {
        0.0
    } else {
        let mid = known_grads.len() / 2;
        *known_grads.select_nth_unstable_by(mid, f32::total_cmp).1
    };
    let t = opts.threshold.max(opts.relative_threshold * median);
    let mut strength = vec![0.0f32; g.len()];
    strength.par_iter_mut().zip(&grad).for_each(|(out, &gr)| {
        if !gr.is_nan() {
            *out = ((gr - t) / t).clamp(0.0, 1.0);
        }
    });
    strength
}

/// Step 3: `spread` rounds of a 3×3 max filter, each lowering by `1/(spread + 1)`; ghosts
/// take the largest value among their sources, so the spread crosses the seam.
fn spread(g: &MapGeometry, table: &GhostTable, mut a: Vec<f32>, steps: usize) -> Vec<f32> {
    let s = g.size();
    let fall = 1.0 / (steps as f32 + 1.0);
    for _ in 0..steps {
        for k in 0..table.len() {
            let m = table.weights(k).iter().fold(0.0f32, |m, &(q, _)| m.max(a[q as usize]));
            a[table.ghost(k)] = m;
        }
        let prev = a.clone();
        a.par_chunks_mut(s).enumerate().for_each(|(k, row)| {
            let (face_base, j) = ((k / s) * s * s, k % s);
            for (i, out) in row.iter_mut().enumerate() {
                let mut m = *out;
                for jj in j.saturating_sub(1)..(j + 2).min(s) {
                    for ii in i.saturating_sub(1)..(i + 2).min(s) {
                        m = m.max(prev[face_base + jj * s + ii] - fall);
                    }
                }
                *out = m.max(0.0);
            }
        });
    }
    a
}

/// Gaussian average of `values` around texel `p` with `sigma` in texels; taps on ghosts or
/// off the face read the owning face at their direction.
fn blur_at(values: &SphereMap<Vec3>, p: usize, sigma: f32) -> Vec3 {
    let g = values.geometry();
    let (face, i, j) = g.texel(p);
    let r = (2.5 * sigma).ceil() as isize;
    let inv = -0.5 / (sigma * sigma);
    let (s, h) = (g.size() as isize, g.spacing());
    let uv0 = g.uv(i, j);
    let (mut sum, mut wsum) = (Vec3::ZERO, 0.0f32);
    for dj in -r..=r {
        for di in -r..=r {
            let w = ((di * di + dj * dj) as f32 * inv).exp();
            let (ti, tj) = (i as isize + di, j as isize + dj);
            let inside = ti >= 0 && tj >= 0 && ti < s && tj < s && g.is_owned(ti as usize, tj as usize);
            let v = if inside {
                values.get(face, ti as usize, tj as usize)
            } else {
                let uv = uv0 + Vec2::new(di as f32 * h, -(dj as f32) * h);
                values.sample(MapGeometry::direction(face, uv))
            };
            sum += v * w;
            wsum += w;
        }
    }
    sum / wsum
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // index loops mirror the math of the reference solves
mod tests {
    use super::*;
    use crate::core::reflection::map::Face;

    /// Colours and positions of a map split by the plane `d.x = 0`: positions jump by
    /// `jump` pixels there, colours by one unit.
    fn split_map(size: usize, jump: f32) -> (SphereMap<Vec3>, SphereMap<Vec2>, Vec<bool>) {
        let g = MapGeometry::new(size).unwrap();
        let mut c = SphereMap::<Vec3>::new(g);
        let mut pos = SphereMap::<Vec2>::new(g);
        let mut known = vec![false; g.len()];
        for p in 0..g.len() {
            let (f, i, j) = g.texel(p);
            if !g.is_owned(i, j) {
                continue;
            }
            let d = g.texel_direction(f, i, j);
            known[p] = true;
            // 0.5 px per texel along the smooth parts.
            let smooth = Vec2::new(i as f32, j as f32) * 0.5 + Vec2::new(f as usize as f32 * 300.0, 0.0);
            let side = if d.x > 0.0 { 1.0 } else { 0.0 };
            pos.texels_mut()[p] = smooth + Vec2::new(jump * side, 0.0);
            c.texels_mut()[p] = Vec3::new(0.2 + side, 0.5, 1.0 - side) + d * 0.1;
        }
        // The two faces' smooth parts are also offset by 300 px at the seam: a second
        // discontinuity, along the seam.
        c.update_ghosts();
        (c, pos, known)
    }

    #[test]
    fn blur_stays_near_position_jumps() {
        let (mut c, pos, known) = split_map(64, 100.0);
        let before = c.clone();
        let opts = RegularizeOptions::default();
        let report = regularize(&mut c, &pos, &known, &opts).unwrap();
        let g = *c.geometry();
        assert!(report.blurred_texels > 0);
        let mut changed_near_line = 0;
        for p in 0..g.len() {
            let (f, i, j) = g.texel(p);
            if !g.is_owned(i, j) {
                continue;
            }
            let d = g.texel_direction(f, i, j);
            let steps_from_line = d.x.abs() / g.texel_angle(i, j);
            let steps_from_seam = d.z.abs() / g.texel_angle(i, j);
            let changed = c.texels()[p] != before.texels()[p];
            if steps_from_line.min(steps_from_seam) > opts.spread as f32 + 2.5 {
                assert!(!changed, "texel {p} ({steps_from_line} steps from the line) changed");
            }
            if steps_from_line < 0.6 && steps_from_seam > 4.0 {
                assert!(changed, "texel {p} on the line was not blurred");
                changed_near_line += 1;
            }
            assert!(c.texels()[p].is_finite());
        }
        assert!(changed_near_line > 10);
        // The colour step is smoothed: on the line, values lie strictly between the sides.
        let p = g.index(Face::Front, g.size() / 2, g.size() / 2 + 5);
        let v = c.texels()[p].x;
        assert!(v > 0.25 && v < 1.15, "{v}");
    }

    #[test]
    fn smooth_maps_are_left_bit_identical() {
        let (mut c, pos, known) = split_map(48, 0.0);
        // Remove the seam offset: one smooth position field over both faces.
        let mut pos = pos;
        let g = *c.geometry();
        for p in 0..g.len() {
            let (f, i, j) = g.texel(p);
            let d = g.texel_direction(f, i, j);
            pos.texels_mut()[p] = Vec2::new(d.x, d.y) * 20.0 + Vec2::splat(d.z * 10.0);
        }
        let before = c.clone();
        let report = regularize(&mut c, &pos, &known, &RegularizeOptions::default()).unwrap();
        assert_eq!(report.blurred_texels, 0);
        for p in 0..g.len() {
            let (_, i, j) = g.texel(p);
            if g.is_owned(i, j) {
                assert_eq!(c.texels()[p].to_array().map(f32::to_bits), before.texels()[p].to_array().map(f32::to_bits));
            }
        }
    }

    #[test]
    fn hard_inputs_stay_finite() {
        let (mut c, mut pos, mut known) = split_map(32, 1e6);
        let g = *c.geometry();
        pos.texels_mut()[g.index(Face::Front, 16, 16)] = Vec2::new(f32::NAN, 0.0);
        pos.texels_mut()[g.index(Face::Back, 10, 16)] = Vec2::splat(f32::INFINITY);
        for (k, v) in known.iter_mut().enumerate() {
            if k % 3 == 0 {
                *v = false;
            }
        }
        let opts =
            RegularizeOptions { threshold: 1e-3, relative_threshold: 0.0, max_sigma: MAX_SIGMA, spread: MAX_SPREAD };
        regularize(&mut c, &pos, &known, &opts).unwrap();
        assert!(c.texels().iter().all(|v| v.is_finite()));
        assert!(regularize(&mut c, &pos, &known[1..], &opts).is_err());
        assert!(regularize(&mut c, &pos, &known, &RegularizeOptions { max_sigma: -1.0, ..opts }).is_err());
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let (c0, pos, known) = split_map(40, 50.0);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let mut c = c0.clone();
            pool.install(|| regularize(&mut c, &pos, &known, &RegularizeOptions::default()).unwrap());
            c.texels().iter().flat_map(|v| v.to_array().map(f32::to_bits)).collect::<Vec<u32>>()
        };
        assert_eq!(run(1), run(3));
    }
}
