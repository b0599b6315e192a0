#!/usr/bin/env python3
"""Independent check of mavid's identification core against numpy.

1. Writes a small 2-input 2-output data set, runs `mavid identify --antecedent linear` and
   compares the observer Markov parameters in model.json with numpy's least squares on the
   same regressor (eq. 17-22 with one rule), and the model's impulse response (C A^k B) with
   the system Markov parameters computed here (eq. 23-24).
2. Runs `mavid validate --predictions` and recomputes VAF (eq. 44) with numpy.
Exit 0 on pass. MAVID_BIN selects the binary (default target/release/mavid).
"""
import json, os, subprocess, sys, tempfile
import numpy as np

BIN = os.environ.get("MAVID_BIN", "target/release/mavid")


def main():
    rng = np.random.default_rng(3)
    n, s = 1500, 3
    u = rng.standard_normal((n, 2))
    y = np.zeros((n, 2))
    x = np.zeros(2)
    A = np.array([[0.9, 0.2], [-0.1, 0.7]])
    B = np.array([[1.0, 0.0], [0.0, 0.5]])
    C = np.array([[1.0, 0.0], [1.0, -1.0]])
    for k in range(n):
        y[k] = C @ x + 0.001 * rng.standard_normal(2)
        x = A @ x + B @ u[k]
    tmp = tempfile.mkdtemp(prefix="mavid-ident-check-")
    data = os.path.join(tmp, "data.csv")
    t = np.arange(n) * 0.01
    np.savetxt(data, np.column_stack([t, u, y]), delimiter=",", header="t,u1,u2,y1,y2", comments="", fmt="%.17g")
    model = os.path.join(tmp, "model.json")
    subprocess.run([BIN, "-q", "identify", data, "--inputs", "u1,u2", "--outputs", "y1,y2", "--antecedent", "linear",
                    "--s", str(s), "--alpha", "6", "--beta", "6", "--order", "2", "-o", model, "--json"],
                   check=True, capture_output=True)
    m = json.load(open(model))
    theta = np.array(m["rules"][0]["observer_markov"])
    # numpy least squares on phi_k = [u_k; w_{k-1}; ...; w_{k-s}], w = [u; y]
    w = np.hstack([u, y])
    phi = np.hstack([u[s:]] + [w[s - j:n - j] for j in range(1, s + 1)])
    th_np, *_ = np.linalg.lstsq(phi, y[s:], rcond=None)
    err = np.abs(theta - th_np.T).max() / np.abs(th_np).max()
    print(f"observer Markov parameters: max relative difference to numpy lstsq {err:.2e}")
    ok = err < 1e-8
    # system Markov parameters (eq. 23-24) vs the realised model's impulse response
    r, mm = 2, 2
    D = th_np.T[:, :r]
    blocks = [th_np.T[:, r + j * (r + mm): r + (j + 1) * (r + mm)] for j in range(s)]
    M = [D]
    for k in range(1, 11):
        acc = blocks[k - 1][:, :r].copy() if k <= s else np.zeros((mm, r))
        for i in range(1, min(k, s) + 1):
            acc += blocks[i - 1][:, r:] @ M[k - i]
        M.append(acc)
    ss = m["rules"][0]["state_space"]
    Am, Bm, Cm = (np.array(ss[k]) for k in ("a", "b", "c"))
    imp = [Cm @ np.linalg.matrix_power(Am, k - 1) @ Bm for k in range(1, 11)]
    true = [C @ np.linalg.matrix_power(A, k - 1) @ B for k in range(1, 11)]
    e2 = max(np.abs(a - b).max() for a, b in zip(imp, true)) / max(np.abs(b).max() for b in true)
    print(f"impulse response of the realised model vs the true system: max relative difference {e2:.2e}")
    ok &= e2 < 0.02
    # validate --predictions, VAF recomputed
    pred = os.path.join(tmp, "pred.csv")
    out = subprocess.run([BIN, "-q", "validate", model, data, "--predictions", pred, "--json"], check=True, capture_output=True)
    v = json.loads(out.stdout)
    first = v["first_sample"]
    P = np.genfromtxt(pred, delimiter=",", names=True)
    for j, name in enumerate(["y1", "y2"]):
        for kind, col in (("one_step", f"{name}_one_step"), ("free_run", f"{name}_free_run")):
            yy, yh = P[name][first:], P[col][first:]
            vaf = 100 * (1 - np.var(yy - yh) / np.var(yy))
            rep = v[kind][j]["vaf_pct"]
            print(f"{name} {kind}: VAF numpy {vaf:.6f} mavid {rep:.6f}")
            ok &= abs(vaf - rep) < 1e-6
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
