#!/usr/bin/env python3
"""Acceptance-rule calibration from `embedmatch eval` outputs.

Reads the per-frame records of one method from calibration runs (pooled) and any
number of validation runs, and prints, for each window-vote threshold, the share of
correct-prior frames accepted, the share of accepted fixes within 2 m and the wrong
priors accepted, per run. A fix counts as accepted when its surface allowed
acceptance (`eligible`: a second peak measured, converged, off the e_max rim) and
its `votes` (share of windows whose own best node is within the exclusion radius
of the fix) reach the threshold. The threshold marked `<-` is the lowest one at
which the pooled calibration runs reach --precision with no wrong prior accepted.

    tools/calibrate_rule.py CAL/eval.json [CAL2/eval.json ...] [--validate VAL/eval.json ...]
        [--method embedmatch-search] [--precision 0.98] [--peak-at VOTES | --margin-z]
        [--write-rule RULE.json]

`--peak-at VOTES` sweeps the least MEA at the fix (how much the frame must look
like the map) on top of votes >= VOTES; `--margin-z` sweeps the older (margin, z)
pair instead and prints its frontier.

`--write-rule RULE.json` writes the marked rule as an acceptance rule file for
`embedmatch align|eval|fly|figures --accept-rule RULE.json`, naming the embedder
and window of the calibration runs (which must agree); without a marked
threshold nothing is written and the exit status is 1.
Standard library only.
"""
import argparse
import json
import os


def load(path, method):
    rows = []
    for r in json.load(open(path))["per_frame"]:
        d = r["detail"]
        if r["method"] != method or not isinstance(d, dict) or "margin" not in d:
            continue
        if "votes" not in d:
            raise SystemExit(f"{path}: no 'votes' field (written by an older embedmatch eval)")
        votes = d["votes"] if d["votes"] is not None else -1.0
        rows.append(
            (d["margin"], d["z"], votes, r["error_m"], r["wrong_prior"], d["eligible"], d["score"])
        )
    if not rows:
        raise SystemExit(f"{path}: no records of method {method}")
    return rows


def stats(rows, accept):
    acc = [r for r in rows if r[5] and accept(r)]
    correct = sum(1 for r in rows if not r[4])
    share = sum(1 for r in acc if not r[4]) / max(correct, 1)
    prec = sum(1 for r in acc if not r[4] and r[3] is not None and r[3] <= 2.0) / max(len(acc), 1)
    wrong = sum(1 for r in acc if r[4])
    return share, prec, wrong, len(acc)


def fmt(s):
    share, prec, wrong, _ = s
    return "%3.0f %% %5.1f %% %d" % (100 * share, 100 * prec, wrong)


def threshold_table(cal, val, names, target, header, thresholds, rule_at):
    """One row per threshold t of `rule_at(t)`; marks the lowest at which the
    pooled calibration runs reach `target` with no wrong prior accepted."""
    print(header + " | " + " | ".join(names) + "   (accepted, within 2 m, wrong priors)")
    marked = None
    for t in thresholds:
        rule = rule_at(t)
        c = stats(cal, rule)
        mark = ""
        if marked is None and c[1] >= target and c[2] == 0 and c[3] >= 5:
            mark, marked = "  <-", (t, c)
        cols = [fmt(c)] + [fmt(stats(v, rule)) for v in val]
        print(f"{t:.2f}  | " + " | ".join(cols) + mark)
    return marked


def votes_table(cal, val, names, target):
    return threshold_table(cal, val, names, target, "votes", [i / 100 for i in range(20, 66, 2)],
                    lambda t: lambda r: r[2] >= t)


def peak_table(cal, val, names, target, votes):
    return threshold_table(cal, val, names, target, f"peak (votes >= {votes:.2f})",
                    [i / 100 for i in range(55, 76)],
                    lambda t: lambda r: r[2] >= votes and r[6] >= t)


def margin_z_frontier(cal, val):
    frontier = []
    for i in range(0, 41):
        m = 0.005 * i
        for j in range(0, 23):
            z = 0.5 + 0.25 * j
            share, prec, wrong, n = stats(cal, lambda r: r[0] >= m and r[1] >= z)
            if wrong == 0 and n >= 5:
                frontier.append((share, prec, m, z))
    frontier.sort(key=lambda f: (-f[0], -f[1]))
    best = -1.0
    print("calibration: accepted  within 2 m  margin    z   | validation: accepted, within 2 m, wrong priors")
    for share, prec, m, z in frontier:
        if prec > best + 1e-12:
            best = prec
            v = "  ".join(fmt(stats(r, lambda q: q[0] >= m and q[1] >= z)) for r in val)
            print(f"             {100 * share:5.1f} %    {100 * prec:5.1f} %    {m:.3f}  {z:4.2f} | {v}")


def run_field(paths):
    """The (embedder, window_m) the eval runs were made with; they must agree."""
    seen = set()
    for p in paths:
        doc = json.load(open(p))
        if "window_m" not in doc:
            raise SystemExit(f"{p}: no 'window_m' (written by an older embedmatch eval)")
        seen.add((doc["embedder"], float(doc["window_m"])))
    if len(seen) != 1:
        raise SystemExit("calibration runs come from different fields: " + ", ".join(
            f"{e} {w:g} m" for e, w in sorted(seen)))
    return seen.pop()


def write_rule(path, paths, bars, marked, target):
    embedder, window_m = run_field(paths)
    t, (share, prec, wrong, n) = marked
    doc = {
        "format": "embedmatch-accept-rule",
        "version": 1,
        "embedder": embedder,
        "window_m": window_m,
        "align": bars,
        "measured": (
            f"tools/calibrate_rule.py on {', '.join(paths)}: the lowest threshold reaching "
            f"{100 * target:.1f} % within 2 m with no wrong prior; accepted {100 * share:.1f} % "
            f"of correct priors ({n} fixes), {100 * prec:.1f} % within 2 m"
        ),
    }
    tmp = path + ".partial"
    with open(tmp, "w") as f:
        json.dump(doc, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)
    print(f"wrote {path}: {json.dumps(bars)}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("calibration", nargs="+")
    ap.add_argument("--validate", nargs="*", default=[])
    ap.add_argument("--method", default="embedmatch-search")
    ap.add_argument("--precision", type=float, default=0.98)
    ap.add_argument("--margin-z", action="store_true")
    ap.add_argument("--peak-at", type=float, metavar="VOTES",
                    help="sweep the least MEA at the fix, with votes >= VOTES")
    ap.add_argument("--write-rule", metavar="RULE.json",
                    help="write the marked rule as an acceptance rule file")
    a = ap.parse_args()
    if a.write_rule and a.margin_z:
        raise SystemExit("--write-rule: --margin-z prints a frontier, not one rule; "
                         "write the chosen pair into a rule file by hand")
    cal = [row for p in a.calibration for row in load(p, a.method)]
    val = [load(p, a.method) for p in a.validate]
    names = ["calibration (pooled)"] + a.validate
    if a.margin_z:
        margin_z_frontier(cal, val)
        return
    if a.peak_at is not None:
        marked = peak_table(cal, val, names, a.precision, a.peak_at)
        bars = marked and {"min_votes": a.peak_at, "min_peak": marked[0]}
    else:
        marked = votes_table(cal, val, names, a.precision)
        bars = marked and {"min_votes": marked[0]}
    if a.write_rule:
        if marked is None:
            raise SystemExit(f"--write-rule: no threshold reaches {100 * a.precision:.1f} % "
                             "within 2 m with no wrong prior on the calibration runs; nothing written")
        write_rule(a.write_rule, a.calibration, bars, marked, a.precision)


if __name__ == "__main__":
    main()
