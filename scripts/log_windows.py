#!/usr/bin/env python3
"""The flight-log protocol of `mavid bench quality` on logs the tool was not tuned on: windows
of the shared ArduCopter logs, each treated as a log of its own.

Every DataFlash log in the folder (default ../shared/data/flight-logs) is imported as the bench
does (`mavid import LOG --preset attitude --rate 20`); of its samples three windows are kept —
the first 60 %, the last 60 % and the middle 50 % — and each is identified as a new log would be
(`mavid identify WINDOW --inputs <setpoints> --outputs <attitudes> --auto --split 0.7
--x0 estimate --no-report --json`): the structure chosen on the window's first 70 %, the
figures on its last 30 %. A window starts and ends elsewhere in the flight than its log, so its
setpoints may not move for most of it (a stretch of hover), and its selection folds see other
data than the whole log's do.

Printed per window: whether `identify` succeeded (else its error), and per axis the model's and
the trivial model's held-out free-run VAF and the ratio of residual variances (the bench's
columns); then the counts of the two flight-log targets: the floor (on each axis where the
trivial model's VAF exceeds 50 %, the model's is at least as high, to 0.05 points) and the aim
(roll and pitch residual variance at most 0.7 x the trivial model's).

Usage: scripts/log_windows.py [FOLDER]   (MAVID: the mavid binary, default
target/release/mavid). Standard library only.
"""
import csv
import glob
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
MAVID = os.environ.get("MAVID", os.path.join(ROOT, "target", "release", "mavid"))
WINDOWS = [("first 60 %", 0.0, 0.6), ("last 60 %", 0.4, 1.0), ("middle 50 %", 0.25, 0.75)]
INPUTS = "ATT.DesRoll,ATT.DesPitch,ATT.DesYaw"
OUTPUTS = "ATT.Roll,ATT.Pitch,ATT.Yaw"


def run(args):
    return subprocess.run([MAVID] + args, capture_output=True, text=True)


def main():
    folder = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
        ROOT, "..", "shared", "data", "flight-logs")
    logs = sorted(glob.glob(os.path.join(folder, "*.BIN")))
    if not logs:
        print(f"no DataFlash logs in {folder}: skipped")
        return 0
    floor = [0, 0]
    aim = [0, 0]
    failed = 0
    with tempfile.TemporaryDirectory() as tmp:
        for log in logs:
            name = os.path.splitext(os.path.basename(log))[0]
            whole = os.path.join(tmp, name + ".csv")
            r = run(["import", log, "--preset", "attitude", "--rate", "20", "-o", whole, "-q"])
            if r.returncode != 0:
                print(f"{name}: import failed: {r.stderr.strip().splitlines()[-1]}")
                failed += 1
                continue
            with open(whole) as f:
                rows = list(csv.reader(f))
            head, body = rows[0], rows[1:]
            for label, a, b in WINDOWS:
                part = os.path.join(tmp, f"{name}-{a}-{b}.csv")
                with open(part, "w", newline="") as f:
                    w = csv.writer(f)
                    w.writerow(head)
                    w.writerows(body[int(a * len(body)):int(b * len(body))])
                r = run(["identify", part, "--inputs", INPUTS, "--outputs", OUTPUTS, "--auto",
                         "--split", "0.7", "--x0", "estimate", "--no-report", "-q", "--json"])
                title = f"{name} ({label})"
                if r.returncode != 0:
                    failed += 1
                    print(f"{title}: FAILED: {r.stderr.strip().splitlines()[-1]}")
                    continue
                j = json.loads(r.stdout)
                left_out = [t["output"] for t in j["trivial_outputs"]
                            if t.get("reason") == "constant_setpoint"]
                cells = []
                for m in j["held_out"]["free_run"]:
                    trivial = [x for x in j["baselines"]["rows"]
                               if x["output"] == m["name"] and x["baseline"] == "trivial"]
                    if not trivial:
                        continue
                    tv, mv = trivial[0]["vaf_pct"], m["vaf_pct"]
                    ratio = (100 - mv) / max(100 - tv, 1e-12)
                    axis = m["name"].split(".")[-1]
                    mark = ""
                    if tv > 50:
                        floor[1] += 1
                        if mv >= tv - 0.05:
                            floor[0] += 1
                        else:
                            mark = " below the trivial model"
                    if axis in ("Roll", "Pitch"):
                        aim[1] += 1
                        aim[0] += ratio <= 0.7
                    held = " (setpoint held)" if m["name"] in left_out else ""
                    cells.append(f"{axis} {mv:.2f}/{tv:.2f} ({ratio:.2f}){held}{mark}")
                print(f"{title}: " + "; ".join(cells))
    print(f"windows that failed: {failed}")
    print(f"floor: {floor[0]} of {floor[1]} axes with the trivial model's VAF above 50 %")
    print(f"aim: {aim[0]} of {aim[1]} roll and pitch axes at a ratio of at most 0.7")
    return 0


if __name__ == "__main__":
    sys.exit(main())
