#!/usr/bin/env bash
# Ground-truth harness: creates a Python virtual environment (once) with OpenImageIO,
# flip-evaluator and numpy (and matplotlib when a plot is asked for), builds the C library,
# installs the Python package of python/ on it (every run: the package carries the library
# and the header it was built with), and runs tests/harness/run.py over the scenes of tests/data/scenes through the C ABI, then
# the quick mode of tests/harness/sweep.py (checks that every reconstruction tunable of the
# C ABI reaches the library; writes nothing). Extra arguments go to run.py (for example
# `--report docs/accuracy.md --targets BENCHMARKS.md` to rewrite the "Ground-truth scenes"
# section and the ground-truth rows of the targets table).
#
#   bash tools/harness.sh --sweep ARGS...   runs sweep.py with ARGS instead (tools/sweep.sh)
#   bash tools/harness.sh --package-tests   runs the Python package's tests instead
#                                           (SHAPECOMP_CLI=<binary> adds the CLI comparison)
#
# Honours CARGO_TARGET_DIR (default: target/); the venv lives in <target>/harness-venv.
# SHAPECOMP_LIB=/path/to/libshapecomp.so runs the harness on that build instead of building.
set -euo pipefail
cd "$(dirname "$0")/.."
target="${CARGO_TARGET_DIR:-target}"
venv="$target/harness-venv"
reqs="openimageio==3.2.2.0 flip-evaluator==1.7 numpy==2.4.6 setuptools==84.2.1 wheel==0.48.0"
plot_reqs="matplotlib==3.11.2"
if [ ! -x "$venv/bin/python" ] || [ "$(cat "$venv/requirements" 2>/dev/null)" != "$reqs" ]; then
  rm -rf "$venv"
  python3 -m venv "$venv"
  # shellcheck disable=SC2086
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check $reqs
  echo "$reqs" > "$venv/requirements"
fi
# The plots (run.py --plot, the sweep's figures) need matplotlib; the test command does not.
if [ "${1:-}" = "--sweep" ] || [[ " $* " == *" --plot "* ]]; then
  if [ "$(cat "$venv/plot-requirements" 2>/dev/null)" != "$plot_reqs" ]; then
    # shellcheck disable=SC2086
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check $plot_reqs
    echo "$plot_reqs" > "$venv/plot-requirements"
  fi
fi
# SHAPECOMP_LIB names a library already built (the test command passes the one its test
# stage built: `cargo build` resolves the dependencies' features without the
# dev-dependencies, so it would compile the crate once more).
if [ -n "${SHAPECOMP_LIB:-}" ]; then
  lib="$SHAPECOMP_LIB"
else
  cargo build --release --lib
  lib="$target/release/libshapecomp.so"
fi
# Absolute: the package's build runs in its own directory.
lib="$(realpath "$lib")"
# The package on this library (no build isolation: setuptools is in the venv already).
SHAPECOMP_LIB="$lib" "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps \
  --no-build-isolation --force-reinstall ./python
rm -rf python/build python/*.egg-info
if [ "${1:-}" = "--package-tests" ]; then
  shift
  exec "$venv/bin/python" -m unittest discover -s python/tests "$@"
fi
if [ "${1:-}" = "--sweep" ]; then
  shift
  exec "$venv/bin/python" tests/harness/sweep.py --lib "$lib" "$@"
fi
"$venv/bin/python" tests/harness/run.py --lib "$lib" "$@"
"$venv/bin/python" tests/harness/sweep.py --lib "$lib" --quick
