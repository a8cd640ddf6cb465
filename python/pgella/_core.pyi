"""Type stubs of the Rust core (``pgella._core``)."""

__version__: str

from os import PathLike
from typing import Sequence

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
# Array arguments are read as ``numpy.asarray(value, dtype=float64)`` reads them: lists, integer
# and float32 arrays are accepted.
Arr = npt.ArrayLike

class PgellaError(ValueError):
    """An error reported by the Rust core, with its message."""

class Env:
    """One task of a domain, stepped by hand."""

    def __init__(self, domain: str, task_seed: int = 0, horizon: int = 150) -> None: ...
    def reset(self, seed: int) -> F64: ...
    def step(self, action: Arr) -> tuple[F64, float, bool, bool]: ...
    @property
    def state_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def goal(self) -> F64: ...
    @property
    def bounds(self) -> F64: ...
    @property
    def dt(self) -> float: ...
    @property
    def worst_reward(self) -> float: ...
    @property
    def domain(self) -> str: ...
    @property
    def task_seed(self) -> int: ...
    @property
    def parameters_json(self) -> str: ...
    @property
    def state_names(self) -> list[str]: ...
    @property
    def action_names(self) -> list[str]: ...

def rollout(
    domain: str,
    task_seed: int,
    theta: Arr,
    sigma: Arr,
    trajectories: int,
    horizon: int = 150,
    seed: int = 0,
    iteration: int = 0,
    gamma: float = 0.99,
) -> dict[str, np.ndarray]:
    """``states (N, H, p)``, ``actions (N, H, m)``, ``rewards (N, H)`` (NaN after a trajectory
    left), ``steps (N,)``, ``terminated (N,)``, ``average_reward (N,)``, ``discounted_return (N,)``,
    and what sampled them: ``theta``, ``sigma``, ``goal``, ``worst_reward``, ``horizon``."""

def estimate(
    method: str,
    theta: Arr,
    sigma: Arr,
    goal: Arr,
    states: Sequence[Arr],
    actions: Sequence[Arr],
    rewards: Sequence[Arr],
    terminated: Sequence[bool],
    horizon: int,
    worst_reward: float,
    gamma: float = 0.99,
    ridge: float = 1e-6,
) -> tuple[F64, F64]:
    """``(direction, fisher)`` of ``"enac"`` or ``"reinforce"`` from logged trajectories."""

class Learner:
    """The PG-ELLA learner (Algorithm 1)."""

    def __init__(
        self, d: int, k: int, mu: float, lam: float, seed: int = 0, hessian_ridge: float = 1e-6, **options: object
    ) -> None: ...
    def update(self, key: str, alpha: Arr, gamma: Arr) -> tuple[bool, float]: ...
    def session_from_trajectories(
        self,
        key: str,
        states: Sequence[Arr],
        actions: Sequence[Arr],
        rewards: Sequence[Arr],
        terminated: Sequence[bool],
        theta: Arr,
        sigma: Arr,
        goal: Arr,
        horizon: int,
        worst_reward: float,
        gamma: float = 0.99,
        epsilon: float = 0.01,
        ridge: float = 1e-6,
    ) -> float: ...
    def session(self, key: str, batch: object, base: object | None = None) -> float:
        """One session from a ``pgella.Batch`` or ``rollout``'s dict, by ``base`` (``Enac()``)."""
    def policy(self, key: str) -> F64: ...
    def coefficients(self, key: str) -> F64: ...
    def alpha(self, key: str) -> F64: ...
    def hessian(self, key: str) -> F64: ...
    def sessions(self, key: str) -> int: ...
    def sampling_parameters(self, key: str, initial: Arr | None = None) -> F64: ...
    @property
    def config(self) -> dict: ...
    def checkpoint_bytes(self) -> bytes: ...
    @staticmethod
    def from_bytes(data: bytes) -> "Learner": ...
    @property
    def basis(self) -> F64: ...
    @property
    def tasks(self) -> list[str]: ...
    @property
    def dim(self) -> int: ...
    def save(self, path: str | PathLike[str]) -> None: ...
    @staticmethod
    def load(path: str | PathLike[str]) -> "Learner": ...

class Normals:
    """Standard normals from the ChaCha8 stream of ``seed``, after ``skip`` draws."""

    def __init__(self, seed: int, skip: int = 0) -> None: ...
    def draw(self, count: int) -> F64: ...

def trajectory_seed(seed: int, task: int, iteration: int, index: int) -> int: ...
def policy_mean(theta: Arr, m: int, phi: Arr) -> F64: ...
def policy_action(theta: Arr, sigma: Arr, phi: Arr, eps: Arr) -> F64: ...
def logged_estimate(batch: object, method: str, gamma: float, ridge: float) -> tuple[F64, F64]: ...
def logged_hessian(batch: object, form: str, ridge: float) -> F64: ...
def logged_returns(batch: object, gamma: float) -> tuple[F64, F64]: ...
def step_delta(rule: str, value: float, direction: Arr, fisher: Arr) -> F64: ...
def sample_task(domain: str, seed: int) -> str: ...
def domains() -> list[str]: ...
def lasso_design(x: Arr, y: Arr, mu: float, tolerance: float = 1e-12, max_iterations: int = 10000) -> F64:
    """``min ‖y − Xw‖²/(2n) + μ‖w‖₁`` (scikit-learn's ``Lasso(alpha=μ, fit_intercept=False)``)."""
def lasso_gram(
    q: Arr, c: Arr, mu: float, y_sq: float, tolerance: float = 1e-12, max_iterations: int = 10000
) -> F64:
    """``min wᵀQw − 2cᵀw + ‖y‖² + μ‖w‖₁``; with ``Q = XᵀX/n``, ``c = Xᵀy/n`` and ``2μ`` it is
    ``lasso_design(X, y, μ)``."""
