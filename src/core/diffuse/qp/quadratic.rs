//! Streaming kernels for a design whose columns are quadratic polynomials of a per-row point
//! `p = (x, y, z)` (e.g. the SH basis up to order 2 of a normal), with three targets per row.
//!
//! **Gram pass**: `AᵀA = P M Pᵀ` and `Aᵀb = P m_b`, where `P` (k×10) holds the columns'
//! coefficients over the monomials `mono = [1, x, y, z, xx, xy, xz, yy, yz, zz]`,
//! `M = Σ_i mono(p_i) mono(p_i)ᵀ` is made of the 35 moments `Σ x^a y^b z^c` (a + b + c ≤ 4)
//! and `m_b = Σ_i b_i mono(p_i)`. Per row that is 34 + 30 multiply-adds instead of the
//! 45 + 27 of the basis products, and no basis evaluation. Everything is `f64` (the points
//! and targets are `f32` values, so `xy` and `b·x` are exact; higher monomials round once or
//! twice): the moments carry relative errors of a few `f64` ulps, and `P M Pᵀ` loses at most
//! one digit to cancellation (`|P|` ≤ 3), far below the regulariser (≥ 1e-8 of the diagonal
//! for the diffuse fit's smallest useful λ) in every direction.
//!
//! **Scan**: `A_i c = w · mono(p_i)` with `w = Pᵀc` (10 coefficients), evaluated in `f32`
//! (8 or 16 lanes per AVX2 or AVX-512 register) together with a bound on its error against the `f64`
//! evaluation of the design rows ([`QBlock32::margin`]). Only blocks whose `f32` maximum
//! residual comes within that bound of the tolerance are evaluated again in `f64`, the way
//! the working-set solves evaluate them, so every row with `b_i − A_i c > tol` is found
//! exactly.
//!
//! Both work on blocks of [`BLOCK`] rows in structure-of-arrays form (`x`, `y`, `z`, the six
//! second-degree monomials, the targets). On AVX-512 the Gram pass keeps each chunk's 64
//! moment sums in vector lanes across its blocks, in three register-blocked sweeps per block
//! ([`MomentSums`]), and reduces them once per chunk; narrower units sweep each block with a
//! few accumulators in registers and reduce per block. They are generic over a [`pulp::Simd`] vector unit: the
//! passes run them, through `kernels::vectorized`, for the widest unit the CPU has (AVX-512
//! or AVX2 with FMA, detected at run time; explicit vectors with fused multiply-adds), else
//! for the baseline instruction set (two-lane arrays that LLVM vectorises with SSE2).

use super::BLOCK;
use glam::Vec3;
use pulp::Simd;

/// Number of monomials of degree ≤ 2 in three variables.
pub const MONOMIALS: usize = 10;

/// Number of moments `Σ x^a y^b z^c` with `a + b + c ≤ 4`.
const MOMENTS: usize = 35;

/// A design given as quadratic polynomials of a per-row point (see the module docs).
#[derive(Debug, Clone, Copy)]
pub struct Quadratic<'a> {
    /// The point of each row.
    pub points: &'a [Vec3],
    /// The three targets of each row (same length as `points`).
    pub targets: &'a [[f32; 3]],
    /// Column `j` of the design is `Σ_m columns[j][m] · mono_m(p)`,
    /// `mono = [1, x, y, z, xx, xy, xz, yy, yz, zz]`.
    pub columns: &'a [[f64; MONOMIALS]],
}

/// Exponents (of x, y, z) of the monomials, in the order of [`Quadratic::columns`].
const MONO_EXP: [[u8; 3]; MONOMIALS] =
    [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [2, 0, 0], [1, 1, 0], [1, 0, 1], [0, 2, 0], [0, 1, 1], [0, 0, 2]];

/// Exponents of the moments in the order [`moments_block`] accumulates them (0: the count).
const MOMENT_EXP: [[u8; 3]; MOMENTS] = [
    [0, 0, 0],
    // Σ x, y, z
    [1, 0, 0],
    [0, 1, 0],
    [0, 0, 1],
    // Σ xx, xy, xz, yy, yz, zz
    [2, 0, 0],
    [1, 1, 0],
    [1, 0, 1],
    [0, 2, 0],
    [0, 1, 1],
    [0, 0, 2],
    // x · (xx, yy, zz)
    [3, 0, 0],
    [1, 2, 0],
    [1, 0, 2],
    // y · (xx, yy, zz)
    [2, 1, 0],
    [0, 3, 0],
    [0, 1, 2],
    // z · (xx, xy, yy, zz)
    [2, 0, 1],
    [1, 1, 1],
    [0, 2, 1],
    [0, 0, 3],
    // xx · (xx, xy, xz, yy, yz, zz)
    [4, 0, 0],
    [3, 1, 0],
    [3, 0, 1],
    [2, 2, 0],
    [2, 1, 1],
    [2, 0, 2],
    // yy · (xy, yy, yz, zz)
    [1, 3, 0],
    [0, 4, 0],
    [0, 3, 1],
    [0, 2, 2],
    // zz · (xy, xz, yz, zz)
    [1, 1, 2],
    [1, 0, 3],
    [0, 1, 3],
    [0, 0, 4],
    // xy · yz
    [1, 2, 1],
];

impl Quadratic<'_> {
    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.points.len()
    }

    /// Number of unknowns.
    pub fn cols(&self) -> usize {
        self.columns.len()
    }

    /// The monomials of one point in `f64`.
    #[inline]
    #[must_use]
    pub fn monomials(p: Vec3) -> [f64; MONOMIALS] {
        let (x, y, z) = (f64::from(p.x), f64::from(p.y), f64::from(p.z));
        [1.0, x, y, z, x * x, x * y, x * z, y * y, y * z, z * z]
    }

    /// Design row of `point`: `out[j] = Σ_m columns[j][m] · mono_m` (m ascending).
    #[inline]
    pub fn design_row(&self, point: Vec3, out: &mut [f64]) {
        let mono = Self::monomials(point);
        for (o, col) in out.iter_mut().zip(self.columns) {
            let mut s = 0.0;
            for m in 0..MONOMIALS {
                s += col[m] * mono[m];
            }
            *o = s;
        }
    }

    /// `AᵀA` (k×k, row-major, full) from the moments of [`MOMENT_EXP`] (`moments[0]` the count).
    pub(super) fn gram(&self, moments: &[f64]) -> Vec<f64> {
        let k = self.cols();
        let mut mm = [[0.0f64; MONOMIALS]; MONOMIALS];
        for a in 0..MONOMIALS {
            for b in 0..MONOMIALS {
                let e = [0, 1, 2].map(|d| MONO_EXP[a][d] + MONO_EXP[b][d]);
                let idx = MOMENT_EXP.iter().position(|x| *x == e).expect("every product of two monomials is a moment");
                mm[a][b] = moments[idx];
            }
        }
        // P M, then (P M) Pᵀ; symmetric by construction of the sums' order below.
        let mut pm = vec![[0.0f64; MONOMIALS]; k];
        for j in 0..k {
            for b in 0..MONOMIALS {
                let mut s = 0.0;
                for a in 0..MONOMIALS {
                    s += self.columns[j][a] * mm[a][b];
                }
                pm[j][b] = s;
            }
        }
        let mut g = vec![0.0; k * k];
        for i in 0..k {
            for j in i..k {
                let mut s = 0.0;
                for b in 0..MONOMIALS {
                    s += pm[i][b] * self.columns[j][b];
                }
                g[i * k + j] = s;
                g[j * k + i] = s;
            }
        }
        g
    }

    /// `Aᵀb` of one target from its monomial moments `Σ b · mono`.
    pub(super) fn atb(&self, tmom: &[f64; MONOMIALS]) -> Vec<f64> {
        self.columns.iter().map(|col| (0..MONOMIALS).map(|m| col[m] * tmom[m]).fold(0.0, |s, v| s + v)).collect()
    }

    /// Monomial coefficients `w = Pᵀc` of the fitted function `A c`.
    pub(super) fn weights(&self, c: &[f64]) -> [f64; MONOMIALS] {
        let mut w = [0.0; MONOMIALS];
        for (col, cj) in self.columns.iter().zip(c) {
            for m in 0..MONOMIALS {
                w[m] += col[m] * cj;
            }
        }
        w
    }
}

/// One block in structure-of-arrays form: `v[0..3]` = x, y, z; `v[3..9]` = xx, xy, xz, yy,
/// yz, zz; `b[t]` the targets. Rows `len..` are zero.
pub(super) struct QBlock {
    pub(super) v: [[f64; BLOCK]; 9],
    pub(super) b: [[f64; BLOCK]; 3],
}

impl QBlock {
    pub(super) fn boxed() -> Box<Self> {
        Box::new(QBlock { v: [[0.0; BLOCK]; 9], b: [[0.0; BLOCK]; 3] })
    }

    /// Loads rows `start..start + len` (`len ≤ BLOCK`) of `q`.
    #[inline(always)]
    pub(super) fn load(&mut self, q: &Quadratic<'_>, start: usize, len: usize) {
        let pts = &q.points[start..start + len];
        let tgs = &q.targets[start..start + len];
        {
            let [x, y, z, ..] = &mut self.v;
            if let Ok(full) = <&[Vec3; BLOCK]>::try_from(pts) {
                // A constant trip count: the deinterleave vectorises.
                for r in 0..BLOCK {
                    x[r] = f64::from(full[r].x);
                    y[r] = f64::from(full[r].y);
                    z[r] = f64::from(full[r].z);
                }
            } else {
                for (r, p) in pts.iter().enumerate() {
                    x[r] = f64::from(p.x);
                    y[r] = f64::from(p.y);
                    z[r] = f64::from(p.z);
                }
            }
            if len < BLOCK {
                x[len..].fill(0.0);
                y[len..].fill(0.0);
                z[len..].fill(0.0);
            }
        }
        {
            let [b0, b1, b2] = &mut self.b;
            if let Ok(full) = <&[[f32; 3]; BLOCK]>::try_from(tgs) {
                for r in 0..BLOCK {
                    b0[r] = f64::from(full[r][0]);
                    b1[r] = f64::from(full[r][1]);
                    b2[r] = f64::from(full[r][2]);
                }
            } else {
                for (r, s) in tgs.iter().enumerate() {
                    b0[r] = f64::from(s[0]);
                    b1[r] = f64::from(s[1]);
                    b2[r] = f64::from(s[2]);
                }
            }
            if len < BLOCK {
                b0[len..].fill(0.0);
                b1[len..].fill(0.0);
                b2[len..].fill(0.0);
            }
        }
        let [x, y, z, xx, xy, xz, yy, yz, zz] = &mut self.v;
        for r in 0..BLOCK {
            let (a, b, c) = (x[r], y[r], z[r]);
            xx[r] = a * a;
            xy[r] = a * b;
            xz[r] = a * c;
            yy[r] = b * b;
            yz[r] = b * c;
            zz[r] = c * c;
        }
    }
}

/// Lanes of the baseline kernels' accumulators (one SSE2 register of `f64`): more would
/// spill the sixteen registers.
const LANES: usize = 2;

/// Sum of the lanes of one accumulator, in a fixed order.
#[inline(always)]
fn lane_sum(a: &[f64; LANES]) -> f64 {
    a[0] + a[1]
}

/// `out[j] += Σ_r a_j[r]` for each of the `M` arrays.
#[inline(always)]
fn sums<S: Simd, const M: usize>(simd: S, a: [&[f64; BLOCK]; M], out: &mut [f64]) {
    if S::F64_LANES >= 4 {
        let a = a.map(|x| S::as_simd_f64s(x).0);
        let n = a[0].len();
        let zero = simd.splat_f64s(0.0);
        let a = a.map(|x| &x[..n]);
        let mut acc = [[zero; 2]; M];
        for i in (0..n).step_by(2) {
            for j in 0..M {
                acc[j][0] = simd.add_f64s(acc[j][0], a[j][i]);
                acc[j][1] = simd.add_f64s(acc[j][1], a[j][i + 1]);
            }
        }
        for j in 0..M {
            out[j] += simd.reduce_sum_f64s(simd.add_f64s(acc[j][0], acc[j][1]));
        }
    } else {
        let mut acc = [[0.0f64; LANES]; M];
        for r in (0..BLOCK).step_by(LANES) {
            for j in 0..M {
                for l in 0..LANES {
                    acc[j][l] += a[j][r + l];
                }
            }
        }
        for j in 0..M {
            out[j] += lane_sum(&acc[j]);
        }
    }
}

/// `out[j] += Σ_r l[r] · a_j[r]` for each of the `M` arrays (each value of `l` loaded once
/// for all `M`). With a vector unit of four or more lanes (AVX2, AVX-512) the products are
/// fused with the sums; two accumulators per array hide the latency of the fused adds.
#[inline(always)]
fn dots<S: Simd, const M: usize>(simd: S, l: &[f64; BLOCK], a: [&[f64; BLOCK]; M], out: &mut [f64]) {
    if S::F64_LANES >= 4 {
        let l = S::as_simd_f64s(l).0;
        let n = l.len();
        let a = a.map(|x| &S::as_simd_f64s(x).0[..n]);
        let zero = simd.splat_f64s(0.0);
        let mut acc = [[zero; 2]; M];
        for i in (0..n).step_by(2) {
            let (l0, l1) = (l[i], l[i + 1]);
            for j in 0..M {
                acc[j][0] = simd.mul_add_e_f64s(l0, a[j][i], acc[j][0]);
                acc[j][1] = simd.mul_add_e_f64s(l1, a[j][i + 1], acc[j][1]);
            }
        }
        for j in 0..M {
            out[j] += simd.reduce_sum_f64s(simd.add_f64s(acc[j][0], acc[j][1]));
        }
    } else {
        let mut acc = [[0.0f64; LANES]; M];
        for r in (0..BLOCK).step_by(LANES) {
            for j in 0..M {
                for ln in 0..LANES {
                    acc[j][ln] += l[r + ln] * a[j][r + ln];
                }
            }
        }
        for j in 0..M {
            out[j] += lane_sum(&acc[j]);
        }
    }
}

/// Adds the block's moments (order of [`MOMENT_EXP`], from index 1) to `mom[1..35]` and its
/// target moments `Σ b_t · mono` to `tmom[t]`, with the vector unit `simd`.
#[inline(always)]
pub(super) fn moments_block<S: Simd>(simd: S, q: &QBlock, mom: &mut [f64], tmom: &mut [[f64; MONOMIALS]; 3]) {
    let [x, y, z, xx, xy, xz, yy, yz, zz] = &q.v;
    sums(simd, [x, y, z, xx], &mut mom[1..5]);
    sums(simd, [xy, xz, yy], &mut mom[5..8]);
    sums(simd, [yz, zz], &mut mom[8..10]);
    dots(simd, x, [xx, yy, zz], &mut mom[10..13]);
    dots(simd, y, [xx, yy, zz], &mut mom[13..16]);
    dots(simd, z, [xx, xy, yy, zz], &mut mom[16..20]);
    dots(simd, xx, [xx, xy, xz], &mut mom[20..23]);
    dots(simd, xx, [yy, yz, zz], &mut mom[23..26]);
    dots(simd, yy, [xy, yy, yz, zz], &mut mom[26..30]);
    dots(simd, zz, [xy, xz, yz, zz], &mut mom[30..34]);
    dots(simd, xy, [yz], &mut mom[34..35]);
    for (t, b) in q.b.iter().enumerate() {
        sums(simd, [b], &mut tmom[t][0..1]);
        dots(simd, b, [x, y, z], &mut tmom[t][1..4]);
        dots(simd, b, [xx, xy, xz], &mut tmom[t][4..7]);
        dots(simd, b, [yy, yz, zz], &mut tmom[t][7..10]);
    }
}

/// One chunk's moments while it is being accumulated (see [`Self::add`]).
///
/// With a vector unit of eight or more `f64` lanes and 32 registers (AVX-512) the sums stay
/// in lanes for the whole chunk and are reduced once, in [`Self::finish`]; each block is
/// swept in three register-blocked passes — the 19 moments of degree ≤ 3, the 15 of degree
/// 4, and per target its 10 moments — that each hold all their accumulators in registers
/// and load every monomial of a row once. Narrower units (AVX2's 16 registers, the
/// baseline) sum each block with [`moments_block`] instead.
pub(super) struct MomentSums<S: Simd> {
    /// Lane sums of `mom[1..35]` (degree ≤ 3 first, as in [`MOMENT_EXP`]).
    low: [S::f64s; 19],
    high: [S::f64s; 15],
    /// Lane sums of `Σ b_t · mono` per target.
    target: [[S::f64s; MONOMIALS]; 3],
    /// The scalar sums of the narrow path.
    mom: [f64; MOMENTS],
    tmom: [[f64; MONOMIALS]; 3],
}

impl<S: Simd> MomentSums<S> {
    /// Whether `S` takes the register-blocked path.
    const WIDE: bool = S::F64_LANES >= 8;

    #[inline(always)]
    pub(super) fn new(simd: S) -> Self {
        let zero = simd.splat_f64s(0.0);
        MomentSums {
            low: [zero; 19],
            high: [zero; 15],
            target: [[zero; MONOMIALS]; 3],
            mom: [0.0; MOMENTS],
            tmom: [[0.0; MONOMIALS]; 3],
        }
    }

    /// Adds the moments of block `q` (rows past its length are zero and add nothing).
    #[inline(always)]
    pub(super) fn add(&mut self, simd: S, q: &QBlock) {
        if !Self::WIDE {
            moments_block(simd, q, &mut self.mom, &mut self.tmom);
            return;
        }
        let [x, y, z, xx, xy, xz, yy, yz, zz] = q.v.each_ref().map(|a| S::as_simd_f64s(a).0);
        let n = x.len();
        let (x, y, z) = (&x[..n], &y[..n], &z[..n]);
        let (xx, xy, xz, yy, yz, zz) = (&xx[..n], &xy[..n], &xz[..n], &yy[..n], &yz[..n], &zz[..n]);
        let fma = |a: S::f64s, b: S::f64s, c: S::f64s| simd.mul_add_e_f64s(a, b, c);
        let mut a = self.low;
        for i in 0..n {
            let (x, y, z, xx, xy, xz, yy, yz, zz) = (x[i], y[i], z[i], xx[i], xy[i], xz[i], yy[i], yz[i], zz[i]);
            for (k, v) in [x, y, z, xx, xy, xz, yy, yz, zz].into_iter().enumerate() {
                a[k] = simd.add_f64s(a[k], v);
            }
            for (k, v) in [xx, yy, zz].into_iter().enumerate() {
                a[9 + k] = fma(x, v, a[9 + k]);
                a[12 + k] = fma(y, v, a[12 + k]);
            }
            for (k, v) in [xx, xy, yy, zz].into_iter().enumerate() {
                a[15 + k] = fma(z, v, a[15 + k]);
            }
        }
        self.low = a;
        let mut a = self.high;
        for i in 0..n {
            let (xx, xy, xz, yy, yz, zz) = (xx[i], xy[i], xz[i], yy[i], yz[i], zz[i]);
            for (k, v) in [xx, xy, xz, yy, yz, zz].into_iter().enumerate() {
                a[k] = fma(xx, v, a[k]);
            }
            for (k, v) in [xy, yy, yz, zz].into_iter().enumerate() {
                a[6 + k] = fma(yy, v, a[6 + k]);
            }
            for (k, v) in [xy, xz, yz, zz].into_iter().enumerate() {
                a[10 + k] = fma(zz, v, a[10 + k]);
            }
            a[14] = fma(xy, yz, a[14]);
        }
        self.high = a;
        for (t, b) in q.b.iter().enumerate() {
            let b = &S::as_simd_f64s(b).0[..n];
            let mut a = self.target[t];
            for i in 0..n {
                let bi = b[i];
                a[0] = simd.add_f64s(a[0], bi);
                for (k, v) in [x[i], y[i], z[i], xx[i], xy[i], xz[i], yy[i], yz[i], zz[i]].into_iter().enumerate() {
                    a[1 + k] = fma(bi, v, a[1 + k]);
                }
            }
            self.target[t] = a;
        }
    }

    /// Adds the chunk's sums to `mom[1..35]` and `tmom`.
    #[inline(always)]
    pub(super) fn finish(&self, simd: S, mom: &mut [f64], tmom: &mut [[f64; MONOMIALS]; 3]) {
        if !Self::WIDE {
            for (m, v) in mom[1..MOMENTS].iter_mut().zip(&self.mom[1..]) {
                *m += v;
            }
            for (t, tm) in tmom.iter_mut().zip(&self.tmom) {
                for (a, b) in t.iter_mut().zip(tm) {
                    *a += b;
                }
            }
            return;
        }
        for (m, &v) in mom[1..MOMENTS].iter_mut().zip(self.low.iter().chain(&self.high)) {
            *m += simd.reduce_sum_f64s(v);
        }
        for (t, lanes) in tmom.iter_mut().zip(&self.target) {
            for (a, &v) in t.iter_mut().zip(lanes) {
                *a += simd.reduce_sum_f64s(v);
            }
        }
    }
}

/// The larger of two values (a compare and a select: vectorises, unlike `f32::max`'s NaN
/// rules; the inputs are finite).
#[inline(always)]
fn larger(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}

/// One block in `f32` structure-of-arrays form for the scan: as [`QBlock`], plus the block's
/// largest coordinate magnitude and target magnitudes (for the error bound of the scan).
pub(super) struct QBlock32 {
    pub(super) v: [[f32; BLOCK]; 9],
    pub(super) b: [[f32; BLOCK]; 3],
    /// `max_r max(|x|, |y|, |z|)`.
    pub(super) rmax: f32,
    /// `max_r |b_t|`.
    pub(super) bmax: [f32; 3],
}

impl QBlock32 {
    pub(super) fn boxed() -> Box<Self> {
        Box::new(QBlock32 { v: [[0.0; BLOCK]; 9], b: [[0.0; BLOCK]; 3], rmax: 0.0, bmax: [0.0; 3] })
    }

    /// Loads rows `start..start + len` (`len ≤ BLOCK`) of `q`.
    #[inline(always)]
    pub(super) fn load(&mut self, q: &Quadratic<'_>, start: usize, len: usize) {
        let pts = &q.points[start..start + len];
        let tgs = &q.targets[start..start + len];
        {
            let [x, y, z, ..] = &mut self.v;
            if let Ok(full) = <&[Vec3; BLOCK]>::try_from(pts) {
                for r in 0..BLOCK {
                    x[r] = full[r].x;
                    y[r] = full[r].y;
                    z[r] = full[r].z;
                }
            } else {
                for (r, p) in pts.iter().enumerate() {
                    x[r] = p.x;
                    y[r] = p.y;
                    z[r] = p.z;
                }
            }
            x[len..].fill(0.0);
            y[len..].fill(0.0);
            z[len..].fill(0.0);
        }
        {
            let [b0, b1, b2] = &mut self.b;
            if let Ok(full) = <&[[f32; 3]; BLOCK]>::try_from(tgs) {
                for r in 0..BLOCK {
                    b0[r] = full[r][0];
                    b1[r] = full[r][1];
                    b2[r] = full[r][2];
                }
            } else {
                for (r, s) in tgs.iter().enumerate() {
                    b0[r] = s[0];
                    b1[r] = s[1];
                    b2[r] = s[2];
                }
            }
            b0[len..].fill(0.0);
            b1[len..].fill(0.0);
            b2[len..].fill(0.0);
        }
        let [x, y, z, xx, xy, xz, yy, yz, zz] = &mut self.v;
        for r in 0..BLOCK {
            let (a, b, c) = (x[r], y[r], z[r]);
            xx[r] = a * a;
            xy[r] = a * b;
            xz[r] = a * c;
            yy[r] = b * b;
            yz[r] = b * c;
            zz[r] = c * c;
        }
        let mut rm = [0.0f32; 16];
        for ((cx, cy), cz) in x.chunks_exact(16).zip(y.chunks_exact(16)).zip(z.chunks_exact(16)) {
            for l in 0..16 {
                rm[l] = larger(rm[l], larger(cx[l].abs(), larger(cy[l].abs(), cz[l].abs())));
            }
        }
        self.rmax = rm.iter().fold(0.0, |m, &v| larger(m, v));
        for t in 0..3 {
            let mut bm = [0.0f32; 16];
            for c in self.b[t].chunks_exact(16) {
                for l in 0..16 {
                    bm[l] = larger(bm[l], c[l].abs());
                }
            }
            self.bmax[t] = bm.iter().fold(0.0, |m, &v| larger(m, v));
        }
    }

    /// A bound on `|v32 − v64|` for the block's rows: the `f32` residuals of
    /// [`residuals32_block`] against the `f64` ones of the design rows (whose own error,
    /// ~1e-15 relative, is negligible here). In the `f32` evaluation each term `w_m·mono_m`
    /// goes through at most 8 roundings of `u = 2⁻²⁴`: the coefficient, the second-degree
    /// monomial, the product, two sums inside its group, two sums joining the groups and the
    /// final difference (fused multiply-adds only remove roundings); `b` through one. So
    /// `|v32 − v64| ≤ γ₈ · (Σ_m |w_m|·|mono_m| + |b|)` with `γ₈ = 8u/(1 − 8u) < 8.001u`;
    /// the margin is `10u` times that sum, with `|mono_m| ≤ rmax^deg(m)` and `|b| ≤ bmax`.
    pub(super) fn margin(&self, t: usize, w: &[f64; MONOMIALS]) -> f64 {
        let r = f64::from(self.rmax);
        // Σ_m |w_m|·r^deg(m), by degree (monomials 0 | 1..4 | 4..10, see MONO_EXP).
        let by_degree = |range: std::ops::Range<usize>| w[range].iter().map(|v| v.abs()).sum::<f64>();
        let s = by_degree(0..1) + r * (by_degree(1..4) + r * by_degree(4..MONOMIALS));
        10.0 * f64::from(f32::EPSILON) * 0.5 * (s + f64::from(self.bmax[t]))
    }
}

/// `b − w · mono` for one vector of rows: `mono` = x, y, z, xx, xy, xz, yy, yz, zz (the
/// constant monomial is `w[0]`), products fused with the sums where the unit has FMA. The
/// grouping is the one [`QBlock32::margin`] counts roundings for.
#[inline(always)]
pub(super) fn residual_lanes<S: Simd>(simd: S, w: &[S::f32s; MONOMIALS], m: [S::f32s; 9], b: S::f32s) -> S::f32s {
    let [x, y, z, xx, xy, xz, yy, yz, zz] = m;
    let lin = simd.mul_add_e_f32s(w[3], z, simd.mul_add_e_f32s(w[2], y, simd.mul_add_e_f32s(w[1], x, w[0])));
    let quad_x = simd.mul_add_e_f32s(w[6], xz, simd.mul_add_e_f32s(w[5], xy, simd.mul_f32s(w[4], xx)));
    let quad_y = simd.mul_add_e_f32s(w[9], zz, simd.mul_add_e_f32s(w[8], yz, simd.mul_f32s(w[7], yy)));
    simd.sub_f32s(b, simd.add_f32s(lin, simd.add_f32s(quad_x, quad_y)))
}

/// `v[r] = b[r] − w · mono(p_r)` for the block's rows in `f32` (padding rows: 0), with
/// the vector unit `simd` (products fused with the sums where it has FMA).
#[inline(always)]
pub(super) fn residuals32_block<S: Simd>(
    simd: S,
    q: &QBlock32,
    t: usize,
    w: &[f32; MONOMIALS],
    len: usize,
    v: &mut [f32; BLOCK],
) {
    if S::F32_LANES >= 8 {
        let c = q.v.each_ref().map(|a| S::as_simd_f32s(a).0);
        let b = S::as_simd_f32s(&q.b[t]).0;
        let out = S::as_mut_simd_f32s(v).0;
        let n = out.len();
        let [x, y, z, xx, xy, xz, yy, yz, zz] = c.map(|a| &a[..n]);
        let b = &b[..n];
        let wv = w.map(|wi| simd.splat_f32s(wi));
        for i in 0..n {
            out[i] = residual_lanes(simd, &wv, [x[i], y[i], z[i], xx[i], xy[i], xz[i], yy[i], yz[i], zz[i]], b[i]);
        }
    } else {
        let [x, y, z, xx, xy, xz, yy, yz, zz] = &q.v;
        let b = &q.b[t];
        for r in 0..BLOCK {
            let lin = w[0] + w[1] * x[r] + w[2] * y[r] + w[3] * z[r];
            let quad_x = w[4] * xx[r] + w[5] * xy[r] + w[6] * xz[r];
            let quad_y = w[7] * yy[r] + w[8] * yz[r] + w[9] * zz[r];
            v[r] = b[r] - (lin + (quad_x + quad_y));
        }
    }
    v[len..].fill(0.0);
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::core::test_rng::Rng;

    /// The `f32` residuals of every instruction set this CPU runs (the baseline and the
    /// detected vector unit) stay within [`QBlock32::margin`] of the `f64` design rows, on
    /// blocks built to cancel: targets equal to the fitted function (residuals ≈ 0, where
    /// the scan decides), coefficients up to 1e4 of both signs, and short blocks.
    #[test]
    fn f32_residuals_stay_within_their_margin() {
        struct Residuals<'a>(&'a QBlock32, &'a [f32; MONOMIALS], usize);
        impl pulp::WithSimd for Residuals<'_> {
            type Output = [f32; BLOCK];
            #[inline(always)]
            fn with_simd<S: Simd>(self, simd: S) -> [f32; BLOCK] {
                let mut v = [0.0f32; BLOCK];
                residuals32_block(simd, self.0, 0, self.1, self.2, &mut v);
                v
            }
        }
        let mut rng = Rng(7);
        let mut worst = 0.0f64;
        for trial in 0..400 {
            let scale = 10f64.powi((trial % 5) as i32 - 1);
            let columns: Vec<[f64; MONOMIALS]> =
                (0..9).map(|_| [0; MONOMIALS].map(|_| rng.next() * scale * 100.0)).collect();
            let c: Vec<f64> = (0..9).map(|_| rng.next()).collect();
            let len = if trial % 7 == 0 { 1 + trial % BLOCK } else { BLOCK };
            let points: Vec<Vec3> = (0..len)
                .map(|_| Vec3::new(rng.next() as f32, rng.next() as f32, rng.next() as f32).normalize())
                .collect();
            let q0 = Quadratic { points: &points, targets: &[], columns: &columns };
            let targets: Vec<[f32; 3]> = points
                .iter()
                .map(|&p| {
                    let mut row = [0.0; 9];
                    q0.design_row(p, &mut row);
                    let f: f64 = row.iter().zip(&c).map(|(a, b)| a * b).sum();
                    [(f * (1.0 + 1e-6 * rng.next())) as f32; 3]
                })
                .collect();
            let q = Quadratic { points: &points, targets: &targets, columns: &columns };
            let mut block = QBlock32::boxed();
            block.load(&q, 0, len);
            let w = q.weights(&c);
            let w32 = w.map(|x| x as f32);
            let e = block.margin(0, &w);
            let arches = [
                pulp::Scalar::new().vectorize(Residuals(&block, &w32, len)),
                pulp::Arch::new().dispatch(Residuals(&block, &w32, len)),
            ];
            for v32 in arches {
                for r in 0..len {
                    let mut row = [0.0; 9];
                    q.design_row(points[r], &mut row);
                    let v64 = f64::from(targets[r][0]) - row.iter().zip(&c).map(|(a, b)| a * b).sum::<f64>();
                    let err = (f64::from(v32[r]) - v64).abs();
                    assert!(err <= e, "trial {trial}, row {r}: |v32 − v64| = {err:e} > margin {e:e}");
                    worst = worst.max(err / e);
                }
                assert!(v32[len..].iter().all(|&v| v == 0.0), "padding rows must hold 0");
            }
        }
        // The bound is not vacuous: some rows use a good part of it.
        assert!(worst > 0.05, "largest error / margin = {worst}");
    }

    /// The moment sums of the baseline instruction set and of the detected vector unit
    /// agree with a direct `f64` sum of the monomial products to a few ulps (both are
    /// exercised whatever CPU runs the tests), over several blocks, the last one short.
    #[test]
    fn moments_match_direct_sums_on_every_instruction_set() {
        struct Moments<'a>(&'a Quadratic<'a>);
        impl pulp::WithSimd for Moments<'_> {
            type Output = (Vec<f64>, [[f64; MONOMIALS]; 3]);
            #[inline(always)]
            fn with_simd<S: Simd>(self, simd: S) -> Self::Output {
                let mut mom = vec![0.0; MOMENTS];
                let mut tmom = [[0.0; MONOMIALS]; 3];
                let mut sums = MomentSums::new(simd);
                let mut block = QBlock::boxed();
                let n = self.0.rows();
                for start in (0..n).step_by(BLOCK) {
                    block.load(self.0, start, BLOCK.min(n - start));
                    sums.add(simd, &block);
                }
                sums.finish(simd, &mut mom, &mut tmom);
                (mom, tmom)
            }
        }
        let mut rng = Rng(11);
        let len = 3 * BLOCK - 5;
        let points: Vec<Vec3> =
            (0..len).map(|_| Vec3::new(rng.next() as f32, rng.next() as f32, rng.next() as f32).normalize()).collect();
        let targets: Vec<[f32; 3]> = (0..len).map(|_| [0; 3].map(|_| (rng.next() * 50.0) as f32)).collect();
        let q = Quadratic { points: &points, targets: &targets, columns: &[] };
        let mut direct = vec![0.0; MOMENTS];
        let mut abs = vec![0.0; MOMENTS];
        let mut tdirect = [[0.0; MONOMIALS]; 3];
        for (p, b) in points.iter().zip(&targets) {
            let (x, y, z) = (f64::from(p.x), f64::from(p.y), f64::from(p.z));
            for (m, e) in MOMENT_EXP.iter().enumerate().skip(1) {
                let v = x.powi(i32::from(e[0])) * y.powi(i32::from(e[1])) * z.powi(i32::from(e[2]));
                direct[m] += v;
                abs[m] += v.abs();
            }
            let mono = Quadratic::monomials(*p);
            for t in 0..3 {
                for m in 0..MONOMIALS {
                    tdirect[t][m] += f64::from(b[t]) * mono[m];
                }
            }
        }
        let runs = [pulp::Scalar::new().vectorize(Moments(&q)), pulp::Arch::new().dispatch(Moments(&q))];
        for (mom, tmom) in runs {
            for m in 1..MOMENTS {
                assert!(
                    (mom[m] - direct[m]).abs() <= 1e-13 * abs[m],
                    "moment {:?}: {} vs {}",
                    MOMENT_EXP[m],
                    mom[m],
                    direct[m]
                );
            }
            for t in 0..3 {
                for m in 0..MONOMIALS {
                    assert!((tmom[t][m] - tdirect[t][m]).abs() <= 1e-10, "target {t} moment {m}");
                }
            }
        }
    }
}
