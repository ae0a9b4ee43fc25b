//! OpenEXR files as flat sets of named `f32` planes.
//!
//! [`ChannelSet::read`] reads any scan-line or tiled OpenEXR file — single-part or
//! multi-part, f16/f32/u32 channels, any data window — into one `f32` plane per channel,
//! keyed by the channel's *full path* (`ViewLayer.Diffuse Direct.R`, or `R` at the top
//! level). In a multi-part file each channel is qualified with its part name, unless the
//! channel name already starts with it (`part.`), so a Blender 5 multi-part file maps to
//! the same names as the single-part ("interleaved") file of the same passes.
//!
//! Geometry: every plane covers the file's *display window*, row 0 at the top. A part's
//! data window is placed at its offset inside the display window; display-window pixels
//! that no data window covers read 0, and data outside the display window is dropped.
//! Only the largest resolution level is read; deep data and subsampled channels are
//! reported as errors. u32 samples are converted to `f32` (exact below 2²⁴).
//!
//! Writing ([`write_layers`], [`write_channels`]) produces one single-part multilayer file
//! (ZIP compression, scan lines), every channel in f16 or f32 as asked.

use crate::core::error::{Error, Result};
use crate::core::image::Image;
use ::exr::prelude as x;
use ::exr::prelude::traits::*;
use ::exr::prelude::{AnyChannel, AnyChannels, Encoding, FlatSamples, Layer, LayerAttributes, SmallVec, Text};
use std::collections::BTreeMap;
use std::fmt;
use std::io::Cursor;
use std::path::Path;

/// Largest number of samples (all channels) a file may expand to, a guard against
/// headers that describe absurd display windows (4 Gi samples = 16 GiB of `f32`).
pub const MAX_SAMPLES: u64 = 1 << 32;

/// How a channel is stored in the file it was read from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleKind {
    Half,
    Float,
    Uint,
}

impl fmt::Display for SampleKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            SampleKind::Half => "half",
            SampleKind::Float => "float",
            SampleKind::Uint => "uint",
        })
    }
}

/// Precision of written channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Precision {
    /// 16-bit float (half); values beyond ±65504 become infinite.
    Half,
    /// 32-bit float: exact.
    #[default]
    Float,
}

/// Splits a full channel path into (layer, channel): the layer is everything before the
/// last `.` (empty at the top level).
pub fn split_channel_name(full: &str) -> (&str, &str) {
    match full.rfind('.') {
        Some(i) => (&full[..i], &full[i + 1..]),
        None => ("", full),
    }
}

/// One layer of a [`ChannelSet`]: channels sharing everything before their last `.`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LayerInfo {
    /// Layer path (`ViewLayer.Normal`), empty for top-level channels.
    pub name: String,
    /// Channel suffixes, `R G B A`, `X Y Z`, `U V W` first in that order, then the rest
    /// alphabetically: `["X", "Y", "Z"]`.
    pub channels: Vec<String>,
}

/// All channels of one EXR file as full-frame `f32` planes.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelSet {
    pub width: usize,
    pub height: usize,
    /// The file (or buffer) the channels came from, for messages.
    pub source: String,
    /// Custom header attributes (those the exr crate does not decode into fields), of all
    /// parts; written back by [`write_channels`].
    pub attributes: BTreeMap<String, x::AttributeValue>,
    channels: BTreeMap<String, Vec<f32>>,
    kinds: BTreeMap<String, SampleKind>,
}

impl ChannelSet {
    /// An empty set of `width × height` planes.
    pub fn new(width: usize, height: usize, source: impl Into<String>) -> ChannelSet {
        ChannelSet {
            width,
            height,
            source: source.into(),
            attributes: BTreeMap::new(),
            channels: BTreeMap::new(),
            kinds: BTreeMap::new(),
        }
    }

    /// Reads an EXR file.
    pub fn read(path: impl AsRef<Path>) -> Result<ChannelSet> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| Error::io(path.display(), e))?;
        Self::from_bytes(&bytes, path.display().to_string())
    }

    /// Reads an EXR file held in memory; `source` names it in errors.
    pub fn from_bytes(bytes: &[u8], source: impl Into<String>) -> Result<ChannelSet> {
        let source = source.into();
        let image = x::read()
            .no_deep_data()
            .largest_resolution_level()
            .all_channels()
            .all_layers()
            .all_attributes()
            .from_buffered(Cursor::new(bytes))
            .map_err(|e| Error::io(&source, format!("not a readable OpenEXR file: {e}")))?;
        let display = image.attributes.display_window;
        let (width, height) = (display.size.x(), display.size.y());
        if width == 0 || height == 0 {
            return Err(Error::io(&source, format!("empty display window {width}x{height}")));
        }
        let n_channels: usize = image.layer_data.iter().map(|l| l.channel_data.list.len()).sum();
        let total = (width as u64).checked_mul(height as u64).and_then(|a| a.checked_mul(n_channels as u64));
        if total.is_none_or(|n| n > MAX_SAMPLES) {
            return Err(Error::io(
                &source,
                format!("{width}x{height} pixels x {n_channels} channels is larger than this tool reads"),
            ));
        }
        let multi_part = image.layer_data.len() > 1;
        let mut set = ChannelSet::new(width, height, source);
        for (k, v) in &image.attributes.other {
            set.attributes.insert(k.to_string(), v.clone());
        }
        for layer in &image.layer_data {
            let part = layer.attributes.layer_name.as_ref().map(Text::to_string).unwrap_or_default();
            let ox = i64::from(layer.attributes.layer_position.x()) - i64::from(display.position.x());
            let oy = i64::from(layer.attributes.layer_position.y()) - i64::from(display.position.y());
            let (lw, lh) = (layer.size.x(), layer.size.y());
            for (k, v) in &layer.attributes.other {
                set.attributes.insert(k.to_string(), v.clone());
            }
            for channel in &layer.channel_data.list {
                let name = channel.name.to_string();
                let full = qualify(multi_part, &part, &name);
                if channel.sampling != x::Vec2(1, 1) {
                    return Err(Error::io(
                        &set.source,
                        format!(
                            "channel '{full}' is subsampled ({}x{}); subsampled channels are not supported",
                            channel.sampling.x(),
                            channel.sampling.y()
                        ),
                    ));
                }
                let samples = &channel.sample_data;
                if samples.len() != lw * lh {
                    return Err(Error::io(
                        &set.source,
                        format!("channel '{full}' holds {} samples for a {lw}x{lh} data window", samples.len()),
                    ));
                }
                let kind = match samples {
                    FlatSamples::F16(_) => SampleKind::Half,
                    FlatSamples::F32(_) => SampleKind::Float,
                    FlatSamples::U32(_) => SampleKind::Uint,
                };
                let values: Vec<f32> = samples.values_as_f32().collect();
                let plane = place(&values, lw, lh, ox, oy, width, height);
                if set.channels.contains_key(&full) {
                    return Err(Error::io(&set.source, format!("channel '{full}' appears twice")));
                }
                set.kinds.insert(full.clone(), kind);
                set.channels.insert(full, plane);
            }
        }
        Ok(set)
    }

    /// Adds (or replaces) a plane; it must hold `width × height` samples.
    pub fn insert(&mut self, name: impl Into<String>, data: Vec<f32>, kind: SampleKind) -> Result<()> {
        let name = name.into();
        if data.len() != self.width * self.height {
            return Err(Error::invalid_buffer(
                &name,
                format!("{} samples given for a {}x{} frame", data.len(), self.width, self.height),
            ));
        }
        self.kinds.insert(name.clone(), kind);
        self.channels.insert(name, data);
        Ok(())
    }

    /// Adds the channels of an image as `layer.suffix` (or `suffix` for an empty layer).
    pub fn insert_image(&mut self, layer: &str, image: &Image, suffixes: &[&str]) -> Result<()> {
        check_image(&self.source, layer, image, suffixes, self.width, self.height)?;
        for (c, suffix) in suffixes.iter().enumerate() {
            let plane: Vec<f32> = image.data.iter().skip(c).step_by(image.channels).copied().collect();
            self.insert(join(layer, suffix), plane, SampleKind::Float)?;
        }
        Ok(())
    }

    /// The plane of a channel, by full path.
    pub fn get(&self, name: &str) -> Option<&[f32]> {
        self.channels.get(name).map(Vec::as_slice)
    }

    /// How the channel was stored.
    pub fn kind(&self, name: &str) -> Option<SampleKind> {
        self.kinds.get(name).copied()
    }

    pub fn contains(&self, name: &str) -> bool {
        self.channels.contains_key(name)
    }

    /// Full channel paths, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.channels.keys().map(String::as_str)
    }

    pub fn len(&self) -> usize {
        self.channels.len()
    }

    pub fn is_empty(&self) -> bool {
        self.channels.is_empty()
    }

    /// Channels grouped by layer (everything before the last `.`), layers sorted by name.
    pub fn layers(&self) -> Vec<LayerInfo> {
        let mut map: BTreeMap<&str, Vec<String>> = BTreeMap::new();
        for name in self.channels.keys() {
            let (layer, chan) = split_channel_name(name);
            map.entry(layer).or_default().push(chan.to_string());
        }
        map.into_iter()
            .map(|(name, mut channels)| {
                channels.sort_by_key(|c| (suffix_rank(c), c.clone()));
                LayerInfo { name: name.to_string(), channels }
            })
            .collect()
    }

    /// A one-line list of the layers and their channels, for error messages:
    /// `ViewLayer.Combined (R,G,B,A), ViewLayer.Normal (X,Y,Z)`.
    pub fn layer_summary(&self) -> String {
        let layers = self.layers();
        if layers.is_empty() {
            return "(no channels)".into();
        }
        layers
            .iter()
            .map(|l| {
                let name = if l.name.is_empty() { "(top level)" } else { l.name.as_str() };
                format!("{name} ({})", l.channels.join(","))
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Interleaves the named channels into a packed image (channel order as given);
    /// `buffer` names the image's role in errors.
    pub fn image(&self, buffer: &str, names: &[&str]) -> Result<Image> {
        let planes: Vec<&[f32]> = names
            .iter()
            .map(|n| {
                self.get(n).ok_or_else(|| {
                    Error::missing(
                        buffer,
                        format!("{} has no channel '{n}'; layers in the file: {}", self.source, self.layer_summary()),
                    )
                })
            })
            .collect::<Result<_>>()?;
        let c = planes.len();
        let mut data = vec![0.0f32; self.width * self.height * c];
        for (k, plane) in planes.iter().enumerate() {
            for (i, v) in plane.iter().enumerate() {
                data[i * c + k] = *v;
            }
        }
        Image::from_vec(buffer, data, self.width, self.height, c)
    }
}

/// Sort key putting the usual component names in their natural order.
fn suffix_rank(c: &str) -> usize {
    const ORDER: [&str; 10] = ["R", "G", "B", "A", "X", "Y", "Z", "U", "V", "W"];
    ORDER.iter().position(|o| *o == c).unwrap_or(ORDER.len())
}

fn qualify(multi_part: bool, part: &str, channel: &str) -> String {
    if !multi_part || part.is_empty() || channel.starts_with(&format!("{part}.")) {
        channel.to_string()
    } else {
        format!("{part}.{channel}")
    }
}

fn join(layer: &str, suffix: &str) -> String {
    if layer.is_empty() {
        suffix.to_string()
    } else {
        format!("{layer}.{suffix}")
    }
}

/// Copies a `lw × lh` data window at offset `(ox, oy)` into a zeroed `w × h` plane.
fn place(values: &[f32], lw: usize, lh: usize, ox: i64, oy: i64, w: usize, h: usize) -> Vec<f32> {
    if ox == 0 && oy == 0 && lw == w && lh == h {
        return values.to_vec();
    }
    let mut plane = vec![0.0f32; w * h];
    // Column range of the data window inside the display window.
    let x0 = ox.max(0);
    let x1 = (ox + lw as i64).min(w as i64);
    if x1 <= x0 {
        return plane;
    }
    for ly in 0..lh {
        let y = oy + ly as i64;
        if y < 0 || y >= h as i64 {
            continue;
        }
        let src = ly * lw + (x0 - ox) as usize;
        let dst = y as usize * w + x0 as usize;
        let n = (x1 - x0) as usize;
        plane[dst..dst + n].copy_from_slice(&values[src..src + n]);
    }
    plane
}

/// One layer to write: the image's channels `0..channels.len()` are stored as
/// `name.channels[i]` (`channels[i]` alone at the top level, `name = ""`).
#[derive(Debug, Clone, Copy)]
pub struct OutputLayer<'a> {
    pub name: &'a str,
    pub image: &'a Image,
    pub channels: &'a [&'a str],
}

fn check_image(file: &str, layer: &str, image: &Image, suffixes: &[&str], w: usize, h: usize) -> Result<()> {
    let shown = if layer.is_empty() { "(top level)" } else { layer };
    if (image.width, image.height) != (w, h) {
        return Err(Error::io(
            file,
            format!("layer '{shown}' is {}x{} but the file is {w}x{h}", image.width, image.height),
        ));
    }
    if suffixes.len() > image.channels {
        return Err(Error::io(
            file,
            format!(
                "layer '{shown}' channel '{}': the image has only {} channel(s)",
                suffixes[image.channels], image.channels
            ),
        ));
    }
    Ok(())
}

fn text(file: &str, s: &str) -> Result<Text> {
    Text::new_or_none(s).ok_or_else(|| Error::io(file, format!("channel or attribute name '{s}' is not Latin-1 text")))
}

fn samples(plane: Vec<f32>, precision: Precision) -> FlatSamples {
    match precision {
        Precision::Float => FlatSamples::F32(plane),
        Precision::Half => FlatSamples::F16(plane.into_iter().map(x::f16::from_f32).collect()),
    }
}

/// Writes a single-part multilayer EXR holding the given layers.
pub fn write_layers(
    path: impl AsRef<Path>,
    width: usize,
    height: usize,
    layers: &[OutputLayer],
    precision: Precision,
) -> Result<()> {
    let path = path.as_ref();
    let file = path.display().to_string();
    let mut set = ChannelSet::new(width, height, file.clone());
    for l in layers {
        check_image(&file, l.name, l.image, l.channels, width, height)?;
        for (i, suffix) in l.channels.iter().enumerate() {
            let full = join(l.name, suffix);
            if set.contains(&full) {
                return Err(Error::io(&file, format!("channel '{full}' is given twice")));
            }
            let plane: Vec<f32> = l.image.data.iter().skip(i).step_by(l.image.channels).copied().collect();
            set.insert(full, plane, SampleKind::Float)?;
        }
    }
    write_channels(path, &set, precision)
}

/// Writes every channel of a set, and its custom attributes, as one single-part EXR.
pub fn write_channels(path: impl AsRef<Path>, set: &ChannelSet, precision: Precision) -> Result<()> {
    let path = path.as_ref();
    let file = path.display().to_string();
    let bytes = encode_channels(&file, set, precision)?;
    std::fs::write(path, bytes).map_err(|e| Error::io(&file, e))
}

/// Encodes a channel set as the bytes of a single-part EXR; `file` names it in errors.
pub fn encode_channels(file: &str, set: &ChannelSet, precision: Precision) -> Result<Vec<u8>> {
    if set.width == 0 || set.height == 0 {
        return Err(Error::io(file, format!("cannot write an empty {}x{} image", set.width, set.height)));
    }
    if set.is_empty() {
        return Err(Error::io(file, "no channels to write"));
    }
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    for (name, plane) in &set.channels {
        list.push(AnyChannel::new(text(file, name)?, samples(plane.clone(), precision)));
    }
    let mut attrs = LayerAttributes::default();
    for (k, v) in &set.attributes {
        attrs.other.insert(text(file, k)?, v.clone());
    }
    let layer = Layer::new((set.width, set.height), attrs, Encoding::SMALL_LOSSLESS, AnyChannels::sort(list));
    let image = x::Image::from_layer(layer);
    let mut out = Cursor::new(Vec::new());
    x::WritableImage::write(&image)
        .to_buffered(&mut out)
        .map_err(|e| Error::io(file, format!("writing OpenEXR failed: {e}")))?;
    Ok(out.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn places_data_windows_inside_the_display_window() {
        // 2x2 data window at offset (1, -1) in a 3x2 display window.
        let v = [1.0, 2.0, 3.0, 4.0];
        let p = place(&v, 2, 2, 1, -1, 3, 2);
        assert_eq!(p, vec![0.0, 3.0, 4.0, 0.0, 0.0, 0.0]);
        let p = place(&v, 2, 2, -1, 1, 3, 2);
        assert_eq!(p, vec![0.0, 0.0, 0.0, 2.0, 0.0, 0.0]);
        assert_eq!(place(&v, 2, 2, 5, 0, 3, 2), vec![0.0; 6]);
    }

    #[test]
    fn qualifies_multi_part_channels_once() {
        assert_eq!(qualify(true, "ViewLayer.Combined", "R"), "ViewLayer.Combined.R");
        assert_eq!(qualify(true, "ViewLayer.Combined", "ViewLayer.Combined.R"), "ViewLayer.Combined.R");
        assert_eq!(qualify(false, "rgba", "R"), "R");
        assert_eq!(split_channel_name("ViewLayer.Diffuse Direct.R"), ("ViewLayer.Diffuse Direct", "R"));
        assert_eq!(split_channel_name("A"), ("", "A"));
    }
}
