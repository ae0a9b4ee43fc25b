//! Reconstruction options of the C ABI that tune the reflection maps (`eta`,
//! `seam_blur_sigma`, `min_reflection_visibility`): their defaults are the library's, they
//! reach the library (the ABI's output equals the library's with the same options, bit for
//! bit, and differs from the default where the option matters), out-of-range values are
//! refused, and callers built against the older versions of the struct (`struct_size`
//! ending at `hole_fill_tolerance`, then at `seam_blur_sigma`) still work and get the
//! defaults.

// Structs are built the way C callers build them: `_default`, then set fields.
#![allow(clippy::field_reassign_with_default)]

use shapecomp::abi::*;
use shapecomp::core::environments::Environments;
use shapecomp::core::frame::{FrameInputs, ShadingInput};
use shapecomp::core::image::{Image, ImageView};
use shapecomp::core::preview::raw_map_image;
use shapecomp::core::recomposite::{recomposite, RecompositeParams};
use shapecomp::core::reconstruct::{reconstruct, IdSelection, ReconstructOptions};
use shapecomp::core::reflection::environment::ReflectionOptions;
use std::mem::size_of;
use std::ptr::null;

const W: usize = 64;
const H: usize = 64;

/// A bumpy heightfield seen from above (orthographic): every reflected direction is seen by
/// several bumps, so polygons overlap and `eta` matters; diffuse light linear in n, the
/// reflection a sky gradient with a bright window (sharp edges); modified normals embossed.
struct Scene {
    beauty: Vec<f32>,
    diffuse: Vec<f32>,
    reflection: Vec<f32>,
    normal: Vec<f32>,
    modified: Vec<f32>,
    /// Reflection occlusion: 0.3 on a band of columns, 1 elsewhere.
    occlusion: Vec<f32>,
}

fn environment(r: [f32; 3]) -> [f32; 3] {
    let window = r[0] * 0.3 + r[1] * 0.4 + r[2] * 0.866 > 0.97;
    if window {
        [9.0, 8.0, 7.0]
    } else {
        let t = 0.5 + 0.5 * r[1];
        [0.3 + 0.5 * t, 0.35 + 0.4 * t, 0.5 + 0.3 * t]
    }
}

impl Scene {
    fn new() -> Scene {
        // 1.5 periods, slopes up to ~63°: sheets meet and the seam blur acts there.
        Self::with(1.5, 2.0)
    }

    /// `periods` bumps across the frame, slopes up to `atan(amp)`.
    fn with(periods: f32, amp: f32) -> Scene {
        let mut s = Scene {
            beauty: vec![0.0; W * H * 4],
            diffuse: vec![0.0; W * H * 3],
            reflection: vec![0.0; W * H * 3],
            normal: vec![0.0; W * H * 3],
            modified: vec![0.0; W * H * 3],
            occlusion: (0..W * H).map(|i| if (i % W) / 8 == 3 { 0.3 } else { 1.0 }).collect(),
        };
        let f = std::f32::consts::TAU * periods / W as f32;
        for y in 0..H {
            for x in 0..W {
                let (u, v) = (x as f32 + 0.5, y as f32 + 0.5);
                let (hx, hy) = (amp * (f * u).cos() * (f * v).sin(), amp * (f * u).sin() * (f * v).cos());
                let l = (hx * hx + hy * hy + 1.0).sqrt();
                let n = [-hx / l, hy / l, 1.0 / l];
                let r = [2.0 * n[2] * n[0], 2.0 * n[2] * n[1], 2.0 * n[2] * n[2] - 1.0];
                let d = 0.4 + 0.3 * n[0] + 0.2 * n[1] + 0.3 * n[2];
                let e = environment(r);
                let i = y * W + x;
                s.normal[3 * i..3 * i + 3].copy_from_slice(&n);
                let m = [n[0], n[1], 0.7 * n[2]];
                let ml = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
                s.modified[3 * i..3 * i + 3].copy_from_slice(&[m[0] / ml, m[1] / ml, m[2] / ml]);
                s.diffuse[3 * i..3 * i + 3].copy_from_slice(&[d, d, d]);
                let refl = e.map(|c| 0.3 * c);
                s.reflection[3 * i..3 * i + 3].copy_from_slice(&refl);
                s.beauty[4 * i..4 * i + 4].copy_from_slice(&[d + refl[0], d + refl[1], d + refl[2], 1.0]);
            }
        }
        s
    }

    fn abi_frame(&self) -> ShapecompFrame {
        let mut f = ShapecompFrame::default();
        unsafe { assert_eq!(shapecomp_frame_default(&mut f), SHAPECOMP_STATUS_OK) };
        f.beauty = img(&self.beauty, 4);
        f.diffuse = img(&self.diffuse, 3);
        f.reflection = img(&self.reflection, 3);
        f.normal = img(&self.normal, 3);
        f.reflection_occlusion = img(&self.occlusion, 1);
        f
    }

    fn view<'a>(data: &'a [f32], channels: usize) -> ImageView<'a> {
        ImageView::packed("test", data, W, H, channels).unwrap()
    }

    /// The library's output and raw reflection map with these reflection options.
    fn library(&self, reflection: ReflectionOptions) -> (Vec<f32>, Vec<f32>) {
        self.library_with(reflection, true)
    }

    /// [`Self::library`], with the beauty balance on or off.
    fn library_with(&self, reflection: ReflectionOptions, beauty_balance: bool) -> (Vec<f32>, Vec<f32>) {
        let mut frame = FrameInputs::new(
            Self::view(&self.beauty, 4),
            ShadingInput::Total { shading: Self::view(&self.diffuse, 3), color: None },
            Self::view(&self.normal, 3),
        );
        frame.reflection = Some(ShadingInput::Total { shading: Self::view(&self.reflection, 3), color: None });
        frame.reflection_occlusion = Some(Self::view(&self.occlusion, 1));
        let modified = Self::view(&self.modified, 3);
        let opts = ReconstructOptions {
            ids: IdSelection::Edited,
            reflection: Some(reflection),
            beauty_balance,
            ..Default::default()
        };
        let (envs, _): (Environments, _) = reconstruct(&frame, Some(&modified), &opts, &mut |_, _| {}).unwrap();
        let mut out = Image::filled(W, H, 4, 0.0);
        recomposite(&frame, &modified, &envs, &RecompositeParams::default(), &mut out.view_mut()).unwrap();
        let map = raw_map_image(envs.get(0.0).and_then(|e| e.reflection.as_ref()).expect("a reflection map"));
        (out.data, map.data)
    }

    /// The ABI's output and MAP preview (RGBA) with these options (`Err(status)` if
    /// reconstruction fails).
    fn abi(&self, opts: &ShapecompReconstructOptions) -> Result<(Vec<f32>, Vec<f32>), ShapecompStatus> {
        let frame = self.abi_frame();
        let modified = img(&self.modified, 3);
        let mut envs = std::ptr::null_mut();
        let s = unsafe { shapecomp_reconstruct(&frame, &modified, opts, &mut envs) };
        if s != SHAPECOMP_STATUS_OK {
            return Err(s);
        }
        let mut out = vec![0.0f32; W * H * 4];
        let desc = ShapecompMutImage {
            data: out.as_mut_ptr(),
            width: W as u32,
            height: H as u32,
            row_stride_bytes: (W * 16) as i64,
            channels: 4,
            format: SHAPECOMP_FORMAT_F32,
        };
        let mut report = ShapecompRecompositeReport::default();
        let s = unsafe { shapecomp_recomposite(envs, &frame, &modified, null(), &desc, &mut report) };
        assert_eq!(s, SHAPECOMP_STATUS_OK, "{}", last_error_message());
        assert!(report.reshaded > 0);
        let mut size = 0u32;
        assert_eq!(unsafe { shapecomp_environments_map_size(envs, 0.0, &mut size) }, SHAPECOMP_STATUS_OK);
        let (mw, mh) = (2 * size as usize, size as usize);
        let mut map = vec![0.0f32; mw * mh * 4];
        let desc = ShapecompMutImage {
            data: map.as_mut_ptr(),
            width: mw as u32,
            height: mh as u32,
            row_stride_bytes: (mw * 16) as i64,
            channels: 4,
            format: SHAPECOMP_FORMAT_F32,
        };
        let s = unsafe { shapecomp_environments_preview(envs, 0.0, SHAPECOMP_PREVIEW_MAP, &desc) };
        unsafe { shapecomp_environments_free(envs) };
        assert_eq!(s, SHAPECOMP_STATUS_OK, "{}", last_error_message());
        Ok((out, map))
    }
}

fn img(data: &[f32], channels: u32) -> ShapecompImage {
    ShapecompImage {
        data: data.as_ptr(),
        width: W as u32,
        height: H as u32,
        row_stride_bytes: (W * channels as usize * 4) as i64,
        channels,
        format: SHAPECOMP_FORMAT_F32,
    }
}

fn defaults() -> ShapecompReconstructOptions {
    let mut o = ShapecompReconstructOptions::default();
    o.sh_order = 0;
    unsafe { assert_eq!(shapecomp_reconstruct_options_default(&mut o), SHAPECOMP_STATUS_OK) };
    o
}

#[test]
#[cfg(target_pointer_width = "64")]
fn sizes_of_every_version() {
    assert_eq!(size_of::<ShapecompReconstructOptions>(), 104);
    assert_eq!(RECONSTRUCT_OPTIONS_V6_SIZE, 96);
    assert_eq!(RECONSTRUCT_OPTIONS_V4_SIZE, 88);
    assert_eq!(RECONSTRUCT_OPTIONS_V1_SIZE, 64);
    assert_eq!(RECONSTRUCT_OPTIONS_V2_SIZE, 72);
    assert_eq!(RECONSTRUCT_OPTIONS_V3_SIZE, 80);
}

#[test]
fn defaults_are_the_library_defaults() {
    let o = defaults();
    let r = ReflectionOptions::default();
    assert_eq!(o.struct_size as usize, size_of::<ShapecompReconstructOptions>());
    assert_eq!((o.eta, o.seam_blur_sigma), (r.partial.eta, r.regularize.max_sigma));
    assert_eq!((o.eta, o.seam_blur_sigma), (200.0, 1.5));
    assert_eq!(o.min_reflection_visibility, r.partial.min_reflection_visibility);
    assert_eq!(o.diffuse_fit, SHAPECOMP_DIFFUSE_FIT_LEAST_SQUARES);
    assert_eq!((o.beauty_balance, o.max_ids, o.directional_light), (1, 0, 0));
    assert_eq!((o.shared_reflection, o.reserved), (SHAPECOMP_SHARED_REFLECTION_LEND, 0));
    assert!(r.lend_between_objects);
    assert_eq!(o.min_reflection_pixels as usize, r.min_pixels());
}

#[test]
fn min_reflection_pixels_and_max_ids_reach_the_library() {
    // The 64×64 object has 4,096 pixels: a threshold above that leaves it without a map.
    let s = Scene::new();
    let mut o = defaults();
    o.min_reflection_pixels = 5000;
    let frame = s.abi_frame();
    let modified = img(&s.modified, 3);
    let mut envs = std::ptr::null_mut();
    assert_eq!(unsafe { shapecomp_reconstruct(&frame, &modified, &o, &mut envs) }, SHAPECOMP_STATUS_OK);
    let mut n = 0;
    assert_eq!(unsafe { shapecomp_environments_map_size(envs, 0.0, &mut n) }, SHAPECOMP_STATUS_OK);
    assert_eq!(n, 0, "a map was built below the threshold");
    unsafe { shapecomp_environments_free(envs) };
    o.min_reflection_pixels = 4096;
    assert!(s.abi(&o).is_ok(), "no map at the threshold");
    // One id and a limit of one: fine; the fourth version's callers (reserved = 0) get
    // the default limit.
    let mut o = defaults();
    o.max_ids = 1;
    assert!(s.abi(&o).is_ok());
    o.struct_size = RECONSTRUCT_OPTIONS_V4_SIZE as u32;
    o.min_reflection_pixels = 5000; // past a fourth-version struct: not read
    o.max_ids = 0;
    assert!(s.abi(&o).is_ok());
}

#[test]
fn min_reflection_visibility_reaches_the_library() {
    let s = Scene::new();
    let default = bits(&s.library(ReflectionOptions::default()));
    let mut lib = ReflectionOptions::default();
    lib.partial.min_reflection_visibility = 0.5;
    let mut o = defaults();
    o.min_reflection_visibility = 0.5;
    let drop_occluded = bits(&s.library(lib));
    assert!(drop_occluded.1 != default.1, "the occluded band does not matter on this scene");
    assert_eq!(bits(&s.abi(&o).unwrap()), drop_occluded);
    o.min_reflection_visibility = 1.5;
    assert_eq!(s.abi(&o).unwrap_err(), SHAPECOMP_STATUS_INVALID_PARAMETER);
    assert!(last_error_message().contains("min_reflection_visibility"), "{}", last_error_message());
}

#[test]
fn the_diffuse_fit_reaches_the_library() {
    // The diffuse light of the occlusion band darkened: the two fits differ there.
    let mut s = Scene::new();
    for i in 0..W * H {
        if s.occlusion[i] < 1.0 {
            for c in 0..3 {
                let dark = 0.5 * s.diffuse[3 * i + c];
                s.beauty[4 * i + c] -= dark;
                s.diffuse[3 * i + c] -= dark;
            }
        }
    }
    let default = bits(&s.abi(&defaults()).unwrap());
    let mut o = defaults();
    o.diffuse_fit = SHAPECOMP_DIFFUSE_FIT_UPPER_ENVELOPE;
    let envelope = bits(&s.abi(&o).unwrap());
    assert!(envelope.0 != default.0, "the envelope fit reshades like least squares on this scene");
    // The reflection map does not depend on the diffuse fit.
    assert_eq!(envelope.1, default.1);
    o.diffuse_fit = 2;
    assert_eq!(s.abi(&o).unwrap_err(), SHAPECOMP_STATUS_UNKNOWN_ENUM);
    assert!(last_error_message().contains("diffuse_fit"), "{}", last_error_message());
}

#[test]
fn the_beauty_balance_reaches_the_library() {
    // The beauty 20 % above the passes' sum on a band of columns: balanced, the fit there
    // follows the beauty.
    let mut s = Scene::new();
    for i in 0..W * H {
        if (i % W) / 8 == 5 {
            for c in 0..3 {
                s.beauty[4 * i + c] *= 1.2;
            }
        }
    }
    let mut o = defaults();
    let balanced = bits(&s.abi(&o).unwrap());
    o.beauty_balance = 0;
    let as_given = bits(&s.abi(&o).unwrap());
    assert!(balanced.0 != as_given.0 && balanced.1 != as_given.1, "the balance changes nothing");
    assert_eq!(as_given, bits(&s.library_with(ReflectionOptions::default(), false)));
    assert_eq!(balanced, bits(&s.library_with(ReflectionOptions::default(), true)));
    let mut o = defaults();
    o.directional_light = 2;
    assert_eq!(s.abi(&o).unwrap_err(), SHAPECOMP_STATUS_INVALID_PARAMETER);
    assert!(last_error_message().contains("directional_light"), "{}", last_error_message());
}

#[test]
fn the_sixth_version_of_the_struct_gets_the_defaults_and_bad_sharing_values_are_refused() {
    let s = Scene::new();
    let default = bits(&s.abi(&defaults()).unwrap());
    let mut o = defaults();
    o.struct_size = RECONSTRUCT_OPTIONS_V6_SIZE as u32;
    o.shared_reflection = 7;
    o.reserved = 3;
    assert_eq!(bits(&s.abi(&o).unwrap()), default);
    let mut o = defaults();
    o.shared_reflection = SHAPECOMP_SHARED_REFLECTION_NONE;
    assert!(s.abi(&o).is_ok());
    o.shared_reflection = 2;
    assert_eq!(s.abi(&o).unwrap_err(), SHAPECOMP_STATUS_INVALID_PARAMETER);
    assert!(last_error_message().contains("shared_reflection"), "{}", last_error_message());
    let mut o = defaults();
    o.reserved = 1;
    assert_eq!(s.abi(&o).unwrap_err(), SHAPECOMP_STATUS_INVALID_PARAMETER);
    assert!(last_error_message().contains("reserved"), "{}", last_error_message());
}

#[test]
fn the_fourth_version_of_the_struct_gets_the_defaults() {
    let s = Scene::new();
    let default = bits(&s.abi(&defaults()).unwrap());
    let mut o = defaults();
    o.struct_size = RECONSTRUCT_OPTIONS_V4_SIZE as u32;
    o.min_reflection_pixels = 0;
    o.directional_light = 7;
    assert_eq!(bits(&s.abi(&o).unwrap()), default);
    // Its own fields are still read.
    o.map_size = 16;
    assert!(bits(&s.abi(&o).unwrap()) != default);
}

#[test]
fn the_third_version_of_the_struct_gets_the_defaults() {
    let s = Scene::new();
    let default = bits(&s.abi(&defaults()).unwrap());
    let mut o = defaults();
    o.struct_size = RECONSTRUCT_OPTIONS_V3_SIZE as u32;
    o.beauty_balance = 0;
    o.directional_light = 7;
    assert_eq!(bits(&s.abi(&o).unwrap()), default);
    // Its own fields are still read.
    o.map_size = 16;
    assert!(bits(&s.abi(&o).unwrap()) != default);
}

#[test]
fn the_second_version_of_the_struct_gets_the_defaults() {
    let s = Scene::new();
    let default = bits(&s.abi(&defaults()).unwrap());
    // A second-version caller: its struct ends at `seam_blur_sigma`; the padding beyond
    // (here garbage) is never read.
    let mut o = defaults();
    o.struct_size = RECONSTRUCT_OPTIONS_V2_SIZE as u32;
    o.min_reflection_visibility = f32::NAN;
    o.diffuse_fit = 7;
    o.directional_light = 7;
    assert_eq!(bits(&s.abi(&o).unwrap()), default);
    // Its own last field is still read.
    o.seam_blur_sigma = 0.0;
    assert!(bits(&s.abi(&o).unwrap()) != default);
}

/// Bits of the output and of the map (RGBA both).
fn bits((out, map): &(Vec<f32>, Vec<f32>)) -> (Vec<u32>, Vec<u32>) {
    let b = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect();
    (b(out), b(map))
}

#[test]
fn eta_and_seam_blur_reach_the_library() {
    let s = Scene::new();
    let default = bits(&s.library(ReflectionOptions::default()));
    assert_eq!(bits(&s.abi(&defaults()).unwrap()), default);

    let mut lib = ReflectionOptions::default();
    lib.partial.eta = 5.0;
    let mut o = defaults();
    o.eta = 5.0;
    let with_eta = bits(&s.library(lib));
    assert!(with_eta.0 != default.0 && with_eta.1 != default.1, "η does not matter on this scene");
    assert_eq!(bits(&s.abi(&o).unwrap()), with_eta);

    let mut lib = ReflectionOptions::default();
    lib.regularize.max_sigma = 0.0;
    let mut o = defaults();
    o.seam_blur_sigma = 0.0;
    let no_blur = bits(&s.library(lib));
    assert!(no_blur.1 != default.1, "the seam blur does not act on this scene");
    assert_eq!(bits(&s.abi(&o).unwrap()), no_blur);
}

#[test]
fn the_first_version_of_the_struct_gets_the_defaults() {
    let s = Scene::new();
    let default = bits(&s.abi(&defaults()).unwrap());
    // A first-version caller: its struct ends at `hole_fill_tolerance`; what lies beyond
    // (here garbage) is never read.
    let mut o = defaults();
    o.struct_size = RECONSTRUCT_OPTIONS_V1_SIZE as u32;
    o.eta = -1.0;
    o.seam_blur_sigma = f32::NAN;
    o.min_reflection_visibility = f32::NAN;
    o.diffuse_fit = 7;
    o.directional_light = 7;
    assert_eq!(bits(&s.abi(&o).unwrap()), default);
    // Its other fields are still read.
    o.map_size = 16;
    assert!(bits(&s.abi(&o).unwrap()) != default);
}

#[test]
fn out_of_range_values_and_unknown_sizes_are_refused() {
    let s = Scene::new();
    for (eta, sigma, needle) in
        [(-1.0, 1.5, "eta"), (f32::NAN, 1.5, "eta"), (200.0, 9.0, "max_sigma"), (200.0, -0.5, "max_sigma")]
    {
        let mut o = defaults();
        o.eta = eta;
        o.seam_blur_sigma = sigma;
        assert_eq!(s.abi(&o).unwrap_err(), SHAPECOMP_STATUS_INVALID_PARAMETER, "η {eta}, σ {sigma}");
        assert!(last_error_message().contains(needle), "{}", last_error_message());
    }
    let mut o = defaults();
    o.struct_size = RECONSTRUCT_OPTIONS_V1_SIZE as u32 + 4;
    assert_eq!(s.abi(&o).unwrap_err(), SHAPECOMP_STATUS_INVALID_PARAMETER);
    assert!(last_error_message().contains("struct_size"), "{}", last_error_message());
}
