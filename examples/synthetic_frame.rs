//! A synthetic Blender-style frame for memory and speed measurements: `OBJECTS - 1` spheres
//! in a grid over a ground plane (the last object), under a sky. Every object has its own
//! `IndexOB` (1..=OBJECTS), camera-space normals, diffuse light from one known SH light times
//! ambient occlusion, a colour, and a glossy highlight. Channel names and sample types are
//! those Blender 5 writes (half colour passes, float data passes; see
//! `tests/data/sample/README.md`).
//!
//! Writes `OUT_DIR/passes.exr` and `OUT_DIR/modified.exr` (the Normal pass with a bump on
//! every object). Normals are camera space and the camera orthographic, so the CLI runs
//! without `--camera`.
//!
//! Run: `cargo run --release --example synthetic_frame -- OUT_DIR [--width 1920 --height 1080 --objects 10]`

use glam::Vec3;
use shapecomp::core::sh::ShRgb;
use shapecomp::io::exr::{write_channels, ChannelSet, Precision, SampleKind};
use std::path::PathBuf;

/// Channels in the order [`Scene::sample`] returns them; the first 28 are half.
const CHANNELS: [&str; 38] = [
    "Combined.R",
    "Combined.G",
    "Combined.B",
    "Combined.A",
    "Diffuse Direct.R",
    "Diffuse Direct.G",
    "Diffuse Direct.B",
    "Diffuse Indirect.R",
    "Diffuse Indirect.G",
    "Diffuse Indirect.B",
    "Diffuse Color.R",
    "Diffuse Color.G",
    "Diffuse Color.B",
    "Glossy Direct.R",
    "Glossy Direct.G",
    "Glossy Direct.B",
    "Glossy Indirect.R",
    "Glossy Indirect.G",
    "Glossy Indirect.B",
    "Glossy Color.R",
    "Glossy Color.G",
    "Glossy Color.B",
    "Ambient Occlusion.R",
    "Ambient Occlusion.G",
    "Ambient Occlusion.B",
    "Environment.R",
    "Environment.G",
    "Environment.B",
    "Normal.X",
    "Normal.Y",
    "Normal.Z",
    "Object Index.X",
    "Depth.Z",
    "Position.X",
    "Position.Y",
    "Position.Z",
    "Alpha.X",
    "ReflOcc.X",
];
const FIRST_FLOAT: usize = 28;

struct Scene {
    width: usize,
    height: usize,
    /// Sphere centres and radius, in pixels.
    spheres: Vec<(f32, f32)>,
    radius: f32,
    horizon: f32,
    light: ShRgb,
}

/// What a pixel sees: an object id (0 = sky), its normal and camera-space position.
struct Hit {
    id: usize,
    n: Vec3,
    p: Vec3,
}

impl Scene {
    fn new(width: usize, height: usize, objects: usize) -> Scene {
        let (w, h) = (width as f32, height as f32);
        let k = objects.saturating_sub(1);
        let cols = ((k as f32 * w / h).sqrt().ceil() as usize).max(1);
        let rows = k.div_ceil(cols).max(1);
        let (cw, ch) = (w / cols as f32, 0.8 * h / rows as f32);
        let spheres = (0..k).map(|i| ((i % cols) as f32 * cw + 0.5 * cw, 0.1 * h + (i / cols) as f32 * ch + 0.5 * ch));
        let mut c = vec![[0.0f32; 3]; 9];
        c[0] = [1.6, 1.3, 1.1];
        c[1] = [0.3, 0.2, 0.25];
        c[2] = [0.6, 0.5, 0.4];
        c[3] = [0.25, -0.1, 0.05];
        c[4] = [0.05, 0.02, 0.0];
        c[6] = [-0.1, -0.05, -0.08];
        c[8] = [0.04, 0.03, 0.02];
        Scene {
            width,
            height,
            spheres: spheres.collect(),
            radius: 0.42 * cw.min(ch),
            horizon: 0.45 * h,
            light: ShRgb::from_coeffs(2, c).expect("order-2 coefficients"),
        }
    }

    /// Camera-space point of pixel (x, y) at depth `z`: orthographic, 2 units per frame height.
    fn point(&self, x: f32, y: f32, z: f32) -> Vec3 {
        let s = 2.0 / self.height as f32;
        Vec3::new((x - 0.5 * self.width as f32) * s, (0.5 * self.height as f32 - y) * s, z)
    }

    fn hit(&self, x: usize, y: usize) -> Hit {
        let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
        for (i, &(cx, cy)) in self.spheres.iter().enumerate() {
            let (dx, dy) = ((px - cx) / self.radius, -(py - cy) / self.radius);
            let d2 = dx * dx + dy * dy;
            if d2 < 1.0 {
                let n = Vec3::new(dx, dy, (1.0 - d2).sqrt());
                let r = self.radius * 2.0 / self.height as f32;
                return Hit { id: i + 1, n, p: self.point(px, py, -10.0 + r * n.z) };
            }
        }
        if py > self.horizon {
            // A ground through depth 12 at the horizon, facing up and towards the camera,
            // gently curved across the frame (its normals turn by ±22°).
            let n = Vec3::new(0.8 * px / self.width as f32 - 0.4, 0.8, 0.6).normalize();
            let v = self.point(px, py, 0.0).y - self.point(0.0, self.horizon, 0.0).y;
            return Hit { id: self.spheres.len() + 1, n, p: self.point(px, py, -12.0 - n.y * v / n.z) };
        }
        Hit { id: 0, n: Vec3::ZERO, p: Vec3::ZERO }
    }

    /// Every channel of pixel (x, y), in [`CHANNELS`] order.
    fn sample(&self, x: usize, y: usize) -> [f32; 38] {
        let mut s = [0.0f32; 38];
        let hit = self.hit(x, y);
        if hit.id == 0 {
            let sky = [0.35, 0.5, 0.8].map(|c| c * (1.2 - y as f32 / self.height as f32));
            s[25..28].copy_from_slice(&sky);
            s[0..3].copy_from_slice(&sky);
            s[3] = 1.0;
            s[32] = 1e10;
            return s;
        }
        let n = hit.n;
        let ao = if hit.id <= self.spheres.len() { 0.75 + 0.25 * (0.5 + 0.5 * n.y) } else { 0.9 };
        let light = (self.light.eval(n) * ao).max(Vec3::ZERO);
        let k = hit.id as f32;
        let albedo = [0.37, 0.61, 0.83].map(|f: f32| 0.2 + 0.6 * (k * f).fract());
        // Glossy: a highlight from a key light and a dim sky reflection (view vector +z).
        let r = 2.0 * n.z * n - Vec3::Z;
        let key = Vec3::new(-0.4, 0.7, 0.6).normalize();
        let gloss_direct = 2.0 * r.dot(key).max(0.0).powi(40);
        let gloss_indirect = 0.1 * (0.5 + 0.5 * r.y);
        let gloss_col = 0.04;
        for c in 0..3 {
            s[4 + c] = 0.7 * light[c];
            s[7 + c] = 0.3 * light[c];
            s[10 + c] = albedo[c];
            s[13 + c] = gloss_direct;
            s[16 + c] = gloss_indirect;
            s[19 + c] = gloss_col;
            s[22 + c] = ao;
            s[c] = (s[4 + c] + s[7 + c]) * albedo[c] + (gloss_direct + gloss_indirect) * gloss_col;
        }
        s[3] = 1.0;
        s[28..31].copy_from_slice(&n.to_array());
        s[31] = k;
        s[32] = -hit.p.z;
        s[33..36].copy_from_slice(&hit.p.to_array());
        s[36] = 1.0;
        s[37] = if r.y > 0.0 { 1.0 } else { 0.5 };
        s
    }

    /// The edited normal of pixel (x, y): a bump of 24-pixel period on every object.
    fn bumped(&self, x: usize, y: usize) -> Vec3 {
        let n = self.hit(x, y).n;
        if n == Vec3::ZERO {
            return n;
        }
        let f = std::f32::consts::TAU / 24.0;
        (n + 0.25 * Vec3::new((x as f32 * f).sin(), (y as f32 * f).cos(), 0.0)).normalize()
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let usage = "usage: synthetic_frame OUT_DIR [--width 1920 --height 1080 --objects 10]";
    let mut args = std::env::args().skip(1);
    let (mut out, mut width, mut height, mut objects) = (None, 1920, 1080, 10);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or(usage)?.parse::<usize>().map_err(|e| format!("{a}: {e}"));
        match a.as_str() {
            "--width" => width = value()?,
            "--height" => height = value()?,
            "--objects" => objects = value()?,
            _ if out.is_none() && !a.starts_with("--") => out = Some(PathBuf::from(&a)),
            _ => return Err(usage.into()),
        }
    }
    let out = out.ok_or(usage)?;
    if width == 0 || height == 0 || objects == 0 {
        return Err("width, height and objects must be positive".into());
    }
    std::fs::create_dir_all(&out)?;
    let scene = Scene::new(width, height, objects);

    let planes_of = |n: usize| -> Vec<Vec<f32>> { (0..n).map(|_| Vec::with_capacity(width * height)).collect() };
    let (mut planes, mut modified) = (planes_of(CHANNELS.len()), planes_of(3));
    for y in 0..height {
        for x in 0..width {
            for (plane, v) in planes.iter_mut().zip(scene.sample(x, y)) {
                plane.push(v);
            }
            for (plane, v) in modified.iter_mut().zip(scene.bumped(x, y).to_array()) {
                plane.push(v);
            }
        }
    }

    let mut passes = ChannelSet::new(width, height, "synthetic");
    for (i, (name, plane)) in CHANNELS.iter().zip(planes).enumerate() {
        let kind = if i < FIRST_FLOAT { SampleKind::Half } else { SampleKind::Float };
        passes.insert(format!("ViewLayer.{name}"), plane, kind)?;
    }
    write_channels(out.join("passes.exr"), &passes, Precision::AsStored)?;
    let mut edit = ChannelSet::new(width, height, "synthetic");
    for (c, plane) in ["X", "Y", "Z"].iter().zip(modified) {
        edit.insert(format!("ViewLayer.Normal.{c}"), plane, SampleKind::Float)?;
    }
    write_channels(out.join("modified.exr"), &edit, Precision::Float)?;
    let dir = out.display();
    let spheres = scene.spheres.len();
    println!("wrote {dir}/passes.exr and {dir}/modified.exr: {width}x{height}, {spheres} spheres and a ground");
    Ok(())
}
