#!/usr/bin/env python3
"""Recompute, from a run's learned.json alone, the closed-form J of every curve's start on `lq`
and compare it with curves_by_task.csv at iteration 0, independently of the Rust code.

    python3 scripts/check_lq.py DIR      # a `reproduce lq` folder (or a study variant's)

For each seed and task, learned.json records the task's A, W and S0 and the planted span U of
the run; the starts are initial_theta (standard eNAC, `pg`), each fraction's theta
(`pgella_<percent>`), own_alpha and random_basis's theta. With u = K x + b + ε (K, b read from
θ in the layout of features [x, 1]: action j's weights θ[j(p+1) .. j(p+1)+p], its bias
θ[j(p+1)+p]), μ₀ = 0, Σ₀ = S0, μ_{h+1} = (A+K) μ_h + b, Σ_{h+1} = (A+K) Σ_h (A+K)ᵀ + diag(σ²) + W:
J = −(1/H) Σ_{h=1..H} (tr Σ_h + ‖μ_h‖²). Also checks that every A lies in the span of U and
that theta_star = −A. Only the standard library; exits 1 on any disagreement over 1e-6.
"""

import csv
import json
import sys
from pathlib import Path

TOLERANCE = 1e-6


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(len(b))) for j in range(len(b[0]))] for i in range(len(a))]


def transpose(a):
    return [list(r) for r in zip(*a)]


def closed_form(a, w, s0, theta, sigma, horizon):
    p = len(a)
    gain = [theta[j * (p + 1): j * (p + 1) + p] for j in range(p)]
    bias = [theta[j * (p + 1) + p] for j in range(p)]
    closed = [[a[i][k] + gain[i][k] for k in range(p)] for i in range(p)]
    mean = [0.0] * p
    cov = [row[:] for row in s0]
    total = 0.0
    for _ in range(horizon):
        mean = [sum(closed[i][k] * mean[k] for k in range(p)) + bias[i] for i in range(p)]
        cov = matmul(matmul(closed, cov), transpose(closed))
        for i in range(p):
            for j in range(p):
                cov[i][j] += w[i][j] + (sigma[i] ** 2 if i == j else 0.0)
        total += sum(cov[i][i] for i in range(p)) + sum(m * m for m in mean)
    return -total / horizon


def main():
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    folder = Path(sys.argv[1])
    learned = json.loads((folder / "learned.json").read_text())
    summary = json.loads((folder / "summary.json").read_text())
    if learned["domain"] != "lq":
        raise SystemExit(f"{folder}: not an lq run")
    config = summary["configuration"]
    sigma, horizon = config["policy"]["sigma"], config["evaluation"]["horizon"]
    starts = {}
    with open(folder / "curves_by_task.csv", newline="") as f:
        for row in csv.DictReader(f):
            if int(row["iteration"]) == 0:
                starts[(row["curve"], int(row["seed"]), int(row["task"]))] = float(row["avg_reward"])
    checked = failures = 0

    def close(what, got, want):
        nonlocal checked, failures
        checked += 1
        if abs(got - want) > TOLERANCE * max(1.0, abs(want)):
            failures += 1
            print(f"MISMATCH {what}: {got!r} vs {want!r}")

    for entry in learned["seeds"]:
        s = entry["seed_index"]
        span = [sum(u, []) for u in entry["family"]["u"]]
        thetas = {"pg": entry["initial_theta"], "own_alpha": entry["own_alpha"], "random_basis": [t["theta"] for t in entry["random_basis"]["tasks"]]}
        for fraction in entry["fractions"]:
            percent = f"{fraction['fraction'] * 100:.6f}".rstrip("0").rstrip(".")
            thetas[f"pgella_{percent}"] = [t["theta"] for t in fraction["tasks"]]
        for t, task in enumerate(entry["tasks"]):
            a, w, s0 = task["params"]["A"], task["params"]["W"], task["params"]["S0"]
            flat = sum(a, [])
            residual = flat[:]
            for u in span:
                c = sum(x * y for x, y in zip(flat, u))
                residual = [r - c * y for r, y in zip(residual, u)]
            close(f"seed {s} task {t}: A's distance from the span", sum(r * r for r in residual) ** 0.5, 0.0)
            star = [v for row in a for v in ([-x for x in row] + [0.0])]
            for i, (x, y) in enumerate(zip(task["params"]["theta_star"], star)):
                close(f"seed {s} task {t}: theta_star[{i}]", x, y)
            for curve, theta in thetas.items():
                key = (curve, s, t)
                if key in starts:
                    close(f"seed {s} task {t} {curve} at iteration 0", starts[key], closed_form(a, w, s0, theta[t], sigma, horizon))
    missing = {c for (c, _, _) in starts} - set(thetas)
    if missing:
        failures += 1
        print(f"curves without a recorded start: {sorted(missing)}")
    print(f"{checked} values checked, {failures} disagreements")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
