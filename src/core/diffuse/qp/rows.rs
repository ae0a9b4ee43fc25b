//! Where the fits read their rows from: an [`EnvelopeRows`] source fills [`Block`]s of design
//! rows and targets on demand (a stored design is [`DesignRows`]; diffuse reconstruction
//! generates SH basis rows from a normal buffer), so that both the solver driver
//! (`envelope.rs`) and its streaming kernels (`kernels.rs`) depend on this module and not on
//! each other.

use super::quadratic::Quadratic;
use super::{BLOCK, MAX_TARGETS, MAX_UNKNOWNS, NO_CELL};
use crate::core::error::{Error, Result};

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
    pub(super) fn boxed() -> Box<Self> {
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
    /// Candidate-cell label of a row ([`NO_CELL`](super::NO_CELL): no hint). Asked only for a few rows
    /// (block winners and violators), so it may cost more than a row fill.
    fn cell(&self, _row: usize) -> u32 {
        NO_CELL
    }
    /// Name of the input for error messages.
    fn label(&self) -> &str {
        "rows"
    }
    /// The design as quadratic polynomials of a per-row point, when it is one (three
    /// targets, same rows and columns; [`Self::fill_block`] must then give the same values
    /// as [`Quadratic::design_row`]). The streaming passes then use moment and polynomial
    /// kernels instead of filled blocks.
    fn quadratic(&self) -> Option<Quadratic<'_>> {
        None
    }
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
