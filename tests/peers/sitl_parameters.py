"""An ArduCopter SITL's parameter answers, made of pymavlink (PyPI), for the world that follows
it: it serves one TCP client as SITL's serial port does, sends ArduCopter's heartbeat once a
second, accepts every command, and answers PARAM_REQUEST_READ by name as ArduPilot's
GCS_Param.cpp does (PARAM_VALUE, REAL32, the request's index echoed; nothing for a name it does
not have) with the values given on the command line. It exits when its client goes away.

usage: sitl_parameters.py PORT NAME=VALUE...
"""

import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

mav = mavutil.mavlink
params = dict(arg.split("=") for arg in sys.argv[2:])
link = mavutil.mavlink_connection(
    f"tcpin:127.0.0.1:{int(sys.argv[1])}", source_system=1, source_component=1
)
next_beat = 0.0
served = False
while True:
    now = time.time()
    if now >= next_beat:
        next_beat = now + 1.0
        try:
            link.mav.heartbeat_send(
                mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, mav.MAV_STATE_STANDBY
            )
        except OSError:
            break
    message = link.recv_match(blocking=True, timeout=0.1)
    if message is None:
        if served and link.port is None:
            break
        continue
    served = True
    kind = message.get_type()
    if kind == "PARAM_REQUEST_READ":
        name = message.param_id if isinstance(message.param_id, str) else message.param_id.decode()
        if name in params:
            link.mav.param_value_send(
                name.encode(), float(params[name]), mav.MAV_PARAM_TYPE_REAL32,
                # ArduPilot echoes the index as its uint16: -1 comes back as 65535.
                len(params), message.param_index & 0xFFFF,
            )
    elif kind == "COMMAND_LONG":
        link.mav.command_ack_send(message.command, mav.MAV_RESULT_ACCEPTED)
