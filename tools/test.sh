#!/usr/bin/env bash
# The whole test suite: formatting, lints, then every test (unit, integration, the C
# example and header checks, the benches' quick checks) in release mode, then the
# ground-truth harness, the Python package's tests and the farm template's check. Each stage prints its wall time.
set -euo pipefail
cd "$(dirname "$0")/.."
stage() {
  local start=$SECONDS
  "$@"
  echo "[test.sh] $* — $((SECONDS - start)) s" >&2
}
stage cargo fmt --all -- --check
stage cargo clippy --release --all-targets -- -D warnings
stage cargo test --release --all-targets
stage cargo test --release --doc
# The harness runs on the C library the test stage built, which `cargo test` leaves in
# deps/ (the same sources and profile; `cargo build` would compile the crate once more,
# resolving the dependencies' features without the dev-dependencies).
target="${CARGO_TARGET_DIR:-target}"
case "$target" in /*) ;; *) target="$(pwd)/$target" ;; esac
lib="$target/release/deps/libshapecomp.so"
if [ -f "$lib" ]; then
  stage env SHAPECOMP_LIB="$lib" bash tools/harness.sh
  stage env SHAPECOMP_LIB="$lib" SHAPECOMP_CLI="$target/release/shapecomp" bash tools/harness.sh --package-tests
else
  stage bash tools/harness.sh
  stage env SHAPECOMP_CLI="$target/release/shapecomp" bash tools/harness.sh --package-tests
fi
# The shot's Open Job Description template, validated and run through the OpenJD CLI on the
# binary the test stage built.
stage bash tools/farm_check.sh "$target/release/shapecomp"
echo "[test.sh] all stages passed in $SECONDS s" >&2
