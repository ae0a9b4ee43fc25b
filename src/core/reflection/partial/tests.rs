//! Tests of partial reconstruction: the f64 polygons, the f32 fast path and the lanes
//! against each other and against the reference sum of `partial_reference`.

use super::*;
use crate::core::camera::reflect_view;
use crate::core::frame::FrameInputs;

#[test]
fn inverse_bilinear_round_trips() {
    let quads = [
        [DVec2::new(0.0, 0.0), DVec2::new(1.0, 0.0), DVec2::new(1.0, 1.0), DVec2::new(0.0, 1.0)],
        [DVec2::new(0.1, -0.2), DVec2::new(1.3, 0.1), DVec2::new(1.1, 0.9), DVec2::new(-0.2, 1.2)],
        [DVec2::new(0.0, 0.0), DVec2::new(2.0, 0.0), DVec2::new(1.2, 0.5), DVec2::new(0.8, 0.5)],
    ];
    for p in quads {
        for (s, t) in [(0.0, 0.0), (0.25, 0.5), (0.9, 0.1), (1.0, 1.0), (0.5, 0.5)] {
            let q = p[0] * (1.0 - s) * (1.0 - t) + p[1] * s * (1.0 - t) + p[2] * s * t + p[3] * (1.0 - s) * t;
            let (s2, t2) = inverse_bilinear(p, q).expect("inside");
            assert!((s2 - s).abs() < 1e-9 && (t2 - t).abs() < 1e-9, "{p:?} {s} {t} -> {s2} {t2}");
        }
        assert!(inverse_bilinear(p, DVec2::new(5.0, 5.0)).is_none());
    }
    // Degenerate quad: a segment.
    let seg = [DVec2::ZERO, DVec2::X, DVec2::X, DVec2::ZERO];
    assert!(inverse_bilinear(seg, DVec2::new(0.5, 0.1)).is_none());
}

/// A 2×2 block of pixels at `origin`: rectified directions and values in box order
/// (0,0), (1,0), (0,1), (1,1), normals facing the camera, unit depth.
fn square(origin: (usize, usize), rectified: Vec<Option<Vec3>>, value: Vec<Vec3>) -> ObjectPixels {
    ObjectPixels {
        x0: origin.0,
        y0: origin.1,
        width: 2,
        height: 2,
        rectified,
        normal: vec![Vec3::Z; 4],
        value,
        depth: vec![1.0; 4],
        report: PartialReport::default(),
    }
}

#[test]
fn triangle_coordinates_are_normalized_spherical_barycentrics() {
    let a = DVec3::new(0.1, 0.0, 1.0).normalize();
    let b = DVec3::new(0.0, 0.12, 1.0).normalize();
    let c = DVec3::new(-0.08, -0.05, 1.0).normalize();
    let px = square((0, 0), vec![Some(a.as_vec3()), Some(b.as_vec3()), Some(c.as_vec3()), None], vec![Vec3::ONE; 4]);
    // Leaving out corner 2, pixel (1, 1), leaves pixels (0,0), (1,0), (0,1): box indices
    // 0, 1, 2, that is a, b, c.
    let poly = Polygon::new(&px, PolygonRef { x: 0, y: 0, omit: 2 }, &PartialOptions::default()).unwrap();
    let l = [0.2, 0.5, 0.3];
    let p = (a * l[0] + b * l[1] + c * l[2]).normalize();
    let got = poly.coordinates(p).unwrap();
    // Normalized spherical barycentrics: solve p = Σ λ n_j, then scale to sum 1.
    let m = glam::DMat3::from_cols(a, b, c);
    let lam = m.inverse() * p;
    let lam = lam / (lam.x + lam.y + lam.z);
    for (g, e) in got.iter().zip([lam.x, lam.y, lam.z]) {
        assert!((g - e).abs() < 1e-6, "{got:?} vs {lam}");
    }
    assert!(poly.coordinates((a * 2.0 - b - c).normalize()).is_none());
}

#[test]
fn footprint_sizes_are_powers_of_two_in_range() {
    assert_eq!(map_size_for_footprint(0), 64);
    assert_eq!(map_size_for_footprint(300), 64);
    assert_eq!(map_size_for_footprint(9_000), 64);
    assert_eq!(map_size_for_footprint(16_000), 128);
    assert_eq!(map_size_for_footprint(800_000), 512);
    assert_eq!(map_size_for_footprint(100_000_000), 1024);
}

/// Pixels of a `w × h` box whose rectified normals are `n(x, y)` (every pixel a corner).
fn pixels_of(w: usize, h: usize, n: impl Fn(usize, usize) -> Vec3) -> ObjectPixels {
    let mut px = ObjectPixels::empty(0, 0, w, h);
    for y in 0..h {
        for x in 0..w {
            px.rectified[y * w + x] = Some(n(x, y).normalize());
        }
    }
    px.report.pixels = w * h;
    px.report.corners = w * h;
    px
}

#[test]
fn maps_of_crowded_flat_faces_are_made_finer() {
    // 100 × 100 pixels: the footprint rule's 64-texel map, about 3.8° a texel.
    // Normals 0.03 apart per pixel in the gnomonic plane: ≥ 0.56° apart, above a quarter texel.
    let curved = |x: usize, y: usize| Vec3::new((x as f32 - 50.0) * 0.03, (y as f32 - 50.0) * 0.03, 1.0);
    assert_eq!(map_size_for_pixels(&pixels_of(100, 100, curved)), 64);
    // The same with a flat face of one normal on 10 % of the rows: 4× finer.
    let with_face = |x: usize, y: usize| if y < 10 { Vec3::new(0.3, 0.6, 1.0) } else { curved(x, y) };
    assert_eq!(map_size_for_pixels(&pixels_of(100, 100, with_face)), 256);
    // On 3 % of the rows (under CROWDED_SHARE): unchanged.
    let small_face = |x: usize, y: usize| if y < 3 { Vec3::new(0.3, 0.6, 1.0) } else { curved(x, y) };
    assert_eq!(map_size_for_pixels(&pixels_of(100, 100, small_face)), 64);
    // A flat object of 60 pixels (under 64 crowded pixels): unchanged.
    assert_eq!(map_size_for_pixels(&pixels_of(10, 6, |_, _| Vec3::Z)), 64);
    // Pixels that are not corners do not count, and sizes stop at 1024.
    let mut px = pixels_of(100, 100, with_face);
    px.rectified[..1000].iter_mut().for_each(|r| *r = None);
    assert_eq!(map_size_for_pixels(&px), 64);
    let plane = pixels_of(700, 600, |_, _| Vec3::Z);
    assert_eq!(map_size_for_footprint(plane.report.pixels), 512);
    assert_eq!(map_size_for_pixels(&plane), 1024);
}

/// An orthographic sphere of radius `radius` px reflecting `env`: its frame buffers.
pub(crate) fn sphere_frame(size: usize, radius: f32, env: impl Fn(Vec3) -> Vec3) -> (Vec<f32>, Vec<f32>) {
    let mut normal = vec![0.0f32; size * size * 3];
    let mut refl = vec![0.0f32; size * size * 3];
    let c = size as f32 * 0.5;
    for y in 0..size {
        for x in 0..size {
            let (u, v) = ((x as f32 + 0.5 - c) / radius, (c - y as f32 - 0.5) / radius);
            let d = 1.0 - u * u - v * v;
            if d <= 0.0 {
                continue;
            }
            let n = Vec3::new(u, v, d.sqrt());
            let r = reflect_view(n, Vec3::Z);
            let k = (y * size + x) * 3;
            normal[k..k + 3].copy_from_slice(&n.to_array());
            refl[k..k + 3].copy_from_slice(&env(r).to_array());
        }
    }
    (normal, refl)
}

#[test]
fn a_sphere_reconstructs_its_environment_where_it_reflects_it() {
    use crate::core::frame::ShadingInput;
    use crate::core::image::ImageView;
    let env = |r: Vec3| Vec3::new(0.5 + 0.3 * r.x, 0.4 + 0.2 * r.y * r.z, 0.3 + 0.25 * r.z);
    let size = 160;
    let (normal, refl) = sphere_frame(size, 70.0, env);
    let white = vec![1.0f32; size * size * 3];
    let nv = ImageView::packed("normal", &normal, size, size, 3).unwrap();
    let rv = ImageView::packed("reflection", &refl, size, size, 3).unwrap();
    let wv = ImageView::packed("colour", &white, size, size, 3).unwrap();
    let mut frame = FrameInputs::new(rv, ShadingInput::Total { shading: rv, color: None }, nv);
    frame.reflection = Some(ShadingInput::Split { light: rv, color: wv });
    let opts = PartialOptions::default();
    let px = gather_object(&frame, 0.0, &opts).unwrap().unwrap();
    let g = MapGeometry::new(64).unwrap();
    let m = partial_reconstruction(&px, g, &opts).unwrap();
    let rep = m.report;
    assert!(rep.quads > 10_000 && rep.known_texels > 0, "{rep:?}");
    let mut worst = 0.0f32;
    let mut front_known = 0;
    for k in 0..g.len() {
        if !m.known[k] {
            continue;
        }
        let (f, i, j) = g.texel(k);
        if f == Face::Front {
            front_known += 1;
        }
        let d = g.texel_direction(f, i, j);
        worst = worst.max((m.values.texels()[k] - env(d)).abs().max_element());
    }
    // The front face (reflections within 90° of z: normals within 45°) is fully covered.
    let front_owned = rep.owned_texels / 2;
    assert!(front_known as f64 > 0.99 * front_owned as f64, "{front_known} of {front_owned}");
    assert!(worst < 0.01, "worst {worst}");
}

#[test]
fn texel_bounds_hold_every_covered_texel_centre_on_both_faces() {
    // Small polygons at all distances from the rim of rectified directions (where the
    // back face's arcs bend the most): brute force over every owned texel of both faces
    // must find no covered centre outside the bounds.
    let g = MapGeometry::new(64).unwrap();
    let opts = PartialOptions::default();
    let mut checked = 0;
    for k in 0..400 {
        let (t, phi) = (k as f64 / 400.0, k as f64 * 2.399_963);
        // Polar angle of the rectified centre from 5° to 89.5°.
        let theta = (5.0 + 84.5 * t).to_radians();
        let c = DVec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
        let e1 = c.any_orthonormal_vector();
        let e2 = c.cross(e1);
        let size = 0.01 + 0.04 * ((k * 7 % 13) as f64 / 13.0);
        let corner = |a: f64, b: f64| (c + e1 * a * size + e2 * b * size).normalize().as_vec3();
        let rect =
            vec![Some(corner(-1.0, -0.8)), Some(corner(1.1, -1.0)), Some(corner(-0.9, 1.0)), Some(corner(1.0, 1.2))];
        let px = square((0, 0), rect, vec![Vec3::ONE; 4]);
        // Rectified normals lie in the front hemisphere (n'_z = (r_z + 1)/|r + z| ≥ 0).
        if px.rectified.iter().any(|n| n.unwrap().z <= 1e-3) {
            continue;
        }
        let Some(poly) = Polygon::new(&px, PolygonRef { x: 0, y: 0, omit: 4 }, &opts) else { continue };
        for face in Face::BOTH {
            let bounds = poly.texel_bounds(&g, face);
            for j in 0..g.size() {
                for i in 0..g.size() {
                    if !g.is_owned(i, j) {
                        continue;
                    }
                    let Some(p) = texel_rectified(&g, face, i, j) else { continue };
                    if poly.coordinates(p).is_some() {
                        checked += 1;
                        let (i0, j0, i1, j1) = bounds
                            .unwrap_or_else(|| panic!("polygon {k} covers {face:?} ({i}, {j}) but has no bounds"));
                        assert!(
                            (i0..=i1).contains(&i) && (j0..=j1).contains(&j),
                            "polygon {k}: {face:?} ({i}, {j}) outside {:?}",
                            (i0, j0, i1, j1)
                        );
                    }
                }
            }
        }
    }
    assert!(checked > 1000, "only {checked} covered texels checked");
}

/// Random small polygons (quads and triangles, at all distances from the rim of
/// rectified directions): the quick spans and hull test of the rasterizer must keep every
/// texel the exact tests accept, on both faces.
#[test]
fn quick_rejection_keeps_every_covered_texel() {
    let g = MapGeometry::new(64).unwrap();
    let mut rng = crate::core::test_rng::Rng(0x2545_f491_4f6c_dd1d);
    let mut rand = || 0.5 * (rng.next() + 1.0);
    let (mut checked, mut skipped_faces) = (0, 0);
    for k in 0..3000 {
        let theta = (1.0 + 88.9 * rand()).to_radians();
        let phi = std::f64::consts::TAU * rand();
        let c = DVec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
        let e1 = c.any_orthonormal_vector();
        let e2 = c.cross(e1);
        let size = 0.003 + 0.06 * rand() * rand();
        // Corners (0,0), (1,0), (1,1), (0,1) of a jittered square.
        let base = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
        let rect = base.map(|(a, b)| {
            let (ja, jb) = (rand() - 0.5, rand() - 0.5);
            (c + e1 * (a + ja) * size + e2 * (b + jb) * size).normalize().as_vec3()
        });
        if rect.iter().any(|n| n.z <= 1e-3) {
            continue;
        }
        let px = square((0, 0), vec![Some(rect[0]), Some(rect[1]), Some(rect[3]), Some(rect[2])], vec![Vec3::ONE; 4]);
        let omit = if k % 3 == 0 { (k / 3 % 4) as u8 } else { 4 };
        let Some(poly) = Polygon::new(&px, PolygonRef { x: 0, y: 0, omit }, &PartialOptions::default()) else {
            continue;
        };
        let grid = Grid::new(&g);
        let all: Vec<Corner> = px.rectified.iter().map(|&r| Corner::of(r, &grid)).collect();
        let corners: Vec<&Corner> = poly.corners[..poly.count].iter().map(|&i| &all[i]).collect();
        let spans = face_spans(&corners, &grid);
        let hull = Hull::new(&corners);
        for (face, span) in Face::BOTH.into_iter().zip(spans) {
            let exact = poly.texel_bounds(&g, face);
            let in_exact = |i: usize, j: usize| {
                exact.is_some_and(|(i0, j0, i1, j1)| (i0..=i1).contains(&i) && (j0..=j1).contains(&j))
            };
            for j in 0..g.size() {
                for i in 0..g.size() {
                    if !g.is_owned(i, j) || !in_exact(i, j) {
                        continue;
                    }
                    let Some(q) = texel_rectified(&g, face, i, j) else { continue };
                    if poly.coordinates(q).is_none() {
                        continue;
                    }
                    checked += 1;
                    match span {
                        Span::Empty => panic!("polygon {k}: {face:?} ({i}, {j}) covered, span empty"),
                        Span::Range(i0, j0, i1, j1) => assert!(
                            (i0..=i1).contains(&i) && (j0..=j1).contains(&j),
                            "polygon {k}: {face:?} ({i}, {j}) outside {:?}",
                            (i0, j0, i1, j1)
                        ),
                        Span::Exact => {}
                    }
                    let uv = g.uv(i, j);
                    let at = match face {
                        Face::Front => Vec2::new(i as f32, j as f32),
                        Face::Back => grid.texel(uv / uv.length_squared()),
                    };
                    assert!(!hull.excludes(at), "polygon {k}: {face:?} ({i}, {j}) excluded by the hull test");
                }
            }
            if span == Span::Empty {
                skipped_faces += 1;
            }
        }
    }
    assert!(checked > 2000 && skipped_faces > 100, "{checked} covered texels, {skipped_faces} faces skipped");
}

/// Random small quads and triangles (at all distances from the rim of rectified
/// directions) and directions in and around them: the f32 interpolation decides only
/// where the exact test agrees, within an eighth of its margin of the exact weights.
#[test]
fn quick_interpolation_agrees_with_the_exact_one() {
    let mut rng = crate::core::test_rng::Rng(0x9e37_79b9_7f4a_7c15);
    let mut rand = || 0.5 * (rng.next() + 1.0);
    let limits = FastLimits { cos_max: PartialOptions::default().max_polygon_angle.cos(), eta: 200.0 };
    let grid = Grid::new(&MapGeometry::new(64).unwrap());
    let (mut decided, mut undecided, mut inside, mut worst) = (0usize, 0usize, 0usize, 0.0f64);
    for k in 0..4000 {
        let theta = (1.0 + 88.9 * rand()).to_radians();
        let phi = std::f64::consts::TAU * rand();
        let c = DVec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
        let e1 = c.any_orthonormal_vector();
        let e2 = c.cross(e1);
        let size = 0.0003 + 0.02 * rand() * rand();
        let base = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
        let jitter = if k % 5 == 0 { 1.5 } else { 0.5 };
        let rect = base.map(|(a, b)| {
            let (ja, jb) = (jitter * (rand() - 0.5), jitter * (rand() - 0.5));
            let n = (c + e1 * (a + ja) * size + e2 * (b + jb) * size).normalize().as_vec3();
            n / n.length()
        });
        if rect.iter().any(|n| n.z <= 1e-3) {
            continue;
        }
        let px = square(
            (100, 200),
            vec![Some(rect[0]), Some(rect[1]), Some(rect[3]), Some(rect[2])],
            vec![Vec3::new(0.2, 1.0, 3.0), Vec3::new(0.3, 0.8, 2.5), Vec3::ONE, Vec3::ZERO],
        );
        let omit = if k % 3 == 0 { (k / 3 % 4) as u8 } else { 4 };
        let p = PolygonRef { x: 0, y: 0, omit };
        let Some(exact) = Polygon::new(&px, p, &PartialOptions::default()) else { continue };
        let all: Vec<Corner> = px.rectified.iter().map(|&r| Corner::of(r, &grid)).collect();
        let (corners, count) = corner_indices(&px, p);
        let cs: Vec<&Corner> = corners[..count].iter().map(|&i| &all[i]).collect();
        let mut offsets = [Vec2::ZERO; 4];
        let mut m = 0;
        for (kk, (dx, dy)) in CORNERS.iter().enumerate() {
            if kk as u8 != omit {
                offsets[m] = Vec2::new(*dx as f32, *dy as f32);
                m += 1;
            }
        }
        let Some(quick) = FastPolygon::new(&px, p, &cs, &corners, &offsets, &limits) else { continue };
        for _ in 0..40 {
            // A direction in the polygon's neighbourhood, on the front (z = 1) or back
            // (z = |g|²) form of its texel.
            let (a, b) = (3.0 * (rand() - 0.5), 3.0 * (rand() - 0.5));
            let d = (c + e1 * a * size + e2 * b * size).normalize();
            let g = (d.x / d.z, d.y / d.z);
            let dir = if rand() < 0.5 {
                Vec3::new(g.0 as f32, g.1 as f32, 1.0)
            } else {
                let r2 = g.0 * g.0 + g.1 * g.1;
                let (u, v) = ((g.0 / r2) as f32, (g.1 / r2) as f32);
                Vec3::new(u, v, u * u + v * v)
            };
            let want = exact.coordinates(dir.as_dvec3().normalize());
            match quick.coordinates(dir) {
                Fast::Undecided => undecided += 1,
                Fast::Outside => {
                    decided += 1;
                    assert!(want.is_none(), "polygon {k}: {dir} rejected, exact {want:?}");
                }
                Fast::Inside(l) => {
                    decided += 1;
                    inside += 1;
                    let want = want.unwrap_or_else(|| panic!("polygon {k}: {dir} accepted, exact rejects"));
                    for (x, y) in l.iter().zip(want) {
                        worst = worst.max((*x as f64 - y).abs() / quick.margin as f64);
                    }
                    let (value, pos) = quick.blend(&l);
                    let (v64, p64) = exact.blend(&px, &want);
                    assert!((value.as_dvec3() - v64).abs().max_element() < 4.0 * quick.margin as f64 / 8.0 + 1e-6);
                    assert!((pos.as_dvec2() - p64).abs().max_element() < 2.0 * quick.margin as f64 / 8.0 + 1e-4);
                }
            }
        }
    }
    assert!(worst <= 0.125, "weights off by {worst} of the margin");
    assert!(decided > 50_000 && inside > 10_000 && undecided * 10 < decided, "{decided} {inside} {undecided}");
    println!("decided {decided}, inside {inside}, undecided {undecided}, worst {worst} of the margin");
}

/// A bumpy object with a crease and a depth step, so that it has triangles at patch
/// borders, folds of the reflection and texels on both faces.
fn bumpy_object(width: usize, height: usize) -> ObjectPixels {
    let n = width * height;
    let mut px = ObjectPixels {
        x0: 3,
        y0: 5,
        width,
        height,
        rectified: vec![None; n],
        normal: vec![Vec3::ZERO; n],
        value: vec![Vec3::ZERO; n],
        depth: vec![1.0; n],
        report: PartialReport::default(),
    };
    for y in 0..height {
        for x in 0..width {
            let k = y * width + x;
            let (u, v) = (x as f32 / width as f32 * 2.0 - 1.0, y as f32 / height as f32 * 2.0 - 1.0);
            if (x * 7 + y * 13) % 97 == 0 {
                continue;
            }
            let crease = if u > 0.2 { 0.6 } else { 0.0 };
            let nrm = Vec3::new(1.6 * u + crease + 0.3 * (9.0 * v).sin(), 1.4 * v, 0.35).normalize();
            let r = reflect_view(nrm, Vec3::Z);
            let rz = r + Vec3::Z;
            if rz.length() < SILHOUETTE_EPSILON {
                continue;
            }
            px.rectified[k] = Some(rz / rz.length());
            px.normal[k] = nrm;
            px.value[k] = Vec3::new(0.5 + r.x, 1.0 + 0.3 * r.y, 2.0 + r.z * r.x);
            px.depth[k] = if v > 0.5 { 1.3 } else { 1.0 };
        }
    }
    px
}

#[test]
fn the_map_matches_the_straightforward_reconstruction() {
    use super::super::partial_reference::reference_reconstruction;
    use crate::core::frame::ShadingInput;
    use crate::core::image::ImageView;
    let env = |r: Vec3| Vec3::new(0.5 + 0.3 * r.x, 0.4 + 0.2 * r.y * r.z, 0.3 + 0.25 * r.z);
    let size = 120;
    let (normal, refl) = sphere_frame(size, 55.0, env);
    let nv = ImageView::packed("normal", &normal, size, size, 3).unwrap();
    let rv = ImageView::packed("reflection", &refl, size, size, 3).unwrap();
    let mut frame = FrameInputs::new(rv, ShadingInput::Total { shading: rv, color: None }, nv);
    frame.reflection = Some(ShadingInput::Total { shading: rv, color: None });
    let sphere = gather_object(&frame, 0.0, &PartialOptions::default()).unwrap().unwrap();
    let bumpy = bumpy_object(90, 70);
    let opts = PartialOptions::default();
    let large = PartialOptions { eta: 3000.0, max_polygon_angle: 0.5, ..PartialOptions::default() };
    for (name, px, opts) in [("sphere", &sphere, &opts), ("bumpy", &bumpy, &opts), ("bumpy, η 3000", &bumpy, &large)] {
        for size in [16, 64] {
            let g = MapGeometry::new(size).unwrap();
            let new = partial_reconstruction(px, g, opts).unwrap();
            let reference = reference_reconstruction(px, g, opts).unwrap();
            assert_eq!(new.report, reference.report, "{name} at {size}");
            assert_eq!(new.known, reference.known, "{name} at {size}");
            assert!(new.report.triangles > 0 || name == "sphere", "{name}: {:?}", new.report);
            // Texels the f32 interpolation decides take weights off by the f32 rounding
            // of the texel's place in the polygon, at most ≈ 1.7e-7 / width
            // (`quick_interpolation_agrees_with_the_exact_one`); these objects' polygons
            // are wider than 2e-3 rad, so the weights are within 1e-4 and a value within
            // 1e-4 of the largest difference between two connected pixels' values,
            // a position within 2e-4 px (corners are at most √2 px apart), besides the
            // final f32 rounding.
            let mut spread = 0.0f32;
            for y in 0..px.height - 1 {
                for x in 0..px.width - 1 {
                    let k = y * px.width + x;
                    for m in [k + 1, k + px.width, k + px.width + 1] {
                        if px.rectified[k].is_some() && px.rectified[m].is_some() {
                            spread = spread.max((px.value[k] - px.value[m]).abs().max_element());
                        }
                    }
                }
            }
            let (mut worst_value, mut worst_pos) = (0.0f32, 0.0f32);
            for k in 0..g.len() {
                let (a, b) = (new.values.texels()[k], reference.values.texels()[k]);
                let (p, q) = (new.positions.texels()[k], reference.positions.texels()[k]);
                let dv = (a - b).abs().max_element() - 2e-7 * b.abs().max_element().max(1.0);
                let dp = (p - q).abs().max_element() - 2e-7 * q.abs().max_element().max(1.0);
                worst_value = worst_value.max(dv / spread);
                worst_pos = worst_pos.max(dp);
                assert!(dv <= 1e-4 * spread, "{name} at {size}, {k}: {a} vs {b}");
                assert!(dp <= 2e-4, "{name} at {size}, {k}: {p} vs {q}");
            }
            println!("{name} at {size}: value error ≤ {worst_value:e} of {spread}, position {worst_pos:e} px");
        }
    }
}

/// Every polygon rasterized one by one by [`rasterize`] (the scalar path), in pixel
/// order, as [`rasterize_rows`] did before its lanes.
fn rasterize_rows_one_by_one(r: &Raster, rows: std::ops::Range<usize>, opts: &PartialOptions) -> Chunk {
    let px = r.px;
    let s = Smoothness { px, cos_step: opts.max_normal_step.cos(), depth_step: opts.max_depth_step };
    let w = px.width;
    let mut chunk = Chunk { contributions: [Vec::new(), Vec::new()], quads: 0, triangles: 0, oversized: 0 };
    for y in rows {
        for x in 0..w - 1 {
            let idx = CORNERS.map(|(dx, dy)| (y + dy) * w + x + dx);
            let corners = idx.map(|k| Corner::of(px.rectified[k], &r.grid));
            let block = [&corners[0], &corners[1], &corners[2], &corners[3]];
            if idx.iter().filter(|&&k| px.rectified[k].is_some()).count() < 3 {
                continue;
            }
            let side = [0, 1, 2, 3].map(|k| s.connected(idx[k], idx[(k + 1) % 4]));
            if side.iter().all(|&b| b) {
                rasterize(r, PolygonRef { x: x as u32, y: y as u32, omit: 4 }, idx, &block, 4, &mut chunk);
                continue;
            }
            for omit in 0..4 {
                let (a, b, c) = ((omit + 1) % 4, (omit + 2) % 4, (omit + 3) % 4);
                if side[a] && side[b] && s.connected(idx[a], idx[c]) {
                    let p = PolygonRef { x: x as u32, y: y as u32, omit: omit as u8 };
                    rasterize(r, p, idx, &block, omit, &mut chunk);
                }
            }
        }
    }
    chunk
}

/// The lanes give, polygon by polygon and texel by texel, the bits of the scalar path:
/// the same texels (none dropped, none added), values and positions, on objects whose
/// polygons span from a fraction of a texel to many texels on both faces.
#[test]
fn the_lanes_give_the_scalar_contributions() {
    let env = |r: Vec3| Vec3::new(0.5 + 0.3 * r.x, 0.4 + 0.2 * r.y * r.z, 0.3 + 0.25 * r.z);
    let (normal, refl) = sphere_frame(150, 70.0, env);
    let sphere = {
        use crate::core::frame::ShadingInput;
        use crate::core::image::ImageView;
        let nv = ImageView::packed("normal", &normal, 150, 150, 3).unwrap();
        let rv = ImageView::packed("reflection", &refl, 150, 150, 3).unwrap();
        let mut frame = FrameInputs::new(rv, ShadingInput::Total { shading: rv, color: None }, nv);
        frame.reflection = Some(ShadingInput::Total { shading: rv, color: None });
        gather_object(&frame, 0.0, &PartialOptions::default()).unwrap().unwrap()
    };
    let bumpy = bumpy_object(120, 90);
    let opts = PartialOptions::default();
    let (mut compared, mut polygons) = (0, 0);
    for (name, px) in [("sphere", &sphere), ("bumpy", &bumpy)] {
        for size in [16, 64, 256, 1024] {
            let geometry = MapGeometry::new(size).unwrap();
            let raster = Raster {
                px,
                geometry,
                grid: Grid::new(&geometry),
                cos_max: opts.max_polygon_angle.cos(),
                limits: SizeLimits::new(&opts),
                fast_limits: FastLimits { cos_max: opts.max_polygon_angle.cos(), eta: opts.eta },
            };
            for start in (0..px.height - 1).step_by(CHUNK_ROWS) {
                let rows = start..(start + CHUNK_ROWS).min(px.height - 1);
                let lanes = rasterize_rows(&raster, rows.clone(), &opts);
                let scalar = rasterize_rows_one_by_one(&raster, rows, &opts);
                let counts = |c: &Chunk| (c.quads, c.triangles, c.oversized);
                assert_eq!(counts(&lanes), counts(&scalar), "{name} at {size}, rows from {start}");
                polygons += scalar.quads + scalar.triangles;
                for f in 0..2 {
                    let (a, b) = (&lanes.contributions[f], &scalar.contributions[f]);
                    assert_eq!(a.len(), b.len(), "{name} at {size}, rows from {start}, face {f}");
                    for (a, b) in a.iter().zip(b) {
                        let key = |c: &Contribution| (c.texel, c.polygon.x, c.polygon.y, c.polygon.omit);
                        let bits = |c: &Contribution| {
                            (c.value.to_array().map(f32::to_bits), c.pos.to_array().map(f32::to_bits))
                        };
                        assert_eq!(key(a), key(b), "{name} at {size}");
                        assert_eq!(bits(a), bits(b), "{name} at {size}, texel {}", a.texel);
                        compared += 1;
                    }
                }
            }
        }
    }
    assert!(compared > 50_000 && polygons > 50_000, "{compared} contributions of {polygons} polygons");
}

#[test]
fn the_map_is_the_same_whatever_the_thread_count() {
    let px = bumpy_object(150, 110);
    let g = MapGeometry::new(64).unwrap();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let m = pool.install(|| partial_reconstruction(&px, g, &PartialOptions::default()).unwrap());
        let v: Vec<u32> = m.values.texels().iter().flat_map(|v| v.to_array()).map(f32::to_bits).collect();
        let p: Vec<u32> = m.positions.texels().iter().flat_map(|v| v.to_array()).map(f32::to_bits).collect();
        (v, p, m.known, m.report)
    };
    let one = run(1);
    assert!(one.3.known_texels > 1000, "{:?}", one.3);
    assert!(one == run(2) && one == run(3));
}
