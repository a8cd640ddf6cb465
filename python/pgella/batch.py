"""Batches of trajectories: ``collect`` from any gymnasium environment, and the one form the
estimators read (a :class:`Batch`, ``rollout``'s dict, or padded arrays with ``steps``)."""

import types
from collections.abc import Mapping

import numpy as np

from . import _core
from ._check import array, count, fail, real
from .policy import LinearGaussianPolicy

#: How a trajectory that terminates before the horizon is scored on its remaining steps:
#: ``"leave"`` (it left the domain, and every remaining step earns the worst reward, as the
#: paper's domains do) or ``"success"`` (it reached its goal, and they earn 0).
TERMINATIONS = ("leave", "success")


class Batch:
    """``N`` trajectories of at most ``horizon`` steps of one policy, padded with NaN.

    ``states`` ``(N, H, p)``, ``features`` ``(N, H, n)`` (``φ`` of each state), ``actions``
    ``(N, H, m)`` (sampled: what the policy's score is of), ``applied_actions`` (clipped to the
    environment's action space), ``rewards`` ``(N, H)``, ``steps`` ``(N,)``, ``terminated``
    ``(N,)``; ``fill_reward`` is what each step after a termination earns.
    """

    def __init__(self, policy, states, features, actions, applied_actions, rewards, steps, terminated, horizon, fill_reward):
        self.policy = policy
        self.states, self.features = states, features
        self.actions, self.applied_actions = actions, applied_actions
        self.rewards, self.steps, self.terminated = rewards, steps, terminated
        self.horizon, self.fill_reward = horizon, fill_reward

    def __len__(self) -> int:
        return len(self.steps)

    def __repr__(self) -> str:
        return (
            f"Batch(trajectories={len(self)}, horizon={self.horizon}, terminated={int(self.terminated.sum())}, "
            f"mean_average_reward={self.average_reward.mean():.6g})"
        )

    @property
    def average_reward(self) -> np.ndarray:
        """Each trajectory's average reward over the horizon (the paper's measure), the
        remaining steps of a terminated one at ``fill_reward``."""
        return _core.logged_returns(_logged(self), 1.0)[0]

    def discounted_return(self, gamma: float = 0.99) -> np.ndarray:
        """Each trajectory's return at discount ``gamma``, filled as ``average_reward`` is."""
        return _core.logged_returns(_logged(self), gamma)[1]


def _logged(batch: Batch) -> types.SimpleNamespace:
    """The per-trajectory rows the Rust core reads (``logged_estimate`` and the others)."""
    steps = batch.steps
    return types.SimpleNamespace(
        theta=batch.policy.theta,
        sigma=batch.policy.sigma,
        features=[f[:s] for f, s in zip(batch.features, steps)],
        actions=[a[:s] for a, s in zip(batch.actions, steps)],
        rewards=[r[:s] for r, s in zip(batch.rewards, steps)],
        terminated=[bool(t) for t in batch.terminated],
        horizon=batch.horizon,
        fill_reward=batch.fill_reward,
    )


def _fill_reward(termination, worst_reward, env=None):
    if termination not in TERMINATIONS:
        raise fail(f"`termination` = {termination!r}: expected one of {TERMINATIONS}")
    if termination == "success":
        return 0.0
    if worst_reward is None and env is not None:
        worst_reward = getattr(getattr(env, "unwrapped", env), "worst_reward", None)
    if worst_reward is None:
        raise fail(
            "`worst_reward` is needed with termination='leave' (every step after leaving earns it); "
            "give it, or termination='success' if a termination means the goal was reached"
        )
    return real("worst_reward", worst_reward)


def _action_bounds(env, m):
    space = getattr(env, "action_space", None)
    low, high = getattr(space, "low", None), getattr(space, "high", None)
    if low is None or high is None:
        return None
    low, high = np.asarray(low, dtype=np.float64).reshape(-1), np.asarray(high, dtype=np.float64).reshape(-1)
    if low.size != m or high.size != m:
        raise fail(f"the environment's action space has {low.size} components; the policy has m = {m}")
    return low, high


def collect(
    env,
    policy,
    trajectories,
    horizon,
    seed=0,
    reset_options=None,
    termination="leave",
    worst_reward=None,
    task=0,
    iteration=0,
) -> Batch:
    """``trajectories`` episodes of at most ``horizon`` steps of ``policy`` on ``env`` (any
    gymnasium-style environment: ``reset(seed=…, options=…) → (obs, info)``, ``step(a) → (obs,
    reward, terminated, truncated, info)``).

    Trajectory ``i`` takes its seed ``s_i = pgella.trajectory_seed(seed, task, iteration, i)``
    (a rollout's derivation): ``env.reset(seed=s_i, options=reset_options)``, and its exploration
    noise from ``pgella.Normals(s_i, skip=p)``, the ChaCha8 stream of ``s_i`` after the ``p``
    draws (``p`` the observation's size) with which this package's systems start an episode.
    So on a system of this package without process noise (all but ``lq``), ``collect`` draws
    ``rollout``'s trajectories bit for bit. The sampled action is recorded for the score and
    clipped to a finite ``env.action_space`` before it is applied. A termination is
    ``termination="leave"`` (the remaining steps earn ``worst_reward``: by default the
    environment's ``worst_reward`` attribute, which this package's systems have) or
    ``"success"`` (they earn 0). An environment that truncates before ``horizon`` is refused.
    """
    if not isinstance(policy, LinearGaussianPolicy):
        raise fail(f"`policy` must be a pgella.LinearGaussianPolicy, got {policy!r}")
    trajectories = count("trajectories", trajectories, least=1)
    horizon = count("horizon", horizon, least=1)
    seed, task, iteration = count("seed", seed), count("task", task), count("iteration", iteration)
    if reset_options is not None and not isinstance(reset_options, Mapping):
        raise fail(f"`reset_options` must be a dict (passed to env.reset), got {reset_options!r}")
    fill = _fill_reward(termination, worst_reward, env)
    n, m = policy.n, policy.m
    bounds = _action_bounds(env, m)
    theta, sigma = policy.theta, policy.sigma
    rows = None
    for i in range(trajectories):
        s = _core.trajectory_seed(seed, task, iteration, i)
        obs, _ = env.reset(seed=s, options=reset_options)
        x = np.asarray(obs, dtype=np.float64).reshape(-1)
        p = x.size
        if rows is None:
            rows = types.SimpleNamespace(
                states=np.full((trajectories, horizon, p), np.nan),
                features=np.full((trajectories, horizon, n), np.nan),
                actions=np.full((trajectories, horizon, m), np.nan),
                applied=np.full((trajectories, horizon, m), np.nan),
                rewards=np.full((trajectories, horizon), np.nan),
                steps=np.zeros(trajectories, dtype=np.int64),
                terminated=np.zeros(trajectories, dtype=bool),
            )
        noise = _core.Normals(s, skip=p)
        for h in range(horizon):
            phi = policy.phi(x)
            a = _core.policy_action(theta, sigma, phi, noise.draw(m))
            applied = a if bounds is None else np.clip(a, bounds[0], bounds[1])
            obs, reward, terminated, truncated, _ = env.step(applied)
            rows.states[i, h], rows.features[i, h] = x, phi
            rows.actions[i, h], rows.applied[i, h] = a, applied
            rows.rewards[i, h] = real("reward", reward)
            rows.steps[i] = h + 1
            if terminated:
                rows.terminated[i] = True
                break
            if truncated and h + 1 < horizon:
                raise fail(
                    f"the environment truncated trajectory {i} at step {h + 1}, before `horizon` = {horizon}: "
                    "give a horizon within its time limit"
                )
            x = np.asarray(obs, dtype=np.float64).reshape(-1)
    return Batch(
        policy, rows.states, rows.features, rows.actions, rows.applied, rows.rewards, rows.steps,
        rows.terminated, horizon, fill,
    )


def as_batch(data, policy=None, worst_reward=None, termination="leave") -> Batch:
    """A :class:`Batch` from a ``Batch`` (itself), ``rollout``'s dict, or padded arrays: a
    mapping with ``states`` ``(N, H, p)``, ``actions`` ``(N, H, m)``, ``rewards`` ``(N, H)``,
    ``terminated`` ``(N,)`` and optionally ``steps`` ``(N,)`` (full rows without it). The
    policy is ``policy``, or the mapping's ``theta``, ``sigma`` and ``goal`` (``rollout``'s
    dict has them) over ``[x − g, 1]``; the fill is ``worst_reward``, or the mapping's."""
    if isinstance(data, Batch):
        if policy is not None and policy != data.policy:
            raise fail("`policy` differs from the batch's own sampling policy")
        return data
    if not isinstance(data, Mapping):
        raise fail(f"`batch` must be a pgella.Batch, rollout's dict or a dict of padded arrays, got {type(data).__name__}")
    missing = [k for k in ("states", "actions", "rewards", "terminated") if k not in data]
    if missing:
        raise fail(f"`batch` has no {', '.join(repr(k) for k in missing)}")
    if policy is None:
        if not all(k in data for k in ("theta", "sigma", "goal")):
            raise fail("`policy` is needed: the arrays do not say which policy sampled them")
        policy = LinearGaussianPolicy(data["theta"], data["sigma"], goal=data["goal"])
    elif not isinstance(policy, LinearGaussianPolicy):
        raise fail(f"`policy` must be a pgella.LinearGaussianPolicy, got {policy!r}")
    states = np.asarray(data["states"], dtype=np.float64)
    actions = np.asarray(data["actions"], dtype=np.float64)
    rewards = np.asarray(data["rewards"], dtype=np.float64)
    if states.ndim != 3 or actions.ndim != 3 or rewards.ndim != 2:
        raise fail(
            f"padded arrays: `states` must be (N, H, p), `actions` (N, H, m), `rewards` (N, H); got "
            f"{states.shape}, {actions.shape}, {rewards.shape}"
        )
    big_n, horizon = rewards.shape
    steps = data.get("steps")
    steps = np.full(big_n, horizon, dtype=np.int64) if steps is None else np.asarray(steps)
    if steps.shape != (big_n,) or not np.issubdtype(steps.dtype, np.integer) or np.any((steps < 1) | (steps > horizon)):
        raise fail(f"`steps` must hold {big_n} integers from 1 to the padded horizon {horizon}, got {data.get('steps')!r}")
    steps = steps.astype(np.int64)
    terminated = np.asarray(data["terminated"])
    if terminated.shape != (big_n,) or not (terminated.dtype == bool or np.isin(terminated, (0, 1)).all()):
        raise fail(f"`terminated` must hold {big_n} bools (or 0 and 1), got {data['terminated']!r}")
    if worst_reward is None and "worst_reward" in data and termination == "leave":
        worst_reward = data["worst_reward"]
    fill = _fill_reward(termination, worst_reward)
    features = np.full((big_n, horizon, policy.n), np.nan)
    for i, s in enumerate(steps):
        rows = states[i, :s]
        if not np.all(np.isfinite(rows)) or not np.all(np.isfinite(actions[i, :s])) or not np.all(np.isfinite(rewards[i, :s])):
            raise fail(f"trajectory {i}: a state, action or reward within its {s} steps is not finite")
        features[i, :s] = policy.phis(rows)
    return Batch(policy, states, features, actions, actions, rewards, steps, terminated.astype(bool), int(horizon), fill)
