#!/usr/bin/env bash
# Peak memory (max RSS) and wall time of the CLI on a synthetic Blender-style frame.
#
#   bash tools/peak_memory.sh [--width 1920 --height 1080 --objects 10]
#
# Builds the release CLI and examples/synthetic_frame.rs, writes the frame (passes.exr,
# modified.exr) into a temporary directory, then runs
#   shapecomp recomposite passes.exr --modified modified.exr -o out.exr
#   shapecomp reconstruct passes.exr --modified modified.exr -o env.exr
# (camera-space normals, no camera) and prints each one's max RSS and wall time.
# Measured with GNU time (/usr/bin/time -v) when it is installed, else by polling VmHWM in
# /proc/PID/status every 10 ms (the peak resident set the kernel records for the process).
# Honours CARGO_TARGET_DIR; SHAPECOMP_BIN=/path/to/shapecomp measures another build of the
# CLI (an older commit, say) on the same frame.
set -euo pipefail
cd "$(dirname "$0")/.."
target="${CARGO_TARGET_DIR:-target}"
cargo build --release --quiet --bin shapecomp --example synthetic_frame
bin="${SHAPECOMP_BIN:-$(cd "$target/release" && pwd)/shapecomp}"
dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
"$target/release/examples/synthetic_frame" "$dir" "$@"

if [ -x /usr/bin/time ]; then
    method="/usr/bin/time -v"
else
    method="VmHWM polling of /proc/PID/status"
fi

# measure NAME CMD...: runs CMD (its output goes to $dir/NAME.log), prints max RSS and wall
# time; if CMD fails, prints its output and stops.
measure() {
    local name="$1"
    shift
    local log="$dir/$name.log" rss_kb wall
    if [ -x /usr/bin/time ]; then
        /usr/bin/time -v -o "$dir/$name.time" "$@" >"$log" 2>&1 || { cat "$log"; exit 1; }
        rss_kb=$(awk -F': ' '/Maximum resident set size/ {print $2}' "$dir/$name.time")
        # "h:mm:ss" or "m:ss.ss" -> seconds
        wall=$(awk -F': ' '/Elapsed \(wall clock\)/ {n = split($2, t, ":"); s = 0; for (i = 1; i <= n; i++) s = s * 60 + t[i]; printf "%.2f s", s}' "$dir/$name.time")
    else
        local start end pid hwm
        start=$(date +%s.%N)
        "$@" >"$log" 2>&1 &
        pid=$!
        rss_kb=0
        while kill -0 "$pid" 2>/dev/null; do
            hwm=$(awk '/^VmHWM:/ {print $2}' "/proc/$pid/status" 2>/dev/null || true)
            if [ -n "$hwm" ] && [ "$hwm" -gt "$rss_kb" ]; then rss_kb=$hwm; fi
            sleep 0.01
        done
        wait "$pid" || { cat "$log"; exit 1; }
        end=$(date +%s.%N)
        wall=$(awk -v a="$start" -v b="$end" 'BEGIN {printf "%.2f s", b - a}')
    fi
    awk -v n="$name" -v k="$rss_kb" -v w="$wall" 'BEGIN {printf "%-12s max RSS %7.1f MB   wall %s\n", n, k / 1024, w}'
}

echo "binary: $bin"
echo "method: $method; $(nproc) cores; MB = 2^20 bytes"
cd "$dir"
measure recomposite "$bin" recomposite passes.exr --modified modified.exr -o out.exr
measure reconstruct "$bin" reconstruct passes.exr --modified modified.exr -o env.exr
