//! The C ABI: calls from Rust against the library (status codes, messages naming the
//! buffer, layouts), the reconstruction options and previews it exports, the committed
//! header against cbindgen, and the header and library used from C and C++.

mod c_example;
mod c_header;
mod calls;
mod edit;
mod matcap;
mod options;
mod preview;

use shapecomp::abi::{last_error_message, ShapecompStatus};

/// Asserts a status and that the last error mentions every `needle`.
#[track_caller]
fn expect(status: ShapecompStatus, want: ShapecompStatus, needles: &[&str]) {
    let m = last_error_message();
    assert_eq!(status, want, "got status {status}, want {want}; last error: {m}");
    for n in needles {
        assert!(m.contains(n), "last error {m:?} does not mention {n:?}");
    }
}
