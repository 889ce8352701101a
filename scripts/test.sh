#!/usr/bin/env bash
# The project's whole test pass: formatting, lints, and every test of every crate.
# Run from anywhere: `bash scripts/test.sh`. Installs nothing it does not need.
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== cargo fmt --check"
cargo fmt --all -- --check

echo "== cargo clippy (all targets, -D warnings)"
cargo clippy --workspace --all-targets --quiet -- -D warnings

echo "== cargo test"
cargo test --workspace --no-fail-fast 2>&1 | tee target/test-output.txt
