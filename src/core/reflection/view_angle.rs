//! How an object's specular colour changes with the angle of the normal to the view.
//!
//! Renderers write the specular (glossy) colour pass S as the reflectance of the surface at
//! the pixel's *own* normal and view: for a dielectric it holds the Fresnel factor, a few
//! per cent facing the camera and tens of per cent at grazing angles. The thesis keeps S as
//! rendered when the normal changes (R~ = S·R(r~)); on the ground-truth scenes the bumped
//! render's S differs from the unbumped one by 14–47 % per pixel (relative rms) on the
//! dielectrics, while Schlick's curve fitted to each object's own pixels predicts it to within
//! 2–17 %. So recompositing scales S by the fitted curve's ratio between the edited and the
//! rendered angle.
//!
//! The curve is `S(μ) = f0 + (f90 − f0)·(1 − μ)⁵`, μ = n·v clamped to [0, 1], fitted by
//! least squares to the luminance of S over the object's pixels (one curve for the three
//! channels: the ratio is what is applied, per pixel, to that pixel's own S, so tints and
//! textures of S stay). A metal's S hardly depends on μ and its curve is nearly flat.

use glam::Vec3;

/// Largest factor (and smallest, as its inverse) the specular colour is scaled by.
pub const MAX_GAIN: f32 = 4.0;

/// Schlick's curve of one object's specular colour over μ = n·v.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleCurve {
    /// S facing the view (μ = 1).
    pub f0: f32,
    /// S at grazing (μ = 0).
    pub f90: f32,
}

impl AngleCurve {
    /// Whether the curve can be used: both ends finite, the larger positive and the
    /// smaller above a quarter of its negative (a least-squares fit of a colour that falls
    /// to 0 at grazing, like a layered material's diffuse, may end a little below 0; a metal's
    /// near-black diffuse colour fits a steeper, meaningless line), and not flat (a flat
    /// curve scales nothing; leaving it out keeps the output bytes of an object whose colour
    /// does not vary).
    pub fn is_usable(&self) -> bool {
        let (lo, hi) = (self.f0.min(self.f90), self.f0.max(self.f90));
        lo.is_finite() && hi.is_finite() && hi > 0.0 && lo > -0.25 * hi && hi - lo > 1e-3 * hi
    }

    /// S(μ), μ clamped to [0, 1]. A curve whose smaller end is not positive (a diffuse
    /// colour fitted to fall to 0 at grazing) is held at 1/16 of its larger end, so that its
    /// ratios stay finite; one with both ends positive runs between them as fitted (a
    /// dielectric's S goes from 0.04 to 1).
    #[inline(always)]
    pub fn at(&self, mu: f32) -> f32 {
        let t = 1.0 - mu.clamp(0.0, 1.0);
        let t2 = t * t;
        let s = self.f0 + (self.f90 - self.f0) * (t2 * t2 * t);
        let floor = if self.f0.min(self.f90) > 0.0 { 0.0 } else { self.f0.max(self.f90) * (1.0 / 16.0) };
        if s > floor {
            s
        } else {
            floor
        }
    }

    /// The factor S(μ~) / S(μ) from the rendered cosine μ to the edited one μ~, within
    /// [1/[`MAX_GAIN`], [`MAX_GAIN`]].
    #[inline(always)]
    pub fn gain(&self, mu_rendered: f32, mu_edited: f32) -> f32 {
        (self.at(mu_edited) / self.at(mu_rendered)).clamp(1.0 / MAX_GAIN, MAX_GAIN)
    }
}

/// Relative weight of the prior that pulls the slope towards flat: with normals that all
/// face one way, (1 − μ)⁵ hardly varies and the slope is not constrained; then S is kept.
const FLAT_PRIOR: f64 = 1e-6;

/// How many standard errors from flat a fitted slope must lie to be kept.
pub const MIN_SLOPE_SIGNIFICANCE: f64 = 4.0;

/// Running least-squares sums of S's luminance on (1 − μ)⁵.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AngleSums {
    n: f64,
    t: f64,
    tt: f64,
    s: f64,
    ts: f64,
    ss: f64,
}

impl AngleSums {
    /// Adds a pixel of unit normal `n`, view vector `v` and specular colour `colour`;
    /// non-finite or non-positive colours are left out.
    #[inline]
    pub fn add(&mut self, n: Vec3, v: Vec3, colour: Vec3) {
        let s = (colour.x + colour.y + colour.z) / 3.0;
        if !(s.is_finite() && s > 0.0) {
            return;
        }
        let t = (1.0 - n.dot(v).clamp(0.0, 1.0)) as f64;
        let t = t * t * t * t * t;
        let s = s as f64;
        self.n += 1.0;
        self.t += t;
        self.tt += t * t;
        self.s += s;
        self.ts += t * s;
        self.ss += s * s;
    }

    pub fn merge(&mut self, o: &AngleSums) {
        self.n += o.n;
        self.t += o.t;
        self.tt += o.tt;
        self.s += o.s;
        self.ts += o.ts;
        self.ss += o.ss;
    }

    /// The fitted curve, `None` from fewer than 16 pixels, when the slope is within
    /// [`MIN_SLOPE_SIGNIFICANCE`] standard errors of flat (a colour that does not follow the
    /// angle, a texture, noise), or when it is not usable ([`AngleCurve::is_usable`]).
    pub fn fit(&self) -> Option<AngleCurve> {
        if self.n < 16.0 {
            return None;
        }
        let (mt, ms) = (self.t / self.n, self.s / self.n);
        let var = (self.tt / self.n - mt * mt).max(0.0);
        let cov = self.ts / self.n - mt * ms;
        let slope = cov / (var + FLAT_PRIOR);
        // The residual variance of the line, and the slope's standard error from it.
        let residual = (self.ss / self.n - ms * ms - slope * cov).max(0.0);
        let standard_error = (residual / ((self.n - 2.0) * (var + FLAT_PRIOR))).sqrt();
        // (A NaN slope or error is not significant either.)
        let significant = slope.abs() > MIN_SLOPE_SIGNIFICANCE * standard_error;
        if !significant {
            return None;
        }
        let f0 = ms - slope * mt;
        let curve = AngleCurve { f0: f0 as f32, f90: (f0 + slope) as f32 };
        curve.is_usable().then_some(curve)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::test_rng::Rng;

    #[test]
    fn the_fit_recovers_a_schlick_curve_and_its_ratio() {
        let truth = AngleCurve { f0: 0.08, f90: 0.9 };
        let mut rng = Rng(7);
        let mut sums = AngleSums::default();
        for _ in 0..5000 {
            let n = rng.direction();
            let s = truth.at(n.z);
            sums.add(n, Vec3::Z, Vec3::new(s * 0.9, s, s * 1.1));
        }
        let fit = sums.fit().expect("a varying colour gives a curve");
        assert!((fit.f0 - 0.08).abs() < 1e-4 && (fit.f90 - 0.9).abs() < 1e-3, "{fit:?}");
        // Facing to grazing: the factor is the curve's ratio, within its bounds.
        assert!((fit.gain(1.0, 0.5) - truth.at(0.5) / 0.08).abs() < 1e-2);
        assert_eq!(fit.gain(1.0, 0.0), MAX_GAIN);
        assert_eq!(fit.gain(0.7, 0.7), 1.0);
        // Near normal incidence, far below the grazing end: still the curve's own ratio.
        let dielectric = AngleCurve { f0: 0.04, f90: 1.0 };
        assert!((dielectric.gain(0.8, 0.65) - dielectric.at(0.65) / dielectric.at(0.8)).abs() < 1e-6);
        assert!(dielectric.gain(0.8, 0.65) > 1.03);
        // A curve that falls to 0 is held at 1/16 of its larger end.
        let falling = AngleCurve { f0: 0.8, f90: -0.05 };
        assert_eq!(falling.at(0.0), 0.05);
    }

    #[test]
    fn a_constant_colour_or_one_view_angle_or_noise_gives_no_curve() {
        let mut rng = Rng(3);
        let (mut constant, mut one_angle, mut few, mut noise) = Default::default();
        for _ in 0..1000 {
            AngleSums::add(&mut constant, rng.direction(), Vec3::Z, Vec3::splat(0.8));
            // Every normal at the same angle to the view: nothing tells the slope.
            let phi = rng.range(0.0, std::f32::consts::TAU);
            let n = Vec3::new(0.6 * phi.cos(), 0.6 * phi.sin(), 0.8);
            AngleSums::add(&mut one_angle, n, Vec3::Z, Vec3::splat(0.05 + 0.01 * rng.unit()));
            // A colour that does not depend on the angle: a texture.
            AngleSums::add(&mut noise, rng.direction(), Vec3::Z, Vec3::splat(0.2 + 0.1 * rng.unit()));
        }
        for _ in 0..10 {
            AngleSums::add(&mut few, rng.direction(), Vec3::Z, Vec3::splat(rng.unit()));
        }
        assert_eq!(constant.fit(), None);
        assert_eq!(one_angle.fit(), None);
        assert_eq!(few.fit(), None);
        assert_eq!(noise.fit(), None);
    }

    #[test]
    fn unusable_colours_are_left_out() {
        let mut sums = AngleSums::default();
        sums.add(Vec3::Z, Vec3::Z, Vec3::new(f32::NAN, 1.0, 1.0));
        sums.add(Vec3::Z, Vec3::Z, Vec3::splat(-1.0));
        sums.add(Vec3::Z, Vec3::Z, Vec3::ZERO);
        assert_eq!(sums, AngleSums::default());
    }
}
