//! OpenEXR files as flat sets of named `f32` planes.
//!
//! [`ChannelSet::read`] reads any scan-line or tiled OpenEXR file — single-part or
//! multi-part, f16/f32/u32 channels, any data window — into one `f32` plane per channel,
//! keyed by the channel's *full path* (`ViewLayer.Diffuse Direct.R`, or `R` at the top
//! level). In a multi-part file each channel is qualified with its part name, unless the
//! channel name already starts with it (`part.`), so a Blender 5 multi-part file maps to
//! the same names as the single-part ("interleaved") file of the same passes.
//!
//! [`ChannelSet::read_with`] reads the header first and only the planes a selection asks
//! for (a frame's mapped passes, say): the set still lists every channel of the file
//! ([`ChannelSet::names`], [`ChannelSet::layers`], [`ChannelSet::kind`]), but
//! [`ChannelSet::get`] has planes for the selected ones only. Files are read through a
//! buffered reader, never held whole in memory.
//!
//! Geometry: every plane covers the file's *display window*, row 0 at the top. A part's
//! data window is placed at its offset inside the display window; display-window pixels
//! that no data window covers read 0, and data outside the display window is dropped.
//! Only the largest resolution level is read; deep data and subsampled channels are
//! reported as errors. u32 samples are converted to `f32` (exact below 2²⁴).
//!
//! Writing ([`write_layers`], [`write_channels`]) produces one single-part multilayer file
//! (ZIP compression, scan lines), every channel in f16 or f32 as asked (or, with
//! [`Precision::AsStored`], as each channel's [`SampleKind`] says).

use crate::core::error::{Error, Result};
use crate::core::image::Image;
use ::exr::block::lines::LineRef;
use ::exr::image::read::any_channels::{ReadAnyChannels, SamplesReader};
use ::exr::image::read::samples::{FlatSamplesReader, ReadFlatSamples};
use ::exr::meta::header::Header;
use ::exr::meta::MetaData;
use ::exr::prelude as x;
use ::exr::prelude::traits::*;
use ::exr::prelude::{
    AnyChannel, AnyChannels, ChannelDescription, Encoding, FlatSamples, Layer, LayerAttributes, SampleType, SmallVec,
    Text,
};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::io::{BufReader, Cursor, Read, Seek, SeekFrom};
use std::path::Path;

/// Largest number of samples (all channels read, in the display-window planes and in the
/// data windows the decoder fills) a file may expand to by default: 512 Mi samples, 2 GiB
/// of `f32` planes. A 3840×2160 frame of 40 channels reads 332 Mi. The environment variable
/// `SHAPECOMP_MAX_SAMPLES` (a number of samples) raises or lowers it ([`max_samples`]).
pub const MAX_SAMPLES: u64 = 1 << 29;

/// The sample budget of [`ChannelSet`] reads: `SHAPECOMP_MAX_SAMPLES` when it is set to a
/// positive integer, else [`MAX_SAMPLES`].
pub fn max_samples() -> u64 {
    std::env::var("SHAPECOMP_MAX_SAMPLES")
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
        .filter(|&n| n > 0)
        .unwrap_or(MAX_SAMPLES)
}

/// Where a file that failed to decode is damaged: "part P, chunk K (…): what", the first
/// chunk (in file order) that cannot be read or decompressed, or `None` if every chunk
/// decodes (the failure lies elsewhere). Runs only after a failed read, one chunk at a
/// time: each block is decompressed and dropped, and the headers were checked against the
/// file before, so its work is bounded by the file.
fn first_damaged_chunk(reader: impl Read + Seek) -> Option<String> {
    use ::exr::block::chunk::CompressedBlock;
    use ::exr::block::UncompressedBlock;
    let blocks = ::exr::block::read(reader, false).ok()?;
    let meta = blocks.meta_data().clone();
    let chunks = blocks.all_chunks(false).ok()?;
    let total = chunks.size_hint().0;
    for (k, chunk) in chunks.enumerate() {
        let chunk = match chunk {
            Ok(c) => c,
            Err(e) => return Some(format!("chunk {k} of {total} (in file order) cannot be read: {e}")),
        };
        let part = chunk.layer_index;
        let place = match &chunk.compressed_block {
            CompressedBlock::ScanLine(b) => format!("scan lines from y = {}", b.y_coordinate),
            CompressedBlock::Tile(t) => format!("tile {:?}", t.coordinates.tile_index),
            _ => "deep data".to_string(),
        };
        if let Err(e) = UncompressedBlock::decompress_chunk(chunk, &meta, false) {
            return Some(format!("part {part}, chunk {k} of {total} ({place}): {e}"));
        }
    }
    None
}

/// The most a codec can shrink pixel data, as a ratio of raw to stored bytes, with a margin:
/// a header whose data window holds more raw bytes than the file times this can hold is
/// refused before anything is allocated. Deflate (ZIP, ZIPS, PXR24 after its conversion)
/// stops at ~1032:1, RLE at 64:1 (a 128-byte run in 2 bytes), B44 at 32:14 and B44A at 32:3;
/// PIZ and DWA, whose flat images can shrink further, are not bounded (the sample budget
/// still is).
fn max_compression_ratio(c: x::Compression) -> u64 {
    match c {
        x::Compression::Uncompressed => 1,
        x::Compression::RLE => 130,
        x::Compression::B44 => 3,
        x::Compression::B44A => 11,
        x::Compression::ZIP1 | x::Compression::ZIP16 | x::Compression::PXR24 => 1100,
        _ => u64::MAX,
    }
}

/// Refuses headers that cannot describe this file (checked before any allocation): each
/// part's offset table (8 bytes a chunk) must fit in the file, and so must its data window's
/// raw bytes shrunk by the best ratio its compression allows. `budget` bounds the samples
/// the wanted channels' data windows decode to.
fn check_headers(
    source: &str,
    file_len: u64,
    headers: &[Header],
    multi_part: bool,
    wanted: &BTreeSet<String>,
    budget: u64,
) -> Result<()> {
    let mut decoded: u64 = 0;
    for (i, h) in headers.iter().enumerate() {
        let part = h.own_attributes.layer_name.as_ref().map_or_else(|| format!("{i}"), |n| format!("'{n}'"));
        let (lw, lh) = (h.layer_size.x() as u64, h.layer_size.y() as u64);
        let area = lw.checked_mul(lh);
        let table = (h.chunk_count as u64).checked_mul(8);
        if table.is_none_or(|t| t > file_len) {
            return Err(Error::io(
                source,
                format!(
                    "part {part}: its header claims {} chunks ({lw}x{lh} data window), an offset table larger than the \
                     {file_len}-byte file: the header is damaged",
                    h.chunk_count
                ),
            ));
        }
        let bytes_per_pixel: u64 = h.channels.list.iter().map(|c| c.sample_type.bytes_per_sample() as u64).sum();
        let raw = area.and_then(|a| a.checked_mul(bytes_per_pixel));
        let ratio = max_compression_ratio(h.compression);
        if raw.is_none_or(|r| r / ratio > file_len) {
            return Err(Error::io(
                source,
                format!(
                    "part {part}: its {lw}x{lh} data window of {} channels holds more pixel data than {} file of \
                     {file_len} bytes can: the header is damaged",
                    h.channels.list.len(),
                    match h.compression {
                        x::Compression::Uncompressed => "an uncompressed".to_string(),
                        c => format!("a {c:?}-compressed"),
                    }
                ),
            ));
        }
        let n = h.channels.list.iter().filter(|c| wanted.contains(&full_name(multi_part, h, c))).count() as u64;
        decoded = area.and_then(|a| a.checked_mul(n)).and_then(|d| d.checked_add(decoded)).unwrap_or(u64::MAX);
        if decoded > budget {
            return Err(Error::io(
                source,
                format!(
                    "part {part}: its {lw}x{lh} data window with the channels read is more than {budget} samples \
                     (SHAPECOMP_MAX_SAMPLES raises the limit)"
                ),
            ));
        }
    }
    Ok(())
}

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
    /// Each channel as its [`SampleKind`] says: half channels as half, float and uint
    /// channels as float (as Blender writes colour and data passes).
    AsStored,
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

/// The channels of one EXR file as full-frame `f32` planes.
///
/// Every channel of the file is listed (names, kinds, layers); a set read with
/// [`ChannelSet::read_with`] holds the planes of the selected channels only.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelSet {
    pub width: usize,
    pub height: usize,
    /// The file (or buffer) the channels came from, for messages.
    pub source: String,
    /// Custom header attributes (those the exr crate does not decode into fields), of all
    /// parts; written back by [`write_channels`].
    pub attributes: BTreeMap<String, x::AttributeValue>,
    /// The planes read (or inserted), by full path.
    channels: BTreeMap<String, Vec<f32>>,
    /// Every channel listed, by full path, with its sample type.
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

    /// Reads an EXR file, every channel.
    pub fn read(path: impl AsRef<Path>) -> Result<ChannelSet> {
        Self::read_with(path, |set| Ok(set.names().map(str::to_string).collect()))
    }

    /// Reads an EXR file's header, then the planes of the channels `select` names. `select`
    /// is given the set before any plane is read (every channel listed, no plane held); names
    /// it returns that the file does not have are ignored, and an empty selection reads no
    /// pixels at all. The result lists every channel of the file.
    pub fn read_with(
        path: impl AsRef<Path>,
        select: impl FnOnce(&ChannelSet) -> Result<BTreeSet<String>>,
    ) -> Result<ChannelSet> {
        let path = path.as_ref();
        let file = std::fs::File::open(path).map_err(|e| Error::io(path.display(), e))?;
        Self::from_reader(BufReader::new(file), path.display().to_string(), select)
    }

    /// Reads an EXR file held in memory, every channel; `source` names it in errors.
    pub fn from_bytes(bytes: &[u8], source: impl Into<String>) -> Result<ChannelSet> {
        Self::from_reader(Cursor::new(bytes), source.into(), |set| Ok(set.names().map(str::to_string).collect()))
    }

    fn from_reader(
        mut reader: impl Read + Seek,
        source: String,
        select: impl FnOnce(&ChannelSet) -> Result<BTreeSet<String>>,
    ) -> Result<ChannelSet> {
        let unreadable = |e: x::Error| Error::io(&source, format!("not a readable OpenEXR file: {e}"));
        let meta = MetaData::read_from_buffered(&mut reader, false).map_err(unreadable)?;
        let first = meta.headers.first().ok_or_else(|| Error::io(&source, "not a readable OpenEXR file: no header"))?;
        let display = first.shared_attributes.display_window;
        let (width, height) = (display.size.x(), display.size.y());
        if width == 0 || height == 0 {
            return Err(Error::io(&source, format!("empty display window {width}x{height}")));
        }
        let multi_part = meta.headers.len() > 1;
        let mut set = ChannelSet::new(width, height, source.clone());
        for (k, v) in &first.shared_attributes.other {
            set.attributes.insert(k.to_string(), v.clone());
        }
        for header in &meta.headers {
            for (k, v) in &header.own_attributes.other {
                set.attributes.insert(k.to_string(), v.clone());
            }
            for channel in &header.channels.list {
                let full = full_name(multi_part, header, channel);
                let kind = match channel.sample_type {
                    SampleType::F16 => SampleKind::Half,
                    SampleType::F32 => SampleKind::Float,
                    SampleType::U32 => SampleKind::Uint,
                };
                if set.kinds.insert(full.clone(), kind).is_some() {
                    return Err(Error::io(&set.source, format!("channel '{full}' appears twice")));
                }
            }
        }

        let mut wanted = select(&set)?;
        wanted.retain(|n| set.kinds.contains_key(n));
        let budget = max_samples();
        let total = (width as u64).checked_mul(height as u64).and_then(|a| a.checked_mul(wanted.len() as u64));
        if total.is_none_or(|n| n > budget) {
            return Err(Error::io(
                &set.source,
                format!(
                    "{width}x{height} pixels x {} channels is more than {budget} samples, larger than this tool reads \
                     by default (SHAPECOMP_MAX_SAMPLES raises the limit)",
                    wanted.len()
                ),
            ));
        }
        let file_len = reader.seek(SeekFrom::End(0)).map_err(|e| Error::io(&source, e))?;
        check_headers(&set.source, file_len, &meta.headers, multi_part, &wanted, budget)?;
        for header in &meta.headers {
            for channel in header.channels.list.iter().filter(|c| c.sampling != x::Vec2(1, 1)) {
                let full = full_name(multi_part, header, channel);
                // The decoder refuses a file with any subsampled channel, read or not.
                if !wanted.is_empty() {
                    return Err(Error::io(
                        &set.source,
                        format!(
                            "channel '{full}' is subsampled ({}x{}); subsampled channels are not supported",
                            channel.sampling.x(),
                            channel.sampling.y()
                        ),
                    ));
                }
            }
        }
        if wanted.is_empty() {
            return Ok(set);
        }

        reader.seek(SeekFrom::Start(0)).map_err(|e| Error::io(&source, e))?;
        let read = ReadAnyChannels { read_samples: ReadWanted { multi_part, wanted } }
            .all_layers()
            .all_attributes()
            .from_buffered(&mut reader);
        let image = match read {
            Ok(image) => image,
            // The decoder does not say where it failed: find the chunk for the message.
            Err(e) => {
                let at = reader.seek(SeekFrom::Start(0)).ok().and_then(|_| first_damaged_chunk(&mut reader));
                return Err(match at {
                    Some(at) => Error::io(&source, format!("not a readable OpenEXR file: {at}")),
                    None => unreadable(e),
                });
            }
        };
        // Each plane is converted (and its file samples freed) in turn, so the file's samples
        // and the planes are never all held twice.
        for layer in image.layer_data {
            let part = layer.attributes.layer_name.as_ref().map(Text::to_string).unwrap_or_default();
            let ox = i64::from(layer.attributes.layer_position.x()) - i64::from(display.position.x());
            let oy = i64::from(layer.attributes.layer_position.y()) - i64::from(display.position.y());
            let (lw, lh) = (layer.size.x(), layer.size.y());
            for channel in layer.channel_data.list {
                let Some(samples) = channel.sample_data else { continue };
                let full = qualify(multi_part, &part, &channel.name.to_string());
                if samples.len() != lw * lh {
                    return Err(Error::io(
                        &set.source,
                        format!("channel '{full}' holds {} samples for a {lw}x{lh} data window", samples.len()),
                    ));
                }
                let values = match samples {
                    FlatSamples::F16(v) => v.into_iter().map(x::f16::to_f32).collect(),
                    FlatSamples::F32(v) => v,
                    FlatSamples::U32(v) => v.into_iter().map(|u| u as f32).collect(),
                };
                set.channels.insert(full, place(values, lw, lh, ox, oy, width, height));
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

    /// The plane of a channel, by full path (`None` if absent or not read).
    pub fn get(&self, name: &str) -> Option<&[f32]> {
        self.channels.get(name).map(Vec::as_slice)
    }

    /// Removes a channel's plane and returns it; the channel stays listed.
    pub(crate) fn take_plane(&mut self, name: &str) -> Option<Vec<f32>> {
        self.channels.remove(name)
    }

    /// How the channel was stored.
    pub fn kind(&self, name: &str) -> Option<SampleKind> {
        self.kinds.get(name).copied()
    }

    /// Whether the set lists the channel (its plane may not have been read).
    pub fn contains(&self, name: &str) -> bool {
        self.kinds.contains_key(name)
    }

    /// Full channel paths, sorted (every channel listed, read or not).
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.kinds.keys().map(String::as_str)
    }

    pub fn len(&self) -> usize {
        self.kinds.len()
    }

    pub fn is_empty(&self) -> bool {
        self.kinds.is_empty()
    }

    /// Channels grouped by layer (everything before the last `.`), layers sorted by name.
    pub fn layers(&self) -> Vec<LayerInfo> {
        let mut map: BTreeMap<&str, Vec<String>> = BTreeMap::new();
        for name in self.kinds.keys() {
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
                    let what = if self.contains(n) { "did not read channel" } else { "has no channel" };
                    Error::missing(
                        buffer,
                        format!("{} {what} '{n}'; layers in the file: {}", self.source, self.layer_summary()),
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

/// The full path of a channel of a part.
fn full_name(multi_part: bool, header: &Header, channel: &ChannelDescription) -> String {
    let part = header.own_attributes.layer_name.as_ref().map(Text::to_string).unwrap_or_default();
    qualify(multi_part, &part, &channel.name.to_string())
}

/// Reads the flat samples of the wanted channels only: the others get no storage, and
/// blocks holding none of the wanted channels are not decompressed.
struct ReadWanted {
    multi_part: bool,
    wanted: BTreeSet<String>,
}

struct WantedReader(Option<FlatSamplesReader>);

impl ReadSamples for ReadWanted {
    type Reader = WantedReader;

    fn create_sample_reader(&self, header: &Header, channel: &ChannelDescription) -> x::Result<WantedReader> {
        if self.wanted.contains(&full_name(self.multi_part, header, channel)) {
            ReadFlatSamples.create_sample_reader(header, channel).map(|r| WantedReader(Some(r)))
        } else {
            Ok(WantedReader(None))
        }
    }
}

impl SamplesReader for WantedReader {
    type Samples = Option<FlatSamples>;

    fn filter_block(&self, tile: ::exr::block::chunk::TileCoordinates) -> bool {
        self.0.as_ref().is_some_and(|r| r.filter_block(tile))
    }

    fn read_line(&mut self, line: LineRef<'_>) -> ::exr::error::UnitResult {
        self.0.as_mut().map_or(Ok(()), |r| r.read_line(line))
    }

    fn into_samples(self) -> Option<FlatSamples> {
        self.0.map(FlatSamplesReader::into_samples)
    }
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

/// Copies a `lw × lh` data window at offset `(ox, oy)` into a zeroed `w × h` plane (or
/// returns it as it is when it is the display window).
fn place(values: Vec<f32>, lw: usize, lh: usize, ox: i64, oy: i64, w: usize, h: usize) -> Vec<f32> {
    if ox == 0 && oy == 0 && lw == w && lh == h {
        return values;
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

/// One channel's samples for the file: half when `precision` (or, with
/// [`Precision::AsStored`], the channel's `kind`) says so, else float.
fn samples(values: impl Iterator<Item = f32>, precision: Precision, kind: SampleKind) -> FlatSamples {
    match (precision, kind) {
        (Precision::Half, _) | (Precision::AsStored, SampleKind::Half) => {
            FlatSamples::F16(values.map(x::f16::from_f32).collect())
        }
        _ => FlatSamples::F32(values.collect()),
    }
}

/// Writes a single-part multilayer EXR holding the given layers. Each channel is copied
/// once, straight into the samples the encoder takes.
pub fn write_layers(
    path: impl AsRef<Path>,
    width: usize,
    height: usize,
    layers: &[OutputLayer],
    precision: Precision,
) -> Result<()> {
    let path = path.as_ref();
    let file = path.display().to_string();
    let mut names = BTreeSet::new();
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    for l in layers {
        check_image(&file, l.name, l.image, l.channels, width, height)?;
        for (i, suffix) in l.channels.iter().enumerate() {
            let full = join(l.name, suffix);
            if !names.insert(full.clone()) {
                return Err(Error::io(&file, format!("channel '{full}' is given twice")));
            }
            let values = l.image.data.iter().skip(i).step_by(l.image.channels).copied();
            list.push(AnyChannel::new(text(&file, &full)?, samples(values, precision, SampleKind::Float)));
        }
    }
    let bytes = encode(&file, width, height, list, LayerAttributes::default())?;
    std::fs::write(path, bytes).map_err(|e| Error::io(&file, e))
}

/// Writes every plane of a set, and its custom attributes, as one single-part EXR.
pub fn write_channels(path: impl AsRef<Path>, set: &ChannelSet, precision: Precision) -> Result<()> {
    let path = path.as_ref();
    let file = path.display().to_string();
    let bytes = encode_channels(&file, set, precision)?;
    std::fs::write(path, bytes).map_err(|e| Error::io(&file, e))
}

/// Encodes the planes of a channel set as the bytes of a single-part EXR; `file` names it
/// in errors.
pub fn encode_channels(file: &str, set: &ChannelSet, precision: Precision) -> Result<Vec<u8>> {
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    for (name, plane) in &set.channels {
        let kind = set.kind(name).unwrap_or(SampleKind::Float);
        list.push(AnyChannel::new(text(file, name)?, samples(plane.iter().copied(), precision, kind)));
    }
    let mut attrs = LayerAttributes::default();
    for (k, v) in &set.attributes {
        attrs.other.insert(text(file, k)?, v.clone());
    }
    encode(file, set.width, set.height, list, attrs)
}

fn encode(
    file: &str,
    width: usize,
    height: usize,
    list: SmallVec<[AnyChannel<FlatSamples>; 4]>,
    attrs: LayerAttributes,
) -> Result<Vec<u8>> {
    if width == 0 || height == 0 {
        return Err(Error::io(file, format!("cannot write an empty {width}x{height} image")));
    }
    if list.is_empty() {
        return Err(Error::io(file, "no channels to write"));
    }
    let layer = Layer::new((width, height), attrs, Encoding::SMALL_LOSSLESS, AnyChannels::sort(list));
    let image = x::Image::from_layer(layer);
    let mut out = Cursor::new(Vec::new());
    x::WritableImage::write(&image)
        .to_buffered(&mut out)
        .map_err(|e| Error::io(file, format!("writing OpenEXR failed: {e}")))?;
    let mut bytes = out.into_inner();
    sort_header_attributes(&mut bytes);
    Ok(bytes)
}

/// Puts the attributes of a single-part file's header in name order, in place.
///
/// The exr crate keeps custom attributes in a `HashMap` and writes them in its iteration
/// order, which changes from one map to the next: the same image would otherwise be written
/// as different bytes. The header keeps its length, so the offset table after it stays
/// valid. A header that does not parse as expected (multi-part, truncated) is left as it is.
fn sort_header_attributes(bytes: &mut [u8]) {
    const MULTI_PART: u8 = 0x10; // bit 12 of the version field: byte 5, bit 4
    if bytes.len() < 8 || bytes[..4] != [0x76, 0x2f, 0x31, 0x01] || bytes[5] & MULTI_PART != 0 {
        return;
    }
    let nul = |from: usize| bytes.get(from..)?.iter().position(|&b| b == 0).map(|p| from + p);
    let mut spans = Vec::new();
    let mut at = 8;
    loop {
        match bytes.get(at) {
            None => return,
            Some(0) => break,
            Some(_) => {}
        }
        let Some(name_end) = nul(at) else { return };
        let Some(type_end) = nul(name_end + 1) else { return };
        let Some(size) = bytes.get(type_end + 1..type_end + 5) else { return };
        let size = i32::from_le_bytes([size[0], size[1], size[2], size[3]]);
        let Ok(size) = usize::try_from(size) else { return };
        let end = type_end + 5 + size;
        if end > bytes.len() {
            return;
        }
        spans.push((at, name_end, end));
        at = end;
    }
    let (start, header_end) = (8, at);
    let mut sorted: Vec<&(usize, usize, usize)> = spans.iter().collect();
    sorted.sort_by(|a, b| bytes[a.0..a.1].cmp(&bytes[b.0..b.1]));
    let reordered: Vec<u8> = sorted.iter().flat_map(|&&(s, _, e)| bytes[s..e].iter().copied()).collect();
    bytes[start..header_end].copy_from_slice(&reordered);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn places_data_windows_inside_the_display_window() {
        // 2x2 data window at offset (1, -1) in a 3x2 display window.
        let v = [1.0, 2.0, 3.0, 4.0];
        let p = place(v.to_vec(), 2, 2, 1, -1, 3, 2);
        assert_eq!(p, vec![0.0, 3.0, 4.0, 0.0, 0.0, 0.0]);
        let p = place(v.to_vec(), 2, 2, -1, 1, 3, 2);
        assert_eq!(p, vec![0.0, 0.0, 0.0, 2.0, 0.0, 0.0]);
        assert_eq!(place(v.to_vec(), 2, 2, 5, 0, 3, 2), vec![0.0; 6]);
        assert_eq!(place(v.to_vec(), 2, 2, 0, 0, 2, 2), v.to_vec());
    }

    #[test]
    fn the_same_set_is_always_written_as_the_same_bytes() {
        // Custom attributes go through a HashMap of the exr crate, whose order changes
        // from one map to the next.
        let mut set = ChannelSet::new(3, 2, "mem.exr");
        set.insert("R", vec![0.5; 6], SampleKind::Float).unwrap();
        for k in 0..12 {
            set.attributes.insert(format!("test.attribute{k}"), x::AttributeValue::I32(k));
        }
        let first = encode_channels("mem.exr", &set, Precision::Float).unwrap();
        for _ in 0..16 {
            assert_eq!(encode_channels("mem.exr", &set, Precision::Float).unwrap(), first);
        }
        let back = ChannelSet::from_bytes(&first, "mem.exr").unwrap();
        assert_eq!(back.attributes.len(), 12);
        assert_eq!(back.get("R").unwrap(), &[0.5; 6][..]);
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
