#!/usr/bin/env bash
# The main job: set up (idempotent), build, and run the whole stack in the loop against the
# simulator: the supervisor starts the simulator (world, rendered camera, ArduCopter over
# MAVLink) and the pipeline (autopilot bridge, detector, geolocator, fusion, gimbal, planner);
# from a second process, the ground station's command line authorizes the target it sees over
# Zenoh and follows the engagement to the impact and its miss distance. Meanwhile the health
# table is read over Zenoh and a stand-in service is SIGKILLed to show the supervisor restart
# it. The recorder logs the flight to MCAP; the run ends with the report of that log (timeline,
# miss, frame-to-gimbal-command latency) and the in-process oracle drop of the same scenario.
# The ground station's dashboard is served at http://127.0.0.1:8080/ throughout; with --manual
# nothing is authorized for you: click Authorize on the dashboard (the run lasts 180 s).
set -euo pipefail
manual=false
if [ "${1:-}" = "--manual" ]; then manual=true; fi
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --workspace --release --quiet
bin=target/release

mkdir -p target/sil-log
started=$(date +%s)
duration=60
if $manual; then duration=180; fi
"$bin/trackdrop" run deploy/sil.toml --duration-s "$duration" &
supervisor=$!
"$bin/trackdrop" ground --key deploy/sil/operator-demo.key --listen 127.0.0.1:8080 \
    > target/sil-ground.txt 2>&1 &
station=$!
trap 'kill "$supervisor" "$station" 2> /dev/null || true' EXIT
echo "== dashboard: http://127.0.0.1:8080/ (open it in a browser to watch the engagement) =="

if $manual; then
  echo "== click Authorize on the dashboard once the target is confirmed; Ctrl-C ends the run =="
  wait "$supervisor" || true
  kill "$station" 2> /dev/null || true
  trap - EXIT
  log=$(find target/sil-log -name '*.mcap' -newermt "@$started" | sort | tail -n 1)
  echo "== the flight log: $log =="
  "$bin/trackdrop" report "$log"
  exit 0
fi

# The operator's decision, from the ground: authorize the confirmed track, then watch.
"$bin/trackdrop" authorize --key deploy/sil/operator-demo.key --track auto --wait-impact --follow \
    --timeout-s 50 > target/sil-engagement.txt 2>&1 &
ground=$!

sleep 4
echo "== health table, read over Zenoh by a second process =="
"$bin/trackdrop" status --connect tcp/127.0.0.1:7447 --vehicle uav1
echo0=$("$bin/trackdrop" status --json | python3 -c 'import json,sys; print(next(s["pid"] for s in json.load(sys.stdin)["services"] if s["name"]=="echo"))')
echo "== SIGKILL the echo (pid $echo0) =="
kill -9 "$echo0"
sleep 2
"$bin/trackdrop" status --connect tcp/127.0.0.1:7447 --vehicle uav1

echo "== the engagement, as the ground station saw it =="
status=0
wait "$ground" || status=$?
cat target/sil-engagement.txt
kill -INT "$supervisor" 2> /dev/null || true
wait "$supervisor" || true
kill "$station" 2> /dev/null || true
trap - EXIT
echo "== stopped cleanly =="
log=$(find target/sil-log -name '*.mcap' -newermt "@$started" | sort | tail -n 1)
echo "== the flight log: $log =="
"$bin/trackdrop" report "$log"
echo "== the same drop in-process, released by the oracle on the true states (the floor) =="
"$bin/trackdrop" sim --scenario deploy/scenarios/drop-20m.toml --fast
exit "$status"
