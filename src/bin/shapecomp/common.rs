//! What the commands share: errors with context, cameras from flags, frame sequences,
//! progress, loading passes and modified normals.

use crate::cli::{CameraArgs, CameraType, DiffuseFitArg, FitArgs, FrameArgs, MappingArgs, ModifiedArgs, Space};
use glam::DMat4;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use shapecomp::core::camera::{Camera, Projection};
use shapecomp::core::coverage::Rank;
use shapecomp::core::diffuse::{DiffuseFitForm, DiffuseOptions};
use shapecomp::core::frame::NormalSpace;
use shapecomp::core::image::Image;
use shapecomp::core::reconstruct::{IdSelection, ReconstructOptions};
use shapecomp::core::reflection::environment::ReflectionOptions;
use shapecomp::io::cryptomatte::Cryptomatte;
use shapecomp::io::exr::ChannelSet;
use shapecomp::io::passes::{modified_binding, modified_normals, read_modified_normals, MappingOptions, PassSet};
use shapecomp::io::presets::{MapSpec, Role};
use shapecomp::io::sequence::{frame_path, has_pattern, parse_frames};
use std::fmt;
use std::io::IsTerminal;
use std::path::Path;

/// A failure, as the one line printed after `shapecomp: error: `.
#[derive(Debug)]
pub struct CliError(pub String);

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl From<shapecomp::Error> for CliError {
    fn from(e: shapecomp::Error) -> Self {
        CliError(e.to_string())
    }
}

impl From<String> for CliError {
    fn from(s: String) -> Self {
        CliError(s)
    }
}

pub type CliResult<T> = Result<T, CliError>;

/// Prefixes an error with the file it concerns, unless the message already names it.
pub fn in_file<T>(path: &str, r: shapecomp::Result<T>) -> CliResult<T> {
    r.map_err(|e| {
        let m = e.to_string();
        if m.contains(path) {
            CliError(m)
        } else {
            CliError(format!("{path}: {m}"))
        }
    })
}

pub fn warn(msg: &str) {
    eprintln!("shapecomp: warning: {msg}");
}

/// Rotates the xyz of every pixel by `m` (zero normals stay zero).
pub fn rotate(img: &mut Image, m: glam::Mat3) {
    let c = img.channels;
    img.data.chunks_exact_mut(c).for_each(|p| {
        let v = m * glam::Vec3::new(p[0], p[1], p[2]);
        p[..3].copy_from_slice(&v.to_array());
    });
}

/// The values of a comma-separated flag, which must be `n` finite numbers when given.
pub fn exactly<'a>(flag: &str, values: &'a Option<Vec<f32>>, n: usize) -> CliResult<Option<&'a [f32]>> {
    match values {
        Some(v) if v.len() != n => {
            Err(CliError(format!("--{flag} takes {n} comma-separated numbers, got {}", v.len())))
        }
        Some(v) if v.iter().any(|x| !x.is_finite()) => Err(CliError(format!("--{flag}: every number must be finite"))),
        Some(v) => Ok(Some(v.as_slice())),
        None => Ok(None),
    }
}

/// Writes `text` to standard output. A closed pipe (`shapecomp … | head`) or any other
/// failure to write the log is ignored: the command goes on and writes its files.
pub fn say(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes()).and_then(|()| out.flush());
}

pub fn note(msg: &str) {
    eprintln!("shapecomp: note: {msg}");
}

impl MappingArgs {
    pub fn options(&self) -> MappingOptions {
        MappingOptions { preset: self.preset.clone(), overrides: self.map.clone() }
    }

    /// These arguments with `roles` not read (mapped to none) unless the user mapped them:
    /// passes the run's forms do not use are neither decoded nor held. Returns the roles
    /// left out, for the report.
    pub fn skipping(&self, roles: &[Role]) -> (MappingArgs, Vec<Role>) {
        let mut args = self.clone();
        let skipped: Vec<Role> = roles.iter().copied().filter(|r| !self.map.iter().any(|m| m.role == *r)).collect();
        args.map.extend(skipped.iter().map(|&role| MapSpec { role, target: "none".into() }));
        (args, skipped)
    }
}

/// Reads a passes file: the mapped passes and, when `modified_layer` is given, that layer
/// as modified normals; with `--cryptomatte`, the ids are that Cryptomatte's (returned too,
/// for its names). Only those channels are read, and each plane is freed once the images
/// that need it are built.
pub fn load_passes(
    path: &str,
    mapping: &MappingArgs,
    modified_layer: Option<&str>,
) -> CliResult<(PassSet, Option<Image>, Option<Matte>)> {
    let opts = mapping.options();
    let mut resolved = None;
    let mut crypto = None;
    let set = ChannelSet::read_with(path, |names| {
        let m = opts.resolve(names)?;
        let mut wanted = m.channels();
        // A layer that cannot be found is reported below, after the passes' own errors.
        if let Some(Ok(b)) = modified_layer.map(|layer| modified_binding(names, Some(layer), m.preset)) {
            wanted.extend(b.channels);
        }
        if let Some(kind) = &mapping.cryptomatte {
            let all = Cryptomatte::find_all(names, Some(Path::new(path)))?;
            let c = Cryptomatte::named(&all, kind, path)?.clone();
            wanted.extend(c.channels().map(str::to_string));
            crypto = Some(c);
        }
        resolved = Some(m);
        Ok(wanted)
    });
    let set = in_file(path, set)?;
    let m = resolved.ok_or_else(|| CliError(format!("{path}: the channel mapping was not resolved")))?;
    let modified = modified_layer.map(|layer| modified_normals(&set, Some(layer), m.preset));
    let crypto_ids = crypto.as_ref().map(|c| c.id_pass(&set)).transpose();
    let crypto_ids = in_file(path, crypto_ids)?;
    let ranks = match &crypto {
        Some(c) => in_file(path, (0..c.ranks.len()).map(|k| c.rank(&set, k)).collect::<Result<Vec<_>, _>>())?,
        None => Vec::new(),
    };
    let mut passes = in_file(path, PassSet::from_owned_channels(set, &m))?;
    if crypto_ids.is_some() {
        passes.id = crypto_ids;
    }
    let modified = modified.map(|r| in_file(path, r)).transpose()?;
    Ok((passes, modified, crypto.map(|cryptomatte| Matte { cryptomatte, ranks })))
}

/// A Cryptomatte type of the passes file and its ranks' (id, coverage) images, rank order.
pub struct Matte {
    pub cryptomatte: Cryptomatte,
    pub ranks: Vec<(Image, Image)>,
}

/// The ids `--ids` lists: numbers as they are, anything else a name or glob of the
/// Cryptomatte's manifest.
pub fn listed_ids(listed: &[String], names: Option<&Cryptomatte>) -> CliResult<Vec<f32>> {
    let mut ids = Vec::new();
    for item in listed {
        match item.trim().parse::<f32>() {
            Ok(v) => ids.push(v),
            Err(_) => match names {
                Some(c) => ids.extend(c.select(std::slice::from_ref(item))?),
                None => {
                    return Err(CliError(format!(
                        "--ids: '{item}' is not a number; names and globs need --cryptomatte TYPE"
                    )))
                }
            },
        }
    }
    Ok(ids)
}

/// The modified normals of a frame read from their own file, or `None` if there is no
/// such file (`--modified-layer` alone names a layer of the passes file: see [`load_passes`]).
pub fn load_modified(
    args: &ModifiedArgs,
    frame: Option<u32>,
    passes: &PassSet,
    preset: Option<&str>,
) -> CliResult<Option<Image>> {
    let Some(pattern) = &args.modified else { return Ok(None) };
    let path = at(pattern, frame)?;
    let img = in_file(&path, read_modified_normals(&path, args.modified_layer.as_deref(), preset))?;
    if (img.width, img.height) != (passes.width, passes.height) {
        return Err(CliError(format!(
            "{path}: the modified normals are {}x{} but {} is {}x{}",
            img.width, img.height, passes.source, passes.width, passes.height
        )));
    }
    Ok(Some(img))
}

impl FitArgs {
    /// Reconstruction options; `has_modified` picks the default id selection, `names`
    /// resolves the ids given as names or globs.
    /// Whether reconstruction reads the reflection occlusion pass: to share the objects'
    /// unoccluded reflections (the default), or to drop occluded pixels, with
    /// --min-reflection-visibility above 0.
    pub fn reads_reflection_occlusion(&self) -> bool {
        !self.no_reflection && (!self.no_shared_reflection || self.min_reflection_visibility.is_some_and(|v| v > 0.0))
    }

    pub fn options(&self, has_modified: bool, names: Option<&Cryptomatte>) -> CliResult<ReconstructOptions> {
        let d = DiffuseOptions::default();
        let diffuse = DiffuseOptions {
            order: self.order,
            regularization: self.regularization.unwrap_or(d.regularization),
            tolerance: self.tolerance.unwrap_or(d.tolerance),
            form: match self.diffuse_fit {
                None => d.form,
                Some(DiffuseFitArg::LeastSquares) => DiffuseFitForm::LeastSquares,
                Some(DiffuseFitArg::Envelope) => DiffuseFitForm::UpperEnvelope,
            },
            directional_light: !self.no_directional_light,
        };
        let ids = if self.all_ids {
            IdSelection::All
        } else if !self.ids.is_empty() {
            IdSelection::List(listed_ids(&self.ids, names)?)
        } else if has_modified {
            IdSelection::Edited
        } else {
            IdSelection::All
        };
        let reflection = (!self.no_reflection).then(|| {
            let mut r = ReflectionOptions { map_size: self.map_size, ..ReflectionOptions::default() };
            if let Some(t) = self.hole_tolerance {
                r.hole_fill.tolerance = t;
            }
            if let Some(v) = self.min_reflection_visibility {
                r.partial.min_reflection_visibility = v;
            }
            r.min_pixels = self.min_reflection_pixels;
            r.lend_between_objects = !self.no_shared_reflection;
            r
        });
        Ok(ReconstructOptions {
            diffuse,
            ids,
            reflection,
            beauty_balance: !self.no_beauty_balance,
            max_objects: self.max_ids.unwrap_or(shapecomp::core::reconstruct::DEFAULT_MAX_OBJECTS),
            ..ReconstructOptions::default()
        })
    }
}

impl CameraArgs {
    fn has_flags(&self) -> bool {
        self.camera_type.is_some()
            || self.fov_x.is_some()
            || self.focal_mm.is_some()
            || self.ortho_scale.is_some()
            || self.camera_to_world.is_some()
    }

    /// The camera file or pattern, if one is given (an empty `--camera` is none).
    pub fn camera_file(&self) -> Option<&str> {
        self.camera.as_deref().filter(|c| !c.is_empty())
    }

    /// The normal space the frames are read in, before the file's preset is known.
    pub fn space(&self) -> NormalSpace {
        self.space_for(None)
    }

    /// The normal space a file of `preset` is read in: `--normal-space`, else the space the
    /// preset's renderer fixes (V-Ray: camera), else world with a camera and camera without.
    pub fn space_for(&self, preset: Option<&str>) -> NormalSpace {
        let fixed = preset.and_then(|p| shapecomp::io::presets::preset(p).ok()).and_then(|p| p.normal_space);
        match (self.normal_space, fixed) {
            (Some(Space::World), _) => NormalSpace::World,
            (Some(Space::Camera), _) => NormalSpace::Camera,
            (None, Some(space)) => space,
            (None, None) if self.camera_file().is_some() || self.has_flags() => NormalSpace::World,
            (None, None) => NormalSpace::Camera,
        }
    }

    /// Checks the flags once and tells the user what is assumed.
    pub fn announce(&self) -> CliResult<()> {
        if self.camera_file().is_none() && !self.has_flags() {
            if self.space() == NormalSpace::World {
                return Err(CliError(
                    "world-space normals need a camera: give --camera CAM.json or camera flags (--camera-type, \
                     --fov-x, --camera-to-world ...)"
                        .into(),
                ));
            }
            note("no camera given: normals are taken as camera space and the camera as orthographic (view vector +z)");
        }
        Ok(())
    }

    /// The camera of a frame of `width × height` pixels (`None` without camera options).
    pub fn camera(&self, frame: Option<u32>, width: usize, height: usize) -> CliResult<Option<Camera>> {
        if let Some(pattern) = self.camera_file() {
            let path = at(pattern, frame)?;
            let text = std::fs::read_to_string(&path).map_err(|e| CliError(format!("{path}: {e}")))?;
            return Ok(Some(in_file(&path, Camera::from_json(&text))?));
        }
        if !self.has_flags() {
            return Ok(None);
        }
        let kind = match self.camera_type {
            Some(t) => t,
            None if self.ortho_scale.is_some() => CameraType::Orthographic,
            None if self.fov_x.is_some() || self.focal_mm.is_some() => CameraType::Perspective,
            None => {
                return Err(CliError(
                    "camera flags: give --camera-type with --fov-x / --focal-mm (perspective) or --ortho-scale".into(),
                ))
            }
        };
        let projection = match kind {
            CameraType::Perspective => {
                let fov = match (self.fov_x, self.focal_mm) {
                    (Some(f), _) => f.to_radians(),
                    (None, Some(focal)) => {
                        let sensor = self.sensor_width_mm.unwrap_or(36.0);
                        if !(focal > 0.0 && sensor > 0.0) {
                            return Err(CliError("--focal-mm and --sensor-width-mm must be positive".into()));
                        }
                        2.0 * (0.5 * sensor / focal).atan()
                    }
                    (None, None) => {
                        return Err(CliError("a perspective camera needs --fov-x or --focal-mm".into()));
                    }
                };
                Projection::Perspective { fov_x: fov }
            }
            CameraType::Orthographic => Projection::Orthographic {
                scale: self.ortho_scale.ok_or_else(|| CliError("an orthographic camera needs --ortho-scale".into()))?,
            },
        };
        let pose = match &self.camera_to_world {
            None => DMat4::IDENTITY,
            Some(v) if v.len() == 16 => {
                let mut cols = [0.0; 16];
                for r in 0..4 {
                    for c in 0..4 {
                        cols[c * 4 + r] = v[r * 4 + c];
                    }
                }
                DMat4::from_cols_array(&cols)
            }
            Some(v) => {
                return Err(CliError(format!("--camera-to-world needs 16 numbers (row-major 4x4), got {}", v.len())))
            }
        };
        Ok(Some(Camera::new(projection, pose, width, height)?))
    }
}

/// A path of a sequence at `frame` (the path itself for a single frame).
pub fn at(pattern: &str, frame: Option<u32>) -> CliResult<String> {
    match frame {
        Some(f) if has_pattern(pattern) => Ok(frame_path(pattern, f)?),
        _ => Ok(pattern.to_string()),
    }
}

/// The frames to process: `[None]` for single files, else the `--frames` list. `inputs`
/// must hold a pattern with `--frames`; `outputs` too when there is more than one frame.
pub fn plan_frames(args: &FrameArgs, inputs: &[&str], outputs: &[(&str, &str)]) -> CliResult<Vec<Option<u32>>> {
    let main = inputs.first().copied().unwrap_or_default();
    let Some(spec) = &args.frames else {
        if let Some(p) = inputs.iter().chain(outputs.iter().map(|(_, p)| p)).find(|p| has_pattern(p)) {
            return Err(CliError(format!("'{p}' holds a frame pattern: give --frames (e.g. --frames 1-10)")));
        }
        return Ok(vec![None]);
    };
    if !has_pattern(main) {
        return Err(CliError(format!("--frames given but '{main}' has no frame pattern (#### or %04d)")));
    }
    let frames = parse_frames(spec)?;
    if frames.len() > 1 {
        for (flag, p) in outputs {
            if !has_pattern(p) {
                return Err(CliError(format!(
                    "{flag} '{p}' has no frame pattern: every frame would overwrite it (use #### or %04d)"
                )));
            }
        }
    }
    Ok(frames.into_iter().map(Some).collect())
}

/// Whether a frame's inputs exist; with `--skip-missing` a missing frame is skipped (and
/// said so), otherwise it is an error naming the file.
pub fn frame_present(args: &FrameArgs, frame: Option<u32>, paths: &[String]) -> CliResult<bool> {
    for p in paths {
        if !Path::new(p).exists() {
            let which = frame.map_or(String::new(), |f| format!("frame {f}: "));
            if args.skip_missing && frame.is_some() {
                warn(&format!("{which}{p} does not exist; skipped"));
                return Ok(false);
            }
            let hint = if frame.is_some() { " (--skip-missing skips missing frames)" } else { "" };
            return Err(CliError(format!("{which}{p}: no such file{hint}")));
        }
    }
    Ok(true)
}

/// Runs `one_frame(frame, first)` over `frames` with a progress bar, skipping (or failing
/// on) frames whose input files are missing; `inputs(frame)` lists those files. `first` is
/// true for the first frame processed (which prints the full report).
pub fn for_each_frame(
    args: &FrameArgs,
    frames: &[Option<u32>],
    inputs: impl Fn(Option<u32>) -> CliResult<Vec<String>>,
    mut one_frame: impl FnMut(Option<u32>, bool) -> CliResult<String>,
) -> CliResult<()> {
    let progress = Progress::new(frames.len());
    let mut processed = 0;
    for &frame in frames {
        if !frame_present(args, frame, &inputs(frame)?)? {
            progress.inc();
            continue;
        }
        let text = one_frame(frame, processed == 0)?;
        progress.print(&text);
        progress.inc();
        processed += 1;
    }
    progress.finish();
    if processed == 0 {
        return Err(CliError("no frame was processed: every input was missing".into()));
    }
    Ok(())
}

/// A progress bar over frames, drawn on stderr only when it is a terminal and there is
/// more than one frame.
pub struct Progress {
    bar: ProgressBar,
}

impl Progress {
    pub fn new(frames: usize) -> Progress {
        let bar = if frames > 1 && std::io::stderr().is_terminal() {
            let b = ProgressBar::with_draw_target(Some(frames as u64), ProgressDrawTarget::stderr());
            if let Ok(style) = ProgressStyle::with_template("{bar:30} {pos}/{len} frames {elapsed} {msg}") {
                b.set_style(style);
            }
            b
        } else {
            ProgressBar::hidden()
        };
        Progress { bar }
    }

    /// Prints to stdout without tearing the bar.
    pub fn print(&self, text: &str) {
        self.bar.suspend(|| say(text));
    }

    pub fn inc(&self) {
        self.bar.inc(1);
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// One frame's inputs, loaded.
pub struct Frame {
    pub passes_path: String,
    pub passes: PassSet,
    pub modified: Option<Image>,
    pub camera: Option<Camera>,
    /// The Cryptomatte the ids come from (`--cryptomatte`), for selecting by name.
    pub cryptomatte: Option<Cryptomatte>,
    /// Its ranks, for blending mixed edge pixels by coverage (empty without one).
    pub matte: Vec<(Image, Image)>,
}

impl Frame {
    /// The matte's ranks as the library reads them.
    pub fn ranks(&self) -> Vec<Rank<'_>> {
        self.matte.iter().map(|(id, coverage)| Rank { id: id.view(), coverage: coverage.view() }).collect()
    }
}

/// Loads a frame: passes, modified normals (if asked for) and camera. Mapping warnings
/// are printed when `verbose` (the first frame of a sequence).
pub fn load_frame(
    passes_pattern: &str,
    modified: &ModifiedArgs,
    camera: &CameraArgs,
    mapping: &MappingArgs,
    frame: Option<u32>,
    verbose: bool,
) -> CliResult<Frame> {
    let passes_path = at(passes_pattern, frame)?;
    let layer = if modified.modified.is_none() { modified.modified_layer.as_deref() } else { None };
    let (passes, layer_normals, matte) = load_passes(&passes_path, mapping, layer)?;
    let (cryptomatte, matte) = match matte {
        Some(m) => (Some(m.cryptomatte), m.ranks),
        None => (None, Vec::new()),
    };
    if verbose {
        for w in &passes.warnings {
            warn(&format!("{passes_path}: {w}"));
        }
    }
    let preset = passes.mapping.preset;
    let modified = match layer_normals {
        Some(n) => Some(n),
        None => load_modified(modified, frame, &passes, preset)?,
    };
    let camera = camera.camera(frame, passes.width, passes.height)?;
    Ok(Frame { passes_path, passes, modified, camera, cryptomatte, matte })
}

/// The input files of a frame that must exist.
pub fn frame_inputs(
    passes: &str,
    modified: &ModifiedArgs,
    extra: &[&Option<String>],
    frame: Option<u32>,
) -> CliResult<Vec<String>> {
    let mut v = vec![at(passes, frame)?];
    // An empty value (an empty `--camera`) names no file.
    for p in std::iter::once(&modified.modified).chain(extra.iter().copied()).flatten().filter(|p| !p.is_empty()) {
        v.push(at(p, frame)?);
    }
    Ok(v)
}
