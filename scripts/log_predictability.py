#!/usr/bin/env python3
"""How much of a flight log's attitude tracking error any setpoint-driven linear model could
explain: the measurement behind the "why" of the flight-log aim on docs/results.md.

For each ArduCopter DataFlash log in the folder (default ../shared/data/flight-logs), the log is
imported as `mavid bench quality` does (`mavid import LOG --preset attitude --rate 20`) and split
70/30. Per roll and pitch axis:

- the trivial model y = u(k - d), d in 0..20 samples chosen on the first 70 % (as mavid's);
- its residual e = y - u(k - d); the model below predicts e from the lags 0..20 of the axis's
  own setpoint and a constant (22 parameters: a causal FIR filter, the impulse-response family
  of mavid's decoupled candidates) by ridge least squares (ridge 1e-3 of the mean diagonal of
  the normal matrix). The other axes' setpoints are left out: with them (64 parameters, the
  yaw setpoint a level that wanders over hundreds of degrees) the fits on the shorter parts
  overfit;
- three ratios of residual variance to the trivial model's (the bench's `ratio` column):
  `id -> val` fitted on the first 70 %, scored on the last 30 % (what any causal linear filter
  of the setpoints learns from the identification data); `val half -> half` fitted on one half
  of the last 30 % and scored on the other, both ways (is there a relation that holds within
  the validation part at all?); `id half -> half` the same within the first 70 %.

A ratio near or above 1 in `val half -> half` means the validation part's tracking error is
not a stable linear function of the setpoints: no model identified from setpoints can reach
the aim (0.7) there. A low `id half -> half` with a high `id -> val` means the relation holds
within the identification part and changes in the last 30 %.

Usage: scripts/log_predictability.py [FOLDER]   (MAVID: the mavid binary, default
target/release/mavid). numpy only.
"""
import glob
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
MAVID = os.environ.get("MAVID", os.path.join(ROOT, "target", "release", "mavid"))
LAGS = 20
MAX_DELAY = 20


def lag_matrix(u):
    """[u(k), u(k-1), ..., u(k-LAGS), 1] per row (rows before LAGS are not used)."""
    cols = [np.roll(u, j, axis=0) for j in range(LAGS + 1)]
    return np.hstack(cols + [np.ones((len(u), 1))])


def ridge_fit(x, e):
    g = x.T @ x
    lam = 1e-3 * np.trace(g) / g.shape[0]
    return np.linalg.solve(g + lam * np.eye(g.shape[0]), x.T @ e)


def residual_var(x, e, w):
    r = e - x @ w
    return float(np.sum((r - r.mean()) ** 2))


def axis_ratios(u, y, ax, cut):
    n = len(y)
    # trivial delay on the identification part
    d = min(
        range(MAX_DELAY + 1),
        key=lambda d: np.var(y[d:cut, ax] - u[: cut - d, ax]),
    )
    e = np.full(n, np.nan)
    e[d:] = y[d:, ax] - u[: n - d, ax]
    x = lag_matrix(u[:, [ax]])
    start = max(LAGS, d)

    def ratio(fit_part, score_parts):
        w = ridge_fit(x[fit_part], e[fit_part])
        num = sum(residual_var(x[s], e[s], w) for s in score_parts)
        den = sum(float(np.sum((e[s] - e[s].mean()) ** 2)) for s in score_parts)
        return num / den

    val = slice(cut, n)
    mid = (cut + n) // 2
    a, b = slice(cut, mid), slice(mid, n)
    id_mid = (start + cut) // 2
    ia, ib = slice(start, id_mid), slice(id_mid, cut)

    def both_ways(p, q):
        wp, wq = ridge_fit(x[p], e[p]), ridge_fit(x[q], e[q])
        num = residual_var(x[q], e[q], wp) + residual_var(x[p], e[p], wq)
        den = sum(float(np.sum((e[s] - e[s].mean()) ** 2)) for s in (p, q))
        return num / den

    return d, ratio(slice(start, cut), [val]), both_ways(a, b), both_ways(ia, ib)


def main():
    folder = sys.argv[1] if len(sys.argv) > 1 else os.path.join(ROOT, "..", "shared", "data", "flight-logs")
    logs = sorted(glob.glob(os.path.join(folder, "*.BIN")))
    if not logs:
        sys.exit(f"no DataFlash logs (*.BIN) in {folder}")
    print(f"{'log':30s} {'axis':5s} {'delay':>5s} {'id -> val':>9s} {'val half -> half':>16s} {'id half -> half':>15s}")
    with tempfile.TemporaryDirectory() as tmp:
        for log in logs:
            name = os.path.splitext(os.path.basename(log))[0]
            csv = os.path.join(tmp, name + ".csv")
            subprocess.run(
                [MAVID, "import", log, "--preset", "attitude", "--rate", "20", "-o", csv, "-q"],
                check=True,
                capture_output=True,
            )
            data = np.genfromtxt(csv, delimiter=",", skip_header=1)
            u, y = data[:, 1:4], data[:, 4:7]
            cut = int(len(data) * 0.7)
            for ax, axis in enumerate(("roll", "pitch")):
                d, idv, vv, ii = axis_ratios(u, y, ax, cut)
                print(f"{name:30s} {axis:5s} {d:5d} {idv:9.2f} {vv:16.2f} {ii:15.2f}")


if __name__ == "__main__":
    main()
