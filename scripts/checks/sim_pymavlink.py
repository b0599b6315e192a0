#!/usr/bin/env python3
"""Interoperability check of `mavid sim` with pymavlink as an independent ground station.

Starts `$MAVID_BIN sim --speed K --out 127.0.0.1:<port>` itself (MAVID_BIN defaults to
target/release/mavid) and, over real UDP on loopback:

1. ArduPilot personality: sees the HEARTBEAT (ArduPilot, STABILIZE), raises ATTITUDE to 50 Hz,
   sets GUIDED_NOGPS (20), arms, streams SET_ATTITUDE_TARGET (roll 15 deg, thrust 0.5) and sees
   ATTITUDE follow; stops streaming and sees the vehicle level after GUID_TIMEOUT (3 s).
2. Bad input: an unsupported command gets UNSUPPORTED, an interval for a message that cannot be
   streamed gets DENIED, an unknown mode gets FAILED, a command for another system gets no
   answer, garbage datagrams are survived (the vehicle keeps answering).
3. Signing (--signing-key): pymavlink verifies the vehicle's signed frames; unsigned and
   wrongly signed commands are dropped, signed ones answered.
4. PX4 personality: OFFBOARD without a setpoint stream gets TEMPORARILY_REJECTED; after arming,
   take-off and a > 2 Hz stream OFFBOARD is accepted and ATTITUDE follows a pitch setpoint; when
   the stream stops the vehicle falls back to hold (AUTO.LOITER) and levels.

Exit 0 when every check passes, 1 otherwise; prints each check. Without pymavlink it skips
(_skip.py: exit 0 and a line in $MAVID_SKIP_LOG, exit 1 under MAVID_REQUIRE_ALL=1).
"""

import math
import os
import socket
import subprocess
import sys
import time

from _skip import skip

try:
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2
except ImportError as e:  # pragma: no cover
    skip("sim_pymavlink.py", f"pymavlink not installed ({e}); run scripts/setup-python")

SPEED = 5.0
MAVID_BIN = os.environ.get("MAVID_BIN", "target/release/mavid")
FAILURES = []


def check(ok, what):
    print(("PASS " if ok else "FAIL ") + what)
    if not ok:
        FAILURES.append(what)
    return ok


def free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Vehicle:
    def __init__(self, autopilot, extra=()):
        self.port = free_port()
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{self.port}", source_system=255, source_component=190, dialect="ardupilotmega"
        )
        self.proc = subprocess.Popen(
            [MAVID_BIN, "sim", "--autopilot", autopilot, "--speed", str(SPEED),
             "--out", f"127.0.0.1:{self.port}", "--json", *extra],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        self.sim_time = 0.0

    def close(self):
        self.proc.terminate()
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.conn.close()
        return self.proc.returncode

    def alive(self):
        return self.proc.poll() is None

    def recv(self, types=None, timeout=1.0):
        m = self.conn.recv_match(type=types, blocking=True, timeout=timeout)
        if m is not None and hasattr(m, "time_boot_ms"):
            self.sim_time = m.time_boot_ms / 1000.0
        return m

    def heartbeat(self, timeout=10):
        end = time.time() + timeout
        while time.time() < end:
            m = self.recv("HEARTBEAT", timeout=1)
            if m is not None and m.get_srcSystem() == 1:
                return m
        return None

    def command(self, cmd, *params, target=1, timeout=1.5):
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(target, 1, cmd, 0, *p)
        end = time.time() + timeout
        while time.time() < end:
            m = self.recv("COMMAND_ACK", timeout=0.2)
            if m is not None and m.command == cmd:
                return m.result
        return None

    def setpoint(self, roll, pitch, yaw, thrust):
        cr, sr = math.cos(roll / 2), math.sin(roll / 2)
        cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
        cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
        q = [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
             cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
        self.conn.mav.set_attitude_target_send(0, 1, 1, 0b111, q, 0, 0, 0, thrust)

    def stream(self, roll, pitch, yaw, thrust, sim_seconds):
        """Setpoints at 20 Hz of simulated time; returns the last ATTITUDE."""
        end = self.sim_time + sim_seconds
        period = 0.05 / SPEED
        last, next_send = None, 0.0
        wall_end = time.time() + 3 * sim_seconds / SPEED + 2
        while self.sim_time < end and time.time() < wall_end:
            if time.time() >= next_send:
                self.setpoint(roll, pitch, yaw, thrust)
                next_send = time.time() + period
            m = self.recv("ATTITUDE", timeout=period)
            if m is not None:
                last = m
        return last

    def idle(self, sim_seconds):
        end = self.sim_time + sim_seconds
        last = None
        wall_end = time.time() + 3 * sim_seconds / SPEED + 2
        while self.sim_time < end and time.time() < wall_end:
            m = self.recv("ATTITUDE", timeout=0.5)
            if m is not None:
                last = m
        return last


ACK = mavutil.mavlink
DEG = math.pi / 180


def ardupilot_flow():
    v = Vehicle("ardupilot")
    try:
        hb = v.heartbeat()
        if not check(hb is not None, "ardupilot: HEARTBEAT from system 1"):
            return
        check(hb.autopilot == ACK.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 0,
              f"ardupilot: autopilot ArduPilot, STABILIZE (got autopilot {hb.autopilot}, mode {hb.custom_mode})")
        r = v.command(ACK.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 20000)
        check(r == ACK.MAV_RESULT_ACCEPTED, f"ardupilot: SET_MESSAGE_INTERVAL ATTITUDE 50 Hz accepted ({r})")
        r = v.command(ACK.MAV_CMD_DO_SET_MODE, 1, 20)
        check(r == ACK.MAV_RESULT_ACCEPTED, f"ardupilot: GUIDED_NOGPS accepted ({r})")
        r = v.command(ACK.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        check(r == ACK.MAV_RESULT_ACCEPTED, f"ardupilot: arm accepted ({r})")
        hb = v.heartbeat()
        check(hb is not None and hb.custom_mode == 20 and hb.base_mode & ACK.MAV_MODE_FLAG_SAFETY_ARMED,
              "ardupilot: HEARTBEAT shows GUIDED_NOGPS and armed")
        v.stream(0, 0, 0, 0.5, 3.0)  # auto take-off to hover
        # Rate check: ATTITUDE at 50 Hz of simulated time.
        t0, n = None, 0
        end = time.time() + 2.0 / SPEED + 1
        while time.time() < end:
            m = v.recv("ATTITUDE", timeout=0.5)
            if m is None:
                continue
            if t0 is None:
                t0 = m.time_boot_ms
            n += 1
            if m.time_boot_ms - t0 >= 2000:
                break
        rate = (n - 1) / 2.0
        check(40 <= rate <= 60, f"ardupilot: ATTITUDE at {rate:.1f} Hz of simulated time (asked 50)")
        a = v.stream(15 * DEG, 0, 0, 0.5, 1.5)
        check(a is not None and abs(a.roll - 15 * DEG) < 2 * DEG,
              f"ardupilot: ATTITUDE roll follows the 15 deg setpoint ({a.roll / DEG if a else None:.2f} deg)")
        mid = v.idle(2.0)
        check(mid is not None and mid.roll > 10 * DEG, "ardupilot: setpoint held before GUID_TIMEOUT")
        after = v.idle(2.5)
        check(after is not None and abs(after.roll) < 2 * DEG,
              f"ardupilot: level after GUID_TIMEOUT ({after.roll / DEG if after else None:.2f} deg)")
    finally:
        v.close()


def bad_input():
    v = Vehicle("ardupilot")
    try:
        if not check(v.heartbeat() is not None, "bad input: HEARTBEAT"):
            return
        r = v.command(ACK.MAV_CMD_DO_SET_SERVO, 1, 1500)
        check(r == ACK.MAV_RESULT_UNSUPPORTED, f"bad input: unsupported command -> UNSUPPORTED ({r})")
        r = v.command(ACK.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000)
        check(r == ACK.MAV_RESULT_DENIED, f"bad input: interval of an unknown message -> DENIED ({r})")
        r = v.command(ACK.MAV_CMD_DO_SET_MODE, 1, 77)
        check(r == ACK.MAV_RESULT_FAILED, f"bad input: unknown ArduCopter mode -> FAILED ({r})")
        r = v.command(ACK.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=42, timeout=1.0)
        check(r is None, f"bad input: command for system 42 is not answered ({r})")
        v.conn.write(b"\xfd\x09\x00\x00\x00garbage")
        v.conn.write(bytes(range(256)))
        # A MAVLink 1 frame with a broken CRC.
        v.conn.write(b"\xfe\x09\x00\xff\xbe\x00" + b"\x00" * 9 + b"\x00\x00")
        # Non-unit quaternion while in GUIDED_NOGPS: ignored, not fatal.
        v.command(ACK.MAV_CMD_DO_SET_MODE, 1, 20)
        v.conn.mav.set_attitude_target_send(0, 1, 1, 0b111, [0.9, 0.3, 0, 0], 0, 0, 0, 0.5)
        r = v.command(ACK.MAV_CMD_REQUEST_MESSAGE, 1)
        check(r == ACK.MAV_RESULT_ACCEPTED and v.alive(), "bad input: vehicle still alive and answering")
    finally:
        v.close()


def px4_flow():
    v = Vehicle("px4")
    try:
        hb = v.heartbeat()
        if not check(hb is not None, "px4: HEARTBEAT"):
            return
        check(hb.autopilot == ACK.MAV_AUTOPILOT_PX4, f"px4: autopilot PX4 ({hb.autopilot})")
        r = v.command(ACK.MAV_CMD_DO_SET_MODE, 1, 6)
        check(r == ACK.MAV_RESULT_TEMPORARILY_REJECTED,
              f"px4: OFFBOARD without a setpoint stream -> TEMPORARILY_REJECTED ({r})")
        v.command(ACK.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 20000)
        r = v.command(ACK.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        check(r == ACK.MAV_RESULT_ACCEPTED, f"px4: arm in hold accepted ({r})")
        r = v.command(ACK.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.5)
        check(r == ACK.MAV_RESULT_ACCEPTED, f"px4: take-off accepted ({r})")
        v.idle(3.0)
        hover = 0.4886  # Airframe::hover_thrust_setpoint() of quad-450 (docs/sim.md)
        v.stream(0, 0, 0, hover, 1.5)
        r = v.command(ACK.MAV_CMD_DO_SET_MODE, 1, 6)
        check(r == ACK.MAV_RESULT_ACCEPTED, f"px4: OFFBOARD with a 20 Hz stream accepted ({r})")
        a = v.stream(0, -10 * DEG, 0, hover + 0.01, 1.5)
        check(a is not None and abs(a.pitch + 10 * DEG) < 2 * DEG,
              f"px4: ATTITUDE pitch follows -10 deg ({a.pitch / DEG if a else None:.2f} deg)")
        v.idle(2.0)
        hb = v.heartbeat()
        hold = (4 << 16) | (3 << 24)
        check(hb is not None and hb.custom_mode == hold,
              f"px4: stream loss -> hold (custom_mode {hb.custom_mode if hb else None:#x})")
        a = v.idle(0.5)
        check(a is not None and abs(a.pitch) < 2 * DEG, "px4: level in hold")
    finally:
        v.close()


def signing_flow():
    import tempfile
    key = bytes(range(32))
    with tempfile.NamedTemporaryFile("w", suffix=".key", delete=False) as f:
        f.write(key.hex())
        key_path = f.name
    v = Vehicle("ardupilot", ["--signing-key", key_path])
    try:
        v.conn.setup_signing(key, sign_outgoing=False)
        hb = v.heartbeat()
        check(hb is not None, "signing: pymavlink verifies the vehicle's signed HEARTBEAT")
        check(hb is not None and hb.get_signed(), "signing: HEARTBEAT carries a signature")
        r = v.command(ACK.MAV_CMD_REQUEST_MESSAGE, 1, timeout=1.0)
        check(r is None, f"signing: unsigned command is dropped ({r})")
        v.conn.setup_signing(key, sign_outgoing=True)
        r = v.command(ACK.MAV_CMD_REQUEST_MESSAGE, 1)
        check(r == ACK.MAV_RESULT_ACCEPTED, f"signing: signed command accepted ({r})")
        v.conn.setup_signing(bytes(32), sign_outgoing=True)
        r = v.command(ACK.MAV_CMD_REQUEST_MESSAGE, 1, timeout=1.0)
        check(r is None, f"signing: command signed with another key is dropped ({r})")
    finally:
        v.close()
        os.unlink(key_path)


def main():
    if not os.path.exists(MAVID_BIN):
        print(f"FAIL: mavid binary not found at {MAVID_BIN} (set MAVID_BIN)")
        return 1
    print(f"sim_pymavlink: {MAVID_BIN}, speed {SPEED}x")
    for f in (ardupilot_flow, bad_input, px4_flow, signing_flow):
        try:
            f()
        except Exception as e:  # a crash of the check itself is a failure too
            check(False, f"{f.__name__} raised {e!r}")
    if FAILURES:
        print(f"sim_pymavlink: {len(FAILURES)} check(s) failed")
        return 1
    print("sim_pymavlink: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
