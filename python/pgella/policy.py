"""The linear-Gaussian policy ``a = Θᵀφ(x) + ε``, ``ε ~ N(0, diag(σ²))``, as a Python object.

The numbers that must match a Rust rollout's bits (the mean ``Θᵀφ`` and the sampled action
``Θᵀφ + σε``) are computed by the Rust core; the features ``φ`` are computed here.
"""

import numpy as np

from . import _core
from ._check import array, fail

#: The named feature maps: ``"goal_bias"`` is ``[x − g, 1]`` (the paper's and the default),
#: ``"goal"`` is ``x − g``, ``"identity"`` is ``x``.
FEATURES = ("goal_bias", "goal", "identity")


class LinearGaussianPolicy:
    """``a = Θᵀφ(x) + ε`` with ``ε ~ N(0, diag(σ²))``.

    Give the weights as ``theta`` (``vec(Θ)``, column-major: action ``j``'s ``n`` weights are
    ``theta[j*n:(j+1)*n]``) or as ``Theta`` (``n × m``). ``features`` is a name of
    :data:`FEATURES` or a callable ``φ(x) → 1-D array`` of ``n`` entries (the user's own
    features; pickling the policy pickles the callable, so use a module-level function, not a
    lambda). ``goal`` is the ``g`` of the named maps (zeros by default).
    """

    def __init__(self, theta=None, sigma=None, features=None, *, Theta=None, goal=None):
        if sigma is None:
            raise fail("`sigma` is required: one exploration standard deviation per action")
        sigma = array("sigma", np.atleast_1d(sigma), ndim=1)
        if sigma.size == 0 or not np.all(sigma > 0):
            raise fail(f"`sigma` must be positive, one entry per action, got {sigma!r}")
        m = sigma.size
        if (theta is None) == (Theta is None):
            raise fail("give exactly one of `theta` (vec(Θ), column-major) and `Theta` (n × m)")
        if Theta is not None:
            Theta = array("Theta", Theta, ndim=2)
            if Theta.shape[1] != m:
                raise fail(f"`Theta` is {Theta.shape[0]}×{Theta.shape[1]}; `sigma` has {m} entries, one per column")
            theta = Theta.flatten(order="F")
        else:
            theta = array("theta", theta, ndim=1)
            if theta.size == 0 or theta.size % m:
                raise fail(f"`theta` has {theta.size} entries: not a multiple of the {m} actions `sigma` gives")
        n = theta.size // m
        if features is None:
            features = "goal_bias"
        if isinstance(features, str):
            if features not in FEATURES:
                raise fail(f"`features` = {features!r}: expected one of {FEATURES} or a callable")
            p = n - 1 if features == "goal_bias" else n
            if p < 1:
                raise fail(f"`theta` gives {n} feature(s) per action; {features!r} needs at least {n + 1}")
            goal = np.zeros(p) if goal is None else array("goal", goal, ndim=1)
            if goal.size != p:
                raise fail(f"`goal` has {goal.size} entries; {n} {features!r} features need a goal of {p}")
            if features == "identity" and np.any(goal != 0):
                raise fail("`goal` is not used by the 'identity' features")
        elif callable(features):
            if goal is not None:
                raise fail("`goal` is for the named features; a callable computes its own")
        else:
            raise fail(f"`features` must be a name of {FEATURES} or a callable, got {features!r}")
        self._theta, self._sigma, self._n, self._m = theta, sigma, n, m
        self._features, self._goal = features, goal

    # The weights and the exploration.
    @property
    def theta(self) -> np.ndarray:
        """``vec(Θ)``, column-major (a copy)."""
        return self._theta.copy()

    @property
    def Theta(self) -> np.ndarray:
        """``Θ``, ``n × m`` (a copy)."""
        return self._theta.reshape((self._n, self._m), order="F").copy()

    @property
    def sigma(self) -> np.ndarray:
        """The exploration standard deviations, one per action (a copy)."""
        return self._sigma.copy()

    @property
    def n(self) -> int:
        """The number of features."""
        return self._n

    @property
    def m(self) -> int:
        """The number of actions."""
        return self._m

    @property
    def d(self) -> int:
        """``d = n·m``, the number of parameters."""
        return self._n * self._m

    @property
    def features(self):
        """The feature map: its name, or the callable."""
        return self._features

    @property
    def goal(self):
        """The goal ``g`` of a named feature map (``None`` for a callable)."""
        return None if self._goal is None else self._goal.copy()

    def with_theta(self, theta) -> "LinearGaussianPolicy":
        """The same policy (features, goal, ``σ``) with weights ``theta``."""
        return LinearGaussianPolicy(theta, self._sigma, self._features, goal=self._goal)

    # Acting.
    def phi(self, x) -> np.ndarray:
        """``φ(x)``: the features of one state."""
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        if self._goal is not None and x.size != self._goal.size:
            raise fail(f"a state of {x.size} components; the policy's {self._features!r} features take {self._goal.size}")
        if self._features == "goal_bias":
            out = np.empty(self._n)
            np.subtract(x, self._goal, out=out[:-1])  # `x − g` rounds as the Rust side's does
            out[-1] = 1.0
        elif self._features == "goal":
            out = x - self._goal
        elif self._features == "identity":
            out = x.copy()
        else:
            out = np.asarray(self._features(x), dtype=np.float64).reshape(-1)
        if out.size != self._n:
            raise fail(f"`features` gave {out.size} entries for a state of {x.size}; the policy has n = {self._n}")
        return out

    def phis(self, states) -> np.ndarray:
        """``φ`` of each row of ``states`` (``(T, p)``): ``(T, n)``."""
        states = np.asarray(states, dtype=np.float64)
        if self._features == "goal_bias":
            return np.concatenate([states - self._goal, np.ones((states.shape[0], 1))], axis=1)
        if self._features == "goal":
            return states - self._goal
        if self._features == "identity":
            return states.copy()
        return np.stack([self.phi(x) for x in states]) if len(states) else np.zeros((0, self._n))

    def mean(self, x) -> np.ndarray:
        """The mean action ``Θᵀφ(x)``."""
        return _core.policy_mean(self._theta, self._m, self.phi(x))

    def sample(self, x, rng) -> np.ndarray:
        """An action ``Θᵀφ(x) + σε``: ``ε`` from ``rng``, a ``numpy.random.Generator`` or a
        ``pgella.Normals`` stream (which ``collect`` uses, so that a batch carries a rollout's
        bits)."""
        if isinstance(rng, _core.Normals):
            eps = rng.draw(self._m)
        elif isinstance(rng, np.random.Generator):
            eps = rng.standard_normal(self._m)
        else:
            raise fail(f"`rng` must be a numpy.random.Generator or a pgella.Normals, got {rng!r}")
        return _core.policy_action(self._theta, self._sigma, self.phi(x), eps)

    def __repr__(self) -> str:
        features = self._features if isinstance(self._features, str) else getattr(self._features, "__name__", "callable")
        return f"LinearGaussianPolicy(n={self._n}, m={self._m}, features={features!r}, sigma={self._sigma.tolist()})"

    def __eq__(self, other) -> bool:
        if not isinstance(other, LinearGaussianPolicy):
            return NotImplemented
        goals = (self._goal is None and other._goal is None) or (
            self._goal is not None and other._goal is not None and np.array_equal(self._goal, other._goal)
        )
        return (
            np.array_equal(self._theta, other._theta)
            and np.array_equal(self._sigma, other._sigma)
            and self._features == other._features
            and goals
        )

    __hash__ = None
