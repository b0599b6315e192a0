#!/usr/bin/env python3
"""`mavid fly` through MAVProxy (an independent router) over TCP, as with a real vehicle whose
link MAVProxy owns while other ground stations share it.

    mavid sim --tcp 127.0.0.1:P1  <-tcp-  mavproxy.py --master=tcp:127.0.0.1:P1 --out=tcpin:127.0.0.1:P2
                                                                  ^
                                          mavid fly --connect tcp:127.0.0.1:P2 --set-mode --arm --takeoff-alt 2

1. The flight (attitude-prbs, 6 s of excitation, simulator at 2x) must complete with the link
   budget not refused, no frame lost or corrupt, and run.json naming the tcp: connection.
2. The simulator's own count of setpoints it used must be close to mavid's count of setpoints
   sent (MAVProxy forwarded the stream).
3. pymavlink reads the recorded run.tlog: ATTITUDE from the vehicle (system 1) and
   SET_ATTITUDE_TARGET from mavid (255/190), as many as run.json counts (the tlog also holds
   the frames heard before the vehicle's first HEARTBEAT, which are not recorded).

Skips (scripts/checks/_skip.py) when MAVProxy is not installed (scripts/setup-python installs
it). Exit 0 on pass, 1 on failure.
"""
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
sys.path.insert(0, HERE)
from _skip import skip  # noqa: E402

MAVID = os.environ.get("MAVID_BIN", os.path.join(ROOT, "target", "release", "mavid"))
PLAN = os.path.join(ROOT, "excitation", "plans", "attitude-prbs.toml")
NAME = "fly_mavproxy_router"
SPEED = 2

failures = []


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what)
    if not cond:
        failures.append(what)


def free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def wait_listening(port, timeout):
    """Wait until something listens on TCP `port`, without connecting to it (a server that
    takes one client would take the probe): the port can no longer be bound."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return True
        finally:
            s.close()
        time.sleep(0.2)
    return False


def mavproxy_command():
    exe = shutil.which("mavproxy.py", path=os.path.dirname(sys.executable)) or shutil.which("mavproxy.py")
    if exe is None:
        return None
    return [sys.executable, exe]


def read_tlog(path):
    from pymavlink import mavutil
    m = mavutil.mavlink_connection(path, dialect="ardupilotmega")
    out = []
    while True:
        msg = m.recv_match()
        if msg is None:
            return out
        out.append(msg)


def fly(p2, logdir):
    return subprocess.run(
        [MAVID, "fly", "--plan", PLAN, "--connect", f"tcp:127.0.0.1:{p2}", "--set-mode", "--arm",
         "--takeoff-alt", "2", "--time-scale", str(SPEED), "--excite-s", "6", "--no-identify",
         "--json", "--log-dir", logdir, "--vehicle-timeout-s", "20"],
        capture_output=True, text=True, timeout=180)


def check_flight(out, sim_stats):
    check(out.returncode == 0, f"mavid fly through MAVProxy exits 0 (stderr: {out.stderr.strip()[-400:]})")
    try:
        report = json.loads(out.stdout)
    except ValueError:
        check(False, f"mavid fly --json prints JSON ({out.stdout[-300:]!r})")
        return None
    f = report["flight"]
    check(f["outcome"] == "completed", f"the flight completed ({f['outcome']}, {f['abort_reason']})")
    budget = f.get("link_budget") or {}
    check(budget.get("verdict") in ("ok", "warnings"), f"link budget {budget.get('verdict')}: {budget.get('problems')}")
    link = f["link"]
    check(link["packets_lost"] == 0 and link["crc_errors"] == 0,
          f"nothing lost or corrupt through MAVProxy ({link['packets_lost']} lost, {link['crc_errors']} CRC)")
    sent = f["stream"]["sent"]
    used = (sim_stats or {}).get("stack", {}).get("setpoints_accepted", 0)
    check(sent > 300 and used >= 0.95 * sent,
          f"the simulator used {used} of the {sent} setpoints mavid sent through MAVProxy")
    return f


def check_tlog(run_dir):
    with open(os.path.join(run_dir, "run.json")) as fh:
        record = json.load(fh)
    check(record["connection"].startswith("tcp:127.0.0.1:"), f"run.json connection {record['connection']}")
    msgs = read_tlog(os.path.join(run_dir, "run.tlog"))
    att = [m for m in msgs if m.get_type() == "ATTITUDE" and m.get_srcSystem() == 1]
    sp = [m for m in msgs if m.get_type() == "SET_ATTITUDE_TARGET"
          and (m.get_srcSystem(), m.get_srcComponent()) == (255, 190)]
    # MAVProxy forwards whatever the vehicle sent last: frames before its next HEARTBEAT are in
    # the tlog but not recorded (counted in link.before_target_ignored).
    recorded, early = record["telemetry"]["attitude_samples"], record["link"]["before_target_ignored"]
    check(len(att) - early <= recorded <= len(att),
          f"run.tlog holds the {recorded} ATTITUDE of run.json ({len(att)}, {early} frames before the vehicle's HEARTBEAT)")
    check(len(sp) == record["stream"]["sent"],
          f"run.tlog holds the {record['stream']['sent']} setpoints sent ({len(sp)})")


def main():
    if not os.path.exists(MAVID):
        print(f"FAIL mavid binary not found at {MAVID} (build it or set MAVID_BIN)")
        return 1
    mavproxy = mavproxy_command()
    if mavproxy is None:
        skip(NAME, "MAVProxy is not installed (run scripts/setup-python)")
    tmp = tempfile.mkdtemp(prefix="mavid-mavproxy-")
    p1, p2 = free_port(), free_port()
    sim = subprocess.Popen([MAVID, "sim", "--tcp", f"127.0.0.1:{p1}", "--speed", str(SPEED), "--json"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proxy = None
    try:
        check(wait_listening(p1, 10), f"mavid sim listens on tcp 127.0.0.1:{p1}")
        proxy = subprocess.Popen(mavproxy + [f"--master=tcp:127.0.0.1:{p1}", f"--out=tcpin:127.0.0.1:{p2}",
                                             "--non-interactive", "--streamrate=-1", "--state-basedir", tmp],
                                 cwd=tmp, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.STDOUT)
        check(wait_listening(p2, 30), f"MAVProxy listens on tcpin:127.0.0.1:{p2}")
        out = fly(p2, os.path.join(tmp, "logs"))
    finally:
        if proxy is not None:
            proxy.terminate()
            proxy.wait(timeout=10)
        sim.send_signal(2)  # Ctrl-C: the simulator prints its statistics
        sim_out, _ = sim.communicate(timeout=10)
    sim_stats = None
    for line in sim_out.splitlines():
        if '"stopped"' in line:
            sim_stats = json.loads(line)["stats"]
    f = check_flight(out, sim_stats)
    if f is not None:
        check_tlog(f["run_dir"])
    if failures:
        print(f"{len(failures)} check(s) failed")
        return 1
    print("all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
