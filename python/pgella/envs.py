"""The benchmark systems as environments: ``make(name, task_seed=…)``, or with gymnasium
installed ``gymnasium.make("pgella/CartPole-v0", task_seed=3)`` (the ids are :data:`IDS`).

With gymnasium installed, ``make`` returns a ``gymnasium.Env`` (``reset(seed=…) → (obs,
info)``, ``step(a) → (obs, reward, terminated, truncated, info)``, ``observation_space`` and
``action_space``); without it, an object with the same methods and attributes (the spaces are
then ``None``).

The systems have no actuator limits. So that the action space is finite (as gymnasium's
convention and stable-baselines3 ask), every action component is clipped to
``±ACTION_LIMIT`` before it is applied: a stated clip, not a property of the system.
``pgella.rollout`` does not clip; the two agree while no component reaches the limit.
"""

import json

import numpy as np

from . import _core

try:  # gymnasium is optional
    import gymnasium as _gym
    from gymnasium import spaces as _spaces

    _Base = _gym.Env
except ImportError:  # pragma: no cover - exercised only without gymnasium
    _gym = None
    _Base = object


#: The clip of every action component, in the system's own units (N, N·m).
ACTION_LIMIT = 1000.0

#: The gymnasium ids of the systems, by short name.
IDS = {
    "sm": "pgella/MassSpring-v0",
    "cp": "pgella/CartPole-v0",
    "3cp": "pgella/ThreeLinkCartPole-v0",
    "quad": "pgella/Quadrotor-v0",
    "linear": "pgella/Linear-v0",
    "lq": "pgella/LQ-v0",
}


class SystemEnv(_Base):
    """One task of a benchmark system, stepped by hand.

    The observation is the state ``x``; the reward ``−‖x − g‖`` (SPEC.md §4); an episode
    terminates when the state leaves its bounds (``|x_i − g_i| > bounds[i]``) and is truncated
    at ``horizon`` steps. ``reset()`` without a seed takes the seed after the last one
    (``task_seed`` before any), so that ``reset(seed=s)`` then ``reset()`` is deterministic.
    """

    metadata = {"render_modes": []}

    def __init__(self, name: str, task_seed: int = 0, horizon: int = 150):
        self._env = _core.Env(name, task_seed, horizon)
        self.horizon = horizon
        self._next_seed = task_seed
        self.name = name
        self.task_seed = task_seed
        p, m = self._env.state_dim, self._env.action_dim
        goal, bounds = self._env.goal, self._env.bounds
        if _gym is not None:
            self.observation_space = _spaces.Box(goal - bounds, goal + bounds, shape=(p,), dtype=np.float64)
            self.action_space = _spaces.Box(-ACTION_LIMIT, ACTION_LIMIT, shape=(m,), dtype=np.float64)
        else:
            self.observation_space = None
            self.action_space = None

    def reset(self, *, seed=None, options=None):
        """Starts an episode from the task's initial distribution: ``(observation, info)``.
        ``options`` are not used."""
        if _gym is not None:
            super().reset(seed=seed)
        if seed is None:
            seed = self._next_seed
        self._next_seed = (int(seed) + 1) % 2**64
        return self._env.reset(int(seed)), {}

    def step(self, action):
        """One step: ``(observation, reward, terminated, truncated, info)``."""
        action = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -ACTION_LIMIT, ACTION_LIMIT)
        obs, reward, terminated, truncated = self._env.step(action)
        return obs, float(reward), bool(terminated), bool(truncated), {}

    @property
    def goal(self) -> np.ndarray:
        """The goal state ``g``."""
        return self._env.goal

    @property
    def bounds(self) -> np.ndarray:
        """The bounds ``|x_i − g_i| ≤ bounds[i]``."""
        return self._env.bounds

    @property
    def dt(self) -> float:
        """The control period, in seconds."""
        return self._env.dt

    @property
    def worst_reward(self) -> float:
        """The reward each step after leaving earns (the lowest inside the bounds)."""
        return self._env.worst_reward

    @property
    def parameters(self) -> dict:
        """The task's system parameters."""
        return json.loads(self._env.parameters_json)

    def __repr__(self) -> str:
        return f"SystemEnv({self.name!r}, task_seed={self.task_seed}, horizon={self.horizon})"

    @property
    def state_names(self) -> list:
        return self._env.state_names

    @property
    def action_names(self) -> list:
        return self._env.action_names


def make(name: str, task_seed: int = 0, horizon: int = 150) -> SystemEnv:
    """Task ``task_seed`` of system ``name`` (one of ``pgella.domains()``)."""
    return SystemEnv(name, task_seed=task_seed, horizon=horizon)


if _gym is not None:
    for _name, _id in IDS.items():
        if _id not in _gym.registry:
            _gym.register(id=_id, entry_point="pgella.envs:SystemEnv", kwargs={"name": _name})
