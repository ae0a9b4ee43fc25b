//! The `shapecomp` command line: multilayer EXR in, EXR (+ PNG previews) out.
//!
//! Subcommands: `info`, `reconstruct`, `recomposite`, `demo`, `preview`, `edit` (see `--help`).
//! Exit status: 0 on success, 1 on an error (one line on stderr, `shapecomp: error: ...`,
//! naming the file, buffer or channel), 2 on a usage error (from clap).
#![forbid(unsafe_code)]

mod cli;
mod common;
mod demo;
mod edit;
mod info;
mod preview;
mod recomposite;
mod reconstruct;
mod report;

use clap::Parser;
use cli::{Cli, Command};
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Info(a) => info::run(a),
        Command::Reconstruct(a) => reconstruct::run(a),
        Command::Recomposite(a) => {
            if a.modified.modified.is_none() && a.modified.modified_layer.is_none() {
                use clap::CommandFactory;
                Cli::command()
                    .error(
                        clap::error::ErrorKind::MissingRequiredArgument,
                        "recomposite needs modified normals: --modified NORMALS.exr and/or --modified-layer LAYER",
                    )
                    .exit();
            }
            recomposite::run(a)
        }
        Command::Demo(a) => demo::run(a),
        Command::Preview(a) => preview::run(a),
        Command::Edit(a) => edit::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("shapecomp: error: {e}");
            ExitCode::from(1)
        }
    }
}
