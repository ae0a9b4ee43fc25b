#!/usr/bin/env bash
# Speed against error report of the reconstruction tunables (a report command, not a test):
#
#   bash tools/sweep.sh [sweep.py options, e.g. --repeats 5 --max-map-size 2048]
#
# 1. `cargo bench --bench recomposite` (recompositing a 1080p frame against the
#    memory-streaming floor) and `bash tools/peak_memory.sh` (peak RSS of the CLI), unless
#    SWEEP_SKIP_BENCHES=1; a command that fails is reported as not measured.
# 2. tests/harness/sweep.py through tools/harness.sh (same venv and library build): every
#    tunable on the ground-truth scenes, time and error from one run; rewrites the section
#    "Speed against error on the ground-truth scenes" of docs/accuracy.md (the rest of the file
#    is left as it is), every scene's table in docs/sweep.md and the PNG plots in docs/plots/.
# Takes a few minutes on 2 cores. Honours CARGO_TARGET_DIR.
set -euo pipefail
cd "$(dirname "$0")/.."
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
: > "$tmp/recomposite.txt"
: > "$tmp/peak_memory.txt"
if [ "${SWEEP_SKIP_BENCHES:-0}" != 1 ]; then
  echo "[sweep] cargo bench --bench recomposite" >&2
  cargo bench --bench recomposite > "$tmp/recomposite.txt" 2> "$tmp/recomposite.err" \
    || { tail -20 "$tmp/recomposite.err" >&2; : > "$tmp/recomposite.txt"; }
  echo "[sweep] tools/peak_memory.sh" >&2
  bash tools/peak_memory.sh > "$tmp/peak_memory.txt" 2> "$tmp/peak_memory.err" \
    || { tail -20 "$tmp/peak_memory.err" >&2; : > "$tmp/peak_memory.txt"; }
fi
bash tools/harness.sh --sweep --report docs/accuracy.md --scene-report docs/sweep.md --plots docs/plots \
  --recomposite-bench "$tmp/recomposite.txt" --peak-memory "$tmp/peak_memory.txt" "$@"
