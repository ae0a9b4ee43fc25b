//! Shading passes balanced to the beauty, for reconstruction.
//!
//! A production beauty is usually denoised while the light passes beside it keep the
//! render's sampling noise. Where the passes add up to the beauty (`D0 + R0 = I` up to that
//! noise), the ratio `b = I / (D0 + R0)`, per pixel and channel, is the denoiser's
//! correction; reconstruction multiplies both passes by it, so that the passes it fits sum
//! to the beauty and carry less of the noise. On the ground-truth scenes (denoised beauty,
//! 32-sample passes) this lowered the error of nine of eleven scenes, the rough metal most
//! (docs/accuracy.md, "Ground-truth scenes"); where the beauty is not denoised, `b` is 1 up to
//! rounding and nothing changes. Recompositing reads the passes as given, so every untouched
//! pixel still comes back exactly.
//!
//! `b` is clamped to [`BALANCE_RANGE`] and taken as 1 in a channel where the beauty or the
//! passes' sum is not positive and finite. Per id, `b` is divided by its geometric mean over
//! the id's pixels (the mean of `log2 b`, averaged over the channels), so that only the
//! pixel-to-pixel correction moves and a beauty that holds a little more than the passes
//! (a faint emission, a pass left out) does not scale the fitted lighting; and the balance is
//! applied only where the passes do add up to the beauty, that geometric mean within
//! `1 ± BALANCE_GATE`. An object whose beauty departs further from its passes (emission,
//! transmission, volumes, a display-encoded beauty) is fitted on its passes unchanged, and
//! [`BalanceReport`] says which ids were balanced.

use super::error::Result;
use super::frame::{Channels, FrameInputs, ShadingInput};
use super::image::Image;
use glam::Vec3;
use rayon::prelude::*;
use std::collections::BTreeMap;

/// The range `b` is clamped to.
pub const BALANCE_RANGE: (f32, f32) = (0.5, 2.0);

/// Largest relative departure of an id's mean balance from 1 at which it is still applied.
pub const BALANCE_GATE: f64 = 0.1;

/// Largest |log2 b| that counts as no correction: 2^-8, a 0.27 % ratio, above what storing
/// the beauty and the passes as half floats (2^-11 relative rounding each) leaves between a
/// beauty that is the passes' sum and that sum.
pub const NEGLIGIBLE_BALANCE: f32 = 1.0 / 256.0;

/// Which ids were balanced.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BalanceReport {
    /// Ids whose passes add up to the beauty: fitted on balanced passes.
    pub balanced: Vec<f32>,
    /// Ids whose beauty departs from their passes' sum by more than [`BALANCE_GATE`] on
    /// average (with that mean ratio): fitted on their passes unchanged.
    pub unbalanced: Vec<(f32, f64)>,
}

/// The frame's diffuse and reflection passes (their shading or light buffer, RGB) with the
/// balance applied on the ids that pass the gate.
pub struct BalancedPasses {
    /// The balanced buffers; `None` where no pixel's balance departs from 1 by more than
    /// [`NEGLIGIBLE_BALANCE`] (a beauty that is the passes' sum): then nothing is copied.
    diffuse: Option<Image>,
    reflection: Option<Image>,
    pub report: BalanceReport,
}

/// `b` of one channel, `None` where it cannot be known.
#[inline]
fn channel_ratio(beauty: f32, sum: f32) -> Option<f32> {
    (beauty.is_finite() && sum.is_finite() && beauty > 0.0 && sum > 0.0)
        .then(|| (beauty / sum).clamp(BALANCE_RANGE.0, BALANCE_RANGE.1))
}

/// `b` of pixel `x` of a row (1 in the channels where it cannot be known) and whether any
/// channel was known.
#[inline]
fn pixel_balance(beauty: &Channels, frame: &FrameInputs, y: usize, x: usize) -> (Vec3, bool) {
    let sum = frame.diffuse.total_at(x, y) + frame.reflection.as_ref().map_or(Vec3::ZERO, |r| r.total_at(x, y));
    let i = beauty.rgb(x);
    let mut known = false;
    let b = Vec3::from_array(std::array::from_fn(|c| match channel_ratio(i[c], sum[c]) {
        Some(v) => {
            known = true;
            v
        }
        None => 1.0,
    }));
    (b, known)
}

/// The first buffer of a shading input (its shading or its light).
fn first_buffer<'a>(s: &ShadingInput<'a>) -> super::image::ImageView<'a> {
    match s {
        ShadingInput::Total { shading, .. } => *shading,
        ShadingInput::Split { light, .. } => *light,
    }
}

impl BalancedPasses {
    /// Balances `frame`'s passes (see the module documentation). The frame must be valid.
    pub fn new(frame: &FrameInputs) -> Result<BalancedPasses> {
        frame.validate()?;
        let (w, h) = (frame.width(), frame.height());
        // Per row, per id: the sum of the pixels' mean log2 b, their count and the largest
        // |log2 b|; merged in row order, so the sums do not depend on the thread count.
        let rows: Vec<BTreeMap<u32, (f64, u64, f32)>> = (0..h)
            .into_par_iter()
            .map(|y| {
                let (beauty, ids) = (Channels::of(&frame.beauty, y), frame.id_row(y));
                let mut acc: BTreeMap<u32, (f64, u64, f32)> = BTreeMap::new();
                for x in 0..w {
                    let Some(id) = ids.at(x) else { continue };
                    let (b, known) = pixel_balance(&beauty, frame, y, x);
                    if !known {
                        continue;
                    }
                    let e = acc.entry(id.to_bits()).or_default();
                    let l = Vec3::new(b.x.log2(), b.y.log2(), b.z.log2());
                    e.0 += f64::from(l.x + l.y + l.z) / 3.0;
                    e.1 += 1;
                    e.2 = e.2.max(l.abs().max_element());
                }
                acc
            })
            .collect();
        let mut stats: BTreeMap<u32, (f64, u64, f32)> = BTreeMap::new();
        for row in rows {
            for (k, (s, n, m)) in row {
                let e = stats.entry(k).or_default();
                e.0 += s;
                e.1 += n;
                e.2 = e.2.max(m);
            }
        }
        let gate = (1.0 + BALANCE_GATE).log2();
        let mut report = BalanceReport::default();
        // The balanced ids and the factor that divides b by its geometric mean.
        let mut balanced: BTreeMap<u32, f32> = BTreeMap::new();
        let mut any_correction = false;
        for (&k, &(s, n, largest)) in &stats {
            let mean = s / n as f64;
            if mean.abs() <= gate {
                balanced.insert(k, (-mean).exp2() as f32);
                report.balanced.push(f32::from_bits(k));
                any_correction |= largest > NEGLIGIBLE_BALANCE;
            } else {
                report.unbalanced.push((f32::from_bits(k), mean.exp2()));
            }
        }
        let scaled = |source: super::image::ImageView| -> Image {
            let mut out = Image::filled(w, h, 3, 0.0);
            out.view_mut().par_rows_mut(|y, row| {
                let (beauty, ids, src) = (Channels::of(&frame.beauty, y), frame.id_row(y), Channels::of(&source, y));
                for x in 0..w {
                    let v = src.rgb(x);
                    let b = match ids.at(x).and_then(|id| balanced.get(&id.to_bits())) {
                        Some(&norm) => pixel_balance(&beauty, frame, y, x).0 * norm,
                        None => Vec3::ONE,
                    };
                    row[3 * x..3 * x + 3].copy_from_slice(&(v * b).to_array());
                }
            });
            out
        };
        if !any_correction {
            return Ok(BalancedPasses { diffuse: None, reflection: None, report });
        }
        let diffuse = Some(scaled(first_buffer(&frame.diffuse)));
        let reflection = frame.reflection.as_ref().map(|r| scaled(first_buffer(r)));
        Ok(BalancedPasses { diffuse, reflection, report })
    }

    /// `frame` with its passes' shading (or light) buffers replaced by the balanced ones; its
    /// colour buffers and everything else as they were.
    pub fn apply<'a>(&'a self, frame: &FrameInputs<'a>) -> FrameInputs<'a> {
        let replace = |s: &ShadingInput<'a>, image: &'a Image| match *s {
            ShadingInput::Total { color, .. } => ShadingInput::Total { shading: image.view(), color },
            ShadingInput::Split { color, .. } => ShadingInput::Split { light: image.view(), color },
        };
        let mut f = *frame;
        if let Some(image) = &self.diffuse {
            f.diffuse = replace(&frame.diffuse, image);
        }
        if let (Some(r), Some(image)) = (&frame.reflection, &self.reflection) {
            f.reflection = Some(replace(r, image));
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::image::ImageView;

    const W: usize = 8;
    const H: usize = 4;

    /// Beauty, diffuse, reflection, normal and id buffers.
    type Buffers = (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>);

    /// Beauty = (D0 + R0) × `gain` on id 1 (left half; × 1 / `gain` on every other pixel)
    /// and × `gain_right` on id 2.
    fn buffers(gain: f32, gain_right: f32) -> Buffers {
        let (mut beauty, mut diffuse, mut refl, mut normal, mut ids) = (vec![], vec![], vec![], vec![], vec![]);
        for y in 0..H {
            for x in 0..W {
                let d = [0.2 + 0.01 * x as f32, 0.3, 0.1 + 0.02 * y as f32];
                let r = [0.05, 0.1, 0.02 * x as f32];
                let g = match (x < W / 2, (x + y) % 2 == 0) {
                    (true, true) => gain,
                    (true, false) => 1.0 / gain,
                    (false, _) => gain_right,
                };
                beauty.extend((0..3).map(|c| (d[c] + r[c]) * g).chain([1.0]));
                diffuse.extend(d);
                refl.extend(r);
                normal.extend([0.0, 0.0, 1.0]);
                ids.push(if x < W / 2 { 1.0 } else { 2.0 });
            }
        }
        (beauty, diffuse, refl, normal, ids)
    }

    fn frame<'a>(b: &'a [f32], d: &'a [f32], r: &'a [f32], n: &'a [f32], ids: &'a [f32]) -> FrameInputs<'a> {
        let v = |data: &'a [f32], c: usize| ImageView::packed("test", data, W, H, c).unwrap();
        let mut f = FrameInputs::new(v(b, 4), ShadingInput::Total { shading: v(d, 3), color: None }, v(n, 3));
        f.reflection = Some(ShadingInput::Total { shading: v(r, 3), color: None });
        f.id = Some(v(ids, 1));
        f
    }

    #[test]
    fn balanced_passes_sum_to_the_beauty_and_emission_is_left_alone() {
        // Id 1: the beauty is the passes' sum × 1.05 or × 1 / 1.05 (a denoiser's correction,
        // of geometric mean 1); id 2: × 1.6 (something the passes lack).
        let (b, d, r, n, ids) = buffers(1.05, 1.6);
        let f = frame(&b, &d, &r, &n, &ids);
        let bal = BalancedPasses::new(&f).unwrap();
        assert_eq!(bal.report.balanced, vec![1.0]);
        assert_eq!(bal.report.unbalanced.len(), 1);
        assert_eq!(bal.report.unbalanced[0].0, 2.0);
        assert!((bal.report.unbalanced[0].1 - 1.6).abs() < 1e-3, "{:?}", bal.report.unbalanced);
        let g = bal.apply(&f);
        for y in 0..H {
            for x in 0..W {
                let sum = g.diffuse.total_at(x, y) + g.reflection.as_ref().unwrap().total_at(x, y);
                let i = Vec3::from_slice(&f.beauty.pixel(x, y)[..3]);
                if x < W / 2 {
                    assert!((sum - i).abs().max_element() <= 1e-6, "({x},{y}): {sum} vs {i}");
                    assert!(sum != f.diffuse.total_at(x, y) + f.reflection.unwrap().total_at(x, y));
                } else {
                    assert_eq!(g.diffuse.total_at(x, y), f.diffuse.total_at(x, y));
                    assert_eq!(g.reflection.unwrap().total_at(x, y), f.reflection.unwrap().total_at(x, y));
                }
            }
        }
    }

    #[test]
    fn a_uniform_excess_of_the_beauty_does_not_scale_the_passes() {
        // The beauty 5 % above the passes everywhere on id 1 (a faint emission): within the
        // gate, and divided out by the geometric mean.
        let (mut b, d, r, n, ids) = buffers(1.0, 1.0);
        b.iter_mut().enumerate().filter(|(i, _)| i % 4 != 3).for_each(|(_, v)| *v *= 1.05);
        let f = frame(&b, &d, &r, &n, &ids);
        let bal = BalancedPasses::new(&f).unwrap();
        assert_eq!(bal.report.balanced, vec![1.0, 2.0]);
        let g = bal.apply(&f);
        for y in 0..H {
            for x in 0..W {
                let (got, want) = (g.diffuse.total_at(x, y), f.diffuse.total_at(x, y));
                assert!((got - want).abs().max_element() <= 1e-6 * want.max_element(), "({x},{y}): {got} vs {want}");
            }
        }
    }

    #[test]
    fn a_beauty_that_is_the_passes_sum_copies_nothing() {
        let (b, d, r, n, ids) = buffers(1.0, 1.0);
        let f = frame(&b, &d, &r, &n, &ids);
        let bal = BalancedPasses::new(&f).unwrap();
        assert_eq!(bal.report.balanced, vec![1.0, 2.0]);
        assert!(bal.diffuse.is_none() && bal.reflection.is_none());
        let g = bal.apply(&f);
        assert!(g.diffuse.total_at(3, 2) == f.diffuse.total_at(3, 2));
    }

    #[test]
    fn the_ratio_is_clamped_and_unknown_channels_stay() {
        assert_eq!(channel_ratio(10.0, 1.0), Some(BALANCE_RANGE.1));
        assert_eq!(channel_ratio(0.1, 1.0), Some(BALANCE_RANGE.0));
        assert_eq!(channel_ratio(1.0, 0.0), None);
        assert_eq!(channel_ratio(f32::NAN, 1.0), None);
        assert_eq!(channel_ratio(0.0, 1.0), None);
    }

    #[test]
    fn the_result_does_not_depend_on_the_thread_count() {
        let (b, d, r, n, ids) = buffers(0.97, 1.02);
        let f = frame(&b, &d, &r, &n, &ids);
        let runs: Vec<Vec<u32>> = [1, 3]
            .iter()
            .map(|&t| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap();
                let bal = pool.install(|| BalancedPasses::new(&f).unwrap());
                let (d, r) = (bal.diffuse.as_ref().unwrap(), bal.reflection.as_ref().unwrap());
                d.data.iter().chain(r.data.iter()).map(|v| v.to_bits()).collect()
            })
            .collect();
        assert_eq!(runs[0], runs[1]);
    }
}
