//! The normal-editing calls: the same bytes as the Rust tools, whatever the strides; errors
//! that name the buffer or parameter and leave the output untouched.

use super::expect;
use shapecomp::abi::*;
use shapecomp::core::edit::{bump, emboss, smooth};
use shapecomp::core::image::{Image, ImageView};
use std::ptr::null;

const W: usize = 23;
const H: usize = 17;
const UNTOUCHED: f32 = -3.0;

/// Camera-space normals of a sphere filling most of the frame, background zero, one
/// antialiased edge pixel kept short, four channels (alpha 1 on the surface).
fn sphere_normals() -> Vec<f32> {
    let mut v = vec![0.0; W * H * 4];
    for y in 0..H {
        for x in 0..W {
            let (u, w) = ((x as f32 + 0.5) / W as f32 * 2.0 - 1.0, 1.0 - (y as f32 + 0.5) / H as f32 * 2.0);
            let r2 = u * u + w * w;
            if r2 < 0.9 {
                let len = if x == W / 2 && y == 1 { 0.5 } else { 1.0 };
                let p = &mut v[(y * W + x) * 4..][..4];
                p.copy_from_slice(&[u * len, w * len, (1.0 - r2).sqrt() * len, 1.0]);
            }
        }
    }
    v
}

/// A smooth height field and a depth that steps at x = W / 2.
fn field(f: impl Fn(usize, usize) -> f32) -> Vec<f32> {
    (0..H).flat_map(|y| (0..W).map(move |x| (x, y))).map(|(x, y)| f(x, y)).collect()
}

fn desc(data: &[f32], channels: usize) -> ShapecompImage {
    ShapecompImage {
        data: data.as_ptr(),
        width: W as u32,
        height: H as u32,
        row_stride_bytes: (W * channels * 4) as i64,
        channels: channels as u32,
        format: SHAPECOMP_FORMAT_F32,
    }
}

/// A bottom-up output with two floats of row padding.
struct Out {
    mem: Vec<f32>,
}

const ROW: usize = W * 4 + 2;

impl Out {
    fn new() -> Out {
        Out { mem: vec![UNTOUCHED; ROW * H] }
    }
    fn desc(&mut self) -> ShapecompMutImage {
        ShapecompMutImage {
            data: self.mem[ROW * (H - 1)..].as_mut_ptr(),
            width: W as u32,
            height: H as u32,
            row_stride_bytes: -((ROW * 4) as i64),
            channels: 4,
            format: SHAPECOMP_FORMAT_F32,
        }
    }
    /// Top-down, packed.
    fn packed(&self) -> Vec<f32> {
        (0..H).rev().flat_map(|m| self.mem[m * ROW..m * ROW + W * 4].to_vec()).collect()
    }
    fn untouched(&self) -> bool {
        self.mem.iter().all(|v| *v == UNTOUCHED)
    }
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn view<'a>(data: &'a [f32], channels: usize) -> ImageView<'a> {
    ImageView::packed("test", data, W, H, channels).unwrap()
}

/// The rows of an image, packed.
fn image_samples(i: &Image) -> Vec<f32> {
    let v = i.view();
    (0..v.height()).flat_map(|y| v.row(y).to_vec()).collect()
}

#[test]
fn each_edit_equals_the_rust_tool_bit_for_bit() {
    let normals = sphere_normals();
    let height = field(|x, y| ((x as f32) * 0.7).sin() + ((y as f32) * 0.4).cos());
    let mask = field(|x, _| x as f32 / (W - 1) as f32);
    let depth = field(|x, y| if x < W / 2 { 2.0 } else { 5.0 } + y as f32 * 0.01);
    let (n, hd, m, d) = (desc(&normals, 4), desc(&height, 1), desc(&mask, 1), desc(&depth, 1));

    let mut want = Image::filled(W, H, 4, 0.0);
    emboss(&view(&normals, 4), 0.4, Some(&view(&mask, 1)), &mut want.view_mut()).unwrap();
    let mut out = Out::new();
    expect(unsafe { shapecomp_edit_emboss(&n, 0.4, &m, &out.desc()) }, SHAPECOMP_STATUS_OK, &[]);
    assert_eq!(bits(&out.packed()), bits(&image_samples(&want)), "emboss");

    let mut want = Image::filled(W, H, 4, 0.0);
    bump(&view(&normals, 4), &view(&height, 1), 0.8, None, &mut want.view_mut()).unwrap();
    let mut out = Out::new();
    expect(unsafe { shapecomp_edit_bump(&n, &hd, 0.8, null(), &out.desc()) }, SHAPECOMP_STATUS_OK, &[]);
    assert_eq!(bits(&out.packed()), bits(&image_samples(&want)), "bump");
    assert_ne!(bits(&out.packed()), bits(&normals), "the bump changes the normals");

    let mut want = Image::filled(W, H, 4, 0.0);
    smooth(&view(&normals, 4), &view(&depth, 1), 3, 2.0, 0.05, &mut want.view_mut()).unwrap();
    let mut out = Out::new();
    expect(unsafe { shapecomp_edit_smooth(&n, &d, 3, 2.0, 0.05, &out.desc()) }, SHAPECOMP_STATUS_OK, &[]);
    assert_eq!(bits(&out.packed()), bits(&image_samples(&want)), "smooth");
}

#[test]
fn a_zero_mask_and_unit_beta_keep_the_normals_bit_for_bit() {
    let normals = sphere_normals();
    let zero = vec![0.0; W * H];
    let height = field(|x, y| (x * y) as f32 * 0.1);
    let mut out = Out::new();
    let status =
        unsafe { shapecomp_edit_bump(&desc(&normals, 4), &desc(&height, 1), 2.0, &desc(&zero, 1), &out.desc()) };
    expect(status, SHAPECOMP_STATUS_OK, &[]);
    assert_eq!(bits(&out.packed()), bits(&normals));
    let mut out = Out::new();
    // An all-zero descriptor is an absent mask.
    let absent = ShapecompImage { data: null(), width: 0, height: 0, row_stride_bytes: 0, channels: 0, format: 0 };
    expect(unsafe { shapecomp_edit_emboss(&desc(&normals, 4), 1.0, &absent, &out.desc()) }, SHAPECOMP_STATUS_OK, &[]);
    assert_eq!(bits(&out.packed()), bits(&normals));
}

#[test]
fn bad_arguments_name_what_is_wrong_and_leave_the_output_untouched() {
    let normals = sphere_normals();
    let height = field(|x, _| x as f32);
    let (n, hd) = (desc(&normals, 4), desc(&height, 1));
    let mut out = Out::new();
    let o = out.desc();
    unsafe {
        expect(shapecomp_edit_emboss(null(), 0.5, null(), &o), SHAPECOMP_STATUS_NULL_ARGUMENT, &["normal"]);
        expect(shapecomp_edit_emboss(&n, 0.5, null(), null()), SHAPECOMP_STATUS_NULL_ARGUMENT, &["out"]);
        expect(shapecomp_edit_emboss(&n, 1.5, null(), &o), SHAPECOMP_STATUS_INVALID_PARAMETER, &["beta", "1.5"]);
        expect(shapecomp_edit_emboss(&n, f32::NAN, null(), &o), SHAPECOMP_STATUS_INVALID_PARAMETER, &["beta"]);
        expect(shapecomp_edit_bump(&n, null(), 1.0, null(), &o), SHAPECOMP_STATUS_NULL_ARGUMENT, &["height"]);
        expect(
            shapecomp_edit_bump(&n, &hd, f32::INFINITY, null(), &o),
            SHAPECOMP_STATUS_INVALID_PARAMETER,
            &["strength"],
        );
        let mut small = desc(&height, 1);
        small.width -= 1;
        small.row_stride_bytes -= 4;
        expect(shapecomp_edit_bump(&n, &small, 1.0, null(), &o), SHAPECOMP_STATUS_SIZE_MISMATCH, &["height"]);
        expect(shapecomp_edit_smooth(&n, &hd, 2, 0.0, 0.1, &o), SHAPECOMP_STATUS_INVALID_PARAMETER, &["sigma_space"]);
        expect(shapecomp_edit_smooth(&n, &hd, 2, 1.0, -1.0, &o), SHAPECOMP_STATUS_INVALID_PARAMETER, &["sigma_depth"]);
        let two = desc(&normals[..W * H * 2], 2);
        expect(shapecomp_edit_emboss(&two, 0.5, null(), &o), SHAPECOMP_STATUS_TOO_FEW_CHANNELS, &["normal"]);
    }
    assert!(out.untouched());
    // The output in place of its input.
    let mut normals = sphere_normals();
    let inplace = ShapecompMutImage {
        data: normals.as_mut_ptr(),
        width: W as u32,
        height: H as u32,
        row_stride_bytes: (W * 16) as i64,
        channels: 4,
        format: SHAPECOMP_FORMAT_F32,
    };
    let n = desc(&normals, 4);
    let status = unsafe { shapecomp_edit_emboss(&n, 0.5, null(), &inplace) };
    expect(status, SHAPECOMP_STATUS_ALIASED_BUFFER, &["out", "normal"]);
    assert_eq!(bits(&normals), bits(&sphere_normals()));
}
