#!/usr/bin/env bash
# The soak of docs/reliability.md: the whole SIL stack (deploy/soak.toml) with the camera at
# 30 fps on five targets and the recorder on, for MINUTES (default 10). Every minute it samples
# each service's resident memory, private and shared (from /proc, by the pids in the
# supervisor's health table); at the end it prints the memory table (first sample, last,
# growth, restarts) and the flight log's report: frames the detector processed and the
# frame-to-gimbal-command latency p50..p99.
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
echo "minute,service,pid,rss_kib,anon_kib,shmem_kib,restarts" > "$samples"
sleep 20 # the stack up, the first tracks confirmed
for ((minute = 0; minute <= minutes; minute++)); do
  "$bin/trackdrop" status --json | python3 -c '
import json, sys
minute = sys.argv[1]
services = [(s["name"], s["pid"], s["restarts"]) for s in json.load(sys.stdin)["services"]]
for name, pid, restarts in services + [("supervisor", int(sys.argv[2]), 0)]:
    kib = {}
    try:
        with open(f"/proc/{pid}/status") as status:
            for line in status:
                key, _, value = line.partition(":")
                kib[key] = value.split()[0] if value.split() else "0"
    except OSError:
        pass
    fields = [kib.get(k, "0") for k in ("VmRSS", "RssAnon", "RssShmem")]
    print(",".join([minute, name, str(pid), *fields, str(restarts)]))
' "$minute" "$supervisor" >> "$samples"
  echo "== minute $minute of $minutes: $(awk -F, -v m="$minute" '$1 == m { kib += $4 } END { printf "%.0f MiB", kib / 1024 }' "$samples") resident in all services =="
  if [ "$minute" -lt "$minutes" ]; then sleep 60; fi
done
kill -INT "$supervisor" 2> /dev/null || true
wait "$supervisor" || true
trap - EXIT

# Private memory (heap, stacks) is what a leak grows; shared memory is the bus's frame and
# message pools as far as a process has touched them, which levels off at the pools' size.
echo "== resident memory per service (MiB), after 20 s and after $minutes min =="
python3 - "$samples" "$minutes" << 'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
last = sys.argv[2]
first = {r["service"]: r for r in rows if r["minute"] == "0"}
end = {r["service"]: r for r in rows if r["minute"] == last}
mib = lambda r, k: int(r[k]) / 1024
print("| service | resident start | resident end | private start | private end | private growth | shared end | restarts |")
print("|---|---:|---:|---:|---:|---:|---:|---:|")
for name, r in first.items():
    e = end.get(name, r)
    print(f"| {name} | {mib(r, 'rss_kib'):.1f} | {mib(e, 'rss_kib'):.1f} | {mib(r, 'anon_kib'):.1f} "
          f"| {mib(e, 'anon_kib'):.1f} | {mib(e, 'anon_kib') - mib(r, 'anon_kib'):+.1f} "
          f"| {mib(e, 'shmem_kib'):.1f} | {e['restarts']} |")
PY
for log in target/soak-log/*.mcap; do
  echo "== the flight log: $log =="
  "$bin/trackdrop" report "$log"
done
