#!/usr/bin/env python3
"""Independent check of mavid's initial-state estimation (src/ident/initial.rs) against numpy.

A slow second-order plant (poles 0.97 +- 0.1i) is identified on data that start at rest and
validated on data that start in a nonzero state, where a free run from zero is dominated by the
start-up transient. `mavid validate --x0 estimate --json` reports the free-run metrics from the
estimated initial state; here numpy estimates that state itself from the model.json matrices
(rules[i].state_space.a/b/c/d, row-major nested arrays) on the same window and recomputes the
metrics:

1. linear model (`--antecedent linear`): x0 = least squares of the stacked observability matrix
   [C; CA; ...; CA^(W-1)] against y - y_zero over the first W samples, from sample s on (numpy.linalg.lstsq);
2. 2-rule fuzzy models (joint FCM antecedent on the output; shared state and parallel states):
   the blended free run reimplemented here (FCM memberships from the stored centres, eq. 7) and
   x0 by Gauss-Newton on the same window cost, from zero and from the linear-style start (the
   blended matrices with the activations of the measured data). The plant's output has a mild
   quadratic term so that the two rules differ.

The window is the documented rule W = min(N, max(10 n, ceil(ln 0.01 / ln rho))), rho the largest
spectral radius of the rules' A, the ceiling capped at 2000. Outputs are weighted by 1/std. Also
checks `--x0 zero` against numpy's free run from zero, that `validate` without `--x0` gives the
figures of its default (the `x0` key of its JSON), and that the estimate beats zero here.

Exit 0 on pass (or SKIP when this mavid's `validate` has no `--x0` yet), 1 on failure.
MAVID_BIN selects the binary (default target/release/mavid).
"""
import json
import math
import os
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
try:
    from _skip import skip
except ImportError:  # older tree without the shared helper

    def skip(name, reason):
        print(f"SKIP {name}: {reason}")
        sys.exit(0)


BIN = os.environ.get("MAVID_BIN", "target/release/mavid")
NAME = "x0_numpy"

A_TRUE = np.array([[0.97, 0.1], [-0.1, 0.97]])
B_TRUE = np.array([[0.1], [0.05]])
C_TRUE = np.array([[1.0, 0.3]])
NONLINEAR = 0.1  # y = c + 0.1 c^2: the two rules of the fuzzy model differ


def plant_data(n, x0, seed, noise=1e-3):
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1.0, 1.0, (n, 1))
    y = np.zeros((n, 1))
    x = np.array(x0, dtype=float)
    for k in range(n):
        c = C_TRUE @ x
        y[k] = c + NONLINEAR * c * c + noise * rng.standard_normal(1)
        x = A_TRUE @ x + B_TRUE @ u[k]
    return u, y


def write_csv(path, u, y):
    t = np.arange(len(u)) * 0.02
    np.savetxt(path, np.column_stack([t, u, y]), delimiter=",", header="t,u,y", comments="",
               fmt="%.17g")


def mavid(*args):
    return subprocess.run([BIN, "-q", *args], capture_output=True, text=True, timeout=600)


class Model:
    """The parts of model.json a free run needs."""

    def __init__(self, path):
        m = json.load(open(path))
        self.order = m["order"]
        self.s = m["settings"]["s"]
        self.shared = m["simulation"] == "shared-state"
        self.inputs = [c["name"] for c in m["inputs"]]
        self.outputs = [c["name"] for c in m["outputs"]]
        ss = [r["state_space"] for r in m["rules"]]
        self.A = [np.array(s["a"], dtype=float).reshape(self.order, self.order) for s in ss]
        self.B = [np.array(s["b"], dtype=float).reshape(self.order, len(self.inputs)) for s in ss]
        self.C = [np.array(s["c"], dtype=float).reshape(len(self.outputs), self.order) for s in ss]
        self.D = [np.array(s["d"], dtype=float).reshape(len(self.outputs), len(self.inputs)) for s in ss]
        ante = m["antecedent"]
        self.rules = ante["rules"]
        self.eta = ante["fuzziness"]
        self.groups = ante["groups"]
        for g in self.groups:
            if g.get("norms"):
                raise SystemExit("this check reimplements FCM antecedents only")

    def activations(self, u, y):
        """gamma(z) for one sample (eq. 2-3, memberships eq. 7)."""
        g_all = np.ones(self.rules)
        for g in self.groups:
            z = []
            for v in g["variables"]:
                if v in self.inputs:
                    z.append(u[self.inputs.index(v)])
                elif v in self.outputs:
                    z.append(y[self.outputs.index(v)])
                else:
                    raise SystemExit(f"antecedent variable {v} is not a channel")
            zn = (np.array(z) - np.array(g["mean"])) / np.array(g["scale"])
            centres = np.array(g["centres"], dtype=float).reshape(self.rules, len(z))
            d2 = ((centres - zn) ** 2).sum(axis=1)
            zeros = d2 <= np.finfo(float).tiny
            if zeros.any():
                mu = zeros / zeros.sum()
            else:
                w = d2 ** (-1.0 / (self.eta - 1.0))
                mu = w / w.sum() if np.isfinite(w.sum()) and w.sum() > 0 else (d2 == d2.min()) * 1.0
            g_all = g_all * mu
        total = g_all.sum()
        return g_all / total if total > 0 and np.isfinite(total) else np.full(self.rules, 1 / self.rules)

    def simulate(self, u, x0s):
        """Free run (eq. 5): output with the previous activations, activations from it, output again."""
        n_rules = len(self.A)
        gamma = np.full(n_rules, 1.0 / n_rules)
        states = [np.array(x, dtype=float) for x in x0s]
        out = np.zeros((len(u), len(self.outputs)))
        for k in range(len(u)):
            local = [self.C[i] @ (states[0] if self.shared else states[i]) + self.D[i] @ u[k]
                     for i in range(n_rules)]
            pre = sum(g * l for g, l in zip(gamma, local))
            gamma = self.activations(u[k], pre)
            out[k] = sum(g * l for g, l in zip(gamma, local))
            if self.shared:
                states[0] = sum(gamma[i] * (self.A[i] @ states[0] + self.B[i] @ u[k]) for i in range(n_rules))
            else:
                states = [self.A[i] @ states[i] + self.B[i] @ u[k] for i in range(n_rules)]
        return out


def window(model, samples):
    rho = max(max(abs(np.linalg.eigvals(a))) for a in model.A) if model.order else 0.0
    if not (np.isfinite(rho) and rho < 1.0):
        settle = 2000
    elif rho <= 0.0:
        settle = 1
    else:
        t = math.ceil(math.log(0.01) / math.log(rho))
        settle = max(t, 1) if t < 2000 else 2000
    return min(samples, max(10 * model.order, settle))


def weights(y):
    sd = y.std(axis=0)
    return np.where(sd > 0, 1.0 / np.where(sd > 0, sd, 1.0), 1.0)


def residuals(model, u, y, w, p, first):
    """Weighted free-run errors from sample `first` on (earlier rows are zero)."""
    states = [p] * len(model.A) if model.shared else np.split(p, len(model.A))
    e = (y - model.simulate(u, states)) * w
    e[:first] = 0.0
    return e.ravel()


def cost(r, window_len):
    return float(r @ r) / window_len


def observability(model, gammas, w):
    """Weighted stacked observability matrix of the blend with activations gammas (W x R):
    shared state, row block k = sum_i g_i(k) C_i  prod_{j<k} sum_i g_i(j) A_i; parallel
    states, column block i holds g_i(k) C_i A_i^k."""
    n = model.order
    rows = []
    if model.shared:
        phi = np.eye(n)
        for g in gammas:
            cb = sum(gi * c for gi, c in zip(g, model.C))
            ab = sum(gi * a for gi, a in zip(g, model.A))
            rows.append((cb @ phi) * w[:, None])
            phi = ab @ phi
    else:
        powers = [np.eye(n) for _ in model.A]
        for g in gammas:
            rows.append(np.hstack([gi * (c @ p) for gi, c, p in zip(g, model.C, powers)]) * w[:, None])
            powers = [a @ p for a, p in zip(model.A, powers)]
    return np.vstack(rows)


def estimate(model, u, y):
    """numpy's initial state: (x0, window, zero cost, cost). The cost counts from sample
    s (min(s, W - 2)), and an estimate must also be no worse than zero on all the samples."""
    W = window(model, len(u))
    w = weights(y)
    uw, yw = u[:W], y[:W]
    n = model.order
    first = min(model.s, max(W - 2, 0))
    zero = np.zeros(n if model.shared else n * len(model.A))
    r0 = residuals(model, uw, yw, w, zero, first)
    c0 = cost(r0, W)
    if len(model.A) == 1:
        o = observability(model, np.ones((W, 1)), w)
        o[: first * len(w)] = 0.0
        x, *_ = np.linalg.lstsq(o, r0, rcond=None)
        candidates = [x]
    else:
        gammas = np.array([model.activations(uw[k], yw[k]) for k in range(W)])
        o = observability(model, gammas, w)
        o[: first * len(w)] = 0.0
        lin, *_ = np.linalg.lstsq(o, r0, rcond=None)
        candidates = [gauss_newton(model, uw, yw, w, p0, first) for p0 in (zero, lin)]
    best, best_cost = zero, c0
    for x in candidates:
        c = cost(residuals(model, uw, yw, w, x, first), W)
        if c <= best_cost:
            best, best_cost = x, c
    if W < len(u):
        whole = lambda x: cost(residuals(model, u, y, w, x, first), len(u))
        if whole(best) > whole(zero):
            best, best_cost = zero, c0
    return best, W, c0, best_cost


def gauss_newton(model, u, y, w, p, first, iterations=50):
    """Gauss-Newton with step halving and a central-difference Jacobian."""
    r = residuals(model, u, y, w, p, first)
    c = float(r @ r)
    scale = max(np.abs(p).max(), (1.0 / w).max(), 1e-6)
    for _ in range(iterations):
        cols = []
        for j in range(len(p)):
            h = 1e-6 * max(abs(p[j]), scale)
            e = np.zeros(len(p))
            e[j] = h
            cols.append((residuals(model, u, y, w, p + e, first) - residuals(model, u, y, w, p - e, first)) / (2 * h))
        J = np.column_stack(cols)
        step, *_ = np.linalg.lstsq(J, -r, rcond=None)
        t = 1.0
        while t > 1e-6:
            rt = residuals(model, u, y, w, p + t * step, first)
            ct = float(rt @ rt)
            if ct < c:
                break
            t /= 2
        else:
            break
        done = c - ct <= 1e-13 * c
        p, r, c = p + t * step, rt, ct
        if done:
            break
    return p


def metrics(y, yhat, first):
    out = []
    for j in range(y.shape[1]):
        a, b = y[first:, j], yhat[first:, j]
        out.append({"vaf_pct": 100 * (1 - np.var(a - b) / np.var(a)),
                    "rmse": float(np.sqrt(np.mean((a - b) ** 2)))})
    return out


def check_case(label, tmp, train, val, identify_args, vaf_tol, rel_tol):
    model_path = os.path.join(tmp, f"model-{label.replace(' ', '-')}.json")
    p = mavid("identify", train, "--inputs", "u", "--outputs", "y", "--order", "2", "--s", "4",
              "--alpha", "6", "--beta", "6", *identify_args, "-o", model_path, "--no-report")
    if p.returncode != 0:
        print(f"{label}: mavid identify failed ({p.returncode}): {p.stderr.strip()}")
        return False
    runs = {}
    for x0 in ("estimate", "zero", None):
        args = ["validate", model_path, val, "--json"] + (["--x0", x0] if x0 else [])
        p = mavid(*args)
        if p.returncode == 2 and "unexpected argument" in p.stderr:
            skip(NAME, "validate --x0 not available")
        if p.returncode != 0:
            print(f"{label}: mavid {' '.join(args)} failed ({p.returncode}): {p.stderr.strip()}")
            return False
        runs[x0] = json.loads(p.stdout)
    model = Model(model_path)
    data = np.genfromtxt(val, delimiter=",", names=True)
    u, y = data["u"].reshape(-1, 1), data["y"].reshape(-1, 1)
    x0, W, c0, c = estimate(model, u, y)
    first = runs["estimate"]["first_sample"]
    ok = True
    states = [x0] * len(model.A) if model.shared else np.split(x0, len(model.A))
    for key, start in (("estimate", states), ("zero", [np.zeros(model.order)] * len(model.A))):
        mine = metrics(y, model.simulate(u, start), first)
        theirs = runs[key]["free_run"]
        for j, (a, b) in enumerate(zip(mine, theirs)):
            dv = abs(a["vaf_pct"] - b["vaf_pct"])
            dr = abs(a["rmse"] - b["rmse"]) / max(a["rmse"], 1e-300)
            good = dv < vaf_tol and dr < rel_tol
            ok &= good
            print(f"{label} --x0 {key} y: free-run VAF numpy {a['vaf_pct']:.6f} mavid {b['vaf_pct']:.6f}, "
                  f"RMSE numpy {a['rmse']:.6g} mavid {b['rmse']:.6g} (differences {dv:.1e} points, "
                  f"{dr:.1e} relative) {'ok' if good else 'DIFFERENT'}")
    print(f"{label}: numpy x0 {np.round(x0, 6).tolist()}, window {W} samples, window cost zero {c0:.6g} "
          f"estimate {c:.6g}")
    default = runs[None].get("x0", "zero")
    if default in runs:
        same = runs[default]["free_run"] == runs[None]["free_run"]
        print(f"{label}: validate without --x0 (default {default}) gives --x0 {default}'s figures: {same}")
        ok &= same
    gain = runs["estimate"]["free_run"][0]["vaf_pct"] - runs["zero"]["free_run"][0]["vaf_pct"]
    print(f"{label}: free-run VAF gain of the estimate over zero {gain:.3f} points")
    ok &= gain > 1.0 and c < 0.5 * c0
    return ok


def main():
    if not os.path.exists(BIN):
        print(f"FAIL {NAME}: {BIN} not found (build it or set MAVID_BIN)")
        return 1
    with tempfile.TemporaryDirectory(prefix="mavid-x0-check-") as tmp:
        train, val = os.path.join(tmp, "data.csv"), os.path.join(tmp, "val.csv")
        write_csv(train, *plant_data(3000, [0.0, 0.0], 1))
        write_csv(val, *plant_data(800, [3.0, -2.0], 2))
        ok = check_case("linear", tmp, train, val, ["--antecedent", "linear"], 1e-7, 1e-8)
        ok &= check_case("fuzzy shared-state", tmp, train, val, ["--rules", "2"], 1e-5, 1e-5)
        ok &= check_case("fuzzy parallel-states", tmp, train, val,
                         ["--rules", "2", "--simulation", "parallel-states"], 1e-5, 1e-5)
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
