//! One distant directional light (a sun) beside the SH environment.
//!
//! Order-2 SH holds a sun's clamped cosine `max(0, n·s)` only blurred: the terminator
//! `n·s = 0` becomes a slope over the whole sphere, so the change a bump makes is spread over
//! the lit and the unlit side alike, where a re-render changes the surface where the sun
//! lights it and barely in its shadow. Where one light dominates an object's diffuse light,
//! the light is modelled as
//!
//! ```text
//! L(n) = Σ_i c_i Y_i(n) + a·max(0, n·s)
//! ```
//!
//! (sky `c`, sun colour `a` ≥ 0 per channel, unit direction `s` toward the light, camera
//! space). The object's diffuse environment keeps the SH of the whole light: the sky plus the
//! sun's band-limited lobe `a·Â_l·Y_i(s)` ([`DirectionalLight::band_limited_coeffs`]), so that
//! whatever reads only the SH (previews, relighting, the files' SH row) sees the same light
//! as before; the light stored beside it says what the SH leaves out, the sharp lobe less its
//! band limit `Z(n·s)` ([`DirectionalLight::band_limit`]).
//!
//! **Fit** ([`fit_directional`], called for objects whose normals cover at least
//! [`MIN_COVERAGE`] of the sphere): `s` enters non-linearly, `c` and `a` linearly. On the
//! luminance of at most [`SEARCH_PIXELS`] pixels (every k-th), each candidate `s` gets the
//! least-squares `(c, a)` ([`SEARCH_TRIMS`] fits, the later ones without the pixels more than
//! 2τ below the model) and a truncated loss `Σ min(r², τ²)` (τ = [`TRUNCATION`] × the mean
//! luminance: a cast shadow is one bounded miss, not a pull on the lobe); candidates are
//! [`COARSE_DIRECTIONS`] Fibonacci directions, then [`REFINEMENTS`] rounds of a 5 × 5 grid
//! around the best, each a 2.5th of the last. `max(0, t)` and `max(0, −t)` differ by `t`,
//! which the SH's linear band absorbs, so the loss cannot tell `s` from `−s`: the light is on
//! the side the fitted light is brighter. The colour is then fitted on at most
//! [`FIT_PIXELS`] pixels (every k-th), per channel, three times, each time leaving out the pixels more than 2τ below the model (in
//! the light's cast shadow). The light is kept only where it pays: all of `a` positive and
//! the truncated loss at most [`MAX_LOSS_RATIO`] of the same fit without it, and the SH alone
//! missing the light by more than [`HELD_BY_SH`] of τ (a near-flat object, whose normals
//! cannot place a terminator, keeps its SH alone). In the search, a candidate whose light
//! would darken (`a ≤ 0` in luminance) is no candidate: that is an edge in the data, such as
//! a cast shadow's, not a light.
//!
//! Candidates are scored in parallel and the best is the lowest loss, ties to the lower
//! index: the result does not depend on the thread count.

use super::sh::{self, band_of, clamped_cosine_zonal, eval_basis, num_coeffs};
use glam::{DVec3, Vec3};
use rayon::prelude::*;

/// Most pixels the direction search reads (every k-th of the object's).
pub const SEARCH_PIXELS: usize = 1024;
/// Most pixels the colour fit reads (every k-th of the object's).
pub const FIT_PIXELS: usize = 16384;
/// Fits per candidate direction in the search: all pixels, then those not more than 2τ
/// below the model (the light's cast shadow left out, as in the colour fit).
pub const SEARCH_TRIMS: usize = 2;
/// Fibonacci directions of the coarse search.
pub const COARSE_DIRECTIONS: usize = 256;
/// Rounds of local refinement after the coarse search.
pub const REFINEMENTS: usize = 4;
/// τ of the truncated loss, relative to the mean luminance of the object's light.
pub const TRUNCATION: f64 = 0.15;
/// Largest ratio of the truncated loss with the light to that without it at which the light
/// is kept.
pub const MAX_LOSS_RATIO: f64 = 0.9;
/// RMS misfit of the SH alone, relative to τ, below which the SH holds the light (no
/// directional light is fitted): 1 % of τ, 0.15 % of the mean light.
pub const HELD_BY_SH: f64 = 0.01;
/// Least share of the sphere of directions an object's normals must cover
/// ([`crate::core::reconstruct::normal_coverage`]) for the search to run: 5 %, a cap of about
/// 26°. Fewer normals (a flat face, a box's few) cannot place a terminator.
pub const MIN_COVERAGE: f64 = 0.05;
/// Rec. 709 luminance weights.
const LUMINANCE: [f64; 3] = [0.2126, 0.7152, 0.0722];

/// A distant directional light: `colour·max(0, n·direction)` of albedo-free diffuse light.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DirectionalLight {
    /// Unit vector toward the light, camera space.
    pub direction: Vec3,
    /// Linear RGB, ≥ 0: the light a normal facing it receives.
    pub colour: [f32; 3],
}

impl DirectionalLight {
    /// The SH coefficients (`order`) of the light's lobe, `a·Â_l·Y_i(s)` per channel.
    #[must_use]
    pub fn band_limited_coeffs(&self, order: usize) -> Vec<[f64; 3]> {
        let mut y = vec![0.0; num_coeffs(order)];
        eval_basis(order, self.direction.as_dvec3().normalize(), &mut y);
        y.iter()
            .enumerate()
            .map(|(i, v)| {
                let a = clamped_cosine_zonal(band_of(i)) * v;
                [0, 1, 2].map(|c| a * f64::from(self.colour[c]))
            })
            .collect()
    }

    /// `Z(t) = Σ_l k_l P_l(t)` with `k_l = Â_l (2l+1)/(4π)`, the SH band limit of `max(0, t)` to
    /// `order`, as the coefficients of `1, t, t², t³, t⁴` (computed in f64 from the Legendre
    /// polynomials; bands past `order` contribute 0).
    #[must_use]
    pub fn band_limit_weights(order: usize) -> [f32; sh::MAX_ORDER + 1] {
        // P_0..P_4 in monomials.
        const LEGENDRE: [[f64; 5]; 5] = [
            [1.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0, 0.0],
            [-0.5, 0.0, 1.5, 0.0, 0.0],
            [0.0, -1.5, 0.0, 2.5, 0.0],
            [0.375, 0.0, -3.75, 0.0, 4.375],
        ];
        let mut poly = [0.0f64; 5];
        for (l, p) in LEGENDRE.iter().enumerate().take(order.min(sh::MAX_ORDER) + 1) {
            let k = clamped_cosine_zonal(l) * (2 * l + 1) as f64 / (4.0 * std::f64::consts::PI);
            for (q, c) in poly.iter_mut().zip(p) {
                *q += k * c;
            }
        }
        poly.map(|q| q as f32)
    }

    /// `Z(t)` from [`Self::band_limit_weights`], by Horner's rule.
    #[inline(always)]
    #[must_use]
    pub fn band_limit(poly: &[f32; sh::MAX_ORDER + 1], t: f32) -> f32 {
        (((poly[4] * t + poly[3]) * t + poly[2]) * t + poly[1]) * t + poly[0]
    }
}

/// What [`fit_directional`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct DirectionalFit {
    /// The SH of the whole light: sky plus the light's band-limited lobe.
    pub sh: Vec<[f64; 3]>,
    pub light: DirectionalLight,
    /// Truncated loss with the light over that without it (≤ [`MAX_LOSS_RATIO`]).
    pub loss_ratio: f64,
}

fn luminance(v: &[f32; 3]) -> f64 {
    LUMINANCE.iter().zip(v).map(|(w, x)| w * f64::from(*x)).sum()
}

/// Solves the symmetric positive system `a x = b` (`n × n`, row-major) by Gaussian
/// elimination with partial pivoting; `None` when singular.
fn solve(mut a: Vec<f64>, mut b: Vec<f64>, n: usize) -> Option<Vec<f64>> {
    for col in 0..n {
        let piv = (col..n).max_by(|&i, &j| a[i * n + col].abs().total_cmp(&a[j * n + col].abs()))?;
        if a[piv * n + col].abs() < 1e-300 {
            return None;
        }
        if piv != col {
            for k in 0..n {
                a.swap(piv * n + k, col * n + k);
            }
            b.swap(piv, col);
        }
        for row in col + 1..n {
            let f = a[row * n + col] / a[col * n + col];
            if f != 0.0 {
                for k in col..n {
                    a[row * n + k] -= f * a[col * n + k];
                }
                b[row] -= f * b[col];
            }
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let s: f64 = (row + 1..n).map(|k| a[row * n + k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row * n + row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Weighted least squares of `targets` on `rows` (`k` basis values each) with `reg` on the
/// first `reg.len()` coefficients; one solution per target column.
fn least_squares(rows: &[f64], k: usize, weights: &[f64], targets: &[&[f64]], reg: &[f64]) -> Option<Vec<Vec<f64>>> {
    let mut a = vec![0.0; k * k];
    let mut bs = vec![vec![0.0; k]; targets.len()];
    for (p, row) in rows.chunks_exact(k).enumerate() {
        let w = weights[p];
        if w == 0.0 {
            continue;
        }
        for i in 0..k {
            let wi = w * row[i];
            for j in i..k {
                a[i * k + j] += wi * row[j];
            }
            for (b, t) in bs.iter_mut().zip(targets) {
                b[i] += wi * t[p];
            }
        }
    }
    for i in 0..k {
        for j in 0..i {
            a[i * k + j] = a[j * k + i];
        }
        a[i * k + i] += reg.get(i).copied().unwrap_or(0.0) + 1e-12 * (1.0 + a[i * k + i]);
    }
    bs.into_iter().map(|b| solve(a.clone(), b, k)).collect()
}

/// Basis rows: the SH of `order` at each normal, then `max(0, n·s)` when `s` is given.
fn basis_rows(normals: &[DVec3], order: usize, s: Option<DVec3>) -> Vec<f64> {
    let k = num_coeffs(order) + usize::from(s.is_some());
    let mut rows = vec![0.0; normals.len() * k];
    for (n, row) in normals.iter().zip(rows.chunks_exact_mut(k)) {
        eval_basis(order, *n, &mut row[..num_coeffs(order)]);
        if let Some(s) = s {
            row[k - 1] = n.dot(s).max(0.0);
        }
    }
    rows
}

/// The search sample with what does not depend on the candidate direction: the SH rows, the
/// luminance, and the SH block of the normal equations (regularised) with its right side.
struct Search<'a> {
    normals: &'a [DVec3],
    sky_rows: Vec<f64>,
    lum: &'a [f64],
    k0: usize,
    gram: Vec<f64>,
    rhs: Vec<f64>,
    tau: f64,
}

impl<'a> Search<'a> {
    fn new(normals: &'a [DVec3], lum: &'a [f64], order: usize, reg: &[f64], tau: f64) -> Self {
        let k0 = num_coeffs(order);
        let sky_rows = basis_rows(normals, order, None);
        let mut gram = vec![0.0; k0 * k0];
        let mut rhs = vec![0.0; k0];
        for (row, y) in sky_rows.chunks_exact(k0).zip(lum) {
            for i in 0..k0 {
                for j in i..k0 {
                    gram[i * k0 + j] += row[i] * row[j];
                }
                rhs[i] += row[i] * y;
            }
        }
        for i in 0..k0 {
            for j in 0..i {
                gram[i * k0 + j] = gram[j * k0 + i];
            }
            gram[i * k0 + i] += reg.get(i).copied().unwrap_or(0.0);
        }
        Search { normals, sky_rows, lum, k0, gram, rhs, tau }
    }

    /// Truncated loss of the luminance fit at direction `s`: the fit on every pixel, then
    /// ([`SEARCH_TRIMS`] − 1 times) without the pixels more than 2τ below the model, their
    /// rows taken out of the normal equations.
    fn loss(&self, s: DVec3) -> f64 {
        let (k0, tau) = (self.k0, self.tau);
        let k = k0 + 1;
        let lobe: Vec<f64> = self.normals.iter().map(|n| n.dot(s).max(0.0)).collect();
        if lobe.iter().fold(0.0f64, |m, v| m.max(*v)) < 0.2 {
            return f64::INFINITY;
        }
        // The normal equations with the lobe's column.
        let mut a = vec![0.0; k * k];
        let mut rhs = vec![0.0; k];
        for i in 0..k0 {
            a[i * k..i * k + k0].copy_from_slice(&self.gram[i * k0..(i + 1) * k0]);
            rhs[i] = self.rhs[i];
        }
        for ((row, b), y) in self.sky_rows.chunks_exact(k0).zip(&lobe).zip(self.lum) {
            for i in 0..k0 {
                a[i * k + k0] += row[i] * b;
            }
            a[k0 * k + k0] += b * b;
            rhs[k0] += b * y;
        }
        for i in 0..k0 {
            a[k0 * k + i] = a[i * k + k0];
        }
        let mut kept = vec![true; lobe.len()];
        let mut loss = f64::INFINITY;
        for trim in 0..SEARCH_TRIMS {
            let mut jittered = a.clone();
            for i in 0..k {
                jittered[i * k + i] += 1e-12 * (1.0 + a[i * k + i]);
            }
            let Some(c) = solve(jittered, rhs.clone(), k) else { return f64::INFINITY };
            if c[k0] <= 0.0 && trim + 1 == SEARCH_TRIMS {
                // A light that darkens: an edge in the data (a cast shadow's), not a light.
                return f64::INFINITY;
            }
            loss = 0.0;
            for (p, (row, b)) in self.sky_rows.chunks_exact(k0).zip(&lobe).enumerate() {
                let y = self.lum[p];
                let r = y - row.iter().zip(&c).map(|(v, x)| v * x).sum::<f64>() - b * c[k0];
                loss += (r * r).min(tau * tau);
                let keep = r > -2.0 * tau;
                if kept[p] && !keep && trim + 1 < SEARCH_TRIMS {
                    // Out of the next fit: its row leaves the normal equations.
                    let full = |i: usize| if i < k0 { row[i] } else { *b };
                    for i in 0..k {
                        for j in 0..k {
                            a[i * k + j] -= full(i) * full(j);
                        }
                        rhs[i] -= full(i) * y;
                    }
                    kept[p] = false;
                }
            }
        }
        loss
    }
}

/// The Fibonacci sphere of `count` directions.
fn fibonacci(count: usize) -> Vec<DVec3> {
    let golden = std::f64::consts::PI * (1.0 + 5f64.sqrt());
    (0..count)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / count as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = golden * (i as f64 + 0.5);
            DVec3::new(r * phi.cos(), r * phi.sin(), z)
        })
        .collect()
}

/// The lowest-loss candidate, ties to the lower index.
fn best_of(candidates: &[DVec3], loss: impl Fn(DVec3) -> f64 + Sync) -> Option<(DVec3, f64)> {
    let losses: Vec<f64> = candidates.par_iter().map(|s| loss(*s)).collect();
    let (i, l) = losses.iter().enumerate().filter(|(_, l)| l.is_finite()).min_by(|a, b| a.1.total_cmp(b.1))?;
    Some((candidates[i], *l))
}

/// Fits a directional light beside the SH of `order` to the albedo-free diffuse light of one
/// object's pixels (unit camera-space `normals`, `light` linear RGB) with the SH regulariser
/// `reg` (per coefficient, for `normals.len()` pixels); `None` where it does not pay (see the
/// module docs) or the inputs cannot place it.
#[must_use]
pub fn fit_directional(normals: &[Vec3], light: &[[f32; 3]], order: usize, reg: &[f64]) -> Option<DirectionalFit> {
    let k0 = num_coeffs(order);
    let total = normals.len().min(light.len());
    if total < 4 * (k0 + 1) || reg.len() != k0 {
        return None;
    }
    // The fit's sample: every k-th pixel, at most FIT_PIXELS, its regulariser scaled to it.
    let fit_stride = total.div_ceil(FIT_PIXELS);
    let all: Vec<DVec3> = normals[..total].iter().step_by(fit_stride).map(|v| v.as_dvec3()).collect();
    let light: Vec<[f32; 3]> = light[..total].iter().step_by(fit_stride).copied().collect();
    let n = all.len();
    let reg: Vec<f64> = reg.iter().map(|r| r * n as f64 / total as f64).collect();
    let reg = &reg[..];
    let lum_all: Vec<f64> = light.iter().map(luminance).collect();
    let mean = lum_all.iter().map(|v| v.abs()).sum::<f64>() / n as f64;
    let tau = TRUNCATION * mean;
    if !(tau > 0.0 && tau.is_finite()) {
        return None;
    }
    // The search sample and its regulariser (scaled to its size like the data term).
    let stride = n.div_ceil(SEARCH_PIXELS);
    let sample: Vec<DVec3> = all.iter().step_by(stride).copied().collect();
    let lum: Vec<f64> = lum_all.iter().step_by(stride).copied().collect();
    let sample_reg: Vec<f64> = reg.iter().map(|r| r * sample.len() as f64 / n as f64).collect();
    let search = Search::new(&sample, &lum, order, &sample_reg, tau);
    let loss = |s: DVec3| search.loss(s);
    let (mut best, _) = best_of(&fibonacci(COARSE_DIRECTIONS), loss)?;
    let mut spread = 0.1;
    for _ in 0..REFINEMENTS {
        let helper = if best.z.abs() < 0.9 { DVec3::Z } else { DVec3::X };
        let t1 = best.cross(helper).normalize();
        let t2 = best.cross(t1);
        let mut grid = vec![best];
        for i in -2i32..=2 {
            for j in -2i32..=2 {
                if i != 0 || j != 0 {
                    grid.push((best + spread * 0.5 * (f64::from(i) * t1 + f64::from(j) * t2)).normalize());
                }
            }
        }
        best = best_of(&grid, loss)?.0;
        spread /= 2.5;
    }

    // The colour on the fit sample, trimmed of the light's cast shadow.
    let channels: [Vec<f64>; 3] = [0, 1, 2].map(|c| light.iter().map(|v| f64::from(v[c])).collect());
    let targets: [&[f64]; 3] = [&channels[0], &channels[1], &channels[2]];
    let fit = |s: Option<DVec3>| -> Option<(Vec<Vec<f64>>, f64)> {
        let k = k0 + usize::from(s.is_some());
        let rows = basis_rows(&all, order, s);
        let mut weights = vec![1.0; n];
        let mut coeffs = Vec::new();
        let mut loss = 0.0;
        for _ in 0..3 {
            coeffs = least_squares(&rows, k, &weights, &targets, reg)?;
            loss = 0.0;
            for (p, row) in rows.chunks_exact(k).enumerate() {
                let model: [f64; 3] = [0, 1, 2].map(|c| row.iter().zip(&coeffs[c]).map(|(b, x)| b * x).sum());
                let r = lum_all[p] - LUMINANCE.iter().zip(model).map(|(w, m)| w * m).sum::<f64>();
                weights[p] = if r > -2.0 * tau { 1.0 } else { 0.0 };
                loss += (r * r).min(tau * tau);
            }
        }
        Some((coeffs, loss))
    };
    let brightness = |coeffs: &[Vec<f64>], s: DVec3, at: DVec3| -> f64 {
        let mut y = vec![0.0; k0];
        eval_basis(order, at, &mut y);
        (0..3)
            .map(|c| {
                let v = y.iter().zip(&coeffs[c]).map(|(b, x)| b * x).sum::<f64>() + coeffs[c][k0] * at.dot(s).max(0.0);
                LUMINANCE[c] * v
            })
            .sum()
    };
    let (mut coeffs, mut loss) = fit(Some(best))?;
    if brightness(&coeffs, best, -best) > brightness(&coeffs, best, best) {
        best = -best;
        (coeffs, loss) = fit(Some(best))?;
    }
    let (_, loss_sky) = fit(None)?;
    // Where the SH alone misses by less than HELD_BY_SH of τ (RMS), it holds the light.
    if loss_sky <= (HELD_BY_SH * tau).powi(2) * n as f64 {
        return None;
    }
    let loss_ratio = loss / loss_sky;
    let colour = [0, 1, 2].map(|c| coeffs[c][k0]);
    if !(loss_ratio <= MAX_LOSS_RATIO && colour.iter().all(|a| *a > 0.0 && a.is_finite())) {
        return None;
    }
    let light = DirectionalLight { direction: best.as_vec3(), colour: colour.map(|a| a as f32) };
    let lobe = light.band_limited_coeffs(order);
    let sh = (0..k0).map(|i| [0, 1, 2].map(|c| coeffs[c][i] + lobe[i][c])).collect();
    Some(DirectionalFit { sh, light, loss_ratio })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::test_rng::Rng;

    /// Normals of the visible hemisphere (n_z ≥ `min_z`) on a grid.
    fn hemisphere(min_z: f32) -> Vec<Vec3> {
        let mut out = Vec::new();
        for j in 0..80 {
            for i in 0..80 {
                let (u, v) = (i as f32 / 39.5 - 1.0, j as f32 / 39.5 - 1.0);
                let d = 1.0 - u * u - v * v;
                if d > 0.0 && d.sqrt() >= min_z {
                    out.push(Vec3::new(u, v, d.sqrt()));
                }
            }
        }
        out
    }

    fn sky(n: Vec3) -> [f32; 3] {
        [0.5 + 0.1 * n.y, 0.55 + 0.1 * n.y, 0.7 + 0.15 * n.y - 0.05 * n.x]
    }

    fn reg(order: usize, pixels: usize) -> Vec<f64> {
        super::super::regularizer(order, pixels, 1e-6)
    }

    #[test]
    fn the_band_limit_is_the_lobe_projected_on_the_sh() {
        let mut rng = Rng(7);
        for order in 0..=sh::MAX_ORDER {
            let w = DirectionalLight::band_limit_weights(order);
            for _ in 0..50 {
                let light = DirectionalLight { direction: rng.direction(), colour: [1.0, 2.0, 0.5] };
                let coeffs = light.band_limited_coeffs(order);
                let n = rng.direction();
                let mut y = vec![0.0; num_coeffs(order)];
                eval_basis(order, n.as_dvec3(), &mut y);
                let projected: f64 = y.iter().zip(&coeffs).map(|(b, c)| b * c[1]).sum();
                let z = DirectionalLight::band_limit(&w, n.dot(light.direction));
                assert!((projected - 2.0 * f64::from(z)).abs() < 1e-5, "order {order}: {projected} against 2·{z}");
            }
        }
        // Order 2 near the poles: Z(1) = 1/4 + 1/2 + 5/16, Z(−1) = 1/16.
        let w = DirectionalLight::band_limit_weights(2);
        assert!((DirectionalLight::band_limit(&w, 1.0) - 1.0625).abs() < 1e-6);
        assert!((DirectionalLight::band_limit(&w, -1.0) - 0.0625).abs() < 1e-6);
    }

    #[test]
    fn a_sun_and_its_cast_shadow_are_found_on_the_visible_hemisphere() {
        let s = Vec3::new(0.5, 0.6, 0.62).normalize();
        let a = [1.2f32, 1.1, 0.9];
        let normals = hemisphere(0.0);
        // A round cast shadow (another object's) over about 4 % of the pixels the sun lights.
        let shadowed = |n: &Vec3| (n.x - 0.55).powi(2) + (n.y - 0.1).powi(2) < 0.04 && n.dot(s) > 0.0;
        assert!((0.02..0.06).contains(
            &(normals.iter().filter(|n| shadowed(n)).count() as f64
                / normals.iter().filter(|n| n.dot(s) > 0.0).count() as f64)
        ));
        let light: Vec<[f32; 3]> = normals
            .iter()
            .map(|n| {
                let shadow = shadowed(n);
                let lobe = if shadow { 0.0 } else { n.dot(s).max(0.0) };
                let k = sky(*n);
                [0, 1, 2].map(|c| k[c] + a[c] * lobe)
            })
            .collect();
        let fit = fit_directional(&normals, &light, 2, &reg(2, normals.len())).expect("no light found");
        let angle = fit.light.direction.angle_between(s).to_degrees();
        assert!(angle < 1.0, "direction off by {angle}°");
        for c in 0..3 {
            assert!((fit.light.colour[c] - a[c]).abs() < 0.02 * a[c], "{:?} against {a:?}", fit.light.colour);
        }
        assert!(fit.loss_ratio < 0.6, "{}", fit.loss_ratio);
        // The SH of the whole light is the sky plus the lobe's band limit: at the light's own
        // direction (lit, no cast shadow) it is within the band limit's error of the light.
        let total = sh_at(&fit.sh, 2, s);
        let want = sky(s)[1] + a[1] * DirectionalLight::band_limit(&DirectionalLight::band_limit_weights(2), 1.0);
        assert!((total - f64::from(want)).abs() < 0.03, "{total} against {want}");
    }

    fn sh_at(coeffs: &[[f64; 3]], order: usize, n: Vec3) -> f64 {
        let mut y = vec![0.0; num_coeffs(order)];
        eval_basis(order, n.as_dvec3(), &mut y);
        y.iter().zip(coeffs).map(|(b, c)| b * c[1]).sum()
    }

    #[test]
    fn no_light_where_the_normals_cannot_place_one_or_the_sh_holds_it() {
        let s = Vec3::new(0.3, 0.4, 0.87).normalize();
        let lit = |normals: &[Vec3]| -> Vec<[f32; 3]> {
            normals
                .iter()
                .map(|n| {
                    let k = sky(*n);
                    [0, 1, 2].map(|c| k[c] + n.dot(s).max(0.0))
                })
                .collect()
        };
        // A 10° cap: every normal faces the sun, its lobe is linear there, the SH holds it.
        let cap = hemisphere(0.985);
        assert!(cap.len() > 100);
        assert_eq!(fit_directional(&cap, &lit(&cap), 2, &reg(2, cap.len())), None);
        // A sky without a sun.
        let normals = hemisphere(0.0);
        let light: Vec<[f32; 3]> = normals.iter().map(|n| sky(*n)).collect();
        assert_eq!(fit_directional(&normals, &light, 2, &reg(2, normals.len())), None);
        // Too few pixels, black light.
        assert_eq!(fit_directional(&normals[..20], &light[..20], 2, &reg(2, 20)), None);
        let black = vec![[0.0; 3]; normals.len()];
        assert_eq!(fit_directional(&normals, &black, 2, &reg(2, normals.len())), None);
    }

    #[test]
    fn the_fit_does_not_depend_on_the_thread_count() {
        let s = Vec3::new(-0.4, 0.5, 0.77).normalize();
        let normals = hemisphere(0.0);
        let light: Vec<[f32; 3]> = normals
            .iter()
            .map(|n| {
                let k = sky(*n);
                [0, 1, 2].map(|c| k[c] + 0.8 * n.dot(s).max(0.0))
            })
            .collect();
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| fit_directional(&normals, &light, 2, &reg(2, normals.len())))
        };
        let one = run(1).expect("no light found");
        assert_eq!(Some(one), run(3));
    }
}
