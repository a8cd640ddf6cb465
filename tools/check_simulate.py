"""Independent check of `cargo xtask simulate`: integrates the equations of SPEC.md §4 with
SciPy's adaptive Runge-Kutta (DOP853, tight tolerances), from the parameters, initial state and
actions the command wrote, and compares with its trajectory.

Usage: python3 tools/check_simulate.py FILE.csv [FILE.csv ...]   (needs numpy and scipy)
"""

import json
import math
import pathlib
import sys

import numpy as np
from scipy.integrate import solve_ivp

G = 9.81


def sm(p):
    def f(x, u):
        return [x[1], (u[0] - p["k"] * x[0] - p["d"] * x[1]) / p["m"]]
    return f


def cp(p):
    mc, mp, l, i, d = p["mc"], p["mp"], p["l"], p["i"], p["d"]
    def f(x, u):
        s, c = math.sin(x[2]), math.cos(x[2])
        m = np.array([[mc + mp, mp * l * c], [mp * l * c, i + mp * l * l]])
        rhs = np.array([u[0] - d * x[1] + mp * l * s * x[3] ** 2, mp * G * l * s])
        acc = np.linalg.solve(m, rhs)
        return [x[1], acc[0], x[3], acc[1]]
    return f


def three_cp(p):
    mc, dc = p["mc"], p["dc"]
    m, l, a, inertia, d = (np.array(p[k]) for k in ("m", "l", "a", "i", "d"))
    h = np.array([m[i] * a[i] + l[i] * m[i + 1:].sum() for i in range(3)])
    def f(x, u):
        phi, rate = x[1:4], x[5:8]
        mm = np.zeros((4, 4))
        mm[0, 0] = mc + m.sum()
        for i in range(3):
            mm[0, i + 1] = mm[i + 1, 0] = h[i] * math.cos(phi[i])
            mm[i + 1, i + 1] = inertia[i] + m[i] * a[i] ** 2 + l[i] ** 2 * m[i + 1:].sum()
            for j in range(i + 1, 3):
                mm[i + 1, j + 1] = mm[j + 1, i + 1] = l[i] * h[j] * math.cos(phi[i] - phi[j])
        tau = [-d[0] * rate[0] + d[1] * (rate[1] - rate[0]),
               -d[1] * (rate[1] - rate[0]) + d[2] * (rate[2] - rate[1]),
               -d[2] * (rate[2] - rate[1])]
        rhs = np.zeros(4)
        rhs[0] = u[0] - dc * x[4] + sum(h[i] * math.sin(phi[i]) * rate[i] ** 2 for i in range(3))
        for i in range(3):
            v = tau[i] + G * h[i] * math.sin(phi[i])
            for j in range(3):
                if j != i:
                    v -= l[min(i, j)] * h[max(i, j)] * math.sin(phi[i] - phi[j]) * rate[j] ** 2
            rhs[i + 1] = v
        acc = np.linalg.solve(mm, rhs)
        return list(x[4:8]) + list(acc)
    return f


def quad(p):
    wh = math.sqrt(p["m"] * G / (4 * p["b"]))
    ixx, iyy, izz, jr, l, b, dd = p["ixx"], p["iyy"], p["izz"], p["jr"], p["l"], p["b"], p["d"]
    def f(x, u):
        w = [wh + v for v in u]
        u2 = b * (w[3] ** 2 - w[1] ** 2)
        u3 = b * (w[2] ** 2 - w[0] ** 2)
        u4 = dd * (w[1] ** 2 + w[3] ** 2 - w[0] ** 2 - w[2] ** 2)
        om = w[1] + w[3] - w[0] - w[2]
        pd, td, yd = x[3], x[4], x[5]
        return [pd, td, yd,
                (iyy - izz) / ixx * td * yd + jr / ixx * td * om + l / ixx * u2,
                (izz - ixx) / iyy * pd * yd - jr / iyy * pd * om + l / iyy * u3,
                (ixx - iyy) / izz * pd * td + u4 / izz]
    return f


def linear(p):
    a, b = np.array(p["a"]), np.array(p["b"])
    return lambda x, u: list(a @ np.array(x) + b @ np.array(u))


MODELS = {"sm": sm, "cp": cp, "3cp": three_cp, "quad": quad, "linear": linear}


def check(csv_path):
    csv_path = pathlib.Path(csv_path)
    meta = json.loads(csv_path.with_suffix(".json").read_text())
    rows = np.loadtxt(csv_path, delimiter=",", skiprows=1, ndmin=2)
    p, m = len(meta["state_names"]), len(meta["action_names"])
    f = MODELS[meta["system"]](meta["params"])
    dt = meta["dt"]
    x = np.array(meta["initial_state"], dtype=float)
    worst = 0.0
    for row in rows:
        state, action = row[2:2 + p], row[2 + p:2 + p + m]
        scale = max(1.0, np.abs(x).max())
        worst = max(worst, np.abs(state - x).max() / scale)
        sol = solve_ivp(lambda t, y: f(y, action), (0.0, dt), x, method="DOP853", rtol=1e-12, atol=1e-12)
        x = sol.y[:, -1]
    print(f"{csv_path}: {len(rows)} steps of {meta['system']}, worst relative state difference {worst:.2e}")
    return worst


if __name__ == "__main__":
    results = [check(path) for path in sys.argv[1:]]
    # RK4 at the domains' steps has a global error of about 1e-6 relative over 150 steps.
    sys.exit(0 if all(r < 1e-5 for r in results) else 1)
