//! The preview exports of the C ABI: LitSpheres and raw maps written into caller buffers
//! equal the Rust API's images bit for bit (any stride, any channel count ≥ 3), and every
//! bad argument gets its status and a message naming it, with the output untouched.

use crate::expect;
use glam::Vec3;
use shapecomp::abi::handle::ArcHandle;
use shapecomp::abi::*;
use shapecomp::core::environments::{Environments, FitStats, ObjectEnvironment};
use shapecomp::core::image::Image;
use shapecomp::core::preview::{lit_sphere, raw_map_image, PreviewKind};
use shapecomp::core::reflection::environment::{ReflectionEnvironment, ReflectionStats};
use shapecomp::core::reflection::holefill::HoleFillReport;
use shapecomp::core::reflection::map::{Face, MapGeometry, SphereMap};
use shapecomp::core::sh::ShRgb;
use std::ptr::{null, null_mut};
use std::sync::Arc;

const MAP: usize = 16;

/// A reflection map holding a smooth function of the direction, covered on the front face.
fn reflection() -> ReflectionEnvironment {
    let g = MapGeometry::new(MAP).unwrap();
    let mut map = SphereMap::<Vec3>::new(g);
    let mut distance = SphereMap::<f32>::new(g);
    for face in Face::BOTH {
        for j in 0..MAP {
            for i in 0..MAP {
                let d = g.texel_direction(face, i, j);
                let k = g.index(face, i, j);
                map.texels_mut()[k] = Vec3::new(0.5 + 0.4 * d.x, 0.5 + 0.4 * d.y, 0.5 + 0.4 * d.z);
                distance.texels_mut()[k] = if d.z > 0.2 { 0.0 } else { 0.5 };
            }
        }
    }
    map.update_ghosts();
    let stats = ReflectionStats {
        partial: Default::default(),
        hole_fill: HoleFillReport { unknowns: 0, iterations: 0, change: 0.0, residual: 0.0, converged: true },
        blurred_texels: 0,
        coverage: 0.4,
    };
    ReflectionEnvironment::new(&map, &distance, stats).unwrap()
}

/// Id 1 has a reflection map, id 2 has none.
fn environments() -> Environments {
    let mut c = vec![[0.0f32; 3]; 9];
    c[0] = [1.2, 1.0, 0.8];
    c[1] = [0.3, 0.2, 0.1];
    c[3] = [-0.2, 0.1, 0.0];
    let d = ShRgb::from_coeffs(2, c).unwrap();
    let with_map = ObjectEnvironment {
        reflection: Some(reflection()),
        ..ObjectEnvironment::diffuse_only(1.0, d.clone(), FitStats::default())
    };
    Environments::new(vec![with_map, ObjectEnvironment::diffuse_only(2.0, d, FitStats::default())])
}

struct Handle(*mut ShapecompEnvironments);

impl Handle {
    fn new() -> Handle {
        Handle(ShapecompEnvironments::into_handle(Arc::new(environments())))
    }
}

impl Drop for Handle {
    fn drop(&mut self) {
        unsafe { shapecomp_environments_free(self.0) };
    }
}

const PAD: f32 = -3.0;

/// Caller memory for a `w × h × c` image with `pad` floats after each row.
struct Buf {
    mem: Vec<f32>,
    w: usize,
    h: usize,
    c: usize,
    row: usize,
    bottom_up: bool,
}

impl Buf {
    fn new(w: usize, h: usize, c: usize, pad: usize, bottom_up: bool) -> Buf {
        let row = w * c + pad;
        Buf { mem: vec![PAD; row * h], w, h, c, row, bottom_up }
    }
    fn desc(&mut self) -> ShapecompMutImage {
        let stride = (self.row * 4) as i64;
        let (data, row_stride_bytes) = if self.bottom_up {
            (self.mem[self.row * (self.h - 1)..].as_mut_ptr(), -stride)
        } else {
            (self.mem.as_mut_ptr(), stride)
        };
        ShapecompMutImage {
            data,
            width: self.w as u32,
            height: self.h as u32,
            row_stride_bytes,
            channels: self.c as u32,
            format: SHAPECOMP_FORMAT_F32,
        }
    }
    fn row(&self, y: usize) -> &[f32] {
        let m = if self.bottom_up { self.h - 1 - y } else { y };
        &self.mem[m * self.row..m * self.row + self.w * self.c]
    }
    fn padding_untouched(&self) -> bool {
        (0..self.h).all(|m| self.mem[m * self.row + self.w * self.c..(m + 1) * self.row].iter().all(|v| *v == PAD))
    }
    fn untouched(&self) -> bool {
        self.mem.iter().all(|v| *v == PAD)
    }
    /// Checks the buffer against an RGBA image, bit for bit, and zeros past channel 4.
    #[track_caller]
    fn assert_equals(&self, want: &Image) {
        assert_eq!((want.width, want.height), (self.w, self.h));
        for y in 0..self.h {
            let row = self.row(y);
            for x in 0..self.w {
                let px = &row[x * self.c..(x + 1) * self.c];
                let w = want.pixel(x, y);
                let n = self.c.min(4);
                let got: Vec<u32> = px[..n].iter().map(|v| v.to_bits()).collect();
                let exp: Vec<u32> = w[..n].iter().map(|v| v.to_bits()).collect();
                assert_eq!(got, exp, "pixel ({x}, {y})");
                assert!(px[n..].iter().all(|v| *v == 0.0));
            }
        }
        assert!(self.padding_untouched());
    }
}

fn preview(h: &Handle, id: f32, kind: u32, buf: &mut Buf) -> ShapecompStatus {
    let d = buf.desc();
    unsafe { shapecomp_environments_preview(h.0, id, kind, &d) }
}

#[test]
fn lit_spheres_match_the_rust_api_bit_for_bit() {
    let h = Handle::new();
    let envs = environments();
    let cases = [
        (1.0, SHAPECOMP_PREVIEW_DIFFUSE, PreviewKind::Diffuse),
        (1.0, SHAPECOMP_PREVIEW_REFLECTION, PreviewKind::Reflection),
        (1.0, SHAPECOMP_PREVIEW_COMBINED, PreviewKind::Combined),
        (2.0, SHAPECOMP_PREVIEW_DIFFUSE, PreviewKind::Diffuse),
        (2.0, SHAPECOMP_PREVIEW_COMBINED, PreviewKind::Combined),
    ];
    for (id, kind, k) in cases {
        let want = lit_sphere(envs.get(id).unwrap(), k, 21).unwrap();
        for (c, pad, bottom_up) in [(4, 0, false), (3, 5, true), (6, 2, false), (4, 3, true)] {
            let mut buf = Buf::new(21, 21, c, pad, bottom_up);
            expect(preview(&h, id, kind, &mut buf), SHAPECOMP_STATUS_OK, &[]);
            buf.assert_equals(&want);
        }
    }
}

#[test]
fn the_map_matches_the_rust_api_and_has_its_size() {
    let h = Handle::new();
    let envs = environments();
    let mut size = 99u32;
    expect(unsafe { shapecomp_environments_map_size(h.0, 1.0, &mut size) }, SHAPECOMP_STATUS_OK, &[]);
    assert_eq!(size, MAP as u32);
    expect(unsafe { shapecomp_environments_map_size(h.0, 2.0, &mut size) }, SHAPECOMP_STATUS_OK, &[]);
    assert_eq!(size, 0);
    let want = raw_map_image(envs.get(1.0).unwrap().reflection.as_ref().unwrap());
    for (c, pad, bottom_up) in [(4, 0, false), (3, 1, true), (5, 0, true)] {
        let mut buf = Buf::new(2 * MAP, MAP, c, pad, bottom_up);
        expect(preview(&h, 1.0, SHAPECOMP_PREVIEW_MAP, &mut buf), SHAPECOMP_STATUS_OK, &[]);
        buf.assert_equals(&want);
    }
}

#[test]
fn bad_arguments_get_a_status_naming_them_and_leave_the_output_alone() {
    let h = Handle::new();
    let mut size = 7u32;
    // Unknown id, in both exports.
    expect(
        unsafe { shapecomp_environments_map_size(h.0, 5.0, &mut size) },
        SHAPECOMP_STATUS_INVALID_PARAMETER,
        &["'id'", "5", "1, 2"],
    );
    assert_eq!(size, 7);
    let mut buf = Buf::new(8, 8, 4, 1, false);
    expect(preview(&h, 5.0, SHAPECOMP_PREVIEW_DIFFUSE, &mut buf), SHAPECOMP_STATUS_INVALID_PARAMETER, &["'id'"]);
    expect(preview(&h, f32::NAN, SHAPECOMP_PREVIEW_DIFFUSE, &mut buf), SHAPECOMP_STATUS_INVALID_PARAMETER, &["'id'"]);
    assert!(buf.untouched());
    // NULL handle, NULL out, NULL out_size.
    let d = buf.desc();
    expect(unsafe { shapecomp_environments_preview(null(), 1.0, 0, &d) }, SHAPECOMP_STATUS_NULL_ARGUMENT, &["'envs'"]);
    expect(unsafe { shapecomp_environments_preview(h.0, 1.0, 0, null()) }, SHAPECOMP_STATUS_NULL_ARGUMENT, &["'out'"]);
    expect(
        unsafe { shapecomp_environments_map_size(h.0, 1.0, null_mut()) },
        SHAPECOMP_STATUS_NULL_ARGUMENT,
        &["'out_size'"],
    );
    // An absent (all-zero) output.
    let absent = ShapecompMutImage {
        data: null_mut(),
        width: 0,
        height: 0,
        row_stride_bytes: 0,
        channels: 0,
        format: SHAPECOMP_FORMAT_F32,
    };
    expect(
        unsafe { shapecomp_environments_preview(h.0, 1.0, 0, &absent) },
        SHAPECOMP_STATUS_MISSING_BUFFER,
        &["'out'"],
    );
    // Unknown kind.
    expect(preview(&h, 1.0, 4, &mut buf), SHAPECOMP_STATUS_UNKNOWN_ENUM, &["'kind'", "SHAPECOMP_PREVIEW_MAP = 3"]);
    // Reflection and map of an object without a map.
    expect(
        preview(&h, 2.0, SHAPECOMP_PREVIEW_REFLECTION, &mut buf),
        SHAPECOMP_STATUS_MISSING_BUFFER,
        &["'reflection'", "id 2"],
    );
    let mut map_buf = Buf::new(2 * MAP, MAP, 4, 0, false);
    expect(preview(&h, 2.0, SHAPECOMP_PREVIEW_MAP, &mut map_buf), SHAPECOMP_STATUS_MISSING_BUFFER, &["'reflection'"]);
    assert!(map_buf.untouched());
    // A LitSphere that is not square.
    let mut wide = Buf::new(9, 8, 4, 0, true);
    expect(
        preview(&h, 1.0, SHAPECOMP_PREVIEW_COMBINED, &mut wide),
        SHAPECOMP_STATUS_INVALID_BUFFER,
        &["'out'", "square"],
    );
    assert!(wide.untouched());
    // A map of the wrong size (the LitSphere-shaped buffer, and one that is transposed).
    let mut square = Buf::new(MAP, MAP, 4, 0, false);
    expect(preview(&h, 1.0, SHAPECOMP_PREVIEW_MAP, &mut square), SHAPECOMP_STATUS_SIZE_MISMATCH, &["'out'"]);
    assert!(square.untouched());
    let mut tall = Buf::new(MAP, 2 * MAP, 4, 0, false);
    expect(preview(&h, 1.0, SHAPECOMP_PREVIEW_MAP, &mut tall), SHAPECOMP_STATUS_SIZE_MISMATCH, &["'out'"]);
    assert!(tall.untouched());
    // Too few channels.
    let mut two = Buf::new(8, 8, 2, 0, false);
    expect(preview(&h, 1.0, SHAPECOMP_PREVIEW_DIFFUSE, &mut two), SHAPECOMP_STATUS_TOO_FEW_CHANNELS, &["'out'"]);
    assert!(two.untouched());
    // A bad descriptor: stride smaller than a row.
    let mut d = buf.desc();
    d.row_stride_bytes = 4;
    expect(unsafe { shapecomp_environments_preview(h.0, 1.0, 0, &d) }, SHAPECOMP_STATUS_INVALID_BUFFER, &["'out'"]);
    assert!(buf.untouched());
    // After all that, a valid call still works and clears the last error.
    expect(preview(&h, 1.0, SHAPECOMP_PREVIEW_DIFFUSE, &mut buf), SHAPECOMP_STATUS_OK, &[]);
    assert_eq!(last_error_message(), "");
    assert!(!buf.untouched());
}
