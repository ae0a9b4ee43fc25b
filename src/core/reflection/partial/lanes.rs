//! The smooth quads of partial reconstruction in vector lanes: 16 blocks of a row at a
//! time, the size test, the boxes, the edge test and the f32 interpolation of the up to
//! 4 × 4 texels of a box, with the scalar code's operations in the same order so that each
//! lane gives the bits the scalar code gives (see the parent module's documentation). The
//! row pass that drives them, `rasterize_rows_in_lanes`, is the parent's.

use super::*;

/// Blocks of a row handled together by the lane pass of [`rasterize_rows`].
pub(super) const LANES: usize = 16;

/// One box row's pixels in lanes (one array per field of [`Corner`]), padded with
/// [`LANES`] + 1 unused pixels so that every group of blocks reads whole arrays.
#[derive(Default)]
pub(super) struct CornerRow {
    pub(super) valid: Vec<bool>,
    /// The camera-space normal and depth, for the smoothness tests.
    pub(super) normal: [Vec<f32>; 3],
    pub(super) depth: Vec<f32>,
    pub(super) n: [Vec<f32>; 3],
    pub(super) g2: Vec<f32>,
    pub(super) front: [Vec<f32>; 2],
    pub(super) back: [Vec<f32>; 2],
}

impl CornerRow {
    /// The corners of box row `y`, computed as [`Corner::of`] does (the values of pixels
    /// that are not corners are unused).
    #[inline(always)]
    pub(super) fn fill(&mut self, px: &ObjectPixels, y: usize, grid: &Grid) {
        let w = px.width;
        let len = w + LANES + 1;
        let row = &px.rectified[y * w..(y + 1) * w];
        let normals = &px.normal[y * w..(y + 1) * w];
        // Plain loops (not iterator adapters, whose closures would not be compiled for this
        // function's instruction set).
        self.valid.clear();
        self.valid.resize(len, false);
        for v in &mut self.n {
            v.clear();
            v.resize(len, 0.0);
        }
        for v in &mut self.normal {
            v.clear();
            v.resize(w, 0.0);
        }
        // Every array cut to `w`, so that the loop runs without bounds checks.
        let valid = &mut self.valid[..w];
        let [nx, ny, nz] = &mut self.n;
        let (nx, ny, nz) = (&mut nx[..w], &mut ny[..w], &mut nz[..w]);
        let [mx, my, mz] = &mut self.normal;
        let (mx, my, mz) = (&mut mx[..w], &mut my[..w], &mut mz[..w]);
        for x in 0..w {
            let (v, r) = match row[x] {
                Some(r) => (true, r),
                None => (false, Vec3::ZERO),
            };
            valid[x] = v;
            (nx[x], ny[x], nz[x]) = (r.x, r.y, r.z);
            let m = normals[x];
            (mx[x], my[x], mz[x]) = (m.x, m.y, m.z);
        }
        self.depth.clear();
        self.depth.extend_from_slice(&px.depth[y * w..(y + 1) * w]);
        let [nx, ny, nz] = &self.n;
        let [fx, fy] = &mut self.front;
        let [bx, by] = &mut self.back;
        for v in [&mut self.g2, fx, fy, bx, by] {
            v.resize(len, 0.0);
        }
        let ([fx, fy], [bx, by]) = (&mut self.front, &mut self.back);
        // Every array cut to `len`, so that the loop runs without bounds checks, in vector
        // instructions.
        let (nx, ny, nz, g2s) = (&nx[..len], &ny[..len], &nz[..len], &mut self.g2[..len]);
        let (fx, fy, bx, by) = (&mut fx[..len], &mut fy[..len], &mut bx[..len], &mut by[..len]);
        for x in 0..len {
            let (gx, gy) = (nx[x] / nz[x], ny[x] / nz[x]);
            let g2 = gx * gx + gy * gy;
            g2s[x] = g2;
            fx[x] = gx * grid.inv_h + grid.c;
            fy[x] = grid.c - gy * grid.inv_h;
            let (ux, uy) = (gx / g2, gy / g2);
            bx[x] = ux * grid.inv_h + grid.c;
            by[x] = grid.c - uy * grid.inv_h;
        }
    }

    /// Pixel `x` as [`Corner::of`] gives it.
    #[inline]
    pub(super) fn corner(&self, x: usize) -> Corner {
        if !self.valid[x] {
            return Corner::default();
        }
        Corner {
            n32: Vec3::new(self.n[0][x], self.n[1][x], self.n[2][x]),
            g2: self.g2[x],
            front: Vec2::new(self.front[0][x], self.front[1][x]),
            back: Vec2::new(self.back[0][x], self.back[1][x]),
        }
    }
}

/// The smoothness inputs of a run of consecutive pixels of a [`CornerRow`].
pub(super) struct PixelRun<'a> {
    pub(super) valid: &'a [bool],
    pub(super) normal: [&'a [f32]; 3],
    pub(super) depth: &'a [f32],
}

impl CornerRow {
    /// Pixels `x0..x0 + n`.
    #[inline(always)]
    pub(super) fn run(&self, x0: usize, n: usize) -> PixelRun<'_> {
        let r = x0..x0 + n;
        PixelRun {
            valid: &self.valid[r.clone()],
            normal: [&self.normal[0][r.clone()], &self.normal[1][r.clone()], &self.normal[2][r.clone()]],
            depth: &self.depth[r],
        }
    }
}

/// [`Smoothness::connected`] for each pixel of run `a` with the same pixel of run `b`, into
/// `out` (as long as the runs), without branches.
#[inline(always)]
pub(super) fn connect(a: &PixelRun, b: &PixelRun, s: &Smoothness, out: &mut [bool]) {
    let n = out.len();
    // Every slice cut to `n`, so that the loop runs without bounds checks.
    let (va, vb, za, zb) = (&a.valid[..n], &b.valid[..n], &a.depth[..n], &b.depth[..n]);
    let [ax, ay, az] = a.normal.map(|c| &c[..n]);
    let [bx, by, bz] = b.normal.map(|c| &c[..n]);
    for x in 0..n {
        let dot = ax[x] * bx[x] + ay[x] * by[x] + az[x] * bz[x];
        // As there, a NaN dot product does not split (the step is finite); NaN depths
        // (invalid samples) never connect.
        let smooth = (dot >= s.cos_step) | dot.is_nan();
        // The smaller depth as a select: where either is NaN the difference is NaN and the
        // test fails whichever it picks.
        let near = if za[x] < zb[x] { za[x] } else { zb[x] };
        out[x] = va[x] & vb[x] & smooth & ((za[x] - zb[x]).abs() <= s.depth_step * near);
    }
}

/// Fills `out` with the smooth connections of row `row` from pixel x to x + 1.
#[inline(always)]
pub(super) fn connected_across(row: &CornerRow, w: usize, s: &Smoothness, out: &mut Vec<bool>) {
    out.clear();
    out.resize(w - 1 + CONNECTION_PADDING, false);
    connect(&row.run(0, w - 1), &row.run(1, w - 1), s, &mut out[..w - 1]);
}

/// Fills `out` with the smooth connections from each pixel of `top` to the one below it in
/// `bottom`.
#[inline(always)]
pub(super) fn connected_down(top: &CornerRow, bottom: &CornerRow, w: usize, s: &Smoothness, out: &mut Vec<bool>) {
    out.clear();
    out.resize(w + CONNECTION_PADDING, false);
    connect(&top.run(0, w), &bottom.run(0, w), s, &mut out[..w]);
}

/// `false` connections past a row's end, so that a group of [`LANES`] blocks starting at any
/// block of the row can read its connections whole.
pub(super) const CONNECTION_PADDING: usize = LANES + 1;

/// [`texel_span`] over the lanes, for boxes `lo..hi` (x and y arrays): per lane the kind, 0
/// for [`Span::Empty`], 1 for [`Span::Range`] and 2 for [`Span::Exact`], and the first and
/// last texel (i, j) of the span (they only mean something for kind 1). Without branches,
/// so that it compiles to vector instructions.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lanes are indexed alike in every array
pub(super) fn lane_spans(lo: [&[f32; LANES]; 2], hi: [&[f32; LANES]; 2], max: f32, span: &mut LaneSpans) {
    // `texel_span`'s bounds `ceil(max(l, 0))` and `min(h, max) as i32`, in f32 and then
    // through `small_int` (a float-to-integer cast saturates lane by lane, which does not
    // vectorize well): where the axis is not out of the map, `0 ≤ l ≤ max` or `l < 0`, and
    // `0 ≤ h`, so both are integers in [0, max] and equal to the casts. Elsewhere the kind
    // is not 1 and the bounds mean nothing.
    #[inline(always)]
    pub(super) fn axis(lo: f32, hi: f32, max: f32) -> (bool, i32, i32) {
        let (la, ha) = (lo.abs(), hi.abs());
        let m = 0.01 + (if la > ha { la } else { ha }) * 1e-5;
        let (l, h) = (lo - m, hi + m);
        let first = l.max(0.0).min(max).ceil();
        let last = h.max(0.0).min(max).floor();
        ((h < 0.0) | (l > max), small_int(first), small_int(last))
    }
    for l in 0..LANES {
        let (x0, y0, x1, y1) = (lo[0][l], lo[1][l], hi[0][l], hi[1][l]);
        let nan = x0.is_nan() | y0.is_nan() | x1.is_nan() | y1.is_nan();
        let (out_x, i0, i1) = axis(x0, x1, max);
        let (out_y, j0, j1) = axis(y0, y1, max);
        let empty = out_x | out_y | (i0 > i1) | (j0 > j1);
        span.kind[l] = if nan {
            2
        } else if empty {
            0
        } else {
            1
        };
        (span.first[0][l], span.first[1][l], span.last[0][l], span.last[1][l]) = (i0, j0, i1, j1);
    }
}

/// What [`lane_spans`] gives.
pub(super) struct LaneSpans {
    pub(super) kind: [i32; LANES],
    pub(super) first: [[i32; LANES]; 2],
    pub(super) last: [[i32; LANES]; 2],
}

impl LaneSpans {
    pub(super) fn new() -> Self {
        LaneSpans { kind: [0; LANES], first: [[0; LANES]; 2], last: [[0; LANES]; 2] }
    }
}

/// The corners of a group of [`LANES`] blocks, in winding order, per lane.
pub(super) struct GroupCorners {
    pub(super) n: [[[f32; LANES]; 3]; 4],
    pub(super) g2: [[f32; LANES]; 4],
    pub(super) front: [[[f32; LANES]; 2]; 4],
    pub(super) back: [[[f32; LANES]; 2]; 4],
}

impl GroupCorners {
    pub(super) fn new() -> Box<GroupCorners> {
        Box::new(GroupCorners {
            n: [[[0.0; LANES]; 3]; 4],
            g2: [[0.0; LANES]; 4],
            front: [[[0.0; LANES]; 2]; 4],
            back: [[[0.0; LANES]; 2]; 4],
        })
    }

    /// Loads the blocks `x0..x0 + LANES` of the block row between `top` and `bottom`.
    #[inline(always)]
    pub(super) fn load(&mut self, top: &CornerRow, bottom: &CornerRow, x0: usize) {
        let g = self;
        for (k, (dx, dy)) in CORNERS.iter().enumerate() {
            let row = if *dy == 0 { top } else { bottom };
            let s = x0 + dx;
            for a in 0..3 {
                g.n[k][a].copy_from_slice(&row.n[a][s..s + LANES]);
            }
            g.g2[k].copy_from_slice(&row.g2[s..s + LANES]);
            for a in 0..2 {
                g.front[k][a].copy_from_slice(&row.front[a][s..s + LANES]);
                g.back[k][a].copy_from_slice(&row.back[a][s..s + LANES]);
            }
        }
    }
}

/// What the lane pass found for each block of a group that is a smooth quad: whether it is
/// oversized, whether the lanes decided its texels (`done`; otherwise [`rasterize`] does),
/// and for those, per face the first texel of its span and per texel of the span (at most
/// [`LANE_SPAN`]² of them, in the order of [`rasterize`]) what [`rasterize`] does there:
/// 0 nothing, 1 take the f32 interpolation at bilinear coordinates `st`, 2 leave it to the
/// exact polygon.
pub(super) struct GroupQuads {
    pub(super) oversized: [bool; LANES],
    pub(super) done: [bool; LANES],
    pub(super) origin: [[[i32; LANES]; 2]; 2],
    pub(super) code: [[[u32; LANES]; SLOTS]; 2],
    pub(super) st: [[[[f32; LANES]; 2]; SLOTS]; 2],
    /// Per lane, bit `face · SLOTS + slot` set where `code` is not 0.
    pub(super) texels: [u32; LANES],
}

impl GroupQuads {
    pub(super) fn new() -> Box<GroupQuads> {
        Box::new(GroupQuads {
            oversized: [false; LANES],
            done: [false; LANES],
            origin: [[[0; LANES]; 2]; 2],
            code: [[[0; LANES]; SLOTS]; 2],
            st: [[[[0.0; LANES]; 2]; SLOTS]; 2],
            texels: [0; LANES],
        })
    }
}

/// Texels per axis of a span that the lanes decide (larger spans go to [`rasterize`]).
pub(super) const LANE_SPAN: i32 = 4;

/// Texels of a span that the lanes decide.
pub(super) const SLOTS: usize = (LANE_SPAN * LANE_SPAN) as usize;

/// `cur.max(v)` for `cur` not NaN, as one select, which vectorizes: like `f32::max`, a NaN
/// `v` leaves `cur`.
#[inline(always)]
pub(super) fn lane_max(cur: f32, v: f32) -> f32 {
    if v > cur {
        v
    } else {
        cur
    }
}

/// `cur.min(v)` for `cur` not NaN, as one select (see [`lane_max`]).
#[inline(always)]
pub(super) fn lane_min(cur: f32, v: f32) -> f32 {
    if v < cur {
        v
    } else {
        cur
    }
}

/// [`fast_bilinear`]'s classification of a coordinate `v` with margin `m`: 0 outside, 1
/// inside, 2 undecided (NaN included), without branches.
#[inline(always)]
pub(super) fn lane_classify(v: f32, m: f32) -> u32 {
    let outside = (v < -m) | (v > 1.0 + m);
    let inside = (v >= m) & (v <= 1.0 - m);
    (!outside as u32) * (1 + !inside as u32)
}

/// One root `t` of [`fast_bilinear`]'s quadratic (plane corners `p`, point `q`): 0 to look
/// at the next root, 1 inside at `(s, t)`, 2 undecided; and `s`.
#[inline(always)]
pub(super) fn lane_root(t: f32, p: [(f32, f32); 4], q: (f32, f32), m: f32) -> (u32, f32) {
    let (p0, p1, p2, p3) = (p[0], p[1], p[2], p[3]);
    let e = (p1.0 - p0.0, p1.1 - p0.1);
    let f = (p3.0 - p0.0, p3.1 - p0.1);
    let g = (p0.0 - p1.0 + p2.0 - p3.0, p0.1 - p1.1 + p2.1 - p3.1);
    let h = (q.0 - p0.0, q.1 - p0.1);
    let ct = (t.abs() <= 2.0) as u32 * lane_classify(t, m);
    let den = (e.0 + g.0 * t, e.1 + g.1 * t);
    let num = (h.0 - f.0 * t, h.1 - f.1 * t);
    let (a, b) = if den.0.abs() >= den.1.abs() { (num.0, den.0) } else { (num.1, den.1) };
    let s = a / b;
    let den_max = if den.0.abs() > den.1.abs() { den.0.abs() } else { den.1.abs() };
    let e_max = if e.0.abs() > e.1.abs() { e.0.abs() } else { e.1.abs() };
    let far_s = 2 * (den_max * 1e3 < e_max) as u32;
    let cs = if s.abs() > 2.0 { far_s } else { lane_classify(s, m) };
    (if ct == 1 { cs } else { ct }, s)
}

/// The lane form of [`rasterize`] for the smooth quads of a group (`quad`): the size
/// test, [`face_spans`], [`Hull`], [`FastPolygon`] and its per-texel test, with the same
/// operations in the same order, so that each lane gives the bits the scalar code gives.
/// Every innermost loop runs over the lanes, so that it compiles to vector instructions.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lanes are indexed alike in every array
pub(super) fn quads_in_lanes(c: &GroupCorners, quad: &[bool; LANES], r: &Raster, out: &mut GroupQuads) {
    // Only the slots marked in `texels` are read: the rest of `code` and `st` may hold an
    // earlier group's values.
    out.texels = [0; LANES];
    let (spans, busy, min_dot) = lane_sizes_and_spans(c, quad, r, out);
    if !busy.iter().flatten().any(|&b| b) {
        return;
    }
    let hull = &lane_hulls(c);
    let polygons = &lane_polygons(c, &min_dot, r);
    let grid = &r.grid;
    // The texels of the spans (the loop of `rasterize`).
    for f in 0..2 {
        // Per lane, bit `slot` set for the slots its span holds (at most `LANE_SPAN` ×
        // `LANE_SPAN` where busy), and the slots some lane holds.
        const _: () = assert!(2 * SLOTS <= 32, "both faces' slots are bits of one u32");
        let mut slots = [0u32; LANES];
        let [last_i, last_j] = &spans[f].last;
        for l in 0..LANES {
            let (wi, wj) = (last_i[l] - out.origin[f][0][l], last_j[l] - out.origin[f][1][l]);
            // One row of wi + 1 columns, shifted to each of the wj + 1 rows.
            let columns = (1u32 << (wi + 1).clamp(0, LANE_SPAN)) - 1;
            let rows = (wj + 1).clamp(0, LANE_SPAN);
            let mut mask = 0;
            for row in 0..LANE_SPAN {
                mask |= if rows > row { columns << (row * LANE_SPAN) } else { 0 };
            }
            slots[l] = if busy[f][l] { mask } else { 0 };
        }
        let any = slots.iter().fold(0, |a, &s| a | s);
        for slot in 0..SLOTS {
            if any & (1 << slot) == 0 {
                continue;
            }
            test_slot(f, slot, &slots, hull, polygons, grid, out);
        }
    }
}

/// The hull of each lane's quad (`Hull::new`): per edge its corner, direction and the side
/// the other corners lie on, and the scale of the coordinates.
struct LaneHulls {
    /// Per edge: corner x, y, direction x, y, sign.
    edge: [[[f32; LANES]; 5]; 4],
    scale: [f32; LANES],
}

/// The f32 polygon of each lane's quad (`FastPolygon::new`).
struct LanePolygons {
    /// The plane's normal and its two axes.
    basis: [[[f32; LANES]; 3]; 3],
    /// The corners projected on the plane.
    plane: [[[f32; LANES]; 2]; 4],
    margin: [f32; LANES],
    /// Whether the f32 polygon may decide (else every texel is undecided).
    fast_ok: [bool; LANES],
}

/// The size test of [`quads_in_lanes`] (its verdicts in `out.oversized` and `out.done`, the
/// spans' origins in `out.origin`): the spans of both faces, per face the lanes with texels
/// to test, and the smallest dot product between corner normals.
#[inline(always)]
#[allow(clippy::needless_range_loop)]
fn lane_sizes_and_spans(
    c: &GroupCorners,
    quad: &[bool; LANES],
    r: &Raster,
    out: &mut GroupQuads,
) -> ([LaneSpans; 2], [[bool; LANES]; 2], [f32; LANES]) {
    const PAIRS: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
    let grid = &r.grid;
    // Size test (and the smallest dot product, in `FastPolygon::new`'s order).
    let mut oversized = [false; LANES];
    let mut min_dot = [1.0f32; LANES];
    for (i, j) in PAIRS {
        let (a, b) = (&c.n[i], &c.n[j]);
        for l in 0..LANES {
            let d = a[0][l] * b[0][l] + a[1][l] * b[1][l] + a[2][l] * b[2][l];
            oversized[l] |= d < r.cos_max;
            min_dot[l] = lane_min(min_dot[l], d);
        }
    }
    // Spans (`face_spans`).
    let mut lo = [[f32::INFINITY; LANES]; 4];
    let mut hi = [[f32::NEG_INFINITY; LANES]; 4];
    let mut r2_max = [0.0f32; LANES];
    let mut chord = [0.0f32; LANES];
    for k in 0..4 {
        let next = (k + 1) % 4;
        for a in 0..2 {
            for l in 0..LANES {
                let v = c.front[k][a][l];
                lo[a][l] = if lo[a][l] < v { lo[a][l] } else { v };
                hi[a][l] = if hi[a][l] > v { hi[a][l] } else { v };
                let v = c.back[k][a][l];
                lo[a + 2][l] = if lo[a + 2][l] < v { lo[a + 2][l] } else { v };
                hi[a + 2][l] = if hi[a + 2][l] > v { hi[a + 2][l] } else { v };
            }
        }
        for l in 0..LANES {
            r2_max[l] = lane_max(r2_max[l], c.g2[k][l]);
            let (dx, dy) = (c.back[next][0][l] - c.back[k][0][l], c.back[next][1][l] - c.back[k][1][l]);
            chord[l] = lane_max(chord[l], (dx * dx + dy * dy).sqrt());
        }
    }
    let mut spans = [LaneSpans::new(), LaneSpans::new()];
    lane_spans([&lo[0], &lo[1]], [&hi[0], &hi[1]], grid.max, &mut spans[0]);
    let mut bend = [0.0f32; LANES];
    let (mut back_lo, mut back_hi) = ([[0.0f32; LANES]; 2], [[0.0f32; LANES]; 2]);
    for l in 0..LANES {
        let r_max = r2_max[l].sqrt();
        bend[l] = chord[l] * grid.h * r_max;
        let pad = chord[l] * chord[l] * grid.h * r_max * 1.001;
        for a in 0..2 {
            back_lo[a][l] = lo[a + 2][l] - pad;
            back_hi[a][l] = hi[a + 2][l] + pad;
        }
    }
    lane_spans([&back_lo[0], &back_lo[1]], [&back_hi[0], &back_hi[1]], grid.max, &mut spans[1]);
    for l in 0..LANES {
        let back = spans[1].kind[l];
        spans[1].kind[l] = if r2_max[l] < 1.0 - 1e-5 {
            0
        } else if bend[l].is_nan() | (bend[l] >= 0.099) {
            2
        } else {
            back
        };
    }
    let mut fits = [true; LANES];
    for (f, s) in spans.iter().enumerate() {
        out.origin[f] = s.first;
        for l in 0..LANES {
            let small = (s.last[0][l] - s.first[0][l] < LANE_SPAN) & (s.last[1][l] - s.first[1][l] < LANE_SPAN);
            fits[l] &= (s.kind[l] == 0) | ((s.kind[l] == 1) & small);
        }
    }
    for l in 0..LANES {
        out.oversized[l] = oversized[l] & quad[l];
        out.done[l] = quad[l] & !oversized[l] & fits[l];
    }
    let mut busy = [[false; LANES]; 2];
    for f in 0..2 {
        for l in 0..LANES {
            busy[f][l] = out.done[l] & (spans[f].kind[l] == 1);
        }
    }
    (spans, busy, min_dot)
}

/// [`LaneHulls`] of a group's corners.
#[inline(always)]
#[allow(clippy::needless_range_loop)]
fn lane_hulls(c: &GroupCorners) -> LaneHulls {
    let mut edge = [[[0.0f32; LANES]; 5]; 4];
    let mut scale = [0.0f32; LANES];
    for k in 0..4 {
        let (next, m0, m1) = ((k + 1) % 4, (k + 2) % 4, (k + 3) % 4);
        for l in 0..LANES {
            let p = |k: usize| (c.front[k][0][l], c.front[k][1][l]);
            let a = p(k);
            let d = (p(next).0 - a.0, p(next).1 - a.1);
            let (o0, o1) = (p(m0), p(m1));
            let e0 = d.0 * (o0.1 - a.1) - d.1 * (o0.0 - a.0);
            let e1 = d.0 * (o1.1 - a.1) - d.1 * (o1.0 - a.0);
            let (pos, neg) = (e0 >= 0.0 && e1 >= 0.0, e0 <= 0.0 && e1 <= 0.0);
            let sign = if pos {
                1.0
            } else if neg {
                -1.0
            } else {
                0.0
            };
            edge[k][0][l] = a.0;
            edge[k][1][l] = a.1;
            edge[k][2][l] = d.0;
            edge[k][3][l] = d.1;
            edge[k][4][l] = sign;
            let (ax, ay) = (a.0.abs(), a.1.abs());
            scale[l] = lane_max(scale[l], if ax > ay { ax } else { ay });
        }
    }
    LaneHulls { edge, scale }
}

/// [`LanePolygons`] of a group's corners.
#[inline(always)]
#[allow(clippy::needless_range_loop)]
fn lane_polygons(c: &GroupCorners, min_dot: &[f32; LANES], r: &Raster) -> LanePolygons {
    let mut sum = [[0.0f32; LANES]; 3];
    for k in 0..4 {
        for a in 0..3 {
            for l in 0..LANES {
                sum[a][l] += c.n[k][a][l];
            }
        }
    }
    let mut basis = [[[0.0f32; LANES]; 3]; 3];
    let mut fast_ok = [false; LANES];
    // Separate loops, without short-circuits, so that each compiles to vector instructions.
    for l in 0..LANES {
        // `!(NaN | ≤)`: one comparison, false for NaN.
        fast_ok[l] = min_dot[l] > r.fast_limits.cos_max + 1e-5;
    }
    if r.fast_limits.eta > 0.0 {
        for l in 0..LANES {
            let d = min_dot[l] - 1e-5;
            let t = 0.5 * (2.0 - 2.0 * d).max(0.0).sqrt() * 1.001 + 1e-6;
            fast_ok[l] &= (t < 0.49) & (r.fast_limits.eta * t / (1.0 - t) < 690.0);
        }
    }
    for l in 0..LANES {
        let s = [sum[0][l], sum[1][l], sum[2][l]];
        let recip = 1.0 / (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
        let n0 = [s[0] * recip, s[1] * recip, s[2] * recip];
        // `Vec3::any_orthonormal_vector` and the cross product.
        let sign = n0[2].signum();
        let a = -1.0 / (sign + n0[2]);
        let b = n0[0] * n0[1] * a;
        let u = [b, sign + n0[1] * n0[1] * a, -n0[1]];
        let v = [n0[1] * u[2] - u[1] * n0[2], n0[2] * u[0] - u[2] * n0[0], n0[0] * u[1] - u[0] * n0[1]];
        for a in 0..3 {
            basis[0][a][l] = n0[a];
            basis[1][a][l] = u[a];
            basis[2][a][l] = v[a];
        }
    }
    let mut plane = [[[0.0f32; LANES]; 2]; 4];
    for k in 0..4 {
        for l in 0..LANES {
            let n = [c.n[k][0][l], c.n[k][1][l], c.n[k][2][l]];
            let dot = |b: &[[f32; LANES]; 3]| n[0] * b[0][l] + n[1] * b[1][l] + n[2] * b[2][l];
            let d = dot(&basis[0]);
            plane[k][0][l] = dot(&basis[1]) / d;
            plane[k][1][l] = dot(&basis[2]) / d;
        }
    }
    let mut longest2 = [0.0f32; LANES];
    for (a, b) in [(0, 1), (1, 2), (2, 3), (3, 0), (0, 2), (1, 3)] {
        for l in 0..LANES {
            let (dx, dy) = (plane[b][0][l] - plane[a][0][l], plane[b][1][l] - plane[a][1][l]);
            longest2[l] = lane_max(longest2[l], dx * dx + dy * dy);
        }
    }
    let mut margin = [0.0f32; LANES];
    for l in 0..LANES {
        let ca = (plane[2][0][l] - plane[0][0][l], plane[2][1][l] - plane[0][1][l]);
        let db = (plane[3][0][l] - plane[1][0][l], plane[3][1][l] - plane[1][1][l]);
        let area2 = ca.0 * db.1 - ca.1 * db.0;
        // The longest length is the root of the largest square (the root is monotonic).
        let width = area2.abs() / longest2[l].sqrt();
        let m = 4.0 * FAST_PLANE_ERROR / width;
        // `!(NaN | >)`: one comparison, false for NaN.
        fast_ok[l] &= m <= FAST_MAX_MARGIN;
        margin[l] = m;
    }
    LanePolygons { basis, plane, margin, fast_ok }
}

/// One slot of face `f` in every lane that holds it (`slots`): the texel's hull test and
/// the f32 polygon's verdict, into `out.code`, `out.st` and `out.texels`.
#[inline(always)]
#[allow(clippy::needless_range_loop)]
fn test_slot(
    f: usize,
    slot: usize,
    slots: &[u32; LANES],
    hull: &LaneHulls,
    polygons: &LanePolygons,
    grid: &Grid,
    out: &mut GroupQuads,
) {
    let LaneHulls { edge, scale } = hull;
    let LanePolygons { basis, plane, margin, fast_ok } = polygons;
    let (di, dj) = (slot as i32 % LANE_SPAN, slot as i32 / LANE_SPAN);
    let mut wanted = [false; LANES];
    for l in 0..LANES {
        wanted[l] = slots[l] & (1 << slot) != 0;
    }
    let mut uv = [[0.0f32; LANES]; 3];
    let mut at = [[0.0f32; LANES]; 2];
    for l in 0..LANES {
        let (i, j) = ((out.origin[f][0][l] + di) as f32, (out.origin[f][1][l] + dj) as f32);
        let (u, v) = ((i - grid.c) * grid.h, (grid.c - j) * grid.h);
        uv[0][l] = u;
        uv[1][l] = v;
        uv[2][l] = u * u + v * v;
        at[0][l] = i;
        at[1][l] = j;
    }
    if f == 1 {
        for l in 0..LANES {
            let (u, v, r2) = (uv[0][l], uv[1][l], uv[2][l]);
            at[0][l] = (u / r2) * grid.inv_h + grid.c;
            at[1][l] = grid.c - (v / r2) * grid.inv_h;
        }
    }
    let mut excluded = [false; LANES];
    for e in edge {
        for l in 0..LANES {
            let (a, d, sign) = ((e[0][l], e[1][l]), (e[2][l], e[3][l]), e[4][l]);
            let rr = (at[0][l] - a.0, at[1][l] - a.1);
            let ev = (d.0 * rr.1 - d.1 * rr.0) * sign;
            let (ld, lr) = (d.0.abs() + d.1.abs(), rr.0.abs() + rr.1.abs());
            let tol = 1e-5 * (scale[l] + ld + lr) * (ld + lr);
            excluded[l] |= ev < -tol;
        }
    }
    // `FastPolygon::coordinates` and `fast_bilinear`, in short loops that compile
    // to vector instructions.
    let mut q = [[0.0f32; LANES]; 2];
    let mut undecided = [false; LANES];
    for l in 0..LANES {
        let r2 = uv[2][l];
        let dir = (uv[0][l], uv[1][l], if f == 0 { 1.0 } else { r2 });
        let dot = |b: &[[f32; LANES]; 3]| dir.0 * b[0][l] + dir.1 * b[1][l] + dir.2 * b[2][l];
        let d = dot(&basis[0]);
        let near_polygon = (d > 0.0) & (d * d > 0.25 * (dir.0 * dir.0 + dir.1 * dir.1 + dir.2 * dir.2));
        undecided[l] = !near_polygon;
        q[0][l] = dot(&basis[1]) / d;
        q[1][l] = dot(&basis[2]) / d;
    }
    let mut roots = [[0.0f32; LANES]; 2];
    for l in 0..LANES {
        let pt = |k: usize| (plane[k][0][l], plane[k][1][l]);
        let (p0, p1, p2, p3) = (pt(0), pt(1), pt(2), pt(3));
        let e = (p1.0 - p0.0, p1.1 - p0.1);
        let fv = (p3.0 - p0.0, p3.1 - p0.1);
        let g = (p0.0 - p1.0 + p2.0 - p3.0, p0.1 - p1.1 + p2.1 - p3.1);
        let h = (q[0][l] - p0.0, q[1][l] - p0.1);
        let perp = |a: (f32, f32), b: (f32, f32)| a.0 * b.1 - a.1 * b.0;
        let k2 = perp(g, fv);
        let k1 = perp(e, fv) + perp(h, g);
        let k0 = perp(h, e);
        let disc = k1 * k1 - 4.0 * k0 * k2;
        undecided[l] |= disc.is_nan() | (disc < 0.01 * k1 * k1);
        let w = disc.sqrt();
        let big = -0.5 * (k1 + w.copysign(k1));
        let (near, far) = (k0 / big, big / k2);
        let first_far = k1 >= 0.0;
        roots[0][l] = if first_far { far } else { near };
        roots[1][l] = if first_far { near } else { far };
    }
    let mut found = [[0u32; LANES]; 2];
    let mut st = [[0.0f32; LANES]; 2];
    for ((found, st), roots) in found.iter_mut().zip(&mut st).zip(&roots) {
        for l in 0..LANES {
            let pt = |k: usize| (plane[k][0][l], plane[k][1][l]);
            (found[l], st[l]) = lane_root(roots[l], [pt(0), pt(1), pt(2), pt(3)], (q[0][l], q[1][l]), margin[l]);
        }
    }
    for l in 0..LANES {
        let (c0, c1, s0, s1) = (found[0][l], found[1][l], st[0][l], st[1][l]);
        let first = c0 != 0;
        let code = if first { c0 } else { c1 };
        // 0 outside, 1 inside, 2 undecided, as `Fast` says; 2 too without an f32
        // polygon.
        let decided = if undecided[l] | !fast_ok[l] { 2 } else { code };
        let take = wanted[l] & (uv[2][l] <= 1.0) & !excluded[l];
        let code = if take { decided } else { 0 };
        out.code[f][slot][l] = code;
        out.texels[l] |= ((code != 0) as u32) << (f * SLOTS + slot);
        out.st[f][slot][0][l] = if first { s0 } else { s1 };
        out.st[f][slot][1][l] = if first { roots[0][l] } else { roots[1][l] };
    }
}
