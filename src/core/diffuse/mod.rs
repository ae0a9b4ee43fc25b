//! Per-object diffuse environment fit (thesis 5.1.1, Eq. 5.1 and the QP below it).
//!
//! Given the camera-space unit normals `n(x)` and the diffuse shading `D0(x)` (linear RGB:
//! the diffuse light of the object, `D0` or `D0 / albedo`) of one object's pixels, find the
//! real-SH environment `D(n) = Σ_i c_i Y_i(n)` ([`crate::core::sh`] convention, order 2 by
//! default) that is as close as possible to the pixels while lying *above* all of them:
//!
//! ```text
//!   min_c  Σ_x ‖D0(x) − D(n(x))‖² + Σ_i reg_i c_i²    s.t.  D(n(x)) ≥ D0(x) − tol  ∀x
//! ```
//!
//! so that the residual `D0 − D(n) ≤ 0` reads as occlusion. Each colour channel is an
//! independent QP sharing one design (the SH basis of the normals), solved exactly by
//! [`crate::core::qp::fit_upper_envelope_rows`]; the basis rows are generated on the fly
//! from the normals in every pass (no N×9 design matrix is stored: the passes read 24 bytes
//! per pixel instead of 60). Up to order 2 the basis is quadratic in the normal
//! ([`sh::BASIS2_MONOMIALS`]), so the fit runs on the moment and f32-scan kernels of
//! [`crate::core::qp::Quadratic`] (basis values in f64 from the f32 normal).
//!
//! **Regulariser**: `reg_i = λ · trace(AᵀA)/k · w_i / w_max` with `w_i = l²(l+1)²` the
//! Laplacian-squared weight of the coefficient's band ([`sh::smoothness_weight`]); for unit
//! normals `trace(AᵀA)/k = N/(4π)` exactly (Unsöld's theorem), so the regulariser scales
//! with the pixel count like the data term and `λ` is independent of the object's size.
//! It only matters where the normals do not determine the fit (small caps of the sphere:
//! near-flat objects, few pixels). The default `λ = 1e-6` comes from the calibration in
//! `benches/tunables.rs` (its second table, in docs/accuracy.md): on a 2° cap of normals with
//! ±0.1 % render noise, λ = 0 extrapolates to 80x the data maximum (±1 %: 508x), λ = 1e-6
//! to 1.45x whatever the noise (λ = 1e-7 lets ±1 % noise reach 1.7x); on well-covered
//! objects λ = 1e-6 moves the fit by ~1e-5 of the coefficients and ~2e-6 of the values
//! (the visible hemisphere of a sphere); on a 45° cap of exact data the extrapolation over
//! the whole sphere moves by 1.1e-3 of the data maximum at 1e-6 and 4.9e-3 at 1e-5.
//!
//! **Tolerance**: relative to each channel's largest `|D0|`; default `1e-5`, two orders above
//! the `f32` rounding of the stored coefficients, far below any visible difference.

// Index loops over several arrays in lockstep read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod qp;
pub mod sh;
pub mod sun;

use super::error::{Error, Result};
use glam::Vec3;
use qp::{Block, EnvelopeFit, EnvelopeOptions, EnvelopeRows, Quadratic, BLOCK};
use sh::ShRgb;

/// Grid cells per axis of the candidate grid over the normals' (x, y), per hemisphere.
const CELL_GRID: u32 = 16;

/// Which fit of the diffuse environment reconstruction makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DiffuseFitForm {
    /// The regularised least-squares fit ([`fit_least_squares`]): `D(n)` is the lighting
    /// the object's pixels receive on average for their normal, occlusion included. The
    /// default: with recompositing's fit-visibility scale its change matched the re-renders
    /// better than the envelope's on most ground-truth scenes and never lost by more than
    /// 0.01 (docs/accuracy.md, "Ground-truth scenes"); the envelope rides on the noise peaks
    /// of a low-sample pass and on the brightest pixels of each normal.
    #[default]
    LeastSquares,
    /// The thesis' QP ([`fit_diffuse`]): the closest environment lying above every pixel,
    /// so that `D0 − D(n) ≤ 0` reads as occlusion (Eq. 5.3 with the ambient occlusion).
    UpperEnvelope,
}

/// Options of the diffuse fit.
#[derive(Debug, Clone, PartialEq)]
pub struct DiffuseOptions {
    /// SH order (0..=4); the thesis and the product use 2 (9 coefficients per channel).
    /// On the ground-truth scenes (256 samples a pixel) order 4 measured better on 8 of 11
    /// (the median FLIP ratio 0.442 → 0.435; the textured ellipsoid 0.465 → 0.432) and worse
    /// on one by 0.002, but recompositing the diffuse term of a 1080p frame costs 6.5× as much
    /// (`benches/recomposite.rs`: 1.46× → 9.54× the floor): 2 stays the default.
    pub order: usize,
    /// Smoothness regularisation `λ` (see module docs); 0 disables it.
    pub regularization: f64,
    /// Relative feasibility tolerance of the envelope (see module docs).
    pub tolerance: f64,
    /// Least squares or the thesis' upper envelope.
    pub form: DiffuseFitForm,
    /// Fit a directional light (a sun) beside the SH where it pays ([`sun::fit_directional`]):
    /// recompositing then changes the diffuse light where the light reaches the surface and
    /// not in its shadow. Least-squares form only. Default on (docs/accuracy.md).
    pub directional_light: bool,
}

impl DiffuseOptions {
    /// Checks the options (order ≤ [`sh::MAX_ORDER`], finite non-negative λ and tolerance).
    pub fn validate(&self) -> Result<()> {
        if self.order > sh::MAX_ORDER {
            return Err(Error::invalid_parameter(
                "order",
                format!("SH order {} exceeds {}", self.order, sh::MAX_ORDER),
            ));
        }
        if !(self.regularization.is_finite() && self.regularization >= 0.0) {
            return Err(Error::invalid_parameter(
                "regularization",
                format!("{} (must be finite, ≥ 0)", self.regularization),
            ));
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return Err(Error::invalid_parameter("tolerance", format!("{} (must be finite, ≥ 0)", self.tolerance)));
        }
        Ok(())
    }
}

impl Default for DiffuseOptions {
    fn default() -> Self {
        DiffuseOptions {
            order: 2,
            regularization: 1e-6,
            tolerance: 1e-5,
            form: DiffuseFitForm::default(),
            directional_light: true,
        }
    }
}

/// A reconstructed diffuse environment and its fit statistics.
#[derive(Debug, Clone, PartialEq)]
pub struct DiffuseFit {
    /// The environment `D(n)`.
    pub sh: ShRgb,
    /// Pixels used.
    pub pixels: usize,
    /// Per channel: constraints active at the solution (0 for least squares).
    pub active_constraints: [usize; 3],
    /// Largest `D0 − D(n)` over all pixels and channels (f64 evaluation of the fit).
    pub max_violation: f32,
    /// Per channel: root-mean-square of `D0 − D(n)`.
    pub rms_residual: [f32; 3],
    /// Full scans of the pixels the constrained solve needed (1 for least squares).
    pub outer_iterations: usize,
}

/// SH basis rows generated from normals, targets from the shading, cells from a grid over
/// the normals' (x, y) per hemisphere.
struct ShRows<'a> {
    normals: &'a [Vec3],
    shading: &'a [[f32; 3]],
    order: usize,
}

impl EnvelopeRows for ShRows<'_> {
    fn rows(&self) -> usize {
        self.normals.len()
    }
    fn cols(&self) -> usize {
        sh::num_coeffs(self.order)
    }
    fn targets(&self) -> usize {
        3
    }
    fn label(&self) -> &str {
        "normal/diffuse"
    }
    #[inline]
    fn fill_block(&self, start: usize, len: usize, block: &mut Block) {
        let normals = &self.normals[start..start + len];
        let shading = &self.shading[start..start + len];
        debug_assert!(len <= BLOCK);
        if let Some(q) = self.quadratic() {
            let mut y = [0.0f64; 9];
            for (r, n) in normals.iter().enumerate() {
                q.design_row(*n, &mut y);
                for j in 0..q.cols() {
                    block.basis[j][r] = y[j];
                }
            }
        } else {
            let k = self.cols();
            let mut y = [0.0f32; 25];
            for (r, n) in normals.iter().enumerate() {
                sh::eval_basis_f32(self.order, *n, &mut y);
                for j in 0..k {
                    block.basis[j][r] = f64::from(y[j]);
                }
            }
        }
        for (r, s) in shading.iter().enumerate() {
            for c in 0..3 {
                block.targets[c][r] = f64::from(s[c]);
            }
        }
    }
    /// Orders ≤ 2: the basis polynomials over the monomials of the normal, in `f64`.
    fn quadratic(&self) -> Option<Quadratic<'_>> {
        (self.order <= 2).then(|| Quadratic {
            points: self.normals,
            targets: self.shading,
            columns: &sh::BASIS2_MONOMIALS[..sh::num_coeffs(self.order)],
        })
    }
    fn cell(&self, row: usize) -> u32 {
        let Some(n) = self.normals.get(row) else { return qp::NO_CELL };
        let g = CELL_GRID as f32;
        // Saturating float→int casts: NaN maps to 0 (NaN is reported by the Gram pass).
        let ix = (((n.x * 0.5 + 0.5) * g) as u32).min(CELL_GRID - 1);
        let iy = (((n.y * 0.5 + 0.5) * g) as u32).min(CELL_GRID - 1);
        let hemi = u32::from(n.z < 0.0);
        (hemi * CELL_GRID + iy) * CELL_GRID + ix
    }
}

fn rows<'a>(normals: &'a [Vec3], shading: &'a [[f32; 3]], opts: &DiffuseOptions) -> Result<ShRows<'a>> {
    opts.validate()?;
    if normals.is_empty() {
        return Err(Error::invalid_parameter("normal", "the object has no pixels"));
    }
    if normals.len() != shading.len() {
        return Err(Error::invalid_parameter(
            "diffuse",
            format!("{} shading samples for {} normals", shading.len(), normals.len()),
        ));
    }
    Ok(ShRows { normals, shading, order: opts.order })
}

/// The regulariser diagonal for `pixels` unit normals (see module docs).
#[must_use]
pub fn regularizer(order: usize, pixels: usize, lambda: f64) -> Vec<f64> {
    let k = sh::num_coeffs(order.min(sh::MAX_ORDER));
    let w_max = sh::smoothness_weight(k - 1);
    let scale = if w_max > 0.0 { lambda * pixels as f64 / (4.0 * std::f64::consts::PI) / w_max } else { 0.0 };
    (0..k).map(|i| scale * sh::smoothness_weight(i)).collect()
}

fn to_fit(order: usize, pixels: usize, fits: &[EnvelopeFit]) -> Result<DiffuseFit> {
    if fits.len() != 3 {
        return Err(Error::Solver(format!("expected 3 channel fits, got {}", fits.len())));
    }
    let sh = ShRgb::from_channels(order, [&fits[0].coeffs, &fits[1].coeffs, &fits[2].coeffs])?;
    Ok(DiffuseFit {
        sh,
        pixels,
        active_constraints: [0, 1, 2].map(|c| fits[c].active_constraints),
        max_violation: fits.iter().map(|f| f.max_violation).fold(f64::NEG_INFINITY, f64::max) as f32,
        rms_residual: [0, 1, 2].map(|c| fits[c].rms_residual as f32),
        outer_iterations: fits.iter().map(|f| f.outer_iterations).max().unwrap_or(0),
    })
}

/// Fits the diffuse environment of one object: the exact QP of thesis 5.1.1.
///
/// `normals`: unit camera-space normals of the object's pixels; `shading`: their diffuse
/// light (linear RGB), same length. Errors name non-finite inputs by pixel index.
pub fn fit_diffuse(normals: &[Vec3], shading: &[[f32; 3]], opts: &DiffuseOptions) -> Result<DiffuseFit> {
    let src = rows(normals, shading, opts)?;
    let reg = regularizer(opts.order, normals.len(), opts.regularization);
    let eopts = EnvelopeOptions { tolerance: opts.tolerance, ..EnvelopeOptions::default() };
    let fits = qp::fit_upper_envelope_rows(&src, &reg, &eopts)?;
    to_fit(opts.order, normals.len(), &fits)
}

/// The fit `opts.form` names: [`fit_least_squares`] or the envelope of [`fit_diffuse`].
pub fn fit_diffuse_form(normals: &[Vec3], shading: &[[f32; 3]], opts: &DiffuseOptions) -> Result<DiffuseFit> {
    match opts.form {
        DiffuseFitForm::LeastSquares => fit_least_squares(normals, shading, opts),
        DiffuseFitForm::UpperEnvelope => fit_diffuse(normals, shading, opts),
    }
}

/// The unconstrained (regularised) least-squares fit: the baseline of the thesis' figure 5.2.
/// `opts.tolerance` is unused; `max_violation` reports the largest positive residual.
pub fn fit_least_squares(normals: &[Vec3], shading: &[[f32; 3]], opts: &DiffuseOptions) -> Result<DiffuseFit> {
    let src = rows(normals, shading, opts)?;
    let reg = regularizer(opts.order, normals.len(), opts.regularization);
    let fits = qp::fit_least_squares_rows(&src, &reg)?;
    to_fit(opts.order, normals.len(), &fits)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    /// Normals over most of the sphere, shading from an order-2 environment darkened in a
    /// few regions (so that constraints are active); 7 chunks of rows.
    fn scene() -> (Vec<Vec3>, Vec<[f32; 3]>) {
        let env = sh::directional_lights_diffuse(&[
            (DVec3::new(0.5, 0.7, 0.6), [3.0, 2.8, 2.5]),
            (DVec3::new(-0.8, 0.1, 0.3), [0.4, 0.6, 1.0]),
        ]);
        let n = 50_000;
        let (mut normals, mut shading) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for i in 0..n {
            let z = 1.0 - 1.8 * (i as f64 + 0.5) / n as f64;
            let t = i as f64 * 2.399_963_229_728_653;
            let s = (1.0 - z * z).sqrt();
            let d = DVec3::new(s * t.cos(), s * t.sin(), z);
            let mut y = [0.0; 9];
            sh::eval_basis(2, d, &mut y);
            let occ = if (i / 997) % 5 == 0 { 0.4 } else { 1.0 };
            normals.push(d.as_vec3());
            shading.push([0, 1, 2].map(|c| (occ * (0..9).map(|j| env[j][c] * y[j]).sum::<f64>()) as f32));
        }
        (normals, shading)
    }

    /// The same rows through the generic interface: `f32` basis values per block.
    struct Generic<'a>(ShRows<'a>);

    impl EnvelopeRows for Generic<'_> {
        fn rows(&self) -> usize {
            self.0.rows()
        }
        fn cols(&self) -> usize {
            9
        }
        fn targets(&self) -> usize {
            3
        }
        fn fill_block(&self, start: usize, len: usize, block: &mut Block) {
            for r in 0..len {
                let y = sh::basis2_f32(self.0.normals[start + r]);
                for j in 0..9 {
                    block.basis[j][r] = f64::from(y[j]);
                }
                for c in 0..3 {
                    block.targets[c][r] = f64::from(self.0.shading[start + r][c]);
                }
            }
        }
        fn cell(&self, row: usize) -> u32 {
            self.0.cell(row)
        }
    }

    #[test]
    fn quadratic_kernels_are_deterministic_across_thread_counts() {
        let (normals, shading) = scene();
        let opts = DiffuseOptions::default();
        let fits: Vec<DiffuseFit> = [1, 2, 3, 5]
            .iter()
            .map(|&threads| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                pool.install(|| fit_diffuse(&normals, &shading, &opts)).unwrap()
            })
            .collect();
        assert!(fits[0].active_constraints.iter().all(|&a| a > 0), "{:?}", fits[0].active_constraints);
        for f in &fits[1..] {
            assert_eq!(f, &fits[0]);
            for (a, b) in f.sh.coeffs().iter().zip(fits[0].sh.coeffs()) {
                assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits));
            }
        }
    }

    #[test]
    fn quadratic_kernels_agree_with_the_generic_basis_rows() {
        let (normals, shading) = scene();
        let opts = DiffuseOptions::default();
        let fast = fit_diffuse(&normals, &shading, &opts).unwrap();
        let src = Generic(rows(&normals, &shading, &opts).unwrap());
        let reg = regularizer(2, normals.len(), opts.regularization);
        let eopts = EnvelopeOptions { tolerance: opts.tolerance, ..EnvelopeOptions::default() };
        let slow = qp::fit_upper_envelope_rows(&src, &reg, &eopts).unwrap();
        let data_max = shading.iter().flatten().fold(0.0f32, |m, v| m.max(*v));
        for c in 0..3 {
            let a = fast.sh.channel(c);
            for (j, b) in slow[c].coeffs.iter().enumerate() {
                assert!((a[j] - b).abs() < 1e-4 * f64::from(data_max), "channel {c} coefficient {j}: {} vs {b}", a[j]);
            }
            assert_eq!(fast.active_constraints[c], slow[c].active_constraints);
            assert!(fast.max_violation <= opts.tolerance as f32 * data_max);
            let rms = slow[c].rms_residual as f32;
            assert!(
                (fast.rms_residual[c] - rms).abs() <= 1e-4 * rms + 1e-6 * data_max,
                "{} vs {rms}",
                fast.rms_residual[c]
            );
        }
        let lsq = fit_least_squares(&normals, &shading, &opts).unwrap();
        assert!(lsq.max_violation > fast.max_violation);
    }
}
