#!/usr/bin/env bash
# The main job: set up (idempotent), build, and run the stack in the loop against the simulator,
# watched over Zenoh from a second process. The simulator service plays the world, camera and
# autopilot; until the pipeline services land, stand-ins (a ticker and an echo) exchange
# messages over iceoryx2, this run SIGKILLs one of them to show the supervisor bringing it back,
# and the drop at the end is the simulator's oracle (release on the true states), not yet the
# pipeline's.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --workspace --release --quiet
bin=target/release

"$bin/trackdrop" run deploy/sil.toml --duration-s 12 &
supervisor=$!
trap 'kill "$supervisor" 2> /dev/null || true' EXIT

sleep 3
echo "== health table, read over Zenoh by a second process =="
"$bin/trackdrop" status --connect tcp/127.0.0.1:7447 --vehicle uav1
echo0=$("$bin/trackdrop" status --json | python3 -c 'import json,sys; print(next(s["pid"] for s in json.load(sys.stdin)["services"] if s["name"]=="echo"))')
echo "== SIGKILL the echo (pid $echo0) =="
kill -9 "$echo0"
sleep 2
"$bin/trackdrop" status --connect tcp/127.0.0.1:7447 --vehicle uav1
wait "$supervisor"
trap - EXIT
echo "== stopped cleanly =="
echo "== the 20 m drop on a target at 2 m/s, in-process, released by the oracle =="
"$bin/trackdrop" sim --scenario deploy/scenarios/drop-20m.toml --fast
