#!/usr/bin/env python3
"""Sample-by-sample agreement of mavid's tlog reader with pymavlink (an independent MAVLink
implementation): (1) on a tlog that pymavlink writes here with MAVLink 1, MAVLink 2 and signed
MAVLink 2 frames, every record must come back with its time, header, signed flag and values;
(2) on ../shared/data/flight-logs/arducopter-dronekit-flight.tlog (skipped when absent: _skip.py).

Checks, record by record in file order: the same sequence of messages and BAD_DATA (bad
checksum) records; identical record times, sender system/component, sequence number; and
identical values of every field pymavlink decodes (floats compared as float32, enums by entry
name, bitmasks by the set of flags, strings after stripping NULs). Exits 0 on agreement, 1
otherwise; without the shared tlog, (1) runs and (2) skips (_skip.py: exit 0 and a line in
$MAVID_SKIP_LOG, exit 1 under MAVID_REQUIRE_ALL=1).
"""
import json
import os
import subprocess
import sys

import numpy as np
from pymavlink import mavutil

from _skip import skip

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DATA = os.environ.get("MAVID_SHARED_DATA", os.path.join(ROOT, "..", "shared", "data"))
TLOG = os.path.join(DATA, "flight-logs", "arducopter-dronekit-flight.tlog")
MAVID = os.environ.get("MAVID_BIN", os.path.join(ROOT, "target", "release", "mavid"))
EXPECTED = 76791  # pymavlink's count, ../shared/data/README.md


def ours_records(path):
    out = subprocess.run([MAVID, "inspect", path, "--dump"], check=True, capture_output=True).stdout
    lines = [json.loads(l) for l in out.decode().splitlines()]
    stats = lines[-1]["stats"]
    return lines[:-1], stats


def enum_entries(name):
    return mavutil.mavlink.enums.get(name, {})


def same_value(field, theirs, ours, msg):
    enum = msg.fieldenums_by_name.get(field) if hasattr(msg, "fieldenums_by_name") else None
    if enum is not None and isinstance(theirs, int):
        entries = enum_entries(enum)
        if isinstance(ours, dict):  # enum serialised by name
            e = entries.get(theirs)
            return e is not None and e.name == ours.get("type")
        if isinstance(ours, str):  # bitmask "A | B"
            names = set(n.strip() for n in ours.split("|") if n.strip())
            value = 0
            for n in names:
                if n.startswith("0x"):
                    value |= int(n, 16)
                else:
                    hit = [k for k, e in entries.items() if e.name == n]
                    if not hit:
                        return False
                    value |= hit[0]
            return value == theirs
        if isinstance(ours, (int, float)):
            return ours == theirs
        return False
    if isinstance(theirs, (bytes, str)):
        t = theirs.decode("latin-1") if isinstance(theirs, bytes) else theirs
        o = ours if isinstance(ours, str) else "".join(chr(c) for c in ours) if isinstance(ours, list) else None
        return o is not None and o.rstrip("\x00") == t.rstrip("\x00")
    if isinstance(theirs, (list, tuple)):
        if not isinstance(ours, list) or len(ours) != len(theirs):
            return False
        return all(same_value(field, a, b, msg) if not isinstance(a, float) else same_float(a, b) for a, b in zip(theirs, ours))
    if isinstance(theirs, float):
        return same_float(theirs, ours)
    return ours == theirs


def same_float(a, b):
    if b is None:  # serde_json writes NaN/inf as null
        return not np.isfinite(a)
    return np.float32(a) == np.float32(b) or (np.isnan(a) and np.isnan(b))


def field_key(name, fields):
    for k in (name, "mav" + name, name + "_"):
        if k in fields:
            return k
    return None


def written_by_pymavlink():
    """Write 30 ATTITUDE records with pymavlink (10 v1, 10 v2, 10 signed v2); read them back."""
    import tempfile
    from pymavlink.dialects.v10 import ardupilotmega as v1
    from pymavlink.dialects.v20 import ardupilotmega as v2

    problems = []
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "pymavlink.tlog")
        expect = []
        with open(path, "wb") as f:
            m1 = v1.MAVLink(None, srcSystem=7, srcComponent=1)
            m2 = v2.MAVLink(None, srcSystem=7, srcComponent=1)
            m2s = v2.MAVLink(None, srcSystem=7, srcComponent=1)
            m2s.signing.secret_key = bytes(range(32))
            m2s.signing.link_id = 3
            m2s.signing.timestamp = 1000
            m2s.signing.sign_outgoing = True
            for k in range(30):
                mav, mod = [(m1, v1), (m2, v2), (m2s, v2)][k // 10]
                msg = mod.MAVLink_attitude_message(1000 + k, 0.01 * k, -0.02 * k, 3.0, 0.5, 0.25, -0.125)
                frame = msg.pack(mav)
                t_us = 1_700_000_000_000_000 + 20_000 * k
                f.write(t_us.to_bytes(8, "big") + frame)
                expect.append((t_us, k, msg, k >= 20))
        ours, stats = ours_records(path)
        if len(ours) != 30 or stats["messages"] != 30:
            problems.append(f"pymavlink-written tlog: mavid read {len(ours)} records, stats {stats}")
        for (t_us, k, msg, signed), o in zip(expect, ours):
            if o.get("type") != "ATTITUDE" or o["t_us"] != t_us or o["sys"] != 7:
                problems.append(f"pymavlink-written record {k}: {o}")
                continue
            if o["v"] != (1 if k < 10 else 2) or o["signed"] != signed:
                problems.append(f"pymavlink-written record {k}: version {o['v']}, signed {o['signed']}")
            for name in msg.get_fieldnames():
                if not same_value(name, getattr(msg, name), o["fields"][name], msg):
                    problems.append(f"pymavlink-written record {k}: {name} {o['fields'][name]} vs {getattr(msg, name)}")
    print(f"pymavlink-written tlog (v1, v2, signed v2): {len(ours)} records read back, {len(problems)} problems")
    return problems


def main():
    problems = written_by_pymavlink()
    if problems:
        print("MISMATCH:")
        for p in problems[:20]:
            print("  " + p)
        return 1
    if not os.path.exists(TLOG):
        skip("readers_tlog.py::dronekit_tlog",
             f"{TLOG} not found (no shared data; set MAVID_SHARED_DATA); the pymavlink-written tlog part passed")
    ours, stats = ours_records(TLOG)
    m = mavutil.mavlink_connection(TLOG, dialect="ardupilotmega")
    theirs = []
    while True:
        msg = m.recv_msg()
        if msg is None:
            break
        theirs.append(msg)
    print(f"pymavlink: {len(theirs)} records ({sum(1 for t in theirs if t.get_type() == 'BAD_DATA')} BAD_DATA)")
    print(f"mavid:     {len(ours)} records ({stats['messages']} messages, {stats['crc_failures']} bad checksums, "
          f"{stats['undecodable']} undecodable, {stats['skipped_bytes']} bytes skipped)")
    problems = []
    if len(theirs) != EXPECTED:
        problems.append(f"pymavlink read {len(theirs)} records, README says {EXPECTED}")
    if len(ours) != len(theirs):
        problems.append(f"record counts differ: mavid {len(ours)}, pymavlink {len(theirs)}")
    fields_checked = 0
    for i, (t, o) in enumerate(zip(theirs, ours)):
        if len(problems) > 20:
            break
        if t.get_type() == "BAD_DATA":
            if "bad" not in o:
                problems.append(f"record {i}: pymavlink BAD_DATA, mavid {o.get('type')}")
            continue
        if "bad" in o:
            problems.append(f"record {i}: mavid bad frame ({o['bad']}), pymavlink {t.get_type()}")
            continue
        if t.get_type() != o["type"]:
            problems.append(f"record {i}: type {o['type']} vs pymavlink {t.get_type()}")
            continue
        if abs(t._timestamp - o["t_us"] * 1e-6) > 1e-6:
            problems.append(f"record {i}: time {o['t_us']} vs {t._timestamp}")
        h = t.get_header()
        if (h.srcSystem, h.srcComponent, h.seq) != (o["sys"], o["comp"], o["seq"]):
            problems.append(f"record {i}: header differs")
        for name in t.get_fieldnames():
            k = field_key(name, o["fields"])
            if k is None:
                problems.append(f"record {i} {o['type']}: field {name} missing in mavid")
                continue
            fields_checked += 1
            if not same_value(name, getattr(t, name), o["fields"][k], t):
                problems.append(f"record {i} {o['type']}.{name}: mavid {o['fields'][k]!r} vs pymavlink {getattr(t, name)!r}")
    print(f"compared {min(len(ours), len(theirs))} records and {fields_checked} field values")
    if problems:
        print("MISMATCH:")
        for p in problems[:20]:
            print("  " + p)
        return 1
    print("OK: identical records, times, headers and field values")
    return 0


if __name__ == "__main__":
    sys.exit(main())
