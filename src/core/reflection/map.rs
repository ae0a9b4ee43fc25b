//! Dual-paraboloid spherical maps (Heidrich & Seidel 1998), the storage of reflection
//! environments.
//!
//! # Layout
//!
//! A map holds two square faces of `size × size` texels, face-major (front, then back),
//! rows top to bottom (`+v` up, like camera space, so row `j` has `v` decreasing with `j`),
//! texels left to right. Texel `(i, j)` of face `f` is at index `f·size² + j·size + i`.
//!
//! Face coordinates `(u, v)` are the paraboloid (equivalently stereographic) coordinates of a
//! camera-space direction `d`:
//!
//! ```text
//! front (d.z ≥ 0): (u, v) = (d.x, d.y) / (1 + d.z)      d = (2u, 2v,  1 − u² − v²) / (1 + u² + v²)
//! back  (d.z < 0): (u, v) = (d.x, d.y) / (1 − d.z)      d = (2u, 2v, −1 + u² + v²) / (1 + u² + v²)
//! ```
//!
//! The front face is centred on +z, the direction toward the viewer (a mirror facing the
//! camera reflects +z); the back face on −z (grazing reflections at silhouettes). Each face's
//! hemisphere is its unit disk `u² + v² ≤ 1`; both faces give the same direction `(u, v, 0)`
//! on the unit circle, the seam.
//!
//! The unit disk is inscribed in the face with [`MARGIN`] texels to spare on every side. A
//! texel inside the disk is *owned*: it is a sample of the environment. A texel outside is
//! a *ghost*: the same formulas give it a direction of the other hemisphere, and its value is
//! a copy, by bilinear interpolation, of the other face at that direction
//! ([`SphereMap::update_ghosts`]). Bilinear lookups near the seam read ghosts, so a lookup is
//! continuous across the seam.
//!
//! The parametrization is conformal (it is a stereographic projection), so a function that
//! is harmonic on the sphere is harmonic in `(u, v)`: hole filling can use a plain five-point
//! Laplacian per face (see `holefill`).

use crate::core::error::{Error, Result};
use glam::{Vec2, Vec3};
use std::ops::{Add, Mul};
use std::sync::{Arc, Mutex};

/// A value built once per map geometry (a ghost table, a hole-filling pyramid, a texel
/// direction table), kept in `cache` for the `keep` geometries used last. A frame of
/// thousands of small objects builds each of its tables once instead of once per object;
/// building one never holds the lock, so threads that miss at once may each build it (the
/// same value), and a poisoned lock only costs the caching.
pub fn shared_by_geometry<T>(
    cache: &Mutex<Vec<Arc<T>>>,
    keep: usize,
    geometry: &MapGeometry,
    geometry_of: impl Fn(&T) -> MapGeometry,
    build: impl FnOnce() -> T,
) -> Arc<T> {
    if let Ok(c) = cache.lock() {
        if let Some(v) = c.iter().find(|v| geometry_of(v) == *geometry) {
            return v.clone();
        }
    }
    let value = Arc::new(build());
    if let Ok(mut c) = cache.lock() {
        if c.len() >= keep {
            c.remove(0);
        }
        c.push(value.clone());
    }
    value
}

/// Texels kept outside the unit disk on each side of a face, so that bilinear lookups and
/// five-point stencils at the seam stay inside the face.
pub const MARGIN: usize = 2;

/// Smallest supported face size.
pub const MIN_SIZE: usize = 8;
/// Largest supported face size.
pub const MAX_SIZE: usize = 4096;

/// One of the two faces of a dual-paraboloid map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Face {
    /// The hemisphere around +z (toward the viewer).
    Front = 0,
    /// The hemisphere around −z.
    Back = 1,
}

impl Face {
    pub const BOTH: [Face; 2] = [Face::Front, Face::Back];

    /// The other face.
    #[inline]
    pub fn other(self) -> Face {
        match self {
            Face::Front => Face::Back,
            Face::Back => Face::Front,
        }
    }

    /// The face that owns direction `d` (front for `d.z ≥ 0`).
    #[inline]
    pub fn of(d: Vec3) -> Face {
        if d.z >= 0.0 {
            Face::Front
        } else {
            Face::Back
        }
    }

    #[inline]
    fn z_sign(self) -> f32 {
        match self {
            Face::Front => 1.0,
            Face::Back => -1.0,
        }
    }
}

/// The texel grid of a dual-paraboloid map: sizes, texel coordinates and directions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MapGeometry {
    size: usize,
}

impl MapGeometry {
    /// A grid of `size × size` texels per face, `MIN_SIZE ≤ size ≤ MAX_SIZE`.
    pub fn new(size: usize) -> Result<MapGeometry> {
        if !(MIN_SIZE..=MAX_SIZE).contains(&size) {
            return Err(Error::invalid_parameter(
                "map_size",
                format!("{size} texels per face is outside [{MIN_SIZE}, {MAX_SIZE}]"),
            ));
        }
        Ok(MapGeometry { size })
    }

    /// Texels per face side.
    #[inline]
    pub fn size(&self) -> usize {
        self.size
    }

    /// Texels of one face, `size²`.
    #[inline]
    pub fn face_len(&self) -> usize {
        self.size * self.size
    }

    /// Texels of both faces, `2·size²`.
    #[inline]
    pub fn len(&self) -> usize {
        2 * self.face_len()
    }

    /// Always false (a map has at least `2·MIN_SIZE²` texels).
    #[inline]
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Distance between texel centres in `(u, v)`: the unit disk spans `size − 2·MARGIN`
    /// texels.
    #[inline]
    pub fn spacing(&self) -> f32 {
        2.0 / (self.size - 2 * MARGIN) as f32
    }

    /// Index of texel `(i, j)` of `face`.
    #[inline]
    pub fn index(&self, face: Face, i: usize, j: usize) -> usize {
        face as usize * self.face_len() + j * self.size + i
    }

    /// Face and texel `(i, j)` of an index.
    #[inline]
    pub fn texel(&self, index: usize) -> (Face, usize, usize) {
        let face = if index < self.face_len() { Face::Front } else { Face::Back };
        let k = index % self.face_len();
        (face, k % self.size, k / self.size)
    }

    /// `(u, v)` of the centre of texel `(i, j)`.
    #[inline]
    pub fn uv(&self, i: usize, j: usize) -> Vec2 {
        let h = self.spacing();
        let c = self.size as f32 * 0.5 - 0.5;
        Vec2::new((i as f32 - c) * h, (c - j as f32) * h)
    }

    /// Continuous texel coordinates `(x, y)` of `(u, v)`: texel `(i, j)`'s centre is at
    /// `(i, j)`.
    #[inline]
    pub fn texel_coords(&self, uv: Vec2) -> Vec2 {
        let h = self.spacing();
        let c = self.size as f32 * 0.5 - 0.5;
        Vec2::new(uv.x / h + c, c - uv.y / h)
    }

    /// Whether texel `(i, j)` lies in the unit disk (a sample of its face's hemisphere).
    #[inline]
    pub fn is_owned(&self, i: usize, j: usize) -> bool {
        self.uv(i, j).length_squared() <= 1.0
    }

    /// Unit direction of face point `(u, v)` (any point of the plane; outside the unit disk
    /// it lies in the other hemisphere).
    #[inline]
    pub fn direction(face: Face, uv: Vec2) -> Vec3 {
        let r2 = uv.length_squared();
        let s = 1.0 / (1.0 + r2);
        Vec3::new(2.0 * uv.x * s, 2.0 * uv.y * s, face.z_sign() * (1.0 - r2) * s)
    }

    /// Unit direction of the centre of texel `(i, j)` of `face`.
    #[inline]
    pub fn texel_direction(&self, face: Face, i: usize, j: usize) -> Vec3 {
        Self::direction(face, self.uv(i, j))
    }

    /// `(u, v)` of unit direction `d` on `face`; finite unless `d` is the pole opposite the
    /// face's centre. For the face that owns `d` the result lies in the unit disk.
    #[inline]
    pub fn face_uv(face: Face, d: Vec3) -> Vec2 {
        Vec2::new(d.x, d.y) / (1.0 + face.z_sign() * d.z)
    }

    /// The face owning unit direction `d` and its `(u, v)` there (in the unit disk).
    #[inline]
    pub fn locate(d: Vec3) -> (Face, Vec2) {
        let face = Face::of(d);
        (face, Self::face_uv(face, d))
    }

    /// Where a ghost texel's value comes from: the other face at the inverted point
    /// `uv / |uv|²`. `None` for owned texels.
    #[inline]
    pub fn ghost_source(&self, face: Face, i: usize, j: usize) -> Option<(Face, Vec2)> {
        let uv = self.uv(i, j);
        let r2 = uv.length_squared();
        (r2 > 1.0).then(|| (face.other(), uv / r2))
    }

    /// The four texels and weights of a bilinear lookup at `(u, v)` on `face`, clamped to the
    /// face. Weights sum to 1.
    #[inline]
    pub fn bilinear(&self, face: Face, uv: Vec2) -> [(usize, f32); 4] {
        self.footprint(face, uv).taps(self.size)
    }

    /// The footprint of a bilinear lookup at `(u, v)` on `face` (what [`Self::bilinear`]
    /// expands into texels and weights).
    #[inline]
    pub fn footprint(&self, face: Face, uv: Vec2) -> Footprint {
        let t = self.texel_coords(uv);
        let max = (self.size - 2) as f32;
        // Clamping before the cast makes truncation a floor (the same texel and weights as
        // `floor` then clamp, without a libm call on baseline x86-64).
        let (i, j) = (t.x.clamp(0.0, max) as usize, t.y.clamp(0.0, max) as usize);
        let fx = (t.x - i as f32).clamp(0.0, 1.0);
        let fy = (t.y - j as f32).clamp(0.0, 1.0);
        Footprint { base: self.index(face, i, j), fx, fy }
    }

    /// Solid angle of texel `(i, j)` (exact for the texel's centre: `h² · 4/(1+ρ²)²`); owned
    /// texels of both faces sum to about 4π.
    #[inline]
    pub fn texel_solid_angle(&self, i: usize, j: usize) -> f32 {
        let h = self.spacing();
        let r2 = self.uv(i, j).length_squared();
        h * h * 4.0 / ((1.0 + r2) * (1.0 + r2))
    }

    /// Angle subtended by one texel step at texel `(i, j)`: `2h / (1 + ρ²)` radians.
    #[inline]
    pub fn texel_angle(&self, i: usize, j: usize) -> f32 {
        2.0 * self.spacing() / (1.0 + self.uv(i, j).length_squared())
    }
}

/// A bilinear lookup's 2×2 texels: the top-left one's index and the fractions toward its
/// right and lower neighbours, each in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Footprint {
    pub base: usize,
    pub fx: f32,
    pub fy: f32,
}

impl Footprint {
    /// The four texels and weights (summing to 1) on a face of `size` texels per side.
    #[inline(always)]
    pub fn taps(self, size: usize) -> [(usize, f32); 4] {
        let Footprint { base, fx, fy } = self;
        [
            (base, (1.0 - fx) * (1.0 - fy)),
            (base + 1, fx * (1.0 - fy)),
            (base + size, (1.0 - fx) * fy),
            (base + size + 1, fx * fy),
        ]
    }
}

/// Values a map can hold: anything that blends linearly (colours, image positions, weights).
pub trait Texel: Copy + Default + Send + Sync + Add<Output = Self> + Mul<f32, Output = Self> {}
impl<T: Copy + Default + Send + Sync + Add<Output = T> + Mul<f32, Output = T>> Texel for T {}

/// A dual-paraboloid map of values `T` (see the module documentation for the layout).
#[derive(Debug, Clone, PartialEq)]
pub struct SphereMap<T> {
    geometry: MapGeometry,
    texels: Vec<T>,
}

impl<T: Texel> SphereMap<T> {
    /// A map of `T::default()` values.
    pub fn new(geometry: MapGeometry) -> SphereMap<T> {
        SphereMap { geometry, texels: vec![T::default(); geometry.len()] }
    }

    /// A map over the given texels (`geometry.len()` of them, in the layout of the module
    /// documentation).
    pub fn from_texels(geometry: MapGeometry, texels: Vec<T>) -> Result<SphereMap<T>> {
        if texels.len() != geometry.len() {
            return Err(Error::Format(format!(
                "a {s}×{s} dual-paraboloid map holds {} texels, found {}",
                geometry.len(),
                texels.len(),
                s = geometry.size()
            )));
        }
        Ok(SphereMap { geometry, texels })
    }

    #[inline]
    pub fn geometry(&self) -> &MapGeometry {
        &self.geometry
    }

    #[inline]
    pub fn size(&self) -> usize {
        self.geometry.size
    }

    #[inline]
    pub fn texels(&self) -> &[T] {
        &self.texels
    }

    #[inline]
    pub fn texels_mut(&mut self) -> &mut [T] {
        &mut self.texels
    }

    pub fn into_texels(self) -> Vec<T> {
        self.texels
    }

    /// One face's texels, rows top to bottom.
    #[inline]
    pub fn face(&self, face: Face) -> &[T] {
        let n = self.geometry.face_len();
        &self.texels[face as usize * n..(face as usize + 1) * n]
    }

    #[inline]
    pub fn face_mut(&mut self, face: Face) -> &mut [T] {
        let n = self.geometry.face_len();
        &mut self.texels[face as usize * n..(face as usize + 1) * n]
    }

    #[inline]
    pub fn get(&self, face: Face, i: usize, j: usize) -> T {
        self.texels[self.geometry.index(face, i, j)]
    }

    /// Bilinear lookup at `(u, v)` on `face`.
    #[inline]
    pub fn sample_face(&self, face: Face, uv: Vec2) -> T {
        self.sample_footprint(self.geometry.footprint(face, uv))
    }

    /// Bilinear lookup over a footprint of this map's geometry (see
    /// [`MapGeometry::footprint`]); the same value as [`Self::sample_face`] there.
    #[inline(always)]
    pub fn sample_footprint(&self, f: Footprint) -> T {
        let [a, b, c, d] = f.taps(self.geometry.size);
        let t = &self.texels;
        t[a.0] * a.1 + t[b.0] * b.1 + t[c.0] * c.1 + t[d.0] * d.1
    }

    /// Bilinear lookup in direction `d` (unit), continuous across the seam once the ghosts
    /// are up to date.
    #[inline]
    pub fn sample(&self, d: Vec3) -> T {
        let (face, uv) = MapGeometry::locate(d);
        self.sample_face(face, uv)
    }

    /// Recomputes every ghost texel from the owned texels of the other face (see
    /// [`GhostTable`]); owned texels are not changed.
    pub fn update_ghosts(&mut self) {
        let table = GhostTable::shared(&self.geometry);
        self.update_ghosts_with(&table);
    }

    /// [`Self::update_ghosts`] with a table built once for this map's geometry.
    pub fn update_ghosts_with(&mut self, table: &GhostTable) {
        debug_assert_eq!(table.geometry, self.geometry);
        for g in 0..table.ghosts.len() {
            let v = table.weights(g).iter().fold(T::default(), |acc, &(t, w)| acc + self.texels[t as usize] * w);
            self.texels[table.ghosts[g] as usize] = v;
        }
    }
}

/// How each ghost texel is computed from owned texels.
///
/// A ghost's value is a bilinear lookup on the other face at its inverted point; near the
/// seam that lookup reads ghosts of the other face in turn. The table substitutes those
/// reads by their own lookups until only owned texels remain (the share still on ghosts
/// shrinks geometrically and is dropped below 1e-6, weights renormalized), so a ghost is a
/// fixed convex combination of owned texels: one pass updates every ghost exactly, and
/// hole filling can treat ghosts as linear functions of its unknowns.
#[derive(Debug, Clone, PartialEq)]
pub struct GhostTable {
    geometry: MapGeometry,
    /// Texel index of each ghost, in index order.
    ghosts: Vec<u32>,
    /// `starts[g]..starts[g + 1]` indexes ghost `g`'s entries in `entries`.
    starts: Vec<u32>,
    /// (owned texel index, weight); weights of one ghost sum to 1.
    entries: Vec<(u32, f32)>,
}

impl GhostTable {
    /// The table of `g` from a small process-wide cache of recent geometries.
    pub fn shared(g: &MapGeometry) -> Arc<GhostTable> {
        static CACHE: Mutex<Vec<Arc<GhostTable>>> = Mutex::new(Vec::new());
        shared_by_geometry(&CACHE, 8, g, |t| t.geometry, || GhostTable::new(g))
    }

    pub fn new(g: &MapGeometry) -> GhostTable {
        let owned: Vec<bool> = (0..g.len())
            .map(|k| {
                let (_, i, j) = g.texel(k);
                g.is_owned(i, j)
            })
            .collect();
        let mut ghosts = Vec::new();
        let mut starts = vec![0u32];
        let mut entries: Vec<(u32, f32)> = Vec::new();
        let mut list: Vec<(usize, f32)> = Vec::new();
        let mut next: Vec<(usize, f32)> = Vec::new();
        for face in Face::BOTH {
            for j in 0..g.size() {
                for i in 0..g.size() {
                    let Some((src, uv)) = g.ghost_source(face, i, j) else { continue };
                    list.clear();
                    list.extend(g.bilinear(src, uv).into_iter().filter(|e| e.1 > 0.0));
                    for _ in 0..16 {
                        if list.iter().all(|&(t, _)| owned[t]) {
                            break;
                        }
                        next.clear();
                        for &(t, w) in &list {
                            if owned[t] {
                                next.push((t, w));
                            } else {
                                let (f, ti, tj) = g.texel(t);
                                let (s2, uv2) =
                                    g.ghost_source(f, ti, tj).expect("a texel that is not owned is a ghost");
                                next.extend(g.bilinear(s2, uv2).into_iter().map(|(t2, w2)| (t2, w * w2)));
                            }
                        }
                        next.sort_by_key(|e| e.0);
                        list.clear();
                        for &(t, w) in &next {
                            match list.last_mut() {
                                Some(last) if last.0 == t => last.1 += w,
                                _ => {
                                    if w > 1e-6 {
                                        list.push((t, w))
                                    }
                                }
                            }
                        }
                        list.retain(|e| e.1 > 1e-6);
                    }
                    list.retain(|&(t, _)| owned[t]);
                    let total: f32 = list.iter().map(|e| e.1).sum();
                    ghosts.push(g.index(face, i, j) as u32);
                    entries.extend(list.iter().map(|&(t, w)| (t as u32, w / total)));
                    starts.push(entries.len() as u32);
                }
            }
        }
        GhostTable { geometry: *g, ghosts, starts, entries }
    }

    /// Number of ghost texels.
    pub fn len(&self) -> usize {
        self.ghosts.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ghosts.is_empty()
    }

    /// Texel index of ghost `g`.
    pub fn ghost(&self, g: usize) -> usize {
        self.ghosts[g] as usize
    }

    /// Ghost `g`'s owned texels and weights (summing to 1).
    pub fn weights(&self, g: usize) -> &[(u32, f32)] {
        &self.entries[self.starts[g] as usize..self.starts[g + 1] as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dirs() -> Vec<Vec3> {
        let mut v = Vec::new();
        for k in 0..500 {
            // Fibonacci sphere.
            let z = 1.0 - 2.0 * (k as f32 + 0.5) / 500.0;
            let r = (1.0 - z * z).sqrt();
            let phi = k as f32 * 2.399_963;
            v.push(Vec3::new(r * phi.cos(), r * phi.sin(), z));
        }
        v.push(Vec3::Z);
        v.push(-Vec3::Z);
        v.push(Vec3::X);
        v
    }

    #[test]
    fn directions_and_face_coordinates_invert_each_other() {
        for d in dirs() {
            let (face, uv) = MapGeometry::locate(d);
            assert!(uv.length() <= 1.0 + 1e-6, "{d} -> {uv}");
            let back = MapGeometry::direction(face, uv);
            assert!((back - d).length() < 1e-5, "{d} -> {back}");
        }
        // Both faces agree on the seam.
        let seam = Vec2::new(0.6, 0.8);
        let a = MapGeometry::direction(Face::Front, seam);
        let b = MapGeometry::direction(Face::Back, seam);
        assert!((a - b).length() < 1e-6 && a.z.abs() < 1e-6);
    }

    #[test]
    fn owned_texels_cover_the_sphere_once() {
        let g = MapGeometry::new(64).unwrap();
        let mut total = 0.0f64;
        for _face in Face::BOTH {
            for j in 0..g.size() {
                for i in 0..g.size() {
                    if g.is_owned(i, j) {
                        total += g.texel_solid_angle(i, j) as f64;
                    }
                }
            }
        }
        let four_pi = 4.0 * std::f64::consts::PI;
        assert!((total - four_pi).abs() / four_pi < 0.01, "{total}");
        // Margin: the disk fits with MARGIN texels to spare, ghosts sit in the other
        // hemisphere.
        assert!(!g.is_owned(MARGIN - 1, g.size() / 2));
        assert!(g.is_owned(MARGIN, g.size() / 2));
        let (src, uv) = g.ghost_source(Face::Front, 0, 0).unwrap();
        assert_eq!(src, Face::Back);
        let d_ghost = g.texel_direction(Face::Front, 0, 0);
        assert!(d_ghost.z < 0.0);
        assert!((MapGeometry::direction(Face::Back, uv) - d_ghost).length() < 1e-5);
    }

    #[test]
    fn bilinear_lookup_is_exact_for_linear_functions_and_seamless() {
        // f(d) = a·d is smooth on the sphere; the map sampled at texel centres and looked up
        // bilinearly must agree with f to O(h²) everywhere, including across the seam.
        let g = MapGeometry::new(128).unwrap();
        let a = Vec3::new(0.3, -0.7, 0.5);
        let mut m = SphereMap::<f32>::new(g);
        for face in Face::BOTH {
            for j in 0..g.size() {
                for i in 0..g.size() {
                    if g.is_owned(i, j) {
                        let idx = g.index(face, i, j);
                        m.texels_mut()[idx] = a.dot(g.texel_direction(face, i, j));
                    }
                }
            }
        }
        m.update_ghosts();
        let mut worst = 0.0f32;
        for d in dirs() {
            worst = worst.max((m.sample(d) - a.dot(d)).abs());
        }
        // Near the seam, directions just across it on either side.
        for k in 0..360 {
            let phi = (k as f32).to_radians();
            for z in [-1e-3f32, 0.0, 1e-3] {
                let d = Vec3::new(phi.cos(), phi.sin(), z / 1.0).normalize();
                worst = worst.max((m.sample(d) - a.dot(d)).abs());
            }
        }
        let h = g.spacing();
        assert!(worst < 2.0 * h * h, "worst {worst}, h² {}", h * h);
    }

    #[test]
    fn sizes_out_of_range_are_refused() {
        assert!(MapGeometry::new(MIN_SIZE - 1).is_err());
        assert!(MapGeometry::new(MAX_SIZE + 1).is_err());
        let g = MapGeometry::new(16).unwrap();
        assert!(SphereMap::<f32>::from_texels(g, vec![0.0; 3]).is_err());
        for idx in [0, 17, g.len() - 1] {
            let (f, i, j) = g.texel(idx);
            assert_eq!(g.index(f, i, j), idx);
        }
    }
}
