//! A material's shading tabulated over the sphere of normals, for rendering large buffers.
//!
//! Without per-pixel modulation, what [`super::render`] computes at a pixel depends on its
//! normal alone: `s(n) = Σ_k (α_k + h_k(θ)) · M_k(R⁻¹ ω_k(n))`. A [`ShadingTable`] holds
//! `s` (or each component's term apart, where a colour texture multiplies one of them) at
//! the texel centres of an octahedral map of the unit sphere (Engelhardt and Dachsbacher,
//! "Octahedron environment maps", VMV 2008; the encoding of Cigolle et al., JCGT 2014):
//!
//! ```text
//! p = (n_x, n_y) / (|n_x| + |n_y| + |n_z|)                       (n_z ≥ 0)
//! p = ((1 − |p_y|) sign p_x, (1 − |p_x|) sign p_y)                 (n_z < 0, folded)
//! ```
//!
//! so that a pixel costs one division and a bilinear read of four texels instead of the
//! warp, the rotation and two dual-paraboloid lookups. The front hemisphere (the normals a
//! camera sees) fills the inner diamond `|p_x| + |p_y| ≤ 1`; near the view axis a texel
//! spans `2/side` rad of normal, as a pixel of a MatCap of `side` pixels does. The
//! encoding needs no unit normal (the division normalises), and every direction has a
//! texel, so a table shades every normal the exact path shades.
//!
//! Building the table shades `side²` normals (the exact path's cost for that many pixels);
//! [`Lookup::Auto`] builds one only where the buffer has more pixels than that. The table's
//! error against the exact path, and its speed, are in `benches/matcap.rs`.

use super::render::{component_value, Material};
use glam::{Quat, Vec2, Vec3};
use rayon::prelude::*;

/// Texels per side of the tables [`Lookup::Auto`] builds. Measured in `benches/matcap.rs` (an
/// 800² MatCap, lighting turned, rougher): 512 has the largest error of 1024 (0.9 % of the
/// peak, at the rim) and builds in a quarter of its time; 256 reads from a table that stays in
/// cache but triples the mean error.
pub const DEFAULT_TABLE_SIDE: usize = 512;

/// Smallest table side (below it the bilinear reads would blur any MatCap).
pub const MIN_TABLE_SIDE: usize = 16;

/// How [`super::render::render_with`] evaluates the shading of a pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Lookup {
    /// Every pixel shaded from the maps.
    Exact,
    /// Every pixel read from a [`ShadingTable`] of this side, built for the call.
    Table(usize),
    /// A table of [`DEFAULT_TABLE_SIDE`] where the buffer has more pixels than the tables
    /// (of all the materials) have texels, the maps otherwise.
    #[default]
    Auto,
}

impl Lookup {
    /// The table side to build for `pixels` normals and `materials` materials, if any.
    pub fn table_side(self, pixels: usize, materials: usize) -> Option<usize> {
        match self {
            Lookup::Exact => None,
            Lookup::Table(side) => Some(side.max(MIN_TABLE_SIDE)),
            Lookup::Auto => {
                let texels = DEFAULT_TABLE_SIDE * DEFAULT_TABLE_SIDE * materials.max(1);
                (pixels > texels).then_some(DEFAULT_TABLE_SIDE)
            }
        }
    }
}

/// What one texel holds: the two components summed, or apart.
#[derive(Debug, Clone, PartialEq)]
enum Texels {
    Sum(Vec<[f32; 3]>),
    Split { low: Vec<[f32; 3]>, high: Vec<[f32; 3]> },
}

/// A [`Material`] under a lighting rotation, tabulated over an octahedral map of normals
/// (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct ShadingTable {
    side: usize,
    texels: Texels,
}

/// The octahedral coordinates `p ∈ [−1, 1]²` of direction `n` (any length but zero).
#[inline(always)]
pub fn encode(n: Vec3) -> Vec2 {
    let s = n.x.abs() + n.y.abs() + n.z.abs();
    let p = Vec2::new(n.x / s, n.y / s);
    if n.z >= 0.0 {
        p
    } else {
        Vec2::new((1.0 - p.y.abs()).copysign(p.x), (1.0 - p.x.abs()).copysign(p.y))
    }
}

/// The unit direction of octahedral coordinates `p ∈ [−1, 1]²` (the inverse of [`encode`]).
pub fn decode(p: Vec2) -> Vec3 {
    let z = 1.0 - p.x.abs() - p.y.abs();
    let xy = if z >= 0.0 { p } else { Vec2::new((1.0 - p.y.abs()).copysign(p.x), (1.0 - p.x.abs()).copysign(p.y)) };
    Vec3::new(xy.x, xy.y, z).normalize()
}

impl ShadingTable {
    /// Tabulates `material` under the lighting rotation whose inverse is `inverse`, with the
    /// components apart when `split` (a colour texture will multiply one of them).
    pub fn build(material: &Material, inverse: Quat, side: usize, split: bool) -> ShadingTable {
        let side = side.max(MIN_TABLE_SIDE);
        let centre = |i: usize| -1.0 + (i as f32 + 0.5) * 2.0 / side as f32;
        let shade_row = |y: usize, low: &mut [[f32; 3]], high: Option<&mut [[f32; 3]]>| {
            let mut high = high;
            for x in 0..side {
                let n = decode(Vec2::new(centre(x), centre(y)));
                let l = component_value(&material.low, n, inverse);
                let h = component_value(&material.high, n, inverse);
                match high.as_deref_mut() {
                    Some(hr) => {
                        low[x] = l.to_array();
                        hr[x] = h.to_array();
                    }
                    None => low[x] = (l + h).to_array(),
                }
            }
        };
        let texels = if split {
            let (mut low, mut high) = (vec![[0.0; 3]; side * side], vec![[0.0; 3]; side * side]);
            low.par_chunks_mut(side)
                .zip(high.par_chunks_mut(side))
                .enumerate()
                .for_each(|(y, (l, h))| shade_row(y, l, Some(h)));
            Texels::Split { low, high }
        } else {
            let mut sum = vec![[0.0; 3]; side * side];
            sum.par_chunks_mut(side).enumerate().for_each(|(y, s)| shade_row(y, s, None));
            Texels::Sum(sum)
        };
        ShadingTable { side, texels }
    }

    /// Texels per side.
    pub fn side(&self) -> usize {
        self.side
    }

    /// Whether the components are held apart.
    pub fn is_split(&self) -> bool {
        matches!(self.texels, Texels::Split { .. })
    }

    /// The first texel (of the 2 × 2 the bilinear read takes) and the weights along x and
    /// y of the read at normal `n`.
    #[inline(always)]
    fn taps(&self, n: Vec3) -> (usize, f32, f32) {
        let p = encode(n);
        let half = self.side as f32 * 0.5;
        let last = (self.side - 1) as f32;
        let fx = ((p.x + 1.0) * half - 0.5).max(0.0).min(last);
        let fy = ((p.y + 1.0) * half - 0.5).max(0.0).min(last);
        // fx, fy ≥ 0: truncation is the floor (and needs no libm call).
        let max_corner = (self.side - 2) as i32;
        let (x0, y0) = ((fx as i32).min(max_corner), (fy as i32).min(max_corner));
        ((y0 * self.side as i32 + x0) as usize, fx - x0 as f32, fy - y0 as f32)
    }

    /// The shading at normal `n` (any non-zero length), each component multiplied by its
    /// texture (`low_texture`, `high_texture`). Only a split table holds the components
    /// apart: a summed one is built where there are no textures, and ignores them.
    #[inline(always)]
    pub fn shade(&self, n: Vec3, low_texture: Vec3, high_texture: Vec3) -> Vec3 {
        let (i, tx, ty) = self.taps(n);
        match &self.texels {
            Texels::Sum(t) => self.read(t, i, tx, ty),
            Texels::Split { low, high } => {
                self.read(low, i, tx, ty) * low_texture + self.read(high, i, tx, ty) * high_texture
            }
        }
    }

    /// Shades one row of normals (`channels` samples a pixel, the first three the normal)
    /// into `out` (3 samples a pixel) from a summed table: the loop of a render without ids
    /// or modulation. Pixels whose normal is zero or not finite get 0 and are counted in the
    /// second number returned; the first counts the others.
    pub fn shade_row(&self, normals: &[f32], channels: usize, out: &mut [f32]) -> (usize, usize) {
        // Compiled for the machine's widest vector unit (as recompositing's row kernel is):
        // the same operations, so the same bytes, on every one.
        struct Row<'t, 'n, 'o> {
            table: &'t ShadingTable,
            normals: &'n [f32],
            channels: usize,
            out: &'o mut [f32],
        }
        impl pulp::WithSimd for Row<'_, '_, '_> {
            type Output = (usize, usize);
            #[inline(always)]
            fn with_simd<S: pulp::Simd>(self, _: S) -> Self::Output {
                self.table.shade_row_body(self.normals, self.channels, self.out)
            }
        }
        pulp::Arch::new().dispatch(Row { table: self, normals, channels, out })
    }

    /// [`Self::shade_row`]'s body.
    #[inline(always)]
    fn shade_row_body(&self, normals: &[f32], channels: usize, out: &mut [f32]) -> (usize, usize) {
        const LANES: usize = 64;
        let Texels::Sum(t) = &self.texels else {
            let mut counts = (0, 0);
            for (p, o) in normals.chunks_exact(channels).zip(out.chunks_exact_mut(3)) {
                let n = Vec3::new(p[0], p[1], p[2]);
                if n.is_finite() && n.length_squared() > 1e-12 {
                    o.copy_from_slice(&self.shade(n, Vec3::ONE, Vec3::ONE).to_array());
                    counts.0 += 1;
                } else {
                    o.fill(0.0);
                    counts.1 += 1;
                }
            }
            return counts;
        };
        let mut counts = (0, 0);
        let (mut index, mut tx, mut ty, mut valid) = ([0u32; LANES], [0f32; LANES], [0f32; LANES], [false; LANES]);
        let mut xyz = [[0f32; LANES]; 3];
        for (pixels, outs) in normals.chunks(LANES * channels).zip(out.chunks_mut(LANES * 3)) {
            let m = outs.len() / 3;
            for (k, p) in pixels.chunks_exact(channels).enumerate().take(m) {
                (xyz[0][k], xyz[1][k], xyz[2][k]) = (p[0], p[1], p[2]);
            }
            // The octahedral coordinates, the corner texel and the weights of each lane.
            for k in 0..m {
                let (x, y, z) = (xyz[0][k], xyz[1][k], xyz[2][k]);
                // Finite and non-zero, as the exact path asks (NaN fails both comparisons).
                let l2 = x * x + y * y + z * z;
                valid[k] = l2 > 1e-12 && l2 < f32::INFINITY;
                let (i, fx, fy) = self.taps(Vec3::new(x, y, z));
                (index[k], tx[k], ty[k]) = (i as u32, fx, fy);
            }
            for k in 0..m {
                let o = &mut outs[k * 3..k * 3 + 3];
                if !valid[k] {
                    o.fill(0.0);
                    counts.1 += 1;
                    continue;
                }
                let v = self.read(t, index[k] as usize, tx[k], ty[k]);
                o.copy_from_slice(&v.to_array());
                counts.0 += 1;
            }
        }
        counts
    }

    /// The bilinear read of `t` from texel `i` with weights `tx`, `ty`.
    #[inline(always)]
    fn read(&self, t: &[[f32; 3]], i: usize, tx: f32, ty: f32) -> Vec3 {
        let (top, bottom) = (&t[i..i + 2], &t[i + self.side..i + self.side + 2]);
        let (a, b) = (Vec3::from_array(top[0]), Vec3::from_array(top[1]));
        let (c, d) = (Vec3::from_array(bottom[0]), Vec3::from_array(bottom[1]));
        let (u, v) = (a + (b - a) * tx, c + (d - c) * tx);
        u + (v - u) * ty
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_octahedral_encoding_round_trips_every_direction() {
        let mut worst = 0.0f32;
        for i in 0..64 {
            for j in 0..128 {
                let theta = (i as f32 + 0.5) / 64.0 * std::f32::consts::PI;
                let phi = j as f32 / 128.0 * std::f32::consts::TAU;
                let n = Vec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
                let p = encode(n * 3.0);
                assert!(p.x.abs() <= 1.0 && p.y.abs() <= 1.0, "{p} out of the square for {n}");
                worst = worst.max(decode(p).angle_between(n));
            }
        }
        assert!(worst < 1e-3, "round trip off by {worst} rad");
    }

    #[test]
    fn auto_builds_a_table_only_for_buffers_larger_than_the_tables() {
        let texels = DEFAULT_TABLE_SIDE * DEFAULT_TABLE_SIDE;
        assert_eq!(Lookup::Auto.table_side(texels, 1), None);
        assert_eq!(Lookup::Auto.table_side(texels + 1, 1), Some(DEFAULT_TABLE_SIDE));
        assert_eq!(Lookup::Auto.table_side(texels + 1, 2), None);
        assert_eq!(Lookup::Exact.table_side(usize::MAX, 1), None);
        assert_eq!(Lookup::Table(4).table_side(1, 1), Some(MIN_TABLE_SIDE));
    }
}
