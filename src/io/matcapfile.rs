//! A decomposed MatCap ([`crate::core::matcap::render::Decomposition`]) as an EXR file.
//!
//! # Layout
//!
//! One part, float channels `low.R`, `low.G`, `low.B`, `high.R`, `high.G`, `high.B`. The
//! image is `2·S` wide and `S` high, `S` the larger of the two maps' sizes: each component's
//! map is laid out as stored (the front face in columns `0..s`, the back face in
//! `s..2s`, row `j` of both faces in row `j`, ghost texels included; see
//! `core::reflection::map`), from the top-left corner; a smaller map leaves the rest 0.
//! The maps are white-balanced: a component's shading is its base colour times its map.
//!
//! Attributes:
//!
//! | name | type | content |
//! | --- | --- | --- |
//! | `shapecomp.format` | string | `shapecomp-matcap` |
//! | `shapecomp.version` | int | 1 |
//! | `shapecomp.matcap` | string | JSON `{"matcap_size", "low": C, "high": C}`, `C` = `{"map_size", "slope", "base_colour": [r,g,b], "base_pixel": [x,y], "variance", "blind_texels", "estimate"}`, `estimate` `null` when ν was given, else `{"nu", "pixel": [x,y], "window", "case", "used", "discarded", "roi": [x0,y0,x1,y1]}` (`case` one of `minimum`, `inflection`, `widest`, `degenerate`) |
//!
//! Loading recomputes the ghost texels from the owned ones, so a file edited by hand stays
//! seamless.

use super::exr::{encode_channels, ChannelSet, Precision, SampleKind};
use crate::core::error::{Error, Result};
use crate::core::matcap::render::{Component, Decomposition};
use crate::core::matcap::unwarp::ComponentMap;
use crate::core::matcap::variance::{MaterialVariance, Roi, SignatureCase};
use crate::core::reflection::map::{MapGeometry, SphereMap};
use ::exr::prelude::{AttributeValue, Text};
use glam::Vec3;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Value of `shapecomp.format`.
pub const FORMAT: &str = "shapecomp-matcap";
/// Value of `shapecomp.version` this build writes and reads.
pub const VERSION: i32 = 1;
const K_FORMAT: &str = "shapecomp.format";
const K_VERSION: &str = "shapecomp.version";
const K_MATCAP: &str = "shapecomp.matcap";

#[derive(Serialize, Deserialize)]
struct FileJson {
    matcap_size: usize,
    low: ComponentJson,
    high: ComponentJson,
}

#[derive(Serialize, Deserialize)]
struct ComponentJson {
    map_size: usize,
    slope: f32,
    base_colour: [f32; 3],
    base_pixel: [usize; 2],
    variance: f32,
    blind_texels: usize,
    estimate: Option<EstimateJson>,
}

#[derive(Serialize, Deserialize)]
struct EstimateJson {
    nu: f32,
    pixel: [usize; 2],
    window: f32,
    case: String,
    used: usize,
    discarded: usize,
    roi: [usize; 4],
}

fn case_name(c: SignatureCase) -> &'static str {
    match c {
        SignatureCase::Minimum => "minimum",
        SignatureCase::Inflection => "inflection",
        SignatureCase::Widest => "widest",
        SignatureCase::Degenerate => "degenerate",
    }
}

fn case_of(name: &str, file: &str) -> Result<SignatureCase> {
    Ok(match name {
        "minimum" => SignatureCase::Minimum,
        "inflection" => SignatureCase::Inflection,
        "widest" => SignatureCase::Widest,
        "degenerate" => SignatureCase::Degenerate,
        other => return Err(Error::io(file, format!("unknown signature case '{other}'"))),
    })
}

fn component_json(c: &Component) -> ComponentJson {
    ComponentJson {
        map_size: c.map.map.size(),
        slope: c.map.slope,
        base_colour: c.base_colour.to_array(),
        base_pixel: [c.base_pixel.0, c.base_pixel.1],
        variance: c.variance,
        blind_texels: c.map.blind_texels,
        estimate: c.estimate.map(|e| EstimateJson {
            nu: e.nu,
            pixel: [e.pixel.0, e.pixel.1],
            window: e.window,
            case: case_name(e.case).into(),
            used: e.used,
            discarded: e.discarded,
            roi: [e.roi.x0, e.roi.y0, e.roi.x1, e.roi.y1],
        }),
    }
}

/// Encodes a decomposition as the bytes of an EXR file (`file` names it in errors).
pub fn encode(d: &Decomposition, file: &str) -> Result<Vec<u8>> {
    let s = d.low.map.map.size().max(d.high.map.map.size());
    let (width, height) = (2 * s, s);
    let mut set = ChannelSet::new(width, height, file);
    for (layer, c) in [("low", &d.low), ("high", &d.high)] {
        let map = &c.map.map;
        let ms = map.size();
        let mut planes = [vec![0.0f32; width * height], vec![0.0f32; width * height], vec![0.0f32; width * height]];
        for (t, v) in map.texels().iter().enumerate() {
            let (face, i, j) = map.geometry().texel(t);
            let x = face as usize * ms + i;
            for (ch, plane) in planes.iter_mut().enumerate() {
                plane[j * width + x] = v[ch];
            }
        }
        for (ch, plane) in ["R", "G", "B"].into_iter().zip(planes) {
            set.insert(format!("{layer}.{ch}"), plane, SampleKind::Float)?;
        }
    }
    let json = FileJson { matcap_size: d.matcap_size, low: component_json(&d.low), high: component_json(&d.high) };
    let text = serde_json::to_string(&json).map_err(|e| Error::io(file, e))?;
    let a = &mut set.attributes;
    a.insert(K_FORMAT.into(), text_attr(FORMAT)?);
    a.insert(K_VERSION.into(), AttributeValue::I32(VERSION));
    a.insert(K_MATCAP.into(), text_attr(&text)?);
    encode_channels(file, &set, Precision::Float)
}

fn text_attr(s: &str) -> Result<AttributeValue> {
    Text::new_or_none(s)
        .map(AttributeValue::Text)
        .ok_or_else(|| Error::Format(format!("attribute text '{s}' is not Latin-1")))
}

/// Saves a decomposition.
pub fn save(path: impl AsRef<Path>, d: &Decomposition) -> Result<()> {
    let path = path.as_ref();
    let bytes = encode(d, &path.display().to_string())?;
    std::fs::write(path, bytes).map_err(|e| Error::io(path.display(), e))
}

/// Loads a decomposition saved by [`save`].
pub fn load(path: impl AsRef<Path>) -> Result<Decomposition> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| Error::io(path.display(), e))?;
    decode(&bytes, &path.display().to_string())
}

/// Decodes the bytes of a file written by [`encode`].
pub fn decode(bytes: &[u8], file: &str) -> Result<Decomposition> {
    let set = ChannelSet::from_bytes(bytes, file)?;
    let text = |key: &str| match set.attributes.get(key) {
        Some(AttributeValue::Text(t)) => Ok(t.to_string()),
        _ => Err(Error::io(file, format!("not a shapecomp MatCap file (no string attribute '{key}')"))),
    };
    if text(K_FORMAT)? != FORMAT {
        return Err(Error::io(file, format!("'{K_FORMAT}' is not '{FORMAT}'")));
    }
    match set.attributes.get(K_VERSION) {
        Some(AttributeValue::I32(VERSION)) => {}
        other => return Err(Error::io(file, format!("format version {other:?}; this build reads version {VERSION}"))),
    }
    let json: FileJson = serde_json::from_str(&text(K_MATCAP)?)
        .map_err(|e| Error::io(file, format!("'{K_MATCAP}' is not valid: {e}")))?;
    let low = decode_component(&set, "low", &json.low, file)?;
    let high = decode_component(&set, "high", &json.high, file)?;
    Ok(Decomposition { low, high, matcap_size: json.matcap_size })
}

fn decode_component(set: &ChannelSet, layer: &str, c: &ComponentJson, file: &str) -> Result<Component> {
    let geometry = MapGeometry::new(c.map_size).map_err(|e| Error::io(file, format!("{layer}: {e}")))?;
    let ms = c.map_size;
    if set.width < 2 * ms || set.height < ms {
        return Err(Error::io(
            file,
            format!(
                "{layer}: a {ms}-texel map needs a {}x{ms} image, the file is {}x{}",
                2 * ms,
                set.width,
                set.height
            ),
        ));
    }
    let planes: Vec<&[f32]> = ["R", "G", "B"]
        .iter()
        .map(|ch| {
            set.get(&format!("{layer}.{ch}")).ok_or_else(|| Error::io(file, format!("no channel '{layer}.{ch}'")))
        })
        .collect::<Result<_>>()?;
    let mut texels = vec![Vec3::ZERO; geometry.len()];
    for (t, v) in texels.iter_mut().enumerate() {
        let (face, i, j) = geometry.texel(t);
        let k = j * set.width + face as usize * ms + i;
        *v = Vec3::new(planes[0][k], planes[1][k], planes[2][k]);
        if !v.is_finite() {
            return Err(Error::io(file, format!("{layer}: texel ({i}, {j}) of the {face:?} face is not finite")));
        }
    }
    let mut map = SphereMap::from_texels(geometry, texels)?;
    map.update_ghosts();
    let estimate = match &c.estimate {
        None => None,
        Some(e) => Some(MaterialVariance {
            nu: e.nu,
            pixel: (e.pixel[0], e.pixel[1]),
            window: e.window,
            case: case_of(&e.case, file)?,
            used: e.used,
            discarded: e.discarded,
            roi: Roi { x0: e.roi[0], y0: e.roi[1], x1: e.roi[2], y1: e.roi[3] },
        }),
    };
    let finite = c.slope.is_finite() && c.variance.is_finite() && c.base_colour.iter().all(|v| v.is_finite());
    if !finite || !(0.0..=1.0).contains(&c.slope) {
        return Err(Error::io(
            file,
            format!("{layer}: slope, variance and base colour must be finite, slope in [0, 1]"),
        ));
    }
    Ok(Component {
        map: ComponentMap { map, slope: c.slope, blind_texels: c.blind_texels },
        base_colour: Vec3::from_array(c.base_colour),
        base_pixel: (c.base_pixel[0], c.base_pixel[1]),
        variance: c.variance,
        estimate,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::image::Image;
    use crate::core::matcap::render::{decompose, DecomposeOptions};
    use crate::core::matcap::{pixel_normal, MatCap};

    #[test]
    fn a_decomposition_survives_the_file_bit_for_bit() {
        let size = 64;
        let mut img = Image::filled(size, size, 3, 0.0);
        let l = Vec3::new(0.3, 0.5, 0.8).normalize();
        for y in 0..size {
            for x in 0..size {
                if let Some(n) = pixel_normal(size, x, y) {
                    let r = 2.0 * n.z * n - Vec3::Z;
                    let v = Vec3::new(0.6, 0.3, 0.2) * n.dot(l).max(0.0)
                        + Vec3::splat((r.dot(l) - 1.0).mul_add(40.0, 0.0).exp());
                    img.data[(y * size + x) * 3..][..3].copy_from_slice(&v.to_array());
                }
            }
        }
        let d = decompose(&MatCap::new("m", &img).unwrap(), &DecomposeOptions::default()).unwrap();
        let bytes = encode(&d, "m.exr").unwrap();
        let back = decode(&bytes, "m.exr").unwrap();
        assert_eq!(back, d);
        let e = decode(&bytes[..bytes.len() / 2], "cut.exr").unwrap_err().to_string();
        assert!(e.contains("cut.exr"), "{e}");
    }
}
