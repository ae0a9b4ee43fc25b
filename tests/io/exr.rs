//! EXR reading and writing: multi-part files, data windows, sample types, layer writing,
//! and the mapping of a multi-part Blender-5-style file onto the same names as single-part.

use exr::prelude::*;
use shapecomp::core::image::Image as ScImage;
use shapecomp::io::exr::{write_layers, ChannelSet, OutputLayer, Precision, SampleKind};
use shapecomp::io::presets::{detect, resolve, Role};
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("shapecomp-io-exr-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn f32_channel(name: &str, w: usize, h: usize, f: impl Fn(usize, usize) -> f32) -> AnyChannel<FlatSamples> {
    let v = (0..w * h).map(|i| f(i % w, i / w)).collect();
    AnyChannel::new(name, FlatSamples::F32(v))
}

#[test]
fn multi_part_file_maps_like_single_part() {
    let d = tmp("multipart");
    let (w, h) = (4, 3);
    // Blender 5 style: one part per pass, named "ViewLayer.<pass>", channels "R", "G", ...
    let part = |name: &str, chans: &[&str], base: f32| {
        let list: SmallVec<[AnyChannel<FlatSamples>; 4]> = chans
            .iter()
            .enumerate()
            .map(|(k, c)| {
                if *c == "X" && name.ends_with("IndexOB") {
                    AnyChannel::new(*c, FlatSamples::U32(vec![3; w * h]))
                } else if name.ends_with("Combined") {
                    AnyChannel::new(*c, FlatSamples::F16(vec![f16::from_f32(base + k as f32); w * h]))
                } else {
                    f32_channel(c, w, h, |x, y| base + k as f32 + (x + 10 * y) as f32 * 0.01)
                }
            })
            .collect();
        Layer::new((w, h), LayerAttributes::named(name), Encoding::SMALL_LOSSLESS, AnyChannels::sort(list))
    };
    let layers = vec![
        part("ViewLayer.Combined", &["R", "G", "B", "A"], 1.0),
        part("ViewLayer.DiffDir", &["R", "G", "B"], 2.0),
        part("ViewLayer.DiffInd", &["R", "G", "B"], 3.0),
        part("ViewLayer.DiffCol", &["R", "G", "B"], 4.0),
        part("ViewLayer.Normal", &["X", "Y", "Z"], 5.0),
        part("ViewLayer.IndexOB", &["X"], 0.0),
    ];
    let image = Image::from_layers(ImageAttributes::new(IntegerBounds::from_dimensions((w, h))), layers);
    let p = d.join("multi.exr");
    image.write().to_file(&p).unwrap();

    let set = ChannelSet::read(&p).unwrap();
    assert_eq!((set.width, set.height), (w, h));
    assert!(
        set.contains("ViewLayer.DiffDir.R") && set.contains("ViewLayer.Normal.Z"),
        "{:?}",
        set.names().collect::<Vec<_>>()
    );
    assert_eq!(set.kind("ViewLayer.Combined.A"), Some(SampleKind::Half));
    assert_eq!(set.kind("ViewLayer.IndexOB.X"), Some(SampleKind::Uint));
    assert_eq!(set.get("ViewLayer.IndexOB.X").unwrap()[5], 3.0);
    assert_eq!(set.get("ViewLayer.Normal.Y").unwrap()[w + 2], 6.0 + 0.12);
    assert_eq!(detect(&set), Some("blender"));
    let m = resolve(&set, None, &[]).unwrap();
    assert_eq!(m.get(Role::Id).unwrap().channels, vec!["ViewLayer.IndexOB.X"]);

    // The same passes written single-part resolve to the same channel names.
    let single = d.join("single.exr");
    shapecomp::io::exr::write_channels(&single, &set, Precision::Float).unwrap();
    let set2 = ChannelSet::read(&single).unwrap();
    assert_eq!(set2.names().collect::<Vec<_>>(), set.names().collect::<Vec<_>>());
    assert_eq!(resolve(&set2, None, &[]).unwrap().bindings, m.bindings);
}

#[test]
fn data_window_is_placed_in_the_display_window() {
    let d = tmp("datawindow");
    // Display window 6x5 at (0,0); data window 3x2 at (2,1).
    let chans: SmallVec<[AnyChannel<FlatSamples>; 4]> =
        smallvec_of(vec![f32_channel("Y", 3, 2, |x, y| 1.0 + x as f32 + 10.0 * y as f32)]);
    let mut attrs = LayerAttributes::named("");
    attrs.layer_name = None;
    attrs.layer_position = Vec2(2, 1);
    let layer = Layer::new((3, 2), attrs, Encoding::UNCOMPRESSED, AnyChannels::sort(chans));
    let image = Image::new(ImageAttributes::new(IntegerBounds::from_dimensions((6, 5))), layer);
    let p = d.join("dw.exr");
    image.write().to_file(&p).unwrap();
    let set = ChannelSet::read(&p).unwrap();
    assert_eq!((set.width, set.height), (6, 5));
    let v = set.get("Y").unwrap();
    assert_eq!(v[6 + 2], 1.0);
    assert_eq!(v[6 + 4], 3.0);
    assert_eq!(v[2 * 6 + 3], 12.0);
    assert_eq!(v[0], 0.0);
    assert_eq!(v.iter().filter(|x| **x != 0.0).count(), 6);
}

fn smallvec_of(v: Vec<AnyChannel<FlatSamples>>) -> SmallVec<[AnyChannel<FlatSamples>; 4]> {
    SmallVec::from_vec(v)
}

#[test]
fn write_layers_round_trips_and_names_bad_layers() {
    let d = tmp("write");
    let (w, h) = (5, 4);
    let rgba = ScImage::from_vec("rgba", (0..w * h * 4).map(|i| i as f32 * 0.37 - 3.0).collect(), w, h, 4).unwrap();
    let n = ScImage::from_vec("n", (0..w * h * 3).map(|i| (i as f32).sin()).collect(), w, h, 3).unwrap();
    let p = d.join("out.exr");
    write_layers(
        &p,
        w,
        h,
        &[
            OutputLayer { name: "", image: &rgba, channels: &["R", "G", "B", "A"] },
            OutputLayer { name: "ViewLayer.Normal", image: &n, channels: &["X", "Y", "Z"] },
        ],
        Precision::Float,
    )
    .unwrap();
    let set = ChannelSet::read(&p).unwrap();
    let back = set.image("beauty", &["R", "G", "B", "A"]).unwrap();
    assert!(back.data.iter().zip(&rgba.data).all(|(a, b)| a.to_bits() == b.to_bits()));
    let back = set.image("normal", &["ViewLayer.Normal.X", "ViewLayer.Normal.Y", "ViewLayer.Normal.Z"]).unwrap();
    assert_eq!(back, n);
    let layers = set.layers();
    assert_eq!(layers[0].name, "");
    assert_eq!(layers[0].channels, vec!["R", "G", "B", "A"]);

    // Half precision rounds to f16.
    let ph = d.join("half.exr");
    write_layers(
        &ph,
        w,
        h,
        &[OutputLayer { name: "", image: &rgba, channels: &["R", "G", "B", "A"] }],
        Precision::Half,
    )
    .unwrap();
    let set = ChannelSet::read(&ph).unwrap();
    assert_eq!(set.kind("G"), Some(SampleKind::Half));
    assert_eq!(set.get("G").unwrap()[1], f16::from_f32(rgba.data[5]).to_f32());

    // Errors name the file and the layer/channel.
    let e = write_layers(
        &p,
        w,
        h,
        &[OutputLayer { name: "Bad", image: &n, channels: &["R", "G", "B", "A"] }],
        Precision::Float,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("out.exr") && e.contains("'Bad'") && e.contains("'A'"), "{e}");
    let small = ScImage::filled(2, 2, 3, 0.0);
    let e = write_layers(&p, w, h, &[OutputLayer { name: "N", image: &small, channels: &["X"] }], Precision::Float)
        .unwrap_err()
        .to_string();
    assert!(e.contains("2x2") && e.contains("5x4"), "{e}");
    let e = set.image("normal", &["Nope.X"]).unwrap_err().to_string();
    assert!(e.contains("half.exr") && e.contains("Nope.X") && e.contains("(top level) (R,G,B,A)"), "{e}");
}

#[test]
fn unreadable_files_are_errors_naming_the_file() {
    let d = tmp("bad");
    let p = d.join("not_exr.exr");
    std::fs::write(&p, b"this is not an EXR file").unwrap();
    let e = ChannelSet::read(&p).unwrap_err().to_string();
    assert!(e.contains("not_exr.exr") && e.contains("not a readable OpenEXR"), "{e}");
    let e = ChannelSet::read(d.join("absent.exr")).unwrap_err().to_string();
    assert!(e.contains("absent.exr"), "{e}");
}
