//! MatCaps (thesis chapter 4): decompose an artist's lit-sphere image, edit its material
//! and shade any normal buffer with it, as `crate::core::matcap` does.
//!
//! # The objects
//!
//! - `ShapecompMatcap`: a decomposed MatCap (`shapecomp_matcap_decompose`): its low-
//!   (diffuse-like) and high-frequency (specular-like) components, each a base colour α0, a
//!   material variance ν, a warping slope μ and a dual-paraboloid map. Immutable:
//!   `shapecomp_matcap_paint_light` returns a new handle with the light added.
//! - `ShapecompMatcapMaterial`: a low and a high component ready to render
//!   (`shapecomp_matcap_prepare`), each taken from any `ShapecompMatcap` — two different
//!   ones mix MatCaps (thesis Figure 4.13) — with its `ShapecompMatcapEdit` applied (gain,
//!   HSV colour, rougher or shinier, silhouette). Preparing blurs the maps of rougher edits
//!   and copies the others, so it is done once per edit, not per rendered frame.
//! - `shapecomp_matcap_render` shades a screen-space normal buffer with materials chosen
//!   per pixel by id, a lighting rotation and optional modulation (ambient occlusion,
//!   textures), into the caller's image.
//!
//! # Conventions
//!
//! A MatCap is a square image of a unit sphere seen by an orthographic camera, its
//! silhouette the inscribed disk; pixel `(x, y)` of a `size`² MatCap (row 0 at the top)
//! shows the screen-space normal `n = (u, v, √(1 − u² − v²))`, `u = 2(x + ½)/size − 1`,
//! `v = 1 − 2(y + ½)/size` (x right, y up, z toward the viewer). Rendered normals are in the
//! same screen space. Values are taken as given (decode an sRGB MatCap to linear first if
//! linear shading is wanted). Angles are radians unless a field's name says degrees;
//! variances are rad².

use super::boundary::ffi_boundary;
use super::error::{AbiError, AbiResult};
use super::frame::{check_geometry, Regions};
use super::handle::{read_versioned, try_opt_ref, try_ref, ArcHandle, Out, Registry, Versioned};
use super::image::{ShapecompImage, ShapecompMutImage};
use super::status::ShapecompStatus;
use crate::core::image::{Image, ImageView};
use crate::core::matcap::render::{
    decompose, paint_light, prepare, render, Component, ComponentEdit, DecomposeOptions, Decomposition, Material,
    Modulation, Silhouette,
};
use crate::core::matcap::separate::SeparateOptions;
use crate::core::matcap::variance::{Roi, Signal, SignatureCase, VarianceOptions, MAX_WINDOWS};
use crate::core::matcap::MatCap;
use crate::core::reflection::map::{MAX_SIZE as MAX_MAP_SIZE, MIN_SIZE as MIN_MAP_SIZE};
use crate::Error;
use glam::{Quat, Vec3};
use std::sync::{Arc, OnceLock};

/// Which 1D signal the material variance is measured on (one of the
/// `SHAPECOMP_MATCAP_SIGNAL_*` values).
pub type ShapecompMatcapSignal = u32;

/// The luminance itself: the MatCap's sharp features are point or line lights (default).
pub const SHAPECOMP_MATCAP_SIGNAL_INTENSITY: ShapecompMatcapSignal = 0;
/// The luminance's derivative across the sphere: the sharp features are edges of lights.
pub const SHAPECOMP_MATCAP_SIGNAL_DERIVATIVE: ShapecompMatcapSignal = 1;

/// A component of a decomposed MatCap (one of the `SHAPECOMP_MATCAP_COMPONENT_*` values).
pub type ShapecompMatcapComponent = u32;

/// The low-frequency (diffuse-like) component.
pub const SHAPECOMP_MATCAP_COMPONENT_LOW: ShapecompMatcapComponent = 0;
/// The high-frequency (specular-like) component.
pub const SHAPECOMP_MATCAP_COMPONENT_HIGH: ShapecompMatcapComponent = 1;

/// Where a component's material variance ν came from (one of the
/// `SHAPECOMP_MATCAP_VARIANCE_*` values).
pub type ShapecompMatcapVarianceSource = u32;

/// Estimated from the image (thesis Eq. 4.5–4.6); the `estimate_*` fields say where.
pub const SHAPECOMP_MATCAP_VARIANCE_ESTIMATED: ShapecompMatcapVarianceSource = 0;
/// Given in `ShapecompMatcapOptions`.
pub const SHAPECOMP_MATCAP_VARIANCE_GIVEN: ShapecompMatcapVarianceSource = 1;
/// Nothing sharp to measure (a flat or black component, or a low component whose estimate
/// failed): ν = π²/12, a Lambertian's, which warps nothing.
pub const SHAPECOMP_MATCAP_VARIANCE_LAMBERTIAN: ShapecompMatcapVarianceSource = 2;

/// Which rule of the thesis' Figure 4.4 chose the window of an estimate (one of the
/// `SHAPECOMP_MATCAP_SIGNATURE_*` values).
pub type ShapecompMatcapSignatureCase = u32;

/// Not estimated (the variance was given, or Lambertian).
pub const SHAPECOMP_MATCAP_SIGNATURE_NONE: ShapecompMatcapSignatureCase = 0;
/// (a) The first local minimum after the signature's second inflection.
pub const SHAPECOMP_MATCAP_SIGNATURE_MINIMUM: ShapecompMatcapSignatureCase = 1;
/// (b) The second inflection itself, no minimum following it.
pub const SHAPECOMP_MATCAP_SIGNATURE_INFLECTION: ShapecompMatcapSignatureCase = 2;
/// (c) No second inflection: the widest window, π/2.
pub const SHAPECOMP_MATCAP_SIGNATURE_WIDEST: ShapecompMatcapSignatureCase = 3;
/// (d) A degenerate signature (never the one a reported estimate comes from).
pub const SHAPECOMP_MATCAP_SIGNATURE_DEGENERATE: ShapecompMatcapSignatureCase = 4;

/// Largest MatCap side `shapecomp_matcap_decompose` accepts, pixels (the smallest is 8).
pub const SHAPECOMP_MATCAP_MAX_SIZE: u32 = 16384;

/// Largest `ShapecompMatcapOptions.grid`: the separation costs `O(min(grid, size)^4)`.
pub const SHAPECOMP_MATCAP_MAX_GRID: u32 = 256;

/// Options of `shapecomp_matcap_decompose`. Initialize with
/// `shapecomp_matcap_options_default`, then change fields.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapecompMatcapOptions {
    /// `sizeof(ShapecompMatcapOptions)`, set by the `_default` function.
    pub struct_size: u32,
    /// Side in pixels of the coarse sphere the low/high separation (a morphological opening)
    /// runs on, 8 to `SHAPECOMP_MATCAP_MAX_GRID` (default 64); a grid at least the MatCap's
    /// side is the exact opening, `O(size^4)`.
    pub grid: u32,
    /// A `SHAPECOMP_MATCAP_SIGNAL_*` value (default intensity).
    pub signal: ShapecompMatcapSignal,
    /// Window sizes of each variance signature, 4 to 1024 (default 48).
    pub windows: u32,
    /// Smallest window half-width, MatCap pixels, ≥ 1 (default 2).
    pub min_window_pixels: f32,
    /// Region of interest of the high component's variance, the half-open pixel rectangle
    /// `[roi_x0, roi_x1) × [roi_y0, roi_y1)` inside the MatCap; all four 0 (the default) =
    /// found automatically around the sharpest feature. The low component's region is
    /// always automatic.
    pub roi_x0: u32,
    pub roi_y0: u32,
    pub roi_x1: u32,
    pub roi_y1: u32,
    /// Material variance ν of the low component, rad², finite and ≥ 0; NaN (the default) =
    /// estimated.
    pub low_variance: f32,
    /// Material variance ν of the high component, rad², finite and ≥ 0; NaN (the default) =
    /// estimated.
    pub high_variance: f32,
    /// Texels per face side of both components' maps, 8 to 4096; 0 (the default) = matched
    /// to the MatCap's resolution per component (about `2 * size / (1 + μ)`).
    pub map_size: u32,
}

// SAFETY: repr(C), first field `u32 struct_size`, numbers only.
unsafe impl Versioned for ShapecompMatcapOptions {
    const NAME: &'static str = "ShapecompMatcapOptions";
    const DEFAULT_FN: &'static str = "shapecomp_matcap_options_default";
}

impl Default for ShapecompMatcapOptions {
    /// The library's defaults ([`DecomposeOptions::default`]).
    fn default() -> Self {
        let d = DecomposeOptions::default();
        ShapecompMatcapOptions {
            struct_size: std::mem::size_of::<ShapecompMatcapOptions>() as u32,
            grid: d.separate.grid as u32,
            signal: match d.variance.signal {
                Signal::Intensity => SHAPECOMP_MATCAP_SIGNAL_INTENSITY,
                Signal::Derivative => SHAPECOMP_MATCAP_SIGNAL_DERIVATIVE,
            },
            windows: d.variance.windows as u32,
            min_window_pixels: d.variance.min_window_pixels,
            roi_x0: 0,
            roi_y0: 0,
            roi_x1: 0,
            roi_y1: 0,
            low_variance: f32::NAN,
            high_variance: f32::NAN,
            map_size: 0,
        }
    }
}

impl ShapecompMatcapOptions {
    /// The library options for a MatCap of side `size` (validated; errors name the field).
    pub fn to_options(&self, size: usize) -> AbiResult<DecomposeOptions> {
        if !(8..=SHAPECOMP_MATCAP_MAX_GRID).contains(&self.grid) {
            return Err(AbiError::invalid_parameter(
                "options.grid",
                format!("is {} but must be 8 to {SHAPECOMP_MATCAP_MAX_GRID} pixels", self.grid),
            ));
        }
        let signal = match self.signal {
            SHAPECOMP_MATCAP_SIGNAL_INTENSITY => Signal::Intensity,
            SHAPECOMP_MATCAP_SIGNAL_DERIVATIVE => Signal::Derivative,
            other => {
                return Err(AbiError::UnknownEnum {
                    name: "options.signal".into(),
                    value: other,
                    expected: "SHAPECOMP_MATCAP_SIGNAL_INTENSITY = 0 or SHAPECOMP_MATCAP_SIGNAL_DERIVATIVE = 1",
                })
            }
        };
        if !(4..=MAX_WINDOWS as u32).contains(&self.windows) {
            return Err(AbiError::invalid_parameter(
                "options.windows",
                format!("is {} but a signature needs 4 to {MAX_WINDOWS} windows", self.windows),
            ));
        }
        if !(self.min_window_pixels.is_finite() && self.min_window_pixels >= 1.0) {
            return Err(AbiError::invalid_parameter(
                "options.min_window_pixels",
                format!("is {} but must be a finite half-width of at least 1 pixel", self.min_window_pixels),
            ));
        }
        let corners = [self.roi_x0, self.roi_y0, self.roi_x1, self.roi_y1];
        let roi = if corners == [0; 4] {
            None
        } else {
            if self.roi_x0 >= self.roi_x1 || self.roi_y0 >= self.roi_y1 {
                return Err(AbiError::invalid_parameter(
                    "options.roi_x0",
                    format!(
                        "the region x {}..{}, y {}..{} (options.roi_x0..roi_x1, roi_y0..roi_y1) is empty; all four 0 \
                         finds it automatically",
                        self.roi_x0, self.roi_x1, self.roi_y0, self.roi_y1
                    ),
                ));
            }
            for (name, v) in [("options.roi_x1", self.roi_x1), ("options.roi_y1", self.roi_y1)] {
                if v as usize > size {
                    return Err(AbiError::invalid_parameter(
                        name,
                        format!("is {v}, beyond the {size}x{size} MatCap (the region is half-open)"),
                    ));
                }
            }
            Some(Roi {
                x0: self.roi_x0 as usize,
                y0: self.roi_y0 as usize,
                x1: self.roi_x1 as usize,
                y1: self.roi_y1 as usize,
            })
        };
        let variance = |name: &str, v: f32| -> AbiResult<Option<f32>> {
            if v.is_nan() {
                Ok(None)
            } else if v.is_finite() && v >= 0.0 {
                Ok(Some(v))
            } else {
                Err(AbiError::invalid_parameter(
                    name,
                    format!("is {v} but must be a finite ν ≥ 0 rad², or NaN to estimate it"),
                ))
            }
        };
        let variances = [
            variance("options.low_variance", self.low_variance)?,
            variance("options.high_variance", self.high_variance)?,
        ];
        let map_size = match self.map_size {
            0 => None,
            s if (MIN_MAP_SIZE..=MAX_MAP_SIZE).contains(&(s as usize)) => Some(s as usize),
            s => {
                return Err(AbiError::invalid_parameter(
                    "options.map_size",
                    format!("is {s} but must be {MIN_MAP_SIZE} to {MAX_MAP_SIZE} texels, or 0 to match the MatCap"),
                ))
            }
        };
        Ok(DecomposeOptions {
            separate: SeparateOptions { grid: self.grid as usize },
            variance: VarianceOptions {
                signal,
                windows: self.windows as usize,
                min_window_pixels: self.min_window_pixels,
            },
            roi,
            variances,
            map_size,
        })
    }
}

/// The edits of one component of a material; the default changes nothing. Initialize with
/// `shapecomp_matcap_edit_default`, then change fields.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapecompMatcapEdit {
    /// `sizeof(ShapecompMatcapEdit)`, set by the `_default` function.
    pub struct_size: u32,
    /// Intensity relative to the MatCap's, finite and ≥ 0 (default 1).
    pub gain: f32,
    /// Hue rotation of the base colour, degrees, finite (default 0).
    pub hue_degrees: f32,
    /// Saturation factor of the base colour, finite and ≥ 0 (default 1).
    pub saturation: f32,
    /// Value (brightness) factor of the base colour, finite and ≥ 0 (default 1).
    pub value: f32,
    /// Δν, rad², finite: > 0 rougher (the map is blurred by that variance and the warp
    /// flattens), < 0 shinier (the warp steepens; a map cannot be sharpened — paint lights
    /// instead), 0 (default) unchanged.
    pub variance_change: f32,
    /// Non-zero: add the silhouette term of the thesis' Figure 4.2 to every channel of the
    /// base colour, 0 up to `silhouette_theta0_radians` from the view, reaching
    /// `silhouette_alpha1` at 90° with slope `silhouette_m1` per radian. 0 (default): none;
    /// the three fields below are then not read.
    pub silhouette: u32,
    /// Where the boost starts, radians from the view, in [0, π/2).
    pub silhouette_theta0_radians: f32,
    /// The boost at the silhouette, finite.
    pub silhouette_alpha1: f32,
    /// The slope at the silhouette, per radian, finite.
    pub silhouette_m1: f32,
}

// SAFETY: repr(C), first field `u32 struct_size`, numbers only.
unsafe impl Versioned for ShapecompMatcapEdit {
    const NAME: &'static str = "ShapecompMatcapEdit";
    const DEFAULT_FN: &'static str = "shapecomp_matcap_edit_default";
}

impl Default for ShapecompMatcapEdit {
    /// No edit ([`ComponentEdit::default`]).
    fn default() -> Self {
        let d = ComponentEdit::default();
        ShapecompMatcapEdit {
            struct_size: std::mem::size_of::<ShapecompMatcapEdit>() as u32,
            gain: d.gain,
            hue_degrees: d.hue,
            saturation: d.saturation,
            value: d.value,
            variance_change: d.variance_change,
            silhouette: 0,
            silhouette_theta0_radians: 0.0,
            silhouette_alpha1: 0.0,
            silhouette_m1: 0.0,
        }
    }
}

impl ShapecompMatcapEdit {
    /// The library edit (validated; errors name `name.field`).
    pub fn to_edit(&self, name: &str) -> AbiResult<ComponentEdit> {
        let field = |f: &str| format!("{name}.{f}");
        for (f, v) in [("gain", self.gain), ("saturation", self.saturation), ("value", self.value)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(AbiError::invalid_parameter(&field(f), format!("is {v} but must be finite and ≥ 0")));
            }
        }
        for (f, v) in [("hue_degrees", self.hue_degrees), ("variance_change", self.variance_change)] {
            if !v.is_finite() {
                return Err(AbiError::invalid_parameter(&field(f), format!("is {v} but must be finite")));
            }
        }
        let silhouette = if self.silhouette == 0 {
            None
        } else {
            let t = self.silhouette_theta0_radians;
            if !(t.is_finite() && (0.0..std::f32::consts::FRAC_PI_2).contains(&t)) {
                return Err(AbiError::invalid_parameter(
                    &field("silhouette_theta0_radians"),
                    format!("is {t} but must be in [0, π/2)"),
                ));
            }
            for (f, v) in [("silhouette_alpha1", self.silhouette_alpha1), ("silhouette_m1", self.silhouette_m1)] {
                if !v.is_finite() {
                    return Err(AbiError::invalid_parameter(&field(f), format!("is {v} but must be finite")));
                }
            }
            Some(Silhouette { theta0: t, alpha1: self.silhouette_alpha1, m1: self.silhouette_m1 })
        };
        Ok(ComponentEdit {
            gain: self.gain,
            hue: self.hue_degrees,
            saturation: self.saturation,
            value: self.value,
            variance_change: self.variance_change,
            silhouette,
        })
    }
}

/// Parameters of `shapecomp_matcap_render`. Initialize with
/// `shapecomp_matcap_render_params_default`, then change fields.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct ShapecompMatcapRenderParams {
    /// `sizeof(ShapecompMatcapRenderParams)`, set by the `_default` function.
    pub struct_size: u32,
    /// The lighting rotation R as a quaternion `{x, y, z, w}` in screen space (x right, y
    /// up, z toward the viewer); default `{0, 0, 0, 1}`, none. The environment turns by R:
    /// a normal shows the lighting the unrotated MatCap shows at `R⁻¹` of its direction.
    /// Finite, not all zero; normalized by the library. (A rotation by angle `a` about the
    /// unit axis `k` is `{k·sin(a/2), cos(a/2)}`.)
    pub rotation: [f32; 4],
    /// Ambient occlusion, first channel, multiplies both components; the normals' size.
    /// All-zero descriptor (the default) = absent (1).
    pub ao: ShapecompImage,
    /// Colour texture, RGB, multiplies the low component; the normals' size. All-zero
    /// descriptor (the default) = absent (1).
    pub low_texture: ShapecompImage,
    /// Colour texture, RGB, multiplies the high component; the normals' size. All-zero
    /// descriptor (the default) = absent (1).
    pub high_texture: ShapecompImage,
}

// SAFETY: repr(C), first field `u32 struct_size`, numbers and raw pointers only.
unsafe impl Versioned for ShapecompMatcapRenderParams {
    const NAME: &'static str = "ShapecompMatcapRenderParams";
    const DEFAULT_FN: &'static str = "shapecomp_matcap_render_params_default";
}

impl Default for ShapecompMatcapRenderParams {
    /// No rotation, no modulation.
    fn default() -> Self {
        ShapecompMatcapRenderParams {
            struct_size: std::mem::size_of::<ShapecompMatcapRenderParams>() as u32,
            rotation: Quat::IDENTITY.to_array(),
            ao: ShapecompImage::ABSENT,
            low_texture: ShapecompImage::ABSENT,
            high_texture: ShapecompImage::ABSENT,
        }
    }
}

impl ShapecompMatcapRenderParams {
    /// The rotation, validated.
    fn quat(&self) -> AbiResult<Quat> {
        let q = Quat::from_array(self.rotation);
        if !q.is_finite() || q.length_squared() < 1e-12 {
            return Err(AbiError::invalid_parameter(
                "params.rotation",
                format!("is {:?} but a rotation quaternion {{x, y, z, w}} must be finite and not zero", self.rotation),
            ));
        }
        Ok(q.normalize())
    }
}

/// One id's material in `shapecomp_matcap_render`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct ShapecompMatcapBinding {
    /// The prepared material (`shapecomp_matcap_prepare`).
    pub material: *const ShapecompMatcapMaterial,
    /// The id value its pixels hold in the first channel of `ids`, matched exactly; finite,
    /// each id once in an array (checked even when the render has no `ids`).
    pub id: f32,
}

/// One component of `ShapecompMatcapInfo`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ShapecompMatcapComponentInfo {
    /// α0: the component's colour at its brightest disk pixel (its map is divided by it).
    pub base_color: [f32; 3],
    /// `{x, y}` of that pixel.
    pub base_pixel: [u32; 2],
    /// ν, rad².
    pub variance: f32,
    /// μ(ν) = 1 − 0.3ν − 1.1ν², clamped to [0, 1] (1 a mirror, 0 a Lambertian).
    pub slope: f32,
    /// Texels per face side of its dual-paraboloid map.
    pub map_size: u32,
    /// A `SHAPECOMP_MATCAP_VARIANCE_*` value.
    pub variance_source: ShapecompMatcapVarianceSource,
    /// A `SHAPECOMP_MATCAP_SIGNATURE_*` value: the rule that chose the estimate's window
    /// (`SHAPECOMP_MATCAP_SIGNATURE_NONE` unless estimated).
    pub signature_case: ShapecompMatcapSignatureCase,
    /// The region the estimate searched, `{x0, y0, x1, y1}` half-open (zeros unless
    /// estimated).
    pub estimate_roi: [u32; 4],
    /// `{x, y}` of the pixel whose image variance is ν (zeros unless estimated).
    pub estimate_pixel: [u32; 2],
    /// Its window half-width ε*, radians (0 unless estimated).
    pub estimate_window: f32,
    /// Owned map texels no MatCap pixel sees (the back face's blind spot), filled smoothly.
    pub blind_texels: u64,
    /// Disk pixels of the region with a usable signature (0 unless estimated).
    pub estimate_used_pixels: u64,
    /// Disk pixels of the region whose signature was degenerate (0 unless estimated).
    pub estimate_discarded_pixels: u64,
}

/// What `shapecomp_matcap_info` reports of a decomposed MatCap.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ShapecompMatcapInfo {
    /// Side of the decomposed MatCap, pixels.
    pub matcap_size: u32,
    pub low: ShapecompMatcapComponentInfo,
    pub high: ShapecompMatcapComponentInfo,
}

/// What `shapecomp_matcap_render` did, in pixels.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ShapecompMatcapRenderReport {
    /// Pixels shaded.
    pub shaded: u64,
    /// Pixels with a zero, non-finite or missing normal, an id without a material, or a
    /// non-finite result: RGB 0.
    pub skipped: u64,
}

/// A decomposed MatCap (opaque; immutable and thread-safe).
pub struct ShapecompMatcap {
    _private: [u8; 0],
}

/// The value behind a `ShapecompMatcap` handle.
#[derive(Debug, Clone)]
pub struct MatcapHandleValue {
    pub decomposition: Decomposition,
    /// Whether each component's ν (low, high) was given rather than estimated.
    pub given: [bool; 2],
}

static MATCAPS: Registry<MatcapHandleValue> = Registry::new();

impl ArcHandle for ShapecompMatcap {
    type Rust = MatcapHandleValue;

    fn registry() -> &'static Registry<MatcapHandleValue> {
        &MATCAPS
    }
}

/// Number of live `ShapecompMatcap` handles (for leak checks in tests).
pub fn live_matcaps() -> usize {
    MATCAPS.live()
}

/// A prepared material: two edited components (opaque; immutable and thread-safe).
pub struct ShapecompMatcapMaterial {
    _private: [u8; 0],
}

static MATERIALS: Registry<Material> = Registry::new();

impl ArcHandle for ShapecompMatcapMaterial {
    type Rust = Material;

    fn registry() -> &'static Registry<Material> {
        &MATERIALS
    }
}

/// Number of live `ShapecompMatcapMaterial` handles (for leak checks in tests).
pub fn live_matcap_materials() -> usize {
    MATERIALS.live()
}

/// Writes the default decomposition options to `out`.
///
/// # Safety
/// `out` must be NULL (→ `SHAPECOMP_STATUS_NULL_ARGUMENT`) or point to a writable
/// `ShapecompMatcapOptions`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_matcap_options_default(out: *mut ShapecompMatcapOptions) -> ShapecompStatus {
    ffi_boundary(|| {
        let out = Out::required(out, "out")?;
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(ShapecompMatcapOptions::default()) };
        Ok(())
    })
}

/// Decomposes the MatCap image `matcap` (thesis 4.1–4.2) and writes a new handle to `*out`
/// (only on success; free it with `shapecomp_matcap_free`).
///
/// `matcap` is square, 8 to `SHAPECOMP_MATCAP_MAX_SIZE` pixels, with at least 3 channels
/// (RGB; the rest are ignored), finite inside the inscribed disk (the background is not
/// read), any row stride. `options` NULL means the defaults.
///
/// Failures: a MatCap that is not square, too small or too large
/// (`SHAPECOMP_STATUS_INVALID_BUFFER`), fewer than 3 channels
/// (`SHAPECOMP_STATUS_TOO_FEW_CHANNELS`), a non-finite disk pixel
/// (`SHAPECOMP_STATUS_NON_FINITE`, with the pixel), an option out of range
/// (`SHAPECOMP_STATUS_INVALID_PARAMETER` naming `options.<field>`, also when a given region
/// of interest holds no sphere pixel or only degenerate signatures), an unknown
/// `options.signal` (`SHAPECOMP_STATUS_UNKNOWN_ENUM`), a high component that is not flat
/// but has no feature the estimate can measure (`SHAPECOMP_STATUS_INVALID_BUFFER` or
/// `SHAPECOMP_STATUS_INVALID_PARAMETER` naming `matcap`: give `options.high_variance`
/// then; a flat or black component is taken as Lambertian instead), and the descriptor
/// errors of the image.
///
/// # Safety
/// `matcap` must be NULL or point to a readable descriptor of readable memory; `options`
/// must be NULL or point to a readable struct of the `struct_size` it declares; `out` must
/// be NULL or point to a writable pointer. The image may not be written by another thread
/// during the call.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_matcap_decompose(
    matcap: *const ShapecompImage,
    options: *const ShapecompMatcapOptions,
    out: *mut *mut ShapecompMatcap,
) -> ShapecompStatus {
    ffi_boundary(|| {
        let out = Out::required(out, "out")?;
        // SAFETY: `matcap` is NULL or a readable descriptor (this function's contract).
        let desc = unsafe { try_ref(matcap, "matcap") }?;
        // SAFETY: the caller guarantees the memory the descriptor covers.
        let (view, _) =
            unsafe { desc.view("matcap") }?.ok_or_else(|| Error::missing("matcap", "the MatCap image to decompose"))?;
        check_matcap_geometry(&view)?;
        // SAFETY: `options` is NULL or a readable, versioned struct (this function's contract).
        let options = unsafe { read_versioned(options, "options") }?.unwrap_or_default();
        let opts = options.to_options(view.width())?;
        // Only RGB is copied: the descriptor may point into a wide interleaved frame.
        let (w, h) = (view.width(), view.height());
        let mut rgb = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                rgb.extend_from_slice(&view.pixel(x, y)[..3]);
            }
        }
        let m = MatCap::new("matcap", &Image::from_vec("matcap", rgb, w, h, 3)?)?;
        let decomposition = decompose(&m, &opts).map_err(|e| name_options(e, opts.roi.is_some()))?;
        let value = MatcapHandleValue { decomposition, given: opts.variances.map(|v| v.is_some()) };
        let handle = ShapecompMatcap::into_handle(Arc::new(value));
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(handle) };
        Ok(())
    })
}

/// The checks of [`MatCap::new`] that need no copy, and the size limit of this ABI.
fn check_matcap_geometry(view: &ImageView) -> AbiResult<()> {
    let (w, h) = (view.width(), view.height());
    if w != h {
        return Err(AbiError::invalid_buffer("matcap", format!("a MatCap is square; this one is {w}x{h}")));
    }
    let max = SHAPECOMP_MATCAP_MAX_SIZE as usize;
    if !(crate::core::matcap::MIN_SIZE..=max).contains(&w) {
        return Err(AbiError::invalid_buffer(
            "matcap",
            format!("is {w}x{h} but a MatCap is {0}x{0} to {max}x{max} pixels", crate::core::matcap::MIN_SIZE),
        ));
    }
    if view.channels() < 3 {
        return Err(Error::TooFewChannels { buffer: "matcap".into(), needed: 3, found: view.channels() }.into());
    }
    Ok(())
}

/// A decomposition error with the option names of the C struct: the library names the
/// region `roi` and the window options by their Rust names.
fn name_options(e: Error, roi_given: bool) -> AbiError {
    match e {
        Error::InvalidParameter { name, reason } => {
            let name = match name.as_str() {
                "roi" if roi_given => "options.roi_x0".to_string(),
                "roi" => "matcap".to_string(),
                "grid" | "windows" | "min_window_pixels" | "map_size" | "low_variance" | "high_variance" => {
                    format!("options.{name}")
                }
                _ => name,
            };
            AbiError::Core(Error::InvalidParameter { name, reason })
        }
        other => other.into(),
    }
}

/// Writes what a decomposed MatCap holds to `*out`.
///
/// # Safety
/// `matcap` is any pointer (NULL, freed and foreign handles are detected); `out` must be
/// NULL or point to a writable `ShapecompMatcapInfo`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_matcap_info(
    matcap: *const ShapecompMatcap,
    out: *mut ShapecompMatcapInfo,
) -> ShapecompStatus {
    ffi_boundary(|| {
        // The call holds its own reference: a free elsewhere cannot pull it away.
        // SAFETY: `matcap` is a token looked up in the registry, never dereferenced.
        let held = unsafe { ShapecompMatcap::try_borrow(matcap, "matcap") }?;
        let out = Out::required(out, "out")?;
        let d = &held.decomposition;
        let info = ShapecompMatcapInfo {
            matcap_size: d.matcap_size as u32,
            low: component_info(&d.low, held.given[0]),
            high: component_info(&d.high, held.given[1]),
        };
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(info) };
        Ok(())
    })
}

/// A component's info (pixel coordinates are below the MatCap side, at most 16384).
fn component_info(c: &Component, given: bool) -> ShapecompMatcapComponentInfo {
    let mut info = ShapecompMatcapComponentInfo {
        base_color: c.base_colour.to_array(),
        base_pixel: [c.base_pixel.0 as u32, c.base_pixel.1 as u32],
        variance: c.variance,
        slope: c.map.slope,
        map_size: c.map.map.size() as u32,
        variance_source: if given { SHAPECOMP_MATCAP_VARIANCE_GIVEN } else { SHAPECOMP_MATCAP_VARIANCE_LAMBERTIAN },
        blind_texels: c.map.blind_texels as u64,
        ..Default::default()
    };
    if let Some(e) = &c.estimate {
        info.variance_source = SHAPECOMP_MATCAP_VARIANCE_ESTIMATED;
        info.signature_case = match e.case {
            SignatureCase::Minimum => SHAPECOMP_MATCAP_SIGNATURE_MINIMUM,
            SignatureCase::Inflection => SHAPECOMP_MATCAP_SIGNATURE_INFLECTION,
            SignatureCase::Widest => SHAPECOMP_MATCAP_SIGNATURE_WIDEST,
            SignatureCase::Degenerate => SHAPECOMP_MATCAP_SIGNATURE_DEGENERATE,
        };
        info.estimate_roi = [e.roi.x0, e.roi.y0, e.roi.x1, e.roi.y1].map(|v| v as u32);
        info.estimate_pixel = [e.pixel.0 as u32, e.pixel.1 as u32];
        info.estimate_window = e.window;
        info.estimate_used_pixels = e.used as u64;
        info.estimate_discarded_pixels = e.discarded as u64;
    }
    info
}

/// Reads a `float[3]` argument.
///
/// # Safety
/// `ptr` must be NULL or point to 3 readable floats.
unsafe fn read_vec3(ptr: *const f32, name: &'static str) -> AbiResult<Vec3> {
    // SAFETY: forwarded contract (`[f32; 3]` has the alignment of `f32`).
    let v = unsafe { try_ref(ptr.cast::<[f32; 3]>(), name) }?;
    Ok(Vec3::from_array(*v))
}

/// Adds a light to one component of `matcap` (thesis 4.3.1) and writes the result as a
/// new handle to `*out` (only on success); `matcap` itself is unchanged — handles are
/// immutable — and both are freed with `shapecomp_matcap_free`.
///
/// The light is a Gaussian on the component's environment, centred on the direction the
/// MatCap's sphere shows at the screen-space `normal` (3 floats, finite, not zero;
/// normalized), of angular standard deviation `sqrt(size² + ν)` (`size` in radians, finite
/// and ≥ 0: the brush blurred by the material), with peak `color` (3 finite floats, in the
/// MatCap's units) where it is painted.
///
/// Failures: an unknown `component` (`SHAPECOMP_STATUS_UNKNOWN_ENUM`), a NULL `normal`,
/// `color` or `out` (`SHAPECOMP_STATUS_NULL_ARGUMENT`), a zero or non-finite `normal`, a
/// negative or non-finite `size`, a non-finite `color` (`SHAPECOMP_STATUS_INVALID_PARAMETER`).
///
/// # Safety
/// `matcap` is any pointer (NULL, freed and foreign handles are detected); `normal` and
/// `color` must be NULL or point to 3 readable floats; `out` must be NULL or point to a
/// writable pointer.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_matcap_paint_light(
    matcap: *const ShapecompMatcap,
    component: ShapecompMatcapComponent,
    normal: *const f32,
    size: f32,
    color: *const f32,
    out: *mut *mut ShapecompMatcap,
) -> ShapecompStatus {
    ffi_boundary(|| {
        // SAFETY: `matcap` is a token looked up in the registry, never dereferenced.
        let held = unsafe { ShapecompMatcap::try_borrow(matcap, "matcap") }?;
        let out = Out::required(out, "out")?;
        // SAFETY: NULL or 3 readable floats (this function's contract).
        let n = unsafe { read_vec3(normal, "normal") }?;
        // SAFETY: NULL or 3 readable floats (this function's contract).
        let c = unsafe { read_vec3(color, "color") }?;
        if !(n.is_finite() && n.length_squared() > 1e-12) {
            return Err(AbiError::invalid_parameter("normal", format!("is {n} but must be finite and not zero")));
        }
        if !(size.is_finite() && size >= 0.0) {
            return Err(AbiError::invalid_parameter("size", format!("is {size} but must be finite and ≥ 0 radians")));
        }
        if !c.is_finite() {
            return Err(AbiError::invalid_parameter("color", format!("is {c} but must be finite")));
        }
        let mut value = MatcapHandleValue::clone(&held);
        let target = match component {
            SHAPECOMP_MATCAP_COMPONENT_LOW => &mut value.decomposition.low,
            SHAPECOMP_MATCAP_COMPONENT_HIGH => &mut value.decomposition.high,
            other => {
                return Err(AbiError::UnknownEnum {
                    name: "component".into(),
                    value: other,
                    expected: "SHAPECOMP_MATCAP_COMPONENT_LOW = 0 or SHAPECOMP_MATCAP_COMPONENT_HIGH = 1",
                })
            }
        };
        paint_light(target, n.normalize(), size, c)?;
        let handle = ShapecompMatcap::into_handle(Arc::new(value));
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(handle) };
        Ok(())
    })
}

/// Releases a `ShapecompMatcap` handle. NULL is a no-op; materials prepared from it stay
/// valid (they hold their own copy). A pointer that is not a live handle is detected and
/// changes nothing; the message is left for `shapecomp_last_error`.
///
/// # Safety
/// None beyond the function's own: `matcap` is never dereferenced.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_matcap_free(matcap: *mut ShapecompMatcap) {
    // SAFETY: `matcap` is never dereferenced: handles are tokens, looked up in the registry.
    let _ = ffi_boundary(|| unsafe { ShapecompMatcap::free(matcap, "matcap") });
}

/// Writes the default (identity) component edit to `out`.
///
/// # Safety
/// `out` must be NULL (→ `SHAPECOMP_STATUS_NULL_ARGUMENT`) or point to a writable
/// `ShapecompMatcapEdit`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_matcap_edit_default(out: *mut ShapecompMatcapEdit) -> ShapecompStatus {
    ffi_boundary(|| {
        let out = Out::required(out, "out")?;
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(ShapecompMatcapEdit::default()) };
        Ok(())
    })
}

/// Prepares a material from the low component of `low_matcap` edited by `low_edit` and the
/// high component of `high_matcap` edited by `high_edit`, and writes a new handle to `*out`
/// (only on success; free it with `shapecomp_matcap_material_free`). The two MatCaps may
/// be the same handle or two different ones (mixing MatCaps); an edit NULL means none.
///
/// Rougher edits blur the component's map here: measured 0.1–0.5 s per component for
/// 96² to 512² MatCaps at Δν = 0.002–0.01 (2 cores), against 0.3–0.4 s to render a 1080p
/// normal buffer; an unedited component takes about a millisecond. Prepare once per edit
/// and render many times. The material holds its own copy: the MatCap handles may be freed
/// after this call.
///
/// Failures: an edit field out of range (`SHAPECOMP_STATUS_INVALID_PARAMETER` naming
/// `low_edit.<field>` or `high_edit.<field>`), a wrong `struct_size`, and the handle errors.
///
/// # Safety
/// `low_matcap` and `high_matcap` are any pointers (NULL, freed and foreign handles are
/// detected); `low_edit` and `high_edit` must be NULL or point to readable structs of the
/// `struct_size` they declare; `out` must be NULL or point to a writable pointer.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_matcap_prepare(
    low_matcap: *const ShapecompMatcap,
    low_edit: *const ShapecompMatcapEdit,
    high_matcap: *const ShapecompMatcap,
    high_edit: *const ShapecompMatcapEdit,
    out: *mut *mut ShapecompMatcapMaterial,
) -> ShapecompStatus {
    ffi_boundary(|| {
        // SAFETY: tokens looked up in the registry, never dereferenced.
        let low = unsafe { ShapecompMatcap::try_borrow(low_matcap, "low_matcap") }?;
        // SAFETY: as above.
        let high = unsafe { ShapecompMatcap::try_borrow(high_matcap, "high_matcap") }?;
        let out = Out::required(out, "out")?;
        // SAFETY: NULL or a readable, versioned struct (this function's contract).
        let low_edit = unsafe { read_versioned(low_edit, "low_edit") }?.unwrap_or_default().to_edit("low_edit")?;
        // SAFETY: as above.
        let high_edit = unsafe { read_versioned(high_edit, "high_edit") }?.unwrap_or_default().to_edit("high_edit")?;
        let material = Material {
            low: prepare(&low.decomposition.low, &low_edit, "low_edit")?,
            high: prepare(&high.decomposition.high, &high_edit, "high_edit")?,
        };
        let handle = ShapecompMatcapMaterial::into_handle(Arc::new(material));
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(handle) };
        Ok(())
    })
}

/// Releases a `ShapecompMatcapMaterial` handle. NULL is a no-op. A pointer that is not a
/// live handle is detected and changes nothing; the message is left for
/// `shapecomp_last_error`.
///
/// # Safety
/// None beyond the function's own: `material` is never dereferenced.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_matcap_material_free(material: *mut ShapecompMatcapMaterial) {
    // SAFETY: `material` is never dereferenced: handles are tokens, looked up in the registry.
    let _ = ffi_boundary(|| unsafe { ShapecompMatcapMaterial::free(material, "material") });
}

/// Writes the default render parameters (no rotation, no modulation) to `out`.
///
/// # Safety
/// `out` must be NULL (→ `SHAPECOMP_STATUS_NULL_ARGUMENT`) or point to a writable
/// `ShapecompMatcapRenderParams`.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_matcap_render_params_default(
    out: *mut ShapecompMatcapRenderParams,
) -> ShapecompStatus {
    ffi_boundary(|| {
        let out = Out::required(out, "out")?;
        // SAFETY: checked non-NULL and aligned; writable per the contract.
        unsafe { out.write(ShapecompMatcapRenderParams::default()) };
        Ok(())
    })
}

/// Most bindings named by index in messages; later ones share one name.
const NAMED_BINDINGS: usize = 256;

/// `materials[index].material` as a static name (for the NULL-argument error, whose name is
/// static).
fn binding_name(index: usize) -> &'static str {
    static NAMES: OnceLock<Vec<String>> = OnceLock::new();
    let names = NAMES.get_or_init(|| (0..NAMED_BINDINGS).map(|i| format!("materials[{i}].material")).collect());
    names.get(index).map_or("materials[≥256].material", |s| s.as_str())
}

/// The bindings array, checked.
///
/// # Safety
/// `ptr` must be NULL or point to `count` readable bindings.
unsafe fn read_bindings<'a>(
    ptr: *const ShapecompMatcapBinding,
    count: usize,
) -> AbiResult<&'a [ShapecompMatcapBinding]> {
    if count == 0 {
        return Err(AbiError::invalid_parameter("material_count", "is 0 but at least one material is needed"));
    }
    if ptr.is_null() {
        return Err(AbiError::NullArgument { name: "materials" });
    }
    if !ptr.is_aligned() {
        return Err(AbiError::invalid_parameter("materials", "pointer is misaligned"));
    }
    if count > isize::MAX as usize / std::mem::size_of::<ShapecompMatcapBinding>() {
        return Err(AbiError::invalid_parameter(
            "material_count",
            format!("{count} bindings overflow the address space"),
        ));
    }
    // SAFETY: non-NULL, aligned, extent fits; readability is the caller's contract.
    Ok(unsafe { std::slice::from_raw_parts(ptr, count) })
}

/// Shades the screen-space `normals` with MatCap materials into `out` (thesis 4.2–4.3).
///
/// Each pixel takes the material whose binding id equals the first channel of `ids`
/// (exactly); without `ids` (NULL or an all-zero descriptor) every pixel takes
/// `materials[0]` and the other bindings are only validated. `normals` (xyz in the first 3
/// channels, normalized when read) is required; pixels with a zero or non-finite normal, or
/// an id no binding has, are skipped: RGB 0, counted in `report`. `params` NULL means no
/// rotation and no modulation.
///
/// `out` must be the normals' size with at least 3 channels, any row stride (negative for
/// bottom-up), and must not overlap any input image (→ `SHAPECOMP_STATUS_ALIASED_BUFFER`).
/// RGB is written; channels past RGB and row padding are not. `ids`, `params->ao`,
/// `params->low_texture` and `params->high_texture` must be the normals' size with at
/// least 1, 1, 3 and 3 channels. Every argument is validated before `out` is written: on
/// any failure except `SHAPECOMP_STATUS_PANIC` the output is untouched. Runs in parallel;
/// the result does not depend on the thread count.
///
/// Failures: `material_count` 0, a non-finite or repeated `materials[i].id`, an invalid
/// `params.rotation`, a wrong `struct_size` (`SHAPECOMP_STATUS_INVALID_PARAMETER`); a
/// NULL, freed or foreign `materials[i].material` (`SHAPECOMP_STATUS_NULL_ARGUMENT` /
/// `SHAPECOMP_STATUS_INVALID_PARAMETER`); sizes (`SHAPECOMP_STATUS_SIZE_MISMATCH`),
/// channels (`SHAPECOMP_STATUS_TOO_FEW_CHANNELS`), and the descriptor errors of every image.
///
/// # Safety
/// `materials` must be NULL or point to `material_count` readable bindings (whose
/// `material` fields are any pointers: NULL, freed and foreign handles are detected);
/// `normals` and `ids` must be NULL or point to readable descriptors of readable memory, as
/// must the images of `params`, which must be NULL or point to a readable struct of the
/// `struct_size` it declares; `out` must point to a readable descriptor of memory that is
/// writable for its whole extent; `report` must be NULL or point to a writable
/// `ShapecompMatcapRenderReport`. No buffer may be accessed by another thread during the
/// call except for reading the inputs.
#[no_mangle]
pub unsafe extern "C" fn shapecomp_matcap_render(
    materials: *const ShapecompMatcapBinding,
    material_count: usize,
    normals: *const ShapecompImage,
    ids: *const ShapecompImage,
    params: *const ShapecompMatcapRenderParams,
    out: *const ShapecompMutImage,
    report: *mut ShapecompMatcapRenderReport,
) -> ShapecompStatus {
    ffi_boundary(|| {
        // SAFETY: NULL or `material_count` readable bindings (this function's contract).
        let bindings = unsafe { read_bindings(materials, material_count) }?;
        let mut held: Vec<(f32, Arc<Material>)> = Vec::with_capacity(bindings.len());
        for (i, b) in bindings.iter().enumerate() {
            if b.material.is_null() {
                return Err(AbiError::NullArgument { name: binding_name(i) });
            }
            // SAFETY: a token looked up in the registry, never dereferenced.
            let m = unsafe { ShapecompMatcapMaterial::try_borrow(b.material, "material") }.map_err(|e| match e {
                AbiError::Core(Error::InvalidParameter { reason, .. }) => {
                    AbiError::invalid_parameter(&format!("materials[{i}].material"), reason)
                }
                other => other,
            })?;
            if !b.id.is_finite() {
                return Err(AbiError::invalid_parameter(
                    &format!("materials[{i}].id"),
                    format!("is {} but ids are finite", b.id),
                ));
            }
            if let Some(j) = held.iter().position(|(id, _)| *id == b.id) {
                return Err(AbiError::invalid_parameter(
                    &format!("materials[{i}].id"),
                    format!("{} is also the id of materials[{j}]; each id takes one material", b.id),
                ));
            }
            held.push((b.id, m));
        }
        // SAFETY: NULL or a readable descriptor (this function's contract).
        let normals_desc = unsafe { try_ref(normals, "normals") }?;
        let mut regions = Regions::new();
        // SAFETY: the caller guarantees the memory the descriptor covers.
        let normals = unsafe { regions.opt(normals_desc, "normals") }?
            .ok_or_else(|| Error::missing("normals", "the screen-space normals to shade"))?;
        // SAFETY: NULL or a readable descriptor (this function's contract).
        let ids = match unsafe { try_opt_ref(ids, "ids") }? {
            // SAFETY: the caller guarantees the memory the descriptor covers.
            Some(d) => unsafe { regions.opt(d, "ids") }?,
            None => None,
        };
        // SAFETY: NULL or a readable, versioned struct (this function's contract).
        let params = unsafe { read_versioned(params, "params") }?.unwrap_or_default();
        let rotation = params.quat()?;
        // SAFETY: the caller guarantees the memory each descriptor covers.
        let modulation = unsafe {
            Modulation {
                ao: regions.opt(&params.ao, "ao")?,
                low_texture: regions.opt(&params.low_texture, "low_texture")?,
                high_texture: regions.opt(&params.high_texture, "high_texture")?,
            }
        };
        // SAFETY: NULL or a readable descriptor (this function's contract).
        let out_desc = unsafe { try_ref(out, "out") }?;
        let report = Out::optional(report, "report")?;
        // SAFETY: the caller guarantees the memory `out` describes, not shared with any
        // input (checked against their regions).
        let mut view = unsafe { out_desc.view_mut("out", &regions.0) }?;
        check_geometry("out", (view.width(), view.height()), view.channels(), (normals.width(), normals.height()), 3)?;
        let materials: Vec<(f32, &Material)> = held.iter().map(|(id, m)| (*id, &**m)).collect();
        let (image, counts) = render(normals, ids, &materials, rotation, &modulation)?;
        let (w, c) = (image.width, view.channels());
        view.par_rows_mut(|y, row| {
            let src = &image.data[y * w * 3..(y + 1) * w * 3];
            for (px, rgb) in row.chunks_exact_mut(c).zip(src.chunks_exact(3)) {
                px[..3].copy_from_slice(rgb);
            }
        });
        if let Some(r) = report {
            // SAFETY: checked non-NULL and aligned; writable per the contract.
            unsafe {
                r.write(ShapecompMatcapRenderReport { shaded: counts.shaded as u64, skipped: counts.skipped as u64 })
            };
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_match_the_library() {
        let o = ShapecompMatcapOptions::default();
        let d = o.to_options(96).unwrap();
        assert_eq!(d, DecomposeOptions::default());
        assert_eq!(ShapecompMatcapEdit::default().to_edit("edit").unwrap(), ComponentEdit::default());
        assert_eq!(ShapecompMatcapRenderParams::default().quat().unwrap(), Quat::IDENTITY);
    }

    #[test]
    fn binding_names_are_per_index() {
        assert_eq!(binding_name(0), "materials[0].material");
        assert_eq!(binding_name(255), "materials[255].material");
        assert_eq!(binding_name(256), "materials[≥256].material");
    }
}
