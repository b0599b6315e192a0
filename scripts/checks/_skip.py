"""A check that cannot run here says so instead of passing quietly (the Python side of
tests/common/skip.rs; not a check itself: scripts/test runs no `_*.py`).

skip(name, reason) prints `SKIP <name>: <reason>`, appends `<name>\t<reason>` to the file named
by MAVID_SKIP_LOG when it is set, and exits 0. Under MAVID_REQUIRE_ALL=1 it prints why the
required check could not run and exits 1 instead.
"""
import os
import sys


def skip(name, reason):
    reason = " ".join(str(reason).split())  # one line, no tab: the log is `name\treason` lines
    if os.environ.get("MAVID_REQUIRE_ALL") == "1":
        print(f"FAIL {name}: required (MAVID_REQUIRE_ALL=1) but could not run: {reason}")
        sys.exit(1)
    print(f"SKIP {name}: {reason}")
    log = os.environ.get("MAVID_SKIP_LOG")
    if log:
        with open(log, "a") as f:
            f.write(f"{name}\t{reason}\n")
    sys.exit(0)
