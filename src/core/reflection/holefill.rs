//! Hole filling (thesis 5.1.2): harmonic interpolation of a partial reflection environment
//! over the whole sphere, seamless across the seam of the dual-paraboloid map.
//!
//! # The discrete system
//!
//! Let `O` be the owned texels of both faces (the two unit disks, see [`super::map`]), `K ⊆ O`
//! the known texels with values `b`, and `U = O \ K` the unknowns. The solution `x` is
//!
//! ```text
//! x_p = b_p                                   p ∈ K
//! x_W + x_E + x_N + x_S − 4·x_p = 0           p ∈ U   (five-point Laplacian on p's face)
//! x_g = Σ_k w_gk · x_k                        g a ghost (GhostTable: k owned, Σ_k w_gk = 1)
//! ```
//!
//! where `W, E, N, S` are the four neighbours of `p` on its own face. A neighbour outside
//! the unit disk is a ghost; substituting its fixed convex combination of owned texels of
//! the other face couples the faces, which is what makes the solution seamless. The map is
//! a stereographic projection, hence conformal, so the Laplace–Beltrami equation on the
//! sphere is the plain Laplace equation in `(u, v)` (the conformal factor multiplies the
//! whole operator and drops out of `Δx = 0`); at the seam both faces have the same texel
//! angle, so the two stencils match.
//!
//! Each unknown row has diagonal 4 and off-diagonal weights of absolute sum ≤ 4 (ghost
//! weights are convex), so the matrix is weakly diagonally dominant, and irreducibly so as
//! soon as one texel is known: it is a nonsingular M-matrix. It is *not* symmetric (a
//! ghost's weights are not the transpose of the stencil that reads it), so the solver is
//! one that needs no symmetry: Gauss–Seidel smoothing and multigrid converge for
//! M-matrices, where conjugate gradients would have no guarantee.
//!
//! # Solver
//!
//! Full multigrid over a pyramid of dual-paraboloid grids whose disks span
//! `D_{l+1} = ⌈D_l / 2⌉` texels (`D_0 = size − 2·MARGIN`); levels nest exactly while `D_l` is
//! even (the coarse texel is the 2×2 block of fine ones). Transfers go through `(u, v)`:
//! the residual is restricted by the 2×2 block average when nested, else by the mean of four
//! bilinear lookups a quarter of a coarse texel around the coarse texel's centre (one lookup
//! at the centre, an injection, let the V-cycles diverge on pyramids with odd disks, e.g.
//! 264 or 328 texels with a face-sized hole); prolongation samples the coarse grid
//! bilinearly at the fine centre; both read ghosts, so they are seamless. Known sets are pulled to coarse grids ("any child
//! known": a coarse texel is known if a fine known texel has weight in its restriction, its
//! value the weighted average of those), so coarse problems are the same Laplace problem
//! with a slightly dilated known set. Smoother: red-black Gauss–Seidel, bands of rows of
//! both faces in parallel, ghosts next to the disks refreshed before every colour. Coarsest
//! grid (`D < 16`; coarser grids resolve the disk too poorly for their correction to help):
//! solved exactly by an LU factorization of its unknown rows (`CoarseLu`).
//!
//! Full multigrid solves the coarsest problem, prolongates, runs one V(2,2)-cycle per level,
//! then iterates V-cycles on the finest grid. Residuals are evaluated in f64 from the f32
//! texels (a smooth error of a 2048-texel grid has a Laplacian below f32 rounding of the
//! stencil sum), so the iteration converges to f32 precision at every size.
//!
//! Work follows the holes, not the map: on every grid the smoother, the residual and the
//! transfers visit only each row's span from its first to its last unknown texel, the
//! finest iterate is the map's own storage, and the other buffers start as zero pages that
//! the system provides on first write. A map that is mostly known costs little more than
//! its few unknown rows.
//!
//! # Tolerance
//!
//! After each finest-grid V-cycle, the *change* is the largest change of any texel component
//! in that cycle divided by the largest absolute known component, `max |b|`. Iteration stops
//! once the change is ≤ [`HoleFillOptions::tolerance`]. With V-cycles reducing the error by
//! a factor ρ ≈ 0.1–0.3, the remaining error is about `ρ/(1−ρ)` times the last change, so the
//! tolerance is an upper bound on the solver error relative to the largest known value
//! (`benches/holefill.rs` measures both). The report also gives the final relative residual
//! `max_p |x_W + x_E + x_N + x_S − 4x_p| / max |b|` over unknown texels.
//!
//! Every step is either per texel or a maximum, and the smoother's parallel split (bands of
//! rows of one colour, which read only the other colour) does not change what any update
//! reads, so the result does not depend on the number of threads.

use super::map::{shared_by_geometry, Face, GhostTable, MapGeometry, SphereMap, Texel, MARGIN, MIN_SIZE};
use crate::core::error::{Error, Result};
use glam::{Vec2, Vec3};
use rayon::prelude::*;
use std::sync::{Arc, Mutex};

/// Values hole filling can solve for: colours ([`Vec3`]), image positions ([`Vec2`]),
/// scalars.
pub trait FillValue: Texel + bytemuck::Zeroable {
    /// Largest absolute component.
    fn max_abs(self) -> f32;
    /// Whether every component is finite.
    fn all_finite(self) -> bool;
    /// `f + n[0] + n[1] + n[2] + n[3] − 4·c`, summed in f64 and rounded once.
    fn stencil_residual(f: Self, n: [Self; 4], c: Self) -> Self;
}

impl FillValue for f32 {
    #[inline]
    fn max_abs(self) -> f32 {
        self.abs()
    }
    #[inline]
    fn all_finite(self) -> bool {
        self.is_finite()
    }
    #[inline]
    fn stencil_residual(f: f32, n: [f32; 4], c: f32) -> f32 {
        (f as f64 + n[0] as f64 + n[1] as f64 + n[2] as f64 + n[3] as f64 - 4.0 * c as f64) as f32
    }
}

impl FillValue for Vec2 {
    #[inline]
    fn max_abs(self) -> f32 {
        self.abs().max_element()
    }
    #[inline]
    fn all_finite(self) -> bool {
        self.is_finite()
    }
    #[inline]
    fn stencil_residual(f: Vec2, n: [Vec2; 4], c: Vec2) -> Vec2 {
        (f.as_dvec2() + n[0].as_dvec2() + n[1].as_dvec2() + n[2].as_dvec2() + n[3].as_dvec2() - 4.0 * c.as_dvec2())
            .as_vec2()
    }
}

impl FillValue for Vec3 {
    #[inline]
    fn max_abs(self) -> f32 {
        self.abs().max_element()
    }
    #[inline]
    fn all_finite(self) -> bool {
        self.is_finite()
    }
    #[inline]
    fn stencil_residual(f: Vec3, n: [Vec3; 4], c: Vec3) -> Vec3 {
        (f.as_dvec3() + n[0].as_dvec3() + n[1].as_dvec3() + n[2].as_dvec3() + n[3].as_dvec3() - 4.0 * c.as_dvec3())
            .as_vec3()
    }
}

/// When to stop iterating.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoleFillOptions {
    /// Stop once a finest-grid V-cycle changes no texel by more than `tolerance · max |b|`
    /// (see the module documentation). The default, 1e-3, keeps the error against a fully
    /// converged solve below 1e-3 of the largest known value on the benchmark scenes.
    pub tolerance: f32,
    /// At most this many finest-grid V-cycles (after the full-multigrid start).
    pub max_iterations: usize,
}

impl Default for HoleFillOptions {
    fn default() -> Self {
        HoleFillOptions { tolerance: 1e-3, max_iterations: 50 }
    }
}

/// What a fill did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoleFillReport {
    /// Owned texels that were not known.
    pub unknowns: usize,
    /// Finest-grid V-cycles after the full-multigrid start.
    pub iterations: usize,
    /// Largest change of the last V-cycle relative to `max |b|` (the stopping measure).
    pub change: f32,
    /// Final relative residual `max |x_W + x_E + x_N + x_S − 4x_p| / max |b|` over unknowns.
    pub residual: f32,
    /// Whether the change reached the tolerance.
    pub converged: bool,
}

/// Fills the owned texels of `map` that are not `known` with the harmonic interpolant of the
/// known ones and updates every ghost. `known` has one entry per texel; entries of ghost
/// texels are ignored. Values of unknown texels on input are ignored.
///
/// Errors: `known` of the wrong length, a known value that is not finite, or no known texel
/// at all (nothing to interpolate; the caller decides what the environment should be).
///
/// The solver's grids and ghost tables depend only on the map size; they are built once per
/// size and kept (a few recent sizes) for later calls.
pub fn fill_holes<T: FillValue>(
    map: &mut SphereMap<T>,
    known: &[bool],
    opts: &HoleFillOptions,
) -> Result<HoleFillReport> {
    HoleFiller::shared(map.geometry()).fill(map, known, opts)
}

/// Texels next to a disk that stencils and bilinear lookups read, with their weights.
#[derive(Debug, Clone)]
pub(crate) struct Ring {
    ghosts: Vec<u32>,
    starts: Vec<u32>,
    entries: Vec<(u32, f32)>,
}

impl Ring {
    /// The ghosts of `table` within one texel (8-neighbourhood) of an owned texel. A
    /// five-point stencil at an owned texel and a bilinear lookup at a point of the disk
    /// read no other ghost.
    fn new(g: &MapGeometry, table: &GhostTable) -> Ring {
        let s = g.size();
        let mut ring = Ring { ghosts: Vec::new(), starts: vec![0], entries: Vec::new() };
        for k in 0..table.len() {
            let t = table.ghost(k);
            let (_, i, j) = g.texel(t);
            let near = (i.saturating_sub(1)..(i + 2).min(s))
                .any(|ii| (j.saturating_sub(1)..(j + 2).min(s)).any(|jj| g.is_owned(ii, jj)));
            if near {
                ring.ghosts.push(t as u32);
                ring.entries.extend_from_slice(table.weights(k));
                ring.starts.push(ring.entries.len() as u32);
            }
        }
        ring
    }

    /// Recomputes the ring's ghosts of `data` from owned texels. A ghost reads only owned
    /// texels, so large rings are evaluated in parallel and then written, with the same values.
    pub(crate) fn refresh<T: Texel>(&self, data: &mut [T]) {
        let value = |data: &[T], k: usize| {
            let e = &self.entries[self.starts[k] as usize..self.starts[k + 1] as usize];
            e.iter().fold(T::default(), |acc, &(s, w)| acc + data[s as usize] * w)
        };
        if self.ghosts.len() < RING_PARALLEL {
            for (k, &t) in self.ghosts.iter().enumerate() {
                data[t as usize] = value(data, k);
            }
        } else {
            let shared = &*data;
            let values: Vec<T> = (0..self.ghosts.len())
                .into_par_iter()
                .with_min_len(RING_PARALLEL / 2)
                .map(|k| value(shared, k))
                .collect();
            for (&t, v) in self.ghosts.iter().zip(values) {
                data[t as usize] = v;
            }
        }
    }
}

/// One grid of the pyramid.
#[derive(Debug, Clone)]
struct Level {
    geometry: MapGeometry,
    /// Owned texels of row `j` (same on both faces): `spans[j].0 .. spans[j].1`.
    spans: Vec<(usize, usize)>,
    ring: Ring,
}

impl Level {
    fn new(geometry: MapGeometry, table: &GhostTable) -> Level {
        let s = geometry.size();
        let spans = (0..s)
            .map(|j| {
                let owned: Vec<usize> = (0..s).filter(|&i| geometry.is_owned(i, j)).collect();
                match (owned.first(), owned.last()) {
                    (Some(&a), Some(&b)) => (a, b + 1),
                    _ => (0, 0),
                }
            })
            .collect();
        Level { geometry, spans, ring: Ring::new(&geometry, table) }
    }

    fn owned_indices(&self) -> impl Iterator<Item = usize> + '_ {
        let g = self.geometry;
        Face::BOTH.into_iter().flat_map(move |f| {
            self.spans.iter().enumerate().flat_map(move |(j, &(a, b))| (a..b).map(move |i| g.index(f, i, j)))
        })
    }
}

/// Per-call state of one level: known mask, iterate, right-hand side, residual.
struct State<T> {
    known: Vec<bool>,
    /// Per row of both faces (`face · size + j`), the span `a..b` from its first to its last
    /// unknown owned texel (empty where the row has none): the only texels the smoother,
    /// the residual and the transfers write.
    active: Vec<(usize, usize)>,
    x: Vec<T>,
    f: Vec<T>,
    r: Vec<T>,
    /// Rows next to the smoother's bands (scratch of [`smooth`]).
    halo: Vec<T>,
    /// The factored system of the coarsest grid (empty elsewhere).
    lu: Option<CoarseLu>,
}

const PRE_SWEEPS: usize = 2;
const POST_SWEEPS: usize = 2;
/// Grids below this many texels per face run sequentially (parallel tasks would cost more
/// than they save); parallel row loops take at least this many texels per task.
const PARALLEL_TEXELS: usize = 1 << 14;
/// Rings with fewer ghosts are refreshed sequentially.
const RING_PARALLEL: usize = 4096;
/// Coarsening stops at the first grid whose disk spans fewer texels.
const COARSEST_DISK: usize = 16;

/// A last V-cycle that still changes a texel by more than this share of the largest known
/// value has diverged (a converging solve's change falls below the tolerance, 1e-3 by
/// default, within a few cycles).
const DIVERGED: f32 = 1.0;

/// The grids and ghost tables of hole filling for one map size, reusable for any number of
/// maps and masks of that size.
#[derive(Debug, Clone)]
pub struct HoleFiller {
    levels: Vec<Level>,
    ghosts: GhostTable,
}

impl HoleFiller {
    /// Builds the pyramid for maps of `geometry` (the ghost table of every level).
    pub fn new(geometry: &MapGeometry) -> HoleFiller {
        let ghosts = GhostTable::new(geometry);
        let mut levels = vec![Level::new(*geometry, &ghosts)];
        let mut disk = geometry.size() - 2 * MARGIN;
        while disk >= COARSEST_DISK {
            disk = disk.div_ceil(2);
            let g = MapGeometry::new(disk + 2 * MARGIN).expect("coarse sizes stay within the supported range");
            levels.push(Level::new(g, &GhostTable::new(&g)));
        }
        HoleFiller { levels, ghosts }
    }

    /// A filler for `geometry` from a small process-wide cache of recent sizes.
    pub fn shared(geometry: &MapGeometry) -> Arc<HoleFiller> {
        static CACHE: Mutex<Vec<Arc<HoleFiller>>> = Mutex::new(Vec::new());
        shared_by_geometry(&CACHE, 4, geometry, |f| *f.geometry(), || HoleFiller::new(geometry))
    }

    /// The geometry of the maps this filler fills.
    pub fn geometry(&self) -> &MapGeometry {
        &self.levels[0].geometry
    }

    /// The ghost table of the finest grid.
    pub fn ghost_table(&self) -> &GhostTable {
        &self.ghosts
    }

    /// Number of grids of the pyramid.
    pub fn levels(&self) -> usize {
        self.levels.len()
    }

    /// [`fill_holes`] with this filler's grids.
    pub fn fill<T: FillValue>(
        &self,
        map: &mut SphereMap<T>,
        known: &[bool],
        opts: &HoleFillOptions,
    ) -> Result<HoleFillReport> {
        self.check_inputs(map, known, opts)?;
        let (known0, scale, unknowns) = self.known_mask(map, known)?;
        let (g, s) = (self.levels[0].geometry, self.levels[0].geometry.size());
        // The finest iterate lives in the map's own storage: known values stay, every other
        // texel starts at zero.
        map.texels_mut()
            .par_chunks_mut(s)
            .zip(known0.par_chunks(s))
            .with_min_len(PARALLEL_TEXELS / s + 1)
            .for_each(|(row, kr)| row.iter_mut().zip(kr).filter(|(_, &k)| !k).for_each(|(v, _)| *v = T::default()));
        let mut report = HoleFillReport { unknowns, iterations: 0, change: 0.0, residual: 0.0, converged: true };
        if scale == 0.0 || unknowns == 0 {
            map.update_ghosts_with(&self.ghosts);
            return Ok(report);
        }
        let x = self.solve(take_texels(map), known0, scale, opts, &mut report);
        *map = SphereMap::from_texels(g, x)?;
        map.update_ghosts_with(&self.ghosts);
        if !report.converged && (report.change.is_nan() || report.change > DIVERGED) {
            // The V-cycles grew the iterate instead of settling it. Not seen since the
            // restriction to non-nested levels averages four lookups (one lookup diverged on
            // some sizes, e.g. 264 and 328 texels with a face-sized hole); kept so that
            // garbage can never pass for a filled map.
            return Err(Error::Solver(format!(
                "hole filling diverged on a {}-texel map ({} unknown texels; last change {:.3e} of the largest known \
                 value after {} V-cycles); please report the map size and hole",
                g.size(),
                report.unknowns,
                report.change,
                report.iterations
            )));
        }
        Ok(report)
    }

    /// The errors [`Self::fill`] reports before any work: a map or mask of another size, a
    /// negative tolerance.
    fn check_inputs<T: FillValue>(&self, map: &SphereMap<T>, known: &[bool], opts: &HoleFillOptions) -> Result<()> {
        let g = self.levels[0].geometry;
        if map.geometry() != &g {
            return Err(Error::invalid_parameter(
                "map",
                format!("a {}-texel map given to a hole filler for size {}", map.size(), g.size()),
            ));
        }
        if known.len() != g.len() {
            return Err(Error::invalid_parameter(
                "known",
                format!("{} entries for a map of {} texels", known.len(), g.len()),
            ));
        }
        if opts.tolerance.is_nan() || opts.tolerance < 0.0 {
            return Err(Error::invalid_parameter("tolerance", "must be a non-negative number"));
        }
        Ok(())
    }

    /// The known texels the solve keeps (`known` on owned texels), the largest known
    /// component (the scale of the stopping test) and the unknown owned texels; an error
    /// names a known texel that is not finite, or says that none is known.
    fn known_mask<T: FillValue>(&self, map: &SphereMap<T>, known: &[bool]) -> Result<(Vec<bool>, f32, usize)> {
        let g = self.levels[0].geometry;
        let fine = &self.levels[0];
        let s = g.size();
        let texels = map.texels();
        let mut known0 = vec![false; g.len()];
        // Per row: largest known component, unknown count, first non-finite known texel.
        let (scale, unknowns, bad) = known0
            .par_chunks_mut(s)
            .with_min_len(PARALLEL_TEXELS / s + 1)
            .enumerate()
            .map(|(k, row)| {
                let (a, b) = fine.spans[k % s];
                let (mut m, mut u, mut bad) = (0.0f32, 0usize, None);
                for (i, kr) in row.iter_mut().enumerate().take(b).skip(a) {
                    let p = k * s + i;
                    if known[p] {
                        let v = texels[p];
                        if !v.all_finite() {
                            bad = bad.or(Some(p));
                        }
                        *kr = true;
                        m = m.max(v.max_abs());
                    } else {
                        u += 1;
                    }
                }
                (m, u, bad)
            })
            .reduce(|| (0.0, 0, None), |x, y| (x.0.max(y.0), x.1 + y.1, x.2.into_iter().chain(y.2).min()));
        if let Some(p) = bad {
            let (face, i, j) = g.texel(p);
            return Err(Error::invalid_parameter(
                "values",
                format!("known texel ({i}, {j}) of the {face:?} face is not finite"),
            ));
        }
        if !known0.par_iter().any(|&k| k) {
            return Err(Error::invalid_parameter("known", "no known texel: nothing to interpolate"));
        }
        Ok((known0, scale, unknowns))
    }

    /// The multigrid solve from the finest iterate `x0` (known values in place, zero
    /// elsewhere): the pyramid, a full-multigrid start, then V-cycles until the change falls
    /// to the tolerance. Returns the finest iterate; `report` gets the iterations, the last
    /// change and the residual.
    fn solve<T: FillValue>(
        &self,
        x0: Vec<T>,
        known0: Vec<bool>,
        scale: f32,
        opts: &HoleFillOptions,
        report: &mut HoleFillReport,
    ) -> Vec<T> {
        let fine = &self.levels[0];
        let g = fine.geometry;
        let s = g.size();
        // Pull the known set and values down the pyramid. Buffers start as zero pages (see
        // `zeroed`): the solver writes only the rows' unknown spans of most of them.
        let active = unknown_spans(fine, &known0);
        let mut states =
            vec![State { known: known0, active, r: zeroed(g.len()), f: Vec::new(), x: x0, halo: Vec::new(), lu: None }];
        for l in 1..self.levels.len() {
            let (known_c, x_c) = self.pull(l, &mut states[l - 1]);
            let n = self.levels[l].geometry.len();
            let (f, r) = (zeroed(n), zeroed(n));
            let active = unknown_spans(&self.levels[l], &known_c);
            states.push(State { known: known_c, active, x: x_c, f, r, halo: Vec::new(), lu: None });
        }

        // Full multigrid start.
        let last = self.levels.len() - 1;
        states[last].lu = Some(CoarseLu::new(&self.levels[last], &states[last].known));
        self.solve_coarsest(&mut states[last]);
        for l in (0..last).rev() {
            let (a, b) = states.split_at_mut(l + 1);
            let (fine, coarse) = (&mut a[l], &mut b[0]);
            self.levels[l + 1].ring.refresh(&mut coarse.x);
            self.prolong(l, &coarse.x, fine, false);
            if l > 0 {
                // `fine.f` is still zero: only a V-cycle of the finer level writes it.
                self.vcycle(l, &mut states);
            }
        }

        // V-cycles on the finest grid.
        let mut prev = zeroed(g.len());
        report.converged = false;
        while report.iterations < opts.max_iterations {
            copy_active(&states[0].active, s, &states[0].x, &mut prev);
            self.vcycle(0, &mut states);
            report.iterations += 1;
            let change = max_change(&states[0].active, s, &prev, &states[0].x);
            report.change = change / scale;
            if report.change <= opts.tolerance {
                report.converged = true;
                break;
            }
        }
        let s0 = &mut states[0];
        fine.ring.refresh(&mut s0.x);
        report.residual = residual(fine, &s0.x, &s0.f, &s0.known, &s0.active, &mut s0.r) / scale;
        std::mem::take(&mut s0.x)
    }

    /// Known mask and values of level `l` from level `l − 1` ("any child known", weighted
    /// average of the known children).
    ///
    /// Reads the iterate of level `l − 1` where it is known (zero elsewhere, as it is before
    /// the solve starts) and refreshes its ghosts.
    fn pull<T: FillValue>(&self, l: usize, fine: &mut State<T>) -> (Vec<bool>, Vec<T>) {
        let (lf, lc) = (&self.levels[l - 1], &self.levels[l]);
        let (gf, gc) = (lf.geometry, lc.geometry);
        let mut ind: Vec<f32> = fine.known.par_iter().map(|&k| if k { 1.0 } else { 0.0 }).collect();
        lf.ring.refresh(&mut ind);
        lf.ring.refresh(&mut fine.x);
        let val = &fine.x;
        let sc = gc.size();
        let mut known = vec![false; gc.len()];
        let mut x = zeroed(gc.len());
        let nested = gf.size() - 2 * MARGIN == 2 * (sc - 2 * MARGIN);
        let sf = gf.size();
        known.par_chunks_mut(sc).zip(x.par_chunks_mut(sc)).with_min_len(PARALLEL_TEXELS / sc + 1).enumerate().for_each(
            |(k, (kr, xr))| {
                let (face, j) = (if k < sc { Face::Front } else { Face::Back }, k % sc);
                let (a, b) = lc.spans[j];
                for i in a..b {
                    if nested {
                        // The coarse texel is the 2×2 block of fine texels 2i − 2, 2i − 1 (as in
                        // the restriction): the bilinear sample at its centre, weights ¼.
                        let p = face as usize * gf.face_len() + (2 * j - 2) * sf + 2 * i - 2;
                        let w = ind[p] + ind[p + 1] + ind[p + sf] + ind[p + sf + 1];
                        if w > 0.0 {
                            kr[i] = true;
                            xr[i] = (val[p] + val[p + 1] + val[p + sf] + val[p + sf + 1]) * (1.0 / w);
                        }
                        continue;
                    }
                    let uv = gc.uv(i, j);
                    let w = sample(&gf, &ind, face, uv);
                    if w > 0.0 {
                        kr[i] = true;
                        xr[i] = sample(&gf, val, face, uv) * (1.0 / w);
                    }
                }
            },
        );
        if !known.iter().any(|&k| k) {
            // The only known texels sit where no coarse texel reads them (at the seam): keep
            // the coarse problem nonsingular with the owned texel nearest to one of them.
            if let Some(p) = fine.known.iter().position(|&k| k) {
                let (f, i, j) = gf.texel(p);
                let d = gf.texel_direction(f, i, j);
                let closeness = |q: usize| {
                    let (fq, iq, jq) = gc.texel(q);
                    gc.texel_direction(fq, iq, jq).dot(d)
                };
                let q = lc
                    .owned_indices()
                    .max_by(|&a, &b| closeness(a).total_cmp(&closeness(b)))
                    .expect("a grid has owned texels");
                known[q] = true;
                x[q] = fine.x[p];
            }
        }
        (known, x)
    }

    /// Level `l` from the (ring-refreshed) values of level `l + 1` at the unknown texels:
    /// added (a correction) or assigned (full multigrid).
    fn prolong<T: FillValue>(&self, l: usize, coarse: &[T], fine: &mut State<T>, add: bool) {
        let (lf, gc) = (&self.levels[l], self.levels[l + 1].geometry);
        let s = lf.geometry.size();
        let (known, active) = (&fine.known, &fine.active);
        let nested = lf.geometry.size() - 2 * MARGIN == 2 * (gc.size() - 2 * MARGIN);
        let sc = gc.size();
        fine.x.par_chunks_mut(s).with_min_len(PARALLEL_TEXELS / s + 1).enumerate().for_each(|(k, row)| {
            let (face, j) = (if k < s { Face::Front } else { Face::Back }, k % s);
            let base = face as usize * gc.face_len();
            let (a, b) = active[k];
            for i in a..b {
                if known[k * s + i] {
                    continue;
                }
                let v = if nested {
                    // Bilinear weights 9/16, 3/16, 3/16, 1/16 toward the coarse neighbours
                    // on the side of the fine texel within its parent.
                    let (ci, cj) = ((i + 2) / 2, (j + 2) / 2);
                    let ni = if i % 2 == 0 { ci - 1 } else { ci + 1 };
                    let nj = if j % 2 == 0 { cj - 1 } else { cj + 1 };
                    let at = |ii: usize, jj: usize| coarse[base + jj * sc + ii];
                    (at(ci, cj) * 9.0 + (at(ni, cj) + at(ci, nj)) * 3.0 + at(ni, nj)) * (1.0 / 16.0)
                } else {
                    sample(&gc, coarse, face, lf.geometry.uv(i, j))
                };
                row[i] = if add { row[i] + v } else { v };
            }
        });
    }

    /// One V(2,2)-cycle on level `l` for `A x = f` with `x` fixed at known texels.
    fn vcycle<T: FillValue>(&self, l: usize, states: &mut [State<T>]) {
        if l + 1 == self.levels.len() {
            self.solve_coarsest(&mut states[l]);
            return;
        }
        let lev = &self.levels[l];
        {
            let st = &mut states[l];
            smooth(lev, &mut st.x, &st.f, &st.known, &st.active, PRE_SWEEPS, &mut st.halo);
            lev.ring.refresh(&mut st.x);
            residual(lev, &st.x, &st.f, &st.known, &st.active, &mut st.r);
            lev.ring.refresh(&mut st.r);
        }
        {
            let (a, b) = states.split_at_mut(l + 1);
            let (fine, coarse) = (&a[l], &mut b[0]);
            let (gf, lc) = (lev.geometry, &self.levels[l + 1]);
            let gc = lc.geometry;
            // A_h e = r is −h²Δe = r; on the coarse grid −H²Δe = (H/h)²·r.
            let ratio = gc.spacing() / gf.spacing();
            let scale = ratio * ratio;
            let s = gc.size();
            let (known, active) = (&coarse.known, &coarse.active);
            let r = &fine.r;
            let nested = gf.size() - 2 * MARGIN == 2 * (gc.size() - 2 * MARGIN);
            let sf = gf.size();
            coarse.f.par_chunks_mut(s).with_min_len(PARALLEL_TEXELS / s + 1).enumerate().for_each(|(k, row)| {
                let (face, j) = (if k < s { Face::Front } else { Face::Back }, k % s);
                // Only unknown texels' right-hand sides are read.
                let (a, b) = active[k];
                for i in a..b {
                    if known[k * s + i] {
                        continue;
                    }
                    row[i] = if nested {
                        // The coarse texel is the 2×2 block of fine texels 2i − 2, 2i − 1.
                        let p = face as usize * gf.face_len() + (2 * j - 2) * sf + 2 * i - 2;
                        (r[p] + r[p + 1] + r[p + sf] + r[p + sf + 1]) * (0.25 * scale)
                    } else {
                        // The mean of four lookups a quarter of a coarse texel off its centre:
                        // about the 2×2 block average of the nested case. One lookup at the
                        // centre (injection) made the V-cycles diverge on some sizes.
                        let c = gc.uv(i, j);
                        let q = 0.25 * gc.spacing();
                        let taps = [Vec2::new(-q, -q), Vec2::new(q, -q), Vec2::new(-q, q), Vec2::new(q, q)];
                        taps.iter().fold(T::default(), |acc, &d| acc + sample(&gf, r, face, c + d)) * (0.25 * scale)
                    };
                }
            });
            coarse.x.iter_mut().for_each(|v| *v = T::default());
        }
        self.vcycle(l + 1, states);
        let (a, b) = states.split_at_mut(l + 1);
        let (fine, coarse) = (&mut a[l], &mut b[0]);
        self.levels[l + 1].ring.refresh(&mut coarse.x);
        self.prolong(l, &coarse.x, fine, true);
        smooth(lev, &mut fine.x, &fine.f, &fine.known, &fine.active, POST_SWEEPS, &mut fine.halo);
    }

    /// Exact solve on the coarsest grid: one correction `x_U += A_UU⁻¹ r_U` with the
    /// factored system (exact up to rounding for the iterate's current known values).
    fn solve_coarsest<T: FillValue>(&self, st: &mut State<T>) {
        let lev = &self.levels[self.levels.len() - 1];
        lev.ring.refresh(&mut st.x);
        residual(lev, &st.x, &st.f, &st.known, &st.active, &mut st.r);
        let lu = st.lu.as_ref().expect("the coarsest grid's system is factored before solving");
        lu.correct(&st.r, &mut st.x);
    }
}

/// The unknown rows of the coarsest grid's system (module documentation, ghosts substituted,
/// known texels moved to the right-hand side), LU-factored with partial pivoting in f64.
/// The grid's disk spans fewer than [`COARSEST_DISK`] texels: at most a few hundred unknowns.
#[derive(Debug, Clone)]
struct CoarseLu {
    unknowns: Vec<usize>,
    /// Row-major `n × n`: `U` on and above the diagonal, unit-lower `L` below.
    lu: Vec<f64>,
    /// Row of the permuted system taken from each original row.
    perm: Vec<usize>,
}

impl CoarseLu {
    fn new(lev: &Level, known: &[bool]) -> CoarseLu {
        let g = lev.geometry;
        let s = g.size();
        let unknowns: Vec<usize> = lev.owned_indices().filter(|&p| !known[p]).collect();
        let n = unknowns.len();
        let mut col = vec![usize::MAX; g.len()];
        for (c, &p) in unknowns.iter().enumerate() {
            col[p] = c;
        }
        let mut ghost = vec![usize::MAX; g.len()];
        for (k, &t) in lev.ring.ghosts.iter().enumerate() {
            ghost[t as usize] = k;
        }
        let mut a = vec![0.0f64; n * n];
        for (r, &p) in unknowns.iter().enumerate() {
            a[r * n + r] += 4.0;
            for q in [p - 1, p + 1, p - s, p + s] {
                if ghost[q] == usize::MAX {
                    if col[q] != usize::MAX {
                        a[r * n + col[q]] -= 1.0;
                    }
                } else {
                    let k = ghost[q];
                    let e = &lev.ring.entries[lev.ring.starts[k] as usize..lev.ring.starts[k + 1] as usize];
                    for &(t, w) in e {
                        if col[t as usize] != usize::MAX {
                            a[r * n + col[t as usize]] -= w as f64;
                        }
                    }
                }
            }
        }
        let mut perm: Vec<usize> = (0..n).collect();
        for c in 0..n {
            let piv = (c..n).max_by(|&x, &y| a[x * n + c].abs().total_cmp(&a[y * n + c].abs())).unwrap_or(c);
            if piv != c {
                for k in 0..n {
                    a.swap(c * n + k, piv * n + k);
                }
                perm.swap(c, piv);
            }
            let d = a[c * n + c];
            if d == 0.0 {
                continue; // cannot happen for an M-matrix; keeps the factorization finite
            }
            for r in c + 1..n {
                let f = a[r * n + c] / d;
                if f != 0.0 {
                    a[r * n + c] = f;
                    for k in c + 1..n {
                        a[r * n + k] -= f * a[c * n + k];
                    }
                }
            }
        }
        CoarseLu { unknowns, lu: a, perm }
    }

    /// `x_U += A_UU⁻¹ r_U`.
    fn correct<T: FillValue>(&self, r: &[T], x: &mut [T]) {
        let n = self.unknowns.len();
        let mut y: Vec<T> = self.perm.iter().map(|&k| r[self.unknowns[k]]).collect();
        for i in 0..n {
            let row = &self.lu[i * n..i * n + i];
            y[i] = y[..i].iter().zip(row).fold(y[i], |acc, (&yj, &l)| acc + yj * -(l as f32));
        }
        for i in (0..n).rev() {
            let row = &self.lu[i * n + i + 1..(i + 1) * n];
            let acc = y[i + 1..].iter().zip(row).fold(y[i], |acc, (&yj, &u)| acc + yj * -(u as f32));
            let d = self.lu[i * n + i];
            y[i] = if d == 0.0 { T::default() } else { acc * (1.0 / d) as f32 };
        }
        for (k, &p) in self.unknowns.iter().enumerate() {
            x[p] = x[p] + y[k];
        }
    }
}

/// Bilinear lookup of `data` (a map of geometry `g`) at `uv` on `face`: the texels and
/// weights of [`MapGeometry::bilinear`], with the floor taken by a cast of the clamped
/// coordinate (the same values, without a library call per lookup).
#[inline]
fn sample<T: Texel>(g: &MapGeometry, data: &[T], face: Face, uv: Vec2) -> T {
    let t = g.texel_coords(uv);
    let s = g.size();
    let max = (s - 2) as f32;
    let (tx, ty) = (t.x.clamp(0.0, max + 1.0), t.y.clamp(0.0, max + 1.0));
    let (x0, y0) = ((tx as usize).min(s - 2), (ty as usize).min(s - 2));
    let fx = (t.x - x0 as f32).clamp(0.0, 1.0);
    let fy = (t.y - y0 as f32).clamp(0.0, 1.0);
    let p = g.index(face, x0, y0);
    data[p] * ((1.0 - fx) * (1.0 - fy))
        + data[p + 1] * (fx * (1.0 - fy))
        + data[p + s] * ((1.0 - fx) * fy)
        + data[p + s + 1] * (fx * fy)
}

/// A buffer of `n` zero texels, allocated as zero pages: the system provides them on first
/// write, so parts of a buffer never written cost nothing.
fn zeroed<T: FillValue>(n: usize) -> Vec<T> {
    bytemuck::allocation::zeroed_vec(n)
}

/// Moves the texels out of `map`, leaving a placeholder of the smallest size until they are
/// put back with [`SphereMap::from_texels`].
fn take_texels<T: Texel>(map: &mut SphereMap<T>) -> Vec<T> {
    let placeholder = SphereMap::new(MapGeometry::new(MIN_SIZE).expect("the smallest map size is valid"));
    std::mem::replace(map, placeholder).into_texels()
}

/// Per row of both faces of `lev`, the span from the first to the last unknown owned texel
/// (see [`State::active`]).
fn unknown_spans(lev: &Level, known: &[bool]) -> Vec<(usize, usize)> {
    let s = lev.geometry.size();
    (0..2 * s)
        .into_par_iter()
        .with_min_len(PARALLEL_TEXELS / s + 1)
        .map(|k| {
            let (a, b) = lev.spans[k % s];
            let row = &known[k * s..(k + 1) * s];
            match ((a..b).find(|&i| !row[i]), (a..b).rev().find(|&i| !row[i])) {
                (Some(first), Some(last)) => (first, last + 1),
                _ => (0, 0),
            }
        })
        .collect()
}

/// Copies the texels of the unknown spans `active` (rows of `s` texels) from `src` to `dst`.
fn copy_active<T: Texel>(active: &[(usize, usize)], s: usize, src: &[T], dst: &mut [T]) {
    dst.par_chunks_mut(s).with_min_len(PARALLEL_TEXELS / s + 1).zip(src.par_chunks(s)).enumerate().for_each(
        |(k, (d, v))| {
            let (a, b) = active[k];
            d[a..b].copy_from_slice(&v[a..b]);
        },
    );
}

/// Largest change of a component between `a` and `b` over the unknown spans `active`
/// (nothing else changes).
fn max_change<T: FillValue>(active: &[(usize, usize)], s: usize, a: &[T], b: &[T]) -> f32 {
    a.par_chunks(s)
        .with_min_len(PARALLEL_TEXELS / s + 1)
        .zip(b.par_chunks(s))
        .enumerate()
        .map(|(k, (a, b))| {
            let (lo, hi) = active[k];
            a[lo..hi].iter().zip(&b[lo..hi]).fold(0.0f32, |m, (&x, &y)| m.max((y + x * -1.0).max_abs()))
        })
        .reduce(|| 0.0, f32::max)
}

/// `sweeps` red-black Gauss–Seidel sweeps of `4x_p − Σ x_q = f_p` at unknown owned texels
/// (`f` empty means zero), ghosts next to the disks refreshed before every colour.
///
/// A colour's update reads only texels of the other colour and ghosts, which the sweep does
/// not write, so its rows are independent: each face is cut into bands of rows (fixed by the
/// grid size) swept in parallel, every band reading copies of the rows just outside it
/// (`halo`, reused scratch). The result is the same for any order of the rows, hence for any
/// number of threads.
fn smooth<T: FillValue>(
    lev: &Level,
    x: &mut [T],
    f: &[T],
    known: &[bool],
    active: &[(usize, usize)],
    sweeps: usize,
    halo: &mut Vec<T>,
) {
    let s = lev.geometry.size();
    let n = lev.geometry.face_len();
    let parallel = n >= PARALLEL_TEXELS;
    let band = if parallel { PARALLEL_TEXELS.div_ceil(s).max(2) } else { s };
    let bands = s.div_ceil(band);
    halo.resize(2 * bands * 2 * s, T::default());
    for _ in 0..sweeps {
        for colour in 0..2 {
            lev.ring.refresh(x);
            // Copies of the rows above and below every band of both faces.
            let shared = &*x;
            halo.par_chunks_mut(2 * s).with_min_len(if parallel { 1 } else { usize::MAX }).enumerate().for_each(
                |(k, h)| {
                    let (face, b) = (k / bands, k % bands);
                    let (above, below) = h.split_at_mut(s);
                    let base = face * n;
                    if b > 0 {
                        let r = b * band - 1;
                        above.copy_from_slice(&shared[base + r * s..base + (r + 1) * s]);
                    }
                    let r = (b + 1) * band;
                    if r < s {
                        below.copy_from_slice(&shared[base + r * s..base + (r + 1) * s]);
                    }
                },
            );
            let halo = &halo[..];
            let task = |(k, rows): (usize, &mut [T])| {
                let (face, b) = (k / bands, k % bands);
                let start = face * n + b * band * s;
                let fr = if f.is_empty() { f } else { &f[start..start + rows.len()] };
                let h = &halo[k * 2 * s..(k + 1) * 2 * s];
                let kr = &known[start..start + rows.len()];
                sweep_band(rows, fr, kr, b * band, &active[face * s + b * band..], s, colour, h);
            };
            let (front, back) = x.split_at_mut(n);
            if parallel {
                front
                    .par_chunks_mut(band * s)
                    .enumerate()
                    .chain(back.par_chunks_mut(band * s).enumerate().map(|(b, r)| (bands + b, r)))
                    .for_each(task);
            } else {
                front.chunks_mut(band * s).enumerate().for_each(task);
                back.chunks_mut(band * s).enumerate().map(|(b, r)| (bands + b, r)).for_each(task);
            }
        }
    }
}

/// One colour of a Gauss–Seidel sweep over a band of rows of one face: `x` the band's rows,
/// `f` and `known` the same rows (`f` empty means zero), `row0` the face row of the band's
/// first row, `spans` (the rows' unknown spans) starting there, `halo` the row above the band then the row below it (each read only where
/// the band's first or last row has an owned texel).
#[allow(clippy::too_many_arguments)] // the band's slices and where it sits in the face
fn sweep_band<T: FillValue>(
    x: &mut [T],
    f: &[T],
    known: &[bool],
    row0: usize,
    spans: &[(usize, usize)],
    s: usize,
    colour: usize,
    halo: &[T],
) {
    let rows = x.len() / s;
    let (halo_above, halo_below) = halo.split_at(s);
    for (r, &(a, b)) in spans.iter().enumerate().take(rows) {
        if a == b {
            continue;
        }
        let (before, rest) = x.split_at_mut(r * s);
        let (row, after) = rest.split_at_mut(s);
        let above = if r == 0 { halo_above } else { &before[(r - 1) * s..] };
        let below = if r + 1 == rows { halo_below } else { &after[..s] };
        let (kr, fr) = (&known[r * s..(r + 1) * s], if f.is_empty() { f } else { &f[r * s..(r + 1) * s] });
        let start = a + (a + row0 + r + colour) % 2;
        for i in (start..b).step_by(2) {
            if kr[i] {
                continue;
            }
            let sum = row[i - 1] + row[i + 1] + above[i] + below[i];
            let sum = if fr.is_empty() { sum } else { sum + fr[i] };
            row[i] = sum * 0.25;
        }
    }
}

/// `r = f − A x` at unknown owned texels (ghosts of `x` next to the disks must be current);
/// returns `max |r|`. `r` is written only within the rows' unknown spans (`active`), zero
/// at the known texels there: it must be zero elsewhere on entry, and stays so.
fn residual<T: FillValue>(
    lev: &Level,
    x: &[T],
    f: &[T],
    known: &[bool],
    active: &[(usize, usize)],
    r: &mut [T],
) -> f32 {
    let s = lev.geometry.size();
    r.par_chunks_mut(s)
        .with_min_len(PARALLEL_TEXELS / s + 1)
        .enumerate()
        .map(|(k, row)| {
            let (a, b) = active[k];
            let mut m = 0.0f32;
            for (i, out) in row.iter_mut().enumerate().take(b).skip(a) {
                let p = k * s + i;
                if known[p] {
                    *out = T::default();
                    continue;
                }
                let fp = if f.is_empty() { T::default() } else { f[p] };
                let v = T::stencil_residual(fp, [x[p - 1], x[p + 1], x[p - s], x[p + s]], x[p]);
                *out = v;
                m = m.max(v.max_abs());
            }
            m
        })
        .reduce(|| 0.0, f32::max)
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // index loops mirror the math of the reference solves
mod tests {
    use super::*;

    fn owned(g: &MapGeometry, p: usize) -> bool {
        let (_, i, j) = g.texel(p);
        g.is_owned(i, j)
    }

    fn direction(g: &MapGeometry, p: usize) -> Vec3 {
        let (f, i, j) = g.texel(p);
        g.texel_direction(f, i, j)
    }

    #[test]
    fn a_cap_hole_converges_within_its_boundary_values_at_any_size() {
        // A hole covering most of the back face, on sizes whose pyramids nest and sizes whose
        // disks go odd (264: 260 → 130 → 65 → 33 → 17 → 9). Restricting the residual by one
        // lookup at each coarse texel's centre made the latter diverge (values of 1e22 after
        // 50 V-cycles at 264 and 328 texels); the four-lookup mean converges in 2–3.
        for size in [64, 100, 130, 200, 256, 264, 300, 328, 330, 512] {
            let (mut map, known) = problem(size, |d| d.z > -0.3, |d| 0.2 + 0.6 * d.y.max(0.0));
            let r = fill_holes(&mut map, &known, &HoleFillOptions::default())
                .unwrap_or_else(|e| panic!("size {size}: {e}"));
            assert!(r.converged && r.iterations <= 5, "size {size}: {r:?}");
            let g = *map.geometry();
            let (lo, hi) = (0..g.len())
                .filter(|&p| owned(&g, p))
                .map(|p| map.texels()[p])
                .fold((1f32, 0f32), |(lo, hi), v| (lo.min(v), hi.max(v)));
            assert!(
                lo >= 0.199 && hi <= 0.801,
                "size {size}: filled values span [{lo}, {hi}], outside the known [0.2, 0.8]"
            );
        }
    }

    /// A scalar map whose known texels hold `value(d)` where `is_known(d)`.
    fn problem(
        size: usize,
        is_known: impl Fn(Vec3) -> bool,
        value: impl Fn(Vec3) -> f32,
    ) -> (SphereMap<f32>, Vec<bool>) {
        let g = MapGeometry::new(size).unwrap();
        let mut m = SphereMap::<f32>::new(g);
        let mut known = vec![false; g.len()];
        for p in 0..g.len() {
            let d = direction(&g, p);
            if owned(&g, p) && is_known(d) {
                known[p] = true;
                m.texels_mut()[p] = value(d);
            } else {
                m.texels_mut()[p] = f32::NAN; // must be ignored
            }
        }
        (m, known)
    }

    /// The discrete system of the module documentation, assembled densely and solved by
    /// Gaussian elimination with partial pivoting in f64.
    fn direct_solve(m: &SphereMap<f32>, known: &[bool]) -> Vec<f64> {
        let g = *m.geometry();
        let table = GhostTable::new(&g);
        let mut ghost_of = vec![usize::MAX; g.len()];
        for k in 0..table.len() {
            ghost_of[table.ghost(k)] = k;
        }
        let unknowns: Vec<usize> = (0..g.len()).filter(|&p| owned(&g, p) && !known[p]).collect();
        let mut col = vec![usize::MAX; g.len()];
        for (c, &p) in unknowns.iter().enumerate() {
            col[p] = c;
        }
        let n = unknowns.len();
        let mut a = vec![vec![0.0f64; n + 1]; n];
        let s = g.size();
        for (r, &p) in unknowns.iter().enumerate() {
            a[r][r] += 4.0;
            for q in [p - 1, p + 1, p - s, p + s] {
                let terms: Vec<(usize, f64)> = if owned(&g, q) {
                    vec![(q, 1.0)]
                } else {
                    table.weights(ghost_of[q]).iter().map(|&(k, w)| (k as usize, w as f64)).collect()
                };
                for (k, w) in terms {
                    if known[k] {
                        a[r][n] += w * m.texels()[k] as f64;
                    } else {
                        a[r][col[k]] -= w;
                    }
                }
            }
        }
        for c in 0..n {
            let piv = (c..n).max_by(|&x, &y| a[x][c].abs().total_cmp(&a[y][c].abs())).unwrap();
            a.swap(c, piv);
            for r in c + 1..n {
                let f = a[r][c] / a[c][c];
                if f != 0.0 {
                    for k in c..=n {
                        a[r][k] -= f * a[c][k];
                    }
                }
            }
        }
        let mut x = vec![0.0; n];
        for c in (0..n).rev() {
            let s: f64 = (c + 1..n).map(|k| a[c][k] * x[k]).sum();
            x[c] = (a[c][n] - s) / a[c][c];
        }
        let mut full: Vec<f64> = m.texels().iter().map(|&v| v as f64).collect();
        for (c, &p) in unknowns.iter().enumerate() {
            full[p] = x[c];
        }
        full
    }

    fn tight() -> HoleFillOptions {
        HoleFillOptions { tolerance: 1e-7, max_iterations: 200 }
    }

    #[test]
    fn matches_a_direct_solve_of_the_discrete_system() {
        let value = |d: Vec3| (3.0 * d.x).sin() + d.y * d.z - 0.5 * d.z;
        for (size, is_known) in [
            (20, Box::new(|d: Vec3| d.z > 0.2 || d.x > 0.8) as Box<dyn Fn(Vec3) -> bool>),
            (24, Box::new(|d: Vec3| d.z > 0.5 && d.y > -0.3)),
            (21, Box::new(|d: Vec3| (d.x - 0.3).abs() < 0.25 || d.z < -0.9)),
        ] {
            let (mut m, known) = problem(size, is_known, value);
            let exact = direct_solve(&m, &known);
            let report = fill_holes(&mut m, &known, &tight()).unwrap();
            assert!(report.converged, "{size}: {report:?}");
            let worst = (0..exact.len())
                .filter(|&p| owned(m.geometry(), p))
                .map(|p| (m.texels()[p] as f64 - exact[p]).abs())
                .fold(0.0, f64::max);
            assert!(worst < 2e-5, "size {size}: worst {worst}, {report:?}");
        }
    }

    #[test]
    fn filled_values_obey_the_maximum_principle() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 40) as f32 / (1u64 << 24) as f32
        };
        let g = MapGeometry::new(96).unwrap();
        let mut m = SphereMap::<Vec3>::new(g);
        let mut known = vec![false; g.len()];
        for p in 0..g.len() {
            let d = direction(&g, p);
            if owned(&g, p) && (d.z > 0.6 || (d.x > 0.7 && d.y > 0.0)) {
                known[p] = true;
                m.texels_mut()[p] = Vec3::new(rnd() * 3.0 - 1.0, rnd(), 10.0 * rnd());
            }
        }
        let (lo, hi) = (0..g.len())
            .filter(|&p| known[p])
            .fold((Vec3::MAX, Vec3::MIN), |(lo, hi), p| (lo.min(m.texels()[p]), hi.max(m.texels()[p])));
        let report = fill_holes(&mut m, &known, &HoleFillOptions::default()).unwrap();
        assert!(report.converged, "{report:?}");
        for (p, &v) in m.texels().iter().enumerate() {
            assert!(v.is_finite(), "texel {p}");
            assert!(v.cmpge(lo - 1e-5).all() && v.cmple(hi + 1e-5).all(), "texel {p}: {v} not in [{lo}, {hi}]");
        }
    }

    /// Largest difference between 4-neighbours of owned texels, relative to the value range.
    fn roughness(m: &SphereMap<f32>) -> f32 {
        let g = *m.geometry();
        let s = g.size();
        let t = m.texels();
        (0..g.len())
            .filter(|&p| owned(&g, p))
            .map(|p| [p + 1, p + s].iter().map(|&q| (t[q] - t[p]).abs()).fold(0.0f32, f32::max))
            .fold(0.0, f32::max)
    }

    #[test]
    fn large_holes_and_small_objects_stay_finite_and_smooth() {
        // A cap of about 5 % of the directions, and a cluster of a few texels: values vary
        // inside, the rest of the sphere is one hole.
        for (size, cos_cap) in [(128usize, 0.9f32), (128, 0.995), (128, 0.999)] {
            let axis = Vec3::new(0.3, -0.2, 0.93).normalize();
            let (mut m, known) = problem(size, |d| d.dot(axis) > cos_cap, |d| 1.0 + 4.0 * d.x);
            let n_known = known.iter().filter(|&&k| k).count();
            assert!(n_known > 0);
            let report = fill_holes(&mut m, &known, &HoleFillOptions::default()).unwrap();
            assert!(report.converged && report.unknowns as f32 > 0.9 * m.geometry().len() as f32 * 0.75);
            let (lo, hi) = (0..known.len())
                .filter(|&p| known[p])
                .fold((f32::MAX, f32::MIN), |(a, b), p| (a.min(m.texels()[p]), b.max(m.texels()[p])));
            assert!(m.texels().iter().all(|v| v.is_finite() && *v >= lo - 1e-4 && *v <= hi + 1e-4));
            // Harmonic away from a small cap: the variation within the cap decays with the
            // distance from it (its dipole part like cap radius / distance in the plane).
            let far: Vec<f32> = (0..known.len())
                .filter(|&p| direction(m.geometry(), p).dot(axis) < -0.5)
                .map(|p| m.texels()[p])
                .collect();
            let spread = far.iter().fold(f32::MIN, |a, &b| a.max(b)) - far.iter().fold(f32::MAX, |a, &b| a.min(b));
            assert!(spread < 0.2 * (hi - lo) + 1e-6, "size {size}: spread {spread} of {}", hi - lo);
            assert!(roughness(&m) <= (hi - lo) + 1e-6);
        }
    }

    #[test]
    fn one_known_texel_gives_a_constant_map() {
        let g = MapGeometry::new(64).unwrap();
        for p in [g.index(Face::Front, 32, 32), g.index(Face::Back, 10, 40), g.index(Face::Back, MARGIN, 32)] {
            assert!(owned(&g, p));
            let mut m = SphereMap::<Vec2>::new(g);
            let mut known = vec![false; g.len()];
            known[p] = true;
            m.texels_mut()[p] = Vec2::new(3.5, -120.0);
            let report = fill_holes(&mut m, &known, &HoleFillOptions::default()).unwrap();
            assert!(report.converged, "{report:?}");
            for v in m.texels() {
                assert!((*v - Vec2::new(3.5, -120.0)).abs().max_element() < 1e-3 * 120.0, "{v}");
            }
        }
    }

    #[test]
    fn the_solution_is_continuous_across_the_seam() {
        // Known: a band around the front pole and one around the back pole; the hole
        // contains the whole seam, where the solution varies with the azimuth.
        let (mut m, known) = problem(128, |d| d.z.abs() > 0.7, |d| if d.z > 0.0 { 2.0 * d.x } else { d.y + 1.0 });
        fill_holes(&mut m, &known, &tight()).unwrap();
        let g = *m.geometry();
        let mut worst = 0.0f32;
        for k in 0..720 {
            let phi = (k as f32 * 0.5).to_radians();
            let uv = Vec2::new(phi.cos(), phi.sin());
            worst = worst.max((m.sample_face(Face::Front, uv) - m.sample_face(Face::Back, uv)).abs());
        }
        // The solution's gradient is O(1) per radian; the faces may disagree by O(h).
        assert!(worst < 2.0 * g.spacing(), "worst {worst}, h {}", g.spacing());
        assert!(roughness(&m) < 6.0 * g.spacing());
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        // 72: every grid below the parallel threshold; 200: the finest grids in bands.
        for size in [72, 200] {
            let (m0, known) = problem(size, |d| d.z > 0.4 || d.x < -0.9, |d| d.x * d.y + 0.3);
            let run = |threads: usize| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                let mut m = m0.clone();
                let report = pool.install(|| fill_holes(&mut m, &known, &HoleFillOptions::default()).unwrap());
                (m.texels().iter().map(|v| v.to_bits()).collect::<Vec<u32>>(), report)
            };
            let one = run(1);
            assert!(one.1.converged, "size {size}: {:?}", one.1);
            assert!(one == run(2), "size {size}: 1 and 2 threads differ");
            assert!(one == run(3), "size {size}: 1 and 3 threads differ");
        }
    }

    #[test]
    fn the_banded_smoother_is_plain_red_black_gauss_seidel() {
        // Reference: the sweeps written out over whole faces in raster order.
        let mut rng = crate::core::test_rng::Rng(0x2545_f491_4f6c_dd1d);
        let mut rnd = move || rng.unit();
        for size in [40, 200, 333] {
            let g = MapGeometry::new(size).unwrap();
            let lev = Level::new(g, &GhostTable::new(&g));
            let s = g.size();
            let known: Vec<bool> = (0..g.len()).map(|_| rnd() < 0.3).collect();
            let x0: Vec<Vec3> = (0..g.len()).map(|_| Vec3::new(rnd(), rnd() - 0.5, 3.0 * rnd())).collect();
            let f: Vec<Vec3> = (0..g.len()).map(|_| Vec3::new(rnd(), rnd(), rnd()) * 0.01).collect();
            for rhs in [&f[..], &[]] {
                let mut expect = x0.clone();
                for _ in 0..3 {
                    for colour in 0..2 {
                        lev.ring.refresh(&mut expect);
                        for face in Face::BOTH {
                            for j in 0..s {
                                let (a, b) = lev.spans[j];
                                for i in a..b {
                                    let p = g.index(face, i, j);
                                    if (i + j) % 2 != colour || known[p] {
                                        continue;
                                    }
                                    let e = &expect;
                                    let sum = e[p - 1] + e[p + 1] + e[p - s] + e[p + s];
                                    let sum = if rhs.is_empty() { sum } else { sum + rhs[p] };
                                    expect[p] = sum * 0.25;
                                }
                            }
                        }
                    }
                }
                let mut x = x0.clone();
                let mut halo = Vec::new();
                smooth(&lev, &mut x, rhs, &known, &unknown_spans(&lev, &known), 3, &mut halo);
                let bits = |v: &[Vec3]| v.iter().flat_map(|t| t.to_array().map(f32::to_bits)).collect::<Vec<u32>>();
                assert!(bits(&x) == bits(&expect), "size {size}, rhs {}", rhs.len());
            }
        }
    }

    #[test]
    fn converges_in_few_cycles_at_every_size() {
        for size in [16, 33, 64, 130, 256] {
            let (mut m, known) = problem(size, |d| d.z > 0.3 && d.x > -0.5, |d| (4.0 * d.y).cos());
            let report = fill_holes(&mut m, &known, &HoleFillOptions { tolerance: 1e-5, max_iterations: 50 }).unwrap();
            assert!(report.converged && report.iterations <= 15, "size {size}: {report:?}");
        }
    }

    #[test]
    fn bad_inputs_are_refused() {
        let g = MapGeometry::new(32).unwrap();
        let mut m = SphereMap::<Vec3>::new(g);
        let opts = HoleFillOptions::default();
        assert!(fill_holes(&mut m, &vec![false; g.len()], &opts).is_err());
        assert!(fill_holes(&mut m, &[true; 5], &opts).is_err());
        let mut known = vec![false; g.len()];
        let p = g.index(Face::Front, 16, 16);
        known[p] = true;
        m.texels_mut()[p] = Vec3::new(f32::NAN, 0.0, 0.0);
        assert!(fill_holes(&mut m, &known, &opts).is_err());
        // Known ghosts are ignored; an all-zero map stays zero.
        let mut z = SphereMap::<f32>::new(g);
        let mut known = vec![false; g.len()];
        known[p] = true;
        known[0] = true;
        let report = fill_holes(&mut z, &known, &opts).unwrap();
        assert!(report.converged && z.texels().iter().all(|&v| v == 0.0));
    }
}
