//! [`Environments`] saved as an OpenEXR file with metadata.
//!
//! # Layout (format version 2): an atlas
//!
//! One single-part scan-line EXR, ZIP compressed, no layer name, data window = display
//! window = `(0, 0)`–`(W−1, H−1)`, channels `R`, `G`, `B` and (when any object has a map)
//! `A`, all **float32**. Objects are stacked top to bottom in id order, each in a block of
//! rows starting at its `row` (see `shapecomp.blocks`), laid out as [`super::blocks`]
//! describes (the layout the OpenFX atlas shares):
//!
//! - the block's first row holds the SH coefficients: pixel `(i, row)` is coefficient
//!   `i = l(l+1)+m` (red, green, blue) of the diffuse environment;
//! - then, if the object has one, the map of angular distances (radians, in `A`) from every
//!   direction to the nearest fitted normal: `s` rows of `2s` texels, the front face at
//!   `x < s` and the back face at `x ≥ s`, rows as in `core::reflection::map`;
//! - then, if the object has one, its reflection environment: `s` rows of `2s` texels laid
//!   out the same way, RGB = the albedo-free prefiltered reflection (ghost texels included),
//!   `A` = the angular distance to the nearest covered direction.
//!
//! `W` is the widest row (at least `(order+1)²`), `H` the sum of block heights; an empty
//! set is one all-zero row with `shapecomp.objectCount = 0`. A file of diffuse-only objects
//! is therefore `(order+1)² × count` pixels with no `A` channel, as in version 1.
//!
//! Header attributes (custom, in the part's header):
//!
//! | name | type | value |
//! | --- | --- | --- |
//! | `shapecomp.format` | string | `shapecomp-environments` |
//! | `shapecomp.version` | int | `2` ([`VERSION`]; version-2 files with the colour curves of each block read in builds without them, which ignore the keys) |
//! | `shapecomp.shOrder` | int | SH order of every row |
//! | `shapecomp.shConvention` | string | [`SH_CONVENTION`] (checked on load) |
//! | `shapecomp.objectCount` | int | `H` (0 for an empty set) |
//! | `shapecomp.ids` | string | per row, the id's `f32` bit pattern as 8 hex digits, space separated (exact) |
//! | `shapecomp.idValues` | string | per row, the id in decimal (for people; not read) |
//! | `shapecomp.fitStats` | string | JSON array, per row `{"pixels", "active_constraints": [r,g,b], "max_violation", "rms_residual": [r,g,b]}`; non-finite floats are `null` |
//! | `shapecomp.blocks` | string | JSON array, per object `{"row", "normal_distance_size", "reflection_size", "no_reflection", "reflection_stats", "specular_curve", "diffuse_curve", "directional_light"}` (sizes 0 when absent; `reflection_stats` holds the fields of `io::blocks::REFLECTION_STATS` by key; each curve `[f0, f90]` of `core::reflection::view_angle`, or `null`; `directional_light` `[x, y, z, r, g, b]` of `core::diffuse::sun` (unit direction toward the light, camera space; colour), or `null`; files without these keys read as `null`) |
//! | `shapecomp.reflection` | string | per object, what its reflection term does (informational) |
//!
//! Coefficients and ids round-trip bit for bit; fit statistics round-trip exactly when
//! finite (an `f32` widened to `f64` prints and parses back exactly).

use super::blocks::{self, MapSizes, StatKind, REFLECTION_STATS};
use super::exr::{encode_channels, ChannelSet, Precision, SampleKind};
use crate::core::diffuse::sun::DirectionalLight;
use crate::core::environments::{Environments, FitStats, ObjectEnvironment};
use crate::core::error::{Error, Result};
use crate::core::reflection::environment::{NoReflection, ReflectionEnvironment, ReflectionStats};
use crate::core::reflection::view_angle::AngleCurve;
use crate::core::sh::{num_coeffs, MAX_ORDER};
use ::exr::prelude::{AttributeValue, Text};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;

/// Value of `shapecomp.format`.
pub const FORMAT: &str = "shapecomp-environments";
/// The format version this build writes and reads.
pub const VERSION: i32 = 2;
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
const K_BLOCKS: &str = "shapecomp.blocks";

/// The file's four planes (R, G, B, A; A empty when no object has a map) as a block grid.
struct Planes<P> {
    planes: P,
    width: usize,
}

impl blocks::GridMut for Planes<&mut [Vec<f32>; 4]> {
    fn set_rgba(&mut self, x: usize, row: usize, rgba: [f32; 4]) {
        let at = row * self.width + x;
        for (plane, v) in self.planes.iter_mut().zip(rgba) {
            // A is absent when no object has a map, and only maps write it.
            if let Some(p) = plane.get_mut(at) {
                *p = v;
            }
        }
    }
}

impl blocks::Grid for Planes<&[&[f32]]> {
    fn rgba(&self, x: usize, row: usize) -> [f32; 4] {
        let at = row * self.width + x;
        let p = &self.planes;
        [p[0][at], p[1][at], p[2][at], p.get(3).map_or(0.0, |a| a[at])]
    }
}

fn no_reflection_json(n: &Option<NoReflection>) -> Value {
    match n {
        None => Value::Null,
        Some(NoReflection::NoPass) => json!("no_pass"),
        Some(NoReflection::Negligible { share }) => json!({"negligible": float_json(*share)}),
        Some(NoReflection::NoCoverage) => json!("no_coverage"),
        Some(NoReflection::TooFewPixels { pixels }) => json!({"too_few_pixels": pixels}),
    }
}

fn parse_no_reflection(v: &Value) -> Option<Option<NoReflection>> {
    match v {
        Value::Null => Some(None),
        Value::String(s) if s == "no_pass" => Some(Some(NoReflection::NoPass)),
        Value::String(s) if s == "no_coverage" => Some(Some(NoReflection::NoCoverage)),
        Value::Object(o) if o.contains_key("too_few_pixels") => Some(Some(NoReflection::TooFewPixels {
            pixels: o.get("too_few_pixels").and_then(Value::as_u64).and_then(|p| usize::try_from(p).ok())?,
        })),
        Value::Object(o) => {
            Some(Some(NoReflection::Negligible { share: o.get("negligible").and_then(stat_f32).unwrap_or(f32::NAN) }))
        }
        _ => None,
    }
}

/// The reflection statistics as JSON: [`REFLECTION_STATS`] by key, `hole_fill/x` nested.
fn reflection_stats_json(s: &ReflectionStats) -> Value {
    let mut top = serde_json::Map::new();
    let mut hole_fill = serde_json::Map::new();
    for (v, (key, kind)) in blocks::reflection_stats_values(s).into_iter().zip(REFLECTION_STATS) {
        let value = match kind {
            StatKind::Count => json!(v as u64),
            StatKind::Value => float_json(v as f32),
            StatKind::Flag => json!(v != 0.0),
        };
        match key.strip_prefix("hole_fill/") {
            Some(k) => hole_fill.insert(k.into(), value),
            None => top.insert(key.into(), value),
        };
    }
    top.insert("hole_fill".into(), Value::Object(hole_fill));
    Value::Object(top)
}

fn parse_reflection_stats(v: &Value) -> Option<ReflectionStats> {
    let mut values = [0.0f64; 17];
    for (x, (key, kind)) in values.iter_mut().zip(REFLECTION_STATS) {
        let field = match key.strip_prefix("hole_fill/") {
            Some(k) => v.get("hole_fill")?.get(k)?,
            None => v.get(key)?,
        };
        *x = match kind {
            StatKind::Count => field.as_u64()? as f64,
            StatKind::Value => f64::from(stat_f32(field)?),
            StatKind::Flag => f64::from(u8::from(field.as_bool()?)),
        };
    }
    blocks::reflection_stats_from(values).ok()
}

fn curve_json(c: Option<AngleCurve>) -> Value {
    c.map_or(Value::Null, |c| json!([f64::from(c.f0), f64::from(c.f90)]))
}

/// A colour curve of a block: absent (files written before curves) or null is `None`; two
/// numbers are checked as [`blocks::curve_from_ends`] checks them; anything else is malformed.
fn parse_curve(v: Option<&Value>, what: &str, id: f32) -> std::result::Result<Option<AngleCurve>, String> {
    match v {
        None | Some(Value::Null) => Ok(None),
        Some(Value::Array(a)) if a.len() == 2 => match (a[0].as_f64(), a[1].as_f64()) {
            (Some(f0), Some(f90)) => blocks::curve_from_ends([f0 as f32, f90 as f32], what, id),
            _ => Err(format!("id {id}: the {what} colour curve is not two numbers")),
        },
        Some(_) => Err(format!("id {id}: the {what} colour curve is not two numbers")),
    }
}

/// The directional light of a block: absent (files written before it) or null is `None`;
/// six numbers are checked as [`blocks::light_from_values`] checks them.
fn parse_light(v: Option<&Value>, id: f32) -> std::result::Result<Option<DirectionalLight>, String> {
    match v {
        None | Some(Value::Null) => Ok(None),
        Some(Value::Array(a)) if a.len() == 6 && a.iter().all(Value::is_number) => {
            let v: [f32; 6] = std::array::from_fn(|i| a[i].as_f64().unwrap_or(f64::NAN) as f32);
            blocks::light_from_values(v, id)
        }
        Some(_) => Err(format!("id {id}: the directional light is not six numbers")),
    }
}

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
    let n = num_coeffs(order);
    let map_width = objects.iter().map(|o| MapSizes::of(o).map_width()).max().unwrap_or(0);
    let width = n.max(map_width);
    let height = objects.iter().map(|o| MapSizes::of(o).rows()).sum::<usize>().max(1);
    // A is written only by maps.
    let with_alpha = map_width > 0;
    let mut planes: [Vec<f32>; 4] =
        std::array::from_fn(|c| vec![0.0f32; if c < 3 || with_alpha { width * height } else { 0 }]);
    let mut block_list = Vec::with_capacity(objects.len());
    let mut row = 0;
    for o in objects {
        let sizes = blocks::write(&mut Planes { planes: &mut planes, width }, row, o);
        let (nd_size, r_size) = (sizes.normal_distance, sizes.reflection);
        block_list.push(json!({
            "row": row,
            "normal_distance_size": nd_size,
            "reflection_size": r_size,
            "no_reflection": no_reflection_json(&o.no_reflection),
            "reflection_stats": o.reflection.as_ref().map_or(Value::Null, |r| reflection_stats_json(&r.stats)),
            "specular_curve": curve_json(o.specular_curve),
            "diffuse_curve": curve_json(o.diffuse_curve),
            "directional_light": o.sun.as_ref().map_or(Value::Null, |l| {
                json!(blocks::light_values(Some(l)).map(f64::from))
            }),
        }));
        row += sizes.rows();
    }
    let mut set = ChannelSet::new(width, height, file);
    let [r, g, b, alpha] = planes;
    for (name, plane) in ["R", "G", "B"].into_iter().zip([r, g, b]) {
        set.insert(name, plane, SampleKind::Float)?;
    }
    if with_alpha {
        set.insert("A", alpha, SampleKind::Float)?;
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
    let reflection: Vec<String> = objects.iter().map(|o| format!("id {}: {}", o.id, o.reflection_status())).collect();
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
    a.insert(K_BLOCKS.into(), text_attr(&Value::Array(block_list).to_string())?);
    a.insert(K_REFLECTION.into(), text_attr(&reflection.join("; ").replace(['×', '—'], "x"))?);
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
    if set.width < n {
        return Err(Error::io(file, format!("image is {} pixels wide; order {order} has {n} coefficients", set.width)));
    }
    let count = get_int(a, K_COUNT, file)?;
    let count = usize::try_from(count).map_err(|_| Error::io(file, format!("object count {count} is negative")))?;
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
    let blocks_text = get_text(a, K_BLOCKS, file)?;
    let blocks_json: Value =
        serde_json::from_str(&blocks_text).map_err(|e| Error::io(file, format!("'{K_BLOCKS}' is not JSON: {e}")))?;
    let blocks = blocks_json
        .as_array()
        .filter(|s| s.len() == count)
        .ok_or_else(|| Error::io(file, format!("'{K_BLOCKS}' must be an array of {count} objects")))?;
    let (width, height) = (set.width, set.height);
    let mut planes = Vec::with_capacity(4);
    let has_alpha = set.contains("A");
    for c in ["R", "G", "B", "A"] {
        if c == "A" && !has_alpha {
            continue;
        }
        let plane = set.get(c).ok_or_else(|| Error::io(file, format!("channel '{c}' is missing")))?;
        if set.kind(c) != Some(SampleKind::Float) {
            return Err(Error::io(file, format!("channel '{c}' is not float32 (coefficients would not be exact)")));
        }
        planes.push(plane);
    }
    let mut objects = Vec::with_capacity(count);
    let mut expected_row = 0usize;
    for (k, ((&id, stats), block)) in ids.iter().zip(stats_rows).zip(blocks).enumerate() {
        let malformed = || Error::io(file, format!("'{K_BLOCKS}' entry {k} (id {id}) is malformed"));
        let field = |name: &str| block.get(name).and_then(Value::as_u64).and_then(|v| usize::try_from(v).ok());
        let (Some(row), Some(nd_size), Some(r_size)) =
            (field("row"), field("normal_distance_size"), field("reflection_size"))
        else {
            return Err(malformed());
        };
        let sizes = MapSizes { normal_distance: nd_size, reflection: r_size };
        let block_rows = sizes.rows();
        if row != expected_row || row + block_rows > height || sizes.map_width() > width {
            return Err(Error::io(
                file,
                format!("block of id {id} (rows {row}..{}) does not fit the atlas", row + block_rows),
            ));
        }
        if (nd_size > 0 || r_size > 0) && !has_alpha {
            return Err(Error::io(file, "channel 'A' is missing"));
        }
        expected_row = row + block_rows;
        let stats = parse_stats(stats)
            .ok_or_else(|| Error::io(file, format!("'{K_STATS}' entry {k} (id {id}) is malformed")))?;
        let grid = Planes { planes: planes.as_slice(), width };
        let read = blocks::read(&grid, row, sizes, order, id).map_err(|e| Error::io(file, e))?;
        let mut o = ObjectEnvironment::diffuse_only(id, read.diffuse, stats);
        o.normal_distance = read.normal_distance;
        if let Some(texels) = read.reflection {
            let stats = block.get("reflection_stats").and_then(parse_reflection_stats).ok_or_else(malformed)?;
            o.reflection = Some(ReflectionEnvironment::from_packed(texels, stats));
        }
        o.diffuse_curve = parse_curve(block.get("diffuse_curve"), "diffuse", id).map_err(|e| Error::io(file, e))?;
        o.specular_curve = parse_curve(block.get("specular_curve"), "specular", id).map_err(|e| Error::io(file, e))?;
        o.no_reflection = block.get("no_reflection").and_then(parse_no_reflection).ok_or_else(malformed)?;
        o.sun = parse_light(block.get("directional_light"), id).map_err(|e| Error::io(file, e))?;
        objects.push(o);
    }
    if expected_row.max(1) != height {
        return Err(Error::io(
            file,
            format!("image has {height} rows; the blocks of {count} objects need {expected_row}"),
        ));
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
    use crate::core::sh::ShRgb;

    fn sample(order: usize) -> Environments {
        let n = num_coeffs(order);
        let objects = [3.0f32, -0.0, 1.0e-30, 7.5, f32::from_bits(0x4049_0fdb)]
            .iter()
            .enumerate()
            .map(|(k, &id)| {
                let coeffs =
                    (0..n).map(|i| [(k * n + i) as f32 * 0.1 + 1e-7, -(i as f32) / 3.0, f32::MIN_POSITIVE]).collect();
                ObjectEnvironment::diffuse_only(
                    id,
                    ShRgb::from_coeffs(order, coeffs).unwrap(),
                    FitStats {
                        pixels: 100 + k,
                        active_constraints: [k, 2, 3],
                        max_violation: 1.0 / 3.0,
                        rms_residual: [0.1, f32::NAN, 1e-9],
                    },
                )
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
