//! Gathering one object's reflection samples from the frame (the input of partial
//! reconstruction, [`super::partial`]).
//!
//! Every pixel of the object's bounding box gets its rectified normal `n' = (r + z)/|r + z|`,
//! its camera-space normal, its albedo-free reflection shading R0 and its depth, or is
//! counted as the reason it cannot be a polygon corner (see [`PartialReport`]).
//!
//! The pixels of a row are decoded `GATHER_LANES` at a time in structure-of-arrays lanes
//! compiled for the CPU's widest vector unit (found at run time): the normal decoding, the
//! view vectors, the reflected directions and the lighting run over whole lanes, with the
//! operations of the per-pixel formulas ([`crate::core::frame::NormalDecoder::decode`],
//! [`crate::core::camera::ViewVectors::at`], [`crate::core::camera::reflect_view`],
//! [`crate::core::frame::ShadingRow::light`]) in the same order, so every instruction set
//! gives the same bits; then one short loop sorts the pixels by outcome.

use super::pixels::{ObjectPixels, PartialOptions, PartialReport, SILHOUETTE_EPSILON};
use crate::core::camera::ViewVectors;
use crate::core::error::Result;
use crate::core::frame::{
    canonical_id, rotate_lanes, usable_length_squared, Channels, FrameInputs, IdRow, NormalDecoder,
};
use glam::Vec3;
use rayon::prelude::*;

/// Pixels of a row decoded together.
const GATHER_LANES: usize = 64;

/// Gathers the reflection samples of the pixels with id `id` (as
/// [`crate::core::frame::canonical_id`] gives it). Returns `None` when the frame has no
/// reflection pass or the id has no pixel.
///
/// Two passes: the first finds each row's first and last pixel of the object
/// (`object_box`); the second decodes every pixel of each row's span once, in parallel rows
/// written in place.
pub fn gather_object(frame: &FrameInputs, id: f32, opts: &PartialOptions) -> Result<Option<ObjectPixels>> {
    Ok(gather_rows(frame, id, opts, |_| 1)?.map(|(px, _)| px))
}

/// [`gather_object`] on every k-th row of the object's box only (from its first), k the
/// largest whole number with k² × `samples` at most the pixels of the rows' spans, so that
/// taking every k-th pixel of those rows leaves about `samples`; also returns k. The box of
/// the result has one row per row gathered (its image positions are those of a box k times
/// shorter). What a map far coarser than the pixels needs, at 1/k of the memory and time.
pub fn gather_object_sparse(
    frame: &FrameInputs,
    id: f32,
    opts: &PartialOptions,
    samples: usize,
) -> Result<Option<(ObjectPixels, usize)>> {
    gather_rows(frame, id, opts, |spans| {
        let pixels: usize = spans.iter().flatten().map(|&(a, b)| b + 1 - a).sum();
        ((pixels as f64 / samples.max(1) as f64).sqrt() as usize).max(1)
    })
}

/// Gathers every `step(spans)`-th row of the object's box (see [`gather_object`]).
fn gather_rows(
    frame: &FrameInputs,
    id: f32,
    opts: &PartialOptions,
    step: impl FnOnce(&[Option<(usize, usize)>]) -> usize,
) -> Result<Option<(ObjectPixels, usize)>> {
    frame.validate()?;
    opts.validate()?;
    if frame.reflection.is_none() {
        return Ok(None);
    }
    let decoder = frame.normal_decoder();
    let id_bits = id.to_bits();
    let Some(ObjectBox { spans, x0, y0, width: bw, height: bh }) = object_box(frame, id) else { return Ok(None) };
    let k = step(&spans).max(1);
    let task = RowTask { frame, decoder, views: frame.view_vectors(), id_bits, opts, x0 };

    let mut out = ObjectPixels::empty(x0, y0, bw, bh.div_ceil(k));
    let reports: Vec<PartialReport> = out
        .rectified
        .par_chunks_mut(bw)
        .zip(out.normal.par_chunks_mut(bw))
        .zip(out.value.par_chunks_mut(bw))
        .zip(out.depth.par_chunks_mut(bw))
        .enumerate()
        .map_init(
            || Box::new(Lanes::default()),
            |lanes, (row, (((rectified, normal), value), depth))| {
                let y = y0 + row * k;
                let Some(span) = spans[y] else { return PartialReport::default() };
                task.row(lanes, y, span, RowOut { rectified, normal, value, depth })
            },
        )
        .collect();
    reports.iter().for_each(|r| out.report.add_pixel_counts(r));
    Ok(Some((out, k)))
}

/// The rows' spans of an object's pixels (first and last column, `None` for a row without
/// any) and their bounding box.
struct ObjectBox {
    spans: Vec<Option<(usize, usize)>>,
    x0: usize,
    y0: usize,
    width: usize,
    height: usize,
}

/// Pixels whose ids [`object_box`] compares at once, without branches (so that the
/// comparisons run in vector instructions), before it tests them one by one.
const SCAN_BLOCK: usize = 32;

/// The [`ObjectBox`] of the pixels with id `id` and a normal that decodes, `None` when there
/// is none. Each row is scanned in from both ends, so the object's interior is not read; the
/// scans skip whole blocks of [`SCAN_BLOCK`] pixels where no id matches.
fn object_box(frame: &FrameInputs, id: f32) -> Option<ObjectBox> {
    // Only a canonical id (finite, not −0) is ever matched (`IdRow::at`); for those,
    // `==` on the stored value is the canonical comparison (it matches −0 with 0).
    if canonical_id(id).map(f32::to_bits) != Some(id.to_bits()) {
        return None;
    }
    let decoder = frame.normal_decoder();
    let (w, h) = (frame.width(), frame.height());
    let of_object = |ids: &IdRow, normals: &Channels, x: usize| {
        ids.at(x) == Some(id) && decoder.length_squared(normals.pixel(x)).is_ok()
    };
    // Whether some pixel of the `n` from `x0` has the id (a superset of `of_object`).
    let block_has_id = |ids: &IdRow, x0: usize, n: usize| match ids.buffer() {
        None => id == 0.0,
        Some(c) => {
            let mut v = [0.0f32; SCAN_BLOCK];
            c.channel_into(0, x0, &mut v[..n]);
            v[..n].iter().fold(false, |any, &v| any | (v == id))
        }
    };
    let spans: Vec<Option<(usize, usize)>> = (0..h)
        .into_par_iter()
        .map(|y| {
            let (ids, normals) = (frame.id_row(y), Channels::of(&frame.normal, y));
            let first = (0..w.div_ceil(SCAN_BLOCK)).find_map(|b| {
                let (x0, x1) = (b * SCAN_BLOCK, ((b + 1) * SCAN_BLOCK).min(w));
                block_has_id(&ids, x0, x1 - x0).then(|| (x0..x1).find(|&x| of_object(&ids, &normals, x))).flatten()
            })?;
            // From the right end down to `first` (which is of the object).
            let last = (0..(w - first).div_ceil(SCAN_BLOCK))
                .find_map(|b| {
                    let (x0, x1) = (w.saturating_sub((b + 1) * SCAN_BLOCK).max(first), w - b * SCAN_BLOCK);
                    block_has_id(&ids, x0, x1 - x0)
                        .then(|| (x0..x1).rev().find(|&x| of_object(&ids, &normals, x)))
                        .flatten()
                })
                .unwrap_or(first);
            Some((first, last))
        })
        .collect();
    let y0 = spans.iter().position(Option::is_some)?;
    let y1 = spans.iter().rposition(Option::is_some).unwrap_or(y0);
    let x0 = spans.iter().flatten().map(|s| s.0).min().unwrap_or(0);
    let x1 = spans.iter().flatten().map(|s| s.1).max().unwrap_or(x0);
    Some(ObjectBox { spans, x0, y0, width: x1 - x0 + 1, height: y1 - y0 + 1 })
}

/// What every row of one gather shares.
struct RowTask<'a, 'f> {
    frame: &'a FrameInputs<'f>,
    decoder: NormalDecoder,
    views: ViewVectors,
    id_bits: u32,
    opts: &'a PartialOptions,
    /// The bounding box's first column.
    x0: usize,
}

/// One row of the object's buffers (the bounding box's columns).
struct RowOut<'o> {
    rectified: &'o mut [Option<Vec3>],
    normal: &'o mut [Vec3],
    value: &'o mut [Vec3],
    depth: &'o mut [f32],
}

/// Structure-of-arrays lanes of [`GATHER_LANES`] pixels of a row.
struct Lanes {
    /// Column, as f32 (for the view vectors).
    px: [f32; GATHER_LANES],
    /// The stored id.
    id: [f32; GATHER_LANES],
    /// Whether the pixel has the object's id and a normal that decodes.
    of_object: [bool; GATHER_LANES],
    /// The stored normal, then the unit camera-space normal.
    n: [[f32; GATHER_LANES]; 3],
    /// The stored normal's length.
    len: [f32; GATHER_LANES],
    view: [[f32; GATHER_LANES]; 3],
    /// The rectified normal, and |r + z|.
    rectified: [[f32; GATHER_LANES]; 3],
    len_rz: [f32; GATHER_LANES],
    light: [[f32; GATHER_LANES]; 3],
    light_known: [bool; GATHER_LANES],
    color: [[f32; GATHER_LANES]; 3],
    occlusion: [f32; GATHER_LANES],
    depth: [f32; GATHER_LANES],
}

impl Default for Lanes {
    fn default() -> Self {
        let zero = [0.0; GATHER_LANES];
        Lanes {
            px: zero,
            id: zero,
            of_object: [false; GATHER_LANES],
            n: [zero; 3],
            len: zero,
            view: [zero; 3],
            rectified: [zero; 3],
            len_rz: zero,
            light: [zero; 3],
            light_known: [false; GATHER_LANES],
            color: [zero; 3],
            occlusion: zero,
            depth: zero,
        }
    }
}

impl RowTask<'_, '_> {
    /// Decodes the pixels `first..=last` of row `y` into `out`; returns the row's counts.
    /// Compiled for the widest vector unit of the CPU (found at run time).
    fn row(&self, lanes: &mut Lanes, y: usize, span: (usize, usize), out: RowOut) -> PartialReport {
        struct Row<'t, 'a, 'f, 'l, 'o> {
            task: &'t RowTask<'a, 'f>,
            lanes: &'l mut Lanes,
            y: usize,
            span: (usize, usize),
            out: RowOut<'o>,
        }
        impl pulp::WithSimd for Row<'_, '_, '_, '_, '_> {
            type Output = PartialReport;
            #[inline(always)]
            fn with_simd<S: pulp::Simd>(self, _: S) -> PartialReport {
                let mut out = self.out;
                let mut rep = PartialReport::default();
                let (first, last) = self.span;
                for x in (first..=last).step_by(GATHER_LANES) {
                    let n = GATHER_LANES.min(last + 1 - x);
                    self.task.decode(self.lanes, self.y, x, n);
                    self.task.store(self.lanes, x, n, &mut out, &mut rep);
                }
                rep
            }
        }
        pulp::Arch::new().dispatch(Row { task: self, lanes, y, span, out })
    }

    /// Fills the lanes with pixels `x..x + n` of row `y`.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // lanes are indexed alike in every array
    fn decode(&self, l: &mut Lanes, y: usize, x: usize, n: usize) {
        let n = n.min(GATHER_LANES);
        let frame = self.frame;
        let normals = Channels::of(&frame.normal, y);
        normals.rgb_into(x, n, &mut l.n);
        // The id test of `IdRow::at` and `canonical_id`: −0 is 0, non-finite ids match none.
        match frame.id_row(y).buffer() {
            Some(ids) => {
                ids.channel_into(0, x, &mut l.id[..n]);
                for k in 0..n {
                    let v = l.id[k];
                    let canonical = if v == 0.0 { 0.0 } else { v };
                    l.of_object[k] = v.is_finite() & (canonical.to_bits() == self.id_bits);
                }
            }
            None => l.of_object[..n].fill(self.id_bits == 0f32.to_bits()),
        }
        // `NormalDecoder::decode`.
        for k in 0..n {
            let (len2, usable) = usable_length_squared(l.n[0][k], l.n[1][k], l.n[2][k]);
            l.of_object[k] &= usable;
            l.len[k] = len2.sqrt();
        }
        match self.decoder.rotation() {
            Some(m) => rotate_lanes(&mut l.n, m, n),
            None => {
                for k in 0..n {
                    let s = 1.0 / l.len[k];
                    for c in 0..3 {
                        l.n[c][k] *= s;
                    }
                }
            }
        }
        for k in 0..n {
            // Through u32, whose conversion vectorizes (a row is far shorter than 2³² pixels).
            l.px[k] = (x + k) as u32 as f32;
        }
        self.views.lanes_into(y, &l.px, n, &mut l.view);
        // `reflect_view`, then r + z and its normalization.
        for k in 0..n {
            let (nx, ny, nz) = (l.n[0][k], l.n[1][k], l.n[2][k]);
            let (vx, vy, vz) = (l.view[0][k], l.view[1][k], l.view[2][k]);
            let d = 2.0 * ((nx * vx + ny * vy) + nz * vz);
            // `+ 0.0` as `r + Vec3::Z` adds it (it turns −0 into 0).
            let (rx, ry, rz) = (d * nx - vx + 0.0, d * ny - vy + 0.0, d * nz - vz + 1.0);
            let len = ((rx * rx + ry * ry) + rz * rz).sqrt();
            l.len_rz[k] = len;
            (l.rectified[0][k], l.rectified[1][k], l.rectified[2][k]) = (rx / len, ry / len, rz / len);
        }
        let reflection = frame.reflection.as_ref().expect("checked by gather_object");
        reflection.row(y).light_into(x, n, &mut l.light, &mut l.light_known, &mut l.color);
        crate::core::frame::WeightRow::of(&frame.reflection_occlusion, y).lanes_into(x, &mut l.occlusion[..n]);
        if let Some(d) = &frame.depth {
            Channels::of(d, y).channel_into(0, x, &mut l.depth[..n]);
            for z in &mut l.depth[..n] {
                *z = if z.is_finite() && *z > 0.0 { *z } else { f32::NAN };
            }
        }
    }

    /// Sorts the lanes' `n` pixels (from column `x`) by outcome, in the per-pixel order of
    /// the tests, and writes the corners into `out`.
    #[inline(always)]
    fn store(&self, l: &Lanes, x: usize, n: usize, out: &mut RowOut, rep: &mut PartialReport) {
        let (min_vis, min_len) = (self.opts.min_reflection_visibility, self.opts.min_normal_length);
        let has_depth = self.frame.depth.is_some();
        for k in 0..n.min(GATHER_LANES) {
            if !l.of_object[k] {
                continue;
            }
            let i = x + k - self.x0;
            rep.pixels += 1;
            if has_depth {
                out.depth[i] = l.depth[k];
            }
            if l.len[k] < min_len {
                rep.edge_pixels += 1;
            } else if l.occlusion[k] < min_vis {
                rep.occluded_pixels += 1;
            } else if !l.light_known[k] {
                rep.edge_pixels += 1;
            } else if l.len_rz[k].is_nan() || l.len_rz[k] < SILHOUETTE_EPSILON {
                rep.silhouette_pixels += 1;
            } else {
                rep.corners += 1;
                out.rectified[i] = Some(Vec3::new(l.rectified[0][k], l.rectified[1][k], l.rectified[2][k]));
                out.normal[i] = Vec3::new(l.n[0][k], l.n[1][k], l.n[2][k]);
                out.value[i] = Vec3::new(l.light[0][k], l.light[1][k], l.light[2][k]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::camera::{reflect_view, Camera, Projection};
    use crate::core::frame::{NormalSpace, ShadingInput, WeightRow};
    use crate::core::image::ImageView;
    use glam::{DMat4, DQuat, DVec3};

    /// The gather as it was written pixel by pixel, for [`the_lanes_give_the_per_pixel_gather`].
    fn per_pixel(frame: &FrameInputs, id: f32, opts: &PartialOptions) -> Result<Option<ObjectPixels>> {
        frame.validate()?;
        opts.validate()?;
        let Some(reflection) = frame.reflection.as_ref() else { return Ok(None) };
        let decoder = frame.normal_decoder();
        let id_bits = id.to_bits();
        // The spans are the gather's own: the lanes are what this reference checks.
        let Some(ObjectBox { spans, x0, y0, width: bw, height: bh }) = object_box(frame, id) else { return Ok(None) };
        let views = frame.view_vectors();
        let (min_vis, min_len) = (opts.min_reflection_visibility, opts.min_normal_length);

        let mut out = ObjectPixels::empty(x0, y0, bw, bh);
        let reports: Vec<PartialReport> = out
            .rectified
            .par_chunks_mut(bw)
            .zip(out.normal.par_chunks_mut(bw))
            .zip(out.value.par_chunks_mut(bw))
            .zip(out.depth.par_chunks_mut(bw))
            .enumerate()
            .map(|(row, (((rect, normal), value), depth))| {
                let mut rep = PartialReport::default();
                let y = y0 + row;
                let Some((first, last)) = spans[y] else { return rep };
                let ids = frame.id_row(y);
                let normals = Channels::of(&frame.normal, y);
                let occ = WeightRow::of(&frame.reflection_occlusion, y);
                let shading = reflection.row(y);
                let depth_row = frame.depth.as_ref().map(|d| Channels::of(d, y));
                for x in first..=last {
                    let k = x - x0;
                    if ids.at(x).is_none_or(|v| v.to_bits() != id_bits) {
                        continue;
                    }
                    let Ok((n, len)) = decoder.decode(normals.pixel(x)) else { continue };
                    rep.pixels += 1;
                    if let Some(d) = &depth_row {
                        let z = d.first(x);
                        depth[k] = if z.is_finite() && z > 0.0 { z } else { f32::NAN };
                    }
                    if len < min_len {
                        rep.edge_pixels += 1;
                        continue;
                    }
                    if occ.at(x) < min_vis {
                        rep.occluded_pixels += 1;
                        continue;
                    }
                    let Some(l) = shading.light(x) else {
                        rep.edge_pixels += 1;
                        continue;
                    };
                    let r = reflect_view(n, views.at(x, y));
                    let rz = r + Vec3::Z;
                    let len_rz = rz.length();
                    if len_rz.is_nan() || len_rz < SILHOUETTE_EPSILON {
                        rep.silhouette_pixels += 1;
                        continue;
                    }
                    rep.corners += 1;
                    rect[k] = Some(rz / len_rz);
                    normal[k] = n;
                    value[k] = l;
                }
                rep
            })
            .collect();
        reports.iter().for_each(|r| out.report.add_pixel_counts(r));
        Ok(Some(out))
    }

    use crate::core::test_rng::Rng;

    /// Buffers of a `w`×`h` frame whose pixels carry every defect the gather sorts out (no
    /// or bad id, zero, NaN and short normals, grazing normals, occlusion below the
    /// threshold or NaN, dark or NaN colours, bad depths), one pixel in `1 / rate`.
    struct Buffers {
        id: Vec<f32>,
        normal: Vec<f32>,
        light: Vec<f32>,
        color: Vec<f32>,
        occlusion: Vec<f32>,
        depth: Vec<f32>,
    }

    fn buffers(rng: &mut Rng, w: usize, h: usize, rate: f32) -> Buffers {
        let n = w * h;
        let mut b = Buffers {
            id: vec![0.0; n],
            normal: vec![0.0; n * 4],
            light: vec![0.0; n * 3],
            color: vec![0.0; n * 3],
            occlusion: vec![1.0; n],
            depth: vec![0.0; n],
        };
        for k in 0..n {
            let defect = |rng: &mut Rng| rng.unit() * rate < 1.0;
            b.id[k] = match (rng.unit() * 8.0) as u32 {
                0 => 2.0,
                1 if defect(rng) => f32::NAN,
                2 if defect(rng) => -0.0,
                _ => 0.0,
            };
            let nrm = Vec3::new(rng.unit() * 2.0 - 1.0, rng.unit() * 2.0 - 1.0, rng.unit() + 0.05).normalize();
            let len = if defect(rng) { rng.unit() } else { 1.0 + 0.01 * rng.unit() };
            let mut stored = (nrm * len).to_array();
            if defect(rng) {
                stored = [0.0; 3];
            } else if defect(rng) {
                stored[(rng.unit() * 3.0) as usize % 3] = f32::NAN;
            } else if defect(rng) {
                // Grazing: the normal at right angles to the view, r ≈ −z.
                stored = Vec3::new(rng.unit() - 0.5, 0.5, 1e-4 * rng.unit()).normalize().to_array();
            }
            b.normal[k * 4..k * 4 + 3].copy_from_slice(&stored);
            b.normal[k * 4 + 3] = rng.unit();
            for c in 0..3 {
                b.light[k * 3 + c] = 4.0 * rng.unit();
                b.color[k * 3 + c] = if defect(rng) { 1e-4 * rng.unit() } else { 0.1 + rng.unit() };
            }
            if defect(rng) {
                b.light[k * 3] = f32::INFINITY;
            }
            if defect(rng) {
                b.color[k * 3 + 1] = f32::NAN;
            }
            b.occlusion[k] = if defect(rng) { f32::NAN } else { 1.2 * rng.unit() - 0.1 };
            b.depth[k] = if defect(rng) { -rng.unit() } else { 1.0 + rng.unit() };
        }
        b
    }

    fn same_bits(a: &ObjectPixels, b: &ObjectPixels, what: &str) {
        assert_eq!((a.x0, a.y0, a.width, a.height), (b.x0, b.y0, b.width, b.height), "{what}");
        assert_eq!(a.report, b.report, "{what}");
        let bits = |v: Vec3| v.to_array().map(f32::to_bits);
        for k in 0..a.rectified.len() {
            assert_eq!(a.rectified[k].map(bits), b.rectified[k].map(bits), "{what}: rectified {k}");
            assert_eq!(bits(a.normal[k]), bits(b.normal[k]), "{what}: normal {k}");
            assert_eq!(bits(a.value[k]), bits(b.value[k]), "{what}: value {k}");
            assert_eq!(a.depth[k].to_bits(), b.depth[k].to_bits(), "{what}: depth {k}");
        }
    }

    /// The lanes give the bits of the per-pixel formulas: every field of every pixel and every
    /// count, with and without a camera (perspective, orthographic, world-space normals), for
    /// each form of the reflection pass, with every optional buffer present or absent, on
    /// rows that do not fill whole lanes.
    #[test]
    fn the_lanes_give_the_per_pixel_gather() {
        let mut rng = Rng(0x5eed_0f9a_7e00);
        let (w, h) = (2 * GATHER_LANES + 29, 23);
        let pose = DMat4::from_rotation_translation(
            DQuat::from_axis_angle(DVec3::new(0.3, 1.0, -0.2).normalize(), 0.7),
            DVec3::new(0.5, -1.0, 4.0),
        );
        let cameras = [
            None,
            Some(Camera::new(Projection::Perspective { fov_x: 0.9 }, pose, w, h).unwrap()),
            Some(Camera::new(Projection::Orthographic { scale: 2.0 }, pose, w, h).unwrap()),
        ];
        let mut checked = [0usize; 5];
        for rate in [3.0, 40.0] {
            let b = buffers(&mut rng, w, h, rate);
            let view = |name, data: &'static [f32], c| ImageView::packed(name, data, w, h, c).unwrap();
            let leak = |v: &Vec<f32>| -> &'static [f32] { Box::leak(v.clone().into_boxed_slice()) };
            let (id, normal, light, color) = (leak(&b.id), leak(&b.normal), leak(&b.light), leak(&b.color));
            let (occlusion, depth) = (leak(&b.occlusion), leak(&b.depth));
            let shadings = [
                ShadingInput::Total { shading: view("light", light, 3), color: None },
                ShadingInput::Total { shading: view("light", light, 3), color: Some(view("colour", color, 3)) },
                ShadingInput::Split { light: view("light", light, 3), color: view("colour", color, 3) },
            ];
            for camera in cameras {
                for (s, shading) in shadings.iter().enumerate() {
                    for space in [NormalSpace::Camera, NormalSpace::World] {
                        if camera.is_none() && space == NormalSpace::World {
                            continue;
                        }
                        let mut f = FrameInputs::new(view("beauty", light, 3), *shading, view("normal", normal, 4));
                        f.reflection = Some(*shading);
                        (f.camera, f.normal_space) = (camera, space);
                        if s != 1 {
                            f.id = Some(view("id", id, 1));
                            f.reflection_occlusion = Some(view("occlusion", occlusion, 1));
                            f.depth = Some(view("depth", depth, 1));
                        }
                        for object in [0.0, 2.0] {
                            let what = format!("rate {rate}, camera {camera:?}, shading {s}, {space:?}, id {object}");
                            // A visibility threshold, so that occluded corners occur.
                            let opts = PartialOptions { min_reflection_visibility: 0.5, ..Default::default() };
                            let got = gather_object(&f, object, &opts).unwrap();
                            let want = per_pixel(&f, object, &opts).unwrap();
                            match (&got, &want) {
                                (Some(a), Some(b)) => {
                                    same_bits(a, b, &what);
                                    let r = a.report;
                                    for (c, v) in checked.iter_mut().zip([
                                        r.corners,
                                        r.edge_pixels,
                                        r.occluded_pixels,
                                        r.silhouette_pixels,
                                        r.pixels,
                                    ]) {
                                        *c += v;
                                    }
                                }
                                (None, None) if s == 1 && object == 2.0 => {}
                                _ => panic!("{what}: {:?} vs {:?}", got.map(|p| p.report), want.map(|p| p.report)),
                            }
                        }
                    }
                }
            }
        }
        // Every outcome was met.
        assert!(checked.iter().all(|&c| c > 50), "{checked:?}");
    }

    /// The block scans of `object_box` find the spans a pixel-by-pixel scan finds: rows
    /// whose object pixels lie anywhere in a block or across blocks, at both ends, rows
    /// without any, ids stored as −0 and NaN, non-canonical ids asked for.
    #[test]
    fn the_block_scans_find_the_pixel_by_pixel_spans() {
        let mut rng = Rng(0x0b0c_5ca9);
        let (w, h) = (3 * SCAN_BLOCK + 7, 40);
        let mut b = buffers(&mut rng, w, h, 3.0);
        // Sparse rows: a few object pixels (or none) at random places, some at the ends.
        for y in 0..h {
            let row = &mut b.id[y * w..(y + 1) * w];
            row.iter_mut().for_each(|v| *v = if rng.unit() < 0.5 { 0.0 } else { 5.0 });
            for _ in 0..(y % 4) {
                row[(rng.unit() * w as f32) as usize % w] = 2.0;
            }
            match y % 7 {
                0 => row[0] = 2.0,
                1 => row[w - 1] = 2.0,
                2 => row[SCAN_BLOCK] = -0.0,
                3 => row[SCAN_BLOCK - 1] = f32::NAN,
                _ => {}
            }
        }
        let view = |name, data: &'static [f32], c| ImageView::packed(name, data, w, h, c).unwrap();
        let leak = |v: &Vec<f32>| -> &'static [f32] { Box::leak(v.clone().into_boxed_slice()) };
        let (id, normal, light) = (leak(&b.id), leak(&b.normal), leak(&b.light));
        let shading = ShadingInput::Total { shading: view("light", light, 3), color: None };
        let mut f = FrameInputs::new(view("beauty", light, 3), shading, view("normal", normal, 4));
        let decoder = f.normal_decoder();
        let mut found = 0;
        for with_ids in [true, false] {
            f.id = with_ids.then(|| view("id", id, 1));
            for object in [2.0, 0.0, 5.0, -0.0, f32::NAN, f32::INFINITY, 7.0] {
                let want: Vec<Option<(usize, usize)>> = (0..h)
                    .map(|y| {
                        let (ids, normals) = (f.id_row(y), Channels::of(&f.normal, y));
                        let of = |x: usize| {
                            ids.at(x).is_some_and(|v| v.to_bits() == object.to_bits())
                                && decoder.length_squared(normals.pixel(x)).is_ok()
                        };
                        let first = (0..w).find(|&x| of(x))?;
                        Some((first, (0..w).rev().find(|&x| of(x)).unwrap_or(first)))
                    })
                    .collect();
                let got = object_box(&f, object);
                if want.iter().all(Option::is_none) {
                    assert!(got.is_none(), "id {object}, ids {with_ids}");
                    continue;
                }
                let got = got.expect("an object");
                assert_eq!(got.spans, want, "id {object}, ids {with_ids}");
                found += want.iter().flatten().count();
            }
        }
        assert!(found > h, "{found}");
    }
}
