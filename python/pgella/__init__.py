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
    trajectory_seed,
)
from ._core import estimate as _estimate
from ._core import rollout as _rollout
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


def _logged(theta, sigma, goal, states, actions, rewards, terminated, horizon, worst_reward):
    """Logged trajectories in state space as the Rust entry points take them: one mapping."""
    names = ("theta", "sigma", "goal", "states", "actions", "rewards", "terminated", "horizon", "worst_reward")
    return dict(zip(names, (theta, sigma, goal, states, actions, rewards, terminated, horizon, worst_reward)))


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
    logged = _logged(theta, sigma, goal, states, actions, rewards, terminated, horizon, worst_reward)
    return _estimate(method, logged, gamma, ridge)


def rollout(domain, task_seed, theta, sigma, trajectories, horizon=150, seed=0, iteration=0, gamma=0.99):
    """``trajectories`` trajectories of ``horizon`` steps of the linear-Gaussian policy
    ``a = Θᵀ[x − g, 1] + ε`` (``theta`` column-major, exploration ``sigma``) on task
    ``task_seed`` of ``domain``, at Rust speed (in lockstep, on all cores, the same bits on any),
    with the streams of run seed ``seed`` and iteration ``iteration``, returns discounted by
    ``gamma``.

    Returns ``states (N, H, p)``, ``actions (N, H, m)``, ``rewards (N, H)`` (NaN after a
    trajectory left), ``steps (N,)``, ``terminated (N,)``, ``average_reward (N,)``,
    ``discounted_return (N,)``, and what sampled them: ``theta``, ``sigma``, ``goal``,
    ``worst_reward``, ``horizon``."""
    spec = {"trajectories": trajectories, "horizon": horizon, "seed": seed, "iteration": iteration, "gamma": gamma}
    return _rollout(domain, task_seed, theta, sigma, spec)


def _session_from_trajectories(
    self, key, states, actions, rewards, terminated, theta, sigma, goal, horizon, worst_reward, gamma=0.99, epsilon=0.01, ridge=1e-6
):
    """One session from logged trajectories sampled with ``theta`` (``[x − g, 1]`` features,
    exploration ``sigma``) on task ``key``: one eNAC step (KL-bounded, ``epsilon``) gives
    ``α(t)``, the same batch gives ``Γ(t)``. Returns the mean average reward of the batch."""
    logged = _logged(theta, sigma, goal, states, actions, rewards, terminated, horizon, worst_reward)
    return self._session_from_trajectories(key, logged, {"gamma": gamma, "epsilon": epsilon, "ridge": ridge})


# The Rust method takes the logged batch as one mapping; the Python signature names its parts.
_session_from_trajectories.__name__ = "session_from_trajectories"
_session_from_trajectories.__qualname__ = "Learner.session_from_trajectories"
Learner.session_from_trajectories = _session_from_trajectories


def sample_task(domain: str, seed: int) -> dict:
    """The system parameters of task ``seed`` of ``domain``, drawn from the paper's ranges."""
    return _json.loads(_sample_task(domain, seed))
