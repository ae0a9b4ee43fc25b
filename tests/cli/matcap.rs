//! `shapecomp matcap` end to end: decompose the shipped artist-style MatCaps, render the
//! embedded sample's normals with them, and refuse bad input with a message.

use crate::sample_run::{ok, run, s, text, tmp, DIR};

const MATCAPS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/matcaps");

/// The mean of an sRGB PNG's bytes and its pixel count, read back with the png crate.
fn png_stats(path: &std::path::Path) -> (f64, usize) {
    let img = shapecomp::io::png::read_png(path).unwrap_or_else(|e| panic!("{e}"));
    (img.data.iter().map(|v| f64::from(*v)).sum::<f64>() / img.data.len() as f64, img.width * img.height)
}

#[test]
fn a_matcap_decomposes_and_shades_the_sample_with_rotation_and_roughness() {
    let d = tmp("matcap");
    let file = d.join("clay.exr");
    let preview = d.join("clay_preview.png");
    let printed =
        ok(&["matcap", "decompose", &format!("{MATCAPS}/clay.png"), "-o", s(&file), "--preview", s(&preview)]);
    assert!(printed.contains("low: base colour") && printed.contains("high: base colour"), "{printed}");
    assert!(
        printed.contains("slope 1.000") || printed.contains("slope 0.99"),
        "a sharp highlight warps like a mirror: {printed}"
    );
    assert!(file.exists() && preview.exists());
    // Five panels of the 256² MatCap side by side, the estimates written below them (four
    // lines of 16-pixel text): white pixels in the caption's rows.
    let shown = shapecomp::io::png::read_png(&preview).unwrap();
    assert!(shown.height > 256 + 4 * 16, "no caption: {}x{}", shown.width, shown.height);
    let caption_lit = (256..shown.height)
        .flat_map(|y| (0..shown.width).map(move |x| (x, y)))
        .filter(|&(x, y)| shown.pixel(x, y).iter().all(|&v| v > 0.99))
        .count();
    assert!(caption_lit > 1000, "{caption_lit} white pixels below the panels");
    let passes = format!("{DIR}/passes.exr");
    let camera = format!("{DIR}/camera.json");
    let mut outs = Vec::new();
    for (name, extra) in
        [("plain", vec![]), ("rotated", vec!["--rotate", "60,0,0"]), ("rough", vec!["--rougher", "0.03"])]
    {
        let out = d.join(format!("{name}.png"));
        let mut args =
            vec!["matcap", "render", "--matcap", s(&file), "--normals", &passes, "--camera", &camera, "-o", s(&out)];
        args.extend(extra);
        let printed = ok(&args);
        assert!(printed.contains("shaded"), "{printed}");
        outs.push(png_stats(&out));
    }
    assert!(outs.iter().all(|o| o.1 == outs[0].1), "every render has the normals' size");
    assert!((outs[0].0 - outs[1].0).abs() > 1e-3, "rotating the lighting changes the image: {outs:?}");
    assert!((outs[0].0 - outs[2].0).abs() > 1e-5, "a rougher look changes the image: {outs:?}");
    // The PNG MatCap decomposed on the fly gives the same image as the saved decomposition.
    let direct = d.join("direct.png");
    ok(&[
        "matcap",
        "render",
        "--matcap",
        &format!("{MATCAPS}/clay.png"),
        "--normals",
        &passes,
        "--camera",
        &camera,
        "-o",
        s(&direct),
    ]);
    assert_eq!(std::fs::read(&direct).unwrap(), std::fs::read(d.join("plain.png")).unwrap());
}

#[test]
fn bad_matcap_input_fails_with_a_message() {
    let d = tmp("matcap-bad");
    let passes = format!("{DIR}/passes.exr");
    let clay = format!("{MATCAPS}/clay.png");
    let out = d.join("out.png");
    let wide = d.join("wide.png");
    shapecomp::io::png::write_png(&wide, &shapecomp::core::image::Image::filled(20, 10, 3, 0.5)).unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["matcap", "decompose", "missing.png", "-o", s(&out)], "missing.png"),
        (vec!["matcap", "decompose", s(&wide), "-o", s(&out)], "square"),
        (vec!["matcap", "decompose", &passes, "-o", s(&out)], "no channel 'R'"),
        (vec!["matcap", "decompose", &clay, "-o", s(&out), "--roi", "1,2,3"], "--roi"),
        (
            vec!["matcap", "render", "--matcap", &clay, "--normals", &passes, "-o", s(&out), "--rotate", "10,20"],
            "--rotate",
        ),
        (
            vec!["matcap", "render", "--matcap", &clay, "--normals", &passes, "-o", s(&out), "--material", "2=x.png"],
            "ids-layer",
        ),
        (vec!["matcap", "render", "--matcap", &clay, "--normals", &passes, "-o", s(&out), "--high-gain=-1"], "gain"),
    ];
    for (args, wanted) in cases {
        let o = run(&args);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        let last = err.lines().last().unwrap_or("");
        assert!(last.contains(wanted) && last.starts_with("shapecomp: error:"), "{args:?}: {err}");
    }
}

#[test]
fn a_large_buffer_is_shaded_from_a_table_within_a_percent_of_the_exact_shading() {
    use shapecomp::core::image::Image;
    use shapecomp::io::exr::{write_layers, ChannelSet, OutputLayer, Precision};
    let d = tmp("matcap-table");
    // 600 × 450 normals (more pixels than the 512² table has texels): spheres in tiles.
    let (w, h) = (600, 450);
    let mut normals = Image::filled(w, h, 3, 0.0);
    for y in 0..h {
        for x in 0..w {
            let (u, v) = ((x % 150) as f32 / 75.0 - 1.0, 1.0 - (y % 150) as f32 / 75.0);
            let z = (1.0 - u * u - v * v).max(0.0).sqrt();
            normals.pixel_mut(x, y).copy_from_slice(&[u, v, z]);
        }
    }
    let file = d.join("normals.exr");
    let layer = OutputLayer { name: "N", image: &normals, channels: &["X", "Y", "Z"] };
    write_layers(&file, w, h, &[layer], Precision::Float).unwrap();
    let clay = format!("{MATCAPS}/clay.png");
    let render = |name: &str, extra: &[&str]| {
        let out = d.join(name);
        let mut args = vec!["matcap", "render", "--matcap", &clay, "--normals", s(&file), "--normal-layer", "N"];
        args.extend_from_slice(&["-o", s(&out)]);
        args.extend_from_slice(extra);
        ok(&args);
        ChannelSet::read(&out).unwrap().get("R").unwrap().to_vec()
    };
    let (table, exact) = (render("table.exr", &[]), render("exact.exr", &["--exact"]));
    let peak = exact.iter().cloned().fold(0.0f32, f32::max);
    let worst = table.iter().zip(&exact).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(peak > 0.2, "the render is lit: peak {peak}");
    assert!(worst < 0.015 * peak, "table against exact: {worst} of {peak}");
    assert!(table != exact, "the default read the table (a bitwise match would mean it did not)");
}
