//! [`Environments`] saved as an OpenEXR file with metadata.
//!
//! # Layout (format version 1)
//!
//! One single-part scan-line EXR, ZIP compressed, no layer name, data window = display
//! window = `(0, 0)`–`(W−1, H−1)`:
//!
//! - `W = (order+1)²` coefficients, `H` = number of objects (rows sorted by id; an empty set
//!   is written as one all-zero row with `shapecomp.objectCount = 0`);
//! - channels `R`, `G`, `B`, **float32**: pixel `(i, k)` is SH coefficient `i = l(l+1)+m`
//!   (red, green, blue) of the diffuse environment of object row `k`.
//!
//! Header attributes (custom, in the part's header):
//!
//! | name | type | value |
//! | --- | --- | --- |
//! | `shapecomp.format` | string | `shapecomp-environments` |
//! | `shapecomp.version` | int | `1` |
//! | `shapecomp.shOrder` | int | SH order of every row |
//! | `shapecomp.shConvention` | string | [`SH_CONVENTION`] (checked on load) |
//! | `shapecomp.objectCount` | int | `H` (0 for an empty set) |
//! | `shapecomp.ids` | string | per row, the id's `f32` bit pattern as 8 hex digits, space separated (exact) |
//! | `shapecomp.idValues` | string | per row, the id in decimal (for people; not read) |
//! | `shapecomp.fitStats` | string | JSON array, per row `{"pixels", "active_constraints": [r,g,b], "max_violation", "rms_residual": [r,g,b]}`; non-finite floats are `null` |
//! | `shapecomp.reflection` | string | [`REFLECTION_STATUS`] (informational) |
//!
//! Coefficients and ids round-trip bit for bit; fit statistics round-trip exactly when
//! finite (an `f32` widened to `f64` prints and parses back exactly).

use super::exr::{encode_channels, ChannelSet, Precision, SampleKind};
use crate::core::environments::{Environments, FitStats, ObjectEnvironment, REFLECTION_STATUS};
use crate::core::error::{Error, Result};
use crate::core::sh::{num_coeffs, ShRgb, MAX_ORDER};
use ::exr::prelude::{AttributeValue, Text};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;

/// Value of `shapecomp.format`.
pub const FORMAT: &str = "shapecomp-environments";
/// The format version this build writes and reads.
pub const VERSION: i32 = 1;
/// Value of `shapecomp.shConvention`: the basis of `core::sh`.
pub const SH_CONVENTION: &str = "real SH, index l(l+1)+m, orthonormal, no Condon-Shortley phase \
(Y1-1 ~ y, Y10 ~ z, Y11 ~ x); unit directions in camera space (x right, y up, z toward the viewer); \
prefiltered diffuse environment of the albedo-free lighting, linear";
/// Order written for an empty set (no row to take it from).
const EMPTY_ORDER: usize = 2;

const K_FORMAT: &str = "shapecomp.format";
const K_VERSION: &str = "shapecomp.version";
const K_ORDER: &str = "shapecomp.shOrder";
const K_CONVENTION: &str = "shapecomp.shConvention";
const K_COUNT: &str = "shapecomp.objectCount";
const K_IDS: &str = "shapecomp.ids";
const K_ID_VALUES: &str = "shapecomp.idValues";
const K_STATS: &str = "shapecomp.fitStats";
const K_REFLECTION: &str = "shapecomp.reflection";

fn text_attr(s: &str) -> Result<AttributeValue> {
    Text::new_or_none(s)
        .map(AttributeValue::Text)
        .ok_or_else(|| Error::Format(format!("attribute text '{s}' is not Latin-1")))
}

fn float_json(v: f32) -> Value {
    if v.is_finite() {
        json!(f64::from(v))
    } else {
        Value::Null
    }
}

/// Encodes environments as the bytes of an EXR file (`file` names it in errors).
pub fn encode(envs: &Environments, file: &str) -> Result<Vec<u8>> {
    let objects = envs.objects();
    let order = objects.first().map_or(EMPTY_ORDER, |o| o.diffuse.order());
    if let Some(o) = objects.iter().find(|o| o.diffuse.order() != order) {
        return Err(Error::io(
            file,
            format!(
                "id {} has SH order {} but id {} has order {order}: one order per file",
                o.id,
                o.diffuse.order(),
                objects[0].id
            ),
        ));
    }
    let width = num_coeffs(order);
    let height = objects.len().max(1);
    let mut planes = [vec![0.0f32; width * height], vec![0.0f32; width * height], vec![0.0f32; width * height]];
    for (k, o) in objects.iter().enumerate() {
        for (i, c) in o.diffuse.coeffs().iter().enumerate() {
            for (plane, v) in planes.iter_mut().zip(c) {
                plane[k * width + i] = *v;
            }
        }
    }
    let mut set = ChannelSet::new(width, height, file);
    for (name, plane) in ["R", "G", "B"].into_iter().zip(planes) {
        set.insert(name, plane, SampleKind::Float)?;
    }
    let ids: Vec<String> = objects.iter().map(|o| format!("{:08x}", o.id.to_bits())).collect();
    let id_values: Vec<String> = objects.iter().map(|o| o.id.to_string()).collect();
    let stats: Vec<Value> = objects
        .iter()
        .map(|o| {
            json!({
                "pixels": o.stats.pixels,
                "active_constraints": o.stats.active_constraints,
                "max_violation": float_json(o.stats.max_violation),
                "rms_residual": o.stats.rms_residual.map(float_json),
            })
        })
        .collect();
    let count = i32::try_from(objects.len()).map_err(|_| Error::io(file, "too many objects"))?;
    let a = &mut set.attributes;
    a.insert(K_FORMAT.into(), text_attr(FORMAT)?);
    a.insert(K_VERSION.into(), AttributeValue::I32(VERSION));
    a.insert(K_ORDER.into(), AttributeValue::I32(order as i32));
    a.insert(K_CONVENTION.into(), text_attr(SH_CONVENTION)?);
    a.insert(K_COUNT.into(), AttributeValue::I32(count));
    a.insert(K_IDS.into(), text_attr(&ids.join(" "))?);
    a.insert(K_ID_VALUES.into(), text_attr(&id_values.join(" "))?);
    a.insert(K_STATS.into(), text_attr(&Value::Array(stats).to_string())?);
    a.insert(K_REFLECTION.into(), text_attr(REFLECTION_STATUS)?);
    encode_channels(file, &set, Precision::Float)
}

/// Saves environments to an EXR file.
pub fn save(path: impl AsRef<Path>, envs: &Environments) -> Result<()> {
    let path = path.as_ref();
    let bytes = encode(envs, &path.display().to_string())?;
    std::fs::write(path, bytes).map_err(|e| Error::io(path.display(), e))
}

/// Loads environments from an EXR file, validating the layout.
pub fn load(path: impl AsRef<Path>) -> Result<Environments> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| Error::io(path.display(), e))?;
    decode(&bytes, &path.display().to_string())
}

fn get_text(a: &BTreeMap<String, AttributeValue>, key: &str, file: &str) -> Result<String> {
    match a.get(key) {
        Some(AttributeValue::Text(t)) => Ok(t.to_string()),
        Some(_) => Err(Error::io(file, format!("attribute '{key}' is not a string"))),
        None => Err(Error::io(file, format!("attribute '{key}' is missing"))),
    }
}

fn get_int(a: &BTreeMap<String, AttributeValue>, key: &str, file: &str) -> Result<i32> {
    match a.get(key) {
        Some(AttributeValue::I32(v)) => Ok(*v),
        Some(_) => Err(Error::io(file, format!("attribute '{key}' is not an int"))),
        None => Err(Error::io(file, format!("attribute '{key}' is missing"))),
    }
}

fn stat_f32(v: &Value) -> Option<f32> {
    match v {
        Value::Null => Some(f32::NAN),
        v => v.as_f64().map(|x| x as f32),
    }
}

fn parse_stats(v: &Value) -> Option<FitStats> {
    let arr3 = |k: &str| -> Option<[&Value; 3]> {
        let a = v.get(k)?.as_array()?;
        (a.len() == 3).then(|| [&a[0], &a[1], &a[2]])
    };
    let ac = arr3("active_constraints")?;
    let rms = arr3("rms_residual")?;
    let usize_of = |v: &Value| v.as_u64().and_then(|n| usize::try_from(n).ok());
    Some(FitStats {
        pixels: usize_of(v.get("pixels")?)?,
        active_constraints: [usize_of(ac[0])?, usize_of(ac[1])?, usize_of(ac[2])?],
        max_violation: stat_f32(v.get("max_violation")?)?,
        rms_residual: [stat_f32(rms[0])?, stat_f32(rms[1])?, stat_f32(rms[2])?],
    })
}

/// Decodes the bytes of an environments file (`file` names it in errors).
pub fn decode(bytes: &[u8], file: &str) -> Result<Environments> {
    let set = ChannelSet::from_bytes(bytes, file)?;
    let a = &set.attributes;
    let format = get_text(a, K_FORMAT, file)
        .map_err(|_| Error::io(file, format!("not a shapecomp environments file (no '{K_FORMAT}' attribute)")))?;
    if format != FORMAT {
        return Err(Error::io(file, format!("'{K_FORMAT}' is '{format}', expected '{FORMAT}'")));
    }
    let version = get_int(a, K_VERSION, file)?;
    if version != VERSION {
        return Err(Error::io(file, format!("format version {version}; this build reads version {VERSION}")));
    }
    let order = get_int(a, K_ORDER, file)?;
    let order = usize::try_from(order)
        .ok()
        .filter(|o| *o <= MAX_ORDER)
        .ok_or_else(|| Error::io(file, format!("SH order {order} is outside 0..={MAX_ORDER}")))?;
    let convention = get_text(a, K_CONVENTION, file)?;
    if convention != SH_CONVENTION {
        return Err(Error::io(file, format!("unknown SH convention '{convention}'")));
    }
    let n = num_coeffs(order);
    if set.width != n {
        return Err(Error::io(file, format!("image is {} pixels wide; order {order} has {n} coefficients", set.width)));
    }
    let count = get_int(a, K_COUNT, file)?;
    let count = usize::try_from(count).map_err(|_| Error::io(file, format!("object count {count} is negative")))?;
    if set.height != count.max(1) {
        return Err(Error::io(file, format!("image has {} rows for {count} objects", set.height)));
    }
    let ids_text = get_text(a, K_IDS, file)?;
    let ids: Vec<f32> = ids_text
        .split_whitespace()
        .map(|h| {
            u32::from_str_radix(h, 16)
                .ok()
                .filter(|_| h.len() == 8)
                .map(f32::from_bits)
                .filter(|v| v.is_finite())
                .ok_or_else(|| Error::io(file, format!("'{K_IDS}': '{h}' is not the 8-hex-digit bits of a finite f32")))
        })
        .collect::<Result<_>>()?;
    if ids.len() != count {
        return Err(Error::io(file, format!("'{K_IDS}' lists {} ids for {count} objects", ids.len())));
    }
    let stats_text = get_text(a, K_STATS, file)?;
    let stats_json: Value =
        serde_json::from_str(&stats_text).map_err(|e| Error::io(file, format!("'{K_STATS}' is not JSON: {e}")))?;
    let stats_rows = stats_json
        .as_array()
        .filter(|s| s.len() == count)
        .ok_or_else(|| Error::io(file, format!("'{K_STATS}' must be an array of {count} objects")))?;
    let mut planes = Vec::with_capacity(3);
    for c in ["R", "G", "B"] {
        let plane = set.get(c).ok_or_else(|| Error::io(file, format!("channel '{c}' is missing")))?;
        if set.kind(c) != Some(SampleKind::Float) {
            return Err(Error::io(file, format!("channel '{c}' is not float32 (coefficients would not be exact)")));
        }
        planes.push(plane);
    }
    let mut objects = Vec::with_capacity(count);
    for (k, (&id, stats)) in ids.iter().zip(stats_rows).enumerate() {
        let mut coeffs = Vec::with_capacity(n);
        for i in 0..n {
            let c = [planes[0][k * n + i], planes[1][k * n + i], planes[2][k * n + i]];
            if !c.iter().all(|v| v.is_finite()) {
                return Err(Error::io(file, format!("coefficient {i} of id {id} (row {k}) is not finite")));
            }
            coeffs.push(c);
        }
        let stats = parse_stats(stats)
            .ok_or_else(|| Error::io(file, format!("'{K_STATS}' entry {k} (id {id}) is malformed")))?;
        objects.push(ObjectEnvironment { id, diffuse: ShRgb::from_coeffs(order, coeffs)?, stats });
    }
    let envs = Environments::new(objects);
    if envs.len() != count {
        return Err(Error::io(file, format!("'{K_IDS}' lists an id twice")));
    }
    Ok(envs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(order: usize) -> Environments {
        let n = num_coeffs(order);
        let objects = [3.0f32, -0.0, 1.0e-30, 7.5, f32::from_bits(0x4049_0fdb)]
            .iter()
            .enumerate()
            .map(|(k, &id)| {
                let coeffs =
                    (0..n).map(|i| [(k * n + i) as f32 * 0.1 + 1e-7, -(i as f32) / 3.0, f32::MIN_POSITIVE]).collect();
                ObjectEnvironment {
                    id,
                    diffuse: ShRgb::from_coeffs(order, coeffs).unwrap(),
                    stats: FitStats {
                        pixels: 100 + k,
                        active_constraints: [k, 2, 3],
                        max_violation: 1.0 / 3.0,
                        rms_residual: [0.1, f32::NAN, 1e-9],
                    },
                }
            })
            .collect();
        Environments::new(objects)
    }

    #[test]
    fn round_trips_bit_for_bit() {
        for order in [0, 2, 4] {
            let envs = sample(order);
            let back = decode(&encode(&envs, "mem.exr").unwrap(), "mem.exr").unwrap();
            assert_eq!(back.len(), envs.len());
            for (a, b) in envs.objects().iter().zip(back.objects()) {
                assert_eq!(a.id.to_bits(), b.id.to_bits());
                assert_eq!(a.diffuse.order(), b.diffuse.order());
                let bits = |s: &ShRgb| s.coeffs().iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&a.diffuse), bits(&b.diffuse));
                assert_eq!(a.stats.pixels, b.stats.pixels);
                assert_eq!(a.stats.active_constraints, b.stats.active_constraints);
                assert_eq!(a.stats.max_violation.to_bits(), b.stats.max_violation.to_bits());
                assert!(b.stats.rms_residual[1].is_nan());
                assert_eq!(a.stats.rms_residual[2].to_bits(), b.stats.rms_residual[2].to_bits());
            }
        }
        let empty = decode(&encode(&Environments::default(), "e.exr").unwrap(), "e.exr").unwrap();
        assert!(empty.is_empty());
    }

    #[test]
    fn rejects_other_files_with_a_reason() {
        let mut set = ChannelSet::new(9, 1, "x.exr");
        for c in ["R", "G", "B"] {
            set.insert(c, vec![0.0; 9], SampleKind::Float).unwrap();
        }
        let bytes = encode_channels("x.exr", &set, Precision::Float).unwrap();
        let e = decode(&bytes, "x.exr").unwrap_err().to_string();
        assert!(e.contains("x.exr") && e.contains("not a shapecomp environments file"), "{e}");
        // A half-float copy of a valid file loses exactness: refused.
        let good = ChannelSet::from_bytes(&encode(&sample(2), "g.exr").unwrap(), "g.exr").unwrap();
        let half = encode_channels("h.exr", &good, Precision::Half).unwrap();
        let e = decode(&half, "h.exr").unwrap_err().to_string();
        assert!(e.contains("not float32"), "{e}");
        // Wrong id count.
        let mut bad = good.clone();
        bad.attributes.insert(K_IDS.into(), text_attr("00000000").unwrap());
        let e = decode(&encode_channels("b.exr", &bad, Precision::Float).unwrap(), "b.exr").unwrap_err().to_string();
        assert!(e.contains("lists 1 ids for 5 objects"), "{e}");
    }
}
