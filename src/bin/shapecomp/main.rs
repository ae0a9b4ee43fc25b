//! The `shapecomp` command line: multilayer EXR in, EXR (+ PNG previews) out.
//!
//! Subcommands: `info`, `reconstruct`, `recomposite`, `demo`, `preview`, `edit`, `matcap` (see
//! `--help`).
//! Exit status: 0 on success, 1 on an error (one line on stderr, `shapecomp: error: ...`,
//! naming the file, buffer or channel), 2 on a usage error (from clap).
#![deny(unsafe_code)] // one call into the C library, in `allocator`

mod allocator;
mod cli;
mod common;
mod demo;
mod edit;
mod info;
mod matcap;
mod preview;
mod recomposite;
mod reconstruct;
mod report;

use clap::Parser;
use cli::{Cli, Command};
use std::process::ExitCode;

fn main() -> ExitCode {
    // Before any thread starts, and before the first frame's buffers.
    allocator::return_freed_blocks();
    let cli = Cli::parse();
    if let Some(n) = cli.max_samples {
        // Read by every EXR read of this process (`shapecomp::io::exr::max_samples`); set
        // before any thread starts.
        std::env::set_var("SHAPECOMP_MAX_SAMPLES", n.to_string());
    }
    let result = match &cli.command {
        Command::Info(a) => info::run(a),
        Command::Reconstruct(a) => reconstruct::run(a),
        Command::Recomposite(a) => {
            let l = &a.lighting;
            let relights = l.turn_lighting.is_some()
                || l.rougher.is_some()
                || l.diffuse_tint.is_some()
                || l.reflection_tint.is_some();
            if a.modified.modified.is_none() && a.modified.modified_layer.is_none() && !relights {
                use clap::CommandFactory;
                Cli::command()
                    .error(
                        clap::error::ErrorKind::MissingRequiredArgument,
                        "recomposite needs modified normals (--modified NORMALS.exr and/or --modified-layer LAYER) \
                         or a lighting edit (--turn-lighting, --rougher, --diffuse-tint, --reflection-tint)",
                    )
                    .exit();
            }
            recomposite::run(a)
        }
        Command::Demo(a) => demo::run(a),
        Command::Preview(a) => preview::run(a),
        Command::Edit(a) => edit::run(a),
        Command::Matcap(a) => matcap::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("shapecomp: error: {}", one_line(&e.to_string()));
            ExitCode::from(1)
        }
    }
}

/// `message` with its control characters escaped (`\n`, `\r`, `\u{1}`…): names read from a
/// damaged file can hold any byte, and the error must stay one line.
fn one_line(message: &str) -> String {
    message.chars().map(|c| if c.is_control() { c.escape_default().to_string() } else { c.to_string() }).collect()
}
