//! The C ABI called from Rust: every bad descriptor gets its status and a message naming
//! the buffer, nothing panics across, outputs are written only on success, identity holds
//! bit for bit, and a bottom-up (negative-stride) output equals a top-down one.

// Structs are built the way C callers build them: `_default`, then set fields.
#![allow(clippy::field_reassign_with_default)]

use crate::expect;
use glam::{Quat, Vec3};
use shapecomp::abi::*;
use std::mem::size_of;
use std::ptr::{null, null_mut};

const W: u32 = 24;
const H: u32 = 20;

/// An analytic sphere: camera-space normals, diffuse light linear in n (so order-1 SH,
/// hence the default order 2, represents it exactly), beauty = diffuse (RGBA, α = 1),
/// and modified normals tilted inside a square.
struct Scene {
    beauty: Vec<f32>,
    diffuse: Vec<f32>,
    normal: Vec<f32>,
    modified: Vec<f32>,
}

const LIGHT: [f32; 3] = [0.48, 0.6, 0.64];

fn shade(n: [f32; 3]) -> [f32; 3] {
    let d = n[0] * LIGHT[0] + n[1] * LIGHT[1] + n[2] * LIGHT[2];
    [0.6 + 0.35 * d, 0.5 + 0.3 * d, 0.4 + 0.25 * d]
}

fn in_square(x: u32, y: u32) -> bool {
    (8..14).contains(&x) && (7..13).contains(&y)
}

impl Scene {
    fn new() -> Scene {
        let (w, h) = (W as usize, H as usize);
        let mut s = Scene {
            beauty: vec![0.0; w * h * 4],
            diffuse: vec![0.0; w * h * 3],
            normal: vec![0.0; w * h * 3],
            modified: vec![],
        };
        let (cx, cy, r) = (w as f32 / 2.0, h as f32 / 2.0, 9.0);
        for y in 0..h {
            for x in 0..w {
                let u = (x as f32 + 0.5 - cx) / r;
                let v = -(y as f32 + 0.5 - cy) / r;
                let i = y * w + x;
                // Background: zero normal, a constant beauty the library must leave alone.
                s.beauty[i * 4..i * 4 + 4].copy_from_slice(&[0.05, 0.1, 0.2, 1.0]);
                if u * u + v * v >= 1.0 {
                    continue;
                }
                let n = [u, v, (1.0 - u * u - v * v).sqrt()];
                let d = shade(n);
                s.normal[i * 3..i * 3 + 3].copy_from_slice(&n);
                s.diffuse[i * 3..i * 3 + 3].copy_from_slice(&d);
                s.beauty[i * 4..i * 4 + 3].copy_from_slice(&d);
            }
        }
        s.modified = s.normal.clone();
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) * 3;
                if in_square(x as u32, y as u32) {
                    let m = &mut s.modified[i..i + 3];
                    let t = [m[0] + 0.3, m[1] - 0.2, m[2]];
                    let l = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
                    m.copy_from_slice(&[t[0] / l, t[1] / l, t[2] / l]);
                }
            }
        }
        s
    }

    fn frame(&self) -> ShapecompFrame {
        let mut f = ShapecompFrame::default();
        f.beauty = img(&self.beauty, 4);
        f.diffuse = img(&self.diffuse, 3);
        f.normal = img(&self.normal, 3);
        f
    }
}

fn img(data: &[f32], channels: u32) -> ShapecompImage {
    assert_eq!(data.len(), (W * H * channels) as usize);
    ShapecompImage {
        data: data.as_ptr(),
        width: W,
        height: H,
        row_stride_bytes: i64::from(W * channels * 4),
        channels,
        format: SHAPECOMP_FORMAT_F32,
    }
}

/// A caller-owned output with `pad` floats of padding per row, top-down or bottom-up.
struct OutBuf {
    mem: Vec<f32>,
    row: usize,
    bottom_up: bool,
}

const PAD_VALUE: f32 = -7.0;

impl OutBuf {
    fn new(channels: u32, pad: usize, bottom_up: bool) -> OutBuf {
        let row = (W * channels) as usize + pad;
        OutBuf { mem: vec![PAD_VALUE; row * H as usize], row, bottom_up }
    }
    fn desc(&mut self, channels: u32) -> ShapecompMutImage {
        let stride = (self.row * 4) as i64;
        let (data, row_stride_bytes) = if self.bottom_up {
            // Row 0 (top) is the last row in memory.
            (self.mem[self.row * (H as usize - 1)..].as_mut_ptr(), -stride)
        } else {
            (self.mem.as_mut_ptr(), stride)
        };
        ShapecompMutImage { data, width: W, height: H, row_stride_bytes, channels, format: SHAPECOMP_FORMAT_F32 }
    }
    /// Row `y` (top = 0) without padding.
    fn row(&self, y: usize, channels: u32) -> &[f32] {
        let mem_row = if self.bottom_up { H as usize - 1 - y } else { y };
        &self.mem[mem_row * self.row..mem_row * self.row + (W * channels) as usize]
    }
    fn packed(&self, channels: u32) -> Vec<f32> {
        (0..H as usize).flat_map(|y| self.row(y, channels).to_vec()).collect()
    }
}

fn message() -> String {
    last_error_message()
}

fn reconstruct(
    frame: &ShapecompFrame,
    modified: Option<&ShapecompImage>,
    opts: Option<&ShapecompReconstructOptions>,
) -> Result<*mut ShapecompEnvironments, ShapecompStatus> {
    let sentinel = std::ptr::dangling_mut::<ShapecompEnvironments>();
    let mut envs = sentinel;
    let s = unsafe {
        shapecomp_reconstruct(
            frame,
            modified.map_or(null(), |m| m as *const _),
            opts.map_or(null(), |o| o as *const _),
            &mut envs,
        )
    };
    if s == SHAPECOMP_STATUS_OK {
        assert!(!envs.is_null() && envs != sentinel);
        Ok(envs)
    } else {
        assert_eq!(envs, sentinel, "the handle must not be written on failure");
        Err(s)
    }
}

fn recomposite(
    envs: *const ShapecompEnvironments,
    frame: &ShapecompFrame,
    modified: &ShapecompImage,
    params: Option<&ShapecompRecompositeParams>,
    out: &ShapecompMutImage,
) -> (ShapecompStatus, ShapecompRecompositeReport) {
    let mut report = ShapecompRecompositeReport::default();
    let s = unsafe {
        shapecomp_recomposite(envs, frame, modified, params.map_or(null(), |p| p as *const _), out, &mut report)
    };
    (s, report)
}

#[test]
#[cfg(target_pointer_width = "64")]
fn struct_sizes_are_fixed() {
    // Mirrored by `_Static_assert`s in the C test (tests/abi/c_example.rs).
    assert_eq!(size_of::<ShapecompImage>(), 32);
    assert_eq!(size_of::<ShapecompMutImage>(), 32);
    assert_eq!(size_of::<ShapecompCamera>(), 160);
    assert_eq!(size_of::<ShapecompFrame>(), 376);
    assert_eq!(size_of::<ShapecompReconstructOptions>(), 104);
    assert_eq!(size_of::<ShapecompObjectInfo>(), 56);
    assert_eq!(size_of::<ShapecompRecompositeParams>(), 48);
    assert_eq!(RECOMPOSITE_PARAMS_V4_SIZE, 44);
    assert_eq!(RECOMPOSITE_PARAMS_V3_SIZE, 40);
    assert_eq!(RECOMPOSITE_PARAMS_V2_SIZE, 36);
    assert_eq!(RECOMPOSITE_PARAMS_V1_SIZE, 24);
    assert_eq!(size_of::<ShapecompRecompositeReport>(), 56);
    assert_eq!(size_of::<ShapecompLightingEdit>(), 48);
}

#[test]
fn status_numbers_and_names_are_fixed() {
    let all = [
        (SHAPECOMP_STATUS_OK, 0, "SHAPECOMP_STATUS_OK"),
        (SHAPECOMP_STATUS_NULL_ARGUMENT, 1, "SHAPECOMP_STATUS_NULL_ARGUMENT"),
        (SHAPECOMP_STATUS_INVALID_BUFFER, 2, "SHAPECOMP_STATUS_INVALID_BUFFER"),
        (SHAPECOMP_STATUS_SIZE_MISMATCH, 3, "SHAPECOMP_STATUS_SIZE_MISMATCH"),
        (SHAPECOMP_STATUS_TOO_FEW_CHANNELS, 4, "SHAPECOMP_STATUS_TOO_FEW_CHANNELS"),
        (SHAPECOMP_STATUS_MISSING_BUFFER, 5, "SHAPECOMP_STATUS_MISSING_BUFFER"),
        (SHAPECOMP_STATUS_NON_FINITE, 6, "SHAPECOMP_STATUS_NON_FINITE"),
        (SHAPECOMP_STATUS_INVALID_PARAMETER, 7, "SHAPECOMP_STATUS_INVALID_PARAMETER"),
        (SHAPECOMP_STATUS_CAMERA, 8, "SHAPECOMP_STATUS_CAMERA"),
        (SHAPECOMP_STATUS_SOLVER, 9, "SHAPECOMP_STATUS_SOLVER"),
        (SHAPECOMP_STATUS_IO, 10, "SHAPECOMP_STATUS_IO"),
        (SHAPECOMP_STATUS_FORMAT, 11, "SHAPECOMP_STATUS_FORMAT"),
        (SHAPECOMP_STATUS_BUFFER_TOO_SMALL, 12, "SHAPECOMP_STATUS_BUFFER_TOO_SMALL"),
        (SHAPECOMP_STATUS_UNKNOWN_ENUM, 13, "SHAPECOMP_STATUS_UNKNOWN_ENUM"),
        (SHAPECOMP_STATUS_ALIASED_BUFFER, 14, "SHAPECOMP_STATUS_ALIASED_BUFFER"),
        (SHAPECOMP_STATUS_PANIC, 15, "SHAPECOMP_STATUS_PANIC"),
    ];
    for (status, number, name) in all {
        assert_eq!(status, number, "{name} changed its number");
        let got = unsafe { std::ffi::CStr::from_ptr(shapecomp_status_name(status)) };
        assert_eq!(got.to_str().unwrap(), name);
    }
    let unknown = unsafe { std::ffi::CStr::from_ptr(shapecomp_status_name(999)) };
    assert_eq!(unknown.to_str().unwrap(), "SHAPECOMP_STATUS_UNKNOWN");
}

#[test]
fn every_core_error_maps_to_its_status() {
    use shapecomp::Error;
    let cases = [
        (Error::invalid_buffer("b", "r"), SHAPECOMP_STATUS_INVALID_BUFFER),
        (Error::SizeMismatch { buffer: "b".into(), expected: (1, 1), found: (2, 2) }, SHAPECOMP_STATUS_SIZE_MISMATCH),
        (Error::TooFewChannels { buffer: "b".into(), needed: 3, found: 1 }, SHAPECOMP_STATUS_TOO_FEW_CHANNELS),
        (Error::missing("b", ""), SHAPECOMP_STATUS_MISSING_BUFFER),
        (Error::NonFinite { buffer: "b".into(), x: 0, y: 0, channel: 0 }, SHAPECOMP_STATUS_NON_FINITE),
        (Error::invalid_parameter("p", "r"), SHAPECOMP_STATUS_INVALID_PARAMETER),
        (Error::Camera("c".into()), SHAPECOMP_STATUS_CAMERA),
        (Error::Solver("s".into()), SHAPECOMP_STATUS_SOLVER),
        (Error::io("f", "r"), SHAPECOMP_STATUS_IO),
        (Error::Format("f".into()), SHAPECOMP_STATUS_FORMAT),
    ];
    for (e, status) in cases {
        let text = e.to_string();
        let got = boundary::ffi_boundary(|| Err(e.into()));
        expect(got, status, &[&text]);
    }
}

#[test]
fn versions() {
    let v = unsafe { std::ffi::CStr::from_ptr(shapecomp_version()) };
    assert_eq!(v.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
    assert_eq!(shapecomp_abi_version(), SHAPECOMP_ABI_VERSION);
}

#[test]
fn a_panic_inside_the_boundary_becomes_a_status() {
    let s = boundary::ffi_boundary(|| {
        let v: Vec<f32> = Vec::new();
        let i = v.len() + 2;
        if v.get(i).is_none() {
            panic!("forced panic for the test, index {i}");
        }
        Ok(())
    });
    expect(s, SHAPECOMP_STATUS_PANIC, &["panic", "forced panic for the test, index 2"]);
    // The next call works and clears the error.
    let mut p = ShapecompRecompositeParams::default();
    expect(unsafe { shapecomp_recomposite_params_default(&mut p) }, SHAPECOMP_STATUS_OK, &[]);
    assert_eq!(message(), "");
}

#[test]
fn null_pointers_everywhere() {
    let s = Scene::new();
    let frame = s.frame();
    let modified = img(&s.modified, 3);
    unsafe {
        expect(shapecomp_frame_default(null_mut()), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'out'"]);
        expect(shapecomp_camera_default(null_mut()), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'out'"]);
        expect(shapecomp_reconstruct_options_default(null_mut()), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'out'"]);
        expect(shapecomp_recomposite_params_default(null_mut()), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'out'"]);
        let mut envs = null_mut();
        expect(
            shapecomp_reconstruct(null(), &modified, null(), &mut envs),
            SHAPECOMP_STATUS_NULL_ARGUMENT,
            &["'frame'"],
        );
        expect(
            shapecomp_reconstruct(&frame, &modified, null(), null_mut()),
            SHAPECOMP_STATUS_NULL_ARGUMENT,
            &["'out'"],
        );
        assert!(envs.is_null());
        let mut n = 0usize;
        let mut id = 0f32;
        let mut info = ShapecompObjectInfo::default();
        expect(shapecomp_environments_count(null(), &mut n), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'envs'"]);
        expect(shapecomp_environments_id(null(), 0, &mut id), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'envs'"]);
        expect(shapecomp_environments_object_info(null(), 0, &mut info), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'envs'"]);
        let mut light = ShapecompDirectionalLight::default();
        expect(
            shapecomp_environments_directional_light(null(), 0, &mut light),
            SHAPECOMP_STATUS_NULL_ARGUMENT,
            &["'envs'"],
        );
        expect(
            shapecomp_environments_diffuse_sh(null(), 0, null_mut(), 0, null_mut()),
            SHAPECOMP_STATUS_NULL_ARGUMENT,
            &["'envs'"],
        );
        shapecomp_environments_free(null_mut());

        let envs = reconstruct(&frame, Some(&modified), None).unwrap();
        expect(shapecomp_environments_count(envs, null_mut()), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'out'"]);
        let mut out = OutBuf::new(4, 0, false);
        let o = out.desc(4);
        let mut report = ShapecompRecompositeReport::default();
        expect(
            shapecomp_recomposite(null(), &frame, &modified, null(), &o, &mut report),
            SHAPECOMP_STATUS_NULL_ARGUMENT,
            &["'envs'"],
        );
        expect(
            shapecomp_recomposite(envs, null(), &modified, null(), &o, &mut report),
            SHAPECOMP_STATUS_NULL_ARGUMENT,
            &["'frame'"],
        );
        expect(
            shapecomp_recomposite(envs, &frame, null(), null(), &o, &mut report),
            SHAPECOMP_STATUS_NULL_ARGUMENT,
            &["'modified_normal'"],
        );
        expect(
            shapecomp_recomposite(envs, &frame, &modified, null(), null(), &mut report),
            SHAPECOMP_STATUS_NULL_ARGUMENT,
            &["'out'"],
        );
        assert!(out.mem.iter().all(|&v| v == PAD_VALUE), "output written by a failed call");
        // NULL params and report are allowed.
        expect(shapecomp_recomposite(envs, &frame, &modified, null(), &o, null_mut()), SHAPECOMP_STATUS_OK, &[]);
        // NULL image data with other fields set is a broken descriptor, not "absent".
        let mut f = frame;
        f.ao = ShapecompImage { data: null(), ..img(&s.normal, 3) };
        expect(recomposite(envs, &f, &modified, None, &o).0, SHAPECOMP_STATUS_INVALID_BUFFER, &["'ao'", "NULL"]);
        // An absent required buffer.
        let mut f = frame;
        f.beauty = ShapecompImage::ABSENT;
        expect(recomposite(envs, &f, &modified, None, &o).0, SHAPECOMP_STATUS_MISSING_BUFFER, &["'beauty'"]);
        let absent = ShapecompImage::ABSENT;
        expect(recomposite(envs, &frame, &absent, None, &o).0, SHAPECOMP_STATUS_MISSING_BUFFER, &["'modified_normal'"]);
        let mut o_absent = o;
        o_absent.data = null_mut();
        expect(
            recomposite(envs, &frame, &modified, None, &o_absent).0,
            SHAPECOMP_STATUS_INVALID_BUFFER,
            &["'out'", "NULL"],
        );
        // LIST selection with a NULL id array.
        let mut opts = ShapecompReconstructOptions::default();
        opts.id_selection = SHAPECOMP_IDS_LIST;
        opts.id_count = 2;
        expect(reconstruct(&frame, None, Some(&opts)).unwrap_err(), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'options.ids'"]);
        // EDITED selection without the modified normals.
        expect(reconstruct(&frame, None, None).unwrap_err(), SHAPECOMP_STATUS_MISSING_BUFFER, &["modified normal"]);
        shapecomp_environments_free(envs);
    }
}

#[test]
fn stale_and_foreign_handles_are_detected() {
    let s = Scene::new();
    let frame = s.frame();
    let modified = img(&s.modified, 3);
    let not_live = ["'envs'", "not a live handle"];
    unsafe {
        let envs = reconstruct(&frame, Some(&modified), None).unwrap();
        let mut n = 0usize;
        expect(shapecomp_environments_count(envs, &mut n), SHAPECOMP_STATUS_OK, &[]);
        assert!(n > 0);
        shapecomp_environments_free(envs);
        assert_eq!(last_error_message(), "", "a successful free leaves no message");
        // Use after free: an error, the out-parameter untouched.
        let mut after = usize::MAX;
        expect(shapecomp_environments_count(envs, &mut after), SHAPECOMP_STATUS_INVALID_PARAMETER, &not_live);
        assert_eq!(after, usize::MAX);
        let mut out = OutBuf::new(4, 0, false);
        let o = out.desc(4);
        expect(recomposite(envs, &frame, &modified, None, &o).0, SHAPECOMP_STATUS_INVALID_PARAMETER, &not_live);
        assert!(out.mem.iter().all(|&v| v == PAD_VALUE), "output written through a freed handle");
        // Double free: nothing happens, the message is recorded.
        shapecomp_environments_free(envs);
        assert!(last_error_message().contains("not a live handle"), "{}", last_error_message());
        // A new handle never takes a freed one's value, so the stale one stays detected.
        let again = reconstruct(&frame, Some(&modified), None).unwrap();
        assert_ne!(again, envs);
        expect(shapecomp_environments_count(envs, &mut after), SHAPECOMP_STATUS_INVALID_PARAMETER, &not_live);
        expect(shapecomp_environments_count(again, &mut n), SHAPECOMP_STATUS_OK, &[]);
        // Pointers the library never returned, aligned or not, and a frame passed as a handle.
        for foreign in [0x10usize, 0x1234, 0x7fff_0000_0000, usize::MAX - 15] {
            let p = std::ptr::without_provenance_mut::<ShapecompEnvironments>(foreign);
            expect(shapecomp_environments_count(p, &mut after), SHAPECOMP_STATUS_INVALID_PARAMETER, &not_live);
            shapecomp_environments_free(p);
            assert!(last_error_message().contains("not a live handle"), "{}", last_error_message());
        }
        let frame_ptr = (&frame as *const ShapecompFrame).cast::<ShapecompEnvironments>();
        expect(shapecomp_environments_count(frame_ptr, &mut after), SHAPECOMP_STATUS_INVALID_PARAMETER, &not_live);
        shapecomp_environments_free(again);
        assert_eq!(last_error_message(), "");
    }
}

#[test]
fn an_id_buffer_with_many_channels_reads_its_first() {
    // Ids 0 and 1 in channel 0 of a 64-channel buffer, garbage in the others: the same bytes
    // as the one-channel id buffer (and no work in proportion to the channels claimed).
    let s = Scene::new();
    let modified = img(&s.modified, 3);
    let ids: Vec<f32> = (0..W * H).map(|i| (i % W >= W / 2) as u32 as f32).collect();
    let wide: Vec<f32> = ids.iter().flat_map(|&v| std::iter::once(v).chain((1..64).map(|c| c as f32 * 1e30))).collect();
    let mut outputs = Vec::new();
    for (data, channels) in [(&ids, 1u32), (&wide, 64)] {
        let mut f = s.frame();
        f.id = img(data, channels);
        let envs = reconstruct(&f, Some(&modified), None).unwrap();
        let mut out = OutBuf::new(4, 0, false);
        let o = out.desc(4);
        assert_eq!(recomposite(envs, &f, &modified, None, &o).0, SHAPECOMP_STATUS_OK, "{}", last_error_message());
        unsafe { shapecomp_environments_free(envs) };
        outputs.push(out.mem.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
    }
    assert_eq!(outputs[0], outputs[1]);
}

#[test]
fn bad_geometry_names_the_buffer() {
    let s = Scene::new();
    let frame = s.frame();
    let modified = img(&s.modified, 3);
    let check = |f: ShapecompFrame, want: ShapecompStatus, needles: &[&str]| {
        expect(reconstruct(&f, Some(&modified), None).unwrap_err(), want, needles);
    };
    let mut f = frame;
    f.beauty.width = 0;
    check(f, SHAPECOMP_STATUS_INVALID_BUFFER, &["'beauty'", "empty size 0x20"]);
    let mut f = frame;
    f.normal.channels = 0;
    check(f, SHAPECOMP_STATUS_INVALID_BUFFER, &["'normal'", "zero channels"]);
    // Sizes whose byte extent overflows (never dereferenced).
    let mut f = frame;
    f.diffuse =
        ShapecompImage { width: u32::MAX, height: u32::MAX, channels: u32::MAX, row_stride_bytes: 4, ..f.diffuse };
    check(f, SHAPECOMP_STATUS_INVALID_BUFFER, &["'diffuse'", "overflows"]);
    let mut f = frame;
    f.diffuse = ShapecompImage { width: 1 << 30, height: 1 << 30, channels: 4, row_stride_bytes: 1 << 34, ..f.diffuse };
    check(f, SHAPECOMP_STATUS_INVALID_BUFFER, &["'diffuse'", "overflows"]);
    let mut f = frame;
    f.diffuse.row_stride_bytes = i64::MIN;
    check(f, SHAPECOMP_STATUS_INVALID_BUFFER, &["'diffuse'", "overflows"]);
    // Strides smaller than a row, either sign, and not a multiple of 4.
    let mut f = frame;
    f.normal.row_stride_bytes -= 4;
    check(f, SHAPECOMP_STATUS_INVALID_BUFFER, &["'normal'", "smaller than a row"]);
    let mut f = frame;
    f.normal.row_stride_bytes = -(f.normal.row_stride_bytes - 4);
    check(f, SHAPECOMP_STATUS_INVALID_BUFFER, &["'normal'", "smaller than a row"]);
    let mut f = frame;
    f.normal.row_stride_bytes += 2;
    check(f, SHAPECOMP_STATUS_INVALID_BUFFER, &["'normal'", "multiple of 4"]);
    // Misaligned data.
    let mut f = frame;
    f.normal.data = f.normal.data.cast::<u8>().wrapping_add(2).cast();
    check(f, SHAPECOMP_STATUS_INVALID_BUFFER, &["'normal'", "aligned"]);
    // Mismatched sizes and channels.
    let mut f = frame;
    f.ao = ShapecompImage { width: W - 1, row_stride_bytes: i64::from(W * 4), channels: 1, ..img(&s.beauty, 4) };
    check(f, SHAPECOMP_STATUS_SIZE_MISMATCH, &["'ao'", "23x20"]);
    let mut f = frame;
    f.normal.channels = 2;
    check(f, SHAPECOMP_STATUS_TOO_FEW_CHANNELS, &["'normal'", "needs at least 3"]);
    let mut m = modified;
    m.height = H - 1;
    expect(reconstruct(&frame, Some(&m), None).unwrap_err(), SHAPECOMP_STATUS_SIZE_MISMATCH, &["'modified_normal'"]);
}

#[test]
fn the_first_version_of_the_recomposite_params_gets_the_defaults() {
    let s = Scene::new();
    let frame = s.frame();
    let modified = img(&s.modified, 3);
    let envs = reconstruct(&frame, Some(&modified), None).unwrap();
    let run = |p: &ShapecompRecompositeParams| {
        let mut out = OutBuf::new(4, 0, false);
        let o = out.desc(4);
        assert_eq!(recomposite(envs, &frame, &modified, Some(p), &o).0, SHAPECOMP_STATUS_OK);
        out.mem.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    };
    let default = run(&ShapecompRecompositeParams::default());
    // A first-version caller's struct ends at `epsilon`: the fields beyond (here garbage)
    // are never read, its own fields are.
    let mut p = ShapecompRecompositeParams::default();
    p.struct_size = RECOMPOSITE_PARAMS_V1_SIZE as u32;
    (p.reflection_occlusion, p.diffuse_occlusion, p.residual_share) = (77, 88, f32::NAN);
    assert_eq!(run(&p), default);
    p.k_diffuse = 0.5;
    assert!(run(&p) != default);
    unsafe { shapecomp_environments_free(envs) };
}

#[test]
fn unknown_enum_values_are_rejected() {
    let s = Scene::new();
    let frame = s.frame();
    let modified = img(&s.modified, 3);
    let rec =
        |f: &ShapecompFrame, o: Option<&ShapecompReconstructOptions>| reconstruct(f, Some(&modified), o).unwrap_err();
    let mut f = frame;
    f.diffuse.format = 1;
    expect(rec(&f, None), SHAPECOMP_STATUS_UNKNOWN_ENUM, &["'diffuse.format'", "unknown value 1"]);
    let mut f = frame;
    f.diffuse_form = 2;
    expect(rec(&f, None), SHAPECOMP_STATUS_UNKNOWN_ENUM, &["'frame.diffuse_form'"]);
    let mut f = frame;
    f.reflection = img(&s.diffuse, 3);
    f.reflection_form = u32::MAX;
    expect(rec(&f, None), SHAPECOMP_STATUS_UNKNOWN_ENUM, &["'frame.reflection_form'"]);
    let mut f = frame;
    f.normal_space = 5;
    expect(rec(&f, None), SHAPECOMP_STATUS_UNKNOWN_ENUM, &["'frame.normal_space'"]);
    let mut cam = ShapecompCamera::default();
    cam.projection = 7;
    let mut f = frame;
    f.camera = &cam;
    expect(rec(&f, None), SHAPECOMP_STATUS_UNKNOWN_ENUM, &["'camera.projection'"]);
    let mut o = ShapecompReconstructOptions::default();
    o.id_selection = 9;
    expect(rec(&frame, Some(&o)), SHAPECOMP_STATUS_UNKNOWN_ENUM, &["'options.id_selection'"]);

    let envs = reconstruct(&frame, Some(&modified), None).unwrap();
    let mut out = OutBuf::new(4, 0, false);
    let o = out.desc(4);
    let mut p = ShapecompRecompositeParams::default();
    p.composition = 3;
    expect(
        recomposite(envs, &frame, &modified, Some(&p), &o).0,
        SHAPECOMP_STATUS_UNKNOWN_ENUM,
        &["'params.composition'"],
    );
    let mut p = ShapecompRecompositeParams::default();
    p.reflection_occlusion = 5;
    expect(
        recomposite(envs, &frame, &modified, Some(&p), &o).0,
        SHAPECOMP_STATUS_UNKNOWN_ENUM,
        &["'params.reflection_occlusion'"],
    );
    let mut p = ShapecompRecompositeParams::default();
    p.diffuse_occlusion = 2;
    expect(
        recomposite(envs, &frame, &modified, Some(&p), &o).0,
        SHAPECOMP_STATUS_UNKNOWN_ENUM,
        &["'params.diffuse_occlusion'"],
    );
    unsafe { shapecomp_environments_free(envs) };
}

#[test]
fn out_of_range_parameters_and_struct_sizes() {
    let s = Scene::new();
    let frame = s.frame();
    let modified = img(&s.modified, 3);
    let envs = reconstruct(&frame, Some(&modified), None).unwrap();
    let mut out = OutBuf::new(4, 0, false);
    let o = out.desc(4);
    let run = |p: ShapecompRecompositeParams| recomposite(envs, &frame, &modified, Some(&p), &o).0;
    let mut p = ShapecompRecompositeParams::default();
    p.composition = SHAPECOMP_COMPOSITION_GAMMA;
    p.gamma = f32::NAN;
    expect(run(p), SHAPECOMP_STATUS_INVALID_PARAMETER, &["'gamma'"]);
    p.gamma = 0.0;
    expect(run(p), SHAPECOMP_STATUS_INVALID_PARAMETER, &["'gamma'"]);
    let mut p = ShapecompRecompositeParams::default();
    p.k_diffuse = -1.0;
    expect(run(p), SHAPECOMP_STATUS_INVALID_PARAMETER, &["'k_diffuse'"]);
    p.k_diffuse = 1.0;
    p.k_reflection = f32::INFINITY;
    expect(run(p), SHAPECOMP_STATUS_INVALID_PARAMETER, &["'k_reflection'"]);
    let mut p = ShapecompRecompositeParams::default();
    p.struct_size = 0;
    expect(
        run(p),
        SHAPECOMP_STATUS_INVALID_PARAMETER,
        &["'params.struct_size'", "shapecomp_recomposite_params_default"],
    );
    assert!(out.mem.iter().all(|&v| v == PAD_VALUE), "output written by a failed call");
    let mut p = ShapecompRecompositeParams::default();
    p.residual_share = 1.5;
    expect(run(p), SHAPECOMP_STATUS_INVALID_PARAMETER, &["'residual_share'"]);
    let mut p = ShapecompRecompositeParams::default();
    p.struct_size = RECOMPOSITE_PARAMS_V1_SIZE as u32 + 4;
    expect(run(p), SHAPECOMP_STATUS_INVALID_PARAMETER, &["'params.struct_size'"]);

    let mut f = frame;
    f.struct_size += 8;
    expect(
        reconstruct(&f, Some(&modified), None).unwrap_err(),
        SHAPECOMP_STATUS_INVALID_PARAMETER,
        &["'frame.struct_size'"],
    );
    let mut opts = ShapecompReconstructOptions::default();
    opts.sh_order = 9;
    opts.id_selection = SHAPECOMP_IDS_ALL;
    expect(reconstruct(&frame, None, Some(&opts)).unwrap_err(), SHAPECOMP_STATUS_INVALID_PARAMETER, &["order"]);
    let mut opts = ShapecompReconstructOptions::default();
    opts.min_fit_normal_length = f32::NAN;
    expect(
        reconstruct(&frame, Some(&modified), Some(&opts)).unwrap_err(),
        SHAPECOMP_STATUS_INVALID_PARAMETER,
        &["min_fit_normal_length"],
    );
    let mut opts = ShapecompReconstructOptions::default();
    opts.regularization = -1.0;
    expect(
        reconstruct(&frame, Some(&modified), Some(&opts)).unwrap_err(),
        SHAPECOMP_STATUS_INVALID_PARAMETER,
        &["regularization"],
    );
    unsafe { shapecomp_environments_free(envs) };
}

#[test]
fn cameras_and_shading_forms() {
    let s = Scene::new();
    let frame = s.frame();
    let modified = img(&s.modified, 3);
    let mut f = frame;
    f.normal_space = SHAPECOMP_NORMAL_SPACE_WORLD;
    expect(
        reconstruct(&f, Some(&modified), None).unwrap_err(),
        SHAPECOMP_STATUS_CAMERA,
        &["world-space normals need a camera"],
    );
    let mut base = ShapecompCamera::default();
    unsafe { assert_eq!(shapecomp_camera_default(&mut base), SHAPECOMP_STATUS_OK) };
    base.projection = SHAPECOMP_PROJECTION_PERSPECTIVE;
    base.fov_x_radians = 0.8;
    let zero_fov = ShapecompCamera { fov_x_radians: 0.0, ..base };
    f.camera = &zero_fov;
    expect(reconstruct(&f, Some(&modified), None).unwrap_err(), SHAPECOMP_STATUS_CAMERA, &["field of view"]);
    let wide = ShapecompCamera { width: 100, height: 10, ..base };
    f.camera = &wide;
    expect(reconstruct(&f, Some(&modified), None).unwrap_err(), SHAPECOMP_STATUS_CAMERA, &["aspect"]);
    // A valid world-space setup (frame-sized, identity pose) reconstructs.
    f.camera = &base;
    let envs = reconstruct(&f, Some(&modified), None).unwrap();
    unsafe { shapecomp_environments_free(envs) };

    let mut f = frame;
    f.diffuse_form = SHAPECOMP_SHADING_FORM_SPLIT;
    expect(
        reconstruct(&f, Some(&modified), None).unwrap_err(),
        SHAPECOMP_STATUS_MISSING_BUFFER,
        &["'diffuse_color'", "SPLIT"],
    );
    let mut f = frame;
    f.reflection_color = img(&s.diffuse, 3);
    expect(reconstruct(&f, Some(&modified), None).unwrap_err(), SHAPECOMP_STATUS_MISSING_BUFFER, &["'reflection'"]);
}

#[test]
fn identity_through_the_abi_is_bitwise() {
    let s = Scene::new();
    let frame = s.frame();
    let same = img(&s.normal, 3);
    let edited = img(&s.modified, 3);
    // Reconstruct from the edit (so the object has an environment), then recomposite with
    // the unedited normals: every pixel must come back bit for bit.
    let envs = reconstruct(&frame, Some(&edited), None).unwrap();
    for channels in [3, 4] {
        let mut out = OutBuf::new(channels, 3, false);
        let o = out.desc(channels);
        let (st, report) = recomposite(envs, &frame, &same, None, &o);
        expect(st, SHAPECOMP_STATUS_OK, &[]);
        assert!(report.recomposited > 200 && report.reshaded == 0, "{report:?}");
        let got = out.packed(channels);
        for (i, px) in s.beauty.chunks(4).enumerate() {
            for c in 0..channels as usize {
                assert_eq!(got[i * channels as usize + c].to_bits(), px[c].to_bits(), "pixel {i} channel {c}");
            }
        }
        for y in 0..H as usize {
            let pad = &out.mem[y * out.row + (W * channels) as usize..(y + 1) * out.row];
            assert!(pad.iter().all(|&v| v == PAD_VALUE), "row padding written");
        }
    }
    unsafe { shapecomp_environments_free(envs) };
}

#[test]
fn negative_stride_output_and_input_equal_positive_stride() {
    let s = Scene::new();
    let frame = s.frame();
    let modified = img(&s.modified, 3);
    let envs = reconstruct(&frame, Some(&modified), None).unwrap();
    let mut top_down = OutBuf::new(4, 0, false);
    let (st, r1) = recomposite(envs, &frame, &modified, None, &top_down.desc(4));
    expect(st, SHAPECOMP_STATUS_OK, &[]);
    let mut bottom_up = OutBuf::new(4, 5, true);
    let (st, r2) = recomposite(envs, &frame, &modified, None, &bottom_up.desc(4));
    expect(st, SHAPECOMP_STATUS_OK, &[]);
    assert_eq!(r1, r2);
    assert_eq!(r1.reshaded, 36, "{r1:?}");
    let a: Vec<u32> = top_down.packed(4).iter().map(|v| v.to_bits()).collect();
    let b: Vec<u32> = bottom_up.packed(4).iter().map(|v| v.to_bits()).collect();
    assert_eq!(a, b);
    // The bottom-up buffer really is bottom-up: its first memory row is the image's last.
    assert_eq!(&bottom_up.mem[..(W * 4) as usize], top_down.row(H as usize - 1, 4));

    // A bottom-up *input* (the beauty stored upside down) gives the same output too.
    let rows: Vec<f32> = (0..H as usize)
        .rev()
        .flat_map(|y| s.beauty[y * (W as usize) * 4..(y + 1) * (W as usize) * 4].to_vec())
        .collect();
    let mut f = frame;
    f.beauty = ShapecompImage {
        data: rows[(H as usize - 1) * (W as usize) * 4..].as_ptr(),
        row_stride_bytes: -i64::from(W * 16),
        ..img(&rows, 4)
    };
    let mut again = OutBuf::new(4, 0, false);
    expect(recomposite(envs, &f, &modified, None, &again.desc(4)).0, SHAPECOMP_STATUS_OK, &[]);
    let c: Vec<u32> = again.packed(4).iter().map(|v| v.to_bits()).collect();
    assert_eq!(a, c);

    // Reshaded pixels follow the analytic shading of the edited normals, less its share
    // from below the surface (bump shadowing, `1 − |m − n|²/4`); others are exact.
    let got = top_down.packed(4);
    let mut max_err = 0f32;
    for y in 0..H {
        for x in 0..W {
            let i = (y * W + x) as usize;
            if in_square(x, y) && s.normal[i * 3 + 2] > 0.0 {
                let m = [s.modified[i * 3], s.modified[i * 3 + 1], s.modified[i * 3 + 2]];
                let n = [s.normal[i * 3], s.normal[i * 3 + 1], s.normal[i * 3 + 2]];
                let kept = 1.0 - 0.25 * (0..3).map(|c| (m[c] - n[c]).powi(2)).sum::<f32>();
                let want = shade(m);
                for c in 0..3 {
                    max_err = max_err.max((got[i * 4 + c] - kept * want[c]).abs());
                }
            } else {
                for c in 0..4 {
                    assert_eq!(got[i * 4 + c].to_bits(), s.beauty[i * 4 + c].to_bits(), "untouched pixel ({x}, {y})");
                }
            }
        }
    }
    assert!(max_err < 1e-3, "reshaded pixels are {max_err} away from the analytic shading");
    unsafe { shapecomp_environments_free(envs) };
}

#[test]
fn output_overlapping_an_input_is_rejected() {
    let s = Scene::new();
    let frame = s.frame();
    let modified = img(&s.modified, 3);
    let envs = reconstruct(&frame, Some(&modified), None).unwrap();
    let mut beauty_copy = s.beauty.clone();
    let mut f = frame;
    f.beauty = img(&beauty_copy, 4);
    let before = beauty_copy.clone();
    let o = ShapecompMutImage { data: beauty_copy.as_mut_ptr(), ..out_like(&f.beauty) };
    expect(recomposite(envs, &f, &modified, None, &o).0, SHAPECOMP_STATUS_ALIASED_BUFFER, &["'out'", "'beauty'"]);
    // An output whose first row is the last row of the modified normals.
    let mut shared = s.modified.clone();
    shared.extend(std::iter::repeat_n(0.0, (W * 4 * H) as usize));
    let m = img(&shared[..(W * H * 3) as usize], 3);
    let o = ShapecompMutImage {
        data: shared[(W * 3 * (H - 1)) as usize..].as_mut_ptr(),
        row_stride_bytes: i64::from(W * 16),
        ..out_like(&f.beauty)
    };
    expect(recomposite(envs, &frame, &m, None, &o).0, SHAPECOMP_STATUS_ALIASED_BUFFER, &["'modified_normal'"]);
    assert_eq!(beauty_copy, before);
    unsafe { shapecomp_environments_free(envs) };
}

fn out_like(i: &ShapecompImage) -> ShapecompMutImage {
    ShapecompMutImage {
        data: null_mut(),
        width: i.width,
        height: i.height,
        row_stride_bytes: i.row_stride_bytes,
        channels: i.channels,
        format: i.format,
    }
}

#[test]
fn output_size_and_channels() {
    let s = Scene::new();
    let frame = s.frame();
    let modified = img(&s.modified, 3);
    let envs = reconstruct(&frame, Some(&modified), None).unwrap();
    let mut out = OutBuf::new(4, 0, false);
    let mut o = out.desc(4);
    o.height = H - 2;
    expect(recomposite(envs, &frame, &modified, None, &o).0, SHAPECOMP_STATUS_SIZE_MISMATCH, &["'out'"]);
    let mut o = out.desc(4);
    o.channels = 2;
    o.row_stride_bytes = i64::from(W * 8);
    expect(recomposite(envs, &frame, &modified, None, &o).0, SHAPECOMP_STATUS_TOO_FEW_CHANNELS, &["'out'"]);
    let mut o = out.desc(4);
    o.row_stride_bytes = 6;
    expect(
        recomposite(envs, &frame, &modified, None, &o).0,
        SHAPECOMP_STATUS_INVALID_BUFFER,
        &["'out'", "multiple of 4"],
    );
    assert!(out.mem.iter().all(|&v| v == PAD_VALUE));
    unsafe { shapecomp_environments_free(envs) };
}

#[test]
fn environment_accessors() {
    let s = Scene::new();
    let frame = s.frame();
    let modified = img(&s.modified, 3);
    let envs = reconstruct(&frame, Some(&modified), None).unwrap();
    unsafe {
        let mut n = 99usize;
        expect(shapecomp_environments_count(envs, &mut n), SHAPECOMP_STATUS_OK, &[]);
        assert_eq!(n, 1);
        let mut id = -1f32;
        expect(shapecomp_environments_id(envs, 0, &mut id), SHAPECOMP_STATUS_OK, &[]);
        assert_eq!(id, 0.0);
        let mut id2 = 42f32;
        expect(
            shapecomp_environments_id(envs, 1, &mut id2),
            SHAPECOMP_STATUS_INVALID_PARAMETER,
            &["'index'", "1 is out of range"],
        );
        assert_eq!(id2, 42.0, "out written on failure");
        let mut info = ShapecompObjectInfo::default();
        expect(shapecomp_environments_object_info(envs, 0, &mut info), SHAPECOMP_STATUS_OK, &[]);
        assert_eq!((info.id, info.sh_order), (0.0, 2));
        assert!(info.pixels > 200, "{info:?}");
        // This scene's light is the SH's own: no directional light.
        let mut light = ShapecompDirectionalLight { present: 7, direction: [1.0; 3], colour: [1.0; 3] };
        expect(shapecomp_environments_directional_light(envs, 0, &mut light), SHAPECOMP_STATUS_OK, &[]);
        assert_eq!(light, ShapecompDirectionalLight::default());
        expect(
            shapecomp_environments_directional_light(envs, 0, null_mut()),
            SHAPECOMP_STATUS_NULL_ARGUMENT,
            &["'out'"],
        );
        expect(
            shapecomp_environments_directional_light(envs, 1, &mut light),
            SHAPECOMP_STATUS_INVALID_PARAMETER,
            &["'index'", "1 is out of range"],
        );

        let mut needed = 0usize;
        expect(
            shapecomp_environments_diffuse_sh(envs, 0, null_mut(), 0, &mut needed),
            SHAPECOMP_STATUS_BUFFER_TOO_SMALL,
            &["'coeffs'", "27"],
        );
        assert_eq!(needed, 27);
        let mut small = [5f32; 26];
        expect(
            shapecomp_environments_diffuse_sh(envs, 0, small.as_mut_ptr(), 26, &mut needed),
            SHAPECOMP_STATUS_BUFFER_TOO_SMALL,
            &[],
        );
        assert!(small.iter().all(|&v| v == 5.0), "coeffs written on failure");
        expect(
            shapecomp_environments_diffuse_sh(envs, 0, null_mut(), 27, &mut needed),
            SHAPECOMP_STATUS_NULL_ARGUMENT,
            &["'coeffs'"],
        );
        let mut c = [0f32; 30];
        expect(shapecomp_environments_diffuse_sh(envs, 0, c.as_mut_ptr(), 30, null_mut()), SHAPECOMP_STATUS_OK, &[]);
        // D(n) = a + b·(n·L) per channel: Y00 = 1/(2√π), Y1m = √(3/(4π))·(y, z, x).
        let pi = std::f32::consts::PI;
        let (y00, y1) = (0.5 / pi.sqrt(), (3.0 / (4.0 * pi)).sqrt());
        let (a, b) = ([0.6, 0.5, 0.4], [0.35, 0.3, 0.25]);
        for ch in 0..3 {
            assert!((c[ch] * y00 - a[ch]).abs() < 1e-3, "channel {ch}: {:?}", &c[..27]);
            // Index 3 (l=1, m=1) is x, index 1 (m=-1) is y, index 2 (m=0) is z.
            for (idx, l) in [(3, LIGHT[0]), (1, LIGHT[1]), (2, LIGHT[2])] {
                assert!((c[idx * 3 + ch] * y1 - b[ch] * l).abs() < 1e-3, "index {idx} channel {ch}");
            }
        }
        assert_eq!(&c[27..], &[0.0; 3]);
        shapecomp_environments_free(envs);
    }

    // A list of ids absent from the frame: an empty handle, and recompositing leaves the
    // edited pixels as rendered (and says so).
    let ids = [5.0f32];
    let mut opts = ShapecompReconstructOptions::default();
    unsafe { assert_eq!(shapecomp_reconstruct_options_default(&mut opts), SHAPECOMP_STATUS_OK) };
    opts.id_selection = SHAPECOMP_IDS_LIST;
    opts.ids = ids.as_ptr();
    opts.id_count = 1;
    let empty = reconstruct(&frame, None, Some(&opts)).unwrap();
    let mut n = 9usize;
    unsafe { expect(shapecomp_environments_count(empty, &mut n), SHAPECOMP_STATUS_OK, &[]) };
    assert_eq!(n, 0);
    let mut out = OutBuf::new(4, 0, false);
    let (st, report) = recomposite(empty, &frame, &modified, None, &out.desc(4));
    expect(st, SHAPECOMP_STATUS_OK, &[]);
    assert_eq!((report.recomposited, report.edited_without_environment), (0, 36));
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&out.packed(4)), bits(&s.beauty));
    unsafe { shapecomp_environments_free(empty) };
}

#[test]
fn last_error_copies_truncates_and_is_per_thread() {
    let s = Scene::new();
    let mut f = s.frame();
    f.normal.channels = 2;
    let modified = img(&s.modified, 3);
    assert_eq!(reconstruct(&f, Some(&modified), None).unwrap_err(), SHAPECOMP_STATUS_TOO_FEW_CHANNELS);
    let full = message();
    unsafe {
        let mut needed = 0usize;
        assert_eq!(shapecomp_last_error(null_mut(), 0, &mut needed), SHAPECOMP_STATUS_BUFFER_TOO_SMALL);
        assert_eq!(needed, full.len() + 1);
        assert_eq!(shapecomp_last_error(null_mut(), 4, &mut needed), SHAPECOMP_STATUS_NULL_ARGUMENT);
        let mut buf = vec![b'#' as std::ffi::c_char; needed];
        assert_eq!(shapecomp_last_error(buf.as_mut_ptr(), buf.len(), null_mut()), SHAPECOMP_STATUS_OK);
        assert_eq!(std::ffi::CStr::from_ptr(buf.as_ptr()).to_str().unwrap(), full);
        let mut small = [b'#' as std::ffi::c_char; 8];
        assert_eq!(shapecomp_last_error(small.as_mut_ptr(), 8, &mut needed), SHAPECOMP_STATUS_BUFFER_TOO_SMALL);
        assert_eq!(std::ffi::CStr::from_ptr(small.as_ptr()).to_str().unwrap(), &full[..7]);
        // Reading it does not clear it.
        assert_eq!(message(), full);
    }
    // Another thread has its own (empty) last error.
    let other = std::thread::spawn(message).join().unwrap();
    assert_eq!(other, "");
    // A successful call clears it.
    let mut p = ShapecompRecompositeParams::default();
    unsafe { assert_eq!(shapecomp_recomposite_params_default(&mut p), SHAPECOMP_STATUS_OK) };
    let mut buf = [b'#' as std::ffi::c_char; 4];
    let mut needed = 0;
    unsafe { assert_eq!(shapecomp_last_error(buf.as_mut_ptr(), 4, &mut needed), SHAPECOMP_STATUS_OK) };
    assert_eq!((buf[0], needed), (0, 1));
}

#[test]
fn defaults_match_the_library() {
    let mut p = ShapecompRecompositeParams {
        struct_size: 0,
        k_diffuse: 0.0,
        k_reflection: 0.0,
        composition: 9,
        gamma: 0.0,
        epsilon: 0.0,
        reflection_occlusion: 9,
        diffuse_occlusion: 9,
        residual_share: -1.0,
        transport_distance: -1.0,
        fresnel: 9,
        bump_shadowing: 9,
    };
    unsafe { assert_eq!(shapecomp_recomposite_params_default(&mut p), SHAPECOMP_STATUS_OK) };
    assert_eq!((p.transport_distance, p.fresnel, p.bump_shadowing), (8.0, 1, 1));
    assert_eq!(
        (p.struct_size as usize, p.k_diffuse, p.k_reflection, p.composition, p.epsilon),
        (size_of::<ShapecompRecompositeParams>(), 1.0, 1.0, SHAPECOMP_COMPOSITION_LINEAR, 0.005 * std::f32::consts::PI)
    );
    let d = shapecomp::core::recomposite::RecompositeParams::default();
    assert_eq!(ShapecompRecompositeParams::default().to_params().unwrap(), d);
    assert_eq!(p.reflection_occlusion, SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL_FIT);
    assert!(p.diffuse_occlusion <= SHAPECOMP_DIFFUSE_OCCLUSION_FIT_VISIBILITY);
    assert_eq!(p.to_params().unwrap(), d);
    let mut o = ShapecompReconstructOptions::default();
    o.sh_order = 0;
    unsafe { assert_eq!(shapecomp_reconstruct_options_default(&mut o), SHAPECOMP_STATUS_OK) };
    assert_eq!((o.sh_order, o.id_selection, o.id_count), (2, SHAPECOMP_IDS_EDITED, 0));
    assert_eq!((o.reflection, o.map_size), (1, 0));
    assert!(o.hole_fill_tolerance > 0.0);
    let mut f = Scene::new().frame();
    unsafe { assert_eq!(shapecomp_frame_default(&mut f), SHAPECOMP_STATUS_OK) };
    assert!(f.beauty.data.is_null() && f.camera.is_null() && f.struct_size as usize == size_of::<ShapecompFrame>());
}

#[test]
fn one_handle_recomposites_from_several_threads() {
    let s = Scene::new();
    let frame = s.frame();
    let modified = img(&s.modified, 3);
    let envs = reconstruct(&frame, Some(&modified), None).unwrap();
    // Raw pointers are not Send; the handle is documented as thread-safe, so pass addresses.
    let (envs_addr, s_ref) = (envs as usize, &s);
    let outputs: Vec<Vec<u32>> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..3)
            .map(|_| {
                scope.spawn(move || {
                    let frame = s_ref.frame();
                    let modified = img(&s_ref.modified, 3);
                    let mut out = OutBuf::new(4, 1, true);
                    let (st, _) =
                        recomposite(envs_addr as *const ShapecompEnvironments, &frame, &modified, None, &out.desc(4));
                    assert_eq!(st, SHAPECOMP_STATUS_OK, "{}", message());
                    out.packed(4).iter().map(|v| v.to_bits()).collect()
                })
            })
            .collect();
        workers.into_iter().map(|w| w.join().unwrap()).collect()
    });
    assert!(outputs.windows(2).all(|w| w[0] == w[1]));
    unsafe { shapecomp_environments_free(envs) };
}

fn relight(
    envs: *const ShapecompEnvironments,
    frame: &ShapecompFrame,
    modified: Option<&ShapecompImage>,
    params: Option<&ShapecompRecompositeParams>,
    lighting: Option<&ShapecompLightingEdit>,
    out: &ShapecompMutImage,
) -> (ShapecompStatus, ShapecompRecompositeReport) {
    let mut report = ShapecompRecompositeReport::default();
    fn p<T>(o: Option<&T>) -> *const T {
        o.map_or(null(), |v| v as *const T)
    }
    let s = unsafe { shapecomp_relight(envs, frame, p(modified), p(params), p(lighting), out, &mut report) };
    (s, report)
}

#[test]
fn relighting_turns_the_lighting_of_every_pixel_of_the_object() {
    let s = Scene::new();
    let frame = s.frame();
    let edited = img(&s.modified, 3);
    let envs = reconstruct(&frame, Some(&edited), None).unwrap();
    // No edit (NULL): recompositing itself, bit for bit.
    let (mut a, mut b) = (OutBuf::new(4, 0, false), OutBuf::new(4, 0, false));
    let (st, ra) = relight(envs, &frame, Some(&edited), None, None, &a.desc(4));
    expect(st, SHAPECOMP_STATUS_OK, &[]);
    let (st, rb) = recomposite(envs, &frame, &edited, None, &b.desc(4));
    expect(st, SHAPECOMP_STATUS_OK, &[]);
    assert_eq!(ra, rb);
    assert!(a.mem.iter().zip(&b.mem).all(|(x, y)| x.to_bits() == y.to_bits()));

    // Turned 20° about the vertical axis, the frame's own normals (NULL): the diffuse light
    // at n becomes the rendered light at q⁻¹·n.
    let mut edit = ShapecompLightingEdit {
        struct_size: 0,
        rotation: [0.0; 4],
        rougher: 1.0,
        diffuse_tint: [0.0; 3],
        reflection_tint: [0.0; 3],
    };
    expect(unsafe { shapecomp_lighting_edit_default(&mut edit) }, SHAPECOMP_STATUS_OK, &[]);
    assert_eq!(edit.struct_size as usize, size_of::<ShapecompLightingEdit>());
    assert_eq!((edit.rotation, edit.rougher, edit.diffuse_tint), ([0.0, 0.0, 0.0, 1.0], 0.0, [1.0; 3]));
    let q = Quat::from_rotation_y(20f32.to_radians());
    edit.rotation = q.to_array();
    let mut out = OutBuf::new(4, 0, false);
    let (st, report) = relight(envs, &frame, None, None, Some(&edit), &out.desc(4));
    expect(st, SHAPECOMP_STATUS_OK, &[]);
    assert!(report.recomposited > 200 && report.reshaded == report.recomposited, "{report:?}");
    let got = out.packed(4);
    let mut checked = 0;
    for (i, n) in s.normal.chunks(3).enumerate() {
        let n = Vec3::from_slice(n);
        if n == Vec3::ZERO {
            assert_eq!(&got[i * 4..i * 4 + 4], &s.beauty[i * 4..i * 4 + 4], "background pixel {i} changed");
            continue;
        }
        let w = q.inverse() * n;
        // Well inside the directions the sphere showed (confidence 1).
        if w.z > 0.45 {
            let want = shade(w.to_array());
            for c in 0..3 {
                assert!(
                    (got[i * 4 + c] - want[c]).abs() < 2e-3,
                    "pixel {i} channel {c}: {} against {}",
                    got[i * 4 + c],
                    want[c]
                );
            }
            checked += 1;
        }
    }
    assert!(checked > 100, "{checked} pixels checked");

    // Refusals, the output untouched.
    let before = out.mem.clone();
    let bad = ShapecompLightingEdit { rougher: -1.0, ..edit };
    let (st, _) = relight(envs, &frame, None, None, Some(&bad), &out.desc(4));
    expect(st, SHAPECOMP_STATUS_INVALID_PARAMETER, &["rougher"]);
    let bad = ShapecompLightingEdit { struct_size: 12, ..edit };
    let (st, _) = relight(envs, &frame, None, None, Some(&bad), &out.desc(4));
    expect(st, SHAPECOMP_STATUS_INVALID_PARAMETER, &["ShapecompLightingEdit", "shapecomp_lighting_edit_default"]);
    let mut blend = ShapecompRecompositeParams::default();
    blend.reflection_occlusion = SHAPECOMP_REFLECTION_OCCLUSION_BLEND;
    let (st, _) = relight(envs, &frame, None, Some(&blend), Some(&edit), &out.desc(4));
    expect(st, SHAPECOMP_STATUS_INVALID_PARAMETER, &["residual"]);
    let (st, _) = relight(null(), &frame, None, None, Some(&edit), &out.desc(4));
    expect(st, SHAPECOMP_STATUS_NULL_ARGUMENT, &["envs"]);
    assert_eq!(out.mem, before);
    unsafe { shapecomp_environments_free(envs) };
}
