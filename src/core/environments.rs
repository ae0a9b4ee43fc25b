//! The reconstructed lighting of one frame: per surface id, a prefiltered diffuse
//! environment (real SH in camera space, see [`super::sh`]).
//!
//! An [`Environments`] value is owned, immutable once built and `Send + Sync`: it can be
//! shared between threads, serialized (see `io::envfile`) and cached. Editing the modified
//! normals never rebuilds it.
//!
//! Each object may also carry a prefiltered reflection environment (a dual-paraboloid map,
//! see [`super::reflection`]); objects without one (no reflection pass, a negligible
//! reflection, no usable pixels) keep R~ = R0.

use super::diffuse::sun::DirectionalLight;
use super::reflection::environment::{NoReflection, ReflectionEnvironment};
use super::reflection::view_angle::AngleCurve;
use super::reflection::SphereMap;
use super::sh::ShRgb;
use glam::Vec3;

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
    /// Angular distance (radians) from every direction to the nearest normal the diffuse
    /// fit saw; `None` means every direction is trusted.
    pub normal_distance: Option<SphereMap<f32>>,
    /// Prefiltered reflection environment R, of the albedo-free reflection.
    pub reflection: Option<ReflectionEnvironment>,
    /// Why there is no reflection environment (when there is none).
    pub no_reflection: Option<NoReflection>,
    /// How the diffuse colour ρ varies with the angle of the normal to the view
    /// ([`crate::core::reflection::view_angle`]): a layered material's diffuse gets what its
    /// specular layer does not reflect, so ρ falls towards grazing where S rises. `None`
    /// where it does not vary or there is no colour pass: ρ is kept as rendered.
    pub diffuse_curve: Option<AngleCurve>,
    /// The same for the specular colour S (its Fresnel factor): `None` where it does not
    /// vary (a metal), there is no colour pass or the reflection is not reconstructed.
    pub specular_curve: Option<AngleCurve>,
    /// A directional light (a sun) the diffuse fit separated from the SH
    /// ([`crate::core::diffuse::sun`]): `diffuse` holds the SH of the whole light, this light's
    /// band-limited lobe included; the light says what the SH leaves out, for recompositing.
    /// `None`: the SH is the whole model.
    pub sun: Option<DirectionalLight>,
}

impl ObjectEnvironment {
    /// An object with a diffuse environment only, trusted in every direction.
    pub fn diffuse_only(id: f32, diffuse: ShRgb, stats: FitStats) -> ObjectEnvironment {
        ObjectEnvironment {
            id,
            diffuse,
            stats,
            normal_distance: None,
            reflection: None,
            no_reflection: None,
            diffuse_curve: None,
            specular_curve: None,
            sun: None,
        }
    }

    /// The diffuse light the object's model gives a normal `n` (unit, camera space): the SH,
    /// plus what it leaves out of the directional light's sharp lobe where there is one.
    #[must_use]
    pub fn diffuse_light(&self, n: Vec3) -> Vec3 {
        let sh = self.diffuse.eval(n);
        match &self.sun {
            Some(light) => {
                let weights = DirectionalLight::band_limit_weights(self.diffuse.order());
                let t = n.dot(light.direction);
                let detail = t.max(0.0) - DirectionalLight::band_limit(&weights, t);
                sh + Vec3::from_array(light.colour) * detail
            }
            None => sh,
        }
    }

    /// Whether recompositing moves this object's reflection: it has a reflection map, or it
    /// was too small for one (the reflection transport then reshades it from the image).
    /// Not where reconstruction left the reflection out (turned off, no pass, a negligible
    /// share of the shading, no usable pixels): there R~ = R0.
    pub fn reshades_reflection(&self) -> bool {
        self.reflection.is_some() || matches!(self.no_reflection, Some(NoReflection::TooFewPixels { .. }))
    }

    /// One line saying what the reflection term does for this object.
    pub fn reflection_status(&self) -> String {
        match (&self.reflection, &self.no_reflection) {
            (Some(r), _) => format!(
                "reflection: {s}×{s}×2 map, {:.1} % of directions covered",
                100.0 * r.stats.coverage,
                s = r.size()
            ),
            (None, Some(NoReflection::NoPass)) | (None, None) => "reflection: unchanged (no reflection pass)".into(),
            (None, Some(NoReflection::Negligible { share })) => {
                format!("reflection: unchanged (negligible, {:.2} % of the shading)", 100.0 * share)
            }
            (None, Some(NoReflection::NoCoverage)) => {
                "reflection: unchanged (no usable pixels: occluded, silhouette or too small)".into()
            }
            (None, Some(NoReflection::TooFewPixels { pixels })) => {
                format!("reflection: unchanged (too small for a map: {pixels} pixels)")
            }
        }
    }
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

    /// Position of `id` in [`Self::objects`], if it was reconstructed.
    #[inline]
    pub fn index_of(&self, id: f32) -> Option<usize> {
        self.objects.binary_search_by(|o| o.id.total_cmp(&id)).ok()
    }

    /// The id values, in order.
    pub fn ids(&self) -> Vec<f32> {
        self.objects.iter().map(|o| o.id).collect()
    }
}
