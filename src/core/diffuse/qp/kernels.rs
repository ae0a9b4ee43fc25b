//! The streaming passes over all N rows of an [`EnvelopeRows`] source, in fixed chunks of
//! [`CHUNK_ROWS`] reduced in chunk order: the Gram pass (`AᵀA`, `Aᵀb`, candidate rows) and
//! the violation scan. Both work on [`Block`]s of [`BLOCK`] rows (see the parent module's
//! docs on accumulation and determinism).

use super::quadratic::{residual_lanes, residuals32_block, MomentSums, QBlock, QBlock32, Quadratic, MONOMIALS};
use super::rows::{Block, EnvelopeRows};
use super::{BLOCK, CHUNK_ROWS, MAX_TARGETS, MAX_UNKNOWNS, NO_CELL};
use crate::core::error::{Error, Result};
use rayon::prelude::*;

/// Blocks per candidate group: the Gram pass proposes, per target, the row with the largest
/// target of every `WINNER_BLOCKS · BLOCK` consecutive rows (then the best per cell).
const WINNER_BLOCKS: usize = 4;

/// Normal equations of a row source: `AᵀA` (k×k, full), `Aᵀb_t`, and candidate rows.
pub(super) struct Normal {
    pub(super) gram: Vec<f64>,
    pub(super) atb: Vec<Vec<f64>>,
    pub(super) bmax: Vec<f64>,
    /// Per target: candidate rows, ascending.
    pub(super) candidates: Vec<Vec<u32>>,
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

/// Per-chunk candidate tracking: per target, the largest target of each group of
/// [`WINNER_BLOCKS`] blocks becomes a winner of its cell.
struct Groups {
    best: [(f64, usize); MAX_TARGETS],
}

impl Groups {
    fn new() -> Self {
        Groups { best: [(f64::NEG_INFINITY, 0); MAX_TARGETS] }
    }

    /// Max |b| and the group's best row of block `start..start + len`, for `nt` targets.
    /// The block's largest target is found in lanes; its row is looked up only when it beats
    /// the group's best (the earliest row on ties, as a sequential scan would pick).
    #[inline(always)]
    fn block(&mut self, targets: &[[f64; BLOCK]], nt: usize, start: usize, len: usize, bmax: &mut [f64; MAX_TARGETS]) {
        self.block_with(pulp::Scalar::new(), targets, nt, start, len, bmax);
    }

    /// [`Self::block`] with the vector unit `simd` (full blocks use its registers).
    #[inline(always)]
    fn block_with<S: pulp::Simd>(
        &mut self,
        simd: S,
        targets: &[[f64; BLOCK]],
        nt: usize,
        start: usize,
        len: usize,
        bmax: &mut [f64; MAX_TARGETS],
    ) {
        for t in 0..nt {
            let (top, babs) = if S::F64_LANES >= 4 && len == BLOCK {
                let v = S::as_simd_f64s(&targets[t]).0;
                let (mut mx, mut ma) = (simd.splat_f64s(f64::NEG_INFINITY), simd.splat_f64s(0.0));
                for &x in v {
                    mx = simd.max_f64s(mx, x);
                    ma = simd.max_f64s(ma, simd.abs_f64s(x));
                }
                (simd.reduce_max_f64s(mx), simd.reduce_max_f64s(ma))
            } else {
                let tg = &targets[t][..len];
                let (mut mx, mut mabs) = ([f64::NEG_INFINITY; 8], [0.0f64; 8]);
                let mut chunks = tg.chunks_exact(8);
                for c in &mut chunks {
                    for l in 0..8 {
                        mx[l] = if c[l] > mx[l] { c[l] } else { mx[l] };
                        let a = c[l].abs();
                        mabs[l] = if a > mabs[l] { a } else { mabs[l] };
                    }
                }
                for (l, &v) in chunks.remainder().iter().enumerate() {
                    mx[l] = if v > mx[l] { v } else { mx[l] };
                    mabs[l] = if v.abs() > mabs[l] { v.abs() } else { mabs[l] };
                }
                (
                    mx.iter().fold(f64::NEG_INFINITY, |m, &v| if v > m { v } else { m }),
                    mabs.iter().fold(0.0, |m, &v| if v > m { v } else { m }),
                )
            };
            if babs > bmax[t] {
                bmax[t] = babs;
            }
            // Strictly greater: on ties the earlier row stays.
            if top > self.best[t].0 {
                // The first row holding `top`: the 8-row group first (its compares vectorise),
                // then the row within it.
                let tg = &targets[t][..len];
                let group = tg.chunks(8).position(|c| c.iter().fold(false, |hit, &v| hit | (v == top)));
                if let Some(r) = group.and_then(|k| tg[k * 8..].iter().position(|&v| v == top).map(|r| k * 8 + r)) {
                    self.best[t] = (top, start + r);
                }
            }
        }
    }

    /// Ends a group (after its last block, and at the end of a chunk).
    fn flush<R: EnvelopeRows>(&mut self, rows: &R, nt: usize, out: &mut Vec<(u32, u8, f64, u32)>) {
        for (t, g) in self.best.iter_mut().enumerate().take(nt) {
            if g.0 > f64::NEG_INFINITY {
                let cell = rows.cell(g.1);
                if cell != NO_CELL {
                    out.push((cell, t as u8, g.0, g.1 as u32));
                }
            }
            *g = (f64::NEG_INFINITY, 0);
        }
    }

    fn after_block<R: EnvelopeRows>(&mut self, rows: &R, nt: usize, start: usize, out: &mut Vec<(u32, u8, f64, u32)>) {
        if (start / BLOCK) % WINNER_BLOCKS == WINNER_BLOCKS - 1 {
            self.flush(rows, nt, out);
        }
    }
}

fn empty_sums() -> ChunkSums {
    ChunkSums {
        gram: [0.0; MAX_UNKNOWNS * (MAX_UNKNOWNS + 1) / 2],
        atb: [[0.0; MAX_UNKNOWNS]; MAX_TARGETS],
        bsum: [0.0; MAX_TARGETS],
        bmax: [0.0; MAX_TARGETS],
        winners: Vec::new(),
    }
}

/// Moments, target moments and candidates of one chunk of a quadratic source, with the
/// vector unit `simd` (see [`Vector`]).
#[inline(always)]
fn quadratic_chunk<R: EnvelopeRows, S: pulp::Simd>(
    simd: S,
    rows: &R,
    q: &Quadratic<'_>,
    chunk: usize,
    block: &mut QBlock,
) -> ChunkSums {
    let (nt, n) = (3, q.rows());
    let mut s = empty_sums();
    let mut groups = Groups::new();
    let end = ((chunk + 1) * CHUNK_ROWS).min(n);
    let mut start = chunk * CHUNK_ROWS;
    let mut tmom = [[0.0f64; MONOMIALS]; 3];
    let mut sums = MomentSums::new(simd);
    while start < end {
        let len = BLOCK.min(end - start);
        block.load(q, start, len);
        sums.add(simd, block);
        groups.block_with(simd, &block.b, nt, start, len, &mut s.bmax);
        groups.after_block(rows, nt, start, &mut s.winners);
        start += len;
    }
    groups.flush(rows, nt, &mut s.winners);
    sums.finish(simd, &mut s.gram, &mut tmom);
    dedup_winners(&mut s.winners);
    for t in 0..nt {
        s.atb[t][..MONOMIALS].copy_from_slice(&tmom[t]);
        s.bsum[t] = tmom[t][0];
    }
    s
}

/// Runs a streaming kernel compiled for the widest vector unit this CPU has (AVX-512 or
/// AVX2 with FMA on x86-64, found at run time), else for the baseline instruction set.
///
/// [`pulp::Arch::dispatch`] compiles the kernel once per instruction set and runs the one
/// the CPU supports. A kernel's result depends on the instruction set chosen (the lane
/// order of its sums, one rounding instead of two in fused products) but, for a given CPU,
/// not on the thread count: the passes stay deterministic.
pub(super) trait Vector {
    type Output;
    fn run<S: pulp::Simd>(self, simd: S) -> Self::Output;
}

struct Dispatch<K>(K);

impl<K: Vector> pulp::WithSimd for Dispatch<K> {
    type Output = K::Output;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) -> K::Output {
        self.0.run(simd)
    }
}

/// Runs `kernel` for this CPU's vector unit (see [`Vector`]).
#[inline]
pub(super) fn vectorized<K: Vector>(kernel: K) -> K::Output {
    pulp::Arch::new().dispatch(Dispatch(kernel))
}

struct QuadraticChunk<'a, 'q, R> {
    rows: &'a R,
    q: &'a Quadratic<'q>,
    chunk: usize,
    block: &'a mut QBlock,
}

impl<R: EnvelopeRows> Vector for QuadraticChunk<'_, '_, R> {
    type Output = ChunkSums;
    #[inline(always)]
    fn run<S: pulp::Simd>(self, simd: S) -> ChunkSums {
        quadratic_chunk(simd, self.rows, self.q, self.chunk, self.block)
    }
}

/// The Gram pass of a quadratic source: per chunk the moments (in `gram[1..35]`) and target
/// moments (in `atb[t][..10]`), reduced in chunk order, then `P M Pᵀ` and `P m_b`.
fn normal_equations_quadratic<R: EnvelopeRows>(rows: &R, q: &Quadratic<'_>) -> Result<Normal> {
    let (k, nt, n) = (q.cols(), 3, q.rows());
    let sums: Vec<ChunkSums> = (0..chunk_count(n))
        .into_par_iter()
        .map_init(QBlock::boxed, |block, chunk| vectorized(QuadraticChunk { rows, q, chunk, block }))
        .collect();
    let mut moments = [0.0f64; 35];
    let mut tmom = [[0.0f64; MONOMIALS]; 3];
    let mut bmax = vec![0.0f64; nt];
    let mut winners = Vec::new();
    for (chunk, s) in sums.iter().enumerate() {
        let finite = s.gram[1..35].iter().all(|v| v.is_finite())
            && (0..nt).all(|t| s.atb[t][..MONOMIALS].iter().all(|v| v.is_finite()));
        if !finite {
            return Err(locate_non_finite(rows, chunk));
        }
        for (m, v) in moments[1..].iter_mut().zip(&s.gram[1..35]) {
            *m += v;
        }
        for t in 0..nt {
            for m in 0..MONOMIALS {
                tmom[t][m] += s.atb[t][m];
            }
            bmax[t] = bmax[t].max(s.bmax[t]);
        }
        winners.extend_from_slice(&s.winners);
    }
    moments[0] = n as f64;
    let gram = q.gram(&moments);
    if gram.len() != k * k {
        return Err(Error::Solver("internal: quadratic Gram of the wrong size".into()));
    }
    let atb = tmom.iter().map(|tm| q.atb(tm)).collect();
    Ok(Normal { gram, atb, bmax, candidates: candidates(winners, nt) })
}

/// Per target the candidate rows, ascending: per (target, cell) the largest winner.
fn candidates(mut winners: Vec<(u32, u8, f64, u32)>, nt: usize) -> Vec<Vec<u32>> {
    dedup_winners(&mut winners);
    let mut candidates = vec![Vec::new(); nt];
    for w in winners {
        candidates[usize::from(w.1)].push(w.3);
    }
    for c in &mut candidates {
        c.sort_unstable();
    }
    candidates
}

/// The quadratic form of a source, when it has one that matches its sizes.
fn quadratic_of<R: EnvelopeRows>(rows: &R) -> Option<Quadratic<'_>> {
    rows.quadratic().filter(|q| {
        q.rows() == rows.rows() && q.targets.len() == q.rows() && q.cols() == rows.cols() && rows.targets() == 3
    })
}

pub(super) fn normal_equations<R: EnvelopeRows>(rows: &R) -> Result<Normal> {
    if let Some(q) = quadratic_of(rows) {
        return normal_equations_quadratic(rows, &q);
    }
    let (k, nt, n) = (rows.cols(), rows.targets(), rows.rows());
    let sums: Vec<ChunkSums> = (0..chunk_count(n))
        .into_par_iter()
        .map_init(Block::boxed, |block, chunk| {
            let mut s = empty_sums();
            let mut groups = Groups::new();
            for_blocks(rows, chunk, block, |start, len, b| {
                if k == 9 {
                    gram_block_9(b, nt, &mut s.gram, &mut s.atb);
                } else {
                    gram_block_generic(b, k, nt, &mut s.gram, &mut s.atb);
                }
                for t in 0..nt {
                    // Σb: a NaN/inf probe.
                    let mut sum = [0.0f64; 4];
                    for c in b.targets[t].chunks_exact(4) {
                        for l in 0..4 {
                            sum[l] += c[l];
                        }
                    }
                    s.bsum[t] += (sum[0] + sum[2]) + (sum[1] + sum[3]);
                }
                groups.block(&b.targets, nt, start, len, &mut s.bmax);
                groups.after_block(rows, nt, start, &mut s.winners);
            });
            groups.flush(rows, nt, &mut s.winners);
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
    Ok(Normal { gram, atb, bmax, candidates: candidates(winners, nt) })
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
pub(super) struct ScanOut {
    pub(super) maxv: f64,
    pub(super) ss: f64,
    /// (violation, row, cell), best first, at most `keep`.
    pub(super) worst: Vec<(f64, u32, u32)>,
}

fn by_violation(a: &(f64, u32, u32), b: &(f64, u32, u32)) -> std::cmp::Ordering {
    b.0.total_cmp(&a.0).then(a.1.cmp(&b.1))
}

/// Adds the residuals `v[..len]` of rows `start..` to `o`: sum of squares (when `with_ss`),
/// maximum, and the rows above `tol`. Padding rows (≥ len) hold `v = 0`: harmless for the
/// sum of squares, excluded from the maximum.
#[inline]
fn take_residuals<R: EnvelopeRows>(
    rows: &R,
    v: &[f64; BLOCK],
    start: usize,
    len: usize,
    tol: f64,
    with_ss: bool,
    o: &mut ScanOut,
) {
    let (mut ss, mut mx) = ([0.0f64; 4], [f64::NEG_INFINITY; 4]);
    for r in (0..BLOCK).step_by(4) {
        for l in 0..4 {
            let vi = v[r + l];
            ss[l] += vi * vi;
            mx[l] = if vi > mx[l] && r + l < len { vi } else { mx[l] };
        }
    }
    if with_ss {
        o.ss += (ss[0] + ss[2]) + (ss[1] + ss[3]);
    }
    let m = mx[0].max(mx[1]).max(mx[2].max(mx[3]));
    o.maxv = o.maxv.max(m);
    if m > tol {
        for (r, &vi) in v[..len].iter().enumerate() {
            if vi > tol {
                o.worst.push((vi, (start + r) as u32, rows.cell(start + r)));
            }
        }
    }
}

/// `v = b − A c` in `f64` over one filled block (zero on padding rows): the evaluation the
/// working-set solves use.
#[inline]
fn residuals64(b: &Block, k: usize, t: usize, c: &[f64], v: &mut [f64; BLOCK]) {
    let mut acc = [0.0f64; BLOCK];
    for j in 0..k {
        let cj = c[j];
        for (a, y) in acc.iter_mut().zip(&b.basis[j]) {
            *a += cj * y;
        }
    }
    for r in 0..BLOCK {
        v[r] = b.targets[t][r] - acc[r];
    }
}

/// Maximum of `v[..len]` and sum of squares of `v` (padding rows hold 0), in sixteen lanes.
#[inline(always)]
fn stats32(v: &[f32; BLOCK], len: usize) -> (f32, f64) {
    let (mut ss, mut mx) = ([0.0f32; 16], [f32::NEG_INFINITY; 16]);
    for (i, c) in v.chunks_exact(16).enumerate() {
        for l in 0..16 {
            let vi = c[l];
            ss[l] += vi * vi;
            mx[l] = if vi > mx[l] && i * 16 + l < len { vi } else { mx[l] };
        }
    }
    let mut total = 0.0f32;
    for s in ss {
        total += s;
    }
    let mut ss = f64::from(total);
    if !ss.is_finite() {
        ss = v.iter().map(|x| f64::from(*x) * f64::from(*x)).sum();
    }
    (mx.iter().fold(f32::NEG_INFINITY, |m, &x| if x > m { x } else { m }), ss)
}

/// Maximum residual `b − w · mono(p)` over the block's rows and the sum of squares of the
/// residuals, in `f32`: on full blocks with a vector unit of eight or more lanes, in one
/// sweep that keeps both in registers; otherwise through [`residuals32_block`] and
/// [`stats32`] (also when the fused sum of squares overflows).
#[inline(always)]
fn residual_stats32<S: pulp::Simd>(simd: S, q: &QBlock32, t: usize, w: &[f32; MONOMIALS], len: usize) -> (f32, f64) {
    if S::F32_LANES >= 8 && len == BLOCK {
        let c = q.v.each_ref().map(|a| S::as_simd_f32s(a).0);
        let n = c[0].len();
        let [x, y, z, xx, xy, xz, yy, yz, zz] = c.map(|a| &a[..n]);
        let b = &S::as_simd_f32s(&q.b[t]).0[..n];
        let wv = w.map(|wi| simd.splat_f32s(wi));
        let mut mx = simd.splat_f32s(f32::NEG_INFINITY);
        let mut ss = simd.splat_f32s(0.0);
        for i in 0..n {
            let v = residual_lanes(simd, &wv, [x[i], y[i], z[i], xx[i], xy[i], xz[i], yy[i], yz[i], zz[i]], b[i]);
            mx = simd.max_f32s(mx, v);
            ss = simd.mul_add_e_f32s(v, v, ss);
        }
        let ss = simd.reduce_sum_f32s(ss);
        if ss.is_finite() {
            return (simd.reduce_max_f32s(mx), f64::from(ss));
        }
    }
    let mut v = [0.0f32; BLOCK];
    residuals32_block(simd, q, t, w, len, &mut v);
    stats32(&v, len)
}

/// The violation scan of one chunk of a quadratic source: `f32` residuals with a bound `e`
/// on their error; a block is evaluated again in `f64` (as the solves do) when its `f32`
/// maximum is within `e` of the tolerance, and wherever the `f32` evaluation could overflow.
struct ScanChunk<'a, 'q, R> {
    rows: &'a R,
    q: &'a Quadratic<'q>,
    chunk: usize,
    todo: &'a [usize],
    coef: &'a [Vec<f64>],
    tol: &'a [f64],
    weights: &'a [[f64; MONOMIALS]],
    weights32: &'a [[f32; MONOMIALS]],
    out: &'a mut [ScanOut],
}

impl<R: EnvelopeRows> Vector for ScanChunk<'_, '_, R> {
    type Output = ();
    #[inline(always)]
    fn run<S: pulp::Simd>(self, simd: S) {
        let ScanChunk { rows, q, chunk, todo, coef, tol, weights, weights32, out } = self;
        let k = rows.cols();
        let mut v = [0.0f64; BLOCK];
        let mut block = QBlock32::boxed();
        let mut exact = Block::boxed();
        let end = ((chunk + 1) * CHUNK_ROWS).min(rows.rows());
        let mut start = chunk * CHUNK_ROWS;
        while start < end {
            let len = BLOCK.min(end - start);
            block.load(q, start, len);
            let mut filled = false;
            for (i, (o, &t)) in out.iter_mut().zip(todo).enumerate() {
                let e = block.margin(t, &weights[i]);
                let fast = e < 1e30 && weights32[i].iter().all(|w| w.is_finite());
                let mut mx = f64::INFINITY;
                if fast {
                    let (m, ss) = residual_stats32(simd, &block, t, &weights32[i], len);
                    o.ss += ss;
                    mx = f64::from(m);
                }
                if mx > tol[t] - e {
                    if !filled {
                        rows.fill_block(start, len, &mut exact);
                        if len < BLOCK {
                            for col in exact.basis.iter_mut().chain(exact.targets.iter_mut()) {
                                col[len..].fill(0.0);
                            }
                        }
                        filled = true;
                    }
                    residuals64(&exact, k, t, &coef[t], &mut v);
                    take_residuals(rows, &v, start, len, tol[t], !fast, o);
                } else {
                    o.maxv = o.maxv.max(mx);
                }
            }
            start += len;
        }
    }
}

/// Scans every row for targets `todo` with coefficients `coef[t]`, tolerance `tol[t]`.
pub(super) fn scan<R: EnvelopeRows>(
    rows: &R,
    todo: &[usize],
    coef: &[Vec<f64>],
    tol: &[f64],
    keep: usize,
) -> Vec<ScanOut> {
    let k = rows.cols();
    let quad = quadratic_of(rows);
    let weights: Vec<[f64; MONOMIALS]> = match &quad {
        Some(q) => todo.iter().map(|&t| q.weights(&coef[t])).collect(),
        None => Vec::new(),
    };
    let weights32: Vec<[f32; MONOMIALS]> = weights.iter().map(|w| w.map(|x| x as f32)).collect();
    let fresh = || -> Vec<ScanOut> {
        todo.iter().map(|_| ScanOut { maxv: f64::NEG_INFINITY, ss: 0.0, worst: Vec::new() }).collect()
    };
    let per_chunk: Vec<Vec<ScanOut>> = (0..chunk_count(rows.rows()))
        .into_par_iter()
        .map(|chunk| {
            let mut out = fresh();
            let mut v = [0.0f64; BLOCK];
            if let Some(q) = &quad {
                vectorized(ScanChunk {
                    rows,
                    q,
                    chunk,
                    todo,
                    coef,
                    tol,
                    weights: &weights,
                    weights32: &weights32,
                    out: &mut out,
                });
            } else {
                let mut block = Block::boxed();
                for_blocks(rows, chunk, &mut block, |start, len, b| {
                    for (o, &t) in out.iter_mut().zip(todo) {
                        residuals64(b, k, t, &coef[t], &mut v);
                        take_residuals(rows, &v, start, len, tol[t], true, o);
                    }
                });
            }
            for o in &mut out {
                if o.worst.len() > keep {
                    o.worst.select_nth_unstable_by(keep, by_violation);
                    o.worst.truncate(keep);
                }
            }
            out
        })
        .collect();
    let mut total = fresh();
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
