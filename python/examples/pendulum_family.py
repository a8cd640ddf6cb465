"""PG-ELLA on a task family nobody here wrote: gymnasium's Pendulum-v1 over a grid of gravity
``g``, mass ``m`` and length ``l`` (12 tasks).

The policy is linear in the user's own features ``[sin θ, θ̇]`` (a callable), so it can
balance, not swing up: episodes start within ±0.2 rad (and ±0.2 rad/s) of upright and last 20
steps (1 s). These settings (``sigma``, ``horizon``, the KL bound) were chosen so that eNAC
from θ = 0 learns within a few batches on this family, before any comparison was made.

Per task, after ``--passes`` learning sessions, four policies are measured on the same
evaluation episodes (paired): θ = 0, PG-ELLA's ``L s(t)``, the task's own single-task ``α(t)``,
and eNAC from θ = 0 given as many batches as the task saw in learning. Then each start is
fine-tuned by eNAC for ``--fine-tune`` batches. ``python python/examples/pendulum_family.py``
prints the numbers and, with matplotlib installed, draws the fine-tuning curves
(``--out``, default ``pendulum_family.svg``).
"""

import argparse
import itertools
import time

import gymnasium as gym
import numpy as np

import pgella


def upright(obs):
    """The features of balancing: ``[sin θ, θ̇]`` of Pendulum's ``[cos θ, sin θ, θ̇]``."""
    return obs[1:]


def make(g, m, l):
    env = gym.make("Pendulum-v1", g=g)
    env.unwrapped.m, env.unwrapped.l = m, l
    return env


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passes", type=int, default=4, help="learning sessions per task")
    parser.add_argument("--fine-tune", type=int, default=5, help="eNAC batches after learning")
    parser.add_argument("--episodes", type=int, default=200, help="evaluation episodes per policy")
    parser.add_argument("--out", default="pendulum_family.svg")
    args = parser.parse_args()
    start = time.perf_counter()
    family = list(itertools.product([9.0, 10.0], [0.8, 1.0, 1.2], [0.9, 1.1]))  # (g, m, l): 12 tasks
    envs = {t: make(*gml) for t, gml in enumerate(family)}
    near = {"x_init": 0.2, "y_init": 0.2}  # Pendulum-v1's reset options

    model = pgella.PGELLA(k=2, mu=1e-3, lam=1e-5, sigma=0.5, trajectories=20, horizon=20, features=upright,
                          base=pgella.Enac(step=("kl", 4.0)), termination="success", seed=1)
    for _ in range(args.passes):
        for t, env in envs.items():
            model.observe(t, env, reset_options=near)

    rows, curves = [], {c: [] for c in ("basis", "own_alpha", "zero")}
    for t, env in envs.items():
        zero = model.evaluate(t, env, args.episodes, policy=np.zeros(model.policy(t).d), reset_options=near)
        basis = model.evaluate(t, env, args.episodes, reset_options=near)
        own = model.evaluate(t, env, args.episodes, policy=model.alpha(t), reset_options=near)
        enac, _ = model.fine_tune(t, env, args.passes, control="zero", reset_options=near)
        scratch = model.evaluate(t, env, args.episodes, policy=enac, reset_options=near)
        rows.append((zero, basis, own, scratch))
        for control in curves:
            _, rewards = model.fine_tune(t, env, args.fine_tune, control=control, reset_options=near)
            curves[control].append(rewards)

    print(f"{'task':>4} {'(g, m, l)':>16}  {'θ = 0':>7}  {'L s(t)':>7}  {'own α':>7}  {'eNAC':>7}")
    for t, (gml, row) in enumerate(zip(family, rows)):
        print(f"{t:>4} {str(gml):>16}  " + "  ".join(f"{v:7.3f}" for v in row))
    zero, basis, own, scratch = np.array(rows).T
    print(f"mean {'':>16}  {zero.mean():7.3f}  {basis.mean():7.3f}  {own.mean():7.3f}  {scratch.mean():7.3f}")
    print(f"L s(t) beats θ = 0 on {(basis > zero).sum()} of {len(rows)} tasks, own α on {(own > zero).sum()}, "
          f"eNAC from θ = 0 ({args.passes} batches) on {(scratch > zero).sum()}")
    diff = basis - own
    half = 2.201 * diff.std(ddof=1) / np.sqrt(len(diff))  # t quantile, 11 degrees of freedom
    print(f"L s(t) − own α, paired over tasks: {diff.mean():+.4f} ± {half:.4f} (95%)")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(matplotlib is not installed: no figure)")
    else:
        fig, ax = plt.subplots(figsize=(6, 4))
        labels = {"basis": "from L s(t) (PG-ELLA)", "own_alpha": "from own α(t)", "zero": "from θ = 0 (eNAC)"}
        for control, label in labels.items():
            ax.plot(np.mean(curves[control], axis=0), marker="o", label=label)
        ax.set_xticks(range(args.fine_tune))
        ax.set_xlabel("eNAC batch after learning (batch 0 is sampled with the start)")
        ax.set_ylabel("mean average reward over the 12 tasks")
        ax.set_title("Pendulum-v1 family (g, m, l)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.out)
        print(f"wrote {args.out}")
    print(f"{time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
