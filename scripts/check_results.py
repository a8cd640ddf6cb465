#!/usr/bin/env python3
"""Recompute a run's paired differences and verdicts from its curves.csv, independently of the
Rust code, and compare them with what the run wrote.

    python3 scripts/check_results.py run runs/cp               # a `reproduce` folder
    python3 scripts/check_results.py study runs/studies/readings-cp

Only the standard library. Per seed, a curve's initial value is its first point, its final value
its last, its area the trapezoidal mean over the iterations. A paired difference is, per seed,
one curve's value minus another's; its interval is the mean ± t(0.975, n−1)·s/√n, with the t
quantile computed here by integrating Student's density. A share (episodes in bounds) gets
Wilson's score interval on the effective number of episodes, n_eff = p(1 − p)/v with v the
variance of the mean over seeds, at most the episodes counted, with the same t quantile; every
share's interval must lie within [0, 1]. Exits 1 on any disagreement.
"""

import csv
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

TOLERANCE = 1e-9  # relative: both sides compute the same sums in double precision


def t975(df):
    """The 97.5% quantile of Student's t: bisection on the CDF, the density integrated by
    Simpson's rule (2,000 panels; the error is far below 1e-10 for df ≥ 1 on [0, 13])."""
    log_c = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)

    def cdf(t):
        n = 2000
        h = t / n
        f = lambda x: math.exp(log_c - (df + 1) / 2 * math.log1p(x * x / df))
        s = f(0) + f(t) + sum((4 if i % 2 else 2) * f(i * h) for i in range(1, n))
        return 0.5 + s * h / 3

    lo, hi = 0.0, 20.0 if df > 1 else 64.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cdf(mid) < 0.975 else (lo, mid)
    return 0.5 * (lo + hi)


def interval(values):
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return {"mean": mean, "low": mean, "high": mean, "n": n}
    var = sum((v - mean) ** 2 for v in values) / (n - 1)
    half = t975(n - 1) * math.sqrt(var / n)
    return {"mean": mean, "low": mean - half, "high": mean + half, "n": n}


def share_interval(values, count):
    """Wilson's score interval of a share over seeds (see the module's doc)."""
    n = len(values)
    p = sum(values) / n
    if n < 2:
        return {"mean": p, "low": p, "high": p, "n": n}
    var = sum((v - p) ** 2 for v in values) / ((n - 1) * n)
    events = n * max(count, 1)
    n_eff = min(p * (1 - p) / var, events) if var > 0 else events
    n_eff = max(n_eff, sys.float_info.min)
    t = t975(n - 1)
    t2 = t * t
    centre = (p + t2 / (2 * n_eff)) / (1 + t2 / n_eff)
    half = t / (1 + t2 / n_eff) * math.sqrt(p * (1 - p) / n_eff + t2 / (4 * n_eff * n_eff))
    return {"mean": p, "low": min(max(centre - half, 0.0), p), "high": max(min(centre + half, 1.0), p), "n": n}


def read_in_bounds(folder):
    """Per (curve, seed), the share of episodes in bounds at the first and the last point."""
    points = defaultdict(list)
    with open(Path(folder) / "curves.csv", newline="") as f:
        for row in csv.DictReader(f):
            points[(row["curve"], int(row["seed"]))].append((int(row["iteration"]), float(row["in_bounds"])))
    return {key: (min(pts)[1], max(pts)[1]) for key, pts in points.items()}


def read_curves(folder):
    points = defaultdict(list)
    with open(Path(folder) / "curves.csv", newline="") as f:
        for row in csv.DictReader(f):
            points[(row["curve"], int(row["seed"]))].append((int(row["iteration"]), float(row["avg_reward"])))
    measures = {}
    for key, pts in points.items():
        pts.sort()
        span = pts[-1][0] - pts[0][0]
        if len(pts) < 2:
            area = pts[0][1]
        else:
            area = sum(0.5 * (a[1] + b[1]) * (b[0] - a[0]) for a, b in zip(pts, pts[1:])) / span
        measures[key] = {"initial": pts[0][1], "final": pts[-1][1], "area": area}
    return measures


def paired(measures, name, base):
    seeds = sorted(s for (c, s) in measures if c == name)
    if seeds != sorted(s for (c, s) in measures if c == base):
        raise SystemExit(f"curves {name} and {base} do not have the same seeds")
    return {
        m: interval([measures[(name, s)][m] - measures[(base, s)][m] for s in seeds])
        for m in ("initial", "final", "area")
    }


class Checker:
    def __init__(self):
        self.failures = 0
        self.checked = 0

    def close(self, what, got, want):
        self.checked += 1
        scale = max(1.0, abs(want))
        if not (abs(got - want) <= TOLERANCE * scale):
            self.failures += 1
            print(f"MISMATCH {what}: written {got!r}, recomputed {want!r}")

    def interval(self, what, written, recomputed):
        for key in ("mean", "low", "high"):
            self.close(f"{what}.{key}", written[key], recomputed[key])
        if written["n"] != recomputed["n"]:
            self.failures += 1
            print(f"MISMATCH {what}.n: {written['n']} vs {recomputed['n']}")

    def within(self, what, share):
        self.checked += 1
        if not (0.0 <= share["low"] <= share["mean"] <= share["high"] <= 1.0):
            self.failures += 1
            print(f"OUT OF RANGE {what}: a share's interval {share} leaves [0, 1]")

    def equal(self, what, got, want):
        self.checked += 1
        if got != want:
            self.failures += 1
            print(f"MISMATCH {what}: written {got!r}, recomputed {want!r}")


REQUIRED = {"pg", "own_alpha", "random_basis"}


def check_run(folder, checker):
    summary = json.loads((Path(folder) / "summary.json").read_text())
    measures = read_curves(folder)
    names = {c for (c, _) in measures}
    missing = REQUIRED - names
    if missing:
        checker.failures += 1
        print(f"MISSING curves in {folder}: {sorted(missing)}")
        return
    for d in summary["paired_differences"]:
        recomputed = paired(measures, d["curve"], "pg")
        for m in ("initial", "final", "area"):
            checker.interval(f"{folder}: {d['curve']} − pg {m}", d[m], recomputed[m])
    config = summary["configuration"]
    episodes = config["tasks"] * config["evaluation"]["episodes"]
    bounds = read_in_bounds(folder)
    for b in summary["in_bounds"]:
        seeds = sorted(s for (c, s) in bounds if c == b["curve"])
        for m, i in (("initial", 0), ("final", 1)):
            recomputed = share_interval([bounds[(b["curve"], s)][i] for s in seeds], episodes)
            checker.interval(f"{folder}: in_bounds {b['curve']} {m}", b[m], recomputed)
            checker.within(f"{folder}: in_bounds {b['curve']} {m}", b[m])
    top = summary["transfer_curve"]
    controls = {"beyond_own_alpha": "own_alpha", "beyond_random_basis": "random_basis"}
    for row in summary["transfer"]:
        recomputed = paired(measures, top, controls[row["curve"]])
        for m in ("initial", "final", "area"):
            checker.interval(f"{folder}: {row['curve']} {m}", row[m], recomputed[m])


def claim(d):
    if d["n"] < 2:
        return None
    return "yes" if d["low"] > 0 else ("no, below" if d["high"] < 0 else "no, interval contains zero")


def source(own, random):
    if own["low"] > 0 and random["low"] > 0:
        return "transfer (above own α and a random basis)"
    if own["low"] > 0:
        return "above own α but not above a random basis (confinement, not knowledge)"
    if own["high"] < 0:
        return "below own α"
    return "no transfer beyond own α"


def check_study(folder, checker):
    study = json.loads((Path(folder) / "study.json").read_text())
    for row in study["rows"]:
        sub = Path(folder) / row["variant"]
        check_run(sub, checker)
        measures = read_curves(sub)
        expected = {"pg", "pgella_10", "pgella_30", "pgella_50", "pgella_100", "own_alpha", "random_basis"}
        names = {c for (c, _) in measures}
        if not expected <= names:
            checker.failures += 1
            print(f"{sub}: curves.csv lacks {sorted(expected - names)}")
        top = row["transfer_curve"]
        vs_pg = paired(measures, top, "pg")
        own = paired(measures, top, "own_alpha")
        rnd = paired(measures, top, "random_basis")
        checker.interval(f"{row['variant']}: jumpstart", row["jumpstart"], vs_pg["initial"])
        checker.interval(f"{row['variant']}: final_vs_enac", row["final_vs_enac"], vs_pg["final"])
        checker.interval(f"{row['variant']}: area_vs_enac", row["area_vs_enac"], vs_pg["area"])
        for m in ("initial", "final", "area"):
            checker.interval(f"{row['variant']}: beyond_own_alpha {m}", row["beyond_own_alpha"][m], own[m])
            checker.interval(f"{row['variant']}: beyond_random_basis {m}", row["beyond_random_basis"][m], rnd[m])
        if vs_pg["initial"]["n"] < 2:
            verdict = "one seed: no verdict"
        else:
            verdict = (
                f"jumpstart over eNAC: {claim(vs_pg['initial'])}; final over eNAC: {claim(vs_pg['final'])}; "
                f"start: {source(own['initial'], rnd['initial'])}; end: {source(own['final'], rnd['final'])}"
            )
        checker.equal(f"{row['variant']}: verdict", row["verdict"], verdict)
        summary = json.loads((sub / "summary.json").read_text())
        enac = next(b for b in summary["in_bounds"] if b["curve"] == "pg")
        checker.interval(f"{row['variant']}: enac_in_bounds_final", row["enac_in_bounds_final"], enac["final"])
        checker.within(f"{row['variant']}: enac_in_bounds_final", row["enac_in_bounds_final"])
        if "start: transfer" in row["verdict"] and own["initial"]["low"] <= 0:
            checker.failures += 1
            print(f"{row['variant']}: claims transfer with beyond own α containing zero")


def main():
    if len(sys.argv) != 3 or sys.argv[1] not in ("run", "study"):
        raise SystemExit(__doc__)
    checker = Checker()
    (check_run if sys.argv[1] == "run" else check_study)(sys.argv[2], checker)
    print(f"{checker.checked} values checked, {checker.failures} disagreements")
    sys.exit(1 if checker.failures else 0)


if __name__ == "__main__":
    main()
