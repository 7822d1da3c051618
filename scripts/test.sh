#!/usr/bin/env bash
# The test command: set up (idempotent), check formatting and lints, build every binary the
# multi-process tests start, and run every test.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --quiet -- -D warnings
# The ground station and operator CLI build on their own, with neither OpenCV nor iceoryx2.
cargo check -p trackdrop --no-default-features --features ground --quiet
if cargo tree -p trackdrop --no-default-features --features ground -e normal | grep -E ' (opencv|iceoryx2) v'; then
  echo "the ground build pulls in OpenCV or iceoryx2" >&2
  exit 1
fi
cargo build --workspace --all-targets --quiet
cargo test --workspace
