//! Outlier rejection in an object's reflection samples, before partial reconstruction.
//!
//! A path-traced reflection pass carries fireflies: isolated pixels many times brighter than
//! everything around them (a rare light path found by one sample). Partial reconstruction
//! interpolates every polygon corner over its polygons, so one firefly spreads over the
//! texels of up to four polygons and reaches every edited pixel whose new reflection vector
//! lands there.
//!
//! A sample whose brightest component exceeds [`FIREFLY_RATIO`] times the brightest
//! component of every usable 8-neighbour (at least [`MIN_NEIGHBOURS`] of them) is replaced,
//! for reconstruction only, by the component-wise median of those neighbours. A reflected
//! light covers several pixels (the pixel filter alone spreads a point over its
//! neighbours), so its pixels have bright neighbours and are kept; a light whose image is a
//! single pixel far brighter than all eight neighbours cannot be told from a firefly and is
//! treated as one. The recomposited image keeps the pass as rendered wherever the
//! reflection is not reshaded.

use super::pixels::ObjectPixels;
use glam::Vec3;
use rayon::prelude::*;

/// A sample brighter than this many times its brightest usable neighbour is an outlier.
pub const FIREFLY_RATIO: f32 = 4.0;

/// Fewest usable neighbours for a sample to be judged (object borders keep their samples).
pub const MIN_NEIGHBOURS: usize = 4;

/// Brightness of a sample: its largest component.
#[inline]
fn brightness(v: Vec3) -> f32 {
    v.max_element()
}

/// Replaces the outliers among the usable samples (`rectified` set) of `px` by the median of
/// their usable neighbours; returns how many were replaced. The decisions read only the
/// original values, so the result does not depend on the order (or the thread count).
pub fn reject_fireflies(px: &mut ObjectPixels) -> usize {
    let (w, h) = (px.width, px.height);
    if w < 2 || h < 2 {
        return 0;
    }
    let replaced: Vec<(usize, Vec3)> = {
        let px = &*px;
        (0..h)
            .into_par_iter()
            .flat_map_iter(|y| {
                (0..w).filter_map(move |x| {
                    let k = y * w + x;
                    px.rectified[k]?;
                    let b = brightness(px.value[k]);
                    if b.is_nan() || b <= 0.0 {
                        return None;
                    }
                    let mut near = [Vec3::ZERO; 8];
                    let mut n = 0;
                    let mut brightest = f32::NEG_INFINITY;
                    for dy in -1i64..=1 {
                        for dx in -1i64..=1 {
                            let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                            if (dx, dy) == (0, 0) || nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                                continue;
                            }
                            let q = ny as usize * w + nx as usize;
                            if px.rectified[q].is_some() {
                                near[n] = px.value[q];
                                brightest = brightest.max(brightness(px.value[q]));
                                n += 1;
                            }
                        }
                    }
                    (n >= MIN_NEIGHBOURS && b > FIREFLY_RATIO * brightest.max(0.0)).then(|| (k, median(&near[..n])))
                })
            })
            .collect()
    };
    for &(k, v) in &replaced {
        px.value[k] = v;
    }
    replaced.len()
}

/// Component-wise median (the mean of the two middle values for an even count).
fn median(values: &[Vec3]) -> Vec3 {
    let mut out = [0.0f32; 3];
    for (c, o) in out.iter_mut().enumerate() {
        let mut v: Vec<f32> = values.iter().map(|p| p[c]).collect();
        v.sort_by(f32::total_cmp);
        let m = v.len() / 2;
        *o = if v.len() % 2 == 1 { v[m] } else { 0.5 * (v[m - 1] + v[m]) };
    }
    Vec3::from_array(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::reflection::pixels::PartialReport;

    /// A `w × h` object, every pixel usable, with the given brightness per pixel.
    fn object(w: usize, h: usize, value: impl Fn(usize, usize) -> f32) -> ObjectPixels {
        ObjectPixels {
            x0: 0,
            y0: 0,
            width: w,
            height: h,
            rectified: vec![Some(Vec3::Z); w * h],
            normal: vec![Vec3::Z; w * h],
            value: (0..w * h).map(|k| Vec3::splat(value(k % w, k / w))).collect(),
            depth: vec![1.0; w * h],
            report: PartialReport::default(),
        }
    }

    #[test]
    fn an_isolated_spike_takes_its_neighbours_median() {
        let mut px = object(9, 7, |x, y| if (x, y) == (4, 3) { 60.0 } else { 1.0 + 0.01 * x as f32 });
        assert_eq!(reject_fireflies(&mut px), 1);
        let v = px.value[3 * 9 + 4];
        assert!((v.x - 1.04).abs() < 1e-6, "{v}");
        // Nothing else moved.
        assert!((0..63).filter(|&k| k != 31).all(|k| px.value[k].x == 1.0 + 0.01 * (k % 9) as f32));
    }

    #[test]
    fn a_light_spread_over_several_pixels_is_kept() {
        // A Gaussian glint of peak 1e4 (sigma 0.8 px) on a dim background.
        let glint = |x: usize, y: usize| {
            let (dx, dy) = (x as f32 - 5.0, y as f32 - 4.0);
            0.5 + 1e4 * (-(dx * dx + dy * dy) / (2.0 * 0.8 * 0.8)).exp()
        };
        let mut px = object(11, 9, glint);
        let before = px.value.clone();
        assert_eq!(reject_fireflies(&mut px), 0);
        assert_eq!(px.value, before);
    }

    #[test]
    fn border_samples_and_unusable_neighbours_are_not_judged() {
        // A spike in a corner has 3 neighbours (< MIN_NEIGHBOURS); a spike whose neighbours
        // are unusable has none.
        let mut px = object(6, 6, |x, y| if (x, y) == (0, 0) || (x, y) == (3, 3) { 50.0 } else { 1.0 });
        for (dx, dy) in [(-1i64, -1i64), (0, -1), (1, -1), (-1, 0), (1, 0)] {
            px.rectified[((3 + dy) * 6 + 3 + dx) as usize] = None;
        }
        assert_eq!(reject_fireflies(&mut px), 0);
        assert_eq!(px.value[0].x, 50.0);
        assert_eq!(px.value[3 * 6 + 3].x, 50.0);
    }
}
