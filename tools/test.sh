#!/usr/bin/env bash
# The whole test suite: formatting, lints, then every test (unit, integration, the C
# example and header checks) in release mode.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo fmt --all -- --check
cargo clippy --release --all-targets -- -D warnings
cargo test --release --all-targets
cargo test --release --doc
bash tools/harness.sh
