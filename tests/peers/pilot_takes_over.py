"""An ArduPilot vehicle made of pymavlink (PyPI) whose safety pilot takes over mid-engagement.

It listens on TCP as an autopilot's telemetry port does and plays, with ArduPilot's numbers
(ArduCopter/mode.h, ArduPlane/mode.h):
  1. the vehicle in LOITER, heading HEADING; the bridge must ask for GUIDED with
     MAV_CMD_DO_SET_MODE (param1 1 = custom mode, param2 the vehicle's GUIDED number), which is
     acknowledged and taken;
  2. in GUIDED, SET_POSITION_TARGET_LOCAL_NED must carry an explicit yaw equal to the heading
     (the yaw-ignore bit clear), since ArduCopter would otherwise turn the nose along the
     velocity (WP_YAW_BEHAVIOR);
  3. after 20 setpoints the pilot switches to LOITER; for 2 s after that, the bridge must send
     neither a setpoint nor another DO_SET_MODE.
The last line printed is a JSON summary.

usage: pilot_takes_over.py PORT copter|plane
"""

import json
import math
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

port = int(sys.argv[1])
vehicle = sys.argv[2]
mav = mavutil.mavlink
MAV_TYPE, GUIDED, LOITER = {
    "copter": (mav.MAV_TYPE_QUADROTOR, 4, 5),
    "plane": (mav.MAV_TYPE_FIXED_WING, 15, 12),
}[vehicle]
HEADING = -0.7
YAW_IGNORE = 1024

link = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}", source_system=1, source_component=1)
start = time.time()
mode = LOITER
summary = {
    "mode_requests": [], "setpoints_in_guided": 0, "yaws": [], "yaw_ignored": 0,
    "setpoints_after_pilot": 0, "mode_requests_after_pilot": 0, "pilot_at": None,
}


def boot_ms():
    return int((time.time() - start) * 1000)


def heartbeat():
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED
    link.mav.heartbeat_send(MAV_TYPE, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode,
                            mav.MAV_STATE_ACTIVE)


def stream():
    t = boot_ms()
    link.mav.attitude_send(t, 0.0, 0.0, HEADING, 0.0, 0.0, 0.0)
    link.mav.local_position_ned_send(t, 0.0, 0.0, -20.0, 0.0, 0.0, 0.0)


def handle(m):
    global mode
    kind = m.get_type()
    pilot = summary["pilot_at"] is not None
    if kind == "COMMAND_LONG":
        if m.command == mav.MAV_CMD_DO_SET_MODE:
            if pilot:
                summary["mode_requests_after_pilot"] += 1
                link.mav.command_ack_send(m.command, mav.MAV_RESULT_ACCEPTED)
                return
            summary["mode_requests"].append([m.param1, m.param2])
            link.mav.command_ack_send(m.command, mav.MAV_RESULT_ACCEPTED)
            if int(m.param1) & 1 and int(m.param2) == GUIDED:
                mode = GUIDED
                heartbeat()
        else:
            link.mav.command_ack_send(m.command, mav.MAV_RESULT_ACCEPTED)
    elif kind == "SET_POSITION_TARGET_LOCAL_NED":
        if pilot:
            summary["setpoints_after_pilot"] += 1
        elif mode == GUIDED:
            summary["setpoints_in_guided"] += 1
            if m.type_mask & YAW_IGNORE:
                summary["yaw_ignored"] += 1
            else:
                summary["yaws"].append(m.yaw)


next_beat, next_state = 0.0, 0.0
deadline = time.time() + 30
end = None
while time.time() < deadline and (end is None or time.time() < end):
    now = time.time()
    if summary["pilot_at"] is None and summary["setpoints_in_guided"] >= 20:
        # The safety pilot flips the mode switch.
        mode = LOITER
        summary["pilot_at"] = now - start
        heartbeat()
        next_beat = now + 1.0
        end = now + 2.0
    if now >= next_beat:
        heartbeat()
        next_beat = now + 1.0
    if now >= next_state:
        stream()
        next_state = now + 0.02
    m = link.recv_match(blocking=True, timeout=0.005)
    if m is not None:
        handle(m)

summary["heading_held"] = bool(summary["yaws"]) and all(
    math.isclose(y, HEADING, abs_tol=1e-6) for y in summary["yaws"]
)
print(json.dumps(summary), flush=True)
