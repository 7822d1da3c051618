"""An ArduCopter made of pymavlink (PyPI) whose gimbal stream goes wrong in four steps, for the
bridge's stream health. The test moves it on by writing a line to its stdin once it has seen
the bridge's reason for the step on the bus:
  0. refuses SET_MESSAGE_INTERVAL for GIMBAL_DEVICE_ATTITUDE_STATUS (285) with DENIED, as
     ArduPilot does for a message it has no stream for (GCS_MAVLINK::set_message_interval);
  1. accepts it when asked again, and sends none (a stream that never comes);
  2. sends it at 50 Hz with infinite rates (a flood of rejected messages);
  3. sends it as ArduPilot's servo mount does (flags 44, NaN rates): the stream is good.
Attitude and both positions stream at 50 Hz throughout, every other request is accepted. It
exits when stdin closes; the last line printed is a JSON summary of the requests it saw.

usage: stream_faults.py PORT
"""

import json
import math
import os
import queue
import sys
import threading
import time

os.environ["MAVLINK20"] = "1"  # before the import, or the gimbal messages are missing
from pymavlink import mavutil  # noqa: E402

mav = mavutil.mavlink
link = mavutil.mavlink_connection(
    f"tcpin:127.0.0.1:{int(sys.argv[1])}", source_system=1, source_component=1
)
steps = queue.Queue()


def read_steps():
    for _ in sys.stdin:
        steps.put("next")
    steps.put("end")


threading.Thread(target=read_steps, daemon=True).start()
start = time.time()
step = 0
requests = []  # [message id, result] in the order they came
gimbal_asked_after_denial = False


def boot_ms():
    return int((time.time() - start) * 1000)


def stream():
    t = boot_ms()
    link.mav.attitude_send(t, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)
    link.mav.local_position_ned_send(t, 1.0, 2.0, -30.0, 0.0, 0.0, 0.0)
    link.mav.global_position_int_send(t, 470000000, 80000000, 550000, 30000, 0, 0, 0, 0)
    if step < 2:
        return
    flags = (mav.GIMBAL_DEVICE_FLAGS_ROLL_LOCK | mav.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
             | mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME)
    rate = float("inf") if step == 2 else float("nan")
    q = [math.cos(-0.4), 0.0, math.sin(-0.4), 0.0]  # pitched 46 degrees down
    link.mav.gimbal_device_attitude_status_send(0, 0, t, flags, q, rate, rate, rate, 0, rate, rate, 1)


def handle(m):
    global gimbal_asked_after_denial
    if m.get_type() != "COMMAND_LONG":
        return
    result = mav.MAV_RESULT_ACCEPTED
    if m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
        if int(m.param1) == 285 and step == 0:
            result = mav.MAV_RESULT_DENIED
        elif int(m.param1) == 285:
            gimbal_asked_after_denial = True
        requests.append([int(m.param1), result])
    link.mav.command_ack_send(m.command, result)


next_beat, next_state = 0.0, 0.0
while True:
    try:
        if steps.get_nowait() == "end":
            break
        step += 1
    except queue.Empty:
        pass
    now = time.time()
    if now >= next_beat:
        link.mav.heartbeat_send(
            mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
            mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5, mav.MAV_STATE_STANDBY
        )
        next_beat = now + 1.0
    if now >= next_state:
        stream()
        next_state = now + 0.02
    m = link.recv_match(blocking=True, timeout=0.005)
    if m is not None:
        handle(m)

print(json.dumps({"requests": requests, "asked_again": gimbal_asked_after_denial}), flush=True)
