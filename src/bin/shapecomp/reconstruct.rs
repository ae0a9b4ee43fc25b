//! `shapecomp reconstruct`: per-id diffuse environments of each frame, saved as EXR.

use crate::cli::ReconstructArgs;
use crate::common::{at, for_each_frame, frame_inputs, in_file, load_frame, note, plan_frames, CliResult};
use crate::report;
use shapecomp::core::reconstruct::reconstruct;
use shapecomp::io::envfile;
use shapecomp::io::presets::Role;
use std::fmt::Write;

pub fn run(args: &ReconstructArgs) -> CliResult<()> {
    let frames = plan_frames(&args.frames, &[&args.passes], &[("-o", &args.output)])?;
    args.camera.announce()?;
    let no_edit = args.modified.modified.is_none() && args.modified.modified_layer.is_none();
    if no_edit && !args.fit.all_ids && args.fit.ids.is_empty() {
        note("no modified normals given: reconstructing every id (--ids selects some)");
    }
    for_each_frame(
        &args.frames,
        &frames,
        |frame| frame_inputs(&args.passes, &args.modified, &[&args.camera.camera], frame),
        |frame, first| one_frame(args, frame, first),
    )
}

fn one_frame(args: &ReconstructArgs, frame: Option<u32>, verbose: bool) -> CliResult<String> {
    // Reconstruction never reads the AO pass.
    let mut unread = vec![Role::Ao];
    if !args.fit.reads_reflection_occlusion() {
        unread.push(Role::ReflectionOcclusion);
    }
    let (mapping, unread) = args.mapping.skipping(&unread);
    let f = load_frame(&args.passes, &args.modified, &args.camera, &mapping, frame, verbose)?;
    let inputs = f.passes.frame_inputs(f.camera, args.camera.space_for(f.passes.mapping.preset));
    let opts = args.fit.options(f.modified.is_some(), f.cryptomatte.as_ref())?;
    let modified = f.modified.as_ref().map(|m| m.view());
    let (envs, rep) = in_file(&f.passes_path, reconstruct(&inputs, modified.as_ref(), &opts, &mut |_, _| {}))?;
    let out_path = at(&args.output, frame)?;
    envfile::save(&out_path, &envs)?;
    let mut out = String::new();
    let label = frame.map_or(String::new(), |n| format!("frame {n}: "));
    let _ = writeln!(out, "{label}{}", f.passes_path);
    report::passes(&mut out, &f.passes, &unread);
    report::reconstruction(&mut out, &rep, report::IdNames(f.cryptomatte.as_ref()));
    let _ = writeln!(out, "  wrote {out_path} ({} id(s), SH order {})", envs.len(), opts.diffuse.order);
    Ok(out)
}
