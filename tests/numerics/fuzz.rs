//! Fuzz targets, run on the stable toolchain by `arbtest` (random inputs shaped by
//! `arbitrary`, shrunk to a minimal failing one when a property fails).
//!
//! - `exr_reader`: mutated copies (byte flips, interesting 32-bit values, truncation,
//!   inserted and deleted bytes, concentrated on the header and the offset table) of small
//!   EXRs written with every compression, and of the embedded sample, through
//!   `ChannelSet::from_bytes` and the pass mapping the CLI uses.
//! - `environments_file`: mutated environment files through `envfile::decode`.
//! - `ofx_atlas`: mutated samples of the Reconstruct node's atlas through `atlas::decode`.
//! - `camera_json`: mutated camera files and arbitrary text through `Camera::from_json`.
//! - `cli_arguments`: the CLI binary run on arbitrary argument lists (subcommands, flags,
//!   paths of the sample, missing and damaged files, numbers in and out of range, text):
//!   exit status 0, 1 with one error line, or 2 (usage).
//! - `c_abi`: arbitrary frames through `shapecomp_reconstruct` and `shapecomp_recomposite`
//!   (sizes, channel counts 0–6, positive, negative, padded, short and zero strides,
//!   NaN / infinite / denormal / huge values, ids, invalid enum values and struct sizes),
//!   then use after free.
//!
//! Properties: no panic; an error carries a message naming what was wrong; a success is
//! consistent (every plane of the decoded size; environments that re-encode; finite
//! output; nothing written outside the output's descriptor).
//!
//! Each target runs for `SHAPECOMP_FUZZ_MS` milliseconds (default 3,000) from a random seed,
//! which it prints; `SHAPECOMP_FUZZ_SEED=<seed>` replays one input. The long mode for
//! nightly use is the same binary with a larger budget, e.g.
//! `SHAPECOMP_FUZZ_MS=3600000 cargo test --release --test numerics fuzz -- --test-threads 1`.
//! A failing seed becomes a regression test below (`regressions`).

use arbitrary::{Arbitrary, Unstructured};
use shapecomp::abi::*;
use shapecomp::core::camera::Camera;
use shapecomp::core::environments::{Environments, FitStats, ObjectEnvironment};
use shapecomp::core::sh::ShRgb;
use shapecomp::io::envfile;
use shapecomp::io::exr::ChannelSet;
use std::path::Path;

fn budget_ms() -> u64 {
    std::env::var("SHAPECOMP_FUZZ_MS").ok().and_then(|v| v.parse().ok()).unwrap_or(3_000)
}

/// How the inputs of one target fared.
#[derive(Default)]
struct Outcomes {
    accepted: usize,
    refused: usize,
}

/// The seed of `SHAPECOMP_FUZZ_SEED` (hexadecimal, as arbtest prints it), if set.
fn env_seed() -> Option<u64> {
    std::env::var("SHAPECOMP_FUZZ_SEED").ok().and_then(|v| u64::from_str_radix(v.trim_start_matches("0x"), 16).ok())
}

/// Runs `prop` for the budget (or on the one input of `seed`); `prop` returns
/// whether the library accepted the input. Prints the counts, and checks that inputs ran.
fn fuzz(name: &str, seed: Option<u64>, mut prop: impl FnMut(&mut Unstructured<'_>) -> arbitrary::Result<bool>) {
    let mut n = Outcomes::default();
    let counted = |u: &mut Unstructured<'_>| {
        let accepted = prop(u)?;
        if accepted {
            n.accepted += 1;
        } else {
            n.refused += 1;
        }
        Ok(())
    };
    match seed {
        Some(s) => arbtest::arbtest(counted).seed(s).run(),
        None => arbtest::arbtest(counted).budget_ms(budget_ms()).run(),
    }
    eprintln!(
        "fuzz target {name}: {} inputs in {} ms, {} accepted, {} refused with a message, 0 panics",
        n.accepted + n.refused,
        budget_ms(),
        n.accepted,
        n.refused
    );
    assert!(n.accepted + n.refused > 0, "{name}: no input ran");
}

// ------------------------------------------------------------------------------------------
// byte mutations
// ------------------------------------------------------------------------------------------

#[derive(Debug, Arbitrary)]
enum Mutation {
    /// XOR a byte at a position (as a fraction of the region).
    Flip { at: u16, bits: u8 },
    /// Overwrite 4 bytes with an interesting little-endian value.
    Word { at: u16, value: Interesting },
    /// Cut the file there.
    Truncate { at: u16 },
    /// Insert bytes there.
    Insert { at: u16, bytes: [u8; 4] },
    /// Delete up to 16 bytes there.
    Delete { at: u16, len: u8 },
}

#[derive(Debug, Arbitrary, Clone, Copy)]
enum Interesting {
    Zero,
    One,
    Minus1,
    IMax,
    IMin,
    U16Max,
    Big,
    Any(u32),
}

impl Interesting {
    fn bytes(self) -> [u8; 4] {
        let v: u32 = match self {
            Interesting::Zero => 0,
            Interesting::One => 1,
            Interesting::Minus1 => u32::MAX,
            Interesting::IMax => i32::MAX as u32,
            Interesting::IMin => i32::MIN as u32,
            Interesting::U16Max => 65_535,
            Interesting::Big => 100_000,
            Interesting::Any(v) => v,
        };
        v.to_le_bytes()
    }
}

/// Applies `mutations` to `bytes`; positions fall in the first `focus` bytes (the header and
/// offset table) half of the time, anywhere otherwise.
fn mutate(mut bytes: Vec<u8>, mutations: &[(bool, Mutation)], focus: usize) -> Vec<u8> {
    for (focused, m) in mutations {
        if bytes.is_empty() {
            break;
        }
        let region = if *focused { focus.min(bytes.len()) } else { bytes.len() };
        let pos = |at: u16| (at as usize * region) / 65_536;
        match *m {
            Mutation::Flip { at, bits } => {
                let p = pos(at);
                bytes[p] ^= bits.max(1);
            }
            Mutation::Word { at, value } => {
                let p = pos(at).min(bytes.len().saturating_sub(4));
                let end = (p + 4).min(bytes.len());
                bytes[p..end].copy_from_slice(&value.bytes()[..end - p]);
            }
            Mutation::Truncate { at } => bytes.truncate(pos(at)),
            Mutation::Insert { at, bytes: b } => {
                let p = pos(at);
                bytes.splice(p..p, b);
            }
            Mutation::Delete { at, len } => {
                let p = pos(at);
                let end = (p + (len as usize % 16) + 1).min(bytes.len());
                bytes.drain(p..end);
            }
        }
    }
    bytes
}

fn mutations(u: &mut Unstructured<'_>) -> arbitrary::Result<Vec<(bool, Mutation)>> {
    let n = u.int_in_range(1..=6)?;
    (0..n).map(|_| Ok((u.arbitrary()?, u.arbitrary()?))).collect()
}

// ------------------------------------------------------------------------------------------
// EXR reader
// ------------------------------------------------------------------------------------------

/// Small EXRs in every compression: 13×7 pixels, a beauty, a normal and an id channel.
fn exr_seeds() -> Vec<Vec<u8>> {
    use exr::prelude::*;
    let (w, h) = (13usize, 7usize);
    let plane = |f: &dyn Fn(usize) -> f32| (0..w * h).map(f).collect::<Vec<f32>>();
    let mut seeds = Vec::new();
    for compression in [
        Compression::Uncompressed,
        Compression::RLE,
        Compression::ZIP1,
        Compression::ZIP16,
        Compression::PIZ,
        Compression::PXR24,
        Compression::B44,
        Compression::B44A,
    ] {
        let channels = AnyChannels::sort(SmallVec::from_vec(vec![
            AnyChannel::new("ViewLayer.Combined.R", FlatSamples::F32(plane(&|i| i as f32 * 0.01))),
            AnyChannel::new(
                "ViewLayer.Combined.G",
                FlatSamples::F16(plane(&|i| 0.5 - i as f32 * 0.001).iter().map(|&v| f16::from_f32(v)).collect()),
            ),
            AnyChannel::new("ViewLayer.Normal.X", FlatSamples::F32(plane(&|i| (i as f32 * 0.3).sin()))),
            AnyChannel::new("ViewLayer.IndexOB.X", FlatSamples::F32(plane(&|i| (i % 3) as f32))),
        ]));
        let encoding = Encoding { compression, blocks: Blocks::ScanLines, line_order: LineOrder::Increasing };
        let layer = Layer::new((w, h), LayerAttributes::default(), encoding, channels);
        let mut out = std::io::Cursor::new(Vec::new());
        Image::from_layer(layer).write().to_buffered(&mut out).expect("a seed EXR");
        seeds.push(out.into_inner());
    }
    seeds
}

/// Whether the file was read.
fn check_exr(bytes: &[u8]) -> bool {
    match ChannelSet::from_bytes(bytes, "fuzz.exr") {
        Ok(set) => {
            for name in set.names() {
                assert_eq!(set.get(name).map(<[f32]>::len), Some(set.width * set.height), "{name}");
            }
            // What the CLI does next: map the passes (any error is fine, no panic).
            let _ = set.layer_summary();
            if let Ok(m) = shapecomp::io::presets::resolve(&set, None, &[]) {
                let _ = shapecomp::io::passes::PassSet::from_owned_channels(set, &m);
            }
            true
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.contains("fuzz.exr"), "the error does not name the file: {msg}");
            false
        }
    }
}

#[test]
fn exr_reader() {
    exr_reader_from(env_seed());
}

fn exr_reader_from(seed: Option<u64>) {
    let seeds = exr_seeds();
    let sample = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/sample/passes.exr")).unwrap();
    fuzz("exr_reader", seed, |u| {
        let pick = u.int_in_range(0..=seeds.len())?;
        let (seed, focus) = if pick == seeds.len() { (&sample, 16_384) } else { (&seeds[pick], 1_024) };
        let bytes = mutate(seed.clone(), &mutations(u)?, focus);
        Ok(check_exr(&bytes))
    });
}

// ------------------------------------------------------------------------------------------
// environments file
// ------------------------------------------------------------------------------------------

fn environments_seed() -> Vec<u8> {
    let stats = FitStats { pixels: 10, active_constraints: [1, 2, 3], max_violation: 0.0, rms_residual: [0.1; 3] };
    let coeffs: Vec<[f32; 3]> = (0..9).map(|i| [i as f32 * 0.1, 0.2, -0.05 * i as f32]).collect();
    let objects = vec![
        ObjectEnvironment::diffuse_only(1.0, ShRgb::from_coeffs(2, coeffs.clone()).unwrap(), stats),
        ObjectEnvironment::diffuse_only(2.5, ShRgb::from_coeffs(2, coeffs).unwrap(), stats),
    ];
    envfile::encode(&Environments::new(objects), "seed.exr").unwrap()
}

#[test]
fn environments_file() {
    environments_file_from(env_seed());
}

fn environments_file_from(seed: Option<u64>) {
    let file = environments_seed();
    assert!(envfile::decode(&file, "seed.exr").is_ok());
    fuzz("environments_file", seed, |u| {
        let bytes = mutate(file.clone(), &mutations(u)?, 4_096);
        Ok(match envfile::decode(&bytes, "fuzz.exr") {
            Ok(envs) => {
                // What decodes re-encodes and decodes to the same.
                let again = envfile::encode(&envs, "again.exr").expect("decoded environments re-encode");
                assert_eq!(envfile::decode(&again, "again.exr").expect("and decode").ids(), envs.ids());
                true
            }
            Err(e) => {
                assert!(e.to_string().contains("fuzz.exr"), "{e}");
                false
            }
        })
    });
}

// ------------------------------------------------------------------------------------------
// OFX atlas
// ------------------------------------------------------------------------------------------

#[derive(Debug, Arbitrary)]
enum PixelMutation {
    /// A sample of the header and descriptor rows set to a value (first: what arbitrary
    /// picks when the input runs short).
    Header { row: u8, sample: u8, value: Value },
    /// A sample (as a fraction of the image) set to a value.
    Set { at: u16, value: Value },
    /// A sample scaled.
    Scale { at: u16, by: i8 },
}

#[test]
fn ofx_atlas() {
    ofx_atlas_from(env_seed());
}

fn ofx_atlas_from(seed: Option<u64>) {
    use shapecomp::ofx::atlas;
    let envs = envfile::decode(&environments_seed(), "seed.exr").unwrap();
    let image = atlas::encode(&envs, 8, 3).unwrap();
    assert_eq!(atlas::decode(&image.view()).unwrap().ids(), envs.ids());
    fuzz("ofx_atlas", seed, |u| {
        let mut img = image.clone();
        let n = img.data.len();
        let row = img.width * img.channels;
        for _ in 0..u.int_in_range(1..=6)? {
            match u.arbitrary::<PixelMutation>()? {
                PixelMutation::Set { at, value } => img.data[at as usize * n / 65_536] = value.get(),
                PixelMutation::Scale { at, by } => img.data[at as usize * n / 65_536] *= by as f32,
                // Atlas rows 0–3 (the header and the slots' descriptors) are the image's top
                // rows, the last in memory (OFX images are bottom-up).
                PixelMutation::Header { row: r, sample, value } => {
                    let r = img.height - 1 - (r as usize % 4);
                    img.data[r * row + (sample as usize % 40)] = value.get();
                }
            }
        }
        Ok(match atlas::decode(&img.view()) {
            Ok(decoded) => {
                // What decodes is a valid set of environments: it encodes again.
                assert!(atlas::encode(&decoded, 8, 3).is_ok() || decoded.len() > 3);
                true
            }
            Err(e) => {
                assert!(!e.to_string().is_empty());
                false
            }
        })
    });
}

// ------------------------------------------------------------------------------------------
// camera JSON
// ------------------------------------------------------------------------------------------

#[test]
fn camera_json() {
    camera_json_from(env_seed());
}

fn camera_json_from(seed: Option<u64>) {
    let file = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/sample/camera.json")).unwrap();
    assert!(Camera::from_json(std::str::from_utf8(&file).unwrap()).is_ok());
    fuzz("camera_json", seed, |u| {
        let bytes = if u.ratio(1, 4)? { u.arbitrary::<Vec<u8>>()? } else { mutate(file.clone(), &mutations(u)?, 512) };
        let text = String::from_utf8_lossy(&bytes);
        let parsed = Camera::from_json(&text);
        if let Err(e) = &parsed {
            assert!(!e.to_string().is_empty());
        }
        if let Ok(cam) = parsed {
            // A camera that parses gives finite unit view vectors.
            let (w, h) = (u.int_in_range(1..=64)?, u.int_in_range(1..=64)?);
            let views = cam.view_vectors(w, h);
            for (x, y) in [(0, 0), (w - 1, h - 1), (w / 2, h / 2)] {
                let v = views.at(x, y);
                assert!(v.is_finite() && (v.length() - 1.0).abs() < 1e-3, "{v} at ({x}, {y}) from {text}");
            }
            return Ok(true);
        }
        Ok(false)
    });
}

// ------------------------------------------------------------------------------------------
// C ABI
// ------------------------------------------------------------------------------------------

#[derive(Debug, Arbitrary, Clone, Copy)]
enum Value {
    Normal(i16),
    Nan,
    Inf,
    NegInf,
    NegZero,
    Denormal,
    Huge,
}

impl Value {
    fn get(self) -> f32 {
        match self {
            Value::Normal(v) => v as f32 / 8192.0,
            Value::Nan => f32::NAN,
            Value::Inf => f32::INFINITY,
            Value::NegInf => f32::NEG_INFINITY,
            Value::NegZero => -0.0,
            Value::Denormal => 1e-40,
            Value::Huge => 3e38,
        }
    }
}

#[derive(Debug, Arbitrary, Clone, Copy)]
enum Stride {
    Packed,
    Padded(u8),
    Negative,
    Short,
    Zero,
}

/// One image of the frame: its memory and its descriptor.
struct Buffer {
    memory: Vec<f32>,
    descriptor: ShapecompImage,
}

impl Buffer {
    /// Whether pixel `(x, y)` holds a non-finite sample (as the descriptor lays it out).
    fn non_finite_at(&self, x: usize, y: usize) -> bool {
        let d = &self.descriptor;
        if d.data.is_null() {
            return false;
        }
        let step = (d.row_stride_bytes / 4).unsigned_abs() as usize;
        let h = d.height as usize;
        let start = if d.row_stride_bytes < 0 { (h - 1 - y) * step } else { y * step } + x * d.channels as usize;
        (0..d.channels as usize).any(|c| self.memory.get(start + c).is_some_and(|v| !v.is_finite()))
    }
}

/// A buffer over `w × h` of mostly `usual` channels (sometimes 0–6; absent half of the time
/// when `optional`), values from `u` (mostly well formed: `clean` gives a value of the role
/// instead of an arbitrary one).
fn buffer(
    u: &mut Unstructured<'_>,
    w: u32,
    h: u32,
    usual: u32,
    optional: bool,
    clean: &dyn Fn(usize, usize) -> f32,
) -> arbitrary::Result<Buffer> {
    let channels = if optional && u.arbitrary()? {
        0
    } else if u.ratio(1, 10)? {
        u.int_in_range(0..=6)?
    } else {
        usual
    };
    if channels == 0 {
        let descriptor =
            ShapecompImage { data: std::ptr::null(), width: 0, height: 0, row_stride_bytes: 0, channels: 0, format: 0 };
        return Ok(Buffer { memory: Vec::new(), descriptor });
    }
    let row = (w * channels) as usize;
    let stride: Stride = u.arbitrary()?;
    let stride_floats: i64 = match stride {
        Stride::Packed => row as i64,
        Stride::Padded(p) => (row + p as usize % 7) as i64,
        Stride::Negative => -(row as i64),
        Stride::Short => row as i64 - 1,
        Stride::Zero => 0,
    };
    let step = stride_floats.unsigned_abs() as usize;
    // Enough memory for whatever the descriptor lets a reader touch, short strides included.
    let len = (h as usize - 1) * step + row;
    let mut memory = vec![0.0f32; len.max(1)];
    let dirty = u.ratio(1, 6)?;
    for y in 0..h as usize {
        let start = if stride_floats < 0 { (h as usize - 1 - y) * step } else { y * step };
        for i in 0..row {
            if let Some(v) = memory.get_mut(start + i) {
                *v = if dirty && u.ratio(1, 8)? { u.arbitrary::<Value>()?.get() } else { clean(y * row + i, i) };
            }
        }
    }
    let data = if stride_floats < 0 { memory[(h as usize - 1) * step..].as_ptr() } else { memory.as_ptr() };
    let format = if u.ratio(1, 40)? { 7 } else { SHAPECOMP_FORMAT_F32 };
    let descriptor =
        ShapecompImage { data, width: w, height: h, row_stride_bytes: stride_floats * 4, channels, format };
    Ok(Buffer { memory, descriptor })
}

fn last_error() -> String {
    shapecomp::abi::last_error_message()
}

#[test]
fn c_abi() {
    c_abi_from(env_seed());
}

fn c_abi_from(seed: Option<u64>) {
    fuzz("c_abi", seed, |u| {
        let (w, h) = (u.int_in_range(1..=24u32)?, u.int_in_range(1..=24u32)?);
        // A sphere-ish normal field, shading from the normal, ids in a few values.
        let normal_at = |k: usize, c: usize| {
            let p = k / 3;
            let (x, y) = ((p % w as usize) as f32 / w as f32 - 0.5, (p / w as usize) as f32 / h as f32 - 0.5);
            let n = glam::Vec3::new(x, y, (1.0 - x * x - y * y).max(0.05).sqrt()).normalize();
            n[c % 3]
        };
        let shade = |k: usize, c: usize| 0.2 + 0.1 * (c % 3) as f32 + 0.001 * (k % 97) as f32;
        let id_values: Vec<f32> = (0..u.int_in_range(1..=4)?).map(|i| i as f32).collect();
        let id_at = |k: usize, _: usize| id_values[k % id_values.len()];
        let one = |_: usize, _: usize| 1.0f32;
        let beauty = buffer(u, w, h, 4, false, &shade)?;
        let diffuse = buffer(u, w, h, 3, false, &shade)?;
        let reflection = buffer(u, w, h, 3, true, &shade)?;
        let normal = buffer(u, w, h, 3, false, &normal_at)?;
        let id = buffer(u, w, h, 1, true, &id_at)?;
        let ao = buffer(u, w, h, 1, true, &one)?;
        let bump = u.int_in_range(0..=20)? as f32 * 0.01;
        let modified = buffer(u, w, h, 3, false, &|k, c| normal_at(k, c) + if c % 3 == 0 { bump } else { 0.0 })?;

        let mut frame = std::mem::MaybeUninit::<ShapecompFrame>::uninit();
        assert_eq!(unsafe { shapecomp_frame_default(frame.as_mut_ptr()) }, SHAPECOMP_STATUS_OK);
        let mut frame = unsafe { frame.assume_init() };
        frame.beauty = beauty.descriptor;
        frame.diffuse = diffuse.descriptor;
        frame.reflection = reflection.descriptor;
        frame.normal = normal.descriptor;
        frame.id = id.descriptor;
        frame.ao = ao.descriptor;
        if u.ratio(1, 20)? {
            frame.diffuse_form = u.arbitrary()?;
        }
        if u.ratio(1, 20)? {
            frame.struct_size = u.arbitrary()?;
        }

        let mut opts = std::mem::MaybeUninit::<ShapecompReconstructOptions>::uninit();
        assert_eq!(unsafe { shapecomp_reconstruct_options_default(opts.as_mut_ptr()) }, SHAPECOMP_STATUS_OK);
        let mut opts = unsafe { opts.assume_init() };
        opts.id_selection = if u.ratio(1, 20)? { u.arbitrary()? } else { u.int_in_range(0..=1)? };
        opts.min_reflection_pixels = if u.arbitrary()? { 0 } else { opts.min_reflection_pixels };
        if u.ratio(1, 10)? {
            opts.sh_order = u.int_in_range(0..=6)?;
        }
        if u.ratio(1, 10)? {
            opts.map_size = u.int_in_range(0..=80)?;
        }
        if u.ratio(1, 20)? {
            opts.regularization = u.arbitrary::<Value>()?.get() as f64;
        }
        if u.ratio(1, 20)? {
            opts.struct_size = u.arbitrary()?;
        }

        let mut envs = std::ptr::null_mut();
        let status = unsafe { shapecomp_reconstruct(&frame, &modified.descriptor, &opts, &mut envs) };
        if status != SHAPECOMP_STATUS_OK {
            assert!(envs.is_null(), "a failed reconstruction returned a handle");
            assert!(!last_error().is_empty(), "status {status} without a message");
            return Ok(false);
        }

        let mut params = std::mem::MaybeUninit::<ShapecompRecompositeParams>::uninit();
        assert_eq!(unsafe { shapecomp_recomposite_params_default(params.as_mut_ptr()) }, SHAPECOMP_STATUS_OK);
        let mut params = unsafe { params.assume_init() };
        if u.ratio(1, 8)? {
            params.reflection_occlusion = u.int_in_range(0..=6)?;
        }
        if u.ratio(1, 8)? {
            params.k_diffuse = u.arbitrary::<Value>()?.get();
        }
        if u.ratio(1, 10)? {
            params.gamma = u.arbitrary::<Value>()?.get();
        }
        // The output, inside guard samples that must stay untouched.
        const GUARD: usize = 64;
        const CANARY: f32 = -12345.5;
        let out_channels = u.int_in_range(3..=4u32)?;
        let row = (w * out_channels) as usize;
        let mut out = vec![CANARY; 2 * GUARD + row * h as usize];
        let desc = ShapecompMutImage {
            data: out[GUARD..].as_mut_ptr(),
            width: w,
            height: h,
            row_stride_bytes: (row * 4) as i64,
            channels: out_channels,
            format: SHAPECOMP_FORMAT_F32,
        };
        let mut report = std::mem::MaybeUninit::<ShapecompRecompositeReport>::zeroed();
        let status =
            unsafe { shapecomp_recomposite(envs, &frame, &modified.descriptor, &params, &desc, report.as_mut_ptr()) };
        assert!(out[..GUARD].iter().chain(&out[GUARD + row * h as usize..]).all(|&v| v == CANARY), "wrote outside");
        if status == SHAPECOMP_STATUS_OK {
            // Non-finite only where the beauty was: a pixel that comes back as rendered.
            let body = &out[GUARD..GUARD + row * h as usize];
            for (k, v) in body.iter().enumerate() {
                let (x, y) = ((k / out_channels as usize) % w as usize, k / row);
                assert!(v.is_finite() || beauty.non_finite_at(x, y), "non-finite output {v} at ({x}, {y})");
            }
        } else {
            assert!(!last_error().is_empty(), "status {status} without a message");
        }
        unsafe { shapecomp_environments_free(envs) };
        // Use after free: an error, never undefined behaviour.
        let mut n = 0usize;
        assert_ne!(unsafe { shapecomp_environments_count(envs, &mut n) }, SHAPECOMP_STATUS_OK);
        drop((beauty.memory, diffuse.memory, reflection.memory, normal.memory, id.memory, ao.memory));
        Ok(status == SHAPECOMP_STATUS_OK)
    });
}

// ------------------------------------------------------------------------------------------
// CLI arguments
// ------------------------------------------------------------------------------------------

const SUBCOMMANDS: [&str; 6] = ["info", "reconstruct", "recomposite", "preview", "edit", "nonsense"];
const FLAGS: [&str; 34] = [
    "--modified",
    "--modified-layer",
    "--environments",
    "--preview",
    "--exposure",
    "--kd",
    "--kr",
    "--epsilon",
    "--reflection-occlusion",
    "--residual-share",
    "--diffuse-occlusion",
    "--gamma",
    "--precision",
    "--all-ids",
    "--ids",
    "--order",
    "--regularization",
    "--tolerance",
    "--diffuse-fit",
    "--no-beauty-balance",
    "--max-ids",
    "--no-reflection",
    "--map-size",
    "--hole-tolerance",
    "--min-reflection-pixels",
    "--camera",
    "--camera-type",
    "--fov-x",
    "--camera-to-world",
    "--normal-space",
    "--map",
    "--preset",
    "--frames",
    "--max-samples",
];

/// A value for a flag or a positional argument: paths of the sample, of missing and
/// damaged files, of the output; numbers in and out of range; arbitrary text.
fn cli_value(u: &mut Unstructured<'_>, dir: &Path) -> arbitrary::Result<String> {
    let sample = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sample/");
    Ok(match u.int_in_range(0..=13)? {
        0 => format!("{sample}passes.exr"),
        1 => format!("{sample}bumped.exr"),
        2 => format!("{sample}camera.json"),
        3 => dir.join("out.exr").display().to_string(),
        4 => dir.join("out.png").display().to_string(),
        5 => "/nonexistent/file.exr".into(),
        6 => format!("{sample}README.md"),
        7 => u.int_in_range(-3..=70_000)?.to_string(),
        8 => format!("{}", u.arbitrary::<Value>()?.get()),
        9 => ["nan", "inf", "-0", "1e400", "0x10", ""][u.int_in_range(0..=5)?].into(),
        10 => ["diffuse=none", "normal=ViewLayer.Normal", "id=X", "=", "reflection_occlusion=none"]
            [u.int_in_range(0..=4)?]
        .into(),
        11 => ["1-10", "1-3x0", "5-1", "1,2,3", "####"][u.int_in_range(0..=4)?].into(),
        12 => ["residual-fit", "ignore", "blend", "least-squares", "envelope", "half", "float", "camera", "world"]
            [u.int_in_range(0..=8)?]
        .into(),
        _ => u.arbitrary::<String>()?.chars().filter(|c| *c != '\0').take(40).collect(),
    })
}

#[test]
fn cli_arguments() {
    cli_arguments_from(env_seed());
}

fn cli_arguments_from(seed: Option<u64>) {
    let dir = std::env::temp_dir().join(format!("shapecomp-fuzz-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    fuzz("cli_arguments", seed, |u| {
        let mut args: Vec<String> = vec![SUBCOMMANDS[u.int_in_range(0..=SUBCOMMANDS.len() - 1)?].into()];
        for _ in 0..u.int_in_range(0..=7)? {
            if u.ratio(1, 3)? {
                args.push(cli_value(u, &dir)?);
            } else {
                args.push(FLAGS[u.int_in_range(0..=FLAGS.len() - 1)?].into());
                if u.ratio(3, 4)? {
                    args.push(cli_value(u, &dir)?);
                }
            }
        }
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_shapecomp"))
            .args(&args)
            .env("SHAPECOMP_MAX_SAMPLES", "100000000")
            .output()
            .expect("the CLI runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        match out.status.code() {
            Some(0) => Ok(true),
            Some(1) => {
                // Exactly one error line after any notes.
                let errors: Vec<&str> = stderr.lines().filter(|l| !l.starts_with("shapecomp: note:")).collect();
                assert!(errors.len() == 1 && errors[0].starts_with("shapecomp: error: "), "{args:?}: {stderr}");
                Ok(false)
            }
            Some(2) => Ok(false), // a usage error, reported by clap
            other => panic!("{args:?}: exit {other:?}: {stderr}"),
        }
    });
}

// ------------------------------------------------------------------------------------------
// regressions: inputs the targets once failed on, replayed every run
// ------------------------------------------------------------------------------------------

#[test]
fn regressions() {
    // A NaN in the beauty of an unedited pixel comes back as rendered: the property was
    // refined to allow non-finite output only where the beauty is non-finite.
    c_abi_from(Some(0xa3f52383000001c5));
}
