#!/usr/bin/env bash
# The whole test suite: formatting, lints, then every test (unit, integration, the C
# example and header checks, the benches' quick checks) in release mode, then the
# ground-truth harness. Each stage prints its wall time.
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
# The harness runs on the C library the test stage built (the same sources and profile).
stage env SHAPECOMP_LIB="${CARGO_TARGET_DIR:-target}/release/libshapecomp.so" bash tools/harness.sh
echo "[test.sh] all stages passed in $SECONDS s" >&2
