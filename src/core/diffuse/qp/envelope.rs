//! Upper envelope fit with constraint screening (see the parent module's docs): the options
//! and results, and the outer loop (dense GI solve on the working set, full scan, add the
//! worst violators). The rows come from an [`EnvelopeRows`] source (`rows.rs`); the
//! streaming passes over all of them live in [`super::kernels`].

use super::dense::{GoldfarbIdnani, QpSolution};
use super::kernels::{normal_equations, scan, Normal};
use super::rows::{Block, DesignRows, EnvelopeRows};
use super::{MAX_TARGETS, MAX_UNKNOWNS};
use crate::core::error::{Error, Result};
use rayon::prelude::*;
use std::collections::{HashMap, HashSet};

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

/// As [`fit_upper_envelope`] with a candidate-cell label per row (any `u32` but [`NO_CELL`](super::NO_CELL)).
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
