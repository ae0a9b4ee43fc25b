#!/usr/bin/env bash
# Assembles shapecomp.ofx.bundle (OpenFX packaging, Linux x86-64):
#   shapecomp.ofx.bundle/Contents/Info.plist
#   shapecomp.ofx.bundle/Contents/Linux-x86-64/shapecomp.ofx     (the cdylib)
#   shapecomp.ofx.bundle/Contents/Resources/<plugin identifier>.png
# Usage: tools/build_ofx_bundle.sh [output directory, default: target/ofx]
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-target/ofx}"
target="${CARGO_TARGET_DIR:-target}"
cargo build --release --lib
version="$(sed -n 's/^version = "\(.*\)"/\1/p' Cargo.toml | head -n1)"
bundle="$out/shapecomp.ofx.bundle"
rm -rf "$bundle"
mkdir -p "$bundle/Contents/Linux-x86-64" "$bundle/Contents/Resources"
cp "$target/release/libshapecomp.so" "$bundle/Contents/Linux-x86-64/shapecomp.ofx"
sed "s/@VERSION@/$version/g" ofx_bundle/Info.plist > "$bundle/Contents/Info.plist"
cp ofx_bundle/Resources/*.png "$bundle/Contents/Resources/"
echo "$bundle"
