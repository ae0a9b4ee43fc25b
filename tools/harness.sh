#!/usr/bin/env bash
# Ground-truth harness: creates a Python virtual environment (once) with OpenImageIO,
# flip-evaluator and numpy, builds the C library, and runs tests/harness/run.py over the
# scenes of tests/data/scenes through the C ABI. Extra arguments go to run.py (for
# example `--report BENCHMARKS.md` to rewrite the "Ground-truth scenes" section).
# Honours CARGO_TARGET_DIR (default: target/); the venv lives in <target>/harness-venv.
set -euo pipefail
cd "$(dirname "$0")/.."
target="${CARGO_TARGET_DIR:-target}"
venv="$target/harness-venv"
reqs="openimageio==3.2.2.0 flip-evaluator==1.7 numpy==2.4.6"
if [ ! -x "$venv/bin/python" ] || [ "$(cat "$venv/requirements" 2>/dev/null)" != "$reqs" ]; then
  rm -rf "$venv"
  python3 -m venv "$venv"
  # shellcheck disable=SC2086
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check $reqs
  echo "$reqs" > "$venv/requirements"
fi
cargo build --release --lib
"$venv/bin/python" tests/harness/run.py --lib "$target/release/libshapecomp.so" "$@"
