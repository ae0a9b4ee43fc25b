//! Human-readable reports (stdout).

use shapecomp::core::environments::Environments;
use shapecomp::core::recomposite::RecompositeReport;
use shapecomp::core::reconstruct::ReconstructReport;
use shapecomp::core::reflection::environment::NoReflection;
use shapecomp::io::cryptomatte::Cryptomatte;
use shapecomp::io::passes::PassSet;
use shapecomp::io::presets::Role;
use std::fmt::Write;

/// An id value as people write it: `3` for integral values, else the shortest float.
pub fn fmt_id(id: f32) -> String {
    if id.fract() == 0.0 && id.abs() < 1e9 {
        format!("{}", id as i64)
    } else {
        format!("{id}")
    }
}

pub fn fmt_ids(ids: &[f32]) -> String {
    ids.iter().map(|&i| fmt_id(i)).collect::<Vec<_>>().join(", ")
}

/// How ids are shown: as numbers, or by their Cryptomatte names (`Torus (8a2c…)`, the
/// id's bits in hex as the manifest writes them), where the frame's ids come from one.
#[derive(Clone, Copy, Default)]
pub struct IdNames<'a>(pub Option<&'a Cryptomatte>);

impl IdNames<'_> {
    pub fn id(&self, id: f32) -> String {
        match self.0 {
            None => fmt_id(id),
            Some(c) => match c.manifest.iter().find(|(_, v)| v.to_bits() == id.to_bits()) {
                Some((name, _)) => format!("{name} ({:08x})", id.to_bits()),
                None => format!("{:08x}", id.to_bits()),
            },
        }
    }

    pub fn ids(&self, ids: &[f32]) -> String {
        ids.iter().map(|&i| self.id(i)).collect::<Vec<_>>().join(", ")
    }
}

/// Which passes the frame was read with.
/// The passes found; `unread`: roles left out because the run's forms do not read them.
pub fn passes(out: &mut String, p: &PassSet, unread: &[Role]) {
    let _ = writeln!(out, "  size: {}x{}", p.width, p.height);
    let _ = writeln!(out, "  preset: {}", p.mapping.preset.unwrap_or("none"));
    let _ = writeln!(out, "  diffuse: {}", p.diffuse.form());
    let _ = writeln!(out, "  reflection pass: {}", p.reflection.as_ref().map_or("none", |r| r.form()));
    let optional = [
        ("id", p.id.is_some(), Role::Id),
        ("ao", p.ao.is_some(), Role::Ao),
        ("reflection occlusion", p.reflection_occlusion.is_some(), Role::ReflectionOcclusion),
        ("alpha", p.alpha.is_some(), Role::Alpha),
        ("depth", p.depth.is_some(), Role::Depth),
    ];
    let names = |keep: &dyn Fn(&(&str, bool, Role)) -> bool| -> Vec<&str> {
        optional.iter().filter(|o| keep(o)).map(|o| o.0).collect()
    };
    let have = names(&|o| o.1);
    let lack = names(&|o| !o.1 && !unread.contains(&o.2));
    let skipped = names(&|o| !o.1 && unread.contains(&o.2));
    let _ = writeln!(
        out,
        "  optional passes: {}{}{}",
        if have.is_empty() { "none".to_string() } else { have.join(", ") },
        if lack.is_empty() { String::new() } else { format!(" (absent: {}, defaults used)", lack.join(", ")) },
        if skipped.is_empty() {
            String::new()
        } else {
            format!(" (not read: {}, which these settings do not use)", skipped.join(", "))
        }
    );
}

/// Per-id fit results and masks.
pub fn reconstruction(out: &mut String, r: &ReconstructReport, names: IdNames) {
    let _ = writeln!(out, "  masks: {}", r.masks);
    if r.objects.is_empty() {
        let _ = writeln!(out, "  reconstructed: none");
    }
    for o in &r.objects {
        let s = &o.stats;
        let _ = writeln!(
            out,
            "  id {}: {} pixels, {} fitted; active constraints r/g/b {}/{}/{}; rms residual {:.3e} {:.3e} {:.3e}; \
             max violation {:.3e}",
            names.id(o.id),
            o.pixels,
            s.pixels,
            s.active_constraints[0],
            s.active_constraints[1],
            s.active_constraints[2],
            s.rms_residual[0],
            s.rms_residual[1],
            s.rms_residual[2],
            s.max_violation
        );
        if let Some((l, ratio)) = &o.directional_light {
            let (d, c) = (l.direction, l.colour);
            let _ = writeln!(
                out,
                "    directional light: toward ({:.3}, {:.3}, {:.3}) camera space, colour {:.3} {:.3} {:.3}; \
                 fit loss {:.2}x the SH alone's",
                d.x, d.y, d.z, c[0], c[1], c[2], ratio
            );
        }
        let _ = match &o.reflection {
            Ok(rs) => {
                let p = &rs.partial;
                let h = &rs.hole_fill;
                writeln!(
                    out,
                    "    reflection: {} polygons ({} quads), {:.1} % of directions covered; dropped corners: {} \
                     occluded, {} silhouette, {} edge; hole filling {} texels in {} cycles (residual {:.1e}{}); \
                     {} texels blurred at seams{}",
                    p.quads + p.triangles,
                    p.quads,
                    100.0 * rs.coverage,
                    p.occluded_pixels,
                    p.silhouette_pixels,
                    p.edge_pixels,
                    h.unknowns,
                    h.iterations,
                    h.residual,
                    if h.converged { "" } else { ", NOT converged" },
                    rs.blurred_texels,
                    match o.borrowed {
                        b if b.texels > 0 => format!(
                            "; {} texels taken from {} other object{}",
                            b.texels,
                            b.lenders,
                            if b.lenders == 1 { "" } else { "s" }
                        ),
                        _ => String::new(),
                    }
                )
            }
            Err(NoReflection::NoPass) => writeln!(out, "    reflection: unchanged (no reflection pass)"),
            Err(NoReflection::Negligible { share }) => {
                writeln!(out, "    reflection: unchanged (negligible: {:.2} % of the object's shading)", 100.0 * share)
            }
            Err(NoReflection::NoCoverage) => {
                writeln!(out, "    reflection: unchanged (no usable pixels: occluded, silhouette or too small)")
            }
            Err(NoReflection::TooFewPixels { pixels }) => {
                writeln!(out, "    reflection: unchanged (too small for a map: {pixels} pixels)")
            }
        };
    }
    let (built, small) = r.reflection_maps();
    if !r.objects.is_empty() {
        let _ = writeln!(
            out,
            "  reconstructed: {} id(s), {built} with a reflection map, {small} too small for one",
            r.objects.len()
        );
    }
    if !r.skipped_ids.is_empty() {
        let _ = writeln!(
            out,
            "  not reconstructed (not edited / not asked for / no usable pixel): {}",
            names.ids(&r.skipped_ids)
        );
    }
    if !r.missing_ids.is_empty() {
        let _ = writeln!(out, "  asked for but absent from the frame: {}", names.ids(&r.missing_ids));
    }
}

/// Loaded environments (when not reconstructed here).
pub fn environments(out: &mut String, e: &Environments, path: &str, names: IdNames) {
    let order = e.objects().first().map_or(0, |o| o.diffuse.order());
    let _ = writeln!(out, "  environments: {path}: {} id(s) [{}], SH order {order}", e.len(), names.ids(&e.ids()));
    for o in e.objects() {
        let _ = writeln!(out, "    id {}: {}", names.id(o.id), o.reflection_status());
    }
}

pub fn recomposite(out: &mut String, r: &RecompositeReport, names: IdNames) {
    let _ = writeln!(
        out,
        "  recomposited {} pixels, {} reshaded; {} invalid modified normals (kept), {} masked (kept)",
        r.recomposited, r.reshaded, r.invalid_modified_normal, r.masked
    );
    if r.edited_without_environment > 0 {
        let _ = writeln!(
            out,
            "  warning: {} edited pixels belong to ids without an environment and were left as rendered",
            r.edited_without_environment
        );
    }
    for f in r.per_id.iter().filter(|f| f.reshaded > 0) {
        let _ = writeln!(
            out,
            "  id {}: {} reshaded; kept closer to the render where the environment is unsure: diffuse {} px, \
             reflection {} px{}",
            names.id(f.id),
            f.reshaded,
            f.diffuse_fallback,
            f.reflection_fallback,
            if f.reflection_reshaded == 0 { " (reflection unchanged: no map)" } else { "" }
        );
    }
}
