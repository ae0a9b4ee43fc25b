//! `shapecomp recomposite`: reshade the modified normals and write the new beauty.

use crate::cli::{DiffuseOcclusionArg, LightingArgs, OutPrecision, RecompositeArgs, ReflectionOcclusionArg};
use crate::common::{
    at, exactly, for_each_frame, frame_inputs, in_file, load_frame, note, plan_frames, CliError, CliResult,
};
use crate::report;
use glam::{Quat, Vec3};
use shapecomp::core::camera::screen_turn;
use shapecomp::core::coverage::blend_by_coverage;
use shapecomp::core::environments::Environments;
use shapecomp::core::frame::FrameInputs;
use shapecomp::core::image::Image;
use shapecomp::core::image::ImageViewMut;
use shapecomp::core::recomposite::{
    recomposite, Composition, DiffuseOcclusion, RecompositeParams, ReflectionOcclusion,
};
use shapecomp::core::reconstruct::{edited_ids, reconstruct, IdSelection};
use shapecomp::core::relight::{relight, EditedLighting, LightingEdit};
use shapecomp::io::envfile;
use shapecomp::io::exr::{write_layers, OutputLayer, Precision};
use shapecomp::io::png::Rgb8;
use shapecomp::io::presets::Role;
use std::collections::hash_map::DefaultHasher;
use std::fmt::Write;
use std::hash::{Hash, Hasher};

pub fn run(args: &RecompositeArgs) -> CliResult<()> {
    let mut outputs = vec![("-o", args.output.as_str())];
    if let Some(p) = &args.preview {
        outputs.push(("--preview", p));
    }
    let frames = plan_frames(&args.frames, &[&args.passes], &outputs)?;
    args.camera.announce()?;
    params(args).validate()?;
    let edit = lighting_edit(&args.lighting)?;
    if !edit.is_identity() && args.modified.modified.is_none() && args.modified.modified_layer.is_none() {
        note("relighting without modified normals: the frame's own normals are reshaded");
    }
    // In a sequence, a frame whose passes and selected ids repeat the previous frame's
    // reuses its reconstruction (a held frame with an animated edit).
    let mut previous = (frames.len() > 1).then(Reconstruction::default);
    for_each_frame(
        &args.frames,
        &frames,
        |frame| frame_inputs(&args.passes, &args.modified, &[&args.camera.camera, &args.environments], frame),
        |frame, first| one_frame(args, frame, first, previous.as_mut()),
    )
}

/// The last frame's reconstruction, by the hash of what it read.
#[derive(Default)]
struct Reconstruction {
    key: Option<u64>,
    frame: Option<u32>,
    envs: Option<Environments>,
}

fn params(args: &RecompositeArgs) -> RecompositeParams {
    RecompositeParams {
        k_diffuse: args.kd,
        k_reflection: args.kr,
        composition: args.gamma.map_or(Composition::Linear, Composition::Gamma),
        epsilon: args.epsilon_deg.to_radians(),
        reflection_occlusion: match args.reflection_occlusion {
            None => ReflectionOcclusion::default(),
            Some(ReflectionOcclusionArg::Blend) => ReflectionOcclusion::Blend,
            Some(ReflectionOcclusionArg::Ignore) => ReflectionOcclusion::Ignore,
            Some(ReflectionOcclusionArg::Residual) => ReflectionOcclusion::Residual,
            Some(ReflectionOcclusionArg::ResidualVisible) => ReflectionOcclusion::ResidualVisible,
            Some(ReflectionOcclusionArg::ResidualFit) => ReflectionOcclusion::ResidualFit,
        },
        diffuse_occlusion: match args.diffuse_occlusion {
            None => DiffuseOcclusion::default(),
            Some(DiffuseOcclusionArg::Ao) => DiffuseOcclusion::AmbientOcclusion,
            Some(DiffuseOcclusionArg::FitVisibility) => DiffuseOcclusion::FitVisibility,
        },
        residual_share: args.residual_share.unwrap_or(RecompositeParams::default().residual_share),
        transport_distance: args.transport_distance.unwrap_or(RecompositeParams::default().transport_distance),
        fresnel: !args.no_fresnel,
        bump_shadowing: !args.no_bump_shadowing,
        ..RecompositeParams::default()
    }
}

/// The lighting edit the flags ask for (the identity when none is given), validated.
pub fn lighting_edit(a: &LightingArgs) -> CliResult<LightingEdit> {
    let three = |flag: &str, v: &Option<Vec<f32>>| -> CliResult<Option<Vec3>> {
        Ok(exactly(flag, v, 3)?.map(Vec3::from_slice))
    };
    let rotation = three("turn-lighting", &a.turn_lighting)?
        .map_or(Quat::IDENTITY, |r| screen_turn(r.x.to_radians(), r.y.to_radians(), r.z.to_radians()));
    let edit = LightingEdit {
        rotation,
        rougher: a.rougher.unwrap_or(0.0),
        diffuse_tint: three("diffuse-tint", &a.diffuse_tint)?.unwrap_or(Vec3::ONE),
        reflection_tint: three("reflection-tint", &a.reflection_tint)?.unwrap_or(Vec3::ONE),
    };
    edit.validate()?;
    Ok(edit)
}

/// The optional passes this run does not read: the AO pass unless the diffuse change is
/// scaled by it, the reflection occlusion unless the reflection form reads it or the
/// reconstruction drops occluded pixels by it, the depth when the environments come from a
/// file (only reconstruction reads it).
fn unread_passes(args: &RecompositeArgs, params: &RecompositeParams) -> Vec<Role> {
    let mut unread = Vec::new();
    if params.diffuse_occlusion != DiffuseOcclusion::AmbientOcclusion {
        unread.push(Role::Ao);
    }
    if args.environments.is_some() {
        unread.push(Role::Depth);
    }
    let reconstruction_reads = args.environments.is_none() && args.fit.reads_reflection_occlusion();
    if !params.reflection_occlusion.reads_occlusion() && !reconstruction_reads {
        unread.push(Role::ReflectionOcclusion);
    }
    unread
}

fn one_frame(
    args: &RecompositeArgs,
    frame: Option<u32>,
    verbose: bool,
    previous: Option<&mut Reconstruction>,
) -> CliResult<String> {
    let params = params(args);
    let (mapping, unread) = args.mapping.skipping(&unread_passes(args, &params));
    let mut f = load_frame(&args.passes, &args.modified, &args.camera, &mapping, frame, verbose)?;
    let edit = lighting_edit(&args.lighting)?;
    let modified = match (&f.modified, edit.is_identity()) {
        (Some(m), _) => m,
        (None, false) => &f.passes.normal,
        (None, true) => {
            return Err(CliError(
                "recomposite needs modified normals (--modified NORMALS.exr or --modified-layer LAYER) or a \
                 lighting edit (--turn-lighting, --rougher, --diffuse-tint, --reflection-tint)"
                    .into(),
            ))
        }
    };
    let space = args.camera.space_for(f.passes.mapping.preset);
    let mut out = String::new();
    let label = frame.map_or(String::new(), |n| format!("frame {n}: "));
    let _ = writeln!(out, "{label}{}", f.passes_path);
    report::passes(&mut out, &f.passes, &unread);
    let envs = match &args.environments {
        Some(pattern) => {
            let path = at(pattern, frame)?;
            let envs = envfile::load(&path)?;
            report::environments(&mut out, &envs, &path, report::IdNames(f.cryptomatte.as_ref()));
            envs
        }
        None => {
            let mut opts = args.fit.options(f.modified.is_some(), f.cryptomatte.as_ref())?;
            // Without modified normals (a relight alone) the ids come from the options.
            let edited = f.modified.as_ref().map(|m| m.view());
            let inputs = f.passes.frame_inputs(f.camera, space);
            match previous {
                None => {
                    let (envs, rep) =
                        in_file(&f.passes_path, reconstruct(&inputs, edited.as_ref(), &opts, &mut |_, _| {}))?;
                    report::reconstruction(&mut out, &rep, report::IdNames(f.cryptomatte.as_ref()));
                    envs
                }
                Some(previous) => {
                    // The edited ids, found once here, key the reconstruction with the passes.
                    if let (IdSelection::Edited, Some(m)) = (&opts.ids, edited.as_ref()) {
                        opts.ids = IdSelection::List(in_file(&f.passes_path, edited_ids(&inputs, m))?);
                    }
                    let key = {
                        let mut h = DefaultHasher::new();
                        inputs.content_hash().hash(&mut h);
                        format!("{opts:?}").hash(&mut h);
                        h.finish()
                    };
                    match (&previous.envs, previous.key == Some(key)) {
                        (Some(envs), true) => {
                            let from = previous.frame.map_or(String::new(), |n| format!(" of frame {n}"));
                            let _ = writeln!(
                                out,
                                "  reconstruction{from} reused: the passes and the ids to reconstruct are unchanged"
                            );
                            envs.clone()
                        }
                        _ => {
                            let (envs, rep) =
                                in_file(&f.passes_path, reconstruct(&inputs, None, &opts, &mut |_, _| {}))?;
                            report::reconstruction(&mut out, &rep, report::IdNames(f.cryptomatte.as_ref()));
                            *previous = Reconstruction { key: Some(key), frame, envs: Some(envs.clone()) };
                            envs
                        }
                    }
                }
            }
        }
    };
    // Only reconstruction reads the depth pass: free it before the output is allocated.
    f.passes.depth = None;
    let inputs = f.passes.frame_inputs(f.camera, space);
    let (w, h) = (f.passes.width, f.passes.height);
    let mut result = Image::filled(w, h, 4, 0.0);
    let lighting = if edit.is_identity() { None } else { Some(EditedLighting::new(&envs, &edit)?) };
    let shade = |frame: &FrameInputs, out: &mut ImageViewMut| match &lighting {
        None => recomposite(frame, &modified.view(), &envs, &params, out),
        Some(l) => relight(frame, &modified.view(), &envs, l, &params, out),
    };
    let rep = in_file(&f.passes_path, shade(&inputs, &mut result.view_mut()))?;
    report::recomposite(&mut out, &rep, report::IdNames(f.cryptomatte.as_ref()));
    if !f.matte.is_empty() && !args.no_coverage_blend {
        let blend = blend_by_coverage(&inputs, &f.ranks(), &envs, &mut result.view_mut(), shade);
        let c = in_file(&f.passes_path, blend)?;
        let _ = writeln!(
            out,
            "  edge pixels shared by objects: {} mixed, {} blended by their objects' coverages ({} more rank(s) shaded)",
            c.mixed, c.blended, c.ranks_shaded
        );
    }
    // The passes are done with: free them before the output is encoded.
    drop(f.passes);
    drop(f.modified);
    let out_path = at(&args.output, frame)?;
    let precision = match args.precision {
        OutPrecision::Half => Precision::Half,
        OutPrecision::Float => Precision::Float,
    };
    write_layers(
        &out_path,
        w,
        h,
        &[OutputLayer { name: "", image: &result, channels: &["R", "G", "B", "A"] }],
        precision,
    )?;
    let _ = writeln!(out, "  wrote {out_path}");
    if let Some(p) = &args.preview {
        let p = at(p, frame)?;
        Rgb8::from_linear(&result, args.exposure).write(&p)?;
        let _ = writeln!(out, "  wrote {p}");
    }
    Ok(out)
}
