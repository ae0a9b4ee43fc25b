//! The reflection map as recompositing reads it: every texel's four numbers as IEEE 754
//! half-precision floats, 8 bytes a texel instead of 16.
//!
//! Recompositing reads one bilinear footprint of the reflection map per reshaded pixel, all
//! over the map. At the default size those reads are a large part of its memory traffic
//! (BENCHMARKS.md, "Recompositing both terms against the floor"); half-float texels halve
//! it, and a footprint's two texel pairs more often share a cache line. Half floats are the
//! usual storage of prefiltered environment maps: their relative rounding error, at most
//! 2⁻¹¹ ≈ 4.9e-4, is far below the reconstruction's own error.
//!
//! # Encoding
//!
//! Each channel `c` has a power-of-two scale `2^k_c`, chosen from the channel's largest
//! magnitude `m` so that `m / 2^k_c` lies in [2¹⁴, 2¹⁵): any finite map fits the half range
//! (±65504), however bright, and a dark map keeps its precision. A texel channel `v` is
//! stored as the half nearest to `v / 2^k_c` (round to nearest even); values that would be
//! subnormal halves, more than 2²⁸ times smaller than the channel's largest, are stored as
//! zero. Non-finite values are stored as zero (reconstructed maps have none).
//!
//! Decoding is exact: with no subnormal, infinite or NaN half stored, a half's exponent and
//! mantissa bits shifted into place and rebased by `112 + k_c` in the exponent field give
//! `h · 2^k_c` as an f32, in integer operations that vectorize.

use super::map::{Footprint, MapGeometry, SphereMap};
use glam::{Vec3, Vec4};
use half::f16;

/// A dual-paraboloid map of four-channel texels in half precision (layout of
/// [`super::map`]).
#[derive(Debug, Clone, PartialEq)]
pub struct HalfMap {
    geometry: MapGeometry,
    texels: Vec<[u16; 4]>,
    /// Per channel, `(112 + k_c) << 23`: what decoding adds to a half's shifted exponent.
    exponent_bias: [u32; 4],
}

/// Smallest and largest channel scale exponent: decoded values then stay normal f32.
const MIN_SCALE_EXPONENT: i32 = -112;
const MAX_SCALE_EXPONENT: i32 = 112;

/// Largest finite half's bits (65504).
const MAX_HALF_BITS: u16 = 0x7bff;

impl HalfMap {
    /// `map` in half precision (see the module documentation).
    pub fn of(map: &SphereMap<Vec4>) -> HalfMap {
        let mut largest = [0f32; 4];
        for t in map.texels() {
            for (m, v) in largest.iter_mut().zip(t.to_array()) {
                if v.is_finite() {
                    *m = m.max(v.abs());
                }
            }
        }
        let exponents = largest.map(scale_exponent);
        let texels = map
            .texels()
            .iter()
            .map(|t| {
                let v = t.to_array();
                std::array::from_fn(|c| encode(v[c], exponents[c]))
            })
            .collect();
        HalfMap { geometry: *map.geometry(), texels, exponent_bias: exponents.map(|k| ((112 + k) as u32) << 23) }
    }

    #[inline]
    pub fn geometry(&self) -> &MapGeometry {
        &self.geometry
    }

    /// Texels per face side.
    #[inline]
    pub fn size(&self) -> usize {
        self.geometry.size()
    }

    /// The stored texels (half bits), in the layout of [`super::map`].
    #[inline]
    pub fn texels(&self) -> &[[u16; 4]] {
        &self.texels
    }

    /// Texel `k`, decoded.
    #[inline(always)]
    pub fn get(&self, k: usize) -> Vec4 {
        let (t, b) = (self.texels[k], self.exponent_bias);
        Vec4::new(decode(t[0], b[0]), decode(t[1], b[1]), decode(t[2], b[2]), decode(t[3], b[3]))
    }

    /// Bilinear lookup over a footprint of this map's geometry (see
    /// [`MapGeometry::footprint`]), blended in the order of [`SphereMap::sample_footprint`].
    #[inline(always)]
    pub fn sample_footprint(&self, f: Footprint) -> Vec4 {
        let [a, b, c, d] = f.taps(self.geometry.size());
        self.get(a.0) * a.1 + self.get(b.0) * b.1 + self.get(c.0) * c.1 + self.get(d.0) * d.1
    }

    /// Bilinear lookup in direction `d` (unit), continuous across the seam.
    #[inline]
    pub fn sample(&self, d: Vec3) -> Vec4 {
        let (face, uv) = MapGeometry::locate(d);
        self.sample_footprint(self.geometry.footprint(face, uv))
    }
}

/// The scale exponent of a channel whose largest magnitude is `m`: `m / 2^k` in [2¹⁴, 2¹⁵).
fn scale_exponent(m: f32) -> i32 {
    if m < f32::MIN_POSITIVE {
        return 0;
    }
    let e = ((m.to_bits() >> 23) & 0xff) as i32 - 127;
    (e - 14).clamp(MIN_SCALE_EXPONENT, MAX_SCALE_EXPONENT)
}

/// `v / 2^k` as half bits: round to nearest even, subnormals and non-finite values to zero,
/// magnitudes beyond the half range to ±65504.
fn encode(v: f32, k: i32) -> u16 {
    if !v.is_finite() {
        return 0;
    }
    // 2^−k by its bits: −k is within the normal exponents (k in [−112, 112]).
    let scaled = v * f32::from_bits(((127 - k) as u32) << 23);
    let h = f16::from_f32(scaled).to_bits();
    let (sign, magnitude) = (h & 0x8000, h & 0x7fff);
    if magnitude < 0x0400 {
        0
    } else {
        sign | magnitude.min(MAX_HALF_BITS)
    }
}

/// Half bits `h` (zero or normal) times `2^k`, with `bias = (112 + k) << 23`.
#[inline(always)]
fn decode(h: u16, bias: u32) -> f32 {
    let magnitude = (h & 0x7fff) as u32;
    let sign = ((h & 0x8000) as u32) << 16;
    let bits = if magnitude == 0 { 0 } else { (magnitude << 13) + bias };
    f32::from_bits(sign | bits)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decoding_is_exact_for_every_normal_half_at_every_scale() {
        for k in [MIN_SCALE_EXPONENT, -20, 0, 7, MAX_SCALE_EXPONENT] {
            let bias = ((112 + k) as u32) << 23;
            let scale = 2f64.powi(k);
            for bits in (0u16..=u16::MAX).filter(|b| (b & 0x7fff) >= 0x0400 && (b & 0x7fff) <= MAX_HALF_BITS) {
                let expected = f16::from_bits(bits).to_f64() * scale;
                assert_eq!(decode(bits, bias) as f64, expected, "half bits {bits:#06x}, scale 2^{k}");
            }
            assert_eq!(decode(0, bias).to_bits(), 0);
            assert_eq!(decode(0x8000, bias).to_bits(), 0x8000_0000);
        }
    }

    /// xorshift64*, uniform in [0, 1).
    fn uniform(state: &mut u64) -> f32 {
        *state ^= *state >> 12;
        *state ^= *state << 25;
        *state ^= *state >> 27;
        ((state.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 40) as f32) / (1u64 << 24) as f32
    }

    fn map_of(values: impl FnMut(usize) -> Vec4) -> SphereMap<Vec4> {
        let g = MapGeometry::new(16).unwrap();
        SphereMap::from_texels(g, (0..g.len()).map(values).collect()).unwrap()
    }

    #[test]
    fn every_texel_round_trips_within_half_precision_at_any_brightness() {
        // A map's channels of very different ranges: ordinary radiance, a sun a billion times
        // brighter than the half range, a map darker than the smallest normal half, and
        // angles in [0, π].
        let mut s = 0x9e37_79b9_7f4a_7c15;
        for range in [1.0f32, 3e13, 2e-9] {
            let map = map_of(|_| {
                let v = uniform(&mut s);
                Vec4::new(range * v, range * v * v * v, -range * v, std::f32::consts::PI * uniform(&mut s))
            });
            let half = HalfMap::of(&map);
            let largest = map.texels().iter().fold(Vec4::ZERO, |m, t| m.max(t.abs()));
            for (k, t) in map.texels().iter().enumerate() {
                let d = half.get(k);
                for c in 0..4 {
                    let (v, got) = (t[c], d[c]);
                    // Relative rounding 2⁻¹¹, or flushed to zero far below the channel's largest.
                    let ok = (got - v).abs() <= v.abs() * 2f32.powi(-11)
                        || (got == 0.0 && v.abs() < largest[c] * 2f32.powi(-27));
                    assert!(ok, "range {range}, texel {k}, channel {c}: {v} came back as {got}");
                }
            }
        }
    }

    #[test]
    fn non_finite_texels_are_stored_as_zero_and_zero_maps_stay_zero() {
        let map = map_of(|k| if k == 3 { Vec4::new(f32::NAN, f32::INFINITY, 1.0, 0.0) } else { Vec4::ZERO });
        let half = HalfMap::of(&map);
        assert_eq!(half.get(3), Vec4::new(0.0, 0.0, 1.0, 0.0));
        assert!(half.texels().iter().enumerate().all(|(k, t)| k == 3 || *t == [0; 4]));
    }

    #[test]
    fn bilinear_lookups_match_the_full_precision_map_to_half_precision() {
        let g = MapGeometry::new(32).unwrap();
        let map = SphereMap::from_texels(
            g,
            (0..g.len()).map(|k| Vec4::new(1.0 + (k % 7) as f32, 0.5, 2.0 + (k % 3) as f32, 0.1)).collect(),
        )
        .unwrap();
        let half = HalfMap::of(&map);
        let mut s = 7;
        for _ in 0..1000 {
            let d = Vec3::new(uniform(&mut s) - 0.5, uniform(&mut s) - 0.5, uniform(&mut s) - 0.5).normalize();
            let (a, b) = (map.sample(d), half.sample(d));
            assert!((a - b).abs().max_element() <= a.abs().max_element() * 1e-3, "direction {d}: {a} against {b}");
        }
    }
}
