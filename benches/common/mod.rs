//! Shared helpers of the bench binaries: a median timer, a small deterministic RNG, the
//! machine, and the memory-streaming floor that recompositing is measured against.
#![allow(dead_code)]

use rayon::prelude::*;
use shapecomp::core::camera::reflect_view;
use shapecomp::core::environments::Environments;
use shapecomp::core::frame::{Channels, FrameInputs};
use shapecomp::core::image::{Image, ImageView};
use shapecomp::core::reflection::MapGeometry;
use std::time::Instant;

/// Whether the binary runs under `cargo bench` (which passes `--bench`); under `cargo test`
/// the benches only check, with one run each, that they work.
pub fn full_run() -> bool {
    std::env::args().any(|a| a == "--bench")
}

/// Median and minimum wall time of `runs` calls of `f` (after one warm-up call), in ms;
/// a single call when not under `cargo bench`.
pub fn time_ms<F: FnMut()>(runs: usize, mut f: F) -> (f64, f64) {
    let runs = if full_run() { runs } else { 1 };
    f();
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    (t[t.len() / 2], t[0])
}

/// The time of one call of `f`, in ms.
pub fn time_once<F: FnMut()>(f: &mut F) -> f64 {
    let s = Instant::now();
    f();
    s.elapsed().as_secs_f64() * 1e3
}

/// Median and quartiles of a sample.
pub struct Quartiles {
    pub lower: f64,
    pub median: f64,
    pub upper: f64,
}

impl Quartiles {
    pub fn of(mut v: Vec<f64>) -> Quartiles {
        v.sort_by(f64::total_cmp);
        let at = |q: usize| v[(v.len() - 1) * q / 4];
        Quartiles { lower: at(1), median: at(2), upper: at(3) }
    }
}

/// A small deterministic generator (xorshift64*), so benches need no extra crate.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_f32(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 40) as f32) / (1u64 << 24) as f32
    }
}

/// FNV-1a over the little-endian bytes of 32-bit words: a fingerprint of a result, so that
/// two binaries can be checked to give the same bytes.
pub struct Fingerprint(pub u64);

impl Fingerprint {
    pub fn new() -> Fingerprint {
        Fingerprint(0xcbf2_9ce4_8422_2325)
    }

    pub fn add(&mut self, bits: u32) {
        for b in bits.to_le_bytes() {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x100_0000_01b3);
        }
    }

    pub fn add_f32s(&mut self, v: &[f32]) {
        v.iter().for_each(|x| self.add(x.to_bits()));
    }
}

/// The machine, for the tables.
pub fn machine() -> String {
    let threads = rayon::current_num_threads();
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    format!("{cpu}, {threads} threads")
}

/// Independent sums per row of the streaming floor: enough for the compiler to add whole
/// vector registers without waiting on one another, so that the floor is bound by memory and
/// not by its own additions.
const FLOOR_LANES: usize = 16;

/// The memory-streaming floor of a kernel that reads `inputs` and writes `out` in parallel
/// rows: every input sample is read once and every output sample written once, with no
/// more arithmetic than a sum in [`FLOOR_LANES`] independent lanes. On a machine whose
/// caches hold the whole frame, a per-pixel sum over each image's channels (the floor's
/// first form) was bound by its own additions at 6 GB/s where this one streams at
/// twice that (docs/speed.md).
pub fn streaming_floor(inputs: &[&Image], out: &mut Image) {
    let (w, c_out) = (out.width, out.channels);
    out.data.par_chunks_mut(w * c_out).enumerate().for_each(|(y, row)| {
        let mut acc = [0.0f32; FLOOR_LANES];
        for img in inputs {
            let c = img.channels;
            add_into_lanes(&mut acc, &img.data[y * w * c..(y + 1) * w * c]);
        }
        write_lanes(row, &acc);
    });
}

/// Adds the samples of `src` into the lanes `acc`, [`FLOOR_LANES`] at a time (the rest into
/// the first lane).
#[inline(always)]
fn add_into_lanes(acc: &mut [f32; FLOOR_LANES], src: &[f32]) {
    let chunks = src.chunks_exact(FLOOR_LANES);
    acc[0] += chunks.remainder().iter().sum::<f32>();
    for chunk in chunks {
        for (a, v) in acc.iter_mut().zip(chunk) {
            *a += v;
        }
    }
}

/// Writes the lanes `acc` over `row`, repeated.
#[inline(always)]
fn write_lanes(row: &mut [f32], acc: &[f32; FLOOR_LANES]) {
    let mut out_chunks = row.chunks_exact_mut(FLOOR_LANES);
    for o in &mut out_chunks {
        o.copy_from_slice(acc);
    }
    let rest = out_chunks.into_remainder();
    let n = rest.len();
    rest.copy_from_slice(&acc[..n]);
}

/// The floor as the tables before 2026-12-18 evening measured it: for each input, a sum
/// over each pixel's channels added into the pixel's first output sample. It reads and
/// writes the same bytes as [`streaming_floor`], but where the caches hold the whole frame
/// its additions, not memory, set its speed; kept as a row so that those tables' ratios can
/// be related to today's.
pub fn per_pixel_floor(inputs: &[&Image], out: &mut Image) {
    let (w, c_out) = (out.width, out.channels);
    out.data.par_chunks_mut(w * c_out).enumerate().for_each(|(y, row)| {
        row.fill(0.0);
        for img in inputs {
            let c = img.channels;
            let src = &img.data[y * w * c..(y + 1) * w * c];
            for (o, px) in row.chunks_exact_mut(c_out).zip(src.chunks_exact(c)) {
                o[0] += px.iter().sum::<f32>();
            }
        }
    });
}

/// Pixels per chunk of [`texel_floor`]: as many as the recompositing kernel's chunks.
const TEXEL_FLOOR_CHUNK: usize = 64;

/// The bytes of a map texel that [`texel_floor`] reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TexelBytes {
    /// The maps as they are: R and the distance to covered directions in four f32.
    Sixteen,
    /// Half of that, the traffic of a map stored in half precision: the same texel indices
    /// into a map of 8-byte texels (the first half of each map's bytes, read as pairs).
    Eight,
}

/// [`streaming_floor`] plus the memory traffic of one bilinear lookup per pixel, which a
/// recompositing of both terms cannot do without: a chunk of 64 pixels at a time, each
/// input's samples of the chunk are summed, then the four texels of each pixel's footprint,
/// `footprints[y * width + x]` ([`Footprint`]) into `maps`. As the kernel does, the input
/// lines two chunks ahead and the footprints' lines of the next chunk are requested while a
/// chunk is read. No arithmetic finds the footprints: they are given, at the cost of reading
/// 4 bytes a pixel that the kernel does not (about 3 % of the floor's 120–140).
pub fn texel_floor(
    inputs: &[&Image],
    out: &mut Image,
    maps: &[(&[glam::Vec4], usize)],
    footprints: &[Footprint],
    bytes: TexelBytes,
) {
    let (w, c_out) = (out.width, out.channels);
    #[cfg(target_arch = "x86_64")]
    let sse = pulp::core_arch::x86::Sse::try_new();
    let request = |p: *const f32| {
        #[cfg(target_arch = "x86_64")]
        if let Some(sse) = sse {
            sse._mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p.cast());
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = p;
    };
    // Each map as f32 texels of 4 or 2 floats, and its size.
    let floats = match bytes {
        TexelBytes::Sixteen => 4,
        TexelBytes::Eight => 2,
    };
    let maps: Vec<(&[f32], usize)> = maps.iter().map(|&(t, size)| (bytemuck::cast_slice(t), size)).collect();
    out.data.par_chunks_mut(w * c_out).enumerate().for_each(|(y, row)| {
        let mut acc = [0.0f32; FLOOR_LANES];
        let fp = &footprints[y * w..(y + 1) * w];
        let taps = |base: u32, size: usize| {
            let base = base as usize;
            [base, base + 1, base + size, base + size + 1].map(|i| i * floats)
        };
        for x0 in (0..w).step_by(TEXEL_FLOOR_CHUNK) {
            let x1 = (x0 + TEXEL_FLOOR_CHUNK).min(w);
            let (a0, a1) = ((x0 + 2 * TEXEL_FLOOR_CHUNK).min(w), (x1 + 2 * TEXEL_FLOOR_CHUNK).min(w));
            for img in inputs {
                let c = img.channels;
                img.data[(y * w + a0) * c..(y * w + a1) * c].chunks(16).for_each(|l| request(l.as_ptr()));
            }
            for (m, base) in (x1..(x1 + TEXEL_FLOOR_CHUNK).min(w)).filter_map(|x| fp[x].get()) {
                let (texels, size) = maps[m as usize];
                taps(base, size).iter().for_each(|&i| request(texels.as_ptr().wrapping_add(i)));
            }
            for img in inputs {
                let c = img.channels;
                add_into_lanes(&mut acc, &img.data[(y * w + x0) * c..(y * w + x1) * c]);
            }
            // The texels are added as vectors, in a tree, so that no chain of additions
            // sets the pace.
            for (x, f) in (x0..x1).zip(&fp[x0..x1]) {
                let Some((m, base)) = f.get() else { continue };
                let (texels, size) = maps[m as usize];
                let [a, b, c, d] = taps(base, size);
                acc[x % FLOOR_LANES] += match bytes {
                    TexelBytes::Sixteen => {
                        let t = |i: usize| glam::Vec4::from_slice(&texels[i..i + 4]);
                        ((t(a) + t(b)) + (t(c) + t(d))).element_sum()
                    }
                    TexelBytes::Eight => {
                        let t = |i: usize| glam::Vec2::from_slice(&texels[i..i + 2]);
                        ((t(a) + t(b)) + (t(c) + t(d))).element_sum()
                    }
                };
            }
        }
        write_lanes(row, &acc);
    });
}

/// Each object's packed reflection texels and map size, for [`texel_floor`] (no texels
/// where the object has no map).
pub fn texel_maps(envs: &Environments) -> Vec<(&[glam::Vec4], usize)> {
    let objects = envs.objects().iter();
    objects.map(|o| o.reflection.as_ref().map_or((&[][..], 0), |r| (r.packed().texels(), r.size()))).collect()
}

/// One pixel's reflection lookup for [`texel_floor`], in 4 bytes: the object's index in the
/// top 8 bits, the footprint's top-left texel in the other 24 (maps of up to 2048² texels a
/// face); all bits set for none.
#[derive(Debug, Clone, Copy)]
pub struct Footprint(u32);

impl Footprint {
    const NONE: Footprint = Footprint(u32::MAX);

    fn new(object: usize, base: usize) -> Footprint {
        assert!(object < 255 && base < 1 << 24, "object {object} or texel {base} out of the packed range");
        Footprint(((object as u32) << 24) | base as u32)
    }

    /// (object index, top-left texel), `None` where the pixel has no lookup.
    #[inline(always)]
    fn get(self) -> Option<(u32, u32)> {
        (self.0 != u32::MAX).then_some((self.0 >> 24, self.0 & 0xFF_FFFF))
    }
}

/// Where each pixel's reflection lookup lands, as recompositing finds it (the modified
/// normal decoded, the view reflected about it, the footprint of that direction in the
/// pixel's object's map).
pub fn reflection_footprints(frame: &FrameInputs, modified: &ImageView, envs: &Environments) -> Vec<Footprint> {
    let (decoder, views) = (frame.normal_decoder(), frame.view_vectors());
    let (w, h) = (frame.width(), frame.height());
    (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .map(|(x, y)| {
            let object = envs.index_of(frame.id_at(x, y)?)?;
            let map = envs.objects()[object].reflection.as_ref()?;
            let (m, _) = decoder.decode(Channels::of(modified, y).xyz(x)).ok()?;
            let (face, uv) = MapGeometry::locate(reflect_view(m, views.at(x, y)));
            Some(Footprint::new(object, map.geometry().footprint(face, uv).base))
        })
        .map(|f| f.unwrap_or(Footprint::NONE))
        .collect()
}
