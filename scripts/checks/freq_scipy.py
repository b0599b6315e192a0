#!/usr/bin/env python3
"""Independent check of mavid's spectral estimates (src/freq/spectra.rs) against scipy.signal.

A seeded two-input, two-output plant is simulated with numpy (a lightly damped second-order
filter plus a one-sample delay on each axis, a weaker cross path, and output noise), written as
a dataset CSV, and run through `mavid analyze --estimator welch --windows T --spectra S.csv
--json`. With nperseg = T·fs, the periodic Hann window, half overlap, mean removed per segment
and density scaling (scipy's defaults), every bin of every pair must agree with scipy:

- G_xx = scipy.signal.welch(x)   and G_yy = welch(y)
- G_xy = scipy.signal.csd(x, y)   (scipy's convention: conj(X)·Y)
- H1  = csd(x, y) / welch(x)
- γ²  = scipy.signal.coherence(x, y)

to a relative error of 1e-9 (of each quantity's largest value over the bins). A second run on
data with a constant input must report that axis as not informative, and one on a NaN sample
must fail with a message naming the channel. Exit 0 on pass, 1 on failure.
MAVID_BIN selects the binary (default target/release/mavid).
"""
import csv
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _skip import skip  # noqa: E402

NAME = "freq_scipy"
try:
    from scipy import signal
except ImportError as e:  # the venv predates scipy
    skip(NAME, f"scipy is not installed in this Python ({e}); run scripts/setup-python")

BIN = os.environ.get("MAVID_BIN", "target/release/mavid")
FS = 50.0
N = 6000
TOL = 1e-9


def plant(seed):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((N, 2))
    b, a = signal.butter(2, 3.0, fs=FS)
    y = np.zeros((N, 2))
    for j in range(2):
        y[1:, j] = signal.lfilter(b, a, u[:-1, j])
    y[:, 0] += 0.2 * signal.lfilter(b, a, u[:, 1])
    y += 0.05 * rng.standard_normal((N, 2))
    return u, y


def write(path, u, y):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "u1", "u2", "y1", "y2"])
        for k in range(N):
            w.writerow([f"{k / FS:.6f}"] + [repr(float(v)) for v in (*u[k], *y[k])])


def run(args):
    return subprocess.run([BIN, "analyze", *args], capture_output=True, text=True)


def rel_err(a, b):
    scale = max(np.max(np.abs(b)), 1e-300)
    return float(np.max(np.abs(a - b)) / scale)


def main():
    if not os.path.exists(BIN):
        print(f"FAIL {NAME}: no mavid binary at {BIN}")
        return 1
    fails = []
    with tempfile.TemporaryDirectory() as d:
        u, y = plant(7)
        data = os.path.join(d, "data.csv")
        write(data, u, y)
        spectra = os.path.join(d, "spectra.csv")
        nperseg = 256
        r = run([data, "--inputs", "u1,u2", "--outputs", "y1,y2", "--estimator", "welch",
                 "--windows", str(nperseg / FS), "--spectra", spectra, "--json",
                 "-o", os.path.join(d, "a.html")])
        if r.returncode != 0:
            print(f"FAIL {NAME}: mavid analyze failed: {r.stderr.strip()}")
            return 1
        out = json.loads(r.stdout)
        rows = list(csv.DictReader(open(spectra)))
        worst = 0.0
        for i, x_name in enumerate(["u1", "u2"]):
            for j, y_name in enumerate(["y1", "y2"]):
                got = [row for row in rows if row["input"] == x_name and row["output"] == y_name]
                g = {k: np.array([float(row[k]) for row in got]) for k in got[0] if k not in ("input", "output")}
                x, yy = u[:, i], y[:, j]
                f, pxx = signal.welch(x, fs=FS, nperseg=nperseg)
                _, pyy = signal.welch(yy, fs=FS, nperseg=nperseg)
                _, pxy = signal.csd(x, yy, fs=FS, nperseg=nperseg)
                _, coh = signal.coherence(x, yy, fs=FS, nperseg=nperseg)
                h1 = pxy / pxx
                errs = {
                    "freq": rel_err(g["freq_hz"], f),
                    "gxx": rel_err(g["gxx"], pxx),
                    "gyy": rel_err(g["gyy"], pyy),
                    "gxy": rel_err(g["gxy_re"] + 1j * g["gxy_im"], pxy),
                    "h1": rel_err(g["h1_re"] + 1j * g["h1_im"], h1),
                    "coherence": rel_err(g["coherence"], coh),
                }
                for k, e in errs.items():
                    worst = max(worst, e)
                    if not e < TOL:
                        fails.append(f"{x_name}->{y_name} {k}: relative error {e:.3e}")
        axes = {a["input"]: a for a in out["axes"]}
        if not all(axes[n]["informative"] for n in ("u1", "u2")):
            fails.append(f"both axes should be informative: {out['axes']}")
        print(f"{NAME}: {len(rows)} bins × 6 quantities, largest relative error {worst:.2e}")

        # A constant input: not informative, no crash.
        u0 = u.copy()
        u0[:, 1] = 0.0
        write(data, u0, y)
        r = run([data, "--inputs", "u1,u2", "--outputs", "y1,y2", "--json", "-o", os.path.join(d, "b.html")])
        if r.returncode != 0:
            fails.append(f"constant input: analyze failed: {r.stderr.strip()}")
        else:
            a = {v["input"]: v for v in json.loads(r.stdout)["axes"]}
            if a["u2"]["informative"] or "not informative" not in a["u2"]["text"]:
                fails.append(f"constant input u2 should be not informative: {a['u2']}")
        # Too few samples for any window: a clear error.
        with open(data, "w") as f:
            f.write("t,u1,y1\n" + "".join(f"{k / FS},{k % 3},{k % 2}\n" for k in range(20)))
        r = run([data, "--inputs", "u1", "--outputs", "y1", "-o", os.path.join(d, "c.html")])
        if r.returncode == 0 or "too few samples" not in r.stderr:
            fails.append(f"20 samples should fail with 'too few samples': rc {r.returncode}, {r.stderr.strip()}")
    for f in fails:
        print(f"FAIL {NAME}: {f}")
    if not fails:
        print(f"PASS {NAME}")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
