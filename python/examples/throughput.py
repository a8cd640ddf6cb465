"""Throughput of an eNAC learning loop driven from Python: rollouts at Rust speed, the estimate
from the returned arrays, and the step, on the linear domain (2 states, 1 action, H = 150).

Run: python python/examples/throughput.py
"""

import time

import numpy as np

import pgella

enac = pgella.Enac()
theta, sigma = np.zeros(3), np.array([0.5])
N, H, iters = 50, 150, 200
t0 = time.perf_counter()
for it in range(iters):
    out = pgella.rollout("linear", 1, theta, sigma, N, H, seed=3, iteration=it)
    d = enac.direction(out)
    theta = theta + 0.05 * d / max(np.linalg.norm(d), 1e-12)
dt = time.perf_counter() - t0
print(f"{iters*N*H/dt/1e6:.2f} M steps/s (rollout + eNAC from the logged arrays + step, {iters} iterations of {N}x{H})")
t0 = time.perf_counter()
for it in range(iters):
    out = pgella.rollout("linear", 1, theta, sigma, N, H, seed=3, iteration=it)
dt = time.perf_counter() - t0
print(f"{iters*N*H/dt/1e6:.2f} M steps/s (rollout alone)")
