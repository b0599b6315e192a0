#!/usr/bin/env python3
"""A small independent MAVLink vehicle written with pymavlink, for interoperability checks of
`mavid fly` (not a check itself: scripts/checks/fly_pymavlink_interop.py runs it).

It behaves like an ArduCopter in GUIDED_NOGPS as far as mavid cares:
- HEARTBEAT at 1 Hz (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA, custom mode, armed flag);
- COMMAND_LONG answered with COMMAND_ACK: SET_MESSAGE_INTERVAL (ATTITUDE, ATTITUDE_TARGET),
  DO_SET_MODE (param2 = custom mode), COMPONENT_ARM_DISARM; anything else UNSUPPORTED;
- SET_ATTITUDE_TARGET used only in GUIDED (4) / GUIDED_NOGPS (20); after 3 s without one the
  target levels (GUID_TIMEOUT);
- a first-order attitude model: d(angle)/dt = (target - angle) / tau (tau 0.12 s roll/pitch,
  0.25 s yaw), stepped at 500 Hz of vehicle time; streams ATTITUDE and ATTITUDE_TARGET at the
  requested rate (default 50 Hz) stamped with its own time_boot_ms;
- --speed K runs vehicle time K times faster than the wall clock;
- --mode-change-at T switches to LOITER at vehicle time T (a simulated pilot takeover) and
  sends a HEARTBEAT at once;
- --signing-key-hex K signs what it sends and accepts only frames signed with K;
- --silence-at T stops sending anything at vehicle time T (a link cut);
- --heartbeat-stop-at T stops only its HEARTBEAT at vehicle time T (ATTITUDE goes on);
- --connect takes any pymavlink address: udpout:HOST:PORT, tcpin:HOST:PORT (a TCP server, as
  SITL's port 5760), or a serial device (a pty) with --baud.

Prints one JSON line with what it saw when it exits (after --duration wall seconds, or
--exit-when-idle seconds after the ground station went quiet).
"""
import argparse
import json
import math
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

GUIDED_MODES = (4, 20)


def wrap(a):
    return math.atan2(math.sin(a), math.cos(a))


def quat_to_euler(q):
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def euler_to_quat(r, p, y):
    cr, sr = math.cos(r / 2), math.sin(r / 2)
    cp, sp = math.cos(p / 2), math.sin(p / 2)
    cy, sy = math.cos(y / 2), math.sin(y / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def main():
    if len(sys.argv) == 1:
        print("fly_pymavlink_vehicle.py is the helper vehicle of fly_pymavlink_interop.py; "
              "nothing to check on its own (run it with --connect ADDRESS)")
        return 0
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True,
                    help="pymavlink address, e.g. udpout:127.0.0.1:14550, tcpin:127.0.0.1:5760, /dev/pts/3")
    ap.add_argument("--baud", type=int, default=57600, help="baud rate of a serial --connect")
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--duration", type=float, default=60.0, help="wall seconds before exiting")
    ap.add_argument("--mode", type=int, default=20, help="custom mode at start (20 GUIDED_NOGPS)")
    ap.add_argument("--disarmed", action="store_true")
    ap.add_argument("--mode-change-at", type=float, default=None)
    ap.add_argument("--silence-at", type=float, default=None)
    ap.add_argument("--heartbeat-stop-at", type=float, default=None)
    ap.add_argument("--rate", type=float, default=50.0, help="default ATTITUDE rate, Hz")
    ap.add_argument("--exit-when-idle", type=float, default=2.5,
                    help="exit after this many wall seconds without GCS traffic, once some was seen (0: never)")
    ap.add_argument("--signing-key-hex", default=None, help="MAVLink 2 signing key (64 hex digits)")
    ap.add_argument("--yaw0", type=float, default=2.9, help="initial yaw, rad (near +pi tests unwrapping)")
    a = ap.parse_args()

    m = mavutil.mavlink_connection(a.connect, baud=a.baud, source_system=1, source_component=1)
    mav = m.mav
    if a.signing_key_hex:
        m.setup_signing(bytes.fromhex(a.signing_key_hex), sign_outgoing=True)
    state = {"roll": 0.0, "pitch": 0.0, "yaw": a.yaw0, "p": 0.0, "q": 0.0, "r": 0.0}
    target = {"roll": 0.0, "pitch": 0.0, "yaw": a.yaw0, "thrust": 0.5}
    mode = a.mode
    armed = not a.disarmed
    intervals = {30: 1.0 / a.rate, 83: 1.0 / a.rate}
    next_send = {30: 0.0, 83: 0.0}
    seen = {"setpoints": 0, "setpoints_ignored": 0, "commands": 0, "gcs_heartbeats": 0,
            "other": 0, "gcs_sysid": None, "gcs_compid": None}
    taus = {"roll": 0.12, "pitch": 0.12, "yaw": 0.25}

    wall0 = time.monotonic()
    t_v = 0.0  # vehicle time, s
    last_wall = wall0
    last_sp = -1e9
    next_hb = 0.0
    dt = 0.002
    silent = False
    last_gcs = None
    while time.monotonic() - wall0 < a.duration:
        if a.exit_when_idle > 0 and last_gcs is not None and time.monotonic() - last_gcs > a.exit_when_idle:
            break
        now = time.monotonic()
        t_target = t_v + (now - last_wall) * a.speed
        last_wall = now
        while t_v + dt <= t_target:
            t_v += dt
            for ax, rate_key in (("roll", "p"), ("pitch", "q"), ("yaw", "r")):
                err = target[ax] - state[ax]
                if ax == "yaw":
                    err = wrap(err)
                rate = err / taus[ax]
                state[rate_key] = rate
                state[ax] += rate * dt
            state["yaw"] = wrap(state["yaw"])
        if a.mode_change_at is not None and t_v >= a.mode_change_at and mode in GUIDED_MODES:
            mode = 5  # LOITER: the pilot took over; announce it at once
            next_hb = t_v
        if a.silence_at is not None and t_v >= a.silence_at:
            silent = True
        if mode in GUIDED_MODES and t_v - last_sp > 3.0:
            target.update(roll=0.0, pitch=0.0)
        boot_ms = int(t_v * 1000) & 0xFFFFFFFF
        if not silent:
            heartbeats_on = a.heartbeat_stop_at is None or t_v < a.heartbeat_stop_at
            if heartbeats_on and t_v >= next_hb:
                next_hb = t_v + 1.0
                base = mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavutil.mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
                if armed:
                    base |= mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
                mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_QUADROTOR,
                                   mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode,
                                   mavutil.mavlink.MAV_STATE_ACTIVE)
            if intervals[30] > 0 and t_v >= next_send[30]:
                next_send[30] = max(next_send[30] + intervals[30], t_v)
                mav.attitude_send(boot_ms, state["roll"], state["pitch"], state["yaw"],
                                  state["p"], state["q"], state["r"])
            if intervals[83] > 0 and t_v >= next_send[83]:
                next_send[83] = max(next_send[83] + intervals[83], t_v)
                q = euler_to_quat(target["roll"], target["pitch"], target["yaw"])
                mav.attitude_target_send(boot_ms, 7, q, 0, 0, 0, target["thrust"])
        # Receive everything pending.
        while True:
            msg = m.recv_match(blocking=False)
            if msg is None:
                break
            t = msg.get_type()
            if msg.get_srcSystem() == 255:
                last_gcs = time.monotonic()
            if t == "HEARTBEAT" and msg.get_srcSystem() == 255:
                seen["gcs_heartbeats"] += 1
                seen["gcs_sysid"] = msg.get_srcSystem()
                seen["gcs_compid"] = msg.get_srcComponent()
            elif t == "SET_ATTITUDE_TARGET":
                if msg.target_system != 1 or silent:
                    seen["other"] += 1
                    continue
                if mode in GUIDED_MODES:
                    seen["setpoints"] += 1
                    r, p, y = quat_to_euler(msg.q)
                    target.update(roll=r, pitch=p, yaw=y, thrust=msg.thrust)
                    last_sp = t_v
                else:
                    seen["setpoints_ignored"] += 1
            elif t == "COMMAND_LONG":
                if silent:
                    continue
                seen["commands"] += 1
                res = mavutil.mavlink.MAV_RESULT_ACCEPTED
                if msg.command == mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                    mid = int(msg.param1)
                    if mid in intervals:
                        iv = msg.param2
                        intervals[mid] = (1.0 / a.rate) if iv == 0 else (-1 if iv < 0 else iv / 1e6)
                    else:
                        res = mavutil.mavlink.MAV_RESULT_UNSUPPORTED
                elif msg.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE:
                    mode = int(msg.param2)
                elif msg.command == mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                    armed = msg.param1 > 0.5
                else:
                    res = mavutil.mavlink.MAV_RESULT_UNSUPPORTED
                mav.command_ack_send(msg.command, res)
        time.sleep(0.0005)
    seen["vehicle_time_s"] = t_v
    seen["final_mode"] = mode
    print(json.dumps(seen), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
