//! Per-id reconstruction of a frame's environments (thesis 5.1).
//!
//! Gathers each selected id's valid pixels (unit camera-space normal, albedo-free diffuse
//! lighting) and fits its diffuse environment with [`super::diffuse::fit_diffuse`]. Only ids
//! whose normals were edited are reconstructed unless all (or a list) are asked for:
//! reconstruction is the expensive step and an unedited object comes back as rendered
//! without it.
//!
//! Gathering runs over rows in parallel and concatenates per-row results in row order, so
//! every object's samples are in the same order whatever the thread count, and so are the
//! fitted coefficients.

use super::diffuse::{fit_diffuse, DiffuseOptions};
use super::environments::{Environments, FitStats, ObjectEnvironment};
use super::error::{Error, Result};
use super::frame::{Channels, FrameInputs, MaskReport, NormalDefect};
use super::image::ImageView;
use super::reflection::confidence::distance_to_known;
use super::reflection::environment::{reconstruct_reflection, NoReflection, ReflectionOptions, ReflectionStats};
use super::reflection::{MapGeometry, SphereMap};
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
}

impl Default for ReconstructOptions {
    fn default() -> Self {
        ReconstructOptions {
            diffuse: DiffuseOptions::default(),
            ids: IdSelection::Edited,
            min_fit_normal_length: 0.9,
            reflection: Some(ReflectionOptions::default()),
        }
    }
}

/// Texels per face of the map of distances to the fitted normals (diffuse confidence):
/// about 3° per texel, ample for a falloff of tens of degrees.
pub const NORMAL_DISTANCE_MAP_SIZE: usize = 64;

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
}

/// Ids whose modified normal differs (in any of xyz, compared as stored) from the original
/// normal on at least one pixel with a valid original normal.
pub fn edited_ids(frame: &FrameInputs, modified: &ImageView) -> Result<Vec<f32>> {
    check_modified(frame, modified)?;
    let decoder = frame.normal_decoder();
    let sets: Vec<BTreeSet<u32>> = (0..frame.height())
        .into_par_iter()
        .map(|y| {
            let mut set = BTreeSet::new();
            let (n_row, m_row, ids) = (frame.normal.row(y), modified.row(y), frame.id_row(y));
            let (nc, mc) = (frame.normal.channels(), modified.channels());
            // Objects come in runs along a row: the set is only searched when the id changes.
            let mut last = None;
            for x in 0..frame.width() {
                let n = &n_row[x * nc..x * nc + 3];
                if n == &m_row[x * mc..x * mc + 3] {
                    continue;
                }
                let Some(id) = ids.at(x) else { continue };
                if last != Some(id.to_bits()) && decoder.decode(n).is_ok() {
                    set.insert(id.to_bits());
                    last = Some(id.to_bits());
                }
            }
            set
        })
        .collect();
    let mut all = BTreeSet::new();
    sets.into_iter().for_each(|s| all.extend(s));
    let mut ids: Vec<f32> = all.into_iter().map(f32::from_bits).collect();
    ids.sort_by(f32::total_cmp);
    Ok(ids)
}

pub(crate) fn check_modified(frame: &FrameInputs, modified: &ImageView) -> Result<()> {
    if (modified.width(), modified.height()) != (frame.width(), frame.height()) {
        return Err(Error::SizeMismatch {
            buffer: "modified normal".into(),
            expected: (frame.width(), frame.height()),
            found: (modified.width(), modified.height()),
        });
    }
    if modified.channels() < 3 {
        return Err(Error::TooFewChannels { buffer: "modified normal".into(), needed: 3, found: modified.channels() });
    }
    Ok(())
}

/// One object's fit samples.
#[derive(Default)]
struct Samples {
    pixels: usize,
    normals: Vec<Vec3>,
    light: Vec<[f32; 3]>,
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
    frame.validate()?;
    opts.diffuse.validate()?;
    if !(opts.min_fit_normal_length.is_finite() && (0.0..=1.0).contains(&opts.min_fit_normal_length)) {
        return Err(Error::invalid_parameter("min_fit_normal_length", "must be in [0, 1]"));
    }
    let wanted: Option<BTreeSet<u32>> = match &opts.ids {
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
    };

    let decoder = frame.normal_decoder();
    let min_len = opts.min_fit_normal_length;
    type Row = (MaskReport, Vec<(u32, Option<(Vec3, [f32; 3])>)>);
    let rows: Vec<Row> = (0..frame.height())
        .into_par_iter()
        .map(|y| {
            let mut masks = MaskReport { pixels: frame.width(), ..Default::default() };
            let mut out = Vec::new();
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
                let selected = wanted.as_ref().is_none_or(|w| w.contains(&key));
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
                    Some(l) => out.push((key, Some((n, l.to_array())))),
                    None => {
                        masks.unusable_shading += 1;
                        out.push((key, None));
                    }
                }
            }
            (masks, out)
        })
        .collect();

    let mut masks = MaskReport::default();
    let mut objects: BTreeMap<u32, Samples> = BTreeMap::new();
    let mut present: BTreeSet<u32> = BTreeSet::new();
    for (m, samples) in rows {
        masks.merge(&m);
        for (key, sample) in samples {
            present.insert(key);
            if wanted.as_ref().is_some_and(|w| !w.contains(&key)) {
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

    let mut report = ReconstructReport { masks, ..Default::default() };
    let total = objects.len();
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
        let outcomes: Vec<Result<Option<(ObjectEnvironment, ObjectReport)>>> =
            group.into_par_iter().map(|(key, s)| reconstruct_object(frame, f32::from_bits(key), s, opts)).collect();
        for outcome in outcomes {
            // `None`: nothing to fit; the id is listed with the skipped ones below.
            if let Some((env, object_report)) = outcome? {
                report.objects.push(object_report);
                envs.push(env);
            }
            done += 1;
            progress(done, total);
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
    Ok((Environments::new(envs), report))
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
) -> Result<Option<(ObjectEnvironment, ObjectReport)>> {
    if s.normals.is_empty() {
        return Ok(None);
    }
    let coverage = normal_coverage(&s.normals);
    let diffuse_opts = DiffuseOptions {
        regularization: opts.diffuse.regularization * coverage_regularization_gain(coverage),
        ..opts.diffuse.clone()
    };
    let fit = fit_diffuse(&s.normals, &s.light, &diffuse_opts).map_err(|e| match e {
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
    env.normal_distance = Some(normal_distance_map(&s.normals)?);
    // The fit samples are not needed past this point: free them before the reflection.
    let pixels = s.pixels;
    drop(s);
    let reflection = match &opts.reflection {
        Some(r) => reconstruct_reflection(frame, id, r)?,
        None => Err(NoReflection::NoPass),
    };
    let reflection_report = match reflection {
        Ok(r) => {
            let stats = r.stats;
            env.reflection = Some(r);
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
    };
    Ok(Some((env, report)))
}

/// Angular distance from every direction to the nearest of `normals` (see
/// [`NORMAL_DISTANCE_MAP_SIZE`]), ghosts up to date.
pub fn normal_distance_map(normals: &[Vec3]) -> Result<SphereMap<f32>> {
    let g = MapGeometry::new(NORMAL_DISTANCE_MAP_SIZE)?;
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
