#!/usr/bin/env python3
"""Independent check of `mavid report` with Python's own parsers and numpy.

1. Makes a small 2-input/2-output nonlinear plant dataset with numpy (seeded), identifies a model
   with `mavid identify --split 0.7`, and writes the report with `mavid report --split 0.7
   --svg-dir --json`.
2. Parses the HTML with html.parser and checks that every non-void element is closed in order,
   every section id is present, and nothing points outside the page (no http(s) URLs, no
   scripts, no src= attributes).
3. Parses every SVG file written by --svg-dir with xml.etree (well-formed XML, an <svg> root in
   the SVG namespace, with drawn lines) and checks each figure of the JSON has its file.
4. Recomputes the held-out VAF / fit / RMSE with numpy from `mavid validate --predictions` on the
   same held-out samples and compares them with the numbers the report shows (--json).

Exit 0 on pass, 1 on failure. MAVID_BIN names the binary (default target/release/mavid).
"""

import html.parser
import json
import os
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET

import numpy as np

BIN = os.environ.get("MAVID_BIN", "target/release/mavid")
SECTIONS = ["summary", "metrics", "memberships", "activations", "hankel", "outputs",
            "residuals", "eigenvalues", "settings", "provenance", "run"]
VOID = {"meta", "br", "img", "hr", "input", "link", "col", "area", "base", "source", "wbr"}
# SVG elements plotters writes self-closed (<polyline .../>); html.parser reports them as
# start+end via handle_startendtag.


def run(args, cwd):
    p = subprocess.run([os.path.abspath(BIN) if os.path.exists(BIN) else BIN] + args, cwd=cwd,
                       capture_output=True, text=True)
    if p.returncode != 0:
        print(f"FAIL: mavid {' '.join(args)} exited {p.returncode}:\n{p.stderr}")
        sys.exit(1)
    return p.stdout


class Checker(html.parser.HTMLParser):
    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.stack = []
        self.errors = []
        self.ids = set()
        self.svgs = 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        for k, v in attrs:
            v = v or ""
            if k in ("src",) or (k == "href" and not v.startswith("#")):
                self.errors.append(f"external reference {k}={v!r}")
            if "http://" in v or "https://" in v:
                self.errors.append(f"URL in attribute {k}={v!r}")
        if tag == "script":
            self.errors.append("a <script> element")
        if tag == "svg":
            self.svgs += 1
        if tag not in VOID:
            self.stack.append(tag)

    def handle_startendtag(self, tag, attrs):
        # Self-closed: check attributes, push nothing.
        self.handle_starttag(tag, attrs)
        if tag not in VOID:
            self.stack.pop()

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes <{self.stack[-1] if self.stack else None}>")
            if tag in self.stack:
                while self.stack and self.stack.pop() != tag:
                    pass
        else:
            self.stack.pop()

    def handle_data(self, data):
        if "http://" in data or "https://" in data:
            self.errors.append("URL in text")


def metrics(y, yh):
    e = y - yh
    vaf = 100.0 * (1.0 - np.var(e) / np.var(y))
    fit = 100.0 * (1.0 - np.linalg.norm(e) / np.linalg.norm(y - y.mean()))
    rmse = float(np.sqrt(np.mean(e * e)))
    return vaf, fit, rmse


def main():
    failures = []
    with tempfile.TemporaryDirectory() as d:
        rng = np.random.default_rng(7)
        n, dt = 600, 0.02
        k = np.arange(n)
        u1 = 0.5 * np.sin(2 * np.pi * k / 25) + 0.3 * np.sin(2 * np.pi * k / 9 + 1) \
            + 0.1 * rng.standard_normal(n)
        u2 = 0.5 * np.cos(2 * np.pi * k / 31) + 0.3 * np.sin(2 * np.pi * k / 13 + 2) \
            + 0.1 * rng.standard_normal(n)
        y = np.zeros((n, 2))
        for i in range(n - 1):
            a, b = y[i]
            den = 1 + b * b
            y[i + 1] = [0.8 * a / den + u1[i], 0.5 * a * b / den + u2[i]]
        table = np.column_stack([k * dt, u1, u2, y])
        np.savetxt(os.path.join(d, "data.csv"), table, delimiter=",", header="t,u1,u2,y1,y2",
                   comments="", fmt="%.12g")
        split = int(round(n * 0.7))
        np.savetxt(os.path.join(d, "held.csv"), table[split:], delimiter=",",
                   header="t,u1,u2,y1,y2", comments="", fmt="%.12g")
        run(["identify", "data.csv", "--inputs", "u1,u2", "--outputs", "y1,y2", "--split", "0.7",
             "-o", "model.json", "--quiet"], d)
        out = json.loads(run(["report", "model.json", "data.csv", "--split", "0.7",
                              "-o", "report.html", "--svg-dir", "svg", "--json"], d))

        # 2. HTML structure.
        page = open(os.path.join(d, "report.html"), encoding="utf-8").read()
        c = Checker()
        c.feed(page)
        c.close()
        failures += c.errors
        if c.stack:
            failures.append(f"unclosed elements at the end: {c.stack}")
        for s in SECTIONS:
            if s not in c.ids:
                failures.append(f"section #{s} missing")
        if c.svgs != len(out["figures"]):
            failures.append(f"{c.svgs} inline <svg> but {len(out['figures'])} figures in --json")
        print(f"html: {len(page)} bytes, {c.svgs} inline SVGs, {len(SECTIONS)} sections, "
              f"{len(c.errors)} structure errors")

        # 3. Standalone SVG files.
        ns = "{http://www.w3.org/2000/svg}"
        for f in out["figures"]:
            p = os.path.join(d, f["svg_path"])
            try:
                root = ET.parse(p).getroot()
            except (ET.ParseError, OSError) as e:
                failures.append(f"{f['id']}: {e}")
                continue
            if root.tag != ns + "svg":
                failures.append(f"{f['id']}: root is {root.tag}, not an SVG element")
            lines = root.findall(f".//{ns}polyline") + root.findall(f".//{ns}circle")
            if len(lines) < 3:
                failures.append(f"{f['id']}: only {len(lines)} drawn elements")
        print(f"svg: {len(out['figures'])} files parsed as XML")

        # 4. Numbers: recompute the held-out metrics from validate's predictions.
        run(["validate", "model.json", "held.csv", "--predictions", "pred.csv", "--quiet"], d)
        with open(os.path.join(d, "pred.csv")) as fh:
            header = fh.readline().strip().split(",")
        pred = np.genfromtxt(os.path.join(d, "pred.csv"), delimiter=",", skip_header=1)
        col = {h: i for i, h in enumerate(header)}
        shown = {(m["output"]["name"], m["prediction"]): m for m in out["metrics"]
                 if m["dataset"] == "held-out"}
        checked = 0
        for name in ("y1", "y2"):
            for kind, suffix in (("one-step", "_one_step"), ("free-run", "_free_run")):
                ym = pred[:, col[name]]
                yh = pred[:, col[name + suffix]]
                ok = np.isfinite(pred[:, col[name + "_one_step"]])  # samples k >= s
                vaf, fit, rmse = metrics(ym[ok], yh[ok])
                m = shown.get((name, kind))
                if m is None:
                    failures.append(f"report shows no held-out {kind} metrics for {name}")
                    continue
                for label, ours, theirs in (("VAF", vaf, m["vaf_pct"]), ("fit", fit, m["fit_pct"]),
                                            ("RMSE", rmse, m["rmse"])):
                    if not abs(ours - theirs) <= 1e-6 * max(1.0, abs(ours)):
                        failures.append(f"held-out {kind} {label} of {name}: numpy {ours:.6f}, "
                                        f"report {theirs:.6f}")
                checked += 1
                print(f"held-out {name} {kind}: VAF numpy {vaf:.4f} % vs report {m['vaf_pct']:.4f} %")
        if checked != 4:
            failures.append(f"only {checked} of 4 metric rows compared")

    if failures:
        for f in failures:
            print("FAIL:", f)
        return 1
    print("report_html: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
