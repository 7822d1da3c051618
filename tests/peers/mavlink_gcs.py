"""A ground-control station made of pymavlink (PyPI), talking to the trackdrop simulator as it
would to ArduCopter SITL: over TCP (the SITL's first serial port) and over its UDP output.

Usage: mavlink_gcs.py TCP_PORT UDP_PORT. Every check raises on failure; the last line printed
is a JSON summary for the Rust side.
"""

import json
import math
import os
import sys
import time

os.environ["MAVLINK20"] = "1"  # before the import, or the gimbal messages are missing
from pymavlink import mavutil  # noqa: E402
from pymavlink.quaternion import QuaternionBase  # noqa: E402

tcp_port, udp_port = sys.argv[1], sys.argv[2]
mav = mavutil.mavlink
link = mavutil.mavlink_connection(
    f"tcp:127.0.0.1:{tcp_port}", source_system=255, source_component=190
)
summary = {}


def check(condition, what):
    if not condition:
        raise AssertionError(what)
    print("ok:", what, flush=True)


def ack(command, connection=link, timeout=5.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        m = connection.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if m is not None and m.command == command:
            return m.result
    raise AssertionError(f"no COMMAND_ACK for command {command}")


def command(cmd, *params, connection=link):
    p = list(params) + [0.0] * (7 - len(params))
    connection.mav.command_long_send(1, 1, cmd, 0, *p)
    return ack(cmd, connection)


def latest(kind, seconds, connection=link):
    """The last message of `kind` within `seconds`, and how many came."""
    deadline, last, n = time.time() + seconds, None, 0
    while time.time() < deadline:
        m = connection.recv_match(type=kind, blocking=True, timeout=0.2)
        if m is not None:
            last, n = m, n + 1
    return last, n


hb = link.wait_heartbeat(timeout=15)
check(hb is not None, "a heartbeat arrives over TCP")
check(hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1, "from system 1, autopilot component")
check(hb.type == mav.MAV_TYPE_QUADROTOR, "a quadrotor")
check(hb.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA, "speaking as ArduPilot")
check(hb.custom_mode == 3, "in AUTO (custom mode 3)")
check(hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED, "armed")
check(link.WIRE_PROTOCOL_VERSION == "2.0", "MAVLink 2 framing")

check(
    command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 50_000) == mav.MAV_RESULT_ACCEPTED,
    "SET_MESSAGE_INTERVAL accepted",
)
link.recv_match(type="ATTITUDE", blocking=True, timeout=1)
_, attitudes = latest("ATTITUDE", 2.0)
summary["attitude_hz"] = attitudes / 2.0
check(30 <= attitudes <= 50, f"ATTITUDE at 20 Hz after the request ({attitudes / 2.0} Hz)")

gpi, _ = latest("GLOBAL_POSITION_INT", 1.0)
summary["relative_alt_m"] = gpi.relative_alt / 1000.0
check(abs(gpi.relative_alt / 1000.0 - 20.0) < 2.0, "20 m above home, in mm")
check(abs(gpi.lat * 1e-7 - 47.397742) < 0.001, "latitude near home, in 1e-7 degrees")
check(abs(gpi.vx / 100.0 - 6.0) < 1.0, "flying the mission north at 6 m/s, in cm/s")

check(command(mav.MAV_CMD_DO_SET_MODE, 1, 4) == mav.MAV_RESULT_ACCEPTED, "GUIDED accepted")
hb, _ = latest("HEARTBEAT", 1.5)
check(hb.custom_mode == 4, "heartbeat says GUIDED (custom mode 4)")

link.mav.gimbal_manager_set_pitchyaw_send(
    1, 1, mav.GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME, 0,
    math.radians(-45), math.radians(10), float("nan"), float("nan"),
)
status, _ = latest("GIMBAL_DEVICE_ATTITUDE_STATUS", 4.0)
roll, pitch, yaw = QuaternionBase(list(status.q)).euler
summary["gimbal_pitch_deg"] = math.degrees(pitch)
summary["gimbal_yaw_deg"] = math.degrees(status.delta_yaw)
check(abs(math.degrees(pitch) + 45) < 1.0, "gimbal pitch -45 deg from the horizon")
check(abs(math.degrees(status.delta_yaw) - 10) < 1.0, "gimbal yaw 10 deg in the vehicle frame")
check(status.flags & mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, "yaw flagged as vehicle frame")

ignore_all_but_velocity = 0b0000_1101_1100_0111
deadline = time.time() + 4.0
while time.time() < deadline:
    link.mav.set_position_target_local_ned_send(
        0, 1, 1, mav.MAV_FRAME_LOCAL_NED, ignore_all_but_velocity,
        0, 0, 0, 0.0, 2.0, 0.0, 0, 0, 0, 0, 0,
    )
    latest("LOCAL_POSITION_NED", 0.5)
local, _ = latest("LOCAL_POSITION_NED", 0.3)
summary["velocity_ned"] = [local.vx, local.vy, local.vz]
check(abs(local.vy - 2.0) < 0.4 and abs(local.vx) < 0.6, "velocity setpoint east at 2 m/s followed")

link.write(b"\xfd\x09\x00\x00garbage that is not MAVLink\xfe\x05" * 20)
check(link.wait_heartbeat(timeout=3) is not None, "still talking after garbage bytes")

check(command(mav.MAV_CMD_DO_GRIPPER, 1, 0) == mav.MAV_RESULT_ACCEPTED, "gripper release accepted")
# As ArduPilot's gripper: "Gripper load releasing" at the command, "Gripper load released"
# once the servo has moved (AP_Gripper_Servo::release, update_gripper).
texts = []
deadline = time.time() + 3
while time.time() < deadline and "Gripper load released" not in texts:
    text = link.recv_match(type="STATUSTEXT", blocking=True, timeout=0.5)
    if text is not None:
        texts.append(text.text)
check(texts[:1] == ["Gripper load releasing"], f"STATUSTEXT says the load is releasing: {texts}")
check("Gripper load released" in texts, "then that it is released")
check(command(mav.MAV_CMD_DO_GRIPPER, 1, 0) == mav.MAV_RESULT_DENIED, "a second release is denied")
check(command(mav.MAV_CMD_DO_FENCE_ENABLE, 1) == mav.MAV_RESULT_UNSUPPORTED, "unknown commands unsupported")

udp = mavutil.mavlink_connection(
    f"udpin:127.0.0.1:{udp_port}", source_system=255, source_component=191
)
check(udp.wait_heartbeat(timeout=5) is not None, "heartbeats on the UDP output")
check(
    command(mav.MAV_CMD_REQUEST_MESSAGE, 33, connection=udp) == mav.MAV_RESULT_ACCEPTED,
    "a command over UDP answered over UDP",
)

# A companion computer on another TCP link, as the bridge is: what it broadcasts for the ground
# station reaches the UDP side, as ArduPilot routes between its links (MAVLink_routing.cpp);
# what it sends the autopilot alone does not.
companion = mavutil.mavlink_connection(
    f"tcp:127.0.0.1:{tcp_port}", source_system=1, source_component=mav.MAV_COMP_ID_ONBOARD_COMPUTER
)
lat, lon = 473977420, 85455940
deadline = time.time() + 5.0
seen = None
while seen is None and time.time() < deadline:
    companion.mav.camera_tracking_geo_status_send(
        mav.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE, lat, lon, 488.0,
        1.0, 1.0, 2.0, 0.0, 0.0, 0.5, 12.0, 0.0, 0.1,
    )
    companion.mav.command_long_send(
        1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 33, 0, 0, 0, 0, 0, 0
    )
    m = udp.recv_match(type=["CAMERA_TRACKING_GEO_STATUS", "COMMAND_LONG"], blocking=True, timeout=0.3)
    check(m is None or m.get_type() != "COMMAND_LONG", "a command for the autopilot is not routed on")
    if m is not None:
        seen = m
check(
    seen is not None and seen.get_srcComponent() == mav.MAV_COMP_ID_ONBOARD_COMPUTER
    and (seen.lat, seen.lon) == (lat, lon),
    "the companion's CAMERA_TRACKING_GEO_STATUS routed to the ground station on UDP",
)

print(json.dumps(summary), flush=True)
