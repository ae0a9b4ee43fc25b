//! The committed C header must be exactly what cbindgen generates from `src/abi/`
//! (with the cbindgen library, a dev-dependency, so no binary has to be installed).
//!
//! On a difference the test fails and says how to regenerate; with `SHAPECOMP_BLESS=1` it
//! rewrites `include/shapecomp.h` instead (then review and commit the diff).

use std::path::Path;

fn generate() -> String {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(root.join("cbindgen.toml")).expect("cbindgen.toml must parse");
    // Only src/abi/ (and the modules it declares) is parsed: parsing the whole crate with
    // `with_crate` would also export the public constants of `core` and `io` (cbindgen emits
    // every `pub const` it sees), and the C interface lives in src/abi/ alone.
    let bindings = cbindgen::Builder::new()
        .with_src(root.join("src/abi/mod.rs"))
        .with_config(config)
        .generate()
        .expect("cbindgen could not generate the header from src/abi");
    let mut out = Vec::new();
    bindings.write(&mut out);
    String::from_utf8(out).expect("the generated header is UTF-8")
}

#[test]
fn committed_header_matches_cbindgen() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("include/shapecomp.h");
    let fresh = generate();
    if std::env::var_os("SHAPECOMP_BLESS").is_some_and(|v| v == "1") {
        std::fs::write(&path, &fresh).expect("cannot write include/shapecomp.h");
        eprintln!("SHAPECOMP_BLESS=1: rewrote {}", path.display());
        return;
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    if committed != fresh {
        let first = committed
            .lines()
            .zip(fresh.lines())
            .position(|(a, b)| a != b)
            .unwrap_or_else(|| committed.lines().count().min(fresh.lines().count()));
        panic!(
            "include/shapecomp.h is out of date with src/abi (first difference at line {}):\n  committed: {:?}\n  generated: {:?}\n\
             Regenerate it with `SHAPECOMP_BLESS=1 cargo test --test abi c_header`, review the diff and commit it.",
            first + 1,
            committed.lines().nth(first).unwrap_or("<end of file>"),
            fresh.lines().nth(first).unwrap_or("<end of file>"),
        );
    }
}
