#!/usr/bin/env python3
"""Independent check of mavid's PO-MOESP (src/ident/subspace.rs) against numpy, on DaISy data.

numpy side, from the textbook (Verhaegen 1994; Katayama, *Subspace Methods for System
Identification*, ch. 9), written without mavid's code:

1. each channel's mean over the whole file removed; identification rows 0..N_ID;
2. block Hankel matrices U_p, U_f, Y_p, Y_f of i block rows and j = N - 2i + 1 columns, the LQ
   factorisation of [U_f; U_p; Y_p; Y_f] / sqrt(j) by numpy.linalg.qr of the transpose (Householder);
3. the SVD of L_32 (future outputs against the past, given the future inputs): singular values,
   Gamma = U_n S_n^(1/2), C = its first m rows, A = lstsq(Gamma without its last block row,
   Gamma without its first block row);
4. B, D and the initial state x0 of the identification data by numpy.linalg.lstsq of the output
   against one regressor column per parameter, each the simulated response to that parameter
   alone (the output is linear in x0, B, D for fixed A, C);
5. validation rows FROM..FROM+N_VAL: the free run from x0 = 0, and from x0 = lstsq of the stacked
   observability matrix [C; CA; ...] (each output weighted by 1/std) against y - y_zero; DaISy
   error % = 100 (1/m) sum_i ||y_i - yhat_i|| / ||y_i||.

mavid side: `examples/subspace_dump.rs` (MAVID_SUBSPACE_DUMP, default
target/release/examples/subspace_dump, built with cargo when missing) prints the same figures
as JSON. Checked: singular values to 1e-6 relative, the simulated validation outputs to 1e-6 of
their largest magnitude (numpy's), the error % to 1e-6 relative (points when below 1 %). A free
run from x0 = 0 may be far off the data (thermic_wall: thousands of percent), hence relative.

Skips when the DaISy data (MAVID_SHARED_DATA/daisy or ../shared/data/daisy) are not there.
"""
import json
import os
import subprocess
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _skip import skip  # noqa: E402

NAME = "moesp_numpy"
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DUMP = os.environ.get("MAVID_SUBSPACE_DUMP", os.path.join(ROOT, "target/release/examples/subspace_dump"))
TOL = 1e-6

# (file, inputs, identification rows, validation start, validation rows, block rows, order):
# the splits of ../shared/data/README.md, block rows and orders near the best MOESP figures.
CASES = [
    ("dryer.csv", 1, 750, 750, 250, 19, 6),
    ("robot_arm.csv", 1, 800, 800, 224, 10, 9),
    ("thermic_wall.csv", 2, 1000, 1000, 680, 16, 8),
    ("cd_player_arm.csv", 2, 1500, 1500, 548, 6, 9),
    ("cstr.csv", 1, 3000, 3000, 979, 5, 4),
    ("dryer2.csv", 3, 600, 600, 267, 15, 7),
    ("evaporator.csv", 3, 5000, 5000, 1305, 20, 10),
]


def daisy_dir():
    candidates = []
    if os.environ.get("MAVID_SHARED_DATA"):
        candidates.append(os.path.join(os.environ["MAVID_SHARED_DATA"], "daisy"))
    candidates.append(os.path.join(ROOT, "..", "shared", "data", "daisy"))
    for c in candidates:
        if os.path.isfile(os.path.join(c, "dryer2.csv")):
            return c
    return None


def load(path, r):
    data = np.loadtxt(path, delimiter=",", skiprows=1)[:, 1:]  # drop k
    data = data - data.mean(axis=0)
    return data[:, :r], data[:, r:]


def block_hankel(x, first, i, j):
    """Rows: block b = 0..i-1 (samples first+b .. first+b+j-1), channels inside each block."""
    return np.vstack([x[first + b:first + b + j, :].T for b in range(i)])


def simulate(a, b, c, d, x0, u):
    x = np.array(x0, dtype=float)
    out = np.zeros((len(u), c.shape[0]))
    for k in range(len(u)):
        out[k] = c @ x + d @ u[k]
        x = a @ x + b @ u[k]
    return out


def moesp(u, y, i, n):
    nsamples, r = u.shape
    m = y.shape[1]
    j = nsamples - 2 * i + 1
    h = np.vstack([block_hankel(u, i, i, j), block_hankel(u, 0, i, j), block_hankel(y, 0, i, j),
                   block_hankel(y, i, i, j)]) / np.sqrt(j)
    l = np.linalg.qr(h.T, mode="r").T
    nu, nw = i * r, i * (r + m)
    l32 = l[nu + nw:, nu:nu + nw]
    uu, s, _ = np.linalg.svd(l32)
    gamma = uu[:, :n] * np.sqrt(s[:n])
    c = gamma[:m]
    a = np.linalg.lstsq(gamma[:-m], gamma[m:], rcond=None)[0]
    # B, D, x0: one regressor column per parameter, the response to that parameter alone.
    zb, zd = np.zeros((n, r)), np.zeros((m, r))
    columns = []
    for p in range(n):
        columns.append(simulate(a, zb, c, zd, np.eye(n)[p], u).ravel())
    for q in range(r):  # vec B, column-major
        for p in range(n):
            b = zb.copy()
            b[p, q] = 1.0
            columns.append(simulate(a, b, c, zd, np.zeros(n), u).ravel())
    for q in range(r):  # vec D, column-major
        for o in range(m):
            d = zd.copy()
            d[o, q] = 1.0
            columns.append(simulate(a, zb, c, d, np.zeros(n), u).ravel())
    theta = np.linalg.lstsq(np.column_stack(columns), y.ravel(), rcond=None)[0]
    x0 = theta[:n]
    b = theta[n:n + n * r].reshape(r, n).T
    d = theta[n + n * r:].reshape(r, m).T
    return s, a, b, c, d, x0


def estimate_x0(a, b, c, d, u, y):
    n, m = a.shape[0], c.shape[0]
    y0 = simulate(a, b, c, d, np.zeros(n), u)
    w = 1.0 / np.where(y.std(axis=0) > 0, y.std(axis=0), 1.0)
    obs = np.zeros((len(u), m, n))
    ca = c.copy()
    for k in range(len(u)):
        obs[k] = ca
        ca = ca @ a
    obs = (obs * w[None, :, None]).reshape(-1, n)
    return np.linalg.lstsq(obs, ((y - y0) * w).ravel(), rcond=None)[0]


def error_pct(y, yhat):
    return 100.0 * np.mean(np.linalg.norm(y - yhat, axis=0) / np.linalg.norm(y, axis=0))


def mavid(path, case):
    _, r, n_id, start, n_val, i, n = case
    args = [DUMP, path, str(r), str(n_id), str(start), str(n_val), "moesp", str(i), str(n)]
    out = subprocess.run(args, capture_output=True, text=True, timeout=600)
    if out.returncode != 0:
        raise SystemExit(f"FAIL {NAME}: {' '.join(args)}: {out.stderr.strip()}")
    return json.loads(out.stdout)


def check(directory, case):
    file, r, n_id, start, n_val, i, n = case
    path = os.path.join(directory, file)
    u, y = load(path, r)
    s, a, b, c, d, _ = moesp(u[:n_id], y[:n_id], i, n)
    mv = mavid(path, case)
    sv = np.array(mv["singular_values"])
    sv_err = np.max(np.abs(sv - s) / s)
    uv, yv = u[start:start + n_val], y[start:start + n_val]
    x0s = {"zero": np.zeros(n), "estimated": estimate_x0(a, b, c, d, uv, yv)}
    ok = sv.shape == s.shape and sv_err <= TOL
    line = f"{file} i={i} n={n}: singular values max rel diff {sv_err:.1e}"
    for name, x0 in x0s.items():
        yhat = simulate(a, b, c, d, x0, uv)
        got = mv["validation"][name]
        y_err = np.max(np.abs(np.array(got["yhat"]) - yhat)) / np.max(np.abs(yhat))
        e_np, e_mv = error_pct(yv, yhat), got["error_pct"]
        ok = ok and y_err <= TOL and abs(e_np - e_mv) <= TOL * max(1.0, e_np)
        line += f"; x0 {name}: error {e_mv:.4f} % (numpy {e_np:.4f} %), output max diff {y_err:.1e}"
    print(("ok   " if ok else "FAIL ") + line)
    return ok


def main():
    directory = daisy_dir()
    if directory is None:
        skip(NAME, "no DaISy data (set MAVID_SHARED_DATA or provide ../shared/data/daisy)")
    if not os.path.isfile(DUMP):
        subprocess.run(["cargo", "build", "--release", "--example", "subspace_dump"], cwd=ROOT,
                       check=True)
    results = [check(directory, case) for case in CASES]
    if not all(results):
        print(f"FAIL {NAME}: mavid's MOESP differs from numpy's on {results.count(False)} set(s)")
        sys.exit(1)
    print(f"PASS {NAME}: {len(results)} DaISy sets agree to {TOL:g}")


if __name__ == "__main__":
    main()
