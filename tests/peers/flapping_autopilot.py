"""An autopilot whose telemetry link flaps, made of pymavlink (PyPI), in front of the real bridge.

It listens on TCP, streams heartbeats and state for UP_S, then drops the connection and closes
its port for DOWN_S (a connect is refused, as with a radio that lost its peer), CYCLES times.
Each connection streams its number as the vehicle's north position, so the bus side can tell
that state resumed after every outage. It prints `up N` and `down N` as the link changes, then
a JSON summary of what the bridge sent on each connection: the streams it asked for and the
gripper releases.

usage: flapping_autopilot.py PORT CYCLES UP_S DOWN_S
"""

import json
import os
import socket
import sys
import time

os.environ["MAVLINK20"] = "1"  # before the import, or the gimbal messages are missing
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

port, cycles = int(sys.argv[1]), int(sys.argv[2])
up_s, down_s = float(sys.argv[3]), float(sys.argv[4])
start = time.time()


class Writer:
    def __init__(self, connection):
        self.connection = connection

    def write(self, data):
        try:
            self.connection.sendall(data)
        except OSError:
            pass


def serve(connection, number):
    """One connection's life: returns what the bridge sent on it."""
    seen = {"intervals": [], "grippers": 0}
    mav = mavlink.MAVLink(Writer(connection), srcSystem=1, srcComponent=1)
    connection.setblocking(False)
    next_beat, next_state = 0.0, 0.0
    end = time.time() + up_s
    while time.time() < end:
        now = time.time()
        boot_ms = int((now - start) * 1000)
        if now >= next_beat:
            mav.heartbeat_send(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, mavlink.MAV_STATE_ACTIVE
            )
            next_beat = now + 0.1
        if now >= next_state:
            mav.attitude_send(boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            mav.local_position_ned_send(boot_ms, float(number), 0.0, -20.0, 0.0, 0.0, 0.0)
            next_state = now + 0.02
        try:
            data = connection.recv(4096)
        except BlockingIOError:
            time.sleep(0.002)
            continue
        except OSError:
            break
        if not data:
            break
        for m in mav.parse_buffer(data) or []:
            kind = m.get_type()
            if kind == "COMMAND_LONG":
                if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                    seen["intervals"].append(int(m.param1))
                elif m.command == mavlink.MAV_CMD_DO_GRIPPER:
                    seen["grippers"] += 1
                mav.command_ack_send(m.command, mavlink.MAV_RESULT_ACCEPTED)
    return seen


summary = []
for number in range(1, cycles + 1):
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    listener.bind(("127.0.0.1", port))
    listener.listen(1)
    listener.settimeout(15)
    connection, _ = listener.accept()
    print(f"up {number}", flush=True)
    summary.append(serve(connection, number))
    connection.close()
    listener.close()
    print(f"down {number}", flush=True)
    time.sleep(down_s)
print(json.dumps(summary), flush=True)
