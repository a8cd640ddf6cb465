"""PG-ELLA (Bou Ammar, Eaton, Ruvolo and Taylor, ICML 2014) with a Rust core.

On the user's own gymnasium tasks:

* ``pgella.PGELLA(k, mu, lam, sigma, trajectories, horizon, …)``: ``observe(task, env)``,
  ``policy(task)``, ``fine_tune(task, env, iterations)``, ``evaluate(task, env)``.
* ``pgella.LinearGaussianPolicy(theta | Theta=…, sigma, features=None)``: ``a = Θᵀφ(x) + ε``
  with the features ``[x − g, 1]`` (the default), a named map or the user's callable.
* ``pgella.collect(env, policy, trajectories, horizon, seed)``: a ``pgella.Batch`` from any
  gymnasium environment.
* ``pgella.Enac(gamma, ridge, step=("kl", ε))`` and ``pgella.Reinforce(…)``: ``estimate``,
  ``direction``, ``step`` and ``hessian`` (the ``Γ`` of ``Learner.update``) of a batch.

The package's own systems and the lower level:

* ``pgella.envs.make("cp", task_seed=3)`` or ``gymnasium.make("pgella/CartPole-v0",
  task_seed=3)``: a task of one of the benchmark systems (``sm``, ``cp``, ``3cp``, ``quad``,
  ``linear``, ``lq``).
* ``pgella.rollout(...)``: N trajectories of a linear-Gaussian policy at Rust speed, as arrays.
* ``pgella.estimate(...)``: eNAC or REINFORCE from logged trajectories.
* ``pgella.Learner(d, k, mu, lam)``: the PG-ELLA learner (Algorithm 1).
* ``pgella.lasso_design`` and ``pgella.lasso_gram``: the lasso by coordinate descent.

Every bad argument raises ``pgella.PgellaError`` (a ``ValueError``) that names it; a Rust error
is raised the same way with the Rust message.
"""

import json as _json

from . import envs
from ._core import (
    Learner,
    Normals,
    PgellaError,
    __version__,
    domains,
    lasso_design,
    lasso_gram,
    rollout,
    trajectory_seed,
)
from ._core import estimate as _estimate
from ._core import sample_task as _sample_task
from .batch import TERMINATIONS, Batch, as_batch, collect
from .facade import PGELLA
from .learners import Enac, Reinforce
from .policy import FEATURES, LinearGaussianPolicy

__all__ = [
    "FEATURES",
    "PGELLA",
    "TERMINATIONS",
    "Batch",
    "Enac",
    "Learner",
    "LinearGaussianPolicy",
    "Normals",
    "PgellaError",
    "Reinforce",
    "__version__",
    "as_batch",
    "collect",
    "domains",
    "envs",
    "estimate",
    "lasso_design",
    "lasso_gram",
    "rollout",
    "sample_task",
    "trajectory_seed",
]


def estimate(
    method, theta, sigma, goal, states, actions, rewards, terminated, horizon, worst_reward, gamma=0.99, ridge=1e-6, steps=None
):
    """eNAC's or REINFORCE's ``(direction, fisher)`` from logged trajectories of the policy
    ``theta``, ``sigma`` over ``[x − g, 1]``: ``states``, ``actions`` and ``rewards`` as lists of
    per-trajectory arrays, or as padded arrays ``(N, H, ·)`` with ``steps`` (``rollout``'s
    output, NaN padding and all). See ``pgella.Enac`` for the same on a ``pgella.Batch``."""
    if steps is not None:
        steps = [int(s) for s in steps]
        states = [s[:k] for s, k in zip(states, steps)]
        actions = [a[:k] for a, k in zip(actions, steps)]
        rewards = [r[:k] for r, k in zip(rewards, steps)]
    return _estimate(method, theta, sigma, goal, states, actions, rewards, terminated, horizon, worst_reward, gamma, ridge)


estimate.__doc__ += "\n\n" + (_estimate.__doc__ or "")


def sample_task(domain: str, seed: int) -> dict:
    """The system parameters of task ``seed`` of ``domain``, drawn from the paper's ranges."""
    return _json.loads(_sample_task(domain, seed))
