//! Real spherical harmonics up to order 4 (bands l = 0..=4, 25 coefficients).
//!
//! # Convention (fixed for the whole crate)
//!
//! - **Index**: coefficient `i = l(l+1) + m` for band `l` and `-l <= m <= l`; an order-`L`
//!   expansion holds `(L+1)²` coefficients (order 2: 9).
//! - **Normalisation**: real, orthonormal over the unit sphere, `∫ Y_i Y_j dω = δ_ij`
//!   (dω the solid angle, total 4π).
//! - **Sign**: *no* Condon–Shortley phase — the form of Ramamoorthi & Hanrahan (2001) and of
//!   the real-SH tables in most graphics texts: `Y_{1,-1} ∝ y`, `Y_{1,0} ∝ z`, `Y_{1,1} ∝ x`;
//!   `m > 0` varies as `cos(mφ)`, `m < 0` as `sin(|m|φ)`, all with positive constants.
//! - **Directions** are *unit* vectors in camera space (x right, y up, z toward the viewer).
//!   The polynomials below use `x² + y² + z² = 1`; a non-unit direction gives a value that
//!   is not the harmonic of its normalised direction (callers normalise once, upstream).
//!
//! Units: coefficients carry the units of the function expanded (linear, scene-referred
//! radiance or irradiance). Fits and projections run in `f64`; [`ShRgb`] stores `f32`
//! coefficients for per-pixel streaming.
//!
//! Irradiance from radiance (Ramamoorthi & Hanrahan 2001): `E_lm = Â_l · L_lm` with `Â_l`
//! the clamped-cosine convolution factors of [`clamped_cosine_zonal`].

// Index loops over several arrays in lockstep read like the equations they implement.
#![allow(clippy::needless_range_loop)]

use crate::core::error::{Error, Result};
use glam::{DVec3, Vec3, Vec4};

/// Highest supported SH order (band index).
pub const MAX_ORDER: usize = 4;

/// Coefficients of an order-[`MAX_ORDER`] function: `(MAX_ORDER + 1)²`.
pub const NUM_COEFFS_MAX: usize = (MAX_ORDER + 1) * (MAX_ORDER + 1);

/// Number of coefficients of an order-`order` expansion, `(order+1)²`.
#[must_use]
pub const fn num_coeffs(order: usize) -> usize {
    (order + 1) * (order + 1)
}

/// Band `l` of coefficient index `i` (`i = l(l+1)+m`).
#[must_use]
pub fn band_of(i: usize) -> usize {
    let mut l = 0;
    while (l + 1) * (l + 1) <= i {
        l += 1;
    }
    l
}

/// Laplacian-squared energy weight of coefficient `i`: `l²(l+1)²`.
///
/// `Δ Y_lm = -l(l+1) Y_lm` on the unit sphere, so `∫ (ΔD)² dω = Σ_i smoothness_weight(i)·c_i²`.
/// Band 0 (the mean) is free; the regulariser built on this weight prefers the smoothest
/// extrapolation where the data does not constrain the fit.
#[must_use]
pub fn smoothness_weight(i: usize) -> f64 {
    let l = band_of(i) as f64;
    l * l * (l + 1.0) * (l + 1.0)
}

/// `Â_l`: the SH convolution factor of the clamped cosine `max(0, cos θ)`, i.e. the number
/// that turns radiance coefficients of band `l` into irradiance coefficients:
/// π, 2π/3, π/4, 0, −π/24, … (zero for odd `l > 1`).
///
/// The zonal coefficient of `max(0, cos θ)` itself is `Â_l · sqrt((2l+1)/(4π))`.
#[must_use]
pub fn clamped_cosine_zonal(l: usize) -> f64 {
    use std::f64::consts::PI;
    match l {
        0 => PI,
        1 => 2.0 * PI / 3.0,
        _ if l % 2 == 1 => 0.0,
        _ => {
            // 2π (−1)^(l/2 − 1) / ((l+2)(l−1)) · l! / (2^l ((l/2)!)²)
            let half = l / 2;
            let mut ratio = 1.0; // l! / (2^l (l/2)!²) computed as a product to stay finite
            for j in 1..=half {
                ratio *= (half + j) as f64 / (4.0 * j as f64);
            }
            let sign = if half % 2 == 1 { 1.0 } else { -1.0 };
            2.0 * PI * sign / (((l + 2) * (l - 1)) as f64) * ratio
        }
    }
}

/// Order-2 diffuse environment (RGB SH coefficients) of a white Lambertian surface lit by
/// distant directional lights `(direction, RGB irradiance)`: each light's clamped cosine
/// lobe divided by π, i.e. the shading D(n) = Σ_lights rgb · max(0, n·d)/π band-limited to
/// order 2. Directions need not be unit length.
#[must_use]
pub fn directional_lights_diffuse(lights: &[(DVec3, [f64; 3])]) -> Vec<[f64; 3]> {
    let mut env = vec![[0.0; 3]; 9];
    let mut y = [0.0; 9];
    for (d, rgb) in lights {
        eval_basis(2, d.normalize(), &mut y);
        for i in 0..9 {
            let a = clamped_cosine_zonal(band_of(i)) / std::f64::consts::PI;
            for c in 0..3 {
                env[i][c] += a * y[i] * rgb[c];
            }
        }
    }
    env
}

/// Convolves radiance coefficients with the clamped cosine: the irradiance (diffuse
/// environment for a white Lambertian surface is this divided by π) of the same order.
#[must_use]
pub fn radiance_to_irradiance(radiance: &[f64]) -> Vec<f64> {
    radiance.iter().enumerate().map(|(i, c)| c * clamped_cosine_zonal(band_of(i))).collect()
}

// Normalisation constants (no Condon–Shortley phase). Names: K<l><m>, `N` for negative m.
const K00: f64 = 0.282_094_791_773_878_14; // 1/(2√π)
const K1: f64 = 0.488_602_511_902_919_9; // √(3/(4π))
const K2N2: f64 = 1.092_548_430_592_079_2; // ½√(15/π)
const K20: f64 = 0.315_391_565_252_520_05; // ¼√(5/π)
const K22: f64 = 0.546_274_215_296_039_6; // ¼√(15/π)
const K33: f64 = 0.590_043_589_926_643_5; // ¼√(35/(2π))
const K32N: f64 = 2.890_611_442_640_554; // ½√(105/π)
const K31: f64 = 0.457_045_799_464_465_8; // ¼√(21/(2π))
const K30: f64 = 0.373_176_332_590_115_4; // ¼√(7/π)
const K32: f64 = 1.445_305_721_320_277; // ¼√(105/π)
const K44: f64 = 2.503_342_941_796_704_5; // ¾√(35/π)
const K43: f64 = 1.770_130_769_779_930_5; // ¾√(35/(2π))
const K42: f64 = 0.946_174_695_757_560_1; // ¾√(5/π)
const K41: f64 = 0.669_046_543_557_289_2; // ¾√(5/(2π))
const K40: f64 = 0.105_785_546_915_204_31; // (3/16)√(1/π)
const K42P: f64 = 0.473_087_347_878_780_1; // (3/8)√(5/π)
const K44P: f64 = 0.625_835_735_449_176_1; // (3/16)√(35/π)

/// Writes the basis of one unit direction for bands `0..=order`, band by band. One macro
/// body serves the `f64` (fits) and `f32` (streaming) versions so they cannot drift apart.
macro_rules! basis_body {
    ($t:ty, $order:expr, $d:expr, $out:expr) => {{
        let (x, y, z) = ($d.x, $d.y, $d.z);
        let order = $order.min(MAX_ORDER);
        let n = num_coeffs(order).min($out.len());
        let mut v = [0.0 as $t; 25];
        v[0] = K00 as $t;
        if order >= 1 {
            v[1] = K1 as $t * y;
            v[2] = K1 as $t * z;
            v[3] = K1 as $t * x;
        }
        if order >= 2 {
            v[4] = K2N2 as $t * x * y;
            v[5] = K2N2 as $t * y * z;
            v[6] = K20 as $t * (3.0 * z * z - 1.0);
            v[7] = K2N2 as $t * x * z;
            v[8] = K22 as $t * (x * x - y * y);
        }
        if order >= 3 {
            let (x2, y2, z2) = (x * x, y * y, z * z);
            v[9] = K33 as $t * (3.0 * x2 - y2) * y;
            v[10] = K32N as $t * x * y * z;
            v[11] = K31 as $t * y * (5.0 * z2 - 1.0);
            v[12] = K30 as $t * z * (5.0 * z2 - 3.0);
            v[13] = K31 as $t * x * (5.0 * z2 - 1.0);
            v[14] = K32 as $t * (x2 - y2) * z;
            v[15] = K33 as $t * (x2 - 3.0 * y2) * x;
            if order >= 4 {
                v[16] = K44 as $t * x * y * (x2 - y2);
                v[17] = K43 as $t * (3.0 * x2 - y2) * y * z;
                v[18] = K42 as $t * x * y * (7.0 * z2 - 1.0);
                v[19] = K41 as $t * y * z * (7.0 * z2 - 3.0);
                v[20] = K40 as $t * (35.0 * z2 * z2 - 30.0 * z2 + 3.0);
                v[21] = K41 as $t * x * z * (7.0 * z2 - 3.0);
                v[22] = K42P as $t * (x2 - y2) * (7.0 * z2 - 1.0);
                v[23] = K43 as $t * (x2 - 3.0 * y2) * x * z;
                v[24] = K44P as $t * (x2 * (x2 - 3.0 * y2) - y2 * (3.0 * x2 - y2));
            }
        }
        $out[..n].copy_from_slice(&v[..n]);
    }};
}

/// Evaluates the real SH basis of bands `0..=order` at the unit direction `dir` (f64).
///
/// Writes `min(num_coeffs(order), out.len())` values; orders above [`MAX_ORDER`] are
/// evaluated as [`MAX_ORDER`]. Closed-form polynomials: no trigonometry, no allocation.
pub fn eval_basis(order: usize, dir: DVec3, out: &mut [f64]) {
    basis_body!(f64, order, dir, out)
}

/// `f32` version of [`eval_basis`] for per-pixel streaming (same polynomials).
#[inline(always)]
pub fn eval_basis_f32(order: usize, dir: Vec3, out: &mut [f32]) {
    basis_body!(f32, order, dir, out)
}

/// Order-2 basis in `f32`, straight-line (the hot path of fits and recompositing).
#[inline(always)]
#[must_use]
pub fn basis2_f32(d: Vec3) -> [f32; 9] {
    let (x, y, z) = (d.x, d.y, d.z);
    [
        K00 as f32,
        K1 as f32 * y,
        K1 as f32 * z,
        K1 as f32 * x,
        K2N2 as f32 * x * y,
        K2N2 as f32 * y * z,
        K20 as f32 * (3.0 * z * z - 1.0),
        K2N2 as f32 * x * z,
        K22 as f32 * (x * x - y * y),
    ]
}

/// The order-2 basis as polynomials of the direction: `Y_i(x, y, z) = Σ_m
/// BASIS2_MONOMIALS[i][m] · mono_m` with `mono = [1, x, y, z, xx, xy, xz, yy, yz, zz]` (the
/// same polynomials as [`eval_basis`]; rows `..1` and `..4` are the order-0 and order-1 bases).
pub const BASIS2_MONOMIALS: [[f64; 10]; 9] = [
    [K00, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, K1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, K1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, K1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, K2N2, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, K2N2, 0.0],
    [-K20, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0 * K20],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, K2N2, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, K22, 0.0, 0.0, -K22, 0.0, 0.0],
];

/// Gauss–Legendre nodes and weights on [-1, 1] (Newton on P_n; exact for degree ≤ 2n−1).
#[must_use]
pub fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    use std::f64::consts::PI;
    let mut nodes = Vec::with_capacity(n);
    for i in 0..n {
        let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            // P_n(x) and P_n'(x) by the three-term recurrence.
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=n {
                let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            let pn = if n == 0 {
                1.0
            } else if n == 1 {
                x
            } else {
                p1
            };
            let pn1 = if n <= 1 { 1.0 } else { p0 };
            dp = n as f64 * (x * pn - pn1) / (x * x - 1.0);
            let dx = pn / dp;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        let w = 2.0 / ((1.0 - x * x) * dp * dp);
        nodes.push((x, w));
    }
    nodes
}

/// Projects `f` onto the SH basis of bands `0..=order` (clamped to [`MAX_ORDER`]):
/// `c_i = ∫ f(ω) Y_i(ω) dω`.
///
/// Quadrature: `quadrature` Gauss–Legendre nodes in `z = cos θ` times `2·quadrature`
/// uniform nodes in `φ` — exact for band-limited integrands of degree ≤ 2·quadrature − 1
/// (so `quadrature ≥ order + 1` is exact for products of two order-`order` harmonics).
/// Non-smooth `f` (e.g. a clamped cosine) converges more slowly: use a larger `quadrature`.
#[must_use]
pub fn project(order: usize, f: impl Fn(DVec3) -> f64, quadrature: usize) -> Vec<f64> {
    let order = order.min(MAX_ORDER);
    let n = num_coeffs(order);
    let mut acc = vec![0.0; n];
    let mut y = [0.0; 25];
    let nphi = 2 * quadrature.max(1);
    let dphi = 2.0 * std::f64::consts::PI / nphi as f64;
    for (z, w) in gauss_legendre(quadrature.max(1)) {
        let s = (1.0 - z * z).max(0.0).sqrt();
        for j in 0..nphi {
            let phi = (j as f64 + 0.5) * dphi;
            let d = DVec3::new(s * phi.cos(), s * phi.sin(), z);
            let fw = f(d) * w * dphi;
            eval_basis(order, d, &mut y);
            for (a, yi) in acc.iter_mut().zip(&y[..n]) {
                *a += fw * yi;
            }
        }
    }
    acc
}

/// An RGB function on the sphere in real SH (`f32` coefficients, one `[r, g, b]` per index).
///
/// Immutable once built. Invariant (kept by the constructors): `order <= MAX_ORDER` and
/// `coeffs.len() == num_coeffs(order)`; for order 2, `fast2` holds the same function as
/// RGB(A) vectors premultiplied by the basis constants, for [`ShRgb::eval`].
#[derive(Debug, Clone, PartialEq)]
pub struct ShRgb {
    order: usize,
    coeffs: Vec<[f32; 3]>,
    fast2: Option<[Vec4; 9]>,
}

impl ShRgb {
    /// All-zero expansion of `order` (≤ [`MAX_ORDER`]).
    pub fn zero(order: usize) -> Result<Self> {
        check_order(order)?;
        Ok(ShRgb::build(order, vec![[0.0; 3]; num_coeffs(order)]))
    }

    /// From per-index RGB coefficients; `coeffs.len()` must be `num_coeffs(order)`.
    pub fn from_coeffs(order: usize, coeffs: Vec<[f32; 3]>) -> Result<Self> {
        check_order(order)?;
        if coeffs.len() != num_coeffs(order) {
            return Err(Error::invalid_parameter(
                "coeffs",
                format!("order {order} needs {} coefficients, got {}", num_coeffs(order), coeffs.len()),
            ));
        }
        Ok(ShRgb::build(order, coeffs))
    }

    /// Adds the order-2 evaluation cache (sizes already checked).
    fn build(order: usize, coeffs: Vec<[f32; 3]>) -> Self {
        let fast2 = <&[[f32; 3]; 9]>::try_from(coeffs.as_slice()).ok().map(|c| {
            // D(n) = Σ_i (K_i c_i) m_i(n), m = [1, y, z, x, xy, yz, 3z²−1, xz, x²−y²].
            let k = [K00, K1, K1, K1, K2N2, K2N2, K20, K2N2, K22];
            let mut p = [Vec4::ZERO; 9];
            for i in 0..9 {
                let ki = k[i] as f32;
                p[i] = Vec4::new(c[i][0] * ki, c[i][1] * ki, c[i][2] * ki, 0.0);
            }
            p
        });
        ShRgb { order, coeffs, fast2 }
    }

    /// The order-2 coefficients premultiplied by the basis constants (RGB in `xyz`, `w` = 0)
    /// that [`ShRgb::eval`] and [`ShRgb::eval_difference`] use; `None` for other orders.
    #[inline]
    pub fn order2_premultiplied(&self) -> Option<&[Vec4; 9]> {
        self.fast2.as_ref()
    }

    /// From three `f64` channels (r, g, b), each `num_coeffs(order)` long (rounded to f32).
    pub fn from_channels(order: usize, channels: [&[f64]; 3]) -> Result<Self> {
        check_order(order)?;
        let n = num_coeffs(order);
        if let Some(bad) = channels.iter().position(|c| c.len() != n) {
            return Err(Error::invalid_parameter(
                "channels",
                format!("channel {bad} has {} coefficients, order {order} needs {n}", channels[bad].len()),
            ));
        }
        let coeffs = (0..n).map(|i| [channels[0][i] as f32, channels[1][i] as f32, channels[2][i] as f32]).collect();
        Ok(ShRgb::build(order, coeffs))
    }

    /// SH order (bands `0..=order`).
    #[must_use]
    pub fn order(&self) -> usize {
        self.order
    }

    /// Coefficients, index `i = l(l+1)+m`, each `[r, g, b]`.
    #[must_use]
    pub fn coeffs(&self) -> &[[f32; 3]] {
        &self.coeffs
    }

    /// One channel as `f64` (0 = r, 1 = g, 2 = b; others give zeros).
    #[must_use]
    pub fn channel(&self, c: usize) -> Vec<f64> {
        self.coeffs.iter().map(|v| v.get(c).map_or(0.0, |&x| f64::from(x))).collect()
    }

    /// Evaluates the RGB function at the unit direction `dir`.
    ///
    /// Order 2 (the product default) is straight-line code: nine 4-lane multiply-adds on
    /// premultiplied coefficients (measured ≈4.6 ns per call single-threaded, against ≈9–13 ns
    /// for the basis-then-dot form); other orders go through [`eval_basis_f32`]. The two
    /// forms agree to f32 rounding. For whole buffers prefer [`ShRgb::eval_many`].
    #[inline]
    #[must_use]
    pub fn eval(&self, dir: Vec3) -> Vec3 {
        if let Some(p) = &self.fast2 {
            return eval_order2(p, dir.x, dir.y, dir.z).truncate();
        }
        let mut y = [0.0f32; 25];
        eval_basis_f32(self.order, dir, &mut y);
        let mut acc = Vec3::ZERO;
        for (ci, yi) in self.coeffs.iter().zip(y.iter()) {
            acc += Vec3::from_array(*ci) * *yi;
        }
        acc
    }
}

impl ShRgb {
    /// `self.eval(a) − self.eval(b)`, in one pass: the constant band cancels and the
    /// polynomial differences are taken before the coefficients are applied (the per-pixel
    /// reshading term D(ñ) − D(n) of recompositing). Exactly zero when `a == b`.
    #[inline]
    #[must_use]
    pub fn eval_difference(&self, a: Vec3, b: Vec3) -> Vec3 {
        if let Some(p) = &self.fast2 {
            let v = p[1] * (a.y - b.y)
                + p[2] * (a.z - b.z)
                + p[3] * (a.x - b.x)
                + p[4] * (a.x * a.y - b.x * b.y)
                + p[5] * (a.y * a.z - b.y * b.z)
                + p[6] * (3.0 * (a.z * a.z - b.z * b.z))
                + p[7] * (a.x * a.z - b.x * b.z)
                + p[8] * ((a.x * a.x - a.y * a.y) - (b.x * b.x - b.y * b.y));
            return v.truncate();
        }
        // The basis differences first, coefficient by coefficient (as recompositing's lanes
        // sum them).
        let (mut ya, mut yb) = ([0.0f32; NUM_COEFFS_MAX], [0.0f32; NUM_COEFFS_MAX]);
        eval_basis_f32(self.order, a, &mut ya);
        eval_basis_f32(self.order, b, &mut yb);
        let mut acc = Vec3::ZERO;
        for (i, ci) in self.coeffs.iter().enumerate().skip(1) {
            acc += Vec3::from_array(*ci) * (ya[i] - yb[i]);
        }
        acc
    }
}

impl ShRgb {
    /// Evaluates `dirs[i]` into `out[i]` for `i < min(dirs.len(), out.len())`.
    ///
    /// Order 2 runs four pixels at a time in structure-of-arrays lanes (the form SIMD units
    /// like); other orders call [`ShRgb::eval`]. Same results as `eval` up to f32 rounding.
    pub fn eval_many(&self, dirs: &[Vec3], out: &mut [Vec3]) {
        let n = dirs.len().min(out.len());
        let (dirs, out) = (&dirs[..n], &mut out[..n]);
        let Some(p) = &self.fast2 else {
            for (o, d) in out.iter_mut().zip(dirs) {
                *o = self.eval(*d);
            }
            return;
        };
        let mut dc = dirs.chunks_exact(4);
        let mut oc = out.chunks_exact_mut(4);
        for (d4, o4) in (&mut dc).zip(&mut oc) {
            let (mut x, mut y, mut z) = ([0.0f32; 4], [0.0f32; 4], [0.0f32; 4]);
            for l in 0..4 {
                (x[l], y[l], z[l]) = (d4[l].x, d4[l].y, d4[l].z);
            }
            let mut m = [[0.0f32; 4]; 9];
            for l in 0..4 {
                m[0][l] = 1.0;
                m[1][l] = y[l];
                m[2][l] = z[l];
                m[3][l] = x[l];
                m[4][l] = x[l] * y[l];
                m[5][l] = y[l] * z[l];
                m[6][l] = 3.0 * z[l] * z[l] - 1.0;
                m[7][l] = x[l] * z[l];
                m[8][l] = x[l] * x[l] - y[l] * y[l];
            }
            let mut rgb = [[0.0f32; 4]; 3];
            for c in 0..3 {
                for i in 0..9 {
                    for l in 0..4 {
                        rgb[c][l] += p[i][c] * m[i][l];
                    }
                }
            }
            for l in 0..4 {
                o4[l] = Vec3::new(rgb[0][l], rgb[1][l], rgb[2][l]);
            }
        }
        for (o, d) in oc.into_remainder().iter_mut().zip(dc.remainder()) {
            *o = self.eval(*d);
        }
    }
}

/// An order-2 environment at unit direction (x, y, z) from its premultiplied coefficients
/// ([`ShRgb::order2_premultiplied`]): all channels at once (`Vec4`) or one channel (`f32`),
/// with the same operations in the same order either way.
#[inline(always)]
pub(crate) fn eval_order2<T>(p: &[T; 9], x: f32, y: f32, z: f32) -> T
where
    T: Copy + std::ops::Add<Output = T> + std::ops::Mul<f32, Output = T>,
{
    p[0] + p[1] * y
        + p[2] * z
        + p[3] * x
        + p[4] * (x * y)
        + p[5] * (y * z)
        + p[6] * (3.0 * z * z - 1.0)
        + p[7] * (x * z)
        + p[8] * (x * x - y * y)
}

fn check_order(order: usize) -> Result<()> {
    if order > MAX_ORDER {
        return Err(Error::invalid_parameter("order", format!("SH order {order} exceeds {MAX_ORDER}")));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eval_difference_matches_two_evaluations_and_is_zero_on_equal_directions() {
        for order in 0..=MAX_ORDER {
            let coeffs: Vec<[f32; 3]> =
                (0..num_coeffs(order)).map(|i| [0.3 * i as f32 - 1.0, 0.5, (i as f32 * 0.7).sin()]).collect();
            let sh = ShRgb::from_coeffs(order, coeffs).unwrap();
            let a = Vec3::new(0.3, -0.5, 0.81).normalize();
            let b = Vec3::new(-0.2, 0.4, 0.89).normalize();
            let d = sh.eval_difference(a, b) - (sh.eval(a) - sh.eval(b));
            assert!(d.abs().max_element() < 1e-5, "order {order}: {d}");
            assert_eq!(sh.eval_difference(a, a), Vec3::ZERO);
        }
    }
    use std::f64::consts::PI;

    #[test]
    fn orthonormal_by_quadrature_all_pairs_to_order_4() {
        // 6 GL nodes × 12 φ nodes integrate degree-8 products exactly.
        let n = num_coeffs(MAX_ORDER);
        let mut gram = vec![0.0; n * n];
        let mut y = [0.0; 25];
        let nphi = 12;
        for (z, w) in gauss_legendre(6) {
            let s = (1.0 - z * z).sqrt();
            for j in 0..nphi {
                let phi = (j as f64 + 0.5) * 2.0 * PI / nphi as f64;
                eval_basis(4, DVec3::new(s * phi.cos(), s * phi.sin(), z), &mut y);
                for a in 0..n {
                    for b in 0..n {
                        gram[a * n + b] += w * 2.0 * PI / nphi as f64 * y[a] * y[b];
                    }
                }
            }
        }
        for a in 0..n {
            for b in 0..n {
                let want = if a == b { 1.0 } else { 0.0 };
                assert!((gram[a * n + b] - want).abs() < 1e-10, "<Y{a},Y{b}> = {}", gram[a * n + b]);
            }
        }
    }

    #[test]
    fn sign_convention_no_condon_shortley() {
        let mut y = [0.0; 25];
        eval_basis(4, DVec3::X, &mut y);
        assert!(y[3] > 0.0 && y[8] > 0.0 && y[15] > 0.0 && y[24] > 0.0); // cos(mφ) terms at φ=0
        eval_basis(1, DVec3::Y, &mut y);
        assert!(y[1] > 0.0);
        eval_basis(1, DVec3::Z, &mut y);
        assert!(y[2] > 0.0);
        let d = DVec3::new(1.0, 1.0, 1.0).normalize();
        eval_basis(4, d, &mut y);
        assert!(y[4] > 0.0 && y[5] > 0.0 && y[7] > 0.0 && y[10] > 0.0);
    }

    #[test]
    fn constant_projects_onto_y00_only() {
        let c = project(4, |_| 1.5, 8);
        assert!((c[0] - 2.0 * PI.sqrt() * 1.5).abs() < 1e-12);
        assert!(c[1..].iter().all(|v| v.abs() < 1e-12), "{c:?}");
    }

    #[test]
    fn clamped_cosine_projects_onto_zonal_coefficients() {
        // The kink at z = 0 limits GL convergence to O(n⁻²): 1000 nodes give ~1e-7.
        let c = project(4, |d| d.z.max(0.0), 1000);
        for l in 0..=4 {
            for m in -(l as i64)..=(l as i64) {
                let i = (l * (l + 1)) as i64 + m;
                let want =
                    if m == 0 { clamped_cosine_zonal(l) * ((2 * l + 1) as f64 / (4.0 * PI)).sqrt() } else { 0.0 };
                assert!((c[i as usize] - want).abs() < 1e-5, "l={l} m={m}: {} vs {want}", c[i as usize]);
            }
        }
        assert!((clamped_cosine_zonal(2) - PI / 4.0).abs() < 1e-15);
        assert!((clamped_cosine_zonal(4) + PI / 24.0).abs() < 1e-15);
        assert_eq!(clamped_cosine_zonal(3), 0.0);
    }

    #[test]
    fn directional_light_irradiance_matches_cosine_law_for_order_2_terms() {
        // A unit directional light along d has radiance coefficients Y_i(d); its irradiance
        // E(n) = Σ Â_l Y_i(d) Y_i(n) equals the order-4 truncation of max(0, n·d); check the
        // closed form at n = d: Σ_l Â_l (2l+1)/(4π) (addition theorem).
        let d = DVec3::new(0.3, -0.5, 0.8).normalize();
        let mut y = [0.0; 25];
        eval_basis(4, d, &mut y);
        let e = radiance_to_irradiance(&y);
        let at_d: f64 = e.iter().zip(&y).map(|(a, b)| a * b).sum();
        let want: f64 = (0..=4).map(|l| clamped_cosine_zonal(l) * (2 * l + 1) as f64 / (4.0 * PI)).sum();
        assert!((at_d - want).abs() < 1e-12);
    }

    #[test]
    fn f32_basis_agrees_with_f64() {
        let mut y64 = [0.0; 25];
        let mut y32 = [0.0f32; 25];
        for k in 0..500 {
            let t = k as f64 * 0.618_033_988_75;
            let z = 1.0 - 2.0 * ((k as f64 + 0.5) / 500.0);
            let s = (1.0 - z * z).sqrt();
            let d = DVec3::new(s * (t * 2.0 * PI).cos(), s * (t * 2.0 * PI).sin(), z);
            eval_basis(4, d, &mut y64);
            eval_basis_f32(4, d.as_vec3(), &mut y32);
            for i in 0..25 {
                assert!((f64::from(y32[i]) - y64[i]).abs() < 2e-6, "i={i}");
            }
            let b2 = basis2_f32(d.as_vec3());
            for i in 0..9 {
                assert_eq!(b2[i], y32[i]);
            }
        }
    }

    #[test]
    fn monomial_form_of_the_order_2_basis_matches_eval_basis() {
        let mut y = [0.0; 9];
        for k in 0..200 {
            let d =
                DVec3::new((k as f64 * 0.37).sin(), (k as f64 * 0.91).cos(), (k as f64 * 0.13).sin() - 0.2).normalize();
            eval_basis(2, d, &mut y);
            let (x, yy, z) = (d.x, d.y, d.z);
            let mono = [1.0, x, yy, z, x * x, x * yy, x * z, yy * yy, yy * z, z * z];
            for i in 0..9 {
                let v: f64 = (0..10).map(|m| BASIS2_MONOMIALS[i][m] * mono[m]).sum();
                assert!((v - y[i]).abs() < 1e-14, "i={i}: {v} vs {}", y[i]);
            }
        }
    }

    #[test]
    fn shrgb_eval_matches_generic_evaluation_for_all_orders() {
        for order in 0..=MAX_ORDER {
            let n = num_coeffs(order);
            let ch: Vec<Vec<f64>> =
                (0..3).map(|c| (0..n).map(|i| ((i * 7 + c * 3) % 11) as f64 * 0.1 - 0.4).collect()).collect();
            let sh = ShRgb::from_channels(order, [&ch[0], &ch[1], &ch[2]]).unwrap();
            let mut y = [0.0; 25];
            for k in 0..200 {
                let d = DVec3::new((k as f64 * 0.37).sin(), (k as f64 * 0.91).cos(), (k as f64 * 0.13).sin() - 0.2)
                    .normalize();
                eval_basis(order, d, &mut y);
                let got = sh.eval(d.as_vec3());
                for c in 0..3 {
                    let want: f64 = (0..n).map(|i| ch[c][i] * y[i]).sum();
                    assert!((f64::from(got[c]) - want).abs() < 1e-5, "order {order} c {c}");
                }
            }
        }
        let dirs: Vec<Vec3> =
            (0..103).map(|k| Vec3::new((k as f32).sin(), (k as f32 * 0.7).cos(), 0.3).normalize()).collect();
        for order in 0..=MAX_ORDER {
            let sh = ShRgb::from_coeffs(order, (0..num_coeffs(order)).map(|i| [i as f32 * 0.1, 0.5, -0.2]).collect())
                .unwrap();
            let mut out = vec![Vec3::ZERO; dirs.len()];
            sh.eval_many(&dirs, &mut out);
            for (d, o) in dirs.iter().zip(&out) {
                assert!((sh.eval(*d) - *o).abs().max_element() < 1e-5, "order {order}");
            }
        }
        assert!(ShRgb::zero(5).is_err());
        assert!(ShRgb::from_coeffs(2, vec![[0.0; 3]; 4]).is_err());
    }

    #[test]
    fn smoothness_weights_by_band() {
        assert_eq!(smoothness_weight(0), 0.0);
        assert_eq!(smoothness_weight(3), 4.0);
        assert_eq!(smoothness_weight(8), 36.0);
        assert_eq!(smoothness_weight(24), 400.0);
        assert_eq!(band_of(15), 3);
        assert_eq!(band_of(16), 4);
    }
}
