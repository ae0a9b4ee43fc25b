//! End-to-end tests of the `shapecomp` binary on synthetic multilayer EXRs.
//!
//! The scene: two spheres seen by an orthographic camera (camera-space normals, no
//! antialiasing), ids 1 and 2, lit by a known order-2 SH environment per object, with
//! Cycles-style split passes (DiffDir + DiffInd = light, DiffCol = albedo), a glossy term and
//! a grey background. Bumping sphere 1's normals and re-evaluating the same environment gives
//! the ground truth of the edit, so reconstruct + recomposite can be checked against it.

use crate::sample_run::{bin, run, tmp};
use shapecomp::core::sh::ShRgb;
use shapecomp::io::exr::{write_channels, ChannelSet, Precision, SampleKind};
use std::path::{Path, PathBuf};
use std::process::Output;

const W: usize = 50;
const H: usize = 40;

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn ok(args: &[&str]) -> Output {
    let o = run(args);
    assert!(o.status.success(), "shapecomp {args:?} failed:\n{}\n{}", stdout(&o), stderr(&o));
    o
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// How the passes are named.
#[derive(Clone, Copy, PartialEq)]
enum Naming {
    /// `ViewLayer.DiffDir.R`
    Prefixed,
    /// `DiffDir.R`
    Bare,
    /// `ViewLayer.Diffuse Direct.R`
    Long,
    /// Arnold-style totals: `diffuse`, `diffuse_albedo`, `specular`, `N`, `ID`, `RGBA`.
    ArnoldTotals,
}

/// The analytic scene. `gain` scales the lighting (frames of a sequence differ by it).
struct Scene {
    gain: f32,
    ids: [f32; 2],
}

impl Default for Scene {
    fn default() -> Self {
        Scene { gain: 1.0, ids: [1.0, 2.0] }
    }
}

struct Pixel {
    id: f32,
    n: [f32; 3],
}

impl Scene {
    fn light(&self, k: usize) -> ShRgb {
        let mut c = vec![[0.0f32; 3]; 9];
        c[0] = [1.6, 1.3, 1.1];
        c[1] = [0.3, 0.2, 0.25];
        c[2] = [0.6, 0.5, 0.4];
        c[3] = [0.25, -0.1, 0.05];
        c[4] = [0.05, 0.02, 0.0];
        c[6] = [-0.1, -0.05, -0.08];
        c[8] = [0.04, 0.03, 0.02];
        if k == 1 {
            c[3] = [-0.3, -0.2, -0.1];
        }
        for v in &mut c {
            for x in v.iter_mut() {
                *x *= self.gain;
            }
        }
        ShRgb::from_coeffs(2, c).unwrap()
    }

    fn albedo(k: usize) -> [f32; 3] {
        [[0.8, 0.5, 0.3], [0.2, 0.6, 0.9]][k]
    }

    /// Object index (0 or 1) and geometry of pixel (x, y), if it is on a sphere.
    fn pixel(&self, x: usize, y: usize, bumped: bool) -> Option<(usize, Pixel)> {
        let spheres = [(14.0f32, 20.0f32, 11.0f32), (36.0, 20.0, 10.0)];
        for (k, (cx, cy, r)) in spheres.iter().enumerate() {
            let dx = (x as f32 + 0.5 - cx) / r;
            let dy = -(y as f32 + 0.5 - cy) / r;
            let d2 = dx * dx + dy * dy;
            if d2 < 0.95 {
                let mut n = [dx, dy, (1.0 - d2).sqrt()];
                if bumped && k == 0 {
                    let b = 0.35;
                    n[0] += b * (x as f32 * 0.9).sin();
                    n[1] += b * (y as f32 * 0.7).cos();
                    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                    n = [n[0] / l, n[1] / l, n[2] / l];
                }
                return Some((k, Pixel { id: self.ids[k], n }));
            }
        }
        None
    }

    /// The frame's channels under a naming; `bumped` renders with sphere 1's bumped normals.
    /// `extra_bumped_layer` adds the bumped normals as layer `Bumped` too.
    fn channels(&self, naming: Naming, bumped: bool, extra_bumped_layer: bool) -> ChannelSet {
        let mut planes: Vec<(String, Vec<f32>)> = Vec::new();
        let mut add = |name: String, f: &dyn Fn(usize, usize) -> f32| {
            let mut v = vec![0.0; W * H];
            for y in 0..H {
                for x in 0..W {
                    v[y * W + x] = f(x, y);
                }
            }
            planes.push((name, v));
        };
        let (pre, dd, di, dc, gd, gi, gc, nn, id, comb) = match naming {
            Naming::Prefixed => (
                "ViewLayer.",
                "DiffDir",
                "DiffInd",
                "DiffCol",
                "GlossDir",
                "GlossInd",
                "GlossCol",
                "Normal",
                "IndexOB",
                "Combined",
            ),
            Naming::Bare => (
                "", "DiffDir", "DiffInd", "DiffCol", "GlossDir", "GlossInd", "GlossCol", "Normal", "IndexOB",
                "Combined",
            ),
            Naming::Long => (
                "ViewLayer.",
                "Diffuse Direct",
                "Diffuse Indirect",
                "Diffuse Color",
                "Glossy Direct",
                "Glossy Indirect",
                "Glossy Color",
                "Normal",
                "Object Index",
                "Combined",
            ),
            Naming::ArnoldTotals => ("", "", "", "diffuse_albedo", "", "", "", "N", "ID", "RGBA"),
        };
        let rgb = ["R", "G", "B"];
        // A bumped pixel keeps the share of its light from above the rendered surface,
        // (1 + n·ñ)/2 = 1 − |ñ − n|²/4 (the bump shadowing of the library's defaults; exact
        // for a uniform environment).
        let light = |x: usize, y: usize, c: usize| -> f32 {
            self.pixel(x, y, bumped).map_or(0.0, |(k, p)| {
                let m = glam::Vec3::from_array(p.n);
                let n = self.pixel(x, y, false).map_or(m, |(_, q)| glam::Vec3::from_array(q.n));
                (1.0 - 0.25 * (m - n).length_squared()) * self.light(k).eval(m)[c]
            })
        };
        let albedo = |x: usize, y: usize, c: usize| self.pixel(x, y, false).map_or(0.0, |(k, _)| Scene::albedo(k)[c]);
        let gloss = |x: usize, y: usize, c: usize| self.pixel(x, y, false).map_or(0.0, |_| 0.05 + 0.01 * c as f32);
        let gloss_col = 0.5f32;
        let background = |x: usize, y: usize| if self.pixel(x, y, false).is_none() { 0.2 } else { 0.0 };
        let beauty = |x: usize, y: usize, c: usize| {
            light(x, y, c) * albedo(x, y, c) + gloss(x, y, c) * gloss_col + background(x, y)
        };
        if naming == Naming::ArnoldTotals {
            for (c, ch) in rgb.iter().enumerate() {
                add(format!("diffuse.{ch}"), &|x, y| light(x, y, c) * albedo(x, y, c));
                add(format!("diffuse_albedo.{ch}"), &|x, y| albedo(x, y, c));
                add(format!("specular.{ch}"), &|x, y| gloss(x, y, c) * gloss_col);
            }
        } else {
            for (c, ch) in rgb.iter().enumerate() {
                // Direct + indirect split 70/30 (their sum is the light up to rounding).
                add(format!("{pre}{dd}.{ch}"), &|x, y| 0.7 * light(x, y, c));
                add(format!("{pre}{di}.{ch}"), &|x, y| light(x, y, c) - 0.7 * light(x, y, c));
                add(format!("{pre}{dc}.{ch}"), &|x, y| albedo(x, y, c));
                add(format!("{pre}{gd}.{ch}"), &|x, y| gloss(x, y, c));
                add(format!("{pre}{gi}.{ch}"), &|_, _| 0.0);
                add(format!("{pre}{gc}.{ch}"), &|_, _| gloss_col);
            }
        }
        for (c, ch) in rgb.iter().enumerate() {
            // The beauty from the same sums the library forms (light = direct + indirect).
            add(format!("{pre}{comb}.{ch}"), &|x, y| beauty(x, y, c));
        }
        add(format!("{pre}{comb}.A"), &|_, _| 1.0);
        for (c, ch) in ["X", "Y", "Z"].iter().enumerate() {
            add(format!("{pre}{nn}.{ch}"), &|x, y| self.pixel(x, y, bumped).map_or(0.0, |(_, p)| p.n[c]));
            if extra_bumped_layer {
                add(format!("{pre}Bumped.{ch}"), &|x, y| self.pixel(x, y, true).map_or(0.0, |(_, p)| p.n[c]));
            }
        }
        add(format!("{pre}{id}.X"), &|x, y| self.pixel(x, y, false).map_or(0.0, |(_, p)| p.id));
        let mut set = ChannelSet::new(W, H, "synthetic");
        for (name, v) in planes {
            set.insert(name, v, SampleKind::Float).unwrap();
        }
        set
    }

    fn write(&self, path: &Path, naming: Naming, bumped: bool) {
        write_channels(path, &self.channels(naming, bumped, false), Precision::Float).unwrap();
    }

    /// The beauty of the bumped render, computed from the analytic light (RGB per pixel).
    fn truth(&self) -> Vec<[f32; 3]> {
        let set = self.channels(Naming::Bare, true, false);
        (0..W * H)
            .map(|i| [0, 1, 2].map(|c| set.get(["Combined.R", "Combined.G", "Combined.B"][c]).unwrap()[i]))
            .collect()
    }

    fn edited(&self) -> Vec<bool> {
        (0..W * H)
            .map(|i| {
                let (x, y) = (i % W, i / W);
                matches!(self.pixel(x, y, false), Some((0, _)))
            })
            .collect()
    }
}

fn read_rgba(path: &Path) -> ChannelSet {
    ChannelSet::read(path).unwrap()
}

/// Whether two files hold the same channels with the same bits.
fn same_pixels(a: &ChannelSet, b: &ChannelSet) -> bool {
    let bits = |s: &ChannelSet| {
        s.names()
            .map(|n| (n.to_string(), s.get(n).unwrap().iter().map(|v| v.to_bits()).collect::<Vec<_>>()))
            .collect::<Vec<_>>()
    };
    bits(a) == bits(b)
}

fn max_err_on(out: &ChannelSet, truth: &[[f32; 3]], mask: &[bool]) -> f32 {
    let mut e = 0.0f32;
    for (c, ch) in ["R", "G", "B"].iter().enumerate() {
        let p = out.get(ch).unwrap();
        for i in 0..W * H {
            if mask[i] {
                e = e.max((p[i] - truth[i][c]).abs());
            }
        }
    }
    e
}

/// Writes passes.exr and bumped.exr of the default scene into `dir`.
fn scene_files(dir: &Path, naming: Naming) -> (PathBuf, PathBuf) {
    let scene = Scene::default();
    let (p, b) = (dir.join("passes.exr"), dir.join("bumped.exr"));
    scene.write(&p, naming, false);
    scene.write(&b, naming, true);
    (p, b)
}

#[test]
fn info_lists_channels_and_the_preset_for_every_naming() {
    let d = tmp("info");
    for (naming, normal, dd) in [
        (Naming::Prefixed, "ViewLayer.Normal", "ViewLayer.DiffDir.{R,G,B}"),
        (Naming::Bare, "Normal", "DiffDir.{R,G,B}"),
        (Naming::Long, "ViewLayer.Normal", "ViewLayer.Diffuse Direct.{R,G,B}"),
    ] {
        let p = d.join("f.exr");
        Scene::default().write(&p, naming, false);
        let o = ok(&["info", s(&p)]);
        let out = stdout(&o);
        assert!(out.contains(&format!("{}: {W}x{H}", s(&p))), "{out}");
        assert!(out.contains("preset: blender (detected"), "{out}");
        assert!(out.contains(&format!("{normal}  ")) || out.contains(&format!("{normal} ")), "{out}");
        assert!(out.contains(&format!("diffuse_direct        {dd}")), "{out}");
        assert!(out.contains("X,Y,Z"), "{out}");
        assert!(out.contains("usable: yes") && out.contains("diffuse: split"), "{out}");
        // No AO / reflection occlusion in these files: listed as missing.
        assert!(out.contains("missing:") && out.contains("reflection_occlusion") && out.contains("ReflOcc"), "{out}");
    }
    let p = d.join("arnold.exr");
    Scene::default().write(&p, Naming::ArnoldTotals, false);
    let out = stdout(&ok(&["info", s(&p)]));
    assert!(out.contains("preset: arnold") && out.contains("diffuse: total (divided by colour)"), "{out}");
}

#[test]
fn reconstruct_and_recomposite_reproduce_the_analytic_edit() {
    let d = tmp("roundtrip");
    let (p, b) = scene_files(&d, Naming::Prefixed);
    let env = d.join("env.exr");
    // The object (368 pixels) has fewer pixels than this threshold of a reflection map.
    let out =
        stdout(&ok(&["reconstruct", s(&p), "--modified", s(&b), "--min-reflection-pixels", "400", "-o", s(&env)]));
    assert!(out.contains("reflection: unchanged (too small for a map:"), "{out}");
    let o = ok(&["reconstruct", s(&p), "--modified", s(&b), "--min-reflection-pixels", "0", "-o", s(&env)]);
    let out = stdout(&o);
    assert!(out.contains("id 1:") && !out.contains("id 2:"), "only the edited id is reconstructed:\n{out}");
    // The gloss of this scene is uniform: its reflection map is reconstructed (and flat).
    assert!(out.contains("reflection:") && out.contains("% of directions covered"), "{out}");
    assert!(out.contains("masks:") && out.contains("without surface"), "{out}");
    assert!(stderr(&o).contains("no camera given"), "{}", stderr(&o));

    let out_exr = d.join("out.exr");
    let png = d.join("out.png");
    let o = ok(&[
        "recomposite",
        s(&p),
        "--modified",
        s(&b),
        "--environments",
        s(&env),
        "-o",
        s(&out_exr),
        "--preview",
        s(&png),
    ]);
    assert!(stdout(&o).contains("reshaded"), "{}", stdout(&o));
    assert!(png.exists());
    let scene = Scene::default();
    let result = read_rgba(&out_exr);
    let truth = scene.truth();
    let edited = scene.edited();
    let err = max_err_on(&result, &truth, &edited);
    let before = read_rgba(&p);
    let before_err = {
        let mut e = 0.0f32;
        for (c, ch) in ["ViewLayer.Combined.R", "ViewLayer.Combined.G", "ViewLayer.Combined.B"].iter().enumerate() {
            for i in 0..W * H {
                if edited[i] {
                    e = e.max((before.get(ch).unwrap()[i] - truth[i][c]).abs());
                }
            }
        }
        e
    };
    assert!(before_err > 0.05, "the bump must change the image ({before_err})");
    assert!(err < 5e-3, "result vs analytic truth: {err} (before: {before_err})");
    // Unedited pixels come back as rendered, bit for bit.
    for (ch, src) in [("R", "ViewLayer.Combined.R"), ("G", "ViewLayer.Combined.G"), ("B", "ViewLayer.Combined.B")] {
        let (a, b) = (result.get(ch).unwrap(), before.get(src).unwrap());
        for i in 0..W * H {
            if !edited[i] {
                assert_eq!(a[i].to_bits(), b[i].to_bits(), "pixel {i} channel {ch}");
            }
        }
    }
    assert!(result.get("A").unwrap().iter().all(|a| *a == 1.0));

    // Without --environments the edited ids are reconstructed on the fly: same bytes.
    let out2 = d.join("out2.exr");
    ok(&["recomposite", s(&p), "--modified", s(&b), "--min-reflection-pixels", "0", "-o", s(&out2)]);
    assert!(same_pixels(&read_rgba(&out2), &result));
}

#[test]
fn identity_unedited_normals_give_the_beauty_bit_for_bit() {
    let d = tmp("identity");
    let (p, _) = scene_files(&d, Naming::Long);
    let env = d.join("env.exr");
    let o = ok(&["reconstruct", s(&p), "--all-ids", "-o", s(&env)]);
    assert!(stdout(&o).contains("id 1:") && stdout(&o).contains("id 2:"), "{}", stdout(&o));
    let out = d.join("out.exr");
    // Every object pixel goes through the recompositing arithmetic (ids 1 and 2 have
    // environments) with modified normals = the normals.
    let o = ok(&["recomposite", s(&p), "--environments", s(&env), "--modified-layer", "Normal", "-o", s(&out)]);
    assert!(stdout(&o).contains(", 0 reshaded"), "{}", stdout(&o));
    assert!(!stdout(&o).contains("recomposited 0 pixels"), "{}", stdout(&o));
    let result = read_rgba(&out);
    let src = read_rgba(&p);
    for c in ["R", "G", "B", "A"] {
        let a = result.get(c).unwrap();
        let b = src.get(&format!("ViewLayer.Combined.{c}")).unwrap();
        assert!(a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()), "channel {c} differs");
        assert_eq!(result.kind(c), Some(SampleKind::Float));
    }
}

#[test]
fn missing_channel_error_names_it_and_lists_the_layers() {
    let d = tmp("missing");
    let scene = Scene::default();
    let mut set = scene.channels(Naming::Prefixed, false, false);
    let mut without = ChannelSet::new(W, H, "x");
    for name in set.names().map(str::to_string).collect::<Vec<_>>() {
        if !name.contains("Normal") {
            without.insert(name.clone(), set.get(&name).unwrap().to_vec(), SampleKind::Float).unwrap();
        }
    }
    set = without;
    let p = d.join("nonormal.exr");
    write_channels(&p, &set, Precision::Float).unwrap();
    let o = run(&["reconstruct", s(&p), "-o", s(&d.join("env.exr"))]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("shapecomp: error:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    let line = lines[0];
    assert!(line.contains("'normal'") && line.contains(s(&p)), "{line}");
    assert!(line.contains("looked for Normal"), "{line}");
    assert!(line.contains("ViewLayer.DiffDir (R,G,B)") && line.contains("ViewLayer.IndexOB (X)"), "{line}");
    assert!(line.contains("--map normal=LAYER"), "{line}");

    // A file that does not exist: exit 1 naming it.
    let o = run(&["info", s(&d.join("nope.exr"))]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("nope.exr"), "{}", stderr(&o));
}

#[test]
fn explicit_map_overrides_the_preset() {
    let d = tmp("map");
    let scene = Scene::default();
    let src = scene.channels(Naming::Prefixed, false, true);
    // Rename the normals to a custom layer and add a custom reflection-occlusion AOV.
    let mut set = ChannelSet::new(W, H, "x");
    for name in src.names() {
        let new = name.replace("ViewLayer.Normal.", "ViewLayer.MyN.");
        set.insert(new, src.get(name).unwrap().to_vec(), SampleKind::Float).unwrap();
    }
    set.insert("ViewLayer.MyAOV.X", vec![1.0; W * H], SampleKind::Float).unwrap();
    let p = d.join("custom.exr");
    write_channels(&p, &set, Precision::Float).unwrap();
    let env = d.join("env.exr");
    let o = run(&["reconstruct", s(&p), "--all-ids", "-o", s(&env)]);
    assert_eq!(o.status.code(), Some(1), "no normal pass without --map");
    assert!(stderr(&o).contains("ViewLayer.MyN (X,Y,Z)"), "{}", stderr(&o));

    let maps = ["--map", "normal=MyN", "--map", "reflection_occlusion=MyAOV.X"];
    let info = stdout(&ok(&[&["info", s(&p)][..], &maps[..]].concat()));
    assert!(info.contains("normal                ViewLayer.MyN.{X,Y,Z}  (--map)"), "{info}");
    assert!(info.contains("reflection_occlusion  ViewLayer.MyAOV.X  (--map)"), "{info}");
    assert!(info.contains("usable: yes"), "{info}");

    let out = d.join("out.exr");
    let o = ok(&[&["recomposite", s(&p), "--modified-layer", "Bumped", "-o", s(&out)][..], &maps[..]].concat());
    assert!(stdout(&o).contains("id 1:"), "{}", stdout(&o));
    let err = max_err_on(&read_rgba(&out), &scene.truth(), &scene.edited());
    assert!(err < 5e-3, "{err}");

    // Channel lists work too, and a bad role is a usage error (exit 2).
    let o = ok(&["info", s(&p), "--map", "normal=MyN.X,MyN.Y,MyN.Z"]);
    assert!(stdout(&o).contains("ViewLayer.MyN.{X,Y,Z}"), "{}", stdout(&o));
    assert_eq!(run(&["info", s(&p), "--map", "nonsense=MyN"]).status.code(), Some(2));
}

#[test]
fn arnold_style_total_passes_recomposite() {
    let d = tmp("arnold");
    let scene = Scene::default();
    let (p, b) = (d.join("p.exr"), d.join("b.exr"));
    scene.write(&p, Naming::ArnoldTotals, false);
    scene.write(&b, Naming::ArnoldTotals, true);
    let out = d.join("out.exr");
    let o = ok(&["recomposite", s(&p), "--modified", s(&b), "-o", s(&out)]);
    assert!(stdout(&o).contains("diffuse: total (divided by colour)"), "{}", stdout(&o));
    let err = max_err_on(&read_rgba(&out), &scene.truth(), &scene.edited());
    assert!(err < 5e-3, "{err}");
}

#[test]
fn a_sequence_whose_passes_repeat_reconstructs_once() {
    // A held frame with an edit: frames 1 and 2 the same passes and bumped normals, frame 3
    // the same passes with their own normals (nothing edited, so other ids to reconstruct).
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sample");
    let d = tmp("held_passes");
    let (passes, bumped, camera) =
        (format!("{dir}/passes.exr"), format!("{dir}/bumped.exr"), format!("{dir}/camera.json"));
    for f in 1..=3 {
        std::fs::copy(&passes, d.join(format!("passes.{f:04}.exr"))).unwrap();
        std::fs::copy(if f < 3 { &bumped } else { &passes }, d.join(format!("bumped.{f:04}.exr"))).unwrap();
    }
    let (pp, bp, op) = (d.join("passes.####.exr"), d.join("bumped.####.exr"), d.join("out.####.exr"));
    let o = ok(&["recomposite", s(&pp), "--modified", s(&bp), "--camera", &camera, "-o", s(&op), "--frames", "1-3"]);
    let text = stdout(&o);
    let reused = "reconstruction of frame 1 reused: the passes and the ids to reconstruct are unchanged";
    // The report of frame n: from its "frame n: " line to the next frame's.
    let frame = |n: u32| {
        let start = text.find(&format!("frame {n}: ")).unwrap_or_else(|| panic!("no frame {n}: {text}"));
        let rest = &text[start..];
        rest.find(&format!("frame {}: ", n + 1)).map_or(rest, |e| &rest[..e])
    };
    assert!(!frame(1).contains("reused") && frame(1).contains("reconstructed: 2 id(s)"), "{}", frame(1));
    assert!(frame(2).contains(reused) && !frame(2).contains("reconstructed:"), "{text}");
    assert!(!frame(3).contains("reused"), "{text}");
    // The reused frame is the one reconstructed afresh, and both the single frame's run.
    let single = d.join("single.exr");
    ok(&["recomposite", &passes, "--modified", &bumped, "--camera", &camera, "-o", s(&single)]);
    let bytes = |p: &std::path::Path| std::fs::read(p).unwrap();
    assert_eq!(bytes(&d.join("out.0001.exr")), bytes(&single));
    assert_eq!(bytes(&d.join("out.0002.exr")), bytes(&single));
}

#[test]
fn frame_sequence_with_a_pattern() {
    let d = tmp("seq");
    let gains = [0.8f32, 1.0, 1.3];
    for (k, g) in gains.iter().enumerate() {
        let scene = Scene { gain: *g, ..Scene::default() };
        scene.write(&d.join(format!("passes.{:04}.exr", k + 1)), Naming::Bare, false);
        scene.write(&d.join(format!("bumped.{:04}.exr", k + 1)), Naming::Bare, true);
    }
    let (pp, bp, op) = (d.join("passes.####.exr"), d.join("bumped.%04d.exr"), d.join("out.####.exr"));
    let o = ok(&["recomposite", s(&pp), "--modified", s(&bp), "-o", s(&op), "--frames", "1-3"]);
    let text = stdout(&o);
    for f in 1..=3 {
        assert!(text.contains(&format!("frame {f}: ")), "{text}");
    }
    for (k, g) in gains.iter().enumerate() {
        let scene = Scene { gain: *g, ..Scene::default() };
        let out = read_rgba(&d.join(format!("out.{:04}.exr", k + 1)));
        let err = max_err_on(&out, &scene.truth(), &scene.edited());
        assert!(err < 5e-3, "frame {}: {err}", k + 1);
    }
    // Environments per frame, then recomposite from them with a step list.
    let ep = d.join("env.####.exr");
    ok(&["reconstruct", s(&pp), "--modified", s(&bp), "-o", s(&ep), "--frames", "1,3"]);
    assert!(d.join("env.0001.exr").exists() && d.join("env.0003.exr").exists() && !d.join("env.0002.exr").exists());

    // A missing frame is an error naming the file, or skipped on request.
    let o = run(&["recomposite", s(&pp), "--modified", s(&bp), "-o", s(&op), "--frames", "2-4"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("passes.0004.exr") && stderr(&o).contains("--skip-missing"), "{}", stderr(&o));
    let o = ok(&["recomposite", s(&pp), "--modified", s(&bp), "-o", s(&op), "--frames", "1-5x2", "--skip-missing"]);
    assert!(stderr(&o).contains("frame 5") && stderr(&o).contains("skipped"), "{}", stderr(&o));
    // A pattern without --frames, and several frames into one output, are refused.
    let o = run(&["reconstruct", s(&pp), "-o", s(&ep)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("give --frames"), "{}", stderr(&o));
    let o = run(&["recomposite", s(&pp), "--modified", s(&bp), "-o", s(&d.join("one.exr")), "--frames", "1-2"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("no frame pattern"), "{}", stderr(&o));
}

#[test]
fn environments_file_round_trips_ids_and_coefficients() {
    let d = tmp("envfile");
    // Ids that are not small integers must come back with the same bits.
    let scene = Scene { ids: [0.1, 7.25e-3], ..Scene::default() };
    let p = d.join("p.exr");
    scene.write(&p, Naming::Prefixed, false);
    let env = d.join("env.exr");
    ok(&["reconstruct", s(&p), "--all-ids", "--order", "3", "-o", s(&env)]);
    let envs = shapecomp::io::envfile::load(&env).unwrap();
    let mut want = scene.ids.to_vec();
    want.sort_by(f32::total_cmp);
    assert_eq!(
        envs.ids().iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        want.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
    assert!(envs.objects().iter().all(|o| o.diffuse.order() == 3 && o.stats.pixels > 100));
    // Re-saving gives an identical object set.
    let env2 = d.join("env2.exr");
    shapecomp::io::envfile::save(&env2, &envs).unwrap();
    assert_eq!(shapecomp::io::envfile::load(&env2).unwrap(), envs);
    // The recovered environment is the analytic one (an order-2 light fitted at order 3),
    // checked where the object has normals.
    let fitted = &envs.objects()[1].diffuse; // id 0.1 = sphere 1
    let truth = scene.light(0);
    let mut worst = 0.0f32;
    for y in 0..H {
        for x in 0..W {
            if let Some((0, px)) = scene.pixel(x, y, false) {
                let n = glam::Vec3::from_array(px.n);
                worst = worst.max((fitted.eval(n) - truth.eval(n)).abs().max_element());
            }
        }
    }
    assert!(worst < 1e-2, "fitted vs analytic environment: {worst}");
    // Selecting ids that are absent is reported.
    let o = ok(&["reconstruct", s(&p), "--ids", "0.1,42", "-o", s(&env)]);
    assert!(stdout(&o).contains("absent from the frame: 42"), "{}", stdout(&o));
}

#[test]
fn world_space_normals_with_a_camera_match_camera_space() {
    let d = tmp("camera");
    let scene = Scene::default();
    // Camera rotated 90° about world x: camera y = world z, camera z = world -y.
    let pose = [1.0f32, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, 3.0, 0.0, 0.0, 0.0, 1.0];
    let to_world = |n: [f32; 3]| [n[0], -n[2], n[1]];
    let mut files = Vec::new();
    for bumped in [false, true] {
        let mut set = scene.channels(Naming::Prefixed, bumped, false);
        let names = ["X", "Y", "Z"].map(|c| format!("ViewLayer.Normal.{c}"));
        let n: Vec<Vec<f32>> = names.iter().map(|c| set.get(c).unwrap().to_vec()).collect();
        let mut world = vec![vec![0.0f32; W * H]; 3];
        for i in 0..W * H {
            let w = to_world([n[0][i], n[1][i], n[2][i]]);
            for c in 0..3 {
                world[c][i] = w[c];
            }
        }
        for (name, plane) in names.iter().zip(world) {
            set.insert(name.clone(), plane, SampleKind::Float).unwrap();
        }
        let f = d.join(format!("world{}.exr", bumped as u8));
        write_channels(&f, &set, Precision::Float).unwrap();
        files.push(f);
    }
    let cam = d.join("cam.json");
    let flat: Vec<String> = pose.iter().map(|v| v.to_string()).collect();
    std::fs::write(
        &cam,
        format!(
            r#"{{"type":"orthographic","width":{W},"height":{H},"ortho_scale":2,"camera_to_world":[{}]}}"#,
            flat.join(",")
        ),
    )
    .unwrap();
    let out = d.join("out.exr");
    let o = ok(&["recomposite", s(&files[0]), "--modified", s(&files[1]), "--camera", s(&cam), "-o", s(&out)]);
    assert!(!stderr(&o).contains("no camera given"), "{}", stderr(&o));
    let err = max_err_on(&read_rgba(&out), &scene.truth(), &scene.edited());
    assert!(err < 5e-3, "--camera: {err}");
    // The same camera from flags.
    let joined = flat.join(",");
    let with_flags = |out: &Path, extra: &[&str]| {
        let mut args = vec!["recomposite", s(&files[0]), "--modified", s(&files[1])];
        args.extend(["--camera-type", "orthographic", "--ortho-scale", "2", "--camera-to-world", &joined]);
        args.extend(extra);
        ok(&[&args[..], &["-o", s(out)]].concat());
    };
    let out2 = d.join("out2.exr");
    with_flags(&out2, &[]);
    assert!(same_pixels(&read_rgba(&out2), &read_rgba(&out)));
    // Environments are stored in camera space: with the rotation they are the analytic
    // (camera-space) light; read as camera space, the world normals give a rotated one.
    let fit_error = |extra: &[&str]| {
        let env = d.join("env.exr");
        ok(&[&["reconstruct", s(&files[0]), "--all-ids", "--camera", s(&cam), "-o", s(&env)][..], extra].concat());
        let envs = shapecomp::io::envfile::load(&env).unwrap();
        let fitted = envs.get(1.0).unwrap().diffuse.clone();
        let truth = scene.light(0);
        let mut worst = 0.0f32;
        for y in 0..H {
            for x in 0..W {
                if let Some((0, px)) = scene.pixel(x, y, false) {
                    let n = glam::Vec3::from_array(px.n);
                    worst = worst.max((fitted.eval(n) - truth.eval(n)).abs().max_element());
                }
            }
        }
        worst
    };
    let right = fit_error(&[]);
    let wrong = fit_error(&["--normal-space", "camera"]);
    assert!(right < 1e-2 && wrong > 0.05, "world {right}, camera {wrong}");
    // World normals without a camera: a clear error.
    let o = run(&["reconstruct", s(&files[0]), "--normal-space", "world", "-o", s(&d.join("e.exr"))]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("need a camera"), "{}", stderr(&o));
}

#[test]
fn gains_gamma_and_half_output() {
    let d = tmp("options");
    let (p, b) = scene_files(&d, Naming::Bare);
    let out = d.join("half.exr");
    ok(&["recomposite", s(&p), "--modified", s(&b), "-o", s(&out), "--precision", "half"]);
    assert_eq!(read_rgba(&out).kind("R"), Some(SampleKind::Half));
    // kD = 0 removes the diffuse term on reconstructed ids: the pixel keeps only gloss.
    let out0 = d.join("kd0.exr");
    ok(&["recomposite", s(&p), "--modified", s(&b), "-o", s(&out0), "--kd", "0"]);
    let r = read_rgba(&out0);
    let scene = Scene::default();
    let i = (20 * W) + 14; // centre of sphere 1
    assert!(scene.edited()[i]);
    assert!((r.get("R").unwrap()[i] - 0.05 * 0.5).abs() < 1e-5, "{}", r.get("R").unwrap()[i]);
    let (outl, outg) = (d.join("linear.exr"), d.join("gamma.exr"));
    ok(&["recomposite", s(&p), "--modified", s(&b), "-o", s(&outl)]);
    ok(&["recomposite", s(&p), "--modified", s(&b), "-o", s(&outg), "--gamma", "2.2"]);
    let (lin, gam, src) = (read_rgba(&outl), read_rgba(&outg), read_rgba(&p));
    let (l, g) = (lin.get("R").unwrap()[i], gam.get("R").unwrap()[i]);
    assert!((g - l.powf(1.0 / 2.2)).abs() < 1e-3 && (g - l).abs() > 1e-2, "gamma {g} vs linear {l}");
    // Sphere 2 was not edited, so not reconstructed: as rendered in both forms.
    let j = (20 * W) + 36;
    assert_eq!(gam.get("G").unwrap()[j].to_bits(), src.get("Combined.G").unwrap()[j].to_bits());
    // Out-of-range parameters: exit 1 with the parameter named.
    let o = run(&["recomposite", s(&p), "--modified", s(&b), "-o", s(&outg), "--kd=-1"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("k_diffuse"), "{}", stderr(&o));
}

#[test]
fn usage_errors_exit_2() {
    assert_eq!(run(&[]).status.code(), Some(2));
    assert_eq!(run(&["reconstruct"]).status.code(), Some(2));
    assert_eq!(run(&["recomposite", "a.exr", "-o", "b.exr"]).status.code(), Some(2));
    assert_eq!(run(&["frobnicate"]).status.code(), Some(2));
    let help = stdout(&ok(&["--help"]));
    for cmd in ["info", "reconstruct", "recomposite", "demo"] {
        assert!(help.contains(cmd), "{help}");
    }
}

#[test]
fn demo_runs_on_a_sample_directory_and_on_the_embedded_sample() {
    let d = tmp("demo");
    let sample = d.join("sample");
    std::fs::create_dir_all(&sample).unwrap();
    scene_files(&sample, Naming::Long);
    std::fs::write(
        sample.join("camera.json"),
        format!(r#"{{"type":"orthographic","width":{W},"height":{H},"ortho_scale":2,"camera_to_world":[1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1]}}"#),
    )
    .unwrap();
    let out = d.join("out");
    let o = ok(&["demo", "--from", s(&sample), "--out", s(&out)]);
    let text = stdout(&o);
    for f in [
        "result.exr",
        "before.png",
        "after.png",
        "before_after.png",
        "ground_truth.png",
        "modified_normals.png",
        "environments.exr",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
        assert!(text.contains(f), "{text}");
    }
    // On the analytic scene the result is near the ground truth, far better than before.
    let grab = |label: &str| -> f64 {
        let line = text.lines().find(|l| l.contains(label)).unwrap_or_else(|| panic!("{label} in {text}"));
        line.split_whitespace().last().unwrap().parse().unwrap()
    };
    let (after, before) = (grab("result (shapecomp):"), grab("before (do nothing):"));
    assert!(after < 2e-3 && before > 0.01, "after {after}, before {before}");

    let out = d.join("embedded");
    let o = ok(&["demo", "--out", s(&out)]);
    assert!(stdout(&o).contains("embedded sample") && out.join("before_after.png").exists(), "{}", stdout(&o));
}

#[test]
fn occlusion_forms_reach_the_library_and_bad_shares_are_refused() {
    // The mirror scene of the ground-truth suite: a glossy torus reflecting itself and the
    // ground, with AO and reflection occlusion passes.
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/scenes/mirror");
    let (p, m, c) = (format!("{dir}/passes.exr"), format!("{dir}/bumped.exr"), format!("{dir}/camera.json"));
    let d = tmp("occlusion-forms");
    let render = |name: &str, extra: &[&str]| {
        let out = d.join(name);
        let mut args = vec!["recomposite", &p, "--modified", &m, "--camera", &c, "-o", s(&out)];
        args.extend_from_slice(extra);
        ok(&args);
        read_rgba(&out)
    };
    let default = render("default.exr", &[]);
    let explicit =
        render("explicit.exr", &["--reflection-occlusion", "residual-fit", "--diffuse-occlusion", "fit-visibility"]);
    assert!(same_pixels(&default, &explicit), "the defaults are residual-fit and fit-visibility");
    for (name, extra) in [
        ("residual.exr", &["--reflection-occlusion", "residual"][..]),
        ("blend.exr", &["--reflection-occlusion", "blend"][..]),
        ("ignore.exr", &["--reflection-occlusion", "ignore"][..]),
        ("ao.exr", &["--diffuse-occlusion", "ao"][..]),
        ("share.exr", &["--residual-share", "0.5"][..]),
        ("drop.exr", &["--min-reflection-visibility", "0.5"][..]),
    ] {
        assert!(!same_pixels(&default, &render(name, extra)), "{extra:?} changes nothing");
    }
    let o = run(&[
        "recomposite",
        &p,
        "--modified",
        &m,
        "--camera",
        &c,
        "--residual-share",
        "1.5",
        "-o",
        s(&d.join("x.exr")),
    ]);
    assert!(!o.status.success() && stderr(&o).contains("residual_share"), "{}", stderr(&o));
}

#[test]
fn more_edited_ids_than_max_ids_are_refused() {
    // The sample's edited objects are the sphere and the torus.
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sample");
    let (p, m, c) = (format!("{dir}/passes.exr"), format!("{dir}/bumped.exr"), format!("{dir}/camera.json"));
    let out = tmp("max-ids").join("out.exr");
    let o = run(&["recomposite", &p, "--modified", &m, "--camera", &c, "-o", s(&out), "--max-ids", "1"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("2 ids to reconstruct") && stderr(&o).contains("limit of 1"), "{}", stderr(&o));
    assert!(!out.exists(), "an output was written");
    ok(&["recomposite", &p, "--modified", &m, "--camera", &c, "-o", s(&out), "--max-ids", "2"]);
}

#[test]
fn a_closed_standard_output_neither_panics_nor_stops_the_command() {
    // `shapecomp … | head`: the reader goes away before the log is written.
    let sample = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sample");
    let d = tmp("closed-stdout");
    let out = d.join("env.exr");
    let mut child = bin()
        .args(["reconstruct", &format!("{sample}/passes.exr"), "--camera", &format!("{sample}/camera.json")])
        .args(["--modified", &format!("{sample}/bumped.exr"), "-o", s(&out)])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the binary runs");
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert!(o.status.success() && !err.contains("panicked"), "status {:?}, stderr:\n{err}", o.status);
    assert!(out.exists(), "the environments file was not written");
}

#[test]
fn recomposite_relights_the_sample_with_a_turned_tinted_rougher_lighting() {
    let sample = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sample");
    let d = tmp("relight");
    let (passes, camera) = (format!("{sample}/passes.exr"), format!("{sample}/camera.json"));
    let out = d.join("relit.exr");
    let o = ok(&[
        "recomposite",
        &passes,
        "--camera",
        &camera,
        "--ids",
        "1,3",
        "--turn-lighting",
        "30,0,0",
        "--rougher",
        "0.01",
        "--diffuse-tint",
        "1.2,1,0.8",
        "-o",
        s(&out),
    ]);
    assert!(stderr(&o).contains("relighting without modified normals"), "{}", stderr(&o));
    let relit = read_rgba(&out);
    let beauty = ChannelSet::read(Path::new(&passes)).unwrap();
    let ids = beauty.get("ViewLayer.Object Index.X").or_else(|| beauty.get("ViewLayer.IndexOB.X")).unwrap().to_vec();
    let (r, b) = (relit.get("R").unwrap(), beauty.get("ViewLayer.Combined.R").unwrap());
    let (mut changed, mut kept) = (0, true);
    for (k, &id) in ids.iter().enumerate() {
        if id == 1.0 || id == 3.0 {
            changed += usize::from(r[k] != b[k]);
        } else {
            kept &= r[k].to_bits() == b[k].to_bits();
        }
    }
    assert!(changed > 1000, "only {changed} pixels of ids 1 and 3 changed");
    assert!(kept, "pixels of other ids changed");
    // What relighting cannot do is refused, naming the flag.
    for (flags, needle) in [
        (vec!["--turn-lighting", "10,0"], "--turn-lighting takes 3"),
        (vec!["--rougher", "-1"], "rougher"),
        (vec!["--turn-lighting", "10,0,0", "--reflection-occlusion", "blend"], "residual"),
    ] {
        let mut args = vec!["recomposite", &passes, "--camera", &camera, "-o", s(&out)];
        args.extend(flags.iter().copied());
        let o = run(&args);
        assert!(!o.status.success() && stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    }
}

#[test]
fn passes_the_settings_do_not_read_are_not_decoded_and_change_nothing() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sample");
    let d = tmp("unread_passes");
    let (passes, bumped, camera) =
        (format!("{dir}/passes.exr"), format!("{dir}/bumped.exr"), format!("{dir}/camera.json"));
    // By default reconstruction reads the reflection occlusion (the objects share what they
    // reflect unoccluded); without the sharing nothing here reads it.
    let default = ["recomposite", passes.as_str(), "--modified", bumped.as_str(), "--camera", camera.as_str()];
    let printed = stdout(&ok(&[&default[..], &["-o", s(&d.join("default.exr"))]].concat()));
    assert!(printed.contains("not read: ao,") && !printed.contains("not read: ao, reflection occlusion"), "{printed}");
    let base = [&default[..], &["--no-shared-reflection"]].concat();
    let (skipped, read) = (d.join("skipped.exr"), d.join("read.exr"));
    let printed = stdout(&ok(&[&base[..], &["-o", s(&skipped)]].concat()));
    assert!(printed.contains("not read: ao, reflection occlusion"), "{printed}");
    // Mapped explicitly, the two passes are read: the same bytes.
    let explicit = ["--map", "ao=Ambient Occlusion", "--map", "reflection_occlusion=ReflOcc", "-o", s(&read)];
    let printed = stdout(&ok(&[&base[..], &explicit].concat()));
    assert!(printed.contains("optional passes: id, ao, reflection occlusion, alpha") && !printed.contains("not read"));
    assert_eq!(std::fs::read(&skipped).unwrap(), std::fs::read(&read).unwrap());
    // The forms that read them read them.
    let blend = ["--reflection-occlusion", "blend", "--diffuse-occlusion", "ao", "-o", s(&read)];
    let printed = stdout(&ok(&[&base[..], &blend].concat()));
    assert!(printed.contains("optional passes: id, ao, reflection occlusion, alpha"), "{printed}");
}

#[test]
fn the_depth_pass_is_not_decoded_when_the_environments_come_from_a_file() {
    // Only reconstruction reads the depth (its seams); a ground-truth scene has one.
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/scenes/small");
    let d = tmp("unread_depth");
    let (passes, bumped, camera) =
        (format!("{dir}/passes.exr"), format!("{dir}/bumped.exr"), format!("{dir}/camera.json"));
    let envs = d.join("envs.exr");
    ok(&["reconstruct", &passes, "--modified", &bumped, "--camera", &camera, "-o", s(&envs)]);
    let base = ["recomposite", passes.as_str(), "--modified", bumped.as_str(), "--camera", camera.as_str()];
    let base = [&base[..], &["--environments", s(&envs)]].concat();
    let (skipped, read) = (d.join("skipped.exr"), d.join("read.exr"));
    let printed = stdout(&ok(&[&base[..], &["-o", s(&skipped)]].concat()));
    assert!(printed.contains("not read: ao, reflection occlusion, depth"), "{printed}");
    let printed = stdout(&ok(&[&base[..], &["--map", "depth=Depth", "-o", s(&read)]].concat()));
    assert!(printed.contains("not read: ao, reflection occlusion,") && !printed.contains("depth,"), "{printed}");
    assert_eq!(std::fs::read(&skipped).unwrap(), std::fs::read(&read).unwrap());
}

#[test]
fn an_empty_camera_is_no_camera() {
    // Job templates pass every argument: `--camera ""` must mean what leaving it out does.
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sample");
    let d = tmp("empty_camera");
    let (passes, bumped) = (format!("{dir}/passes.exr"), format!("{dir}/bumped.exr"));
    let (a, b) = (d.join("empty.exr"), d.join("none.exr"));
    ok(&["recomposite", &passes, "--modified", &bumped, "--camera", "", "-o", s(&a)]);
    ok(&["recomposite", &passes, "--modified", &bumped, "-o", s(&b)]);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

#[test]
fn a_v_ray_file_s_normals_are_read_in_camera_space() {
    // The sample renamed as V-Ray names its render elements, its normals (and the bumped
    // ones) turned into camera space as VRayNormals holds them: recompositing it with the
    // camera reads them as camera space without --normal-space, and gives the Blender file's
    // result up to the rounding of the rotation.
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sample");
    let d = tmp("vray_space");
    let camera = format!("{dir}/camera.json");
    let cam = shapecomp::core::camera::Camera::from_json(&std::fs::read_to_string(&camera).unwrap()).unwrap();
    let to_camera = cam.world_to_camera();
    let src = ChannelSet::read(format!("{dir}/passes.exr")).unwrap();
    let bumped = ChannelSet::read(format!("{dir}/bumped.exr")).unwrap();
    let get = |set: &ChannelSet, n: &str| set.get(&format!("ViewLayer.{n}")).unwrap().to_vec();
    let camera_normals = |set: &ChannelSet| {
        let (x, y, z) = (get(set, "Normal.X"), get(set, "Normal.Y"), get(set, "Normal.Z"));
        let mut out = [Vec::new(), Vec::new(), Vec::new()];
        for i in 0..x.len() {
            let n = to_camera * glam::Vec3::new(x[i], y[i], z[i]);
            for (o, v) in out.iter_mut().zip(n.to_array()) {
                o.push(v);
            }
        }
        out
    };
    let mut vray = ChannelSet::new(src.width, src.height, "vray");
    let add = |v: &mut ChannelSet, name: &str, data: Vec<f32>| v.insert(name, data, SampleKind::Float).unwrap();
    for c in ["R", "G", "B", "A"] {
        add(&mut vray, c, get(&src, &format!("Combined.{c}")));
    }
    for (element, passes) in [
        ("VRayRawLighting", &["Diffuse Direct"][..]),
        ("VRayRawGlobalIllumination", &["Diffuse Indirect"]),
        ("VRayDiffuseFilter", &["Diffuse Color"]),
        ("VRayRawReflection", &["Glossy Direct", "Glossy Indirect"]),
        ("VRayReflectionFilter", &["Glossy Color"]),
    ] {
        for c in ["R", "G", "B"] {
            let mut sum = get(&src, &format!("{}.{c}", passes[0]));
            for p in &passes[1..] {
                sum.iter_mut().zip(get(&src, &format!("{p}.{c}"))).for_each(|(s, v)| *s += v);
            }
            add(&mut vray, &format!("{element}.{c}"), sum);
        }
    }
    for (c, data) in ["R", "G", "B"].into_iter().zip(camera_normals(&src)) {
        add(&mut vray, &format!("VRayNormals.{c}"), data);
    }
    add(&mut vray, "VRayRenderID.R", get(&src, "Object Index.X"));
    add(&mut vray, "VRayZDepth.R", get(&src, "Depth.Z"));
    let mut modified = ChannelSet::new(src.width, src.height, "vray bumped");
    for (c, data) in ["R", "G", "B"].into_iter().zip(camera_normals(&bumped)) {
        add(&mut modified, &format!("VRayNormals.{c}"), data);
    }
    let (vray_path, modified_path) = (d.join("vray.exr"), d.join("vray_bumped.exr"));
    write_channels(&vray_path, &vray, Precision::Float).unwrap();
    write_channels(&modified_path, &modified, Precision::Float).unwrap();

    let (from_vray, from_blender) = (d.join("from_vray.exr"), d.join("from_blender.exr"));
    let vray_run = ["recomposite", s(&vray_path), "--modified", s(&modified_path), "--camera", &camera, "--ids", "1,3"];
    let printed = stdout(&ok(&[&vray_run[..], &["-o", s(&from_vray)]].concat()));
    assert!(printed.contains("vray"), "{printed}");
    let (passes, bumped) = (format!("{dir}/passes.exr"), format!("{dir}/bumped.exr"));
    // The V-Ray file has no reflection occlusion pass, so nothing is shared between its
    // objects' maps: neither in the Blender file's run.
    ok(&[
        "recomposite",
        &passes,
        "--modified",
        &bumped,
        "--camera",
        &camera,
        "--ids",
        "1,3",
        "--no-shared-reflection",
        "-o",
        s(&from_blender),
    ]);
    let (a, b) = (read_rgba(&from_vray), read_rgba(&from_blender));
    let beauty = get(&src, "Combined.R");
    let (mut worst, mut changed) = (0.0f32, 0);
    for (i, (x, y)) in a.get("R").unwrap().iter().zip(b.get("R").unwrap()).enumerate() {
        worst = worst.max((x - y).abs() / (1.0 + y.abs()));
        changed += usize::from(*y != beauty[i]);
    }
    assert!(changed > 5000, "{changed} pixels reshaded");
    assert!(worst < 2e-3, "the V-Ray file's result differs from the Blender file's by {worst}");
    // Read as world space (what --normal-space world forces), the same file is far off.
    let forced = d.join("forced.exr");
    ok(&[&vray_run[..], &["--normal-space", "world", "-o", s(&forced)]].concat());
    let f = read_rgba(&forced);
    let off = f.get("R").unwrap().iter().zip(b.get("R").unwrap()).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
    assert!(off > 0.05, "world-space reading differs by only {off}");
}

/// The passes, bumped twin and camera of the sample's scene rendered by Blender with
/// Cryptomatte passes (tools/cryptomatte_sample.py).
fn cryptomatte_scene() -> (String, String, String) {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/cryptomatte");
    (format!("{dir}/passes.exr"), format!("{dir}/bumped.exr"), format!("{dir}/camera.json"))
}

#[test]
fn cryptomatte_edge_pixels_blend_their_objects_changes_by_coverage() {
    let d = tmp("coverage_blend");
    let (passes, bumped, camera) = cryptomatte_scene();
    let base = ["recomposite", passes.as_str(), "--modified", bumped.as_str(), "--camera", camera.as_str()];
    let (blend, plain) = (d.join("blend.exr"), d.join("plain.exr"));
    let mut args = base.to_vec();
    args.extend(["--cryptomatte", "CryptoObject", "-o", s(&blend)]);
    let printed = stdout(&ok(&args));
    assert!(printed.contains("mixed,") && printed.contains("blended by their objects' coverages"), "{printed}");
    let mut args = base.to_vec();
    args.extend(["--cryptomatte", "CryptoObject", "--no-coverage-blend", "-o", s(&plain)]);
    ok(&args);

    let src = ChannelSet::read(&passes).unwrap();
    let truth = ChannelSet::read(&bumped).unwrap();
    let coverage = src.get("ViewLayer.CryptoObject00.g").unwrap();
    let (n0, n1) = (src.get("ViewLayer.Normal.X").unwrap(), truth.get("ViewLayer.Normal.X").unwrap());
    let (blend, plain) = (read_rgba(&blend), read_rgba(&plain));
    let srgb = |v: f32| {
        let v = v.clamp(0.0, 1.0);
        if v <= 0.0031308 {
            12.92 * v
        } else {
            1.055 * v.powf(1.0 / 2.4) - 0.055
        }
    };
    let (mut err_blend, mut err_plain, mut mixed_edited, mut changed) = (0.0f64, 0.0f64, 0, 0);
    for i in 0..coverage.len() {
        let pure = coverage[i] >= 0.99 || coverage[i] <= 0.0;
        for ch in ["R", "G", "B"] {
            let (b, p) = (blend.get(ch).unwrap()[i], plain.get(ch).unwrap()[i]);
            if pure {
                assert_eq!(b.to_bits(), p.to_bits(), "pixel {i} is not mixed and must not change");
            }
            changed += usize::from(b.to_bits() != p.to_bits());
            if !pure && n0[i] != n1[i] {
                let t = truth.get(&format!("ViewLayer.Combined.{ch}")).unwrap()[i];
                err_blend += f64::from(srgb(b) - srgb(t)).powi(2);
                err_plain += f64::from(srgb(p) - srgb(t)).powi(2);
            }
        }
        mixed_edited += usize::from(!pure && n0[i] != n1[i]);
    }
    assert!(mixed_edited > 300 && changed > 300, "{mixed_edited} mixed edited pixels, {changed} samples changed");
    // On the mixed edited pixels the blend is closer to the re-render (RMSE of display
    // values 0.0187 against 0.0190 when measured).
    assert!(err_blend < 0.995 * err_plain, "squared error with the blend {err_blend}, without {err_plain}");
}

#[test]
fn cryptomatte_ids_select_objects_by_name_and_reshade_as_the_object_index_does() {
    let d = tmp("cryptomatte");
    let (passes, bumped, camera) = cryptomatte_scene();
    let base = ["recomposite", passes.as_str(), "--modified", bumped.as_str(), "--camera", camera.as_str()];
    let (by_name, by_index) = (d.join("by_name.exr"), d.join("by_index.exr"));
    let mut args = base.to_vec();
    args.extend(["--cryptomatte", "CryptoObject", "--ids", "S*,Torus", "--no-coverage-blend", "-o", s(&by_name)]);
    let o = ok(&args);
    let printed = stdout(&o);
    for name in [
        "Sphere (",
        "Suzanne (",
        "Torus (",
        "not reconstructed (not edited / not asked for / no usable pixel): Ground (",
    ] {
        assert!(printed.contains(name), "{name}: {printed}");
    }
    let mut args = base.to_vec();
    args.extend(["--ids", "1,2,3", "-o", s(&by_index)]);
    ok(&args);
    // Without the coverage blend, interior pixels carry the same object in both id passes,
    // and edge pixels are shaded as their first object either way: the same bytes.
    assert!(same_pixels(&read_rgba(&by_name), &read_rgba(&by_index)), "Cryptomatte and Object Index ids differ");

    // What cannot be read is refused by name.
    for (flags, needle) in [
        (vec!["--cryptomatte", "CryptoObject", "--ids", "Teapot"], "Teapot"),
        (vec!["--cryptomatte", "CryptoAsset"], "CryptoMaterial"),
        (vec!["--ids", "Sphere"], "--cryptomatte"),
    ] {
        let mut args = base.to_vec();
        args.extend(flags.iter().copied());
        args.extend(["-o", s(&by_name)]);
        let o = run(&args);
        assert!(!o.status.success() && stderr(&o).contains(needle), "{flags:?}: {}", stderr(&o));
    }
}

#[test]
fn the_directional_light_is_reported_saved_and_turned_off_by_its_flag() {
    // The small Suzanne of the ground-truth suite is sunlit: its diffuse fit separates the
    // sun. The environments file carries it (recompositing from the file gives the bytes of
    // reconstructing in place), and --no-directional-light fits the SH alone.
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/scenes/small");
    let d = tmp("directional_light");
    let (passes, bumped, camera) =
        (format!("{dir}/passes.exr"), format!("{dir}/bumped.exr"), format!("{dir}/camera.json"));
    let (envs, sh_envs) = (d.join("envs.exr"), d.join("sh.exr"));
    let with = stdout(&ok(&["reconstruct", &passes, "--modified", &bumped, "--camera", &camera, "-o", s(&envs)]));
    assert!(with.contains("directional light: toward ("), "{with}");
    let without = stdout(&ok(&[
        "reconstruct",
        &passes,
        "--modified",
        &bumped,
        "--camera",
        &camera,
        "--no-directional-light",
        "-o",
        s(&sh_envs),
    ]));
    assert!(!without.contains("directional light"), "{without}");
    let base = ["recomposite", passes.as_str(), "--modified", bumped.as_str(), "--camera", camera.as_str()];
    let (in_place, from_file, from_sh) = (d.join("in_place.exr"), d.join("from_file.exr"), d.join("from_sh.exr"));
    ok(&[&base[..], &["-o", s(&in_place)]].concat());
    ok(&[&base[..], &["--environments", s(&envs), "-o", s(&from_file)]].concat());
    ok(&[&base[..], &["--environments", s(&sh_envs), "-o", s(&from_sh)]].concat());
    let (a, b, c) = (read_rgba(&in_place), read_rgba(&from_file), read_rgba(&from_sh));
    assert!(same_pixels(&a, &b), "the environments file lost the light");
    assert!(!same_pixels(&a, &c), "the flag changed nothing");
}
