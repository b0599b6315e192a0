#!/usr/bin/env python3
"""Interoperability of `mavid fly` with pymavlink (an independent MAVLink implementation).

1. Flies a short 3-axis multisine with the mavid binary (MAVID_BIN, default
   target/release/mavid) against fly_pymavlink_vehicle.py (a pymavlink vehicle) over loopback
   UDP at 5x speed; the flight must complete.
2. Reads the recorded run.tlog with pymavlink and checks it against run.json: every ATTITUDE
   from the vehicle and every SET_ATTITUDE_TARGET mavid sent is in it, from the right ids
   (vehicle 1/1, mavid 255/190), timestamps never go backwards, and the vehicle's own count of
   setpoints received equals mavid's count of setpoints sent.
3. Reads dataset.csv with numpy: the documented header, the row count of run.json, and roll
   explained by the vehicle's own first-order model driven by roll_cmd (VAF > 90 %).
4. kill -9 mid-flight: starts another flight, kills mavid with SIGKILL halfway, and checks that
   pymavlink still reads every whole record of the cut run.tlog (at most the last one torn).

Exit 0 on pass, 1 on failure.
"""
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
MAVID = os.environ.get("MAVID_BIN", os.path.join(ROOT, "target", "release", "mavid"))
VEHICLE = os.path.join(HERE, "fly_pymavlink_vehicle.py")
PLAN = os.path.join(ROOT, "excitation", "plans", "attitude-multisine.toml")
SPEED = 5

failures = []


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what)
    if not cond:
        failures.append(what)


def free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def start_vehicle(port, duration=30):
    return subprocess.Popen([sys.executable, VEHICLE, "--connect", f"udpout:127.0.0.1:{port}",
                             "--speed", str(SPEED), "--duration", str(duration)],
                            stdout=subprocess.PIPE, text=True)


def mavid_fly(port, logdir, excite_s):
    return subprocess.Popen([MAVID, "fly", "--plan", PLAN, "--connect", f"udpin:127.0.0.1:{port}",
                             "--time-scale", str(SPEED), "--excite-s", str(excite_s),
                             "--log-dir", logdir, "--no-identify", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def read_tlog(path):
    from pymavlink import mavutil
    m = mavutil.mavlink_connection(path, dialect="ardupilotmega")
    msgs = []
    while True:
        msg = m.recv_match()
        if msg is None:
            break
        msgs.append(msg)
    return msgs


def main():
    if not os.path.exists(MAVID):
        print(f"FAIL mavid binary not found at {MAVID} (build it or set MAVID_BIN)")
        return 1
    try:
        import numpy as np
        import pymavlink  # noqa: F401
    except ImportError as e:
        print(f"FAIL needs pymavlink and numpy ({e}); run scripts/setup-python")
        return 1
    logdir = tempfile.mkdtemp(prefix="mavid-fly-interop-")

    # 1. A whole flight.
    port = free_port()
    veh = start_vehicle(port)
    fly = mavid_fly(port, logdir, 20)
    out, err = fly.communicate(timeout=120)
    vout, _ = veh.communicate(timeout=60)
    check(fly.returncode == 0, f"mavid fly completed against the pymavlink vehicle (rc {fly.returncode}) {err.strip()[-300:]}")
    if fly.returncode != 0:
        return 1
    result = json.loads(out)
    run_dir = result["flight"]["run_dir"]
    run = json.load(open(os.path.join(run_dir, "run.json")))
    seen = json.loads(vout.strip().splitlines()[-1])
    check(run["outcome"] == "completed", "run.json outcome is completed")

    # 2. pymavlink reads the tlog.
    msgs = read_tlog(os.path.join(run_dir, "run.tlog"))
    att = [m for m in msgs if m.get_type() == "ATTITUDE"]
    sp = [m for m in msgs if m.get_type() == "SET_ATTITUDE_TARGET"]
    gcs_hb = [m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 255]
    check(len(att) == run["telemetry"]["attitude_samples"],
          f"tlog ATTITUDE count {len(att)} == run.json telemetry.attitude_samples {run['telemetry']['attitude_samples']}")
    check(len(sp) == run["stream"]["sent"], f"tlog SET_ATTITUDE_TARGET count {len(sp)} == run.json stream.sent {run['stream']['sent']}")
    check(seen["setpoints"] == run["stream"]["sent"], f"vehicle received {seen['setpoints']} setpoints == {run['stream']['sent']} sent")
    check(all(m.get_srcSystem() == 255 and m.get_srcComponent() == 190 for m in sp), "every setpoint is from 255/190")
    check(all(m.get_srcSystem() == 1 and m.get_srcComponent() == 1 for m in att), "every ATTITUDE is from 1/1")
    check(all(m.target_system == 1 for m in sp), "every setpoint targets system 1")
    check(len(gcs_hb) >= 2, f"mavid heartbeats recorded ({len(gcs_hb)})")
    stamps = [m._timestamp for m in msgs]
    check(all(b >= a for a, b in zip(stamps, stamps[1:])), "tlog timestamps never go backwards")
    check(abs(stamps[0] - time.time()) < 600, "tlog timestamps are UNIX time")
    ln = run["link"]
    total = (ln["frames_received"] + ln["frames_sent"] + ln["other_systems_ignored"]
             + ln["before_target_ignored"] + ln["unknown_messages"])
    check(len(msgs) == total, f"tlog holds {len(msgs)} frames == frames received + sent (+ ignored, unknown) = {total}")

    # 3. dataset.csv.
    path = os.path.join(run_dir, "dataset.csv")
    header = open(path).readline().strip().split(",")
    data = np.genfromtxt(path, delimiter=",", skip_header=1)
    expected = ["t", "t_boot", "t_gcs", "phase", "roll_cmd", "pitch_cmd", "yaw_cmd", "thrust_cmd",
                "roll_target", "pitch_target", "yaw_target", "roll", "pitch", "yaw",
                "rollspeed", "pitchspeed", "yawspeed"]
    check(header == expected, f"dataset.csv header {header}")
    check(data.shape[0] == run["dataset"]["rows"], f"dataset.csv rows {data.shape[0]} == run.json {run['dataset']['rows']}")
    dt = np.diff(data[:, 0])
    check(np.allclose(dt, 0.02, atol=1e-6), "t is a uniform 0.02 s grid")
    u, y = data[:, header.index("roll_cmd")], data[:, header.index("roll")]
    yhat = np.empty_like(y)
    yhat[0] = y[0]
    for k in range(1, len(y)):
        yhat[k] = yhat[k - 1] + 0.02 / 0.12 * (u[k - 1] - yhat[k - 1])
    vaf = 100 * (1 - np.var(y - yhat) / np.var(y))
    check(vaf > 90, f"roll explained by the vehicle's first-order model of roll_cmd: VAF {vaf:.1f} %")
    yaw = data[:, header.index("yaw")]
    check(np.max(np.abs(np.diff(yaw))) < 0.5, "yaw is unwrapped (vehicle started at yaw 2.9 rad)")

    # 4. kill -9 mid-flight.
    port = free_port()
    veh = start_vehicle(port, duration=20)
    before = set(os.listdir(logdir))
    fly = mavid_fly(port, logdir, 40)
    time.sleep(3.0)
    fly.send_signal(signal.SIGKILL)
    fly.wait()
    veh.kill()
    veh.wait()
    new = [d for d in os.listdir(logdir) if d not in before]
    check(len(new) == 1, "the killed flight has its own run folder")
    if new:
        tl = os.path.join(logdir, new[0], "run.tlog")
        raw = open(tl, "rb").read()
        msgs = read_tlog(tl)
        n_att = sum(1 for m in msgs if m.get_type() == "ATTITUDE")
        n_sp = sum(1 for m in msgs if m.get_type() == "SET_ATTITUDE_TARGET")
        # Walk the records ourselves: 8-byte time + one frame each.
        pos, records = 0, 0
        while pos + 8 + 2 <= len(raw):
            stx, ln = raw[pos + 8], raw[pos + 9]
            size = (12 + ln + (13 if stx == 0xFD and raw[pos + 10] & 1 else 0)) if stx == 0xFD else 8 + ln
            if pos + 8 + size > len(raw):
                break
            pos += 8 + size
            records += 1
        check(len(raw) - pos < 8 + 280, f"cut tlog: {records} whole records, {len(raw) - pos} trailing bytes")
        check(len(msgs) >= records - 1 and n_att > 50 and n_sp > 50,
              f"pymavlink reads the cut tlog: {len(msgs)} messages ({n_att} ATTITUDE, {n_sp} setpoints)")
        runj = json.load(open(os.path.join(logdir, new[0], "run.json")))
        check(runj.get("outcome") == "in_progress", "run.json of the killed flight says in_progress")

    if failures:
        print(f"{len(failures)} check(s) failed")
        return 1
    print("all fly interoperability checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
