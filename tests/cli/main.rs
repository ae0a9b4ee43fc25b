//! The `shapecomp` binary end to end: its commands on synthetic multilayer EXRs and on the
//! embedded sample.

mod commands;
mod edit;
mod matcap;
mod preview;
mod sample_run;
