//! `shapecomp preview` end to end on the embedded sample: reconstruct the bumped ids, then
//! write their LitSpheres and reflection maps and check the PNGs (they exist, decode, have
//! the stated size and show something).

use crate::sample_run::{ok, run, s, text, tmp, DIR};
use std::path::{Path, PathBuf};

/// Decodes an 8-bit RGB PNG: `(width, height, bytes)`.
fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(std::io::BufReader::new(file)).read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb, "{}", path.display());
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

/// Reconstructs the sample's edited ids into `dir/env.exr`.
fn reconstruct(dir: &Path) -> PathBuf {
    let env = dir.join("env.exr");
    ok(&[
        "reconstruct",
        &format!("{DIR}/passes.exr"),
        "--modified",
        &format!("{DIR}/bumped.exr"),
        "--camera",
        &format!("{DIR}/camera.json"),
        "-o",
        s(&env),
    ]);
    env
}

#[test]
fn previews_of_the_sample_decode_with_their_sizes() {
    let d = tmp("preview-sample");
    let env = reconstruct(&d);
    let out = d.join("previews");
    let printed = ok(&["preview", s(&env), "-o", s(&out), "--size", "96", "--exposure", "-1"]);
    // The gold sphere (id 1) has a reflection map: all four files.
    for kind in ["diffuse", "reflection", "combined"] {
        let p = out.join(format!("id1_{kind}.png"));
        assert!(printed.contains(s(&p)), "{printed}");
        let (w, h, px) = decode(&p);
        assert_eq!((w, h), (96, 96), "{}", p.display());
        // Not uniform: the corners are background (black), the centre is lit.
        assert_eq!(&px[..3], &[0, 0, 0], "{}", p.display());
        let centre = ((48 * 96 + 48) * 3) as usize;
        assert_ne!(&px[centre..centre + 3], &[0, 0, 0], "{}", p.display());
        let distinct: std::collections::BTreeSet<&[u8]> = px.chunks_exact(3).collect();
        assert!(distinct.len() > 20, "{}: {} distinct colours", p.display(), distinct.len());
    }
    let map = out.join("id1_map.png");
    assert!(printed.contains(s(&map)), "{printed}");
    let (w, h, px) = decode(&map);
    assert_eq!(w, 2 * h, "front | back");
    assert!(h >= 8);
    let distinct: std::collections::BTreeSet<&[u8]> = px.chunks_exact(3).collect();
    assert!(distinct.len() > 20, "map: {} distinct colours", distinct.len());
    // The torus (id 3) was reconstructed too; every written file is reported.
    assert!(out.join("id3_diffuse.png").exists() && out.join("id3_combined.png").exists());
    for entry in std::fs::read_dir(&out).unwrap() {
        let p = entry.unwrap().path();
        assert!(printed.contains(s(&p)), "{} not reported:\n{printed}", p.display());
    }
}

#[test]
fn ids_select_and_bad_arguments_are_reported() {
    let d = tmp("preview-ids");
    let env = reconstruct(&d);
    let out = d.join("one");
    ok(&["preview", s(&env), "-o", s(&out), "--ids", "3", "--size", "16"]);
    let names: Vec<String> =
        std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert!(!names.is_empty() && names.iter().all(|n| n.starts_with("id3_")), "{names:?}");
    assert_eq!(decode(&out.join("id3_diffuse.png")).0, 16);

    let o = run(&["preview", s(&env), "-o", s(&out), "--ids", "42"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("id 42 was not reconstructed"), "{}", text(&o.stderr));
    let o = run(&["preview", s(&env), "-o", s(&out), "--size", "0"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("--size 0"), "{}", text(&o.stderr));
    let o = run(&["preview", s(&d.join("missing.exr")), "-o", s(&out)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("missing.exr"), "{}", text(&o.stderr));
    // Usage errors: no output directory.
    assert_eq!(run(&["preview", s(&env)]).status.code(), Some(2));
}
