"""A scripted ArduCopter made of pymavlink (PyPI) in front of the real autopilot bridge.

It listens on TCP as an autopilot's telemetry port does, streams known states, and checks what
the bridge sends back against the MAVLink definitions as pymavlink decodes them:
  - SET_MESSAGE_INTERVAL for the four streams, each acknowledged;
  - MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE taking primary control, acknowledged;
  - GIMBAL_MANAGER_SET_PITCHYAW with NaN angles and the commanded rates;
  - CAMERA_TRACKING_GEO_STATUS at the target's WGS84 position, computed here with pymap3d;
  - MAV_CMD_DO_GRIPPER release: the first attempt is left unanswered, the retry acknowledged;
  - TIMESYNC: the bridge's requests answered with this autopilot's time since boot in ns, and
    this autopilot's own request answered by the bridge (GCS_MAVLINK::handle_timesync and
    send_timesync in ArduPilot's GCS_Common.cpp do both).
Garbage bytes go out between messages. Once everything was seen, the autopilot falls silent
for 3 s (the bridge must notice) and exits. The last line printed is a JSON summary.

usage: scripted_autopilot.py PORT TARGET_NORTH TARGET_EAST TARGET_DOWN
"""

import json
import math
import os
import sys
import time

os.environ["MAVLINK20"] = "1"  # before the import, or the gimbal messages are missing
import pymap3d  # noqa: E402
from pymavlink import mavutil  # noqa: E402

port = int(sys.argv[1])
target_ned = [float(v) for v in sys.argv[2:5]]
mav = mavutil.mavlink
link = mavutil.mavlink_connection(
    f"tcpin:127.0.0.1:{port}", source_system=1, source_component=1
)

# The state this autopilot reports (the Rust side checks the bridge's version of it).
ROLL, PITCH, YAW = 0.1, -0.05, 1.0
NED = (10.0, -5.0, -20.0)
LAT, LON, ALT_MSL = 47.0, 8.0, 520.0
GIMBAL_PITCH, GIMBAL_YAW = math.radians(-60.0), 0.2  # from the horizon; in the vehicle frame

summary = {
    "intervals": [], "rates": None, "geo": None, "gripper_attempts": 0, "gimbal_control": None,
    "time_requests": 0, "time_answered": False,
}
my_time_request = None
start = time.time()


def boot_ms():
    return int((time.time() - start) * 1000)


def quaternion(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def stream():
    t = boot_ms()
    link.mav.attitude_send(t, ROLL, PITCH, YAW, 0.0, 0.0, 0.0)
    link.mav.local_position_ned_send(t, *NED, 0.0, 0.0, 0.0)
    link.mav.global_position_int_send(
        t, int(LAT * 1e7), int(LON * 1e7), int(ALT_MSL * 1000), int(-NED[2] * 1000), 0, 0, 0, 0
    )
    # As ArduPilot's servo mount sends it (AP_Mount_Backend::send_gimbal_device_attitude_status):
    # the body-frame servo angles beside flags 44 (roll and pitch lock, yaw in the vehicle
    # frame), every rate and delta_yaw NaN (unknown).
    q = quaternion(0.0, GIMBAL_PITCH, GIMBAL_YAW)
    nan = float("nan")
    flags = (mav.GIMBAL_DEVICE_FLAGS_ROLL_LOCK | mav.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
             | mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME)
    link.mav.gimbal_device_attitude_status_send(
        0, 0, t, flags, q, nan, nan, nan, 0, nan, nan, 1
    )


def heartbeat():
    link.mav.heartbeat_send(
        mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
        mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED, 4, mav.MAV_STATE_ACTIVE
    )


def expected_geo():
    offset = [target_ned[i] - NED[i] for i in range(3)]
    return pymap3d.ned2geodetic(*offset, LAT, LON, ALT_MSL)


def handle(m):
    kind = m.get_type()
    if kind == "TIMESYNC" and m.tc1 == 0:
        summary["time_requests"] += 1
        link.mav.timesync_send(boot_ms() * 1_000_000, m.ts1)
    elif kind == "TIMESYNC" and m.ts1 == my_time_request and m.tc1 > 0:
        summary["time_answered"] = True
    elif kind == "COMMAND_LONG":
        if m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            summary["intervals"].append([int(m.param1), m.param2])
            link.mav.command_ack_send(m.command, mav.MAV_RESULT_ACCEPTED)
        elif m.command == mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE:
            if summary["gimbal_control"] is None:
                summary["gimbal_control"] = m.param1
            link.mav.command_ack_send(m.command, mav.MAV_RESULT_ACCEPTED)
        elif m.command == mav.MAV_CMD_DO_GRIPPER:
            assert m.param1 == 1 and m.param2 == mav.GRIPPER_ACTION_RELEASE, m
            summary["gripper_attempts"] += 1
            # The first try is lost on purpose: the bridge must retry until acknowledged.
            if summary["gripper_attempts"] == 2:
                assert m.confirmation == 1, m
                link.mav.command_ack_send(m.command, mav.MAV_RESULT_ACCEPTED)
    elif kind == "GIMBAL_MANAGER_SET_PITCHYAW" and summary["rates"] is None:
        if m.pitch_rate != 0.0 or m.yaw_rate != 0.0:
            assert math.isnan(m.pitch) and math.isnan(m.yaw), m
            summary["rates"] = [m.pitch_rate, m.yaw_rate]
    elif kind == "CAMERA_TRACKING_GEO_STATUS" and m.tracking_status == 1 and summary["geo"] is None:
        lat, lon, alt = expected_geo()
        summary["geo"] = {
            "dlat_deg": m.lat * 1e-7 - lat,
            "dlon_deg": m.lon * 1e-7 - lon,
            "dalt_m": m.alt - alt,
            "h_acc": m.h_acc,
        }


def done():
    return (
        len(summary["intervals"]) >= 4
        and summary["rates"] is not None
        and summary["geo"] is not None
        and summary["gripper_attempts"] >= 2
        and summary["gimbal_control"] is not None
        and summary["time_requests"] > 0
        and summary["time_answered"]
    )


next_beat, next_state = 0.0, 0.0
deadline = time.time() + 30
while not done() and time.time() < deadline:
    now = time.time()
    if now >= next_beat:
        heartbeat()
        if not summary["time_answered"]:  # until the bridge is there to answer
            my_time_request = boot_ms() * 1_000_000 + 1
            link.mav.timesync_send(0, my_time_request)
        link.write(b"\xfd\x09garbage\x00\xff\xfe")  # noise the bridge must survive
        next_beat = now + 1.0
    if now >= next_state:
        stream()
        next_state = now + 0.02
    m = link.recv_match(blocking=True, timeout=0.005)
    if m is not None:
        handle(m)

# Silence: no heartbeats, no states; keep reading so the socket stays open.
summary["all_seen"] = done()
silence_end = time.time() + 3.0
while time.time() < silence_end:
    link.recv_match(blocking=True, timeout=0.05)
print(json.dumps(summary), flush=True)
