//! The MatCap exports of the C ABI, called as C would: decomposing a synthetic MatCap (a
//! red diffuse lobe and a white highlight on a 96² sphere), what its info reports,
//! rendering it back on its own sphere, rotated, per id and mixed across two MatCaps,
//! painted lights and edits; and every bad argument with its status, a message naming it,
//! the out-parameters and the output untouched.

use crate::expect;
use glam::{Quat, Vec3};
use shapecomp::abi::*;
use std::mem::size_of;
use std::ptr::{null, null_mut};

const SIZE: u32 = 96;

/// The key light of the synthetic MatCaps.
fn light() -> Vec3 {
    Vec3::new(-0.4, 0.5, 0.77).normalize()
}

/// The screen-space normal at the centre of pixel `(x, y)` of a `size`² MatCap.
fn pixel_normal(size: u32, x: u32, y: u32) -> Option<Vec3> {
    let s = size as f32;
    let (u, v) = (2.0 * (x as f32 + 0.5) / s - 1.0, 1.0 - 2.0 * (y as f32 + 0.5) / s);
    let r2 = u * u + v * v;
    (r2 < 1.0).then(|| Vec3::new(u, v, (1.0 - r2).sqrt()))
}

/// A diffuse lobe of `albedo` lit from `l` plus a white Gaussian highlight (std `width`
/// rad of the reflected direction) of peak `peak`.
fn lit_sphere(n: Vec3, albedo: Vec3, l: Vec3, peak: f32, width: f32) -> Vec3 {
    let r = 2.0 * n.z * n - Vec3::Z;
    let g = r.dot(l).clamp(-1.0, 1.0).acos();
    albedo * n.dot(l).max(0.0) + Vec3::splat(0.03) + Vec3::splat(peak * (-g * g / (2.0 * width * width)).exp())
}

fn red_plastic(n: Vec3) -> Vec3 {
    lit_sphere(n, Vec3::new(0.8, 0.15, 0.1), light(), 0.9, 0.1)
}

fn blue_metal(n: Vec3) -> Vec3 {
    lit_sphere(n, Vec3::new(0.1, 0.2, 0.6), Vec3::new(0.5, 0.3, 0.81).normalize(), 0.6, 0.15)
}

/// A `size`² RGB MatCap of `f`, background 0.
fn matcap_image(size: u32, f: impl Fn(Vec3) -> Vec3) -> Vec<f32> {
    let mut data = vec![0.0; (size * size * 3) as usize];
    for y in 0..size {
        for x in 0..size {
            if let Some(n) = pixel_normal(size, x, y) {
                data[((y * size + x) * 3) as usize..][..3].copy_from_slice(&f(n).to_array());
            }
        }
    }
    data
}

/// The MatCap's own sphere as a normal buffer, background 0 (skipped when rendered).
fn sphere_normals(size: u32) -> Vec<f32> {
    matcap_image(size, |n| n)
}

/// A packed, top-down descriptor of `data`.
fn img(data: &[f32], width: u32, height: u32, channels: u32) -> ShapecompImage {
    assert_eq!(data.len(), (width * height * channels) as usize);
    ShapecompImage {
        data: data.as_ptr(),
        width,
        height,
        row_stride_bytes: i64::from(width * channels * 4),
        channels,
        format: SHAPECOMP_FORMAT_F32,
    }
}

fn out_img(data: &mut [f32], width: u32, height: u32, channels: u32) -> ShapecompMutImage {
    assert_eq!(data.len(), (width * height * channels) as usize);
    ShapecompMutImage {
        data: data.as_mut_ptr(),
        width,
        height,
        row_stride_bytes: i64::from(width * channels * 4),
        channels,
        format: SHAPECOMP_FORMAT_F32,
    }
}

/// A `ShapecompMatcap` handle, freed on drop.
#[derive(Debug)]
struct Matcap(*mut ShapecompMatcap);

impl Drop for Matcap {
    fn drop(&mut self) {
        unsafe { shapecomp_matcap_free(self.0) };
    }
}

/// A `ShapecompMatcapMaterial` handle, freed on drop.
#[derive(Debug)]
struct Material(*mut ShapecompMatcapMaterial);

impl Drop for Material {
    fn drop(&mut self) {
        unsafe { shapecomp_matcap_material_free(self.0) };
    }
}

fn dangling<T>() -> *mut T {
    std::ptr::dangling_mut::<T>()
}

/// `shapecomp_matcap_decompose`; on failure the status, with the handle checked unwritten.
fn try_decompose(image: &ShapecompImage, opts: Option<&ShapecompMatcapOptions>) -> Result<Matcap, ShapecompStatus> {
    let mut out = dangling::<ShapecompMatcap>();
    let s = unsafe { shapecomp_matcap_decompose(image, opts.map_or(null(), |o| o as *const _), &mut out) };
    if s == SHAPECOMP_STATUS_OK {
        assert!(!out.is_null() && out != dangling());
        Ok(Matcap(out))
    } else {
        assert_eq!(out, dangling(), "the handle must not be written on failure");
        Err(s)
    }
}

fn decompose(size: u32, f: impl Fn(Vec3) -> Vec3) -> Matcap {
    let data = matcap_image(size, f);
    let m = try_decompose(&img(&data, size, size, 3), None);
    m.unwrap_or_else(|s| panic!("decompose failed ({s}): {}", last_error_message()))
}

fn info(m: &Matcap) -> ShapecompMatcapInfo {
    let mut i = ShapecompMatcapInfo::default();
    expect(unsafe { shapecomp_matcap_info(m.0, &mut i) }, SHAPECOMP_STATUS_OK, &[]);
    i
}

fn edit() -> ShapecompMatcapEdit {
    let mut e = unsafe { std::mem::zeroed() };
    expect(unsafe { shapecomp_matcap_edit_default(&mut e) }, SHAPECOMP_STATUS_OK, &[]);
    e
}

fn params() -> ShapecompMatcapRenderParams {
    let mut p = unsafe { std::mem::zeroed() };
    expect(unsafe { shapecomp_matcap_render_params_default(&mut p) }, SHAPECOMP_STATUS_OK, &[]);
    p
}

fn try_prepare(
    low: *const ShapecompMatcap,
    low_edit: Option<&ShapecompMatcapEdit>,
    high: *const ShapecompMatcap,
    high_edit: Option<&ShapecompMatcapEdit>,
) -> Result<Material, ShapecompStatus> {
    let mut out = dangling::<ShapecompMatcapMaterial>();
    let s = unsafe {
        shapecomp_matcap_prepare(
            low,
            low_edit.map_or(null(), |e| e as *const _),
            high,
            high_edit.map_or(null(), |e| e as *const _),
            &mut out,
        )
    };
    if s == SHAPECOMP_STATUS_OK {
        Ok(Material(out))
    } else {
        assert_eq!(out, dangling(), "the handle must not be written on failure");
        Err(s)
    }
}

fn prepare(
    low: &Matcap,
    low_edit: Option<&ShapecompMatcapEdit>,
    high: &Matcap,
    high_edit: Option<&ShapecompMatcapEdit>,
) -> Material {
    try_prepare(low.0, low_edit, high.0, high_edit)
        .unwrap_or_else(|s| panic!("prepare failed ({s}): {}", last_error_message()))
}

fn bind(m: &Material, id: f32) -> ShapecompMatcapBinding {
    ShapecompMatcapBinding { material: m.0, id }
}

/// Renders `normals` (`w × h`, 3 channels) into a fresh 3-channel image.
fn render(
    bindings: &[ShapecompMatcapBinding],
    normals: &[f32],
    (w, h): (u32, u32),
    ids: Option<&[f32]>,
    p: Option<&ShapecompMatcapRenderParams>,
) -> (Vec<f32>, ShapecompMatcapRenderReport) {
    let mut out = vec![-1.0; (w * h * 3) as usize];
    let o = out_img(&mut out, w, h, 3);
    let n = img(normals, w, h, 3);
    let id_desc = ids.map(|d| img(d, w, h, 1));
    let mut report = ShapecompMatcapRenderReport { shaded: u64::MAX, skipped: u64::MAX };
    let s = unsafe {
        shapecomp_matcap_render(
            bindings.as_ptr(),
            bindings.len(),
            &n,
            id_desc.as_ref().map_or(null(), |d| d as *const _),
            p.map_or(null(), |p| p as *const _),
            &o,
            &mut report,
        )
    };
    expect(s, SHAPECOMP_STATUS_OK, &[]);
    (out, report)
}

fn rgb(data: &[f32], i: usize) -> Vec3 {
    Vec3::from_slice(&data[i * 3..i * 3 + 3])
}

/// Largest |a − b| over the sphere pixels within `max_theta` of the view, and the
/// largest value of `b` there.
fn worst_on_sphere(size: u32, a: &[f32], b: &[f32], max_theta: f32) -> (f32, f32) {
    let (mut worst, mut peak) = (0.0f32, 0.0f32);
    for y in 0..size {
        for x in 0..size {
            if let Some(n) = pixel_normal(size, x, y).filter(|n| n.z.acos() < max_theta) {
                let _ = n;
                let i = (y * size + x) as usize;
                worst = worst.max((rgb(a, i) - rgb(b, i)).abs().max_element());
                peak = peak.max(rgb(b, i).max_element());
            }
        }
    }
    (worst, peak)
}

#[test]
#[cfg(target_pointer_width = "64")]
fn struct_sizes_are_fixed() {
    // Mirrored by `_Static_assert`s in the C test (tests/abi/c_example.rs).
    assert_eq!(size_of::<ShapecompMatcapOptions>(), 48);
    assert_eq!(size_of::<ShapecompMatcapEdit>(), 40);
    assert_eq!(size_of::<ShapecompMatcapRenderParams>(), 120);
    assert_eq!(size_of::<ShapecompMatcapBinding>(), 16);
    assert_eq!(size_of::<ShapecompMatcapComponentInfo>(), 96);
    assert_eq!(size_of::<ShapecompMatcapInfo>(), 200);
    assert_eq!(size_of::<ShapecompMatcapRenderReport>(), 16);
}

#[test]
fn defaults_are_written_with_their_sizes() {
    unsafe {
        let mut o: ShapecompMatcapOptions = std::mem::zeroed();
        expect(shapecomp_matcap_options_default(&mut o), SHAPECOMP_STATUS_OK, &[]);
        assert_eq!(o.struct_size as usize, size_of::<ShapecompMatcapOptions>());
        assert_eq!((o.grid, o.signal, o.windows, o.map_size), (64, SHAPECOMP_MATCAP_SIGNAL_INTENSITY, 48, 0));
        assert!(o.low_variance.is_nan() && o.high_variance.is_nan(), "NaN = estimate");
        assert_eq!([o.roi_x0, o.roi_y0, o.roi_x1, o.roi_y1], [0; 4], "all zero = automatic");
        let e = edit();
        assert_eq!(e.struct_size as usize, size_of::<ShapecompMatcapEdit>());
        assert_eq!((e.gain, e.hue_degrees, e.saturation, e.value, e.variance_change), (1.0, 0.0, 1.0, 1.0, 0.0));
        assert_eq!(e.silhouette, 0);
        let p = params();
        assert_eq!(p.struct_size as usize, size_of::<ShapecompMatcapRenderParams>());
        assert_eq!(p.rotation, [0.0, 0.0, 0.0, 1.0]);
        assert!(p.ao.data.is_null() && p.low_texture.data.is_null() && p.high_texture.data.is_null());
        expect(shapecomp_matcap_options_default(null_mut()), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'out'"]);
        expect(shapecomp_matcap_edit_default(null_mut()), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'out'"]);
        expect(shapecomp_matcap_render_params_default(null_mut()), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'out'"]);
    }
}

#[test]
fn the_decomposition_reports_sensible_components() {
    let m = decompose(SIZE, red_plastic);
    let i = info(&m);
    assert_eq!(i.matcap_size, SIZE);
    let (low, high) = (i.low, i.high);
    let [r, g, b] = low.base_color;
    assert!(r > 2.0 * g && r > 2.0 * b, "the low component is the red lobe: {:?}", low.base_color);
    let [r, g, b] = high.base_color;
    assert!(r > 0.5 && (r - g).abs() < 0.1 * r && (r - b).abs() < 0.1 * r, "a white highlight: {:?}", high.base_color);
    assert!(high.slope > 0.95, "the highlight is sharp, a mirror-like slope: {}", high.slope);
    // The highlight is a Gaussian of std 0.1 rad in the mirror direction, 0.05 rad in the
    // normal's angle: ν ≈ 0.05² (measured 0.00254).
    assert!((high.variance / 0.0025 - 1.0).abs() < 0.3, "ν of the highlight: {}", high.variance);
    assert!(low.slope < high.slope, "the lobe warps less than the highlight: {} vs {}", low.slope, high.slope);
    assert_eq!(high.variance_source, SHAPECOMP_MATCAP_VARIANCE_ESTIMATED);
    assert_ne!(high.signature_case, SHAPECOMP_MATCAP_SIGNATURE_NONE);
    assert_ne!(high.signature_case, SHAPECOMP_MATCAP_SIGNATURE_DEGENERATE);
    let [x0, y0, x1, y1] = high.estimate_roi;
    let [px, py] = high.estimate_pixel;
    assert!(x0 < x1 && y0 < y1 && x1 <= SIZE && y1 <= SIZE, "{:?}", high.estimate_roi);
    assert!((x0..x1).contains(&px) && (y0..y1).contains(&py), "estimate pixel {:?} in its region", high.estimate_pixel);
    assert!(high.estimate_window > 0.0 && high.estimate_used_pixels > 0);
    // The estimate sits on the highlight: where the mirror direction meets the light.
    let n = pixel_normal(SIZE, px, py).expect("the estimate pixel is on the sphere");
    let mirror_normal = (light() + Vec3::Z).normalize();
    assert!(n.angle_between(mirror_normal) < 0.15, "estimate at {n}, highlight at {mirror_normal}");
    for c in [&low, &high] {
        assert!(c.map_size >= 16 && c.base_pixel[0] < SIZE && c.base_pixel[1] < SIZE, "{c:?}");
        assert!((0.0..=1.0).contains(&c.slope));
    }
    // Given variances are reported as given, and set the slope μ(ν).
    let data = matcap_image(SIZE, red_plastic);
    let o = ShapecompMatcapOptions { high_variance: 0.0, low_variance: 0.1, map_size: 64, ..Default::default() };
    let given = info(&try_decompose(&img(&data, SIZE, SIZE, 3), Some(&o)).unwrap());
    assert_eq!(
        (given.low.variance_source, given.high.variance_source),
        (SHAPECOMP_MATCAP_VARIANCE_GIVEN, SHAPECOMP_MATCAP_VARIANCE_GIVEN)
    );
    assert_eq!((given.high.variance, given.high.slope, given.low.variance), (0.0, 1.0, 0.1));
    assert!((given.low.slope - (1.0 - 0.03 - 0.011)).abs() < 1e-6, "{}", given.low.slope);
    assert_eq!((given.low.map_size, given.high.map_size), (64, 64));
    assert_eq!(given.high.signature_case, SHAPECOMP_MATCAP_SIGNATURE_NONE);
    assert_eq!(given.high.estimate_roi, [0; 4]);
    // A given region of interest is the one searched.
    let mut o = ShapecompMatcapOptions::default();
    [o.roi_x0, o.roi_y0, o.roi_x1, o.roi_y1] = [x0, y0, x1, y1];
    let again = info(&try_decompose(&img(&data, SIZE, SIZE, 3), Some(&o)).unwrap());
    assert_eq!(again.high.estimate_roi, high.estimate_roi);
    assert_eq!(again.high.variance, high.variance);
}

#[test]
fn a_flat_matcap_is_lambertian_and_the_smallest_one_decomposes() {
    let flat = decompose(SIZE, |_| Vec3::splat(0.5));
    let i = info(&flat);
    assert_eq!(i.high.variance_source, SHAPECOMP_MATCAP_VARIANCE_LAMBERTIAN, "nothing sharp to measure");
    assert!((i.high.variance - std::f32::consts::PI.powi(2) / 12.0).abs() < 1e-6);
    let tiny = decompose(8, red_plastic);
    assert_eq!(info(&tiny).matcap_size, 8);
    // A 4-channel MatCap (alpha ignored) and a bottom-up, padded one decompose as the packed RGB.
    let rgb_data = matcap_image(SIZE, red_plastic);
    let row = (SIZE * 4 + 5) as usize;
    let mut mem = vec![f32::NAN; row * SIZE as usize];
    for y in 0..SIZE as usize {
        let mem_row = SIZE as usize - 1 - y;
        for x in 0..SIZE as usize {
            mem[mem_row * row + x * 4..][..3].copy_from_slice(&rgb_data[(y * SIZE as usize + x) * 3..][..3]);
            mem[mem_row * row + x * 4 + 3] = 0.25;
        }
    }
    let bottom_up = ShapecompImage {
        data: mem[row * (SIZE as usize - 1)..].as_ptr(),
        width: SIZE,
        height: SIZE,
        row_stride_bytes: -((row * 4) as i64),
        channels: 4,
        format: SHAPECOMP_FORMAT_F32,
    };
    let a = info(&try_decompose(&bottom_up, None).unwrap());
    let b = info(&decompose(SIZE, red_plastic));
    assert_eq!(a, b);
}

#[test]
fn rendering_the_matcaps_own_sphere_gives_it_back() {
    let m = decompose(SIZE, red_plastic);
    let mat = prepare(&m, None, &m, None);
    let normals = sphere_normals(SIZE);
    let (out, report) = render(&[bind(&mat, 0.0)], &normals, (SIZE, SIZE), None, None);
    let disk = (0..SIZE * SIZE).filter(|i| pixel_normal(SIZE, i % SIZE, i / SIZE).is_some()).count() as u64;
    assert_eq!(report, ShapecompMatcapRenderReport { shaded: disk, skipped: (SIZE * SIZE) as u64 - disk });
    let truth = matcap_image(SIZE, red_plastic);
    let (worst, peak) = worst_on_sphere(SIZE, &out, &truth, 80f32.to_radians());
    // Measured 0.046 of a 1.67 peak (2.7 %), at the highlight: two bilinear resamplings,
    // MatCap to map and map to image, soften it.
    assert!(worst < 0.04 * peak, "round trip through the maps: {worst} of {peak}");
    // Mean error over the disk: measured 0.0005, 0.03 % of the peak.
    let mean: f32 = (0..(SIZE * SIZE) as usize)
        .filter(|&i| pixel_normal(SIZE, i as u32 % SIZE, i as u32 / SIZE).is_some())
        .map(|i| (rgb(&out, i) - rgb(&truth, i)).abs().max_element())
        .sum::<f32>()
        / disk as f32;
    assert!(mean < 0.002 * peak, "mean error {mean} of {peak}");
    // The background is skipped: RGB 0, never NaN.
    assert_eq!(rgb(&out, 0), Vec3::ZERO);
    assert!(out.iter().all(|v| v.is_finite()));
}

#[test]
fn a_rotation_turns_the_lighting() {
    let m = decompose(SIZE, red_plastic);
    let mat = prepare(&m, None, &m, None);
    let normals = sphere_normals(SIZE);
    let (still, _) = render(&[bind(&mat, 0.0)], &normals, (SIZE, SIZE), None, None);
    let mut p = params();
    p.rotation = Quat::from_rotation_y(40f32.to_radians()).to_array();
    let (turned, _) = render(&[bind(&mat, 0.0)], &normals, (SIZE, SIZE), None, Some(&p));
    let (change, peak) = worst_on_sphere(SIZE, &turned, &still, 75f32.to_radians());
    assert!(change > 0.3 * peak, "the highlight moved: {change} of {peak}");
    // The highlight moves with the rotation: it is brightest near R·(its unrotated normal).
    let brightest = |img: &[f32]| {
        (0..(SIZE * SIZE) as usize).max_by(|&a, &b| rgb(img, a).length().total_cmp(&rgb(img, b).length())).unwrap()
    };
    let at = |i: usize| pixel_normal(SIZE, i as u32 % SIZE, i as u32 / SIZE).unwrap();
    let (n0, n1) = (at(brightest(&still)), at(brightest(&turned)));
    // The mirror direction turns by R, the normal by about half as much.
    let mirror = |n: Vec3| 2.0 * n.z * n - Vec3::Z;
    let want = Quat::from_rotation_y(40f32.to_radians()) * mirror(n0);
    assert!(mirror(n1).angle_between(want) < 0.15, "highlight at {n1}, expected mirror direction {want}");
    // A quaternion and its negation, or a scaled one, are the same rotation.
    p.rotation = (-Quat::from_rotation_y(40f32.to_radians()) * 3.0).to_array();
    let (same, _) = render(&[bind(&mat, 0.0)], &normals, (SIZE, SIZE), None, Some(&p));
    let (d, _) = worst_on_sphere(SIZE, &same, &turned, 90f32.to_radians());
    assert!(d < 1e-5, "{d}");
}

#[test]
fn each_id_takes_its_material_and_unknown_ids_are_skipped() {
    let (red, blue) = (decompose(SIZE, red_plastic), decompose(64, blue_metal));
    let (a, b) = (prepare(&red, None, &red, None), prepare(&blue, None, &blue, None));
    let n = [Vec3::new(0.2, 0.3, 0.93).normalize(); 4];
    let normals: Vec<f32> = n.iter().flat_map(|v| v.to_array()).collect();
    let ids = [1.0, 2.0, 7.0, 2.0];
    let (out, report) = render(&[bind(&a, 1.0), bind(&b, 2.0)], &normals, (4, 1), Some(&ids), None);
    assert_eq!(report, ShapecompMatcapRenderReport { shaded: 3, skipped: 1 });
    let (only_a, _) = render(&[bind(&a, 0.0)], &normals, (4, 1), None, None);
    let (only_b, _) = render(&[bind(&b, 0.0)], &normals, (4, 1), None, None);
    assert_eq!(rgb(&out, 0), rgb(&only_a, 0), "id 1 is the red material");
    assert_eq!(rgb(&out, 1), rgb(&only_b, 1), "id 2 is the blue material");
    assert_eq!(rgb(&out, 3), rgb(&only_b, 3));
    assert_eq!(rgb(&out, 2), Vec3::ZERO, "id 7 has no material");
    assert!(rgb(&out, 0).x > rgb(&out, 0).z && rgb(&out, 1).z > rgb(&out, 1).x);
    // Without ids every pixel takes the first binding; the others are only validated.
    let (first, report) = render(&[bind(&b, 5.0), bind(&a, 6.0)], &normals, (4, 1), None, None);
    assert_eq!(report.shaded, 4);
    assert_eq!(first, only_b);
}

#[test]
fn components_mix_across_two_matcaps() {
    let (red, blue) = (decompose(SIZE, red_plastic), decompose(64, blue_metal));
    let mixed = prepare(&red, None, &blue, None);
    let mut off = edit();
    off.gain = 0.0;
    let low_only = prepare(&red, None, &red, Some(&off));
    let high_only = prepare(&blue, Some(&off), &blue, None);
    let normals = sphere_normals(SIZE);
    let (m, _) = render(&[bind(&mixed, 0.0)], &normals, (SIZE, SIZE), None, None);
    let (l, _) = render(&[bind(&low_only, 0.0)], &normals, (SIZE, SIZE), None, None);
    let (h, _) = render(&[bind(&high_only, 0.0)], &normals, (SIZE, SIZE), None, None);
    let worst = m.iter().zip(l.iter().zip(&h)).map(|(m, (l, h))| (m - (l + h)).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "mixed = red low + blue high: {worst}");
    // The mix differs from both MatCaps.
    let mat_red = prepare(&red, None, &red, None);
    let (r, _) = render(&[bind(&mat_red, 0.0)], &normals, (SIZE, SIZE), None, None);
    assert!(worst_on_sphere(SIZE, &m, &r, 80f32.to_radians()).0 > 0.1);
    // The material keeps its own copy: the MatCaps may be freed first.
    drop(red);
    drop(blue);
    let (again, _) = render(&[bind(&mixed, 0.0)], &normals, (SIZE, SIZE), None, None);
    assert_eq!(again, m);
}

#[test]
fn edits_change_colour_roughness_and_silhouette() {
    let m = decompose(SIZE, red_plastic);
    let base = prepare(&m, None, &m, None);
    let normals = sphere_normals(SIZE);
    let (b, _) = render(&[bind(&base, 0.0)], &normals, (SIZE, SIZE), None, None);
    let peak = |img: &[f32]| img.iter().cloned().fold(0.0f32, f32::max);
    // Rougher: the highlight is lower (and wider).
    let mut rough = edit();
    rough.variance_change = 0.05;
    let r = prepare(&m, None, &m, Some(&rough));
    let (ro, _) = render(&[bind(&r, 0.0)], &normals, (SIZE, SIZE), None, None);
    assert!(peak(&ro) < 0.8 * peak(&b), "rougher peak {} against {}", peak(&ro), peak(&b));
    // A hue turn of 120° makes the red lobe green.
    let mut green = edit();
    green.hue_degrees = 120.0;
    let mut off = edit();
    off.gain = 0.0;
    let g = prepare(&m, Some(&green), &m, Some(&off));
    let (go, _) = render(&[bind(&g, 0.0)], &normals, (SIZE, SIZE), None, None);
    let centre = ((SIZE / 2) * SIZE + SIZE / 2) as usize;
    let c = rgb(&go, centre);
    assert!(c.y > 2.0 * c.x && c.y > 2.0 * c.z, "green lobe: {c}");
    // Gain 2 doubles a component.
    let mut twice = edit();
    twice.gain = 2.0;
    let lo = prepare(&m, None, &m, Some(&off));
    let lo2 = prepare(&m, Some(&twice), &m, Some(&off));
    let (a, _) = render(&[bind(&lo, 0.0)], &normals, (SIZE, SIZE), None, None);
    let (a2, _) = render(&[bind(&lo2, 0.0)], &normals, (SIZE, SIZE), None, None);
    assert!(a.iter().zip(&a2).all(|(x, y)| (2.0 * x - y).abs() <= 1e-5 * y.abs().max(1.0)));
    // A silhouette term brightens the rim, not the centre.
    let mut rim = edit();
    rim.silhouette = 1;
    rim.silhouette_theta0_radians = 50f32.to_radians();
    rim.silhouette_alpha1 = 0.5;
    let s = prepare(&m, Some(&rim), &m, None);
    let (so, _) = render(&[bind(&s, 0.0)], &normals, (SIZE, SIZE), None, None);
    assert_eq!(rgb(&so, centre), rgb(&b, centre));
    let edge = ((SIZE / 2) * SIZE + 2) as usize; // left rim, θ near 90°
    assert!(rgb(&so, edge).x > rgb(&b, edge).x + 0.01, "{} vs {}", rgb(&so, edge), rgb(&b, edge));
}

#[test]
fn modulation_scales_the_shading() {
    let m = decompose(SIZE, red_plastic);
    let mat = prepare(&m, None, &m, None);
    let normals = sphere_normals(SIZE);
    let (plain, _) = render(&[bind(&mat, 0.0)], &normals, (SIZE, SIZE), None, None);
    let ao = vec![0.5f32; (SIZE * SIZE) as usize];
    let mut p = params();
    p.ao = img(&ao, SIZE, SIZE, 1);
    let (half, _) = render(&[bind(&mat, 0.0)], &normals, (SIZE, SIZE), None, Some(&p));
    assert!(plain.iter().zip(&half).all(|(a, h)| (0.5 * a - h).abs() <= 1e-6));
    // A black high texture leaves the low component alone; a black low texture the high one.
    let black = vec![0.0f32; (SIZE * SIZE * 3) as usize];
    let mut off = edit();
    off.gain = 0.0;
    let low_only = prepare(&m, None, &m, Some(&off));
    let (l, _) = render(&[bind(&low_only, 0.0)], &normals, (SIZE, SIZE), None, None);
    let mut p = params();
    p.high_texture = img(&black, SIZE, SIZE, 3);
    let (t, _) = render(&[bind(&mat, 0.0)], &normals, (SIZE, SIZE), None, Some(&p));
    assert!(t.iter().zip(&l).all(|(a, b)| (a - b).abs() <= 1e-6));
    let mut p = params();
    p.low_texture = img(&black, SIZE, SIZE, 3);
    p.high_texture = img(&black, SIZE, SIZE, 3);
    let (z, _) = render(&[bind(&mat, 0.0)], &normals, (SIZE, SIZE), None, Some(&p));
    assert!(z.iter().all(|&v| v == 0.0));
}

#[test]
fn a_painted_light_brightens_where_it_was_painted() {
    let m = decompose(SIZE, |n| Vec3::splat(0.3) * n.dot(light()).max(0.0) + Vec3::splat(0.05));
    let before = info(&m);
    let at = Vec3::new(0.5, -0.3, 0.81).normalize();
    let far = Vec3::new(-0.6, 0.5, 0.62).normalize();
    let mut painted = dangling::<ShapecompMatcap>();
    let s = unsafe {
        shapecomp_matcap_paint_light(
            m.0,
            SHAPECOMP_MATCAP_COMPONENT_HIGH,
            at.to_array().as_ptr(),
            0.05,
            [1.0f32; 3].as_ptr(),
            &mut painted,
        )
    };
    expect(s, SHAPECOMP_STATUS_OK, &[]);
    let painted = Matcap(painted);
    assert_ne!(painted.0, m.0, "a new handle");
    assert_eq!(info(&m), before, "the original is unchanged");
    let normals: Vec<f32> = [at, far].iter().flat_map(|v| v.to_array()).collect();
    let old = prepare(&m, None, &m, None);
    let new = prepare(&painted, None, &painted, None);
    let (o, _) = render(&[bind(&old, 0.0)], &normals, (2, 1), None, None);
    let (n, _) = render(&[bind(&new, 0.0)], &normals, (2, 1), None, None);
    assert!(rgb(&n, 0).min_element() > rgb(&o, 0).max_element() + 0.5, "painted {} against {}", rgb(&n, 0), rgb(&o, 0));
    assert!((rgb(&n, 1) - rgb(&o, 1)).abs().max_element() < 0.02, "far away: {} against {}", rgb(&n, 1), rgb(&o, 1));
    // On the low component, in colour.
    let mut low = dangling::<ShapecompMatcap>();
    let s = unsafe {
        shapecomp_matcap_paint_light(
            m.0,
            SHAPECOMP_MATCAP_COMPONENT_LOW,
            at.to_array().as_ptr(),
            0.2,
            [0.0f32, 0.0, 0.8].as_ptr(),
            &mut low,
        )
    };
    expect(s, SHAPECOMP_STATUS_OK, &[]);
    let low = Matcap(low);
    let lm = prepare(&low, None, &low, None);
    let (l, _) = render(&[bind(&lm, 0.0)], &normals, (2, 1), None, None);
    assert!(rgb(&l, 0).z > rgb(&o, 0).z + 0.3 && (rgb(&l, 0).x - rgb(&o, 0).x).abs() < 0.05, "{}", rgb(&l, 0));
}

#[test]
fn bad_normals_are_skipped_never_nan() {
    let m = decompose(SIZE, red_plastic);
    let mat = prepare(&m, None, &m, None);
    let normals = [
        [0.0, 0.0, 1.0],
        [f32::NAN, 0.0, 1.0],
        [0.0, f32::INFINITY, 0.5],
        [0.0, 0.0, 0.0],
        [0.3, 0.2, -0.9], // facing away: shaded from the silhouette
        [1e-30, 0.0, 0.0],
    ]
    .concat();
    let ids = [0.0, 0.0, 0.0, 0.0, 0.0, f32::NAN];
    let (out, report) = render(&[bind(&mat, 0.0)], &normals, (6, 1), Some(&ids), None);
    assert_eq!(report, ShapecompMatcapRenderReport { shaded: 2, skipped: 4 });
    assert!(out.iter().all(|v| v.is_finite()), "{out:?}");
    for i in [1, 2, 3, 5] {
        assert_eq!(rgb(&out, i), Vec3::ZERO, "pixel {i}");
    }
}

#[test]
fn any_stride_and_channel_count_write_rgb_only() {
    let m = decompose(SIZE, red_plastic);
    let mat = prepare(&m, None, &m, None);
    let normals = sphere_normals(SIZE);
    let (packed, _) = render(&[bind(&mat, 0.0)], &normals, (SIZE, SIZE), None, None);
    let (c, pad) = (5usize, 3usize);
    let row = SIZE as usize * c + pad;
    let mut mem = vec![-9.0f32; row * SIZE as usize];
    let out = ShapecompMutImage {
        data: mem[row * (SIZE as usize - 1)..].as_mut_ptr(),
        width: SIZE,
        height: SIZE,
        row_stride_bytes: -((row * 4) as i64),
        channels: c as u32,
        format: SHAPECOMP_FORMAT_F32,
    };
    let b = [bind(&mat, 0.0)];
    let n = img(&normals, SIZE, SIZE, 3);
    expect(
        unsafe { shapecomp_matcap_render(b.as_ptr(), 1, &n, null(), null(), &out, null_mut()) },
        SHAPECOMP_STATUS_OK,
        &[],
    );
    for y in 0..SIZE as usize {
        let r = &mem[(SIZE as usize - 1 - y) * row..][..row];
        for x in 0..SIZE as usize {
            assert_eq!(&r[x * c..x * c + 3], &packed[(y * SIZE as usize + x) * 3..][..3], "pixel ({x}, {y})");
            assert_eq!(&r[x * c + 3..x * c + 5], &[-9.0, -9.0], "channels past RGB are not written");
        }
        assert!(r[SIZE as usize * c..].iter().all(|&v| v == -9.0), "padding is not written");
    }
}

#[test]
fn one_material_renders_from_several_threads() {
    let m = decompose(SIZE, red_plastic);
    let mat = prepare(&m, None, &m, None);
    let normals = sphere_normals(SIZE);
    let (want, _) = render(&[bind(&mat, 0.0)], &normals, (SIZE, SIZE), None, None);
    let ptr = mat.0 as usize;
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..4)
            .map(|_| {
                s.spawn(|| {
                    let b = [ShapecompMatcapBinding { material: ptr as *const ShapecompMatcapMaterial, id: 0.0 }];
                    render(&b, &normals, (SIZE, SIZE), None, None).0
                })
            })
            .collect();
        for h in handles {
            assert_eq!(h.join().unwrap(), want);
        }
    });
}

#[test]
fn bad_decompose_arguments_name_themselves() {
    let data = matcap_image(SIZE, red_plastic);
    let good = img(&data, SIZE, SIZE, 3);
    let fail = |image: &ShapecompImage, opts: Option<&ShapecompMatcapOptions>| {
        try_decompose(image, opts).expect_err("must fail")
    };
    unsafe {
        let mut out = dangling::<ShapecompMatcap>();
        expect(shapecomp_matcap_decompose(null(), null(), &mut out), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'matcap'"]);
        expect(shapecomp_matcap_decompose(&good, null(), null_mut()), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'out'"]);
        assert_eq!(out, dangling());
    }
    expect(fail(&ShapecompImage::ABSENT, None), SHAPECOMP_STATUS_MISSING_BUFFER, &["'matcap'"]);
    let wide = vec![0.5f32; (SIZE * 80 * 3) as usize];
    expect(fail(&img(&wide, SIZE, 80, 3), None), SHAPECOMP_STATUS_INVALID_BUFFER, &["'matcap'", "square", "96x80"]);
    let small = vec![0.5f32; 4 * 4 * 3];
    expect(fail(&img(&small, 4, 4, 3), None), SHAPECOMP_STATUS_INVALID_BUFFER, &["'matcap'", "8x8"]);
    let two = vec![0.5f32; (SIZE * SIZE * 2) as usize];
    expect(fail(&img(&two, SIZE, SIZE, 2), None), SHAPECOMP_STATUS_TOO_FEW_CHANNELS, &["'matcap'", "2 channel"]);
    let mut nan = data.clone();
    nan[((48 * SIZE + 40) * 3 + 1) as usize] = f32::NAN;
    expect(fail(&img(&nan, SIZE, SIZE, 3), None), SHAPECOMP_STATUS_NON_FINITE, &["'matcap'", "(40, 48)", "channel 1"]);
    // The background is not read: NaN there is fine.
    let mut background = data.clone();
    background[0] = f32::NAN;
    assert!(try_decompose(&img(&background, SIZE, SIZE, 3), None).is_ok());
    let mut bad_format = good;
    bad_format.format = 3;
    expect(fail(&bad_format, None), SHAPECOMP_STATUS_UNKNOWN_ENUM, &["'matcap.format'"]);
    let mut bad_stride = good;
    bad_stride.row_stride_bytes = 6;
    expect(fail(&bad_stride, None), SHAPECOMP_STATUS_INVALID_BUFFER, &["'matcap'"]);

    type Case = (fn(&mut ShapecompMatcapOptions), ShapecompStatus, &'static [&'static str]);
    let cases: &[Case] = &[
        (
            |o| o.struct_size = 12,
            SHAPECOMP_STATUS_INVALID_PARAMETER,
            &["'options.struct_size'", "shapecomp_matcap_options_default"],
        ),
        (|o| o.grid = 4, SHAPECOMP_STATUS_INVALID_PARAMETER, &["'options.grid'", "is 4"]),
        (|o| o.grid = 5000, SHAPECOMP_STATUS_INVALID_PARAMETER, &["'options.grid'"]),
        (|o| o.signal = 9, SHAPECOMP_STATUS_UNKNOWN_ENUM, &["'options.signal'", "value 9"]),
        (|o| o.windows = 2, SHAPECOMP_STATUS_INVALID_PARAMETER, &["'options.windows'"]),
        (|o| o.windows = 5000, SHAPECOMP_STATUS_INVALID_PARAMETER, &["'options.windows'"]),
        (|o| o.min_window_pixels = 0.5, SHAPECOMP_STATUS_INVALID_PARAMETER, &["'options.min_window_pixels'"]),
        (|o| o.min_window_pixels = f32::NAN, SHAPECOMP_STATUS_INVALID_PARAMETER, &["'options.min_window_pixels'"]),
        // Wide enough to reach π/2 on a 96² MatCap: the library refuses it.
        (|o| o.min_window_pixels = 80.0, SHAPECOMP_STATUS_INVALID_PARAMETER, &["'options.min_window_pixels'"]),
        (
            |o| [o.roi_x0, o.roi_x1, o.roi_y0, o.roi_y1] = [10, 10, 0, 5],
            SHAPECOMP_STATUS_INVALID_PARAMETER,
            &["'options.roi_x0'", "empty"],
        ),
        (
            |o| [o.roi_x0, o.roi_x1, o.roi_y0, o.roi_y1] = [10, 97, 0, 5],
            SHAPECOMP_STATUS_INVALID_PARAMETER,
            &["'options.roi_x1'", "96x96"],
        ),
        (
            |o| [o.roi_x0, o.roi_x1, o.roi_y0, o.roi_y1] = [10, 20, 90, 200],
            SHAPECOMP_STATUS_INVALID_PARAMETER,
            &["'options.roi_y1'"],
        ),
        (
            |o| [o.roi_x0, o.roi_x1, o.roi_y0, o.roi_y1] = [0, 3, 0, 3],
            SHAPECOMP_STATUS_INVALID_PARAMETER,
            &["'options.roi_x0'", "no pixel of the sphere"],
        ),
        (|o| o.low_variance = -0.1, SHAPECOMP_STATUS_INVALID_PARAMETER, &["'options.low_variance'"]),
        (|o| o.high_variance = f32::INFINITY, SHAPECOMP_STATUS_INVALID_PARAMETER, &["'options.high_variance'"]),
        (|o| o.map_size = 5, SHAPECOMP_STATUS_INVALID_PARAMETER, &["'options.map_size'", "8 to 4096"]),
        (|o| o.map_size = 5000, SHAPECOMP_STATUS_INVALID_PARAMETER, &["'options.map_size'"]),
    ];
    for (change, status, needles) in cases {
        let mut o = ShapecompMatcapOptions::default();
        change(&mut o);
        expect(fail(&good, Some(&o)), *status, needles);
    }
}

#[test]
fn bad_handle_arguments_name_themselves() {
    let m = decompose(SIZE, red_plastic);
    let not_live = ["not a live handle"];
    unsafe {
        let mut i = ShapecompMatcapInfo { matcap_size: 7, ..Default::default() };
        expect(shapecomp_matcap_info(null(), &mut i), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'matcap'"]);
        expect(shapecomp_matcap_info(m.0, null_mut()), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'out'"]);
        let foreign = std::ptr::without_provenance::<ShapecompMatcap>(0x1230);
        expect(shapecomp_matcap_info(foreign, &mut i), SHAPECOMP_STATUS_INVALID_PARAMETER, &["'matcap'", not_live[0]]);
        // A material handle is not a MatCap handle, even with the same token.
        let mat = prepare(&m, None, &m, None);
        expect(shapecomp_matcap_info(mat.0.cast(), &mut i), SHAPECOMP_STATUS_INVALID_PARAMETER, &["'matcap'"]);
        assert_eq!(i.matcap_size, 7, "out untouched");

        // Freed handles: detected everywhere, double free leaves a message.
        let gone = decompose(16, red_plastic);
        let p = gone.0;
        drop(gone);
        assert_eq!(last_error_message(), "");
        expect(shapecomp_matcap_info(p, &mut i), SHAPECOMP_STATUS_INVALID_PARAMETER, &["'matcap'", not_live[0]]);
        shapecomp_matcap_free(p);
        assert!(last_error_message().contains("not a live handle"));
        shapecomp_matcap_free(null_mut());
        assert_eq!(last_error_message(), "", "freeing NULL is a no-op");
        expect(
            try_prepare(p, None, m.0, None).unwrap_err(),
            SHAPECOMP_STATUS_INVALID_PARAMETER,
            &["'low_matcap'", not_live[0]],
        );
        expect(try_prepare(m.0, None, p, None).unwrap_err(), SHAPECOMP_STATUS_INVALID_PARAMETER, &["'high_matcap'"]);
        expect(try_prepare(null(), None, m.0, None).unwrap_err(), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'low_matcap'"]);
        let mut out = dangling::<ShapecompMatcapMaterial>();
        expect(
            shapecomp_matcap_prepare(m.0, null(), m.0, null(), null_mut()),
            SHAPECOMP_STATUS_NULL_ARGUMENT,
            &["'out'"],
        );
        let mat_gone = prepare(&m, None, &m, None);
        let q = mat_gone.0;
        drop(mat_gone);
        shapecomp_matcap_material_free(q);
        assert!(last_error_message().contains("'material'") && last_error_message().contains("not a live handle"));
        let _ = &mut out;

        // paint_light.
        let n = [0.2f32, 0.1, 0.97];
        let c = [1.0f32; 3];
        let mut painted = dangling::<ShapecompMatcap>();
        let mut paint = |h: *const ShapecompMatcap, comp: u32, n: *const f32, size: f32, c: *const f32| {
            shapecomp_matcap_paint_light(h, comp, n, size, c, &mut painted)
        };
        expect(
            paint(p, 1, n.as_ptr(), 0.1, c.as_ptr()),
            SHAPECOMP_STATUS_INVALID_PARAMETER,
            &["'matcap'", not_live[0]],
        );
        expect(
            paint(m.0, 2, n.as_ptr(), 0.1, c.as_ptr()),
            SHAPECOMP_STATUS_UNKNOWN_ENUM,
            &["'component'", "SHAPECOMP_MATCAP_COMPONENT_LOW"],
        );
        expect(paint(m.0, 1, null(), 0.1, c.as_ptr()), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'normal'"]);
        expect(paint(m.0, 1, n.as_ptr(), 0.1, null()), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'color'"]);
        expect(paint(m.0, 1, [0.0f32; 3].as_ptr(), 0.1, c.as_ptr()), SHAPECOMP_STATUS_INVALID_PARAMETER, &["'normal'"]);
        expect(
            paint(m.0, 1, [f32::NAN, 0.0, 1.0].as_ptr(), 0.1, c.as_ptr()),
            SHAPECOMP_STATUS_INVALID_PARAMETER,
            &["'normal'"],
        );
        expect(paint(m.0, 1, n.as_ptr(), -0.1, c.as_ptr()), SHAPECOMP_STATUS_INVALID_PARAMETER, &["'size'"]);
        expect(paint(m.0, 1, n.as_ptr(), f32::NAN, c.as_ptr()), SHAPECOMP_STATUS_INVALID_PARAMETER, &["'size'"]);
        expect(
            paint(m.0, 1, n.as_ptr(), 0.1, [1.0, f32::INFINITY, 0.0].as_ptr()),
            SHAPECOMP_STATUS_INVALID_PARAMETER,
            &["'color'"],
        );
        let misaligned = (n.as_ptr() as *const u8).add(1).cast::<f32>();
        expect(
            paint(m.0, 1, misaligned, 0.1, c.as_ptr()),
            SHAPECOMP_STATUS_INVALID_PARAMETER,
            &["'normal'", "misaligned"],
        );
        assert_eq!(painted, dangling(), "no handle written on failure");
        expect(
            shapecomp_matcap_paint_light(m.0, 1, n.as_ptr(), 0.1, c.as_ptr(), null_mut()),
            SHAPECOMP_STATUS_NULL_ARGUMENT,
            &["'out'"],
        );
    }
}

#[test]
fn bad_edits_name_their_field() {
    let m = decompose(32, red_plastic);
    type Case = (fn(&mut ShapecompMatcapEdit), &'static str);
    let cases: &[Case] = &[
        (|e| e.gain = -1.0, "gain"),
        (|e| e.gain = f32::NAN, "gain"),
        (|e| e.saturation = -0.5, "saturation"),
        (|e| e.value = f32::INFINITY, "value"),
        (|e| e.hue_degrees = f32::NAN, "hue_degrees"),
        (|e| e.variance_change = f32::INFINITY, "variance_change"),
        (|e| (e.silhouette, e.silhouette_theta0_radians) = (1, 2.0), "silhouette_theta0_radians"),
        (|e| (e.silhouette, e.silhouette_theta0_radians) = (1, -0.1), "silhouette_theta0_radians"),
        (|e| (e.silhouette, e.silhouette_alpha1) = (1, f32::NAN), "silhouette_alpha1"),
        (|e| (e.silhouette, e.silhouette_m1) = (1, f32::INFINITY), "silhouette_m1"),
        (|e| e.struct_size = 3, "struct_size"),
    ];
    for (change, field) in cases {
        let mut e = edit();
        change(&mut e);
        let low = format!("'low_edit.{field}'");
        expect(try_prepare(m.0, Some(&e), m.0, None).unwrap_err(), SHAPECOMP_STATUS_INVALID_PARAMETER, &[&low]);
        let high = format!("'high_edit.{field}'");
        expect(try_prepare(m.0, None, m.0, Some(&e)).unwrap_err(), SHAPECOMP_STATUS_INVALID_PARAMETER, &[&high]);
    }
    // With the silhouette off its fields are not read; shinier than a mirror clamps.
    let mut e = edit();
    e.silhouette_theta0_radians = f32::NAN;
    e.variance_change = -5.0;
    assert!(try_prepare(m.0, Some(&e), m.0, Some(&e)).is_ok(), "{}", last_error_message());
}

#[test]
fn bad_render_arguments_name_themselves_and_leave_the_output_alone() {
    const W: u32 = 8;
    const H: u32 = 6;
    const SENTINEL: f32 = -5.0;
    let m = decompose(32, red_plastic);
    let mat = prepare(&m, None, &m, None);
    let normals = [0.0f32, 0.0, 1.0].repeat((W * H) as usize);
    let ids = vec![1.0f32; (W * H) as usize];
    let mut out_mem = vec![SENTINEL; (W * H * 3) as usize];
    let good = [bind(&mat, 1.0)];

    let call = |out_mem: &mut Vec<f32>,
                b: &[ShapecompMatcapBinding],
                count: usize,
                n: Option<&ShapecompImage>,
                i: Option<&ShapecompImage>,
                p: Option<&ShapecompMatcapRenderParams>,
                o: Option<&ShapecompMutImage>|
     -> ShapecompStatus {
        let own = out_img(out_mem, W, H, 3);
        let o = o.copied().unwrap_or(own);
        let mut report = ShapecompMatcapRenderReport { shaded: 99, skipped: 99 };
        let s = unsafe {
            shapecomp_matcap_render(
                if b.is_empty() { null() } else { b.as_ptr() },
                count,
                n.map_or(null(), |n| n as *const _),
                i.map_or(null(), |i| i as *const _),
                p.map_or(null(), |p| p as *const _),
                &o,
                &mut report,
            )
        };
        if s != SHAPECOMP_STATUS_OK {
            assert_eq!(report, ShapecompMatcapRenderReport { shaded: 99, skipped: 99 }, "report written on failure");
            assert!(out_mem.iter().all(|&v| v == SENTINEL), "output written on failure ({})", last_error_message());
        }
        s
    };
    let n = img(&normals, W, H, 3);
    let i = img(&ids, W, H, 1);
    assert_eq!(call(&mut out_mem, &good, 1, Some(&n), Some(&i), None, None), SHAPECOMP_STATUS_OK);
    out_mem.iter_mut().for_each(|v| *v = SENTINEL);

    // Bindings.
    expect(
        call(&mut out_mem, &good, 0, Some(&n), None, None, None),
        SHAPECOMP_STATUS_INVALID_PARAMETER,
        &["'material_count'"],
    );
    expect(call(&mut out_mem, &[], 1, Some(&n), None, None, None), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'materials'"]);
    let with_null = [bind(&mat, 1.0), ShapecompMatcapBinding { material: null(), id: 2.0 }];
    expect(
        call(&mut out_mem, &with_null, 2, Some(&n), None, None, None),
        SHAPECOMP_STATUS_NULL_ARGUMENT,
        &["'materials[1].material'"],
    );
    let foreign = [bind(&mat, 1.0), ShapecompMatcapBinding { material: m.0.cast(), id: 2.0 }];
    expect(
        call(&mut out_mem, &foreign, 2, Some(&n), None, None, None),
        SHAPECOMP_STATUS_INVALID_PARAMETER,
        &["'materials[1].material'", "not a live handle"],
    );
    let nan_id = [ShapecompMatcapBinding { material: mat.0, id: f32::NAN }];
    expect(
        call(&mut out_mem, &nan_id, 1, Some(&n), None, None, None),
        SHAPECOMP_STATUS_INVALID_PARAMETER,
        &["'materials[0].id'"],
    );
    let twice = [bind(&mat, 1.0), bind(&mat, 3.0), bind(&mat, 1.0)];
    expect(
        call(&mut out_mem, &twice, 3, Some(&n), Some(&i), None, None),
        SHAPECOMP_STATUS_INVALID_PARAMETER,
        &["'materials[2].id'", "materials[0]"],
    );

    // Images.
    expect(call(&mut out_mem, &good, 1, None, None, None, None), SHAPECOMP_STATUS_NULL_ARGUMENT, &["'normals'"]);
    expect(
        call(&mut out_mem, &good, 1, Some(&ShapecompImage::ABSENT), None, None, None),
        SHAPECOMP_STATUS_MISSING_BUFFER,
        &["'normals'"],
    );
    let n2 = ShapecompImage { channels: 2, row_stride_bytes: i64::from(W * 2 * 4), ..n };
    expect(
        call(&mut out_mem, &good, 1, Some(&n2), None, None, None),
        SHAPECOMP_STATUS_TOO_FEW_CHANNELS,
        &["'normals'"],
    );
    let mut bad_format = n;
    bad_format.format = 1;
    expect(
        call(&mut out_mem, &good, 1, Some(&bad_format), None, None, None),
        SHAPECOMP_STATUS_UNKNOWN_ENUM,
        &["'normals.format'"],
    );
    let small_ids = ShapecompImage { width: W - 1, ..i };
    expect(
        call(&mut out_mem, &good, 1, Some(&n), Some(&small_ids), None, None),
        SHAPECOMP_STATUS_SIZE_MISMATCH,
        &["'ids'"],
    );
    let mut p = params();
    p.ao = ShapecompImage { height: H - 1, ..i };
    expect(call(&mut out_mem, &good, 1, Some(&n), None, Some(&p), None), SHAPECOMP_STATUS_SIZE_MISMATCH, &["'ao'"]);
    let mut p = params();
    p.low_texture = i;
    expect(
        call(&mut out_mem, &good, 1, Some(&n), None, Some(&p), None),
        SHAPECOMP_STATUS_TOO_FEW_CHANNELS,
        &["'low_texture'"],
    );
    let mut p = params();
    p.high_texture = ShapecompImage { data: null(), ..n };
    expect(
        call(&mut out_mem, &good, 1, Some(&n), None, Some(&p), None),
        SHAPECOMP_STATUS_INVALID_BUFFER,
        &["'high_texture'", "NULL"],
    );

    // Parameters.
    let mut p = params();
    p.rotation = [0.0; 4];
    expect(
        call(&mut out_mem, &good, 1, Some(&n), None, Some(&p), None),
        SHAPECOMP_STATUS_INVALID_PARAMETER,
        &["'params.rotation'"],
    );
    p.rotation = [0.0, f32::NAN, 0.0, 1.0];
    expect(
        call(&mut out_mem, &good, 1, Some(&n), None, Some(&p), None),
        SHAPECOMP_STATUS_INVALID_PARAMETER,
        &["'params.rotation'"],
    );
    let mut p = params();
    p.struct_size = 20;
    expect(
        call(&mut out_mem, &good, 1, Some(&n), None, Some(&p), None),
        SHAPECOMP_STATUS_INVALID_PARAMETER,
        &["'params.struct_size'"],
    );

    // The output.
    let mut other = vec![SENTINEL; ((W + 1) * H * 3) as usize];
    let wide = out_img(&mut other, W + 1, H, 3);
    expect(call(&mut out_mem, &good, 1, Some(&n), None, None, Some(&wide)), SHAPECOMP_STATUS_SIZE_MISMATCH, &["'out'"]);
    let mut two = vec![SENTINEL; (W * H * 2) as usize];
    let two_ch = out_img(&mut two, W, H, 2);
    expect(
        call(&mut out_mem, &good, 1, Some(&n), None, None, Some(&two_ch)),
        SHAPECOMP_STATUS_TOO_FEW_CHANNELS,
        &["'out'"],
    );
    let absent =
        ShapecompMutImage { data: null_mut(), width: 0, height: 0, row_stride_bytes: 0, channels: 0, format: 0 };
    expect(
        call(&mut out_mem, &good, 1, Some(&n), None, None, Some(&absent)),
        SHAPECOMP_STATUS_MISSING_BUFFER,
        &["'out'"],
    );
    let mut aliased_normals = normals.clone();
    let an = img(&aliased_normals, W, H, 3);
    let in_place = out_img(&mut aliased_normals, W, H, 3);
    expect(
        call(&mut out_mem, &good, 1, Some(&an), None, None, Some(&in_place)),
        SHAPECOMP_STATUS_ALIASED_BUFFER,
        &["'out'", "'normals'"],
    );
    let ao = vec![1.0f32; (W * H * 3) as usize];
    let mut p = params();
    p.ao = img(&ao, W, H, 3);
    let ao_out =
        ShapecompMutImage { data: ao.as_ptr() as *mut f32, ..out_img(&mut vec![0.0; (W * H * 3) as usize], W, H, 3) };
    expect(
        call(&mut out_mem, &good, 1, Some(&n), None, Some(&p), Some(&ao_out)),
        SHAPECOMP_STATUS_ALIASED_BUFFER,
        &["'out'", "'ao'"],
    );
    unsafe {
        expect(
            shapecomp_matcap_render(good.as_ptr(), 1, &n, null(), null(), null(), null_mut()),
            SHAPECOMP_STATUS_NULL_ARGUMENT,
            &["'out'"],
        );
    }
}
