#!/usr/bin/env bash
# Runs every fuzz target (fuzz/, bodies in fuzzing/) for a bounded time under libFuzzer
# with AddressSanitizer, and prints a table: target, seconds, executions, crashes.
# New inputs go to target/fuzz-corpus/TARGET, the kept ones in fuzz/corpus/TARGET are read
# only; a crash leaves its input in fuzz/artifacts/TARGET and fails the run. Needs nightly and
# cargo-fuzz, which this installs when missing. See docs/reliability.md.
#
# usage: scripts/fuzz.sh [SECONDS_PER_TARGET (default 60)] [TARGET...]
set -euo pipefail
cd "$(dirname "$0")/.."

seconds=${1:-60}
shift || true
rustup toolchain list | grep -q '^nightly' || rustup toolchain install nightly --profile minimal
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked

targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  mapfile -t targets < <(cargo +nightly fuzz list)
fi
cargo +nightly fuzz build 2>&1 | tail -n 3

printf '\n| target | seconds | executions | exec/s | coverage | crashes |\n|---|---|---|---|---|---|\n' > target/fuzz-table.md
failed=0
for target in "${targets[@]}"; do
  mkdir -p "target/fuzz-corpus/$target"
  log="target/fuzz-$target.log"
  status=0
  cargo +nightly fuzz run "$target" "target/fuzz-corpus/$target" "fuzz/corpus/$target" -- \
    -max_total_time="$seconds" -timeout=5 -rss_limit_mb=2048 -print_final_stats=1 \
    >"$log" 2>&1 || status=$?
  runs=$(grep -oP 'stat::number_of_executed_units:\s*\K[0-9]+' "$log" | tail -n 1 || true)
  speed=$(grep -oP 'stat::average_exec_per_sec:\s*\K[0-9]+' "$log" | tail -n 1 || true)
  cov=$(grep -oP '#[0-9]+\s+\w+\s+cov: \K[0-9]+' "$log" | tail -n 1 || true)
  crashes=0
  if [ "$status" -ne 0 ]; then
    crashes=1
    failed=1
    echo "$target FAILED (exit $status); its log: $log" >&2
    grep -E 'panicked|ERROR: libFuzzer|SUMMARY|artifact_prefix|Test unit written' "$log" >&2 || true
  fi
  printf '| %s | %s | %s | %s | %s | %s |\n' "$target" "$seconds" "${runs:-?}" "${speed:-?}" "${cov:-?}" "$crashes" \
    >> target/fuzz-table.md
done
cat target/fuzz-table.md
exit "$failed"
