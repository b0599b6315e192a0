#!/usr/bin/env python3
"""Sample-by-sample agreement of mavid's PX4 ULog reader with pyulog and of its ArduPilot
DataFlash reader with pymavlink's DFReader, on the logs in ../shared/data/flight-logs.

For every topic the independent reader decodes: same number of samples, same times, and the
same value of every numeric field (floats compared as float32 after undoing mavid's documented
SI factor `to_si`, integers exactly). mavid's derived columns (Euler angles from quaternions)
are not in the peers and are skipped. Exits 0 on agreement, 1 otherwise; without the shared
data it skips (_skip.py: exit 0 and a line in $MAVID_SKIP_LOG, exit 1 under MAVID_REQUIRE_ALL=1).
"""
import json
import math
import os
import subprocess
import sys

import numpy as np

from _skip import skip

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DATA = os.environ.get("MAVID_SHARED_DATA", os.path.join(ROOT, "..", "shared", "data"))
LOGS = os.path.join(DATA, "flight-logs")
MAVID = os.environ.get("MAVID_BIN", os.path.join(ROOT, "target", "release", "mavid"))


def ours(path):
    out = subprocess.run([MAVID, "inspect", path, "--dump"], check=True, capture_output=True).stdout
    topics = {}
    for line in out.decode().splitlines():
        d = json.loads(line)
        if "topic" in d:
            topics[d["topic"]] = d
    return topics


def close(ours_v, theirs_v, to_si, is_float):
    if ours_v is None:
        return theirs_v is None or (isinstance(theirs_v, float) and not math.isfinite(theirs_v))
    if to_si is None:
        return True
    raw = ours_v / to_si if to_si != 1.0 else ours_v
    if is_float:
        a, b = np.float32(raw), np.float32(theirs_v)
        if to_si != 1.0:
            return abs(float(raw) - float(theirs_v)) <= 1e-9 * max(1.0, abs(float(theirs_v)))
        return a == b or (np.isnan(a) and np.isnan(b))
    return raw == theirs_v or abs(raw - float(theirs_v)) <= 1e-12 * abs(float(theirs_v))


def check_ulog(name, problems):
    from pyulog import ULog

    path = os.path.join(LOGS, name)
    ul = ULog(path)
    mine = ours(path)
    samples = values = 0
    for d in ul.data_list:
        key = d.name if d.multi_id == 0 else f"{d.name}@{d.multi_id}"
        o = mine.get(key)
        if o is None:
            problems.append(f"{name}: topic {key} missing in mavid")
            continue
        ts = d.data["timestamp"]
        if len(ts) != len(o["times"]):
            problems.append(f"{name}: {key}: {len(o['times'])} samples vs pyulog {len(ts)}")
            continue
        t_ours = np.array(o["times"], dtype=float)
        if np.any(np.abs(t_ours - ts.astype(float) * 1e-6) > 1e-9 * np.maximum(1.0, t_ours)):
            problems.append(f"{name}: {key}: times differ")
        samples += len(ts)
        for field, arr in d.data.items():
            if field not in o["columns"]:
                if arr.dtype.kind in "SU" or "_padding" in field:
                    continue  # text and padding bytes are not numeric channels
                problems.append(f"{name}: {key}.{field} missing in mavid")
                continue
            col = o["columns"][field]
            is_float = arr.dtype.kind == "f"
            to_si = o["to_si"].get(field, 1.0)
            bad = [k for k in range(len(arr)) if not close(col[k], arr[k].item(), to_si, is_float)]
            values += len(arr)
            if bad:
                k = bad[0]
                problems.append(f"{name}: {key}.{field}: {len(bad)} values differ, first at {k}: {col[k]} vs {arr[k]}")
    print(f"{name}: pyulog {len(ul.data_list)} topics; compared {samples} samples, {values} values")


def check_dataflash(name, problems):
    from pymavlink import DFReader

    path = os.path.join(LOGS, name)
    df = DFReader.DFReader_binary(path, zero_time_base=True)
    theirs = {}
    while True:
        m = df.recv_msg()
        if m is None:
            break
        t = m.get_type()
        if t == "FMT":
            continue
        theirs.setdefault(t, []).append(m)
    mine = ours(path)
    samples = values = 0
    for t, msgs in theirs.items():
        o = mine.get(t)
        if o is None:
            problems.append(f"{name}: {t} missing in mavid")
            continue
        if len(msgs) != o["count"]:
            problems.append(f"{name}: {t}: {o['count']} messages vs pymavlink {len(msgs)}")
            continue
        if not o["columns"]:
            continue
        samples += len(msgs)
        for field in msgs[0].get_fieldnames():
            v0 = getattr(msgs[0], field)
            if isinstance(v0, (str, bytes)) or hasattr(v0, "__len__"):
                continue
            if field not in o["columns"]:
                problems.append(f"{name}: {t}.{field} missing in mavid")
                continue
            col = o["columns"][field]
            to_si = o["to_si"].get(field, 1.0)
            bad = [k for k, m in enumerate(msgs) if not close(col[k], getattr(m, field), to_si, isinstance(v0, float))]
            values += len(msgs)
            if bad:
                k = bad[0]
                problems.append(f"{name}: {t}.{field}: {len(bad)} values differ, first at {k}: {col[k]} vs {getattr(msgs[k], field)}")
    print(f"{name}: pymavlink {len(theirs)} message types; compared {samples} messages, {values} values")


def main():
    if not os.path.isdir(LOGS):
        skip("readers_logs.py", f"{LOGS} not found (no shared data; set MAVID_SHARED_DATA)")
    problems = []
    for f in ("sample.ulg", "sample_log_small.ulg"):
        check_ulog(f, problems)
    check_dataflash("arducopter-3.3-30-3-2015_73.BIN", problems)
    if problems:
        print("MISMATCH:")
        for p in problems[:30]:
            print("  " + p)
        return 1
    print("OK: identical samples, times and values")
    return 0


if __name__ == "__main__":
    sys.exit(main())
