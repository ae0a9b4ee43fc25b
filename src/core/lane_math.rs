//! Float helpers written as selects and adds, so that loops over lanes of them vectorize
//! (a float-to-integer cast saturates lane by lane, which does not): the texel addressing
//! of recompositing's map lookups and of partial reconstruction's rasteriser.

/// 2²³: from there on every f32 is an integer.
const TWO_POW_23: f32 = 8_388_608.0;

/// `clamp(v, 0, max) as usize as f32` for `0 ≤ max < 2²³` ([`MapGeometry::footprint`](crate::core::reflection::map::MapGeometry::footprint)'s
/// texel), in operations that vectorize (a float-to-integer cast saturates lane by lane).
/// NaN gives 0, as the cast does.
#[inline(always)]
pub fn floor_in(v: f32, max: f32) -> f32 {
    // `max`/`min` drop NaN, so the result is always in [0, max].
    let v = v.max(0.0).min(max);
    // Adding and removing 2²³ rounds to the nearest integer; one less if that rounded up.
    let r = (v + TWO_POW_23) - TWO_POW_23;
    if r > v {
        r - 1.0
    } else {
        r
    }
}

/// The integer value of a float holding an integer in [0, 2²³) (see [`floor_in`]): its
/// mantissa bits once 2²³ is added.
#[inline(always)]
pub fn small_int(v: f32) -> i32 {
    ((v + TWO_POW_23).to_bits() - TWO_POW_23.to_bits()) as i32
}

/// `f32::clamp` for `lo ≤ hi` (NaN stays NaN), written as selects so that it vectorizes.
#[inline(always)]
pub fn clamp(v: f32, lo: f32, hi: f32) -> f32 {
    let v = if v < lo { lo } else { v };
    if v > hi {
        hi
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::test_rng::Rng;

    #[test]
    fn floor_in_is_the_clamped_truncation() {
        let mut rng = Rng(3);
        let mut values: Vec<f32> = (0..100_000).map(|_| -10.0 + 610.0 * rng.unit()).collect();
        values.extend((0..520).map(|i| i as f32));
        values.extend([-0.0, 0.5, 1.0 - f32::EPSILON, 509.99997, 510.0, 511.0, 1e30, -1e30, f32::INFINITY]);
        values.extend([f32::NEG_INFINITY, f32::NAN, 8.0 - 1e-6, 4094.9998, 4094.0]);
        for max in [510.0f32, 4094.0, 6.0] {
            for &v in &values {
                let want = v.clamp(0.0, max) as usize;
                let got = floor_in(v, max);
                assert_eq!(got, want as f32, "{v} in [0, {max}]");
                assert_eq!(small_int(got), want as i32, "{v}");
            }
        }
    }
}
