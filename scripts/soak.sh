#!/usr/bin/env bash
# The soak of docs/reliability.md: the whole SIL stack (deploy/soak.toml) with the camera at
# 30 fps on five targets and the recorder on, for MINUTES (default 10). Every minute it samples
# each service's resident memory (from /proc, by the pids in the supervisor's health table);
# at the end it prints the memory table (first sample, last, growth, restarts) and the flight
# log's report: frames the detector processed, frame-to-gimbal-command latency p50..p99.
# Not part of the test command: it takes MINUTES + 2 minutes after the release build.
#
# usage: scripts/soak.sh [MINUTES]
set -euo pipefail
minutes=${1:-10}
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --workspace --release --quiet
bin=target/release

rm -rf target/soak-log
mkdir -p target/soak-log
"$bin/trackdrop" run deploy/soak.toml --duration-s $((minutes * 60 + 40)) > target/soak-supervisor.txt 2>&1 &
supervisor=$!
trap 'kill "$supervisor" 2> /dev/null || true' EXIT

samples=target/soak-rss.csv
echo "minute,service,pid,rss_kib,restarts" > "$samples"
sleep 20 # the stack up, the first tracks confirmed
for ((minute = 0; minute <= minutes; minute++)); do
  "$bin/trackdrop" status --json | python3 -c '
import json, sys
minute = sys.argv[1]
for s in json.load(sys.stdin)["services"]:
    rss = 0
    try:
        with open(f"/proc/{s[\"pid\"]}/status") as f:
            rss = next(int(l.split()[1]) for l in f if l.startswith("VmRSS:"))
    except (OSError, StopIteration):
        pass
    print(f"{minute},{s[\"name\"]},{s[\"pid\"]},{rss},{s[\"restarts\"]}")
' "$minute" >> "$samples"
  echo "== minute $minute of $minutes: $(awk -F, -v m="$minute" '$1 == m { kib += $4 } END { printf "%.0f MiB", kib / 1024 }' "$samples") resident in all services =="
  if [ "$minute" -lt "$minutes" ]; then sleep 60; fi
done
kill -INT "$supervisor" 2> /dev/null || true
wait "$supervisor" || true
trap - EXIT

echo "== resident memory per service (MiB), after 20 s and after $minutes min =="
python3 - "$samples" "$minutes" << 'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
last = sys.argv[2]
first = {r["service"]: r for r in rows if r["minute"] == "0"}
end = {r["service"]: r for r in rows if r["minute"] == last}
print("| service | start | end | growth | restarts |")
print("|---|---|---|---|---|")
for name, r in first.items():
    e = end.get(name, r)
    a, b = int(r["rss_kib"]) / 1024, int(e["rss_kib"]) / 1024
    print(f"| {name} | {a:.1f} | {b:.1f} | {b - a:+.1f} | {e['restarts']} |")
PY
for log in target/soak-log/*.mcap; do
  echo "== the flight log: $log =="
  "$bin/trackdrop" report "$log"
done
