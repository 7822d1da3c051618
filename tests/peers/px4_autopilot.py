"""A PX4 v1.15.4 multicopter made of pymavlink (PyPI), as the bridge meets it on PX4's MAVLink port.

Each behaviour is read from PX4-Autopilot v1.15.4 (commit 99c40407ff); paths are under src/.
  - HEARTBEAT (modules/mavlink/streams/HEARTBEAT.hpp): autopilot PX4, type quadrotor,
    custom_mode = main << 16 | sub << 24 (modules/commander/px4_custom_mode.h), base_mode
    CUSTOM_MODE_ENABLED + SAFETY_ARMED + the mode's flags (commander/ModeUtil/control_mode.cpp);
    state UNINIT before the estimator aligns, ACTIVE armed, CRITICAL in a failsafe.
  - Commands (mavlink_receiver.cpp): evaluate_target_ok wants target system 1, never 0, and
    component 1 or 0, else FAILED; handle_message_command_both drops commands sent as 1/1.
    Commander::handle_command answers UNSUPPORTED for what nothing handles.
  - DO_SET_MODE (Commander::handle_command, UserModeIntention::change): any known mode while
    disarmed; armed, only a mode that can run, else TEMPORARILY_REJECTED. SITL has no RC, so the
    stick modes (POSCTL, ALTCTL, ...) cannot run (HealthAndArmingChecks/checks/modeCheck.cpp), nor
    AUTO.MISSION without a mission; OFFBOARD needs the offboard signal (checks/offboardCheck.cpp:
    an offboard_control_mode younger than COM_OF_LOSS_T, 1 s). One recent setpoint is enough for
    PX4; by default this peer wants them streamed for 1 s with gaps under 0.5 s, as PX4's docs
    ask (--offboard-warmup-s 0 plays the source's rule).
  - SET_POSITION_TARGET_LOCAL_NED (handle_message_set_position_target_local_ned): LOCAL_NED, or
    BODY_NED turned by the vehicle's yaw (one velocity ignore bit drops all three); other frames
    are refused with a STATUSTEXT. Every valid one refreshes the offboard signal; it moves the
    vehicle only in OFFBOARD. Velocity follows its setpoint with a 0.5 s lag; other modes hold.
  - Offboard loss (commander/failsafe/failsafe.cpp checkModeFallback, COM_OBL_RC_ACT 0): 1.1 s
    after the last setpoint the vehicle falls back to POSCTL with STATUSTEXT "Failsafe
    activated\\t" (failsafe/framework.cpp FailsafeBase::notifyUser). The intended mode stays
    OFFBOARD: once setpoints resume, the fallback clears and PX4 is in OFFBOARD again.
  - Gimbal manager, MNT_MODE_IN 4, MNT_MODE_OUT 0 (modules/gimbal/input_mavlink.cpp
    InputMavlinkGimbalV2::_process_command): DO_GIMBAL_MANAGER_CONFIGURE is always ACCEPTED;
    param1/2 0..255 name the primary sysid/compid, -1 keeps, -3 releases, and -2 names PX4 itself
    (MAV_SYS_ID/MAV_COMP_ID, 1/1), not the sender. DO_GIMBAL_MANAGER_PITCHYAW from anyone but the
    primary is DENIED; GIMBAL_MANAGER_SET_ATTITUDE (282) from anyone else is dropped silently
    (_process_set_attitude); GIMBAL_MANAGER_SET_PITCHYAW (287) has no receiver at all. One NaN
    angle makes the quaternion NaN: no angle is set and the rates integrate
    (gimbal/output.cpp OutputBase::_calculate_angle_output, in rad/s). v1.15.4 takes params 3/4
    (deg/s by MAVLink) unconverted, 57 times too fast (fixed later, commit c0c412570d); this peer
    converts them, --unconverted-rates plays the bug. Without MNT_DO_STAB the angles are servo
    angles, yaw relative to the vehicle, whatever YAW_LOCK says.
  - GIMBAL_DEVICE_ATTITUDE_STATUS is PX4's own (gimbal/output_rc.cpp _stream_device_attitude_status,
    mavlink/streams/GIMBAL_DEVICE_ATTITUDE_STATUS.hpp): from 1/1, flags NEUTRAL | ROLL_LOCK |
    PITCH_LOCK | YAW_LOCK (30) always and no YAW_IN_*_FRAME flag, so by MAVLink's rules its
    vehicle-relative yaw reads as earth frame; rates 0, delta_yaw 0, gimbal_device_id 0. Its
    GIMBAL_MANAGER_STATUS names gimbal device 1 (OutputRC::update). With MNT_MODE_OUT 2 the
    gimbal (compid 154 by default) would send its own.
  - SET_MESSAGE_INTERVAL (MavlinkReceiver::set_message_interval): ACCEPTED for a stream PX4 has,
    FAILED otherwise (HEARTBEAT too); -1 stops it, 0 restores the default. REQUEST_MESSAGE
    (handle_request_message_command): ACCEPTED once sent, DENIED if there is nothing to send.
    Default rates are the onboard mode's (mavlink_main.cpp Mavlink::configure_streams_to_default)
    except ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT, all at 50 Hz here, and
    GPS_RAW_INT (as often as the receiver reports there) at 5 Hz.
  - DO_GRIPPER (modules/payload_deliverer/payload_deliverer.cpp handle_vehicle_command,
    PD_GRIPPER_EN 1): IN_PROGRESS (progress 255) at once, ACCEPTED after PD_GRIPPER_TO
    (--gripper-s); the same action meanwhile is TEMPORARILY_REJECTED, the other one CANCELLED
    (6); an action already done is ACCEPTED at once.
  - Arming (Commander::arm, Commander::disarm): TEMPORARILY_REJECTED before alignment; disarming
    in the air too, unless forced (param2 21196).
Home is PX4 SITL's (47.397742, 8.545594, 488 m), projected as lib/geo MapProjection::reproject.
Once aligned (--align-s) the vehicle is armed in AUTO.LOITER at NED (0, 0, -30), yaw 0. It exits
after --duration-s, or when its stdin, if a pipe, closes; the last line is a JSON summary, with
times in seconds since the peer started.

usage: px4_autopilot.py PORT [--gripper-s 3.0] [--align-s 0] [--duration-s 40]
                             [--offboard-warmup-s 1.0] [--unconverted-rates]
"""

import argparse
import json
import math
import os
import stat
import sys
import threading
import time

os.environ["MAVLINK20"] = "1"  # before the import, or the gimbal messages are missing
from pymavlink import mavutil  # noqa: E402

cli = argparse.ArgumentParser()
cli.add_argument("port", type=int)
cli.add_argument("--gripper-s", type=float, default=3.0)  # PD_GRIPPER_TO
cli.add_argument("--align-s", type=float, default=0.0)
cli.add_argument("--duration-s", type=float, default=40.0)
cli.add_argument("--offboard-warmup-s", type=float, default=1.0)
cli.add_argument("--unconverted-rates", action="store_true")
args = cli.parse_args()

mav = mavutil.mavlink
link = mavutil.mavlink_connection(
    f"tcpin:127.0.0.1:{args.port}", source_system=1, source_component=1
)
nan = float("nan")
start = time.time()
HOME = (47.397742, 8.545594, 488.0)
OF_LOSS_T, FAILSAFE_AFTER, TAU = 1.0, 1.1, 0.5
LOITER, POSCTL, OFFBOARD = (4, 3), (3, 0), (6, 0)
STICK_MODES = {1, 2, 3, 5, 7}  # MANUAL ALTCTL POSCTL ACRO STABILIZED: they need RC
AUTO_CAN_RUN = {2, 3, 5, 6}  # TAKEOFF LOITER RTL LAND, all of which hold position here
AUTO_KNOWN = AUTO_CAN_RUN | {4, 8, 9} | set(range(11, 19))  # MISSION FOLLOW PRECLAND EXTERNALn

s = {  # the vehicle
    "aligned": False, "armed": False, "intent": LOITER, "failsafe": False, "nav": LOITER,
    "pos": [0.0, 0.0, -30.0], "vel": [0.0, 0.0, 0.0], "acc": [0.0, 0.0, 0.0], "yaw": 0.0,
    "yawspeed": 0.0, "hold": [0.0, 0.0, -30.0], "sp": None, "last_sp": None, "streak": None,
    "gimbal": [0.0, 0.0], "gimbal_rates": [nan, nan], "primary": (0, 0),
    "gripper": "grabbed", "gripper_job": None,  # job: [action, done at, (sysid, compid)]
    "stepped_at": start,  # the time the state describes
}
summary = {
    "mode_requests": [], "offboard_requests": [], "offboard_s": 0.0, "failsafe": False,
    "failsafe_at_s": None, "failsafe_recoveries": 0, "setpoints": 0, "setpoints_rejected": 0,
    "setpoint_first_s": None, "setpoint_last_s": None, "setpoint_max_gap_s": 0.0,
    "gimbal_configure": [], "gimbal_primary": [0, 0], "pitchyaw_accepted": 0,
    "pitchyaw_denied": 0, "last_rates_dps": None, "last_pitchyaw_flags": None,
    "set_attitude_accepted": 0, "set_attitude_ignored": 0, "ignored_287": 0, "gimbal_deg": None,
    "gripper_attempts": 0, "gripper_results": [], "gripper_retry_in_progress": False,
    "intervals": [], "requested": [], "arming": [], "unsupported": [], "failed_target": [],
    "final_mode": None, "final_ned": None,
}
# message id: default interval (s; None: only on request), then [interval, default, needs EKF]
streams = {30: 0.02, 32: 0.02, 33: 0.02, 285: 1.0, 281: 2.0, 1: 0.2, 24: 0.2, 147: 2.0,
           245: 0.2, 242: 2.0, 49: 1.0, 148: None}
streams = {i: [v, v, i in (30, 32, 33, 242, 49)] for i, v in streams.items()}
due = {i: 0.0 for i in streams}


def t_s():
    return round(time.time() - start, 3)


def num(x):
    return None if x is None or not math.isfinite(x) else round(x, 3)


def finite(*xs):
    return all(math.isfinite(x) for x in xs)


def wrap_pi(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def clamp(x, low, high):
    return max(low, min(high, x))


def nav():
    return POSCTL if s["failsafe"] else s["intent"]


def quaternion(roll, pitch, yaw):  # matrix::Quatf(matrix::Eulerf), 3-2-1
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def latlon():  # MapProjection::reproject, azimuthal equidistant, R = 6371000 m
    lat0, lon0 = math.radians(HOME[0]), math.radians(HOME[1])
    x, y = s["pos"][0] / 6371000.0, s["pos"][1] / 6371000.0
    c = math.hypot(x, y)
    if c == 0.0:
        return HOME[0], HOME[1]
    sin_c, cos_c = math.sin(c), math.cos(c)
    lat = math.asin(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / c)
    lon = lon0 + math.atan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
    return math.degrees(lat), math.degrees(lon)


def ack(m, result, progress=0, to=None):
    sysid, compid = to or (m.get_srcSystem(), m.get_srcComponent())
    link.mav.command_ack_send(m.command, result, progress, 0, sysid, compid)


def statustext(text, severity=mav.MAV_SEVERITY_CRITICAL):
    """mavlink_log_critical, sent as MavlinkStreamStatustext does: 50-byte chunks, one id."""
    statustext.id = getattr(statustext, "id", -1) + 1
    data = text.encode()
    for seq in range(0, len(data), 50):
        link.mav.statustext_send(severity, data[seq:seq + 50], statustext.id, seq // 50)


def send(msg_id):
    # Stamped with the time the state describes, not the time it is sent, as PX4 does: its
    # streams copy the uORB sample's own timestamp (mavlink/streams/
    # GIMBAL_DEVICE_ATTITUDE_STATUS.hpp: `time_boot_ms = ....timestamp / 1000`). A loaded
    # machine delays the send, and the bridge derives the gimbal's rates from successive stamps.
    t = int((s["stepped_at"] - start) * 1000)
    (n, e, d), (vn, ve, vd) = s["pos"], s["vel"]
    lat, lon = (int(v * 1e7) for v in latlon())
    home = (int(HOME[0] * 1e7), int(HOME[1] * 1e7), int(HOME[2] * 1000))
    if msg_id == 30:  # tilt from the commanded acceleration, in the body frame
        cy, sy, (an, ae, _) = math.cos(s["yaw"]), math.sin(s["yaw"]), s["acc"]
        roll, pitch = math.atan2(-sy * an + cy * ae, 9.81), -math.atan2(cy * an + sy * ae, 9.81)
        link.mav.attitude_send(t, roll, pitch, s["yaw"], 0, 0, s["yawspeed"])
    elif msg_id == 32:
        link.mav.local_position_ned_send(t, n, e, d, vn, ve, vd)
    elif msg_id == 33:
        hdg = int(math.degrees(s["yaw"]) * 100) % 36000
        link.mav.global_position_int_send(t, lat, lon, int((HOME[2] - d) * 1000), int(-d * 1000),
                                          int(vn * 100), int(ve * 100), int(vd * 100), hdg)
    elif msg_id == 285:
        q = quaternion(0.0, *s["gimbal"])
        link.mav.gimbal_device_attitude_status_send(0, 0, t, 30, q, 0, 0, 0, 0, 0, 0, 0)
    elif msg_id == 281:
        link.mav.gimbal_manager_status_send(t, 30, 1, *s["primary"], 0, 0)
    elif msg_id == 1:
        sensors = 0x3FFF  # gyro, accelerometer, magnetometer, barometer, GPS, ...: all healthy
        link.mav.sys_status_send(sensors, sensors, sensors, 250, 16200, 900, 80, 0, 0, 0, 0, 0, 0)
    elif msg_id == 24:
        link.mav.gps_raw_int_send(t * 1000, 3, lat, lon, int((HOME[2] - d) * 1000), 70, 100,
                                  int(math.hypot(vn, ve) * 100), 0, 12)
    elif msg_id == 147:
        link.mav.battery_status_send(0, 0, 1, 32767, [16200] + [65535] * 9, 900, 300, -1, 80)
    elif msg_id == 245:
        link.mav.extended_sys_state_send(0, 2 if s["armed"] else 1)  # IN_AIR, ON_GROUND
    elif msg_id == 242:
        link.mav.home_position_send(*home, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, t * 1000)
    elif msg_id == 49:
        link.mav.gps_global_origin_send(*home, t * 1000)
    elif msg_id == 148:  # mavlink_main.cpp Mavlink::send_autopilot_capabilities
        caps = 0xE8FF  # MISSION_FLOAT ... SET_POSITION_TARGET_LOCAL_NED, FLIGHT_TERMINATION,
        version = 1 << 24 | 15 << 16 | 4 << 8 | 255  # MAVLINK2, FENCE, RALLY; v1.15.4 official
        link.mav.autopilot_version_send(caps, version, version, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                        0, 0, 1)


def heartbeat():
    main, sub = nav()
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
    if s["armed"]:
        base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
    if main == 4:
        base |= mav.MAV_MODE_FLAG_AUTO_ENABLED | mav.MAV_MODE_FLAG_GUIDED_ENABLED
    elif main in STICK_MODES:
        base |= mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    state = mav.MAV_STATE_STANDBY if s["aligned"] else mav.MAV_STATE_UNINIT
    if s["armed"]:
        state = mav.MAV_STATE_CRITICAL if s["failsafe"] else mav.MAV_STATE_ACTIVE
    link.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base,
                            main << 16 | sub << 24, state)


def offboard_available(now):
    gap = 0.5 if args.offboard_warmup_s > 0 else OF_LOSS_T
    return (s["last_sp"] is not None and now - s["last_sp"] < gap
            and now - s["streak"] >= args.offboard_warmup_s)


def set_mode(m, now):
    """Commander::handle_command VEHICLE_CMD_DO_SET_MODE, then UserModeIntention::change."""
    base, main, sub = int(m.param1), int(m.param2), int(m.param3)
    if not base & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:  # the base mode's flags alone
        manual = (3, 0) if base & mav.MAV_MODE_FLAG_GUIDED_ENABLED else (
            (7, 0) if base & mav.MAV_MODE_FLAG_STABILIZE_ENABLED else (1, 0))
        wanted = (4, 4) if base & mav.MAV_MODE_FLAG_AUTO_ENABLED else (
            manual if base & mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED else None)
    elif main == 4:
        wanted = (4, sub or 4)  # sub mode 0 is MISSION
    else:
        wanted = (main, 2 if (main, sub) == (3, 2) else 0) if 1 <= main <= 7 else None
    if wanted is None:
        result = mav.MAV_RESULT_ACCEPTED  # nothing asked, nothing changed
    elif wanted[0] == 4 and wanted[1] not in AUTO_KNOWN:
        result = mav.MAV_RESULT_TEMPORARILY_REJECTED
        statustext("Unsupported auto mode\t")
    elif not s["armed"]:
        result, s["intent"] = mav.MAV_RESULT_ACCEPTED, wanted  # always allowed while disarmed
    else:
        can_run = ((wanted[0] == 4 and wanted[1] in AUTO_CAN_RUN)
                   or (wanted == OFFBOARD and offboard_available(now)))
        result = mav.MAV_RESULT_ACCEPTED if can_run else mav.MAV_RESULT_TEMPORARILY_REJECTED
        if can_run:
            s["intent"], s["failsafe"] = wanted, False
    summary["mode_requests"].append([t_s(), main, sub, result])
    if wanted == OFFBOARD:
        summary["offboard_requests"].append([t_s(), result])
    ack(m, result)


def setpoint(m, now):
    """MavlinkReceiver::handle_message_set_position_target_local_ned."""
    if m.target_system not in (0, 1) or m.target_component not in (0, 1):
        return

    def ignored(bits):
        return bool(m.type_mask & bits)

    body = m.coordinate_frame == mav.MAV_FRAME_BODY_NED
    if m.coordinate_frame == mav.MAV_FRAME_LOCAL_NED:
        pos = [nan if ignored(b) else v for b, v in ((1, m.x), (2, m.y), (4, m.z))]
        vel = [nan if ignored(b) else v for b, v in ((8, m.vx), (16, m.vy), (32, m.vz))]
    elif body:
        pos, vel, c, sn = [nan] * 3, [nan] * 3, math.cos(s["yaw"]), math.sin(s["yaw"])
        if not ignored(8 | 16 | 32):
            vel = [c * m.vx - sn * m.vy, sn * m.vx + c * m.vy, m.vz]
    else:
        summary["setpoints_rejected"] += 1
        frame = m.coordinate_frame
        return statustext(f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {frame} unsupported\t")
    has_acc = not ignored(448) if body else (m.type_mask & 448) != 448  # AX | AY | AZ ignore
    if has_acc and ignored(512):  # FORCE_SET
        summary["setpoints_rejected"] += 1
        return statustext("SET_POSITION_TARGET_LOCAL_NED force not supported\t")
    if not (any(map(math.isfinite, pos + vel)) or has_acc):
        summary["setpoints_rejected"] += 1
        return statustext("SET_POSITION_TARGET_LOCAL_NED invalid\t")
    if s["last_sp"] is None:
        s["streak"], summary["setpoint_first_s"] = now, t_s()
    else:
        gap = now - s["last_sp"]
        summary["setpoint_max_gap_s"] = max(summary["setpoint_max_gap_s"], round(gap, 3))
        if gap >= 0.5:
            s["streak"] = now
    s["last_sp"], summary["setpoint_last_s"] = now, t_s()
    summary["setpoints"] += 1
    if nav() == OFFBOARD:  # trajectory_setpoint is published in OFFBOARD only
        s["sp"] = (pos, vel, nan if ignored(1024) else m.yaw,
                   nan if ignored(2048) else m.yaw_rate)


def gimbal_set(flags, pitch, yaw, pitch_rate, yaw_rate):
    """InputMavlinkGimbalV2::_set_control_data_from_set_attitude, as OutputBase applies it."""
    if flags & 1:  # RETRACT: not implemented
        return
    if flags & 2:  # NEUTRAL
        s["gimbal"], s["gimbal_rates"] = [0.0, 0.0], [nan, nan]
    elif finite(pitch, yaw):  # the angles are written every cycle: rates add nothing
        s["gimbal"], s["gimbal_rates"] = [wrap_pi(pitch), wrap_pi(yaw)], [nan, nan]
    else:
        s["gimbal_rates"] = [pitch_rate, yaw_rate]


def command(m, now):
    cmd, sender = m.command, (m.get_srcSystem(), m.get_srcComponent())
    if sender == (1, 1):
        return  # "ignoring CMD with same SYS/COMP"
    if m.target_system != 1 or m.target_component not in (0, 1):
        summary["failed_target"].append(cmd)
        return ack(m, mav.MAV_RESULT_FAILED)
    if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
        msg_id, interval = int(round(m.param1)), m.param2
        result = mav.MAV_RESULT_ACCEPTED if msg_id in streams else mav.MAV_RESULT_FAILED
        if msg_id in streams:
            entry = streams[msg_id]
            entry[0] = None if interval < 0 else entry[1] if interval == 0 else interval / 1e6
            due[msg_id] = now
        summary["intervals"].append([msg_id, num(interval), result])
        ack(m, result)
    elif cmd == mav.MAV_CMD_REQUEST_MESSAGE:
        msg_id = int(round(m.param1))
        sent = msg_id in streams and (s["aligned"] or not streams[msg_id][2])
        if sent:
            send(msg_id)
        summary["requested"].append([msg_id, sent])
        ack(m, mav.MAV_RESULT_ACCEPTED if sent else mav.MAV_RESULT_DENIED)
    elif cmd == mav.MAV_CMD_DO_SET_MODE:
        set_mode(m, now)
    elif cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
        action, forced = int(round(m.param1)), int(round(m.param2)) == 21196
        if action not in (0, 1):
            return statustext(f"Unsupported ARM_DISARM param: {m.param1:.3f}\t")  # no answer
        result = mav.MAV_RESULT_ACCEPTED
        if action == 1 and not s["aligned"]:
            result = mav.MAV_RESULT_TEMPORARILY_REJECTED
        elif action == 0 and s["armed"] and not forced:
            result = mav.MAV_RESULT_TEMPORARILY_REJECTED
            statustext("Disarming denied: not landed\t")
        else:
            s["armed"] = action == 1
        summary["arming"].append([t_s(), action, result])
        ack(m, result)
    elif cmd == mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE:
        params = (m.param1, m.param2, m.param3, m.param4, m.param7)
        summary["gimbal_configure"].append([num(p) for p in params])
        primary = []
        for value, current, own in zip((m.param1, m.param2), s["primary"], sender):
            v = int(round(value))
            primary.append(v if 0 <= v <= 255 else 1 if v == -2
                           else 0 if v == -3 and current == own else current)
        s["primary"], summary["gimbal_primary"] = tuple(primary), primary
        ack(m, mav.MAV_RESULT_ACCEPTED)
    elif cmd == mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW:
        if sender != s["primary"]:
            summary["pitchyaw_denied"] += 1
            return ack(m, mav.MAV_RESULT_DENIED)
        scale = 1.0 if args.unconverted_rates else math.pi / 180
        gimbal_set(int(m.param5), math.radians(m.param1), math.radians(m.param2),
                   m.param3 * scale, m.param4 * scale)
        summary["pitchyaw_accepted"] += 1
        summary["last_rates_dps"] = [num(m.param3), num(m.param4)]
        summary["last_pitchyaw_flags"] = int(m.param5)
        ack(m, mav.MAV_RESULT_ACCEPTED)
    elif cmd == mav.MAV_CMD_DO_GRIPPER:
        gripper(m, now, sender)
    else:
        summary["unsupported"].append(cmd)
        ack(m, mav.MAV_RESULT_UNSUPPORTED)


def gripper(m, now, sender):
    """PayloadDeliverer::handle_vehicle_command; GRIPPER_ACTION_RELEASE 0, GRAB 1."""
    action, job = int(round(m.param2)), s["gripper_job"]
    summary["gripper_attempts"] += 1
    if job is not None and action == job[0]:
        summary["gripper_retry_in_progress"] = True
        result = mav.MAV_RESULT_TEMPORARILY_REJECTED
    else:
        if job is not None:
            ack(m, 6, to=job[2])  # MAV_RESULT_CANCELLED, which this pymavlink lacks
            s["gripper_job"] = None
        if s["gripper"] == ("released" if action == 0 else "grabbed"):
            result = mav.MAV_RESULT_ACCEPTED
        elif action not in (0, 1):
            result = mav.MAV_RESULT_DENIED
        else:
            result = mav.MAV_RESULT_IN_PROGRESS
            s["gripper_job"], s["gripper"] = [action, now + args.gripper_s, sender], "moving"
    summary["gripper_results"].append([t_s(), action, result])
    ack(m, result, 255 if result == mav.MAV_RESULT_IN_PROGRESS else 0)


def handle(m, now):
    kind = m.get_type()
    if kind == "COMMAND_LONG":
        command(m, now)
    elif kind == "COMMAND_INT":  # handle_message_command_int: x, y in 1e-7 degrees, z
        m.param5, m.param6, m.param7 = m.x / 1e7, m.y / 1e7, m.z
        command(m, now)
    elif kind == "SET_POSITION_TARGET_LOCAL_NED":
        setpoint(m, now)
    elif kind == "GIMBAL_MANAGER_SET_ATTITUDE":  # InputMavlinkGimbalV2::_process_set_attitude
        if (m.get_srcSystem(), m.get_srcComponent()) != s["primary"]:
            summary["set_attitude_ignored"] += 1
            return
        (w, x, y, z), pitch, yaw = m.q, nan, nan
        if finite(*m.q):
            pitch = math.asin(clamp(2 * (w * y - z * x), -1.0, 1.0))
            yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        gimbal_set(m.flags, pitch, yaw, m.angular_velocity_y, m.angular_velocity_z)
        summary["set_attitude_accepted"] += 1
    elif kind == "GIMBAL_MANAGER_SET_PITCHYAW":
        summary["ignored_287"] += 1  # nothing in v1.15.4 receives it


def fly(now, dt):
    """The offboard failsafe, then the point mass: velocity follows its target with lag TAU."""
    if s["intent"] == OFFBOARD and s["armed"]:
        silent = now - s["last_sp"] if s["last_sp"] is not None else math.inf
        if not s["failsafe"] and silent > FAILSAFE_AFTER:
            s["failsafe"] = summary["failsafe"] = True
            summary["failsafe_at_s"] = summary["failsafe_at_s"] or t_s()
            statustext("Failsafe activated\t")
        elif s["failsafe"] and silent < OF_LOSS_T:  # the fallback clears: OFFBOARD again
            s["failsafe"] = False
            summary["failsafe_recoveries"] += 1
    if nav() != s["nav"]:  # a new mode holds where it starts
        s["nav"], s["hold"] = nav(), list(s["pos"])
        if nav() != OFFBOARD:
            s["sp"] = None
    target = [s["hold"][i] - s["pos"][i] for i in range(3)]  # MPC_XY_P, MPC_Z_P about 1
    yawspeed = 0.0
    if nav() == OFFBOARD:
        summary["offboard_s"] += dt
        if s["sp"] is not None:  # PositionControl: velocity feed-forward + P * position error
            pos, vel, yaw, yaw_rate = s["sp"]
            target = [(vel[i] if math.isfinite(vel[i]) else 0.0)
                      + (pos[i] - s["pos"][i] if math.isfinite(pos[i]) else 0.0)
                      for i in range(3)]
            if math.isfinite(yaw):  # MC_YAW_P 2.8, MPC_YAWRAUTO_MAX 45 deg/s
                yawspeed = clamp(2.8 * wrap_pi(yaw - s["yaw"]), -0.8, 0.8)
            elif math.isfinite(yaw_rate):
                yawspeed = yaw_rate
    horizontal = math.hypot(target[0], target[1])
    if horizontal > 12.0:  # MPC_XY_VEL_MAX
        target[:2] = [v * 12.0 / horizontal for v in target[:2]]
    target[2] = clamp(target[2], -3.0, 1.5)  # MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN
    s["acc"] = [(target[i] - s["vel"][i]) / TAU for i in range(3)]
    for i in range(3):
        s["vel"][i] += s["acc"][i] * dt
        s["pos"][i] += s["vel"][i] * dt
    s["yawspeed"], s["yaw"] = yawspeed, wrap_pi(s["yaw"] + yawspeed * dt)


def step(now, dt):
    s["stepped_at"] = now
    if not s["aligned"] and now - start >= args.align_s:
        s["aligned"], s["armed"], s["intent"] = True, True, LOITER  # took off, now loitering
    if s["aligned"]:
        fly(now, dt)
    for i in range(2):
        if math.isfinite(s["gimbal_rates"][i]):
            s["gimbal"][i] = wrap_pi(s["gimbal"][i] + s["gimbal_rates"][i] * dt)
    job = s["gripper_job"]
    if job is not None and now >= job[1]:  # Gripper::update: timed out, so done
        s["gripper"], s["gripper_job"] = "released" if job[0] == 0 else "grabbed", None
        link.mav.command_ack_send(mav.MAV_CMD_DO_GRIPPER, mav.MAV_RESULT_ACCEPTED, 0, 0, *job[2])
        summary["gripper_results"].append([t_s(), job[0], mav.MAV_RESULT_ACCEPTED])


stdin_closed = threading.Event()
if stat.S_ISFIFO(os.fstat(0).st_mode) or stat.S_ISSOCK(os.fstat(0).st_mode):
    threading.Thread(target=lambda: (sys.stdin.read(), stdin_closed.set()), daemon=True).start()

next_beat, last = 0.0, time.time()
while time.time() - start < args.duration_s and not stdin_closed.is_set():
    now = time.time()
    step(now, now - last)
    last = now
    if now >= next_beat:
        heartbeat()
        next_beat = now + 1.0
    for msg_id, (interval, _, needs_ekf) in streams.items():
        if interval is not None and now >= due[msg_id] and (s["aligned"] or not needs_ekf):
            send(msg_id)
            due[msg_id] = max(due[msg_id] + interval, now)
    m = link.recv_match(blocking=True, timeout=0.005)
    while m is not None:
        handle(m, time.time())
        m = link.recv_match(blocking=False)

summary["gimbal_deg"] = [round(math.degrees(a), 2) for a in s["gimbal"]]
summary["final_mode"] = list(nav())
summary["final_ned"] = [round(v, 2) for v in s["pos"]]
summary["offboard_s"] = round(summary["offboard_s"], 2)
print(json.dumps(summary), flush=True)
