//! The C ABI: calls from Rust against the library (status codes, messages naming the
//! buffer, layouts), the reconstruction options and previews it exports, the committed
//! header against cbindgen, and the header and library used from C and C++.

mod c_example;
mod c_header;
mod calls;
mod matcap;
mod options;
mod preview;
