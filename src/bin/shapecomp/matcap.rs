//! `shapecomp matcap`: decompose a MatCap into two environments, or shade a normal buffer
//! with one (thesis chapter 4), its lighting rotated and its material edited.

use crate::cli::{MatcapArgs, MatcapCommand, MatcapDecomposeArgs, MatcapEstimateArgs, MatcapRenderArgs, MatcapSignal};
use crate::common::{exactly, in_file, note, rotate, CliError, CliResult};
use glam::{Quat, Vec3};
use shapecomp::core::camera::screen_turn;
use shapecomp::core::frame::NormalSpace;
use shapecomp::core::image::Image;
use shapecomp::core::matcap::render::{
    decompose, map_image, prepare, render_with, ComponentEdit, DecomposeOptions, Decomposition, Material, Modulation,
    Silhouette,
};
use shapecomp::core::matcap::separate::{separate, SeparateOptions};
use shapecomp::core::matcap::table::Lookup;
use shapecomp::core::matcap::variance::{Roi, Signal, VarianceOptions};
use shapecomp::core::matcap::MatCap;
use shapecomp::io::exr::{split_channel_name, write_layers, ChannelSet, OutputLayer, Precision};
use shapecomp::io::matcapfile;
use shapecomp::io::passes::read_modified_normals;
use shapecomp::io::png::{read_png, write_png, Rgb8};

/// `values` of a comma-separated flag, which must hold exactly `n` of them.
pub fn run(args: &MatcapArgs) -> CliResult<()> {
    match &args.command {
        MatcapCommand::Decompose(a) => run_decompose(a),
        MatcapCommand::Render(a) => run_render(a),
    }
}

fn is_png(path: &str) -> bool {
    path.to_ascii_lowercase().ends_with(".png")
}

/// A colour image from a PNG (linear) or an EXR's R, G, B channels.
fn read_colour(path: &str) -> CliResult<Image> {
    if is_png(path) {
        return in_file(path, read_png(path));
    }
    let set = in_file(path, ChannelSet::read(path))?;
    let names = ["R", "G", "B"];
    in_file(path, set.image("colour", &names))
}

fn options(e: &MatcapEstimateArgs) -> CliResult<DecomposeOptions> {
    if let Some(r) = &e.roi {
        if r.len() != 4 {
            return Err(CliError(format!("--roi takes X0,Y0,X1,Y1, got {} numbers", r.len())));
        }
    }
    Ok(DecomposeOptions {
        separate: SeparateOptions { grid: e.grid.unwrap_or(SeparateOptions::default().grid) },
        variance: VarianceOptions {
            signal: match e.signal {
                MatcapSignal::Intensity => Signal::Intensity,
                MatcapSignal::Derivative => Signal::Derivative,
            },
            ..VarianceOptions::default()
        },
        roi: e.roi.as_ref().map(|r| Roi { x0: r[0], y0: r[1], x1: r[2], y1: r[3] }),
        variances: [e.low_variance, e.high_variance],
        map_size: e.map_size,
    })
}

/// A decomposition: loaded when `path` is a saved one, else the MatCap decomposed.
fn load_decomposition(path: &str, e: &MatcapEstimateArgs) -> CliResult<Decomposition> {
    if !is_png(path) {
        if let Ok(d) = matcapfile::load(path) {
            return Ok(d);
        }
    }
    let image = read_colour(path)?;
    let matcap = in_file(path, MatCap::new("matcap", &image))?;
    in_file(path, decompose(&matcap, &options(e)?))
}

fn describe(d: &Decomposition) -> String {
    let mut out = String::new();
    for (name, c) in [("low", &d.low), ("high", &d.high)] {
        let how = match &c.estimate {
            Some(e) => format!(
                "estimated at pixel ({}, {}) of region x {}..{}, y {}..{} ({:?}, window {:.1} deg)",
                e.pixel.0,
                e.pixel.1,
                e.roi.x0,
                e.roi.x1,
                e.roi.y0,
                e.roi.y1,
                e.case,
                e.window.to_degrees()
            ),
            None => "given (or nothing sharp to measure: Lambertian)".to_string(),
        };
        out.push_str(&format!(
            "{name}: base colour ({:.4}, {:.4}, {:.4}) at pixel ({}, {}); variance {:.5} rad^2 ({how}); slope {:.3}; map {} texels/face, {} blind texels filled\n",
            c.base_colour.x,
            c.base_colour.y,
            c.base_colour.z,
            c.base_pixel.0,
            c.base_pixel.1,
            c.variance,
            c.map.slope,
            c.map.map.size(),
            c.map.blind_texels
        ));
    }
    out
}

fn run_decompose(a: &MatcapDecomposeArgs) -> CliResult<()> {
    let image = read_colour(&a.matcap)?;
    let matcap = in_file(&a.matcap, MatCap::new("matcap", &image))?;
    let opts = options(&a.estimate)?;
    let d = in_file(&a.matcap, decompose(&matcap, &opts))?;
    in_file(&a.output, matcapfile::save(&a.output, &d))?;
    crate::common::say(&describe(&d));
    crate::common::say(&format!("wrote {}\n", a.output));
    if let Some(p) = &a.preview {
        let parts = in_file(&a.matcap, separate(&matcap, &opts.separate))?;
        let mut shown = matcap.image().clone();
        if let Some(e) = &d.high.estimate {
            draw_box(&mut shown, e.roi, Vec3::new(1.0, 0.1, 0.1));
        }
        let rasters = [
            Rgb8::from_linear(&shown, 0.0),
            Rgb8::from_linear(&parts.low, 0.0),
            Rgb8::from_linear(&parts.high, 0.0),
            Rgb8::from_linear(&map_image(&d.low.map, d.low.base_colour), 0.0),
            Rgb8::from_linear(&map_image(&d.high.map, d.high.base_colour), 0.0),
        ];
        let refs: Vec<&Rgb8> = rasters.iter().collect();
        let panels = Rgb8::side_by_side(&refs, 4);
        let caption = Rgb8::text(&estimates_text(&d), panels.width, 2);
        in_file(p, Rgb8::stacked(&[&panels, &caption], 0).write(p))?;
        crate::common::say(&format!(
            "wrote {p}: the MatCap (region in red), low, high, low map, high map (front | back faces), the estimates\n"
        ));
    }
    Ok(())
}

/// The estimates of each component, one line each, for the preview's caption.
fn estimates_text(d: &Decomposition) -> Vec<String> {
    let mut lines = Vec::new();
    for (name, c) in [("low", &d.low), ("high", &d.high)] {
        let a = c.base_colour;
        let region = c.estimate.as_ref().map_or("given".to_string(), |e| {
            format!("region x {}..{}, y {}..{}", e.roi.x0, e.roi.x1, e.roi.y0, e.roi.y1)
        });
        lines.push(format!("{name:<5} α0 ({:.3}, {:.3}, {:.3})  map {} texels", a.x, a.y, a.z, c.map.map.size()));
        lines.push(format!("      ν {:.5} rad^2  μ {:.3}  {region}", c.variance, c.map.slope));
    }
    lines
}

/// Outlines `roi` on `img` (3 channels) in `colour`.
fn draw_box(img: &mut Image, roi: Roi, colour: Vec3) {
    let (w, h) = (img.width, img.height);
    let mut put = |x: usize, y: usize| {
        if x < w && y < h {
            img.data[(y * w + x) * 3..][..3].copy_from_slice(&colour.to_array());
        }
    };
    let (x0, y0) = (roi.x0.saturating_sub(1), roi.y0.saturating_sub(1));
    for x in x0..=roi.x1 {
        put(x, y0);
        put(x, roi.y1);
    }
    for y in y0..=roi.y1 {
        put(x0, y);
        put(roi.x1, y);
    }
}

fn edit(rougher: f32, gain: f32, hsv: Option<&[f32]>, silhouette: Option<&[f32]>) -> ComponentEdit {
    let (hue, saturation, value) = hsv.map_or((0.0, 1.0, 1.0), |v| (v[0], v[1], v[2]));
    ComponentEdit {
        gain,
        hue,
        saturation,
        value,
        variance_change: rougher,
        silhouette: silhouette.map(|s| Silhouette { theta0: s[0].to_radians(), alpha1: s[1], m1: s[2] }),
    }
}

/// One channel of the normals file, by full name or as the single channel of a layer.
fn one_channel(path: &str, name: &str, size: (usize, usize)) -> CliResult<Image> {
    let set = in_file(path, ChannelSet::read(path))?;
    let found = set.names().find(|n| *n == name || split_channel_name(n).0.ends_with(name)).map(str::to_string);
    let found = found
        .ok_or_else(|| CliError(format!("{path}: no channel or layer '{name}'; layers: {}", set.layer_summary())))?;
    let img = in_file(path, set.image(name, &[found.as_str()]))?;
    if (img.width, img.height) != size {
        return Err(CliError(format!(
            "{path}: '{name}' is {}x{}, the normals {}x{}",
            img.width, img.height, size.0, size.1
        )));
    }
    Ok(img)
}

fn run_render(a: &MatcapRenderArgs) -> CliResult<()> {
    if !a.materials.is_empty() && a.ids_layer.is_none() {
        return Err(CliError("--material needs --ids-layer (which pixels get which)".into()));
    }
    let mut normals = in_file(&a.normals, read_modified_normals(&a.normals, a.normal_layer.as_deref(), None))?;
    let size = (normals.width, normals.height);
    match a.camera.camera(None, size.0, size.1)? {
        Some(cam) if a.camera.space() == NormalSpace::World => rotate(&mut normals, cam.world_to_camera()),
        _ => note(
            "normals taken as camera space (x right, y up, z toward the viewer); give --camera for world-space normals",
        ),
    }
    let low_edit = edit(
        a.low_rougher,
        a.low_gain,
        exactly("low-hsv", &a.low_hsv, 3)?,
        exactly("low-silhouette", &a.low_silhouette, 3)?,
    );
    let high_edit = edit(
        a.rougher,
        a.high_gain,
        exactly("high-hsv", &a.high_hsv, 3)?,
        exactly("high-silhouette", &a.high_silhouette, 3)?,
    );
    let material_of = |path: &str| -> CliResult<Material> {
        let d = load_decomposition(path, &a.estimate)?;
        let high_source = match &a.high_from {
            Some(h) => load_decomposition(h, &a.estimate)?.high,
            None => d.high.clone(),
        };
        Ok(Material {
            low: in_file(path, prepare(&d.low, &low_edit, "low"))?,
            high: in_file(path, prepare(&high_source, &high_edit, "high"))?,
        })
    };
    let base = material_of(&a.matcap)?;
    let mut extra = Vec::new();
    for m in &a.materials {
        let (id, file) = m.split_once('=').ok_or_else(|| CliError(format!("--material '{m}': expected ID=FILE")))?;
        let id: f32 = id.trim().parse().map_err(|_| CliError(format!("--material '{m}': '{id}' is not a number")))?;
        extra.push((id, material_of(file)?));
    }
    let ids = match &a.ids_layer {
        Some(l) => Some(one_channel(&a.normals, l, size)?),
        None if !extra.is_empty() => {
            return Err(CliError("--material needs --ids-layer (which pixels get which)".into()))
        }
        None => None,
    };
    let ao = a.ao_layer.as_ref().map(|l| one_channel(&a.normals, l, size)).transpose()?;
    let texture = |p: &Option<String>| -> CliResult<Option<Image>> {
        let Some(p) = p else { return Ok(None) };
        let t = read_colour(p)?;
        if (t.width, t.height) != size {
            return Err(CliError(format!(
                "{p}: the texture is {}x{}, the normals {}x{}",
                t.width, t.height, size.0, size.1
            )));
        }
        Ok(Some(t))
    };
    let (low_texture, high_texture) = (texture(&a.texture)?, texture(&a.high_texture)?);
    let rotation = exactly("rotate", &a.rotate, 3)?
        .map_or(Quat::IDENTITY, |r| screen_turn(r[0].to_radians(), r[1].to_radians(), r[2].to_radians()));
    // Pixels whose id has no material of its own get the base MatCap.
    let mut materials: Vec<(f32, &Material)> = extra.iter().map(|(id, m)| (*id, m)).collect();
    let ids = ids.map(|mut img| {
        let known: Vec<f32> = materials.iter().map(|m| m.0).collect();
        img.data.iter_mut().for_each(|v| {
            if !known.contains(v) {
                *v = f32::NEG_INFINITY;
            }
        });
        img
    });
    materials.push((f32::NEG_INFINITY, &base));
    let modulation = Modulation {
        ao: ao.as_ref().map(|i| i.view()),
        low_texture: low_texture.as_ref().map(|i| i.view()),
        high_texture: high_texture.as_ref().map(|i| i.view()),
    };
    let lookup = if a.exact { Lookup::Exact } else { Lookup::Auto };
    let (out, report) = in_file(
        &a.normals,
        render_with(normals.view(), ids.as_ref().map(|i| i.view()), &materials, rotation, &modulation, lookup),
    )?;
    if is_png(&a.output) {
        in_file(&a.output, write_png(&a.output, &out))?;
    } else {
        let layer = OutputLayer { name: "", image: &out, channels: &["R", "G", "B"] };
        in_file(&a.output, write_layers(&a.output, out.width, out.height, &[layer], Precision::Half))?;
    }
    crate::common::say(&format!(
        "shaded {} pixels ({} without a normal) into {}\n",
        report.shaded, report.skipped, a.output
    ));
    Ok(())
}
