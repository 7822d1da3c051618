#!/usr/bin/env bash
# The test command: set up (idempotent), check formatting, build every target with clippy's lints
# as errors, run every test, and check that the ground station builds on its own.
set -euo pipefail
cd "$(dirname "$0")/.."
# Each stage's start, in seconds since the command began (docs/benchmarks.md reports them).
stage() { echo "test.sh: $1 at ${SECONDS} s"; }
bash scripts/setup.sh
stage "format check"
cargo fmt --all -- --check

# One compilation serves the lints and the tests: clippy's driver compiles the workspace's own
# crates (as `cargo clippy` runs it, which would then check every dependency a second time: six
# of the test command's minutes on 2 cores), with its lints and the compiler's warnings denied.
# Dependencies are compiled by rustc as usual.
export RUSTC_WORKSPACE_WRAPPER
RUSTC_WORKSPACE_WRAPPER="$(rustc --print sysroot)/bin/clippy-driver"
export CLIPPY_ARGS="-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__"

stage "build with lints"
cargo build --workspace --all-targets --quiet
# The ground station and operator CLI build on their own, with neither OpenCV nor iceoryx2: their
# own feature set, so their own target folder, checked while the tests run (they wait on
# processes and sockets more than they compute, and must pass on a loaded machine anyway).
if cargo tree -p trackdrop --no-default-features --features ground -e normal | grep -E ' (opencv|iceoryx2) v'; then
  echo "the ground build pulls in OpenCV or iceoryx2" >&2
  exit 1
fi
ground_log="$(mktemp)"
CARGO_TARGET_DIR=target/ground cargo check -p trackdrop --no-default-features --features ground \
  --quiet >"$ground_log" 2>&1 &
ground=$!
trap 'kill "$ground" 2>/dev/null || true; rm -f "$ground_log"' EXIT
stage "tests, and the ground build's check beside them"
cargo test --workspace

if ! wait "$ground"; then
  cat "$ground_log" >&2
  echo "the ground build (-p trackdrop --no-default-features --features ground) failed" >&2
  exit 1
fi
stage "done"
