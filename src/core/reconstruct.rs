//! Per-id reconstruction of a frame's environments (thesis 5.1).
//!
//! Gathers each selected id's valid pixels (unit camera-space normal, albedo-free diffuse
//! lighting) and fits its diffuse environment with [`super::diffuse::fit_diffuse_form`]. Only ids
//! whose normals were edited are reconstructed unless all (or a list) are asked for:
//! reconstruction is the expensive step and an unedited object comes back as rendered
//! without it.
//!
//! Gathering runs over rows in parallel and concatenates per-row results in row order, so
//! every object's samples are in the same order whatever the thread count, and so are the
//! fitted coefficients.

use super::balance::{BalanceReport, BalancedPasses};
use super::diffuse::sun::{fit_directional, DirectionalLight};
use super::diffuse::{fit_diffuse_form, regularizer, DiffuseFitForm, DiffuseOptions};
use super::environments::{Environments, FitStats, ObjectEnvironment};
use super::error::{Error, Result};
use super::frame::{Channels, FrameInputs, MaskReport, NormalDefect};
use super::image::ImageView;
use super::reflection::confidence::distance_to_known;
use super::reflection::environment::{
    reconstruct_reflection_in_frame, NoReflection, ReflectionOptions, ReflectionStats,
};
use super::reflection::shared::{Borrowed, SharedReflection};
use super::reflection::view_angle::AngleSums;
use super::reflection::{MapGeometry, SphereMap};
use super::sh::ShRgb;
use glam::Vec3;
use rayon::prelude::*;
use std::collections::{BTreeMap, BTreeSet};

/// Which ids to reconstruct.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum IdSelection {
    /// Ids with at least one pixel whose modified normal differs from the original.
    #[default]
    Edited,
    /// Every id present in the frame.
    All,
    /// These ids (those absent from the frame are reported, not an error).
    List(Vec<f32>),
}

/// Options of [`reconstruct`].
#[derive(Debug, Clone, PartialEq)]
pub struct ReconstructOptions {
    pub diffuse: DiffuseOptions,
    pub ids: IdSelection,
    /// Pixels whose stored normal is shorter than this are antialiased edges mixing the
    /// object with what lies behind it: they are recomposited but not fitted.
    pub min_fit_normal_length: f32,
    /// Reflection environments; `None` skips them (R~ = R0 for every object).
    pub reflection: Option<ReflectionOptions>,
    /// Fit the passes balanced to the beauty ([`super::balance`]): the denoiser's correction
    /// of a denoised beauty, shared out over the noisy passes. Default on.
    pub beauty_balance: bool,
    /// Most ids one reconstruction takes on (default [`DEFAULT_MAX_OBJECTS`]): a frame with
    /// more selected ids is refused before any fit, with the count, so that a damaged id pass
    /// (every pixel its own id) fails at once instead of fitting for minutes.
    pub max_objects: usize,
}

/// Default of [`ReconstructOptions::max_objects`]: 10,000 ids.
pub const DEFAULT_MAX_OBJECTS: usize = 10_000;

impl Default for ReconstructOptions {
    fn default() -> Self {
        ReconstructOptions {
            diffuse: DiffuseOptions::default(),
            ids: IdSelection::Edited,
            min_fit_normal_length: 0.9,
            reflection: Some(ReflectionOptions::default()),
            beauty_balance: true,
            max_objects: DEFAULT_MAX_OBJECTS,
        }
    }
}

/// Texels per face of the map of distances to the fitted normals (diffuse confidence) of an
/// object of at least 3,200 pixels: about 3° per texel, ample for a falloff of tens of
/// degrees. Smaller objects get smaller maps ([`normal_distance_map_size`]).
pub const NORMAL_DISTANCE_MAP_SIZE: usize = 64;

/// Texels per face of the normal-distance map of an object with `pixels` fitted normals:
/// the power of two nearest to `0.8·√pixels` (as [`map_size_for_footprint`] sizes the
/// reflection maps: about a texel per distinct normal), in [16, 64]. A 96-pixel object's
/// map is 16 texels a side (11° a texel, finer than the spread of its few normals) and
/// takes 3 KB instead of the 37 KB of a 64-texel one: ten thousand small ids then keep
/// their maps in 32 MB.
///
/// [`map_size_for_footprint`]: super::reflection::partial::map_size_for_footprint
pub fn normal_distance_map_size(pixels: usize) -> usize {
    super::reflection::partial::footprint_size(pixels, 16, NORMAL_DISTANCE_MAP_SIZE)
}

/// What reconstruction did for one id.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectReport {
    pub id: f32,
    /// Pixels of the id with a valid normal.
    pub pixels: usize,
    /// Fraction of the sphere of directions the fitted normals cover (see [`normal_coverage`]).
    pub coverage: f64,
    /// The smoothness regularization used (the option scaled by the coverage gain).
    pub regularization: f64,
    pub stats: FitStats,
    /// The reflection environment's statistics, or why there is none.
    pub reflection: std::result::Result<ReflectionStats, NoReflection>,
    /// The directional light the diffuse fit separated, if any, and its truncated loss over
    /// the SH alone's ([`super::diffuse::sun`]).
    pub directional_light: Option<(DirectionalLight, f64)>,
    /// What the reflection map took from the frame's other objects (see
    /// [`super::reflection::shared`]).
    pub borrowed: Borrowed,
}

/// What reconstruction did for a frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReconstructReport {
    pub masks: MaskReport,
    pub objects: Vec<ObjectReport>,
    /// Ids present in the frame but not reconstructed (not edited, or not in the list).
    pub skipped_ids: Vec<f32>,
    /// Ids asked for in a list but absent from the frame.
    pub missing_ids: Vec<f32>,
    /// Which ids were fitted on passes balanced to the beauty (`None` when the option is
    /// off).
    pub beauty_balance: Option<BalanceReport>,
}

impl ReconstructReport {
    /// Of the reconstructed objects: how many got a reflection map, and how many got none
    /// because they have fewer pixels than [`ReflectionOptions::min_pixels`].
    pub fn reflection_maps(&self) -> (usize, usize) {
        let built = self.objects.iter().filter(|o| o.reflection.is_ok()).count();
        let small =
            self.objects.iter().filter(|o| matches!(o.reflection, Err(NoReflection::TooFewPixels { .. }))).count();
        (built, small)
    }
}

/// How far (in pixels) an edit of one object reaches into the normals of its neighbours'
/// pixels: the pixel filter spreads each sample over about two pixels (Cycles' default,
/// Blackman–Harris 1.5 px, measured so on the sample scene: no pixel of an unedited object
/// farther than 2 pixels from an edited one changed).
pub const EDIT_SPILL_RADIUS: usize = 2;

/// Ids whose modified normal differs (in any of xyz, compared as stored) from the original
/// normal on at least one pixel with a valid original normal that is not a spill-over of
/// another object's edit.
///
/// The normal pass averages a pixel's samples, so an edit of one object also changes the
/// normals of the neighbouring objects' pixels along their common silhouette, where those
/// pixels hold some of the edited object's samples. Their id's own lighting cannot
/// reproduce that change (such pixels measured better left as rendered). An edited pixel
/// counts when it is *inside* its id's region (every pixel up to [`EDIT_SPILL_RADIUS`]
/// away, a square within the frame, has its id) or when no pixel of another id that near is
/// edited; an id without any inside pixel (a thin or tiny object) counts wherever it is
/// edited.
pub fn edited_ids(frame: &FrameInputs, modified: &ImageView) -> Result<Vec<f32>> {
    frame.check_modified(modified)?;
    let decoder = frame.normal_decoder();
    let (w, h) = (frame.width(), frame.height());
    let r = EDIT_SPILL_RADIUS;
    // Per id (as bits): [edited anywhere, edited where it counts, has an inside pixel].
    type Flags = BTreeMap<u32, [bool; 3]>;
    // Whether the run of equal ids holding pixel x of row y reaches r pixels either side.
    let runs_wide = |y: usize, wide: &mut Vec<bool>| {
        let ids = frame.id_row(y);
        wide.clear();
        wide.resize(w, false);
        let mut start = 0;
        while start < w {
            let id = ids.at(start).map(f32::to_bits);
            let mut end = start + 1;
            while end < w && ids.at(end).map(f32::to_bits) == id {
                end += 1;
            }
            if id.is_some() && end - start > 2 * r {
                wide[start + r..end - r].fill(true);
            }
            start = end;
        }
    };
    let rows: Vec<Flags> = (0..h)
        .into_par_iter()
        .map_init(
            || (Vec::new(), Vec::new()),
            |(wide, here_wide), y| {
                let mut flags = Flags::new();
                let (n_row, m_row) = (frame.normal.row(y), modified.row(y));
                let (nc, mc) = (frame.normal.channels(), modified.channels());
                let here = frame.id_row(y);
                // inside[x]: every row within r has a wide run of this pixel's id at x.
                let mut inside = vec![y >= r && y + r < h; w];
                if inside.first() == Some(&true) {
                    runs_wide(y, here_wide);
                    for yy in y - r..=y + r {
                        let other = frame.id_row(yy);
                        if yy != y {
                            runs_wide(yy, wide);
                        }
                        let wide_yy: &Vec<bool> = if yy == y { here_wide } else { wide };
                        for (x, v) in inside.iter_mut().enumerate() {
                            *v &= wide_yy[x] && other.at(x).map(f32::to_bits) == here.at(x).map(f32::to_bits);
                        }
                    }
                }
                // Whether some pixel of another id within r of (x, y) has a changed normal.
                let foreign_edit_near = |x: usize, id: f32| {
                    (y.saturating_sub(r)..(y + r + 1).min(h)).any(|yy| {
                        let (ids, n, m) = (frame.id_row(yy), frame.normal.row(yy), modified.row(yy));
                        (x.saturating_sub(r)..(x + r + 1).min(w)).any(|xx| {
                            ids.at(xx).map(f32::to_bits) != Some(id.to_bits())
                                && n[xx * nc..xx * nc + 3] != m[xx * mc..xx * mc + 3]
                        })
                    })
                };
                for x in 0..w {
                    let Some(id) = here.at(x) else { continue };
                    let n = &n_row[x * nc..x * nc + 3];
                    let edited = n != &m_row[x * mc..x * mc + 3] && decoder.decode(n).is_ok();
                    let counts = edited && (inside[x] || !foreign_edit_near(x, id));
                    let f = [edited, counts, inside[x]];
                    if f.iter().any(|&b| b) {
                        let e = flags.entry(id.to_bits()).or_default();
                        for i in 0..3 {
                            e[i] |= f[i];
                        }
                    }
                }
                flags
            },
        )
        .collect();
    let mut all = Flags::new();
    for row in rows {
        for (k, f) in row {
            let e = all.entry(k).or_default();
            for i in 0..3 {
                e[i] |= f[i];
            }
        }
    }
    let mut ids: Vec<f32> = all
        .into_iter()
        .filter(|(_, [edited, counts, has_inside])| *counts || (*edited && !*has_inside))
        .map(|(k, _)| f32::from_bits(k))
        .collect();
    ids.sort_by(f32::total_cmp);
    Ok(ids)
}

/// One object's fit samples.
#[derive(Default)]
struct Samples {
    pixels: usize,
    normals: Vec<Vec3>,
    light: Vec<[f32; 3]>,
    /// The diffuse and the specular colour over the angle to the view, on the fitted pixels.
    diffuse_colour: AngleSums,
    specular_colour: AngleSums,
}

/// Reconstructs the environments of the selected ids. `modified` is needed to find edited
/// ids with [`IdSelection::Edited`]. `progress(done, total)` is called once per object, in id
/// order, when the batch of objects reconstructed side by side that holds it is done (one
/// object per thread of the pool; peak memory grows with that many objects' buffers).
pub fn reconstruct(
    frame: &FrameInputs,
    modified: Option<&ImageView>,
    opts: &ReconstructOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(Environments, ReconstructReport)> {
    let done = reconstruct_until(frame, modified, opts, &mut |done, total| {
        progress(done, total);
        true
    })?;
    done.ok_or_else(|| Error::Solver("reconstruction stopped although never asked to".into()))
}

/// [`reconstruct`], stopped when `progress` returns false: then `Ok(None)`, after the batch
/// of objects it was called for (a host's abort).
pub fn reconstruct_until(
    frame: &FrameInputs,
    modified: Option<&ImageView>,
    opts: &ReconstructOptions,
    progress: &mut dyn FnMut(usize, usize) -> bool,
) -> Result<Option<(Environments, ReconstructReport)>> {
    frame.validate()?;
    opts.diffuse.validate()?;
    if !(opts.min_fit_normal_length.is_finite() && (0.0..=1.0).contains(&opts.min_fit_normal_length)) {
        return Err(Error::invalid_parameter("min_fit_normal_length", "must be in [0, 1]"));
    }
    let wanted = wanted_ids(frame, modified, opts)?;

    let balanced = if opts.beauty_balance { Some(BalancedPasses::new(frame)?) } else { None };
    let frame = &match &balanced {
        Some(b) => b.apply(frame),
        None => *frame,
    };
    let (masks, objects, present) = fit_samples(frame, wanted.as_ref(), opts);

    let mut report =
        ReconstructReport { masks, beauty_balance: balanced.as_ref().map(|b| b.report.clone()), ..Default::default() };
    let total = objects.len();
    if total > opts.max_objects {
        return Err(Error::invalid_parameter(
            "max_objects",
            format!(
                "the frame has {total} ids to reconstruct, more than the limit of {} (select ids, or raise the limit)",
                opts.max_objects
            ),
        ));
    }
    // What the objects reconstructed saw unoccluded of the distant environment, lent to
    // each other's unseen directions (reflection::shared): those that get a map, the
    // MAX_LENDERS largest. Only objects reconstructed lend (one not asked for costs
    // nothing): on the ground-truth scenes the grounds, rough and not edited, lending too
    // made the near-flat disc's edit worse (FLIP 0.456× doing nothing against 0.425×) and
    // the glossy sphere's (0.351× against 0.345×).
    let shared = match &opts.reflection {
        Some(r) if r.lend_between_objects => {
            SharedReflection::gather(frame, &lenders(&objects, r.min_pixels()), &r.partial)?
        }
        _ => SharedReflection::default(),
    };
    let mut envs = Vec::with_capacity(total);
    // Objects go by batches of one per thread, each object's reconstruction in parallel
    // itself: the serial stretches of one (its reflection map's faces are filled one per
    // thread, and one face often carries most of the work) then overlap with another's
    // work, where one object at a time left a core idle a quarter of the time. Each object's
    // result does not depend on the others or on the thread count; the results are taken in
    // id order, and `progress` is called for each, in order, once its batch is done.
    let batch = objects_side_by_side();
    let mut objects = objects.into_iter().peekable();
    let mut done = 0;
    while objects.peek().is_some() {
        let group: Vec<(u32, Samples)> = objects.by_ref().take(batch).collect();
        let outcomes: Vec<Result<Option<(ObjectEnvironment, ObjectReport)>>> = group
            .into_par_iter()
            .map(|(key, s)| reconstruct_object(frame, f32::from_bits(key), s, opts, &shared))
            .collect();
        for outcome in outcomes {
            // `None`: nothing to fit; the id is listed with the skipped ones below.
            if let Some((env, object_report)) = outcome? {
                report.objects.push(object_report);
                envs.push(env);
            }
            done += 1;
            if !progress(done, total) {
                return Ok(None);
            }
        }
    }
    let reconstructed: BTreeSet<u32> = envs.iter().map(|e| e.id.to_bits()).collect();
    report.skipped_ids.extend(present.iter().filter(|k| !reconstructed.contains(k)).map(|&k| f32::from_bits(k)));
    report.skipped_ids.sort_by(f32::total_cmp);
    report.skipped_ids.dedup_by(|a, b| a.to_bits() == b.to_bits());
    if let Some(w) = &wanted {
        if matches!(opts.ids, IdSelection::List(_)) {
            report.missing_ids = w.iter().filter(|k| !present.contains(k)).map(|&k| f32::from_bits(k)).collect();
        }
    }
    Ok(Some((Environments::new(envs), report)))
}

/// The ids `opts.ids` selects, as bit patterns; `None` for every id of the frame.
fn wanted_ids(
    frame: &FrameInputs,
    modified: Option<&ImageView>,
    opts: &ReconstructOptions,
) -> Result<Option<BTreeSet<u32>>> {
    Ok(match &opts.ids {
        IdSelection::All => None,
        IdSelection::List(ids) => {
            Some(ids.iter().filter_map(|&v| super::frame::canonical_id(v)).map(f32::to_bits).collect())
        }
        IdSelection::Edited => {
            let m = modified.ok_or_else(|| {
                Error::missing("modified normal", "needed to find which ids were edited (or ask for all ids)")
            })?;
            Some(edited_ids(frame, m)?.into_iter().map(f32::to_bits).collect())
        }
    })
}

/// One pass over the frame's rows: the masks, the fit samples of each selected id (its
/// normals and albedo-free light; its colours' sums over the angle to the view), and every
/// id present.
fn fit_samples(
    frame: &FrameInputs,
    wanted: Option<&BTreeSet<u32>>,
    opts: &ReconstructOptions,
) -> (MaskReport, BTreeMap<u32, Samples>, BTreeSet<u32>) {
    let decoder = frame.normal_decoder();
    let min_len = opts.min_fit_normal_length;
    let views = frame.view_vectors();
    let fit_diffuse_colour = frame.diffuse.has_color();
    // The specular colour only where the reflection is reconstructed.
    let specular_colour = frame.reflection.as_ref().filter(|r| r.has_color() && opts.reflection.is_some());
    let fit_colour = fit_diffuse_colour || specular_colour.is_some();
    // Per row: the masks, every pixel's id and fit sample, and the colours' sums (diffuse,
    // specular) per run of one id.
    type Row = (MaskReport, Vec<(u32, Option<(Vec3, [f32; 3])>)>, Vec<(u32, [AngleSums; 2])>);
    let rows: Vec<Row> = (0..frame.height())
        .into_par_iter()
        .map(|y| {
            let mut masks = MaskReport { pixels: frame.width(), ..Default::default() };
            let mut out = Vec::new();
            let mut colour_runs: Vec<(u32, [AngleSums; 2])> = Vec::new();
            let specular_row = specular_colour.map(|r| r.row(y));
            let (normals, ids, diffuse) = (Channels::of(&frame.normal, y), frame.id_row(y), frame.diffuse.row(y));
            for x in 0..frame.width() {
                let (n, len) = match decoder.decode(normals.pixel(x)) {
                    Ok(v) => v,
                    Err(NormalDefect::Zero) => {
                        masks.no_surface += 1;
                        continue;
                    }
                    Err(NormalDefect::NonFinite) => {
                        masks.nonfinite_normal += 1;
                        continue;
                    }
                };
                let Some(id) = ids.at(x) else {
                    masks.nonfinite_id += 1;
                    continue;
                };
                let key = id.to_bits();
                let selected = wanted.is_none_or(|w| w.contains(&key));
                if !selected {
                    out.push((key, None));
                    continue;
                }
                if len < min_len {
                    masks.edge_pixels_not_fitted += 1;
                    out.push((key, None));
                    continue;
                }
                match diffuse.light(x) {
                    Some(l) => {
                        out.push((key, Some((n, l.to_array()))));
                        if fit_colour {
                            if colour_runs.last().is_none_or(|r| r.0 != key) {
                                colour_runs.push((key, Default::default()));
                            }
                            if let Some((_, [d, s])) = colour_runs.last_mut() {
                                let v = views.at(x, y);
                                if fit_diffuse_colour {
                                    d.add(n, v, diffuse.color(x));
                                }
                                if let Some(row) = &specular_row {
                                    s.add(n, v, row.color(x));
                                }
                            }
                        }
                    }
                    None => {
                        masks.unusable_shading += 1;
                        out.push((key, None));
                    }
                }
            }
            (masks, out, colour_runs)
        })
        .collect();

    let mut masks = MaskReport::default();
    let mut objects: BTreeMap<u32, Samples> = BTreeMap::new();
    let mut present: BTreeSet<u32> = BTreeSet::new();
    for (m, samples, colour_runs) in rows {
        masks.merge(&m);
        for (key, [d, s]) in colour_runs {
            let o = objects.entry(key).or_default();
            o.diffuse_colour.merge(&d);
            o.specular_colour.merge(&s);
        }
        for (key, sample) in samples {
            present.insert(key);
            if wanted.is_some_and(|w| !w.contains(&key)) {
                continue;
            }
            let s = objects.entry(key).or_default();
            s.pixels += 1;
            if let Some((n, l)) = sample {
                s.normals.push(n);
                s.light.push(l);
            }
        }
    }
    // The samples stay while every object is reconstructed: give back what the pushes'
    // doubling reserved beyond them (up to as much again).
    for s in objects.values_mut() {
        s.normals.shrink_to_fit();
        s.light.shrink_to_fit();
    }
    (masks, objects, present)
}

/// Most objects that lend their unoccluded reflections to the others' maps
/// ([`super::reflection::shared`]): the largest of the frame.
pub const MAX_LENDERS: usize = 16;

/// The ids that lend their reflections: of the objects reconstructed, those with at least
/// `min_pixels` fit pixels (the objects that get a map), the [`MAX_LENDERS`] largest (ties
/// to the lower id), in id order.
fn lenders(objects: &BTreeMap<u32, Samples>, min_pixels: usize) -> Vec<f32> {
    let mut by_size: Vec<(usize, u32)> =
        objects.iter().map(|(&k, s)| (s.normals.len(), k)).filter(|&(n, _)| n >= min_pixels).collect();
    by_size.sort_by(|a, b| b.0.cmp(&a.0).then_with(|| f32::from_bits(a.1).total_cmp(&f32::from_bits(b.1))));
    by_size.truncate(MAX_LENDERS);
    let mut ids: Vec<f32> = by_size.into_iter().map(|(_, k)| f32::from_bits(k)).collect();
    ids.sort_by(f32::total_cmp);
    ids
}

/// How many objects [`reconstruct`] reconstructs side by side: one per thread of the pool.
pub fn objects_side_by_side() -> usize {
    rayon::current_num_threads().max(1)
}

/// One object's environments and report from its fit samples, or `None` when every pixel
/// of the id was an edge or had unusable shading (nothing to fit).
fn reconstruct_object(
    frame: &FrameInputs,
    id: f32,
    s: Samples,
    opts: &ReconstructOptions,
    shared: &SharedReflection,
) -> Result<Option<(ObjectEnvironment, ObjectReport)>> {
    if s.normals.is_empty() {
        return Ok(None);
    }
    let coverage = normal_coverage(&s.normals);
    let diffuse_opts = DiffuseOptions {
        regularization: opts.diffuse.regularization * coverage_regularization_gain(coverage),
        ..opts.diffuse.clone()
    };
    let fit = fit_diffuse_form(&s.normals, &s.light, &diffuse_opts).map_err(|e| match e {
        Error::Solver(m) => Error::Solver(format!("id {id}: {m}")),
        other => other,
    })?;
    let stats = FitStats {
        pixels: fit.pixels,
        active_constraints: fit.active_constraints,
        max_violation: fit.max_violation,
        rms_residual: fit.rms_residual,
    };
    let mut env = ObjectEnvironment::diffuse_only(id, fit.sh, stats);
    let mut directional_light = None;
    if opts.diffuse.directional_light
        && opts.diffuse.form == DiffuseFitForm::LeastSquares
        && coverage >= crate::core::diffuse::sun::MIN_COVERAGE
    {
        let reg = regularizer(diffuse_opts.order, s.normals.len(), diffuse_opts.regularization);
        if let Some(d) = fit_directional(&s.normals, &s.light, diffuse_opts.order, &reg) {
            directional_light = Some((d.light, d.loss_ratio));
            let channels: [Vec<f64>; 3] = [0, 1, 2].map(|c| d.sh.iter().map(|v| v[c]).collect());
            env.diffuse = ShRgb::from_channels(diffuse_opts.order, [&channels[0], &channels[1], &channels[2]])?;
            env.sun = Some(d.light);
        }
    }
    env.normal_distance = Some(normal_distance_map(&s.normals)?);
    env.diffuse_curve = s.diffuse_colour.fit();
    env.specular_curve = s.specular_colour.fit();
    // The fit samples are not needed past this point: free them before the reflection.
    let pixels = s.pixels;
    let s_fit_pixels = s.normals.len();
    drop(s);
    let reflection = match &opts.reflection {
        Some(r) if s_fit_pixels < r.min_pixels() => Err(NoReflection::TooFewPixels { pixels: s_fit_pixels }),
        Some(r) => reconstruct_reflection_in_frame(frame, id, r, shared)?,
        None => Err(NoReflection::NoPass),
    };
    let mut borrowed = Borrowed::default();
    let reflection_report = match reflection {
        Ok((r, b)) => {
            let stats = r.stats;
            env.reflection = Some(r);
            borrowed = b;
            Ok(stats)
        }
        Err(why) => {
            env.no_reflection = Some(why);
            Err(why)
        }
    };
    let report = ObjectReport {
        id,
        pixels,
        coverage,
        regularization: diffuse_opts.regularization,
        stats,
        reflection: reflection_report,
        directional_light,
        borrowed,
    };
    Ok(Some((env, report)))
}

/// Angular distance from every direction to the nearest of `normals` (see
/// [`normal_distance_map_size`]), ghosts up to date.
pub fn normal_distance_map(normals: &[Vec3]) -> Result<SphereMap<f32>> {
    let g = MapGeometry::new(normal_distance_map_size(normals.len()))?;
    let mut known = vec![false; g.len()];
    for n in normals {
        let (face, uv) = MapGeometry::locate(*n);
        let t = g.texel_coords(uv);
        let (i, j) = (t.x.round(), t.y.round());
        if i.is_finite() && j.is_finite() {
            let (i, j) = ((i as usize).min(g.size() - 1), (j as usize).min(g.size() - 1));
            // The nearest texel can lie just outside the disk: then the normal is on the seam
            // and the other face's texel holds it.
            if g.is_owned(i, j) {
                known[g.index(face, i, j)] = true;
            } else if let Some((f2, uv2)) = g.ghost_source(face, i, j) {
                let t2 = g.texel_coords(uv2);
                let (i2, j2) = ((t2.x.round() as usize).min(g.size() - 1), (t2.y.round() as usize).min(g.size() - 1));
                if g.is_owned(i2, j2) {
                    known[g.index(f2, i2, j2)] = true;
                }
            }
        }
    }
    let mut d = distance_to_known(&g, &known);
    d.update_ghosts();
    Ok(d)
}

/// Cells per side of the octahedral grid over the sphere used to measure coverage.
const COVERAGE_GRID: usize = 16;

/// Fraction of the sphere of directions that an object's normals cover: the share of cells
/// of a 16×16 octahedral grid holding at least 0.1 % of the pixels (and at least one).
/// A cell fed only by a thin tail of stray normals — antialiased pixels at the object's
/// border, which blend its normal with a neighbour's — does not count.
pub fn normal_coverage(normals: &[Vec3]) -> f64 {
    let g = COVERAGE_GRID;
    let mut counts = vec![0usize; g * g];
    for n in normals {
        let l1 = n.x.abs() + n.y.abs() + n.z.abs();
        if l1.is_nan() || l1 <= 0.0 {
            continue;
        }
        let (mut u, mut v) = (n.x / l1, n.y / l1);
        if n.z < 0.0 {
            let (au, av) = (u.abs(), v.abs());
            u = (1.0 - av) * u.signum();
            v = (1.0 - au) * v.signum();
        }
        let cell = |t: f32| (((t + 1.0) * 0.5 * g as f32) as usize).min(g - 1);
        counts[cell(v) * g + cell(u)] += 1;
    }
    let min_count = ((normals.len() as f64) * 1e-3).ceil().max(1.0) as usize;
    counts.iter().filter(|&&c| c >= min_count).count() as f64 / (g * g) as f64
}

/// Coverage at and above which the regularization is used as given: about what the visible
/// half of a sphere or a torus covers.
pub const FULL_COVERAGE: f64 = 0.25;

/// How much to strengthen the smoothness regularization of an object whose normals cover
/// `coverage` of the sphere: `(FULL_COVERAGE / coverage)²`, at least 1. A near-flat object
/// pins its environment at a few directions only; without this its fitted gradient follows
/// the noise and the stray border normals, and a small tilt of ñ swings D(ñ) far off.
pub fn coverage_regularization_gain(coverage: f64) -> f64 {
    let c = coverage.max(1.0 / (COVERAGE_GRID * COVERAGE_GRID) as f64);
    (FULL_COVERAGE / c).powi(2).max(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::frame::ShadingInput;
    use crate::core::image::Image;

    /// A `w × h` frame facing the camera (normal +z everywhere) with these ids, a flat
    /// beauty and a flat total diffuse shading.
    struct FlatFrame {
        normal: Image,
        id: Image,
        beauty: Image,
        shading: Image,
    }

    impl FlatFrame {
        fn new(w: usize, h: usize, ids: Vec<f32>, beauty: f32, shading: f32) -> FlatFrame {
            FlatFrame {
                normal: Image { data: [0.0, 0.0, 1.0].repeat(w * h), width: w, height: h, channels: 3 },
                id: Image { data: ids, width: w, height: h, channels: 1 },
                beauty: Image::filled(w, h, 3, beauty),
                shading: Image::filled(w, h, 3, shading),
            }
        }

        fn inputs(&self) -> FrameInputs<'_> {
            let mut frame = FrameInputs::new(
                self.beauty.view(),
                ShadingInput::Total { shading: self.shading.view(), color: None },
                self.normal.view(),
            );
            frame.id = Some(self.id.view());
            frame
        }
    }

    #[test]
    fn coverage_tells_a_plane_from_a_sphere_and_ignores_stray_normals() {
        // A plane facing the camera, with 0.05 % stray border normals spread over 20°.
        let mut plane = vec![Vec3::new(0.1, 0.3, 1.0).normalize(); 20_000];
        for i in 0..10 {
            plane.push(Vec3::new(0.1 + 0.03 * i as f32, 0.3, 1.0).normalize());
        }
        let c_plane = normal_coverage(&plane);
        assert!(c_plane <= 2.0 / 256.0, "{c_plane}");
        // The visible hemisphere of a sphere.
        let mut sphere = Vec::new();
        for j in 0..200 {
            for i in 0..200 {
                let (u, v) = (i as f32 / 100.0 - 1.0, j as f32 / 100.0 - 1.0);
                let d = 1.0 - u * u - v * v;
                if d > 0.0 {
                    sphere.push(Vec3::new(u, v, d.sqrt()));
                }
            }
        }
        let c_sphere = normal_coverage(&sphere);
        assert!(c_sphere >= FULL_COVERAGE, "{c_sphere}");
        assert_eq!(coverage_regularization_gain(c_sphere), 1.0);
        assert!(coverage_regularization_gain(c_plane) > 500.0);
        assert!(coverage_regularization_gain(0.0).is_finite());
    }

    #[test]
    fn more_ids_than_the_limit_are_refused_before_any_fit() {
        // Every pixel its own id, as a damaged id pass decodes.
        let (w, h) = (16, 8);
        let flat = FlatFrame::new(w, h, (0..w * h).map(|i| i as f32).collect(), 0.5, 0.5);
        let frame = flat.inputs();
        let opts =
            ReconstructOptions { ids: IdSelection::All, reflection: None, max_objects: 100, ..Default::default() };
        let e = reconstruct(&frame, None, &opts, &mut |_, _| {}).unwrap_err().to_string();
        assert!(e.contains("128 ids") && e.contains("limit of 100"), "{e}");
        let opts = ReconstructOptions { max_objects: 128, ..opts };
        let (envs, _) = reconstruct(&frame, None, &opts, &mut |_, _| {}).unwrap();
        assert_eq!(envs.ids().len(), 128);
    }

    #[test]
    fn objects_under_the_threshold_get_no_reflection_map_and_are_counted() {
        // Two ids, 24 and 40 pixels, with a reflection pass; a threshold of 30 pixels.
        let (w, h) = (8, 8);
        let flat = FlatFrame::new(w, h, (0..w * h).map(|i| if i < 24 { 1.0 } else { 2.0 }).collect(), 0.8, 0.4);
        let mut frame = flat.inputs();
        frame.reflection = Some(ShadingInput::Total { shading: flat.shading.view(), color: None });
        let reflection = ReflectionOptions { min_pixels: Some(30), ..Default::default() };
        let opts = ReconstructOptions { ids: IdSelection::All, reflection: Some(reflection), ..Default::default() };
        let (_, report) = reconstruct(&frame, None, &opts, &mut |_, _| {}).unwrap();
        assert_eq!(report.objects[0].reflection, Err(NoReflection::TooFewPixels { pixels: 24 }));
        assert!(!matches!(report.objects[1].reflection, Err(NoReflection::TooFewPixels { .. })));
        assert_eq!(report.reflection_maps().1, 1);
    }

    #[test]
    fn edits_spilling_over_a_silhouette_do_not_make_the_neighbour_edited() {
        // A 5×5 object (id 1, x and y in 6..11) in a 17×17 background (id 2); every pixel of
        // the object and the two rings of background pixels around it edited, as a pixel
        // filter spreads an edit (EDIT_SPILL_RADIUS = 2).
        assert_eq!(EDIT_SPILL_RADIUS, 2);
        let (w, h) = (17, 17);
        let mut ids = vec![2.0f32; w * h];
        for y in 6..11 {
            for x in 6..11 {
                ids[y * w + x] = 1.0;
            }
        }
        let flat = FlatFrame::new(w, h, ids, 0.5, 0.5);
        let normal = flat.normal.clone();
        let edit = |img: &mut Image, x: usize, y: usize| img.data[3 * (y * w + x)] = 0.3;
        let mut modified = normal.clone();
        for y in 4..13 {
            for x in 4..13 {
                edit(&mut modified, x, y);
            }
        }
        let frame = flat.inputs();
        let edited = |m: &Image| edited_ids(&frame, &m.view()).unwrap();
        assert_eq!(edited(&modified), vec![1.0]);
        // Within two pixels of the frame's border the background is not inside, but no other
        // id's edit is near: it counts.
        let mut border = modified.clone();
        edit(&mut border, 8, 15);
        assert_eq!(edited(&border), vec![1.0, 2.0]);
        // Three pixels from the object and the border, the background is inside: a decal
        // there makes it edited.
        let mut decal = modified.clone();
        edit(&mut decal, 8, 14);
        assert_eq!(edited(&decal), vec![1.0, 2.0]);
        // Only the background edited, far from the object: the background alone.
        let mut background = normal.clone();
        edit(&mut background, 2, 2);
        assert_eq!(edited(&background), vec![2.0]);
        // The object's centre edited: the object alone. An edit near its rim is not inside,
        // but no other id's pixel near it is edited: it counts.
        let mut object = normal.clone();
        edit(&mut object, 8, 8);
        assert_eq!(edited(&object), vec![1.0]);
        let mut rim = normal.clone();
        edit(&mut rim, 6, 8);
        assert_eq!(edited(&rim), vec![1.0]);
        // The background's pixel next to that rim edit edited too: it has the object's edit
        // near, so it does not count (the object's edits do, its centre being inside).
        edit(&mut rim, 8, 8);
        edit(&mut rim, 5, 8);
        assert_eq!(edited(&rim), vec![1.0]);
    }

    #[test]
    fn edited_ids_are_the_ids_of_changed_usable_normals() {
        // Two rows of six pixels facing the camera; the ids come in runs.
        let (w, h) = (6, 2);
        let ids = [1.0, 1.0, 2.0, 2.0, f32::NAN, 3.0, 3.0, 3.0, 3.0, 4.0, 4.0, -0.0];
        let mut normal = Image::filled(w, h, 3, 0.0);
        for k in 0..w * h {
            normal.data[3 * k + 2] = 1.0;
        }
        // Pixel (0, 1) (id 3) has no usable normal.
        normal.data[3 * 6 + 2] = 0.0;
        let mut modified = normal.clone();
        // Changed: (1, 0) id 1; (4, 0) no id; (0, 1) id 3 but unusable, then (1, 1) id 3;
        // (5, 1) id −0, the same surface as 0. Unchanged: ids 2 and 4.
        for k in [1, 4, 6, 7, 11] {
            modified.data[3 * k] = 0.5;
        }
        let id = Image { data: ids.to_vec(), width: w, height: h, channels: 1 };
        let (beauty, shading) = (Image::filled(w, h, 3, 0.5), Image::filled(w, h, 3, 0.5));
        let mut frame = FrameInputs::new(
            beauty.view(),
            ShadingInput::Total { shading: shading.view(), color: None },
            normal.view(),
        );
        frame.id = Some(id.view());
        assert_eq!(edited_ids(&frame, &modified.view()).unwrap(), vec![0.0, 1.0, 3.0]);
        // Only the unusable pixel of id 3 changed: id 3 is not edited.
        let mut only_unusable = normal.clone();
        only_unusable.data[3 * 6] = 0.5;
        assert_eq!(edited_ids(&frame, &only_unusable.view()).unwrap(), Vec::<f32>::new());
    }
}
