//! Exact convex quadratic programming: the Goldfarb–Idnani dual active-set method, and on
//! top of it the screened "upper envelope" least-squares fit that diffuse reconstruction
//! (thesis 5.1.1) needs.
//!
//! # Dense solver
//!
//! [`GoldfarbIdnani`] minimises `½ xᵀGx − aᵀx` subject to `C_i·x ≥ b_i` (inequalities only)
//! for a symmetric positive definite `G` of at most [`MAX_UNKNOWNS`] unknowns, following
//! Goldfarb & Idnani (1983), "A numerically stable dual method for solving strictly convex
//! quadratic programs", in its stable form: `G = LLᵀ` (Cholesky), `J = L⁻ᵀQ` and the
//! upper-triangular `R` of `L⁻¹N = Q[R; 0]` (N the active normals) are updated with Givens
//! rotations when a constraint enters or leaves the active set. It starts from the
//! unconstrained minimum and adds the most violated constraint (ties: lowest index) until
//! every constraint satisfies `C_i·x − b_i ≥ −tol` (`tol` absolute, in the units of `b`).
//! A new normal is taken as linearly dependent on the active ones when
//! `‖J₂ᵀn‖ ≤ DEPENDENCE_EPS·‖Jᵀn‖`. All arithmetic is `f64`.
//!
//! # Upper envelope fit
//!
//! [`fit_upper_envelope_rows`] solves, for each target `b` (≤ 3, one per colour channel)
//! sharing one design `A` (N×k), `min Σ_i (A_i c − b_i)² + Σ_j reg_j c_j²` subject to
//! `A_i c ≥ b_i` for *all* N rows (N in the millions), exactly, by constraint screening:
//!
//! 1. one parallel pass builds `AᵀA` and `Aᵀb` (the whole objective) and picks candidate
//!    rows: per 256 consecutive rows the largest target, then per *cell* (an optional
//!    per-row label given by the row source, e.g. a grid over the normals) the largest of
//!    those. Rows without cells start from an empty working set.
//! 2. the dense GI solve runs with the full objective and the working-set constraints only;
//! 3. a parallel scan of all N rows finds the rows with `b_i − A_i c > tol`; the worst
//!    `batch` of them (spread over cells: at most `⌈batch / cells hit⌉` per cell; ties by
//!    row index) join the working set, and 2–3 repeat until the scan finds none.
//!
//! The final scan proves feasibility for every row and the GI solve gives optimality (KKT)
//! for the working set; since the other constraints are satisfied and carry zero
//! multipliers, the result satisfies the KKT conditions of the full problem.
//!
//! **Tolerance**: [`EnvelopeOptions::tolerance`] is relative: target `t` uses
//! `tol_t = tolerance · max_i |b_ti|`; a row is violated when `b_i − A_i c > tol_t`. The GI
//! solves enforce the working set to `tol_t / 2`, so a row the solver accepted is never
//! re-flagged by a scan (both also evaluate `A_i c` with the same f64 operations), and the
//! final scan's `max_violation ≤ tol_t` holds for every row.
//!
//! **Determinism**: chunks of [`CHUNK_ROWS`] rows are fixed by the row count only; sums are
//! reduced in chunk order and selections use total orders, so results are bit-identical
//! whatever the number of threads.
//!
//! **Accumulation**: rows are handed over as `f64` copies of `f32` values, so every product
//! of two of them is exact in `f64`, and sums are `f64`. An `f32` accumulation (products
//! rounded to 24 bits) was tried first and rejected: its rounding, ~6e-8·|AᵀA| and partly
//! systematic (a constant column rounds the same way in every row), is as large as the
//! smoothness regulariser in the directions that only the regulariser determines (a fit
//! of one pixel moved by 1.5e-3 of its value). The k = 9 kernel keeps its accumulators in
//! registers (`gram_block_9`); the arithmetic, not memory, bounds the passes.

// Index loops over several arrays in lockstep read like the equations they implement.
#![allow(clippy::needless_range_loop)]

use super::error::{Error, Result};
use rayon::prelude::*;
use std::collections::{HashMap, HashSet};

/// Largest number of unknowns (order-4 SH: 25 coefficients).
pub const MAX_UNKNOWNS: usize = 25;
/// Largest number of targets sharing one design (RGB).
pub const MAX_TARGETS: usize = 3;
/// Rows per block: the unit of the streaming kernels (structure-of-arrays, SIMD friendly).
pub const BLOCK: usize = 64;
/// Rows per chunk: the fixed unit of parallel work and of deterministic reduction.
pub const CHUNK_ROWS: usize = BLOCK * 128;
/// Relative threshold for linear dependence of a constraint normal (see module docs).
pub const DEPENDENCE_EPS: f64 = 1e-12;
/// Blocks per candidate group: the Gram pass proposes, per target, the row with the largest
/// target of every `WINNER_BLOCKS · BLOCK` consecutive rows (then the best per cell).
const WINNER_BLOCKS: usize = 4;
/// Cell label meaning "no hint" for a row.
pub const NO_CELL: u32 = u32::MAX;

/// Result of a dense QP solve.
#[derive(Debug, Clone, PartialEq)]
pub struct QpSolution {
    /// Minimiser.
    pub x: Vec<f64>,
    /// Indices of the active constraints (into the rows of `C`), in activation order.
    pub active: Vec<usize>,
    /// Lagrange multipliers of `active` (≥ 0): `Gx − a = Σ λ_i C_iᵀ`.
    pub multipliers: Vec<f64>,
    /// GI iterations (steps) taken.
    pub iterations: usize,
}

/// A Cholesky-factored `G`, reusable for several right-hand sides and constraint sets.
#[derive(Debug, Clone)]
pub struct GoldfarbIdnani {
    n: usize,
    /// Lower Cholesky factor, row-major n×n.
    l: Vec<f64>,
    /// `L⁻ᵀ`, row-major n×n: the initial `J`.
    j0: Vec<f64>,
}

impl GoldfarbIdnani {
    /// Factors the symmetric `n×n` row-major `g`; fails with [`Error::Solver`] when `g` is not
    /// (numerically) positive definite: a pivot ≤ 64ε times its diagonal entry.
    pub fn new(g: &[f64], n: usize) -> Result<Self> {
        if n == 0 || n > MAX_UNKNOWNS {
            return Err(Error::invalid_parameter("n", format!("{n} unknowns; 1..={MAX_UNKNOWNS} supported")));
        }
        if g.len() != n * n {
            return Err(Error::invalid_parameter("g", format!("{} entries for a {n}x{n} matrix", g.len())));
        }
        if let Some(i) = g.iter().position(|v| !v.is_finite()) {
            return Err(Error::Solver(format!("G entry ({}, {}) is not finite", i / n, i % n)));
        }
        let mut l = vec![0.0; n * n];
        for j in 0..n {
            let mut dj = g[j * n + j];
            for k in 0..j {
                dj -= l[j * n + k] * l[j * n + k];
            }
            if dj.is_nan() || dj <= 64.0 * f64::EPSILON * g[j * n + j].abs() {
                return Err(Error::Solver(format!(
                    "G is not positive definite: Cholesky pivot {j} is {dj:e} for a diagonal of {:e} \
                     (the data does not determine every coefficient: add regularization)",
                    g[j * n + j]
                )));
            }
            let ljj = dj.sqrt();
            l[j * n + j] = ljj;
            for i in j + 1..n {
                let mut s = g[i * n + j];
                for k in 0..j {
                    s -= l[i * n + k] * l[j * n + k];
                }
                l[i * n + j] = s / ljj;
            }
        }
        // L⁻¹ by forward substitution, stored transposed as J0 = L⁻ᵀ.
        let mut j0 = vec![0.0; n * n];
        for col in 0..n {
            for i in col..n {
                let mut s = if i == col { 1.0 } else { 0.0 };
                for k in col..i {
                    s -= l[i * n + k] * j0[col * n + k];
                }
                j0[col * n + i] = s / l[i * n + i]; // (L⁻¹)[i][col] at J0[col][i]
            }
        }
        Ok(GoldfarbIdnani { n, l, j0 })
    }

    /// Number of unknowns.
    #[must_use]
    pub fn n(&self) -> usize {
        self.n
    }

    /// Unconstrained minimiser `G⁻¹a`.
    #[must_use]
    pub fn unconstrained(&self, a: &[f64]) -> Vec<f64> {
        let n = self.n;
        let mut y = vec![0.0; n];
        for i in 0..n {
            let mut s = a.get(i).copied().unwrap_or(0.0);
            for k in 0..i {
                s -= self.l[i * n + k] * y[k];
            }
            y[i] = s / self.l[i * n + i];
        }
        for i in (0..n).rev() {
            let mut s = y[i];
            for k in i + 1..n {
                s -= self.l[k * n + i] * y[k];
            }
            y[i] = s / self.l[i * n + i];
        }
        y
    }

    /// Solves `min ½xᵀGx − aᵀx` s.t. `C_i·x ≥ b_i − tol` for the `m = b.len()` rows of the
    /// row-major `m×n` matrix `c`. Errors: bad sizes, non-finite data, an infeasible set of
    /// constraints, or an iteration limit of `50(n+m)+100` steps.
    pub fn solve(&self, a: &[f64], c: &[f64], b: &[f64], tol: f64) -> Result<QpSolution> {
        let n = self.n;
        let m = b.len();
        if a.len() != n || c.len() != m * n {
            return Err(Error::invalid_parameter(
                "qp",
                format!("a has {} entries and C {} for n = {n}, m = {m}", a.len(), c.len()),
            ));
        }
        if !(tol >= 0.0 && tol.is_finite()) {
            return Err(Error::invalid_parameter("tolerance", format!("{tol} is not a finite value ≥ 0")));
        }
        if let Some(i) = a.iter().chain(b).chain(c).position(|v| !v.is_finite()) {
            return Err(Error::Solver(format!("QP data entry {i} is not finite")));
        }
        let mut st = GiState {
            n,
            x: self.unconstrained(a),
            j: self.j0.clone(),
            r: vec![0.0; n * n],
            active: Vec::with_capacity(n),
            u: Vec::with_capacity(n),
            d: vec![0.0; n],
        };
        let mut is_active = vec![false; m];
        let (mut z, mut rv) = (vec![0.0; n], vec![0.0; n]);
        let max_iter = 50 * (n + m) + 100;
        let mut iterations = 0;
        loop {
            // Step 1: the most violated inactive constraint.
            let mut p = None;
            let mut worst = -tol;
            for i in 0..m {
                if !is_active[i] {
                    let s = dot(&c[i * n..(i + 1) * n], &st.x) - b[i];
                    if s < worst {
                        worst = s;
                        p = Some(i);
                    }
                }
            }
            let Some(p) = p else { break };
            let np = &c[p * n..(p + 1) * n];
            let mut up = 0.0;
            loop {
                iterations += 1;
                if iterations > max_iter {
                    return Err(Error::Solver(format!("Goldfarb–Idnani did not converge in {max_iter} steps")));
                }
                let q = st.active.len();
                // Step 2a: d = Jᵀn, primal direction z = J₂d₂, dual direction r = R⁻¹d₁.
                for jj in 0..n {
                    st.d[jj] = (0..n).map(|k| st.j[k * n + jj] * np[k]).sum();
                }
                for (k, zk) in z.iter_mut().enumerate() {
                    *zk = (q..n).map(|jj| st.j[k * n + jj] * st.d[jj]).sum();
                }
                for i in (0..q).rev() {
                    let mut s = st.d[i];
                    for l in i + 1..q {
                        s -= st.r[i * n + l] * rv[l];
                    }
                    rv[i] = s / st.r[i * n + i];
                }
                // Step 2b: partial step t1 (dual feasibility), full step t2 (primal).
                let mut t1 = f64::INFINITY;
                let mut leave = None;
                for i in 0..q {
                    if rv[i] > 0.0 {
                        let t = st.u[i] / rv[i];
                        if t < t1 {
                            t1 = t;
                            leave = Some(i);
                        }
                    }
                }
                let dn = norm(&st.d);
                let d2n = norm(&st.d[q..]);
                let sp = dot(np, &st.x) - b[p];
                let t2 = if d2n <= DEPENDENCE_EPS * dn { f64::INFINITY } else { (-sp / (d2n * d2n)).max(0.0) };
                let t = t1.min(t2);
                if !t.is_finite() {
                    return Err(Error::Solver(format!(
                        "the constraints are infeasible (constraint {p} cannot be satisfied)"
                    )));
                }
                for i in 0..q {
                    st.u[i] -= t * rv[i];
                }
                up += t;
                if t2.is_finite() {
                    for (xk, zk) in st.x.iter_mut().zip(&z) {
                        *xk += t * zk;
                    }
                }
                if t2 <= t1 {
                    st.add(p, up);
                    is_active[p] = true;
                    break;
                }
                // Partial or dual-only step: the blocking constraint leaves.
                let Some(l) = leave else {
                    return Err(Error::Solver("internal: no constraint to drop".into()));
                };
                is_active[st.active[l]] = false;
                st.drop(l);
            }
        }
        Ok(QpSolution { x: st.x, active: st.active, multipliers: st.u, iterations })
    }
}

/// Convenience: factor `g` (n = `a.len()`) and solve once.
pub fn solve_qp(g: &[f64], a: &[f64], c: &[f64], b: &[f64], tol: f64) -> Result<QpSolution> {
    GoldfarbIdnani::new(g, a.len())?.solve(a, c, b, tol)
}

struct GiState {
    n: usize,
    x: Vec<f64>,
    j: Vec<f64>,
    r: Vec<f64>,
    active: Vec<usize>,
    u: Vec<f64>,
    /// `Jᵀn` of the constraint being added (valid for the current `J`).
    d: Vec<f64>,
}

impl GiState {
    /// Rotates columns `c0, c0+1` of `J` by the Givens pair (c, s).
    fn rotate_j(&mut self, c0: usize, c: f64, s: f64) {
        let n = self.n;
        for k in 0..n {
            let (t1, t2) = (self.j[k * n + c0], self.j[k * n + c0 + 1]);
            self.j[k * n + c0] = c * t1 + s * t2;
            self.j[k * n + c0 + 1] = -s * t1 + c * t2;
        }
    }

    /// Adds constraint `p` (with `d = Jᵀn_p`): zero `d[q+1..]` by rotations, new R column.
    fn add(&mut self, p: usize, up: f64) {
        let (n, q) = (self.n, self.active.len());
        for jj in (q + 1..n).rev() {
            let (a, b) = (self.d[jj - 1], self.d[jj]);
            let h = a.hypot(b);
            if h == 0.0 {
                continue;
            }
            self.d[jj - 1] = h;
            self.d[jj] = 0.0;
            self.rotate_j(jj - 1, a / h, b / h);
        }
        for i in 0..=q {
            self.r[i * n + q] = self.d[i];
        }
        self.active.push(p);
        self.u.push(up);
    }

    /// Removes active constraint at position `l`; restores R to triangular form.
    fn drop(&mut self, l: usize) {
        let (n, q) = (self.n, self.active.len());
        self.active.remove(l);
        self.u.remove(l);
        for col in l..q - 1 {
            for row in 0..=col + 1 {
                self.r[row * n + col] = self.r[row * n + col + 1];
            }
        }
        for row in 0..q {
            self.r[row * n + q - 1] = 0.0;
        }
        for col in l..q - 1 {
            let (a, b) = (self.r[col * n + col], self.r[(col + 1) * n + col]);
            let h = a.hypot(b);
            if h == 0.0 {
                continue;
            }
            let (c, s) = (a / h, b / h);
            for cc in col..q - 1 {
                let (t1, t2) = (self.r[col * n + cc], self.r[(col + 1) * n + cc]);
                self.r[col * n + cc] = c * t1 + s * t2;
                self.r[(col + 1) * n + cc] = -s * t1 + c * t2;
            }
            self.r[(col + 1) * n + col] = 0.0;
            self.rotate_j(col, c, s);
        }
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        s += x * y;
    }
    s
}

fn norm(a: &[f64]) -> f64 {
    a.iter().map(|v| v * v).sum::<f64>().sqrt()
}

// ----------------------------------------------------------------------------------------
// Upper envelope fit with constraint screening
// ----------------------------------------------------------------------------------------

/// One block of rows in structure-of-arrays form, filled by an [`EnvelopeRows`] source.
/// Only entries `[..len]` of each array are meaningful; the driver zeroes the rest.
///
/// Values are `f64` holding `f32` data (design rows and targets are `f32` quantities):
/// products of two of them are exact in `f64`, and converting once at fill time saves the
/// kernels a conversion per product (a third of the Gram kernel's instructions).
pub struct Block {
    /// `basis[j][r]`: design value of column `j` for row `start + r`.
    pub basis: [[f64; BLOCK]; MAX_UNKNOWNS],
    /// `targets[t][r]`: target `t` of row `start + r`.
    pub targets: [[f64; BLOCK]; MAX_TARGETS],
}

impl Block {
    fn boxed() -> Box<Self> {
        Box::new(Block { basis: [[0.0; BLOCK]; MAX_UNKNOWNS], targets: [[0.0; BLOCK]; MAX_TARGETS] })
    }
}

/// A source of design rows and targets, read block by block (so a design can be
/// generated on the fly, e.g. SH basis rows from a normal buffer, instead of stored).
pub trait EnvelopeRows: Sync {
    /// Number of rows N.
    fn rows(&self) -> usize;
    /// Number of unknowns k (≤ [`MAX_UNKNOWNS`]).
    fn cols(&self) -> usize;
    /// Number of targets (1..=[`MAX_TARGETS`]).
    fn targets(&self) -> usize;
    /// Fills rows `start..start + len` (`len ≤ BLOCK`) into `block[..len]`.
    fn fill_block(&self, start: usize, len: usize, block: &mut Block);
    /// Candidate-cell label of a row ([`NO_CELL`]: no hint). Asked only for a few rows
    /// (block winners and violators), so it may cost more than a row fill.
    fn cell(&self, _row: usize) -> u32 {
        NO_CELL
    }
    /// Name of the input for error messages.
    fn label(&self) -> &str {
        "rows"
    }
}

/// Options of the screened envelope fit.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvelopeOptions {
    /// Feasibility tolerance relative to each target's largest magnitude (see module docs).
    pub tolerance: f64,
    /// Rows added to a working set per outer iteration.
    pub batch: usize,
    /// Limit on full scans before giving up with [`Error::Solver`].
    pub max_outer_iterations: usize,
}

impl Default for EnvelopeOptions {
    fn default() -> Self {
        EnvelopeOptions { tolerance: 1e-6, batch: 256, max_outer_iterations: 100 }
    }
}

/// The fit of one target.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvelopeFit {
    /// Coefficients `c` (k values).
    pub coeffs: Vec<f64>,
    /// Constraints active at the solution (with a multiplier).
    pub active_constraints: usize,
    /// Full scans run (the last one found no violation).
    pub outer_iterations: usize,
    /// `max_i (b_i − A_i c)` over all rows in the final scan (≤ `tolerance_abs` for the
    /// constrained fit; for least squares, the largest positive residual).
    pub max_violation: f64,
    /// Absolute tolerance used, `tolerance · max_i |b_i|`.
    pub tolerance_abs: f64,
    /// Rows in the final working set.
    pub working_set: usize,
    /// `sqrt(mean_i (b_i − A_i c)²)`.
    pub rms_residual: f64,
}

/// Row-major design matrix and target slices as an [`EnvelopeRows`] source.
pub struct DesignRows<'a> {
    design: &'a [f32],
    k: usize,
    targets: Vec<&'a [f32]>,
    cells: Option<&'a [u32]>,
}

impl<'a> DesignRows<'a> {
    /// Validates sizes (not values; the Gram pass checks finiteness and names the row).
    pub fn new(design: &'a [f32], k: usize, targets: &[&'a [f32]], cells: Option<&'a [u32]>) -> Result<Self> {
        if k == 0 || k > MAX_UNKNOWNS {
            return Err(Error::invalid_parameter("k", format!("{k} unknowns; 1..={MAX_UNKNOWNS} supported")));
        }
        if targets.is_empty() || targets.len() > MAX_TARGETS {
            return Err(Error::invalid_parameter("targets", format!("{} targets; 1..={MAX_TARGETS}", targets.len())));
        }
        let n = targets[0].len();
        if n == 0 {
            return Err(Error::invalid_parameter("targets", "no rows"));
        }
        if let Some(t) = targets.iter().position(|t| t.len() != n) {
            return Err(Error::invalid_parameter(
                "targets",
                format!("target {t} has {} rows, target 0 has {n}", targets[t].len()),
            ));
        }
        if design.len() != n.saturating_mul(k) {
            return Err(Error::invalid_parameter(
                "design",
                format!("{} values for {n} rows x {k} columns", design.len()),
            ));
        }
        if let Some(c) = cells {
            if c.len() != n {
                return Err(Error::invalid_parameter("cells", format!("{} labels for {n} rows", c.len())));
            }
        }
        Ok(DesignRows { design, k, targets: targets.to_vec(), cells })
    }
}

impl EnvelopeRows for DesignRows<'_> {
    fn rows(&self) -> usize {
        self.targets[0].len()
    }
    fn cols(&self) -> usize {
        self.k
    }
    fn targets(&self) -> usize {
        self.targets.len()
    }
    fn label(&self) -> &str {
        "design"
    }
    fn fill_block(&self, start: usize, len: usize, block: &mut Block) {
        let k = self.k;
        for (r, row) in self.design[start * k..(start + len) * k].chunks_exact(k).enumerate() {
            for (j, v) in row.iter().enumerate() {
                block.basis[j][r] = f64::from(*v);
            }
        }
        for (t, tg) in self.targets.iter().enumerate() {
            for (d, v) in block.targets[t][..len].iter_mut().zip(&tg[start..start + len]) {
                *d = f64::from(*v);
            }
        }
    }
    fn cell(&self, row: usize) -> u32 {
        self.cells.and_then(|c| c.get(row).copied()).unwrap_or(NO_CELL)
    }
}

/// Screened exact fit for a stored design: `design` is N×k row-major, `targets` 1..=3
/// slices of N values. No candidate cells: the first working set is empty.
pub fn fit_upper_envelope(
    design: &[f32],
    k: usize,
    targets: &[&[f32]],
    reg_diag: &[f64],
    opts: &EnvelopeOptions,
) -> Result<Vec<EnvelopeFit>> {
    fit_upper_envelope_rows(&DesignRows::new(design, k, targets, None)?, reg_diag, opts)
}

/// As [`fit_upper_envelope`] with a candidate-cell label per row (any `u32` but [`NO_CELL`]).
pub fn fit_upper_envelope_with_cells(
    design: &[f32],
    k: usize,
    targets: &[&[f32]],
    cells: &[u32],
    reg_diag: &[f64],
    opts: &EnvelopeOptions,
) -> Result<Vec<EnvelopeFit>> {
    fit_upper_envelope_rows(&DesignRows::new(design, k, targets, Some(cells))?, reg_diag, opts)
}

/// Normal equations of a row source: `AᵀA` (k×k, full), `Aᵀb_t`, and candidate rows.
struct Normal {
    gram: Vec<f64>,
    atb: Vec<Vec<f64>>,
    bmax: Vec<f64>,
    /// Per target: candidate rows, ascending.
    candidates: Vec<Vec<u32>>,
}

#[derive(Clone)]
struct ChunkSums {
    gram: [f64; MAX_UNKNOWNS * (MAX_UNKNOWNS + 1) / 2],
    atb: [[f64; MAX_UNKNOWNS]; MAX_TARGETS],
    bsum: [f64; MAX_TARGETS],
    bmax: [f64; MAX_TARGETS],
    /// (cell, target, value, row) of each block's largest target.
    winners: Vec<(u32, u8, f64, u32)>,
}

/// Dot product of two block columns (f64 products of the f32 values are exact).
#[inline(always)]
fn dot_block(a: &[f64; BLOCK], b: &[f64; BLOCK]) -> f64 {
    let mut acc = [0.0f64; 4];
    for r in (0..BLOCK).step_by(4) {
        for l in 0..4 {
            acc[l] += a[r + l] * b[r + l];
        }
    }
    (acc[0] + acc[2]) + (acc[1] + acc[3])
}

/// Any k: one dot product per needed entry (upper triangle of AᵀA, then Aᵀb).
fn gram_block_generic(b: &Block, k: usize, nt: usize, gram: &mut [f64], atb: &mut [[f64; MAX_UNKNOWNS]; MAX_TARGETS]) {
    let mut idx = 0;
    for i in 0..k {
        for j in i..k {
            gram[idx] += dot_block(&b.basis[i], &b.basis[j]);
            idx += 1;
        }
    }
    for t in 0..nt {
        for j in 0..k {
            atb[t][j] += dot_block(&b.targets[t], &b.basis[j]);
        }
    }
}

/// Dot products of `a` with columns `LO..K` in one sweep over the block: the `K − LO`
/// two-lane accumulators stay in registers and each loaded value of `a` serves every
/// column (compile-time trip counts).
#[inline(always)]
fn dots_from<const LO: usize, const K: usize>(a: &[f64; BLOCK], cols: &[[f64; BLOCK]], out: &mut [f64]) {
    let mut acc = [[0.0f64; 2]; K];
    let cols = &cols[..K];
    for r in (0..BLOCK).step_by(2) {
        let av = [a[r], a[r + 1]];
        for j in LO..K {
            for l in 0..2 {
                acc[j][l] += av[l] * cols[j][r + l];
            }
        }
    }
    for j in LO..K {
        out[j - LO] += acc[j][0] + acc[j][1];
    }
}

/// k = 9 (order-2 SH, the product case) with compile-time trip counts.
fn gram_block_9(b: &Block, nt: usize, gram: &mut [f64], atb: &mut [[f64; MAX_UNKNOWNS]; MAX_TARGETS]) {
    let c = &b.basis[..9];
    // Upper-triangle row i starts at i·9 − i(i−1)/2.
    dots_from::<0, 9>(&c[0], c, &mut gram[0..9]);
    dots_from::<1, 9>(&c[1], c, &mut gram[9..17]);
    dots_from::<2, 9>(&c[2], c, &mut gram[17..24]);
    dots_from::<3, 9>(&c[3], c, &mut gram[24..30]);
    dots_from::<4, 9>(&c[4], c, &mut gram[30..35]);
    dots_from::<5, 9>(&c[5], c, &mut gram[35..39]);
    dots_from::<6, 9>(&c[6], c, &mut gram[39..42]);
    dots_from::<7, 9>(&c[7], c, &mut gram[42..44]);
    dots_from::<8, 9>(&c[8], c, &mut gram[44..45]);
    for t in 0..nt {
        dots_from::<0, 9>(&b.targets[t], c, &mut atb[t][..9]);
    }
}

fn chunk_count(n: usize) -> usize {
    n.div_ceil(CHUNK_ROWS)
}

/// Calls `f(start, len, block)` for each block of one chunk, zeroing the tail of a short block.
fn for_blocks<R: EnvelopeRows>(rows: &R, chunk: usize, block: &mut Block, mut f: impl FnMut(usize, usize, &Block)) {
    let n = rows.rows();
    let end = ((chunk + 1) * CHUNK_ROWS).min(n);
    let mut start = chunk * CHUNK_ROWS;
    while start < end {
        let len = BLOCK.min(end - start);
        rows.fill_block(start, len, block);
        if len < BLOCK {
            for col in block.basis.iter_mut().chain(block.targets.iter_mut()) {
                col[len..].fill(0.0);
            }
        }
        f(start, len, block);
        start += len;
    }
}

fn normal_equations<R: EnvelopeRows>(rows: &R) -> Result<Normal> {
    let (k, nt, n) = (rows.cols(), rows.targets(), rows.rows());
    let sums: Vec<ChunkSums> = (0..chunk_count(n))
        .into_par_iter()
        .map_init(Block::boxed, |block, chunk| {
            let mut s = ChunkSums {
                gram: [0.0; MAX_UNKNOWNS * (MAX_UNKNOWNS + 1) / 2],
                atb: [[0.0; MAX_UNKNOWNS]; MAX_TARGETS],
                bsum: [0.0; MAX_TARGETS],
                bmax: [0.0; MAX_TARGETS],
                winners: Vec::new(),
            };
            // Candidate per target: the largest target of each group of WINNER_BLOCKS blocks.
            let mut group = [(f64::NEG_INFINITY, 0usize); MAX_TARGETS];
            let flush = |group: &mut [(f64, usize); MAX_TARGETS], out: &mut Vec<(u32, u8, f64, u32)>| {
                for (t, g) in group.iter_mut().enumerate().take(nt) {
                    if g.0 > f64::NEG_INFINITY {
                        let cell = rows.cell(g.1);
                        if cell != NO_CELL {
                            out.push((cell, t as u8, g.0, g.1 as u32));
                        }
                    }
                    *g = (f64::NEG_INFINITY, 0);
                }
            };
            for_blocks(rows, chunk, block, |start, len, b| {
                if k == 9 {
                    gram_block_9(b, nt, &mut s.gram, &mut s.atb);
                } else {
                    gram_block_generic(b, k, nt, &mut s.gram, &mut s.atb);
                }
                for t in 0..nt {
                    let tg = &b.targets[t];
                    // Σb (a NaN/inf probe) and max|b|, in independent lanes.
                    let mut sum = [0.0f64; 4];
                    let mut mx = [0.0f64; 4];
                    for c in tg.chunks_exact(4) {
                        for l in 0..4 {
                            sum[l] += c[l];
                            mx[l] = mx[l].max(c[l].abs());
                        }
                    }
                    s.bsum[t] += (sum[0] + sum[2]) + (sum[1] + sum[3]);
                    s.bmax[t] = mx.iter().fold(s.bmax[t], |m, v| m.max(*v));
                    let mut best = 0;
                    for r in 1..len {
                        if tg[r] > tg[best] {
                            best = r;
                        }
                    }
                    // Strictly greater: on ties the earlier row stays.
                    if tg[best] > group[t].0 {
                        group[t] = (tg[best], start + best);
                    }
                }
                if (start / BLOCK) % WINNER_BLOCKS == WINNER_BLOCKS - 1 {
                    flush(&mut group, &mut s.winners);
                }
            });
            flush(&mut group, &mut s.winners);
            dedup_winners(&mut s.winners);
            s
        })
        .collect();
    // Fixed-order reduction.
    let mut gram_ut = vec![0.0; k * (k + 1) / 2];
    let mut atb = vec![vec![0.0; k]; nt];
    let mut bmax = vec![0.0f64; nt];
    let mut winners = Vec::new();
    for (chunk, s) in sums.iter().enumerate() {
        let finite = s.gram[..gram_ut.len()].iter().all(|v| v.is_finite())
            && (0..nt).all(|t| s.bsum[t].is_finite() && s.atb[t][..k].iter().all(|v| v.is_finite()));
        if !finite {
            return Err(locate_non_finite(rows, chunk));
        }
        for (g, v) in gram_ut.iter_mut().zip(&s.gram) {
            *g += v;
        }
        for t in 0..nt {
            for j in 0..k {
                atb[t][j] += s.atb[t][j];
            }
            bmax[t] = bmax[t].max(s.bmax[t]);
        }
        winners.extend_from_slice(&s.winners);
    }
    let mut gram = vec![0.0; k * k];
    let mut idx = 0;
    for i in 0..k {
        for j in i..k {
            gram[i * k + j] = gram_ut[idx];
            gram[j * k + i] = gram_ut[idx];
            idx += 1;
        }
    }
    // Per (target, cell): the largest winner (ties: lowest row).
    dedup_winners(&mut winners);
    let mut candidates = vec![Vec::new(); nt];
    for w in winners {
        candidates[usize::from(w.1)].push(w.3);
    }
    for c in &mut candidates {
        c.sort_unstable();
    }
    Ok(Normal { gram, atb, bmax, candidates })
}

/// Keeps, per (target, cell), the largest value (ties: lowest row) — a total order, so the
/// result does not depend on how the rows were split.
fn dedup_winners(w: &mut Vec<(u32, u8, f64, u32)>) {
    w.sort_unstable_by(|a, b| (a.1, a.0).cmp(&(b.1, b.0)).then(b.2.total_cmp(&a.2)).then(a.3.cmp(&b.3)));
    w.dedup_by(|a, b| a.0 == b.0 && a.1 == b.1);
}

fn locate_non_finite<R: EnvelopeRows>(rows: &R, chunk: usize) -> Error {
    let (k, nt) = (rows.cols(), rows.targets());
    let mut block = Block::boxed();
    let mut found = None;
    for_blocks(rows, chunk, &mut block, |start, len, b| {
        for r in 0..len {
            if found.is_some() {
                return;
            }
            if let Some(j) = (0..k).find(|&j| !b.basis[j][r].is_finite()) {
                found = Some(format!("row {}: design column {j} is not finite", start + r));
            } else if let Some(t) = (0..nt).find(|&t| !b.targets[t][r].is_finite()) {
                found = Some(format!("row {}: target {t} is not finite", start + r));
            }
        }
    });
    Error::invalid_parameter(
        rows.label(),
        found.unwrap_or_else(|| format!("rows {}.. overflow the f32 sums (values too large)", chunk * CHUNK_ROWS)),
    )
}

#[derive(Clone)]
struct ScanOut {
    maxv: f64,
    ss: f64,
    /// (violation, row, cell), best first, at most `keep`.
    worst: Vec<(f64, u32, u32)>,
}

fn by_violation(a: &(f64, u32, u32), b: &(f64, u32, u32)) -> std::cmp::Ordering {
    b.0.total_cmp(&a.0).then(a.1.cmp(&b.1))
}

/// Scans every row for targets `todo` with coefficients `coef[t]`, tolerance `tol[t]`.
fn scan<R: EnvelopeRows>(rows: &R, todo: &[usize], coef: &[Vec<f64>], tol: &[f64], keep: usize) -> Vec<ScanOut> {
    let k = rows.cols();
    let per_chunk: Vec<Vec<ScanOut>> = (0..chunk_count(rows.rows()))
        .into_par_iter()
        .map_init(Block::boxed, |block, chunk| {
            let mut out: Vec<ScanOut> =
                todo.iter().map(|_| ScanOut { maxv: f64::NEG_INFINITY, ss: 0.0, worst: Vec::new() }).collect();
            for_blocks(rows, chunk, block, |start, len, b| {
                for (o, &t) in out.iter_mut().zip(todo) {
                    // acc = A c over the block, then v = b − acc. Padding rows (≥ len) hold
                    // zeros, so v = 0 there: harmless for the sum of squares, excluded from
                    // the maximum below.
                    let mut acc = [0.0f64; BLOCK];
                    for j in 0..k {
                        let cj = coef[t][j];
                        for (a, y) in acc.iter_mut().zip(&b.basis[j]) {
                            *a += cj * y;
                        }
                    }
                    let mut v = [0.0f64; BLOCK];
                    let (mut ss, mut mx) = ([0.0f64; 2], [f64::NEG_INFINITY; 2]);
                    for r in (0..BLOCK).step_by(2) {
                        for l in 0..2 {
                            let vi = b.targets[t][r + l] - acc[r + l];
                            v[r + l] = vi;
                            ss[l] += vi * vi;
                            mx[l] = if vi > mx[l] && r + l < len { vi } else { mx[l] };
                        }
                    }
                    o.ss += ss[0] + ss[1];
                    let m = mx[0].max(mx[1]);
                    o.maxv = o.maxv.max(m);
                    if m > tol[t] {
                        for (r, &vi) in v[..len].iter().enumerate() {
                            if vi > tol[t] {
                                o.worst.push((vi, (start + r) as u32, rows.cell(start + r)));
                            }
                        }
                    }
                }
            });
            for o in &mut out {
                if o.worst.len() > keep {
                    o.worst.select_nth_unstable_by(keep, by_violation);
                    o.worst.truncate(keep);
                }
            }
            out
        })
        .collect();
    let mut total: Vec<ScanOut> =
        todo.iter().map(|_| ScanOut { maxv: f64::NEG_INFINITY, ss: 0.0, worst: Vec::new() }).collect();
    for chunk in per_chunk {
        for (tot, o) in total.iter_mut().zip(chunk) {
            tot.maxv = tot.maxv.max(o.maxv);
            tot.ss += o.ss;
            tot.worst.extend(o.worst);
        }
    }
    for tot in &mut total {
        tot.worst.sort_unstable_by(by_violation);
    }
    total
}

/// Picks up to `batch` new rows from sorted violators, at most ⌈batch / cells hit⌉ per cell.
fn pick_batch(worst: &[(f64, u32, u32)], in_set: &HashSet<u32>, batch: usize) -> Vec<u32> {
    let fresh: Vec<&(f64, u32, u32)> = worst.iter().filter(|w| !in_set.contains(&w.1)).collect();
    let cells: HashSet<u32> = fresh.iter().map(|w| w.2).collect();
    let cap = batch.div_ceil(cells.len().max(1));
    let mut taken: HashMap<u32, usize> = HashMap::new();
    let mut out = Vec::with_capacity(batch);
    for w in fresh {
        if out.len() == batch {
            break;
        }
        let t = taken.entry(w.2).or_insert(0);
        if *t < cap {
            *t += 1;
            out.push(w.1);
        }
    }
    out
}

struct WorkingSet {
    rows: Vec<u32>,
    member: HashSet<u32>,
    c: Vec<f64>,
    b: Vec<f64>,
}

impl WorkingSet {
    fn add<R: EnvelopeRows>(&mut self, src: &R, t: usize, new_rows: &[u32], block: &mut Block) {
        let k = src.cols();
        for &row in new_rows {
            if self.member.insert(row) {
                src.fill_block(row as usize, 1, block);
                self.rows.push(row);
                self.c.extend((0..k).map(|j| block.basis[j][0]));
                self.b.push(block.targets[t][0]);
            }
        }
    }
}

fn check_reg(reg_diag: &[f64], k: usize) -> Result<()> {
    if reg_diag.len() != k {
        return Err(Error::invalid_parameter("reg_diag", format!("{} values for {k} unknowns", reg_diag.len())));
    }
    if let Some(j) = reg_diag.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
        return Err(Error::invalid_parameter(
            "reg_diag",
            format!("entry {j} is {} (must be finite, ≥ 0)", reg_diag[j]),
        ));
    }
    Ok(())
}

fn regularized_gram(ne: &Normal, reg_diag: &[f64], k: usize) -> Result<GoldfarbIdnani> {
    let mut g = ne.gram.clone();
    for j in 0..k {
        g[j * k + j] += reg_diag[j];
    }
    GoldfarbIdnani::new(&g, k)
}

/// Screened exact upper-envelope fit of a row source (see module docs).
pub fn fit_upper_envelope_rows<R: EnvelopeRows>(
    rows: &R,
    reg_diag: &[f64],
    opts: &EnvelopeOptions,
) -> Result<Vec<EnvelopeFit>> {
    let (k, nt, n) = (rows.cols(), rows.targets(), rows.rows());
    if k == 0 || k > MAX_UNKNOWNS || nt == 0 || nt > MAX_TARGETS || n == 0 || n > u32::MAX as usize {
        return Err(Error::invalid_parameter(rows.label(), format!("{n} rows x {k} columns, {nt} targets")));
    }
    check_reg(reg_diag, k)?;
    if !(opts.tolerance.is_finite() && opts.tolerance >= 0.0) || opts.batch == 0 {
        return Err(Error::invalid_parameter("tolerance", "tolerance must be finite and ≥ 0, batch ≥ 1"));
    }
    let ne = normal_equations(rows)?;
    let gi = regularized_gram(&ne, reg_diag, k)?;
    let tol: Vec<f64> = ne.bmax.iter().map(|m| opts.tolerance * m).collect();
    let mut block = Block::boxed();
    let mut sets: Vec<WorkingSet> = (0..nt)
        .map(|t| {
            let mut ws = WorkingSet { rows: Vec::new(), member: HashSet::new(), c: Vec::new(), b: Vec::new() };
            ws.add(rows, t, &ne.candidates[t], &mut block);
            ws
        })
        .collect();
    let mut fits: Vec<Option<EnvelopeFit>> = vec![None; nt];
    let mut coef: Vec<Vec<f64>> = vec![Vec::new(); nt];
    let mut active = vec![0usize; nt];
    let mut todo: Vec<usize> = (0..nt).collect();
    for outer in 1..=opts.max_outer_iterations {
        let solved: Vec<Result<QpSolution>> =
            todo.par_iter().map(|&t| gi.solve(&ne.atb[t], &sets[t].c, &sets[t].b, 0.5 * tol[t])).collect();
        for (&t, sol) in todo.iter().zip(solved) {
            let sol = sol?;
            coef[t] = sol.x;
            active[t] = sol.active.len();
        }
        let scans = scan(rows, &todo, &coef, &tol, 4 * opts.batch);
        let mut next = Vec::new();
        for (&t, s) in todo.iter().zip(scans) {
            let new_rows = pick_batch(&s.worst, &sets[t].member, opts.batch);
            if new_rows.is_empty() {
                fits[t] = Some(EnvelopeFit {
                    coeffs: coef[t].clone(),
                    active_constraints: active[t],
                    outer_iterations: outer,
                    max_violation: s.maxv,
                    tolerance_abs: tol[t],
                    working_set: sets[t].rows.len(),
                    rms_residual: (s.ss / n as f64).sqrt(),
                });
            } else {
                sets[t].add(rows, t, &new_rows, &mut block);
                next.push(t);
            }
        }
        todo = next;
        if todo.is_empty() {
            return Ok(fits.into_iter().flatten().collect());
        }
    }
    Err(Error::Solver(format!(
        "envelope fit still violates constraints after {} scans (working sets {:?})",
        opts.max_outer_iterations,
        sets.iter().map(|s| s.rows.len()).collect::<Vec<_>>()
    )))
}

/// Unconstrained regularised least squares of a row source (the baseline): one Gram pass,
/// one Cholesky solve, one scan for the residual statistics.
pub fn fit_least_squares_rows<R: EnvelopeRows>(rows: &R, reg_diag: &[f64]) -> Result<Vec<EnvelopeFit>> {
    let (k, nt, n) = (rows.cols(), rows.targets(), rows.rows());
    if k == 0 || k > MAX_UNKNOWNS || nt == 0 || nt > MAX_TARGETS || n == 0 || n > u32::MAX as usize {
        return Err(Error::invalid_parameter(rows.label(), format!("{n} rows x {k} columns, {nt} targets")));
    }
    check_reg(reg_diag, k)?;
    let ne = normal_equations(rows)?;
    let gi = regularized_gram(&ne, reg_diag, k)?;
    let coef: Vec<Vec<f64>> = ne.atb.iter().map(|a| gi.unconstrained(a)).collect();
    let todo: Vec<usize> = (0..nt).collect();
    let inf = vec![f64::INFINITY; nt];
    let scans = scan(rows, &todo, &coef, &inf, 0);
    Ok(scans
        .into_iter()
        .enumerate()
        .map(|(t, s)| EnvelopeFit {
            coeffs: coef[t].clone(),
            active_constraints: 0,
            outer_iterations: 1,
            max_violation: s.maxv,
            tolerance_abs: 0.0,
            working_set: 0,
            rms_residual: (s.ss / n as f64).sqrt(),
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SplitMix64: a tiny deterministic generator for test data.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        }
    }

    struct Problem {
        n: usize,
        g: Vec<f64>,
        a: Vec<f64>,
        c: Vec<f64>,
        b: Vec<f64>,
    }

    /// Random strictly convex problem with a strictly feasible point and a far-away
    /// unconstrained minimum (so that several constraints are active).
    fn random_problem(n: usize, m: usize, seed: u64) -> Problem {
        let mut rng = Rng(seed);
        let mm: Vec<f64> = (0..n * n).map(|_| rng.next()).collect();
        let mut g = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                g[i * n + j] =
                    (0..n).map(|k| mm[k * n + i] * mm[k * n + j]).sum::<f64>() + if i == j { 0.1 } else { 0.0 };
            }
        }
        let a: Vec<f64> = (0..n).map(|_| 10.0 * rng.next()).collect();
        let c: Vec<f64> = (0..m * n).map(|_| rng.next()).collect();
        let xf: Vec<f64> = (0..n).map(|_| rng.next()).collect();
        let b = (0..m).map(|i| dot(&c[i * n..(i + 1) * n], &xf) - 0.5 * rng.next().abs()).collect();
        Problem { n, g, a, c, b }
    }

    /// KKT check, independent of the solver's internals except for the multipliers it reports.
    fn assert_kkt(p: &Problem, s: &QpSolution) {
        let n = p.n;
        let m = p.b.len();
        let scale = 1.0 + norm(&p.a) + p.g.iter().fold(0.0f64, |m, v| m.max(v.abs())) * norm(&s.x);
        let mut lambda = vec![0.0; m];
        for (&i, &u) in s.active.iter().zip(&s.multipliers) {
            assert!(u >= -1e-12 * scale, "negative multiplier {u}");
            lambda[i] = u;
        }
        for j in 0..n {
            let gx: f64 = (0..n).map(|k| p.g[j * n + k] * s.x[k]).sum();
            let ctl: f64 = (0..m).map(|i| p.c[i * n + j] * lambda[i]).sum();
            assert!((gx - p.a[j] - ctl).abs() < 1e-9 * scale, "stationarity row {j}: {}", gx - p.a[j] - ctl);
        }
        for i in 0..m {
            let si = dot(&p.c[i * n..(i + 1) * n], &s.x) - p.b[i];
            assert!(si >= -1e-9 * scale, "constraint {i} violated by {si}");
            assert!((lambda[i] * si).abs() < 1e-9 * scale, "complementarity {i}");
        }
    }

    /// Dense Gaussian elimination with partial pivoting (for the brute-force reference).
    fn solve_linear(mut a: Vec<f64>, mut b: Vec<f64>, n: usize) -> Option<Vec<f64>> {
        for col in 0..n {
            let piv = (col..n).max_by(|&i, &j| a[i * n + col].abs().total_cmp(&a[j * n + col].abs()))?;
            if a[piv * n + col].abs() < 1e-13 {
                return None;
            }
            for k in 0..n {
                a.swap(col * n + k, piv * n + k);
            }
            b.swap(col, piv);
            for i in col + 1..n {
                let f = a[i * n + col] / a[col * n + col];
                for k in col..n {
                    a[i * n + k] -= f * a[col * n + k];
                }
                b[i] -= f * b[col];
            }
        }
        for i in (0..n).rev() {
            let s: f64 = (i + 1..n).map(|k| a[i * n + k] * b[k]).sum();
            b[i] = (b[i] - s) / a[i * n + i];
        }
        Some(b)
    }

    /// Brute force over active sets: the KKT point of the strictly convex QP is unique.
    fn brute_force(p: &Problem) -> Vec<f64> {
        let (n, m) = (p.n, p.b.len());
        let mut best: Option<(f64, Vec<f64>)> = None;
        for mask in 0u32..(1 << m) {
            let set: Vec<usize> = (0..m).filter(|i| mask & (1 << i) != 0).collect();
            if set.len() > n {
                continue;
            }
            let q = set.len();
            let dim = n + q;
            let mut kkt = vec![0.0; dim * dim];
            let mut rhs = vec![0.0; dim];
            for i in 0..n {
                for j in 0..n {
                    kkt[i * dim + j] = p.g[i * n + j];
                }
                rhs[i] = p.a[i];
                for (s, &ci) in set.iter().enumerate() {
                    kkt[i * dim + n + s] = -p.c[ci * n + i];
                    kkt[(n + s) * dim + i] = p.c[ci * n + i];
                }
            }
            for (s, &ci) in set.iter().enumerate() {
                rhs[n + s] = p.b[ci];
            }
            let Some(sol) = solve_linear(kkt, rhs, dim) else { continue };
            let x = &sol[..n];
            let dual_ok = sol[n..].iter().all(|&l| l >= -1e-10);
            let primal_ok = (0..m).all(|i| dot(&p.c[i * n..(i + 1) * n], x) - p.b[i] >= -1e-10);
            if dual_ok && primal_ok {
                let f = 0.5 * (0..n).map(|i| x[i] * dot(&p.g[i * n..(i + 1) * n], x)).sum::<f64>() - dot(&p.a, x);
                if best.as_ref().is_none_or(|(bf, _)| f < *bf) {
                    best = Some((f, x.to_vec()));
                }
            }
        }
        best.map(|b| b.1).unwrap_or_default()
    }

    #[test]
    fn kkt_holds_on_random_dense_problems() {
        for &n in &[4usize, 9, 16, 25] {
            for seed in 0..20u64 {
                let p = random_problem(n, 3 * n, seed * 31 + n as u64);
                let s = solve_qp(&p.g, &p.a, &p.c, &p.b, 0.0).unwrap();
                assert!(!s.active.is_empty(), "n={n} seed={seed}: no active constraint, weak test");
                assert_kkt(&p, &s);
            }
        }
    }

    #[test]
    fn matches_brute_force_over_active_sets_on_tiny_problems() {
        for seed in 0..200u64 {
            let n = 1 + (seed % 4) as usize;
            let m = 1 + (seed % 8) as usize;
            let p = random_problem(n, m, 1000 + seed);
            let s = solve_qp(&p.g, &p.a, &p.c, &p.b, 0.0).unwrap();
            let r = brute_force(&p);
            for j in 0..n {
                assert!((s.x[j] - r[j]).abs() < 1e-8 * (1.0 + r[j].abs()), "seed {seed}: {:?} vs {:?}", s.x, r);
            }
        }
    }

    #[test]
    fn degenerate_constraints_duplicates_and_parallel() {
        // min ½‖x‖² − (2, 2)·x  s.t. x0 + x1 ≤ 1 given three times (once scaled), x0 ≤ 0.25.
        let g = [1.0, 0.0, 0.0, 1.0];
        let a = [2.0, 2.0];
        let c = [-1.0, -1.0, -1.0, -1.0, -2.0, -2.0, -1.0, 0.0];
        let b = [-1.0, -1.0, -2.0, -0.25];
        let s = solve_qp(&g, &a, &c, &b, 0.0).unwrap();
        assert!((s.x[0] - 0.25).abs() < 1e-12 && (s.x[1] - 0.75).abs() < 1e-12, "{:?}", s.x);
        let p = Problem { n: 2, g: g.to_vec(), a: a.to_vec(), c: c.to_vec(), b: b.to_vec() };
        assert_kkt(&p, &s);
    }

    #[test]
    fn reports_non_positive_definite_and_infeasible() {
        let e = solve_qp(&[1.0, 1.0, 1.0, 1.0], &[1.0, 0.0], &[], &[], 0.0).unwrap_err();
        assert!(matches!(e, Error::Solver(ref m) if m.contains("positive definite")), "{e}");
        let e = solve_qp(&[1.0], &[0.0], &[1.0, -1.0], &[1.0, 0.0], 0.0).unwrap_err();
        assert!(matches!(e, Error::Solver(ref m) if m.contains("infeasible")), "{e}");
        assert!(solve_qp(&[1.0, f64::NAN, 0.0, 1.0], &[0.0, 0.0], &[], &[], 0.0).is_err());
    }

    #[test]
    fn tolerance_leaves_slightly_violated_constraints_inactive() {
        let s = solve_qp(&[1.0], &[0.0], &[1.0], &[1e-9], 1e-8).unwrap();
        assert!(s.active.is_empty() && s.x[0] == 0.0);
        let s = solve_qp(&[1.0], &[0.0], &[1.0], &[1e-7], 1e-8).unwrap();
        assert_eq!(s.active, vec![0]);
    }
}
