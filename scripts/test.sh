#!/usr/bin/env bash
# The test command: set up (idempotent), check formatting, build every target with clippy's lints
# as errors (the ground station on its own too), and run every test.
set -euo pipefail
cd "$(dirname "$0")/.."
# Each stage's start, in seconds since the command began (docs/benchmarks.md reports them).
stage() { echo "test.sh: $1 at ${SECONDS} s"; }
# The build needs the system packages; the Python peers only the tests, so they are fetched
# while the workspace compiles.
bash scripts/setup.sh system
logs="$(mktemp -d)"
bash scripts/setup.sh python >"$logs/python" 2>&1 &
python=$!
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$logs"' EXIT
# A background stage's exit status, its log printed when it failed.
finished() {
  if ! wait "$1"; then
    cat "$logs/$2" >&2
    echo "test.sh: $3 failed" >&2
    exit 1
  fi
}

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
if cargo tree -p trackdrop --no-default-features --features ground -e normal | grep -E ' (opencv|iceoryx2) v'; then
  echo "the ground build pulls in OpenCV or iceoryx2" >&2
  exit 1
fi
# The ground station and operator CLI on their own (neither OpenCV nor iceoryx2) first, then
# the workspace: shared/workspace-hack gives both builds the same third-party features, so
# the second reuses what the first compiled, and it leaves the full CLI in target/debug for
# the tests.
cargo build -p trackdrop --no-default-features --features ground --quiet
stage "build of the workspace with lints"
cargo build --workspace --all-targets --quiet
finished "$python" python "setup.sh python (the tests' Python peers)"

# Two stages at once, as their loads differ: the integration tests wait on processes, sockets
# and the simulator's real time (about a third of one core), while the unit tests compute. The
# integration binary is run directly, as `cargo test` would run it, so that cargo's lock does
# not serialise them.
stage "tests (unit, integration) side by side"
# Asked of the whole workspace, as it was built: `-p trackdrop-tests` alone would resolve other
# features and compile 45 units again.
integration="$(cargo test --workspace --no-run --message-format=json 2>/dev/null |
  grep '"name":"integration"' | sed -n 's/.*"executable":"\([^"]*\)".*/\1/p')"
[ -x "$integration" ] || { echo "test.sh: no integration test binary" >&2; exit 1; }
(cd tests && "$integration") >"$logs/integration" 2>&1 &
integration_tests=$!
# A unit test's failure waits for the integration tests: their guards stop the processes they
# started only when the tests end.
unit=0
cargo test --workspace --exclude trackdrop-tests --no-fail-fast || unit=$?
stage "unit and doc tests done"
finished "$integration_tests" integration "the integration tests (trackdrop-tests)"
cat "$logs/integration"
[ "$unit" -eq 0 ] || { echo "test.sh: the unit or doc tests failed" >&2; exit 1; }
stage "done"
