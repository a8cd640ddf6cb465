#!/usr/bin/env python3
"""Recompute a run's paired differences and verdicts from its curves.csv, independently of the
Rust code, and compare them with what the run wrote.

    python3 scripts/check_results.py run runs/cp               # a `reproduce` folder
    python3 scripts/check_results.py study runs/studies/readings-cp

Only the standard library. Per seed, a curve's initial value is its first point, its final value
its last, its area the trapezoidal mean over the iterations. A paired difference is, per seed,
one curve's value minus another's; its interval is the mean ± t(0.975, n−1)·s/√n, with the t
quantile computed here from Student's CDF by the incomplete beta function. A study's verdicts are recomputed
too: four-way (transfer, negative, equivalent within the study's margin, inconclusive), the
tests Holm-adjusted over the study's family (SPEC.md §5, "Verdicts"). A share (episodes in bounds) gets
Wilson's score interval on the effective number of episodes, n_eff = p(1 − p)/v with v the
variance of the mean over seeds, at most the episodes counted, with the same t quantile; every
share's interval must lie within [0, 1]. A run's diagnostics (SPEC.md §6) are recomputed from
learned.json and curves_by_task.csv: every task's ‖α − θ‖²_Γ and ĝᵀ(θ − α) from its Γ(t), ĝ(t),
α(t) and start, and their means, the noise and the gap to standard eNAC's end over seeds (a gap
to an optimum, on lq, is left to scripts/check_lq.py's closed form). Exits 1 on any disagreement.
"""

import csv
import functools
import json
import math
import re
import sys
from collections import defaultdict
from pathlib import Path

TOLERANCE = 1e-9  # relative: both sides compute the same sums in double precision


def incomplete_beta(a, b, x):
    """The regularized incomplete beta function I_x(a, b), by its continued fraction (modified
    Lentz; Press et al., Numerical Recipes, 6.4), to about 1e-14."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    front = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x))
    if x > (a + 1) / (a + b + 2):
        return 1.0 - incomplete_beta(b, a, 1.0 - x)
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    f = d
    for m in range(1, 10_000):
        for numerator in (m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
                          -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))):
            d = 1.0 + numerator * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + numerator / c
            c = c if abs(c) > tiny else tiny
            f *= c * d
        if abs(c * d - 1.0) < 1e-15:
            break
    return front * f / a


def t_cdf(t, df):
    """Student's t CDF, from the incomplete beta function: P(T > |t|) = I_{df/(df+t²)}(df/2, 1/2)/2."""
    tail = 0.5 * incomplete_beta(df / 2, 0.5, df / (df + t * t))
    return 1.0 - tail if t >= 0 else tail


@functools.lru_cache(maxsize=None)
def t_quantile(p, df):
    lo, hi = 0.0, 20.0 if df > 1 else 64.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if t_cdf(mid, df) < p else (lo, mid)
    return 0.5 * (lo + hi)


def t975(df):
    """The 97.5% quantile of Student's t, by bisection on the CDF."""
    return t_quantile(0.975, df)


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


LEVEL, POWER, MAX_SEEDS = 0.05, 0.8, 100_000


def standard_error(d):
    return 0.0 if d["n"] < 2 else (d["high"] - d["mean"]) / t975(d["n"] - 1)


def p_values(d, margin):
    if d["n"] < 2:
        return 1.0, (None if margin is None else 1.0)
    se, df = standard_error(d), d["n"] - 1
    if se == 0.0:
        return (1.0 if d["mean"] == 0 else 0.0), (None if margin is None else (0.0 if abs(d["mean"]) < margin else 1.0))
    zero = 2 * (1 - t_cdf(abs(d["mean"] / se), df))
    if margin is None:
        return zero, None
    return zero, max(1 - t_cdf((d["mean"] + margin) / se, df), 1 - t_cdf((margin - d["mean"]) / se, df))


def holm(p):
    m = len(p)
    order = sorted(range(m), key=lambda i: p[i])
    adjusted, running = [0.0] * m, 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return adjusted


def judge(family, margin):
    """Four-way verdicts of a family of paired differences (SPEC.md §5, "Verdicts")."""
    p = [p_values(d, margin) for d in family]
    zero = holm([x[0] for x in p])
    equivalence = None if margin is None else holm([x[1] for x in p])
    out = []
    for i, d in enumerate(family):
        eq = None if equivalence is None else equivalence[i]
        if d["n"] >= 2 and zero[i] < LEVEL and d["mean"] > 0:
            verdict = "transfer"
        elif d["n"] >= 2 and zero[i] < LEVEL and d["mean"] < 0:
            verdict = "negative"
        elif d["n"] >= 2 and eq is not None and eq < LEVEL:
            verdict = "equivalent"
        else:
            verdict = "inconclusive"
        df = max(d["n"], 2) - 1
        se = standard_error(d)
        seeds = None
        if margin is not None and d["n"] >= 2:
            sd = se * math.sqrt(d["n"])
            detects = lambda n: (t975(n - 1) + t_quantile(POWER, n - 1)) * sd / math.sqrt(n) <= margin
            if detects(MAX_SEEDS):
                lo, hi = 2, MAX_SEEDS  # the smallest n that detects lies in [lo, hi]
                while lo < hi:
                    mid = (lo + hi) // 2
                    lo, hi = (lo, mid) if detects(mid) else (mid + 1, hi)
                seeds = lo
        out.append({"verdict": verdict, "p_zero": p[i][0], "p_zero_holm": zero[i], "p_equivalence": p[i][1],
                    "p_equivalence_holm": eq, "minimum_detectable": (t975(df) + t_quantile(POWER, df)) * se,
                    "seeds_needed": seeds})
    return out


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
    vs_pg = paired(measures, top, "pg")
    family = [("jumpstart", vs_pg["initial"]), ("final_vs_enac", vs_pg["final"])]
    for row in summary["transfer"]:
        recomputed = paired(measures, top, controls[row["curve"]])
        for m in ("initial", "final", "area"):
            checker.interval(f"{folder}: {row['curve']} {m}", row[m], recomputed[m])
        family += [(f"{row['curve']}_initial", recomputed["initial"]), (f"{row['curve']}_final", recomputed["final"])]
    margin = None if summary.get("verdict_margin") is None else summary["verdict_margin"]["margin"]
    judged = judge([d for _, d in family], margin)
    written = summary.get("verdicts", [])
    checker.equal(f"{folder}: the verdicts' differences", [w["difference"] for w in written], [n for n, _ in family])
    for w, want in zip(written, judged):
        what = f"{folder}: {w['difference']} verdict"
        checker.equal(what, w["verdict"], want["verdict"])
        for key in ("p_zero", "p_zero_holm", "p_equivalence", "p_equivalence_holm"):
            near(checker, f"{what} {key}", w[key], want[key], 1e-6)
    check_diagnostics(folder, summary, checker)


def fraction_name(fraction):
    percent = f"{fraction * 100:.6f}".rstrip("0").rstrip(".")
    return f"pgella_{percent}"


def check_diagnostics(folder, summary, checker):
    """learned.json's per-task projection and first-order terms from its Γ(t), ĝ(t), α(t) and
    starts, and summary.json's diagnostics from them and the curves (SPEC.md §6)."""
    written = summary.get("diagnostics")
    if written is None:
        return
    learned = json.loads((Path(folder) / "learned.json").read_text())
    enac_end = {}
    with open(Path(folder) / "curves_by_task.csv", newline="") as f:
        for row in csv.DictReader(f):
            if row["curve"] == "pg":
                key = (int(row["seed"]), int(row["task"]))
                it = int(row["iteration"])
                if key not in enac_end or it > enac_end[key][0]:
                    enac_end[key] = (it, float(row["avg_reward"]))

    def terms(snapshot, seed, diagnostics):
        quad, linear = [], []
        for task, diag in zip(snapshot["tasks"], diagnostics["tasks"]):
            alpha, theta = seed["own_alpha"][task["task"]], task["theta"]
            e = [a - b for a, b in zip(alpha, theta)]
            gamma = diag["hessian"]
            q = sum(e[r] * gamma[r][c] * e[c] for r in range(len(e)) for c in range(len(e)))
            g = sum(gi * (b - a) for gi, a, b in zip(diag["gradient"], alpha, theta))
            checker.close(f"{folder}: seed {seed['seed_index']} task {task['task']} projection", task["projection"], q)
            checker.close(f"{folder}: seed {seed['seed_index']} task {task['task']} first_order", task["first_order"], g)
            quad.append(q)
            linear.append(g)
        return sum(quad) / len(quad), sum(linear) / len(linear)

    per_seed = defaultdict(list)
    for seed in learned["seeds"]:
        diagnostics = seed["diagnostics"]
        top = next(f for f in seed["fractions"] if fraction_name(f["fraction"]) == summary["transfer_curve"])
        projection, first_order = terms(top, seed, diagnostics)
        random_projection, random_first_order = terms(seed["random_basis"], seed, diagnostics)
        noise = [t["alpha_noise"] for t in diagnostics["tasks"] if t["alpha_noise"] is not None]
        per_seed["alpha_noise"].append(sum(noise) / len(noise))
        per_seed["projection"].append(projection)
        per_seed["first_order"].append(first_order)
        per_seed["random_projection"].append(random_projection)
        per_seed["random_first_order"].append(random_first_order)
        if written["gap_reference"] == "enac_end":
            gaps = [enac_end[(seed["seed_index"], t["task"])][1] - t["value"] for t in diagnostics["tasks"]]
            per_seed["gap"].append(sum(gaps) / len(gaps))
            per_seed["noise_share"].append(per_seed["alpha_noise"][-1] / per_seed["gap"][-1])
    for key, values in per_seed.items():
        checker.interval(f"{folder}: diagnostics {key}", written[key], interval(values))


def check_study(folder, checker):
    study = json.loads((Path(folder) / "study.json").read_text())
    family = []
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
        family.extend([vs_pg["initial"], vs_pg["final"], own["initial"], own["final"], rnd["initial"], rnd["final"]])
        summary = json.loads((sub / "summary.json").read_text())
        enac = next(b for b in summary["in_bounds"] if b["curve"] == "pg")
        checker.interval(f"{row['variant']}: enac_in_bounds_final", row["enac_in_bounds_final"], enac["final"])
        checker.within(f"{row['variant']}: enac_in_bounds_final", row["enac_in_bounds_final"])
    check_verdicts(study, family, checker)


def near(checker, what, got, want, tolerance):
    """p-values and detectable effects: the t CDF here is integrated, not statrs', so 1e-6."""
    checker.checked += 1
    if (got is None) != (want is None) or (got is not None and abs(got - want) > tolerance):
        checker.failures += 1
        print(f"MISMATCH {what}: written {got!r}, recomputed {want!r}")


def check_verdicts(study, family, checker):
    margin = None if study.get("margin") is None else study["margin"]["margin"]
    judged = judge(family, margin)
    names = ["jumpstart", "final_vs_enac", ("beyond_own_alpha", 0), ("beyond_own_alpha", 1),
             ("beyond_random_basis", 0), ("beyond_random_basis", 1)]
    for r, row in enumerate(study["rows"]):
        written = row.get("verdicts")
        if written is None:
            checker.failures += 1
            print(f"{row['variant']}: no verdicts")
            continue
        for k, name in enumerate(names):
            w = written[name] if isinstance(name, str) else written[name[0]][name[1]]
            want = judged[6 * r + k]
            what = f"{row['variant']}: {name} verdict"
            checker.equal(what, w["verdict"], want["verdict"])
            for key in ("p_zero", "p_zero_holm", "p_equivalence", "p_equivalence_holm"):
                near(checker, f"{what} {key}", w[key], want[key], 1e-6)
            near(checker, f"{what} minimum_detectable", w["minimum_detectable"], want["minimum_detectable"],
                 1e-6 * abs(want["minimum_detectable"]) + 1e-15)
            if (w["seeds_needed"] is None) != (want["seeds_needed"] is None) or (
                    w["seeds_needed"] is not None and abs(w["seeds_needed"] - want["seeds_needed"]) > 1):
                checker.failures += 1
                print(f"MISMATCH {what} seeds_needed: {w['seeds_needed']} vs {want['seeds_needed']}")
        # The one-line verdict's words (the numbers of an inconclusive one checked above).
        words = re.sub(r" \(detectable:[^)]*\)", "", row["verdict"])
        if row["jumpstart"]["n"] < 2:
            expected = "one seed: no verdict"
        else:
            claim = lambda v: {"transfer": "above", "negative": "below"}.get(v, v)
            j = [x["verdict"] for x in judged[6 * r: 6 * r + 6]]
            expected = (f"jumpstart over eNAC: {claim(j[0])}; final over eNAC: {claim(j[1])}; "
                        f"beyond own α: start {j[2]}, end {j[3]}; beyond random basis: start {j[4]}, end {j[5]}")
        checker.equal(f"{row['variant']}: one-line verdict", words, expected)


def main():
    if len(sys.argv) != 3 or sys.argv[1] not in ("run", "study"):
        raise SystemExit(__doc__)
    checker = Checker()
    (check_run if sys.argv[1] == "run" else check_study)(sys.argv[2], checker)
    print(f"{checker.checked} values checked, {checker.failures} disagreements")
    sys.exit(1 if checker.failures else 0)


if __name__ == "__main__":
    main()
