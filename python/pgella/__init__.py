"""PG-ELLA (Bou Ammar, Eaton, Ruvolo and Taylor, ICML 2014) with a Rust core.

* ``pgella.envs.make("cp", task_seed=3)``: a task of one of the benchmark systems (``sm``,
  ``cp``, ``3cp``, ``quad``, ``linear``, ``lq``), a ``gymnasium.Env`` when gymnasium is installed.
* ``pgella.rollout(...)``: N trajectories of a linear-Gaussian policy at Rust speed, as arrays.
* ``pgella.estimate(...)``: eNAC or REINFORCE from logged trajectories.
* ``pgella.Learner(d, k, mu, lam)``: the PG-ELLA learner (Algorithm 1).
* ``pgella.lasso_design`` and ``pgella.lasso_gram``: the lasso by coordinate descent.

Rust errors are raised as ``pgella.PgellaError`` (a ``ValueError``) with the Rust message.

Policies are ``a = Θᵀ[x − g, 1] + ε``, ``ε ~ N(0, diag(σ²))``; ``theta`` is ``vec(Θ)``,
column-major: action ``j``'s ``p + 1`` weights are ``theta[j*(p+1):(j+1)*(p+1)]``.
"""

import json as _json

from . import envs
from ._core import (
    Learner,
    PgellaError,
    domains,
    estimate,
    lasso_design,
    lasso_gram,
    rollout,
)
from ._core import sample_task as _sample_task

__all__ = [
    "Learner",
    "PgellaError",
    "domains",
    "envs",
    "estimate",
    "lasso_design",
    "lasso_gram",
    "rollout",
    "sample_task",
]


def sample_task(domain: str, seed: int) -> dict:
    """The system parameters of task ``seed`` of ``domain``, drawn from the paper's ranges."""
    return _json.loads(_sample_task(domain, seed))
