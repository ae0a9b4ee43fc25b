//! SplitMix64: the deterministic generator of the unit tests' data.

/// SplitMix64, giving values in [-1, 1).
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }

    /// A value in [0, 1) as `f32`.
    pub fn unit(&mut self) -> f32 {
        (0.5 * (self.next() + 1.0)) as f32
    }

    /// A value in [lo, hi) as `f32`.
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }

    /// A unit vector, uniform over the sphere (rejection from the cube).
    pub fn direction(&mut self) -> glam::Vec3 {
        loop {
            let v = glam::Vec3::new(self.range(-1.0, 1.0), self.range(-1.0, 1.0), self.range(-1.0, 1.0));
            if (0.01..1.0).contains(&v.length_squared()) {
                return v.normalize();
            }
        }
    }
}
