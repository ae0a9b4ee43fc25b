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
//! re-flagged by a scan (a scan decides every flag with the same f64 operations as the
//! solves), and the final scan's `max_violation ≤ tol_t` holds for every row.
//!
//! **Quadratic sources** ([`EnvelopeRows::quadratic`], e.g. SH up to order 2 of normals) use
//! the kernels of `quadratic.rs`: the Gram pass accumulates the 35 moments of the monomials
//! of degree ≤ 4 (f64) instead of basis products, and the scan evaluates residuals in f32
//! with a rigorous error bound, re-evaluating in f64 only the blocks that come within the
//! bound of the tolerance. Violated rows and the optimum are unchanged; `max_violation` is
//! the f64 value wherever it is within the bound of the tolerance (always so when rows are
//! flagged), elsewhere the f32 one (off by at most the bound, ~1e-6 of the data), and
//! `rms_residual` comes from the f32 residuals.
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
//! registers (`gram_block_9`); the arithmetic, not memory, bounds the passes. The moment
//! kernels of quadratic sources are f64 too (exact products of two f32 values, a few ulps on
//! higher monomials).

// Index loops over several arrays in lockstep read like the equations they implement.
// (Lint levels are inherited: this covers the submodules too.)
#![allow(clippy::needless_range_loop)]

mod dense;
mod envelope;
mod kernels;
mod quadratic;
mod rows;

pub use dense::{solve_qp, GoldfarbIdnani, QpSolution, DEPENDENCE_EPS};
pub use envelope::{
    fit_least_squares_rows, fit_upper_envelope, fit_upper_envelope_rows, fit_upper_envelope_with_cells, EnvelopeFit,
    EnvelopeOptions,
};
pub use quadratic::{Quadratic, MONOMIALS};
pub use rows::{Block, DesignRows, EnvelopeRows};

/// Largest number of unknowns (order-4 SH: 25 coefficients).
pub const MAX_UNKNOWNS: usize = 25;
/// Largest number of targets sharing one design (RGB).
pub const MAX_TARGETS: usize = 3;
/// Rows per block: the unit of the streaming kernels (structure-of-arrays, SIMD friendly).
pub const BLOCK: usize = 64;
/// Rows per chunk: the fixed unit of parallel work and of deterministic reduction.
pub const CHUNK_ROWS: usize = BLOCK * 128;
/// Cell label meaning "no hint" for a row.
pub const NO_CELL: u32 = u32::MAX;
