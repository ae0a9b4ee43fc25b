//! The row kernel: a row's pixels classified in chunks, their lanes shaded, the results
//! written; the per-row state and counters.

use super::*;

/// What happened to one row's pixels: the [`RecompositeReport`] fields the row kernel counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct RowCounts {
    pub(super) recomposited: usize,
    pub(super) reshaded: usize,
    pub(super) edited_without_environment: usize,
    pub(super) invalid_modified_normal: usize,
    pub(super) masked: usize,
    pub(super) edge_pixels_kept: usize,
}

impl RowCounts {
    pub(super) const FIELDS: usize = 6;

    /// The counts in field order (to sum them over rows).
    pub(super) fn fields(self) -> [usize; Self::FIELDS] {
        [
            self.recomposited,
            self.reshaded,
            self.edited_without_environment,
            self.invalid_modified_normal,
            self.masked,
            self.edge_pixels_kept,
        ]
    }

    pub(super) fn from_fields(f: [usize; Self::FIELDS]) -> Self {
        let [recomposited, reshaded, edited_without_environment, invalid_modified_normal, masked, edge_pixels_kept] = f;
        RowCounts {
            recomposited,
            reshaded,
            edited_without_environment,
            invalid_modified_normal,
            masked,
            edge_pixels_kept,
        }
    }
}

/// What the pixel loop needs of one object, hoisted out of it.
pub(super) struct ObjectTables<'a> {
    pub(super) diffuse: &'a ShRgb,
    /// The object's directional light, where the fit separated one.
    pub(super) light: Option<LightLanes>,
    pub(super) normal_distance: Option<&'a SphereMap<f32>>,
    /// R in `xyz`, the distance to covered directions in `w`.
    pub(super) reflection: Option<&'a SphereMap<Vec4>>,
    /// The specular and diffuse colours' curves over the angle to the view, where they
    /// are applied.
    pub(super) specular_curve: Option<AngleCurve>,
    pub(super) diffuse_curve: Option<AngleCurve>,
    /// The maps' footprint constants (those of the smallest grid where there is no map).
    pub(super) normal_distance_grid: GridConstants,
    pub(super) reflection_grid: GridConstants,
}

impl<'a> ObjectTables<'a> {
    pub(super) fn of(o: &'a ObjectEnvironment, params: &RecompositeParams) -> Self {
        let normal_distance = o.normal_distance.as_ref();
        let reflection = o.reflection.as_ref().map(|r| r.packed());
        // Without a map the footprints are computed but never read.
        let grid =
            |g: Option<&MapGeometry>| g.map_or(GridConstants { h: 1.0, c: 0.0, max: 0.0, size: 0 }, GridConstants::of);
        ObjectTables {
            diffuse: &o.diffuse,
            light: o.sun.as_ref().map(|l| LightLanes::of(l, o.diffuse.order())),
            normal_distance,
            reflection,
            specular_curve: o.specular_curve.filter(|_| params.fresnel),
            diffuse_curve: o.diffuse_curve.filter(|_| params.fresnel),
            normal_distance_grid: grid(normal_distance.map(|m| m.geometry())),
            reflection_grid: grid(reflection.map(|m| m.geometry())),
        }
    }
}

/// What every row of one recomposite call shares.
pub(super) struct RowContext<'a, 'f> {
    pub(super) frame: &'a FrameInputs<'f>,
    pub(super) modified: &'a ImageView<'f>,
    pub(super) envs: &'a Environments,
    pub(super) objects: &'a [ObjectTables<'a>],
    pub(super) params: &'a RecompositeParams,
    pub(super) decoder: &'a NormalDecoder,
    pub(super) views: &'a ViewVectors,
    /// Whether some object has a reflection map (the reflection passes are then read, and
    /// requested ahead with the other streams, see [`StreamPrefetch`]).
    pub(super) reshades_reflection: bool,
    /// Whether the coverage is a buffer of its own, not the beauty's alpha read in place
    /// (whose lines are the beauty's).
    pub(super) alpha_apart: bool,
    /// The reflection changes read off the rendered image, where there are any.
    pub(super) transport: Option<&'a Transport>,
}

/// What happened to the reshaded pixels of one object (a run of a chunk, a row, the frame).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct IdShading {
    pub(super) reshaded: usize,
    /// Pixels whose diffuse term fell back towards D0 (confidence below 1).
    pub(super) diffuse_fallback: usize,
    /// Pixels whose reflection term fell back towards R0.
    pub(super) reflection_fallback: usize,
    pub(super) reflection_reshaded: usize,
}

impl IdShading {
    /// The counters in declaration order (for per-id atomics).
    pub(super) fn fields(self) -> [usize; 4] {
        [self.reshaded, self.diffuse_fallback, self.reflection_fallback, self.reflection_reshaded]
    }

    pub(super) fn from_fields(
        [reshaded, diffuse_fallback, reflection_fallback, reflection_reshaded]: [usize; 4],
    ) -> Self {
        IdShading { reshaded, diffuse_fallback, reflection_fallback, reflection_reshaded }
    }

    fn add(&mut self, o: IdShading) {
        let (a, b) = (self.fields(), o.fields());
        *self = IdShading::from_fields(std::array::from_fn(|i| a[i] + b[i]));
    }
}

/// Per-id counters of one row: (object index, its counters), in runs of one object.
pub(super) type IdCounts = Vec<(usize, IdShading)>;

/// Pixels per chunk of a row. A chunk's reshaded pixels are collected first; their
/// arithmetic then runs over structure-of-arrays lanes (which vectorizes), and their map
/// reads in a short loop of their own, so the reads of many pixels are in flight at once.
pub(super) const CHUNK: usize = 64;

/// A reshaded pixel of the current chunk.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Pending {
    pub(super) x: usize,
    pub(super) object: usize,
}

/// What a thread's rows reuse: two chunks' lanes (one being located while the other is
/// shaded) and the normal-distance texels. Every lane a row reads is written by that row
/// first.
pub(super) struct Scratch {
    pub(super) batches: [Batch; 2],
    pub(super) nd_values: Box<[f32; CHUNK]>,
}

impl Scratch {
    pub(super) fn new() -> Self {
        Scratch { batches: [Batch::new(), Batch::new()], nd_values: Box::new([0.0; CHUNK]) }
    }
}

/// One row of every input recompositing reads.
pub(super) struct RowInputs<'f> {
    pub(super) beauty: Channels<'f>,
    pub(super) normal: Channels<'f>,
    pub(super) modified: Channels<'f>,
    pub(super) ids: IdRow<'f>,
    pub(super) diffuse: ShadingRow<'f>,
    pub(super) reflection: Option<ShadingRow<'f>>,
    pub(super) ao: WeightRow<'f>,
    pub(super) refl_occ: WeightRow<'f>,
    pub(super) alpha: WeightRow<'f>,
}

/// The environments of id `id`, through a one-entry cache (ids come in runs).
#[inline(always)]
pub(super) fn env_of(envs: &Environments, cached: &mut Option<(u32, Option<usize>)>, id: f32) -> Option<usize> {
    match *cached {
        Some((k, e)) if k == id.to_bits() => e,
        _ => {
            let e = envs.index_of(id);
            *cached = Some((id.to_bits(), e));
            e
        }
    }
}

/// Adds one reshaded pixel's counters to the row's per-id list.
#[inline(always)]
pub(super) fn count_id(local_ids: &mut IdCounts, object: usize, counts: IdShading) {
    match local_ids.last_mut() {
        Some((k, c)) if *k == object => c.add(counts),
        _ => local_ids.push((object, counts)),
    }
}

/// Writes the runs of consecutive pixels of one object among `pending` into `runs`, as
/// (first lane, end lane, object); returns how many there are.
#[inline(always)]
pub(super) fn find_runs(pending: &[Pending], runs: &mut [(usize, usize, usize); CHUNK]) -> usize {
    let mut n = 0;
    for (k, p) in pending.iter().enumerate().take(CHUNK) {
        if n > 0 && runs[n - 1].2 == p.object {
            runs[n - 1].1 = k + 1;
        } else {
            runs[n] = (k, k + 1, p.object);
            n += 1;
        }
    }
    n
}

/// Copies the beauty of pixels `x0..x1` of a row (`bc` channels) into `out_row` (`oc`
/// channels): RGB, then the beauty's further channels or 1.
#[inline(always)]
pub(super) fn copy_beauty(beauty: &Channels, bc: usize, x0: usize, x1: usize, out_row: &mut [f32], oc: usize) {
    if oc == bc {
        out_row[x0 * oc..x1 * oc].copy_from_slice(beauty.pixels(x0, x1));
    } else {
        for x in x0..x1 {
            let i = beauty.pixel(x);
            let o = &mut out_row[x * oc..x * oc + oc];
            o[..3].copy_from_slice(&i[..3]);
            for c in 3..oc {
                o[c] = if c < bc { i[c] } else { 1.0 };
            }
        }
    }
}

/// Recomposites row `y` into `out_row` (`oc` channels per pixel); returns the row's
/// counters and the per-id counters.
///
/// The row is compiled for the widest vector unit of the CPU (found at run time); no
/// operation is fused or reordered, so every instruction set gives the same bytes.
pub(super) fn recomposite_row(
    ctx: &RowContext,
    scratch: &mut Scratch,
    y: usize,
    out_row: &mut [f32],
    oc: usize,
) -> (RowCounts, IdCounts) {
    struct Row<'c, 'a, 'f, 'o, 's> {
        ctx: &'c RowContext<'a, 'f>,
        scratch: &'s mut Scratch,
        y: usize,
        out_row: &'o mut [f32],
        oc: usize,
    }
    impl pulp::WithSimd for Row<'_, '_, '_, '_, '_> {
        type Output = (RowCounts, IdCounts);
        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, _: S) -> Self::Output {
            row_kernel(self.ctx, self.scratch, self.y, self.out_row, self.oc)
        }
    }
    pulp::Arch::new().dispatch(Row { ctx, scratch, y, out_row, oc })
}

/// [`recomposite_row`]'s body. Per chunk of [`CHUNK`] pixels: the beauty is copied out; one
/// pass classifies every pixel and finishes those that are not reshaded (a chunk whose
/// pixels are all reshaded with one object's environments skips it and fills its lanes
/// straight from the rows, see [`Batch::fill_uniform`]); the reshaded ones then go through
/// normal decoding, reflected directions and map footprints in lanes, the texel reads, and
/// the shading. Every pixel's arithmetic is that of the per-pixel
/// formulas whatever the chunking, so the output depends on neither the chunking nor the
/// thread count (rows are independent).
#[inline(always)]
pub(super) fn row_kernel(
    ctx: &RowContext,
    scratch: &mut Scratch,
    y: usize,
    out_row: &mut [f32],
    oc: usize,
) -> (RowCounts, IdCounts) {
    let RowContext { frame, modified, envs, objects, params, reshades_reflection, alpha_apart, transport, .. } = *ctx;
    let mut local = RowCounts::default();
    let mut local_ids: IdCounts = Vec::new();
    let row = RowInputs {
        beauty: Channels::of(&frame.beauty, y),
        normal: Channels::of(&frame.normal, y),
        modified: Channels::of(modified, y),
        ids: frame.id_row(y),
        diffuse: frame.diffuse.row(y),
        reflection: frame.reflection.as_ref().map(|r| r.row(y)),
        ao: WeightRow::of(&frame.ao, y),
        // The occlusion pass is read (and its lines requested ahead) only by the forms that use it.
        refl_occ: WeightRow::of(
            &frame.reflection_occlusion.filter(|_| params.reflection_occlusion.reads_occlusion()),
            y,
        ),
        alpha: WeightRow::of_channel(&frame.alpha, y, frame.alpha_channel),
    };
    let bc = frame.beauty.channels();
    let cos_epsilon = params.epsilon.min(std::f32::consts::PI).cos();
    let width = frame.width();
    let needs_r0 = needs_r0(params);
    // Whether R0 and S are read at every reshaded pixel (the transport reads them).
    let reads_r0 = needs_r0 || transport.is_some();
    // Whether R(r), at the rendered direction, is looked up too.
    let reads_rendered_direction = params.reflection_occlusion.reads_rendered_direction();

    let mut cached: Option<(u32, Option<usize>)> = None;
    let Scratch { batches, nd_values } = scratch;
    let prefetch = Prefetch::new();
    let chunks = width.div_ceil(CHUNK);
    // The reflection passes are read where some pixel's reflection is reshaded, or where R0
    // enters every result.
    let reflection_read = reshades_reflection || needs_r0;
    let mut ahead = StreamPrefetch::none();
    // Chunk c is classified and located while chunk c − 1 is shaded: the cache lines of a
    // chunk's texels are requested a whole chunk of work before they are read.
    for c in 0..=chunks {
        if c < chunks {
            let (x0, x1) = (c * CHUNK, ((c + 1) * CHUNK).min(width));
            // The beauty goes out first, a chunk at a time so that its lines are still in
            // cache when the chunk's recomposited pixels overwrite it.
            copy_beauty(&row.beauty, bc, x0, x1, out_row, oc);
            let read = (reflection_read, alpha_apart);
            ahead = StreamPrefetch::of(&row, read, (out_row, oc), x0 + STREAM_AHEAD, CHUNK);
            ahead.issue_quarter(&prefetch);
            let batch = &mut batches[c % 2];
            // Pass 1, inside an edited object: every pixel of the chunk is reshaded.
            let uniform = row.ids.uniform(x0, x1 - x0).and_then(|id| env_of(envs, &mut cached, id));
            let filled = uniform.is_some_and(|object| {
                batch.fill_uniform(&row, x0, x1 - x0, object, &objects[object], params.min_normal_length, reads_r0)
            });
            if filled {
                local.recomposited += batch.np;
                local.reshaded += batch.np;
            } else {
                // Pass 1 otherwise: classify; finish every recomposited pixel that is not reshaded.
                batch.np = 0;
                batch.any_reflection = false;
                classify_chunk(ctx, &row, (x0, x1), &mut cached, batch, &mut local, (out_row, oc));
            }
            ahead.issue_quarter(&prefetch);
            // A chunk filled whole from one object is one run, without a scan.
            batch.n_runs = match uniform.filter(|_| filled) {
                Some(object) => {
                    batch.runs[0] = (0, batch.np, object);
                    1
                }
                None => find_runs(&batch.pending[..batch.np], &mut batch.runs),
            };
            locate_chunk(ctx, y, batch, &prefetch, cos_epsilon);
        }
        if c >= 1 {
            let batch = &mut batches[(c - 1) % 2];
            let Batch { lanes, runs, n_runs, any_reflection, .. } = batch;
            let runs = &runs[..*n_runs];
            read_texels(lanes, runs, objects, nd_values, *any_reflection, params, reads_rendered_direction);
            ahead.issue_quarter(&prefetch);
            shade_chunk(ctx, y, batch, &mut local, &mut local_ids, (&mut ahead, &prefetch), (out_row, oc));
        }
    }
    (local, local_ids)
}

/// Whether R0 enters a pixel's result when its reflection is not reshaded.
#[inline(always)]
fn needs_r0(params: &RecompositeParams) -> bool {
    params.k_reflection != 1.0 || matches!(params.composition, Composition::Gamma(_))
}

/// Pass 1 of a chunk that is not filled whole from one object: every pixel of `x0..x1`
/// classified; the reshaded ones go to the batch's lanes, every other recomposited pixel is
/// finished here.
#[inline(always)]
fn classify_chunk(
    ctx: &RowContext,
    row: &RowInputs,
    (x0, x1): (usize, usize),
    cached: &mut Option<(u32, Option<usize>)>,
    batch: &mut Batch,
    local: &mut RowCounts,
    (out_row, oc): (&mut [f32], usize),
) {
    let RowContext { envs, objects, params, decoder, transport, .. } = *ctx;
    let RowInputs { beauty, normal, modified, ids, diffuse, reflection, ao, refl_occ, alpha } = row;
    let Batch { lanes, pending, np, any_reflection, .. } = batch;
    let lanes = &mut **lanes;
    let r0_at = |x: usize| reflection.as_ref().map_or(Vec3::ZERO, |r| r.total(x));
    let needs_r0 = needs_r0(params);
    for x in x0..x1 {
        let Some(id) = ids.at(x) else { continue };
        let env_index = env_of(envs, cached, id);
        let (n_raw, m_raw) = (normal.xyz(x), modified.xyz(x));
        let edited = n_raw != m_raw;
        let Some(env_index) = env_index else {
            if edited && decoder.length_squared(n_raw).is_ok() {
                local.edited_without_environment += 1;
            }
            continue;
        };
        let Ok(n_len2) = decoder.length_squared(n_raw) else { continue };
        let d0 = diffuse.total(x);
        if !d0.is_finite() {
            local.masked += 1;
            continue;
        }
        local.recomposited += 1;
        if edited {
            let n_len = n_len2.sqrt();
            if n_len < params.min_normal_length {
                local.edge_pixels_kept += 1;
            } else if let Ok(m_len2) = decoder.length_squared(m_raw) {
                local.reshaded += 1;
                let k = *np;
                pending[k] = Pending { x, object: env_index };
                let rho = diffuse.color(x);
                for c in 0..3 {
                    (lanes.d0[c][k], lanes.rho[c][k]) = (d0[c], rho[c]);
                }
                lanes.ao[k] = ao.at(x);
                for c in 0..3 {
                    (lanes.n[c][k], lanes.m[c][k]) = (n_raw[c], m_raw[c]);
                }
                (lanes.n_len[k], lanes.m_len2[k], lanes.px[k]) = (n_len, m_len2, x as f32);
                let t = &objects[env_index];
                for (lane, &i) in lanes.beauty.iter_mut().zip(beauty.xyz(x)) {
                    lane[k] = i;
                }
                lanes.alpha[k] = alpha.at(x);
                // The reflection passes are read only where the result needs them.
                let has_map = t.reflection.is_some() && reflection.is_some();
                lanes.has_map[k] = has_map;
                match &reflection {
                    Some(r) if has_map || transport.is_some() || t.specular_curve.is_some() => {
                        let (r0, spec) = (r.total(x), r.color(x));
                        for c in 0..3 {
                            (lanes.r0[c][k], lanes.spec[c][k]) = (r0[c], spec[c]);
                        }
                        lanes.refl_occ[k] = refl_occ.at(x);
                    }
                    _ if needs_r0 => {
                        let r0 = r0_at(x);
                        for c in 0..3 {
                            lanes.r0[c][k] = r0[c];
                        }
                    }
                    _ => {}
                }
                *any_reflection |= has_map;
                *np += 1;
                continue;
            } else {
                local.invalid_modified_normal += 1;
            }
        }
        let i = beauty.xyz(x);
        let result = compose(params, Vec3::from_slice(i), alpha.at(x), d0, d0, None, || r0_at(x));
        if result.is_finite() {
            out_row[x * oc..x * oc + 3].copy_from_slice(&result.to_array());
        } else {
            // Only reachable with a non-finite beauty or reflection pass: keep the pixel.
            local.recomposited -= 1;
            local.masked += 1;
        }
    }
}

/// Pass 2 of a classified chunk: the normals decoded, the view vectors and reflected
/// directions, ν, and the map footprints located, one run of pixels of one object at a time;
/// the cache lines of the reflection footprints are asked for at once.
#[inline(always)]
fn locate_chunk(ctx: &RowContext, y: usize, batch: &mut Batch, prefetch: &Prefetch, cos_epsilon: f32) {
    let RowContext { objects, params, decoder, views, .. } = *ctx;
    let Batch { lanes, np, any_reflection, runs, n_runs, .. } = batch;
    let lanes = &mut **lanes;
    let rotation = decoder.rotation();
    let reads_rendered_direction = params.reflection_occlusion.reads_rendered_direction();
    if *np == 0 {
        return;
    }
    // Pass 2: decoding, reflected directions, ν and footprints, in lanes.
    lanes.decode(*np, rotation);
    let curves =
        runs[..*n_runs].iter().any(|r| objects[r.2].diffuse_curve.is_some() || objects[r.2].specular_curve.is_some());
    if *any_reflection || curves {
        views.lanes_into(y, &lanes.px, *np, &mut lanes.v);
        lanes.view_cosines(*np);
    }
    if *any_reflection {
        lanes.reflect(*np, params.epsilon, cos_epsilon);
    }
    // The footprints, one run of pixels of one object at a time; the cache lines
    // of the reflection footprints are asked for at once. The normal-distance
    // maps (NORMAL_DISTANCE_MAP_SIZE² texels a face) stay in cache.
    for &(k0, k1, o) in &runs[..*n_runs] {
        let t = &objects[o];
        lanes.normal_distance.locate(&lanes.m, k0, k1, t.normal_distance_grid);
        if let (Some(map), true) = (t.reflection, *any_reflection) {
            lanes.reflection.locate(&lanes.v, k0, k1, t.reflection_grid);
            for &base in &lanes.reflection.base[k0..k1] {
                prefetch.footprint(map, base);
            }
            if reads_rendered_direction {
                lanes.rendered_reflection.locate(&lanes.r_dir, k0, k1, t.reflection_grid);
                for &base in &lanes.rendered_reflection.base[k0..k1] {
                    prefetch.footprint(map, base);
                }
            }
        }
    }
}

/// Pass 5 of a chunk whose texels are read: the reflection term (the map's, then the
/// transported changes), the colour curves and the composition, in lanes where the
/// composition is linear; the results written out.
#[inline(always)]
fn shade_chunk(
    ctx: &RowContext,
    y: usize,
    batch: &mut Batch,
    local: &mut RowCounts,
    local_ids: &mut IdCounts,
    (ahead, prefetch): (&mut StreamPrefetch, &Prefetch),
    (out_row, oc): (&mut [f32], usize),
) {
    let RowContext { frame, objects, params, transport, .. } = *ctx;
    let conf = params.confidence;
    let Batch { lanes, pending, np, runs, n_runs, .. } = batch;
    let runs = &runs[..*n_runs];
    let (lanes, np) = (&mut **lanes, *np);
    // Pass 5: the reflection term and composition, in lanes where the composition
    // is linear.
    for &(k0, k1, object) in runs {
        let counts =
            lanes.shade_reflection(k0, k1, conf.reflection, params.reflection_occlusion, 1.0 - params.residual_share);
        count_id(local_ids, object, counts);
    }
    if let Some(t) = transport {
        lanes.transport(np, &pending[..np], y, t);
    }
    if params.bump_shadowing && frame.reflection.is_some() {
        for &(k0, k1, object) in runs {
            if objects[object].reflection.is_some() {
                lanes.horizon(k0, k1);
            }
        }
    }
    for &(k0, k1, object) in runs {
        let t = &objects[object];
        let specular = t.specular_curve.filter(|_| frame.reflection.is_some());
        if t.diffuse_curve.is_some() || specular.is_some() {
            lanes.scale_colours(k0, k1, specular, t.diffuse_curve);
        }
    }
    match params.composition {
        Composition::Linear => lanes.compose_linear(np, params.k_diffuse, params.k_reflection),
        Composition::Gamma(_) => {
            for k in 0..np {
                let lane = |a: &[[f32; CHUNK]; 3]| Vec3::new(a[0][k], a[1][k], a[2][k]);
                let r_pair = lanes.blend_r[k].then(|| (lane(&lanes.r0), lane(&lanes.r_tilde)));
                let result = compose(
                    params,
                    lane(&lanes.beauty),
                    lanes.alpha[k],
                    lane(&lanes.d0),
                    lane(&lanes.d_tilde),
                    r_pair,
                    || lane(&lanes.r0),
                );
                for c in 0..3 {
                    lanes.out[c][k] = result[c];
                }
            }
        }
    }
    ahead.issue_quarter(prefetch);
    for (k, p) in pending[..np].iter().enumerate() {
        let result = [lanes.out[0][k], lanes.out[1][k], lanes.out[2][k]];
        if result.iter().all(|v| v.is_finite()) {
            out_row[p.x * oc..p.x * oc + 3].copy_from_slice(&result);
        } else {
            local.recomposited -= 1;
            local.masked += 1;
        }
    }
}

/// Passes 3 and 4 of a located chunk, one run of pixels of one object at a time: the
/// normal-distance texels, the diffuse term in lanes, the reflection texels (at the
/// rendered direction too where the occlusion form reads it).
#[allow(clippy::needless_range_loop)]
#[inline(always)]
fn read_texels(
    lanes: &mut Lanes,
    runs: &[(usize, usize, usize)],
    objects: &[ObjectTables],
    nd_values: &mut [f32; CHUNK],
    any_reflection: bool,
    params: &RecompositeParams,
    reads_rendered_direction: bool,
) {
    for &(k0, k1, o) in runs {
        let t = &objects[o];
        if let Some(nd) = t.normal_distance {
            for k in k0..k1 {
                nd_values[k] = nd.sample_footprint(lanes.normal_distance.get(k));
            }
        }
        let nd = t.normal_distance.map(|_| &*nd_values);
        lanes.diffuse(k0, k1, t.diffuse, t.light.as_ref(), nd, params);
        if let (Some(map), true) = (t.reflection, any_reflection) {
            for k in k0..k1 {
                let v = map.sample_footprint(lanes.reflection.get(k));
                for c in 0..4 {
                    lanes.r_env[c][k] = v[c];
                }
            }
            if reads_rendered_direction {
                for k in k0..k1 {
                    let v = map.sample_footprint(lanes.rendered_reflection.get(k));
                    for c in 0..3 {
                        lanes.r_env_rendered[c][k] = v[c];
                    }
                }
            }
        }
    }
}
