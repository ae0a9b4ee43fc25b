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
//! (four lanes per SSE register) together with a bound on its error against the `f64`
//! evaluation of the design rows ([`QBlock32::margin`]). Only blocks whose `f32` maximum
//! residual comes within that bound of the tolerance are evaluated again in `f64`, the way
//! the working-set solves evaluate them, so every row with `b_i − A_i c > tol` is found
//! exactly.
//!
//! Both work on blocks of [`BLOCK`] rows in structure-of-arrays form (`x`, `y`, `z`, the six
//! second-degree monomials, the targets), with sweeps over a block that keep a few
//! accumulators in eight independent lanes: LLVM vectorises them with baseline SSE2.

use super::BLOCK;
use glam::Vec3;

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
    #[inline]
    pub(super) fn load(&mut self, q: &Quadratic<'_>, start: usize, len: usize) {
        let pts = &q.points[start..start + len];
        let tgs = &q.targets[start..start + len];
        {
            let [x, y, z, ..] = &mut self.v;
            for (r, p) in pts.iter().enumerate() {
                x[r] = f64::from(p.x);
                y[r] = f64::from(p.y);
                z[r] = f64::from(p.z);
            }
            if len < BLOCK {
                x[len..].fill(0.0);
                y[len..].fill(0.0);
                z[len..].fill(0.0);
            }
        }
        {
            let [b0, b1, b2] = &mut self.b;
            for (r, s) in tgs.iter().enumerate() {
                b0[r] = f64::from(s[0]);
                b1[r] = f64::from(s[1]);
                b2[r] = f64::from(s[2]);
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

/// Lanes of the accumulators: eight independent sums (four SSE registers) hide the latency
/// of the additions.
const LANES: usize = 8;

#[inline(always)]
fn lane_sum(a: &[f64; LANES]) -> f64 {
    ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]))
}

/// `out[j] += Σ_r a_j[r]` for each of the `M` arrays.
#[inline(always)]
fn sums<const M: usize>(a: [&[f64; BLOCK]; M], out: &mut [f64]) {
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

/// `out[j] += Σ_r l[r] · a_j[r]` for each of the `M` arrays (each value of `l` loaded once
/// for all `M`).
#[inline(always)]
fn dots<const M: usize>(l: &[f64; BLOCK], a: [&[f64; BLOCK]; M], out: &mut [f64]) {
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

/// Adds the block's moments (order of [`MOMENT_EXP`], from index 1) to `mom[1..35]` and its
/// target moments `Σ b_t · mono` to `tmom[t]`.
#[inline]
pub(super) fn moments_block(q: &QBlock, mom: &mut [f64], tmom: &mut [[f64; MONOMIALS]; 3]) {
    let [x, y, z, xx, xy, xz, yy, yz, zz] = &q.v;
    sums([x, y, z, xx], &mut mom[1..5]);
    sums([xy, xz, yy], &mut mom[5..8]);
    sums([yz, zz], &mut mom[8..10]);
    dots(x, [xx, yy, zz], &mut mom[10..13]);
    dots(y, [xx, yy, zz], &mut mom[13..16]);
    dots(z, [xx, xy, yy, zz], &mut mom[16..20]);
    dots(xx, [xx, xy, xz], &mut mom[20..23]);
    dots(xx, [yy, yz, zz], &mut mom[23..26]);
    dots(yy, [xy, yy, yz, zz], &mut mom[26..30]);
    dots(zz, [xy, xz, yz, zz], &mut mom[30..34]);
    dots(xy, [yz], &mut mom[34..35]);
    for (t, b) in q.b.iter().enumerate() {
        sums([b], &mut tmom[t][0..1]);
        dots(b, [x, y, z], &mut tmom[t][1..4]);
        dots(b, [xx, xy, xz], &mut tmom[t][4..7]);
        dots(b, [yy, yz, zz], &mut tmom[t][7..10]);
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
    #[inline]
    pub(super) fn load(&mut self, q: &Quadratic<'_>, start: usize, len: usize) {
        let pts = &q.points[start..start + len];
        let tgs = &q.targets[start..start + len];
        {
            let [x, y, z, ..] = &mut self.v;
            for (r, p) in pts.iter().enumerate() {
                x[r] = p.x;
                y[r] = p.y;
                z[r] = p.z;
            }
            x[len..].fill(0.0);
            y[len..].fill(0.0);
            z[len..].fill(0.0);
        }
        {
            let [b0, b1, b2] = &mut self.b;
            for (r, s) in tgs.iter().enumerate() {
                b0[r] = s[0];
                b1[r] = s[1];
                b2[r] = s[2];
            }
            b0[len..].fill(0.0);
            b1[len..].fill(0.0);
            b2[len..].fill(0.0);
        }
        let [x, y, z, xx, xy, xz, yy, yz, zz] = &mut self.v;
        let mut rm = [0.0f32; 4];
        for r in (0..BLOCK).step_by(4) {
            for l in 0..4 {
                let (a, b, c) = (x[r + l], y[r + l], z[r + l]);
                xx[r + l] = a * a;
                xy[r + l] = a * b;
                xz[r + l] = a * c;
                yy[r + l] = b * b;
                yz[r + l] = b * c;
                zz[r + l] = c * c;
                rm[l] = rm[l].max(a.abs()).max(b.abs()).max(c.abs());
            }
        }
        self.rmax = rm[0].max(rm[1]).max(rm[2].max(rm[3]));
        for t in 0..3 {
            let mut bm = [0.0f32; 4];
            for r in (0..BLOCK).step_by(4) {
                for l in 0..4 {
                    bm[l] = bm[l].max(self.b[t][r + l].abs());
                }
            }
            self.bmax[t] = bm[0].max(bm[1]).max(bm[2].max(bm[3]));
        }
    }

    /// A bound on `|v32 − v64|` for the block's rows: the `f32` residuals of
    /// [`residuals32_block`] against the `f64` ones of the design rows. The `f32` evaluation
    /// rounds the coefficients, the second-degree monomials, ten products and sums and the
    /// final difference: at most 16 roundings of `u = 2⁻²⁴` relative to
    /// `Σ_m |w_m|·|mono_m| + |b|`; the `f64` side adds ~1e-15 of the same. The bound is
    /// twice that, with `|mono_m| ≤ rmax^deg(m)`.
    pub(super) fn margin(&self, t: usize, w: &[f64; MONOMIALS]) -> f64 {
        let r = f64::from(self.rmax);
        let mut s = 0.0;
        for m in 0..MONOMIALS {
            let deg = MONO_EXP[m].iter().sum::<u8>();
            s += w[m].abs() * r.powi(i32::from(deg));
        }
        32.0 * f64::from(f32::EPSILON) * 0.5 * (s + f64::from(self.bmax[t]))
    }
}

/// `v[r] = b[r] − w · mono(p_r)` for the block's rows in `f32` (padding rows: 0).
#[inline]
pub(super) fn residuals32_block(q: &QBlock32, t: usize, w: &[f32; MONOMIALS], len: usize, v: &mut [f32; BLOCK]) {
    let [x, y, z, xx, xy, xz, yy, yz, zz] = &q.v;
    let b = &q.b[t];
    for r in 0..BLOCK {
        let d = w[0]
            + (w[1] * x[r] + w[2] * y[r] + w[3] * z[r])
            + (w[4] * xx[r] + w[5] * xy[r] + w[6] * xz[r])
            + (w[7] * yy[r] + w[8] * yz[r] + w[9] * zz[r]);
        v[r] = b[r] - d;
    }
    v[len..].fill(0.0);
}
