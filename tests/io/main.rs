//! Files: EXR reading and writing (selected channels, hostile headers) and the
//! environments file.

mod envfile;
mod exr;
mod hostile_exr;
mod read_selected;
