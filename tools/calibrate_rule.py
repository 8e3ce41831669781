#!/usr/bin/env python3
"""Acceptance-rule calibration from `embedmatch eval` outputs.

Reads the per-frame records of one method from a calibration run and any number of
validation runs, and prints the (margin, z) thresholds on the precision/acceptance
frontier of the calibration run that accept no wrong prior, each with what it gives
on the validation runs. A fix counts as accepted when its surface allowed acceptance
(`eligible`: a second peak measured, converged, off the e_max rim) and it passes the
thresholds; precision is the share of accepted fixes within 2 m.

    tools/calibrate_rule.py CAL/eval.json [VAL/eval.json ...] [--method embedmatch-search]

Standard library only.
"""
import argparse
import json


def load(path, method):
    rows = []
    for r in json.load(open(path))["per_frame"]:
        d = r["detail"]
        if r["method"] != method or not isinstance(d, dict) or "margin" not in d:
            continue
        if "eligible" not in d:
            raise SystemExit(f"{path}: no 'eligible' field (written by an older embedmatch eval)")
        rows.append((d["margin"], d["z"], r["error_m"], r["wrong_prior"], d["eligible"]))
    if not rows:
        raise SystemExit(f"{path}: no records of method {method}")
    return rows


def stats(rows, m, z):
    acc = [r for r in rows if r[4] and r[0] >= m and r[1] >= z]
    correct = [r for r in rows if not r[3]]
    share = sum(1 for r in acc if not r[3]) / max(len(correct), 1)
    prec = sum(1 for r in acc if r[2] is not None and r[2] <= 2.0) / max(len(acc), 1)
    wrong = sum(1 for r in acc if r[3])
    return share, prec, wrong, len(acc)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("calibration")
    ap.add_argument("validation", nargs="*")
    ap.add_argument("--method", default="embedmatch-search")
    a = ap.parse_args()
    cal = load(a.calibration, a.method)
    val = [load(p, a.method) for p in a.validation]
    frontier = []
    for i in range(0, 41):
        m = 0.005 * i
        for j in range(0, 23):
            z = 0.5 + 0.25 * j
            share, prec, wrong, n = stats(cal, m, z)
            if wrong == 0 and n >= 5:
                frontier.append((share, prec, m, z))
    frontier.sort(key=lambda f: (-f[0], -f[1]))
    best = -1.0
    print("calibration: accepted  within 2 m  margin    z   | validation: accepted, within 2 m, wrong priors")
    for share, prec, m, z in frontier:
        if prec > best + 1e-12:
            best = prec
            v = "  ".join("%3.0f %%, %5.1f %%, %d" % (100 * s, 100 * p, w) for s, p, w, _ in (stats(r, m, z) for r in val))
            print(f"             {100 * share:5.1f} %    {100 * prec:5.1f} %    {m:.3f}  {z:4.2f} | {v}")


if __name__ == "__main__":
    main()
