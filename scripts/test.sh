#!/usr/bin/env bash
# The test command: set up (idempotent), check formatting and lints, build every binary the
# multi-process tests start, and run every test.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --quiet -- -D warnings
cargo build --workspace --all-targets --quiet
cargo test --workspace
