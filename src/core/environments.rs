//! The reconstructed lighting of one frame: per surface id, a prefiltered diffuse
//! environment (real SH in camera space, see [`super::sh`]).
//!
//! An [`Environments`] value is owned, immutable once built and `Send + Sync`: it can be
//! shared between threads, serialized (see `io::envfile`) and cached. Editing the modified
//! normals never rebuilds it.
//!
//! The reflection term is not reconstructed yet: recompositing keeps R~ = R0 and every
//! report says "reflection: unchanged".

use super::sh::ShRgb;

/// What the reflection term does in this version.
pub const REFLECTION_STATUS: &str =
    "reflection: unchanged (R~ = R0; reflection environments are not reconstructed yet)";

/// How well an object's diffuse environment fits its pixels.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FitStats {
    /// Pixels used in the fit.
    pub pixels: usize,
    /// Active constraints D(n) = D0 at the solution, per channel.
    pub active_constraints: [usize; 3],
    /// Largest D0 − D(n) over the object's pixels (≤ the solver tolerance).
    pub max_violation: f32,
    /// Root mean square of D0 − D(n), per channel.
    pub rms_residual: [f32; 3],
}

/// The environments of one surface id.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectEnvironment {
    /// The id value (as found in the id buffer).
    pub id: f32,
    /// Prefiltered diffuse environment D, of the albedo-free lighting.
    pub diffuse: ShRgb,
    pub stats: FitStats,
}

/// All reconstructed ids of one frame, sorted by id.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Environments {
    objects: Vec<ObjectEnvironment>,
}

impl Environments {
    /// Builds the set; objects are sorted by id and duplicate ids keep the first.
    pub fn new(mut objects: Vec<ObjectEnvironment>) -> Environments {
        objects.sort_by(|a, b| a.id.total_cmp(&b.id));
        objects.dedup_by(|b, a| a.id.to_bits() == b.id.to_bits());
        Environments { objects }
    }

    pub fn objects(&self) -> &[ObjectEnvironment] {
        &self.objects
    }

    pub fn len(&self) -> usize {
        self.objects.len()
    }

    pub fn is_empty(&self) -> bool {
        self.objects.is_empty()
    }

    /// The environments of `id`, if it was reconstructed.
    #[inline]
    pub fn get(&self, id: f32) -> Option<&ObjectEnvironment> {
        self.objects.binary_search_by(|o| o.id.total_cmp(&id)).ok().map(|i| &self.objects[i])
    }

    /// The id values, in order.
    pub fn ids(&self) -> Vec<f32> {
        self.objects.iter().map(|o| o.id).collect()
    }
}
