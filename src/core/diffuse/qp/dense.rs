//! The dense Goldfarb–Idnani solver (see the parent module's docs): `G = LLᵀ` factored once,
//! `J` and `R` updated with Givens rotations as constraints enter and leave. All `f64`.

use super::MAX_UNKNOWNS;
use crate::core::error::{Error, Result};

/// Relative threshold for linear dependence of a constraint normal (see module docs).
pub const DEPENDENCE_EPS: f64 = 1e-12;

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

#[cfg(test)]
mod tests {
    use super::*;

    use crate::core::test_rng::Rng;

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
