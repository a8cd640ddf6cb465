"""PG-ELLA over sampled cart-pole tasks, from Python.

Ten cart-pole tasks (parameters drawn from the paper's ranges) are visited in turn, each visit a
session of 50 trajectories of 150 steps from the task's current policy θ(t) = L s(t) (zero on
the first visit); the learner updates the shared basis L and the task's s(t) from each session.
Printed (and plotted, if matplotlib is installed): each pass's mean average reward of the
sessions, and finally every task's policy evaluated on fresh trajectories against θ = 0.

Run: python python/examples/lifelong_cartpole.py [--passes 5] [--out figure.png]
"""

import argparse

import numpy as np

import pgella

TASKS, TRAJECTORIES, HORIZON = 10, 50, 150


def session(learner, key, task_seed, theta, sigma, seed):
    out = pgella.rollout("cp", task_seed, theta, sigma, TRAJECTORIES, HORIZON, seed=seed)
    # The dict names its policy and worst reward: it goes into the session as it is.
    return learner.session(key, out, pgella.Enac(step=("kl", 0.03)))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passes", type=int, default=5)
    parser.add_argument("--out", default=None, help="write the figure here (needs matplotlib)")
    args = parser.parse_args()

    d, sigma = 5, np.ones(1)  # features [x − g, 1] of the 4 states, one action
    learner = pgella.Learner(d, k=3, mu=1e-3, lam=1e-5, seed=2014)
    means = []
    for p in range(args.passes):
        rewards = []
        for t in range(TASKS):
            key = f"cp{t}"
            theta = learner.policy(key) if key in learner.tasks else np.zeros(d)
            rewards.append(session(learner, key, t, theta, sigma, seed=1000 * p + t))
        means.append(float(np.mean(rewards)))
        print(f"pass {p + 1}: mean average reward of the sessions {means[-1]:.4f}")

    zero, learned = [], []
    for t in range(TASKS):
        kwargs = dict(trajectories=200, horizon=HORIZON, seed=777)
        zero.append(pgella.rollout("cp", t, np.zeros(d), sigma, **kwargs)["average_reward"].mean())
        learned.append(pgella.rollout("cp", t, learner.policy(f"cp{t}"), sigma, **kwargs)["average_reward"].mean())
    diff = np.array(learned) - np.array(zero)
    print(f"θ = L s(t) minus θ = 0, per task (200 fresh trajectories each): mean {diff.mean():+.4f}, "
          f"min {diff.min():+.4f}, max {diff.max():+.4f}")

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(matplotlib is not installed: numbers only)")
        return
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.5))
    a.plot(range(1, args.passes + 1), means, marker="o")
    a.set(xlabel="pass over the tasks", ylabel="mean average reward", title="sessions")
    b.bar(range(TASKS), diff)
    b.axhline(0, color="black", lw=0.8)
    b.set(xlabel="task", ylabel="L s(t) − zero policy", title="learned policies")
    fig.tight_layout()
    out = args.out or "lifelong_cartpole.png"
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
